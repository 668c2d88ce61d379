//! The board's configuration file (`egopose run --config FILE`), TOML: where each input comes
//! from and how the sensors sit. Every key is optional (the defaults below); an unknown key or
//! a value of the wrong type is an error naming the key and the line. `docs/deploy/egopose.toml`
//! is a commented example.
//!
//! ```toml
//! calibration = "/etc/egopose/fisheye.json"   # default: the shipped EgoWholeMocap rig
//!
//! [camera]
//! source = "v4l:/dev/video0"                  # or "mcap:FILE"
//! width = 1280
//! height = 1024
//! format = "grey"                             # or "yuyv"
//! fps = 25
//!
//! [imu]
//! source = "iio:/sys/bus/iio/devices/iio:device0"   # two devices: "iio:DIR_A,DIR_B"; or "mcap:FILE", "none"
//! rate_hz = 1000
//! mount = [0.0, 0.0, 0.0, 1.0]                # q_imu_sensor, [x, y, z, w]
//! t_cam_imu = [0.5, -0.5, 0.5, 0.5, 0.03, 0.01, 0.005]   # qx qy qz qw px py pz
//!
//! [vo]
//! source = "udp:127.0.0.1:5600"               # or "mcap:FILE", "none"
//!
//! [pipeline]
//! hop = 1                                     # frames between segment solves, 1..10
//! prepad = true                               # no wait for the first segment to fill
//!
//! [model]
//! precision = "auto"                          # or "f32", "int8"; auto: the faster, timed at start-up
//!
//! [wearer]                                    # optional: the wearer's measured bone lengths
//! bone_lengths_m = [0.147, 0.220, 0.144, 0.148, 0.225, 0.147, 0.455, 0.362, 0.316, 0.157, 0.458, 0.366, 0.318, 0.153]
//! ```

use std::path::{Path, PathBuf};

use crate::fusion::FusionConfig;
use crate::hal::PixelFormat;

/// Where one input comes from.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Source {
    /// A V4L2 camera (`v4l:/dev/videoN`).
    V4l(PathBuf),
    /// Linux IIO, one device or two (`iio:DIR[,DIR]`, sysfs directories).
    Iio(Vec<PathBuf>),
    /// The tracker's UDP datagrams (`udp:HOST:PORT`).
    Udp(String),
    /// A session recording played at its own pace on the device's clock (`mcap:FILE`).
    Mcap(PathBuf),
    /// Nothing (`none`; VO only: IMU-only fusion).
    None,
}

impl Source {
    /// Parses `spec` for the input `role` (`camera`, `imu`, `vo`), which limits the kinds.
    pub fn parse(role: &str, spec: &str) -> Result<Source, String> {
        let bad = |why: &str| format!("{role} source {spec:?}: {why}");
        let (kind, rest) = spec.split_once(':').unwrap_or((spec, ""));
        let s = match kind {
            "v4l" if !rest.is_empty() => Source::V4l(rest.into()),
            "iio" if !rest.is_empty() => Source::Iio(rest.split(',').map(PathBuf::from).collect()),
            "udp" if rest.contains(':') => Source::Udp(rest.to_string()),
            "mcap" if !rest.is_empty() => Source::Mcap(rest.into()),
            "none" if rest.is_empty() => Source::None,
            "v4l" | "iio" | "mcap" => return Err(bad("no path after the colon")),
            "udp" => return Err(bad("expected udp:HOST:PORT")),
            _ => return Err(bad("expected v4l:, iio:, udp:, mcap: or none")),
        };
        let ok = match role {
            "camera" => matches!(s, Source::V4l(_) | Source::Mcap(_)),
            "imu" => matches!(s, Source::Iio(_) | Source::Mcap(_) | Source::None),
            "vo" => matches!(s, Source::Udp(_) | Source::Mcap(_) | Source::None),
            _ => false,
        };
        if !ok {
            return Err(bad(match role {
                "camera" => "a camera is v4l:/dev/videoN or mcap:FILE",
                "imu" => "an IMU is iio:DIR[,DIR], mcap:FILE or none",
                _ => "VO is udp:HOST:PORT, mcap:FILE or none",
            }));
        }
        if let Source::Iio(d) = &s
            && (d.len() > 2 || d.iter().any(|p| p.as_os_str().is_empty()))
        {
            return Err(bad("one or two IIO directories, comma-separated"));
        }
        Ok(s)
    }
}

