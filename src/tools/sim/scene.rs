//! The per-clip variation of the simulation: subject, room, lights, sensor and camera mount,
//! each sampled from its own seeded stream ([`super::rng`]) so that changing one (say, a new
//! room model) leaves the others of a seed as they were.
//!
//! Ranges (uniform unless said), chosen to cover what egocentric rigs see:
//! - **Subject**: limb radii (upper arm 4-6 cm, forearm 3.2-4.5 cm, thigh 6-8.5 cm, shin
//!   4.5-6 cm, foot 3.5-4.5 cm, neck 4.5-6 cm), chest half-width 80-105 % of half the shoulder
//!   width, torso half-depth 10-15 cm,
//!   pelvis half-width 14-18 cm; skin shade (linear albedo) 0.06-0.55; top, bottom and shoes
//!   0.02-0.7; short or long sleeves and trousers or shorts; each garment plain, striped or
//!   checked (period 3-12 cm, contrast 15-60 %).
//! - **Head**: an ellipsoid fixed in the camera frame (the camera is worn on the head), around
//!   [`HEAD_CENTRE_CAM`] ± 1.5 cm with semi-axes ± 10 %, so the chin and cheeks appear at the
//!   lower edge of the image circle as on the real rigs.
//! - **Room**: an axis-aligned box around the clip's camera trajectory, each wall 1.5-4 m
//!   beyond the trajectory's extent, ceiling 2.4-3.2 m; floor tiled, planked or speckled with a
//!   random shade; walls with curtain-like folds or plain; 0-6 boxes (tables, cupboards, chairs)
//!   standing on the floor along the walls.
//! - **Lights**: a key light from above (elevation 45-90 degrees, any azimuth), a weaker fill
//!   from the opposite side, light bounced off the floor from below (30-70 % of the floor's
//!   albedo), an ambient term.
//! - **Sensor**: exposure gain, read noise and shot noise, vignetting (a `r^4` fall-off and a
//!   dark rim at the circle's edge as real fisheye lenses show), gamma 1.8-2.4, an optional
//!   3-tap blur.
//! - **Mount**: the camera turned by up to 2 degrees about a random axis relative to the head
//!   (the mocap gives the nominal mount; a real headset sits a little differently each time).
use super::{Stream, rng};
use glam::{Quat, Vec3};
use rand::RngExt;
use rand_chacha::ChaCha8Rng;

/// Nominal centre of the wearer's head in the camera frame, metres: behind the camera towards
/// the body (+y) and a little above it (−z), so that the chin fills the lower edge of the image
/// circle from about 0.6 of the radius below the centre outwards, as on the real MPI frames
/// (tuned by eye with `egopose render compare` on `ego_images/`).
pub const HEAD_CENTRE_CAM: [f32; 3] = [0.0, 0.17, -0.03];
/// Nominal semi-axes of the head ellipsoid along the camera's x, y, z, metres.
pub const HEAD_SEMI_AXES: [f32; 3] = [0.062, 0.10, 0.12];

/// A surface pattern.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Pattern {
    /// One shade.
    Plain,
    /// Stripes across the limb or torso axis.
    Stripes,
    /// A check pattern.
    Checks,
}

/// A material: linear albedo in `[0, 1]` and an optional pattern.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Material {
    /// Linear albedo of the base colour (grey).
    pub albedo: f32,
    /// The pattern.
    pub pattern: Pattern,
    /// Pattern period, metres.
    pub period_m: f32,
    /// Relative darkening of the pattern's dark parts, `[0, 1)`.
    pub contrast: f32,
}

impl Material {
    /// A plain material.
    pub const fn plain(albedo: f32) -> Material {
        Material {
            albedo,
            pattern: Pattern::Plain,
            period_m: 1.0,
            contrast: 0.0,
        }
    }
}

