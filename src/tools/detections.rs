//! Any detector's per-frame output as the local model (`egopose replay --detections FILE`), and
//! the shipped model's output written in the same form (`--write-detections FILE`).
//!
//! GlobalEgoMocap runs its optimisation on Mo2Cap2's saved outputs; this is the same door: a
//! researcher's own 2D + depth detector, run offline on a recording's frames, replayed through
//! egopose's segment solves and fusion. The file (`docs/detections.md`):
//!
//! ```text
//! frame,t_ns,j0_u,j0_v,j0_depth,j0_conf,...,j14_u,j14_v,j14_depth,j14_conf
//! 0,0,655.2,301.7,0.2213,0.93,...
//! ```
//!
//! One row per frame the detector ran on, in strictly increasing `frame` (the recording's frame
//! sequence number) with the frame's `t_ns`; joints in the Mo2Cap2 order
//! ([`crate::skeleton::Joint`]): `u, v` pixels of the calibration's sensor image (pixel centres
//! at integers), `depth` metres from the camera centre (`|p_cam|`, not z), `conf` in `[0, 1]`.
//! A joint the detector did not find has `conf` 0 (its other fields are then not read, and may
//! be `nan`). A found joint needs finite `u, v` and a positive depth.
//!
//! Optionally 15 more columns `j0_vis,...,j14_vis` after the last joint: the detector's
//! P(joint visible) in `[0, 1]` (the shipped model's visibility head writes them), which the
//! records then carry as their `visibility`. Without them every joint reads 1.
//!
//! [`DetectionsModel`] turns a row into the model outputs the pipeline decodes: per joint a
//! Gaussian heatmap of the CNN's training width ([`SIGMA_CELLS`], fixed: nothing about the
//! truth) centred on the joint, scaled so that its highest cell is `conf` (what the decoder
//! reads back as the confidence), and the depth. The decoder's log-parabola peak is exact for a
//! sampled Gaussian, so the pipeline sees the file's pixels, depths and confidences again
//! (within 1e-3 px; `tests/detections.rs`). A frame without a row is the model's runtime failure
//! (`invalid:model_failure`). The records' confidences are the file's (no calibration map).
//!
//! **Heatmaps instead of drawn Gaussians** (`--heatmaps FILE.npy` beside `--detections`): a
//! `<f4` array of shape `[N, 15, 64, 64]`, row `i` the heatmaps of the CSV's row `i` (the
//! model's own maps, on the contract's S/4 grid of the 256 crop). The pipeline then decodes
//! those maps: pixels and confidences come from them (the CSV's `u, v, conf` are not read), the
//! depths from the CSV, and the solver's heatmap term sees the detector's real uncertainty.
//! Rows are read from the file one frame at a time. `--write-heatmaps FILE.npy` beside
//! `--write-detections` writes the shipped model's maps in that form ([`CaptureDetections`]).

use std::collections::HashMap;
use std::fmt::Write as _;
use std::path::Path;

use glam::Vec2;

use crate::camera::{Calibration, CropMap};
use crate::hal::Frame;
use crate::local::decode::{Decoder, LocalPose, crop_to_heatmap};
use crate::local::{HEATMAP_SIDE, INPUT_SIDE, J, LocalError, LocalModel, LocalOutput};

/// Heatmap width the rows are drawn with, cells: the shipped CNN's training targets' (docs/
/// dataset.md), so the solver's heatmap term sees maps of the shape it was tuned on.
pub const SIGMA_CELLS: f32 = 1.5;

/// Columns: frame, t_ns and four per joint.
pub const NUM_COLUMNS: usize = 2 + 4 * J;
/// Columns of a file with the optional visibility block (`j0_vis..j14_vis` at the end).
pub const NUM_COLUMNS_WITH_VISIBILITY: usize = NUM_COLUMNS + J;

/// One detector output: `[u, v, depth, conf]` per joint, and P(visible).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DetectionRow {
    /// The frame's sequence number.
    pub frame: u64,
    /// The frame's time, ns.
    pub t_ns: i64,
    /// Per joint `[u px, v px, depth m, conf]`.
    pub joints: [[f32; 4]; J],
    /// Per joint P(visible) in `[0, 1]` (1 for a file without the visibility columns).
    pub visibility: [f32; J],
}

