//! One function per parser of outside bytes: what each fuzz target runs on libFuzzer's input,
//! and what `tests/fuzz_regression.rs` runs on every committed corpus file and crash (so CI
//! replays them in bounded time, without the nightly toolchain). Each returns nothing: the
//! property is that the parser answers any input with a value or an error, never a panic, and
//! that what it accepts is usable (every accessor read, every value finite where promised).
#![allow(dead_code)] // each fuzz target uses one of these

use egopose::hal;
use std::path::Path;

/// Bytes as text, as the file loaders see them (they read UTF-8 and fail otherwise).
fn text(data: &[u8]) -> Option<&str> {
    std::str::from_utf8(data).ok()
}

/// A calibration file: the JSON format and OCamCalib's `calib_results.txt`.
pub fn calib(data: &[u8]) {
    let Some(t) = text(data) else { return };
    let p = Path::new("fuzz.json");
    if let Ok(c) = egopose::device::calib::parse_json(t, p) {
        let _ = format!("{c:?}");
    }
    if let Ok(c) = egopose::device::calib::parse_ocam_txt(t, Path::new("fuzz.txt")) {
        let _ = format!("{c:?}");
    }
}

/// A BVH motion capture file.
pub fn bvh(data: &[u8]) {
    let Some(t) = text(data) else { return };
    if let Ok((m, info)) = egopose::tools::mocap::bvh::parse_bvh_str(t, "fuzz") {
        let _ = format!("{info:?} {}", m.times_s.len());
    }
}

/// A DeepMimic skeleton and motion (JSON).
pub fn deepmimic(data: &[u8]) {
    let Some(t) = text(data) else { return };
    let _ = egopose::tools::mocap::deepmimic::parse_skeleton(t, "fuzz");
    let _ = egopose::tools::mocap::deepmimic::parse_motion(t, "fuzz", None);
    let _ = egopose::tools::mocap::deepmimic::parse_motion(t, "fuzz", Some(1.0 / 15.0));
}

/// A recorded session (MCAP): everything the reader kept is read back.
pub fn mcap(data: &[u8]) {
    let Ok(rec) = hal::recording::Recording::from_bytes(data.to_vec()) else {
        return;
    };
    let _ = rec.damage().map(|d| d.to_string());
    let _ = rec.session();
    let mut px = 0u64;
    for f in rec.frames() {
        px += f.data().iter().map(|&b| b as u64).sum::<u64>();
    }
    let _ = (
        px,
        rec.imu().len(),
        rec.vo().len(),
        rec.ground_truth().len(),
    );
    let _ = rec.poses().len();
    if let Some(m) = rec.session() {
        let _ = egopose::device::session::fusion_config(m);
        let _ = egopose::device::session::pipeline_settings(m);
    }
}

/// The message codecs inside a recording.
pub fn wire(data: &[u8]) {
    use hal::wire;
    let Some((&which, b)) = data.split_first() else {
        return;
    };
    match which % 5 {
        0 => {
            let _ = wire::decode_frame(b, 1);
            let _ = wire::decode_frame(b, 2);
        }
        1 => drop(wire::decode_imu(b)),
        2 => drop(wire::decode_vo(b)),
        3 => drop(wire::decode_ground_truth(b)),
        _ => {
            let _ = wire::decode_pose(b, 1);
            let _ = wire::decode_pose(b, 2);
        }
    }
}

/// An ONNX model file, as `--model FILE` loads it (without the manifest check).
pub fn onnx(data: &[u8]) {
    let calib = egopose::camera::Calibration::default_egowholemocap();
    let _ = egopose::device::tract::TractModel::from_onnx_bytes(data, "fuzz.onnx", &calib);
}

/// The board's TOML config and its source specs.
pub fn config(data: &[u8]) {
    let Some(t) = text(data) else { return };
    if let Ok(c) = egopose::device::config::Config::parse(t, "fuzz.toml") {
        let _ = c.fusion();
        // A config that parses has checked wearer lengths, and they reach both solves.
        let p = c.pipeline();
        if let Some(l) = p.global.bone_lengths {
            assert!(l.iter().all(|x| x.is_finite() && *x > 0.0));
            assert_eq!(p.local.bone_lengths, Some(l));
        }
    }
    // The same text as a recording's wearer_bone_lengths metadata.
    let mut m = std::collections::BTreeMap::new();
    m.insert(
        egopose::device::session::WEARER_BONES_KEY.to_string(),
        t.to_string(),
    );
    if let Ok(Some(l)) = egopose::device::session::wearer_bone_lengths(&m) {
        assert!(l.iter().all(|x| x.is_finite() && *x > 0.0));
    }
    for role in ["camera", "imu", "vo"] {
        let _ = egopose::device::config::Source::parse(role, t);
    }
}

