//! A reader for MATLAB Level-5 MAT files (the format of MATLAB 5 to 7.2, and of
//! `scipy.io.savemat`): numeric arrays as `f64`, with their names and dimensions.
//!
//! Used for GlobalEgoMocap's `mean3D.mat` (a compressed 3 x 15 double; see `egopose mean3d`) and
//! the BROAD IMU recordings. Layout (MathWorks, "MAT-File Format", 2019):
//! - a 128-byte header: 116 bytes of text, 8 bytes of subsystem offset, a version (0x0100) and
//!   an endian indicator, `IM` for a little-endian writer and `MI` for a big-endian one. Both byte
//!   orders are read.
//! - data elements: an 8-byte tag (type `u32`, byte count `u32`) and the data, padded to a
//!   multiple of 8 bytes. In the *small element* format (upper 16 bits of the first word non-zero)
//!   type and count share the first word and up to 4 bytes of data follow in the tag itself.
//! - `miCOMPRESSED` (15) holds a zlib stream that inflates to further elements (no padding after
//!   it); `miMATRIX` (14) holds array flags (class, complex, logical), dimensions, the name, and
//!   the real (then imaginary) part. The stored data type may be narrower than the class (MATLAB
//!   writes a double array of small integers as `miUINT8`): values are converted to `f64`.
//!
//! Numeric classes (double, single, int8 to uint64, logical) become a [`MatVar`]; cell, struct,
//! object, char, sparse and function arrays are listed in [`MatFile::skipped`] by name and class
//! without failing the file. Data are column-major, as MATLAB stores them: element `(i, j)` of
//! an `r x c` array is `real[i + r * j]`.
//!
//! Errors ([`MatError`]) give the byte offset of the top-level element, the variable when its
//! name is known, and what is wrong (truncated element, bad tag, count that does not match the
//! dimensions, zlib failure). Every length is checked before it is used, so a damaged file is
//! an error, never a panic. Level-4 and v7.3 (HDF5) files are rejected with a message that says so.

use std::path::Path;

/// Size of the file header.
pub const HEADER_BYTES: usize = 128;
/// Largest inflated size accepted for one compressed element (guards against zlib bombs).
pub const MAX_INFLATED_BYTES: usize = 1 << 30;

const MI_INT8: u32 = 1;
const MI_UINT8: u32 = 2;
const MI_INT16: u32 = 3;
const MI_UINT16: u32 = 4;
const MI_INT32: u32 = 5;
const MI_UINT32: u32 = 6;
const MI_SINGLE: u32 = 7;
const MI_DOUBLE: u32 = 9;
const MI_INT64: u32 = 12;
const MI_UINT64: u32 = 13;
const MI_MATRIX: u32 = 14;
const MI_COMPRESSED: u32 = 15;

/// The numeric class of an array (MATLAB's `mxClassID`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum NumClass {
    /// `double`.
    Double,
    /// `single`.
    Single,
    /// `int8`.
    Int8,
    /// `uint8` (also `logical`, with [`MatVar::logical`] set).
    UInt8,
    /// `int16`.
    Int16,
    /// `uint16`.
    UInt16,
    /// `int32`.
    Int32,
    /// `uint32`.
    UInt32,
    /// `int64` (values beyond 2^53 lose precision in `f64`).
    Int64,
    /// `uint64` (values beyond 2^53 lose precision in `f64`).
    UInt64,
}

impl NumClass {
    fn from_id(id: u8) -> Option<Self> {
        Some(match id {
            6 => NumClass::Double,
            7 => NumClass::Single,
            8 => NumClass::Int8,
            9 => NumClass::UInt8,
            10 => NumClass::Int16,
            11 => NumClass::UInt16,
            12 => NumClass::Int32,
            13 => NumClass::UInt32,
            14 => NumClass::Int64,
            15 => NumClass::UInt64,
            _ => return None,
        })
    }

