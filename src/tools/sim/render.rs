//! The head-mounted fisheye renderer: ray casting through the calibrated OCam model against
//! analytic volumes on the skeleton and a room, at the local model's input geometry.
//!
//! # Geometry
//!
//! The output is the crop of [`CropMap`]: the image circle's bounding square scaled to
//! `S x S` (S = [`SIDE`] for the model). At construction the renderer unprojects every crop
//! pixel's centre ([`CropMap::to_image`] then [`Calibration::unproject`]) to a unit ray in the
//! camera frame and marks the pixels inside the image circle; outside it the frame is black.
//! Per frame the camera is `T_world_cam · mount` (see [`Scene::mount`]) and everything is
//! intersected along those fixed rays, so the image is exactly what the calibration sees (no
//! pinhole approximation, no resampling).
//!
//! # Volumes
//!
//! The body is [`NUM_PARTS`] primitives ([`Part`]) on the 15 joints: capsules for the limbs
//! (upper arm, forearm, thigh, shin), the feet (ankle to toe), the hands (a capsule of
//! [`Subject::hand_len`] continuing the forearm), the neck (neck joint to the head), the
//! shoulder line and the flanks (shoulder to hip); ellipsoids for the chest and the pelvis,
//! oriented by the shoulder line and the spine; and an ellipsoid head fixed in the camera frame
//! (the camera is worn on the head, so the chin stays at the same place of the image, as on the
//! real rigs). The room is an axis-aligned box (floor, four walls, ceiling) with boxes standing
//! in it, intersected in the world frame.
//!
//! With [`Renderer::with_mesh`] (`--body mesh`) the body from the neck down is instead the
//! skinned MakeHuman mesh ([`super::mesh`]), rasterised into a depth buffer before the ray
//! casting; each pixel takes the nearer of the mesh and the ray-cast head, neck, room and boxes,
//! and the mesh's triangles carry the part ids and materials of the primitives they replace.
//!
//! # Speed: tile culling
//!
//! The crop is cut into 16 x 16 tiles; each tile's rays fit in a cone (axis, half-angle),
//! computed once. Per frame, each primitive's bounding spheres (a capsule gets up to four along
//! its axis, so a long thigh does not claim half the image) give cones seen from the camera; a
//! tile keeps a bit mask of the primitives whose cones meet its own. A pixel then tests only the
//! primitives of its tile's mask, plus the room's box (three divisions). No allocation per
//! frame: all buffers are owned by the [`Renderer`] and sized at construction. A test renders
//! with culling off and checks the images, ids and depths are identical.
//!
//! Measured at 256 x 256 on CMU 01_01 with its seed-0 scene, on the shared 2-core development
//! machine while other jobs kept its load average at 5-13, so wall-clock figures vary by 2x
//! between runs: `cargo bench --bench render` median one thread 4.8-7.7 ms per frame (207-129
//! frames/s), two threads with a renderer each 197-115 frames/s (no gain over one thread while
//! the cores were that busy). CPU time, which other jobs do not shorten: `egopose render bench
//! CLIP --frames 600 --threads 1` (or 2) takes 2.6 ms of CPU per frame, 380-392 frames per
//! CPU-second on each thread, so about 760 frames/s on two free cores. `egopose render
//! dataset` with import and `.npy` writing ran at 207-225 frames/s of wall time.
//! Parallelism is per frame (each thread owns a clone of the renderer; frames are independent
//! by construction), not per row, so no synchronisation is needed inside a frame.
//!
//! # Shading and the sensor
//!
//! Lambertian: `albedo · (ambient + Σ_l intensity_l · max(0, n·l))` over the room's key, fill
//! and floor-bounce lights (no shadows), times the sensor's gain. Albedo comes from the subject's materials (skin for
//! the head, neck and hands, and for forearms and shins with short sleeves or shorts; clothing
//! with stripes or checks in each primitive's own axial and transverse coordinates; shoes) and
//! the room's procedural textures (tiles, planks or speckle on the floor; folds on the walls).
//! Then the sensor: optional 3-tap blur, vignetting `1 − k r^4` and a dark rim at the circle's
//! edge, Gaussian read and shot noise (a ChaCha8 stream per row, keyed by seed, clip and
//! frame, see [`super`]), gamma by a lookup table, and black outside the image circle.
//! [`Renderer::render_module`] draws through a camera module instead ([`super::module`]):
//! the frame is metered, then shaded once per sub-exposure and band of rows at each one's
//! time (motion blur, rolling shutter), mixed with its blur towards the edge, and its noise
//! follows the auto-exposure's gain. Only the tiles of a band's rows are binned for it.
//!
//! # Labels
//!
//! For each joint, in the rendered camera's frame: `joints_cam`, the depth `|p_cam|` (distance
//! from the camera centre, metres), the crop pixel `CropMap::to_crop(project(p_cam))`, and the
//! visibility ([`Visibility`]): `OutsideImage` when the joint does not project inside the image
//! circle (behind the camera included); `OccludedByBody` when the ray to the joint meets a body
//! part that is not one of the joint's own ([`OWN_PARTS`]) before `depth − r`, `r` the joint's
//! own limb radius; `OccludedByScene` when a room box is in front of it; else `Visible`. An id
//! buffer (part per pixel) and a depth buffer can be rendered too, for tests and masks.
use super::mesh::{BodyMesh, MeshFrame};
use super::module::{Exposure, Module};
use super::scene::{FloorKind, MAX_BOXES, Material, Pattern, Scene, Sensor, Subject};
use super::{Stream, rng};
use crate::camera::{Calibration, CropMap};
use crate::skeleton::{Joint, NUM_JOINTS};
use crate::tools::mocap::rig::RigidPose;
use core::fmt;
use core::ops::Range;
use glam::{Mat3, Quat, Vec2, Vec3};
use rand::RngExt;
use rand_distr::StandardNormal;
use std::sync::Arc;

/// The local model's input side, crop pixels.
pub const SIDE: u32 = 256;

/// Tile side of the culling grid, pixels.
const TILE: usize = 16;

/// Nearest distance a surface is seen at, metres (anything closer is inside the lens).
const NEAR_M: f32 = 0.01;

/// Joint visibility.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
#[repr(u8)]
pub enum Visibility {
    /// The joint's own surface is what the camera sees along its ray.
    Visible = 0,
    /// Another body part is in front of it.
    OccludedByBody = 1,
    /// It projects outside the image circle or lies behind the camera.
    OutsideImage = 2,
    /// A room object is in front of it.
    OccludedByScene = 3,
}

impl Visibility {
    /// The code stored in datasets.
    pub const fn code(self) -> u8 {
        self as u8
    }
}

/// The body's primitives; a pixel of part `p` has id `p as u8 + 1` in the id buffer.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
#[repr(u8)]
#[allow(missing_docs)]
pub enum Part {
    Head = 0,
    Neck,
    Chest,
    Pelvis,
    Shoulders,
    RFlank,
    LFlank,
    RUpperArm,
    RForearm,
    RHand,
    LUpperArm,
    LForearm,
    LHand,
    RThigh,
    RShin,
    RFoot,
    LThigh,
    LShin,
    LFoot,
}

/// Number of body primitives.
pub const NUM_PARTS: usize = 19;

/// Id-buffer value of room pixels (floor, walls, ceiling, objects).
pub const ID_ROOM: u8 = 0;
/// Id-buffer value of pixels outside the image circle.
pub const ID_OUTSIDE: u8 = 255;

impl Part {
    /// All parts in id order.
    pub const ALL: [Part; NUM_PARTS] = [
        Part::Head,
        Part::Neck,
        Part::Chest,
        Part::Pelvis,
        Part::Shoulders,
        Part::RFlank,
        Part::LFlank,
        Part::RUpperArm,
        Part::RForearm,
        Part::RHand,
        Part::LUpperArm,
        Part::LForearm,
        Part::LHand,
        Part::RThigh,
        Part::RShin,
        Part::RFoot,
        Part::LThigh,
        Part::LShin,
        Part::LFoot,
    ];

