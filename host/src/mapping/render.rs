//! The map as a PNG, with trajectories drawn over it (pixel by pixel; the `png` crate only
//! encodes).
//!
//! Free cells are white, occupied cells black, unknown cells light gray. Each trajectory is a
//! polyline through the scan poses with a dot at every pose. The scale is a whole number of
//! pixels per cell, as large as fits in [`MAX_SIDE_PX`].

use std::io::BufWriter;
use std::path::Path;

use super::Pose;
use super::grid::{CellState, OccupancyGrid};

/// The longest side of the image, pixels.
pub const MAX_SIDE_PX: usize = 2400;
/// Odometry trajectory colour (red).
pub const ODOMETRY_RGB: [u8; 3] = [220, 40, 40];
/// Corrected trajectory colour (blue).
pub const CORRECTED_RGB: [u8; 3] = [30, 90, 230];
/// Reference trajectory colour (green).
pub const REFERENCE_RGB: [u8; 3] = [20, 160, 60];

/// A trajectory to draw.
pub struct Trajectory<'a> {
    /// The poses, in order.
    pub poses: &'a [Pose],
    /// The colour.
    pub rgb: [u8; 3],
}

/// An RGB image of the map.
pub struct MapCanvas {
    width: usize,
    height: usize,
    scale: usize,
    /// World coordinates of the lower-left corner.
    low_m: (f64, f64),
    cell_m: f64,
    pixels: Vec<u8>,
}

impl MapCanvas {
    /// The map drawn over the union of its observed cells and the trajectories' poses.
    #[must_use]
    pub fn new(grid: &OccupancyGrid, trajectories: &[Trajectory<'_>]) -> Self {
        let c = grid.cell_m();
        let mut low = (i64::MAX, i64::MAX);
        let mut high = (i64::MIN, i64::MIN);
        let mut include = |cell: (i64, i64)| {
            low = (low.0.min(cell.0), low.1.min(cell.1));
            high = (high.0.max(cell.0), high.1.max(cell.1));
        };
        for (cell, l) in grid.cells() {
            if l != 0.0 {
                include(cell);
            }
        }
        for t in trajectories {
            for p in t.poses {
                let (x, y) = (p.translation.x, p.translation.y);
                if x.is_finite() && y.is_finite() && x.abs() < 1e6 && y.abs() < 1e6 {
                    include(((x / c).floor() as i64, (y / c).floor() as i64));
                }
            }
        }
        if low.0 > high.0 {
            low = (0, 0);
            high = (0, 0);
        }
        let (low, high) = ((low.0 - 2, low.1 - 2), (high.0 + 2, high.1 + 2));
        let cells_w = usize::try_from(high.0 - low.0 + 1).unwrap_or(1).max(1);
        let cells_h = usize::try_from(high.1 - low.1 + 1).unwrap_or(1).max(1);
        let scale = (MAX_SIDE_PX / cells_w.max(cells_h)).clamp(1, 8);
        // Very large extents (a wild odometry) are cut, not allocated.
        let width = (cells_w * scale).min(MAX_SIDE_PX * 2);
        let height = (cells_h * scale).min(MAX_SIDE_PX * 2);
        let mut canvas = Self {
            width,
            height,
            scale,
            low_m: (low.0 as f64 * c, low.1 as f64 * c),
            cell_m: c,
            pixels: vec![0; width * height * 3],
        };
        for row in 0..height {
            let j = low.1 + ((height - 1 - row) / scale) as i64;
            for column in 0..width {
                let i = low.0 + (column / scale) as i64;
                let rgb = match grid.state((i, j)) {
                    CellState::Free => [255, 255, 255],
                    CellState::Occupied => [0, 0, 0],
                    CellState::Unknown => [200, 200, 200],
                };
                let k = (row * width + column) * 3;
                canvas.pixels[k..k + 3].copy_from_slice(&rgb);
            }
        }
        for t in trajectories {
            canvas.trajectory(t);
        }
        canvas
    }

    /// Width and height, pixels.
    #[must_use]
    pub fn size(&self) -> (usize, usize) {
        (self.width, self.height)
    }

    /// The RGB bytes, row by row from the top.
    #[must_use]
    pub fn pixels(&self) -> &[u8] {
        &self.pixels
    }

    fn to_pixel(&self, pose: &Pose) -> Option<(i64, i64)> {
        let per_m = self.scale as f64 / self.cell_m;
        let x = (pose.translation.x - self.low_m.0) * per_m;
        let y = self.height as f64 - (pose.translation.y - self.low_m.1) * per_m;
        (x.is_finite() && y.is_finite() && x.abs() < 1e7 && y.abs() < 1e7)
            .then(|| (x.floor() as i64, y.floor() as i64))
    }

    fn set(&mut self, x: i64, y: i64, rgb: [u8; 3]) {
        let (Ok(x), Ok(y)) = (usize::try_from(x), usize::try_from(y)) else { return };
        if x < self.width && y < self.height {
            let k = (y * self.width + x) * 3;
            self.pixels[k..k + 3].copy_from_slice(&rgb);
        }
    }

    /// Bresenham's line.
    fn line(&mut self, from: (i64, i64), to: (i64, i64), rgb: [u8; 3]) {
        let (mut x, mut y) = from;
        let dx = (to.0 - x).abs();
        let dy = -(to.1 - y).abs();
        let sx = if x < to.0 { 1 } else { -1 };
        let sy = if y < to.1 { 1 } else { -1 };
        let mut error = dx + dy;
        for _ in 0..=(dx - dy) {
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

    fn trajectory(&mut self, trajectory: &Trajectory<'_>) {
        let mut previous = None;
        let radius = i64::try_from(self.scale.min(3)).unwrap_or(1);
        for pose in trajectory.poses {
            let Some(pixel) = self.to_pixel(pose) else {
                previous = None;
                continue;
            };
            if let Some(from) = previous {
                self.line(from, pixel, trajectory.rgb);
            }
            for dy in -radius..=radius {
                for dx in -radius..=radius {
                    self.set(pixel.0 + dx, pixel.1 + dy, trajectory.rgb);
                }
            }
            previous = Some(pixel);
        }
    }

    /// Writes the image as an 8-bit RGB PNG.
    ///
    /// # Errors
    ///
    /// I/O and encoder errors.
    pub fn write_png(&self, path: &Path) -> std::io::Result<()> {
        let file = std::fs::File::create(path)?;
        let (w, h) = (u32::try_from(self.width), u32::try_from(self.height));
        let (Ok(w), Ok(h)) = (w, h) else {
            return Err(std::io::Error::other("image too large"));
        };
        let mut encoder = png::Encoder::new(BufWriter::new(file), w, h);
        encoder.set_color(png::ColorType::Rgb);
        encoder.set_depth(png::BitDepth::Eight);
        let mut writer = encoder.write_header().map_err(std::io::Error::other)?;
        writer.write_image_data(&self.pixels).map_err(std::io::Error::other)?;
        writer.finish().map_err(std::io::Error::other)
    }
}
