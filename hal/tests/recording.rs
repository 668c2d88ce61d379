//! Recordings: round trip bit for bit, replay through the source traits, determinism, and damage
//! (truncation, flipped bytes, foreign files) reported clearly with the prefix before it intact.

use std::cell::RefCell;
use std::collections::BTreeMap;
use std::io::{Cursor, Seek, SeekFrom, Write};
use std::rc::Rc;

use egopose_hal::recording::{
    GroundTruth, Recording, RecordingError, RecordingWriter, SessionInfo, Stream, WriterOptions,
};
use egopose_hal::{
    CameraPose, Clock, ErrorKind, Frame, FrameSource, ImuSample, ImuSource, InvalidReason,
    NUM_JOINTS, OdometrySource, PixelFormat, Polled, PoseRecord, PoseSink, TrackStatus, VoPose,
    VoState,
};

/// An owned frame, as written.
#[derive(Clone, Debug)]
struct OwnedFrame {
    seq: u64,
    t_ns: i64,
    width: u32,
    height: u32,
    stride: u32,
    format: PixelFormat,
    data: Vec<u8>,
}

impl OwnedFrame {
    fn as_frame(&self) -> Frame<'_> {
        Frame::new_checked(
            self.seq,
            self.t_ns,
            self.width,
            self.height,
            self.stride,
            self.format,
            &self.data,
        )
        .expect("test frame geometry")
    }
}

/// One message as written, in write (= file) order.
#[derive(Clone, Debug)]
enum Msg {
    Frame(OwnedFrame),
    Imu(ImuSample),
    Vo(VoPose),
    Gt(GroundTruth),
    Pose(PoseRecord),
}

/// A deterministic generator of awkward f32 values (signed zeros, subnormals, extremes).
struct Gen(u64);

impl Gen {
    fn next_u32(&mut self) -> u32 {
        self.0 = self
            .0
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (self.0 >> 33) as u32
    }
    fn f(&mut self) -> f32 {
        match self.next_u32() % 16 {
            0 => -0.0,
            1 => 0.0,
            2 => f32::from_bits(1), // smallest subnormal
            3 => f32::MAX,
            4 => -f32::MIN_POSITIVE,
            _ => (self.next_u32() as f32 / u32::MAX as f32 - 0.5) * 20.0,
        }
    }
    fn arr<const N: usize>(&mut self) -> [f32; N] {
        std::array::from_fn(|_| self.f())
    }
    fn joints(&mut self) -> [[f32; 3]; NUM_JOINTS] {
        std::array::from_fn(|_| self.arr())
    }
}

const STATUSES: [TrackStatus; 8] = [
    TrackStatus::Tracked,
    TrackStatus::Coasting,
    TrackStatus::Invalid(InvalidReason::SequenceGap),
    TrackStatus::Invalid(InvalidReason::BadFrame),
    TrackStatus::Invalid(InvalidReason::ModelFailure),
    TrackStatus::Invalid(InvalidReason::NoCameraPose),
    TrackStatus::Invalid(InvalidReason::WarmingUp),
    TrackStatus::Invalid(InvalidReason::SolverRejected),
];

