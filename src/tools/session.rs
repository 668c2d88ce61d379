//! A simulated session recording from a mocap clip, as the headset would have captured it
//! (`egopose sim`).
//!
//! From one clip (BVH or DeepMimic JSON) it writes an MCAP recording (see `docs/recording.md`)
//! holding what the device sees and what really happened:
//! - `/camera/image`: GREY8 fisheye frames at the local model's input geometry (the image
//!   circle's bounding square scaled to S x S), rendered by [`crate::tools::sim::render`];
//! - `/imu`: a head-mounted IMU at 400 Hz with the noise of a named datasheet
//!   ([`crate::tools::sim::imu`]);
//! - `/vo`: monocular VO poses with unknown scale, drift, latency and resets
//!   ([`crate::tools::sim::vo`]), logged at their arrival;
//! - `/ground_truth`: the world joints and the true camera pose of every frame.
//!
//! Frames, IMU, VO and ground truth all come from one continuous camera trajectory
//! ([`crate::tools::sim::trajectory`]), so they agree with each other. The renderer's per-clip mount
//! perturbation (a dataset augmentation) is switched off here: the rendered camera is the
//! trajectory's camera, which the IMU and VO see too. Everything is drawn from the seed: the same
//! options give a byte-identical file.
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use indicatif::{ProgressBar, ProgressStyle};

use crate::camera::Calibration;
use crate::hal::recording::{RecordingWriter, SessionInfo};
use crate::hal::{Frame, PixelFormat, VoState};
use crate::tools::mocap::{ImportOptions, import_path};
use crate::tools::sim::dataset::SENSOR_MODULE_NAME;
use crate::tools::sim::module::Module;
use crate::tools::sim::render::Renderer;
use crate::tools::sim::scene::{Scene, trajectory_extent};
use crate::tools::sim::sensors::{SensorConfig, SensorSim, joints_world_at};
use glam::Quat;

/// `T_cam_imu` as the session metadata stores it: `qx qy qz qw px py pz`, shortest round-trip
/// decimal of each f64.
pub fn t_cam_imu_text(t: &crate::tools::mocap::rig::RigidPose) -> String {
    let (q, p) = (t.rotation, t.translation);
    format!("{} {} {} {} {} {} {}", q.x, q.y, q.z, q.w, p.x, p.y, p.z)
}

/// The true scale of each VO map, `id:metres_per_map_unit` separated by spaces (the
/// simulator's `1 / MapFromWorld::scale`).
pub fn vo_true_scales_text(vo: &[crate::tools::sim::vo::VoMeasurement]) -> String {
    let mut out: Vec<String> = Vec::new();
    let mut last = None;
    for m in vo {
        if let Some(w) = m.map_from_world
            && last != Some(m.pose.map_id)
        {
            last = Some(m.pose.map_id);
            out.push(format!("{}:{}", m.pose.map_id, 1.0 / w.scale));
        }
    }
    out.join(" ")
}

/// The bundled default clip.
pub fn default_clip() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/mocap/cmu_131_01_bvh11.bvh")
}

/// What `egopose sim` does, as options.
#[derive(Clone, Debug)]
pub struct SimOptions {
    /// The mocap clip.
    pub clip: PathBuf,
    /// The recording to write.
    pub out: PathBuf,
    /// Seed of everything random.
    pub seed: u64,
    /// Simulate at most this many seconds (infinite: the whole clip).
    pub duration_s: f64,
    /// Frame side, pixels.
    pub size: u32,
    /// Calibration file (None: the shipped default).
    pub calib: Option<PathBuf>,
    /// How the clip is imported (at a high rate: the trajectory spline wants detail).
    pub import: ImportOptions,
    /// IMU, VO and frame-rate settings.
    pub sensors: SensorConfig,
    /// Render frames.
    pub frames: bool,
    /// The nominal body instead of one drawn from the seed.
    pub nominal_subject: bool,
    /// Draw the frames through a camera module ([`crate::tools::sim::module`]: auto-exposure,
    /// gain-dependent noise, motion blur, a rolling shutter, edge blur) instead of the basic
    /// sensor. The module's settings come from their own seeded stream, so the IMU, VO and
    /// ground truth are the same bytes either way.
    pub module: bool,
}

impl SimOptions {
    /// The defaults of `egopose sim CLIP --out OUT`.
    pub fn new(clip: PathBuf, out: PathBuf) -> SimOptions {
        SimOptions {
            clip,
            out,
            seed: 1,
            duration_s: f64::INFINITY,
            size: 256,
            calib: None,
            import: ImportOptions {
                fps: 120.0,
                ..ImportOptions::default()
            },
            sensors: SensorConfig::default(),
            frames: true,
            nominal_subject: false,
            module: false,
        }
    }
}

