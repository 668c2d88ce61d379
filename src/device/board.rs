//! The board's composition: what `egopose run` and `egopose record capture` put together from
//! the configuration ([`super::config`]) and the live sources ([`super::live`]).
//!
//! [`run`]: the sources, the shipped CNN in tract (f32), the ESKF configured from the file, the
//! pipeline, through the one loop ([`super::run`]) into the pose CSV and, with a recording, the
//! tee of every input. A health line each second (stderr): frame rate, queue depths, drops and
//! the records' statuses. It ends when the frames end (a recording played live), after the
//! duration, or when `stop` is set (SIGINT / SIGTERM in the binary): the loop flushes the frames
//! still waiting, the capture threads stop, the recording is finished.
//!
//! [`capture`]: the same sources into a recording only (bring-up, data collection): every frame,
//! IMU sample and VO pose with the time the sensor gave it and the time it arrived.

use std::cell::Cell;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use heapless::spsc::Queue;

use super::avatar_out::AvatarOutputs;
use super::clock::MonotonicClock;
use super::config::{Config, Source};
use super::latency::LatencySink;
use super::live::{
    Both, Camera, CaptureStats, IMU_QUEUE, Imu, NoSamples, PacedFrames, PacedSamples, Queued, Tee,
    VO_QUEUE, Vo, offset_of, spawn_imu, spawn_vo,
};
use super::run::{Device, Fault, Observer, Outcome, run as run_loop};
use super::sink::{CsvSink, SinkSet};
use super::tract::{LOCAL_PRECISION_KEY, Precision, load_embedded};
use crate::camera::Calibration;
use crate::fusion::Fusion;
use crate::hal::iio::{IioConfig, IioDevice, IioImu};
use crate::hal::recording::{Recording, RecordingWriter, SessionInfo};
use crate::hal::udp::UdpVo;
use crate::hal::v4l::{V4l2Camera, V4l2Config};
use crate::hal::{
    Clock, Frame, FrameSource, ImuSample, ImuSource, OdometrySource, Polled, PoseRecord, PoseSink,
    TrackStatus, VoPose,
};
use crate::pipeline::{Pipeline, heatmap_ring};

/// What to run.
#[derive(Clone, Debug)]
pub struct RunOptions {
    /// The configuration (sources already overridden by the command line).
    pub config: Config,
    /// The IIO character device(s), comma-separated (`--imu-dev`); default `/dev/<dir name>`.
    pub imu_dev: Option<String>,
    /// The pose CSV.
    pub out: Option<PathBuf>,
    /// The recording tee.
    pub record: Option<PathBuf>,
    /// Stop after this long.
    pub duration_s: Option<f64>,
    /// Print the health line each second.
    pub health: bool,
    /// Send each record's avatar frame over VMC to this `HOST:PORT` ([`super::vmc`]).
    pub vmc: Option<String>,
    /// Write each record as a JSON line to this file or `udp:HOST:PORT` ([`super::jsonl`]).
    pub jsonl: Option<String>,
    /// Write the avatar as a BVH motion file here ([`super::bvh`]).
    pub bvh: Option<PathBuf>,
}

/// How a run went.
#[derive(Clone, Debug)]
pub struct RunSummary {
    /// The loop's tally.
    pub outcome: Outcome,
    /// Records by status: tracked, coasting, invalid.
    pub statuses: [u64; 3],
    /// IMU and VO capture: pushed, dropped, rejected, errors.
    pub imu: [u64; 4],
    /// See [`RunSummary::imu`].
    pub vo: [u64; 4],
    /// Wall time, s.
    pub wall_s: f64,
    /// The VMC sender's closing line, when there was one.
    pub vmc: Option<String>,
    /// Capture-to-send latency: median, p99, max ([`super::latency`]).
    pub latency: String,
}

/// The recordings the `mcap:` sources play, loaded once (one offset per file).
struct Played {
    recs: Vec<(PathBuf, Recording, i64)>,
}

impl Played {
    fn load(sources: &[&Source], start_ns: i64) -> Result<Played> {
        let mut recs: Vec<(PathBuf, Recording, i64)> = Vec::new();
        for s in sources {
            if let Source::Mcap(p) = s
                && !recs.iter().any(|(q, _, _)| q == p)
            {
                let rec = Recording::open(p).with_context(|| format!("mcap:{}", p.display()))?;
                if let Some(d) = rec.damage() {
                    log::warn!(
                        "mcap:{}: damaged, playing the intact prefix: {d}",
                        p.display()
                    );
                }
                let off = offset_of(&rec, start_ns);
                recs.push((p.clone(), rec, off));
            }
        }
        Ok(Played { recs })
    }

