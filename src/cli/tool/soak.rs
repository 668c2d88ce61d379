//! `egopose soak REC.mcap [--frames N] [--seed S] [--fault-every K] [--rss-csv FILE]`: issue 16's
//! soak. The recording is looped into one long session (frame `k` is frame `k mod n` of the
//! file, renumbered `k` and moved on by whole loops in time; each loop's VO poses in a map of
//! their own, as after a VO reset), with a fault at random every K frames on average (the
//! camera's, the IMU's and the VO's, from `egopose_hal::faults`, drawn from the seed) and the
//! noisy detector, through the device's loop, the ESKF and the solver. No output file: a sink
//! checks and counts every record.
//!
//! Checked and printed: exactly one record per captured frame plus one per missing frame (the
//! ledger), no panic, and the resident set size sampled every 10 s of wall time: after a
//! warm-up (the first tenth of the run) its spread must stay within 1 MiB. Exit 1 when either
//! check fails. Deterministic from the seed; a run is re-run, not resumed (docs/reliability.md,
//! "Soak", has its time here).
//!
//! Each loop's seam moves the head from the clip's last pose to its first at once: an attitude
//! step the IMU never measured, so the filter coasts for a while after each seam. The soak's
//! status mix is therefore no measure of accuracy (the fault table is); what it checks is the
//! memory, the ledger and that nothing panics.
use std::cell::Cell;
use std::ffi::OsString;
use std::fmt::Write as _;
use std::io::Write as _;
use std::path::PathBuf;
use std::rc::Rc;
use std::time::Instant;

use anyhow::{Context, Result, bail};
use egopose::camera::Calibration;
use egopose::device::run::{Device, Observer, run as run_loop};
use egopose::device::session::fusion_config;
use egopose::device::sink::SinkSet;
use egopose::fusion::Fusion;
use egopose::hal::faults::{FaultPlan, FaultyFrames, FaultyImu, FaultyVo};
use egopose::hal::recording::Recording;
use egopose::hal::{
    Clock, Frame, FrameSource, ImuSample, ImuSource, OdometrySource, Polled, PoseRecord, PoseSink,
    TrackStatus, VoPose,
};
use egopose::local::{LocalError, LocalModel, LocalOutput};
use egopose::pipeline::{Config, Pipeline, heatmap_ring};
use egopose::tools::sim::detector::{NoisyConfig, NoisyDetector};
use egopose::tools::truth::JointTruth;
use rand::{RngExt, SeedableRng};

const HELP: &str = "\
usage: egopose soak REC.mcap [--frames N] [--seed S] [--fault-every K] [--rss-csv FILE]

The recording looped into one long session with random faults, the noisy detector and the
fused camera through the device's loop; checks the ledger and that the resident set stays flat.
  --frames N        frames to run (default 1000000)
  --seed S          seed of the faults and the detector (default 1)
  --fault-every K   one fault per K frames on average (default 1500: one a minute at 25 Hz)
  --rss-csv FILE    the RSS samples (wall s, frames, RSS KiB)";