/// The wearer's body volumes and clothing.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Subject {
    /// Upper-arm capsule radius, metres.
    pub upper_arm_r: f32,
    /// Forearm capsule radius, metres.
    pub forearm_r: f32,
    /// Hand capsule radius, metres.
    pub hand_r: f32,
    /// Hand length beyond the wrist, metres.
    pub hand_len: f32,
    /// Thigh capsule radius, metres.
    pub thigh_r: f32,
    /// Shin capsule radius, metres.
    pub shin_r: f32,
    /// Foot capsule radius (ankle to toe), metres; the floor is put this far below z = 0 so
    /// that a foot whose toe joint is at the floor stands on it.
    pub foot_r: f32,
    /// Neck capsule radius, metres.
    pub neck_r: f32,
    /// Chest ellipsoid half-width as a fraction of half the shoulder width (the arms hang
    /// beside the chest, not inside it).
    pub chest_width_factor: f32,
    /// Chest and pelvis half-depth (front to back), metres.
    pub torso_half_depth: f32,
    /// Pelvis ellipsoid half-width, metres.
    pub pelvis_half_width: f32,
    /// Head ellipsoid centre in the camera frame, metres.
    pub head_centre_cam: Vec3,
    /// Head ellipsoid semi-axes along the camera axes, metres.
    pub head_semi_axes: Vec3,
    /// Skin.
    pub skin: Material,
    /// Upper garment (chest, shoulders, flanks, upper arms; forearms with long sleeves).
    pub top: Material,
    /// Lower garment (pelvis, thighs; shins with trousers).
    pub bottom: Material,
    /// Shoes.
    pub shoes: Material,
    /// Long sleeves (forearms clothed) or short (skin).
    pub long_sleeves: bool,
    /// Trousers (shins clothed) or shorts (skin).
    pub trousers: bool,
}

impl Subject {
    /// A mid-range subject with plain clothes (for tests and the comparison tool).
    pub fn nominal() -> Subject {
        Subject {
            upper_arm_r: 0.05,
            forearm_r: 0.038,
            hand_r: 0.04,
            hand_len: 0.09,
            thigh_r: 0.075,
            shin_r: 0.052,
            foot_r: 0.04,
            neck_r: 0.052,
            chest_width_factor: 0.95,
            torso_half_depth: 0.14,
            pelvis_half_width: 0.16,
            head_centre_cam: Vec3::from(HEAD_CENTRE_CAM),
            head_semi_axes: Vec3::from(HEAD_SEMI_AXES),
            skin: Material::plain(0.35),
            top: Material::plain(0.03),
            bottom: Material::plain(0.04),
            shoes: Material::plain(0.05),
            long_sleeves: false,
            trousers: false,
        }
    }

    /// Samples a subject from `rng` (ranges in the module doc).
    pub fn sample(rng: &mut ChaCha8Rng) -> Subject {
        let mut u = |a: f32, b: f32| rng.random_range(a..b);
        let upper_arm_r = u(0.04, 0.06);
        let forearm_r = u(0.032, 0.045);
        let hand_r = u(0.032, 0.045);
        let hand_len = u(0.07, 0.10);
        let thigh_r = u(0.06, 0.085);
        let shin_r = u(0.045, 0.06);
        let foot_r = u(0.035, 0.045);
        let neck_r = u(0.045, 0.06);
        let chest_width_factor = u(0.8, 1.05);
        let torso_half_depth = u(0.10, 0.15);
        let pelvis_half_width = u(0.14, 0.18);
        let head_centre_cam = Vec3::from(HEAD_CENTRE_CAM)
            + Vec3::new(u(-0.015, 0.015), u(-0.015, 0.015), u(-0.015, 0.015));
        let head_semi_axes =
            Vec3::from(HEAD_SEMI_AXES) * Vec3::new(u(0.9, 1.1), u(0.9, 1.1), u(0.9, 1.1));
        let skin = Material::plain(u(0.06, 0.55));
        let top = sample_garment(rng);
        let bottom = sample_garment(rng);
        let shoes = Material::plain(rng.random_range(0.02..0.5));
        Subject {
            upper_arm_r,
            forearm_r,
            hand_r,
            hand_len,
            thigh_r,
            shin_r,
            foot_r,
            neck_r,
            chest_width_factor,
            torso_half_depth,
            pelvis_half_width,
            head_centre_cam,
            head_semi_axes,
            skin,
            top,
            bottom,
            shoes,
            long_sleeves: rng.random_bool(0.5),
            trousers: rng.random_bool(0.6),
        }
    }
}

fn sample_garment(rng: &mut ChaCha8Rng) -> Material {
    // Dark clothing is common; square a uniform to lean the shades towards dark.
    let x: f32 = rng.random_range(0.0..1.0);
    let albedo = 0.02 + 0.68 * x * x;
    let pattern = match rng.random_range(0..4u32) {
        0 | 1 => Pattern::Plain,
        2 => Pattern::Stripes,
        _ => Pattern::Checks,
    };
    Material {
        albedo,
        pattern,
        period_m: rng.random_range(0.03..0.12),
        contrast: rng.random_range(0.15..0.6),
    }
}

/// The floor's texture.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum FloorKind {
    /// Square tiles with darker grout and a per-tile shade.
    Tiles,
    /// Long planks with per-plank shade.
    Planks,
    /// Speckled concrete or carpet (fine per-cell noise).
    Speckle,
}