    fn get(&self, p: &Path) -> (&Recording, i64) {
        let (_, r, o) = self
            .recs
            .iter()
            .find(|(q, _, _)| q == p)
            .expect("loaded above");
        (r, *o)
    }
}

/// The character devices of `dirs`: `--imu-dev` / `imu.dev`, or `/dev/<dir name>`.
fn iio_devs(dirs: &[PathBuf], given: Option<&str>) -> Result<Vec<PathBuf>> {
    match given {
        Some(g) => {
            let v: Vec<PathBuf> = g.split(',').map(PathBuf::from).collect();
            if v.len() != dirs.len() {
                bail!(
                    "--imu-dev {g:?}: {} character devices for {} IIO directories",
                    v.len(),
                    dirs.len()
                );
            }
            Ok(v)
        }
        None => dirs
            .iter()
            .map(|d| {
                d.file_name()
                    .map(|n| Path::new("/dev").join(n))
                    .with_context(|| format!("iio:{}: no directory name", d.display()))
            })
            .collect(),
    }
}

fn open_iio(cfg: &Config, dirs: &[PathBuf], imu_dev: Option<&str>) -> Result<IioImu> {
    let devs = iio_devs(dirs, imu_dev.or(cfg.imu.dev.as_deref()))?;
    let icfg = IioConfig {
        sampling_hz: Some(cfg.imu.rate_hz),
        buffer_scans: cfg.imu.buffer_scans,
    };
    let devices = dirs
        .iter()
        .zip(&devs)
        .map(|(d, c)| IioDevice::open(d, c, &icfg))
        .collect::<Result<Vec<_>, _>>()?;
    Ok(IioImu::new(devices, cfg.imu.mount)?)
}

fn open_camera<'r>(cfg: &Config, played: &'r Played) -> Result<Camera<'r>> {
    Ok(
        match Source::parse("camera", &cfg.camera.source).map_err(anyhow::Error::msg)? {
            Source::V4l(p) => {
                let c = &cfg.camera;
                let v = V4l2Config {
                    width: c.width,
                    height: c.height,
                    format: c.format.into(),
                    buffers: c.buffers,
                    timeout: Duration::from_millis(c.timeout_ms),
                    exposure_us: c.exposure_us,
                    readout_us: c.readout_us,
                    frame_period_ns: cfg.frame_period_ns(),
                };
                Camera::V4l(Box::new(V4l2Camera::open(&p, &v)?))
            }
            Source::Mcap(p) => {
                let (rec, off) = played.get(&p);
                Camera::Mcap(PacedFrames::new(rec, off))
            }
            _ => unreachable!("checked by Source::parse"),
        },
    )
}

/// The fusion's settings: a recording played as the IMU brings its rig (its `t_cam_imu` and
/// IMU rate, [`crate::device::session`]); otherwise the config's.
fn fusion_of(cfg: &Config, played: &Played) -> Result<crate::fusion::FusionConfig> {
    if let Ok(Source::Mcap(p)) = Source::parse("imu", &cfg.imu.source) {
        let (rec, _) = played.get(&p);
        let meta = rec.session().cloned().unwrap_or_default();
        if meta.contains_key("t_cam_imu") || meta.contains_key("imu_rate_hz") {
            return crate::device::session::fusion_config(&meta)
                .map_err(|e| anyhow::anyhow!("mcap:{}: {e}", p.display()));
        }
    }
    Ok(cfg.fusion())
}