/// Pixel format names of the config.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Format {
    /// GREY8.
    Grey,
    /// YUYV 4:2:2.
    Yuyv,
}

impl From<Format> for PixelFormat {
    fn from(f: Format) -> PixelFormat {
        match f {
            Format::Grey => PixelFormat::Grey8,
            Format::Yuyv => PixelFormat::Yuyv,
        }
    }
}

/// `[camera]`.
#[derive(Clone, Debug, PartialEq, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CameraConfig {
    /// `v4l:/dev/videoN` or `mcap:FILE`.
    pub source: String,
    /// Width, pixels.
    pub width: u32,
    /// Height, pixels.
    pub height: u32,
    /// `grey` or `yuyv`.
    pub format: Format,
    /// Frame rate, Hz.
    pub fps: f64,
    /// Buffers mapped.
    pub buffers: u32,
    /// Longest wait for a frame, ms.
    pub timeout_ms: u64,
    /// Exposure when the driver does not say, µs.
    pub exposure_us: u32,
    /// Readout before an end-of-frame timestamp, µs.
    pub readout_us: u32,
}

impl Default for CameraConfig {
    fn default() -> Self {
        CameraConfig {
            source: "v4l:/dev/video0".into(),
            width: 1280,
            height: 1024,
            format: Format::Grey,
            fps: 25.0,
            buffers: 4,
            timeout_ms: 1000,
            exposure_us: 0,
            readout_us: 0,
        }
    }
}

/// `[imu]`.
#[derive(Clone, Debug, PartialEq, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ImuConfig {
    /// `iio:DIR[,DIR]`, `mcap:FILE` or `none`.
    pub source: String,
    /// The character device(s), comma-separated; default `/dev/<directory name>`.
    pub dev: Option<String>,
    /// Sampling frequency to set, Hz.
    pub rate_hz: f64,
    /// Scans the kernel buffers.
    pub buffer_scans: u32,
    /// Rotation of the sensor's axes into the IMU frame, `[x, y, z, w]`.
    pub mount: [f64; 4],
    /// `T_cam_imu`: `qx qy qz qw px py pz` (the IMU in the camera frame, metres); default the
    /// fusion's.
    pub t_cam_imu: Option<[f64; 7]>,
}

impl Default for ImuConfig {
    fn default() -> Self {
        ImuConfig {
            source: "iio:/sys/bus/iio/devices/iio:device0".into(),
            dev: None,
            rate_hz: 1000.0,
            buffer_scans: 2048,
            mount: [0.0, 0.0, 0.0, 1.0],
            t_cam_imu: None,
        }
    }
}

/// `[vo]`.
#[derive(Clone, Debug, PartialEq, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct VoConfig {
    /// `udp:HOST:PORT`, `mcap:FILE` or `none`.
    pub source: String,
}

impl Default for VoConfig {
    fn default() -> Self {
        VoConfig {
            source: "udp:127.0.0.1:5600".into(),
        }
    }
}

/// `[pipeline]`: when records are emitted (`egopose::pipeline::Config`'s `hop` and `prepad`;
/// the README's Latency section). The defaults are [`crate::pipeline::Config::LIVE`]'s: every
/// frame emitted at its own tick.
#[derive(Clone, Debug, PartialEq, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PipelineConfig {
    /// Frames between segment solves, 1..=10.
    pub hop: usize,
    /// Start the segment ring with copies of its first frame.
    pub prepad: bool,
}

