//! The segment solver: Levenberg-Marquardt over a motion prior's latent, fixed in time and
//! memory, deterministic (the paper's local and global optimisation, Sec. 4, rebuilt for a
//! device).
//!
//! # Problem
//! For a 10-frame segment with detected joints `P̃` (initial estimate), find the latent `z`
//! (`D` numbers) whose decoded segment `P = dec(z)` minimises a sum of squared residuals
//! `E(z) = Σ r(z)²`, each block scaled by the square root of its weight:
//!
//! | block | residual | units of `r/√λ` | paper | default |
//! |---|---|---|---|---|
//! | heatmap `E_R` | `1 − HM_tj(Π(P_tj))` per frame and joint | unit-peak heatmap value | `λR` 0.01 | 0.01 |
//! | keypoint (ablation) | `Π(P_tj) − k_tj` (2 per joint) | image pixels | — | 1e-4 |
//! | pose `E_J` | `P_tj − P̃_tj` (3 per joint) | metres | `λJ` 0.01 | 1 |
//! | acceleration `E_T` | `P_t − 2P_{t−1} + P_{t−2}` | metres per frame² (25 fps) | `λT` 1 | 1 |
//! | bone `E_B` | `L_b(P_t) − mean_s L_b(P_s)` per bone (or `− L_b` given the wearer's lengths) | metres | `λB` 0.01 | 0.01 |
//! | latent | `z_d` (the VAE's `N(0, I)` prior) | latent units | — | 0.03 |
//!
//! The defaults ([`Weights::TUNED`]) were chosen with `egopose solve eval --part tune` (the
//! even-numbered validation clips only; the odd ones are reported): against the paper's
//! weights `λJ` moved (0.01 → 1 per m²; with our unit-peak heatmaps and metres the paper's
//! value let the prior's reconstruction bias through) and the latent prior came on. With the
//! D = 80 priors (`models/train/README.md`), which reconstruct windows to 11-12 mm, the latent
//! is expressive enough to follow detector noise too: `λ_z` = 0.03 per unit² keeps the
//! solution near the prior's mode (tune half, PA-MPJPE: 68.7 mm without it, 49.6 with 0.03,
//! 53.0 with 0.1, 84.2 with 1). With the shipped CNN on the tune clips (10 clips × 3 seeds,
//! full row Global / PA / BA-MPJPE, `--full-args='--local-w latent=X'`) 0.03 is the best on
//! Global and PA of 0.003 / 0.01 / 0.03 / 0.09 (86.2 / 73.7 / 51.6, 83.7 / 71.0 / 50.3,
//! 82.3 / 69.0 / 50.9 and 84.7 / 70.5 / 55.5 mm, the last before the robust pose term);
//! 0.01 is 0.6 mm better on BA alone. One iteration from the encoder mean reaches nearly what more
//! do (tune half: 49.9 mm with 1, 49.6 with 2 or 3) for half the work (one decoder Jacobian
//! instead of two), so the default is 1: this is what brings a D = 80 segment within the
//! 2 ms budget.
//!
//! **Confidence in the pose term** (measured, not adopted). Given the detector's per-joint
//! confidences ([`Solver::solve_weighted`], as the pipeline's local solve is), joint `j` of
//! frame `t` weighs `λJ · (f + (1 − f) · c_tj)` in `E_J`, `f` = [`Weights::pose_floor`]: a
//! joint the detector is unsure of would be held more by the motion, the prior and its heatmap
//! than by its detection. With the shipped CNN on the tune clips (`scripts/report_table.py
//! --role tune --detectors model --rows raw full --full-args='--local-w pose_floor=F'`, 10
//! clips × 3 seeds, full row Global / PA / BA-MPJPE): 82.8 / 69.4 / 51.1 mm at f = 1 (every
//! joint alike, the paper's `E_J`), 82.2 / 68.8 / 51.2 at 0.3, 81.8 / 68.4 / 51.3 at 0.03,
//! 81.8 / 68.3 / 51.3 at 0. The pooled gain is not a robust one: per clip, f = 0 makes PA worse
//! on 3 of the 10 clips (by up to 2.3 mm) and Global on 4, and of the pooled 1.1 mm most comes
//! from one clip (43_03, −9.3 mm) and the idle clip that holds half the frames; on the demo's
//! walk (a training clip) it costs 3 mm with the CNN. The CNN's confidence says too little
//! about its error for this (issue 18, item 5), so the default stays 1. A second iteration
//! gains on 9 of the 10 clips (82.2 / 68.9 / 50.9 mm pooled at f = 1; 80.9 / 67.5 / 51.0 at
//! f = 0) but doubles the local solve, past the 2 ms budget.
//!
//! **Visibility in the pose term** (measured, not adopted). The same weighing with the model's
//! P(visible) in place of the confidence (`egopose replay --pose-weights visibility`, the
//! pipeline's `Config::pose_weights_from_visibility`; 0 for a joint not detected), so that a
//! joint the body hides is held by the motion and the prior rather than its detection. Same
//! clips and seeds (`--full-args='--local-w pose_floor=F --pose-weights visibility'`): 83.1 /
//! 69.6 / 51.7 mm at f = 0.5 and 88.2 / 73.2 / 56.2 at f = 0, against 82.8 / 69.4 / 51.1 at
//! f = 1 and 81.8 / 68.3 / 51.3 with the confidence at f = 0 (rerun beside them). A hidden
//! joint's detection is still within 10 px 79 % of the time (the validation shards,
//! `models/train/README.md`), and the prior alone places it worse, so visibility is not a
//! reason to let go of a joint.
//!
//! **A robust pose term** (adopted: [`Weights::pose_robust`] = 0.2 m). The CNN's gross errors
//! (a limb drawn on the furniture, a left/right swap, a spell lost) are few but large, and a
//! quadratic `E_J` lets each drag the whole segment's latent. So each joint keeps the Cauchy
//! share `1 / (1 + (e_tj / δ)²)` of its pose weight, `e_tj` its distance from the decoded
//! encoder mean `dec(μ(P̃))`, which the prior has already pulled towards a plausible body: one
//! iteratively-reweighted step, its weights fixed for the solve so that the cost stays a fixed
//! sum of squares (the accept test compares like with like). The distances come from the
//! first linearisation's decode, so the term adds no decode, only the 150 weights (`cargo
//! bench --bench solve`, "solve/local" against "solve/local, plain pose term": +1 to +4 %). Same
//! tune clips and seeds as above (`--full-args='--local-w pose_robust=D'`), full row Global /
//! PA / BA: 82.8 / 69.4 / 51.1 mm without, 82.8 / 69.2 / 51.8 at δ = 0.05 m, 82.2 / 68.9 / 51.0
//! at 0.1, 82.2 / 69.0 / 50.9 at 0.15, 82.3 / 69.0 / 50.9 at 0.2, 82.4 / 69.1 / 50.9 at 0.3.
//! Unlike the confidence weighting the gain holds per clip (`python3 scripts/variant_clips.py
//! '' '--local-w pose_robust=0.2'`, from the same runs): at 0.2 Global and PA are better on 9
//! of the 10 clips, BA on 8 (the idle clip that holds half the frames barely moves, ±0.03
//! mm; the others gain 0.2-1.9 mm Global; 005_11, the worst, loses 0.6 mm). The pooled gain is
//! small, under 0.6 mm, because the CNN's errors are mostly not outliers. The global solve
//! inherits the setting (`--global-w pose_robust=0.2` on top: 0.0-0.3 mm better per clip).
//!
//! **The wearer's bone lengths.** [`Config::bone_lengths`] holds `E_B` to given lengths
//! instead of each segment's mean. Only the global solve's bone term (1 per m²) is firm enough
//! for it to matter. With the simulated wearer's true lengths (`report_table.py ...
//! --wearer-bones truth`) the full row above goes from 82.8 / 69.4 / 51.1 to 79.9 / 66.7 /
//! 51.1 mm in both solves (Global better on 9 of the 10 clips), the same in the global solve
//! alone, and 82.7 / 69.4 / 51.1 in the local solve alone (with f = 0 too: 79.2 / 66.0 /
//! 51.1). BA-MPJPE re-targets both skeletons to standard lengths, so lengths move it only
//! through the joint angles they imply (not at all here, 1.5 mm on the report clips). Holding
//! the bones to the CNN's own medians over the session (`--wearer-bones raw`) makes it worse,
//! 84.5 / 71.5 / 50.8: the detector's lengths are biased; so does the standard body scaled
//! to the wearer's size (`--wearer-bones height`, what a height gives: 80.5 / 67.7 / 54.3, BA
//! 3.2 mm worse), as it forces standard proportions. This is for a wearer whose lengths were
//! measured (`[wearer] bone_lengths_m` on the board, `egopose replay
//! --bone-lengths`).
//!
//! **The heatmap term as least squares.** The paper's `E_R = −Σ ‖HM(Π(P))‖²` rewards heatmap
//! value and is not a sum of squares. egopose uses `r = √λR · (1 − h(u))` with `h` the heatmap
//! bilinearly sampled at the joint's projection `u` (the local model is trained on unit-peak
//! Gaussians, so 1 is the peak value). Both energies are stationary exactly where `∇h = 0` at
//! the peak and both pull along `∇h`; ours has the Gauss-Newton form, and a weak (uncertain)
//! heatmap has a proportionally small gradient, which keeps the paper's point of using the
//! heatmap's uncertainty instead of its argmax. The Jacobian is the chain
//! `∂r/∂z = −√λR · ∇h · (∂h/∂pixel) · ∂Π/∂p · ∂P_tj/∂z`: bilinear gradient (heatmap cells),
//! the crop's scale ([`HeatmapView::scale`]), the OCam projection Jacobian
//! ([`Calibration::project_with_jacobian`]), and the decoder Jacobian (3 rows of `D`). A joint
//! projecting outside the field of view or the heatmap sees `h = 0` and no gradient (the same
//! constant residual in every evaluation, so costs stay comparable).
//!
//! # Algorithm
//! Start at the encoder mean `z₀ = μ(P̃)`. Each of `iterations` steps: solve the damped normal
//! equations `(JᵀJ + λ·(diag JᵀJ + ε)) δ = −Jᵀr` by Cholesky (f64, [`cholesky`]); when a pivot
//! is not positive, multiply `λ` by 10 and retry (at most `max_damping_retries` times), then
//! keep the current iterate and stop. Evaluate the cost at `z + δ`; accept and divide `λ` by 3
//! if it decreased, else reject and multiply `λ` by 4. Work per segment is bounded by
//! `iterations` decoder Jacobians and `iterations` plain decodes; there is no data-dependent
//! loop, no allocation, no threading, so the same input gives the same bits.
//!
//! # Global variant
//! [`Solver::solve_global`] takes a world-frame segment and the canonical frame of its first
//! camera (`yaw₀`, `c₀` from `prior::window::global_frame`, the prior contract's formula),
//! maps it in (`p = R_z(−yaw₀)(p_world − c₀)`), solves pose, acceleration and bone terms over
//! the global VAE's latent (no reprojection), and maps the result back.
//!
//! # Ablations
//! - No prior: [`NoPrior`] is the identity "decoder" over the `T·C = 450` coordinates; the same
//!   machinery then solves a 450 × 450 normal system (≈ 4.3 MB of solver state, so it is a tool
//!   and test configuration, not a device one).
//! - Keypoint reprojection: [`Observation::Keypoints`] instead of [`Observation::Heatmaps`].
//!
//! # Measured
//! Speed (`taskset -c 1 cargo bench --bench solve`) and quality (`egopose solve eval`) of the
//! shipped D = 80 priors are in the README ("Motion priors and solver"); the numbers of the
//! module doc above are the tuning's, on the tune half.
//!
//! # Bad input
//! Never NaN out, never a panic: non-finite joints, a degenerate (collapsed) segment, all
//! heatmaps empty, or a numerical failure give a [`Status`] other than [`Status::Solved`] and
//! the initial estimate copied to the output.