/// A box standing on the floor (a table, cupboard or chair), axis-aligned in the world.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RoomBox {
    /// Lower corner (world, metres).
    pub min: Vec3,
    /// Upper corner (world, metres).
    pub max: Vec3,
    /// Its albedo.
    pub albedo: f32,
}

/// Most boxes a sampled room stands along its walls.
pub const MAX_ROOM_BOXES: usize = 6;
/// Most boxes a room holds: the sampled ones and a frame's desk ([`super::occluder`]).
pub const MAX_BOXES: usize = MAX_ROOM_BOXES + 1;

/// The room: an axis-aligned box in the world (z up) with objects, and its lights.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Room {
    /// Lower corner: walls at x = min.x, y = min.y; the floor is at z = min.z.
    pub min: Vec3,
    /// Upper corner: walls at x = max.x, y = max.y; the ceiling at z = max.z.
    pub max: Vec3,
    /// Floor texture kind.
    pub floor: FloorKind,
    /// Floor base albedo.
    pub floor_albedo: f32,
    /// Tile or plank size, metres.
    pub floor_cell_m: f32,
    /// Floor texture contrast, `[0, 1)`.
    pub floor_contrast: f32,
    /// Albedo of the walls at x = min, x = max, y = min, y = max.
    pub wall_albedo: [f32; 4],
    /// Wall fold period, metres (curtain-like vertical shading).
    pub wall_fold_m: f32,
    /// Wall fold contrast, `[0, 1)` (0: plain walls).
    pub wall_fold_contrast: f32,
    /// Ceiling albedo.
    pub ceiling_albedo: f32,
    /// Objects; the first `num_boxes` are used.
    pub boxes: [RoomBox; MAX_BOXES],
    /// Number of objects.
    pub num_boxes: usize,
    /// Unit vector towards the key light (world).
    pub key_dir: Vec3,
    /// Key light intensity.
    pub key: f32,
    /// Unit vector towards the fill light (world).
    pub fill_dir: Vec3,
    /// Fill light intensity.
    pub fill: f32,
    /// Ambient light.
    pub ambient: f32,
    /// Light bounced off the floor, arriving from below (it lights the chin and the
    /// underside of the arms, as on the real frames).
    pub bounce: f32,
}

impl Room {
    /// Samples a room around the camera trajectory's extent in the floor plane
    /// (`extent_min`, `extent_max`, world x and y, metres), with the floor at `floor_z`.
    pub fn sample(
        rng: &mut ChaCha8Rng,
        extent_min: [f32; 2],
        extent_max: [f32; 2],
        floor_z: f32,
    ) -> Room {
        let mut u = |a: f32, b: f32| rng.random_range(a..b);
        let min = Vec3::new(
            extent_min[0] - u(1.5, 4.0),
            extent_min[1] - u(1.5, 4.0),
            floor_z,
        );
        let max = Vec3::new(
            extent_max[0] + u(1.5, 4.0),
            extent_max[1] + u(1.5, 4.0),
            u(2.4, 3.2),
        );
        let floor = match rng.random_range(0..3u32) {
            0 => FloorKind::Tiles,
            1 => FloorKind::Planks,
            _ => FloorKind::Speckle,
        };
        let mut u = |a: f32, b: f32| rng.random_range(a..b);
        let floor_albedo = u(0.2, 0.75);
        let floor_cell_m = u(0.25, 0.8);
        let floor_contrast = u(0.05, 0.35);
        let wall_base = u(0.08, 0.55);
        let wall_albedo = [0; 4].map(|_| (wall_base * u(0.8, 1.2)).min(0.9));
        let wall_fold_m = u(0.12, 0.5);
        let wall_fold_contrast = if u(0.0, 1.0) < 0.6 { u(0.1, 0.4) } else { 0.0 };
        let ceiling_albedo = u(0.3, 0.8);
        let num_boxes = rng.random_range(0..=MAX_ROOM_BOXES);
        let mut boxes = [RoomBox {
            min: Vec3::ZERO,
            max: Vec3::ZERO,
            albedo: 0.0,
        }; MAX_BOXES];
        for b in boxes.iter_mut().take(num_boxes) {
            let mut u = |a: f32, c: f32| rng.random_range(a..c);
            let (w, d, h) = (u(0.3, 1.4), u(0.3, 0.7), u(0.4, 1.1));
            let wall = rng.random_range(0..4u32);
            let mut u = |a: f32, c: f32| rng.random_range(a..c);
            let gap = u(0.0, 0.3);
            // Along the wall: anywhere that keeps the box inside the room.
            let (lo, hi) = match wall {
                0 | 1 => (min.y, max.y),
                _ => (min.x, max.x),
            };
            let along = u(lo, (hi - w).max(lo + 1e-3));
            let (bmin, bmax) = match wall {
                0 => (
                    Vec3::new(min.x + gap, along, floor_z),
                    Vec3::new(min.x + gap + d, along + w, floor_z + h),
                ),
                1 => (
                    Vec3::new(max.x - gap - d, along, floor_z),
                    Vec3::new(max.x - gap, along + w, floor_z + h),
                ),
                2 => (
                    Vec3::new(along, min.y + gap, floor_z),
                    Vec3::new(along + w, min.y + gap + d, floor_z + h),
                ),
                _ => (
                    Vec3::new(along, max.y - gap - d, floor_z),
                    Vec3::new(along + w, max.y - gap, floor_z + h),
                ),
            };
            *b = RoomBox {
                min: bmin,
                max: bmax,
                albedo: u(0.05, 0.7),
            };
        }
        let mut u = |a: f32, b: f32| rng.random_range(a..b);
        let elev = u(45f32.to_radians(), 90f32.to_radians());
        let az = u(0.0, core::f32::consts::TAU);
        let key_dir = Vec3::new(elev.cos() * az.cos(), elev.cos() * az.sin(), elev.sin());
        let fill_dir = Vec3::new(-key_dir.x, -key_dir.y, key_dir.z * 0.5 + 0.5).normalize();
        Room {
            min,
            max,
            floor,
            floor_albedo,
            floor_cell_m,
            floor_contrast,
            wall_albedo,
            wall_fold_m,
            wall_fold_contrast,
            ceiling_albedo,
            boxes,
            num_boxes,
            key_dir,
            key: u(0.7, 1.2),
            fill_dir,
            fill: u(0.1, 0.35),
            ambient: u(0.2, 0.45),
            bounce: floor_albedo * u(0.3, 0.7),
        }
    }
}

