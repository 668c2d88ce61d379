//! Preprocessing: a GREY8 or YUYV frame to the model input `[f32; S·S]` (grey/255, 0 outside
//! the image circle), through a sampling map precomputed once at start-up. No heap, no
//! allocation per frame.
//!
//! # Which geometry a frame has (decided by its size)
//!
//! - **Sensor** geometry: the frame is exactly the calibration's `width × height`. The input is
//!   the image circle's bounding square ([`CropMap`] of side `S` = [`INPUT_SIDE`]), resampled.
//! - **Crop** geometry: the frame is exactly `S × S` (and not the sensor size). It is taken to be
//!   that crop already, as `egopose sim` and `egopose render dataset` write it; it is copied
//!   (grey/255) and masked.
//! - Anything else is [`LocalError::BadFrame`]. A calibration whose sensor is itself `S × S`
//!   takes the sensor path (checked first).
//!
//! Why by size: a frame carries no geometry tag, the two producers (the camera driver and the
//! simulator) differ in size, and a mismatched size is exactly the bad input to flag.
//!
//! # Resampling (sensor geometry)
//!
//! The crop map is a scale and a shift per axis (`crop = (pixel − origin) · S/2R`), so the
//! resampling is separable: crop pixel `q` (centre at integer `q`) covers the image interval
//! `to_image(q ± ½)` of width `k = 2R/S` pixels (4 for the shipped 1024 px circle). Each output
//! sample is the area average of the image over that footprint (a box filter of width
//! `max(k, 1)`, which is bilinear interpolation when upsampling): a 4× decimation by point
//! sampling would alias the sensor's noise and fine edges that the simulated training crops,
//! rendered at `S` directly, never contain. Per axis that is at most [`MAX_TAPS`] weights;
//! `2R/S > MAX_TAPS − 1` is refused at start-up ([`PreprocessError::CircleTooLarge`]). Taps
//! beyond the sensor's edge are clamped to the edge pixel (the shipped calibration's circle runs
//! 16 px past the bottom row; those few rows repeat the last one rather than going black).
//!
//! # Mask
//!
//! Crop pixel `q` is inside when its image point `to_image(q)` is inside the image circle and
//! unprojects: the simulator's rule (`sim::render::Renderer`), so that real and simulated
//! inputs share their zeros. A disc meets each row in one interval, so the mask is stored as one
//! column span per row (a test checks it equals the per-pixel rule everywhere).
//!
//! # Pixel formats
//!
//! GREY8 uses the byte; YUYV uses its Y bytes (offsets 0 and 2 of each 4-byte `Y0 U Y1 V`) as
//! the grey level, taken as full range (0..=255) like the GREY8 training crops. A sensor set to
//! limited range (16..=235) would need its Y stretched first; that is not done here.
use crate::camera::{Calibration, CropMap};
use crate::hal::{Frame, PixelFormat};
use glam::Vec2;

use super::{INPUT_SIDE, LocalError};

/// Elements of one model input, `S · S`.
pub const INPUT_LEN: usize = INPUT_SIDE * INPUT_SIDE;

/// Most source pixels one output sample reads per axis.
pub const MAX_TAPS: usize = 8;

/// Source columns one output row of the sensor geometry reads, at most: `S` samples `k < MAX_TAPS`
/// apart, each reading at most `MAX_TAPS` (the resampler's stack line, 8 KiB).
const LINE_LEN: usize = INPUT_SIDE * MAX_TAPS;

/// Which geometry a frame was read in (see the module doc).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Geometry {
    /// The calibration's full sensor frame, resampled.
    Sensor,
    /// Already the `S × S` crop, copied.
    Crop,
}

/// Why a preprocessor cannot be built for a calibration.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum PreprocessError {
    /// The image circle is so large that an output sample would read more than [`MAX_TAPS`]
    /// source pixels per axis.
    CircleTooLarge {
        /// Source pixels per output pixel, `2R / S`.
        pixels_per_sample: f32,
    },
}

impl core::fmt::Display for PreprocessError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            PreprocessError::CircleTooLarge { pixels_per_sample } => write!(
                f,
                "image circle needs {pixels_per_sample:.2} sensor pixels per model pixel; at most {} supported",
                MAX_TAPS - 1
            ),
        }
    }
}

impl core::error::Error for PreprocessError {}

/// The weights of one output index along one axis: source indices `first .. first + len`.
#[derive(Clone, Copy, Debug, PartialEq)]
struct Taps {
    first: u32,
    len: u32,
    w: [f32; MAX_TAPS],
}

const NO_TAPS: Taps = Taps {
    first: 0,
    len: 0,
    w: [0.0; MAX_TAPS],
};