// The residual blocks index several parallel arrays by (frame, joint, axis); index loops say
// that more plainly than zipped iterators.
#![allow(clippy::needless_range_loop)]

pub mod cholesky;
pub mod heatmap;

pub use heatmap::{HeatmapError, HeatmapView, bilinear};

use crate::camera::Calibration;
use crate::prior::net::{Scratch, SegmentJacobian, SeqVae};
use crate::prior::{C, J, Segment, T};
use crate::skeleton::{BONES, NUM_BONES};
use glam::{Vec2, Vec3};

/// A motion prior as the solver sees it: an encoder mean and a decoder with its Jacobian.
pub trait Prior<const D: usize> {
    /// Working memory of the prior's kernels.
    type Scratch;
    /// Fresh working memory.
    fn new_scratch(&self) -> Self::Scratch;
    /// Encoder mean of a segment.
    fn encode(&self, seg: &Segment, s: &mut Self::Scratch) -> [f32; D];
    /// Decoded segment.
    fn decode(&self, z: &[f32; D], s: &mut Self::Scratch, out: &mut Segment);
    /// Decoded segment and `∂P/∂z`.
    fn decode_with_jacobian(
        &self,
        z: &[f32; D],
        s: &mut Self::Scratch,
        out: &mut Segment,
        jac: &mut SegmentJacobian<D>,
    );
}

