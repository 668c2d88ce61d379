//! The device's clocks.
//!
//! - [`MonotonicClock`]: `CLOCK_MONOTONIC`, the clock V4L2 buffer timestamps and IIO scans carry
//!   (when their timestamp clock is set to `monotonic`) and the headset's tracker stamps its
//!   poses with, so one time base covers every input. The live loop runs on it; every loop also
//!   times its ticks with it.
//! - A recording's own clock is the hal's [`crate::hal::recording::ReplayClock`]: it stands at
//!   the capture time of the frame being replayed.
use crate::hal::Clock;

/// `CLOCK_MONOTONIC`, in nanoseconds since the kernel's (arbitrary, fixed) origin: never jumps,
/// never goes back, the same clock for every process on the board.
#[derive(Clone, Copy, Debug, Default)]
pub struct MonotonicClock;

impl Clock for MonotonicClock {
    fn now_ns(&self) -> i64 {
        let t = rustix::time::clock_gettime(rustix::time::ClockId::Monotonic);
        t.tv_sec
            .saturating_mul(1_000_000_000)
            .saturating_add(t.tv_nsec)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn monotonic_clock_moves_forward_in_nanoseconds() {
        let c = MonotonicClock;
        let a = c.now_ns();
        std::thread::sleep(std::time::Duration::from_millis(2));
        let b = c.now_ns();
        assert!(b - a >= 2_000_000 && b - a < 2_000_000_000, "{a} -> {b}");
    }
}
