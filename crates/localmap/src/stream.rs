//! Streaming: any byte range of a packed grid, computed from the readings alone; see
//! [`Rasteriser::stream`].
//!
//! A firmware that keeps the scan's readings (4 bytes each; ~100 for a 180° scan) can answer a
//! grid request (protocol §3.8: up to 48 bytes from an offset) without holding the grid:
//! [`Rasteriser::stream`] produces exactly the bytes that inserting every reading into an
//! in-memory grid and slicing [`as_bytes`](crate::OccupancyGrid::as_bytes) would give. This
//! works because a grid does not depend on the order of its readings (see the
//! [merge rule](crate::grid)).
//!
use crate::grid::{CellState, raise};
use crate::raster::{GridKind, Rasteriser, Sample};
use crate::trig::{SineTable, high_half, mul_u16_wide, normalise_turn};

impl<T: SineTable> Rasteriser<T> {
    /// Fills `out` with the bytes from `offset_bytes` of the packed grid of `kind` that holds
    /// the readings `samples`, and returns how many it wrote:
    /// `min(out.len(), byte_len(kind) − offset_bytes)`, 0 at or past the end. The bytes of
    /// `out` past that count are left alone.
    ///
    /// The readings are read once per call, in any order; a 1-bit grid marks them as
    /// [`OccupancyGrid::insert`](crate::OccupancyGrid::insert) does, a 2-bit grid as
    /// [`TernaryGrid::insert`](crate::TernaryGrid::insert). Nothing is allocated and nothing is
    /// kept between calls.
    ///
    /// # Cost per chunk
    ///
    /// Every reading first passes a cheap test (its half-plane and range against the chunk's
    /// rows, one multiplication, no sine) that skips it when its beam cannot reach the chunk;
    /// then:
    ///
    /// - 1-bit grid: O(samples). A reading costs one [`Rasteriser::cell_of`] and a compare.
    /// - 2-bit grid: O(samples · rows), `rows` the rows the chunk touches (for `c` chunk bytes at
    ///   most `⌈4c / W⌉ + 1`: 4 for 48 bytes of a 64-wide grid, 2 for a 255-wide one). A reading
    ///   costs its end cell, and per touched row the closed form of its Bresenham line (at most
    ///   two 16-bit divisions) plus one masked update per byte of its run inside the chunk. The
    ///   beam is never walked.
    ///
    /// Measured on an ATmega328P with 101 readings and the 64 × 64 map (see the crate docs):
    /// 133 000 cycles for a 1-bit chunk of 48 bytes around the origin row; for 2 bits, 460 000
    /// for the worst chunk and 3.4 million for all 22 (the in-memory grid takes 0.5 million).
    ///
    /// # Units
    ///
    /// `offset_bytes` in bytes of the packed grid (protocol §3.8 `offset`).
    ///
    /// # Example
    ///
    /// ```
    /// use emr_localmap::{GridKind, OccupancyGrid, Rasteriser, Sample};
    ///
    /// let rasteriser = Rasteriser::try_new(800, 25)?;
    /// let samples = [Sample::new(-4500, 300), Sample::new(0, 400), Sample::no_return(4500)];
    /// let mut chunk = [0u8; 48];
    /// let mut streamed = Vec::new();
    /// let mut offset = 0;
    /// loop {
    ///     let len = rasteriser.stream(GridKind::Occupancy, samples, offset, &mut chunk);
    ///     if len == 0 {
    ///         break;
    ///     }
    ///     streamed.extend_from_slice(&chunk[..len]);
    ///     offset += len as u16;
    /// }
    ///
    /// let mut grid = OccupancyGrid::try_new(rasteriser, [0u8; 512])?;
    /// for sample in samples {
    ///     grid.insert(sample.angle_cdeg, sample.range_mm);
    /// }
    /// assert_eq!(streamed, grid.as_bytes());
    /// # Ok::<(), emr_localmap::GridError>(())
    /// ```
    pub fn stream<I>(&self, kind: GridKind, samples: I, offset_bytes: u16, out: &mut [u8]) -> usize
    where
        I: IntoIterator<Item = Sample>,
    {
        let total_bytes = self.byte_len(kind);
        let left = usize::from(total_bytes.saturating_sub(offset_bytes));
        let Some(chunk) = out.get_mut(..left.min(out.len())) else { return 0 };
        chunk.fill(0);
        match kind {
            GridKind::Occupancy => self.stream_occupancy(samples, offset_bytes, chunk),
            GridKind::Ternary => self.stream_ternary(samples, offset_bytes, chunk),
        }
        chunk.len()
    }