    /// MATLAB's name of the class.
    pub const fn name(self) -> &'static str {
        match self {
            NumClass::Double => "double",
            NumClass::Single => "single",
            NumClass::Int8 => "int8",
            NumClass::UInt8 => "uint8",
            NumClass::Int16 => "int16",
            NumClass::UInt16 => "uint16",
            NumClass::Int32 => "int32",
            NumClass::UInt32 => "uint32",
            NumClass::Int64 => "int64",
            NumClass::UInt64 => "uint64",
        }
    }
}

/// Name of a non-numeric class id.
fn other_class_name(id: u8) -> String {
    match id {
        1 => "cell".into(),
        2 => "struct".into(),
        3 => "object".into(),
        4 => "char".into(),
        5 => "sparse".into(),
        16 => "function handle".into(),
        17 => "opaque".into(),
        _ => format!("class {id}"),
    }
}

/// One numeric array.
#[derive(Clone, Debug, PartialEq)]
pub struct MatVar {
    /// The variable's name.
    pub name: String,
    /// Its class.
    pub class: NumClass,
    /// True for a `logical` array (stored as uint8).
    pub logical: bool,
    /// Dimensions (at least two), MATLAB order (rows first).
    pub dims: Vec<usize>,
    /// The real part, column-major, `dims.iter().product()` values.
    pub real: Vec<f64>,
    /// The imaginary part of a complex array.
    pub imag: Option<Vec<f64>>,
}

impl MatVar {
    /// Number of elements.
    pub fn numel(&self) -> usize {
        self.dims.iter().product()
    }

    /// Element `(row, col)` of a 2-D array (real part), if in range.
    pub fn get2(&self, row: usize, col: usize) -> Option<f64> {
        if self.dims.len() != 2 || row >= self.dims[0] || col >= self.dims[1] {
            return None;
        }
        self.real.get(row + self.dims[0] * col).copied()
    }

    /// `"3x15 double"`, as MATLAB's `whos` would describe it.
    pub fn describe(&self) -> String {
        let dims: Vec<String> = self.dims.iter().map(|d| d.to_string()).collect();
        let class = if self.logical {
            "logical"
        } else {
            self.class.name()
        };
        let complex = if self.imag.is_some() { " complex" } else { "" };
        format!("{} {class}{complex}", dims.join("x"))
    }
}

/// An array the reader does not convert, listed by name.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Skipped {
    /// The variable's name.
    pub name: String,
    /// Its class (`struct`, `cell`, `char`, `sparse`, ...).
    pub class: String,
}

/// A parsed MAT file.
#[derive(Clone, Debug, PartialEq)]
pub struct MatFile {
    /// The descriptive text of the header, trailing blanks removed.
    pub header_text: String,
    /// True when the file was written big-endian.
    pub big_endian: bool,
    /// The numeric arrays, in file order.
    pub variables: Vec<MatVar>,
    /// The arrays that were not converted.
    pub skipped: Vec<Skipped>,
}

impl MatFile {
    /// The numeric variable called `name`.
    pub fn get(&self, name: &str) -> Option<&MatVar> {
        self.variables.iter().find(|v| v.name == name)
    }
}

/// Why a MAT file could not be read.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct MatError {
    /// The file, when read from one.
    pub file: Option<String>,
    /// Byte offset of the top-level element (or header field) where the problem is.
    pub offset: usize,
    /// The variable, when its name was read.
    pub variable: Option<String>,
    /// What is wrong.
    pub message: String,
}

impl std::fmt::Display for MatError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        if let Some(file) = &self.file {
            write!(f, "{file}: ")?;
        }
        write!(f, "byte {}", self.offset)?;
        if let Some(v) = &self.variable {
            write!(f, ", variable '{v}'")?;
        }
        write!(f, ": {}", self.message)
    }
}

impl std::error::Error for MatError {}

