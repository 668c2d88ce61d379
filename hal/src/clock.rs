//! `CLOCK_MONOTONIC`, the time base of every live source: V4L2 buffer timestamps (with
//! `V4L2_BUF_FLAG_TIMESTAMP_MONOTONIC`), IIO scans (with `current_timestamp_clock` set to
//! `monotonic`) and the headset tracker's poses all carry it, so one clock orders them all.
use crate::Clock;

/// `CLOCK_MONOTONIC` in nanoseconds since the kernel's (arbitrary, fixed) origin: never jumps,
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

/// Sleeps until `clock` reads at least `t_ns` (at once when it already does).
pub fn sleep_until(clock: &impl Clock, t_ns: i64) {
    let now = clock.now_ns();
    if t_ns > now {
        std::thread::sleep(std::time::Duration::from_nanos((t_ns - now) as u64));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn monotonic_clock_moves_forward_in_nanoseconds() {
        let c = MonotonicClock;
        let a = c.now_ns();
        sleep_until(&c, a + 2_000_000);
        let b = c.now_ns();
        assert!(b - a >= 2_000_000 && b - a < 2_000_000_000, "{a} -> {b}");
    }
}
