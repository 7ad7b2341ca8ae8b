//! Bresenham lines from the origin cell to a beam's end, for the 2-bit grid.
//!
//! # The line
//!
//! For a line from `start` to `end` with `dx = |end.x − start.x|`, `dy = |end.y − start.y|`,
//! the major axis is x when `dx ≥ dy`, else y; with `d_M` the major and `d_m` the minor
//! distance, the line has `d_M + 1` cells, one per step `t = 0 ..= d_M` along the major axis,
//! and at step `t` its minor offset is
//!
//! `m(t) = ⌊(2·t·d_m + d_M) / (2·d_M)⌋`, i.e. `t·d_m/d_M` rounded half up (away from start),
//!
//! each toward `end`. This is Bresenham's line in its error-term form: [`Line`] walks it with
//! additions and comparisons only (an error term in `0 .. 2·d_M`). The cells are 8-connected,
//! start at `start`, end at `end`, and are all different.

use crate::raster::{Cell, Rasteriser};
use crate::trig::SineTable;

/// The cells of a Bresenham line, `start` to `end` inclusive (an [`Iterator`] of [`Cell`]s).
///
/// See the [module docs](self) for the exact cells. Coordinates step by one per cell, so every
/// cell of the line lies in the bounding box of `start` and `end`.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub struct Line {
    start: Cell,
    end: Cell,
    /// The distance along the major axis, `d_M`.
    major_len: u16,
    /// The distance along the minor axis, `d_m ≤ d_M`.
    minor_len: u16,
    /// x is the major axis (`dx ≥ dy`).
    x_major: bool,
    /// x decreases toward `end`.
    x_backward: bool,
    /// y decreases toward `end`.
    y_backward: bool,
    /// The next cell to yield.
    current: Cell,
    /// Steps already taken along the major axis.
    step: u16,
    /// The error term `(2·t·d_m + d_M) mod 2·d_M`.
    remainder: u32,
    /// All cells yielded.
    done: bool,
}

impl Line {
    /// The line from `start` to `end`.
    #[must_use]
    pub fn new(start: Cell, end: Cell) -> Self {
        let dx = start.x.abs_diff(end.x);
        let dy = start.y.abs_diff(end.y);
        let x_major = dx >= dy;
        let (major_len, minor_len) = if x_major { (dx, dy) } else { (dy, dx) };
        Self {
            start,
            end,
            major_len,
            minor_len,
            x_major,
            x_backward: end.x < start.x,
            y_backward: end.y < start.y,
            current: start,
            step: 0,
            remainder: u32::from(major_len),
            done: false,
        }
    }

    /// The first cell.
    #[must_use]
    pub fn start(&self) -> Cell {
        self.start
    }

    /// The last cell.
    #[must_use]
    pub fn end(&self) -> Cell {
        self.end
    }

    /// The number of cells of the whole line, `max(dx, dy) + 1`.
    #[must_use]
    pub fn cell_len(&self) -> u16 {
        self.major_len.saturating_add(1)
    }

    /// The rows the line touches, `min(start.y, end.y) ..= max(start.y, end.y)`.
    #[must_use]
    pub fn row_span(&self) -> (u16, u16) {
        (self.start.y.min(self.end.y), self.start.y.max(self.end.y))
    }
}

/// Steps `value` one toward the end: down when `backward`. Never leaves the line's box.
fn step_toward(value: u16, backward: bool) -> u16 {
    if backward { value.wrapping_sub(1) } else { value.wrapping_add(1) }
}

impl Iterator for Line {
    type Item = Cell;

    fn next(&mut self) -> Option<Cell> {
        if self.done {
            return None;
        }
        let cell = self.current;
        if self.step >= self.major_len {
            self.done = true;
            return Some(cell);
        }
        self.step = self.step.wrapping_add(1);
        // remainder < 2·d_M ≤ 510 and 2·d_m ≤ 2·d_M: the sum stays below 1020.
        self.remainder = self.remainder.wrapping_add(u32::from(self.minor_len).wrapping_mul(2));
        let twice_major = u32::from(self.major_len).wrapping_mul(2);
        let minor_step = self.remainder >= twice_major;
        if minor_step {
            self.remainder = self.remainder.wrapping_sub(twice_major);
        }
        let (x_step, y_step) = if self.x_major { (true, minor_step) } else { (minor_step, true) };
        if x_step {
            self.current.x = step_toward(self.current.x, self.x_backward);
        }
        if y_step {
            self.current.y = step_toward(self.current.y, self.y_backward);
        }
        Some(cell)
    }

