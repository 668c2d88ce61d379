//! Motion-prior windows: 10 consecutive frames of the 15 joints, local or global, and their
//! augmentations. Core code: no heap, fixed-size arrays, f64 geometry, f32 storage.
//!
//! **Layout.** A [`Window`] is `[T][C]`, time-major, `T` = 10 frames, `C` = 45 features per
//! frame with feature `c = 3 * joint + axis` (joints in [`crate::skeleton::Joint`] order, axis
//! x, y, z). This is the layout of the training-window files and of the VAE's input and output
//! (PRIOR_CONTRACT.md).
//!
//! **Local window**: the joints in the head-mounted camera frame, `p_cam = T_cam_world * p_world`
//! (+x the wearer's right, +y towards the body, +z the optical axis), frame by frame.
//!
//! **Global window**: the joints in a world frame anchored at the window's FIRST camera with
//! gravity kept: `p = R_z(-yaw_0) * (p_world - c_0)` ([`global_frame`], [`to_global`]). `c_0` is
//! the first camera's position; `yaw_0 = atan2(h.y, h.x)` of the heading
//! `h = xy(R_world_cam * (0,-1,0)) + xy(R_world_cam * (0,0,1))`: for a head-mounted downward
//! camera both its "away from the body" axis `-y_cam` and its optical axis `z_cam` point forward;
//! their sum stays well defined whether the head pitches up (then `-y_cam` tips up, `z_cam` levels)
//! or down (the reverse). The whole window uses the first frame's `(yaw_0, c_0)`, so it keeps the
//! motion over the window, and a yaw rotation or translation of the whole world leaves it
//! unchanged (which is why no yaw augmentation is needed: [`rotate_yaw`] adds only small heading
//! perturbations). When `h` is shorter than [`MIN_HEADING`] (a camera looking straight up, not a
//! head-mounted downward camera) `yaw_0` is 0: defined, never NaN.
//!
//! **Mirror** (left-right, with the joint swap of [`crate::skeleton::MIRROR`]): local windows
//! flip camera x (the wearer's right, [`mirror_local`]); global windows flip y, i.e. reflect
//! across the vertical plane through `c_0` that contains the first camera's heading
//! ([`mirror_global`]). Both are exactly the windows of the mirrored world sequence (the world
//! reflected across that plane, each camera reflected with it and its x axis flipped to stay
//! right-handed), which the tests check.
//!
//! **Camera-offset jitter**: the rig's `T_head_cam` is known only to a few degrees and about a
//! centimetre. Perturbing it by a small rigid `delta` gives `T_world_cam' = T_world_cam * delta`
//! ([`offset_camera`]); the camera-frame joints are then recomputed from the world joints
//! ([`camera_frame_joints`]) and the global frame from the perturbed first camera.
use crate::skeleton::MIRROR;
use glam::{DQuat, DVec3};

/// Frames per window.
pub const T: usize = 10;
/// Joints per frame: the one joint count, [`crate::skeleton::NUM_JOINTS`], by its short name.
pub use crate::skeleton::NUM_JOINTS as J;
/// Features per frame, `3 * J`.
pub const C: usize = 3 * J;
/// Frame rate of the windows, frames per second.
pub const FPS: f64 = 25.0;
/// Shortest heading vector (metres of the unit axes' horizontal sum) that defines a yaw.
pub const MIN_HEADING: f64 = 1e-6;

/// One window, `[T][C]`, time-major, feature `3 * joint + axis`, metres.
pub type Window = [[f32; C]; T];
/// One frame's 15 joints, metres.
pub type Pose = [[f32; 3]; J];

/// Why frames could not be made into a window.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum WindowError {
    /// The slice does not hold exactly [`T`] frames.
    WrongLength {
        /// Frames given.
        frames: usize,
    },
    /// A joint coordinate (or a camera pose, reported as joint 0) is NaN or infinite.
    NonFinite {
        /// Frame index in the window.
        frame: usize,
        /// Joint index.
        joint: usize,
    },
}

