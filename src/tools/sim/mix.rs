//! Limb mixing: new bodies from the same motion capture (issue 18, item 1).
//!
//! The local model's validation error is twice its training error on depth, with appearances
//! already varied per clip (`scene`): it is short of *poses*. The 150 permitted clips are all
//! there is, but a body's limbs are nearly independent of each other given the torso, so a
//! frame can take one or more limbs from another clip's frame and still be a body a person
//! could hold. This module makes those bodies for the dataset writer (`render dataset
//! --mix-limbs F`):
//!
//! - **What moves.** Four limbs: each arm (shoulder to elbow to wrist) and each leg (hip to
//!   knee to ankle to toe). A limb's bones keep the *target* body's lengths; their *directions*
//!   come from the donor frame, expressed in the donor's own body frame and put back in the
//!   target's ([`BodyFrames`]): arms in the shoulders' frame, legs in the hips' frame, both
//!   with the neck as up. The neck, shoulders, hips and the head camera are the target's, so
//!   the camera still sits on this body's head.
//! - **Rules that keep it plausible.** A mixed body is kept only if the two legs' bones stay
//!   at least [`LEG_CLEARANCE_M`] apart and the two arms' at least [`ARM_CLEARANCE_M`] (no limb
//!   through its twin); otherwise another donor is drawn, up to [`TRIES`] times, and the frame
//!   stays as recorded if none fits. The body is then moved vertically, with its camera, so
//!   that its lowest joint is as high as the recorded body's lowest joint: feet that were on
//!   the floor stay on it, a jump stays in the air, and nothing goes under the floor.
//! - **Donors** come only from clips that train the model ([`LimbPool::new`] takes them; the
//!   dataset writer leaves out its val and test clips and the clips of
//!   `models/train/split.toml`), never from the target's own clip, uniformly over their frames.
//!   Uniform, not chosen: `scripts/pose_coverage.py` found uniform mixes cover the validation
//!   poses little better than the recorded ones in whole-body distance, but choosing donors by
//!   that distance would tune the training set on validation.
//! - **Which frames.** A frame of a training shard is mixed with probability `fraction`; each
//!   limb is then taken with probability 1/2, at least one. Every draw comes from the ChaCha
//!   stream `(seed, shard clip id, frame, Stream::Mix)`, so a shard is the same on every run and
//!   any number of threads.
use super::detector::segment_distance;
use super::{Stream, clip_id, rng};
use crate::skeleton::NUM_JOINTS;
use glam::{Mat3, Vec3};
use rand::RngExt;

/// The four limbs, as chains of joint indices from the attached joint outwards (Mo2Cap2
/// order): right arm, left arm, right leg, left leg. The first index stays; the rest move.
pub const LIMBS: [&[usize]; 4] = [&[1, 2, 3], &[4, 5, 6], &[7, 8, 9, 10], &[11, 12, 13, 14]];

/// Names of [`LIMBS`], for logs and docs.
pub const LIMB_NAMES: [&str; 4] = ["right arm", "left arm", "right leg", "left leg"];

/// Least distance between a leg's bones and the other leg's, metres (set by reasoning, not
/// tuned: legs crossed at the ankles may touch, they may not pass through each other).
pub const LEG_CLEARANCE_M: f32 = 0.06;

/// Least distance between an arm's bones and the other arm's, metres.
pub const ARM_CLEARANCE_M: f32 = 0.04;

/// Donors drawn per limb before the frame keeps its recorded limb.
pub const TRIES: usize = 8;

/// The body's two frames, columns (right, up, forward), from a pose: `upper` from the
/// shoulders, `lower` from the hips, both with the neck above the hips' midpoint as up.
#[derive(Clone, Copy, Debug)]
pub struct BodyFrames {
    /// The shoulders' frame (arms).
    pub upper: Mat3,
    /// The hips' frame (legs).
    pub lower: Mat3,
}

fn frame_of(right: Vec3, up_raw: Vec3) -> Option<Mat3> {
    let x = right.try_normalize()?;
    let y = (up_raw - up_raw.dot(x) * x).try_normalize()?;
    Some(Mat3::from_cols(x, y, x.cross(y)))
}

