//! A streaming BVH reader.
//!
//! It reads the text once, line by line (LF or CRLF, spaces or tabs), and keeps only the local
//! transforms of each frame. Any joint may have any set of channels in any order (`Xposition`
//! .. `Zrotation`, 0 to 6 of them, as declared in its `CHANNELS` line).
//!
//! **Rotations** are applied in the order the channels are listed, intrinsically: for channels
//! `c1 c2 c3` the local rotation is `R = R_c1 * R_c2 * R_c3` (angles in degrees).
//!
//! **Translations**: a ROOT's local translation is `OFFSET + position channels` (the usual BVH
//! reading; ReActIdle's root stores a small displacement on top of its OFFSET). A non-root joint
//! with position channels takes the channels *as* its local translation, in place of the
//! OFFSET: in every file with such joints seen so far (Bandai Namco, where all 22 joints have 6
//! channels, and ReActIdle) the channels repeat the OFFSET for rigid bones and carry the whole
//! translation for `Hips` (Bandai's `Hips` OFFSET is (0, 93.9, -3) cm and its channels hold
//! the absolute hip position, so adding the two would put the hips at 1.84 m).
//!
//! Errors name the file, the line and the problem.

use super::MocapError;
use super::motion::{END_SITE_SUFFIX, Motion, Skeleton};
use glam::{DQuat, DVec3};
use std::io::BufRead;

/// One channel of a `CHANNELS` line.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Channel {
    /// Translation along x.
    Xposition,
    /// Translation along y.
    Yposition,
    /// Translation along z.
    Zposition,
    /// Rotation about x, degrees.
    Xrotation,
    /// Rotation about y, degrees.
    Yrotation,
    /// Rotation about z, degrees.
    Zrotation,
}

impl Channel {
    fn parse(s: &str) -> Option<Channel> {
        Some(match s.to_ascii_lowercase().as_str() {
            "xposition" => Channel::Xposition,
            "yposition" => Channel::Yposition,
            "zposition" => Channel::Zposition,
            "xrotation" => Channel::Xrotation,
            "yrotation" => Channel::Yrotation,
            "zrotation" => Channel::Zrotation,
            _ => return None,
        })
    }

    fn name(self) -> &'static str {
        match self {
            Channel::Xposition => "Xposition",
            Channel::Yposition => "Yposition",
            Channel::Zposition => "Zposition",
            Channel::Xrotation => "Xrotation",
            Channel::Yrotation => "Yrotation",
            Channel::Zrotation => "Zrotation",
        }
    }
}

/// The local rotation of a list of `(axis channel, degrees)` applied in listed order
/// (`R = R_c1 * R_c2 * R_c3`). Position channels are ignored.
pub fn rotation_from_channels(channels: &[(Channel, f64)]) -> DQuat {
    let mut q = DQuat::IDENTITY;
    for &(c, deg) in channels {
        let a = deg.to_radians();
        let r = match c {
            Channel::Xrotation => DQuat::from_rotation_x(a),
            Channel::Yrotation => DQuat::from_rotation_y(a),
            Channel::Zrotation => DQuat::from_rotation_z(a),
            _ => continue,
        };
        q *= r;
    }
    q.normalize()
}

/// A BVH file's header facts besides the skeleton.
#[derive(Clone, Debug, PartialEq)]
pub struct BvhInfo {
    /// `Frame Time:` of the header, seconds.
    pub frame_time_s: f64,
    /// Channels of each joint (empty for End Sites), in the skeleton's joint order.
    pub channels: Vec<Vec<Channel>>,
}

/// Reads tokens of the hierarchy with their line numbers.
struct Tokens<R: BufRead> {
    reader: R,
    line_no: usize,
    pending: std::collections::VecDeque<String>,
    file: String,
}

impl<R: BufRead> Tokens<R> {
    fn err(&self, msg: impl Into<String>) -> MocapError {
        MocapError::at(&self.file, self.line_no, msg)
    }

    fn read_line(&mut self, buf: &mut String) -> Result<bool, MocapError> {
        buf.clear();
        match self.reader.read_line(buf) {
            Ok(0) => Ok(false),
            Ok(_) => {
                self.line_no += 1;
                Ok(true)
            }
            Err(e) => Err(self.err(format!("read error: {e}"))),
        }
    }

    fn next(&mut self) -> Result<Option<String>, MocapError> {
        let mut buf = String::new();
        while self.pending.is_empty() {
            if !self.read_line(&mut buf)? {
                return Ok(None);
            }
            self.pending
                .extend(buf.split_whitespace().map(|s| s.to_string()));
        }
        Ok(self.pending.pop_front())
    }

    fn expect_token(&mut self, what: &str) -> Result<String, MocapError> {
        self.next()?
            .ok_or_else(|| self.err(format!("unexpected end of file, expected {what}")))
    }