impl<const H: usize, const D: usize> Prior<D> for SeqVae<'_, H, D> {
    type Scratch = Scratch<H, D>;
    fn new_scratch(&self) -> Scratch<H, D> {
        Scratch::new()
    }
    fn encode(&self, seg: &Segment, s: &mut Scratch<H, D>) -> [f32; D] {
        SeqVae::encode(self, seg, s)
    }
    fn decode(&self, z: &[f32; D], s: &mut Scratch<H, D>, out: &mut Segment) {
        SeqVae::decode(self, z, s, out)
    }
    fn decode_with_jacobian(
        &self,
        z: &[f32; D],
        s: &mut Scratch<H, D>,
        out: &mut Segment,
        jac: &mut SegmentJacobian<D>,
    ) {
        SeqVae::decode_with_jacobian(self, z, s, out, jac)
    }
}

/// Unknowns of the no-prior ablation: every coordinate of the segment.
pub const NO_PRIOR_DIM: usize = T * C;

/// The no-prior ablation: `z` is the segment itself (`z[t·C + c] = P[t][c]`).
#[derive(Clone, Copy, Debug, Default)]
pub struct NoPrior;

impl Prior<NO_PRIOR_DIM> for NoPrior {
    type Scratch = ();
    fn new_scratch(&self) {}
    fn encode(&self, seg: &Segment, _: &mut ()) -> [f32; NO_PRIOR_DIM] {
        let mut z = [0.0; NO_PRIOR_DIM];
        for (t, f) in seg.iter().enumerate() {
            for (j, p) in f.iter().enumerate() {
                z[t * C + 3 * j..t * C + 3 * j + 3].copy_from_slice(p);
            }
        }
        z
    }
    fn decode(&self, z: &[f32; NO_PRIOR_DIM], _: &mut (), out: &mut Segment) {
        for (t, f) in out.iter_mut().enumerate() {
            for (j, p) in f.iter_mut().enumerate() {
                p.copy_from_slice(&z[t * C + 3 * j..t * C + 3 * j + 3]);
            }
        }
    }
    fn decode_with_jacobian(
        &self,
        z: &[f32; NO_PRIOR_DIM],
        s: &mut (),
        out: &mut Segment,
        jac: &mut SegmentJacobian<NO_PRIOR_DIM>,
    ) {
        self.decode(z, s, out);
        for (t, rows) in jac.iter_mut().enumerate() {
            for (c, row) in rows.iter_mut().enumerate() {
                row.fill(0.0);
                row[t * C + c] = 1.0;
            }
        }
    }
}

/// Block weights `λ` (units in the module doc's table).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Weights {
    /// `λR`, per (unit-peak heatmap value)².
    pub heatmap: f32,
    /// `λK`, per pixel² (keypoint ablation).
    pub keypoint: f32,
    /// `λJ`, per m².
    pub pose: f32,
    /// `λT`, per (m / frame²)².
    pub accel: f32,
    /// `λB`, per m².
    pub bone: f32,
    /// Latent `N(0, I)` prior, per latent unit².
    pub latent: f32,
    /// The share of `λJ` a joint of confidence 0 keeps when the solve is given confidences
    /// ([`Solver::solve_weighted`]): joint `j` of frame `t` weighs `λJ · (f + (1 − f) · c_tj)`,
    /// `c_tj` clamped to [0, 1]. 1 weighs every joint alike (the paper's `E_J`).
    pub pose_floor: f32,
    /// Scale `δ` (metres) of a Cauchy down-weighting of the pose term, 0 for none (the
    /// paper's `E_J`): joint `j` of frame `t` keeps the share `1 / (1 + (e_tj / δ)²)` of its
    /// weight, `e_tj` its distance from the decoded encoder mean `dec(μ(P̃))` (one
    /// iteratively-reweighted step, weights fixed for the solve; see the module doc).
    pub pose_robust: f32,
}

