//! The device's own composition allocates nothing per frame outside tract: `Pipeline::step`
//! over the shipped CNN (f32, in tract), the ESKF fusion fed the recording's IMU and VO, and
//! both segment solves, for 1000 frames of a simulated walk after start-up.
//!
//! The local model is wrapped in [`Measured`], which counts the allocations made inside each
//! `infer` (tract's intermediate tensors) on its own; the test asserts that every allocation
//! `step` made was one of those, and prints tract's count (a measurement: the README reports
//! it). The recording is made by `egopose sim` and read into memory, its IMU and VO sorted into
//! ticks, before the count starts; each frame is borrowed from the file buffer outside the
//! counted call, so the file reader is not in the counted window. The bundled walk (CMU 131_01) is
//! 8.3 s; the test walks it forth, back and forth again (a BVH of the clip's frames in
//! palindrome order, so the motion stays continuous for the IMU) to get 41 s, 1000+ frames.
mod alloc_support;

use alloc_support::count_bytes;
use egopose::camera::Calibration;
use egopose::fusion::{Fusion, FusionConfig};
use egopose::hal::recording::Recording;
use egopose::hal::{Frame, FrameSource, ImuSample, ImuSource, OdometrySource, TrackStatus, VoPose};
use egopose::device::tract::{Precision, TractModel};
use egopose::local::{LocalError, LocalModel, LocalOutput};
use egopose::pipeline::{Config, Inputs, Pipeline, heatmap_ring};

#[global_allocator]
static GLOBAL: alloc_support::Counting = alloc_support::Counting;

/// A local model whose own allocations are tallied apart from the caller's.
struct Measured<M> {
    inner: M,
    runs: usize,
    allocs: usize,
    bytes: usize,
}

impl<M: LocalModel> LocalModel for Measured<M> {
    fn infer(&mut self, frame: &Frame<'_>, out: &mut LocalOutput) -> Result<(), LocalError> {
        let (r, (n, b)) = count_bytes(|| self.inner.infer(frame, out));
        self.runs += 1;
        self.allocs += n;
        self.bytes += b;
        r
    }
}

/// One tick's IMU and VO (what had arrived by its frame's time); the frame is the recording's.
struct Tick {
    t_ns: i64,
    imu: Vec<ImuSample>,
    vo: Vec<VoPose>,
}

fn load(rec: &Recording) -> Vec<Tick> {
    let mut src = rec.replay();
    let mut ticks = Vec::new();
    loop {
        let got = src
            .frames
            .next_frame(|f| {
                let mut imu = Vec::new();
                while let Some(s) = src.imu.poll_imu(f.t_ns).unwrap() {
                    imu.push(s);
                }
                let mut vo = Vec::new();
                while let Some(v) = src.vo.poll_vo(f.t_ns).unwrap() {
                    vo.push(v);
                }
                ticks.push(Tick {
                    t_ns: f.t_ns,
                    imu,
                    vo,
                });
            })
            .unwrap();
        if got.is_none() {
            break;
        }
    }
    ticks
}

/// The BVH at `path` with its motion played `laps` times, every other lap backwards.
fn palindrome(path: &str, laps: usize) -> String {
    let text = std::fs::read_to_string(path).unwrap();
    let at = text.find("Frames:").expect("a BVH MOTION section");
    let (head, motion) = text.split_at(at);
    let mut lines = motion.lines();
    let n: usize = lines.next().unwrap()["Frames:".len()..]
        .trim()
        .parse()
        .unwrap();
    let frame_time = lines.next().unwrap();
    let frames: Vec<&str> = lines.filter(|l| !l.trim().is_empty()).collect();
    assert_eq!(frames.len(), n);
    let mut order: Vec<usize> = Vec::new();
    for lap in 0..laps {
        // Each lap starts at the frame after the turning point.
        let skip = usize::from(lap > 0);
        if lap % 2 == 0 {
            order.extend((0..n).skip(skip));
        } else {
            order.extend((0..n).rev().skip(skip));
        }
    }
    let mut out = format!("{head}Frames: {}\n{frame_time}\n", order.len());
    for i in order {
        out.push_str(frames[i]);
        out.push('\n');
    }
    out
}

