//! TUM trajectory files (std): one pose per line, `t x y z qx qy qz qw`, whitespace-separated,
//! `t` in seconds, position in metres, the quaternion `T_world_cam`'s rotation in `[x, y, z, w]`
//! order (the TUM RGB-D benchmark's format, read by evo, the TUM scripts and numpy alike).
//!
//! Lines starting with `#` and blank lines are skipped. Times must strictly increase (the error
//! names the line). The quaternion is normalised on reading; a zero quaternion is an error.
//!
//! One writer, [`write_pose`], for every TUM file egopose writes (replay, fusion, mocap
//! import): the time as exact nanoseconds (`s.nnnnnnnnn`), the position and quaternion as `f64`
//! with `Display` (the shortest text that parses back to the same value), so a write / read
//! round trip is exact.

use std::fmt;
use std::io::{self, Write};
use std::path::Path;

use glam::{DQuat, DVec3};

use crate::metrics::trajectory::StampedPose;

/// Column names, for errors.
const COLUMNS: [&str; 8] = ["t", "x", "y", "z", "qx", "qy", "qz", "qw"];

/// A TUM file that could not be read.
#[derive(Debug)]
pub struct TumError {
    /// The file (or the name given to [`parse_tum`]).
    pub file: String,
    /// 1-based line, 0 when the file could not be read.
    pub line: usize,
    /// What is wrong.
    pub message: String,
}

impl fmt::Display for TumError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.line {
            0 => write!(f, "{}: {}", self.file, self.message),
            l => write!(f, "{}:{l}: {}", self.file, self.message),
        }
    }
}

impl std::error::Error for TumError {}

/// Reads a TUM trajectory file.
pub fn read_tum(path: &Path) -> Result<Vec<StampedPose>, TumError> {
    let name = path.display().to_string();
    let text = std::fs::read_to_string(path).map_err(|e| TumError {
        file: name.clone(),
        line: 0,
        message: format!("cannot read: {e}"),
    })?;
    parse_tum(&text, &name)
}

/// Parses the text of a TUM trajectory; `file` names it in errors.
pub fn parse_tum(text: &str, file: &str) -> Result<Vec<StampedPose>, TumError> {
    let err = |line: usize, message: String| TumError {
        file: file.to_string(),
        line,
        message,
    };
    let mut out: Vec<StampedPose> = Vec::new();
    for (k, line) in text.lines().enumerate() {
        let ln = k + 1;
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let fields: Vec<&str> = line.split_whitespace().collect();
        if fields.len() != 8 {
            return Err(err(
                ln,
                format!("{} fields, expected 8 (t x y z qx qy qz qw)", fields.len()),
            ));
        }
        let mut v = [0.0f64; 8];
        for (c, f) in fields.iter().enumerate() {
            v[c] = f.parse().map_err(|e| {
                err(
                    ln,
                    format!(
                        "column {} ({}): {f:?} is not a number: {e}",
                        c + 1,
                        COLUMNS[c]
                    ),
                )
            })?;
            if !v[c].is_finite() {
                return Err(err(
                    ln,
                    format!("column {} ({}): {f:?} is not finite", c + 1, COLUMNS[c]),
                ));
            }
        }
        let q = DQuat::from_xyzw(v[4], v[5], v[6], v[7]);
        let norm = q.length();
        if norm < 1e-9 {
            return Err(err(ln, "the quaternion (qx qy qz qw) is zero".into()));
        }
        if let Some(prev) = out.last()
            && v[0] <= prev.t_s
        {
            return Err(err(
                ln,
                format!(
                    "time {} follows {}; times must strictly increase",
                    v[0], prev.t_s
                ),
            ));
        }
        out.push(StampedPose {
            t_s: v[0],
            p_world_cam: DVec3::new(v[1], v[2], v[3]),
            q_world_cam: q / norm,
        });
    }
    Ok(out)
}

/// Writes one TUM line: time `t_ns` as seconds with all nine decimals, position (metres) and
/// quaternion `[x, y, z, w]`, `\n` line end. Formats straight into `w` (no allocation).
pub fn write_pose<W: Write>(w: &mut W, t_ns: i64, p: [f64; 3], q: [f64; 4]) -> io::Result<()> {
    let (s, ns) = (
        t_ns.div_euclid(1_000_000_000),
        t_ns.rem_euclid(1_000_000_000),
    );
    writeln!(
        w,
        "{s}.{ns:09} {} {} {} {} {} {} {}",
        p[0], p[1], p[2], q[0], q[1], q[2], q[3]
    )
}

/// Writes poses as TUM lines (`\n` line ends), no header; times are rounded to the
/// nanosecond.
pub fn write_tum<W: Write>(mut w: W, poses: &[StampedPose]) -> io::Result<()> {
    for p in poses {
        let (t, q) = (p.p_world_cam, p.q_world_cam);
        let t_ns = (p.t_s * 1e9).round() as i64;
        write_pose(&mut w, t_ns, t.to_array(), [q.x, q.y, q.z, q.w])?;
    }
    w.flush()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip_and_comments() {
        let poses = [
            StampedPose {
                t_s: 0.04,
                p_world_cam: DVec3::new(0.1, -2.5, 1.6),
                q_world_cam: DQuat::from_rotation_x(1.9),
            },
            StampedPose {
                t_s: 0.333333333,
                p_world_cam: DVec3::new(1e-17, 123456.789, -0.0),
                q_world_cam: DQuat::from_rotation_z(-0.3),
            },
        ];
        let mut buf = Vec::new();
        write_tum(&mut buf, &poses).unwrap();
        let text = format!(
            "# t x y z qx qy qz qw\n\n{}",
            String::from_utf8(buf).unwrap()
        );
        let back = parse_tum(&text, "m.txt").unwrap();
        assert_eq!(back.len(), 2);
        for (a, b) in poses.iter().zip(&back) {
            assert_eq!(a.t_s, b.t_s);
            assert_eq!(a.p_world_cam, b.p_world_cam);
            assert!(a.q_world_cam.abs_diff_eq(b.q_world_cam, 1e-15));
        }
        // Tabs and an unnormalised quaternion.
        let t = parse_tum("1\t0 0 0\t0 0 0 2\n", "m.txt").unwrap();
        assert_eq!(t[0].q_world_cam, DQuat::IDENTITY);
    }

    #[test]
    fn errors_name_file_line_and_column() {
        let e = |s: &str| parse_tum(s, "c.txt").unwrap_err().to_string();
        assert_eq!(
            e("0 1 2 3 0 0 0 1\n1 1 2 3 0 0 1\n"),
            "c.txt:2: 7 fields, expected 8 (t x y z qx qy qz qw)"
        );
        assert!(e("# h\n0 1 2 z 0 0 0 1\n").starts_with("c.txt:2: column 4 (z): \"z\""));
        assert!(e("0 1 2 3 0 0 0 nan\n").starts_with("c.txt:1: column 8 (qw)"));
        assert_eq!(
            e("0 1 2 3 0 0 0 0\n"),
            "c.txt:1: the quaternion (qx qy qz qw) is zero"
        );
        assert!(e("1 1 2 3 0 0 0 1\n1 1 2 3 0 0 0 1\n").starts_with("c.txt:2: time 1 follows 1"));
        let r = read_tum(Path::new("/nonexistent/c.txt"))
            .unwrap_err()
            .to_string();
        assert!(r.starts_with("/nonexistent/c.txt: cannot read"), "{r}");
    }
}