    /// The id-buffer value of this part.
    pub const fn id(self) -> u8 {
        self as u8 + 1
    }

    /// The part with id-buffer value `id`, if it is a body part.
    pub fn from_id(id: u8) -> Option<Part> {
        (1..=NUM_PARTS as u8)
            .contains(&id)
            .then(|| Part::ALL[id as usize - 1])
    }

    const fn bit(self) -> u32 {
        1 << self as u32
    }
}

/// The parts each joint belongs to (bit `p` for part `p`): these never occlude the joint.
pub const OWN_PARTS: [u32; NUM_JOINTS] = {
    use Part::*;
    [
        Neck.bit() | Chest.bit() | Shoulders.bit(),
        Shoulders.bit() | RUpperArm.bit() | Chest.bit() | RFlank.bit(),
        RUpperArm.bit() | RForearm.bit(),
        RForearm.bit() | RHand.bit(),
        Shoulders.bit() | LUpperArm.bit() | Chest.bit() | LFlank.bit(),
        LUpperArm.bit() | LForearm.bit(),
        LForearm.bit() | LHand.bit(),
        RThigh.bit() | Pelvis.bit() | RFlank.bit(),
        RThigh.bit() | RShin.bit(),
        RShin.bit() | RFoot.bit(),
        RFoot.bit(),
        LThigh.bit() | Pelvis.bit() | LFlank.bit(),
        LThigh.bit() | LShin.bit(),
        LShin.bit() | LFoot.bit(),
        LFoot.bit(),
    ]
};

/// The ground truth of one rendered frame, in the rendered camera's frame and crop.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FrameLabels {
    /// Joint positions in crop pixels (`u` column, `v` row, pixel centres at integers); NaN when
    /// the joint cannot be projected (behind the camera or beyond the field of view).
    pub joints_px: [[f32; 2]; NUM_JOINTS],
    /// Per-joint visibility.
    pub visibility: [Visibility; NUM_JOINTS],
    /// Distance of each joint from the camera centre, metres.
    pub depth_m: [f32; NUM_JOINTS],
    /// The joints in the rendered camera's frame (`T_world_cam · mount`), metres.
    pub joints_cam: [[f32; 3]; NUM_JOINTS],
}

/// Why a frame could not be rendered.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum RenderError {
    /// An output buffer has the wrong length.
    BufferSize {
        /// Which buffer.
        buffer: &'static str,
        /// Length needed (`S * S`).
        expected: usize,
        /// Length given.
        got: usize,
    },
    /// A joint or the camera pose is not finite.
    NotFinite {
        /// What (a joint name or `T_world_cam`).
        what: &'static str,
    },
}

impl fmt::Display for RenderError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            RenderError::BufferSize {
                buffer,
                expected,
                got,
            } => write!(
                f,
                "{buffer} buffer has {got} elements, the renderer needs {expected}"
            ),
            RenderError::NotFinite { what } => write!(f, "{what} is not finite"),
        }
    }
}

impl std::error::Error for RenderError {}

/// Optional per-pixel outputs besides the grey image.
#[derive(Debug, Default)]
pub struct Aux<'a> {
    /// Part id per pixel ([`Part::id`], [`ID_ROOM`], [`ID_OUTSIDE`]).
    pub ids: Option<&'a mut [u8]>,
    /// Distance of the surface seen from the camera centre, metres (0 outside the circle).
    pub depth_m: Option<&'a mut [f32]>,
}

#[derive(Clone, Copy, Debug)]
enum Shape {
    /// Capsule from `a` to `b` (camera frame).
    Capsule {
        a: Vec3,
        b: Vec3,
        ba: Vec3,
        baba: f32,
        /// `ba · (0 − a)`.
        baoa: f32,
        /// `baba (a·a) − baoa² − r² baba`.
        k0: f32,
        /// `a·a − r²`, `b·b − r²` (the end spheres).
        ca: f32,
        cb: f32,
        r: f32,
        axis: Vec3,
        perp: Vec3,
    },
    /// Ellipsoid: `|M (p − c)| = 1`, `M = diag(1/s) R`.
    Ellipsoid {
        m: Mat3,
        c: Vec3,
        /// `M (0 − c)`.
        o: Vec3,
        /// `o·o − 1`.
        oo1: f32,
        /// Unit axes (rows of R) for the pattern: along the body, across it.
        axis: Vec3,
        perp: Vec3,
    },
    /// Axis-aligned box in the world.
    WorldBox { min: Vec3, max: Vec3 },
}

#[derive(Clone, Copy, Debug)]
struct Prim {
    shape: Shape,
    material: Material,
    /// Id-buffer value.
    id: u8,
}

const EMPTY_PRIM: Prim = Prim {
    shape: Shape::WorldBox {
        min: Vec3::ZERO,
        max: Vec3::ZERO,
    },
    material: Material::plain(0.0),
    id: ID_ROOM,
};

/// Bits of the tile masks: body parts first, then room boxes.
const MAX_PRIMS: usize = NUM_PARTS + MAX_BOXES;
const _: () = assert!(MAX_PRIMS <= 32);

/// Most bounding spheres per primitive.
const MAX_SPHERES: usize = 4;

#[derive(Clone, Copy, Debug)]
struct TileCone {
    axis: Vec3,
    half_angle: f32,
    cos_half: f32,
    sin_half: f32,
    /// Whether any pixel of the tile is inside the circle.
    used: bool,
}

/// The renderer for one calibration and crop size: precomputed rays and owned scratch
/// buffers. Clone one per thread to render frames in parallel.
#[derive(Clone, Debug)]
pub struct Renderer {
    calib: Calibration,
    crop: CropMap,
    side: usize,
    tiles_x: usize,
    /// Unit ray per crop pixel (camera frame); zero outside the image circle.
    rays: Vec<Vec3>,
    /// 1 inside the image circle, 0 outside.
    inside: Vec<u8>,
    /// Squared radius from the circle's centre, as a fraction of the circle's radius.
    r2: Vec<f32>,
    /// Reciprocal weights of the horizontal and vertical 3-tap blur (renormalised at the
    /// circle's edge).
    blur_wh: Vec<f32>,
    blur_wv: Vec<f32>,
    /// Vignetting factor per pixel, for `vig_for`'s (strength, rim).
    vig: Vec<f32>,
    vig_for: (f32, f32),
    tiles: Vec<TileCone>,
    masks: Vec<u32>,
    prims: [Prim; MAX_PRIMS],
    /// Linear radiance, then scratch for the blur.
    lin: Vec<f32>,
    tmp: Vec<f32>,
    /// The sum of a module frame's sub-exposures ([`Renderer::render_module`]), then scratch
    /// for its edge blur.
    acc: Vec<f32>,
    gamma_lut: Vec<u8>,
    lut_gamma: f32,
    /// `R_world_cam` and the camera centre of the frame being rendered.
    last_pose: (Mat3, Vec3),
    /// Tile culling on (off: every pixel tests every primitive).
    cull: bool,
    /// The skinned body and its per-frame buffers ([`Renderer::with_mesh`]); `None`: capsules.
    mesh: Option<(Arc<BodyMesh>, MeshFrame)>,
}

/// A placed camera: `(R_world_cam, R_cam_world, camera centre in the world)`.
type CamFrame = (Mat3, Mat3, Vec3);

/// Which linear buffer [`Renderer::soften`] blurs.
#[derive(Clone, Copy)]
enum Buffer {
    Lin,
    Acc,
}

