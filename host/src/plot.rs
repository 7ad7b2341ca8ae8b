//! PNG plots of a training run, drawn pixel by pixel (the `png` crate only encodes).
//!
//! Each plot is 800 × 480 pixels: white background, a light grid (10 divisions per axis), a
//! black frame, and one coloured polyline per series. The axis ranges are given in the
//! report; the plots carry no text.

use std::fs::File;
use std::io::BufWriter;
use std::path::Path;

use crate::trainer::Evaluation;

const WIDTH: u32 = 800;
const HEIGHT: u32 = 480;
const MARGIN: u32 = 20;

/// A series: points and an RGB colour.
pub struct Series<'a> {
    /// `(x, y)` points, drawn in order; a `None` breaks the line.
    pub points: &'a [Option<(f64, f64)>],
    /// The colour.
    pub rgb: [u8; 3],
}

/// An RGB canvas.
struct Canvas {
    pixels: Vec<u8>,
}

impl Canvas {
    fn new() -> Self {
        Self { pixels: vec![255; (WIDTH * HEIGHT * 3) as usize] }
    }

    fn set(&mut self, x: i64, y: i64, rgb: [u8; 3]) {
        if x < 0 || y < 0 || x >= i64::from(WIDTH) || y >= i64::from(HEIGHT) {
            return;
        }
        let index = usize::try_from((y * i64::from(WIDTH) + x) * 3).unwrap_or(0);
        self.pixels[index..index + 3].copy_from_slice(&rgb);
    }

    /// Bresenham's line.
    fn line(&mut self, from: (i64, i64), to: (i64, i64), rgb: [u8; 3]) {
        let (mut x, mut y) = from;
        let dx = (to.0 - x).abs();
        let dy = -(to.1 - y).abs();
        let sx = if x < to.0 { 1 } else { -1 };
        let sy = if y < to.1 { 1 } else { -1 };
        let mut error = dx + dy;
        loop {
            self.set(x, y, rgb);
            if (x, y) == to {
                break;
            }
            let doubled = 2 * error;
            if doubled >= dy {
                error += dy;
                x += sx;
            }
            if doubled <= dx {
                error += dx;
                y += sy;
            }
        }
    }
}

/// Draws `series` over the ranges `x` and `y` into a PNG at `path`.
///
/// # Errors
/// The file or the encoder's error.
pub fn plot(
    path: &Path,
    series: &[Series<'_>],
    x: (f64, f64),
    y: (f64, f64),
) -> std::io::Result<()> {
    let mut canvas = Canvas::new();
    let (left, top) = (i64::from(MARGIN), i64::from(MARGIN));
    let (right, bottom) = (i64::from(WIDTH - MARGIN), i64::from(HEIGHT - MARGIN));
    let to_pixel = |(px, py): (f64, f64)| -> (i64, i64) {
        let fx = (px - x.0) / (x.1 - x.0).max(1e-12);
        let fy = (py - y.0) / (y.1 - y.0).max(1e-12);
        let sx = (left as f64 + fx * (right - left) as f64).round().clamp(-1e6, 1e6);
        let sy = (bottom as f64 - fy * (bottom - top) as f64).round().clamp(-1e6, 1e6);
        // Clamped to ±1e6 above: fits i64.
        #[allow(clippy::cast_possible_truncation)]
        (sx as i64, sy as i64)
    };
    for division in 0..=10 {
        let gx = left + (right - left) * division / 10;
        let gy = top + (bottom - top) * division / 10;
        canvas.line((gx, top), (gx, bottom), [225, 225, 225]);
        canvas.line((left, gy), (right, gy), [225, 225, 225]);
    }
    if y.0 < 0.0 && y.1 > 0.0 {
        let zero = to_pixel((x.0, 0.0)).1;
        canvas.line((left, zero), (right, zero), [150, 150, 150]);
    }
    for line in series {
        let mut previous: Option<(i64, i64)> = None;
        for point in line.points {
            match point {
                Some(p) => {
                    let pixel = to_pixel(*p);
                    if let Some(start) = previous {
                        canvas.line(start, pixel, line.rgb);
                    }
                    previous = Some(pixel);
                }
                None => previous = None,
            }
        }
    }
    canvas.line((left, top), (right, top), [0, 0, 0]);
    canvas.line((left, bottom), (right, bottom), [0, 0, 0]);
    canvas.line((left, top), (left, bottom), [0, 0, 0]);
    canvas.line((right, top), (right, bottom), [0, 0, 0]);
    let file = BufWriter::new(File::create(path)?);
    let mut encoder = png::Encoder::new(file, WIDTH, HEIGHT);
    encoder.set_color(png::ColorType::Rgb);
    encoder.set_depth(png::BitDepth::Eight);
    let mut writer = encoder.write_header().map_err(std::io::Error::other)?;
    writer.write_image_data(&canvas.pixels).map_err(std::io::Error::other)?;
    writer.finish().map_err(std::io::Error::other)
}

/// Writes `curve.png` (ideal distance in blue, network output in red, per code) and
/// `error.png` (network − ideal, cm, per code, range ±2 cm or the largest error) into `dir`.
///
/// # Errors
/// The file or the encoder's error.
pub fn plot_training(dir: &Path, evaluation: &Evaluation) -> std::io::Result<()> {
    std::fs::create_dir_all(dir)?;
    let codes = evaluation.per_code.len() as f64;
    let ideal: Vec<Option<(f64, f64)>> =
        evaluation.per_code.iter().map(|c| c.ideal_cm.map(|d| (f64::from(c.code), d))).collect();
    let network: Vec<Option<(f64, f64)>> =
        evaluation.per_code.iter().map(|c| c.network_cm.map(|d| (f64::from(c.code), d))).collect();
    let error: Vec<Option<(f64, f64)>> =
        evaluation.per_code.iter().map(|c| c.error_cm.map(|e| (f64::from(c.code), e))).collect();
    let top = ideal.iter().chain(&network).flatten().map(|p| p.1).fold(1.0_f64, f64::max) * 1.05;
    plot(
        &dir.join("curve.png"),
        &[
            Series { points: &ideal, rgb: [40, 80, 220] },
            Series { points: &network, rgb: [220, 40, 40] },
        ],
        (0.0, codes),
        (0.0, top),
    )?;
    let limit = evaluation.max_abs_cm.max(2.0) * 1.1;
    plot(
        &dir.join("error.png"),
        &[Series { points: &error, rgb: [220, 40, 40] }],
        (0.0, codes),
        (-limit, limit),
    )
}
