//! The shipped priors: the native decoder against the ONNX export run in tract and against the
//! golden onnxruntime outputs (max abs error <= 1e-4 m), the encoder mean against the golden JAX
//! values, and the native Jacobian of the embedded weights against central differences of an
//! f64 reference (all data from `models/prior/`, part of the repository).
#![allow(clippy::needless_range_loop)] // (frame, joint, axis) index math reads plainer

mod prior_support;

use egopose::prior::{self, C, GLOBAL, LOCAL, Scratch, Segment, SeqVae, T};
use prior_support::{Lcg, Net};
use tract_onnx::prelude::*;

const TOL_M: f32 = 1e-4;

type Vae = SeqVae<'static, { prior::LOCAL_HIDDEN }, { prior::LOCAL_LATENT }>;
const D: usize = prior::LOCAL_LATENT;
const H: usize = prior::LOCAL_HIDDEN;

fn models() -> std::path::PathBuf {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("models/prior")
}

#[derive(serde::Deserialize)]
struct Golden {
    latent: usize,
    hidden: usize,
    decoder: Vec<DecoderCase>,
    encoder: Vec<EncoderCase>,
}

#[derive(serde::Deserialize)]
struct DecoderCase {
    z: Vec<f32>,
    joints: Vec<f32>,
}

#[derive(serde::Deserialize)]
struct EncoderCase {
    window: Vec<f32>,
    mu: Vec<f32>,
}

fn golden(frame: &str) -> Golden {
    let p = models().join(format!("parity_{frame}.json"));
    serde_json::from_slice(&std::fs::read(&p).unwrap()).unwrap()
}

fn flat(seg: &Segment) -> Vec<f32> {
    seg.iter().flatten().flatten().copied().collect()
}

fn segment(x: &[f32]) -> Segment {
    let mut s = [[[0.0; 3]; 15]; T];
    for t in 0..T {
        for c in 0..C {
            s[t][c / 3][c % 3] = x[t * C + c];
        }
    }
    s
}

fn max_abs(a: &[f32], b: &[f32]) -> f32 {
    assert_eq!(a.len(), b.len());
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f32::max)
}

fn tract_decoder(frame: &str) -> std::sync::Arc<TypedRunnableModel> {
    tract_onnx::onnx()
        .model_for_path(models().join(format!("{frame}_decoder.onnx")))
        .unwrap()
        .into_optimized()
        .unwrap()
        .into_runnable()
        .unwrap()
}

fn run_tract(model: &std::sync::Arc<TypedRunnableModel>, z: &[f32]) -> Vec<f32> {
    let input = Tensor::from_shape(&[1, z.len()], z).unwrap();
    let out = model.run(tvec!(input.into())).unwrap();
    let v = out[0].to_plain_array_view::<f32>().unwrap();
    assert_eq!(v.shape(), &[1, T, C]);
    v.iter().copied().collect()
}

fn check_frame(frame: &str, vae: &Vae) {
    let g = golden(frame);
    assert_eq!((g.latent, g.hidden), (D, H));
    let model = tract_decoder(frame);
    let mut s = Scratch::new();
    let mut out = [[[0.0; 3]; 15]; T];
    let mut worst_ort = 0.0f32;
    let mut worst_tract = 0.0f32;
    // The golden z vectors, then seeded random ones further out.
    let mut zs: Vec<Vec<f32>> = g.decoder.iter().map(|c| c.z.clone()).collect();
    let mut rng = Lcg(42);
    for _ in 0..8 {
        zs.push(rng.vec(D, 2.5));
    }
    for (i, z) in zs.iter().enumerate() {
        let za: [f32; D] = z.as_slice().try_into().unwrap();
        vae.decode(&za, &mut s, &mut out);
        let native = flat(&out);
        worst_tract = worst_tract.max(max_abs(&native, &run_tract(&model, z)));
        if let Some(c) = g.decoder.get(i) {
            worst_ort = worst_ort.max(max_abs(&native, &c.joints));
        }
    }
    println!(
        "{frame}: max |native - tract| = {worst_tract:.2e} m, |native - onnxruntime| = {worst_ort:.2e} m"
    );
    assert!(
        worst_tract <= TOL_M,
        "{frame}: native vs tract {worst_tract} m"
    );
    assert!(
        worst_ort <= TOL_M,
        "{frame}: native vs onnxruntime {worst_ort} m"
    );
    for c in &g.encoder {
        let mu = vae.encode(&segment(&c.window), &mut s);
        for (a, b) in mu.iter().zip(&c.mu) {
            assert!(
                (a - b).abs() <= 1e-4 * (1.0 + b.abs()),
                "{frame}: encoder {mu:?} vs JAX {:?}",
                c.mu
            );
        }
    }
}

#[test]
fn local_prior_matches_onnx_in_tract_and_the_golden_values() {
    check_frame("local", &LOCAL);
}

#[test]
fn global_prior_matches_onnx_in_tract_and_the_golden_values() {
    check_frame("global", &GLOBAL);
}

fn net_of(vae: &Vae) -> Net {
    let w = vae.weights();
    Net {
        h: H,
        d: D,
        slope: w.leaky_slope,
        t: [
            w.norm_mean,
            w.norm_std,
            w.enc_conv0_w,
            w.enc_conv0_b,
            w.enc_conv1_w,
            w.enc_conv1_b,
            w.enc_mu_w,
            w.enc_mu_b,
            w.dec_fc_w,
            w.dec_fc_b,
            w.dec_conv0_w,
            w.dec_conv0_b,
            w.dec_conv1_w,
            w.dec_conv1_b,
            w.enc_lin_w,
            w.dec_lin_w,
        ]
        .iter()
        .map(|s| s.to_vec())
        .collect(),
    }
}

/// Central differences of the f64 reference with a 1e-6 step (well inside one linear piece of
/// the LeakyReLU net for these z, and rounding of 1e-16 / 1e-6 = 1e-10): the f32 forward-mode
/// Jacobian must agree to 1e-4 m per unit z (f32 accumulation over ~100 terms is ~1e-6
/// relative; the Jacobian's entries are up to ~0.1 m per unit z).
#[test]
fn embedded_jacobians_match_central_differences() {
    for (frame, vae) in [("local", &LOCAL), ("global", &GLOBAL)] {
        let net = net_of(vae);
        let mut rng = Lcg(7);
        let z: [f32; D] = core::array::from_fn(|_| rng.next());
        let mut s = Scratch::new();
        let mut out = [[[0.0; 3]; 15]; T];
        let mut jac = [[[0.0; D]; C]; T];
        vae.decode_with_jacobian(&z, &mut s, &mut out, &mut jac);
        let zr: Vec<f64> = z.iter().map(|v| *v as f64).collect();
        let step = 1e-6;
        let (mut worst, mut scale) = (0.0f64, 0.0f64);
        for d in 0..D {
            let (mut zp, mut zm) = (zr.clone(), zr.clone());
            zp[d] += step;
            zm[d] -= step;
            let (p, m) = (net.ref_decode_f64(&zp), net.ref_decode_f64(&zm));
            for t in 0..T {
                for c in 0..C {
                    let fd = (p[t][c] - m[t][c]) / (2.0 * step);
                    worst = worst.max((fd - jac[t][c][d] as f64).abs());
                    scale = scale.max(fd.abs());
                }
            }
        }
        println!("{frame}: max |J - FD| = {worst:.2e} m per unit z (max |J| {scale:.3})");
        assert!(scale > 1e-3);
        assert!(
            worst < 1e-4,
            "{frame}: Jacobian vs central differences {worst}"
        );
    }
}