/// A synthetic session: `secs` seconds of frames at 25 Hz (grey and YUYV, several sizes, stride
/// padding, one dropped frame), IMU at 400 Hz, VO at 25 Hz (with a Lost stretch and a map reset),
/// ground truth and pose records with every status. Returned in write order.
fn session(secs: u32) -> Vec<Msg> {
    let mut g = Gen(7);
    let mut out = Vec::new();
    let t0: i64 = 1_000_000; // 1 ms: times start above zero
    let frame_dt: i64 = 40_000_000;
    let imu_dt: i64 = 2_500_000;
    let n_frames = 25 * secs as i64;
    let mut imu_k: i64 = 0;
    let mut seq: u64 = 100;
    for k in 0..n_frames {
        let t = t0 + k * frame_dt;
        // IMU samples up to and including the frame time (the tie t == frame time happens).
        while t0 + imu_k * imu_dt <= t {
            out.push(Msg::Imu(ImuSample {
                t_ns: t0 + imu_k * imu_dt,
                gyro_rad_s: g.arr(),
                accel_m_s2: g.arr(),
            }));
            imu_k += 1;
        }
        if k == 7 {
            seq += 1; // a dropped frame: the sequence jumps
        }
        let (format, width, height, stride) = match k % 4 {
            0 => (PixelFormat::Grey8, 64, 48, 64),
            1 => (PixelFormat::Grey8, 37, 21, 40), // stride padding
            2 => (PixelFormat::Yuyv, 32, 16, 64),
            _ => (
                PixelFormat::Yuyv,
                2 + 2 * (k as u32 % 5),
                1 + k as u32 % 3,
                24,
            ),
        };
        let len =
            stride as usize * (height as usize - 1) + width as usize * format.bytes_per_pixel();
        let data = (0..len).map(|i| (i as u32 ^ g.next_u32()) as u8).collect();
        out.push(Msg::Frame(OwnedFrame {
            seq,
            t_ns: t,
            width,
            height,
            stride,
            format,
            data,
        }));
        out.push(Msg::Gt(GroundTruth {
            seq,
            t_ns: t,
            joints_world: g.joints(),
            p_world_cam: g.arr(),
            q_world_cam: g.arr(),
        }));
        let lost = (10..14).contains(&k);
        out.push(Msg::Vo(VoPose {
            t_ns: t,
            p_map_cam: g.arr(),
            q_map_cam: g.arr(),
            map_id: if k < 14 { 0 } else { 1 },
            state: if lost {
                VoState::Lost
            } else {
                VoState::Tracking
            },
        }));
        out.push(Msg::Pose(PoseRecord {
            seq,
            t_ns: t,
            status: STATUSES[k as usize % STATUSES.len()],
            joints_world: g.joints(),
            confidence: g.arr(),
            visibility: g.arr(),
            // Every other record carries the camera it was lifted with (layout v2).
            camera: (k % 2 == 0).then(|| CameraPose {
                p_world_cam: g.arr(),
                q_world_cam: [0.0, 0.0, 0.6, 0.8],
            }),
        }));
        seq += 1;
    }
    out
}

fn info() -> SessionInfo {
    let mut extra = BTreeMap::new();
    extra.insert("seed".to_string(), "7".to_string());
    extra.insert("device".to_string(), "sim".to_string());
    SessionInfo {
        calibration: "fisheye_sim.json".into(),
        extra,
    }
}

fn write_msg<W: Write + Seek>(w: &mut RecordingWriter<W>, m: &Msg) {
    match m {
        Msg::Frame(f) => w.write_frame(&f.as_frame()),
        Msg::Imu(s) => w.write_imu(s),
        Msg::Vo(v) => w.write_vo(v),
        Msg::Gt(g) => w.write_ground_truth(g),
        Msg::Pose(p) => w.send(p), // through the PoseSink trait
    }
    .expect("valid test sample");
}

fn write_session(msgs: &[Msg], chunk_size: u64) -> Vec<u8> {
    let mut w = RecordingWriter::with_options(
        Cursor::new(Vec::new()),
        &info(),
        WriterOptions { chunk_size },
    )
    .unwrap();
    for m in msgs {
        write_msg(&mut w, m);
    }
    w.finish().unwrap().into_inner()
}

fn bits(v: &[f32]) -> Vec<u32> {
    v.iter().map(|x| x.to_bits()).collect()
}

fn same_frame(a: &OwnedFrame, b: &Frame<'_>) -> bool {
    a.seq == b.seq()
        && a.t_ns == b.t_ns()
        && a.width == b.width()
        && a.height == b.height()
        && a.stride == b.stride()
        && a.format == b.format()
        && a.data == b.data()
}

fn same_imu(a: &ImuSample, b: &ImuSample) -> bool {
    a.t_ns == b.t_ns
        && bits(&a.gyro_rad_s) == bits(&b.gyro_rad_s)
        && bits(&a.accel_m_s2) == bits(&b.accel_m_s2)
}

fn same_vo(a: &VoPose, b: &VoPose) -> bool {
    a.t_ns == b.t_ns
        && bits(&a.p_map_cam) == bits(&b.p_map_cam)
        && bits(&a.q_map_cam) == bits(&b.q_map_cam)
        && a.map_id == b.map_id
        && a.state == b.state
}

fn same_gt(a: &GroundTruth, b: &GroundTruth) -> bool {
    a.seq == b.seq
        && a.t_ns == b.t_ns
        && bits(a.joints_world.as_flattened()) == bits(b.joints_world.as_flattened())
        && bits(&a.p_world_cam) == bits(&b.p_world_cam)
        && bits(&a.q_world_cam) == bits(&b.q_world_cam)
}