/// Reads and parses a MAT file.
pub fn read_mat_file(path: &Path) -> Result<MatFile, MatError> {
    let name = path.display().to_string();
    let bytes = std::fs::read(path).map_err(|e| MatError {
        file: Some(name.clone()),
        offset: 0,
        variable: None,
        message: format!("cannot read: {e}"),
    })?;
    parse(&bytes).map_err(|mut e| {
        e.file = Some(name);
        e
    })
}

/// Where in the file an element is, for errors.
#[derive(Clone, Copy)]
struct Ctx {
    offset: usize,
}

impl Ctx {
    fn err(self, variable: Option<&str>, message: impl Into<String>) -> MatError {
        MatError {
            file: None,
            offset: self.offset,
            variable: variable.map(String::from),
            message: message.into(),
        }
    }
}

/// A byte reader in the file's byte order.
#[derive(Clone, Copy)]
struct Rd<'a> {
    buf: &'a [u8],
    pos: usize,
    big: bool,
}

impl<'a> Rd<'a> {
    fn u32_at(&self, at: usize) -> Option<u32> {
        let b: [u8; 4] = self.buf.get(at..at + 4)?.try_into().ok()?;
        Some(if self.big {
            u32::from_be_bytes(b)
        } else {
            u32::from_le_bytes(b)
        })
    }

    fn remaining(&self) -> usize {
        self.buf.len() - self.pos
    }

    /// Reads one element (tag + data), advancing past its padding (compressed elements have
    /// none).
    fn element(&mut self, what: &str) -> Result<(u32, &'a [u8]), String> {
        if self.remaining() < 8 {
            return Err(format!(
                "truncated: {what} needs an 8-byte tag, {} byte(s) left",
                self.remaining()
            ));
        }
        let w0 = self.u32_at(self.pos).expect("checked length");
        let small_bytes = w0 >> 16;
        if small_bytes != 0 {
            // Small element: [type: u16 | bytes: u16] in one word, data in the next 4 bytes.
            let ty = w0 & 0xffff;
            if small_bytes > 4 {
                return Err(format!(
                    "bad tag for {what}: small element of {small_bytes} bytes (at most 4)"
                ));
            }
            let data = &self.buf[self.pos + 4..self.pos + 4 + small_bytes as usize];
            self.pos += 8;
            return Ok((ty, data));
        }
        let n = self.u32_at(self.pos + 4).expect("checked length") as usize;
        let start = self.pos + 8;
        if n > self.buf.len() - start {
            return Err(format!(
                "truncated: {what} of type {w0} declares {n} bytes, {} left",
                self.buf.len() - start
            ));
        }
        let data = &self.buf[start..start + n];
        let padded = if w0 == MI_COMPRESSED {
            n
        } else {
            n.div_ceil(8) * 8
        };
        // A writer may leave out the padding of the very last element.
        self.pos = (start + padded).min(self.buf.len());
        Ok((w0, data))
    }
}

/// Parses the bytes of a Level-5 MAT file.
pub fn parse(bytes: &[u8]) -> Result<MatFile, MatError> {
    let at = |offset| Ctx { offset };
    if bytes.len() >= 10 && bytes.starts_with(b"MATLAB 7.3") {
        return Err(at(0).err(
            None,
            "a MAT v7.3 file (HDF5); only Level-5 files are supported",
        ));
    }
    if bytes.len() < HEADER_BYTES {
        return Err(at(0).err(
            None,
            format!(
                "truncated header: {} bytes, a MAT file starts with {HEADER_BYTES}",
                bytes.len()
            ),
        ));
    }
    let big = match &bytes[126..128] {
        b"IM" => false,
        b"MI" => true,
        other => {
            return Err(at(126).err(
                None,
                format!(
                    "no endian indicator (bytes {other:?}, expected \"IM\" or \"MI\"): not a \
                     Level-5 MAT file (Level 4 files have no header)"
                ),
            ));
        }
    };
    let rd = Rd {
        buf: bytes,
        pos: HEADER_BYTES,
        big,
    };
    let version = {
        let b = [bytes[124], bytes[125]];
        if big {
            u16::from_be_bytes(b)
        } else {
            u16::from_le_bytes(b)
        }
    };
    if version != 0x0100 {
        return Err(at(124).err(None, format!("version 0x{version:04x}, expected 0x0100")));
    }
    let header_text = String::from_utf8_lossy(&bytes[..116])
        .trim_end_matches([' ', '\0'])
        .to_string();
    let mut out = MatFile {
        header_text,
        big_endian: big,
        variables: Vec::new(),
        skipped: Vec::new(),
    };
    parse_elements(rd, None, &mut out)?;
    Ok(out)
}