impl Default for PipelineConfig {
    fn default() -> Self {
        let d = crate::pipeline::Config::LIVE;
        PipelineConfig {
            hop: d.hop,
            prepad: d.prepad,
        }
    }
}

/// `[model]`: the local model's precision. `auto` (the default) times both embedded models at
/// start-up and keeps the faster (`egopose::device::tract::load_embedded`); the log says what
/// it measured.
#[derive(Clone, Debug, PartialEq, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ModelConfig {
    /// `auto`, `f32` or `int8`.
    pub precision: String,
}

impl Default for ModelConfig {
    fn default() -> Self {
        ModelConfig {
            precision: "auto".into(),
        }
    }
}

/// `[wearer]`: who wears the headset. With `bone_lengths_m` (metres, the 14 bones of
/// `egopose::skeleton::BONES` in order, as measured on the wearer) the solves' bone term holds
/// each bone to the wearer's length instead of to its mean over the segment (README, "Report
/// clips": measured with the true lengths; the detector's own lengths do worse than none).
#[derive(Clone, Debug, Default, PartialEq, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct WearerConfig {
    /// The wearer's bone lengths, metres.
    pub bone_lengths_m: Option<Vec<f32>>,
}

/// The whole file.
#[derive(Clone, Debug, Default, PartialEq, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Config {
    /// A calibration file (JSON or OCamCalib text); default the shipped one.
    pub calibration: Option<PathBuf>,
    /// The camera.
    pub camera: CameraConfig,
    /// The IMU.
    pub imu: ImuConfig,
    /// The visual odometry.
    pub vo: VoConfig,
    /// The pipeline's emission settings.
    pub pipeline: PipelineConfig,
    /// The local model.
    pub model: ModelConfig,
    /// The wearer.
    pub wearer: WearerConfig,
}

impl Config {
    /// Parses a config file's text; `file` names it in errors.
    pub fn parse(text: &str, file: &str) -> Result<Config, String> {
        let c: Config = toml::from_str(text).map_err(|e| {
            let line = e
                .span()
                .map(|r| text[..r.start.min(text.len())].matches('\n').count() + 1);
            match line {
                Some(l) => format!("{file}:{l}: {}", e.message()),
                None => format!("{file}: {}", e.message()),
            }
        })?;
        c.check().map_err(|e| format!("{file}: {e}"))?;
        Ok(c)
    }

    /// Reads a config file.
    pub fn read(path: &Path) -> Result<Config, String> {
        let text = std::fs::read_to_string(path)
            .map_err(|e| format!("{}: cannot read: {e}", path.display()))?;
        Self::parse(&text, &path.display().to_string())
    }

    /// Checks what the types alone do not.
    pub fn check(&self) -> Result<(), String> {
        Source::parse("camera", &self.camera.source)?;
        Source::parse("imu", &self.imu.source)?;
        Source::parse("vo", &self.vo.source)?;
        let c = &self.camera;
        if c.width == 0 || c.height == 0 {
            return Err("camera.width and camera.height must be positive".into());
        }
        self.precision()?;
        self.bone_lengths()?;
        if !(1..=crate::pipeline::B).contains(&self.pipeline.hop) {
            return Err(format!(
                "pipeline.hop {}: must be 1..={}",
                self.pipeline.hop,
                crate::pipeline::B
            ));
        }
        if !(c.fps.is_finite() && c.fps > 0.0) {
            return Err(format!("camera.fps {}: must be positive", c.fps));
        }
        if !(self.imu.rate_hz.is_finite() && self.imu.rate_hz > 0.0) {
            return Err(format!(
                "imu.rate_hz {}: must be positive",
                self.imu.rate_hz
            ));
        }
        let n = self.imu.mount.iter().map(|v| v * v).sum::<f64>().sqrt();
        if (n - 1.0).abs() > 1e-6 {
            return Err(format!("imu.mount is not a unit quaternion (|q| = {n})"));
        }
        if let Some(t) = self.imu.t_cam_imu {
            let n = t[..4].iter().map(|v| v * v).sum::<f64>().sqrt();
            if (n - 1.0).abs() > 1e-6 || !t.iter().all(|v| v.is_finite()) {
                return Err(format!(
                    "imu.t_cam_imu: the quaternion is not unit length (|q| = {n})"
                ));
            }
        }
        Ok(())
    }