/// The body primitives the skinned mesh replaces: all but the camera-fixed head and the neck
/// capsule below it (the mesh's own neck is drawn too; the capsule closes the gap to the head).
const MESH_REPLACES: u32 = ((1u32 << NUM_PARTS) - 1) & !(Part::Head.bit() | Part::Neck.bit());

/// The share of the basic sensor's read-noise variance that comes before the analogue gain
/// ([`Renderer::render_module`]; set by hand: most of a small pixel's read noise at unit gain
/// is the readout chain's, not the pixel's).
pub const PRE_GAIN_READ: f32 = 0.0625;

/// Entries of the gamma lookup table over linear `[0, 1]`.
const LUT_SIZE: usize = 4096;

impl Renderer {
    /// A renderer of `side x side` crops of `calib`'s image circle.
    pub fn new(calib: &Calibration, side: u32) -> Renderer {
        let crop = CropMap::new(calib, side);
        let n = side as usize;
        let mut rays = vec![Vec3::ZERO; n * n];
        let mut r2 = vec![0.0f32; n * n];
        let (centre, radius) = (calib.centre(), calib.radius());
        for row in 0..n {
            for col in 0..n {
                let px = crop.to_image(Vec2::new(col as f32, row as f32));
                let i = row * n + col;
                r2[i] = (px - centre).length_squared() / (radius * radius);
                if calib.is_inside_image_circle(px)
                    && let Some(ray) = calib.unproject(px)
                {
                    rays[i] = ray;
                }
            }
        }
        let inside: Vec<u8> = rays.iter().map(|r| (*r != Vec3::ZERO) as u8).collect();
        let m = |i: usize| inside[i] as f32;
        let mut blur_wh = vec![0.0f32; n * n];
        let mut blur_wv = vec![0.0f32; n * n];
        for row in 0..n {
            for col in 0..n {
                let i = row * n + col;
                let l = if col > 0 { m(i - 1) } else { 0.0 };
                let r = if col + 1 < n { m(i + 1) } else { 0.0 };
                let u = if row > 0 { m(i - n) } else { 0.0 };
                let d = if row + 1 < n { m(i + n) } else { 0.0 };
                blur_wh[i] = m(i) / (2.0 + l + r);
                blur_wv[i] = m(i) / (2.0 + u + d);
            }
        }
        let tiles_x = n.div_ceil(TILE);
        let mut tiles = Vec::with_capacity(tiles_x * tiles_x);
        for ty in 0..tiles_x {
            for tx in 0..tiles_x {
                let pix = || {
                    (ty * TILE..((ty + 1) * TILE).min(n)).flat_map(move |r| {
                        (tx * TILE..((tx + 1) * TILE).min(n)).map(move |c| r * n + c)
                    })
                };
                let sum: Vec3 = pix().map(|i| rays[i]).sum();
                let used = pix().any(|i| rays[i] != Vec3::ZERO);
                let axis = sum.try_normalize().unwrap_or(Vec3::Z);
                let mut half = 0.0f32;
                for i in pix() {
                    if rays[i] != Vec3::ZERO {
                        half = half.max(axis.dot(rays[i]).clamp(-1.0, 1.0).acos());
                    }
                }
                // A margin for the rounding of the acos and of the per-frame cones.
                let half_angle = half + 1e-3;
                tiles.push(TileCone {
                    axis,
                    half_angle,
                    cos_half: half_angle.cos(),
                    sin_half: half_angle.sin(),
                    used,
                });
            }
        }
        let num_tiles = tiles.len();
        Renderer {
            calib: *calib,
            crop,
            side: n,
            tiles_x,
            rays,
            inside,
            r2,
            blur_wh,
            blur_wv,
            vig: vec![0.0; n * n],
            vig_for: (f32::NAN, f32::NAN),
            tiles,
            masks: vec![0; num_tiles],
            prims: [EMPTY_PRIM; MAX_PRIMS],
            lin: vec![0.0; n * n],
            tmp: vec![0.0; n * n],
            acc: vec![0.0; n * n],
            gamma_lut: vec![0; LUT_SIZE],
            lut_gamma: f32::NAN,
            last_pose: (Mat3::IDENTITY, Vec3::ZERO),
            cull: true,
            mesh: None,
        }
    }

    /// Draws the body as the skinned MakeHuman mesh ([`super::mesh`]) instead of capsules and
    /// ellipsoids; the head stays the camera-fixed ellipsoid. The labels then come from the
    /// mesh's depth buffer: a joint is hidden by the body when a triangle of a part that is not
    /// its own ([`OWN_PARTS`]) lies in front of it at its pixel by more than its limb's radius.
    pub fn with_mesh(mut self, mesh: Arc<BodyMesh>) -> Renderer {
        let frame = mesh.frame(self.side);
        self.mesh = Some((mesh, frame));
        self
    }

    /// The primitives the rays are cast against (bit `k` for primitive `k`): all, or with the
    /// mesh all but the body parts it replaces.
    fn cast_prims(&self) -> u32 {
        if self.mesh.is_some() {
            !MESH_REPLACES
        } else {
            u32::MAX
        }
    }

    /// Whether the body is the skinned mesh.
    pub fn has_mesh(&self) -> bool {
        self.mesh.is_some()
    }

    /// Turns tile culling on (the default) or off. Off, every pixel tests every primitive: the
    /// reference that tests compare the culled renderer with (the images must be identical).
    pub fn with_culling(mut self, on: bool) -> Renderer {
        self.cull = on;
        self
    }

    /// Crop side, pixels.
    pub fn side(&self) -> u32 {
        self.side as u32
    }

    /// The crop geometry.
    pub fn crop_map(&self) -> &CropMap {
        &self.crop
    }

    /// The calibration.
    pub fn calibration(&self) -> &Calibration {
        &self.calib
    }

    /// The unit ray (camera frame) of crop pixel `(col, row)`; `None` outside the image circle
    /// or the crop.
    pub fn ray(&self, col: usize, row: usize) -> Option<Vec3> {
        (col < self.side && row < self.side)
            .then(|| self.rays[row * self.side + col])
            .filter(|r| *r != Vec3::ZERO)
    }

    /// Renders frame `frame_index` of a clip: the GREY8 crop into `grey` (`S * S` bytes,
    /// row-major) and the labels. `joints_world` are the 15 joints (world, z up, metres),
    /// `t_world_cam` the nominal camera (the scene's mount offset is applied on top).
    pub fn render(
        &mut self,
        scene: &Scene,
        joints_world: &[[f32; 3]; NUM_JOINTS],
        t_world_cam: &RigidPose,
        frame_index: u64,
        grey: &mut [u8],
    ) -> Result<FrameLabels, RenderError> {
        self.render_aux(
            scene,
            joints_world,
            t_world_cam,
            frame_index,
            grey,
            Aux::default(),
        )
    }

    /// [`Self::render`] with the optional id and depth buffers.
    pub fn render_aux(
        &mut self,
        scene: &Scene,
        joints_world: &[[f32; 3]; NUM_JOINTS],
        t_world_cam: &RigidPose,
        frame_index: u64,
        grey: &mut [u8],
        mut aux: Aux<'_>,
    ) -> Result<FrameLabels, RenderError> {
        let n2 = self.side * self.side;
        check_len("grey", n2, grey.len())?;
        if let Some(b) = aux.ids.as_deref() {
            check_len("ids", n2, b.len())?;
        }
        if let Some(b) = aux.depth_m.as_deref() {
            check_len("depth", n2, b.len())?;
        }
        let n = self.side;
        let (joints_cam, (r_wc, r_cw, cam_w)) =
            self.place(scene, joints_world, t_world_cam, 0..n)?;
        self.shade(
            scene,
            (r_wc, r_cw, cam_w),
            &mut aux,
            scene.sensor.gain,
            (0..n).step_by(1),
        );
        if scene.sensor.blur {
            self.soften(Buffer::Lin);
        }
        self.finish(scene, frame_index, 1.0, grey);
        Ok(self.labels(&joints_cam))
    }

