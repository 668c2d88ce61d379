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
    header_of_dims(dtype, shape.iter().map(|d| d.to_string()).collect())
}

/// The header with the shape's dimensions as written (`dims`, outermost first).
fn header_of_dims(dtype: Dtype, dims: Vec<String>) -> Vec<u8> {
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
    let (dtype, shape, start) = parse_header(b, want, tail)?;
    let data = b[start..].to_vec();
    if data.len() != bytes_of(dtype, &shape)? {
        return Err("data length does not match the shape".into());
    }
    Ok(Npy { shape, dtype, data })
}

/// Bytes of an array of `dtype` and `shape`.
fn bytes_of(dtype: Dtype, shape: &[usize]) -> Result<usize, String> {
    shape
        .iter()
        .try_fold(dtype.size(), |a, d| a.checked_mul(*d))
        .ok_or_else(|| "shape overflows".to_string())
}

/// The header at the start of `b`: dtype, shape and where the data starts.
fn parse_header(
    b: &[u8],
    want: Option<Dtype>,
    tail: Option<&[usize]>,
) -> Result<(Dtype, Vec<usize>, usize), String> {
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
    Ok((dtype, shape, start + len))
}

/// A `<f4` file of shape `[N, tail...]` read one row (`tail`'s elements) at a time, without
/// loading the rest: for files of many large rows (`egopose replay --heatmaps`).
pub struct F32Rows {
    file: std::fs::File,
    name: String,
    start: u64,
    row_len: usize,
    rows: usize,
    buf: Vec<u8>,
}

impl F32Rows {
    /// Opens `path`, checking the dtype, the trailing shape and the file's length.
    pub fn open(path: &Path, tail: &[usize]) -> Result<F32Rows, NpyError> {
        use std::io::Read as _;
        let name = path.display().to_string();
        let err = |m: String| NpyError::new(&name, format!("not a usable .npy file: {m}"));
        let mut file = std::fs::File::open(path)
            .map_err(|e| NpyError::new(&name, format!("cannot read: {e}")))?;
        // The header is at most a few hundred bytes (version 1: under 64 KiB by its u16).
        let mut head = Vec::new();
        (&mut file)
            .take(1 << 16)
            .read_to_end(&mut head)
            .map_err(|e| NpyError::new(&name, format!("cannot read: {e}")))?;
        let (_, shape, start) = parse_header(&head, Some(Dtype::F32), Some(tail)).map_err(err)?;
        let len = file
            .metadata()
            .map_err(|e| NpyError::new(&name, format!("cannot read: {e}")))?
            .len();
        let want = bytes_of(Dtype::F32, &shape).map_err(err)? as u64;
        if len != start as u64 + want {
            return Err(err(format!(
                "{len} bytes; a header of {start} and shape {shape:?} need {}",
                start as u64 + want
            )));
        }
        let row_len = tail.iter().product();
        Ok(F32Rows {
            file,
            name,
            start: start as u64,
            row_len,
            rows: shape[0],
            buf: vec![0; row_len * 4],
        })
    }

    /// Rows in the file (`N`).
    pub fn rows(&self) -> usize {
        self.rows
    }

    /// Reads row `i` into `out` (`tail`'s element count).
    pub fn read_row(&mut self, i: usize, out: &mut [f32]) -> Result<(), NpyError> {
        use std::io::{Read as _, Seek as _, SeekFrom};
        if i >= self.rows || out.len() != self.row_len {
            return Err(NpyError::new(
                &self.name,
                format!(
                    "row {i} of {} ({} values) asked for {}",
                    self.rows,
                    self.row_len,
                    out.len()
                ),
            ));
        }
        let at = self.start + (i * self.row_len * 4) as u64;
        self.file
            .seek(SeekFrom::Start(at))
            .and_then(|_| self.file.read_exact(&mut self.buf))
            .map_err(|e| NpyError::new(&self.name, format!("cannot read row {i}: {e}")))?;
        for (o, c) in out.iter_mut().zip(self.buf.chunks_exact(4)) {
            *o = f32::from_le_bytes([c[0], c[1], c[2], c[3]]);
        }
        Ok(())
    }
}

