//! NumPy `.npy` arrays (C order, little-endian `f32` or `u8`): the training sets' and the
//! golden files' format, read by numpy and the training recipes.
//!
//! The writer emits NPY v1.0 with the header padded so the data starts at a multiple of 64
//! bytes (the format's alignment). The reader takes v1, v2 and v3 headers and checks the dtype
//! and the trailing dimensions it is asked for; every error names the file and the problem.

use std::io::Write;

// The writer's buffered file is synced (`sync_all`) before it returns: training sets are long
// jobs, and a crash must not leave a file that looks whole.
use std::path::Path;

/// A `.npy` file that could not be used.
pub type NpyError = super::FileError;

/// The element types this module reads and writes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Dtype {
    /// `<f4`.
    F32,
    /// `|u1`.
    U8,
    /// `<i4`.
    I32,
}

impl Dtype {
    /// The NumPy `descr`.
    pub const fn descr(self) -> &'static str {
        match self {
            Dtype::F32 => "<f4",
            Dtype::U8 => "|u1",
            Dtype::I32 => "<i4",
        }
    }

    /// Bytes per element.
    pub const fn size(self) -> usize {
        match self {
            Dtype::F32 | Dtype::I32 => 4,
            Dtype::U8 => 1,
        }
    }
}

/// An array as read: its shape and its raw little-endian data.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Npy {
    /// The shape, outermost first.
    pub shape: Vec<usize>,
    /// The element type.
    pub dtype: Dtype,
    /// The data, `shape.product() * size` bytes.
    pub data: Vec<u8>,
}

impl Npy {
    /// The data as `f32`s (a `<f4` array).
    pub fn f32s(&self) -> Vec<f32> {
        debug_assert_eq!(self.dtype, Dtype::F32);
        self.data
            .chunks_exact(4)
            .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .collect()
    }
}

/// The NPY v1.0 header of a C-order array of `dtype` and `shape`, padded to 64 bytes.
pub fn header(dtype: Dtype, shape: &[usize]) -> Vec<u8> {
    let dims: Vec<String> = shape.iter().map(|d| d.to_string()).collect();
    let tuple = match dims.len() {
        1 => format!("({},)", dims[0]),
        _ => format!("({})", dims.join(", ")),
    };
    let dict = format!(
        "{{'descr': '{}', 'fortran_order': False, 'shape': {tuple}, }}",
        dtype.descr()
    );
    let unpadded = 10 + dict.len() + 1;
    let pad = (64 - unpadded % 64) % 64;
    let mut h = Vec::with_capacity(unpadded + pad);
    h.extend_from_slice(b"\x93NUMPY\x01\x00");
    h.extend_from_slice(&((dict.len() + pad + 1) as u16).to_le_bytes());
    h.extend_from_slice(dict.as_bytes());
    h.extend(std::iter::repeat_n(b' ', pad));
    h.push(b'\n');
    h
}

/// Writes the little-endian bytes `data` (C order) as an array of `dtype` and `shape`, and
/// syncs the file to disk.
pub fn write(path: &Path, dtype: Dtype, shape: &[usize], data: &[u8]) -> Result<(), NpyError> {
    let err = |message: String| NpyError::new(path.display().to_string(), message);
    if data.len() != shape.iter().product::<usize>() * dtype.size() {
        return Err(err(format!(
            "{} bytes do not fill shape {shape:?} of {}",
            data.len(),
            dtype.descr()
        )));
    }
    let f = std::fs::File::create(path).map_err(|e| err(format!("cannot create: {e}")))?;
    let mut w = std::io::BufWriter::new(f);
    let io = |e: std::io::Error| err(format!("cannot write: {e}"));
    w.write_all(&header(dtype, shape)).map_err(io)?;
    w.write_all(data).map_err(io)?;
    w.into_inner()
        .map_err(|e| io(e.into_error()))?
        .sync_all()
        .map_err(io)
}

/// Writes `data` (C order) as a `<f4` array of `shape`.
pub fn write_f32(path: &Path, data: &[f32], shape: &[usize]) -> Result<(), NpyError> {
    let bytes: Vec<u8> = data.iter().flat_map(|x| x.to_le_bytes()).collect();
    write(path, Dtype::F32, shape, &bytes)
}

/// Reads a C-order array of `dtype` whose shape is `[N, tail...]`.
pub fn read(path: &Path, dtype: Dtype, tail: &[usize]) -> Result<Npy, NpyError> {
    let name = path.display().to_string();
    let b = std::fs::read(path).map_err(|e| NpyError::new(&name, format!("cannot read: {e}")))?;
    parse(&b, dtype, tail)
        .map_err(|message| NpyError::new(name, format!("not a usable .npy file: {message}")))
}

/// Reads a C-order array of any [`Dtype`] and shape.
pub fn read_any(path: &Path) -> Result<Npy, NpyError> {
    let name = path.display().to_string();
    let b = std::fs::read(path).map_err(|e| NpyError::new(&name, format!("cannot read: {e}")))?;
    parse_as(&b, None, None)
        .map_err(|message| NpyError::new(name, format!("not a usable .npy file: {message}")))
}

