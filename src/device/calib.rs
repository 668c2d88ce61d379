//! Calibration file loaders (std): the MPI/EgoRear JSON variants and OCamCalib's
//! `calib_results.txt`. Every error names the file and the field or line.
//!
//! JSON keys read (others, such as `extrinsic`, `sensor`, `radial`, are ignored):
//! - `size` = `[width, height]`; `imageCircleRadius`; `polynomialC2W`; `polynomialW2C`;
//! - the centre `(cx, cy)` = (column, row) from `intrinsic[0][2]`, `intrinsic[1][2]`
//!   (GlobalEgoMocap, SceneEgo, EgoWholeMocap) or `image_center` (EgoRear); a file with both
//!   must agree;
//! - the affine from the separate `c`, `d`, `e` keys when all three are present (EgoWholeMocap's
//!   recalibration, whose `affine` array is a stale copy), else from `affine` = `[c, d, e]`, else
//!   the identity.
//!
//! OCamCalib text: five data lines after `#` comments, in order: `pol` (length then
//! coefficients), `invpol` (length then coefficients), centre **row then column**, affine
//! `c d e`, size **height then width**. It has no image circle; the domain is taken as the disc
//! reaching the farthest image corner (the calibration covers the whole image).
use crate::camera::{CalibError, Calibration, CalibrationParams, Field, MAX_COEFFS, Poly};
use serde_json::Value;
use std::fmt;
use std::path::{Path, PathBuf};

/// The shipped default calibration file, embedded (EgoWholeMocap `01_12`, Apache-2.0).
pub const EGOWHOLEMOCAP_01_12_JSON: &str =
    include_str!("../../models/calib/egowholemocap_01_12.json");

/// Which file format a calibration came from.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Format {
    /// MPI-style JSON (`intrinsic` centre).
    JsonIntrinsic,
    /// EgoRear-style JSON (`image_center`).
    JsonImageCenter,
    /// OCamCalib `calib_results.txt`.
    OcamTxt,
}

/// A loaded, validated calibration with its name and format.
#[derive(Clone, Debug)]
pub struct CalibFile {
    /// The file's `name` key (JSON) or file stem (text).
    pub name: String,
    /// The format it was read from.
    pub format: Format,
    /// The validated model.
    pub calibration: Calibration,
}

/// A calibration file that could not be loaded: which file and why.
#[derive(Debug)]
pub struct LoadError {
    /// The file (or `<embedded>`).
    pub path: PathBuf,
    /// What was wrong, naming the field or line.
    pub message: String,
    /// The validation error, when that is the reason.
    pub invalid: Option<CalibError>,
}

impl fmt::Display for LoadError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}: {}", self.path.display(), self.message)
    }
}

impl std::error::Error for LoadError {}

impl Calibration {
    /// Parses the embedded default file [`EGOWHOLEMOCAP_01_12_JSON`] (std path of
    /// [`Calibration::default_egowholemocap`]; the same numbers).
    pub fn default_egowholemocap_from_json() -> Calibration {
        parse_json(
            EGOWHOLEMOCAP_01_12_JSON,
            Path::new("<embedded egowholemocap_01_12.json>"),
        )
        .expect("embedded calibration is valid (tested)")
        .calibration
    }
}

/// Loads a calibration, choosing the parser by extension (`.txt` is OCamCalib text, anything
/// else JSON).
pub fn load(path: &Path) -> Result<CalibFile, LoadError> {
    let text = std::fs::read_to_string(path).map_err(|e| err(path, format!("cannot read: {e}")))?;
    if path
        .extension()
        .is_some_and(|x| x.eq_ignore_ascii_case("txt"))
    {
        parse_ocam_txt(&text, path)
    } else {
        parse_json(&text, path)
    }
}

/// Reads the raw numbers of a calibration file without validating them (for tools that
/// report on broken files).
pub fn load_params(path: &Path) -> Result<(String, Format, CalibrationParams), LoadError> {
    let text = std::fs::read_to_string(path).map_err(|e| err(path, format!("cannot read: {e}")))?;
    if path
        .extension()
        .is_some_and(|x| x.eq_ignore_ascii_case("txt"))
    {
        ocam_txt_params(&text, path)
    } else {
        json_params(&text, path)
    }
}

fn err(path: &Path, message: String) -> LoadError {
    LoadError {
        path: path.to_path_buf(),
        message,
        invalid: None,
    }
}

fn validate(
    path: &Path,
    (name, format, params): (String, Format, CalibrationParams),
) -> Result<CalibFile, LoadError> {
    match Calibration::new(&params) {
        Ok(calibration) => Ok(CalibFile {
            name,
            format,
            calibration,
        }),
        Err(e) => Err(LoadError {
            path: path.to_path_buf(),
            message: e.to_string(),
            invalid: Some(e),
        }),
    }
}

