//! A parsed motion in its source skeleton: per frame, every joint's local translation and
//! rotation; forward kinematics and resampling by time.
//!
//! Conventions (BVH's, which the DeepMimic reader also produces): a joint's world transform is
//! `parent_world * T(translation) * R(rotation)`, so `R_world = R_parent_world * R` and
//! `p_world = p_parent_world + R_parent_world * translation`. Units are the source's (the rig
//! table converts to metres after FK). End Sites are joints of their own with no channels, named
//! `<parent>:end`, so a mapping can use them as points.

use glam::{DQuat, DVec3};

/// Name suffix of an End Site: the End Site of joint `J` is the joint `J:end`.
pub const END_SITE_SUFFIX: &str = ":end";

/// The joint tree of a source skeleton.
#[derive(Clone, Debug, PartialEq)]
pub struct Skeleton {
    /// Joint names, parents before children.
    pub names: Vec<String>,
    /// Parent index of each joint (`None` for a root).
    pub parents: Vec<Option<usize>>,
    /// Rest offset of each joint from its parent, source units.
    pub offsets: Vec<DVec3>,
}

impl Skeleton {
    /// Number of joints (End Sites included).
    pub fn len(&self) -> usize {
        self.names.len()
    }

    /// True when the skeleton has no joints.
    pub fn is_empty(&self) -> bool {
        self.names.is_empty()
    }

    /// The index of the joint called `name`, if any.
    pub fn index(&self, name: &str) -> Option<usize> {
        self.names.iter().position(|n| n == name)
    }
}

/// A motion: a skeleton plus, per frame, each joint's local translation and rotation.
#[derive(Clone, Debug)]
pub struct Motion {
    /// The source skeleton.
    pub skeleton: Skeleton,
    /// Time of each frame, seconds from the first (strictly increasing).
    pub times_s: Vec<f64>,
    /// Local translations, `frame * skeleton.len() + joint`, source units.
    pub translations: Vec<DVec3>,
    /// Local rotations (unit quaternions), same layout.
    pub rotations: Vec<DQuat>,
}

/// World transforms of every joint for one frame.
#[derive(Clone, Debug, Default)]
pub struct WorldPose {
    /// World position of each joint, source units.
    pub positions: Vec<DVec3>,
    /// World rotation of each joint.
    pub rotations: Vec<DQuat>,
}

impl Motion {
    /// Number of frames.
    pub fn num_frames(&self) -> usize {
        self.times_s.len()
    }

    /// Duration from the first to the last frame, seconds.
    pub fn duration_s(&self) -> f64 {
        self.times_s.last().copied().unwrap_or(0.0)
    }

    /// The mean source frame rate (frames - 1 over the duration), or 0 for one frame.
    pub fn mean_fps(&self) -> f64 {
        let d = self.duration_s();
        if d > 0.0 {
            (self.num_frames() - 1) as f64 / d
        } else {
            0.0
        }
    }

    /// Replaces the frame times with a uniform rate (for clips whose header rate is wrong).
    pub fn set_uniform_fps(&mut self, fps: f64) {
        for (i, t) in self.times_s.iter_mut().enumerate() {
            *t = i as f64 / fps;
        }
    }

    /// Drops the first `n` frames and restarts the clock at the new first frame.
    pub fn drop_first_frames(&mut self, n: usize) {
        let n = n.min(self.num_frames());
        let j = self.skeleton.len();
        self.translations.drain(..n * j);
        self.rotations.drain(..n * j);
        self.times_s.drain(..n);
        if let Some(&t0) = self.times_s.first() {
            for t in &mut self.times_s {
                *t -= t0;
            }
        }
    }

    /// Forward kinematics of one frame.
    pub fn fk(&self, frame: usize, out: &mut WorldPose) {
        let n = self.skeleton.len();
        let base = frame * n;
        fk_local(
            &self.skeleton,
            &self.translations[base..base + n],
            &self.rotations[base..base + n],
            out,
        );
    }

