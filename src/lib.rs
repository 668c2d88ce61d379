//! # egopose: egocentric full-body pose in a metric, gravity-aligned world frame
//!
//! egopose is firmware for a headset board. A head-mounted, downward-looking fisheye camera sees
//! the wearer's own body; egopose turns that video, the headset's IMU and its visual odometry
//! into the wearer's 15-joint 3D pose in the world, every frame. It implements Wang et al.,
//! ICCV 2021, "Estimating Egocentric 3D Human Pose in Global Space", rebuilt for a device
//! (fixed memory, fixed work per frame, deterministic, streaming).
//!
//! ## Layers, top down
//!
//! ```text
//! FrameSource ─► preprocess ─► local model (tract, std edge) ─► heatmaps + depths
//!                                  └─► local 3D pose (camera frame) ─► 10-frame segment ring
//!                                        └─► local solve over the motion-VAE latent
//! ImuSource + OdometrySource ─► fusion (ESKF: metric, gravity-aligned camera pose)
//!                                  └─► global pose P_world = T_world_cam · P_cam
//!                                        └─► global solve ─► PoseRecord ─► PoseSink
//! ```
//!
//! Modules and what each owns (present now):
//! - [`camera`]: the OCam/Scaramuzza fisheye model (project, unproject, analytic Jacobian) and
//!   its validation; calibration file loaders at the std edge.
//! - [`skeleton`]: the 15-joint Mo2Cap2 skeleton (order, parents, bones, the `mean3D` pose and
//!   its bone lengths).
//! - [`fusion`]: the visual-inertial ESKF (IMU + monocular VO to a metric, gravity-aligned
//!   camera pose with covariance and health).
//! - [`geometry`]: small fixed-size geometry shared by the layers (rigid and similarity
//!   alignment by Umeyama).
//! - [`prior`]: the sequence-VAE motion priors (local and global 10-frame windows).
//! - [`metrics`]: the paper's metrics (MPJPE, PA-, BA-, Global MPJPE) plus jitter and foot skate.
//! - [`prior`]: the local and global sequence-VAE motion priors (encoder mean, decoder and its
//!   forward-mode Jacobian), weights embedded by `build.rs`.
//! - [`solve`]: the fixed-iteration Levenberg-Marquardt segment solver over a prior's latent.
//! - `mocap` (std): real motion capture (BVH, DeepMimic) to 15-joint world trajectories and the
//!   head-mounted camera's pose.
//! - `csv` (std): the pose CSV of the evaluation contract; `tum` (std): TUM trajectory files.
//! - `plot` (std): a bitmap font and plot axes on the `viz` canvas (evaluation figures).
//! - `matv5` (std): a MATLAB Level-5 MAT file reader (`mean3D.mat`, BROAD IMU recordings).
//! - `sim` (std): the simulator: the continuous camera trajectory, the IMU and visual-odometry
//!   models (`sim::sensors` runs them over a clip).
//! - `viz` (std): a small RGB canvas (points, lines, circles) written as PNG, for overlays and
//!   plots.
//! - [`manifest`]: the artifacts of `models/` this build embeds, as `build.rs` checked them
//!   against `models/manifest.toml`.
//! - `hal::recording` (std, in the hal crate): MCAP session files, replayed through the same
//!   source traits as the device.
//!
//! The core never names a driver, a file or a socket: those sit behind the traits of
//! [`egopose_hal`] (re-exported as [`hal`]) or in the std-only modules. `cargo build -p egopose
//! --no-default-features` proves the core builds without std.
//!
//! ## Units, frames and names
//! - Metres, seconds and radians; times in records are integer nanoseconds, named `t_ns`.
//! - Right-handed frames throughout. **World**: z up, gravity along -z, origin and yaw fixed at
//!   start-up. **Camera**: the frame of the calibration (see [`camera`]): +z along the optical
//!   axis (down the body for a head-mounted rig), +x to the wearer's right, +y towards the
//!   wearer's body. **Head**: x left, y up, z forward (anatomical, built from joints).
//! - `T_a_b` is the pose of frame `b` in frame `a`: it maps a point from `b` to `a`
//!   (`p_a = T_a_b * p_b`). `p_cam` is a point in camera coordinates, `p_world` in world ones.
//! - Quaternions are glam's `[x, y, z, w]`.
//! - Joints are in the Mo2Cap2 order of [`skeleton::Joint`].
//!
//! ## Invariants
//! - Capacity is a compile-time fact (const generics, `heapless`); the per-frame path allocates
//!   nothing after start-up.
//! - Time and inputs are passed in; the same inputs give the same outputs, bit for bit.
//! - Every captured frame yields exactly one output record; degraded is a status, never silence.
//! - No `unsafe` in the core. The crate denies it; the one exception is in the std edge,
//!   `local::tract` (a `vzeroupper` after each tract run on x86, module doc there).
#![cfg_attr(not(feature = "std"), no_std)]
#![deny(unsafe_code)]
#![warn(missing_docs)]

pub use egopose_hal as hal;

pub mod camera;
pub mod fusion;
pub mod geometry;
pub mod local;
pub mod manifest;
pub mod metrics;
pub mod pipeline;
pub mod prior;
pub mod skeleton;
pub mod solve;

#[cfg(feature = "device")]
pub mod device;
#[cfg(feature = "tools")]
pub mod tools;
