//! Real motion capture to 15-joint world trajectories and the head-mounted camera's pose.
//!
//! Sources: BVH ([`bvh`]: CMU cgspeed MotionBuilder/3dsMax/Daz, CMU on the CC3 rig, Bandai
//! Namco, ReActIdle's Rigify rig) and DeepMimic humanoid3d JSON clips ([`deepmimic`]). The rig
//! is recognised by its joint names ([`rig`]).
//!
//! Pipeline of [`import_motion`], each step for a reason:
//! 1. **Parse** into local joint transforms in the source's units and axes ([`motion::Motion`]).
//! 2. **T-pose**: cgspeed files start with a T-pose frame that is not motion; frame 0 is dropped
//!    when it is a T-pose (both arms out sideways, within 25 degrees of horizontal) and, for
//!    rigs other than cgspeed's, frame 1 is not.
//! 3. **Rate**: the source frame times come from the file unless
//!    [`ImportOptions::source_fps`] overrides them (cgspeed headers always say 120 fps, even
//!    for 60 fps takes; `cmu_jump` subject 88 is 15 fps stored as 30).
//! 4. **Resample** to [`ImportOptions::fps`] (25 by default, the motion prior's rate) by time,
//!    interpolating local rotations by slerp and translations linearly *before* FK, never by
//!    taking every Nth frame ([`motion::Motion::resample`]).
//! 5. **FK** in f64, then the **mapping** to the 15 Mo2Cap2 joints ([`rig`]).
//! 6. **Units and axes**: source units times the rig's metres per unit; the Y-up sources are
//!    turned to the z-up world by the proper rotation of +90 degrees about x,
//!    `(x, y, z)_yup -> (x, -z, y)_zup` (so +y up becomes +z up, and +z becomes -y; it keeps
//!    right-handedness, unlike a plain swap of y and z, which would mirror left and right).
//! 7. **Floor**: per clip, z = 0 is put at the 5th percentile over frames of the lowest foot
//!    joint (ankles and toes). The lowest foot joint of a frame is the contact point when a
//!    foot is down; the 5th percentile, rather than the minimum, ignores a few glitch frames,
//!    and is still the ground for clips that spend most of their time in the air or on
//!    playground bars, as long as 5 % of the frames stand on the floor. The joints are pivots,
//!    so the sole lies 2-4 cm below z = 0 under a toe joint.
//! 8. **Head and camera** ([`head_camera`]): the head frame follows the head joint; the camera is
//!    `T_world_cam = T_world_head * T_head_cam`, and `p_cam = T_cam_world * p_world`.

pub mod bvh;
pub mod deepmimic;
pub mod head_camera;
pub mod motion;
pub mod rig;

use crate::skeleton::{Joint, NUM_JOINTS};
use glam::{DQuat, DVec3};
use motion::{Motion, WorldPose};
use rig::{Resolved, Rig, RigSpec, RigidPose};
use std::path::Path;

/// An import error: the file, the line when known, and what was wrong.
#[derive(Clone, Debug, PartialEq)]
pub struct MocapError {
    /// The file (path or name given to the parser).
    pub file: String,
    /// 1-based line number, when the problem is on one line.
    pub line: Option<usize>,
    /// What was wrong.
    pub message: String,
}

impl MocapError {
    /// An error about the whole file.
    pub fn new(file: impl Into<String>, message: impl Into<String>) -> MocapError {
        MocapError {
            file: file.into(),
            line: None,
            message: message.into(),
        }
    }

    /// An error on one line.
    pub fn at(file: impl Into<String>, line: usize, message: impl Into<String>) -> MocapError {
        MocapError {
            file: file.into(),
            line: Some(line),
            message: message.into(),
        }
    }
}

impl core::fmt::Display for MocapError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self.line {
            Some(l) => write!(f, "{}:{}: {}", self.file, l, self.message),
            None => write!(f, "{}: {}", self.file, self.message),
        }
    }
}

impl std::error::Error for MocapError {}

/// Options of an import.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ImportOptions {
    /// Output rate, frames per second.
    pub fps: f64,
    /// The true source rate, overriding the file's frame times.
    pub source_fps: Option<f64>,
    /// Time of the first output frame in the source clip, seconds (after a dropped T-pose).
    pub start_s: f64,
    /// Source units in metres, overriding the rig's default.
    pub units_m: Option<f64>,
    /// Drop a leading T-pose frame when one is detected.
    pub drop_tpose: bool,
}

impl Default for ImportOptions {
    fn default() -> Self {
        ImportOptions {
            fps: DEFAULT_FPS,
            source_fps: None,
            start_s: 0.0,
            units_m: None,
            drop_tpose: true,
        }
    }
}

