//! The sequence-VAE kernels: encoder mean, decoder, and the decoder's forward-mode Jacobian.
//!
//! Generic over the hidden width `H` and the latent size `D` (const generics), over borrowed
//! flat weight slices, so that the same code runs the embedded weights and small random nets
//! built by tests. All buffers are fixed-size arrays on the caller's side ([`Scratch`]); nothing
//! allocates. Layouts and the architecture are those of the prior contract (see [`super`]).
//!
//! # Forward-mode Jacobian
//! `∂x/∂z` (`T·C × D`) is propagated as `D` tangent directions through the layers, stored
//! `[channel][t][d]` so that the innermost loop runs over `d`, contiguous, and vectorises:
//! - `dec.fc`: the tangent of `g1 = lrelu(W z + b)` is `W` itself, row-masked by the LeakyReLU
//!   derivative (1 or the slope): no multiply-accumulate at all;
//! - each conv: `ġ[o][t][·] = Σ_i Σ_k w[o][i][k] · ġ_in[i][t+k−1][·]`, masked for `dec.conv0`;
//! - the linear skip `dec.lin` adds its own rows, `∂y[t][c]/∂z = dec.lin.w[t·C + c][·]`: an
//!   add per entry, no multiply;
//! - de-normalisation scales channel `c` by `std[c]`.
//!
//! Cost (multiply-adds) per Jacobian: `3·T·H·(H + C)·D` minus the zero-padded edge taps
//! (a factor `(3T − 2)/(3T)`), see [`jacobian_macs`]; the skip's `T·C·D` adds are not counted.
//!
//! # Linear skips (format `egopose-seqvae-v2`)
//! Both halves carry a linear path beside the conv path: `μ += enc.lin.w · x̂` over the
//! flattened normalised window `x̂[t·C + c]`, and `ŷ += dec.lin.w · z`. Training starts them
//! at the whitened PCA of the training windows, so the conv paths only learn what a linear
//! basis of size `D` misses (`models/train/README.md`): without them the conv VAE needed 500
//! epochs to reach the PCA error of its latent size and went no further.

use super::{C, Segment, T};

/// Error from [`SeqVae::new`]: a weight slice of the wrong length.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ShapeError {
    /// The contract's tensor name.
    pub tensor: &'static str,
    /// Elements expected.
    pub expected: usize,
    /// Elements given.
    pub found: usize,
}

/// The borrowed weights of one sequence VAE (flat, row-major, contract layout).
#[derive(Clone, Copy, Debug)]
pub struct Weights<'w> {
    /// `norm.mean [C]`.
    pub norm_mean: &'w [f32],
    /// `norm.std [C]`.
    pub norm_std: &'w [f32],
    /// `enc.conv0.w [H, C, 3]`.
    pub enc_conv0_w: &'w [f32],
    /// `enc.conv0.b [H]`.
    pub enc_conv0_b: &'w [f32],
    /// `enc.conv1.w [H, H, 3]`.
    pub enc_conv1_w: &'w [f32],
    /// `enc.conv1.b [H]`.
    pub enc_conv1_b: &'w [f32],
    /// `enc.mu.w [D, H*T]`.
    pub enc_mu_w: &'w [f32],
    /// `enc.mu.b [D]`.
    pub enc_mu_b: &'w [f32],
    /// `enc.lin.w [D, T*C]`: the encoder's linear skip over the normalised window `[t][c]`.
    pub enc_lin_w: &'w [f32],
    /// `dec.fc.w [H*T, D]`.
    pub dec_fc_w: &'w [f32],
    /// `dec.fc.b [H*T]`.
    pub dec_fc_b: &'w [f32],
    /// `dec.conv0.w [H, H, 3]`.
    pub dec_conv0_w: &'w [f32],
    /// `dec.conv0.b [H]`.
    pub dec_conv0_b: &'w [f32],
    /// `dec.conv1.w [C, H, 3]`.
    pub dec_conv1_w: &'w [f32],
    /// `dec.conv1.b [C]`.
    pub dec_conv1_b: &'w [f32],
    /// `dec.lin.w [T*C, D]`: the decoder's linear skip, row `t*C + c`.
    pub dec_lin_w: &'w [f32],
    /// LeakyReLU slope for negative inputs.
    pub leaky_slope: f32,
}