    /// The 1-bit chunk: each hit whose bit falls inside it.
    ///
    /// Everything is 16-bit: the chunk is not empty, so `offset_bytes` lies inside the grid
    /// (at most 8 129 bytes, 65 025 cells), and every bit number is below 2^16.
    fn stream_occupancy<I>(&self, samples: I, offset_bytes: u16, chunk: &mut [u8])
    where
        I: IntoIterator<Item = Sample>,
    {
        let first_bit = offset_bytes.wrapping_mul(8);
        let chunk_bits = u16::try_from(chunk.len()).unwrap_or(u16::MAX).saturating_mul(8);
        let end_bit = first_bit.saturating_add(chunk_bits).min(self.cell_count());
        if first_bit >= end_bit {
            return;
        }
        let rows = self.rows_of_cells(first_bit, end_bit);
        for sample in samples {
            if sample.range_mm == Sample::NO_RETURN_MM || !self.may_reach_rows(sample, rows) {
                continue;
            }
            let Some(cell) = self.cell_of(sample.angle_cdeg, sample.range_mm) else { continue };
            let bit = self.cell_index_unchecked(cell);
            if bit < first_bit || bit >= end_bit {
                continue;
            }
            let relative = bit.wrapping_sub(first_bit);
            if let Some(byte) = chunk.get_mut(usize::from(relative >> 3)) {
                *byte |= 1 << (relative & 7);
            }
        }
    }

    /// The 2-bit chunk: each beam's runs in the chunk's rows, and its hit.
    ///
    /// 16-bit as the 1-bit chunk: `offset_bytes` lies inside the grid (at most 16 257 bytes),
    /// so every cell number is below 2^16.
    fn stream_ternary<I>(&self, samples: I, offset_bytes: u16, chunk: &mut [u8])
    where
        I: IntoIterator<Item = Sample>,
    {
        let width = self.width_cells();
        // Cells [first_cell, end_cell) of the grid are in the chunk (the rest is padding).
        let first_cell = offset_bytes.wrapping_mul(4);
        let chunk_cells = u16::try_from(chunk.len()).unwrap_or(u16::MAX).saturating_mul(4);
        let end_cell = first_cell.saturating_add(chunk_cells).min(self.cell_count());
        if first_cell >= end_cell {
            return;
        }
        // Once per chunk: the rows it touches.
        let (first_row, last_row) = self.rows_of_cells(first_cell, end_cell);
        for sample in samples {
            if !self.may_reach_rows(sample, (first_row, last_row)) {
                continue;
            }
            let beam = self.beam(sample.angle_cdeg, sample.range_mm);
            let (low_row, high_row) = beam.cells.row_span();
            let from_row = first_row.max(low_row);
            // Rows are at most W − 1 <= 254: the count below ends.
            let to_row = last_row.min(high_row);
            let mut row = from_row;
            while row <= to_row {
                if let Some((first_x, last_x)) = beam.cells.row_run(row) {
                    // Row starts are at most 254·255 and runs end by 65 025: no overflow.
                    let row_start = row.wrapping_mul(width);
                    let run_from = row_start.wrapping_add(first_x).max(first_cell);
                    let run_to = row_start.wrapping_add(last_x).wrapping_add(1).min(end_cell);
                    if run_from < run_to {
                        free_run(
                            chunk,
                            run_from.wrapping_sub(first_cell),
                            run_to.wrapping_sub(first_cell),
                        );
                    }
                }
                row = row.wrapping_add(1);
            }
            if beam.hit {
                let hit = self.cell_index_unchecked(beam.cells.end());
                if (first_cell..end_cell).contains(&hit) {
                    raise(chunk, hit.wrapping_sub(first_cell), CellState::Occupied);
                }
            }
        }
    }
}

impl<T: SineTable> Rasteriser<T> {
    /// The first and last row of the cells `first_cell .. end_cell` (`first_cell < end_cell`):
    /// two divisions, once per chunk.
    fn rows_of_cells(&self, first_cell: u16, end_cell: u16) -> (u16, u16) {
        let width = self.width_cells();
        let first_row = first_cell.checked_div(width).unwrap_or(0);
        let last_row = end_cell.saturating_sub(1).checked_div(width).unwrap_or(0);
        (first_row, last_row)
    }