/// The motion prior's rate.
pub const DEFAULT_FPS: f64 = 25.0;

/// One output frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ClipFrame {
    /// Time from the first output frame, seconds.
    pub t_s: f64,
    /// The 15 joints in the world (z up, metres, floor at z = 0), Mo2Cap2 order.
    pub joints_world: [[f32; 3]; NUM_JOINTS],
    /// The head frame H in the world (x left, y up, z forward; origin at the head pivot).
    pub t_world_head: RigidPose,
    /// The head-mounted camera in the world.
    pub t_world_cam: RigidPose,
    /// The 15 joints in the camera frame, `p_cam = T_cam_world * p_world`.
    pub joints_cam: [[f32; 3]; NUM_JOINTS],
}

/// An imported clip.
#[derive(Clone, Debug)]
pub struct Clip {
    /// Where it came from (file name).
    pub name: String,
    /// The recognised rig.
    pub rig: Rig,
    /// Output rate, fps.
    pub fps: f64,
    /// Frames in the source file.
    pub source_frames: usize,
    /// The source rate used (file's, or the override).
    pub source_fps: f64,
    /// Source units in metres.
    pub units_m: f64,
    /// Whether a leading T-pose frame was dropped.
    pub dropped_tpose: bool,
    /// Height of the estimated floor in the un-shifted z-up world, metres (subtracted).
    pub floor_offset_m: f64,
    /// `R0` of the head frame (head joint's world rotation to the head frame).
    pub head_r0: DQuat,
    /// Whether `R0` came from the rig's rest pose (else from the clip's upright frames).
    pub head_r0_from_rest: bool,
    /// The camera in the head frame used for this clip.
    pub t_head_cam: RigidPose,
    /// Output frames.
    pub frames: Vec<ClipFrame>,
}

/// The rotation from the Y-up source axes to the z-up world (+90 deg about x).
pub fn yup_to_zup() -> DQuat {
    DQuat::from_rotation_x(core::f64::consts::FRAC_PI_2)
}

fn to_f32(p: DVec3) -> [f32; 3] {
    [p.x as f32, p.y as f32, p.z as f32]
}

/// Imports a file: `.bvh` as BVH, anything else as a DeepMimic JSON clip.
pub fn import_path(path: &Path, opts: &ImportOptions) -> Result<Clip, MocapError> {
    let name = path.display().to_string();
    let is_bvh = path
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("bvh"));
    let motion = if is_bvh {
        bvh::read_bvh(path)?.0
    } else {
        let text = std::fs::read_to_string(path)
            .map_err(|e| MocapError::new(&name, format!("cannot read: {e}")))?;
        deepmimic::parse_motion(&text, &name, None)?
    };
    import_motion(motion, &name, opts)
}

/// Recognises the rig of a parsed motion, or says which joints are missing.
pub fn detect_rig(motion: &Motion, name: &str) -> Result<&'static RigSpec, MocapError> {
    rig::detect(&motion.skeleton).map_err(|(closest, missing)| {
        MocapError::new(
            name,
            format!(
                "unknown skeleton: the closest known rig, {}, lacks joint(s) {}",
                closest.name,
                missing.join(", ")
            ),
        )
    })
}

/// Runs the import pipeline of the module doc on a parsed motion.
pub fn import_motion(
    mut motion: Motion,
    name: &str,
    opts: &ImportOptions,
) -> Result<Clip, MocapError> {
    let spec = detect_rig(&motion, name)?;
    import_motion_as(&mut motion, spec, name, opts)
}

/// True for a T-pose (source y up): both arms (shoulder to wrist) within 25 degrees of
/// horizontal and within 30 degrees of the shoulder line, pointing outwards. (Horizontal alone
/// is not enough: cgspeed 94_04 starts with the arms held out forwards.)
fn is_tpose(j: &[DVec3; NUM_JOINTS]) -> bool {
    let out = |s: Joint, w: Joint, other: Joint| {
        let d = (j[w as usize] - j[s as usize]).try_normalize();
        let line = (j[s as usize] - j[other as usize]).try_normalize();
        match (d, line) {
            (Some(d), Some(l)) => {
                d.y.abs() < 25f64.to_radians().sin() && d.dot(l) > 30f64.to_radians().cos()
            }
            _ => false,
        }
    };
    out(Joint::RShoulder, Joint::RWrist, Joint::LShoulder)
        && out(Joint::LShoulder, Joint::LWrist, Joint::RShoulder)
}