/// A validated sequence VAE over borrowed weights, hidden width `H`, latent size `D`.
#[derive(Clone, Copy, Debug)]
pub struct SeqVae<'w, const H: usize, const D: usize> {
    w: Weights<'w>,
}

/// `∂x/∂z` of one segment: `[frame][feature c = 3·joint + axis][latent d]`, metres per unit z.
pub type SegmentJacobian<const D: usize> = [[[f32; D]; C]; T];

/// Working memory of the encoder, decoder and Jacobian of an `H`-wide, `D`-latent VAE.
#[derive(Clone, Debug)]
pub struct Scratch<const H: usize, const D: usize> {
    a: [[f32; T]; H],
    b: [[f32; T]; H],
    /// LeakyReLU derivative masks of the decoder's two hidden layers.
    m1: [[f32; T]; H],
    m2: [[f32; T]; H],
    ta: [[[f32; D]; T]; H],
    tb: [[[f32; D]; T]; H],
}

impl<const H: usize, const D: usize> Scratch<H, D> {
    /// Zeroed working memory.
    pub const fn new() -> Self {
        Scratch {
            a: [[0.0; T]; H],
            b: [[0.0; T]; H],
            m1: [[0.0; T]; H],
            m2: [[0.0; T]; H],
            ta: [[[0.0; D]; T]; H],
            tb: [[[0.0; D]; T]; H],
        }
    }
}

impl<const H: usize, const D: usize> Default for Scratch<H, D> {
    fn default() -> Self {
        Self::new()
    }
}

const fn check(tensor: &'static str, s: &[f32], expected: usize) -> Result<(), ShapeError> {
    if s.len() == expected {
        Ok(())
    } else {
        Err(ShapeError {
            tensor,
            expected,
            found: s.len(),
        })
    }
}

macro_rules! tri {
    ($e:expr) => {
        match $e {
            Ok(()) => {}
            Err(e) => return Err(e),
        }
    };
}

/// Multiply-adds of one decoder Jacobian by forward mode (the conv taps that hit the zero
/// padding are not counted; the masked copy of `dec.fc` costs none).
pub const fn jacobian_macs(h: usize, d: usize) -> usize {
    (3 * T - 2) * h * (h + C) * d
}

/// Multiply-adds of one decoder pass (value only), the linear skip included.
pub const fn decoder_macs(h: usize, d: usize) -> usize {
    T * h * d + (3 * T - 2) * h * (h + C) + T * C * d
}

impl<'w, const H: usize, const D: usize> SeqVae<'w, H, D> {
    /// Checks every slice length against `H`, `D` and the contract's `T`, `C`.
    pub const fn new(w: Weights<'w>) -> Result<Self, ShapeError> {
        tri!(check("norm.mean", w.norm_mean, C));
        tri!(check("norm.std", w.norm_std, C));
        tri!(check("enc.conv0.w", w.enc_conv0_w, H * C * 3));
        tri!(check("enc.conv0.b", w.enc_conv0_b, H));
        tri!(check("enc.conv1.w", w.enc_conv1_w, H * H * 3));
        tri!(check("enc.conv1.b", w.enc_conv1_b, H));
        tri!(check("enc.mu.w", w.enc_mu_w, D * H * T));
        tri!(check("enc.mu.b", w.enc_mu_b, D));
        tri!(check("enc.lin.w", w.enc_lin_w, D * T * C));
        tri!(check("dec.fc.w", w.dec_fc_w, H * T * D));
        tri!(check("dec.fc.b", w.dec_fc_b, H * T));
        tri!(check("dec.conv0.w", w.dec_conv0_w, H * H * 3));
        tri!(check("dec.conv0.b", w.dec_conv0_b, H));
        tri!(check("dec.conv1.w", w.dec_conv1_w, C * H * 3));
        tri!(check("dec.conv1.b", w.dec_conv1_b, C));
        tri!(check("dec.lin.w", w.dec_lin_w, T * C * D));
        Ok(SeqVae { w })
    }