/// The session metadata a tee or a capture writes: what a replay needs to repeat the run,
/// including the local model's precision where a model ran (`local_precision`: a replay of the
/// tee runs the same one, whichever `auto` kept on this board).
fn session_info(
    cfg: &Config,
    f: &crate::fusion::FusionConfig,
    source: &str,
    precision: Option<Precision>,
) -> SessionInfo {
    let mut info = SessionInfo {
        calibration: cfg
            .calibration
            .as_ref()
            .and_then(|p| p.file_name())
            .map_or("egowholemocap_01_12".into(), |n| {
                n.to_string_lossy().into_owned()
            }),
        ..SessionInfo::default()
    };
    let (q, p) = (f.q_cam_imu, f.p_cam_imu);
    for (k, v) in [
        ("source", source.to_string()),
        (
            "t_cam_imu",
            format!(
                "{} {} {} {} {} {} {}",
                q[0], q[1], q[2], q[3], p[0], p[1], p[2]
            ),
        ),
        ("imu_rate_hz", f.imu_rate_hz.to_string()),
        ("frame_fps", cfg.camera.fps.to_string()),
        ("pipeline_hop", cfg.pipeline.hop.to_string()),
        ("pipeline_prepad", cfg.pipeline.prepad.to_string()),
        ("camera", cfg.camera.source.clone()),
        ("imu", cfg.imu.source.clone()),
        ("vo", cfg.vo.source.clone()),
    ] {
        info.extra.insert(k.into(), v);
    }
    if let Some(p) = precision {
        info.extra
            .insert(LOCAL_PRECISION_KEY.into(), p.name().to_string());
    }
    if let Ok(Some(l)) = cfg.bone_lengths() {
        let text = l.map(|x| x.to_string()).join(" ");
        info.extra
            .insert(super::session::WEARER_BONES_KEY.into(), text);
    }
    info
}

/// Records by status, shared by the status sink and the health line.
#[derive(Debug, Default)]
struct Statuses(Cell<[u64; 3]>);

impl PoseSink for &Statuses {
    type Error = core::convert::Infallible;
    fn send(&mut self, r: &PoseRecord) -> Result<(), Self::Error> {
        let mut s = self.0.get();
        s[match r.status {
            TrackStatus::Tracked => 0,
            TrackStatus::Coasting => 1,
            TrackStatus::Invalid(_) => 2,
        }] += 1;
        self.0.set(s);
        Ok(())
    }
}

/// The health line and the stop conditions.
struct Health<'a> {
    show: bool,
    stop: &'a AtomicBool,
    deadline: Option<Instant>,
    started: Instant,
    last: Instant,
    last_frames: u64,
    frames: u64,
    frame_errors: u64,
    statuses: &'a Statuses,
    imu: &'a CaptureStats,
    vo: &'a CaptureStats,
    step_ns: heapless::Vec<i64, 512>,
}

impl Observer for Health<'_> {
    fn frame_done(&mut self, frames: u64, step_ns: i64) {
        self.frames = frames;
        if self.step_ns.push(step_ns).is_err() {
            self.step_ns.clear();
        }
    }
    fn frame_error(&mut self, f: &Fault) {
        self.frame_errors += 1;
        if self.frame_errors <= 3 || self.frame_errors.is_power_of_two() {
            log::warn!(
                "camera ({} errors so far): {}",
                self.frame_errors,
                f.message
            );
        }
    }
    fn keep_going(&mut self) -> bool {
        let now = Instant::now();
        if self.show && now.duration_since(self.last) >= Duration::from_secs(1) {
            let dt = now.duration_since(self.last).as_secs_f64();
            let fps = (self.frames - self.last_frames) as f64 / dt;
            self.step_ns.sort_unstable();
            let med = self
                .step_ns
                .get(self.step_ns.len() / 2)
                .copied()
                .unwrap_or(0);
            let [t, c, i] = self.statuses.0.get();
            let q = |s: &CaptureStats| {
                (
                    s.depth(),
                    s.dropped.load(Ordering::Relaxed),
                    s.rejected.load(Ordering::Relaxed),
                )
            };
            let ((iq, id, _), (vq, vd, vr)) = (q(self.imu), q(self.vo));
            eprintln!(
                "health {:.0} s: {fps:.1} fps, step median {:.1} ms; records tracked {t} coasting {c} invalid {i}; \
                 imu queue {iq} dropped {id}; vo queue {vq} dropped {vd} rejected {vr}; camera errors {}",
                now.duration_since(self.started).as_secs_f64(),
                med as f64 * 1e-6,
                self.frame_errors
            );
            self.step_ns.clear();
            self.last = now;
            self.last_frames = self.frames;
        }
        !self.stop.load(Ordering::Relaxed) && self.deadline.is_none_or(|d| now < d)
    }
}

