//! The BVH motion file (`--bvh FILE` on `egopose run` and `egopose replay`): the avatar of
//! [`crate::avatar`] as a Biovision hierarchy that Blender, MotionBuilder and most animation
//! tools import. Format and conventions in `docs/output.md`.
//!
//! - **Hierarchy**: the rig's [`NUM_BONES`] bones, named as the VMC bones (Unity's
//!   `HumanBodyBones`), in depth-first order ([`DFS`]); `Hips` is the root with six channels
//!   (position, then rotation), every other joint three. Leaves (`Head`, the hands, the toes)
//!   end in an `End Site` of nominal length ([`end_site`]): nothing measures past them.
//! - **Offsets**: the wearer's proportions as the [`crate::avatar::ProportionEstimator`] has
//!   them at the end of the run (one skeleton per file; the VMC feed rescales online instead).
//!   The header is written at start-up with `mean3D`'s and rewritten in place at
//!   [`BvhSink::finish`]: every number in it has a fixed width, so the motion that follows does
//!   not move.
//! - **Axes and units**: metres; BVH's usual Y up, the avatar facing −Z, +X its right
//!   (right-handed): egopose's world `(x, y, z)` (z up) is BVH's `(x, z, −y)`, the rotation
//!   `C` = −90° about x. Rotations are `C q C⁻¹` of the rig's local ones, written as
//!   `Zrotation Xrotation Yrotation` in degrees (the matrix `Rz · Rx · Ry`).
//! - **Frames**: one per record at the camera's period (`Frame Time`); an invalid record holds
//!   the last valid (tracked or coasting) pose, and records before the first valid one are
//!   the rest T-pose with the hips at the world origin.
//!
//! A run that is cut off (power loss) leaves a file whose header still says `Frames: 0` and
//! `mean3D`'s offsets; its motion lines are complete up to the last flush.
//!
//! Nothing allocates per record: lines are formatted straight into the file's buffer.
use std::fs::File;
use std::io::{self, BufWriter, Seek, SeekFrom, Write};
use std::path::Path;

use anyhow::Context;
use glam::{EulerRot, Quat, Vec3};

use super::sink::SinkError;
use crate::avatar::{Avatar, BodyPose, Bone, NUM_BONES, Proportions, rest_offsets};
use crate::hal::{PoseRecord, PoseSink, TrackStatus};

/// The bones in the order of the hierarchy (depth first), which is the order of each motion
/// line's channels.
pub const DFS: [Bone; NUM_BONES] = dfs();

const fn dfs() -> [Bone; NUM_BONES] {
    // Walk the tree with an explicit stack: a const fn cannot recurse over closures.
    let mut out = [Bone::Hips; NUM_BONES];
    let mut stack = [Bone::Hips; NUM_BONES];
    let (mut top, mut n) = (1, 0);
    while top > 0 {
        top -= 1;
        let b = stack[top];
        out[n] = b;
        n += 1;
        // Push the children in reverse so the first child is visited first.
        let mut k = NUM_BONES;
        while k > 0 {
            k -= 1;
            let c = Bone::ALL[k];
            if c.index() != 0 && c.parent().index() == b.index() {
                stack[top] = c;
                top += 1;
            }
        }
    }
    out
}

/// The nominal `End Site` of a leaf bone, in the avatar frame (+x right, +y forward, +z up),
/// m: the crown 0.12 m above the head joint, 0.08 m of hand past the wrist, 0.03 m past the
/// toe joint.
pub fn end_site(b: Bone) -> Option<Vec3> {
    Some(match b {
        Bone::Head => Vec3::new(0.0, 0.0, 0.12),
        Bone::LeftHand => Vec3::new(-0.08, 0.0, 0.0),
        Bone::RightHand => Vec3::new(0.08, 0.0, 0.0),
        Bone::LeftToes | Bone::RightToes => Vec3::new(0.0, 0.03, 0.0),
        _ => return None,
    })
}

/// egopose's world and avatar axes (z up) to BVH's (y up): `(x, y, z)` → `(x, z, −y)`.
pub fn to_bvh(v: Vec3) -> Vec3 {
    Vec3::new(v.x, v.z, -v.y)
}

/// A rotation in egopose's axes as the same rotation in BVH's (`C q C⁻¹`).
pub fn quat_to_bvh(q: Quat) -> Quat {
    Quat::from_xyzw(q.x, q.z, -q.y, q.w)
}

/// BVH's `Zrotation Xrotation Yrotation` angles of `q`, degrees.
pub fn zxy_degrees(q: Quat) -> [f32; 3] {
    let (z, x, y) = q.to_euler(EulerRot::ZXY);
    [z.to_degrees(), x.to_degrees(), y.to_degrees()]
}

/// Widest `Frames:` count the fixed-width header holds.
const FRAMES_WIDTH: usize = 12;