impl DetectionRow {
    /// The row of a decoded pose (pixels, `|p_cam|` as depth, confidence).
    pub fn from_pose(frame: u64, t_ns: i64, pose: &LocalPose) -> DetectionRow {
        DetectionRow {
            frame,
            t_ns,
            joints: core::array::from_fn(|j| {
                let [u, v] = pose.pixels[j];
                let p = glam::Vec3::from(pose.joints_cam[j]);
                [u, v, p.length(), pose.confidence[j]]
            }),
            visibility: pose.visibility,
        }
    }
}

/// The header line (no line end).
pub fn header() -> String {
    let mut h = String::from("frame,t_ns");
    for j in 0..J {
        let _ = write!(h, ",j{j}_u,j{j}_v,j{j}_depth,j{j}_conf");
    }
    h
}

/// The header line with the optional visibility columns (what [`write_detections`] writes).
pub fn header_with_visibility() -> String {
    let mut h = header();
    for j in 0..J {
        let _ = write!(h, ",j{j}_vis");
    }
    h
}

fn column_name(i: usize) -> String {
    match i {
        0 => "frame".into(),
        1 => "t_ns".into(),
        _ if i >= NUM_COLUMNS => format!("j{}_vis", i - NUM_COLUMNS),
        _ => {
            let j = (i - 2) / 4;
            let f = ["u", "v", "depth", "conf"][(i - 2) % 4];
            format!("j{j}_{f}")
        }
    }
}

/// A detections file that could not be read: file, 1-based line and column (0: the whole
/// file or line), what is wrong (the pose CSV's error type, with this format's column names).
pub type DetectionsError = crate::device::csv::CsvError;

/// Reads a detections file.
pub fn read_detections(path: &Path) -> Result<Vec<DetectionRow>, DetectionsError> {
    let (text, name) = crate::device::csv::read_text(path, column_name)?;
    parse_detections(&text, &name)
}

/// Parses a detections file's text; `file` names it in errors.
pub fn parse_detections(text: &str, file: &str) -> Result<Vec<DetectionRow>, DetectionsError> {
    let err = |line: usize, column: usize, message: String| DetectionsError {
        file: file.to_string(),
        line,
        column,
        message,
        column_names: column_name,
    };
    let mut lines = crate::device::csv::numbered_lines(text);
    let (_, h) = lines.next().unwrap_or((1, ""));
    let columns = if h == header_with_visibility() {
        NUM_COLUMNS_WITH_VISIBILITY
    } else {
        crate::device::csv::check_header(h, &header(), err)?;
        NUM_COLUMNS
    };
    let mut rows: Vec<DetectionRow> = Vec::new();
    let mut lines = lines.peekable();
    while let Some((n, l)) = lines.next() {
        if l.is_empty() && lines.peek().is_none() {
            break; // the final newline
        }
        let fields: Vec<&str> = l.split(',').collect();
        if fields.len() != columns {
            return Err(err(
                n,
                0,
                format!("{} fields, expected {columns}", fields.len()),
            ));
        }
        let frame: u64 = fields[0]
            .parse()
            .map_err(|_| err(n, 1, format!("{:?} is not a frame number", fields[0])))?;
        let t_ns: i64 = fields[1]
            .parse()
            .map_err(|_| err(n, 2, format!("{:?} is not a time in ns", fields[1])))?;
        if let Some(prev) = rows.last()
            && frame <= prev.frame
        {
            return Err(err(
                n,
                1,
                format!(
                    "frame {frame} after frame {}: rows must increase",
                    prev.frame
                ),
            ));
        }
        let mut joints = [[0.0f32; 4]; J];
        for (j, joint) in joints.iter_mut().enumerate() {
            let col = 2 + 4 * j;
            let num = |k: usize| -> Result<f32, DetectionsError> {
                let s = fields[col + k].trim();
                s.parse::<f32>()
                    .map_err(|_| err(n, col + k + 1, format!("{s:?} is not a number")))
            };
            let conf = num(3)?;
            if !(0.0..=1.0).contains(&conf) {
                return Err(err(
                    n,
                    col + 4,
                    format!("confidence {conf} is not in [0, 1]"),
                ));
            }
            if conf == 0.0 {
                continue; // not found: the rest is not read
            }
            let (u, v, depth) = (num(0)?, num(1)?, num(2)?);
            if !u.is_finite() {
                return Err(err(n, col + 1, format!("u {u} of a found joint")));
            }
            if !v.is_finite() {
                return Err(err(n, col + 2, format!("v {v} of a found joint")));
            }
            if !(depth.is_finite() && depth > 0.0) {
                return Err(err(
                    n,
                    col + 3,
                    format!("depth {depth} of a found joint is not a positive distance"),
                ));
            }
            *joint = [u, v, depth, conf];
        }
        let mut visibility = [1.0f32; J];
        if columns == NUM_COLUMNS_WITH_VISIBILITY {
            for (j, vis) in visibility.iter_mut().enumerate() {
                let col = NUM_COLUMNS + j;
                let s = fields[col].trim();
                *vis = s
                    .parse::<f32>()
                    .map_err(|_| err(n, col + 1, format!("{s:?} is not a number")))?;
                if !(0.0..=1.0).contains(vis) {
                    return Err(err(
                        n,
                        col + 1,
                        format!("visibility {vis} is not in [0, 1]"),
                    ));
                }
            }
        }
        rows.push(DetectionRow {
            frame,
            t_ns,
            joints,
            visibility,
        });
    }
    Ok(rows)
}