pub fn run(args: Vec<OsString>) -> Result<()> {
    use lexopt::prelude::*;
    let mut p = lexopt::Parser::from_args(args);
    let (mut rec_path, mut rss_csv) = (None::<PathBuf>, None::<PathBuf>);
    let (mut frames, mut seed, mut every) = (1_000_000u64, 1u64, 1500u64);
    while let Some(arg) = p.next()? {
        match arg {
            Short('h') | Long("help") => {
                println!("{HELP}");
                return Ok(());
            }
            Long("frames") => frames = p.value()?.parse().context("--frames takes a count")?,
            Long("seed") => seed = p.value()?.parse().context("--seed takes a number")?,
            Long("fault-every") => {
                every = p.value()?.parse().context("--fault-every takes a count")?;
                if every == 0 {
                    bail!("--fault-every must be at least 1");
                }
            }
            Long("rss-csv") => rss_csv = Some(p.value()?.into()),
            Value(v) if rec_path.is_none() => rec_path = Some(v.into()),
            _ => bail!("{}\n{HELP}", arg.unexpected()),
        }
    }
    let rec_path = rec_path.with_context(|| format!("no recording given\n{HELP}"))?;
    let rec =
        Recording::open(&rec_path).with_context(|| format!("opening {}", rec_path.display()))?;
    if rec.frame_count() < 20 || rec.ground_truth().len() < rec.frame_count() {
        bail!(
            "{}: the soak needs a recording with at least 20 frames and their ground truth (egopose sim)",
            rec_path.display()
        );
    }
    let session = rec.session().cloned().unwrap_or_default();
    let fusion = fusion_config(&session).map_err(|e| anyhow::anyhow!("{e}"))?;
    let calib = Calibration::default_egowholemocap();
    let lp = Looped::new(&rec);
    let spec = fault_spec(frames, every, lp.period_ns, seed);
    let plan = FaultPlan::parse(&spec, seed).map_err(|e| anyhow::anyhow!("{e}"))?;
    eprintln!(
        "soak: {} looped ({} frames, {:.1} s per loop) to {frames} frames ({:.1} h of session); {} faults, seed {seed}",
        rec_path.display(),
        lp.n,
        lp.span_ns as f64 * 1e-9,
        frames as f64 * lp.period_ns as f64 * 1e-9 / 3600.0,
        spec.split(',').count()
    );

    let truth = JointTruth::from_ground_truth(rec.ground_truth());
    let detector = Modulo {
        inner: NoisyDetector::new(&calib, NoisyConfig::MO2CAP2, seed, truth),
        n: lp.n,
    };
    // The offline setting (hop 5): five times fewer solves than the board's hop 1, so that a
    // million frames take minutes; the loop and its memory are the same.
    let cfg = Config {
        frame_period_ns: lp.period_ns,
        ..Config::DEFAULT
    };
    let mut ring = heatmap_ring();
    let mut pipe = Box::new(Pipeline::new(
        &cfg,
        &calib,
        detector,
        Fusion::new(&fusion),
        &mut ring,
    ));
    let clock = Rc::new(Cell::new(i64::MIN));
    let mut dev = Device {
        frames: FaultyFrames::new(
            LoopFrames {
                lp: lp.clone(),
                next: 0,
                total: frames,
                clock: Rc::clone(&clock),
            },
            plan.clone(),
        ),
        imu: FaultyImu::new(
            LoopImu {
                lp: lp.clone(),
                next: 0,
            },
            plan.clone(),
        ),
        vo: FaultyVo::new(
            LoopVo {
                lp: lp.clone(),
                next: 0,
            },
            plan,
        ),
        clock: SoakClock(clock),
    };
    let mut check = Check::default();
    let started = Instant::now();
    let mut obs = Sampler {
        started,
        last: started,
        total: frames,
        samples: Vec::with_capacity(100_000),
    };
    let outcome = {
        let mut sinks = SinkSet::new();
        sinks.add("check", &mut check);
        run_loop(
            &mut dev,
            &mut pipe,
            &mut sinks,
            &egopose::device::clock::MonotonicClock,
            &mut obs,
        )
    };
    obs.sample(outcome.frames);
    eprintln!();
    let c = *pipe.counters();
    let wall = started.elapsed().as_secs_f64();

    let mut s = String::new();
    let fc = dev.frames.counts();
    writeln!(
        s,
        "frames handed out {} (of {frames} captured: {} dropped, {} stalled, {} duplicated, {} black, {} white, {} wrong size, {} back in time); IMU samples dropped {}, changed {}; VO poses dropped {}",
        outcome.frames,
        fc.dropped,
        fc.stalled,
        fc.duplicated,
        fc.black,
        fc.white,
        fc.wrong_size,
        fc.back,
        dev.imu.counts.0,
        dev.imu.counts.1,
        dev.vo.counts.0
    )?;
    let ledger_ok = check.records == outcome.frames + c.gap_frames
        && check.records == c.records
        && check.records == outcome.records;
    writeln!(
        s,
        "ledger: frames {} + gap frames {} = {}; records {} ({}), {}",
        outcome.frames,
        c.gap_frames,
        outcome.frames + c.gap_frames,
        check.records,
        check.by_status(),
        if ledger_ok {
            "consistent"
        } else {
            "INCONSISTENT"
        }
    )?;
    let fk = pipe.tracker().counters();
    writeln!(
        s,
        "fusion: IMU samples {}, gaps {}, saturated {}, non-finite {}, out of order {}; VO used {} of {}, rejected {}; maps {}, navigation resets {}, consistency alarms {}, filter restarts {}",
        fk.imu_samples,
        fk.imu_gaps,
        fk.imu_saturated,
        fk.imu_non_finite,
        fk.imu_out_of_order,
        fk.vo_used,
        fk.vo_received,
        fk.vo_rejected,
        fk.vo_resets,
        fk.nav_resets,
        fk.nis_alarms,
        fk.filter_resets
    )?;
    let warm = obs.samples.len() / 10;
    let after: Vec<u64> = obs.samples.iter().skip(warm.max(1)).map(|x| x.2).collect();
    let (lo, hi) = (
        after.iter().copied().min().unwrap_or(0),
        after.iter().copied().max().unwrap_or(0),
    );
    let rss_ok = after.len() >= 2 && hi - lo <= 1024;
    writeln!(
        s,
        "RSS: {} samples every 10 s; after the warm-up ({} samples) {:.2} to {:.2} MiB, spread {} KiB ({}); peak {}",
        obs.samples.len(),
        warm.max(1),
        lo as f64 / 1024.0,
        hi as f64 / 1024.0,
        hi.saturating_sub(lo),
        if rss_ok {
            "flat within 1 MiB"
        } else if after.len() < 2 {
            "too short a run to judge"
        } else {
            "NOT flat"
        },
        egopose::device::peak_rss_kib().map_or("unknown".into(), |k| format!(
            "{:.1} MiB",
            k as f64 / 1024.0
        ))
    )?;
    writeln!(
        s,
        "{:.0} frames/s ({:.0} s wall), frame errors {}",
        outcome.frames as f64 / wall.max(1e-9),
        wall,
        outcome.frame_errors
    )?;
    print!("{s}");
    if let Some(path) = &rss_csv {
        let mut f = std::io::BufWriter::new(
            std::fs::File::create(path).with_context(|| format!("creating {}", path.display()))?,
        );
        writeln!(f, "wall_s,frames,rss_kib")?;
        for (t, n, r) in &obs.samples {
            writeln!(f, "{t:.1},{n},{r}")?;
        }
        f.flush()?;
    }
    if !ledger_ok {
        bail!("the ledger does not add up");
    }
    if after.len() >= 2 && !rss_ok {
        bail!("the resident set grew by {} KiB after the warm-up", hi - lo);
    }
    Ok(())
}