    /// Renders frame `frame_index` through a camera module ([`super::module`]): auto-exposure,
    /// gain-dependent noise, motion blur over the exposure, a rolling shutter and blur towards
    /// the edge of the circle, on top of `scene`'s sensor (whose gain the auto-exposure
    /// replaces). `pose_at(dt)` gives the joints (world) and the nominal camera `dt` seconds
    /// after the frame's time, the middle of the exposure of the crop's middle row; the labels
    /// are those of `pose_at(0.0)`, as [`Self::render`] gives them.
    pub fn render_module(
        &mut self,
        scene: &Scene,
        module: &Module,
        pose_at: &mut dyn FnMut(f32) -> ([[f32; 3]; NUM_JOINTS], RigidPose),
        frame_index: u64,
        grey: &mut [u8],
    ) -> Result<(FrameLabels, Exposure), RenderError> {
        let n = self.side;
        check_len("grey", n * n, grey.len())?;
        let mut no_aux = Aux::default();
        // Metering: every 4th row at the frame's time, at gain 1, through the vignetting.
        let (j0, c0) = pose_at(0.0);
        let (joints_cam, frame) = self.place(scene, &j0, &c0, 0..n)?;
        // The labels, while the frame's own pose is placed.
        let labels = self.labels(&joints_cam);
        self.shade(scene, frame, &mut no_aux, 1.0, (0..n).step_by(4));
        self.update_vignetting(&scene.sensor);
        let (mut sum, mut count) = (0.0f64, 0usize);
        for row in (0..n).step_by(4) {
            for i in row * n..(row + 1) * n {
                if self.inside[i] != 0 {
                    sum += (self.lin[i] * self.vig[i]) as f64;
                    count += 1;
                }
            }
        }
        let exposure = module.expose((sum / count.max(1) as f64) as f32);
        // The sub-exposures, each band of rows at its own time.
        let subframes = Module::subframes(exposure.exposure_s);
        let bands = module.bands();
        self.acc.iter_mut().for_each(|v| *v = 0.0);
        for k in 0..subframes {
            for b in 0..bands {
                let (j, c) = pose_at(module.time_of(exposure.exposure_s, subframes, k, b));
                let rows = (b * n / bands)..((b + 1) * n / bands);
                let (_, frame) = self.place(scene, &j, &c, rows.clone())?;
                self.shade(scene, frame, &mut no_aux, 1.0, rows.clone().step_by(1));
                for i in rows.start * n..rows.end * n {
                    self.acc[i] += self.lin[i];
                }
            }
        }
        let scale = exposure.signal_scale / subframes as f32;
        for (l, a) in self.lin.iter_mut().zip(&self.acc) {
            *l = a * scale;
        }
        if scene.sensor.blur {
            self.soften(Buffer::Lin);
        }
        if module.edge_blur > 0.0 {
            // The 5-tap binomial (two 3-tap passes) of the image, mixed in by edge_blur r^4.
            self.acc.copy_from_slice(&self.lin);
            self.soften(Buffer::Acc);
            self.soften(Buffer::Acc);
            for ((l, a), &r2) in self.lin.iter_mut().zip(&self.acc).zip(&self.r2) {
                let w = (module.edge_blur * r2 * r2).min(1.0);
                *l += (a - *l) * w;
            }
        }
        self.finish(scene, frame_index, exposure.gain, grey);
        Ok((labels, exposure))
    }

    /// One pass of the 3-tap blur over the linear image or the module's accumulator.
    fn soften(&mut self, which: Buffer) {
        let buf = match which {
            Buffer::Lin => &mut self.lin,
            Buffer::Acc => &mut self.acc,
        };
        blur3(buf, &mut self.tmp, self.side, &self.blur_wh, &self.blur_wv);
    }

    /// Checks a pose and places the body, the mesh and the masks of the tiles of crop rows
    /// `rows` for it: the joints in the rendered camera's frame, and `(R_world_cam,
    /// R_cam_world, camera centre)`.
    fn place(
        &mut self,
        scene: &Scene,
        joints_world: &[[f32; 3]; NUM_JOINTS],
        t_world_cam: &RigidPose,
        rows: Range<usize>,
    ) -> Result<([Vec3; NUM_JOINTS], CamFrame), RenderError> {
        for (j, p) in joints_world.iter().enumerate() {
            if !p.iter().all(|x| x.is_finite()) {
                return Err(RenderError::NotFinite {
                    what: Joint::ALL[j].name(),
                });
            }
        }
        if !(t_world_cam.rotation.is_finite() && t_world_cam.translation.is_finite()) {
            return Err(RenderError::NotFinite {
                what: "T_world_cam",
            });
        }
        let q_wc = (t_world_cam.rotation.as_quat() * scene.mount).normalize();
        let r_wc = Mat3::from_quat(q_wc);
        let r_cw = r_wc.transpose();
        let cam_w = t_world_cam.translation.as_vec3();
        let joints_cam: [Vec3; NUM_JOINTS] = joints_world.map(|p| r_cw * (Vec3::from(p) - cam_w));
        self.last_pose = (r_wc, cam_w);
        self.build_prims(scene, &joints_cam);
        if let Some((mesh, frame)) = self.mesh.as_mut() {
            mesh.pose(&joints_cam, neck_top(scene), &scene.subject, frame);
            let (calib, crop) = (&self.calib, &self.crop);
            mesh.raster(frame, self.side, |p| {
                calib.project(p).map(|px| crop.to_crop(px))
            });
        }
        self.bin_tiles(r_cw, cam_w, scene, rows);
        Ok((joints_cam, (r_wc, r_cw, cam_w)))
    }

