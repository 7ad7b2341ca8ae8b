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
use crate::grid::{CellState, raise_field};
use crate::raster::{Cell, GridKind, Rasteriser, Sample};
use crate::trig::SineTable;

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
    /// O(samples) for a 1-bit grid: one [`Rasteriser::cell_of`] per reading with a return. A
    /// 2-bit grid walks every beam with [`Line`](crate::Line) (one step of additions per cell,
    /// at most `W/2 + 1` cells) and updates the cells that fall into the chunk: O(samples · W).
    /// The readings are not sorted or skipped: one routine for both kinds, the smallest code
    /// for the firmware, where reading the samples from the EEPROM (≈ 0.8 ms each over I²C)
    /// costs more than the walk.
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
        for sample in samples {
            self.stream_sample(kind, sample, offset_bytes, chunk);
        }
        chunk.len()
    }

    /// Adds one reading to `chunk`, the bytes from `offset_bytes` of the packed grid of `kind`
    /// (as many as `chunk` holds; the caller cuts it at the grid's end and zeroes it before
    /// the first reading): [`Rasteriser::stream`] one reading at a time, for a caller that
    /// spreads the readings over several calls (the module, over turns of its main loop).
    ///
    /// ```
    /// use emr_localmap::{GridKind, Rasteriser, Sample};
    ///
    /// let rasteriser = Rasteriser::try_new(800, 25)?;
    /// let samples = [Sample::new(-4500, 300), Sample::new(0, 400), Sample::no_return(4500)];
    /// let (mut whole, mut parts) = ([0u8; 48], [0u8; 48]);
    /// let len = rasteriser.stream(GridKind::Occupancy, samples, 48, &mut whole);
    /// for sample in samples {
    ///     rasteriser.stream_sample(GridKind::Occupancy, sample, 48, &mut parts[..len]);
    /// }
    /// assert_eq!(whole, parts);
    /// # Ok::<(), emr_localmap::GridError>(())
    /// ```
    pub fn stream_sample(
        &self,
        kind: GridKind,
        sample: Sample,
        offset_bytes: u16,
        chunk: &mut [u8],
    ) {
        let cells_per_byte: u16 = match kind {
            GridKind::Occupancy => 8,
            GridKind::Ternary => 4,
        };
        // Cells of a chunk inside the grid (at most 8 128 bytes of a 1-bit grid, 16 256 of a
        // 2-bit one) lie below 2^16; past the grid's end nothing is marked.
        let first_cell = offset_bytes.wrapping_mul(cells_per_byte);
        if offset_bytes >= self.byte_len(kind) {
            return;
        }
        let beam = self.beam(sample.angle_cdeg, sample.range_mm);
        let end = beam.cells.end();
        if kind == GridKind::Ternary {
            for cell in beam.cells {
                self.mark(kind, cell, CellState::Free, first_cell, chunk);
            }
        }
        if beam.hit {
            self.mark(kind, end, CellState::Occupied, first_cell, chunk);
        }
    }

    /// Raises `cell` to `state` in `chunk`, the packed bytes of `kind` from cell `first_cell`
    /// on, if it lies there; cells of other chunks are skipped. A 1-bit grid knows only
    /// occupied cells: `Free` leaves it alone.
    fn mark(
        &self,
        kind: GridKind,
        cell: Cell,
        state: CellState,
        first_cell: u16,
        chunk: &mut [u8],
    ) {
        // Beam cells lie inside the grid: their index is below W² ≤ 65 025.
        let index = self.cell_index_unchecked(cell);
        let Some(relative) = index.checked_sub(first_cell) else { return };
        let (byte_index, shift, mask, value) = match kind {
            GridKind::Occupancy => {
                (relative >> 3, relative & 7, 0b1, u8::from(state == CellState::Occupied))
            }
            GridKind::Ternary => (relative >> 2, (relative & 3) << 1, 0b11, state.to_bits()),
        };
        raise_field(chunk, byte_index, shift, mask, value);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{OccupancyGrid, TernaryGrid};

    #[test]
    fn mark_should_touch_only_cells_of_its_chunk() {
        let rasteriser = Rasteriser::try_new(800, 25).unwrap();
        // Cell (5, 1) is index 69: byte 17 of a 2-bit grid (cell 1 of it), byte 8 of a 1-bit
        // grid (bit 5).
        let cell = Cell::new(5, 1);
        let mut chunk = [0u8; 2];
        rasteriser.mark(GridKind::Ternary, cell, CellState::Free, 64, &mut chunk);
        assert_eq!(chunk, [0, 0b0000_0100]);
        rasteriser.mark(GridKind::Ternary, cell, CellState::Occupied, 64, &mut chunk);
        assert_eq!(chunk, [0, 0b0000_1000]);
        rasteriser.mark(GridKind::Ternary, cell, CellState::Free, 64, &mut chunk);
        assert_eq!(chunk, [0, 0b0000_1000], "free never lowers occupied");
        // Before and past the chunk: nothing.
        let mut chunk = [0u8; 2];
        rasteriser.mark(GridKind::Ternary, cell, CellState::Occupied, 72, &mut chunk);
        rasteriser.mark(GridKind::Ternary, cell, CellState::Occupied, 56, &mut chunk);
        assert_eq!(chunk, [0, 0]);
        let mut chunk = [0u8; 1];
        rasteriser.mark(GridKind::Occupancy, cell, CellState::Free, 64, &mut chunk);
        assert_eq!(chunk, [0], "a 1-bit grid has no free cells");
        rasteriser.mark(GridKind::Occupancy, cell, CellState::Occupied, 64, &mut chunk);
        assert_eq!(chunk, [0b0010_0000]);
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