/// [`import_motion`] with a given rig spec.
pub fn import_motion_as(
    motion: &mut Motion,
    spec: &'static RigSpec,
    name: &str,
    opts: &ImportOptions,
) -> Result<Clip, MocapError> {
    let source_frames = motion.num_frames();
    let units = match opts.units_m {
        Some(u) => u,
        None => rig::units_for(spec, &motion.skeleton).ok_or_else(|| {
            MocapError::new(
                name,
                "cannot tell the units: the rest-pose leg length is implausible",
            )
        })?,
    };
    let resolved = Resolved::new(spec, &motion.skeleton, units).map_err(|missing| {
        MocapError::new(
            name,
            format!("{} rig without joint(s) {}", spec.name, missing.join(", ")),
        )
    })?;
    let mut w = WorldPose::default();
    let mut dropped_tpose = false;
    if opts.drop_tpose && motion.num_frames() > 2 {
        motion.fk(0, &mut w);
        let f0 = is_tpose(&resolved.map(&w).0);
        motion.fk(1, &mut w);
        let f1 = is_tpose(&resolved.map(&w).0);
        // The cgspeed conversions put a T-pose before every take, so there frame 0 goes when it
        // is a T-pose even if the take opens with the arms out (94_04, 135_07); elsewhere only
        // a T-pose followed by something else is taken for one.
        if f0 && (spec.rig.prepends_tpose() || !f1) {
            motion.drop_first_frames(1);
            dropped_tpose = true;
        }
    }
    if let Some(fps) = opts.source_fps {
        if !(fps > 0.0 && fps.is_finite()) {
            return Err(MocapError::new(
                name,
                format!("source fps {fps} is not positive"),
            ));
        }
        motion.set_uniform_fps(fps);
    }
    let source_fps = motion.mean_fps();
    let rs = motion.resample(opts.fps, opts.start_s).ok_or_else(|| {
        MocapError::new(
            name,
            format!(
                "no output frame: clip length {:.3} s, start {} s, {} fps",
                motion.duration_s(),
                opts.start_s,
                opts.fps
            ),
        )
    })?;
    let c = yup_to_zup();
    let mut joints: Vec<[DVec3; NUM_JOINTS]> = Vec::with_capacity(rs.num_frames());
    let mut heads: Vec<(DVec3, DQuat)> = Vec::with_capacity(rs.num_frames());
    for f in 0..rs.num_frames() {
        rs.fk(f, &mut w);
        let (j, h, r) = resolved.map(&w);
        joints.push(j.map(|p| c * (p * units)));
        heads.push((c * (h * units), (c * r).normalize()));
    }
    // Floor: 5th percentile of the per-frame lowest foot joint.
    let mut lows: Vec<f64> = joints
        .iter()
        .map(|j| {
            crate::skeleton::FEET
                .iter()
                .map(|&k| j[k].z)
                .fold(f64::INFINITY, f64::min)
        })
        .collect();
    lows.sort_by(f64::total_cmp);
    let floor = lows[((lows.len() - 1) as f64 * 0.05).round() as usize];
    for j in &mut joints {
        for p in j.iter_mut() {
            p.z -= floor;
        }
    }
    for h in &mut heads {
        h.0.z -= floor;
    }
    // R0 of the head frame: from the rest pose when it is a usable upright figure, else the
    // mean over the clip's upright frames (all frames if none).
    let anat = |j: &[DVec3; NUM_JOINTS], h: DVec3| {
        head_camera::anatomical_frame(
            h,
            j[Joint::Neck as usize],
            j[Joint::RShoulder as usize],
            j[Joint::LShoulder as usize],
        )
    };
    let rest_r0 = {
        let sk = &motion.skeleton;
        let rot = vec![DQuat::IDENTITY; sk.len()];
        let mut tr = sk.offsets.clone();
        for (t, p) in tr.iter_mut().zip(&sk.parents) {
            if p.is_none() {
                *t = DVec3::ZERO;
            }
        }
        motion::fk_local(sk, &tr, &rot, &mut w);
        let (j, h, r) = resolved.map(&w);
        // In world axes the rest head joint's rotation is `c * r` (r = identity for BVH).
        let (j, h, r) = (j.map(|p| c * p), c * h, (c * r).normalize());
        head_camera::rest_pose_is_upright_figure(&j, h)
            .then(|| anat(&j, h))
            .flatten()
            .map(|a| (r.inverse() * a).normalize())
    };
    let mut r0s: Vec<DQuat> = Vec::new();
    for pass in 0..2 {
        if rest_r0.is_some() {
            break;
        }
        for (j, &(h, r)) in joints.iter().zip(&heads) {
            if (pass == 1 || head_camera::is_upright(j, h))
                && let Some(a) = anat(j, h)
            {
                r0s.push((r.inverse() * a).normalize());
            }
        }
        if !r0s.is_empty() {
            break;
        }
    }
    let head_r0_from_rest = rest_r0.is_some();
    let head_r0 = rest_r0
        .or_else(|| head_camera::mean_rotation(&r0s))
        .ok_or_else(|| {
            MocapError::new(
                name,
                "no frame gives a head frame (neck, head and shoulders coincide)",
            )
        })?;
    let t_head_cam = RigidPose {
        rotation: spec.t_head_cam.rotation.normalize(),
        translation: spec.t_head_cam.translation,
    };
    let frames = joints
        .iter()
        .zip(&heads)
        .enumerate()
        .map(|(k, (j, &(h, r)))| {
            let t_world_head = RigidPose {
                rotation: (r * head_r0).normalize(),
                translation: h,
            };
            let t_world_cam = t_world_head.mul(&t_head_cam);
            let t_cam_world = t_world_cam.inverse();
            ClipFrame {
                t_s: rs.times_s[k],
                joints_world: j.map(to_f32),
                t_world_head,
                t_world_cam,
                joints_cam: j.map(|p| to_f32(t_cam_world.apply(p))),
            }
        })
        .collect();
    Ok(Clip {
        name: name.to_string(),
        rig: spec.rig,
        fps: opts.fps,
        source_frames,
        source_fps,
        units_m: units,
        dropped_tpose,
        floor_offset_m: floor,
        head_r0,
        head_r0_from_rest,
        t_head_cam,
        frames,
    })
}