    fn build_prims(&mut self, scene: &Scene, j: &[Vec3; NUM_JOINTS]) {
        let s: &Subject = &scene.subject;
        let jp = |k: Joint| j[k as usize];
        let skin = s.skin;
        let fore = if s.long_sleeves { s.top } else { skin };
        let shin = if s.trousers { s.bottom } else { skin };
        let rs = jp(Joint::RShoulder);
        let ls = jp(Joint::LShoulder);
        let rh = jp(Joint::RHip);
        let lh = jp(Joint::LHip);
        let sc = (rs + ls) * 0.5;
        let hc = (rh + lh) * 0.5;
        // Torso frame: up from the hip centre to the shoulder centre, right along the
        // shoulders (orthogonalised), forward their cross product.
        let up = (sc - hc).try_normalize().unwrap_or(-Vec3::Z);
        let right0 = (rs - ls).try_normalize().unwrap_or(Vec3::X);
        let right = (right0 - up * right0.dot(up))
            .try_normalize()
            .unwrap_or_else(|| up.any_orthonormal_vector());
        let fwd = right.cross(up);
        let torso_len = (sc - hc).length();
        // The head is fixed to the nominal camera: in the rendered (mounted) camera it is turned
        // by the inverse mount rotation.
        let mount_inv = Mat3::from_quat(scene.mount.inverse());
        let head_c = mount_inv * s.head_centre_cam;
        let head_m = Mat3::from_diagonal(s.head_semi_axes.recip()) * Mat3::from_quat(scene.mount);
        let neck_top = neck_top(scene);
        let hand = |w: Vec3, e: Vec3| w + (w - e).try_normalize().unwrap_or(up * -1.0) * s.hand_len;
        let p = &mut self.prims;
        p[Part::Head as usize] = ellipsoid_m(head_m, head_c, Vec3::Y, Vec3::X, skin, Part::Head);
        p[Part::Neck as usize] = capsule(jp(Joint::Neck), neck_top, s.neck_r, skin, Part::Neck);
        p[Part::Chest as usize] = ellipsoid(
            sc + (hc - sc) * 0.27,
            [right, fwd, up],
            Vec3::new(
                (0.5 * (rs - ls).length() * s.chest_width_factor).max(0.08),
                s.torso_half_depth,
                0.38 * torso_len + 0.03,
            ),
            s.top,
            Part::Chest,
        );
        p[Part::Pelvis as usize] = ellipsoid(
            hc + (sc - hc) * 0.08,
            [right, fwd, up],
            Vec3::new(
                s.pelvis_half_width.max(0.5 * (rh - lh).length() + 0.05),
                s.torso_half_depth,
                0.13,
            ),
            s.bottom,
            Part::Pelvis,
        );
        p[Part::Shoulders as usize] = capsule(rs, ls, s.upper_arm_r * 1.15, s.top, Part::Shoulders);
        // Flanks: pulled in towards the spine by their radius, so that their outer surface
        // runs through the shoulder and hip joints and the hanging arms stay outside them.
        let rf = s.upper_arm_r * 1.3;
        let inward = |p: Vec3, c: Vec3| p + (c - p).clamp_length_max(rf);
        p[Part::RFlank as usize] = capsule(inward(rs, sc), inward(rh, hc), rf, s.top, Part::RFlank);
        p[Part::LFlank as usize] = capsule(inward(ls, sc), inward(lh, hc), rf, s.top, Part::LFlank);
        let limbs = [
            (
                Part::RUpperArm,
                Joint::RShoulder,
                Joint::RElbow,
                s.upper_arm_r,
                s.top,
            ),
            (
                Part::RForearm,
                Joint::RElbow,
                Joint::RWrist,
                s.forearm_r,
                fore,
            ),
            (
                Part::LUpperArm,
                Joint::LShoulder,
                Joint::LElbow,
                s.upper_arm_r,
                s.top,
            ),
            (
                Part::LForearm,
                Joint::LElbow,
                Joint::LWrist,
                s.forearm_r,
                fore,
            ),
            (Part::RThigh, Joint::RHip, Joint::RKnee, s.thigh_r, s.bottom),
            (Part::RShin, Joint::RKnee, Joint::RAnkle, s.shin_r, shin),
            (Part::RFoot, Joint::RAnkle, Joint::RToe, s.foot_r, s.shoes),
            (Part::LThigh, Joint::LHip, Joint::LKnee, s.thigh_r, s.bottom),
            (Part::LShin, Joint::LKnee, Joint::LAnkle, s.shin_r, shin),
            (Part::LFoot, Joint::LAnkle, Joint::LToe, s.foot_r, s.shoes),
        ];
        // Thighs and upper arms end short of the knee and elbow by the difference of the radii,
        // so the joint is as thick as the thinner limb below it (uniform capsules would give a
        // knee as fat as the thigh, hiding the foot from above).
        let below = |part: Part| match part {
            Part::RThigh | Part::LThigh => s.shin_r,
            Part::RUpperArm | Part::LUpperArm => s.forearm_r,
            _ => f32::INFINITY,
        };
        for (part, a, b, r, m) in limbs {
            let (pa, pb) = (jp(a), jp(b));
            let short = (r - below(part)).max(0.0);
            let pb = pb - (pb - pa).clamp_length_max(short);
            p[part as usize] = capsule(pa, pb, r, m, part);
        }
        let rw = jp(Joint::RWrist);
        let lw = jp(Joint::LWrist);
        p[Part::RHand as usize] =
            capsule(rw, hand(rw, jp(Joint::RElbow)), s.hand_r, skin, Part::RHand);
        p[Part::LHand as usize] =
            capsule(lw, hand(lw, jp(Joint::LElbow)), s.hand_r, skin, Part::LHand);
        let room = &scene.room;
        for k in 0..MAX_BOXES {
            p[NUM_PARTS + k] = if k < room.num_boxes {
                let b = room.boxes[k];
                Prim {
                    shape: Shape::WorldBox {
                        min: b.min,
                        max: b.max,
                    },
                    material: Material::plain(b.albedo),
                    id: ID_ROOM,
                }
            } else {
                EMPTY_PRIM
            };
        }
    }

    /// Bounding spheres (camera frame) of primitive `k`; returns how many.
    fn spheres(
        &self,
        k: usize,
        r_cw: Mat3,
        cam_w: Vec3,
        out: &mut [(Vec3, f32); MAX_SPHERES],
    ) -> usize {
        match self.prims[k].shape {
            Shape::Capsule { a, ba, r, .. } => {
                let len = ba.length();
                let n = ((len / (2.0 * r)).ceil() as usize).clamp(1, MAX_SPHERES);
                let seg = len / n as f32;
                for (i, o) in out.iter_mut().enumerate().take(n) {
                    *o = (a + ba * ((i as f32 + 0.5) / n as f32), 0.5 * seg + r);
                }
                n
            }
            Shape::Ellipsoid { m, c, .. } => {
                // The largest semi-axis is 1 / the smallest row norm of M.
                let mt = m.transpose();
                let smin = mt
                    .x_axis
                    .length()
                    .min(mt.y_axis.length())
                    .min(mt.z_axis.length());
                out[0] = (c, 1.0 / smin);
                1
            }
            Shape::WorldBox { min, max } => {
                if min == max {
                    return 0;
                }
                let c = r_cw * ((min + max) * 0.5 - cam_w);
                out[0] = (c, 0.5 * (max - min).length());
                1
            }
        }
    }

    /// The tile masks of the tiles that hold crop rows `rows` (the others are left as they
    /// are: only those rows are shaded next).
    fn bin_tiles(&mut self, r_cw: Mat3, cam_w: Vec3, scene: &Scene, rows: Range<usize>) {
        let tiles = (rows.start / TILE) * self.tiles_x
            ..(rows.end.div_ceil(TILE) * self.tiles_x).min(self.tiles.len());
        self.masks[tiles.clone()].iter_mut().for_each(|m| *m = 0);
        let nprims = NUM_PARTS + scene.room.num_boxes;
        let cast = self.cast_prims();
        if !self.cull {
            let all = ((1u64 << nprims) - 1) as u32 & cast;
            for (m, t) in self.masks[tiles.clone()]
                .iter_mut()
                .zip(&self.tiles[tiles.clone()])
            {
                *m = if t.used { all } else { 0 };
            }
            return;
        }
        let mut sph = [(Vec3::ZERO, 0.0f32); MAX_SPHERES];
        for k in (0..nprims).filter(|&k| cast & (1 << k) != 0) {
            let ns = self.spheres(k, r_cw, cam_w, &mut sph);
            let (masks, cones) = (&mut self.masks[tiles.clone()], &self.tiles[tiles.clone()]);
            for &(c, rad) in &sph[..ns] {
                let d = c.length();
                if d <= rad * 1.0001 + NEAR_M {
                    // The camera is inside the bound: every tile.
                    for (m, t) in masks.iter_mut().zip(cones) {
                        if t.used {
                            *m |= 1 << k;
                        }
                    }
                    continue;
                }
                let dir = c / d;
                let beta = (rad / d).asin();
                let (sb, cb) = beta.sin_cos();
                for (m, t) in masks.iter_mut().zip(cones) {
                    if !t.used {
                        continue;
                    }
                    let hit = t.half_angle + beta >= core::f32::consts::PI
                        || t.axis.dot(dir) >= t.cos_half * cb - t.sin_half * sb;
                    if hit {
                        *m |= 1 << k;
                    }
                }
            }
        }
    }

