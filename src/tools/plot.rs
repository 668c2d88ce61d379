//! Plot helpers on a [`Canvas`] (std): a 5x7 bitmap font for labels and a data-to-pixel
//! [`Axes`] with ticks, polylines and a legend. Enough for the evaluation figures, no
//! dependency (a plotting crate would pull in a font rasteriser for a few labels).
//!
//! The font holds digits, upper-case letters (lower case is drawn as upper case) and
//! `. , - + % / ( ) : = _ ^ < > ' #`; anything else draws as `?`.

use crate::tools::viz::{Canvas, Rgb};

/// Glyph width and height, pixels (at scale 1), and the advance between characters.
pub const GLYPH_W: u32 = 5;
/// Glyph height.
pub const GLYPH_H: u32 = 7;
/// Horizontal advance per character.
pub const ADVANCE: u32 = 6;

/// The 7 rows of a glyph, bit 4 the leftmost column.
fn glyph(c: char) -> [u8; 7] {
    match c.to_ascii_uppercase() {
        '0' => [0x0E, 0x11, 0x13, 0x15, 0x19, 0x11, 0x0E],
        '1' => [0x04, 0x0C, 0x04, 0x04, 0x04, 0x04, 0x0E],
        '2' => [0x0E, 0x11, 0x01, 0x02, 0x04, 0x08, 0x1F],
        '3' => [0x1F, 0x02, 0x04, 0x02, 0x01, 0x11, 0x0E],
        '4' => [0x02, 0x06, 0x0A, 0x12, 0x1F, 0x02, 0x02],
        '5' => [0x1F, 0x10, 0x1E, 0x01, 0x01, 0x11, 0x0E],
        '6' => [0x06, 0x08, 0x10, 0x1E, 0x11, 0x11, 0x0E],
        '7' => [0x1F, 0x01, 0x02, 0x04, 0x08, 0x08, 0x08],
        '8' => [0x0E, 0x11, 0x11, 0x0E, 0x11, 0x11, 0x0E],
        '9' => [0x0E, 0x11, 0x11, 0x0F, 0x01, 0x02, 0x0C],
        'A' => [0x0E, 0x11, 0x11, 0x11, 0x1F, 0x11, 0x11],
        'B' => [0x1E, 0x11, 0x11, 0x1E, 0x11, 0x11, 0x1E],
        'C' => [0x0E, 0x11, 0x10, 0x10, 0x10, 0x11, 0x0E],
        'D' => [0x1C, 0x12, 0x11, 0x11, 0x11, 0x12, 0x1C],
        'E' => [0x1F, 0x10, 0x10, 0x1E, 0x10, 0x10, 0x1F],
        'F' => [0x1F, 0x10, 0x10, 0x1E, 0x10, 0x10, 0x10],
        'G' => [0x0E, 0x11, 0x10, 0x17, 0x11, 0x11, 0x0F],
        'H' => [0x11, 0x11, 0x11, 0x1F, 0x11, 0x11, 0x11],
        'I' => [0x0E, 0x04, 0x04, 0x04, 0x04, 0x04, 0x0E],
        'J' => [0x07, 0x02, 0x02, 0x02, 0x02, 0x12, 0x0C],
        'K' => [0x11, 0x12, 0x14, 0x18, 0x14, 0x12, 0x11],
        'L' => [0x10, 0x10, 0x10, 0x10, 0x10, 0x10, 0x1F],
        'M' => [0x11, 0x1B, 0x15, 0x15, 0x11, 0x11, 0x11],
        'N' => [0x11, 0x11, 0x19, 0x15, 0x13, 0x11, 0x11],
        'O' => [0x0E, 0x11, 0x11, 0x11, 0x11, 0x11, 0x0E],
        'P' => [0x1E, 0x11, 0x11, 0x1E, 0x10, 0x10, 0x10],
        'Q' => [0x0E, 0x11, 0x11, 0x11, 0x15, 0x12, 0x0D],
        'R' => [0x1E, 0x11, 0x11, 0x1E, 0x14, 0x12, 0x11],
        'S' => [0x0F, 0x10, 0x10, 0x0E, 0x01, 0x01, 0x1E],
        'T' => [0x1F, 0x04, 0x04, 0x04, 0x04, 0x04, 0x04],
        'U' => [0x11, 0x11, 0x11, 0x11, 0x11, 0x11, 0x0E],
        'V' => [0x11, 0x11, 0x11, 0x11, 0x11, 0x0A, 0x04],
        'W' => [0x11, 0x11, 0x11, 0x15, 0x15, 0x15, 0x0A],
        'X' => [0x11, 0x11, 0x0A, 0x04, 0x0A, 0x11, 0x11],
        'Y' => [0x11, 0x11, 0x11, 0x0A, 0x04, 0x04, 0x04],
        'Z' => [0x1F, 0x01, 0x02, 0x04, 0x08, 0x10, 0x1F],
        ' ' => [0; 7],
        '.' => [0, 0, 0, 0, 0, 0x0C, 0x0C],
        ',' => [0, 0, 0, 0, 0x0C, 0x04, 0x08],
        '-' => [0, 0, 0, 0x1F, 0, 0, 0],
        '+' => [0, 0x04, 0x04, 0x1F, 0x04, 0x04, 0],
        '%' => [0x18, 0x19, 0x02, 0x04, 0x08, 0x13, 0x03],
        '/' => [0, 0x01, 0x02, 0x04, 0x08, 0x10, 0],
        '(' => [0x02, 0x04, 0x08, 0x08, 0x08, 0x04, 0x02],
        ')' => [0x08, 0x04, 0x02, 0x02, 0x02, 0x04, 0x08],
        ':' => [0, 0x0C, 0x0C, 0, 0x0C, 0x0C, 0],
        '=' => [0, 0, 0x1F, 0, 0x1F, 0, 0],
        '_' => [0, 0, 0, 0, 0, 0, 0x1F],
        '^' => [0x04, 0x0A, 0x11, 0, 0, 0, 0],
        '<' => [0x02, 0x04, 0x08, 0x10, 0x08, 0x04, 0x02],
        '>' => [0x08, 0x04, 0x02, 0x01, 0x02, 0x04, 0x08],
        '\'' => [0x04, 0x04, 0x08, 0, 0, 0, 0],
        '#' => [0x0A, 0x0A, 0x1F, 0x0A, 0x1F, 0x0A, 0x0A],
        _ => [0x0E, 0x11, 0x01, 0x02, 0x04, 0, 0x04],
    }
}

