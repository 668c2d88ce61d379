//! The VMC protocol (Virtual Motion Capture, V2.5: OSC 1.0 over UDP) for one avatar frame,
//! encoded into fixed buffers: no heap, no_std.
//!
//! One frame is [`DATAGRAMS`] OSC bundles, each under [`MAX_DATAGRAM`] bytes (one UDP
//! datagram each, under a 1,500-byte MTU):
//! 1. `/VMC/Ext/Root/Pos` `"root"` and seven floats (the avatar's root: the world origin,
//!    identity), then the first [`FIRST_BUNDLE_BONES`] bones;
//! 2. the other bones, then `/VMC/Ext/T` (the record's time, s, float) and `/VMC/Ext/OK`
//!    `(int) loaded = 1, (int) calibration state = 3 (calibrated), (int) calibration mode =
//!    0 (normal), (int) tracking = 1 (tracked or coasting) or 0 (invalid)`: the frame's last
//!    messages, so a receiver that takes them as the end of a frame has every bone by then.
//!    Receivers that know only V2.0's single `loaded` argument ignore the rest (the reference
//!    receiver, EVMC4U, ignores extra arguments).
//!
//! `/VMC/Ext/Bone/Pos` `(string) name (float) p.x p.y p.z q.x q.y q.z q.w` for every bone of
//! the rig ([`super::Bone`], Unity's `HumanBodyBones` names): the position is the bone's rest
//! offset from its parent (the hips': their world position), the rotation its local rotation.
//! Everything is float32 (`f`, never `d`: receivers ignore doubles), big-endian as OSC says.
//!
//! **Axes.** VMC is Unity's frame: left-handed, +y up, +z forward, +x right. egopose's world
//! and the avatar frame are right-handed with +z up; Unity's (x, y, z) is egopose's (x, z, y)
//! (a swap of y and z, a mirror), so a position `(x, y, z)` is sent as `(x, z, y)` and a
//! rotation `(x, y, z, w)` as `(-x, -z, -y, w)` ([`to_unity_position`], [`to_unity_rotation`]).
//! The avatar's rest frame (+x right, +y forward, +z up) becomes Unity's humanoid T-pose
//! frame (+x right, +z forward, +y up).
//!
//! OSC is encoded by hand: the crate for it, `rosc`, builds each message and packet in a `Vec`
//! (heap per frame) and needs std; the subset VMC uses (strings, int32, float32, bundles) is
//! a page of code here.

use glam::{Quat, Vec3};

use super::{BodyPose, Bone, NUM_BONES};

/// Bundles per frame.
pub const DATAGRAMS: usize = 2;
/// Largest bundle, bytes (the budget; a frame's bundles measure 996 and 628).
pub const MAX_DATAGRAM: usize = 1400;
/// Bones in the first bundle (the rest go in the second).
pub const FIRST_BUNDLE_BONES: usize = 12;
/// VMC's default port.
pub const DEFAULT_PORT: u16 = 39539;

/// One frame's bundles and their lengths.
#[derive(Clone, Debug)]
pub struct Frame {
    bufs: [[u8; MAX_DATAGRAM]; DATAGRAMS],
    lens: [usize; DATAGRAMS],
}

impl Default for Frame {
    fn default() -> Self {
        Frame {
            bufs: [[0; MAX_DATAGRAM]; DATAGRAMS],
            lens: [0; DATAGRAMS],
        }
    }
}

impl Frame {
    /// The bundles of the last [`Frame::encode`], in sending order.
    pub fn datagrams(&self) -> impl Iterator<Item = &[u8]> {
        self.bufs.iter().zip(self.lens).map(|(b, n)| &b[..n])
    }

    /// Encodes `pose` through the rig's rest `offsets` ([`super::rest_offsets`]) at `time_s`,
    /// with tracking status `tracking`.
    pub fn encode(
        &mut self,
        pose: &BodyPose,
        offsets: &[Vec3; NUM_BONES],
        time_s: f32,
        tracking: bool,
    ) {
        let bone = |w: &mut Writer<'_>, b: Bone| {
            let i = b.index();
            let p = if b == Bone::Hips {
                pose.hips
            } else {
                offsets[i]
            };
            w.message("/VMC/Ext/Bone/Pos", |m| {
                m.string(b.name());
                m.pose(p, pose.local[i]);
            });
        };
        let [first, second] = &mut self.bufs;
        let mut w = Writer::bundle(first);
        w.message("/VMC/Ext/Root/Pos", |m| {
            m.string("root");
            m.pose(Vec3::ZERO, Quat::IDENTITY);
        });
        for b in &Bone::ALL[..FIRST_BUNDLE_BONES] {
            bone(&mut w, *b);
        }
        self.lens[0] = w.len;
        let mut w = Writer::bundle(second);
        for b in &Bone::ALL[FIRST_BUNDLE_BONES..] {
            bone(&mut w, *b);
        }
        w.message("/VMC/Ext/T", |m| m.float(time_s));
        w.message("/VMC/Ext/OK", |m| {
            m.int(1);
            m.int(3);
            m.int(0);
            m.int(i32::from(tracking));
        });
        self.lens[1] = w.len;
    }
}