    /// Shades `rows` into the linear buffer, times `gain`.
    fn shade(
        &mut self,
        scene: &Scene,
        (r_wc, r_cw, cam_w): CamFrame,
        aux: &mut Aux<'_>,
        gain: f32,
        rows: core::iter::StepBy<core::ops::Range<usize>>,
    ) {
        let room = &scene.room;
        let key_c = r_cw * room.key_dir;
        let fill_c = r_cw * room.fill_dir;
        let down_c = r_cw * -Vec3::Z;
        let light = |n: Vec3, kd: Vec3, fd: Vec3, dd: Vec3| {
            room.ambient
                + room.key * n.dot(kd).max(0.0)
                + room.fill * n.dot(fd).max(0.0)
                + room.bounce * n.dot(dd).max(0.0)
        };
        let n = self.side;
        for row in rows {
            let trow = (row / TILE) * self.tiles_x;
            for col in 0..n {
                let i = row * n + col;
                if self.inside[i] == 0 {
                    self.lin[i] = 0.0;
                    if let Some(ids) = aux.ids.as_deref_mut() {
                        ids[i] = ID_OUTSIDE;
                    }
                    if let Some(dep) = aux.depth_m.as_deref_mut() {
                        dep[i] = 0.0;
                    }
                    continue;
                }
                let d = self.rays[i];
                let dw = r_wc * d;
                let inv = dw.recip();
                // The room's exit: the camera is inside the room box.
                let tx = (if dw.x > 0.0 { room.max.x } else { room.min.x } - cam_w.x) * inv.x;
                let ty = (if dw.y > 0.0 { room.max.y } else { room.min.y } - cam_w.y) * inv.y;
                let tz = (if dw.z > 0.0 { room.max.z } else { room.min.z } - cam_w.z) * inv.z;
                let mut best_t = tx.min(ty).min(tz);
                let mut best: usize = usize::MAX;
                let mut m = self.masks[trow + col / TILE];
                while m != 0 {
                    let k = m.trailing_zeros() as usize;
                    m &= m - 1;
                    let t = intersect(&self.prims[k].shape, d, cam_w, dw, inv);
                    if t < best_t {
                        best_t = t;
                        best = k;
                    }
                }
                let mesh_hit =
                    self.mesh
                        .as_ref()
                        .filter(|(_, f)| f.zbuf[i] < best_t)
                        .map(|(mesh, f)| {
                            let k = f.tri[i] as usize;
                            let [a, b, c] = mesh.tri(k).map(|v| v as usize);
                            let [w1, w2] = f.bary[i];
                            let w0 = 1.0 - w1 - w2;
                            let nrm =
                                (f.nrm[a] * w0 + f.nrm[b] * w1 + f.nrm[c] * w2).normalize_or(-d);
                            let (pa, pb, pc) = (mesh.pattern(a), mesh.pattern(b), mesh.pattern(c));
                            let s = pa[0] * w0 + pb[0] * w1 + pc[0] * w2;
                            let q = pa[1] * w0 + pb[1] * w1 + pc[1] * w2;
                            let part = mesh.tri_part(k);
                            let albedo = pattern_albedo(&self.prims[part as usize].material, s, q);
                            (
                                albedo * light(nrm, key_c, fill_c, down_c),
                                part.id(),
                                f.zbuf[i],
                            )
                        });
                let (radiance, id) = if let Some((rad, id, t)) = mesh_hit {
                    best_t = t;
                    (rad, id)
                } else if best == usize::MAX {
                    // Room surface.
                    let p = cam_w + dw * best_t;
                    let (nrm, albedo) = if best_t == tz {
                        if dw.z < 0.0 {
                            (Vec3::Z, floor_albedo(scene, p))
                        } else {
                            (-Vec3::Z, room.ceiling_albedo)
                        }
                    } else if best_t == tx {
                        let w = if dw.x > 0.0 { 1 } else { 0 };
                        (
                            Vec3::new(-dw.x.signum(), 0.0, 0.0),
                            wall_albedo(scene, w, p.y),
                        )
                    } else {
                        let w = if dw.y > 0.0 { 3 } else { 2 };
                        (
                            Vec3::new(0.0, -dw.y.signum(), 0.0),
                            wall_albedo(scene, w, p.x),
                        )
                    };
                    (
                        albedo * light(nrm, room.key_dir, room.fill_dir, -Vec3::Z),
                        ID_ROOM,
                    )
                } else {
                    let prim = &self.prims[best];
                    match prim.shape {
                        Shape::WorldBox { min, max } => {
                            let p = cam_w + dw * best_t;
                            let nrm = box_normal(p, min, max);
                            (
                                prim.material.albedo
                                    * light(nrm, room.key_dir, room.fill_dir, -Vec3::Z),
                                ID_ROOM,
                            )
                        }
                        _ => {
                            let p = d * best_t;
                            let (nrm, s, q) = surface(&prim.shape, p);
                            let albedo = pattern_albedo(&prim.material, s, q);
                            (albedo * light(nrm, key_c, fill_c, down_c), prim.id)
                        }
                    }
                };
                self.lin[i] = radiance * gain;
                if let Some(ids) = aux.ids.as_deref_mut() {
                    ids[i] = id;
                }
                if let Some(dep) = aux.depth_m.as_deref_mut() {
                    dep[i] = best_t;
                }
            }
        }
    }

    /// The vignetting factors of `sensor` (kept while the sensor's stay the same).
    fn update_vignetting(&mut self, sensor: &Sensor) {
        if self.vig_for != (sensor.vignetting, sensor.rim) {
            let rim = sensor.rim.max(1e-6);
            for (v, &r2) in self.vig.iter_mut().zip(&self.r2) {
                let edge = ((1.0 - r2.sqrt()) / rim).clamp(0.0, 1.0);
                *v = (1.0 - sensor.vignetting * r2 * r2) * (edge * (2.0 - edge));
            }
            self.vig_for = (sensor.vignetting, sensor.rim);
        }
    }

    /// Vignetting, noise (read noise partly before the analogue gain `gain`, shot noise on the
    /// collected signal: variance `read² (1 - p + p gain²) + gain shot v`, p =
    /// [`PRE_GAIN_READ`]) and quantisation into `grey`.
    fn finish(&mut self, scene: &Scene, frame_index: u64, gain: f32, grey: &mut [u8]) {
        let sensor = &scene.sensor;
        let n = self.side;
        self.update_vignetting(sensor);
        if self.lut_gamma != sensor.gamma {
            let g = 1.0 / sensor.gamma;
            for (k, v) in self.gamma_lut.iter_mut().enumerate() {
                let x = k as f32 / (LUT_SIZE - 1) as f32;
                *v = (255.0 * x.powf(g) + 0.5).min(255.0) as u8;
            }
            self.lut_gamma = sensor.gamma;
        }
        let noisy = sensor.read_noise > 0.0 || sensor.shot_noise > 0.0;
        let mut r = rng(scene.seed, scene.clip_id, frame_index, Stream::PixelNoise);
        // The basic sensor's read noise is its total at gain 1; PRE_GAIN_READ of its variance is
        // the pixel's own, which the analogue gain amplifies, the rest comes after the gain.
        let read2 = sensor.read_noise * sensor.read_noise;
        let read2 = if gain == 1.0 {
            read2
        } else {
            read2 * (1.0 - PRE_GAIN_READ + PRE_GAIN_READ * gain * gain)
        };
        let shot = sensor.shot_noise * gain;
        for row in 0..n {
            if noisy {
                r.set_stream(row as u64);
                r.set_word_pos(0);
            }
            for col in 0..n {
                let i = row * n + col;
                if self.inside[i] == 0 {
                    grey[i] = 0;
                    continue;
                }
                let mut v = self.lin[i] * self.vig[i];
                if noisy {
                    let z: f32 = r.sample(StandardNormal);
                    v += z * (read2 + shot * v.max(0.0)).sqrt();
                }
                let k = (v.clamp(0.0, 1.0) * (LUT_SIZE - 1) as f32 + 0.5) as usize;
                grey[i] = self.gamma_lut[k];
            }
        }
    }