/// Draws `s` with its top-left corner at pixel `(x, y)`, each font pixel `scale` pixels wide.
/// Returns the width drawn.
pub fn text(canvas: &mut Canvas, x: i64, y: i64, s: &str, scale: u32, c: Rgb) -> u32 {
    let mut cx = x;
    for ch in s.chars() {
        let g = glyph(ch);
        for (row, bits) in g.iter().enumerate() {
            for col in 0..GLYPH_W {
                if bits & (0x10 >> col) != 0 {
                    for dy in 0..scale {
                        for dx in 0..scale {
                            canvas.put(
                                cx + (col * scale + dx) as i64,
                                y + (row as u32 * scale + dy) as i64,
                                c,
                            );
                        }
                    }
                }
            }
        }
        cx += (ADVANCE * scale) as i64;
    }
    (cx - x) as u32
}

/// Width in pixels of `s` drawn by [`text`].
pub fn text_width(s: &str, scale: u32) -> u32 {
    s.chars().count() as u32 * ADVANCE * scale
}

/// A "nice" tick step (1, 2 or 5 times a power of ten) giving about `n` ticks over `range`.
pub fn nice_step(range: f64, n: usize) -> f64 {
    if !(range.is_finite() && range > 0.0) {
        return 1.0;
    }
    let raw = range / n.max(1) as f64;
    let p = 10f64.powf(raw.log10().floor());
    let m = raw / p;
    let k = if m < 1.5 {
        1.0
    } else if m < 3.5 {
        2.0
    } else if m < 7.5 {
        5.0
    } else {
        10.0
    };
    k * p
}

