//! Helpers shared by the local model's tests: a minimal `.npy` reader and synthetic frames.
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

/// A `.npy` array: its shape and raw little-endian bytes.
pub struct Npy {
    pub shape: Vec<usize>,
    pub descr: String,
    pub bytes: Vec<u8>,
}

impl Npy {
    pub fn f32(&self) -> Vec<f32> {
        assert_eq!(self.descr, "<f4");
        self.bytes
            .chunks_exact(4)
            .map(|c| f32::from_le_bytes(c.try_into().unwrap()))
            .collect()
    }
    pub fn u8(&self) -> &[u8] {
        assert_eq!(self.descr, "|u1");
        &self.bytes
    }
}

/// Reads a version 1 or 2 `.npy` file (C order only).
pub fn npy(path: &Path) -> Npy {
    let b = std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    assert_eq!(&b[..6], b"\x93NUMPY", "{}", path.display());
    let (len, start) = match b[6] {
        1 => (u16::from_le_bytes([b[8], b[9]]) as usize, 10),
        _ => (
            u32::from_le_bytes(b[8..12].try_into().unwrap()) as usize,
            12,
        ),
    };
    let header = std::str::from_utf8(&b[start..start + len]).unwrap();
    assert!(header.contains("'fortran_order': False"), "{header}");
    let field = |key: &str| {
        let i = header.find(key).unwrap() + key.len();
        header[i..].trim_start_matches([':', ' ']).to_string()
    };
    let descr = field("'descr'");
    let descr = descr.split('\'').nth(1).unwrap().to_string();
    let shape = field("'shape'");
    let shape = &shape[1..shape.find(')').unwrap()];
    let shape: Vec<usize> = shape
        .split(',')
        .filter(|s| !s.trim().is_empty())
        .map(|s| s.trim().parse().unwrap())
        .collect();
    let bytes = b[start + len..].to_vec();
    let elem = if descr == "|u1" { 1 } else { 4 };
    assert_eq!(bytes.len(), shape.iter().product::<usize>() * elem);
    Npy {
        shape,
        descr,
        bytes,
    }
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
