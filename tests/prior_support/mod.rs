//! Shared by the prior and solver tests: seeded random sequence VAEs built in memory, and a
//! plain f64 reference of the contract's architecture written from its formulas.
#![allow(clippy::needless_range_loop)] // (frame, joint, axis) index math reads plainer
#![allow(dead_code)]

use egopose::prior::{C, Segment, SeqVae, T, Weights};
use egopose::skeleton::MEAN3D_CAM;

/// A small deterministic generator (64-bit LCG, top bits), uniform in [-1, 1).
pub struct Lcg(pub u64);

impl Lcg {
    pub fn next(&mut self) -> f32 {
        self.0 = self
            .0
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((self.0 >> 40) as f32 / (1u64 << 24) as f32) * 2.0 - 1.0
    }
    pub fn vec(&mut self, n: usize, scale: f32) -> Vec<f32> {
        (0..n).map(|_| self.next() * scale).collect()
    }
}

/// Owned weights of an `h`-wide, `d`-latent VAE.
pub struct Net {
    pub h: usize,
    pub d: usize,
    pub slope: f32,
    pub t: Vec<Vec<f32>>,
}

pub const NAMES: [&str; 16] = [
    "norm.mean",
    "norm.std",
    "enc.conv0.w",
    "enc.conv0.b",
    "enc.conv1.w",
    "enc.conv1.b",
    "enc.mu.w",
    "enc.mu.b",
    "dec.fc.w",
    "dec.fc.b",
    "dec.conv0.w",
    "dec.conv0.b",
    "dec.conv1.w",
    "dec.conv1.b",
    "enc.lin.w",
    "dec.lin.w",
];

impl Net {
    /// Random weights scaled like a trained net (fan-in), normalisation around `mean3D`
    /// (camera frame) with a 5 cm std, so decoded segments are plausible camera-frame poses.
    pub fn random(h: usize, d: usize, slope: f32, seed: u64) -> Net {
        let mut g = Lcg(seed);
        let mean: Vec<f32> = MEAN3D_CAM.iter().flatten().copied().collect();
        let std: Vec<f32> = (0..C).map(|_| 0.05 + 0.02 * g.next()).collect();
        let fan = |n: usize| 1.0 / (n as f32).sqrt();
        let t = vec![
            mean,
            std,
            g.vec(h * C * 3, fan(3 * C)),
            g.vec(h, 0.1),
            g.vec(h * h * 3, fan(3 * h)),
            g.vec(h, 0.1),
            g.vec(d * h * T, fan(h * T)),
            g.vec(d, 0.1),
            g.vec(h * T * d, fan(d)),
            g.vec(h * T, 0.1),
            g.vec(h * h * 3, fan(3 * h)),
            g.vec(h, 0.1),
            g.vec(C * h * 3, fan(3 * h)),
            g.vec(C, 0.1),
            g.vec(d * T * C, fan(T * C)),
            g.vec(T * C * d, fan(d)),
        ];
        Net { h, d, slope, t }
    }

