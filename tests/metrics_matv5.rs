//! The MAT v5 reader on files built here byte by byte (both byte orders, plain and compressed,
//! small-element format, a class it skips) and on two files written by scipy (an independent
//! writer; `tests/data/metrics/make_mat.py`), plus damaged files: every cut and every bad tag is
//! an error that says what and where, never a panic.
#![cfg(feature = "tools")] // the tools build (simulator, mocap, evaluation)

use egopose::tools::matv5::{NumClass, parse, read_mat_file};
use std::path::Path;

const MI_INT8: u32 = 1;
const MI_UINT8: u32 = 2;
const MI_INT16: u32 = 3;
const MI_INT32: u32 = 5;
const MI_UINT32: u32 = 6;
const MI_SINGLE: u32 = 7;
const MI_DOUBLE: u32 = 9;
const MI_MATRIX: u32 = 14;
const MI_COMPRESSED: u32 = 15;

/// Writes words in one byte order.
#[derive(Clone, Copy)]
struct Order {
    big: bool,
}

impl Order {
    fn u32(self, v: u32) -> [u8; 4] {
        if self.big {
            v.to_be_bytes()
        } else {
            v.to_le_bytes()
        }
    }

    fn header(self, text: &str) -> Vec<u8> {
        let mut h = text.as_bytes().to_vec();
        h.resize(116, b' ');
        h.extend_from_slice(&[0; 8]);
        let version: u16 = 0x0100;
        h.extend_from_slice(&if self.big {
            version.to_be_bytes()
        } else {
            version.to_le_bytes()
        });
        h.extend_from_slice(if self.big { b"MI" } else { b"IM" });
        h
    }

    /// A normal element: tag, data, zero padding to 8 bytes.
    fn element(self, ty: u32, data: &[u8]) -> Vec<u8> {
        let mut e = self.u32(ty).to_vec();
        e.extend_from_slice(&self.u32(data.len() as u32));
        e.extend_from_slice(data);
        while !e.len().is_multiple_of(8) {
            e.push(0);
        }
        e
    }

    /// A small element: type and byte count in one word, up to 4 data bytes in the tag.
    fn small(self, ty: u32, data: &[u8]) -> Vec<u8> {
        assert!(data.len() <= 4);
        let mut e = self.u32(((data.len() as u32) << 16) | ty).to_vec();
        e.extend_from_slice(data);
        e.resize(8, 0);
        e
    }

    fn name(self, name: &str) -> Vec<u8> {
        if name.len() <= 4 {
            self.small(MI_INT8, name.as_bytes())
        } else {
            self.element(MI_INT8, name.as_bytes())
        }
    }

    /// The contents of a miMATRIX element (flags, dims, name, parts), as one element.
    fn matrix(self, name: &str, class: u8, flags: u32, dims: &[i32], parts: &[Vec<u8>]) -> Vec<u8> {
        let mut body = Vec::new();
        let mut f = self.u32(flags | class as u32).to_vec();
        f.extend_from_slice(&[0; 4]);
        body.extend(self.element(MI_UINT32, &f));
        let d: Vec<u8> = dims.iter().flat_map(|&x| self.u32(x as u32)).collect();
        body.extend(self.element(MI_INT32, &d));
        body.extend(self.name(name));
        for p in parts {
            body.extend_from_slice(p);
        }
        self.element(MI_MATRIX, &body)
    }

    fn f64s(self, v: &[f64]) -> Vec<u8> {
        v.iter()
            .flat_map(|x| {
                if self.big {
                    x.to_be_bytes()
                } else {
                    x.to_le_bytes()
                }
            })
            .collect()
    }

    fn i16s(self, v: &[i16]) -> Vec<u8> {
        v.iter()
            .flat_map(|x| {
                if self.big {
                    x.to_be_bytes()
                } else {
                    x.to_le_bytes()
                }
            })
            .collect()
    }

    fn compressed(self, element: &[u8]) -> Vec<u8> {
        let z = miniz_oxide::deflate::compress_to_vec_zlib(element, 6);
        // miCOMPRESSED is not padded: tag and stream only.
        let mut e = self.u32(MI_COMPRESSED).to_vec();
        e.extend_from_slice(&self.u32(z.len() as u32));
        e.extend_from_slice(&z);
        e
    }
}

const COMPLEX: u32 = 0x0800;

