//! The vendored tract-core's convolution patches (vendor/tract-core/PATCHES.md) against the
//! release's code, in one process, runs alternated so that both see the same machine:
//!
//! ```sh
//! taskset -c 1 cargo run --release --example im2col_ab -- [MODEL.onnx] [PAIRS] [--conv [--release] [--layers]] [--retained-heap]
//! ```
//!
//! Without `--conv` it times the im2col patches (the lazy even-run packing the f32 model's
//! convolutions took before the direct convolution, the panel-major eager packing the int8
//! model's take) against the release's packing, in one plan, by the run-time switch
//! `set_plain_im2col`. With `--conv` it times the direct f32 convolution (`ShiftConv`) against
//! the lowering it replaces (lazy im2col, with the even-run packing, and a matrix product; with
//! `--release`, the release's packing): two plans of the same model, optimised with
//! `set_plain_conv` on and off. `--retained-heap` first sets the C heap as the firmware's binary
//! does (`egopose::device::heap`), so that large buffers freed by one run are reused by the next
//! instead of being mapped afresh; by default the heap is as the process starts. `--layers`
//! (with `--conv`) then times 60 more pairs node by node (tract's `run_plan_with_eval` hook)
//! and prints, per convolution the patch lowered, the median time of the nodes each plan made of
//! it (named after it: `NAME`, `NAME.pad`, `NAME.matmatmul`, ...) and their ratio, one JSON line
//! each.
//!
//! Optimises the model as `egopose::device::tract` does (input `1 x 1 x 256 x 256`), runs it on
//! the fixed timing input (`egopose::device::tract::timing_input`) once each way and fails
//! unless every output is bit for bit the same, then times PAIRS (default 300) pairs of runs,
//! the baseline and the patch in turn, and prints both medians and the median of the per-pair
//! ratios as JSON. A paired ratio is what a shared, noisy machine can still measure: a
//! slow moment slows both runs of a pair.
use std::collections::BTreeMap;
use std::time::Instant;
use tract_onnx::prelude::*;
use tract_onnx::tract_core::internal::{bail, format_err};
use tract_onnx::tract_core::ops::cnn::conv::{set_plain_conv, set_plain_im2col};

fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn plan(path: &str) -> TractResult<std::sync::Arc<TypedSimplePlan>> {
    tract_onnx::onnx()
        .model_for_path(path)?
        .with_input_fact(0, f32::fact([1, 1, 256, 256]).into())?
        .into_optimized()?
        .into_runnable()
}

fn main() -> TractResult<()> {
    let mut positional = Vec::new();
    let (mut conv, mut release, mut retained, mut layers) = (false, false, false, false);
    for arg in std::env::args().skip(1) {
        match arg.as_str() {
            "--conv" => conv = true,
            "--release" => release = true,
            "--retained-heap" => retained = true,
            "--layers" => layers = true,
            _ => positional.push(arg),
        }
    }
    let mut positional = positional.into_iter();
    let path = positional
        .next()
        .unwrap_or_else(|| "models/local/pose_f32.onnx".into());
    let pairs: usize = match positional.next() {
        Some(p) => p.parse().map_err(|e| format_err!("PAIRS {p:?}: {e}"))?,
        None => 300,
    };
    if (release || layers) && !conv {
        bail!("--release and --layers go with --conv");
    }
    if retained && !egopose::device::heap::retain_freed_memory() {
        bail!("--retained-heap: the heap policy could not be set");
    }
    // [baseline, patched]; with --conv two plans, else one plan and the run-time switch
    let mut states = Vec::new();
    if conv {
        for plain in [true, false] {
            set_plain_conv(plain);
            states.push(plan(&path)?.spawn()?);
        }
    } else {
        states.push(plan(&path)?.spawn()?);
    }
    let pixels = egopose::device::tract::timing_input();
    let input = Tensor::from_shape(&[1, 1, 256, 256], &pixels[..])?.into_tvalue();
    let mut run = |patched: bool| -> TractResult<TVec<TValue>> {
        if conv {
            set_plain_im2col(release);
            states[patched as usize].run(tvec![input.clone()])
        } else {
            set_plain_im2col(!patched);
            states[0].run(tvec![input.clone()])
        }
    };
    let mut outputs = Vec::new();
    for patched in [false, true] {
        let out = run(patched)?;
        outputs.push(
            out.iter()
                .map(|t| t.as_bytes().to_vec())
                .collect::<Vec<_>>(),
        );
    }
    if outputs[0] != outputs[1] {
        bail!("{path}: the patch changed the model's outputs");
    }
    let (mut baseline, mut patched, mut ratio) = (Vec::new(), Vec::new(), Vec::new());
    for _ in 0..pairs.max(1) {
        let mut pair = [0.0; 2];
        for (i, p) in [false, true].into_iter().enumerate() {
            let t = Instant::now();
            run(p)?;
            pair[i] = t.elapsed().as_secs_f64() * 1e3;
        }
        baseline.push(pair[0]);
        patched.push(pair[1]);
        ratio.push(pair[1] / pair[0]);
    }
    set_plain_im2col(false);
    println!(
        "{{\"model\":{path:?},\"patch\":\"{}\",\"baseline\":\"{}\",\"heap\":\"{}\",\"pairs\":{},\"outputs_identical\":true,\"baseline_ms\":{:.3},\"patched_ms\":{:.3},\"patched_over_baseline\":{:.3}}}",
        if conv { "direct conv" } else { "im2col" },
        match (conv, release) {
            (false, _) => "release im2col packing",
            (true, false) => "lazy im2col with the even-run packing",
            (true, true) => "lazy im2col with the release packing",
        },
        if retained { "retained" } else { "default" },
        baseline.len(),
        median(&mut baseline),
        median(&mut patched),
        median(&mut ratio)
    );
    if layers {
        set_plain_im2col(release);
        let mut per_layer: [BTreeMap<String, Vec<f64>>; 2] = Default::default();
        for _ in 0..60 {
            for (plan, times) in states.iter_mut().zip(per_layer.iter_mut()) {
                let mut run: BTreeMap<String, f64> = BTreeMap::new();
                plan.run_plan_with_eval(tvec![input.clone()], |ctx, st, node, inp| {
                    let t = Instant::now();
                    let out = tract_onnx::tract_core::plan::eval(ctx, st, node, inp);
                    let layer = node.name.split('.').next().unwrap_or_default().to_string();
                    *run.entry(layer).or_default() += t.elapsed().as_secs_f64() * 1e3;
                    out
                })?;
                for (layer, t) in run {
                    times.entry(layer).or_default().push(t);
                }
            }
        }
        set_plain_im2col(false);
        let direct: Vec<String> = states[1]
            .model()
            .nodes()
            .iter()
            .filter(|n| n.op().name() == "ShiftConv")
            .map(|n| n.name.clone())
            .collect();
        for layer in direct {
            let [b, p] = &mut per_layer;
            let (Some(b), Some(p)) = (b.get_mut(&layer), p.get_mut(&layer)) else {
                continue;
            };
            let (b, p) = (median(b), median(p));
            println!(
                "{{\"layer\":{layer:?},\"baseline_ms\":{b:.3},\"patched_ms\":{p:.3},\"patched_over_baseline\":{:.3}}}",
                p / b
            );
        }
    }
    Ok(())
}