impl Weights {
    /// The paper's weights (lR = 0.01, lJ = 0.01, lT = 1, lB = 0.01); the keypoint weight is
    /// chosen so that a 10 px error costs what a fully missed heatmap does (0.01).
    pub const PAPER: Weights = Weights {
        heatmap: 0.01,
        keypoint: 1e-4,
        pose: 0.01,
        accel: 1.0,
        bone: 0.01,
        latent: 0.0,
        pose_floor: 1.0,
        pose_robust: 0.0,
    };

    /// The defaults: the paper's with `λJ` = 1 per m² and the latent prior at 0.03 per unit²
    /// (tuned on the validation clips' tune half; see the module doc), and the pose term's
    /// Cauchy reweighting at `δ` = 0.2 m (chosen with the shipped CNN on the tune clips; module
    /// doc, "A robust pose term"). Confidence does not weigh the pose term (`pose_floor` 1):
    /// that was measured and not adopted (module doc).
    pub const TUNED: Weights = Weights {
        pose: 1.0,
        latent: 0.03,
        pose_robust: 0.2,
        ..Weights::PAPER
    };
}

/// Solver settings.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Config {
    /// Block weights.
    pub weights: Weights,
    /// Levenberg-Marquardt steps (fixed; each costs one decoder Jacobian and one decode).
    pub iterations: u32,
    /// Initial damping `λ`.
    pub lambda_init: f64,
    /// How many times a failed factorisation may raise the damping (×10) before giving up.
    pub max_damping_retries: u32,
    /// The bone term's target lengths (metres, [`BONES`] order): `None` holds each bone to
    /// its mean over the segment (the paper's `E_B`); `Some(L)` holds it to `L`, the wearer's
    /// own lengths.
    pub bone_lengths: Option<[f32; NUM_BONES]>,
}

impl Config {
    /// Default settings for the local and global solves.
    pub const DEFAULT: Config = Config {
        weights: Weights::TUNED,
        iterations: 1,
        lambda_init: 1e-3,
        max_damping_retries: 4,
        bone_lengths: None,
    };
}

impl Default for Config {
    fn default() -> Self {
        Self::DEFAULT
    }
}

/// What the local solve reprojects against.
#[derive(Clone, Copy, Debug)]
pub enum Observation<'a> {
    /// No image term (the global variant, or a pose-only solve).
    None,
    /// The local model's heatmaps (the paper's `E_R`).
    Heatmaps {
        /// The camera model.
        calib: &'a Calibration,
        /// The heatmaps of the segment.
        maps: HeatmapView<'a>,
    },
    /// Detected 2D keypoints, image pixels (ablation); non-finite keypoints are left out.
    Keypoints {
        /// The camera model.
        calib: &'a Calibration,
        /// `[frame][joint] = (u, v)`.
        pixels: &'a [[[f32; 2]; J]; T],
    },
}

/// Outcome of a solve. Anything but `Solved` comes with the initial estimate as the output.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Status {
    /// Solved (possibly with no accepted step: the output is then the decoded encoder mean).
    Solved,
    /// A joint of the initial estimate (or the global frame) is NaN or infinite.
    NonFiniteInput,
    /// A frame of the initial estimate has collapsed (joints within 2 cm RMS of their mean).
    DegenerateSegment,
    /// Every heatmap of the segment is all zero: nothing to reproject against.
    EmptyHeatmaps,
    /// The encoder or decoder produced a non-finite value.
    NumericalFailure,
}

/// What a solve did.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Report {
    /// Outcome.
    pub status: Status,
    /// Cost at the encoder mean `z₀`.
    pub cost_initial: f64,
    /// Cost at the returned latent.
    pub cost_final: f64,
    /// Accepted steps.
    pub accepted: u32,
    /// Rejected steps.
    pub rejected: u32,
    /// Factorisations that failed (each raised the damping).
    pub factor_failures: u32,
    /// Heatmap samples that hit a non-finite value (treated as 0), summed over evaluations.
    pub bad_samples: u32,
}

impl Report {
    fn flagged(status: Status) -> Report {
        Report {
            status,
            cost_initial: 0.0,
            cost_final: 0.0,
            accepted: 0,
            rejected: 0,
            factor_failures: 0,
            bad_samples: 0,
        }
    }
}

/// Rows buffered by [`Normal`] before they are folded into `JᵀJ`.
const BLOCK: usize = 64;

/// Damped normal equations `JᵀJ` (lower triangle) and `Jᵀr`, f64.
///
/// Rows arrive one residual at a time and are buffered; every [`BLOCK`] rows the block `R`
/// (`BLOCK × D`, f32) is folded in as `JᵀJ += RᵀR`, `Jᵀr += Rᵀr`. The product is computed in
/// register tiles of 4 × 8 entries of `JᵀJ` (each row of `R` loads 8 values and broadcasts 4,
/// for 32 multiply-adds that stay in registers), in f32 over the block, then added to the f64
/// sums. A rank-1 f64 update per row, as before, does the same multiply-adds but loads and
/// stores `JᵀJ` for each of them: at D = 64 and about 1,100 rows per linearisation that was
/// half of a solve's time. The f32 sums run over at most 64 terms, so their rounding (~1e-6
/// relative) stays far below the damping; the order of operations is fixed, so results are
/// bit-identical from run to run.
#[derive(Clone, Debug)]
struct Normal<const D: usize> {
    jtj: [[f64; D]; D],
    jtr: [f64; D],
    rows: [[f32; D]; BLOCK],
    res: [f32; BLOCK],
    pending: usize,
}