    /// The fusion's settings: its defaults with this file's extrinsic and IMU rate.
    pub fn fusion(&self) -> FusionConfig {
        let mut f = FusionConfig {
            imu_rate_hz: self.imu.rate_hz,
            ..FusionConfig::default()
        };
        if let Some(t) = self.imu.t_cam_imu {
            f.q_cam_imu = [t[0], t[1], t[2], t[3]];
            f.p_cam_imu = [t[4], t[5], t[6]];
        }
        f
    }

    /// The nominal frame period, ns.
    pub fn frame_period_ns(&self) -> i64 {
        (1e9 / self.camera.fps).round() as i64
    }

    /// The local model's precision policy (`[model] precision`).
    pub fn precision(&self) -> Result<super::tract::PrecisionPolicy, String> {
        self.model
            .precision
            .parse()
            .map_err(|e: String| format!("model.{e}"))
    }

    /// The wearer's bone lengths (`[wearer] bone_lengths_m`), checked.
    pub fn bone_lengths(&self) -> Result<Option<[f32; crate::skeleton::NUM_BONES]>, String> {
        self.wearer
            .bone_lengths_m
            .as_deref()
            .map(super::session::bone_lengths)
            .transpose()
            .map_err(|e| format!("wearer.bone_lengths_m: {e}"))
    }