/// Area-average taps of output sample `q` on a source axis of `n` pixels, footprint centred at
/// source coordinate `centre` with width `k` (source pixels per output pixel). `None` when more
/// than [`MAX_TAPS`] are needed.
fn taps(centre: f32, k: f32, n: u32, gain: f32) -> Option<Taps> {
    let half = 0.5 * k.max(1.0);
    let (lo, hi) = (centre - half, centre + half);
    // Source pixel x covers [x − ½, x + ½].
    let x0 = libm::floorf(lo + 0.5) as i64;
    let x1 = libm::floorf(hi + 0.5) as i64;
    let last = n as i64 - 1;
    let first = x0.clamp(0, last);
    let mut t = NO_TAPS;
    t.first = first as u32;
    for x in x0..=x1 {
        let overlap = (hi.min(x as f32 + 0.5) - lo.max(x as f32 - 0.5)).max(0.0);
        if overlap <= 1e-6 * k {
            continue;
        }
        let i = (x.clamp(0, last) - first) as usize;
        if i >= MAX_TAPS {
            return None;
        }
        t.w[i] += gain * overlap / (hi - lo);
        t.len = t.len.max(i as u32 + 1);
    }
    // Trim zero weights at the front (a footprint that starts exactly on a pixel edge).
    while t.len > 0 && t.w[0] == 0.0 {
        t.w.copy_within(1.., 0);
        t.w[MAX_TAPS - 1] = 0.0;
        t.first += 1;
        t.len -= 1;
    }
    Some(t)
}

/// The precomputed sampling map of one calibration: frame → model input, without allocation.
#[derive(Clone, Debug, PartialEq)]
pub struct Preprocessor {
    sensor: (u32, u32),
    crop: CropMap,
    cols: [Taps; INPUT_SIDE],
    rows: [Taps; INPUT_SIDE],
    /// Inside columns `[start, end)` of each crop row.
    spans: [(u16, u16); INPUT_SIDE],
    /// Source columns `[x0, x1)` that each crop row's inside samples read (the resampler's line).
    lines: [(u32, u32); INPUT_SIDE],
}

impl Preprocessor {
    /// The map for `calib` (sensor size, image circle), made once at start-up.
    pub fn new(calib: &Calibration) -> Result<Preprocessor, PreprocessError> {
        let crop = CropMap::new(calib, INPUT_SIDE as u32);
        let k = 1.0 / crop.scale();
        if k > (MAX_TAPS - 1) as f32 {
            return Err(PreprocessError::CircleTooLarge {
                pixels_per_sample: k,
            });
        }
        let too_large = PreprocessError::CircleTooLarge {
            pixels_per_sample: k,
        };
        let origin = crop.origin();
        let mut cols = [NO_TAPS; INPUT_SIDE];
        let mut rows = [NO_TAPS; INPUT_SIDE];
        for q in 0..INPUT_SIDE {
            let c = crop.to_image(Vec2::splat(q as f32));
            debug_assert!((c.x - (origin.x + q as f32 * k)).abs() < 1e-2);
            cols[q] = taps(c.x, k, calib.width(), 1.0).ok_or(too_large)?;
            // The 1/255 of the input scaling rides on the row weights.
            rows[q] = taps(c.y, k, calib.height(), 1.0 / 255.0).ok_or(too_large)?;
        }
        let mut spans = [(0u16, 0u16); INPUT_SIDE];
        for (row, span) in spans.iter_mut().enumerate() {
            let inside = |col: usize| {
                let px = crop.to_image(Vec2::new(col as f32, row as f32));
                calib.is_inside_image_circle(px) && calib.unproject(px).is_some()
            };
            if let Some(a) = (0..INPUT_SIDE).find(|&c| inside(c)) {
                let b = (a..INPUT_SIDE).rev().find(|&c| inside(c)).unwrap_or(a);
                *span = (a as u16, b as u16 + 1);
            }
        }
        let mut lines = [(0u32, 0u32); INPUT_SIDE];
        for (line, &(a, b)) in lines.iter_mut().zip(&spans) {
            let inside = &cols[a as usize..b as usize];
            if let (Some(x0), Some(x1)) = (
                inside.iter().map(|t| t.first).min(),
                inside.iter().map(|t| t.first + t.len).max(),
            ) {
                *line = (x0, x1);
            }
        }
        Ok(Preprocessor {
            sensor: (calib.width(), calib.height()),
            crop,
            cols,
            rows,
            spans,
            lines,
        })
    }

    /// The crop geometry of the model input (image pixels ↔ input pixels).
    pub fn crop_map(&self) -> CropMap {
        self.crop
    }