    fn labels(&self, joints_cam: &[Vec3; NUM_JOINTS]) -> FrameLabels {
        let mut out = FrameLabels {
            joints_px: [[f32::NAN; 2]; NUM_JOINTS],
            visibility: [Visibility::OutsideImage; NUM_JOINTS],
            depth_m: [0.0; NUM_JOINTS],
            joints_cam: joints_cam.map(|p| p.to_array()),
        };
        for (j, &p) in joints_cam.iter().enumerate() {
            let d = p.length();
            out.depth_m[j] = d;
            let Some(px) = self.calib.project(p) else {
                continue;
            };
            out.joints_px[j] = self.crop.to_crop(px).to_array();
            if !self.calib.is_inside_image_circle(px) || d <= NEAR_M {
                continue;
            }
            let dir = p / d;
            let limit = d - self.own_radius(j);
            let mut vis = Visibility::Visible;
            if let Some((mesh, f)) = &self.mesh {
                let [u, v] = out.joints_px[j];
                let (col, row) = (u.round(), v.round());
                let n = self.side as f32;
                if (0.0..n).contains(&col) && (0.0..n).contains(&row) {
                    let i = row as usize * self.side + col as usize;
                    let part = mesh.tri_part(f.tri[i] as usize);
                    if f.zbuf[i] < limit && OWN_PARTS[j] & part.bit() == 0 {
                        vis = Visibility::OccludedByBody;
                    }
                }
            }
            let cast = self.cast_prims();
            for k in 0..NUM_PARTS {
                if vis != Visibility::Visible {
                    break;
                }
                if OWN_PARTS[j] & (1 << k) != 0 || cast & (1 << k) == 0 {
                    continue;
                }
                if intersect(
                    &self.prims[k].shape,
                    dir,
                    Vec3::ZERO,
                    Vec3::ZERO,
                    Vec3::ZERO,
                ) < limit
                {
                    vis = Visibility::OccludedByBody;
                    break;
                }
            }
            if vis == Visibility::Visible && self.box_in_front(dir, d) {
                vis = Visibility::OccludedByScene;
            }
            out.visibility[j] = vis;
        }
        out
    }

    fn box_in_front(&self, dir_cam: Vec3, d: f32) -> bool {
        let (r_wc, cam_w) = self.last_pose;
        let dw = r_wc * dir_cam;
        let inv = dw.recip();
        self.prims[NUM_PARTS..]
            .iter()
            .any(|p| intersect(&p.shape, dir_cam, cam_w, dw, inv) < d)
    }

    /// The radius of joint `j`'s own limb (see [`OWN_PARTS`]).
    fn own_radius(&self, j: usize) -> f32 {
        let part = match Joint::ALL[j] {
            Joint::Neck => Part::Neck,
            Joint::RShoulder | Joint::RElbow => Part::RUpperArm,
            Joint::LShoulder | Joint::LElbow => Part::LUpperArm,
            Joint::RWrist => Part::RForearm,
            Joint::LWrist => Part::LForearm,
            Joint::RHip | Joint::RKnee => Part::RThigh,
            Joint::LHip | Joint::LKnee => Part::LThigh,
            Joint::RAnkle => Part::RShin,
            Joint::LAnkle => Part::LShin,
            Joint::RToe => Part::RFoot,
            Joint::LToe => Part::LFoot,
        };
        match self.prims[part as usize].shape {
            Shape::Capsule { r, .. } => r,
            _ => 0.0,
        }
    }
}

/// The top of the neck, below the camera-fixed head, in the rendered (mounted) camera's frame.
fn neck_top(scene: &Scene) -> Vec3 {
    Mat3::from_quat(scene.mount.inverse())
        * (scene.subject.head_centre_cam + Vec3::new(0.0, 0.03, 0.04))
}

fn check_len(buffer: &'static str, expected: usize, got: usize) -> Result<(), RenderError> {
    if expected == got {
        Ok(())
    } else {
        Err(RenderError::BufferSize {
            buffer,
            expected,
            got,
        })
    }
}

fn capsule(a: Vec3, b: Vec3, r: f32, material: Material, part: Part) -> Prim {
    let ba = b - a;
    let baba = ba.dot(ba);
    let baoa = -ba.dot(a);
    let axis = ba.try_normalize().unwrap_or(Vec3::Z);
    Prim {
        shape: Shape::Capsule {
            a,
            b,
            ba,
            baba,
            baoa,
            k0: baba * a.dot(a) - baoa * baoa - r * r * baba,
            ca: a.dot(a) - r * r,
            cb: b.dot(b) - r * r,
            r,
            axis,
            perp: axis.any_orthonormal_vector(),
        },
        material,
        id: part.id(),
    }
}

/// An ellipsoid with centre `c`, unit axes `axes` (rows) and semi-axes `semi`.
fn ellipsoid(c: Vec3, axes: [Vec3; 3], semi: Vec3, material: Material, part: Part) -> Prim {
    let rot = Mat3::from_cols(axes[0], axes[1], axes[2]).transpose();
    let m = Mat3::from_diagonal(semi.recip()) * rot;
    ellipsoid_m(m, c, axes[2], axes[0], material, part)
}

fn ellipsoid_m(m: Mat3, c: Vec3, axis: Vec3, perp: Vec3, material: Material, part: Part) -> Prim {
    let o = m * -c;
    Prim {
        shape: Shape::Ellipsoid {
            m,
            c,
            o,
            oo1: o.dot(o) - 1.0,
            axis,
            perp,
        },
        material,
        id: part.id(),
    }
}

/// Distance along the unit ray `d` (camera frame, from the camera centre) to the first surface
/// of `shape` beyond [`NEAR_M`], or infinity. World boxes use the world ray (`cam_w`, `dw`,
/// `inv` = 1 / `dw`).
#[inline(always)]
fn intersect(shape: &Shape, d: Vec3, cam_w: Vec3, dw: Vec3, inv: Vec3) -> f32 {
    match *shape {
        Shape::Capsule {
            a,
            b,
            ba,
            baba,
            baoa,
            k0,
            ca,
            cb,
            ..
        } => {
            let bard = ba.dot(d);
            let rdoa = -d.dot(a);
            let k2 = baba - bard * bard;
            let k1 = baba * rdoa - baoa * bard;
            let h = k1 * k1 - k2 * k0;
            if h < 0.0 {
                return f32::INFINITY;
            }
            if k2 > 1e-12 {
                let t = (-k1 - h.sqrt()) / k2;
                let y = baoa + t * bard;
                if y > 0.0 && y < baba {
                    return if t > NEAR_M { t } else { f32::INFINITY };
                }
                // An end sphere.
                let (bb, cc) = if y <= 0.0 {
                    (rdoa, ca)
                } else {
                    (-d.dot(b), cb)
                };
                let hs = bb * bb - cc;
                if hs > 0.0 {
                    let t = -bb - hs.sqrt();
                    if t > NEAR_M {
                        return t;
                    }
                }
                f32::INFINITY
            } else {
                // Ray along the axis: the nearer end sphere.
                let t = [(rdoa, ca), (-d.dot(b), cb)]
                    .iter()
                    .map(|&(bb, cc)| {
                        let hs = bb * bb - cc;
                        if hs > 0.0 {
                            -bb - hs.sqrt()
                        } else {
                            f32::INFINITY
                        }
                    })
                    .fold(f32::INFINITY, f32::min);
                if t > NEAR_M { t } else { f32::INFINITY }
            }
        }
        Shape::Ellipsoid { m, o, oo1, .. } => {
            let dd = m * d;
            let a = dd.dot(dd);
            let b = o.dot(dd);
            let h = b * b - a * oo1;
            if h < 0.0 {
                return f32::INFINITY;
            }
            let t = (-b - h.sqrt()) / a;
            if t > NEAR_M { t } else { f32::INFINITY }
        }
        Shape::WorldBox { min, max } => {
            if dw == Vec3::ZERO {
                return f32::INFINITY;
            }
            let t1 = (min - cam_w) * inv;
            let t2 = (max - cam_w) * inv;
            let tmin = t1.min(t2).max_element();
            let tmax = t1.max(t2).min_element();
            if tmax >= tmin && tmin > NEAR_M {
                tmin
            } else {
                f32::INFINITY
            }
        }
    }
}