/// A rectangle of the canvas mapped to data coordinates (`y` up).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Axes {
    /// Left edge, pixels.
    pub left: f32,
    /// Top edge, pixels.
    pub top: f32,
    /// Width, pixels.
    pub width: f32,
    /// Height, pixels.
    pub height: f32,
    /// Data x at the left edge.
    pub x_min: f64,
    /// Data x at the right edge.
    pub x_max: f64,
    /// Data y at the bottom edge.
    pub y_min: f64,
    /// Data y at the top edge.
    pub y_max: f64,
}

impl Axes {
    /// The pixel of data point `(x, y)`.
    pub fn px(&self, x: f64, y: f64) -> [f32; 2] {
        let u = self.left as f64 + (x - self.x_min) / (self.x_max - self.x_min) * self.width as f64;
        let v = self.top as f64 + (self.y_max - y) / (self.y_max - self.y_min) * self.height as f64;
        [u as f32, v as f32]
    }

    /// Widens the data ranges so that one unit is as long in x as in y (a map).
    pub fn equal_aspect(mut self) -> Axes {
        let (dx, dy) = (self.x_max - self.x_min, self.y_max - self.y_min);
        let per_px = (dx / self.width as f64).max(dy / self.height as f64);
        let (cx, cy) = (
            0.5 * (self.x_min + self.x_max),
            0.5 * (self.y_min + self.y_max),
        );
        let (hx, hy) = (
            0.5 * per_px * self.width as f64,
            0.5 * per_px * self.height as f64,
        );
        self.x_min = cx - hx;
        self.x_max = cx + hx;
        self.y_min = cy - hy;
        self.y_max = cy + hy;
        self
    }

    /// The frame and grid lines with tick labels every "nice" step (`x_unit`/`y_unit` are
    /// appended to the last label of each axis).
    pub fn draw_frame(&self, canvas: &mut Canvas, x_unit: &str, y_unit: &str) {
        let grid: Rgb = [225, 225, 225];
        let ink: Rgb = [60, 60, 60];
        let sx = nice_step(self.x_max - self.x_min, 6);
        let sy = nice_step(self.y_max - self.y_min, 5);
        let fmt = |v: f64, step: f64| {
            let digits = if step >= 1.0 {
                0
            } else {
                (-step.log10()).ceil() as usize
            };
            format!("{v:.digits$}")
        };
        let mut x = (self.x_min / sx).ceil() * sx;
        while x <= self.x_max + 1e-9 * sx {
            let [u, _] = self.px(x, self.y_min);
            canvas.line([u, self.top], [u, self.top + self.height], 1.0, grid);
            let label = fmt(x, sx);
            let last = x + sx > self.x_max + 1e-9 * sx;
            let label = if last {
                format!("{label} {x_unit}")
            } else {
                label
            };
            let w = text_width(&label, 1) as f32;
            let lx = if last {
                (u - w).min(u - 0.5 * w)
            } else {
                u - 0.5 * w
            };
            text(
                canvas,
                lx as i64,
                (self.top + self.height + 4.0) as i64,
                &label,
                1,
                ink,
            );
            x += sx;
        }
        let mut y = (self.y_min / sy).ceil() * sy;
        while y <= self.y_max + 1e-9 * sy {
            let [_, v] = self.px(self.x_min, y);
            canvas.line([self.left, v], [self.left + self.width, v], 1.0, grid);
            let label = fmt(y, sy);
            let w = text_width(&label, 1) as f32;
            text(
                canvas,
                (self.left - w - 4.0) as i64,
                (v - 3.0) as i64,
                &label,
                1,
                ink,
            );
            y += sy;
        }
        text(
            canvas,
            (self.left - text_width(y_unit, 1) as f32 - 4.0).max(0.0) as i64,
            (self.top - 12.0) as i64,
            y_unit,
            1,
            ink,
        );
        let (l, t, r, b) = (
            self.left,
            self.top,
            self.left + self.width,
            self.top + self.height,
        );
        for (a, bb) in [
            ([l, t], [r, t]),
            ([r, t], [r, b]),
            ([r, b], [l, b]),
            ([l, b], [l, t]),
        ] {
            canvas.line(a, bb, 1.0, ink);
        }
    }

