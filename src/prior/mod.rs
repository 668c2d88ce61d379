//! The sequence-VAE motion priors of the method (local and global) and what they are built from.
//!
//! Both priors model windows of [`window::T`] = 10 consecutive frames (25 fps) of the 15 Mo2Cap2
//! joints, flattened to [`window::C`] = 45 features per frame (`c = 3 * joint + axis`):
//! - **local**: joints in the head-mounted camera frame (metres), as the local pose estimator sees
//!   them;
//! - **global**: joints in a world frame anchored at the window's first camera, gravity kept
//!   ([`window::global_frame`]).
//!
//! [`window`] builds those windows from frames (and their left-right mirror, heading and
//! camera-offset augmentations); the same code cuts the training data (`egopose prior windows`)
//! and the device's segments, so training and inference can not drift apart.
pub mod window;