fn tally(s: &CaptureStats) -> [u64; 4] {
    [
        s.pushed.load(Ordering::Relaxed),
        s.dropped.load(Ordering::Relaxed),
        s.rejected.load(Ordering::Relaxed),
        s.errors.load(Ordering::Relaxed),
    ]
}

/// The sample sources of `cfg`, their capture threads started in `scope`.
#[allow(clippy::too_many_arguments)]
fn sample_sources<'s, 'q: 's>(
    scope: &'s std::thread::Scope<'s, '_>,
    cfg: &Config,
    imu_dev: Option<&str>,
    played: &'q Played,
    imu_q: &'q mut Queue<ImuSample, IMU_QUEUE>,
    vo_q: &'q mut Queue<VoPose, VO_QUEUE>,
    imu_stats: &'q CaptureStats,
    vo_stats: &'q CaptureStats,
    stop: &'q AtomicBool,
) -> Result<(Imu<'q>, Vo<'q>)> {
    let imu = match Source::parse("imu", &cfg.imu.source).map_err(anyhow::Error::msg)? {
        Source::Iio(dirs) => {
            let dev = open_iio(cfg, &dirs, imu_dev)?;
            let (tx, rx) = imu_q.split();
            spawn_imu(scope, dev, tx, imu_stats, stop);
            Imu::Queued(Queued::new(rx, imu_stats))
        }
        Source::Mcap(p) => {
            let (rec, off) = played.get(&p);
            Imu::Mcap(PacedSamples::new(rec.imu(), rec.imu_received_ns(), off))
        }
        _ => Imu::None(NoSamples),
    };
    let vo = match Source::parse("vo", &cfg.vo.source).map_err(anyhow::Error::msg)? {
        Source::Udp(addr) => {
            let sock = UdpVo::bind(&addr, Duration::from_millis(100))?;
            let (tx, rx) = vo_q.split();
            spawn_vo(scope, sock, tx, vo_stats, stop);
            Vo::Queued(Queued::new(rx, vo_stats))
        }
        Source::Mcap(p) => {
            let (rec, off) = played.get(&p);
            Vo::Mcap(PacedSamples::new(rec.vo(), rec.vo_received_ns(), off))
        }
        _ => Vo::None(NoSamples),
    };
    Ok((imu, vo))
}

fn sources_of(cfg: &Config) -> Result<Vec<Source>> {
    [
        ("camera", &cfg.camera.source),
        ("imu", &cfg.imu.source),
        ("vo", &cfg.vo.source),
    ]
    .into_iter()
    .map(|(r, s)| Source::parse(r, s).map_err(anyhow::Error::msg))
    .collect()
}

fn create_writer(
    path: &Path,
    info: &SessionInfo,
) -> Result<RecordingWriter<std::io::BufWriter<std::fs::File>>> {
    if let Some(d) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(d).with_context(|| format!("creating {}", d.display()))?;
    }
    Ok(RecordingWriter::create(path, info)?)
}

