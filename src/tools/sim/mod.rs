//! The simulator (std): what the head-mounted fisheye sees of its wearer, rendered from real
//! motion capture, with the ground truth the local model trains on.
//!
//! - [`scene`]: the per-clip variation: the subject's body volumes and shades, the room, the
//!   lights, the sensor and a small camera-mount perturbation, all sampled from a seed.
//! - [`render`]: the ray-casting renderer through the calibrated OCam model, at the local
//!   model's input geometry (the image circle's bounding square scaled to `S x S`), with the
//!   labels (2D joints in crop pixels, visibility, depth).
//! - [`module`]: what a real camera module adds to the basic sensor (auto-exposure with
//!   gain-dependent noise, motion blur, rolling shutter, blur towards the edge of the circle).
//! - [`dataset`]: the training-set writer (one shard of `.npy` files per clip, resumable), and
//!   [`mix`], the new bodies it can make by taking limbs from other clips' frames.
//! - Sensors: the continuous camera trajectory every stream is sampled from ([`trajectory`]),
//!   the head-mounted IMU ([`imu`]), the monocular visual odometry ([`vo`]) and the
//!   convenience that runs them over a clip ([`sensors`]). Frames, IMU, VO and ground truth of
//!   a recording all come from that one trajectory. `egopose sim` writes them to a recording.
//!
//! # Determinism
//!
//! Every random number comes from a ChaCha8 generator keyed by `(seed, clip id, index,
//! stream)` ([`rng`]): the clip's scene from index 0 of its own streams, a frame's sensor noise
//! from the frame's index (one ChaCha stream per image row). Nothing depends on the order in
//! which frames are rendered or on how many threads render them, so the same seed gives
//! bit-identical frames and any frame can be rendered alone. ChaCha8 is specified bit for bit
//! (rand_chacha), so this holds across platforms and crate versions; the float arithmetic is
//! plain IEEE f32 without fused operations chosen at run time, so it holds across runs.
//!
//! The sensor streams are seeded by `(seed, stream)` through [`sensors::stream_rng`] (ChaCha8
//! with one cipher stream per sensor), so the IMU and VO draws of a seed do not depend on the
//! renderer's.
//!
//! A clip id is the 64-bit FNV-1a hash of the clip's file name ([`clip_id`]): stable when the
//! clip list changes order or the files move to another directory.

pub mod dataset;
pub mod detector;
pub mod imu;
pub mod mesh;
pub mod mix;
pub mod module;
pub mod occluder;
pub mod render;
pub mod scene;
pub mod sensors;
pub mod trajectory;
pub mod vo;

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// What a random stream is used for; the tag is part of the ChaCha key so that streams never
/// overlap.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(u64)]
pub enum Stream {
    /// The subject's body and clothing.
    Subject = 1,
    /// The room: walls, floor, objects, lights.
    Room = 2,
    /// The sensor's settings (exposure, noise level, vignetting, gamma) and the mount.
    Sensor = 3,
    /// Per-frame pixel noise (one ChaCha stream per image row).
    PixelNoise = 4,
    /// Per-frame limb mixing of the training set ([`mix`]).
    Mix = 5,
    /// Per-frame desks in front of the wearer ([`occluder`]).
    Occluder = 6,
    /// The camera module's settings ([`module`]): exposure control, shutter, edge blur.
    Module = 7,
}

/// The 32-byte ChaCha key of `(seed, clip_id, index, stream)`: the four numbers little-endian.
/// ChaCha is a pseudo-random function of its key, so structured keys give independent streams.
pub fn key(seed: u64, clip_id: u64, index: u64, stream: Stream) -> [u8; 32] {
    let mut k = [0u8; 32];
    k[0..8].copy_from_slice(&seed.to_le_bytes());
    k[8..16].copy_from_slice(&clip_id.to_le_bytes());
    k[16..24].copy_from_slice(&index.to_le_bytes());
    k[24..32].copy_from_slice(&(stream as u64).to_le_bytes());
    k
}

/// The generator for `(seed, clip_id, index, stream)` (see the module doc).
pub fn rng(seed: u64, clip_id: u64, index: u64, stream: Stream) -> ChaCha8Rng {
    ChaCha8Rng::from_seed(key(seed, clip_id, index, stream))
}

/// The clip id of a clip: 64-bit FNV-1a of the file name without its directories (the whole
/// string when it has no `/` or `\`).
pub fn clip_id(name: &str) -> u64 {
    let base = name.rsplit(['/', '\\']).next().unwrap_or(name);
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in base.bytes() {
        h ^= b as u64;
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    h
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::Rng;

    #[test]
    fn streams_are_independent_and_reproducible() {
        let a = rng(1, 2, 3, Stream::Subject).next_u64();
        assert_eq!(a, rng(1, 2, 3, Stream::Subject).next_u64());
        assert_ne!(a, rng(1, 2, 3, Stream::Room).next_u64());
        assert_ne!(a, rng(2, 2, 3, Stream::Subject).next_u64());
        assert_ne!(a, rng(1, 3, 3, Stream::Subject).next_u64());
        assert_ne!(a, rng(1, 2, 4, Stream::Subject).next_u64());
    }

    #[test]
    fn clip_id_ignores_directories() {
        // FNV-1a reference value of the empty string and of "a".
        assert_eq!(clip_id(""), 0xcbf2_9ce4_8422_2325);
        assert_eq!(clip_id("a"), 0xaf63_dc4c_8601_ec8c);
        assert_eq!(clip_id("x/y/walk.bvh"), clip_id("walk.bvh"));
        assert_eq!(clip_id("x\\walk.bvh"), clip_id("walk.bvh"));
        assert_ne!(clip_id("walk.bvh"), clip_id("run.bvh"));
    }
}
