//! The device's clocks.
//!
//! - [`MonotonicClock`]: `CLOCK_MONOTONIC` (the hal's), the clock V4L2 buffer timestamps and IIO
//!   scans carry (when their timestamp clock is set to `monotonic`) and the headset's tracker
//!   stamps its poses with, so one time base covers every input. The live loop runs on it; every
//!   loop also times its ticks with it.
//! - A recording's own clock is the hal's [`crate::hal::recording::ReplayClock`]: it stands at
//!   the arrival of the frame being replayed.
pub use crate::hal::clock::{MonotonicClock, sleep_until};