impl<const D: usize> Normal<D> {
    const fn new() -> Self {
        Normal {
            jtj: [[0.0; D]; D],
            jtr: [0.0; D],
            rows: [[0.0; D]; BLOCK],
            res: [0.0; BLOCK],
            pending: 0,
        }
    }

    fn clear(&mut self) {
        for r in self.jtj.iter_mut() {
            r.fill(0.0);
        }
        self.jtr.fill(0.0);
        self.pending = 0;
    }

    #[inline]
    fn add(&mut self, r: f32, row: &[f32; D]) {
        self.rows[self.pending] = *row;
        self.res[self.pending] = r;
        self.pending += 1;
        if self.pending == BLOCK {
            self.flush();
        }
    }

    /// Folds the buffered rows in; call before reading `jtj` / `jtr`.
    fn flush(&mut self) {
        let n = self.pending;
        if n == 0 {
            return;
        }
        let rows = &self.rows[..n];
        for (k, row) in rows.iter().enumerate() {
            let r = self.res[k];
            for (o, v) in self.jtr.iter_mut().zip(row) {
                *o += (v * r) as f64;
            }
        }
        // Lower triangle in 4-row × 8-column tiles; ragged edges (D not a multiple of 4 or 8,
        // and the tiles the diagonal cuts) entry by entry.
        let mut a0 = 0;
        while a0 < D {
            let a1 = (a0 + 4).min(D);
            let mut b0 = 0;
            while b0 + 8 <= a1 && a1 - a0 == 4 {
                let mut acc = [[0.0f32; 8]; 4];
                for row in rows {
                    let rb: &[f32; 8] = row[b0..].first_chunk().expect("b0 + 8 <= D");
                    for (i, acc_i) in acc.iter_mut().enumerate() {
                        let ra = row[a0 + i];
                        for (o, v) in acc_i.iter_mut().zip(rb) {
                            *o += ra * v;
                        }
                    }
                }
                for (i, acc_i) in acc.iter().enumerate() {
                    let a = a0 + i;
                    for (j, v) in acc_i.iter().enumerate() {
                        if b0 + j <= a {
                            self.jtj[a][b0 + j] += *v as f64;
                        }
                    }
                }
                b0 += 8;
            }
            for a in a0..a1 {
                for b in b0..=a {
                    let mut acc = 0.0f32;
                    for row in rows {
                        acc += row[a] * row[b];
                    }
                    self.jtj[a][b] += acc as f64;
                }
            }
            a0 = a1;
        }
        self.pending = 0;
    }
}

/// The solver and all its working memory (fixed size; see the benches for `size_of`).
pub struct Solver<P: Prior<D>, const D: usize> {
    prior: P,
    scratch: P::Scratch,
    seg: Segment,
    cand: Segment,
    jac: SegmentJacobian<D>,
    bone_g: [[[f32; D]; NUM_BONES]; T],
    normal: Normal<D>,
    l: [[f64; D]; D],
}

/// Everything the residual blocks read, besides the decoded segment.
struct Inputs<'a> {
    detected: &'a Segment,
    obs: Observation<'a>,
    nonzero: [[bool; J]; T],
    w: Weights,
    bone_lengths: Option<[f32; NUM_BONES]>,
    /// `√(λJ · share)` of each frame's joints in the pose term.
    pose_s: [[f32; J]; T],
}

impl<P: Prior<D>, const D: usize> Solver<P, D> {
    /// A solver over `prior`, its memory zeroed.
    pub fn new(prior: P) -> Self {
        let scratch = prior.new_scratch();
        Solver {
            prior,
            scratch,
            seg: [[[0.0; 3]; J]; T],
            cand: [[[0.0; 3]; J]; T],
            jac: [[[0.0; D]; C]; T],
            bone_g: [[[0.0; D]; NUM_BONES]; T],
            normal: Normal::new(),
            l: [[0.0; D]; D],
        }
    }

    /// The prior.
    pub fn prior(&self) -> &P {
        &self.prior
    }

    /// Local solve (camera frame): `detected` is the initial estimate, `obs` the image term.
    /// `out` always receives a finite segment (the initial estimate when flagged).
    pub fn solve(
        &mut self,
        detected: &Segment,
        obs: &Observation<'_>,
        cfg: &Config,
        out: &mut Segment,
    ) -> Report {
        self.solve_weighted(detected, None, obs, cfg, out)
    }

