//! The native prior kernels on seeded random nets: encoder and decoder against a literal f64
//! reference of the contract's formulas (layouts, padding, flatten order), the forward-mode
//! Jacobian against central differences, and the shape checks.
#![allow(clippy::needless_range_loop)] // (frame, joint, axis) index math reads plainer

mod prior_support;

use egopose::prior::net::{decoder_macs, jacobian_macs};
use egopose::prior::{C, Scratch, Segment, SegmentJacobian, SeqVae, T};
use prior_support::{Lcg, Net, moving_mean_segment};

const H: usize = 6;
const D: usize = 4;

fn max_abs(a: &Segment, b: &Segment) -> f32 {
    a.iter()
        .flatten()
        .flatten()
        .zip(b.iter().flatten().flatten())
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f32::max)
}

#[test]
fn decoder_matches_the_f64_reference_of_the_contract() {
    for (seed, slope) in [(1, 0.2), (2, 0.0), (3, 1.0)] {
        let net = Net::random(H, D, slope, seed);
        let vae: SeqVae<'_, H, D> = net.vae();
        let mut s = Scratch::<H, D>::new();
        let mut g = Lcg(seed + 100);
        for _ in 0..5 {
            let z: [f32; D] = core::array::from_fn(|_| 2.0 * g.next());
            let mut out = [[[0.0; 3]; 15]; T];
            vae.decode(&z, &mut s, &mut out);
            let zr: Vec<f64> = z.iter().map(|v| *v as f64).collect();
            let e = max_abs(&out, &net.ref_decode(&zr));
            assert!(
                e < 2e-6,
                "seed {seed}: decoder differs from the reference by {e} m"
            );
        }
    }
}

#[test]
fn encoder_mean_matches_the_f64_reference_of_the_contract() {
    let net = Net::random(H, D, 0.2, 7);
    let vae: SeqVae<'_, H, D> = net.vae();
    let mut s = Scratch::<H, D>::new();
    for seed in 0..4 {
        let seg = moving_mean_segment(seed, 0.05);
        let mu = vae.encode(&seg, &mut s);
        let r = net.ref_encode(&seg);
        for (a, b) in mu.iter().zip(&r) {
            assert!(
                (*a as f64 - b).abs() < 1e-4 * (1.0 + b.abs()),
                "{mu:?} vs {r:?}"
            );
        }
    }
}

/// The decoder is piecewise linear (dense, conv, LeakyReLU), so inside one linear region a
/// central difference is exact up to rounding; a wrong tangent (a missing mask, a swapped
/// layout) is off by O(1). The step is small enough that no unit of these seeded nets changes
/// sign across it (the check below would catch that as a large difference, not hide it).
#[test]
fn jacobian_matches_central_differences() {
    for seed in [11u64, 12, 13] {
        let net = Net::random(H, D, 0.2, seed);
        let vae: SeqVae<'_, H, D> = net.vae();
        let mut s = Scratch::<H, D>::new();
        let mut g = Lcg(seed);
        let z: [f32; D] = core::array::from_fn(|_| g.next());
        let mut out = [[[0.0; 3]; 15]; T];
        let mut jac: SegmentJacobian<D> = [[[0.0; D]; C]; T];
        vae.decode_with_jacobian(&z, &mut s, &mut out, &mut jac);
        let zr: Vec<f64> = z.iter().map(|v| *v as f64).collect();
        let step = 1e-4;
        let mut worst = 0.0f64;
        let mut scale = 0.0f64;
        for d in 0..D {
            let (mut zp, mut zm) = (zr.clone(), zr.clone());
            zp[d] += step;
            zm[d] -= step;
            let (p, m) = (net.ref_decode(&zp), net.ref_decode(&zm));
            for t in 0..T {
                for c in 0..C {
                    let fd = (p[t][c / 3][c % 3] as f64 - m[t][c / 3][c % 3] as f64) / (2.0 * step);
                    worst = worst.max((fd - jac[t][c][d] as f64).abs());
                    scale = scale.max(fd.abs());
                }
            }
        }
        // f32 outputs around 1 m: rounding 6e-8 m over a 2e-4 step is 3e-4 m per unit z.
        assert!(scale > 1e-3, "a dead net proves nothing");
        assert!(
            worst < 1e-3,
            "seed {seed}: Jacobian vs central differences {worst} (scale {scale})"
        );
    }
}

#[test]
fn value_from_the_jacobian_path_equals_plain_decode() {
    let net = Net::random(H, D, 0.2, 5);
    let vae: SeqVae<'_, H, D> = net.vae();
    let mut s = Scratch::<H, D>::new();
    let z = [0.3, -1.0, 0.7, 0.1];
    let (mut a, mut b) = ([[[0.0; 3]; 15]; T], [[[0.0; 3]; 15]; T]);
    let mut jac = [[[0.0; D]; C]; T];
    vae.decode(&z, &mut s, &mut a);
    vae.decode_with_jacobian(&z, &mut s, &mut b, &mut jac);
    assert_eq!(a, b);
}

#[test]
fn wrong_slice_lengths_are_named() {
    let mut net = Net::random(H, D, 0.2, 1);
    net.t[12].pop(); // dec.conv1.w
    let e = SeqVae::<'_, H, D>::new(net.weights()).unwrap_err();
    assert_eq!(e.tensor, "dec.conv1.w");
    assert_eq!((e.expected, e.found), (C * H * 3, C * H * 3 - 1));
    // Right slices, wrong const sizes.
    let net = Net::random(H, D, 0.2, 1);
    let e = SeqVae::<'_, H, 5>::new(net.weights()).unwrap_err();
    assert_eq!(e.tensor, "enc.mu.w");
}

#[test]
fn flop_counts_follow_the_architecture() {
    // conv0 H*H and conv1 C*H taps, 3T-2 of the 3T per output row touch data; the linear
    // skip is T*C rows of D (its Jacobian is a copy, not counted there).
    assert_eq!(jacobian_macs(32, 16), 28 * 32 * (32 + 45) * 16);
    assert_eq!(decoder_macs(32, 16), 10 * 32 * 16 + 28 * 32 * 77 + 450 * 16);
}