/// Runs the pipeline live (module doc).
pub fn run(o: &RunOptions, stop: &AtomicBool) -> Result<RunSummary> {
    let cfg = &o.config;
    cfg.check().map_err(anyhow::Error::msg)?;
    let calib = match &cfg.calibration {
        Some(p) => {
            super::calib::load(p)
                .with_context(|| format!("calibration {}", p.display()))?
                .calibration
        }
        None => Calibration::default_egowholemocap(),
    };
    let policy = cfg.precision().map_err(anyhow::Error::msg)?;
    let (model, choice) = load_embedded(policy, &calib).context("loading the local model")?;
    let sources = sources_of(cfg)?;
    let started = Instant::now();
    let start_ns = MonotonicClock.now_ns();
    let played = Played::load(&sources.iter().collect::<Vec<_>>(), start_ns)?;
    let mut imu_q: Box<Queue<ImuSample, IMU_QUEUE>> = Box::new(Queue::new());
    let mut vo_q: Box<Queue<VoPose, VO_QUEUE>> = Box::new(Queue::new());
    let (imu_stats, vo_stats) = (CaptureStats::default(), CaptureStats::default());
    let threads_stop = AtomicBool::new(false);
    let mut avatar = AvatarOutputs::open(
        o.vmc.as_deref(),
        false,
        o.jsonl.as_deref(),
        o.bvh.as_deref(),
        cfg.frame_period_ns(),
    )?;
    let mut csv = match &o.out {
        Some(p) => {
            if let Some(d) = p.parent().filter(|d| !d.as_os_str().is_empty()) {
                std::fs::create_dir_all(d).with_context(|| format!("creating {}", d.display()))?;
            }
            let f =
                std::fs::File::create(p).with_context(|| format!("creating {}", p.display()))?;
            Some(CsvSink::new(std::io::BufWriter::new(f))?)
        }
        None => None,
    };
    let fusion_cfg = fusion_of(cfg, &played)?;
    let mut writer = match &o.record {
        Some(p) => Some(create_writer(
            p,
            &session_info(cfg, &fusion_cfg, "egopose run", Some(choice.precision)),
        )?),
        None => None,
    };
    let statuses = Statuses::default();
    let pipe_cfg = cfg.pipeline();
    match pipe_cfg.global.bone_lengths {
        Some(l) => log::info!("wearer: bone lengths {l:?} m (config [wearer])"),
        None => log::info!(
            "wearer: no bone lengths configured; bones held to their mean over each segment"
        ),
    }
    let mut latency = LatencySink::new(MonotonicClock);
    let (outcome, tee_failed) = std::thread::scope(|scope| -> Result<(Outcome, Option<String>)> {
        let result = (|| {
            let (imu, vo) = sample_sources(
                scope,
                cfg,
                o.imu_dev.as_deref(),
                &played,
                &mut imu_q,
                &mut vo_q,
                &imu_stats,
                &vo_stats,
                &threads_stop,
            )?;
            let camera = open_camera(cfg, &played)?;
            let mut dev = Device {
                frames: camera,
                imu,
                vo,
                clock: MonotonicClock,
            };
            let mut ring = heatmap_ring();
            let tracker = Fusion::new(&fusion_cfg);
            let mut pipe = Box::new(Pipeline::new(&pipe_cfg, &calib, model, tracker, &mut ring));
            let mut health = Health {
                show: o.health,
                stop,
                deadline: o
                    .duration_s
                    .map(|s| started + Duration::from_secs_f64(s.max(0.0))),
                started,
                last: started,
                last_frames: 0,
                frames: 0,
                frame_errors: 0,
                statuses: &statuses,
                imu: &imu_stats,
                vo: &vo_stats,
                step_ns: heapless::Vec::new(),
            };
            let mut tally_sink = &statuses;
            let mut sinks = SinkSet::new();
            sinks.add("status tally", &mut tally_sink);
            if let Some(c) = csv.as_mut() {
                sinks.add("pose CSV", c);
            }
            avatar.add_to(&mut sinks);
            // Last, so that it times every other sink's send too.
            sinks.add("latency", &mut latency);
            let (outcome, tee_failed) = match writer.as_mut() {
                Some(w) => {
                    let mut tee = Tee::new(w);
                    let out = run_loop(
                        &mut dev,
                        &mut pipe,
                        &mut sinks,
                        &MonotonicClock,
                        &mut Both(&mut health, &mut tee),
                    );
                    let failed = tee
                        .first_error
                        .map(|e| format!("{} writes failed, the first: {e}", tee.failed));
                    (out, failed)
                }
                None => (
                    run_loop(
                        &mut dev,
                        &mut pipe,
                        &mut sinks,
                        &MonotonicClock,
                        &mut health,
                    ),
                    None,
                ),
            };
            if let Some(e) = sinks.first_failure() {
                bail!("writing the poses: {e}");
            }
            Ok((outcome, tee_failed))
        })();
        threads_stop.store(true, Ordering::Relaxed);
        result
    })?;
    if let Some(c) = csv {
        c.finish()?;
    }
    let sent = avatar.finish()?;
    if let Some(w) = writer {
        w.finish().context("finishing the recording")?;
    }
    if let Some(e) = tee_failed {
        bail!("the recording tee: {e}");
    }
    Ok(RunSummary {
        outcome,
        statuses: statuses.0.get(),
        imu: tally(&imu_stats),
        vo: tally(&vo_stats),
        wall_s: started.elapsed().as_secs_f64(),
        vmc: sent.vmc,
        latency: latency.summary(),
    })
}

/// How a capture went: frames, IMU samples, VO poses written; camera errors; wall time.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CaptureSummary {
    /// Frames written.
    pub frames: u64,
    /// IMU samples written.
    pub imu: u64,
    /// VO poses written.
    pub vo: u64,
    /// Camera errors (timeouts, unplugs), counted.
    pub camera_errors: u64,
    /// Wall time, s.
    pub wall_s: f64,
}