impl core::fmt::Display for WindowError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match *self {
            WindowError::WrongLength { frames } => {
                write!(f, "a window needs {T} frames, got {frames}")
            }
            WindowError::NonFinite { frame, joint } => {
                write!(f, "frame {frame}, joint {joint}: coordinate is not finite")
            }
        }
    }
}

/// The global frame of a window from its first camera pose `T_world_cam0` (rotation
/// `r_world_cam0`, position `p_world_cam0`): `(yaw_0, c_0)` of the module doc, radians and
/// metres. `yaw_0` is 0 when the heading is degenerate (shorter than [`MIN_HEADING`]).
pub fn global_frame(r_world_cam0: DQuat, p_world_cam0: DVec3) -> (f64, DVec3) {
    let away = r_world_cam0 * DVec3::new(0.0, -1.0, 0.0);
    let optical = r_world_cam0 * DVec3::Z;
    let (hx, hy) = (away.x + optical.x, away.y + optical.y);
    let yaw = if libm::hypot(hx, hy) < MIN_HEADING {
        0.0
    } else {
        libm::atan2(hy, hx)
    };
    (yaw, p_world_cam0)
}

/// A world point in the global frame `(yaw_0, c_0)`: `R_z(-yaw_0) * (p_world - c_0)`.
pub fn to_global(p_world: DVec3, yaw0: f64, c0: DVec3) -> DVec3 {
    DQuat::from_rotation_z(-yaw0) * (p_world - c0)
}

/// The inverse of [`to_global`]: `c_0 + R_z(yaw_0) * p`.
pub fn from_global(p: DVec3, yaw0: f64, c0: DVec3) -> DVec3 {
    c0 + DQuat::from_rotation_z(yaw0) * p
}

fn v(p: [f32; 3]) -> DVec3 {
    DVec3::new(p[0] as f64, p[1] as f64, p[2] as f64)
}

fn f(p: DVec3) -> [f32; 3] {
    [p.x as f32, p.y as f32, p.z as f32]
}

/// The joints in the camera frame, `p_cam = T_cam_world * p_world`, of a camera at
/// `T_world_cam = (r_world_cam, p_world_cam)` (computed in f64, stored in f32).
pub fn camera_frame_joints(joints_world: &Pose, r_world_cam: DQuat, p_world_cam: DVec3) -> Pose {
    let r_cam_world = r_world_cam.inverse();
    let mut out = [[0.0; 3]; J];
    for (o, p) in out.iter_mut().zip(joints_world) {
        *o = f(r_cam_world * (v(*p) - p_world_cam));
    }
    out
}

/// The camera moved by a small rigid offset in its own frame: `T_world_cam * delta` (the rig's
/// `T_head_cam` replaced by `T_head_cam * delta`). Returns `(rotation, position)`.
pub fn offset_camera(
    r_world_cam: DQuat,
    p_world_cam: DVec3,
    delta_rotation: DQuat,
    delta_translation: DVec3,
) -> (DQuat, DVec3) {
    (
        (r_world_cam * delta_rotation).normalize(),
        p_world_cam + r_world_cam * delta_translation,
    )
}

fn check_len(frames: usize) -> Result<(), WindowError> {
    if frames == T {
        Ok(())
    } else {
        Err(WindowError::WrongLength { frames })
    }
}

fn put(w: &mut Window, t: usize, j: usize, p: [f32; 3]) -> Result<(), WindowError> {
    if !p.iter().all(|x| x.is_finite()) {
        return Err(WindowError::NonFinite { frame: t, joint: j });
    }
    w[t][3 * j..3 * j + 3].copy_from_slice(&p);
    Ok(())
}

/// The local window of [`T`] frames of camera-frame joints.
pub fn local_window(joints_cam: &[Pose]) -> Result<Window, WindowError> {
    check_len(joints_cam.len())?;
    let mut w = [[0.0; C]; T];
    for (t, pose) in joints_cam.iter().enumerate() {
        for (j, p) in pose.iter().enumerate() {
            put(&mut w, t, j, *p)?;
        }
    }
    Ok(w)
}