/// Writes the header: the hierarchy with `offsets` (avatar axes) and the MOTION preamble.
/// Every number is fixed-width, so two headers of different offsets and frame counts have
/// the same length.
fn write_header(
    w: &mut impl Write,
    offsets: &[Vec3; NUM_BONES],
    frames: u64,
    frame_time_s: f64,
) -> io::Result<()> {
    // `{:+.6}` of a value within ±9.999999 is always 9 characters.
    let fixed = |v: f32| v.clamp(-9.999_999, 9.999_999) + 0.0; // + 0.0: no "-0.000000"
    let offset = |w: &mut dyn Write, depth: usize, v: Vec3| {
        let v = to_bvh(v);
        writeln!(
            w,
            "{:\t<depth$}OFFSET {:+.6} {:+.6} {:+.6}",
            "",
            fixed(v.x),
            fixed(v.y),
            fixed(v.z)
        )
    };
    writeln!(w, "HIERARCHY")?;
    // Close the joints that the next one in depth-first order is not inside of.
    let depth_of = |b: Bone| {
        let mut d = 0;
        let mut p = b;
        while p != Bone::Hips {
            p = p.parent();
            d += 1;
        }
        d
    };
    for (k, &b) in DFS.iter().enumerate() {
        let d = depth_of(b);
        if b == Bone::Hips {
            writeln!(w, "ROOT Hips\n{{")?;
            offset(w, 1, Vec3::ZERO)?;
            writeln!(
                w,
                "\tCHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation"
            )?;
        } else {
            writeln!(w, "{:\t<d$}JOINT {}\n{:\t<d$}{{", "", b.name(), "")?;
            offset(w, d + 1, offsets[b.index()])?;
            writeln!(
                w,
                "{:\t<n$}CHANNELS 3 Zrotation Xrotation Yrotation",
                "",
                n = d + 1
            )?;
        }
        if let Some(e) = end_site(b) {
            writeln!(w, "{:\t<n$}End Site\n{:\t<n$}{{", "", "", n = d + 1)?;
            offset(w, d + 2, e)?;
            writeln!(w, "{:\t<n$}}}", "", n = d + 1)?;
        }
        let next = DFS.get(k + 1).map_or(0, |&n| depth_of(n));
        for c in (next..=d).rev() {
            writeln!(w, "{:\t<c$}}}", "")?;
        }
    }
    writeln!(w, "MOTION")?;
    writeln!(w, "Frames: {frames:>FRAMES_WIDTH$}")?;
    writeln!(
        w,
        "Frame Time: {:.9}",
        frame_time_s.clamp(0.0, 9.999_999_999)
    )
}

/// The BVH sink (module doc).
pub struct BvhSink {
    out: BufWriter<File>,
    avatar: Avatar,
    /// The last valid record's pose, which invalid records repeat.
    held: Option<BodyPose>,
    frames: u64,
    frame_time_s: f64,
}

impl core::fmt::Debug for BvhSink {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("BvhSink")
            .field("frames", &self.frames)
            .finish_non_exhaustive()
    }
}

impl BvhSink {
    /// A BVH file at `path` (created) whose frames are `frame_period_ns` apart.
    pub fn new(path: &Path, frame_period_ns: i64) -> anyhow::Result<BvhSink> {
        if frame_period_ns <= 0 {
            anyhow::bail!(
                "--bvh {}: the frame period must be positive",
                path.display()
            );
        }
        let f = File::create(path).with_context(|| format!("creating {}", path.display()))?;
        let mut out = BufWriter::new(f);
        let frame_time_s = frame_period_ns as f64 * 1e-9;
        write_header(
            &mut out,
            &rest_offsets(&Proportions::mean3d()),
            0,
            frame_time_s,
        )
        .with_context(|| format!("writing {}", path.display()))?;
        Ok(BvhSink {
            out,
            avatar: Avatar::default(),
            held: None,
            frames: 0,
            frame_time_s,
        })
    }

    /// Records written so far.
    pub fn frames(&self) -> u64 {
        self.frames
    }

    /// Flushes the motion and rewrites the header with the final proportions and frame count.
    pub fn finish(self) -> Result<(), SinkError> {
        let err = |error| SinkError { sink: "BVH", error };
        let offsets = rest_offsets(self.avatar.proportions().proportions());
        let mut f = self.out.into_inner().map_err(|e| err(e.into_error()))?;
        f.seek(SeekFrom::Start(0)).map_err(err)?;
        let mut w = BufWriter::new(&mut f);
        write_header(&mut w, &offsets, self.frames, self.frame_time_s).map_err(err)?;
        w.flush().map_err(err)?;
        drop(w);
        f.sync_data().map_err(err)
    }

    fn write_frame(&mut self, pose: &BodyPose) -> io::Result<()> {
        let w = &mut self.out;
        let p = to_bvh(pose.hips) + 0.0; // + 0.0: no "-0.000000"
        write!(w, "{:.6} {:.6} {:.6}", p.x, p.y, p.z)?;
        for b in DFS {
            let [z, x, y] = zxy_degrees(quat_to_bvh(pose.local[b.index()])).map(|a| a + 0.0);
            write!(w, " {z:.4} {x:.4} {y:.4}")?;
        }
        w.write_all(b"\n")
    }
}