/// The sensor's settings.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Sensor {
    /// Exposure gain applied to the linear radiance.
    pub gain: f32,
    /// Read noise, standard deviation in linear units (1 = white).
    pub read_noise: f32,
    /// Shot noise: variance per unit of linear signal.
    pub shot_noise: f32,
    /// Vignetting strength: the factor at the circle's edge is `1 − vignetting` (`r^4` law).
    pub vignetting: f32,
    /// Width of the dark rim at the circle's edge, as a fraction of the radius.
    pub rim: f32,
    /// Display gamma (the stored value is `linear^(1/gamma)`).
    pub gamma: f32,
    /// Apply a 3-tap `[1 2 1] / 4` blur in both directions (a slightly soft lens).
    pub blur: bool,
}

impl Sensor {
    /// A clean sensor: no noise, no vignetting, gamma 2.2, no blur.
    pub fn clean() -> Sensor {
        Sensor {
            gain: 1.0,
            read_noise: 0.0,
            shot_noise: 0.0,
            vignetting: 0.0,
            rim: 0.0,
            gamma: 2.2,
            blur: false,
        }
    }

    /// Samples sensor settings.
    pub fn sample(rng: &mut ChaCha8Rng) -> Sensor {
        let mut u = |a: f32, b: f32| rng.random_range(a..b);
        Sensor {
            gain: u(0.8, 1.5),
            read_noise: u(0.003, 0.02),
            shot_noise: u(0.0, 0.004),
            vignetting: u(0.15, 0.6),
            rim: u(0.02, 0.06),
            gamma: u(1.8, 2.4),
            blur: rng.random_bool(0.3),
        }
    }
}

/// Everything about a clip's look: what [`super::render::Renderer::render`] needs besides the
/// pose.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Scene {
    /// The wearer.
    pub subject: Subject,
    /// The room and lights.
    pub room: Room,
    /// The sensor.
    pub sensor: Sensor,
    /// The camera's rotation relative to the nominal mount (`R_cam_nominal_cam`): the rendered
    /// camera is `T_world_cam · mount`.
    pub mount: Quat,
    /// The seed the per-frame noise is drawn from (with the clip id and the frame index).
    pub seed: u64,
    /// The clip id (see [`super::clip_id`]).
    pub clip_id: u64,
}