fn same_pose(a: &PoseRecord, b: &PoseRecord) -> bool {
    a.seq == b.seq
        && a.t_ns == b.t_ns
        && a.status == b.status
        && bits(a.joints_world.as_flattened()) == bits(b.joints_world.as_flattened())
        && bits(&a.confidence) == bits(&b.confidence)
        && a.camera
            .map(|c| (bits(&c.p_world_cam), bits(&c.q_world_cam)))
            == b.camera
                .map(|c| (bits(&c.p_world_cam), bits(&c.q_world_cam)))
}

/// Asserts that what `rec` holds is exactly the first k written messages, for some k; returns k.
fn assert_prefix(msgs: &[Msg], rec: &Recording) -> usize {
    let k = rec.message_count();
    assert!(k <= msgs.len());
    let (mut f, mut i, mut v, mut g, mut p) = (0, 0, 0, 0, 0);
    for m in &msgs[..k] {
        match m {
            Msg::Frame(x) => {
                let got = rec.frame(f).expect("frame in prefix");
                assert!(same_frame(x, &got), "frame {f} differs");
                f += 1;
            }
            Msg::Imu(x) => {
                assert!(same_imu(x, &rec.imu()[i]), "imu {i} differs");
                i += 1;
            }
            Msg::Vo(x) => {
                assert!(same_vo(x, &rec.vo()[v]), "vo {v} differs");
                v += 1;
            }
            Msg::Gt(x) => {
                assert!(same_gt(x, &rec.ground_truth()[g]), "gt {g} differs");
                g += 1;
            }
            Msg::Pose(x) => {
                assert!(same_pose(x, &rec.poses()[p]), "pose {p} differs");
                p += 1;
            }
        }
    }
    // The per-channel counts add up to k, so nothing outside the prefix was read.
    assert_eq!(
        (rec.frame_count(), rec.imu().len(), rec.vo().len()),
        (f, i, v),
        "read messages are not a prefix of the written ones"
    );
    assert_eq!((rec.ground_truth().len(), rec.poses().len()), (g, p));
    k
}

#[test]
fn round_trip_is_bit_identical_with_summary_and_metadata() {
    let msgs = session(2);
    let bytes = write_session(&msgs, 16 * 1024);
    let rec = Recording::from_bytes(bytes).unwrap();
    assert_eq!(rec.damage(), None);
    rec.check().unwrap();
    assert_eq!(assert_prefix(&msgs, &rec), msgs.len());
    assert!(rec.chunk_count() > 3, "the test wants several chunks");
    assert_eq!(rec.profile(), "egopose");
    let meta = rec.session().expect("session metadata");
    assert_eq!(meta["calibration"], "fisheye_sim.json");
    assert_eq!(meta["seed"], "7");
    assert_eq!(meta["format_version"], "1");
    assert!(meta["writer"].starts_with("egopose-hal "));
    let stats = rec.channel_stats();
    assert_eq!(stats[Stream::Frame.index()].count, 50);
    assert_eq!(stats[Stream::Imu.index()].count, rec.imu().len());
    // 400 Hz over the 49 frame intervals, both ends included.
    assert_eq!(rec.imu().len(), 49 * 16 + 1);
    assert_eq!(stats[Stream::Frame.index()].first_t_ns, Some(1_000_000));
    assert_eq!(
        stats[Stream::Frame.index()].last_t_ns,
        Some(1_000_000 + 49 * 40_000_000)
    );
    // The session exercises what it claims to.
    assert!(rec.vo().iter().any(|v| v.state == VoState::Lost));
    assert!(rec.vo().iter().any(|v| v.map_id == 1));
    for s in STATUSES {
        assert!(rec.poses().iter().any(|p| p.status == s), "{s:?} missing");
    }
    assert!(rec.frames().any(|f| f.format() == PixelFormat::Yuyv));
    assert!(rec.frames().any(|f| f.stride() > f.width()));
    let seqs: Vec<u64> = rec.frames().map(|f| f.seq()).collect();
    assert!(
        seqs.windows(2).any(|w| w[1] == w[0] + 2),
        "the dropped frame survives"
    );
}

#[test]
fn frame_bytes_beyond_the_geometry_are_not_stored() {
    let data: Vec<u8> = (0..100).collect();
    // 4x3 grey, stride 6: the geometry needs 6*2 + 4 = 16 bytes; 100 are offered.
    let frame = Frame::new_checked(5, 10, 4, 3, 6, PixelFormat::Grey8, &data).unwrap();
    let mut w = RecordingWriter::new(Cursor::new(Vec::new()), &SessionInfo::default()).unwrap();
    w.write_frame(&frame).unwrap();
    let rec = Recording::from_bytes(w.finish().unwrap().into_inner()).unwrap();
    rec.check().unwrap();
    let back = rec.frame(0).unwrap();
    assert_eq!(back.data(), &data[..16]);
    assert_eq!(back.row(2), &data[12..16]);
    assert_eq!((back.seq(), back.t_ns(), back.stride()), (5, 10, 6));
}