    fn number(&mut self, what: &str) -> Result<f64, MocapError> {
        let t = self.expect_token(what)?;
        let v: f64 = t
            .parse()
            .map_err(|_| self.err(format!("expected {what}, found {t:?}")))?;
        if !v.is_finite() {
            return Err(self.err(format!("{what} is not finite ({t:?})")));
        }
        Ok(v)
    }
}

/// Parses a BVH file from disk. `name` in errors is the path.
pub fn read_bvh(path: &std::path::Path) -> Result<(Motion, BvhInfo), MocapError> {
    let f = std::fs::File::open(path)
        .map_err(|e| MocapError::new(path.display().to_string(), format!("cannot open: {e}")))?;
    parse_bvh(std::io::BufReader::new(f), &path.display().to_string())
}

/// Parses BVH text from a string (tests, embedded clips).
pub fn parse_bvh_str(text: &str, name: &str) -> Result<(Motion, BvhInfo), MocapError> {
    parse_bvh(std::io::Cursor::new(text.as_bytes()), name)
}

/// Parses BVH from any buffered reader; `name` identifies the source in errors.
pub fn parse_bvh<R: BufRead>(reader: R, name: &str) -> Result<(Motion, BvhInfo), MocapError> {
    let mut tk = Tokens {
        reader,
        line_no: 0,
        pending: Default::default(),
        file: name.to_string(),
    };
    match tk.next()? {
        Some(t) if t.eq_ignore_ascii_case("HIERARCHY") => {}
        Some(t) => return Err(tk.err(format!("expected HIERARCHY, found {t:?}"))),
        None => return Err(tk.err("empty file")),
    }
    let mut names: Vec<String> = Vec::new();
    let mut parents: Vec<Option<usize>> = Vec::new();
    let mut offsets: Vec<DVec3> = Vec::new();
    let mut channels: Vec<Vec<Channel>> = Vec::new();
    // Stack of open joints; `None` marks an open End Site.
    let mut stack: Vec<usize> = Vec::new();
    let mut expecting_brace = false;
    loop {
        let Some(t) = tk.next()? else {
            return Err(tk.err("unexpected end of file in HIERARCHY (no MOTION section)"));
        };
        match t.as_str() {
            "ROOT" | "JOINT" => {
                if t == "ROOT" && !stack.is_empty() {
                    return Err(tk.err("ROOT inside another joint"));
                }
                if t == "JOINT" && stack.is_empty() {
                    return Err(tk.err("JOINT outside any ROOT"));
                }
                let jn = tk.expect_token("a joint name")?;
                if names.contains(&jn) {
                    return Err(tk.err(format!("joint {jn:?} is declared twice")));
                }
                parents.push(stack.last().copied());
                names.push(jn);
                offsets.push(DVec3::ZERO);
                channels.push(Vec::new());
                stack.push(names.len() - 1);
                expecting_brace = true;
            }
            "End" => {
                let s = tk.expect_token("Site")?;
                if !s.eq_ignore_ascii_case("Site") {
                    return Err(tk.err(format!("expected 'End Site', found 'End {s}'")));
                }
                let Some(&p) = stack.last() else {
                    return Err(tk.err("End Site outside any joint"));
                };
                names.push(format!("{}{END_SITE_SUFFIX}", names[p]));
                parents.push(Some(p));
                offsets.push(DVec3::ZERO);
                channels.push(Vec::new());
                stack.push(names.len() - 1);
                expecting_brace = true;
            }
            "{" => {
                if !expecting_brace {
                    return Err(tk.err("unexpected '{'"));
                }
                expecting_brace = false;
            }
            "}" => {
                if stack.pop().is_none() {
                    return Err(tk.err("unbalanced '}'"));
                }
            }
            "OFFSET" => {
                let Some(&j) = stack.last() else {
                    return Err(tk.err("OFFSET outside any joint"));
                };
                let x = tk.number("OFFSET x")?;
                let y = tk.number("OFFSET y")?;
                let z = tk.number("OFFSET z")?;
                offsets[j] = DVec3::new(x, y, z);
            }
            "CHANNELS" => {
                let Some(&j) = stack.last() else {
                    return Err(tk.err("CHANNELS outside any joint"));
                };
                if names[j].ends_with(END_SITE_SUFFIX) {
                    return Err(tk.err("CHANNELS in an End Site"));
                }
                let n = tk.expect_token("a channel count")?;
                let n: usize = n
                    .parse()
                    .map_err(|_| tk.err(format!("bad channel count {n:?}")))?;
                if n > 6 {
                    return Err(tk.err(format!("{n} channels on joint {:?} (at most 6)", names[j])));
                }
                let mut cs = Vec::with_capacity(n);
                for _ in 0..n {
                    let c = tk.expect_token("a channel name")?;
                    let ch = Channel::parse(&c).ok_or_else(|| {
                        tk.err(format!(
                            "unknown channel {c:?} on joint {:?} (expected X/Y/Z position or rotation)",
                            names[j]
                        ))
                    })?;
                    if cs.contains(&ch) {
                        return Err(tk.err(format!(
                            "channel {} repeated on joint {:?}",
                            ch.name(),
                            names[j]
                        )));
                    }
                    cs.push(ch);
                }
                channels[j] = cs;
            }
            "MOTION" => {
                if !stack.is_empty() {
                    return Err(tk.err("MOTION before the hierarchy's braces close"));
                }
                break;
            }
            other => return Err(tk.err(format!("unexpected token {other:?} in HIERARCHY"))),
        }
    }
    if names.is_empty() {
        return Err(tk.err("no joints in HIERARCHY"));
    }
    // Header of the MOTION section.
    let t = tk.expect_token("Frames:")?;
    let frames: usize = if t.eq_ignore_ascii_case("Frames:") {
        let n = tk.expect_token("a frame count")?;
        n.parse()
            .map_err(|_| tk.err(format!("bad frame count {n:?}")))?
    } else {
        return Err(tk.err(format!("expected 'Frames:', found {t:?}")));
    };
    let t1 = tk.expect_token("Frame Time:")?;
    let t2 = tk.expect_token("Frame Time:")?;
    if !(t1.eq_ignore_ascii_case("Frame") && t2.eq_ignore_ascii_case("Time:")) {
        return Err(tk.err(format!("expected 'Frame Time:', found '{t1} {t2}'")));
    }
    let frame_time_s = tk.number("the frame time")?;
    if frame_time_s <= 0.0 {
        return Err(tk.err(format!("frame time {frame_time_s} s is not positive")));
    }
    if frames == 0 {
        return Err(tk.err("the file has zero frames"));
    }
    if !tk.pending.is_empty() {
        return Err(tk.err("unexpected text after the frame time"));
    }
    let n = names.len();
    let total: usize = channels.iter().map(|c| c.len()).sum();
    let mut translations = Vec::with_capacity(frames * n);
    let mut rotations = Vec::with_capacity(frames * n);
    let mut values: Vec<f64> = Vec::with_capacity(total);
    let mut buf = String::new();
    let mut frame = 0;
    while frame < frames {
        if !tk.read_line(&mut buf)? {
            return Err(tk.err(format!(
                "the file ends after {frame} motion lines; the header says {frames} frames"
            )));
        }
        if buf.trim().is_empty() {
            continue;
        }
        values.clear();
        for (k, tok) in buf.split_whitespace().enumerate() {
            let v: f64 = tok.parse().map_err(|_| {
                tk.err(format!(
                    "frame {frame}: value {k} ({tok:?}) is not a number"
                ))
            })?;
            values.push(v);
        }
        if values.len() != total {
            return Err(tk.err(format!(
                "frame {frame} has {} values, expected {total} (the sum of all CHANNELS)",
                values.len()
            )));
        }
        let mut k = 0;
        for j in 0..n {
            let cs = &channels[j];
            let mut pos = DVec3::ZERO;
            let mut has_pos = false;
            let mut q = DQuat::IDENTITY;
            for &c in cs {
                let v = values[k];
                if !v.is_finite() {
                    return Err(tk.err(format!(
                        "frame {frame}: channel {} of joint {:?} is not finite ({v})",
                        c.name(),
                        names[j]
                    )));
                }
                k += 1;
                match c {
                    Channel::Xposition => (pos.x, has_pos) = (v, true),
                    Channel::Yposition => (pos.y, has_pos) = (v, true),
                    Channel::Zposition => (pos.z, has_pos) = (v, true),
                    Channel::Xrotation => q *= DQuat::from_rotation_x(v.to_radians()),
                    Channel::Yrotation => q *= DQuat::from_rotation_y(v.to_radians()),
                    Channel::Zrotation => q *= DQuat::from_rotation_z(v.to_radians()),
                }
            }
            let t = match (parents[j], has_pos) {
                (None, _) => offsets[j] + pos,
                (Some(_), true) => pos,
                (Some(_), false) => offsets[j],
            };
            translations.push(t);
            rotations.push(q.normalize());
        }
        frame += 1;
    }
    // Anything but whitespace after the last frame means the header's count is wrong.
    while tk.read_line(&mut buf)? {
        if !buf.trim().is_empty() {
            return Err(tk.err(format!(
                "more motion lines than the {frames} frames the header declares"
            )));
        }
    }
    let times_s = (0..frames).map(|i| i as f64 * frame_time_s).collect();
    Ok((
        Motion {
            skeleton: Skeleton {
                names,
                parents,
                offsets,
            },
            times_s,
            translations,
            rotations,
        },
        BvhInfo {
            frame_time_s,
            channels,
        },
    ))
}