/// A VO pose datagram from the tracker (UDP).
pub fn vo_datagram(data: &[u8]) {
    if let Ok(v) = hal::datagram::parse_vo(data) {
        assert!(
            v.p_map_cam
                .iter()
                .chain(&v.q_map_cam)
                .all(|x| x.is_finite())
        );
    }
}

/// IIO: a `*_type` string (the first line) and scans of the layout it gives (the rest).
pub fn iio(data: &[u8]) {
    use hal::iio::{Channel, Role, ScanLayout, ScanType};
    let nl = data.iter().position(|&b| b == b'\n').unwrap_or(data.len());
    let Some(t) = text(&data[..nl]) else { return };
    let Ok(ty) = ScanType::parse(t) else { return };
    let rest = data.get(nl + 1..).unwrap_or(&[]);
    let ch = |name: &str, role: Role, index: u32, ty: ScanType| Channel {
        name: name.into(),
        role,
        index,
        ty,
        offset_in_scan: 0,
        scale: 1e-3,
        offset: 0.0,
    };
    let layout = ScanLayout::place(vec![
        ch("accel_x", Role::Accel(0), 0, ty),
        ch("anglvel_y", Role::Gyro(1), 1, ty),
        ch(
            "timestamp",
            Role::Timestamp,
            2,
            ScanType::parse("le:s64/64>>0").unwrap(),
        ),
    ]);
    for scan in rest.chunks_exact(layout.size.max(1)) {
        let _ = layout.decode(scan);
    }
}

/// The avatar outputs' encoders (VMC over OSC) on any record: joints, confidences, the
/// camera's rotation and the status from the bytes.
pub fn osc(data: &[u8]) {
    use egopose::avatar::{Avatar, vmc};
    use hal::{PoseRecord, TrackStatus};
    let mut f = data
        .chunks_exact(4)
        .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]));
    let mut next = || f.next().unwrap_or(0.0);
    let mut avatar = Avatar::default();
    let mut frame = vmc::Frame::default();
    for k in 0..(data.len() / 256).clamp(1, 8) {
        let joints = core::array::from_fn(|_| [next(), next(), next()]);
        let confidence = core::array::from_fn(|_| next());
        let visibility = core::array::from_fn(|_| next());
        let q = [next(), next(), next(), next()];
        let rec = PoseRecord {
            seq: k as u64,
            t_ns: k as i64 * 40_000_000,
            status: if next() > 0.0 {
                TrackStatus::Tracked
            } else {
                TrackStatus::Coasting
            },
            joints_world: joints,
            confidence,
            visibility,
            camera: (q != [0.0; 4]).then_some(hal::CameraPose {
                p_world_cam: [next(), next(), next()],
                q_world_cam: q,
            }),
        };
        let (pose, offsets) = avatar.pose(&rec);
        frame.encode(&pose, &offsets, next(), rec.status == TrackStatus::Tracked);
        let _ = frame.datagrams().map(<[u8]>::len).sum::<usize>();
    }
}

/// The text inputs of the evaluation and replay tools: pose CSV, TUM trajectories, fault specs.
pub fn text_inputs(data: &[u8]) {
    // A heatmap file's header (`replay --heatmaps`, read by the same header parser): binary, so
    // before the text check.
    let _ = egopose::tools::npy::parse(data, egopose::tools::npy::Dtype::F32, &[15, 64, 64]);
    let _ = egopose::tools::npy::parse(data, egopose::tools::npy::Dtype::U8, &[]);
    let Some(t) = text(data) else { return };
    let _ = egopose::device::csv::parse_pose_csv(t, "fuzz.csv");
    let _ = egopose::device::tum::parse_tum(t, "fuzz.txt");
    let _ = hal::faults::FaultPlan::parse(t, 1);
    let _ = egopose::device::session::parse_t_cam_imu(t);
    // A detections file (`replay --detections`): every row it accepts is drawable.
    if let Ok(rows) = egopose::tools::detections::parse_detections(t, "fuzz.csv") {
        let calib = egopose::camera::Calibration::default_egowholemocap();
        use egopose::local::LocalModel as _;
        let frames: Vec<(u64, i64)> = rows.iter().map(|r| (r.frame, r.t_ns)).collect();
        let mut model = egopose::tools::detections::DetectionsModel::new(rows, &calib);
        let _ = model.check_frames(frames.iter().copied(), "fuzz.csv");
        let s = egopose::local::INPUT_SIDE as u32;
        let px = vec![128u8; (s * s) as usize];
        let mut out = Box::new(egopose::local::LocalOutput::zeroed());
        for &(seq, t) in frames.iter().take(4) {
            let f = hal::Frame::new_checked(seq, t, s, s, s, hal::PixelFormat::Grey8, &px)
                .expect("a crop-sized GREY8 frame");
            model
                .infer(&f, &mut out)
                .expect("a row's frame has an output");
            assert!(out.is_finite());
        }
    }
}
