//! A small raster helper (std) for visual checks: draw points, lines and circles on an RGB
//! buffer and write it as PNG. Used by the overlay tool (skeletons on fisheye frames) and,
//! later, for plots.
//!
//! Coordinates are continuous pixels with pixel `(col, row)` centred on integer `(u, v)`, the
//! camera module's convention; anything outside the canvas is clipped silently.
use std::io::BufWriter;
use std::path::Path;

/// An RGB colour.
pub type Rgb = [u8; 3];

/// Some distinct colours.
pub mod colour {
    use super::Rgb;
    /// Red.
    pub const RED: Rgb = [230, 40, 40];
    /// Green.
    pub const GREEN: Rgb = [40, 210, 60];
    /// Blue.
    pub const BLUE: Rgb = [50, 110, 255];
    /// Yellow.
    pub const YELLOW: Rgb = [250, 220, 30];
    /// Cyan.
    pub const CYAN: Rgb = [30, 220, 230];
    /// Magenta.
    pub const MAGENTA: Rgb = [230, 50, 220];
    /// White.
    pub const WHITE: Rgb = [255, 255, 255];
    /// Black.
    pub const BLACK: Rgb = [0, 0, 0];
}

/// An 8-bit RGB image, row-major, 3 bytes per pixel.
#[derive(Clone, Debug, PartialEq)]
pub struct Canvas {
    width: u32,
    height: u32,
    rgb: Vec<u8>,
}

impl Canvas {
    /// A canvas filled with `fill`.
    pub fn new(width: u32, height: u32, fill: Rgb) -> Canvas {
        let rgb = fill
            .iter()
            .copied()
            .cycle()
            .take(width as usize * height as usize * 3)
            .collect();
        Canvas { width, height, rgb }
    }

    /// A canvas from row-major RGB bytes; `None` if the length does not match.
    pub fn from_rgb(width: u32, height: u32, rgb: Vec<u8>) -> Option<Canvas> {
        (rgb.len() == width as usize * height as usize * 3).then_some(Canvas { width, height, rgb })
    }

    /// A canvas from row-major grey bytes (replicated to RGB); `None` if the length does not match.
    pub fn from_grey(width: u32, height: u32, grey: &[u8]) -> Option<Canvas> {
        (grey.len() == width as usize * height as usize).then(|| Canvas {
            width,
            height,
            rgb: grey.iter().flat_map(|&g| [g, g, g]).collect(),
        })
    }

    /// Width in pixels.
    pub fn width(&self) -> u32 {
        self.width
    }

    /// Height in pixels.
    pub fn height(&self) -> u32 {
        self.height
    }

    /// The RGB bytes, row-major.
    pub fn rgb(&self) -> &[u8] {
        &self.rgb
    }

    /// Colour of pixel `(col, row)`, or `None` outside.
    pub fn get(&self, col: i64, row: i64) -> Option<Rgb> {
        self.index(col, row)
            .map(|i| [self.rgb[i], self.rgb[i + 1], self.rgb[i + 2]])
    }

    fn index(&self, col: i64, row: i64) -> Option<usize> {
        (col >= 0 && row >= 0 && col < self.width as i64 && row < self.height as i64)
            .then(|| (row as usize * self.width as usize + col as usize) * 3)
    }

    /// Sets pixel `(col, row)`; ignored outside the canvas.
    pub fn put(&mut self, col: i64, row: i64, c: Rgb) {
        if let Some(i) = self.index(col, row) {
            self.rgb[i..i + 3].copy_from_slice(&c);
        }
    }

    /// A filled disc of radius `r` pixels at `(u, v)`.
    pub fn disc(&mut self, u: f32, v: f32, r: f32, c: Rgb) {
        if !(u.is_finite() && v.is_finite() && r.is_finite()) {
            return;
        }
        let (r0, r1) = ((v - r).floor() as i64, (v + r).ceil() as i64);
        let (c0, c1) = ((u - r).floor() as i64, (u + r).ceil() as i64);
        for row in r0..=r1 {
            for col in c0..=c1 {
                let (du, dv) = (col as f32 - u, row as f32 - v);
                if du * du + dv * dv <= r * r {
                    self.put(col, row, c);
                }
            }
        }
    }

