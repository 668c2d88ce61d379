//! Whether a frame shows anything: a covered lens, a dark-frame or a blown-out one has nearly
//! one brightness everywhere, and no model output on it means anything. The pipeline answers
//! such a frame `invalid:no_image` without running the model.
//!
//! The test is the spread of the luma between its 5th and 95th percentiles over the frame's
//! central half (every 4th pixel of every 4th row, inside the image circle of any fisheye that
//! fills the frame's shorter side): a frame whose spread is under [`MIN_SPREAD`] grey levels
//! shows nothing. Core, no heap: a 256-bin histogram on the stack, about 20,000 samples for a
//! 1280 × 1024 frame.

use crate::hal::{Frame, PixelFormat};

/// The least 5–95 % luma spread, grey levels of 255, of a frame that shows something. A
/// rendered frame of the body spans far more (125 and more levels: `tests/local.rs`);
/// an evenly lit or covered one spans a few levels of sensor noise.
pub const MIN_SPREAD: u8 = 8;

/// Fewest samples a frame is judged on: a smaller frame (under 32 × 32 pixels) is left to the
/// model, which refuses a size it does not take as a bad frame.
pub const MIN_SAMPLES: u32 = 16;

/// The 5–95 % luma spread of `frame`'s central half (module doc); `None` for a corrupt frame
/// or one too small to judge ([`MIN_SAMPLES`]).
pub fn spread(frame: &Frame<'_>) -> Option<u8> {
    if frame.is_corrupt() {
        return None;
    }
    let step = match frame.format() {
        PixelFormat::Grey8 => 1,
        PixelFormat::Yuyv => 2,
    };
    let (w, h) = (frame.width() as usize, frame.height() as usize);
    let mut hist = [0u32; 256];
    let mut n = 0u32;
    for y in (h / 4..h - h / 4).step_by(4) {
        let row = frame.row(y as u32);
        for x in (w / 4..w - w / 4).step_by(4) {
            hist[row[x * step] as usize] += 1;
            n += 1;
        }
    }
    if n < MIN_SAMPLES {
        return None;
    }
    let at = |q: u32| {
        let rank = (n * q).div_ceil(100).max(1);
        let mut seen = 0;
        for (v, &c) in hist.iter().enumerate() {
            seen += c;
            if seen >= rank {
                return v as u8;
            }
        }
        255
    };
    Some(at(95) - at(5))
}

/// Whether `frame` shows nothing (module doc); `false` where [`spread`] cannot judge it.
pub fn shows_nothing(frame: &Frame<'_>) -> bool {
    spread(frame).is_some_and(|s| s < MIN_SPREAD)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn frame(px: &[u8], side: u32) -> Frame<'_> {
        Frame::new_checked(0, 0, side, side, side, PixelFormat::Grey8, px).unwrap()
    }

    #[test]
    fn black_white_and_flat_noisy_frames_show_nothing_a_scene_does() {
        let side = 64u32;
        let n = (side * side) as usize;
        assert!(shows_nothing(&frame(&vec![0; n], side)));
        assert!(shows_nothing(&frame(&vec![255; n], side)));
        // A flat grey with ±3 levels of noise: a covered lens in a lit room.
        let noisy: Vec<u8> = (0..n).map(|i| 120 + (i * 7 % 7) as u8).collect();
        assert!(shows_nothing(&frame(&noisy, side)));
        // A gradient (a scene has many brightnesses).
        let scene: Vec<u8> = (0..n).map(|i| (i % side as usize * 4) as u8).collect();
        assert!(!shows_nothing(&frame(&scene, side)));
        assert!(spread(&frame(&scene, side)) > Some(100));
        // Too small to judge: the model's to refuse.
        assert_eq!(spread(&frame(&[0; 64], 8)), None);
        assert!(!shows_nothing(&frame(&[0; 64], 8)));
    }
}