    /// The pipeline's settings: its defaults with this file's frame period, hop, prepad and
    /// the wearer's bone lengths.
    pub fn pipeline(&self) -> crate::pipeline::Config {
        let d = crate::pipeline::Config::LIVE;
        let bones = self.bone_lengths().ok().flatten();
        crate::pipeline::Config {
            hop: self.pipeline.hop,
            prepad: self.pipeline.prepad,
            frame_period_ns: self.frame_period_ns(),
            local: crate::solve::Config {
                bone_lengths: bones,
                ..d.local
            },
            global: crate::solve::Config {
                bone_lengths: bones,
                ..d.global
            },
            ..d
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sources_parse_and_bad_ones_are_named() {
        assert_eq!(
            Source::parse("camera", "v4l:/dev/video2"),
            Ok(Source::V4l("/dev/video2".into()))
        );
        assert_eq!(
            Source::parse("imu", "iio:/sys/a,/sys/b"),
            Ok(Source::Iio(vec!["/sys/a".into(), "/sys/b".into()]))
        );
        assert_eq!(
            Source::parse("vo", "udp:0.0.0.0:5600"),
            Ok(Source::Udp("0.0.0.0:5600".into()))
        );
        assert_eq!(Source::parse("vo", "none"), Ok(Source::None));
        assert_eq!(
            Source::parse("imu", "mcap:s.mcap"),
            Ok(Source::Mcap("s.mcap".into()))
        );
        let e = |r: &str, s: &str| Source::parse(r, s).unwrap_err();
        assert_eq!(
            e("camera", "none"),
            "camera source \"none\": a camera is v4l:/dev/videoN or mcap:FILE"
        );
        assert_eq!(
            e("vo", "udp:5600"),
            "vo source \"udp:5600\": expected udp:HOST:PORT"
        );
        assert_eq!(
            e("imu", "spi:/dev/x"),
            "imu source \"spi:/dev/x\": expected v4l:, iio:, udp:, mcap: or none"
        );
        assert!(e("imu", "iio:a,b,c").contains("one or two"));
        assert!(e("camera", "v4l:").contains("no path"));
    }

    #[test]
    fn config_files_parse_with_defaults_and_name_unknown_keys() {
        let c = Config::parse(
            "[camera]\nsource = \"mcap:x.mcap\"\nwidth = 256\nheight = 256\n[imu]\nsource = \"none\"\nt_cam_imu = [0, 0, 0, 1, 0.1, 0, 0]\n",
            "e.toml",
        )
        .unwrap();
        assert_eq!((c.camera.width, c.camera.format), (256, Format::Grey));
        assert_eq!(c.vo, VoConfig::default());
        assert_eq!(c.fusion().p_cam_imu, [0.1, 0.0, 0.0]);
        assert_eq!(c.frame_period_ns(), 40_000_000);
        let e = |t: &str| Config::parse(t, "e.toml").unwrap_err();
        assert!(
            e("[camera]\nwidht = 3\n").starts_with("e.toml:2: unknown field `widht`"),
            "{}",
            e("[camera]\nwidht = 3\n")
        );
        assert!(
            e("[imu]\nrate_hz = \"fast\"\n").starts_with("e.toml:2: invalid type"),
            "{}",
            e("[imu]\nrate_hz = \"fast\"\n")
        );
        assert!(e("colour = 1\n").contains("unknown field `colour`"));
        assert_eq!(
            e("[vo]\nsource = \"tcp:x:1\"\n"),
            "e.toml: vo source \"tcp:x:1\": expected v4l:, iio:, udp:, mcap: or none"
        );
        assert!(e("[imu]\nmount = [0, 0, 0, 2]\n").contains("imu.mount is not a unit quaternion"));
        // The model's precision, checked.
        assert_eq!(
            Config::parse("", "e.toml").unwrap().precision(),
            Ok(crate::device::tract::PrecisionPolicy::Auto)
        );
        assert_eq!(
            Config::parse("[model]\nprecision = \"int8\"\n", "e.toml")
                .unwrap()
                .precision(),
            Ok(crate::device::tract::PrecisionPolicy::Fixed(
                crate::device::tract::Precision::Int8
            ))
        );
        assert_eq!(
            e("[model]\nprecision = \"fp16\"\n"),
            "e.toml: model.precision \"fp16\": expected auto, f32 or int8"
        );
        // The pipeline's emission settings, checked.
        let p = Config::parse("[pipeline]\nhop = 1\nprepad = true\n", "e.toml")
            .unwrap()
            .pipeline();
        assert_eq!((p.hop, p.prepad, p.frame_period_ns), (1, true, 40_000_000));
        assert_eq!(
            e("[pipeline]\nhop = 11\n"),
            "e.toml: pipeline.hop 11: must be 1..=10"
        );
        // The wearer's bone lengths reach both solves; a wrong count or value is named.
        let l = crate::skeleton::MEAN3D_BONE_LENGTHS;
        let list = l.map(|x| x.to_string()).join(", ");
        let p = Config::parse(&format!("[wearer]\nbone_lengths_m = [{list}]\n"), "e.toml")
            .unwrap()
            .pipeline();
        assert_eq!(
            (p.local.bone_lengths, p.global.bone_lengths),
            (Some(l), Some(l))
        );
        let p = Config::parse("", "e.toml").unwrap().pipeline();
        assert_eq!((p.local.bone_lengths, p.global.bone_lengths), (None, None));
        assert_eq!(
            e("[wearer]\nbone_lengths_m = [0.1, 0.2]\n"),
            "e.toml: wearer.bone_lengths_m: 2 values, expected 14 (metres, skeleton::BONES order)"
        );
        let mut bad = l.map(|x| x.to_string());
        bad[0] = "-0.1".into();
        let bad = bad.join(", ");
        assert_eq!(
            e(&format!("[wearer]\nbone_lengths_m = [{bad}]\n")),
            "e.toml: wearer.bone_lengths_m: bone 0 is -0.1, expected a length in metres (0 to 2)"
        );
        // The shipped example parses.
        let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("docs/deploy/egopose.toml");
        Config::read(&p).unwrap();
    }
}