/// The global window of [`T`] frames of world joints, in the global frame of the first camera
/// `T_world_cam0 = (r_world_cam0, p_world_cam0)`.
pub fn global_window(
    joints_world: &[Pose],
    r_world_cam0: DQuat,
    p_world_cam0: DVec3,
) -> Result<Window, WindowError> {
    check_len(joints_world.len())?;
    if !(r_world_cam0.is_finite() && p_world_cam0.is_finite()) {
        return Err(WindowError::NonFinite { frame: 0, joint: 0 });
    }
    let (yaw0, c0) = global_frame(r_world_cam0, p_world_cam0);
    let mut w = [[0.0; C]; T];
    for (t, pose) in joints_world.iter().enumerate() {
        for (j, p) in pose.iter().enumerate() {
            if !p.iter().all(|x| x.is_finite()) {
                return Err(WindowError::NonFinite { frame: t, joint: j });
            }
            put(&mut w, t, j, f(to_global(v(*p), yaw0, c0)))?;
        }
    }
    Ok(w)
}

/// Swaps left and right joints and negates one axis.
fn mirror_axis(w: &Window, axis: usize) -> Window {
    let mut out = [[0.0; C]; T];
    for (o, row) in out.iter_mut().zip(w) {
        for j in 0..J {
            let m = MIRROR[j];
            for a in 0..3 {
                let x = row[3 * m + a];
                o[3 * j + a] = if a == axis { -x } else { x };
            }
        }
    }
    out
}

/// The left-right mirror of a local window: camera x negated, left and right joints swapped.
/// An involution.
pub fn mirror_local(w: &Window) -> Window {
    mirror_axis(w, 0)
}

/// The left-right mirror of a global window: y negated (reflection across the vertical plane
/// of the first camera's heading), left and right joints swapped. An involution.
pub fn mirror_global(w: &Window) -> Window {
    mirror_axis(w, 1)
}