/// Writes `rows` as a detections file with the visibility columns (floats printed shortest
/// round-trip).
pub fn write_detections<W: std::io::Write>(mut w: W, rows: &[DetectionRow]) -> std::io::Result<()> {
    writeln!(w, "{}", header_with_visibility())?;
    let mut line = String::new();
    for r in rows {
        line.clear();
        let _ = write!(line, "{},{}", r.frame, r.t_ns);
        for [u, v, d, c] in r.joints {
            let _ = write!(line, ",{u},{v},{d},{c}");
        }
        for p in r.visibility {
            let _ = write!(line, ",{p}");
        }
        writeln!(w, "{line}")?;
    }
    Ok(())
}

/// The rows of a detections file as a local model (module doc).
pub struct DetectionsModel {
    rows: Vec<DetectionRow>,
    by_frame: HashMap<u64, usize>,
    crop: CropMap,
    heatmaps: Option<crate::tools::npy::F32Rows>,
}

impl DetectionsModel {
    /// The model of `rows` for `calib`'s camera.
    pub fn new(rows: Vec<DetectionRow>, calib: &Calibration) -> DetectionsModel {
        let by_frame = rows.iter().enumerate().map(|(i, r)| (r.frame, i)).collect();
        DetectionsModel {
            rows,
            by_frame,
            crop: CropMap::new(calib, INPUT_SIDE as u32),
            heatmaps: None,
        }
    }

    /// Takes each frame's heatmaps from `maps` (row `i` for the CSV's row `i`) instead of
    /// drawing them (module doc); `maps` must have one row per CSV row.
    pub fn with_heatmaps(
        mut self,
        maps: crate::tools::npy::F32Rows,
        file: &str,
    ) -> Result<DetectionsModel, String> {
        if maps.rows() != self.rows.len() {
            return Err(format!(
                "{file}: {} heatmap rows for {} detection rows (one per row, in order)",
                maps.rows(),
                self.rows.len()
            ));
        }
        self.heatmaps = Some(maps);
        Ok(self)
    }

    /// Checks the rows against a recording's frames `(seq, t_ns)`: every row names a frame
    /// there, at its time. `Ok` gives how many frames have no row.
    pub fn check_frames(
        &self,
        frames: impl Iterator<Item = (u64, i64)>,
        file: &str,
    ) -> Result<usize, DetectionsError> {
        let mut times: HashMap<u64, i64> = HashMap::new();
        for (s, t) in frames {
            times.entry(s).or_insert(t);
        }
        for (i, r) in self.rows.iter().enumerate() {
            let line = i + 2;
            let e = |column, message| DetectionsError {
                file: file.to_string(),
                line,
                column,
                message,
                column_names: column_name,
            };
            match times.get(&r.frame) {
                None => return Err(e(1, format!("frame {} is not in the recording", r.frame))),
                Some(t) if *t != r.t_ns => {
                    return Err(e(
                        2,
                        format!(
                            "frame {} is at t_ns {t} in the recording, not {}",
                            r.frame, r.t_ns
                        ),
                    ));
                }
                Some(_) => {}
            }
        }
        Ok(times
            .keys()
            .filter(|s| !self.by_frame.contains_key(s))
            .count())
    }
}