impl Scene {
    /// Samples a scene for clip `clip_id` from `seed`, around a camera trajectory whose floor
    /// extent is `extent_min..extent_max` (world x, y; see [`trajectory_extent`]).
    pub fn sample(seed: u64, clip_id: u64, extent_min: [f32; 2], extent_max: [f32; 2]) -> Scene {
        let subject = Subject::sample(&mut rng(seed, clip_id, 0, Stream::Subject));
        let room = Room::sample(
            &mut rng(seed, clip_id, 0, Stream::Room),
            extent_min,
            extent_max,
            -subject.foot_r,
        );
        let mut r = rng(seed, clip_id, 0, Stream::Sensor);
        let sensor = Sensor::sample(&mut r);
        let axis = Vec3::new(
            r.random_range(-1.0..1.0f32),
            r.random_range(-1.0..1.0f32),
            r.random_range(-1.0..1.0f32),
        )
        .try_normalize()
        .unwrap_or(Vec3::X);
        let angle = r.random_range(0.0..2f32.to_radians());
        Scene {
            subject,
            room,
            sensor,
            mount: Quat::from_axis_angle(axis, angle),
            seed,
            clip_id,
        }
    }

    /// The scene of variant `variant` of an imported clip: [`Scene::sample`] with the clip id of
    /// [`super::dataset::variant_clip_id`] (the clip's own id for variant 0) and the extent of
    /// the clip's camera trajectory. What `egopose render sheet` and the dataset writer use.
    pub fn for_clip(seed: u64, clip: &crate::tools::mocap::Clip, variant: u32) -> Scene {
        let (lo, hi) = trajectory_extent(clip.frames.iter().map(|f| {
            let t = f.t_world_cam.translation;
            [t.x as f32, t.y as f32, t.z as f32]
        }));
        Scene::sample(
            seed,
            super::dataset::variant_clip_id(&clip.name, variant),
            lo,
            hi,
        )
    }

    /// A fixed, plain scene (nominal subject, a 3 m room around the origin, clean sensor, no
    /// mount offset): for tests and side-by-side comparisons.
    pub fn nominal(seed: u64) -> Scene {
        let subject = Subject::nominal();
        let mut room = Room::sample(
            &mut rng(seed, 0, 0, Stream::Room),
            [0.0, 0.0],
            [0.0, 0.0],
            -subject.foot_r,
        );
        room.num_boxes = room.num_boxes.min(2);
        Scene {
            subject,
            room,
            sensor: Sensor::clean(),
            mount: Quat::IDENTITY,
            seed,
            clip_id: 0,
        }
    }
}

/// The extent in the floor plane (world x, y) of camera positions, `(min, max)`;
/// `([0, 0], [0, 0])` for no position.
pub fn trajectory_extent(positions: impl IntoIterator<Item = [f32; 3]>) -> ([f32; 2], [f32; 2]) {
    let mut lo = [f32::INFINITY; 2];
    let mut hi = [f32::NEG_INFINITY; 2];
    for p in positions {
        for k in 0..2 {
            if p[k].is_finite() {
                lo[k] = lo[k].min(p[k]);
                hi[k] = hi[k].max(p[k]);
            }
        }
    }
    if lo[0] > hi[0] || lo[1] > hi[1] {
        return ([0.0; 2], [0.0; 2]);
    }
    (lo, hi)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn room_encloses_the_trajectory_and_boxes_stand_inside() {
        for seed in 0..50 {
            let s = Scene::sample(seed, 7, [-1.0, 2.0], [3.0, 2.5]);
            let r = s.room;
            assert!(r.min.x <= -2.5 && r.min.x >= -5.0, "{}", r.min.x);
            assert!(r.max.y >= 4.0 && r.max.y <= 6.5);
            assert_eq!(r.min.z, -s.subject.foot_r);
            assert!(r.num_boxes <= MAX_ROOM_BOXES);
            for b in &r.boxes[..r.num_boxes] {
                assert!(b.min.cmpge(r.min - 1e-4).all() && b.max.cmple(r.max + 1e-4).all());
                assert!(b.min.cmplt(b.max).all());
            }
            assert!((r.key_dir.length() - 1.0).abs() < 1e-5 && r.key_dir.z > 0.7);
            assert!(s.mount.angle_between(Quat::IDENTITY) <= 2f32.to_radians() + 1e-6);
        }
    }

    #[test]
    fn extent_of_nothing_is_the_origin() {
        assert_eq!(trajectory_extent([]), ([0.0; 2], [0.0; 2]));
        let e = trajectory_extent([[1.0, -2.0, 1.6], [f32::NAN, 3.0, 0.0], [-1.0, 0.5, 1.7]]);
        assert_eq!(e, ([-1.0, -2.0], [1.0, 3.0]));
    }
}