    /// Resamples the motion at `fps`, with output frame `k` at time `start_s + k / fps`, for
    /// every such time within the clip.
    ///
    /// Each output frame interpolates the two neighbouring source frames *before* FK: local
    /// translations linearly (the root's path, and the position channels of 6-channel joints),
    /// local rotations by slerp (shortest arc). The source times may be irregular and the ratio
    /// of rates need not be an integer. Returns `None` when no output time falls in the clip.
    pub fn resample(&self, fps: f64, start_s: f64) -> Option<Motion> {
        let n = self.skeleton.len();
        let last = self.duration_s();
        if fps.is_nan() || fps <= 0.0 || start_s > last + 1e-9 || self.num_frames() == 0 {
            return None;
        }
        let count = ((last - start_s) * fps + 1e-9).floor() as usize + 1;
        let mut times = Vec::with_capacity(count);
        let mut tr = Vec::with_capacity(count * n);
        let mut rot = Vec::with_capacity(count * n);
        let mut i = 0; // source frame at or before the output time
        for k in 0..count {
            let t = (start_s + k as f64 / fps).min(last);
            while i + 1 < self.num_frames() && self.times_s[i + 1] <= t {
                i += 1;
            }
            let (a, b, alpha) = if i + 1 < self.num_frames() {
                let (ta, tb) = (self.times_s[i], self.times_s[i + 1]);
                (i, i + 1, ((t - ta) / (tb - ta)).clamp(0.0, 1.0))
            } else {
                (i, i, 0.0)
            };
            for j in 0..n {
                let (pa, pb) = (self.translations[a * n + j], self.translations[b * n + j]);
                tr.push(pa.lerp(pb, alpha));
                let (qa, qb) = (self.rotations[a * n + j], self.rotations[b * n + j]);
                rot.push(slerp_shortest(qa, qb, alpha));
            }
            times.push(k as f64 / fps);
        }
        Some(Motion {
            skeleton: self.skeleton.clone(),
            times_s: times,
            translations: tr,
            rotations: rot,
        })
    }
}

/// Slerp along the shorter arc (q and -q are the same rotation).
pub fn slerp_shortest(a: DQuat, b: DQuat, t: f64) -> DQuat {
    let b = if a.dot(b) < 0.0 { -b } else { b };
    if t <= 0.0 {
        return a;
    }
    if t >= 1.0 {
        return b;
    }
    a.slerp(b, t).normalize()
}

/// Forward kinematics from local transforms (parents come before children).
pub fn fk_local(skel: &Skeleton, tr: &[DVec3], rot: &[DQuat], out: &mut WorldPose) {
    let n = skel.len();
    out.positions.clear();
    out.rotations.clear();
    out.positions.reserve(n);
    out.rotations.reserve(n);
    for j in 0..n {
        match skel.parents[j] {
            None => {
                out.positions.push(tr[j]);
                out.rotations.push(rot[j]);
            }
            Some(p) => {
                let (pp, pr) = (out.positions[p], out.rotations[p]);
                out.positions.push(pp + pr * tr[j]);
                out.rotations.push((pr * rot[j]).normalize());
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn two_joint(rot0: DQuat) -> Motion {
        let skeleton = Skeleton {
            names: vec!["a".into(), "b".into()],
            parents: vec![None, Some(0)],
            offsets: vec![DVec3::ZERO, DVec3::X],
        };
        let rots = vec![DQuat::IDENTITY, DQuat::IDENTITY, rot0, DQuat::IDENTITY];
        Motion {
            skeleton,
            times_s: vec![0.0, 1.0],
            translations: vec![DVec3::ZERO, DVec3::X, DVec3::new(2.0, 0.0, 0.0), DVec3::X],
            rotations: rots,
        }
    }

    #[test]
    fn resampling_slerps_rotations_and_lerps_translations_by_time() {
        let m = two_joint(DQuat::from_rotation_z(std::f64::consts::FRAC_PI_2));
        // 4 fps over 1 s: times 0, .25, .5, .75, 1.
        let r = m.resample(4.0, 0.0).unwrap();
        assert_eq!(r.num_frames(), 5);
        let mut w = WorldPose::default();
        r.fk(2, &mut w);
        // Halfway: root at x = 1, rotated 45 deg about z; child one unit along that direction.
        let h = std::f64::consts::FRAC_1_SQRT_2;
        assert!(w.positions[0].abs_diff_eq(DVec3::new(1.0, 0.0, 0.0), 1e-12));
        assert!(w.positions[1].abs_diff_eq(DVec3::new(1.0 + h, h, 0.0), 1e-12));
        // Non-integer ratio: 3 fps from a 1 s clip gives 0, 1/3, 2/3, 1.
        let r3 = m.resample(3.0, 0.0).unwrap();
        assert_eq!(r3.num_frames(), 4);
        r3.fk(1, &mut w);
        let a = std::f64::consts::FRAC_PI_2 / 3.0;
        assert!(w.positions[1].abs_diff_eq(DVec3::new(2.0 / 3.0 + a.cos(), a.sin(), 0.0), 1e-12));
    }

    #[test]
    fn slerp_takes_the_short_way_round() {
        let a = DQuat::from_rotation_z(0.1);
        let b = -DQuat::from_rotation_z(0.3); // same rotation as +0.3, opposite hemisphere
        let m = slerp_shortest(a, b, 0.5);
        let (axis, angle) = m.to_axis_angle();
        assert!(
            (angle - 0.2).abs() < 1e-12 && axis.z > 0.99,
            "{axis} {angle}"
        );
    }

    #[test]
    fn resample_outside_the_clip_is_none() {
        let m = two_joint(DQuat::IDENTITY);
        assert!(m.resample(25.0, 2.0).is_none());
        assert!(m.resample(0.0, 0.0).is_none());
        assert_eq!(m.resample(25.0, 0.0).unwrap().num_frames(), 26);
    }
}