/// egopose's (and the avatar frame's) position in Unity's axes (module doc).
pub fn to_unity_position(p: Vec3) -> [f32; 3] {
    [p.x, p.z, p.y]
}

/// egopose's rotation in Unity's axes (module doc).
pub fn to_unity_rotation(q: Quat) -> [f32; 4] {
    [-q.x, -q.z, -q.y, q.w]
}

/// Appends OSC to a fixed buffer. The buffer's size is a proven bound (the test encodes the
/// longest frame), so running out is a programming error: it panics in debug builds and
/// truncates in release.
struct Writer<'a> {
    buf: &'a mut [u8],
    len: usize,
}

/// One message's arguments, with their type tags.
struct Message {
    tags: [u8; 12],
    n_tags: usize,
    args: [u8; 64],
    n_args: usize,
}

impl<'a> Writer<'a> {
    /// A bundle header (`#bundle`, time tag 1 = "immediately").
    fn bundle(buf: &'a mut [u8]) -> Self {
        let mut w = Writer { buf, len: 0 };
        w.bytes(b"#bundle\0");
        w.bytes(&1u64.to_be_bytes());
        w
    }

    fn bytes(&mut self, b: &[u8]) {
        debug_assert!(self.len + b.len() <= self.buf.len(), "OSC buffer too small");
        let n = b.len().min(self.buf.len() - self.len);
        self.buf[self.len..self.len + n].copy_from_slice(&b[..n]);
        self.len += n;
    }

    /// An OSC string: the bytes, a NUL, zeros up to a multiple of 4.
    fn padded(&mut self, s: &[u8]) {
        self.bytes(s);
        let pad = 4 - s.len() % 4;
        self.bytes(&[0; 4][..pad]);
    }

    /// One bundle element: its size, then the message `address` with the arguments `f` adds.
    fn message(&mut self, address: &str, f: impl FnOnce(&mut Message)) {
        let mut m = Message {
            tags: [0; 12],
            n_tags: 1,
            args: [0; 64],
            n_args: 0,
        };
        m.tags[0] = b',';
        f(&mut m);
        let (tags, n_tags, args, n_args) = (m.tags, m.n_tags, m.args, m.n_args);
        let padded = |n: usize| n + 4 - n % 4;
        let size = padded(address.len()) + padded(n_tags) + n_args;
        self.bytes(&(size as i32).to_be_bytes());
        self.padded(address.as_bytes());
        self.padded(&tags[..n_tags]);
        self.bytes(&args[..n_args]);
    }
}

impl Message {
    fn arg(&mut self, tag: u8, b: &[u8]) {
        self.tags[self.n_tags] = tag;
        self.n_tags += 1;
        self.args[self.n_args..self.n_args + b.len()].copy_from_slice(b);
        self.n_args += b.len();
    }

    /// A string argument: the bytes, a NUL, zeros up to a multiple of 4.
    fn string(&mut self, s: &str) {
        self.arg(b's', s.as_bytes());
        let pad = 4 - s.len() % 4;
        self.args[self.n_args..self.n_args + pad].fill(0);
        self.n_args += pad;
    }

    fn float(&mut self, v: f32) {
        self.arg(b'f', &v.to_be_bytes());
    }

    fn int(&mut self, v: i32) {
        self.arg(b'i', &v.to_be_bytes());
    }