/// A global window rotated by `angle` radians about the vertical axis through `c_0`: the
/// window of the same motion with the first camera's heading perturbed by `-angle`.
pub fn rotate_yaw(w: &Window, angle: f64) -> Window {
    let (s, c) = libm::sincos(angle);
    let mut out = *w;
    for row in out.iter_mut() {
        for j in 0..J {
            let (x, y) = (row[3 * j] as f64, row[3 * j + 1] as f64);
            row[3 * j] = (c * x - s * y) as f32;
            row[3 * j + 1] = (s * x + c * y) as f32;
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A deterministic, non-symmetric moving figure: a walking-ish pose drifting forward with a
    /// turning camera that pitches down (frame-dependent numbers, no randomness needed).
    fn sequence() -> ([Pose; T], [(DQuat, DVec3); T]) {
        let mut joints = [[[0.0f32; 3]; J]; T];
        let mut cams = [(DQuat::IDENTITY, DVec3::ZERO); T];
        for t in 0..T {
            let tf = t as f64;
            for (j, p) in joints[t].iter_mut().enumerate() {
                let jf = j as f64;
                *p = [
                    (0.3 * tf + 0.05 * jf + 0.02 * (jf * 1.7 + tf).sin()) as f32,
                    (1.0 + 0.1 * jf.cos() + 0.01 * tf) as f32,
                    (1.5 - 0.1 * jf + 0.03 * (tf * 0.9).cos()) as f32,
                ];
            }
            // Camera looking down the body (optical axis -z tipped forward), turning slowly.
            let look_down = DQuat::from_rotation_x(-core::f64::consts::PI * 0.75 - 0.05 * tf);
            let turn = DQuat::from_rotation_z(0.4 + 0.03 * tf);
            cams[t] = (
                (turn * look_down).normalize(),
                DVec3::new(0.3 * tf, 1.0, 1.7),
            );
        }
        (joints, cams)
    }

    fn max_abs_diff(a: &Window, b: &Window) -> f32 {
        a.iter()
            .flatten()
            .zip(b.iter().flatten())
            .map(|(x, y)| (x - y).abs())
            .fold(0.0, f32::max)
    }

    #[test]
    fn heading_is_forward_for_a_downward_camera_pitching_up_or_down() {
        // Camera in a head facing +y_world: x_cam = -x_world (wearer's right when facing +y is
        // +x... choose the head facing +x): build R_world_cam from its columns.
        // Head facing +x_world, camera looking straight down: z_cam = -z_w, y_cam (towards the
        // body) = -x_w, x_cam (wearer's right) = -y_w; -y_cam = +x_w forward.
        let cols = |x: DVec3, y: DVec3, z: DVec3| {
            DQuat::from_mat3(&glam::DMat3::from_cols(x, y, z)).normalize()
        };
        let straight_down = cols(-DVec3::Y, -DVec3::X, -DVec3::Z);
        let (yaw, c0) = global_frame(straight_down, DVec3::new(1.0, 2.0, 3.0));
        assert!(yaw.abs() < 1e-12, "yaw {yaw}");
        assert_eq!(c0, DVec3::new(1.0, 2.0, 3.0));
        // Looking straight ahead (head pitched up 90 deg): z_cam = +x_w, y_cam = -z_w.
        let ahead = cols(-DVec3::Y, -DVec3::Z, DVec3::X);
        assert!(global_frame(ahead, DVec3::ZERO).0.abs() < 1e-12);
        // Any pitch in between, and the whole rig turned by 2 rad, gives yaw 2.
        for k in 0..=8 {
            let pitch = DQuat::from_rotation_y(-(k as f64) * core::f64::consts::FRAC_PI_2 / 8.0);
            let r = DQuat::from_rotation_z(2.0) * pitch * straight_down;
            let (yaw, _) = global_frame(r, DVec3::ZERO);
            assert!((yaw - 2.0).abs() < 1e-9, "pitch step {k}: yaw {yaw}");
        }
        // Degenerate heading (camera looking up and back): defined, zero.
        let s = core::f64::consts::FRAC_1_SQRT_2;
        let up_back = cols(DVec3::Y, DVec3::new(-s, 0.0, -s), DVec3::new(-s, 0.0, s));
        assert_eq!(global_frame(up_back, DVec3::ZERO).0, 0.0);
    }

    #[test]
    fn global_window_is_invariant_to_yaw_and_translation_of_the_world() {
        let (joints, cams) = sequence();
        let w = global_window(&joints, cams[0].0, cams[0].1).unwrap();
        for (yaw, shift) in [
            (0.7, DVec3::new(3.0, -2.0, 0.5)),
            (-3.0, DVec3::new(-10.0, 4.0, 0.0)),
            (core::f64::consts::PI, DVec3::ZERO),
        ] {
            let q = DQuat::from_rotation_z(yaw);
            let mut moved = joints;
            for pose in moved.iter_mut() {
                for p in pose.iter_mut() {
                    *p = f(q * v(*p) + shift);
                }
            }
            let (r0, c0) = (q * cams[0].0, q * cams[0].1 + shift);
            let w2 = global_window(&moved, r0, c0).unwrap();
            let d = max_abs_diff(&w, &w2);
            assert!(d < 1e-5, "yaw {yaw}: {d}");
        }
        // The first camera sits at the origin of its global frame: the neck's offset from it
        // equals the world offset rotated, and z (height difference) is untouched.
        let (yaw0, c0) = global_frame(cams[0].0, cams[0].1);
        let neck = v(joints[0][0]);
        assert!(((neck.z - c0.z) as f32 - w[0][2]).abs() < 1e-6);
        let back = from_global(
            DVec3::new(w[3][6] as f64, w[3][7] as f64, w[3][8] as f64),
            yaw0,
            c0,
        );
        assert!(back.distance(v(joints[3][2])) < 1e-6);
    }

    #[test]
    fn mirrors_are_involutions_that_swap_sides() {
        let (joints, cams) = sequence();
        let cam: [Pose; T] =
            core::array::from_fn(|t| camera_frame_joints(&joints[t], cams[t].0, cams[t].1));
        let wl = local_window(&cam).unwrap();
        let wg = global_window(&joints, cams[0].0, cams[0].1).unwrap();
        assert_eq!(mirror_local(&mirror_local(&wl)), wl);
        assert_eq!(mirror_global(&mirror_global(&wg)), wg);
        let ml = mirror_local(&wl);
        assert_ne!(ml, wl);
        // Right wrist (3) of the mirror is the left wrist (6) with x negated.
        assert_eq!(ml[4][9], -wl[4][18]);
        assert_eq!(ml[4][10], wl[4][19]);
        // The neck maps to itself, x negated.
        assert_eq!(ml[0][0], -wl[0][0]);
        let mg = mirror_global(&wg);
        assert_eq!(mg[2][3 * 7 + 1], -wg[2][3 * 11 + 1]);
        assert_eq!(mg[2][3 * 7], wg[2][3 * 11]);
    }

    #[test]
    fn mirrors_are_the_windows_of_the_mirrored_world() {
        let (joints, cams) = sequence();
        let (yaw0, c0) = global_frame(cams[0].0, cams[0].1);
        // Reflection across the vertical plane through c0 containing the heading.
        let n = DVec3::new(-yaw0.sin(), yaw0.cos(), 0.0);
        let reflect = |p: DVec3| p - 2.0 * (p - c0).dot(n) * n;
        let reflect_dir = |d: DVec3| d - 2.0 * d.dot(n) * n;
        let mut mj = [[[0.0f32; 3]; J]; T];
        let mut mc = cams;
        for t in 0..T {
            for j in 0..J {
                mj[t][j] = f(reflect(v(joints[t][MIRROR[j]])));
            }
            // Mirrored camera: axes reflected, x flipped to stay right-handed.
            let r = cams[t].0;
            let x = -reflect_dir(r * DVec3::X);
            let y = reflect_dir(r * DVec3::Y);
            let z = reflect_dir(r * DVec3::Z);
            mc[t] = (
                DQuat::from_mat3(&glam::DMat3::from_cols(x, y, z)).normalize(),
                reflect(cams[t].1),
            );
        }
        let wg = global_window(&joints, cams[0].0, cams[0].1).unwrap();
        let wg_m = global_window(&mj, mc[0].0, mc[0].1).unwrap();
        assert!(max_abs_diff(&mirror_global(&wg), &wg_m) < 1e-5);
        let cam: [Pose; T] =
            core::array::from_fn(|t| camera_frame_joints(&joints[t], cams[t].0, cams[t].1));
        let cam_m: [Pose; T] =
            core::array::from_fn(|t| camera_frame_joints(&mj[t], mc[t].0, mc[t].1));
        let wl = local_window(&cam).unwrap();
        let wl_m = local_window(&cam_m).unwrap();
        assert!(max_abs_diff(&mirror_local(&wl), &wl_m) < 1e-5);
    }

    #[test]
    fn heading_perturbation_rotates_about_the_first_camera() {
        let (joints, cams) = sequence();
        let wg = global_window(&joints, cams[0].0, cams[0].1).unwrap();
        // Rotating the first camera by -a about z_world (heading -a) equals rotate_yaw(a).
        let a = 0.1;
        let r0 = DQuat::from_rotation_z(-a) * cams[0].0;
        let w_turned = global_window(&joints, r0, cams[0].1).unwrap();
        assert!(max_abs_diff(&rotate_yaw(&wg, a), &w_turned) < 1e-5);
        assert!(max_abs_diff(&rotate_yaw(&rotate_yaw(&wg, a), -a), &wg) < 1e-5);
        // Heights are kept.
        let r = rotate_yaw(&wg, 1.0);
        for t in 0..T {
            for j in 0..J {
                assert_eq!(r[t][3 * j + 2], wg[t][3 * j + 2]);
            }
        }
    }

    #[test]
    fn camera_offset_moves_the_joints_by_the_inverse_offset() {
        let (joints, cams) = sequence();
        let dr = DQuat::from_rotation_y(3f64.to_radians());
        let dt = DVec3::new(0.01, 0.0, -0.005);
        let (r2, p2) = offset_camera(cams[0].0, cams[0].1, dr, dt);
        let a = camera_frame_joints(&joints[0], cams[0].0, cams[0].1);
        let b = camera_frame_joints(&joints[0], r2, p2);
        for j in 0..J {
            // p_cam' = delta^-1 * p_cam
            let want = dr.inverse() * (v(a[j]) - dt);
            assert!(want.distance(v(b[j])) < 1e-5);
        }
        let (ri, pi) = offset_camera(cams[0].0, cams[0].1, DQuat::IDENTITY, DVec3::ZERO);
        assert_eq!(camera_frame_joints(&joints[0], ri, pi), a);
    }

    #[test]
    fn bad_input_is_named() {
        let (mut joints, cams) = sequence();
        assert_eq!(
            local_window(&joints[..9]),
            Err(WindowError::WrongLength { frames: 9 })
        );
        assert_eq!(
            global_window(&joints[..0], cams[0].0, cams[0].1),
            Err(WindowError::WrongLength { frames: 0 })
        );
        joints[6][13][1] = f32::NAN;
        assert_eq!(
            local_window(&joints),
            Err(WindowError::NonFinite {
                frame: 6,
                joint: 13
            })
        );
        assert_eq!(
            global_window(&joints, cams[0].0, cams[0].1),
            Err(WindowError::NonFinite {
                frame: 6,
                joint: 13
            })
        );
        let (joints, _) = sequence();
        assert_eq!(
            global_window(&joints, cams[0].0, DVec3::new(f64::INFINITY, 0.0, 0.0)),
            Err(WindowError::NonFinite { frame: 0, joint: 0 })
        );
    }

    #[cfg(feature = "tools")]
    #[test]
    fn local_window_matches_the_clip_frames() {
        let path = concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/tests/data/mocap/cmu_001_01_cc3_10s.bvh"
        );
        let clip = crate::tools::mocap::import_path(
            std::path::Path::new(path),
            &crate::tools::mocap::ImportOptions::default(),
        )
        .unwrap();
        assert_eq!(clip.fps, FPS);
        let frames = &clip.frames[37..37 + T];
        let cam: std::vec::Vec<Pose> = frames.iter().map(|f| f.joints_cam).collect();
        let w = local_window(&cam).unwrap();
        for (t, fr) in frames.iter().enumerate() {
            let again = camera_frame_joints(
                &fr.joints_world,
                fr.t_world_cam.rotation,
                fr.t_world_cam.translation,
            );
            for j in 0..J {
                for a in 0..3 {
                    assert_eq!(w[t][3 * j + a], fr.joints_cam[j][a]);
                    assert!((again[j][a] - fr.joints_cam[j][a]).abs() < 2e-6);
                }
            }
        }
        // The global window of real motion: the first camera at the origin facing +x, the
        // neck below and near it (within 40 cm), heights relative to the camera.
        let world: std::vec::Vec<Pose> = frames.iter().map(|f| f.joints_world).collect();
        let r0 = frames[0].t_world_cam;
        let g = global_window(&world, r0.rotation, r0.translation).unwrap();
        let neck = DVec3::new(g[0][0] as f64, g[0][1] as f64, g[0][2] as f64);
        assert!(neck.length() < 0.4 && neck.z < 0.0, "neck {neck}");
        let feet_z = g[0][3 * 10 + 2].min(g[0][3 * 14 + 2]);
        assert!(feet_z < -1.0, "toes {feet_z} m below the camera");
    }
}