/// A `<f4` file of shape `[N, tail...]` written a row at a time, `N` counted as rows come and
/// put in the header by [`F32RowWriter::finish`] (the header leaves room for any `N`).
pub struct F32RowWriter {
    w: std::io::BufWriter<std::fs::File>,
    name: String,
    tail: Vec<usize>,
    rows: usize,
    /// One row's bytes, reused.
    buf: Vec<u8>,
}

/// The header of [`F32RowWriter`]: `N` right-aligned in 20 characters, so that every `N` gives
/// a header of the same length (numpy and [`parse`] read the spaces as nothing).
fn padded_header(tail: &[usize], n: usize) -> Vec<u8> {
    let mut dims = vec![format!("{n:>20}")];
    dims.extend(tail.iter().map(|d| d.to_string()));
    header_of_dims(Dtype::F32, dims)
}

impl F32RowWriter {
    /// Creates `path` for rows of shape `tail`.
    pub fn create(path: &Path, tail: &[usize]) -> Result<F32RowWriter, NpyError> {
        let name = path.display().to_string();
        let f = std::fs::File::create(path)
            .map_err(|e| NpyError::new(&name, format!("cannot create: {e}")))?;
        let mut w = std::io::BufWriter::new(f);
        w.write_all(&padded_header(tail, 0))
            .map_err(|e| NpyError::new(&name, format!("cannot write: {e}")))?;
        Ok(F32RowWriter {
            w,
            name,
            tail: tail.to_vec(),
            rows: 0,
            buf: Vec::new(),
        })
    }

    /// Appends one row (`tail`'s element count).
    pub fn push(&mut self, row: &[f32]) -> Result<(), NpyError> {
        let n: usize = self.tail.iter().product();
        if row.len() != n {
            return Err(NpyError::new(
                &self.name,
                format!("a row of {} values, the file's rows have {n}", row.len()),
            ));
        }
        self.buf.clear();
        self.buf.extend(row.iter().flat_map(|x| x.to_le_bytes()));
        self.w
            .write_all(&self.buf)
            .map_err(|e| NpyError::new(&self.name, format!("cannot write: {e}")))?;
        self.rows += 1;
        Ok(())
    }

    /// Writes the row count into the header and syncs the file; gives the count.
    pub fn finish(self) -> Result<usize, NpyError> {
        use std::io::{Seek as _, SeekFrom};
        let name = self.name.clone();
        let io = |e: std::io::Error| NpyError::new(&name, format!("cannot write: {e}"));
        let mut f = self.w.into_inner().map_err(|e| io(e.into_error()))?;
        f.seek(SeekFrom::Start(0)).map_err(io)?;
        f.write_all(&padded_header(&self.tail, self.rows))
            .map_err(io)?;
        f.sync_all().map_err(io)?;
        Ok(self.rows)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rows_written_one_at_a_time_read_back_and_parse_whole() {
        let dir = std::env::temp_dir().join(format!("egopose_npy_rows_{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("r.npy");
        let mut w = F32RowWriter::create(&p, &[2, 3]).unwrap();
        for k in 0..5 {
            let row: Vec<f32> = (0..6).map(|i| (k * 10 + i) as f32).collect();
            w.push(&row).unwrap();
        }
        assert!(w.push(&[1.0]).is_err(), "a row of the wrong length");
        assert_eq!(w.finish().unwrap(), 5);
        let whole = read(&p, Dtype::F32, &[2, 3]).unwrap();
        assert_eq!(whole.shape, vec![5, 2, 3]);
        assert_eq!(whole.f32s()[6 * 3 + 4], 34.0);
        let mut r = F32Rows::open(&p, &[2, 3]).unwrap();
        assert_eq!(r.rows(), 5);
        let mut out = [0.0f32; 6];
        r.read_row(4, &mut out).unwrap();
        assert_eq!(out, [40.0, 41.0, 42.0, 43.0, 44.0, 45.0]);
        assert!(r.read_row(5, &mut out).is_err());
        // Same header length for any N, a multiple of 64 (numpy's rule).
        assert_eq!(
            padded_header(&[2, 3], 0).len(),
            padded_header(&[2, 3], usize::MAX).len()
        );
        assert_eq!(padded_header(&[2, 3], 7).len() % 64, 0);
        std::fs::remove_dir_all(&dir).unwrap();
    }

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