/// A file with: `a` 2x3 double (uncompressed); `longer_name_x` 3x1 double stored as uint8
/// (compressed); `s` a struct (skipped); `z` 1x2 complex int16; `f` 1x1 single whose data is a
/// small element.
fn hand_built(o: Order) -> (Vec<u8>, usize) {
    let mut file = o.header("MATLAB 5.0 MAT-file, built by tests/metrics_matv5.rs");
    let a = o.matrix(
        "a",
        6,
        0,
        &[2, 3],
        &[o.element(MI_DOUBLE, &o.f64s(&[1.0, 2.0, 3.0, 4.0, 5.0, -6.5]))],
    );
    file.extend(&a);
    let a_end = file.len();
    let l = o.matrix(
        "longer_name_x",
        6,
        0,
        &[3, 1],
        &[o.element(MI_UINT8, &[0, 255, 7])],
    );
    file.extend(o.compressed(&l));
    // A struct: its field-name length and field names follow the name; the reader skips them.
    let s = o.matrix(
        "s",
        2,
        0,
        &[1, 1],
        &[o.small(MI_INT32, &o.u32(2)), o.element(MI_INT8, b"x\0")],
    );
    file.extend(&s);
    let z = o.matrix(
        "z",
        10,
        COMPLEX,
        &[1, 2],
        &[
            o.element(MI_INT16, &o.i16s(&[1, -2])),
            o.element(MI_INT16, &o.i16s(&[3, 4])),
        ],
    );
    file.extend(o.compressed(&z));
    let f = o.matrix(
        "f",
        7,
        0,
        &[1, 1],
        &[o.small(MI_SINGLE, &o.u32(0.75f32.to_bits()))],
    );
    file.extend(&f);
    (file, a_end)
}

#[test]
fn hand_built_files_read_in_both_byte_orders() {
    for big in [false, true] {
        let (bytes, _) = hand_built(Order { big });
        let m = parse(&bytes).unwrap();
        assert_eq!(m.big_endian, big);
        assert_eq!(
            m.header_text,
            "MATLAB 5.0 MAT-file, built by tests/metrics_matv5.rs"
        );
        let names: Vec<&str> = m.variables.iter().map(|v| v.name.as_str()).collect();
        assert_eq!(names, ["a", "longer_name_x", "z", "f"]);
        let a = m.get("a").unwrap();
        assert_eq!(
            (a.class, a.dims.as_slice()),
            (NumClass::Double, &[2usize, 3][..])
        );
        assert_eq!(a.real, [1.0, 2.0, 3.0, 4.0, 5.0, -6.5]);
        // Column-major: (row 1, col 2) is the sixth value.
        assert_eq!(a.get2(1, 2), Some(-6.5));
        assert_eq!(a.get2(0, 1), Some(3.0));
        assert_eq!(a.get2(2, 0), None);
        let l = m.get("longer_name_x").unwrap();
        assert_eq!(l.class, NumClass::Double);
        assert_eq!(l.real, [0.0, 255.0, 7.0]);
        let z = m.get("z").unwrap();
        assert_eq!(z.class, NumClass::Int16);
        assert_eq!(z.real, [1.0, -2.0]);
        assert_eq!(z.imag.as_deref(), Some(&[3.0, 4.0][..]));
        assert_eq!(z.describe(), "1x2 int16 complex");
        let f = m.get("f").unwrap();
        assert_eq!(
            (f.class, f.real.as_slice()),
            (NumClass::Single, &[0.75][..])
        );
        assert_eq!(m.skipped.len(), 1);
        assert_eq!(
            (m.skipped[0].name.as_str(), m.skipped[0].class.as_str()),
            ("s", "struct")
        );
    }
}