/// Records the sensors alone (module doc) until `duration_s`, the end of the frames or `stop`.
pub fn capture(o: &RunOptions, out: &Path, stop: &AtomicBool) -> Result<CaptureSummary> {
    let cfg = &o.config;
    cfg.check().map_err(anyhow::Error::msg)?;
    let sources = sources_of(cfg)?;
    let started = Instant::now();
    let start_ns = MonotonicClock.now_ns();
    let played = Played::load(&sources.iter().collect::<Vec<_>>(), start_ns)?;
    let mut imu_q: Box<Queue<ImuSample, IMU_QUEUE>> = Box::new(Queue::new());
    let mut vo_q: Box<Queue<VoPose, VO_QUEUE>> = Box::new(Queue::new());
    let (imu_stats, vo_stats) = (CaptureStats::default(), CaptureStats::default());
    let threads_stop = AtomicBool::new(false);
    let fusion_cfg = fusion_of(cfg, &played)?;
    let mut w = create_writer(
        out,
        &session_info(cfg, &fusion_cfg, "egopose record capture", None),
    )?;
    let deadline = o
        .duration_s
        .map(|s| started + Duration::from_secs_f64(s.max(0.0)));
    let summary = std::thread::scope(|scope| {
        let r = capture_body(
            scope,
            o,
            &played,
            &mut imu_q,
            &mut vo_q,
            (&imu_stats, &vo_stats),
            &threads_stop,
            &mut w,
            (stop, deadline, started, out),
        );
        threads_stop.store(true, Ordering::Relaxed);
        r
    })?;
    w.finish().context("finishing the recording")?;
    Ok(summary)
}

/// The capture loop, inside the threads' scope.
#[allow(clippy::too_many_arguments)]
fn capture_body<'s, 'q: 's, W: std::io::Write + std::io::Seek>(
    scope: &'s std::thread::Scope<'s, '_>,
    o: &RunOptions,
    played: &'q Played,
    imu_q: &'q mut Queue<ImuSample, IMU_QUEUE>,
    vo_q: &'q mut Queue<VoPose, VO_QUEUE>,
    (imu_stats, vo_stats): (&'q CaptureStats, &'q CaptureStats),
    threads_stop: &'q AtomicBool,
    w: &mut RecordingWriter<W>,
    (stop, deadline, started, out): (&AtomicBool, Option<Instant>, Instant, &Path),
) -> Result<CaptureSummary> {
    let cfg = &o.config;
    let (mut imu, mut vo) = sample_sources(
        scope,
        cfg,
        o.imu_dev.as_deref(),
        played,
        imu_q,
        vo_q,
        imu_stats,
        vo_stats,
        threads_stop,
    )?;
    let mut camera = open_camera(cfg, played)?;
    let mut tee = Tee::new(w);
    let mut s = CaptureSummary {
        frames: 0,
        imu: 0,
        vo: 0,
        camera_errors: 0,
        wall_s: 0.0,
    };
    let mut last_now = i64::MIN;
    while !stop.load(Ordering::Relaxed) && deadline.is_none_or(|d| Instant::now() < d) {
        let got = camera.next_frame(|f: &Frame<'_>| {
            let now = MonotonicClock.now_ns().max(last_now);
            last_now = now;
            tee.frame_in(f, now);
            now
        });
        let now = match got {
            Ok(Some(now)) => {
                s.frames += 1;
                now
            }
            Ok(None) => break,
            Err(e) => {
                s.camera_errors += 1;
                log::warn!("camera: {e}");
                MonotonicClock.now_ns().max(last_now)
            }
        };
        while let Ok(Polled::Ready(x)) = imu.poll_imu(now) {
            tee.imu_in(&x, now);
            s.imu += 1;
        }
        while let Ok(Polled::Ready(v)) = vo.poll_vo(now) {
            tee.vo_in(&v, now);
            s.vo += 1;
        }
    }
    if let Some(e) = tee.first_error {
        bail!(
            "writing {}: {} writes failed, the first: {e}",
            out.display(),
            tee.failed
        );
    }
    s.wall_s = started.elapsed().as_secs_f64();
    Ok(s)
}