impl PoseSink for BvhSink {
    type Error = SinkError;

    fn send(&mut self, r: &PoseRecord) -> Result<(), SinkError> {
        let (body, _) = self.avatar.pose(r);
        if !matches!(r.status, TrackStatus::Invalid(_)) {
            self.held = Some(body);
        }
        let pose = self.held.unwrap_or(BodyPose {
            hips: Vec3::ZERO,
            world: [Quat::IDENTITY; NUM_BONES],
            local: [Quat::IDENTITY; NUM_BONES],
        });
        self.frames += 1;
        self.write_frame(&pose)
            .map_err(|error| SinkError { sink: "BVH", error })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn depth_first_order_visits_each_bone_once_after_its_parent() {
        let mut seen = [false; NUM_BONES];
        for (k, b) in DFS.iter().enumerate() {
            assert!(!seen[b.index()], "{b:?} twice");
            seen[b.index()] = true;
            if k > 0 {
                assert!(seen[b.parent().index()], "{b:?} before its parent");
            }
        }
        assert_eq!(
            DFS[..5],
            [Bone::Hips, Bone::Spine, Bone::Chest, Bone::Neck, Bone::Head]
        );
    }

    #[test]
    fn the_header_has_one_length_whatever_its_numbers() {
        let mut a = Vec::new();
        write_header(&mut a, &rest_offsets(&Proportions::mean3d()), 0, 0.04).unwrap();
        let mut tall = Proportions::mean3d();
        tall.thigh = 0.61;
        tall.torso = 0.7;
        let mut b = Vec::new();
        write_header(&mut b, &rest_offsets(&tall), 123_456_789, 1.0 / 30.0).unwrap();
        assert_eq!(a.len(), b.len());
        let text = String::from_utf8(b).unwrap();
        assert_eq!(text.matches('{').count(), text.matches('}').count());
        assert_eq!(text.matches("JOINT").count(), NUM_BONES - 1);
        assert_eq!(text.matches("End Site").count(), 5);
        assert!(text.contains("Frames:    123456789\n"), "{text}");
    }

    #[test]
    fn one_frame_per_record_and_invalid_records_hold_the_last_valid_pose() {
        use crate::hal::InvalidReason;
        let dir = std::env::temp_dir().join(format!("egopose-bvh-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("walk.bvh");
        let mut sink = BvhSink::new(&path, 33_333_333).unwrap();
        let mut j = crate::skeleton::MEAN3D_CAM;
        let rec = |seq, status, j| PoseRecord {
            seq,
            t_ns: 33_333_333 * seq as i64,
            status,
            joints_world: j,
            confidence: [0.9; 15],
            visibility: [1.0; 15],
            camera: None,
        };
        let gap = TrackStatus::Invalid(InvalidReason::SequenceGap);
        sink.send(&rec(0, gap, [[0.0; 3]; 15])).unwrap();
        sink.send(&rec(1, TrackStatus::Tracked, j)).unwrap();
        j[3][0] += 0.2; // the right wrist moves, but the record is invalid
        sink.send(&rec(2, gap, j)).unwrap();
        sink.send(&rec(3, TrackStatus::Coasting, j)).unwrap();
        assert_eq!(sink.frames(), 4);
        sink.finish().unwrap();
        let text = std::fs::read_to_string(&path).unwrap();
        std::fs::remove_dir_all(&dir).ok();
        let motion: Vec<&str> = text.split("MOTION\n").nth(1).unwrap().lines().collect();
        assert_eq!(motion[0].split_whitespace().last(), Some("4"));
        assert_eq!(motion[1], "Frame Time: 0.033333333");
        let frames = &motion[2..];
        assert_eq!(frames.len(), 4);
        for f in frames {
            assert_eq!(f.split_whitespace().count(), 3 + 3 * NUM_BONES, "{f}");
        }
        // Before any valid record: the rest pose at the origin (every value 0).
        assert!(
            frames[0]
                .split_whitespace()
                .all(|v| v.parse::<f32>().unwrap() == 0.0)
        );
        assert_eq!(frames[2], frames[1], "the invalid record holds the pose");
        assert_ne!(frames[3], frames[1], "the next valid record moves on");
    }

    #[test]
    fn axes_and_euler_angles_compose_back_to_the_rotation() {
        let q = Quat::from_euler(EulerRot::XYZ, 0.3, -0.7, 1.1);
        // C q C⁻¹ rotates C v as q rotates v.
        let v = Vec3::new(0.2, -0.5, 0.9);
        let (a, b) = (to_bvh(q * v), quat_to_bvh(q) * to_bvh(v));
        assert!((a - b).length() < 1e-6, "{a} {b}");
        // Zrotation Xrotation Yrotation is the matrix Rz · Rx · Ry.
        let [z, x, y] = zxy_degrees(q);
        let r = Quat::from_rotation_z(z.to_radians())
            * Quat::from_rotation_x(x.to_radians())
            * Quat::from_rotation_y(y.to_radians());
        assert!(r.dot(q).abs() > 1.0 - 1e-6, "{r} {q}");
    }
}