#[test]
fn scipy_written_files_read_back() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/metrics");
    for name in ["scipy_plain.mat", "scipy_zlib.mat"] {
        let m = read_mat_file(&dir.join(name)).unwrap();
        let pose = m.get("pose").unwrap();
        assert_eq!(pose.describe(), "3x15 double", "{name}");
        for j in 0..15 {
            for a in 0..3 {
                assert_eq!(pose.get2(a, j), Some(100.0 * j as f64 + a as f64 + 0.25));
            }
        }
        let s = m.get("single").unwrap();
        assert_eq!(s.class, NumClass::Single);
        assert_eq!(s.real, [1.5, 3.25, -2.0, 1e-3f32 as f64]);
        assert_eq!(m.get("small").unwrap().real, [-128.0, -1.0, 0.0, 127.0]);
        let big = m.get("big").unwrap();
        assert_eq!(
            (big.class, big.real.as_slice()),
            (NumClass::UInt64, &[0.0, 9007199254740992.0][..])
        );
        let flag = m.get("flag").unwrap();
        assert!(flag.logical);
        assert_eq!(
            (flag.describe().as_str(), flag.real.as_slice()),
            ("1x3 logical", &[1.0, 0.0, 1.0][..])
        );
        let c = m.get("cplx").unwrap();
        assert_eq!(c.real, [1.0, -3.5]);
        assert_eq!(c.imag.as_deref(), Some(&[2.0, -0.5][..]));
        let e = m.get("empty").unwrap();
        assert_eq!((e.dims.as_slice(), e.real.len()), (&[0usize, 0][..], 0));
        let mut skipped: Vec<(String, String)> = m
            .skipped
            .iter()
            .map(|s| (s.name.clone(), s.class.clone()))
            .collect();
        skipped.sort();
        assert_eq!(
            skipped,
            [
                ("c".into(), "cell".into()),
                ("label".into(), "char".into()),
                ("s".into(), "struct".into())
            ],
            "{name}"
        );
    }
}

#[test]
fn every_cut_is_an_error_or_a_shorter_file_never_a_panic() {
    for big in [false, true] {
        let (bytes, a_end) = hand_built(Order { big });
        for n in 0..bytes.len() {
            match parse(&bytes[..n]) {
                Ok(m) => {
                    // Only a cut between two top-level elements parses; it holds fewer arrays.
                    assert!(n >= 128 && m.variables.len() < 4, "cut at {n}");
                }
                Err(e) => assert!(!e.message.is_empty()),
            }
        }
        // Cut inside `a`'s data: the message names `a` and says it is truncated.
        let e = parse(&bytes[..a_end - 10]).unwrap_err();
        assert_eq!(e.variable.as_deref(), Some("a"), "{e}");
        assert!(
            e.to_string().contains("byte 128, variable 'a': truncated"),
            "{e}"
        );
        // Cut inside the header.
        let e = parse(&bytes[..100]).unwrap_err();
        assert!(e.message.contains("truncated header"), "{e}");
    }
}