/// Parses top-level elements until the end of `rd.buf`. `outer` is the file offset of the
/// compressed element `rd.buf` was inflated from (errors report that offset).
fn parse_elements(mut rd: Rd<'_>, outer: Option<usize>, out: &mut MatFile) -> Result<(), MatError> {
    while rd.pos < rd.buf.len() {
        let ctx = Ctx {
            offset: outer.unwrap_or(rd.pos),
        };
        if rd.remaining() < 8 && rd.buf[rd.pos..].iter().all(|&b| b == 0) {
            break; // trailing zero padding
        }
        let (ty, data) = rd.element("data element").map_err(|m| {
            // Name the variable of a cut-off matrix if its header made it into the file.
            let partial = &rd.buf[(rd.pos + 8).min(rd.buf.len())..];
            let name = (rd.u32_at(rd.pos) == Some(MI_MATRIX))
                .then(|| peek_name(partial, rd.big))
                .flatten();
            ctx.err(name.as_deref(), m)
        })?;
        match ty {
            MI_COMPRESSED => {
                let inflated = miniz_oxide::inflate::decompress_to_vec_zlib_with_limit(
                    data,
                    MAX_INFLATED_BYTES,
                )
                .map_err(|e| {
                    ctx.err(
                        None,
                        format!("compressed element: zlib stream: {:?}", e.status),
                    )
                })?;
                let inner = Rd {
                    buf: &inflated,
                    pos: 0,
                    big: rd.big,
                };
                parse_elements(inner, Some(ctx.offset), out)?;
            }
            MI_MATRIX => parse_matrix(
                Rd {
                    buf: data,
                    pos: 0,
                    big: rd.big,
                },
                ctx,
                out,
            )?,
            other => {
                return Err(ctx.err(
                    None,
                    format!("bad tag: top-level element of type {other}, expected miMATRIX (14) or miCOMPRESSED (15)"),
                ));
            }
        }
    }
    Ok(())
}

/// The name of a (possibly truncated) matrix, if its first three subelements are complete.
fn peek_name(partial: &[u8], big: bool) -> Option<String> {
    let mut rd = Rd {
        buf: partial,
        pos: 0,
        big,
    };
    rd.element("array flags").ok()?;
    rd.element("dimensions").ok()?;
    let (_, name) = rd.element("array name").ok()?;
    Some(String::from_utf8_lossy(name).into_owned())
}