#[test]
fn sources_replay_in_time_order_with_inclusive_until() {
    let msgs = session(1);
    let rec = Recording::from_bytes(write_session(&msgs, 8 * 1024)).unwrap();
    let imu: Vec<ImuSample> = msgs
        .iter()
        .filter_map(|m| if let Msg::Imu(s) = m { Some(*s) } else { None })
        .collect();

    // Boundary: until == t includes the sample, until == t - 1 does not.
    let mut src = rec.imu_source();
    let t1 = imu[1].t_ns;
    assert!(same_imu(
        &src.poll_imu(t1 - 1).unwrap().ready().unwrap(),
        &imu[0]
    ));
    assert_eq!(src.poll_imu(t1 - 1).unwrap(), Polled::NotYet);
    assert_eq!(src.poll_imu(i64::MIN).unwrap(), Polled::NotYet);
    assert!(same_imu(
        &src.poll_imu(t1).unwrap().ready().unwrap(),
        &imu[1]
    ));
    assert_eq!(src.poll_imu(t1).unwrap(), Polled::NotYet);

    // A pipeline-style loop over one Replay: each frame, then the IMU and VO up to its time.
    let mut replay = rec.replay();
    let mut got_imu = Vec::new();
    let mut got_vo = Vec::new();
    let mut frames = 0;
    while let Some(t) = replay.next_frame(|f| f.t_ns()).unwrap() {
        let mut last_imu = i64::MIN;
        while let Polled::Ready(s) = replay.poll_imu(t).unwrap() {
            assert!(s.t_ns <= t && s.t_ns >= last_imu);
            last_imu = s.t_ns;
            got_imu.push(s);
        }
        // The IMU sample at exactly the frame time is delivered with that frame.
        assert_eq!(last_imu, t);
        let vo = replay
            .poll_vo(t)
            .unwrap()
            .ready()
            .expect("one VO pose per frame");
        assert_eq!(vo.t_ns, t);
        assert!(replay.poll_vo(t).unwrap().ready().is_none());
        got_vo.push(vo);
        frames += 1;
    }
    assert_eq!(frames, 25);
    assert_eq!(got_imu.len(), imu.len());
    assert!(got_imu.iter().zip(&imu).all(|(a, b)| same_imu(a, b)));
    assert!(got_vo.iter().zip(rec.vo()).all(|(a, b)| same_vo(a, b)));
    // End of a clean file: no frame, the sample streams `Ended`, and it stays so.
    assert_eq!(replay.next_frame(|_| ()).unwrap(), None);
    for _ in 0..2 {
        assert_eq!(replay.poll_imu(i64::MAX).unwrap(), Polled::Ended);
        assert_eq!(replay.poll_vo(i64::MAX).unwrap(), Polled::Ended);
    }
    // The replay's clock stood at each frame's time; it stays at the last one.
    assert_eq!(replay.clock.now_ns(), rec.frame(24).unwrap().t_ns());
    // Cursors are independent: a fresh frame source starts over.
    assert_eq!(
        rec.frame_source().next_frame(|f| f.seq()).unwrap(),
        Some(100)
    );
}

#[test]
fn writing_is_deterministic() {
    let msgs = session(1);
    let a = write_session(&msgs, 16 * 1024);
    let b = write_session(&msgs, 16 * 1024);
    assert!(a == b, "same input gave different files");
    // And the bytes depend on the content: one changed sample changes the file.
    let mut changed = msgs.clone();
    if let Msg::Imu(s) = &mut changed[0] {
        s.gyro_rad_s[0] = f32::from_bits(s.gyro_rad_s[0].to_bits() ^ 1);
    }
    assert!(write_session(&changed, 16 * 1024) != a);
}

/// A `Write + Seek` whose bytes the test can look at while the writer still owns it: what is on
/// disk at that moment, were the process to die.
#[derive(Clone, Default)]
struct Shared(Rc<RefCell<Cursor<Vec<u8>>>>);

impl Write for Shared {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        self.0.borrow_mut().write(buf)
    }
    fn flush(&mut self) -> std::io::Result<()> {
        Ok(())
    }
}

impl Seek for Shared {
    fn seek(&mut self, pos: SeekFrom) -> std::io::Result<u64> {
        self.0.borrow_mut().seek(pos)
    }
}