    /// The weights.
    pub const fn weights(&self) -> &Weights<'w> {
        &self.w
    }

    fn lrelu(&self, x: f32) -> (f32, f32) {
        if x >= 0.0 {
            (x, 1.0)
        } else {
            (self.w.leaky_slope * x, self.w.leaky_slope)
        }
    }

    /// Encoder mean `μ(x)` of a segment (metres, the frame this VAE was trained in).
    pub fn encode(&self, seg: &Segment, s: &mut Scratch<H, D>) -> [f32; D] {
        let w = &self.w;
        // Normalised input, channel-major [C][T] (45 x 10 floats on the stack).
        let mut xn = [[0.0f32; T]; C];
        for (t, frame) in seg.iter().enumerate() {
            for (j, p) in frame.iter().enumerate() {
                for (a, v) in p.iter().enumerate() {
                    let c = 3 * j + a;
                    xn[c][t] = (v - w.norm_mean[c]) / w.norm_std[c];
                }
            }
        }
        conv(&xn, w.enc_conv0_w, w.enc_conv0_b, &mut s.a);
        for row in s.a.iter_mut() {
            for v in row.iter_mut() {
                *v = self.lrelu(*v).0;
            }
        }
        conv(&s.a, w.enc_conv1_w, w.enc_conv1_b, &mut s.b);
        for row in s.b.iter_mut() {
            for v in row.iter_mut() {
                *v = self.lrelu(*v).0;
            }
        }
        let mut mu = [0.0f32; D];
        for (d, m) in mu.iter_mut().enumerate() {
            let row = &w.enc_mu_w[d * H * T..(d + 1) * H * T];
            let mut acc = w.enc_mu_b[d];
            for (c, hrow) in s.b.iter().enumerate() {
                for (t, &hv) in hrow.iter().enumerate() {
                    acc += row[c * T + t] * hv;
                }
            }
            let lin = &w.enc_lin_w[d * T * C..(d + 1) * T * C];
            for (t, lt) in lin.chunks_exact(C).enumerate() {
                for (c, lv) in lt.iter().enumerate() {
                    acc += lv * xn[c][t];
                }
            }
            *m = acc;
        }
        mu
    }

    /// Decoder value `x(z)`: the hidden layers stay in `s` (with their masks) for a Jacobian.
    fn forward(&self, z: &[f32; D], s: &mut Scratch<H, D>, out: &mut Segment) {
        let w = &self.w;
        for c in 0..H {
            for t in 0..T {
                let r = c * T + t;
                let row = &w.dec_fc_w[r * D..(r + 1) * D];
                let mut acc = w.dec_fc_b[r];
                for (wv, zv) in row.iter().zip(z) {
                    acc += wv * zv;
                }
                let (v, m) = self.lrelu(acc);
                s.a[c][t] = v;
                s.m1[c][t] = m;
            }
        }
        conv(&s.a, w.dec_conv0_w, w.dec_conv0_b, &mut s.b);
        for (row, mrow) in s.b.iter_mut().zip(s.m2.iter_mut()) {
            for (v, m) in row.iter_mut().zip(mrow.iter_mut()) {
                let (y, dy) = self.lrelu(*v);
                *v = y;
                *m = dy;
            }
        }
        let mut y = [[0.0f32; T]; C];
        conv(&s.b, w.dec_conv1_w, w.dec_conv1_b, &mut y);
        for (t, frame) in out.iter_mut().enumerate() {
            for (j, p) in frame.iter_mut().enumerate() {
                for (a, v) in p.iter_mut().enumerate() {
                    let c = 3 * j + a;
                    let row = &w.dec_lin_w[(t * C + c) * D..(t * C + c + 1) * D];
                    let mut lin = 0.0f32;
                    for (wv, zv) in row.iter().zip(z) {
                        lin += wv * zv;
                    }
                    *v = (y[c][t] + lin) * w.norm_std[c] + w.norm_mean[c];
                }
            }
        }
    }

    /// Decoder `x(z)`: the de-normalised segment (metres).
    pub fn decode(&self, z: &[f32; D], s: &mut Scratch<H, D>, out: &mut Segment) {
        self.forward(z, s, out);
    }

    /// Decoder value and its Jacobian `∂x/∂z` by forward mode (see the module doc).
    pub fn decode_with_jacobian(
        &self,
        z: &[f32; D],
        s: &mut Scratch<H, D>,
        out: &mut Segment,
        jac: &mut SegmentJacobian<D>,
    ) {
        self.forward(z, s, out);
        let w = &self.w;
        // dec.fc: tangent = W masked (row r = c*T + t of dec.fc.w is the D-vector).
        for c in 0..H {
            for t in 0..T {
                let r = c * T + t;
                let row = &w.dec_fc_w[r * D..(r + 1) * D];
                let m = s.m1[c][t];
                for (o, wv) in s.ta[c][t].iter_mut().zip(row) {
                    *o = m * wv;
                }
            }
        }
        // dec.conv0, masked.
        conv_tangent(&s.ta, w.dec_conv0_w, |o, t, d, v| {
            s.tb[o][t][d] = v * s.m2[o][t]
        });
        // dec.conv1 plus the linear skip's row, de-normalised straight into the output layout.
        conv_tangent(&s.tb, w.dec_conv1_w, |o, t, d, v| {
            jac[t][o][d] = (v + w.dec_lin_w[(t * C + o) * D + d]) * w.norm_std[o];
        });
    }
}