    /// A line from `a` to `b` (pixel coordinates), `thickness` pixels wide.
    pub fn line(&mut self, a: [f32; 2], b: [f32; 2], thickness: f32, c: Rgb) {
        if !a.iter().chain(b.iter()).all(|x| x.is_finite()) {
            return;
        }
        let len = ((b[0] - a[0]).powi(2) + (b[1] - a[1]).powi(2)).sqrt();
        // Clamp pathological lengths so a far-off endpoint cannot stall the tool.
        let steps = (len.min(1.0e5) * 2.0).ceil().max(1.0) as usize;
        let r = (thickness * 0.5).max(0.5);
        for i in 0..=steps {
            let t = i as f32 / steps as f32;
            let (u, v) = (a[0] + t * (b[0] - a[0]), a[1] + t * (b[1] - a[1]));
            if r <= 0.5 {
                self.put(u.round() as i64, v.round() as i64, c);
            } else {
                self.disc(u, v, r, c);
            }
        }
    }

    /// A circle outline of radius `r` at `(u, v)`, `thickness` pixels wide.
    pub fn circle(&mut self, u: f32, v: f32, r: f32, thickness: f32, c: Rgb) {
        let n = ((r * std::f32::consts::TAU).ceil() as usize).clamp(16, 100_000);
        let mut prev = [u + r, v];
        for i in 1..=n {
            let a = i as f32 / n as f32 * std::f32::consts::TAU;
            let p = [u + r * a.cos(), v + r * a.sin()];
            self.line(prev, p, thickness, c);
            prev = p;
        }
    }

    /// A `+` marker of half-size `r` at `(u, v)`.
    pub fn cross(&mut self, u: f32, v: f32, r: f32, thickness: f32, c: Rgb) {
        self.line([u - r, v], [u + r, v], thickness, c);
        self.line([u, v - r], [u, v + r], thickness, c);
    }

    /// Writes the canvas as an 8-bit RGB PNG.
    pub fn write_png(&self, path: &Path) -> std::io::Result<()> {
        let file = std::fs::File::create(path)?;
        let mut enc = png::Encoder::new(BufWriter::new(file), self.width, self.height);
        enc.set_color(png::ColorType::Rgb);
        enc.set_depth(png::BitDepth::Eight);
        let mut w = enc.write_header().map_err(std::io::Error::other)?;
        w.write_image_data(&self.rgb)
            .map_err(std::io::Error::other)?;
        w.finish().map_err(std::io::Error::other)
    }
}

/// The colour of joint `j` in skeleton drawings: right side red, left blue, the neck green.
pub fn side_colour(j: usize) -> Rgb {
    match crate::skeleton::NAMES
        .get(j)
        .and_then(|n| n.as_bytes().first())
    {
        Some(b'r') => colour::RED,
        Some(b'l') => colour::BLUE,
        _ => colour::GREEN,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn drawing_clips_and_marks_the_right_pixels() {
        let mut c = Canvas::new(10, 8, colour::BLACK);
        c.line([-5.0, 2.0], [20.0, 2.0], 1.0, colour::RED);
        assert_eq!(c.get(0, 2), Some(colour::RED));
        assert_eq!(c.get(9, 2), Some(colour::RED));
        assert_eq!(c.get(5, 3), Some(colour::BLACK));
        c.disc(5.0, 5.0, 1.0, colour::GREEN);
        assert_eq!(c.get(5, 5), Some(colour::GREEN));
        assert_eq!(c.get(6, 5), Some(colour::GREEN));
        assert_eq!(c.get(7, 5), Some(colour::BLACK));
        c.put(-1, 100, colour::WHITE);
        assert_eq!(c.get(-1, 100), None);
        assert!(Canvas::from_rgb(2, 2, vec![0; 11]).is_none());
        assert!(Canvas::from_grey(2, 2, &[0; 4]).is_some());
    }

    #[test]
    fn png_round_trips() {
        let mut c = Canvas::new(7, 5, colour::BLUE);
        c.put(3, 2, colour::YELLOW);
        let dir = std::env::temp_dir().join(format!("egopose_viz_{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("t.png");
        c.write_png(&p).unwrap();
        let dec = png::Decoder::new(std::fs::File::open(&p).unwrap());
        let mut r = dec.read_info().unwrap();
        let mut buf = vec![0; r.output_buffer_size()];
        let info = r.next_frame(&mut buf).unwrap();
        assert_eq!((info.width, info.height), (7, 5));
        assert_eq!(&buf[..info.buffer_size()], c.rgb());
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