#[test]
fn a_writer_killed_after_flush_loses_nothing_flushed() {
    let msgs = session(1);
    let out = Shared::default();
    let mut w =
        RecordingWriter::with_options(out.clone(), &info(), WriterOptions { chunk_size: 4096 })
            .unwrap();
    let half = msgs.len() / 2;
    for m in &msgs[..half] {
        write_msg(&mut w, m);
    }
    w.flush().unwrap();
    let on_disk = out.0.borrow().get_ref().clone();
    // More messages go into an open chunk that never gets closed.
    for m in &msgs[half..half + 20] {
        write_msg(&mut w, m);
    }
    let mid_chunk = out.0.borrow().get_ref().clone();
    for bytes in [on_disk, mid_chunk] {
        let rec = Recording::from_bytes(bytes).unwrap();
        let k = assert_prefix(&msgs, &rec);
        assert!(
            k >= half,
            "only {k} of the {half} flushed messages survived"
        );
        let e = rec.damage().expect("an unfinished file is damaged");
        assert_eq!(e.kind(), ErrorKind::Disconnected, "{e}");
        assert!(e.to_string().contains("truncated"), "{e}");
    }
    drop(w);
}

#[test]
fn truncation_anywhere_gives_a_prefix_then_a_disconnect() {
    let msgs = session(1);
    let bytes = write_session(&msgs, 8 * 1024);
    let n = bytes.len();
    let mut cuts: Vec<usize> = (0..=100).map(|p| n * p / 100).collect();
    cuts.extend(0..16); // inside the start magic and the header
    cuts.extend(n.saturating_sub(600)..n); // the last chunk's end, summary, footer, end magic
    let (last_chunk, last_len) = records(&bytes)
        .into_iter()
        .filter(|r| r.1 == 0x06)
        .map(|r| (r.0, r.2))
        .next_back()
        .unwrap();
    cuts.extend((0..=20).map(|i| last_chunk + (9 + last_len) * i / 20)); // inside the last chunk
    cuts.sort();
    cuts.dedup();
    let mut last_k = 0;
    for cut in cuts {
        let res = Recording::from_bytes(bytes[..cut].to_vec());
        if cut == n {
            let rec = res.unwrap();
            assert_eq!(rec.damage(), None);
            assert_eq!(assert_prefix(&msgs, &rec), msgs.len());
            continue;
        }
        let (k, e) = match res {
            Ok(rec) => {
                let k = assert_prefix(&msgs, &rec);
                (
                    k,
                    rec.damage()
                        .cloned()
                        .expect("a cut file must report damage"),
                )
            }
            Err(e) => {
                assert!(
                    cut < 8,
                    "only a file cut inside the magic fails to open ({cut}): {e}"
                );
                (0, e)
            }
        };
        let expected = if cut == 0 {
            ErrorKind::Corrupt
        } else {
            ErrorKind::Disconnected
        };
        assert_eq!(e.kind(), expected, "cut at {cut}: {e}");
        assert!(e.offset().unwrap() as usize <= cut, "cut at {cut}: {e}");
        assert!(k >= last_k, "a longer file gave fewer messages ({cut})");
        last_k = k;
        // The sources hand out the prefix, then the error.
        if let Ok(rec) = Recording::from_bytes(bytes[..cut].to_vec()) {
            let mut fs = rec.frame_source();
            let mut got = 0;
            let err = loop {
                match fs.next_frame(|_| ()) {
                    Ok(Some(())) => got += 1,
                    Ok(None) => panic!("cut at {cut}: clean end of a damaged file"),
                    Err(e) => break e,
                }
            };
            assert_eq!(got, rec.frame_count());
            assert_eq!(err.kind(), ErrorKind::Disconnected);
            let mut imu = rec.imu_source();
            while matches!(imu.poll_imu(i64::MAX), Ok(Polled::Ready(_))) {}
            assert!(imu.poll_imu(i64::MAX).is_err());
        }
    }
    // Cutting the summary off keeps every message.
    assert_eq!(last_k, msgs.len());
}

/// (offset, opcode, body length) of each top-level record, by the MCAP framing.
fn records(bytes: &[u8]) -> Vec<(usize, u8, usize)> {
    let mut out = Vec::new();
    let mut pos = 8;
    while pos + 9 <= bytes.len() - 8 {
        let len = u64::from_le_bytes(bytes[pos + 1..pos + 9].try_into().unwrap()) as usize;
        out.push((pos, bytes[pos], len));
        pos += 9 + len;
    }
    out
}