    /// Whether the beam of `sample` can touch a row of `first_row ..= last_row`, from the
    /// angle's half-plane and the range alone (no sine): a cheap test that skips most readings
    /// for chunks away from the origin row, and never skips one that touches the rows.
    ///
    /// The beam's rows lie between the origin row `o` and its end row; the end row is at least
    /// `o` when `cos α ≥ 0` (|α| ≤ 90°) and at most `o` otherwise, and differs from `o` by at
    /// most `⌊l_m / l_r⌋ + 1`, which the estimate of the reciprocal bounds by `estimate + 2`.
    fn may_reach_rows(&self, sample: Sample, (first_row, last_row): (u16, u16)) -> bool {
        let range_mm = if sample.range_mm == Sample::NO_RETURN_MM {
            self.max_range_mm()
        } else {
            sample.range_mm.min(self.max_range_mm())
        };
        let estimate = high_half(mul_u16_wide(range_mm, self.cell_reciprocal()));
        let reach = estimate.saturating_add(2);
        let origin = self.origin_cell().y;
        // cos α ≤ 0 from 90° to 270° of the normalised turn.
        let turn = normalise_turn(sample.angle_cdeg);
        let (low, high) = if (9000..=27_000).contains(&turn) {
            (origin.saturating_sub(reach), origin)
        } else {
            (origin, origin.saturating_add(reach))
        };
        low <= last_row && first_row <= high
    }
}

/// Raises the cells `from .. to` of a packed 2-bit chunk to at least free, a byte at a time.
///
/// Per byte, with `low` the low bits (`0b01` per cell) of the run's cells in it: a cell's low
/// bit is set unless its high bit (occupied) is, `byte | (low & !(byte >> 1))`. That leaves
/// free and occupied cells as they are and turns unknown ones free.
fn free_run(chunk: &mut [u8], from: u16, to: u16) {
    let mut cell = from;
    while cell < to {
        let byte_index = cell >> 2;
        let byte_start = byte_index << 2;
        // Cells first_in ..= last_in of this byte (0 ..= 3) belong to the run.
        let first_in = cell.wrapping_sub(byte_start);
        let end_in = to.wrapping_sub(byte_start).min(4);
        let low_from = 0x55u8.wrapping_shl(u32::from(first_in).wrapping_mul(2));
        let low_to = 0x55u8.wrapping_shr(4u32.wrapping_sub(u32::from(end_in)).wrapping_mul(2));
        let low = low_from & low_to;
        if let Some(byte) = chunk.get_mut(usize::from(byte_index)) {
            *byte |= low & !(*byte >> 1);
        }
        cell = byte_start.wrapping_add(4);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{OccupancyGrid, TernaryGrid};

    #[test]
    fn free_run_should_touch_only_its_cells() {
        let mut chunk = [0u8; 3];
        free_run(&mut chunk, 1, 6);
        assert_eq!(chunk, [0b0101_0100, 0b0000_0101, 0]);
        // An occupied cell inside a run stays occupied.
        let mut chunk = [0b0000_1000u8];
        free_run(&mut chunk, 0, 4);
        assert_eq!(chunk, [0b0101_1001]);
    }

    #[test]
    fn stream_should_stop_at_the_end_of_the_grid() {
        let rasteriser = Rasteriser::try_new(800, 25).unwrap();
        let mut chunk = [0xAAu8; 48];
        assert_eq!(rasteriser.stream(GridKind::Occupancy, [], 500, &mut chunk), 12);
        assert_eq!(chunk[..12], [0; 12]);
        assert_eq!(chunk[12], 0xAA, "bytes past the end are left alone");
        assert_eq!(rasteriser.stream(GridKind::Occupancy, [], 512, &mut chunk), 0);
        assert_eq!(rasteriser.stream(GridKind::Ternary, [], u16::MAX, &mut chunk), 0);
        assert_eq!(rasteriser.stream(GridKind::Ternary, [], 1000, &mut chunk), 24);
    }

    #[test]
    fn stream_should_equal_the_in_memory_grids() {
        let rasteriser = Rasteriser::try_new(1000, 33).unwrap();
        let samples: Vec<Sample> = (-18_000i16..=18_000)
            .step_by(450)
            .enumerate()
            .map(|(index, angle)| Sample::new(angle, [0, 350, 1000, 1200, 40][index % 5]))
            .collect();
        let mut occupancy = OccupancyGrid::try_new(rasteriser, [0u8; 466]).unwrap();
        let mut ternary = TernaryGrid::try_new(rasteriser, [0u8; 931]).unwrap();
        for sample in &samples {
            occupancy.insert(sample.angle_cdeg, sample.range_mm);
            ternary.insert(sample.angle_cdeg, sample.range_mm);
        }
        for (kind, expected) in
            [(GridKind::Occupancy, occupancy.as_bytes()), (GridKind::Ternary, ternary.as_bytes())]
        {
            for chunk_len in [1usize, 7, 48, 1000] {
                let mut streamed = Vec::new();
                let mut chunk = vec![0u8; chunk_len];
                let mut offset = 0u16;
                loop {
                    let len = rasteriser.stream(kind, samples.iter().copied(), offset, &mut chunk);
                    if len == 0 {
                        break;
                    }
                    streamed.extend_from_slice(&chunk[..len]);
                    offset += u16::try_from(len).unwrap();
                }
                assert_eq!(streamed, expected, "{kind:?} in chunks of {chunk_len}");
            }
        }
    }
}