/// A random fault plan over `frames` frames: one fault per `every` frames on average, each one
/// of the camera's (a 30-frame outage, a duplicate, black or white, wrong size, a timestamp
/// going back, a stall), the IMU's (a gap, saturation, NaN, out of order) or the VO's (lost, at
/// 5 Hz), plus 1 % of the frames dropped at random.
fn fault_spec(frames: u64, every: u64, period_ns: i64, seed: u64) -> String {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed ^ 0x50a4);
    let mut items = vec!["drop~0.01".to_string()];
    let mut k = 0u64;
    loop {
        k += rng.random_range(every / 2..=every + every / 2).max(1);
        if k >= frames {
            break;
        }
        let t = k as f64 * period_ns as f64 * 1e-9;
        items.push(match rng.random_range(0..12) {
            0 => format!("drop@{k}+30"),
            1 => format!("dup@{k}"),
            2 => format!("black@{k}+10"),
            3 => format!("white@{k}+10"),
            4 => format!("size@{k}+5"),
            5 => format!("back@{k}"),
            6 => format!("stall@{k}+10"),
            7 => format!("imu-gap@{t:.3}+1"),
            8 => format!("imu-sat@{t:.3}+0.5"),
            9 => format!("imu-nan@{t:.3}+0.1"),
            10 => format!("vo-lost@{t:.3}+2"),
            _ => format!("vo-rate@{t:.3}+3:5"),
        });
    }
    items.join(",")
}

/// The recording as loops: `n` frames `period_ns` apart, each loop `span_ns` after the last.
#[derive(Clone)]
struct Looped<'r> {
    rec: &'r Recording,
    n: u64,
    period_ns: i64,
    span_ns: i64,
}

impl<'r> Looped<'r> {
    fn new(rec: &'r Recording) -> Self {
        let n = rec.frame_count() as u64;
        let t = |i: usize| rec.frame(i).map_or(0, |f| f.t_ns());
        let period_ns = ((t(n as usize - 1) - t(0)) / (n as i64 - 1)).max(1);
        // A loop lasts as long as its longest stream, plus one period.
        let first = t(0);
        let last = [
            t(n as usize - 1),
            rec.imu().last().map_or(first, |s| s.t_ns),
            rec.vo_received_ns().last().copied().unwrap_or(first),
        ]
        .into_iter()
        .max()
        .unwrap_or(first);
        let span_ns = (last - first) / period_ns * period_ns + 2 * period_ns;
        Looped {
            rec,
            n,
            period_ns,
            span_ns,
        }
    }
}

struct LoopFrames<'r> {
    lp: Looped<'r>,
    next: u64,
    total: u64,
    clock: Rc<Cell<i64>>,
}

impl FrameSource for LoopFrames<'_> {
    type Error = core::convert::Infallible;
    fn next_frame<R>(&mut self, f: impl FnOnce(&Frame<'_>) -> R) -> Result<Option<R>, Self::Error> {
        if self.next >= self.total {
            return Ok(None);
        }
        let (k, i) = (self.next / self.lp.n, self.next % self.lp.n);
        let fr = self.lp.rec.frame(i as usize).expect("i < n");
        let t = fr.t_ns() + k as i64 * self.lp.span_ns;
        self.clock.set(self.clock.get().max(t));
        let seq = self.next;
        self.next += 1;
        Ok(Some(f(&fr.with_header(seq, t))))
    }
}