    /// [`Solver::solve`] with each detected joint's confidence in [0, 1]: the pose term of a
    /// joint weighs `λJ · (f + (1 − f) · c)` with `f` = [`Weights::pose_floor`], so a joint the
    /// detector is unsure of is held less to its detection and more to the prior, the motion
    /// and its heatmap. `None` (or `f` = 1) weighs every joint alike. A non-finite confidence
    /// counts as 0.
    pub fn solve_weighted(
        &mut self,
        detected: &Segment,
        confidence: Option<&[[f32; J]; T]>,
        obs: &Observation<'_>,
        cfg: &Config,
        out: &mut Segment,
    ) -> Report {
        *out = *detected;
        if !is_finite(detected) {
            return Report::flagged(Status::NonFiniteInput);
        }
        if is_degenerate(detected) {
            return Report::flagged(Status::DegenerateSegment);
        }
        let mut nonzero = [[true; J]; T];
        if let Observation::Heatmaps { maps, .. } = obs {
            let mut any = false;
            for (t, row) in nonzero.iter_mut().enumerate() {
                for (j, nz) in row.iter_mut().enumerate() {
                    *nz = maps.is_nonzero(t, j);
                    any |= *nz;
                }
            }
            if !any {
                return Report::flagged(Status::EmptyHeatmaps);
            }
        }
        let w = cfg.weights;
        let mut pose_s = [[libm::sqrtf(w.pose); J]; T];
        // At a floor of 1 every joint weighs λJ whatever its confidence: nothing to compute.
        if let (Some(conf), false) = (confidence, w.pose_floor == 1.0) {
            let f = w.pose_floor;
            for (row, crow) in pose_s.iter_mut().zip(conf) {
                for (ps, &c) in row.iter_mut().zip(crow) {
                    let c = if c.is_finite() {
                        c.clamp(0.0, 1.0)
                    } else {
                        0.0
                    };
                    *ps = libm::sqrtf(w.pose * (f + (1.0 - f) * c));
                }
            }
        }
        let mut inputs = Inputs {
            detected,
            obs: *obs,
            nonzero,
            w,
            bone_lengths: cfg.bone_lengths,
            pose_s,
        };
        let report = self.run(&mut inputs, cfg);
        if report.status == Status::Solved {
            *out = self.seg;
        }
        report
    }

    /// Global solve: `detected_world` (world frame) is mapped into the canonical frame of its
    /// first camera (`yaw0_rad`, `c0_world`), solved without reprojection, and mapped back.
    pub fn solve_global(
        &mut self,
        detected_world: &Segment,
        yaw0_rad: f32,
        c0_world: [f32; 3],
        cfg: &Config,
        out: &mut Segment,
    ) -> Report {
        *out = *detected_world;
        if !is_finite(detected_world)
            || !yaw0_rad.is_finite()
            || !c0_world.iter().all(|v| v.is_finite())
        {
            return Report::flagged(Status::NonFiniteInput);
        }
        let canon = to_canonical(detected_world, yaw0_rad, c0_world);
        let mut solved = canon;
        let report = self.solve(&canon, &Observation::None, cfg, &mut solved);
        if report.status == Status::Solved {
            *out = from_canonical(&solved, yaw0_rad, c0_world);
            if !is_finite(out) {
                *out = *detected_world;
                return Report::flagged(Status::NumericalFailure);
            }
        }
        report
    }

    /// Decodes `z` with its Jacobian into `self.seg`; false when the decoded segment is not
    /// finite.
    fn decode_jacobian(&mut self, z: &[f32; D]) -> bool {
        self.prior
            .decode_with_jacobian(z, &mut self.scratch, &mut self.seg, &mut self.jac);
        is_finite(&self.seg)
    }

    /// Rebuilds the normal equations from the decoded `self.seg` and its Jacobian; the cost at
    /// `z`.
    fn build_normal(&mut self, inp: &Inputs<'_>, z: &[f32; D], bad_samples: &mut u32) -> f64 {
        self.normal.clear();
        let cost = residuals(
            inp,
            z,
            &self.seg,
            Some(Lin {
                jac: &self.jac,
                bone_g: &mut self.bone_g,
                normal: &mut self.normal,
            }),
            bad_samples,
        );
        self.normal.flush();
        cost
    }

    /// [`Self::decode_jacobian`] then [`Self::build_normal`]: the cost at `z`, or `None` when
    /// the decoded segment is not finite.
    fn linearize(&mut self, inp: &Inputs<'_>, z: &[f32; D], bad_samples: &mut u32) -> Option<f64> {
        self.decode_jacobian(z)
            .then(|| self.build_normal(inp, z, bad_samples))
    }

    fn run(&mut self, inp: &mut Inputs<'_>, cfg: &Config) -> Report {
        let mut rep = Report::flagged(Status::Solved);
        let mut z = self.prior.encode(inp.detected, &mut self.scratch);
        if !z.iter().all(|v| v.is_finite()) {
            return Report::flagged(Status::NumericalFailure);
        }
        if !self.decode_jacobian(&z) {
            return Report::flagged(Status::NumericalFailure);
        }
        let delta = inp.w.pose_robust;
        if delta > 0.0 && inp.w.pose > 0.0 {
            // One reweighting from the start point, the decode the first linearisation has
            // just made: a joint far from what the prior makes of the segment keeps less of its
            // pose weight (Cauchy), for the whole solve, so the cost stays one fixed sum of
            // squares.
            for t in 0..T {
                for j in 0..J {
                    let e = (Vec3::from(self.seg[t][j]) - Vec3::from(inp.detected[t][j])).length()
                        / delta;
                    inp.pose_s[t][j] *= libm::sqrtf(1.0 / (1.0 + e * e));
                }
            }
        }
        let mut cost = self.build_normal(inp, &z, &mut rep.bad_samples);
        rep.cost_initial = cost;
        let mut lambda = cfg.lambda_init;
        for it in 0..cfg.iterations {
            // Damped factorisation, raising the damping on failure.
            let mut ok = false;
            for _ in 0..=cfg.max_damping_retries {
                let mut a = self.normal.jtj;
                for (i, row) in a.iter_mut().enumerate() {
                    row[i] += lambda * (self.normal.jtj[i][i] + 1e-9);
                }
                if cholesky::factor(&a, &mut self.l) {
                    ok = true;
                    break;
                }
                rep.factor_failures += 1;
                lambda *= 10.0;
            }
            if !ok {
                break;
            }
            let mut step = self.normal.jtr;
            cholesky::solve(&self.l, &mut step);
            let mut zc = z;
            for (v, s) in zc.iter_mut().zip(&step) {
                *v -= *s as f32;
            }
            if !zc.iter().all(|v| v.is_finite()) {
                rep.rejected += 1;
                lambda *= 4.0;
                continue;
            }
            self.prior.decode(&zc, &mut self.scratch, &mut self.cand);
            let cost_c = if is_finite(&self.cand) {
                residuals(inp, &zc, &self.cand, None, &mut rep.bad_samples)
            } else {
                f64::INFINITY
            };
            if cost_c < cost {
                z = zc;
                cost = cost_c;
                rep.accepted += 1;
                lambda = (lambda / 3.0).max(1e-12);
                if it + 1 < cfg.iterations {
                    // `z` decoded to the finite `cand` just now, so this cannot fail in practice.
                    if self.linearize(inp, &z, &mut rep.bad_samples).is_none() {
                        return Report::flagged(Status::NumericalFailure);
                    }
                } else {
                    self.seg = self.cand;
                }
            } else {
                rep.rejected += 1;
                lambda *= 4.0;
            }
        }
        rep.cost_final = cost;
        if !is_finite(&self.seg) {
            return Report::flagged(Status::NumericalFailure);
        }
        rep
    }
}