#[test]
fn a_flipped_byte_in_a_chunk_fails_its_crc_and_keeps_the_chunks_before() {
    let msgs = session(1);
    let bytes = write_session(&msgs, 8 * 1024);
    let chunks: Vec<(usize, usize)> = records(&bytes)
        .into_iter()
        .filter(|r| r.1 == 0x06)
        .map(|r| (r.0, r.2))
        .collect();
    assert!(chunks.len() >= 4);
    // Messages in the first two chunks: read a copy cut right after chunk 1 (no CRC damage).
    let (c2, c2_len) = chunks[2];
    let before = Recording::from_bytes(bytes[..c2].to_vec()).unwrap();
    let kept = before.message_count();
    assert!(kept > 0);

    let mut bad = bytes.clone();
    bad[c2 + 9 + c2_len / 2] ^= 0x10;
    let rec = Recording::from_bytes(bad).unwrap();
    let e = rec.damage().expect("flip must be detected").clone();
    assert_eq!(e.kind(), ErrorKind::Corrupt, "{e}");
    assert_eq!(e.offset(), Some(c2 as u64), "{e}");
    assert!(
        e.message().contains("chunk 2") && e.message().contains("CRC"),
        "{e}"
    );
    assert_eq!(assert_prefix(&msgs, &rec), kept);
    // The frame source delivers the good chunks' frames, then the CRC error.
    let mut fs = rec.frame_source();
    for _ in 0..before.frame_count() {
        assert!(fs.next_frame(|_| ()).unwrap().is_some());
    }
    assert_eq!(
        fs.next_frame(|_| ()).unwrap_err().kind(),
        ErrorKind::Corrupt
    );
}

#[test]
fn every_single_byte_flip_is_detected_and_never_panics() {
    // A small file, so every byte can be tried: 3 frames, IMU, VO, truth, poses, tiny chunks.
    let msgs: Vec<Msg> = session(1)
        .into_iter()
        .filter(|m| match m {
            Msg::Frame(f) => f.data.len() < 200,
            Msg::Imu(s) => s.t_ns < 50_000_000,
            _ => true,
        })
        .take(60)
        .collect();
    assert!(msgs.iter().filter(|m| matches!(m, Msg::Frame(_))).count() >= 2);
    let bytes = write_session(&msgs, 512);
    assert!(bytes.len() < 24_000, "{}", bytes.len());
    for i in 0..bytes.len() {
        for mask in [0x01u8, 0x80, 0xff] {
            let mut bad = bytes.clone();
            bad[i] ^= mask;
            match Recording::from_bytes(bad) {
                Err(e) => assert!(i < 8, "byte {i}: only the magic fails open: {e}"),
                Ok(rec) => {
                    let e = rec.damage().unwrap_or_else(|| {
                        panic!("flip of byte {i} (mask {mask:#x}) not detected")
                    });
                    assert!(
                        matches!(e.kind(), ErrorKind::Corrupt | ErrorKind::Disconnected),
                        "byte {i}: {e}"
                    );
                    assert_prefix(&msgs, &rec);
                }
            }
        }
    }
}

#[test]
fn foreign_files_give_clear_errors() {
    let e = Recording::from_bytes(Vec::new()).unwrap_err();
    assert_eq!(e.kind(), ErrorKind::Corrupt);
    assert!(e.message().contains("empty"), "{e}");
    let e = Recording::from_bytes(b"timestamp,joint,x,y,z\n0,head,1,2,3\n".to_vec()).unwrap_err();
    assert_eq!(e.kind(), ErrorKind::Corrupt);
    assert!(e.message().contains("not an MCAP file"), "{e}");
    let e = Recording::from_bytes(b"\x89MCA".to_vec()).unwrap_err();
    assert_eq!(e.kind(), ErrorKind::Disconnected, "{e}");
    // The magic alone: opens, nothing in it, truncated.
    let rec = Recording::from_bytes(b"\x89MCAP0\r\n".to_vec()).unwrap();
    assert_eq!(rec.message_count(), 0);
    assert_eq!(rec.damage().unwrap().kind(), ErrorKind::Disconnected);
    let dir = std::env::temp_dir().join(format!("egopose-rec-{}", std::process::id()));
    let e = Recording::open(dir.join("missing.mcap")).unwrap_err();
    assert_eq!(e.kind(), ErrorKind::Io);
    assert!(e.message().contains("missing.mcap"), "{e}");
}