/// Parses the bytes of a `.npy` file (see [`read`]).
pub fn parse(b: &[u8], dtype: Dtype, tail: &[usize]) -> Result<Npy, String> {
    parse_as(b, Some(dtype), Some(tail))
}

/// Parses, checking the dtype and the trailing shape where given.
fn parse_as(b: &[u8], want: Option<Dtype>, tail: Option<&[usize]>) -> Result<Npy, String> {
    if b.len() < 10 || &b[..6] != b"\x93NUMPY" {
        return Err("no NUMPY magic".into());
    }
    let (len, start): (usize, usize) = match b[6] {
        1 => (u16::from_le_bytes([b[8], b[9]]) as usize, 10),
        2 | 3 if b.len() >= 12 => (u32::from_le_bytes([b[8], b[9], b[10], b[11]]) as usize, 12),
        v => return Err(format!("version {v}")),
    };
    let header = b
        .get(start..start.saturating_add(len))
        .and_then(|h| std::str::from_utf8(h).ok())
        .ok_or("truncated header")?;
    let value = |key: &str| -> Result<&str, String> {
        let i = header
            .find(key)
            .ok_or_else(|| format!("no {key} in the header"))?;
        Ok(header[i + key.len()..].trim_start_matches([':', ' ', '\'']))
    };
    if !value("'fortran_order'")?.starts_with("False") {
        return Err("Fortran order".into());
    }
    let d = value("'descr'")?;
    let d = &d[..d.find('\'').ok_or("descr")?];
    let dtype = match want {
        Some(w) if d != w.descr() => {
            return Err(format!("dtype {d}, expected {}", w.descr()));
        }
        Some(w) => w,
        None => [Dtype::F32, Dtype::U8, Dtype::I32]
            .into_iter()
            .find(|t| t.descr() == d)
            .ok_or_else(|| format!("dtype {d} (known: <f4, |u1, <i4)"))?,
    };
    let s = value("'shape'")?;
    let s = s
        .strip_prefix('(')
        .and_then(|s| s.find(')').map(|i| &s[..i]))
        .ok_or("shape")?;
    let shape: Vec<usize> = s
        .split(',')
        .map(str::trim)
        .filter(|t| !t.is_empty())
        .map(|t| t.parse::<usize>())
        .collect::<Result<_, _>>()
        .map_err(|_| "shape")?;
    if let Some(tail) = tail
        && (shape.len() != tail.len() + 1 || shape[1..] != *tail)
    {
        return Err(format!("shape {shape:?}, expected [N, {tail:?}]"));
    }
    let data = b[start + len..].to_vec();
    let want = shape
        .iter()
        .try_fold(dtype.size(), |a, d| a.checked_mul(*d))
        .ok_or("shape overflows")?;
    if data.len() != want {
        return Err("data length does not match the shape".into());
    }
    Ok(Npy { shape, dtype, data })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn header_is_aligned_and_parsable() {
        for shape in [[0, 10, 45], [123456, 10, 45]] {
            let h = header(Dtype::F32, &shape);
            assert_eq!(h.len() % 64, 0);
            assert_eq!(&h[..8], b"\x93NUMPY\x01\x00");
            let len = u16::from_le_bytes([h[8], h[9]]) as usize;
            assert_eq!(10 + len, h.len());
            let text = std::str::from_utf8(&h[10..]).unwrap();
            assert!(text.ends_with('\n'));
            assert!(text.contains(&format!("'shape': ({}, 10, 45)", shape[0])));
        }
        assert!(
            std::str::from_utf8(&header(Dtype::U8, &[7])[10..])
                .unwrap()
                .contains("'shape': (7,)")
        );
    }

    #[test]
    fn write_read_round_trip_and_errors() {
        let dir = std::env::temp_dir().join(format!("egopose-npy-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("a.npy");
        let data: Vec<f32> = (0..24).map(|i| i as f32 * 0.5 - 3.0).collect();
        write_f32(&p, &data, &[2, 3, 4]).unwrap();
        let a = read(&p, Dtype::F32, &[3, 4]).unwrap();
        assert_eq!(a.shape, [2, 3, 4]);
        assert_eq!(a.f32s(), data);
        let e = read(&p, Dtype::F32, &[4, 3]).unwrap_err().to_string();
        assert!(e.contains("shape [2, 3, 4], expected [N, [4, 3]]"), "{e}");
        assert!(
            read(&p, Dtype::U8, &[3, 4])
                .unwrap_err()
                .to_string()
                .contains("dtype <f4")
        );
        assert!(write_f32(&p, &data, &[5, 5]).is_err());
        let mut cut = std::fs::read(&p).unwrap();
        cut.truncate(cut.len() - 1);
        let e = parse(&cut, Dtype::F32, &[3, 4]).unwrap_err();
        assert!(e.contains("data length"), "{e}");
        write(&p, Dtype::I32, &[7], &[0; 28]).unwrap();
        assert_eq!(read(&p, Dtype::I32, &[]).unwrap().shape, [7]);
        assert_eq!(
            parse(b"hello", Dtype::F32, &[]).unwrap_err(),
            "no NUMPY magic"
        );
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