/// The linearisation outputs of [`residuals`]: the decoder Jacobian in, the normal equations
/// (cleared by the caller) and the bone-length gradients out.
struct Lin<'a, const D: usize> {
    jac: &'a SegmentJacobian<D>,
    bone_g: &'a mut [[[f32; D]; NUM_BONES]; T],
    normal: &'a mut Normal<D>,
}

#[inline]
fn push<const D: usize>(
    cost: &mut f64,
    r: f32,
    row: &[f32; D],
    normal: &mut Option<&mut Normal<D>>,
) {
    *cost += (r as f64) * (r as f64);
    if let Some(n) = normal {
        n.add(r, row);
    }
}

/// Residual blocks at `seg = dec(z)`: returns the cost; with `lin`, also accumulates the normal
/// equations.
fn residuals<const D: usize>(
    inp: &Inputs<'_>,
    z: &[f32; D],
    seg: &Segment,
    lin: Option<Lin<'_, D>>,
    bad_samples: &mut u32,
) -> f64 {
    let w = &inp.w;
    let mut cost = 0.0f64;
    let mut row = [0.0f32; D];
    let (jac, mut bone_g, mut normal) = match lin {
        Some(l) => (Some(l.jac), Some(l.bone_g), Some(l.normal)),
        None => (None, None, None),
    };

    // Pose term E_J.
    if w.pose > 0.0 {
        for t in 0..T {
            for j in 0..J {
                let s = inp.pose_s[t][j];
                for a in 0..3 {
                    let r = s * (seg[t][j][a] - inp.detected[t][j][a]);
                    if let Some(jac) = jac {
                        for (o, v) in row.iter_mut().zip(&jac[t][3 * j + a]) {
                            *o = s * v;
                        }
                    }
                    push(&mut cost, r, &row, &mut normal);
                }
            }
        }
    }

    // Acceleration term E_T.
    if w.accel > 0.0 {
        let s = libm::sqrtf(w.accel);
        for t in 2..T {
            for c in 0..C {
                let (j, a) = (c / 3, c % 3);
                let r = s * (seg[t][j][a] - 2.0 * seg[t - 1][j][a] + seg[t - 2][j][a]);
                if let Some(jac) = jac {
                    let (j0, j1, j2) = (&jac[t - 2][c], &jac[t - 1][c], &jac[t][c]);
                    for d in 0..D {
                        row[d] = s * (j2[d] - 2.0 * j1[d] + j0[d]);
                    }
                }
                push(&mut cost, r, &row, &mut normal);
            }
        }
    }

    // Bone term E_B: each bone's length against its mean over the segment.
    if w.bone > 0.0 {
        let s = libm::sqrtf(w.bone);
        let mut len = [[0.0f32; NUM_BONES]; T];
        let mut mean = [0.0f32; NUM_BONES];
        for t in 0..T {
            for (b, &(p, c)) in BONES.iter().enumerate() {
                let d = Vec3::from(seg[t][c]) - Vec3::from(seg[t][p]);
                let l = d.length();
                len[t][b] = l;
                mean[b] += l / T as f32;
                if let (Some(jac), Some(g)) = (jac, bone_g.as_deref_mut()) {
                    let u = if l > 1e-9 { d / l } else { Vec3::ZERO };
                    let gb = &mut g[t][b];
                    gb.fill(0.0);
                    for a in 0..3 {
                        let (jc, jp) = (&jac[t][3 * c + a], &jac[t][3 * p + a]);
                        for k in 0..D {
                            gb[k] += u[a] * (jc[k] - jp[k]);
                        }
                    }
                }
            }
        }
        // Against the segment's mean, the target moves with z; against the wearer's lengths it
        // is a constant, with no gradient.
        let target = inp.bone_lengths.unwrap_or(mean);
        let mut gmean = [[0.0f32; D]; NUM_BONES];
        if let (None, Some(g)) = (inp.bone_lengths, bone_g.as_deref()) {
            for gt in g.iter() {
                for (m, gb) in gmean.iter_mut().zip(gt) {
                    for (mv, v) in m.iter_mut().zip(gb) {
                        *mv += v / T as f32;
                    }
                }
            }
        }
        for t in 0..T {
            for b in 0..NUM_BONES {
                let r = s * (len[t][b] - target[b]);
                if let Some(g) = bone_g.as_deref() {
                    for d in 0..D {
                        row[d] = s * (g[t][b][d] - gmean[b][d]);
                    }
                }
                push(&mut cost, r, &row, &mut normal);
            }
        }
    }

    // Image terms.
    match inp.obs {
        Observation::None => {}
        Observation::Heatmaps { calib, maps } if w.heatmap > 0.0 => {
            let s = libm::sqrtf(w.heatmap);
            for t in 0..T {
                for j in 0..J {
                    if !inp.nonzero[t][j] {
                        continue;
                    }
                    let p = Vec3::from(seg[t][j]);
                    let (h, dr_dp) = match calib.project_with_jacobian(p) {
                        Some((px, jp)) => {
                            let q = maps.to_heatmap(px);
                            match bilinear(maps.map(t, j), maps.side(), q) {
                                // A far tail (h < 1e-8) pulls with nothing useful, and its
                                // gradient can be an f32 subnormal (slow to multiply): drop it.
                                Some((h, _, _)) if h.abs() < 1e-8 => (h, Vec3::ZERO),
                                Some((h, hx, hy)) => {
                                    let g = -s * maps.scale() * Vec2::new(hx, hy);
                                    (h, g.x * jp[0] + g.y * jp[1])
                                }
                                None => {
                                    *bad_samples += 1;
                                    (0.0, Vec3::ZERO)
                                }
                            }
                        }
                        None => (0.0, Vec3::ZERO),
                    };
                    let r = s * (1.0 - h);
                    if let Some(jac) = jac {
                        point_row(&mut row, dr_dp, jac, t, j);
                    }
                    push(&mut cost, r, &row, &mut normal);
                }
            }
        }
        Observation::Keypoints { calib, pixels } if w.keypoint > 0.0 => {
            let s = libm::sqrtf(w.keypoint);
            for t in 0..T {
                for j in 0..J {
                    let k = Vec2::from(pixels[t][j]);
                    if !k.is_finite() {
                        continue;
                    }
                    // Outside the field of view: a fixed penalty of one image radius per axis.
                    let (e, jp) = match calib.project_with_jacobian(Vec3::from(seg[t][j])) {
                        Some((px, jp)) => (px - k, jp),
                        None => (Vec2::splat(calib.radius()), [Vec3::ZERO; 2]),
                    };
                    for (a, ea) in [e.x, e.y].into_iter().enumerate() {
                        if let Some(jac) = jac {
                            point_row(&mut row, s * jp[a], jac, t, j);
                        }
                        push(&mut cost, s * ea, &row, &mut normal);
                    }
                }
            }
        }
        _ => {}
    }

    // Latent prior: residual √λ z_d with the unit row √λ e_d, added straight to the diagonal
    // of JᵀJ and to Jᵀr (as D dense rows it was 7 % of the normal equations' work at D = 80).
    if w.latent > 0.0 {
        let lam = w.latent as f64;
        for (d, zd) in z.iter().enumerate() {
            let zd = *zd as f64;
            cost += lam * zd * zd;
            if let Some(n) = normal.as_deref_mut() {
                n.jtj[d][d] += lam;
                n.jtr[d] += lam * zd;
            }
        }
    }
    cost
}

