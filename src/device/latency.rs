//! Capture-to-send latency on the board (`egopose run`): a sink, placed after the others, that
//! reads the device clock when each record has gone out and bins `now − t_ns` (the frame's
//! capture time on the same clock: the V4L2 buffer's timestamp, or a played recording's time
//! moved onto the clock) into a fixed histogram. It allocates once, at start-up.
//!
//! The histogram has [`BIN_NS`] bins up to [`BINS`] · [`BIN_NS`] (1 s); a later record counts
//! in the overflow and in the maximum. Quantiles are the upper edge of their bin (at most
//! 0.1 ms high).
use crate::hal::{Clock, PoseRecord, PoseSink};

/// Width of a bin, ns (0.1 ms).
pub const BIN_NS: i64 = 100_000;
/// Bins: 1 s of latency.
pub const BINS: usize = 10_000;

/// Capture-to-send latencies (module doc).
pub struct LatencySink<C: Clock> {
    clock: C,
    bins: Box<[u32; BINS]>,
    overflow: u64,
    count: u64,
    max_ns: i64,
}

impl<C: Clock> core::fmt::Debug for LatencySink<C> {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("LatencySink")
            .field("count", &self.count)
            .field("max_ns", &self.max_ns)
            .finish_non_exhaustive()
    }
}

impl<C: Clock> LatencySink<C> {
    /// An empty histogram on `clock`.
    pub fn new(clock: C) -> Self {
        LatencySink {
            clock,
            bins: Box::new([0; BINS]),
            overflow: 0,
            count: 0,
            max_ns: 0,
        }
    }

    /// Counts one latency, ns (negative ones, a capture time ahead of the clock, as 0).
    pub fn add(&mut self, ns: i64) {
        let ns = ns.max(0);
        self.count += 1;
        self.max_ns = self.max_ns.max(ns);
        match self.bins.get_mut((ns / BIN_NS) as usize) {
            Some(b) => *b += 1,
            None => self.overflow += 1,
        }
    }

    /// Records counted.
    pub fn count(&self) -> u64 {
        self.count
    }

    /// The `q` quantile (0..=1), ms: the upper edge of its bin; `None` before any record or
    /// when it lies in the overflow.
    pub fn quantile_ms(&self, q: f64) -> Option<f64> {
        if self.count == 0 {
            return None;
        }
        let rank = ((q.clamp(0.0, 1.0) * self.count as f64).ceil() as u64).max(1);
        let mut seen = 0u64;
        for (i, &n) in self.bins.iter().enumerate() {
            seen += u64::from(n);
            if seen >= rank {
                return Some(((i as i64 + 1) * BIN_NS) as f64 * 1e-6);
            }
        }
        None
    }

    /// The largest latency, ms.
    pub fn max_ms(&self) -> f64 {
        self.max_ns as f64 * 1e-6
    }

    /// One line: count, median, p99 and maximum.
    pub fn summary(&self) -> String {
        let q = |q| {
            self.quantile_ms(q)
                .map_or_else(|| "over 1 s".to_string(), |v| format!("{v:.1} ms"))
        };
        if self.count == 0 {
            return "capture-to-send: no records".into();
        }
        format!(
            "capture-to-send over {} records: median {}, p99 {}, max {:.1} ms",
            self.count,
            q(0.5),
            q(0.99),
            self.max_ms()
        )
    }
}

impl<C: Clock> PoseSink for LatencySink<C> {
    type Error = core::convert::Infallible;

    fn send(&mut self, r: &PoseRecord) -> Result<(), Self::Error> {
        let now = self.clock.now_ns();
        self.add(now - r.t_ns);
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    struct Fixed;
    impl Clock for Fixed {
        fn now_ns(&self) -> i64 {
            0
        }
    }

    #[test]
    fn quantiles_are_their_bins_upper_edge_and_late_records_overflow() {
        let mut h = LatencySink::new(Fixed);
        assert_eq!(h.quantile_ms(0.5), None);
        for k in 0..100 {
            h.add(k * 1_000_000 + 50_000); // 0.05, 1.05, ..., 99.05 ms
        }
        assert_eq!(h.count(), 100);
        let close = |a: Option<f64>, b: f64| (a.unwrap() - b).abs() < 1e-9;
        assert!(close(h.quantile_ms(0.5), 49.1), "{:?}", h.quantile_ms(0.5));
        assert!(close(h.quantile_ms(0.99), 98.1));
        assert!(close(h.quantile_ms(1.0), 99.1));
        h.add(5_000_000_000);
        assert_eq!(h.quantile_ms(1.0), None, "the slowest is past the bins");
        assert!((h.max_ms() - 5000.0).abs() < 1e-9);
        assert!(h.summary().contains("over 101 records"), "{}", h.summary());
    }

    #[test]
    fn a_record_is_timed_against_the_clock_when_it_is_sent() {
        let mut h = LatencySink::new(Fixed);
        let rec = PoseRecord {
            seq: 0,
            t_ns: -12_300_000,
            status: crate::hal::TrackStatus::Tracked,
            joints_world: [[0.0; 3]; 15],
            confidence: [1.0; 15],
            visibility: [1.0; 15],
            camera: None,
        };
        h.send(&rec).unwrap();
        assert!((h.max_ms() - 12.3).abs() < 1e-9);
    }
}
