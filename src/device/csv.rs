//! The pose CSV of the evaluation contract (ARCHITECTURE.md, "Contracts"): what the firmware
//! records and the simulator's ground truth share, so any tool can evaluate either.
//!
//! ```text
//! frame,t_ns,status,j0_x,j0_y,j0_z,...,j14_x,j14_y,j14_z
//! 0,0,invalid:warming_up,0,0,0,...
//! 1,40000000,tracked,0.0061245,0.23390813,...
//! ```
//!
//! One row per captured frame, world frame, metres; `status` is `tracked`, `coasting` or
//! `invalid:<reason>` with the reason names of [`InvalidReason::as_str`]. Rows are in strictly
//! increasing `frame` order (so a frame appears once), with one exception the pipeline's ledger
//! makes: a frame that arrives twice (a duplicate) or after its place (reordered) is answered
//! at once with an extra `invalid:bad_frame` row under its number, wherever the stream is. The
//! reader drops such a row when another row has the same frame number (the frame's own record,
//! or its gap record), then requires the rest to increase. Joints must be finite.
//!
//! The parser is hand-written rather than the `csv` crate: the format is fixed (no quoting, no
//! embedded commas, 48 columns), and a direct parser gives errors that name the file, line,
//! column number and column name without another dependency. `\r\n` line ends and a final
//! newline (or its absence) are accepted; blank lines are not.
//!
//! The writer prints floats with Rust's `Display` for `f32`, the shortest decimal that parses
//! back to the same `f32`, so a write / read round trip is bit-identical.

use std::fmt::Write as _;
use std::io::{self, Write};
use std::path::Path;

use crate::hal::{InvalidReason, PoseRecord, TrackStatus};
use crate::skeleton::NUM_JOINTS;

/// Number of columns: frame, t_ns, status and 45 coordinates.
pub const NUM_COLUMNS: usize = 3 + 3 * NUM_JOINTS;

/// One row of the pose CSV.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PoseRow {
    /// Frame (sequence) number.
    pub frame: u64,
    /// Frame time, ns.
    pub t_ns: i64,
    /// Trust in the row.
    pub status: TrackStatus,
    /// The 15 joints, world frame, metres.
    pub joints_world: [[f32; 3]; NUM_JOINTS],
}

impl From<&PoseRecord> for PoseRow {
    fn from(r: &PoseRecord) -> Self {
        PoseRow {
            frame: r.seq,
            t_ns: r.t_ns,
            status: r.status,
            joints_world: r.joints_world,
        }
    }
}

/// The header line (without a line end).
pub fn header() -> String {
    let mut h = String::from("frame,t_ns,status");
    for j in 0..NUM_JOINTS {
        for a in ["x", "y", "z"] {
            write!(h, ",j{j}_{a}").expect("writing to a String");
        }
    }
    h
}

/// The name of column `i` (0-based) of the header.
pub fn column_name(i: usize) -> String {
    match i {
        0 => "frame".into(),
        1 => "t_ns".into(),
        2 => "status".into(),
        _ if i < NUM_COLUMNS => {
            let k = i - 3;
            format!("j{}_{}", k / 3, ["x", "y", "z"][k % 3])
        }
        _ => format!("extra column {}", i + 1),
    }
}

/// The status text of the CSV: `tracked`, `coasting`, `invalid:<reason>`.
pub fn status_str(status: TrackStatus) -> String {
    match status {
        TrackStatus::Tracked => "tracked".into(),
        TrackStatus::Coasting => "coasting".into(),
        TrackStatus::Invalid(r) => format!("invalid:{}", r.as_str()),
    }
}

/// Parses a status field; the error says what was expected.
pub fn parse_status(s: &str) -> Result<TrackStatus, String> {
    match s {
        "tracked" => Ok(TrackStatus::Tracked),
        "coasting" => Ok(TrackStatus::Coasting),
        _ => match s.strip_prefix("invalid:") {
            Some(r) => InvalidReason::parse(r)
                .map(TrackStatus::Invalid)
                .ok_or_else(|| format!("unknown invalid reason {r:?}")),
            None => Err(format!(
                "status {s:?} is not tracked, coasting or invalid:<reason>"
            )),
        },
    }
}

/// A CSV file (the pose CSV, or another fixed-column format such as a detections file) that
/// could not be read.
#[derive(Debug)]
pub struct CsvError {
    /// The file (or the name given to [`parse_pose_csv`]).
    pub file: String,
    /// 1-based line, 0 when the file could not be opened.
    pub line: usize,
    /// 1-based column, 0 when the problem is the whole line.
    pub column: usize,
    /// What is wrong.
    pub message: String,
    /// The format's name of a 0-based column, for the message ([`column_name`] for the pose
    /// CSV).
    pub column_names: fn(usize) -> String,
}

