//! The simulator: recorded sessions from real human motion, with ground truth.
//!
//! Sensors (this part): the continuous camera trajectory every stream is sampled from
//! ([`trajectory`]), the head-mounted IMU ([`imu`]), the monocular visual odometry ([`vo`]) and
//! the convenience that runs them over a clip ([`sensors`]).
pub mod imu;
pub mod sensors;
pub mod trajectory;
pub mod vo;