    fn size_hint(&self) -> (usize, Option<usize>) {
        let left = if self.done {
            0
        } else {
            usize::from(self.major_len.saturating_sub(self.step)).saturating_add(1)
        };
        (left, Some(left))
    }
}

impl ExactSizeIterator for Line {}

impl core::iter::FusedIterator for Line {}

/// The path of one reading through the 2-bit grid: the cells from the origin to the end, and
/// whether the end is a hit.
///
/// A reading with a range `1 ..= l_mmax` ends in its hit cell ([`hit`](Self::hit) is true):
/// every cell before it is seen free, the hit occupied. A reading without a return (range 0)
/// or beyond the map (range above `l_mmax`) ends at the cell at `l_mmax` in its direction and
/// frees all its cells, the last included.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub struct Beam {
    /// The cells, origin first.
    pub cells: Line,
    /// The last cell is an obstacle.
    pub hit: bool,
}

impl<T: SineTable> Rasteriser<T> {
    /// The beam of the reading `(angle_cdeg, range_mm)`: the Bresenham [`Line`] from the
    /// [origin cell](Rasteriser::origin_cell) to the hit cell
    /// ([`cell_of`](Rasteriser::cell_of)) for a range `1 ..= l_mmax`, or to the cell at
    /// `l_mmax` in the same direction, without a hit, for a range of 0 (no return) or above
    /// `l_mmax`.
    ///
    /// # Units
    ///
    /// As [`Rasteriser::cell_of`].
    #[must_use]
    pub fn beam(&self, angle_cdeg: i16, range_mm: u16) -> Beam {
        let hit = range_mm != 0 && range_mm <= self.max_range_mm();
        let end_mm = if hit { range_mm } else { self.max_range_mm() };
        let end = self.cell_in_range(angle_cdeg, end_mm);
        Beam { cells: Line::new(self.origin_cell(), end), hit }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cells(line: &Line) -> Vec<Cell> {
        line.clone().collect()
    }

    #[test]
    fn line_should_step_like_bresenham() {
        let line = Line::new(Cell::new(0, 0), Cell::new(5, 2));
        // m(t) = round_half_up(2t/5): 0, 0.4, 0.8, 1.2, 1.6, 2.
        let expected: Vec<Cell> =
            [(0, 0), (1, 0), (2, 1), (3, 1), (4, 2), (5, 2)].map(|(x, y)| Cell::new(x, y)).into();
        assert_eq!(cells(&line), expected);
        assert_eq!(line.len(), 6);
    }

    #[test]
    fn line_should_round_ties_away_from_the_start() {
        // t·d_m/d_M = 1/2 at t = 1: the tie goes to the minor step.
        let forward: Vec<Cell> = Line::new(Cell::new(10, 10), Cell::new(12, 11)).collect();
        assert_eq!(forward, [Cell::new(10, 10), Cell::new(11, 11), Cell::new(12, 11)]);
        let backward: Vec<Cell> = Line::new(Cell::new(10, 10), Cell::new(8, 9)).collect();
        assert_eq!(backward, [Cell::new(10, 10), Cell::new(9, 9), Cell::new(8, 9)]);
    }

    #[test]
    fn line_should_handle_single_cells_and_axes() {
        let point: Vec<Cell> = Line::new(Cell::new(3, 4), Cell::new(3, 4)).collect();
        assert_eq!(point, [Cell::new(3, 4)]);
        let up: Vec<Cell> = Line::new(Cell::new(3, 4), Cell::new(3, 7)).collect();
        assert_eq!(up, [Cell::new(3, 4), Cell::new(3, 5), Cell::new(3, 6), Cell::new(3, 7)]);
        let left: Vec<Cell> = Line::new(Cell::new(3, 4), Cell::new(0, 4)).collect();
        assert_eq!(left.len(), 4);
        assert_eq!(left.last(), Some(&Cell::new(0, 4)));
    }
}