/// Draws a Gaussian of width [`SIGMA_CELLS`] centred at heatmap coordinates `c` whose highest
/// cell is `top`.
fn draw(map: &mut [f32], c: Vec2, top: f32) {
    let w = HEATMAP_SIDE as i32;
    let r = libm::ceilf(4.0 * SIGMA_CELLS) as i32;
    let inv = 1.0 / (2.0 * SIGMA_CELLS * SIGMA_CELLS);
    let reach = (r + 1) as f32;
    if !(c.x > -reach && c.x < w as f32 + reach && c.y > -reach && c.y < w as f32 + reach) {
        return; // no cell within the Gaussian's support: nothing to draw (conf reads 0)
    }
    let (cx, cy) = (libm::roundf(c.x) as i32, libm::roundf(c.y) as i32);
    let g = |col: i32, row: i32| {
        let (dx, dy) = (col as f32 - c.x, row as f32 - c.y);
        libm::expf(-(dx * dx + dy * dy) * inv)
    };
    // The highest cell inside the map (the centre's nearest, clamped to the map).
    let best = g(cx.clamp(0, w - 1), cy.clamp(0, w - 1));
    if best <= 0.0 {
        return;
    }
    let scale = top / best;
    for row in (cy - r).max(0)..(cy + r + 1).min(w) {
        for col in (cx - r).max(0)..(cx + r + 1).min(w) {
            map[(row * w + col) as usize] = scale * g(col, row);
        }
    }
}

impl LocalModel for DetectionsModel {
    fn infer(&mut self, frame: &Frame<'_>, out: &mut LocalOutput) -> Result<(), LocalError> {
        let Some(&i) = self.by_frame.get(&frame.seq()) else {
            return Err(LocalError::Runtime);
        };
        let row = &self.rows[i];
        // A row's confidence is in its heatmap (drawn at that peak, or the detector's own map);
        // its visibility is the file's (1 without the visibility columns).
        out.visibility = row.visibility;
        if let Some(maps) = &mut self.heatmaps {
            if let Err(e) = maps.read_row(i, &mut out.heatmaps) {
                log::warn!("{e}");
                return Err(LocalError::Runtime);
            }
            for j in 0..J {
                let depth = row.joints[j][2];
                out.depth_m[j] = if depth.is_finite() { depth } else { 0.0 };
            }
            return Ok(());
        }
        out.heatmaps.fill(0.0);
        let cells = HEATMAP_SIDE * HEATMAP_SIDE;
        for j in 0..J {
            let [u, v, depth, conf] = row.joints[j];
            out.depth_m[j] = if conf > 0.0 { depth } else { 0.0 };
            if conf > 0.0 {
                let h = crop_to_heatmap(self.crop.to_crop(Vec2::new(u, v)));
                draw(&mut out.heatmaps[j * cells..(j + 1) * cells], h, conf);
            }
        }
        Ok(())
    }
}

/// Wraps a model and keeps each frame's decoded output as a [`DetectionRow`] (the raw peaks
/// as confidences), for `--write-detections`.
pub struct CaptureDetections<M> {
    inner: M,
    decoder: Decoder,
    pose: LocalPose,
    /// The rows so far.
    pub rows: std::rc::Rc<std::cell::RefCell<Vec<DetectionRow>>>,
    /// Where each row's heatmaps go (`--write-heatmaps`), and the first write error.
    pub heatmaps: std::rc::Rc<std::cell::RefCell<HeatmapSink>>,
}

/// The heatmap file of [`CaptureDetections`], if any, and the first error writing it.
#[derive(Default)]
pub struct HeatmapSink {
    /// The writer.
    pub writer: Option<crate::tools::npy::F32RowWriter>,
    /// The first write error (later rows are not written).
    pub error: Option<crate::tools::npy::NpyError>,
}

impl<M: LocalModel> CaptureDetections<M> {
    /// Captures `inner`'s outputs, decoded for `calib`.
    pub fn new(inner: M, calib: &Calibration) -> Self {
        CaptureDetections {
            inner,
            decoder: Decoder::new(calib),
            pose: LocalPose::zeroed(),
            rows: Default::default(),
            heatmaps: Default::default(),
        }
    }
}

