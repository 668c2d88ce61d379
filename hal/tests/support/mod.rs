//! Shared by the hal's tests and the capture bench.
#![allow(dead_code)]
pub mod iio_fake;
