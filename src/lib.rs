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
//! FrameSource ─► preprocess ─► local model (tract, device edge) ─► heatmaps + depths
//!                                  └─► local 3D pose (camera frame) ─► 10-frame segment ring
//!                                        └─► local solve over the motion-VAE latent
//! ImuSource + OdometrySource ─► fusion (ESKF: metric, gravity-aligned camera pose)
//!                                  └─► global pose P_world = T_world_cam · P_cam
//!                                        └─► global solve ─► PoseRecord ─► PoseSink
//! ```
//!
//! ## Roles: core, device, tools
//!
//! The build says which code is which (features, `Cargo.toml`):
//!
//! - **core** (no features, `no_std`, no heap in the per-frame path): everything that runs per
//!   frame on the board.
//!   - [`camera`]: the OCam/Scaramuzza fisheye model (project, unproject, analytic Jacobian),
//!     its validation and the crop map.
//!   - [`skeleton`]: the 15-joint Mo2Cap2 skeleton (order, parents, bones, the `mean3D` pose
//!     and its bone lengths).
//!   - [`local`]: the local model's contract ([`local::LocalModel`]), preprocessing and
//!     heatmap decoding.
//!   - [`prior`]: the local and global sequence-VAE motion priors (encoder mean, decoder and
//!     its forward-mode Jacobian), weights embedded by `build.rs`.
//!   - [`solve`]: the fixed-iteration Levenberg-Marquardt segment solver over a prior's latent.
//!   - [`fusion`]: the visual-inertial ESKF (IMU + monocular VO to a metric, gravity-aligned
//!     camera pose with covariance and health), one file per concern.
//!   - [`pipeline`]: `Pipeline::step(now, inputs)`, sans-IO: the segment ring, the segment
//!     solve in stages ([`pipeline::segment`]), the ledger of one record per frame.
//!   - [`metrics`]: the paper's metrics (MPJPE, PA-, BA-, Global MPJPE), jitter, foot skate,
//!     camera-trajectory error.
//!   - [`geometry`]: rigid and similarity alignment (Umeyama); [`manifest`]: the artifacts of
//!     `models/` this build embeds, as `build.rs` checked them.
//! - **device** (feature `device`, std, on the board): `device` — the one loop over the hal
//!   traits (`device::run`; `egopose replay` is it over a recording), the sinks, the clock,
//!   the tract runner, calibration loaders, the pose CSV and TUM formats, settings by name,
//!   and the hal's recording backend. A device build links none of the tools.
//! - **tools** (feature `tools`, std, on a workstation): `tools` — the simulator, mocap
//!   import, evaluation tables and plots, training-data export, the truth oracles that plug
//!   into the loop through the core's traits.
//!
//! The core never names a driver, a file or a socket: those sit behind the traits of
//! [`egopose_hal`] (re-exported as [`hal`]) or in the device and tools modules.
//! `cargo build -p egopose --no-default-features` proves the core builds without std, and
//! `cargo build --no-default-features --features device` that the board needs no tool code.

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
//! - No `unsafe` in the core. The crate denies it; the two exceptions are in the device edge:
//!   `device::tract` (a `vzeroupper` after each tract run on x86, module doc there) and
//!   `device::heap` (one `mallopt` call at start-up).
#![cfg_attr(not(feature = "std"), no_std)]
#![deny(unsafe_code)]
#![warn(missing_docs)]

pub use egopose_hal as hal;

pub mod avatar;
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