impl BodyFrames {
    /// The frames of `j`, or `None` for a degenerate pose (coincident shoulders or hips, or the
    /// neck on the hip line).
    pub fn of(j: &[Vec3; NUM_JOINTS]) -> Option<BodyFrames> {
        let mid_hip = 0.5 * (j[7] + j[11]);
        let up = j[0] - mid_hip;
        Some(BodyFrames {
            upper: frame_of(j[1] - j[4], up)?,
            lower: frame_of(j[7] - j[11], up)?,
        })
    }

    fn for_limb(&self, limb: usize) -> Mat3 {
        if limb < 2 { self.upper } else { self.lower }
    }
}

/// One donor frame: each limb's bone directions in its body frame (unit vectors; an arm uses
/// the first two).
#[derive(Clone, Copy, Debug)]
struct Donor {
    clip: u64,
    dirs: [[Vec3; 3]; 4],
}

/// The donor frames of the training clips.
#[derive(Clone, Debug, Default)]
pub struct LimbPool {
    donors: Vec<Donor>,
    clips: usize,
}

fn to_vec3(j: &[[f32; 3]; NUM_JOINTS]) -> [Vec3; NUM_JOINTS] {
    j.map(Vec3::from_array)
}

impl LimbPool {
    /// The pool of every frame of `clips` (file name, frames of world joints). Frames with a
    /// degenerate body or a zero-length limb bone are left out.
    pub fn new<'a>(
        clips: impl IntoIterator<Item = (&'a str, &'a [[[f32; 3]; NUM_JOINTS]])>,
    ) -> Self {
        let mut pool = LimbPool::default();
        for (name, frames) in clips {
            let id = clip_id(name);
            let before = pool.donors.len();
            for f in frames {
                let j = to_vec3(f);
                let Some(bf) = BodyFrames::of(&j) else {
                    continue;
                };
                let mut dirs = [[Vec3::ZERO; 3]; 4];
                let mut ok = true;
                for (l, chain) in LIMBS.iter().enumerate() {
                    let inv = bf.for_limb(l).transpose();
                    for (b, w) in chain.windows(2).enumerate() {
                        match (j[w[1]] - j[w[0]]).try_normalize() {
                            Some(d) => dirs[l][b] = inv * d,
                            None => ok = false,
                        }
                    }
                }
                if ok {
                    pool.donors.push(Donor { clip: id, dirs });
                }
            }
            if pool.donors.len() > before {
                pool.clips += 1;
            }
        }
        pool
    }

    /// Donor frames in the pool.
    pub fn len(&self) -> usize {
        self.donors.len()
    }

    /// Whether the pool is empty.
    pub fn is_empty(&self) -> bool {
        self.donors.is_empty()
    }

    /// Clips that gave at least one donor frame.
    pub fn clips(&self) -> usize {
        self.clips
    }

    /// A fingerprint of the pool's content (FNV-1a over the donors' clip ids and directions'
    /// bits), for the shard's `meta.json`: a shard mixed from another pool is rewritten.
    pub fn fingerprint(&self) -> u64 {
        let mut h: u64 = 0xcbf2_9ce4_8422_2325;
        let mut eat = |x: u64| {
            for b in x.to_le_bytes() {
                h ^= b as u64;
                h = h.wrapping_mul(0x0000_0100_0000_01b3);
            }
        };
        for d in &self.donors {
            eat(d.clip);
            for v in d.dirs.iter().flatten() {
                eat(v.x.to_bits() as u64 | ((v.y.to_bits() as u64) << 32));
                eat(v.z.to_bits() as u64);
            }
        }
        h
    }
}

/// A mixed frame: the new joints, the vertical shift applied to the body and its camera, and
/// which limbs were taken from donors (bit `l` for `LIMBS[l]`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Mixed {
    /// World joints of the new body, metres.
    pub joints_world: [[f32; 3]; NUM_JOINTS],
    /// Metres added to every joint's and the camera's z.
    pub lift_m: f32,
    /// Bit `l` set when limb `l` came from a donor.
    pub limbs: u8,
}

fn chains_apart(j: &[Vec3; NUM_JOINTS], a: &[usize], b: &[usize], clearance: f32) -> bool {
    a.windows(2).all(|sa| {
        b.windows(2)
            .all(|sb| segment_distance(j[sa[0]], j[sa[1]], j[sb[0]], j[sb[1]]).0 >= clearance)
    })
}