    /// True when input pixel `(col, row)` is inside the image circle (non-zero input there).
    pub fn is_inside(&self, col: usize, row: usize) -> bool {
        row < INPUT_SIDE && {
            let (a, b) = self.spans[row];
            (a as usize..b as usize).contains(&col)
        }
    }

    /// The geometry a `width × height` frame is read in, or `None` for a size this map does not
    /// accept (module doc).
    pub fn geometry_of(&self, width: u32, height: u32) -> Option<Geometry> {
        if (width, height) == self.sensor {
            Some(Geometry::Sensor)
        } else if (width, height) == (INPUT_SIDE as u32, INPUT_SIDE as u32) {
            Some(Geometry::Crop)
        } else {
            None
        }
    }

    /// Writes the model input of `frame` into `out` (every element) and says which geometry it
    /// was read in. A frame of another size, or whose buffer, stride or YUYV width is
    /// inconsistent, is [`LocalError::BadFrame`] (`out` is then untouched).
    pub fn run(
        &self,
        frame: &Frame<'_>,
        out: &mut [f32; INPUT_LEN],
    ) -> Result<Geometry, LocalError> {
        let bad = LocalError::BadFrame {
            width: frame.width(),
            height: frame.height(),
            format: frame.format().code(),
        };
        let geometry = self.geometry_of(frame.width(), frame.height()).ok_or(bad)?;
        // A `Frame` is consistent by construction; a corrupt one has no pixels.
        if frame.is_corrupt() {
            return Err(bad);
        }
        match (geometry, frame.format()) {
            (Geometry::Crop, PixelFormat::Grey8) => self.copy_crop::<1>(frame, out),
            (Geometry::Crop, PixelFormat::Yuyv) => self.copy_crop::<2>(frame, out),
            (Geometry::Sensor, PixelFormat::Grey8) => self.resample::<1>(frame, out),
            (Geometry::Sensor, PixelFormat::Yuyv) => self.resample::<2>(frame, out),
        }
        Ok(geometry)
    }

    /// Crop geometry: `grey / 255` inside the circle, 0 outside. `STEP` is the byte distance
    /// between luma samples (1 GREY8, 2 YUYV).
    fn copy_crop<const STEP: usize>(&self, frame: &Frame<'_>, out: &mut [f32; INPUT_LEN]) {
        for (row, line) in out.chunks_exact_mut(INPUT_SIDE).enumerate() {
            let src = frame.row(row as u32);
            let (a, b) = (self.spans[row].0 as usize, self.spans[row].1 as usize);
            line[..a].fill(0.0);
            line[b..].fill(0.0);
            for (col, o) in line[a..b].iter_mut().enumerate() {
                *o = src[(a + col) * STEP] as f32 / 255.0;
            }
        }
    }

    /// Sensor geometry: separable area average (module doc), in two passes per output row.
    /// First the row taps over every source column the row's samples read (the row's `lines`
    /// range, found at start-up; contiguous, so the loop vectorises), into a stack line of at
    /// most [`LINE_LEN`] values; then each sample's
    /// column taps over that line. That is about 1 + 1/k reads per source pixel instead of the
    /// k² multiply-adds per sample of the direct double sum, in a different summation order
    /// (results agree to float rounding; a unit test compares the two).
    fn resample<const STEP: usize>(&self, frame: &Frame<'_>, out: &mut [f32; INPUT_LEN]) {
        let stride = frame.stride() as usize;
        let data = frame.data();
        let mut line_buf = [0.0f32; LINE_LEN];
        for (row, line) in out.chunks_exact_mut(INPUT_SIDE).enumerate() {
            let (a, b) = (self.spans[row].0 as usize, self.spans[row].1 as usize);
            line[..a].fill(0.0);
            line[b..].fill(0.0);
            if a >= b {
                continue;
            }
            let (x0, x1) = (self.lines[row].0 as usize, self.lines[row].1 as usize);
            let v = &mut line_buf[..x1 - x0];
            v.fill(0.0);
            let rt = &self.rows[row];
            for (i, wy) in rt.w[..rt.len as usize].iter().enumerate() {
                let start = (rt.first as usize + i) * stride + x0 * STEP;
                let src = &data[start..start + (v.len() - 1) * STEP + 1];
                for (acc, px) in v.iter_mut().zip(src.iter().step_by(STEP)) {
                    *acc += wy * *px as f32;
                }
            }
            for (o, ct) in line[a..b].iter_mut().zip(&self.cols[a..b]) {
                let at = ct.first as usize - x0;
                let taps = &v[at..at + ct.len as usize];
                *o = ct.w.iter().zip(taps).map(|(w, x)| w * x).sum();
            }
        }
    }
}

/// The checks of [`Frame::new_checked`], for frames built by hand: a frame that fails them would
/// index past its buffer.
#[cfg(test)]
mod tests {
    use super::*;