    /// A polyline through the data points, broken at non-finite ones and clipped to the axes.
    pub fn polyline<I>(&self, canvas: &mut Canvas, points: I, thickness: f32, c: Rgb)
    where
        I: IntoIterator<Item = (f64, f64)>,
    {
        let clip = |[u, v]: [f32; 2]| {
            [
                u.clamp(self.left, self.left + self.width),
                v.clamp(self.top, self.top + self.height),
            ]
        };
        let mut prev: Option<[f32; 2]> = None;
        for (x, y) in points {
            if !(x.is_finite() && y.is_finite()) {
                prev = None;
                continue;
            }
            let p = clip(self.px(x, y));
            if let Some(a) = prev {
                canvas.line(a, p, thickness, c);
            }
            prev = Some(p);
        }
    }
}

/// A legend: a colour swatch and a label per entry, one line each, from `(x, y)`.
/// The entries sit on a white box so that they stay readable over curves.
pub fn legend(canvas: &mut Canvas, x: i64, y: i64, entries: &[(&str, Rgb)]) {
    let w = entries
        .iter()
        .map(|(l, _)| text_width(l, 1))
        .max()
        .unwrap_or(0) as i64
        + 26;
    for row in y - 2..y + 12 * entries.len() as i64 {
        for col in x - 2..x + w {
            canvas.put(col, row, [255, 255, 255]);
        }
    }
    for (k, (label, c)) in entries.iter().enumerate() {
        let yy = y + 12 * k as i64;
        canvas.line(
            [x as f32, yy as f32 + 3.0],
            [x as f32 + 16.0, yy as f32 + 3.0],
            3.0,
            *c,
        );
        text(canvas, x + 22, yy, label, 1, [30, 30, 30]);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::tools::viz::colour;

    #[test]
    fn text_sets_the_glyph_pixels_and_nothing_else() {
        let mut c = Canvas::new(20, 10, colour::WHITE);
        let w = text(&mut c, 1, 1, "1-", 1, colour::BLACK);
        assert_eq!(w, 12);
        // '1': its stem is column 2 of the glyph on every row.
        for row in 0..7 {
            assert_eq!(c.get(1 + 2, 1 + row), Some(colour::BLACK), "row {row}");
        }
        assert_eq!(c.get(1, 1), Some(colour::WHITE));
        // '-': row 3 only, columns 0..5 of the second cell.
        for col in 0..5 {
            assert_eq!(c.get(7 + col, 4), Some(colour::BLACK));
            assert_eq!(c.get(7 + col, 3), Some(colour::WHITE));
        }
        // Lower case draws as upper case.
        let (mut a, mut b) = (
            Canvas::new(8, 9, colour::WHITE),
            Canvas::new(8, 9, colour::WHITE),
        );
        text(&mut a, 0, 0, "m", 1, colour::BLACK);
        text(&mut b, 0, 0, "M", 1, colour::BLACK);
        assert_eq!(a, b);
    }

    #[test]
    fn nice_steps_and_axes_mapping() {
        assert_eq!(nice_step(10.0, 5), 2.0);
        assert_eq!(nice_step(0.7, 6), 0.1);
        assert_eq!(nice_step(300.0, 6), 50.0);
        assert_eq!(nice_step(0.0, 5), 1.0);
        let a = Axes {
            left: 10.0,
            top: 20.0,
            width: 100.0,
            height: 50.0,
            x_min: 0.0,
            x_max: 10.0,
            y_min: -1.0,
            y_max: 1.0,
        };
        assert_eq!(a.px(0.0, 1.0), [10.0, 20.0]);
        assert_eq!(a.px(10.0, -1.0), [110.0, 70.0]);
        let e = a.equal_aspect();
        // 10 units over 100 px: 0.1 per px both ways, so y spans 5 units, centred on 0.
        assert!((e.y_max - 2.5).abs() < 1e-12 && (e.y_min + 2.5).abs() < 1e-12);
        assert_eq!(e.x_min, 0.0);
    }
}