/// Parses and validates a JSON calibration (`path` is used in messages only).
pub fn parse_json(text: &str, path: &Path) -> Result<CalibFile, LoadError> {
    validate(path, json_params(text, path)?)
}

/// Parses and validates an OCamCalib `calib_results.txt` (`path` is used in messages only).
pub fn parse_ocam_txt(text: &str, path: &Path) -> Result<CalibFile, LoadError> {
    validate(path, ocam_txt_params(text, path)?)
}

fn num(path: &Path, v: &Value, what: &str) -> Result<f64, LoadError> {
    v.as_f64().ok_or_else(|| {
        err(
            path,
            format!("field `{what}`: expected a number, found {v}"),
        )
    })
}

fn key<'a>(path: &Path, root: &'a Value, k: &str) -> Result<&'a Value, LoadError> {
    root.get(k)
        .ok_or_else(|| err(path, format!("missing field `{k}`")))
}

fn array<'a>(path: &Path, v: &'a Value, what: &str) -> Result<&'a Vec<Value>, LoadError> {
    v.as_array().ok_or_else(|| {
        err(
            path,
            format!("field `{what}`: expected an array, found {v}"),
        )
    })
}

fn numbers(path: &Path, v: &Value, what: &str) -> Result<Vec<f64>, LoadError> {
    array(path, v, what)?
        .iter()
        .enumerate()
        .map(|(i, x)| num(path, x, &format!("{what}[{i}]")))
        .collect()
}

fn to_poly(path: &Path, c: &[f64], field: Field) -> Result<Poly, LoadError> {
    Poly::from_slice(c).ok_or_else(|| {
        let e = CalibError::TooManyCoefficients {
            field,
            len: c.len(),
        };
        LoadError {
            path: path.to_path_buf(),
            message: e.to_string(),
            invalid: Some(e),
        }
    })
}

fn size_px(path: &Path, v: f64, what: &str) -> Result<u32, LoadError> {
    if v.fract() == 0.0 && v >= 0.0 && v <= u32::MAX as f64 {
        Ok(v as u32)
    } else {
        Err(err(
            path,
            format!("field `{what}`: {v} is not a pixel count"),
        ))
    }
}

fn json_params(text: &str, path: &Path) -> Result<(String, Format, CalibrationParams), LoadError> {
    let root: Value =
        serde_json::from_str(text).map_err(|e| err(path, format!("not valid JSON: {e}")))?;
    if !root.is_object() {
        return Err(err(path, "expected a JSON object".into()));
    }
    let name = root
        .get("name")
        .and_then(Value::as_str)
        .unwrap_or("")
        .to_string();
    let size = numbers(path, key(path, &root, "size")?, "size")?;
    if size.len() != 2 {
        return Err(err(
            path,
            format!(
                "field `size`: expected [width, height], found {} numbers",
                size.len()
            ),
        ));
    }
    let width = size_px(path, size[0], "size[0]")?;
    let height = size_px(path, size[1], "size[1]")?;
    let radius = num(
        path,
        key(path, &root, "imageCircleRadius")?,
        "imageCircleRadius",
    )?;

    let from_intrinsic = match root.get("intrinsic") {
        Some(k) => {
            let rows = array(path, k, "intrinsic")?;
            let get = |r: usize| -> Result<f64, LoadError> {
                let row = rows
                    .get(r)
                    .ok_or_else(|| err(path, format!("field `intrinsic`: missing row {r}")))?;
                let row = array(path, row, &format!("intrinsic[{r}]"))?;
                let v = row.get(2).ok_or_else(|| {
                    err(path, format!("field `intrinsic[{r}]`: missing column 2"))
                })?;
                num(path, v, &format!("intrinsic[{r}][2]"))
            };
            Some([get(0)?, get(1)?])
        }
        None => None,
    };
    let from_image_center = match root.get("image_center") {
        Some(v) => {
            let c = numbers(path, v, "image_center")?;
            if c.len() != 2 {
                return Err(err(
                    path,
                    format!(
                        "field `image_center`: expected [cx, cy], found {} numbers",
                        c.len()
                    ),
                ));
            }
            Some([c[0], c[1]])
        }
        None => None,
    };
    let (centre, format) = match (from_intrinsic, from_image_center) {
        (Some(a), Some(b)) if a != b => {
            return Err(err(
                path,
                format!("fields `intrinsic` centre {a:?} and `image_center` {b:?} disagree"),
            ));
        }
        (Some(a), _) => (a, Format::JsonIntrinsic),
        (None, Some(b)) => (b, Format::JsonImageCenter),
        (None, None) => {
            return Err(err(
                path,
                "missing field `intrinsic` (or `image_center`): no image centre".into(),
            ));
        }
    };

    let c2w = numbers(path, key(path, &root, "polynomialC2W")?, "polynomialC2W")?;
    let w2c = numbers(path, key(path, &root, "polynomialW2C")?, "polynomialW2C")?;
    let cde = ["c", "d", "e"]
        .iter()
        .map(|k| root.get(*k).map(|v| num(path, v, k)).transpose())
        .collect::<Result<Vec<Option<f64>>, LoadError>>()?;
    let affine = if let [Some(c), Some(d), Some(e)] = cde[..] {
        [c, d, e]
    } else if cde.iter().any(Option::is_some) {
        return Err(err(
            path,
            "fields `c`, `d`, `e` (the affine) must be given together".into(),
        ));
    } else if let Some(v) = root.get("affine") {
        let a = numbers(path, v, "affine")?;
        if a.len() != 3 {
            return Err(err(
                path,
                format!(
                    "field `affine`: expected [c, d, e], found {} numbers",
                    a.len()
                ),
            ));
        }
        [a[0], a[1], a[2]]
    } else {
        [1.0, 0.0, 0.0]
    };
    Ok((
        name,
        format,
        CalibrationParams {
            width,
            height,
            centre,
            image_circle_radius: radius,
            c2w: to_poly(path, &c2w, Field::PolynomialC2W)?,
            w2c: to_poly(path, &w2c, Field::PolynomialW2C)?,
            affine,
        },
    ))
}