    /// A position and a rotation in Unity's axes: seven floats.
    fn pose(&mut self, p: Vec3, q: Quat) {
        for v in to_unity_position(p) {
            self.float(v);
        }
        for v in to_unity_rotation(q) {
            self.float(v);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::avatar::{Proportions, rest_offsets};
    use crate::skeleton::MEAN3D_CAM;
    use glam::Mat3;

    /// Reads an OSC string at `at`: the text and the offset after its padding.
    fn read_str(b: &[u8], at: usize) -> (&str, usize) {
        let end = at + b[at..].iter().position(|c| *c == 0).unwrap();
        (
            core::str::from_utf8(&b[at..end]).unwrap(),
            at + (end - at) / 4 * 4 + 4,
        )
    }

    /// The messages of a bundle: address, type tags, argument bytes.
    fn parse(bundle: &[u8]) -> std::vec::Vec<(std::string::String, std::string::String, &[u8])> {
        assert_eq!(&bundle[..8], b"#bundle\0");
        assert_eq!(&bundle[8..16], &1u64.to_be_bytes());
        let mut at = 16;
        let mut out = std::vec::Vec::new();
        while at < bundle.len() {
            let size = i32::from_be_bytes(bundle[at..at + 4].try_into().unwrap()) as usize;
            let msg = &bundle[at + 4..at + 4 + size];
            assert_eq!(size % 4, 0);
            let (addr, k) = read_str(msg, 0);
            let (tags, k) = read_str(msg, k);
            out.push((addr.into(), tags.into(), &msg[k..]));
            at += 4 + size;
        }
        assert_eq!(at, bundle.len());
        out
    }

    #[test]
    fn a_frame_is_two_bundles_of_every_bone_then_time_and_status() {
        let props = Proportions::mean3d();
        let pose = BodyPose::from_joints(&MEAN3D_CAM, None);
        let mut f = Frame::default();
        f.encode(&pose, &rest_offsets(&props), 12.5, true);
        let d: std::vec::Vec<&[u8]> = f.datagrams().collect();
        assert_eq!(d.len(), 2);
        assert_eq!((d[0].len(), d[1].len()), (996, 628));
        let msgs: std::vec::Vec<_> = d.iter().flat_map(|b| parse(b)).collect();
        assert_eq!(msgs.len(), 1 + NUM_BONES + 2);
        assert_eq!(msgs[0].0, "/VMC/Ext/Root/Pos");
        let bones: std::vec::Vec<_> = msgs.iter().filter(|m| m.0 == "/VMC/Ext/Bone/Pos").collect();
        assert_eq!(bones.len(), NUM_BONES);
        for (m, b) in bones.iter().zip(Bone::ALL) {
            assert_eq!(m.1, ",sfffffff");
            let (name, k) = read_str(m.2, 0);
            assert_eq!(name, b.name());
            let f: std::vec::Vec<f32> = m.2[k..]
                .chunks(4)
                .map(|c| f32::from_be_bytes(c.try_into().unwrap()))
                .collect();
            assert_eq!(f.len(), 7);
            let q = Quat::from_xyzw(f[3], f[4], f[5], f[6]);
            assert!((q.length() - 1.0).abs() < 1e-5);
        }
        let (t, ok) = (&msgs[msgs.len() - 2], &msgs[msgs.len() - 1]);
        assert_eq!((t.0.as_str(), t.1.as_str()), ("/VMC/Ext/T", ",f"));
        assert_eq!(f32::from_be_bytes(t.2.try_into().unwrap()), 12.5);
        assert_eq!((ok.0.as_str(), ok.1.as_str()), ("/VMC/Ext/OK", ",iiii"));
        assert_eq!(ok.2, [0, 0, 0, 1, 0, 0, 0, 3, 0, 0, 0, 0, 0, 0, 0, 1]);
        f.encode(&pose, &rest_offsets(&props), 12.5, false);
        assert_eq!(&f.datagrams().nth(1).unwrap()[624..], [0, 0, 0, 0]);
    }

    #[test]
    fn unity_axes_are_the_mirror_that_swaps_y_and_z() {
        let m = Mat3::from_cols(Vec3::X, Vec3::Z, Vec3::Y);
        for (axis, angle) in [
            (Vec3::X, 0.3),
            (Vec3::new(0.2, -0.5, 0.8), 1.9),
            (Vec3::Z, -2.2),
        ] {
            let q = Quat::from_axis_angle(axis.normalize(), angle);
            let u = to_unity_rotation(q);
            let got = Mat3::from_quat(Quat::from_array(u));
            let want = m * Mat3::from_quat(q) * m;
            assert!(got.abs_diff_eq(want, 1e-6), "{got:?} vs {want:?}");
            let v = Vec3::new(0.1, 0.7, -0.3);
            let pu = Vec3::from(to_unity_position(q * v));
            assert!(pu.abs_diff_eq(got * Vec3::from(to_unity_position(v)), 1e-6));
        }
    }
}