/// Whether the twins stay apart: the legs by [`LEG_CLEARANCE_M`], the arms by
/// [`ARM_CLEARANCE_M`].
pub fn plausible(j: &[Vec3; NUM_JOINTS]) -> bool {
    chains_apart(j, LIMBS[2], LIMBS[3], LEG_CLEARANCE_M)
        && chains_apart(j, LIMBS[0], LIMBS[1], ARM_CLEARANCE_M)
}

fn put_limb(j: &mut [Vec3; NUM_JOINTS], lengths: &[f32; 3], frame: Mat3, limb: usize, d: &Donor) {
    let chain = LIMBS[limb];
    for (b, w) in chain.windows(2).enumerate() {
        j[w[1]] = j[w[0]] + lengths[b] * (frame * d.dirs[limb][b]);
    }
}

/// The height of the lowest joint (world z), which mixing and [`super::dataset::upright`] keep.
pub(super) fn lowest_z(j: &[Vec3; NUM_JOINTS]) -> f32 {
    j.iter().map(|p| p.z).fold(f32::INFINITY, f32::min)
}

impl LimbPool {
    /// Mixes frame `frame` of the shard whose clip id is `shard_clip` (of the clip named
    /// `clip_name`) with probability `fraction`, or `None` when the draw says no, the body is
    /// degenerate or no donor fits. Deterministic in `(seed, shard_clip, frame)`.
    pub fn mix(
        &self,
        joints_world: &[[f32; 3]; NUM_JOINTS],
        clip_name: &str,
        seed: u64,
        shard_clip: u64,
        frame: u64,
        fraction: f32,
    ) -> Option<Mixed> {
        let mut r = rng(seed, shard_clip, frame, Stream::Mix);
        if self.donors.is_empty() || fraction.is_nan() || r.random::<f32>() >= fraction {
            return None;
        }
        let own = clip_id(clip_name);
        let mut pick: u8 = 0;
        for l in 0..4 {
            if r.random::<bool>() {
                pick |= 1 << l;
            }
        }
        if pick == 0 {
            pick = 1 << r.random_range(0..4u32);
        }
        let orig = to_vec3(joints_world);
        let bf = BodyFrames::of(&orig)?;
        let mut j = orig;
        let mut taken: u8 = 0;
        for (l, chain) in LIMBS.iter().enumerate() {
            if pick & (1 << l) == 0 {
                continue;
            }
            let mut lengths = [0.0f32; 3];
            for (b, w) in chain.windows(2).enumerate() {
                lengths[b] = (orig[w[1]] - orig[w[0]]).length();
            }
            for _ in 0..TRIES {
                let d = &self.donors[r.random_range(0..self.donors.len())];
                if d.clip == own {
                    continue;
                }
                let mut cand = j;
                put_limb(&mut cand, &lengths, bf.for_limb(l), l, d);
                if plausible(&cand) {
                    j = cand;
                    taken |= 1 << l;
                    break;
                }
            }
        }
        if taken == 0 {
            return None;
        }
        let lift = lowest_z(&orig) - lowest_z(&j);
        Some(Mixed {
            joints_world: j.map(|p| [p.x, p.y, p.z + lift]),
            lift_m: lift,
            limbs: taken,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A standing body, z up, facing +y, right towards +x... (x right of the wearer).
    fn standing() -> [Vec3; NUM_JOINTS] {
        let p = |x: f32, y: f32, z: f32| Vec3::new(x, y, z);
        [
            p(0.0, 0.0, 1.5),   // neck
            p(0.18, 0.0, 1.45), // r_shoulder
            p(0.2, 0.0, 1.15),
            p(0.2, 0.0, 0.9),
            p(-0.18, 0.0, 1.45),
            p(-0.2, 0.0, 1.15),
            p(-0.2, 0.0, 0.9),
            p(0.1, 0.0, 0.95), // r_hip
            p(0.1, 0.0, 0.5),
            p(0.1, 0.0, 0.08),
            p(0.1, 0.15, 0.02),
            p(-0.1, 0.0, 0.95),
            p(-0.1, 0.0, 0.5),
            p(-0.1, 0.0, 0.08),
            p(-0.1, 0.15, 0.02),
        ]
    }

    #[test]
    fn a_donor_limb_keeps_the_targets_lengths_and_the_donors_angles() {
        let target = standing();
        // The donor: the same body rotated 90 degrees about z and moved, with the right knee
        // raised forward (thigh horizontal).
        let rot = Mat3::from_rotation_z(std::f32::consts::FRAC_PI_2);
        let mut donor = standing();
        donor[8] = donor[7] + Vec3::new(0.0, 0.3, 0.0);
        donor[9] = donor[8] + Vec3::new(0.0, 0.0, -0.3);
        donor[10] = donor[9] + Vec3::new(0.0, 0.1, 0.0);
        let donor = donor.map(|p| rot * p + Vec3::new(3.0, -2.0, 0.0));
        let arr = |j: &[Vec3; NUM_JOINTS]| j.map(|p| p.to_array());
        let donor_frames = [arr(&donor)];
        let pool = LimbPool::new([("donor.bvh", &donor_frames[..])]);
        assert_eq!((pool.len(), pool.clips()), (1, 1));
        // Find a seed whose draw takes the right leg alone (the draw is deterministic).
        let t = arr(&target);
        let m = (0..200)
            .filter_map(|f| pool.mix(&t, "target.bvh", 7, 1, f, 1.0))
            .find(|m| m.limbs == 0b0100)
            .expect("some frame takes only the right leg");
        let j = to_vec3(&m.joints_world);
        // Bone lengths are the target's.
        for w in LIMBS[2].windows(2) {
            let (a, b) = (
                (j[w[1]] - j[w[0]]).length(),
                (target[w[1]] - target[w[0]]).length(),
            );
            assert!((a - b).abs() < 1e-5, "{a} {b}");
        }
        // The thigh points forward (+y in the target's frame: the donor's forward, rotated back).
        let thigh = (j[8] - j[7]).normalize();
        assert!(thigh.dot(Vec3::Y) > 0.99, "{thigh}");
        // The rest of the body is the target's, lifted by the same amount.
        for i in [0, 1, 2, 3, 4, 5, 6, 7, 11, 12, 13, 14] {
            assert!(
                (j[i] - target[i] - Vec3::Z * m.lift_m).length() < 1e-5,
                "joint {i}"
            );
        }
        // The lowest joint stays at the recorded lowest height (the left toe on the floor).
        let low = j.iter().map(|p| p.z).fold(f32::INFINITY, f32::min);
        assert!((low - 0.02).abs() < 1e-5, "{low}");
    }

    #[test]
    fn a_leg_through_its_twin_is_refused_and_own_clip_never_donates() {
        let target = standing();
        // A donor whose right leg crosses to the left leg's place.
        let mut donor = standing();
        donor[8] = Vec3::new(-0.1, 0.0, 0.5);
        donor[9] = Vec3::new(-0.1, 0.0, 0.08);
        donor[10] = Vec3::new(-0.1, 0.15, 0.02);
        let mut crossed = target;
        crossed[8] = donor[8];
        crossed[9] = donor[9];
        crossed[10] = donor[10];
        assert!(!plausible(&crossed));
        assert!(plausible(&target));
        let arr = |j: &[Vec3; NUM_JOINTS]| j.map(|p| p.to_array());
        let frames = [arr(&donor)];
        let pool = LimbPool::new([("donor.bvh", &frames[..])]);
        let t = arr(&target);
        for f in 0..100 {
            if let Some(m) = pool.mix(&t, "target.bvh", 3, 9, f, 1.0) {
                assert_eq!(m.limbs & 0b0100, 0, "frame {f} took the crossing leg");
                assert!(plausible(&to_vec3(&m.joints_world)));
            }
            // The donor's own clip gives nothing to itself.
            assert_eq!(pool.mix(&t, "donor.bvh", 3, 9, f, 1.0), None);
        }
        // Fraction 0 mixes nothing; the same key gives the same frame.
        assert!((0..50).all(|f| pool.mix(&t, "target.bvh", 3, 9, f, 0.0).is_none()));
        assert_eq!(
            pool.mix(&t, "target.bvh", 3, 9, 5, 1.0),
            pool.mix(&t, "target.bvh", 3, 9, 5, 1.0)
        );
    }
}