fn ocam_txt_params(
    text: &str,
    path: &Path,
) -> Result<(String, Format, CalibrationParams), LoadError> {
    const WHAT: [&str; 5] = [
        "pol (length then coefficients)",
        "invpol (length then coefficients)",
        "centre (row column)",
        "affine (c d e)",
        "image size (height width)",
    ];
    let mut lines: Vec<(usize, Vec<f64>)> = Vec::with_capacity(5);
    for (i, line) in text.lines().enumerate() {
        let t = line.trim();
        if t.is_empty() || t.starts_with('#') {
            continue;
        }
        let lineno = i + 1;
        if lines.len() == 5 {
            return Err(err(
                path,
                format!("line {lineno}: unexpected data after the image size line"),
            ));
        }
        let what = WHAT[lines.len()];
        let vals = t
            .split_whitespace()
            .map(|w| {
                w.parse::<f64>().map_err(|_| {
                    err(
                        path,
                        format!("line {lineno} ({what}): {w:?} is not a number"),
                    )
                })
            })
            .collect::<Result<Vec<_>, _>>()?;
        lines.push((lineno, vals));
    }
    if lines.len() < 5 {
        return Err(err(
            path,
            format!(
                "missing line: {} (found {} of 5 data lines)",
                WHAT[lines.len()],
                lines.len()
            ),
        ));
    }
    let poly_line = |k: usize, field: Field| -> Result<Poly, LoadError> {
        let (lineno, v) = &lines[k];
        let n = v[0];
        if n.fract() != 0.0 || n < 0.0 || n as usize != v.len() - 1 {
            return Err(err(
                path,
                format!(
                    "line {lineno} ({}): length {n} does not match the {} coefficients that follow",
                    WHAT[k],
                    v.len() - 1
                ),
            ));
        }
        if v.len() - 1 > MAX_COEFFS {
            return Err(err(
                path,
                format!(
                    "line {lineno}: {}",
                    CalibError::TooManyCoefficients {
                        field,
                        len: v.len() - 1
                    }
                ),
            ));
        }
        to_poly(path, &v[1..], field)
    };
    let c2w = poly_line(0, Field::PolynomialC2W)?;
    let w2c = poly_line(1, Field::PolynomialW2C)?;
    let exact = |k: usize, n: usize| -> Result<&Vec<f64>, LoadError> {
        let (lineno, v) = &lines[k];
        if v.len() != n {
            return Err(err(
                path,
                format!(
                    "line {lineno} ({}): expected {n} numbers, found {}",
                    WHAT[k],
                    v.len()
                ),
            ));
        }
        Ok(v)
    };
    let centre_rc = exact(2, 2)?;
    let affine = exact(3, 3)?;
    let size_hw = exact(4, 2)?;
    let height = size_px(path, size_hw[0], &format!("line {} height", lines[4].0))?;
    let width = size_px(path, size_hw[1], &format!("line {} width", lines[4].0))?;
    // OCamCalib writes (row, column); egopose's centre is (column, row).
    let centre = [centre_rc[1], centre_rc[0]];
    let radius = [0.0, width as f64]
        .iter()
        .flat_map(|&u| [0.0, height as f64].map(|v| (u - centre[0]).hypot(v - centre[1])))
        .fold(0.0, f64::max);
    let name = path
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    Ok((
        name,
        Format::OcamTxt,
        CalibrationParams {
            width,
            height,
            centre,
            image_circle_radius: radius,
            c2w,
            w2c,
            affine: [affine[0], affine[1], affine[2]],
        },
    ))
}