/// "Same" conv1d (kernel 3, zero padding 1): `y[o][t] = b[o] + Σ_i Σ_k w[o][i][k] x[i][t+k−1]`.
fn conv<const I: usize, const O: usize>(
    x: &[[f32; T]; I],
    w: &[f32],
    b: &[f32],
    y: &mut [[f32; T]; O],
) {
    for (o, yrow) in y.iter_mut().enumerate() {
        let wo = &w[o * I * 3..(o + 1) * I * 3];
        let mut acc = [b[o]; T];
        for (xrow, wk) in x.iter().zip(wo.chunks_exact(3)) {
            for t in 0..T {
                let mut s = wk[1] * xrow[t];
                if t > 0 {
                    s += wk[0] * xrow[t - 1];
                }
                if t + 1 < T {
                    s += wk[2] * xrow[t + 1];
                }
                acc[t] += s;
            }
        }
        *yrow = acc;
    }
}

/// Latent components per pass of [`conv_tangent`]: a 16-float accumulator stays in registers
/// (four SSE or two AVX registers; at D = 64 a whole-`D` accumulator spilled to the stack and
/// halved the Jacobian's speed).
const LANES: usize = 16;

/// The same conv applied to `D` tangents per input (no bias); `put(o, t, d, value)` stores
/// each output tangent component.
fn conv_tangent<const I: usize, const D: usize>(
    x: &[[[f32; D]; T]; I],
    w: &[f32],
    mut put: impl FnMut(usize, usize, usize, f32),
) {
    let outs = w.len() / (3 * I);
    for o in 0..outs {
        let wo = &w[o * I * 3..(o + 1) * I * 3];
        for t in 0..T {
            let mut d0 = 0;
            while d0 < D {
                let n = LANES.min(D - d0);
                let mut acc = [0.0f32; LANES];
                for (xi, wk) in x.iter().zip(wo.chunks_exact(3)) {
                    if t > 0 {
                        axpy(&mut acc, wk[0], &xi[t - 1][d0..d0 + n]);
                    }
                    axpy(&mut acc, wk[1], &xi[t][d0..d0 + n]);
                    if t + 1 < T {
                        axpy(&mut acc, wk[2], &xi[t + 1][d0..d0 + n]);
                    }
                }
                for (k, v) in acc[..n].iter().enumerate() {
                    put(o, t, d0 + k, *v);
                }
                d0 += LANES;
            }
        }
    }
}

/// `acc[..x.len()] += a · x` (`x` is at most [`LANES`] long).
#[inline(always)]
fn axpy(acc: &mut [f32; LANES], a: f32, x: &[f32]) {
    if let Some(x) = x.first_chunk::<LANES>() {
        // The full chunk: fixed length, vectorised.
        for (y, xv) in acc.iter_mut().zip(x) {
            *y += a * xv;
        }
    } else {
        for (y, xv) in acc.iter_mut().zip(x) {
            *y += a * xv;
        }
    }
}