impl Clip {
    /// The clip's world joints as pose-CSV rows (status `tracked`, frame = output index).
    pub fn world_rows(&self) -> Vec<crate::device::csv::PoseRow> {
        self.rows(|f| f.joints_world)
    }

    /// The clip's camera-frame joints as pose-CSV rows (same columns; camera frame, metres).
    pub fn camera_rows(&self) -> Vec<crate::device::csv::PoseRow> {
        self.rows(|f| f.joints_cam)
    }

    fn rows(
        &self,
        joints: impl Fn(&ClipFrame) -> [[f32; 3]; NUM_JOINTS],
    ) -> Vec<crate::device::csv::PoseRow> {
        self.frames
            .iter()
            .enumerate()
            .map(|(k, f)| crate::device::csv::PoseRow {
                frame: k as u64,
                t_ns: (f.t_s * 1e9).round() as i64,
                status: crate::hal::TrackStatus::Tracked,
                joints_world: joints(f),
            })
            .collect()
    }

    /// Writes the camera trajectory in the TUM format (`t x y z qx qy qz qw`, seconds and
    /// metres, world frame; [`crate::device::tum`]), which trajectory tools such as evo read.
    pub fn write_tum<W: std::io::Write>(&self, mut w: W) -> std::io::Result<()> {
        for f in &self.frames {
            let (p, q) = (f.t_world_cam.translation, f.t_world_cam.rotation);
            let t_ns = (f.t_s * 1e9).round() as i64;
            crate::device::tum::write_pose(&mut w, t_ns, p.to_array(), [q.x, q.y, q.z, q.w])?;
        }
        w.flush()
    }

    /// Median height of the head pivot above the floor, metres (skull base or head centre,
    /// per rig; a standing adult's is about 0.85-0.9 of the stature).
    pub fn median_head_height_m(&self) -> f64 {
        median(self.frames.iter().map(|f| f.t_world_head.translation.z))
    }

    /// The 90th percentile of the head pivot's height, metres: the standing height for clips
    /// that crouch, kneel or lie part of the time.
    pub fn standing_head_height_m(&self) -> f64 {
        percentile(
            self.frames.iter().map(|f| f.t_world_head.translation.z),
            0.9,
        )
    }

    /// Median camera height above the floor, metres.
    pub fn median_camera_height_m(&self) -> f64 {
        median(self.frames.iter().map(|f| f.t_world_cam.translation.z))
    }

    /// Median standing height from the floor to the neck, metres.
    pub fn median_neck_height_m(&self) -> f64 {
        median(self.frames.iter().map(|f| f.joints_world[0][2] as f64))
    }
}

fn median(it: impl Iterator<Item = f64>) -> f64 {
    percentile(it, 0.5)
}

fn percentile(it: impl Iterator<Item = f64>, q: f64) -> f64 {
    let mut v: Vec<f64> = it.collect();
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    v[((v.len() - 1) as f64 * q).round() as usize]
}