/// `row = g · ∂P_tj/∂z` for a 3-vector `g = ∂r/∂P_tj`.
fn point_row<const D: usize>(
    row: &mut [f32; D],
    g: Vec3,
    jac: &SegmentJacobian<D>,
    t: usize,
    j: usize,
) {
    let (jx, jy, jz) = (&jac[t][3 * j], &jac[t][3 * j + 1], &jac[t][3 * j + 2]);
    for d in 0..D {
        row[d] = g.x * jx[d] + g.y * jy[d] + g.z * jz[d];
    }
}

fn is_finite(seg: &Segment) -> bool {
    seg.iter().flatten().flatten().all(|v| v.is_finite())
}

/// A frame whose joints lie within 2 cm RMS of their centroid has no usable pose.
fn is_degenerate(seg: &Segment) -> bool {
    seg.iter().any(|f| {
        let c = f.iter().map(|p| Vec3::from(*p)).sum::<Vec3>() / J as f32;
        let ms = f
            .iter()
            .map(|p| (Vec3::from(*p) - c).length_squared())
            .sum::<f32>()
            / J as f32;
        ms < 0.02 * 0.02
    })
}

/// World segment into the canonical frame of `(yaw0_rad, c0_world)`: `R_z(−yaw₀)(p − c₀)`.
pub fn to_canonical(seg_world: &Segment, yaw0_rad: f32, c0_world: [f32; 3]) -> Segment {
    let (s, c) = libm::sincosf(yaw0_rad);
    let c0 = Vec3::from(c0_world);
    seg_world.map(|f| {
        f.map(|p| {
            let d = Vec3::from(p) - c0;
            [c * d.x + s * d.y, -s * d.x + c * d.y, d.z]
        })
    })
}

/// Inverse of [`to_canonical`]: `R_z(yaw₀) p + c₀`.
pub fn from_canonical(seg: &Segment, yaw0_rad: f32, c0_world: [f32; 3]) -> Segment {
    let (s, c) = libm::sincosf(yaw0_rad);
    seg.map(|f| {
        f.map(|p| {
            [
                c * p[0] - s * p[1] + c0_world[0],
                s * p[0] + c * p[1] + c0_world[1],
                p[2] + c0_world[2],
            ]
        })
    })
}
