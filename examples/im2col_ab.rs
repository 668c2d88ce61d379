//! The vendored tract-core's im2col patches (vendor/tract-core/PATCHES.md: the lazy even-run
//! packing the f32 model's convolutions use, the panel-major eager packing the int8 model's use)
//! against the release's packing, in one process, runs alternated so that both see the same
//! machine:
//!
//! ```sh
//! taskset -c 1 cargo run --release --example im2col_ab -- [MODEL.onnx] [PAIRS]
//! ```
//!
//! Optimises the model as `egopose::device::tract` does (input `1 x 1 x 256 x 256`), runs it on
//! the fixed timing input (`egopose::device::tract::timing_input`) once with each packing and
//! fails unless every output is bit for bit the same, then times PAIRS (default 300) pairs of
//! runs, the release's packing and the patch's in turn, and prints both medians and the median
//! of the per-pair ratios as JSON. A paired ratio is what a shared, noisy machine can still
//! measure: a slow moment slows both runs of a pair.
use std::time::Instant;
use tract_onnx::prelude::*;
use tract_onnx::tract_core::internal::{bail, format_err};
use tract_onnx::tract_core::ops::cnn::conv::set_plain_im2col;

fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn main() -> TractResult<()> {
    let mut args = std::env::args().skip(1);
    let path = args
        .next()
        .unwrap_or_else(|| "models/local/pose_f32.onnx".into());
    let pairs: usize = match args.next() {
        Some(p) => p.parse().map_err(|e| format_err!("PAIRS {p:?}: {e}"))?,
        None => 300,
    };
    let model = tract_onnx::onnx()
        .model_for_path(&path)?
        .with_input_fact(0, f32::fact([1, 1, 256, 256]).into())?
        .into_optimized()?
        .into_runnable()?;
    let mut state = model.spawn()?;
    let pixels = egopose::device::tract::timing_input();
    let input = Tensor::from_shape(&[1, 1, 256, 256], &pixels[..])?.into_tvalue();
    let mut outputs = Vec::new();
    for plain in [true, false] {
        set_plain_im2col(plain);
        let out = state.run(tvec![input.clone()])?;
        outputs.push(
            out.iter()
                .map(|t| t.as_bytes().to_vec())
                .collect::<Vec<_>>(),
        );
    }
    if outputs[0] != outputs[1] {
        bail!("{path}: the patched im2col packing changed the model's outputs");
    }
    let (mut release, mut patched, mut ratio) = (Vec::new(), Vec::new(), Vec::new());
    for _ in 0..pairs.max(1) {
        let mut pair = [0.0; 2];
        for (i, plain) in [true, false].into_iter().enumerate() {
            set_plain_im2col(plain);
            let t = Instant::now();
            state.run(tvec![input.clone()])?;
            pair[i] = t.elapsed().as_secs_f64() * 1e3;
        }
        release.push(pair[0]);
        patched.push(pair[1]);
        ratio.push(pair[1] / pair[0]);
    }
    set_plain_im2col(false);
    println!(
        "{{\"model\":{path:?},\"pairs\":{},\"outputs_identical\":true,\"release_ms\":{:.3},\"patched_ms\":{:.3},\"patched_over_release\":{:.3}}}",
        release.len(),
        median(&mut release),
        median(&mut patched),
        median(&mut ratio)
    );
    Ok(())
}