fn parse_matrix(mut rd: Rd<'_>, ctx: Ctx, out: &mut MatFile) -> Result<(), MatError> {
    if rd.buf.is_empty() {
        // An empty miMATRIX is how an empty cell element is written; nothing to read.
        return Ok(());
    }
    let (ty, flags) = rd.element("array flags").map_err(|m| ctx.err(None, m))?;
    if ty != MI_UINT32 || flags.len() != 8 {
        return Err(ctx.err(
            None,
            format!(
                "bad tag: array flags of type {ty} and {} bytes, expected miUINT32 (6) and 8",
                flags.len()
            ),
        ));
    }
    let flags_rd = Rd {
        buf: flags,
        pos: 0,
        big: rd.big,
    };
    let word = flags_rd.u32_at(0).expect("8 bytes");
    let class_id = (word & 0xff) as u8;
    let complex = word & 0x0800 != 0;
    let logical = word & 0x0200 != 0;

    let (ty, dims_raw) = rd.element("dimensions").map_err(|m| ctx.err(None, m))?;
    if ty != MI_INT32 || dims_raw.len() % 4 != 0 || dims_raw.len() < 8 {
        return Err(ctx.err(
            None,
            format!(
                "bad tag: dimensions of type {ty} and {} bytes, expected miINT32 (5), 2 or more",
                dims_raw.len()
            ),
        ));
    }
    let dims_rd = Rd {
        buf: dims_raw,
        pos: 0,
        big: rd.big,
    };
    let mut dims = Vec::with_capacity(dims_raw.len() / 4);
    for k in 0..dims_raw.len() / 4 {
        let d = dims_rd.u32_at(4 * k).expect("length checked") as i32;
        if d < 0 {
            return Err(ctx.err(None, format!("dimension {} is negative ({d})", k + 1)));
        }
        dims.push(d as usize);
    }
    let (ty, name_raw) = rd.element("array name").map_err(|m| ctx.err(None, m))?;
    if ty != MI_INT8 && ty != MI_UINT8 {
        return Err(ctx.err(
            None,
            format!("bad tag: array name of type {ty}, expected miINT8 (1)"),
        ));
    }
    let name = String::from_utf8_lossy(name_raw).into_owned();
    let var = Some(name.as_str());

    let Some(class) = NumClass::from_id(class_id) else {
        out.skipped.push(Skipped {
            name,
            class: other_class_name(class_id),
        });
        return Ok(());
    };
    let numel = dims
        .iter()
        .try_fold(1usize, |a, &d| a.checked_mul(d))
        .ok_or_else(|| ctx.err(var, "dimensions overflow"))?;
    let dims_text = dims
        .iter()
        .map(|d| d.to_string())
        .collect::<Vec<_>>()
        .join("x");
    let mut part = |which: &str| -> Result<Vec<f64>, MatError> {
        let (ty, raw) = rd
            .element(&format!("{which} part"))
            .map_err(|m| ctx.err(var, m))?;
        let vals = convert(ty, raw, rd.big)
            .ok_or_else(|| ctx.err(var, format!("bad tag: {which} part of data type {ty}, not numeric or not a whole number of values ({} bytes)", raw.len())))?;
        if vals.len() != numel {
            return Err(ctx.err(
                var,
                format!(
                    "{which} part holds {} values, dimensions {dims_text} need {numel}",
                    vals.len()
                ),
            ));
        }
        Ok(vals)
    };
    let real = part("real")?;
    let imag = if complex {
        Some(part("imaginary")?)
    } else {
        None
    };
    out.variables.push(MatVar {
        name,
        class,
        logical,
        dims,
        real,
        imag,
    });
    Ok(())
}

/// Converts the data of a numeric element to f64; `None` for a non-numeric type or a byte count
/// that is not a whole number of values.
fn convert(ty: u32, raw: &[u8], big: bool) -> Option<Vec<f64>> {
    macro_rules! conv {
        ($t:ty) => {{
            const N: usize = core::mem::size_of::<$t>();
            if !raw.len().is_multiple_of(N) {
                return None;
            }
            raw.chunks_exact(N)
                .map(|c| {
                    let b: [u8; N] = c.try_into().expect("exact chunk");
                    (if big {
                        <$t>::from_be_bytes(b)
                    } else {
                        <$t>::from_le_bytes(b)
                    }) as f64
                })
                .collect()
        }};
    }
    Some(match ty {
        MI_INT8 => conv!(i8),
        MI_UINT8 => conv!(u8),
        MI_INT16 => conv!(i16),
        MI_UINT16 => conv!(u16),
        MI_INT32 => conv!(i32),
        MI_UINT32 => conv!(u32),
        MI_SINGLE => conv!(f32),
        MI_DOUBLE => conv!(f64),
        MI_INT64 => conv!(i64),
        MI_UINT64 => conv!(u64),
        _ => return None,
    })
}