#[test]
fn bad_tags_and_counts_are_named() {
    let o = Order { big: false };
    let head = o.header("MATLAB 5.0 MAT-file");

    let mut f = head.clone();
    f[126..128].copy_from_slice(b"XX");
    assert!(
        parse(&f)
            .unwrap_err()
            .message
            .contains("no endian indicator")
    );

    let mut f = head.clone();
    f[124] = 2;
    assert!(parse(&f).unwrap_err().message.contains("version 0x0102"));

    let mut f = o.header("MATLAB 7.3 MAT-file, Platform: GLNXA64, HDF5 schema 1.00");
    f.extend(o.element(MI_DOUBLE, &[0; 8]));
    assert!(parse(&f).unwrap_err().message.contains("HDF5"));

    // A bare miDOUBLE at the top level.
    let mut f = head.clone();
    f.extend(o.element(MI_DOUBLE, &o.f64s(&[1.0])));
    let e = parse(&f).unwrap_err();
    assert!(
        e.to_string()
            .contains("byte 128: bad tag: top-level element of type 9"),
        "{e}"
    );

    // Dimensions promise 6 values, the data holds 5.
    let mut f = head.clone();
    f.extend(o.element(MI_MATRIX, &[0; 0]));
    f.extend(o.matrix(
        "a",
        6,
        0,
        &[2, 3],
        &[o.element(MI_DOUBLE, &o.f64s(&[1.0; 5]))],
    ));
    let e = parse(&f).unwrap_err();
    assert_eq!(e.offset, 136);
    assert_eq!(e.variable.as_deref(), Some("a"));
    assert!(
        e.message
            .contains("real part holds 5 values, dimensions 2x3 need 6"),
        "{e}"
    );

    // A character type where numbers should be (miUTF8 = 16).
    let mut f = head.clone();
    f.extend(o.matrix("txt", 6, 0, &[1, 2], &[o.element(16, b"hi")]));
    let e = parse(&f).unwrap_err();
    assert!(
        e.to_string()
            .contains("variable 'txt': bad tag: real part of data type 16"),
        "{e}"
    );

    // Array flags of the wrong type.
    let mut f = head.clone();
    let mut body = o.element(MI_INT8, &[0; 8]);
    body.extend(o.element(MI_INT32, &[1, 0, 0, 0, 1, 0, 0, 0]));
    f.extend(o.element(MI_MATRIX, &body));
    assert!(
        parse(&f)
            .unwrap_err()
            .message
            .contains("bad tag: array flags of type 1")
    );

    // A small element that claims more than 4 bytes.
    let mut f = head.clone();
    let mut body = o.element(MI_UINT32, &[6, 0, 0, 0, 0, 0, 0, 0]);
    body.extend(o.u32((9 << 16) | MI_INT32));
    body.extend([0; 4]);
    f.extend(o.element(MI_MATRIX, &body));
    assert!(
        parse(&f)
            .unwrap_err()
            .message
            .contains("small element of 9 bytes")
    );

    // A damaged zlib stream.
    let mut f = head.clone();
    let mut z =
        o.compressed(&o.matrix("q", 6, 0, &[1, 1], &[o.element(MI_DOUBLE, &o.f64s(&[2.0]))]));
    let k = z.len() / 2;
    z[k] ^= 0x5a;
    z[k + 1] ^= 0xa5;
    f.extend(&z);
    let e = parse(&f).unwrap_err();
    assert!(
        e.to_string()
            .contains("byte 128: compressed element: zlib stream"),
        "{e}"
    );

    // Not a file at all.
    let e = read_mat_file(Path::new("/nonexistent/x.mat")).unwrap_err();
    assert!(
        e.to_string()
            .starts_with("/nonexistent/x.mat: byte 0: cannot read"),
        "{e}"
    );
    // Negative dimension.
    let mut f = head.clone();
    f.extend(o.matrix("n", 6, 0, &[2, -1], &[o.element(MI_DOUBLE, &[])]));
    assert!(
        parse(&f)
            .unwrap_err()
            .message
            .contains("dimension 2 is negative")
    );
}

/// `egopose mean3d` on a file written here from the skeleton constants (the MPI file itself is
/// not in the repository): passes as written, fails once one value is off by 0.01 mm.
#[test]
fn mean3d_cli_checks_the_constants() {
    use egopose::skeleton::MEAN3D_CAM;
    let o = Order { big: false };
    let write = |name: &str, bump: f64, var: &str| {
        let mut mm: Vec<f64> = MEAN3D_CAM
            .iter()
            .flat_map(|p| p.iter().map(|&c| c as f64 * 1000.0))
            .collect();
        mm[40] += bump;
        let mut f = o.header("MATLAB 5.0 MAT-file, mean3D written from skeleton::MEAN3D_CAM");
        f.extend(o.compressed(&o.matrix(
            var,
            6,
            0,
            &[3, 15],
            &[o.element(MI_DOUBLE, &o.f64s(&mm))],
        )));
        let p = Path::new(env!("CARGO_TARGET_TMPDIR")).join(name);
        std::fs::write(&p, f).unwrap();
        p
    };
    let run = |p: &Path| {
        std::process::Command::new(env!("CARGO_BIN_EXE_egopose"))
            .arg("mean3d")
            .arg(p)
            .output()
            .unwrap()
    };
    let good = run(&write("metrics_mean3d_good.mat", 0.0, "mean3D"));
    let text = String::from_utf8_lossy(&good.stdout);
    assert!(
        good.status.success(),
        "{text}{}",
        String::from_utf8_lossy(&good.stderr)
    );
    assert!(text.contains("variables: mean3D (3x15 double)"), "{text}");
    assert!(text.contains("r_knee -> r_ankle"), "{text}");
    assert!(text.contains("OK: the file matches"), "{text}");
    let bad = run(&write("metrics_mean3d_bad.mat", 0.01, "mean3D"));
    assert!(!bad.status.success());
    assert!(String::from_utf8_lossy(&bad.stderr).contains("does not match the skeleton constants"));
    let other = run(&write("metrics_mean3d_other.mat", 0.0, "pose"));
    assert!(!other.status.success());
    assert!(String::from_utf8_lossy(&other.stderr).contains("no numeric variable 'mean3D'"));
}