    pub fn weights(&self) -> Weights<'_> {
        let t = &self.t;
        Weights {
            norm_mean: &t[0],
            norm_std: &t[1],
            enc_conv0_w: &t[2],
            enc_conv0_b: &t[3],
            enc_conv1_w: &t[4],
            enc_conv1_b: &t[5],
            enc_mu_w: &t[6],
            enc_mu_b: &t[7],
            dec_fc_w: &t[8],
            dec_fc_b: &t[9],
            dec_conv0_w: &t[10],
            dec_conv0_b: &t[11],
            dec_conv1_w: &t[12],
            dec_conv1_b: &t[13],
            enc_lin_w: &t[14],
            dec_lin_w: &t[15],
            leaky_slope: self.slope,
        }
    }

    pub fn vae<const H: usize, const D: usize>(&self) -> SeqVae<'_, H, D> {
        SeqVae::new(self.weights()).expect("sizes match")
    }

    fn lrelu(&self, x: f64) -> f64 {
        if x >= 0.0 { x } else { self.slope as f64 * x }
    }

    /// Contract conv1d, literally: y[o][t] = b[o] + sum_i sum_k w[o][i][k] x[i][t+k-1].
    fn conv(w: &[f32], b: &[f32], x: &[Vec<f64>], outs: usize) -> Vec<Vec<f64>> {
        let ins = x.len();
        (0..outs)
            .map(|o| {
                (0..T)
                    .map(|t| {
                        let mut s = b[o] as f64;
                        for (i, xi) in x.iter().enumerate() {
                            for k in 0..3 {
                                let tt = t as isize + k as isize - 1;
                                if (0..T as isize).contains(&tt) {
                                    s += w[(o * ins + i) * 3 + k] as f64 * xi[tt as usize];
                                }
                            }
                        }
                        s
                    })
                    .collect()
            })
            .collect()
    }

    /// Reference decoder in f64, rounded to an f32 segment.
    pub fn ref_decode(&self, z: &[f64]) -> Segment {
        let y = self.ref_decode_f64(z);
        let mut seg = [[[0.0f32; 3]; 15]; T];
        for tt in 0..T {
            for c in 0..C {
                seg[tt][c / 3][c % 3] = y[tt][c] as f32;
            }
        }
        seg
    }

    /// Reference decoder in f64: `[t][c]`, metres.
    pub fn ref_decode_f64(&self, z: &[f64]) -> Vec<Vec<f64>> {
        let (h, d, t) = (self.h, self.d, &self.t);
        let g1: Vec<Vec<f64>> = (0..h)
            .map(|c| {
                (0..T)
                    .map(|tt| {
                        let r = c * T + tt;
                        let s: f64 = (0..d).map(|k| t[8][r * d + k] as f64 * z[k]).sum();
                        self.lrelu(s + t[9][r] as f64)
                    })
                    .collect()
            })
            .collect();
        let g2: Vec<Vec<f64>> = Self::conv(&t[10], &t[11], &g1, h)
            .into_iter()
            .map(|r| r.into_iter().map(|v| self.lrelu(v)).collect())
            .collect();
        let y = Self::conv(&t[12], &t[13], &g2, C);
        (0..T)
            .map(|tt| {
                (0..C)
                    .map(|c| {
                        let r = tt * C + c;
                        let lin: f64 = (0..d).map(|k| t[15][r * d + k] as f64 * z[k]).sum();
                        (y[c][tt] + lin) * t[1][c] as f64 + t[0][c] as f64
                    })
                    .collect()
            })
            .collect()
    }

    /// Reference encoder mean in f64.
    pub fn ref_encode(&self, seg: &Segment) -> Vec<f64> {
        let (h, d, t) = (self.h, self.d, &self.t);
        let x: Vec<Vec<f64>> = (0..C)
            .map(|c| {
                (0..T)
                    .map(|tt| (seg[tt][c / 3][c % 3] as f64 - t[0][c] as f64) / t[1][c] as f64)
                    .collect()
            })
            .collect();
        let h1: Vec<Vec<f64>> = Self::conv(&t[2], &t[3], &x, h)
            .into_iter()
            .map(|r| r.into_iter().map(|v| self.lrelu(v)).collect())
            .collect();
        let h2: Vec<Vec<f64>> = Self::conv(&t[4], &t[5], &h1, h)
            .into_iter()
            .map(|r| r.into_iter().map(|v| self.lrelu(v)).collect())
            .collect();
        (0..d)
            .map(|k| {
                let mut s = t[7][k] as f64;
                for c in 0..h {
                    for tt in 0..T {
                        s += t[6][k * h * T + c * T + tt] as f64 * h2[c][tt];
                    }
                }
                for tt in 0..T {
                    for c in 0..C {
                        s += t[14][k * T * C + tt * C + c] as f64 * x[c][tt];
                    }
                }
                s
            })
            .collect()
    }
}

/// A segment built from `mean3D` with a small deterministic motion (camera frame, metres).
pub fn moving_mean_segment(seed: u64, amp_m: f32) -> Segment {
    let mut g = Lcg(seed);
    let phase: Vec<f32> = (0..45).map(|_| g.next() * 3.0).collect();
    let mut seg = [[[0.0f32; 3]; 15]; T];
    for (t, f) in seg.iter_mut().enumerate() {
        for (j, p) in f.iter_mut().enumerate() {
            for a in 0..3 {
                let c = 3 * j + a;
                p[a] = MEAN3D_CAM[j][a] + amp_m * (0.3 * t as f32 + phase[c]).sin();
            }
        }
    }
    seg
}