impl std::fmt::Display for CsvError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match (self.line, self.column) {
            (0, _) => write!(f, "{}: {}", self.file, self.message),
            (l, 0) => write!(f, "{}:{l}: {}", self.file, self.message),
            (l, c) => write!(
                f,
                "{}:{l}: column {c} ({}): {}",
                self.file,
                (self.column_names)(c - 1),
                self.message
            ),
        }
    }
}

impl std::error::Error for CsvError {}

/// Reads a pose CSV file.
pub fn read_pose_csv(path: &Path) -> Result<Vec<PoseRow>, CsvError> {
    let (text, name) = read_text(path, column_name)?;
    parse_pose_csv(&text, &name)
}

/// A CSV file's text and its name for messages; a file that cannot be read is a [`CsvError`]
/// naming it (`column_names`: the format's, for [`CsvError::column_names`]).
pub fn read_text(
    path: &Path,
    column_names: fn(usize) -> String,
) -> Result<(String, String), CsvError> {
    let name = path.display().to_string();
    let text = std::fs::read_to_string(path).map_err(|e| CsvError {
        file: name.clone(),
        line: 0,
        column: 0,
        message: format!("cannot read: {e}"),
        column_names,
    })?;
    Ok((text, name))
}

/// The text's lines numbered from 1, a `\r` before each `\n` dropped.
pub fn numbered_lines(text: &str) -> impl Iterator<Item = (usize, &str)> {
    text.split('\n')
        .enumerate()
        .map(|(i, l)| (i + 1, l.strip_suffix('\r').unwrap_or(l)))
}

/// Checks a header line against `expected`: the first field that differs is named (line 1,
/// its column), else a wrong count of columns. `err(line, column, message)` makes the error.
pub fn check_header(
    h: &str,
    expected: &str,
    err: impl Fn(usize, usize, String) -> CsvError,
) -> Result<(), CsvError> {
    if h == expected {
        return Ok(());
    }
    let got: Vec<&str> = h.split(',').collect();
    for (i, want) in expected.split(',').enumerate() {
        match got.get(i) {
            Some(g) if *g == want => {}
            Some(g) => {
                return Err(err(
                    1,
                    i + 1,
                    format!("header has {g:?}, expected {want:?}"),
                ));
            }
            None => break,
        }
    }
    Err(err(
        1,
        0,
        format!(
            "header has {} columns, expected {}",
            got.len(),
            expected.split(',').count()
        ),
    ))
}

/// Parses the text of a pose CSV; `file` names it in errors.
pub fn parse_pose_csv(text: &str, file: &str) -> Result<Vec<PoseRow>, CsvError> {
    let err = |line: usize, column: usize, message: String| CsvError {
        file: file.to_string(),
        line,
        column,
        message,
        column_names: column_name,
    };
    let mut lines = numbered_lines(text);
    let (_, h) = lines.next().unwrap_or((1, ""));
    check_header(h, &header(), err)?;
    let mut rows: Vec<PoseRow> = Vec::new();
    let mut lines_of: Vec<usize> = Vec::new();
    let mut lines = lines.peekable();
    while let Some((ln, line)) = lines.next() {
        if line.is_empty() {
            if lines.peek().is_none() {
                break; // the final newline
            }
            return Err(err(ln, 0, "blank line".into()));
        }
        let fields: Vec<&str> = line.split(',').collect();
        if fields.len() != NUM_COLUMNS {
            return Err(err(
                ln,
                0,
                format!("row has {} columns, expected {NUM_COLUMNS}", fields.len()),
            ));
        }
        let frame: u64 = fields[0]
            .parse()
            .map_err(|e| err(ln, 1, format!("{:?} is not a frame number: {e}", fields[0])))?;
        let t_ns: i64 = fields[1].parse().map_err(|e| {
            err(
                ln,
                2,
                format!("{:?} is not an integer time: {e}", fields[1]),
            )
        })?;
        let status = parse_status(fields[2]).map_err(|m| err(ln, 3, m))?;
        let mut joints_world = [[0.0f32; 3]; NUM_JOINTS];
        for (k, f) in fields[3..].iter().enumerate() {
            let x: f32 = f
                .parse()
                .map_err(|e| err(ln, k + 4, format!("{f:?} is not a number: {e}")))?;
            if !x.is_finite() {
                return Err(err(ln, k + 4, format!("{f:?} is not finite")));
            }
            joints_world[k / 3][k % 3] = x;
        }
        rows.push(PoseRow {
            frame,
            t_ns,
            status,
            joints_world,
        });
        lines_of.push(ln);
    }
    // A duplicate's or a reordered frame's answer, where its frame has another row (module doc).
    let mut seen: std::collections::HashMap<u64, u32> = std::collections::HashMap::new();
    for r in &rows {
        *seen.entry(r.frame).or_default() += 1;
    }
    let answer = TrackStatus::Invalid(InvalidReason::BadFrame);
    let mut kept: Vec<PoseRow> = Vec::with_capacity(rows.len());
    for (r, ln) in rows.into_iter().zip(lines_of) {
        let n = seen.get_mut(&r.frame).expect("counted above");
        if *n > 1 && r.status == answer {
            *n -= 1;
            continue;
        }
        if let Some(prev) = kept.last()
            && r.frame <= prev.frame
        {
            return Err(err(
                ln,
                1,
                format!(
                    "frame {} follows frame {}; frames must strictly increase",
                    r.frame, prev.frame
                ),
            ));
        }
        kept.push(r);
    }
    Ok(kept)
}