/// One test function only: another test's set-up would allocate inside this one's windows.
/// The body runs on a thread with a 64 MiB stack: the pipeline (two D = 80 solvers, the model's
/// output, the ring's bookkeeping: about 1.3 MB) is built by value before it is boxed, which
/// the test harness's 2 MiB threads do not hold in an unoptimised build. The counter is per
/// thread, and everything counted happens on that thread.
#[test]
fn step_allocates_only_inside_tract_over_a_1000_frame_replay_with_fusion() {
    std::thread::Builder::new()
        .stack_size(64 << 20)
        .spawn(body)
        .unwrap()
        .join()
        .unwrap();
}

fn body() {
    let (_v, n) = count_bytes(|| vec![1u8; 10]);
    assert!(n.0 >= 1, "the counter does not see allocations");

    let dir = std::env::temp_dir().join(format!("egopose-device-alloc-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let bvh = dir.join("walk_palindrome.bvh");
    std::fs::write(&bvh, palindrome("tests/data/mocap/cmu_131_01_bvh11.bvh", 5)).unwrap();
    let rec = dir.join("walk.mcap");
    let sim = std::process::Command::new(env!("CARGO_BIN_EXE_egopose"))
        .arg("sim")
        .arg(&bvh)
        .args(["--size", "256", "--out"])
        .arg(&rec)
        .output()
        .unwrap();
    assert!(
        sim.status.success(),
        "egopose sim: {}",
        String::from_utf8_lossy(&sim.stderr)
    );
    let rec = Recording::open(&rec).unwrap();
    let _ = std::fs::remove_dir_all(&dir);
    let ticks = load(&rec);
    assert!(ticks.len() >= 1000, "{} frames", ticks.len());

    let calib = Calibration::default_egowholemocap();
    let model = Measured {
        inner: TractModel::from_embedded(Precision::F32, &calib).unwrap(),
        runs: 0,
        allocs: 0,
        bytes: 0,
    };
    let mut ring = heatmap_ring();
    let mut pipe = Box::new(Pipeline::new(
        &Config::DEFAULT,
        &calib,
        model,
        Fusion::new(&FusionConfig::default()),
        &mut ring,
    ));
    // Start-up: the first second (fusion anchoring, the first segments, tract's first runs,
    // which size its buffers) is outside the counted window.
    let warm = 25;
    let (mut records, mut tracked) = (0usize, 0usize);
    let (mut allocs, mut bytes) = (0usize, 0usize);
    let mut tract_before = (0, 0, 0);
    for (i, t) in ticks.iter().enumerate() {
        if i == warm {
            let m = pipe.model_mut();
            tract_before = (m.runs, m.allocs, m.bytes);
        }
        let frame = rec.frame(i).unwrap();
        assert_eq!(frame.t_ns, t.t_ns, "frame {i} is the tick's frame");
        let ((n, k), (a, b)) = count_bytes(|| {
            let o = pipe.step(
                t.t_ns,
                &Inputs {
                    frame: Some(&frame),
                    imu: &t.imu,
                    vo: &t.vo,
                },
            );
            let k = o
                .iter()
                .filter(|r| r.record.status == TrackStatus::Tracked)
                .count();
            (o.iter().count(), k)
        });
        records += n;
        tracked += k;
        if i >= warm {
            allocs += a;
            bytes += b;
        }
    }
    let ((n, _), (a, b)) = count_bytes(|| {
        let o = pipe.finish(ticks.last().unwrap().t_ns);
        (o.iter().count(), ())
    });
    records += n;
    allocs += a;
    bytes += b;
    let m = pipe.model_mut();
    let (runs, t_allocs, t_bytes) = (
        m.runs - tract_before.0,
        m.allocs - tract_before.1,
        m.bytes - tract_before.2,
    );
    assert_eq!(records, ticks.len(), "one record per frame");
    assert!(
        tracked * 10 >= ticks.len() * 9,
        "the fusion tracks the walk: {tracked} of {} frames tracked",
        ticks.len()
    );
    assert!(runs >= 1000, "{runs} counted tract runs");
    assert_eq!(
        (allocs - t_allocs, bytes - t_bytes),
        (0, 0),
        "Pipeline::step allocated outside tract over {runs} frames"
    );
    println!(
        "{runs} frames after start-up: 0 allocations outside tract; tract (f32) {} allocations \
         ({:.0} per run), {:.1} MB requested ({:.2} MB per run)",
        t_allocs,
        t_allocs as f64 / runs as f64,
        t_bytes as f64 / 1e6,
        t_bytes as f64 / 1e6 / runs as f64
    );
}