/// Normal and the pattern's (axial, transverse) coordinates at the surface point `p`.
#[inline(always)]
fn surface(shape: &Shape, p: Vec3) -> (Vec3, f32, f32) {
    match *shape {
        Shape::Capsule {
            a,
            ba,
            baba,
            r,
            axis,
            perp,
            ..
        } => {
            let pa = p - a;
            let h = (pa.dot(ba) / baba.max(1e-12)).clamp(0.0, 1.0);
            let n = (pa - ba * h) / r;
            (n, pa.dot(axis), pa.dot(perp))
        }
        Shape::Ellipsoid {
            m, c, axis, perp, ..
        } => {
            let q = m * (p - c);
            let n = (m.transpose() * q).normalize_or_zero();
            let pc = p - c;
            (n, pc.dot(axis), pc.dot(perp))
        }
        Shape::WorldBox { .. } => (Vec3::Z, 0.0, 0.0),
    }
}

fn box_normal(p: Vec3, min: Vec3, max: Vec3) -> Vec3 {
    let dmin = (p - min).abs();
    let dmax = (max - p).abs();
    let cand = [
        (dmin.x, -Vec3::X),
        (dmax.x, Vec3::X),
        (dmin.y, -Vec3::Y),
        (dmax.y, Vec3::Y),
        (dmin.z, -Vec3::Z),
        (dmax.z, Vec3::Z),
    ];
    cand.iter()
        .fold((f32::INFINITY, Vec3::Z), |acc, &(e, n)| {
            if e < acc.0 { (e, n) } else { acc }
        })
        .1
}

/// A triangle wave in `[0, 1]` with period 1.
#[inline(always)]
fn tri(x: f32) -> f32 {
    let f = x - x.floor();
    (2.0 * f - 1.0).abs()
}

/// A hash of an integer cell to `[0, 1)`.
#[inline(always)]
fn hash2(x: i32, y: i32, salt: u32) -> f32 {
    let mut h = (x as u32).wrapping_mul(0x8da6_b343) ^ (y as u32).wrapping_mul(0xd816_3841) ^ salt;
    h ^= h >> 15;
    h = h.wrapping_mul(0x2c1b_3c6d);
    h ^= h >> 12;
    h = h.wrapping_mul(0x297a_2d39);
    h ^= h >> 15;
    (h >> 8) as f32 * (1.0 / 16_777_216.0)
}

#[inline(always)]
fn pattern_albedo(m: &Material, s: f32, q: f32) -> f32 {
    match m.pattern {
        Pattern::Plain => m.albedo,
        Pattern::Stripes => {
            if tri(s / m.period_m) > 0.5 {
                m.albedo * (1.0 - m.contrast)
            } else {
                m.albedo
            }
        }
        Pattern::Checks => {
            let c = (s / m.period_m).floor() as i32 + (q / m.period_m).floor() as i32;
            if c & 1 == 0 {
                m.albedo * (1.0 - m.contrast)
            } else {
                m.albedo
            }
        }
    }
}

fn floor_albedo(scene: &Scene, p: Vec3) -> f32 {
    let room = &scene.room;
    let salt = scene.clip_id as u32 ^ (scene.seed as u32).rotate_left(16);
    let cell = room.floor_cell_m;
    let base = room.floor_albedo;
    match room.floor {
        FloorKind::Tiles => {
            let (u, v) = (p.x / cell, p.y / cell);
            let (fu, fv) = (u - u.floor(), v - v.floor());
            let grout = 0.04;
            if fu < grout || fv < grout {
                base * 0.45
            } else {
                base * (1.0 - room.floor_contrast * hash2(u.floor() as i32, v.floor() as i32, salt))
            }
        }
        FloorKind::Planks => {
            let w = cell * 0.3;
            let row = (p.y / w).floor();
            let along = p.x / (cell * 3.0) + 0.37 * row;
            let fv = p.y / w - row;
            let fa = along - along.floor();
            if fv < 0.05 || fa < 0.01 {
                base * 0.55
            } else {
                base * (1.0 - room.floor_contrast * hash2(along.floor() as i32, row as i32, salt))
            }
        }
        FloorKind::Speckle => {
            let c = 0.02;
            let h = hash2((p.x / c).floor() as i32, (p.y / c).floor() as i32, salt);
            let blot = hash2(
                (p.x / 0.7).floor() as i32,
                (p.y / 0.7).floor() as i32,
                !salt,
            );
            base * (1.0 - room.floor_contrast * (0.6 * h + 0.4 * blot))
        }
    }
}

fn wall_albedo(scene: &Scene, wall: usize, along: f32) -> f32 {
    let room = &scene.room;
    room.wall_albedo[wall] * (1.0 - room.wall_fold_contrast * tri(along / room.wall_fold_m))
}

/// `[1 2 1] / 4` in both directions over the pixels inside the circle; the outside pixels are 0
/// and the weights `wh`, `wv` (reciprocal sums, 0 outside) renormalise at the edge, so the
/// black outside does not bleed in.
fn blur3(lin: &mut [f32], tmp: &mut [f32], n: usize, wh: &[f32], wv: &[f32]) {
    for row in 0..n {
        let o = row * n;
        for col in 0..n {
            let i = o + col;
            let l = if col > 0 { lin[i - 1] } else { 0.0 };
            let r = if col + 1 < n { lin[i + 1] } else { 0.0 };
            tmp[i] = (2.0 * lin[i] + l + r) * wh[i];
        }
    }
    for row in 0..n {
        for col in 0..n {
            let i = row * n + col;
            let u = if row > 0 { tmp[i - n] } else { 0.0 };
            let d = if row + 1 < n { tmp[i + n] } else { 0.0 };
            lin[i] = (2.0 * tmp[i] + u + d) * wv[i];
        }
    }
}

/// A standing figure from camera-frame joints (e.g. [`crate::skeleton::MEAN3D_CAM`]): the
/// world's up is the direction from the ankles' midpoint to the neck, the floor lies at the
/// lowest foot joint, and the camera stands above the world origin. Returns
/// `(joints_world, T_world_cam)`.
pub fn standing_pose_from_cam(
    joints_cam: &[[f32; 3]; NUM_JOINTS],
) -> ([[f32; 3]; NUM_JOINTS], RigidPose) {
    let j = joints_cam.map(Vec3::from);
    let ankles = (j[Joint::RAnkle as usize] + j[Joint::LAnkle as usize]) * 0.5;
    let up = (j[Joint::Neck as usize] - ankles)
        .try_normalize()
        .unwrap_or(-Vec3::Z);
    let x = (Vec3::X - up * up.dot(Vec3::X))
        .try_normalize()
        .unwrap_or_else(|| up.any_orthonormal_vector());
    let y = up.cross(x);
    // Rows of R_world_cam: the world axes in camera coordinates.
    let r_wc = Mat3::from_cols(x, y, up).transpose();
    let lowest = crate::skeleton::FEET
        .iter()
        .map(|&k| up.dot(j[k]))
        .fold(f32::INFINITY, f32::min);
    let cam_w = Vec3::new(0.0, 0.0, -lowest);
    let joints_world = j.map(|p| (r_wc * p + cam_w).to_array());
    let pose = RigidPose {
        rotation: Quat::from_mat3(&r_wc).normalize().as_dquat(),
        translation: cam_w.as_dvec3(),
    };
    (joints_world, pose)
}