/// Writes the recording of `o` and says what it holds.
pub fn write_session(o: &SimOptions) -> Result<String> {
    let (clip_path, out, seed, size, config) = (&o.clip, &o.out, o.seed, o.size, &o.sensors);
    let (duration_s, calib_path, frames_on) = (o.duration_s, &o.calib, o.frames);
    let calib = match &calib_path {
        Some(p) => crate::device::calib::load(p)?.calibration,
        None => Calibration::default_egowholemocap(),
    };
    let calib_name = calib_path
        .as_ref()
        .and_then(|p| p.file_name())
        .map_or("egowholemocap_01_12".into(), |n| {
            n.to_string_lossy().into_owned()
        });

    if o.module && !frames_on {
        bail!("--sensor module draws the frames: it cannot go with --no-frames");
    }
    if duration_s.is_nan() || duration_s <= 0.0 {
        bail!("--duration {duration_s}: must be a positive number of seconds");
    }
    let mut clip = import_path(clip_path, &o.import)?;
    if duration_s.is_finite() {
        let keep = ((duration_s * clip.fps).floor() as usize + 1).min(clip.frames.len());
        clip.frames.truncate(keep);
    }
    let sim = SensorSim::new(&clip, config, seed)
        .map_err(|e| anyhow::anyhow!("{}: {}", clip_path.display(), e.message))?;

    let clip_id = crate::tools::sim::clip_id(&clip.name);
    let (lo, hi) = trajectory_extent(sim.frames.iter().map(|f| {
        let t = f.t_world_cam.translation;
        [t.x as f32, t.y as f32, t.z as f32]
    }));
    let mut scene = Scene::sample(seed, clip_id, lo, hi);
    scene.mount = Quat::IDENTITY;
    if o.nominal_subject {
        scene.subject = crate::tools::sim::scene::Subject::nominal();
    }
    let mut renderer = Renderer::new(&calib, size);

    let mut info = SessionInfo {
        calibration: calib_name,
        ..SessionInfo::default()
    };
    for (k, v) in [
        ("source", "egopose sim".to_string()),
        ("clip", file_name(&clip.name)),
        ("seed", seed.to_string()),
        ("frame_fps", config.frame_fps.to_string()),
        ("imu_rate_hz", config.imu.rate_hz.to_string()),
        ("frame_side_px", size.to_string()),
        // The IMU extrinsic the fusion needs (docs/recording.md): T_cam_imu as
        // "qx qy qz qw px py pz" (the IMU in the camera frame, metres).
        ("t_cam_imu", t_cam_imu_text(&config.imu.t_cam_imu)),
        // Simulator truth for evaluating a scale estimate: "map_id:metres_per_unit ...".
        ("vo_true_scales", vo_true_scales_text(&sim.vo)),
        (
            "frames",
            if frames_on { "rendered" } else { "none" }.to_string(),
        ),
    ] {
        info.extra.insert(k.into(), v);
    }
    // Only a module session says so, so a basic session's bytes are as they were.
    let module = o.module.then(|| Module::sample(seed, clip_id));
    if let Some(m) = &module {
        info.extra
            .insert("sensor".into(), SENSOR_MODULE_NAME.into());
        info.extra
            .insert("sensor_module".into(), m.settings_json().to_string());
    }
    if let Some(dir) = out.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    let mut w = RecordingWriter::create(out, &info)?;

    let bar = ProgressBar::new(sim.frames.len() as u64);
    bar.set_style(
        ProgressStyle::with_template("{prefix} [{bar:40}] {pos}/{len} frames {per_sec} eta {eta}")
            .expect("static template")
            .progress_chars("=> "),
    );
    bar.set_prefix("sim");
    let mut grey = vec![0u8; (size * size) as usize];
    let vo: Vec<_> = sim.vo_deliveries().collect();
    let (mut imu_i, mut vo_i) = (0usize, 0usize);
    let started = std::time::Instant::now();
    let mut render_s = 0.0;
    // (shortest, longest) exposure in seconds and (lowest, highest) gain of a module session
    let (mut exp_s, mut gain) = ((f32::INFINITY, 0.0f32), (f32::INFINITY, 0.0f32));
    for f in &sim.frames {
        // Interleave by arrival time: every IMU sample and VO pose the device had by this frame.
        while imu_i < sim.imu.samples.len() && sim.imu.samples[imu_i].t_ns <= f.t_ns {
            w.write_imu(&sim.imu.samples[imu_i])?;
            imu_i += 1;
        }
        while vo_i < vo.len() && vo[vo_i].0 <= f.t_ns {
            w.write_vo_received(vo[vo_i].1, vo[vo_i].0)?;
            vo_i += 1;
        }
        let gt = sim
            .ground_truth(&clip, f.seq)
            .with_context(|| format!("ground truth of frame {}", f.seq))?;
        if frames_on {
            let t0 = std::time::Instant::now();
            if let Some(m) = &module {
                // The body and the trajectory's camera at any time of the frame's exposure and
                // readout: the same sources as the ground truth, the IMU and the VO.
                let mut pose_at = |dt: f32| {
                    let dt = dt as f64;
                    let cam = sim.ground_truth_at(f.t_ns + (dt * 1e9).round() as i64);
                    (joints_world_at(&clip, f.t_s + dt), cam)
                };
                let (_, e) = renderer
                    .render_module(&scene, m, &mut pose_at, f.seq, &mut grey)
                    .with_context(|| format!("rendering frame {}", f.seq))?;
                exp_s = (exp_s.0.min(e.exposure_s), exp_s.1.max(e.exposure_s));
                gain = (gain.0.min(e.gain), gain.1.max(e.gain));
            } else {
                renderer
                    .render(&scene, &gt.joints_world, &f.t_world_cam, f.seq, &mut grey)
                    .with_context(|| format!("rendering frame {}", f.seq))?;
            }
            render_s += t0.elapsed().as_secs_f64();
            let frame =
                Frame::new_checked(f.seq, f.t_ns, size, size, size, PixelFormat::Grey8, &grey)
                    .expect("the renderer's buffer matches its geometry");
            w.write_frame(&frame)?;
        }
        w.write_ground_truth(&gt)?;
        bar.inc(1);
    }
    for s in &sim.imu.samples[imu_i..] {
        w.write_imu(s)?;
    }
    for (at, p) in &vo[vo_i..] {
        w.write_vo_received(p, *at)?;
    }
    w.finish()?;
    bar.finish_and_clear();

    let bytes = std::fs::metadata(out)?.len();
    let secs = sim.frames.len().saturating_sub(1) as f64 / config.frame_fps;
    let resets = vo
        .windows(2)
        .filter(|w| w[1].1.map_id != w[0].1.map_id)
        .count();
    let lost = vo.iter().filter(|(_, p)| p.state == VoState::Lost).count();
    let mut text = format!(
        "{}: {} ({:.2} s at {} fps) -> {}\n",
        clip_path.display(),
        file_name(&clip.name),
        secs,
        config.frame_fps,
        out.display()
    );
    text += &format!(
        "  frames {} ({}), IMU {} @ {} Hz, VO {} (lost {lost}, resets {resets}), ground truth {}\n",
        if frames_on { sim.frames.len() } else { 0 },
        if frames_on {
            format!("{size}x{size} GREY8")
        } else {
            "not rendered".into()
        },
        sim.imu.samples.len(),
        config.imu.rate_hz,
        vo.len(),
        sim.frames.len()
    );
    if let Some(m) = &module {
        text += &format!(
            "  sensor {SENSOR_MODULE_NAME}: light {:.2}x, exposure {:.1}-{:.1} ms, gain {:.2}-{:.2}, {}\n",
            m.illuminance,
            exp_s.0 * 1e3,
            exp_s.1 * 1e3,
            gain.0,
            gain.1,
            if m.readout_s > 0.0 {
                format!("rolling shutter {:.1} ms", m.readout_s * 1e3)
            } else {
                "global shutter".into()
            }
        );
    }
    text += &format!(
        "  {} bytes, {:.0} bytes per second of session; {:.1} s wall{}",
        bytes,
        bytes as f64 / secs.max(1e-9),
        started.elapsed().as_secs_f64(),
        if frames_on && render_s > 0.0 {
            format!(
                ", rendering {:.0} frames/s",
                sim.frames.len() as f64 / render_s
            )
        } else {
            String::new()
        }
    );
    Ok(text)
}