struct LoopImu<'r> {
    lp: Looped<'r>,
    next: u64,
}

impl Looped<'_> {
    /// Item `next` of the looped stream `items`: the item, its index in the file, the loop
    /// count and its time shift, ns (`None` for an empty stream).
    fn nth<T: Copy>(&self, items: &[T], next: u64) -> Option<(T, usize, u64, i64)> {
        let m = items.len() as u64;
        (m > 0).then(|| {
            let (k, i) = (next / m, (next % m) as usize);
            (items[i], i, k, k as i64 * self.span_ns)
        })
    }
}

impl ImuSource for LoopImu<'_> {
    type Error = core::convert::Infallible;
    fn poll_imu(&mut self, until_ns: i64) -> Result<Polled<ImuSample>, Self::Error> {
        let Some((mut s, _, _, shift)) = self.lp.nth(self.lp.rec.imu(), self.next) else {
            return Ok(Polled::Ended);
        };
        s.t_ns += shift;
        if s.t_ns > until_ns {
            return Ok(Polled::NotYet);
        }
        self.next += 1;
        Ok(Polled::Ready(s))
    }
}

struct LoopVo<'r> {
    lp: Looped<'r>,
    next: u64,
}

impl OdometrySource for LoopVo<'_> {
    type Error = core::convert::Infallible;
    fn poll_vo(&mut self, until_ns: i64) -> Result<Polled<VoPose>, Self::Error> {
        let Some((mut v, i, k, shift)) = self.lp.nth(self.lp.rec.vo(), self.next) else {
            return Ok(Polled::Ended);
        };
        if self.lp.rec.vo_received_ns()[i] + shift > until_ns {
            return Ok(Polled::NotYet);
        }
        v.t_ns += shift;
        // Each loop is a new VO map (the camera is elsewhere in the old one).
        v.map_id = v.map_id.wrapping_add((k as u32).wrapping_mul(1000));
        self.next += 1;
        Ok(Polled::Ready(v))
    }
}

struct SoakClock(Rc<Cell<i64>>);

impl Clock for SoakClock {
    fn now_ns(&self) -> i64 {
        self.0.get()
    }
}

/// The noisy detector of frame `seq mod n` (the looped frame's truth).
struct Modulo<M> {
    inner: M,
    n: u64,
}

impl<M: LocalModel> LocalModel for Modulo<M> {
    fn infer(&mut self, frame: &Frame<'_>, out: &mut LocalOutput) -> Result<(), LocalError> {
        self.inner
            .infer(&frame.with_header(frame.seq() % self.n, frame.t_ns()), out)
    }

    fn confidence_map(&self) -> Option<&egopose::local::ConfidenceMap> {
        self.inner.confidence_map()
    }
}

/// Counts every record by status; nothing is kept.
#[derive(Default)]
struct Check {
    records: u64,
    tracked: u64,
    coasting: u64,
    invalid: u64,
}

impl Check {
    fn by_status(&self) -> String {
        format!(
            "tracked {}, coasting {}, invalid {}",
            self.tracked, self.coasting, self.invalid
        )
    }
}

impl PoseSink for Check {
    type Error = core::convert::Infallible;
    fn send(&mut self, r: &PoseRecord) -> Result<(), Self::Error> {
        self.records += 1;
        match r.status {
            TrackStatus::Tracked => self.tracked += 1,
            TrackStatus::Coasting => self.coasting += 1,
            TrackStatus::Invalid(_) => self.invalid += 1,
        }
        Ok(())
    }
}

/// Samples the resident set every 10 s of wall time and shows progress.
struct Sampler {
    started: Instant,
    last: Instant,
    total: u64,
    /// (wall s, frames, RSS KiB).
    samples: Vec<(f64, u64, u64)>,
}

impl Sampler {
    fn sample(&mut self, frames: u64) {
        let rss = egopose::device::current_rss_kib().unwrap_or(0);
        self.samples
            .push((self.started.elapsed().as_secs_f64(), frames, rss));
    }
}

impl Observer for Sampler {
    fn frame_done(&mut self, frames: u64, _step_ns: i64) {
        if frames.is_multiple_of(256) && self.last.elapsed().as_secs_f64() >= 10.0 {
            self.last = Instant::now();
            self.sample(frames);
            let wall = self.started.elapsed().as_secs_f64();
            let rate = frames as f64 / wall.max(1e-9);
            eprint!(
                "\rsoak: {frames}/{} frames, {rate:.0} frames/s, RSS {:.2} MiB, eta {:.0} s ",
                self.total,
                self.samples.last().map_or(0, |s| s.2) as f64 / 1024.0,
                (self.total - frames.min(self.total)) as f64 / rate.max(1e-9)
            );
        }
    }
}