/// An MCAP file from another writer: a foreign topic is skipped, a newer layout is Unsupported.
#[test]
fn other_writers_channels_are_skipped_and_newer_layouts_unsupported() {
    fn raw(schema_name: &str) -> Vec<u8> {
        let mut w = mcap::WriteOptions::new()
            .compression(None)
            .create(Cursor::new(Vec::new()))
            .unwrap();
        let other = w
            .add_schema("std_msgs/String", "ros1msg", b"string data")
            .unwrap();
        let other = w
            .add_channel(other, "/chatter", "ros1", &BTreeMap::new())
            .unwrap();
        let imu = w
            .add_schema(
                schema_name,
                "egopose-le-text",
                Stream::Imu.schema_text().as_bytes(),
            )
            .unwrap();
        let imu = w
            .add_channel(imu, "/imu", "egopose-le", &BTreeMap::new())
            .unwrap();
        let header = |channel_id, t| mcap::records::MessageHeader {
            channel_id,
            sequence: 0,
            log_time: t,
            publish_time: t,
        };
        w.write_to_known_channel(&header(other, 5), b"\x02\0\0\0hi")
            .unwrap();
        let mut payload = 5i64.to_le_bytes().to_vec();
        payload.extend(std::iter::repeat_n(0u8, 24));
        w.write_to_known_channel(&header(imu, 5), &payload).unwrap();
        w.finish().unwrap();
        w.into_inner().into_inner()
    }
    let rec = Recording::from_bytes(raw("egopose.ImuSample.v1")).unwrap();
    rec.check().unwrap();
    assert_eq!(rec.other_message_count(), 1);
    assert_eq!(rec.imu().len(), 1);
    assert_eq!(rec.imu()[0].t_ns, 5);
    assert_eq!(rec.profile(), "");

    let rec = Recording::from_bytes(raw("egopose.ImuSample.v2")).unwrap();
    let e = rec.damage().unwrap();
    assert_eq!(e.kind(), ErrorKind::Unsupported, "{e}");
    assert!(e.message().contains("egopose.ImuSample.v2"), "{e}");
    assert!(rec.imu().is_empty());
}

#[test]
fn the_writer_refuses_bad_samples_and_stays_usable() {
    let mut w = RecordingWriter::new(Cursor::new(Vec::new()), &SessionInfo::default()).unwrap();
    let imu = |t_ns, g: f32| ImuSample {
        t_ns,
        gyro_rad_s: [0.0, g, 0.0],
        accel_m_s2: [0.0, 0.0, 9.81],
    };
    let refused = |r: Result<(), RecordingError>, needle: &str| {
        let e = r.expect_err(needle);
        assert_eq!(e.kind(), ErrorKind::Other);
        assert!(e.message().contains(needle), "{e} lacks {needle:?}");
    };
    refused(w.write_imu(&imu(-1, 0.0)), "negative");
    refused(w.write_imu(&imu(10, f32::NAN)), "gyro_rad_s[1]");
    w.write_imu(&imu(10, 0.5)).unwrap();
    refused(w.write_imu(&imu(9, 0.0)), "before the channel's previous");
    w.write_imu(&imu(10, 0.25)).unwrap(); // equal time is allowed
    let mut gt = GroundTruth {
        seq: 0,
        t_ns: 3, // other channels keep their own order
        joints_world: [[0.0; 3]; NUM_JOINTS],
        p_world_cam: [0.0; 3],
        q_world_cam: [0.0, 0.0, 0.0, 1.0],
    };
    gt.joints_world[4][2] = f32::INFINITY;
    refused(w.write_ground_truth(&gt), "joints_world[14]");
    gt.joints_world[4][2] = 1.0;
    w.write_ground_truth(&gt).unwrap();
    // An inconsistent frame cannot reach the writer: `Frame` is made only by `new_checked`.
    let pixels = [0u8; 8];
    let bad = Frame::new_checked(1, 20, 4, 4, 4, PixelFormat::Grey8, &pixels).unwrap_err();
    assert_eq!(
        bad.to_string(),
        "frame buffer holds 8 bytes, geometry needs 16"
    );
    let mut pose = PoseRecord {
        seq: 0,
        t_ns: 30,
        status: TrackStatus::Tracked,
        joints_world: [[0.0; 3]; NUM_JOINTS],
        confidence: [1.0; NUM_JOINTS],
        visibility: [1.0; NUM_JOINTS],
        camera: Some(CameraPose {
            p_world_cam: [0.0, f32::NAN, 0.0],
            q_world_cam: [0.0, 0.0, 0.0, 1.0],
        }),
    };
    refused(w.write_pose(&pose), "p_world_cam[1] is NaN");
    pose.camera = None;
    w.write_pose(&pose).unwrap();
    let mut extra = BTreeMap::new();
    extra.insert("writer".to_string(), "me".to_string());
    let e = RecordingWriter::new(
        Cursor::new(Vec::new()),
        &SessionInfo {
            calibration: String::new(),
            extra,
        },
    )
    .err()
    .expect("reserved key");
    assert!(e.message().contains("reserved"), "{e}");

    let rec = Recording::from_bytes(w.finish().unwrap().into_inner()).unwrap();
    rec.check().unwrap();
    let gyro: Vec<f32> = rec.imu().iter().map(|s| s.gyro_rad_s[1]).collect();
    assert_eq!(gyro, [0.5, 0.25]);
    assert_eq!(rec.ground_truth().len(), 1);
    assert_eq!(rec.frame_count(), 0);
}