/// The last path component of `name`.
fn file_name(name: &str) -> String {
    Path::new(name)
        .file_name()
        .map_or(name.to_string(), |n| n.to_string_lossy().into_owned())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::hal::recording::Recording;

    #[test]
    fn a_session_is_a_pure_function_of_its_options() {
        let dir = std::env::temp_dir().join(format!("egopose-session-{}", std::process::id()));
        let mut o = SimOptions::new(default_clip(), dir.join("a.mcap"));
        o.duration_s = 1.0;
        o.frames = false;
        let text = write_session(&o).unwrap();
        assert!(text.contains("frames 0 (not rendered)"), "{text}");
        let a = std::fs::read(&o.out).unwrap();
        o.out = dir.join("b.mcap");
        write_session(&o).unwrap();
        assert_eq!(
            a,
            std::fs::read(&o.out).unwrap(),
            "same options, same bytes"
        );
        let rec = Recording::open(&o.out).unwrap();
        rec.check().unwrap();
        // 1 s at 25 fps: 26 frames of truth; 400 Hz IMU over them.
        assert_eq!(rec.ground_truth().len(), 26);
        assert!(
            (395..=405).contains(&rec.imu().len()),
            "{}",
            rec.imu().len()
        );
        assert!(rec.session().unwrap().contains_key("t_cam_imu"));
        o.seed = 2;
        o.out = dir.join("c.mcap");
        write_session(&o).unwrap();
        assert_ne!(
            a,
            std::fs::read(&o.out).unwrap(),
            "another seed, another session"
        );
        o.duration_s = -1.0;
        assert!(
            write_session(&o)
                .unwrap_err()
                .to_string()
                .contains("--duration")
        );
        std::fs::remove_dir_all(&dir).ok();
    }
}