    fn sum(t: &Taps) -> f32 {
        t.w[..t.len as usize].iter().sum()
    }

    #[test]
    fn taps_are_an_area_average_that_sums_to_one() {
        // Footprint [10.0, 14.0] with k = 4: pixels 10 and 14 half-covered, 11..13 fully.
        let t = taps(12.0, 4.0, 100, 1.0).unwrap();
        assert_eq!((t.first, t.len), (10, 5));
        let want = [0.125, 0.25, 0.25, 0.25, 0.125];
        for (w, e) in t.w.iter().zip(want) {
            assert!((w - e).abs() < 1e-6, "{:?}", t.w);
        }
        // An integer-aligned unit footprint is a copy.
        let t = taps(7.0, 1.0, 100, 1.0).unwrap();
        assert_eq!((t.first, t.len, t.w[0]), (7, 1, 1.0));
        // Upsampling is linear interpolation.
        let t = taps(7.25, 0.5, 100, 1.0).unwrap();
        assert_eq!((t.first, t.len), (7, 2));
        assert!((t.w[0] - 0.75).abs() < 1e-6 && (t.w[1] - 0.25).abs() < 1e-6);
        for c in [0.3f32, 5.77, 50.5, 98.9] {
            assert!((sum(&taps(c, 4.0, 100, 1.0).unwrap()) - 1.0).abs() < 1e-5);
        }
    }

    #[test]
    fn taps_past_the_edge_fold_onto_the_edge_pixel() {
        let t = taps(99.5, 4.0, 100, 1.0).unwrap();
        assert_eq!(t.first + t.len, 100);
        assert!((sum(&t) - 1.0).abs() < 1e-6);
        assert_eq!((t.first, t.len), (98, 2));
        assert!((t.w[1] - 0.75).abs() < 1e-6, "{:?}", t.w);
        let t = taps(-3.0, 4.0, 100, 1.0).unwrap();
        assert_eq!((t.first, t.len), (0, 1));
        assert!((t.w[0] - 1.0).abs() < 1e-6);
    }

    #[test]
    fn too_many_taps_is_refused() {
        assert!(taps(50.0, 6.9, 200, 1.0).is_some());
        assert!(taps(50.5, 7.5, 200, 1.0).is_some_and(|t| t.len == 8));
        assert!(taps(50.5, 8.5, 200, 1.0).is_none());
    }

    /// The two-pass resampler gives the direct double sum of the module doc (row taps times
    /// column taps over the source) on a noisy sensor frame, GREY8 and YUYV, to float rounding.
    #[test]
    fn two_passes_equal_the_direct_area_average() {
        let calib = Calibration::default_egowholemocap();
        let pre = Preprocessor::new(&calib).unwrap();
        let (w, h) = (calib.width() as usize, calib.height() as usize);
        let mut seed = 12345u32;
        let grey: Vec<u8> = (0..w * h)
            .map(|_| {
                seed = seed.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
                (seed >> 24) as u8
            })
            .collect();
        let mut yuyv = vec![0u8; 2 * w * h];
        for (i, &g) in grey.iter().enumerate() {
            yuyv[2 * i] = g;
            yuyv[2 * i + 1] = 255 - g;
        }
        let mut direct = vec![0.0f32; INPUT_LEN];
        for row in 0..INPUT_SIDE {
            let (rt, (a, b)) = (&pre.rows[row], pre.spans[row]);
            for col in a as usize..b as usize {
                let ct = &pre.cols[col];
                let mut acc = 0.0f64;
                for i in 0..rt.len as usize {
                    for j in 0..ct.len as usize {
                        let px = grey[(rt.first as usize + i) * w + ct.first as usize + j];
                        acc += rt.w[i] as f64 * ct.w[j] as f64 * px as f64;
                    }
                }
                direct[row * INPUT_SIDE + col] = acc as f32;
            }
        }
        for (format, data, stride) in [
            (PixelFormat::Grey8, &grey, w),
            (PixelFormat::Yuyv, &yuyv, 2 * w),
        ] {
            let frame =
                Frame::new_checked(0, 0, w as u32, h as u32, stride as u32, format, data).unwrap();
            let mut out = Box::new([0.0f32; INPUT_LEN]);
            assert_eq!(pre.run(&frame, &mut out), Ok(Geometry::Sensor));
            let worst = out
                .iter()
                .zip(&direct)
                .map(|(a, b)| (a - b).abs())
                .fold(0.0f32, f32::max);
            assert!(worst < 1e-6, "{format:?}: worst {worst}");
            assert!(out.iter().any(|&v| v > 0.3), "{format:?}: an empty input");
        }
    }
}