#[test]
fn create_and_open_a_file_on_disk() {
    let dir = std::env::temp_dir().join(format!("egopose-rec-file-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("session.mcap");
    let msgs = session(1);
    let mut w = RecordingWriter::create(&path, &info()).unwrap();
    for m in &msgs {
        write_msg(&mut w, m);
    }
    drop(w.finish().unwrap());
    let rec = Recording::open(&path).unwrap();
    rec.check().unwrap();
    assert_eq!(assert_prefix(&msgs, &rec), msgs.len());
    assert_eq!(
        rec.as_bytes(),
        &write_session(&msgs, WriterOptions::DEFAULT_CHUNK_SIZE)[..]
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn vo_latency_is_kept_and_replayed_at_arrival() {
    let pose = |t_ns: i64, map_id: u32| VoPose {
        t_ns,
        p_map_cam: [0.1, -0.2, t_ns as f32 * 1e-9],
        q_map_cam: [0.0, 0.0, 0.0, 1.0],
        map_id,
        state: VoState::Tracking,
    };
    // Image times 40 ms apart, each delivered 35 ms (plus jitter) later.
    let sent: Vec<(VoPose, i64)> = (0..6i64)
        .map(|k| {
            (
                pose(k * 40_000_000, 1),
                k * 40_000_000 + 35_000_000 + k * 1_000_000,
            )
        })
        .collect();
    let mut w = RecordingWriter::new(Cursor::new(Vec::new()), &info()).unwrap();
    for (p, at) in &sent {
        w.write_vo_received(p, *at).unwrap();
    }
    // A pose cannot arrive before its image was taken, and arrivals keep their order.
    let early = w
        .write_vo_received(&pose(400_000_000, 1), 399_000_000)
        .unwrap_err();
    assert!(early.message().contains("before it was taken"), "{early}");
    let late = w
        .write_vo_received(&pose(50_000_000, 1), 100_000_000)
        .unwrap_err();
    assert!(late.message().contains("time order"), "{late}");
    let rec = Recording::from_bytes(w.finish().unwrap().into_inner()).unwrap();
    rec.check().unwrap();
    let received: Vec<i64> = sent.iter().map(|(_, at)| *at).collect();
    assert_eq!(rec.vo_received_ns(), &received[..]);
    for (a, (b, _)) in rec.vo().iter().zip(&sent) {
        assert!(same_vo(a, b));
    }
    // The source hands a pose over at its arrival, not at its image time.
    let mut src = rec.vo_source();
    assert_eq!(src.poll_vo(sent[0].0.t_ns).unwrap(), Polled::NotYet);
    assert_eq!(src.poll_vo(received[0] - 1).unwrap(), Polled::NotYet);
    assert_eq!(
        src.poll_vo(received[0]).unwrap().ready().map(|p| p.t_ns),
        Some(0)
    );
    assert_eq!(src.poll_vo(received[0]).unwrap(), Polled::NotYet);
    let rest: Vec<i64> = std::iter::from_fn(|| src.poll_vo(i64::MAX).unwrap().ready())
        .map(|p| p.t_ns)
        .collect();
    assert_eq!(rest.len(), sent.len() - 1);
    // Poses written without latency arrive at their image time, as before.
    let mut w = RecordingWriter::new(Cursor::new(Vec::new()), &info()).unwrap();
    w.write_vo(&pose(5, 2)).unwrap();
    let rec = Recording::from_bytes(w.finish().unwrap().into_inner()).unwrap();
    assert_eq!(rec.vo_received_ns(), &[5]);
}
