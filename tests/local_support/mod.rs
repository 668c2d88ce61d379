//! Helpers shared by the local model's tests: `.npy` test data and synthetic frames.
#![allow(dead_code)] // each test binary uses a subset

use std::path::{Path, PathBuf};

/// A frame 0 at time 0 of this geometry (which must be consistent).
pub fn frame(
    w: u32,
    h: u32,
    stride: u32,
    format: egopose::hal::PixelFormat,
    data: &[u8],
) -> egopose::hal::Frame<'_> {
    egopose::hal::Frame::new_checked(0, 0, w, h, stride, format, data)
        .expect("a consistent test frame")
}

/// `tests/data/local/<name>`.
pub fn data(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data/local")
        .join(name)
}

/// A `.npy` array (the tools' reader, any dtype and shape).
#[cfg(feature = "tools")]
pub use egopose::tools::npy::Npy;

/// Reads a `.npy` file of the test data, any dtype and shape.
#[cfg(feature = "tools")]
pub fn npy(path: &Path) -> Npy {
    egopose::tools::npy::read_any(path).unwrap_or_else(|e| panic!("{e}"))
}

/// A deterministic pseudo-random generator (64-bit LCG) for test inputs.
pub struct Lcg(pub u64);

impl Lcg {
    pub fn next_f32(&mut self) -> f32 {
        self.0 = self
            .0
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (self.0 >> 40) as f32 / (1u64 << 24) as f32
    }
    pub fn byte(&mut self) -> u8 {
        (self.next_f32() * 256.0) as u8
    }
}

/// A YUYV copy of a GREY8 image (`w` even): Y from `grey`, U and V from `chroma`.
pub fn to_yuyv(grey: &[u8], w: usize, h: usize, stride: usize, chroma: &mut Lcg) -> Vec<u8> {
    let mut out = vec![0u8; stride * h];
    for r in 0..h {
        for c in 0..w {
            out[r * stride + 2 * c] = grey[r * w + c];
            out[r * stride + 2 * c + 1] = chroma.byte();
        }
    }
    out
}