/// Formats one row (without a line end).
pub fn format_row(row: &PoseRow) -> String {
    let mut s = Vec::new();
    write_fields(&mut s, row).expect("writing to a Vec");
    String::from_utf8(s).expect("the fields are ASCII")
}

fn write_fields<W: Write>(w: &mut W, row: &PoseRow) -> io::Result<()> {
    write!(w, "{},{},", row.frame, row.t_ns)?;
    match row.status {
        TrackStatus::Tracked => w.write_all(b"tracked")?,
        TrackStatus::Coasting => w.write_all(b"coasting")?,
        TrackStatus::Invalid(r) => write!(w, "invalid:{}", r.as_str())?,
    }
    for p in &row.joints_world {
        for c in p {
            write!(w, ",{c}")?;
        }
    }
    Ok(())
}

/// Writes one row and its `\n`, formatting straight into `w` (no allocation).
pub fn write_row<W: Write>(w: &mut W, row: &PoseRow) -> io::Result<()> {
    write_fields(w, row)?;
    w.write_all(b"\n")
}

/// Writes the header and the rows, `\n` line ends.
pub fn write_pose_csv<W: Write>(mut w: W, rows: &[PoseRow]) -> io::Result<()> {
    writeln!(w, "{}", header())?;
    for r in rows {
        write_row(&mut w, r)?;
    }
    w.flush()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row(frame: u64, status: TrackStatus, seed: f32) -> PoseRow {
        let mut joints_world = [[0.0f32; 3]; NUM_JOINTS];
        for (j, p) in joints_world.iter_mut().enumerate() {
            for (a, c) in p.iter_mut().enumerate() {
                *c = (seed + j as f32 * 0.37 + a as f32 * 1.1).sin() * 1.7;
            }
        }
        PoseRow {
            frame,
            t_ns: frame as i64 * 33_333_333 - 5,
            status,
            joints_world,
        }
    }

    #[test]
    fn write_then_read_is_bit_identical() {
        let mut rows = vec![
            row(0, TrackStatus::Invalid(InvalidReason::WarmingUp), 0.1),
            row(1, TrackStatus::Tracked, 0.2),
            row(2, TrackStatus::Coasting, 0.3),
            row(7, TrackStatus::Invalid(InvalidReason::SequenceGap), 0.4),
        ];
        // Awkward floats: subnormal, extremes, negative zero, values with long shortest forms.
        rows[1].joints_world[0] = [f32::MIN_POSITIVE / 8.0, f32::MAX, -0.0];
        rows[1].joints_world[1] = [f32::EPSILON, 1.0e-7, 16_777_217.0];
        rows[1].joints_world[2] = [0.1, 1.0 / 3.0, -123_456.79];
        let mut out = Vec::new();
        write_pose_csv(&mut out, &rows).unwrap();
        let text = String::from_utf8(out).unwrap();
        let back = parse_pose_csv(&text, "mem").unwrap();
        assert_eq!(back.len(), rows.len());
        for (a, b) in rows.iter().zip(&back) {
            assert_eq!(a.frame, b.frame);
            assert_eq!(a.t_ns, b.t_ns);
            assert_eq!(a.status, b.status);
            for (p, q) in a.joints_world.iter().zip(&b.joints_world) {
                for (x, y) in p.iter().zip(q) {
                    assert_eq!(x.to_bits(), y.to_bits(), "{x} vs {y}");
                }
            }
        }
        // CRLF and a missing final newline read the same.
        let crlf = text.trim_end().replace('\n', "\r\n");
        assert_eq!(parse_pose_csv(&crlf, "mem").unwrap(), back);
    }

    fn err_of(text: &str) -> String {
        parse_pose_csv(text, "p.csv").unwrap_err().to_string()
    }

    #[test]
    fn errors_name_file_line_and_column() {
        let good = format!(
            "{}\n{}\n",
            header(),
            format_row(&row(3, TrackStatus::Tracked, 0.0))
        );
        assert_eq!(parse_pose_csv(&good, "p.csv").unwrap().len(), 1);

        let mut fields: Vec<String> = format_row(&row(3, TrackStatus::Tracked, 0.0))
            .split(',')
            .map(String::from)
            .collect();
        fields[3] = "0.5x".into();
        let e = err_of(&format!("{}\n{}\n", header(), fields.join(",")));
        assert!(e.starts_with("p.csv:2: column 4 (j0_x):"), "{e}");

        let bad_status = good.replace(",tracked,", ",invalid:tired,");
        let e = err_of(&bad_status);
        assert!(
            e.starts_with("p.csv:2: column 3 (status):") && e.contains("tired"),
            "{e}"
        );
        let e = err_of(&good.replace(",tracked,", ",lost,"));
        assert!(e.contains("not tracked, coasting or invalid"), "{e}");

        let nan = {
            let mut r = row(3, TrackStatus::Tracked, 0.0);
            r.joints_world[14][2] = f32::NAN;
            format!("{}\n{}\n", header(), format_row(&r))
        };
        let e = err_of(&nan);
        assert!(
            e.starts_with("p.csv:2: column 48 (j14_z):") && e.contains("finite"),
            "{e}"
        );

        let short = format!("{}\n3,0,tracked,1,2\n", header());
        assert!(err_of(&short).starts_with("p.csv:2: row has 5 columns"));

        let hdr = good.replacen("j3_y", "j3_Y", 1);
        let e = err_of(&hdr);
        assert!(
            e.starts_with("p.csv:1: column 14 (j3_y): header has \"j3_Y\""),
            "{e}"
        );

        let twice = format!(
            "{}{}\n",
            good,
            format_row(&row(3, TrackStatus::Coasting, 0.0))
        );
        let e = err_of(&twice);
        assert!(
            e.starts_with("p.csv:3: column 1 (frame):") && e.contains("strictly"),
            "{e}"
        );

        // A duplicate's answer (bad_frame, under a frame that has its own row) is dropped,
        // wherever it stands; two rows of one frame otherwise are an error.
        let bad = TrackStatus::Invalid(InvalidReason::BadFrame);
        let dup = [
            (45, TrackStatus::Tracked),
            (50, bad),
            (46, TrackStatus::Tracked),
        ]
        .into_iter()
        .chain((47..=50).map(|f| (f, TrackStatus::Tracked)))
        .fold(format!("{}\n", header()), |t, (f, s)| {
            t + &format_row(&row(f, s, 0.0)) + "\n"
        });
        let rows = parse_pose_csv(&dup, "p.csv").unwrap();
        let frames: Vec<u64> = rows.iter().map(|r| r.frame).collect();
        assert_eq!(frames, [45, 46, 47, 48, 49, 50]);
        assert_eq!(rows[5].status, TrackStatus::Tracked);
        let lone_bad = format!(
            "{}\n{}\n{}\n",
            header(),
            format_row(&row(5, TrackStatus::Tracked, 0.0)),
            format_row(&row(4, bad, 0.0))
        );
        assert!(err_of(&lone_bad).contains("frame 4 follows frame 5"));

        let blank = format!(
            "{}\n\n{}\n",
            header(),
            format_row(&row(3, TrackStatus::Tracked, 0.0))
        );
        assert!(err_of(&blank).starts_with("p.csv:2: blank line"));

        let neg = good.replacen("\n3,", "\n-3,", 1);
        assert!(err_of(&neg).starts_with("p.csv:2: column 1 (frame):"));

        // Only the header: no rows, not an error.
        assert!(
            parse_pose_csv(&format!("{}\n", header()), "p.csv")
                .unwrap()
                .is_empty()
        );
        let e = read_pose_csv(Path::new("/nonexistent/p.csv"))
            .unwrap_err()
            .to_string();
        assert!(e.starts_with("/nonexistent/p.csv: cannot read"), "{e}");
    }
}