impl<M: LocalModel> LocalModel for CaptureDetections<M> {
    fn infer(&mut self, frame: &Frame<'_>, out: &mut LocalOutput) -> Result<(), LocalError> {
        self.inner.infer(frame, out)?;
        if self.decoder.decode(out, &mut self.pose).is_ok() {
            self.rows.borrow_mut().push(DetectionRow::from_pose(
                frame.seq(),
                frame.t_ns(),
                &self.pose,
            ));
            let mut sink = self.heatmaps.borrow_mut();
            let sink = &mut *sink;
            if let (Some(w), None) = (&mut sink.writer, &sink.error)
                && let Err(e) = w.push(&out.heatmaps)
            {
                sink.error = Some(e);
            }
        }
        Ok(())
    }

    fn confidence_map(&self) -> Option<&crate::local::ConfidenceMap> {
        self.inner.confidence_map()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row_text(frame: u64, t: i64, joint0: &str) -> String {
        let mut s = format!("{frame},{t},{joint0}");
        for _ in 1..J {
            s.push_str(",600,500,0.5,0.9");
        }
        s
    }

    #[test]
    fn a_file_round_trips_and_bad_ones_name_line_and_column() {
        let good = format!(
            "{}\n{}\n{}\n",
            header(),
            row_text(3, 120, "640.5,512.25,0.3,1"),
            row_text(4, 160, "nan,nan,nan,0")
        );
        let mut rows = parse_detections(&good, "d.csv").unwrap();
        assert_eq!(rows.len(), 2);
        assert_eq!(rows[0].joints[0], [640.5, 512.25, 0.3, 1.0]);
        assert_eq!(rows[1].joints[0], [0.0; 4]);
        // Without the visibility columns every joint reads 1.
        assert_eq!(rows[0].visibility, [1.0; J]);
        rows[1].visibility[14] = 0.125;
        let mut buf = vec![];
        write_detections(&mut buf, &rows).unwrap();
        let text = std::str::from_utf8(&buf).unwrap();
        assert!(text.starts_with(&header_with_visibility()), "{text}");
        assert!(header_with_visibility().ends_with(",j13_vis,j14_vis"));
        assert_eq!(parse_detections(text, "w.csv").unwrap(), rows);
        // A visibility out of range names its column.
        let bad_vis = text.replacen(",0.125\n", ",1.25\n", 1);
        assert_eq!(
            parse_detections(&bad_vis, "w.csv").unwrap_err().to_string(),
            "w.csv:3: column 77 (j14_vis): visibility 1.25 is not in [0, 1]"
        );
        let short = format!(
            "{}\n{}\n",
            header_with_visibility(),
            row_text(3, 0, "1,2,3,1")
        );
        assert_eq!(
            parse_detections(&short, "w.csv").unwrap_err().to_string(),
            "w.csv:2: 62 fields, expected 77"
        );
        let bad = |body: String| {
            parse_detections(&format!("{}\n{body}\n", header()), "d.csv")
                .unwrap_err()
                .to_string()
        };
        assert_eq!(
            bad(row_text(3, 0, "1,2,0.3,1.5")),
            "d.csv:2: column 6 (j0_conf): confidence 1.5 is not in [0, 1]"
        );
        assert_eq!(
            bad(row_text(3, 0, "1,2,-0.3,0.5")),
            "d.csv:2: column 5 (j0_depth): depth -0.3 of a found joint is not a positive distance"
        );
        assert_eq!(
            bad(row_text(3, 0, "1,x,0.3,0.5")),
            "d.csv:2: column 4 (j0_v): \"x\" is not a number"
        );
        assert_eq!(
            bad(format!(
                "{}\n{}",
                row_text(3, 0, "1,2,3,1"),
                row_text(3, 40, "1,2,3,1")
            )),
            "d.csv:3: column 1 (frame): frame 3 after frame 3: rows must increase"
        );
        assert_eq!(bad("1,2,3".into()), "d.csv:2: 3 fields, expected 62");
        let e = parse_detections("frame,t,j0_u\n", "d.csv").unwrap_err();
        assert_eq!(
            e.to_string(),
            "d.csv:1: column 2 (t_ns): header has \"t\", expected \"t_ns\""
        );
    }
}
