//! `Pipeline::step` per-frame time distribution (median, p99, max) and replay throughput, with
//! the noisy detector (evaluation mode b) over the bundled CMU 131_01 walk played forward and
//! backward to 1000 frames, for each variant; one thread, the truth camera as tracker (the
//! fusion filter's cost is benchmarked in its own bench).
//!
//! `cargo bench --bench pipeline` (pin it with `taskset -c 0` for stable numbers). A plain
//! harness rather than criterion: the question is the distribution of one tick's time over a
//! stream (segment solves every `hop` frames make it bimodal), not the mean of a repeated call.

#[path = "../tests/pipeline_support/mod.rs"]
mod pipeline_support;

use egopose::camera::Calibration;
use egopose::hal::{Frame, PixelFormat};
use egopose::local::INPUT_SIDE;
use egopose::pipeline::{Config, Inputs, Pipeline, Variant, heatmap_ring};
use pipeline_support::{ScriptedCamera, long_truth, noisy_detector};
use std::time::Instant;

fn pct(sorted: &[f64], q: f64) -> f64 {
    sorted[((sorted.len() - 1) as f64 * q).round() as usize]
}

fn main() {
    // `cargo bench` passes `--bench`; a filter argument selects variants by name.
    let filter: Vec<String> = std::env::args()
        .skip(1)
        .filter(|a| !a.starts_with('-'))
        .collect();
    let n = 1000;
    let gt = long_truth(n);
    let calib = Calibration::default_egowholemocap();
    let px = pipeline_support::scene_pixels();
    let s = INPUT_SIDE as u32;
    println!("pipeline step, noisy detector, {n} frames of the bundled walk, hop 5");
    println!("| variant | median ms | p99 ms | max ms | detector ms (median) | frames/s |");
    println!("|---|---|---|---|---|---|");
    for variant in Variant::ALL {
        if !filter.is_empty() && !filter.iter().any(|f| variant.name().contains(f.as_str())) {
            continue;
        }
        let cfg = Config {
            variant,
            ..Config::DEFAULT
        };
        let det = noisy_detector(&gt, 1, |_| true);
        let mut ring = heatmap_ring();
        let mut pipe = Box::new(Pipeline::new(
            &cfg,
            &calib,
            det,
            ScriptedCamera::plain(&gt),
            &mut ring,
        ));
        let mut ms = Vec::with_capacity(n);
        let started = Instant::now();
        for g in &gt {
            let frame =
                Frame::new_checked(g.seq, g.t_ns, s, s, s, PixelFormat::Grey8, &px).unwrap();
            let t0 = Instant::now();
            let o = pipe.step(
                g.t_ns,
                &Inputs {
                    frame: Some(&frame),
                    ..Inputs::default()
                },
            );
            ms.push(t0.elapsed().as_secs_f64() * 1e3);
            std::hint::black_box(o);
        }
        let o = pipe.finish(gt.last().unwrap().t_ns);
        std::hint::black_box(o);
        let wall = started.elapsed().as_secs_f64();
        // The detector alone, for the share of the tick it takes.
        let mut det = noisy_detector(&gt, 1, |_| true);
        let mut out = Box::new(egopose::local::LocalOutput::zeroed());
        let mut dms: Vec<f64> = gt
            .iter()
            .take(200)
            .map(|g| {
                let frame =
                    Frame::new_checked(g.seq, g.t_ns, s, s, s, PixelFormat::Grey8, &px).unwrap();
                let t0 = Instant::now();
                egopose::local::LocalModel::infer(&mut det, &frame, &mut out).unwrap();
                t0.elapsed().as_secs_f64() * 1e3
            })
            .collect();
        dms.sort_by(f64::total_cmp);
        ms.sort_by(f64::total_cmp);
        println!(
            "| {} | {:.3} | {:.3} | {:.3} | {:.3} | {:.0} |",
            variant.name(),
            pct(&ms, 0.5),
            pct(&ms, 0.99),
            ms[ms.len() - 1],
            pct(&dms, 0.5),
            n as f64 / wall
        );
    }
}
