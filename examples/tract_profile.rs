//! Per-node time of an ONNX model in tract, one thread, with and without the firmware's heap
//! policy (`src/device/heap.rs`):
//!
//! ```sh
//! taskset -c 1 cargo run --release --example tract_profile -- models/local/pose_f32.onnx [RUNS] [TOP]
//! ```
//!
//! Optimises the model as `egopose::device::tract` does (input fixed at `1 x 1 x 256 x 256`),
//! warms it up, then times every node of RUNS runs (default 30) through tract's
//! `run_plan_with_eval` hook and prints the per-op-kind and per-node medians (the TOP slowest
//! nodes, default 12), the run's total,
//! and a plain `run` timed without the hook. The input is a fixed texture, so two runs print
//! comparable numbers. A tool for finding where inference time goes, not a benchmark of record
//! (that is `cargo bench --bench local`).
use std::collections::BTreeMap;
use std::time::Instant;
use tract_onnx::prelude::*;

fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn profile(path: &str, runs: usize, top: usize) -> TractResult<()> {
    let model = tract_onnx::onnx()
        .model_for_path(path)?
        .with_input_fact(0, f32::fact([1, 1, 256, 256]).into())?
        .into_optimized()?
        .into_runnable()?;
    let mut state = model.spawn()?;
    let input: Tensor =
        tract_ndarray::Array4::<f32>::from_shape_fn((1, 1, 256, 256), |(_, _, y, x)| {
            ((x * 7 + y * 3) % 255) as f32 / 255.0
        })
        .into();
    let input = input.into_tvalue();
    for _ in 0..5 {
        state.run(tvec![input.clone()])?;
    }
    // (node name, op name) -> one time per run, ms
    let mut nodes: Vec<((String, String, String), Vec<f64>)> = Vec::new();
    for _ in 0..runs {
        let mut i = 0;
        state.run_plan_with_eval(tvec![input.clone()], |ctx, st, node, inp| {
            let t = Instant::now();
            let out = tract_onnx::tract_core::plan::eval(ctx, st, node, inp);
            let dt = t.elapsed().as_secs_f64() * 1e3;
            if nodes.len() <= i {
                nodes.push((
                    (
                        node.name.clone(),
                        node.op().name().to_string(),
                        node.op().info().unwrap_or_default().join("; "),
                    ),
                    Vec::new(),
                ));
            }
            nodes[i].1.push(dt);
            i += 1;
            out
        })?;
    }
    let mut by_op: BTreeMap<String, f64> = BTreeMap::new();
    let mut total = 0.0;
    let mut rows: Vec<(f64, &str, &str, &str)> = Vec::new();
    for ((name, op, info), times) in nodes.iter_mut() {
        let m = median(times);
        *by_op.entry(op.clone()).or_default() += m;
        total += m;
        rows.push((m, name, op, info));
    }
    let mut plain: Vec<f64> = (0..runs)
        .map(|_| {
            let t = Instant::now();
            state
                .run(tvec![input.clone()])
                .map(|_| t.elapsed().as_secs_f64() * 1e3)
        })
        .collect::<TractResult<_>>()?;
    println!(
        "sum of node medians {total:.3} ms; plain run median {:.3} ms ({runs} runs)",
        median(&mut plain)
    );
    let mut ops: Vec<_> = by_op.into_iter().collect();
    ops.sort_by(|a, b| b.1.total_cmp(&a.1));
    for (op, t) in ops {
        println!("  {op:24} {t:7.3} ms");
    }
    rows.sort_by(|a, b| b.0.total_cmp(&a.0));
    for (t, name, op, info) in rows.iter().take(top) {
        println!("  {name:36} {op:20} {t:7.3} ms");
        if !info.is_empty() {
            println!("      {info}");
        }
    }
    Ok(())
}

fn main() -> TractResult<()> {
    let mut args = std::env::args().skip(1);
    let path = args
        .next()
        .unwrap_or_else(|| "models/local/pose_f32.onnx".into());
    let runs = args
        .next()
        .map_or(Ok(30), |r| r.parse())
        .unwrap_or(30)
        .max(1);
    let top = args.next().and_then(|t| t.parse().ok()).unwrap_or(12);
    println!("== {path}, default heap");
    profile(&path, runs, top)?;
    println!(
        "== {path}, retained heap (src/device/heap.rs; applied: {})",
        egopose::device::heap::retain_freed_memory()
    );
    profile(&path, runs, top)
}
