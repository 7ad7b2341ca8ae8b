//! The grids: a 1-bit occupancy grid (the seed's map) and a 2-bit unknown/free/occupied grid.
//!
//! # Packed layout (protocol §3.8, `docs/eeprom.md` §6)
//!
//! Cell `(x, y)` has the index `n = y·W + x`: rows run along +y (row 0 is the one at
//! `−l_mmax`, behind the head), cells within a row along +x (column 0 at `−l_mmax`, on the
//! left). The cells are packed without gaps, rows do not start on byte boundaries:
//!
//! - [`OccupancyGrid`]: cell `n` is bit `n mod 8` of byte `⌊n/8⌋`, least significant bit first;
//!   1 = obstacle. `⌈W²/8⌉` bytes.
//! - [`TernaryGrid`]: cell `n` is bits `2·(n mod 4)` and `2·(n mod 4) + 1` of byte `⌊n/4⌋`
//!   (cell 0 in bits 0–1); 0 unknown, 1 free, 2 occupied (3 is never written and reads as
//!   occupied). `⌈W²/4⌉` bytes.
//!
//! Bits past the last cell are 0.
//!
//! # Merging readings
//!
//! A cell's state only ever rises, in the order unknown < free < occupied: a beam frees only
//! unknown cells, and an obstacle wins over any number of beams that pass through its cell,
//! earlier or later. The grid is therefore a function of the *set* of readings, not of their
//! order; the streaming mode (see [`Rasteriser::stream`](crate::Rasteriser::stream)) relies on
//! this. [`TernaryGrid::clear`] starts a new map.
//!
//! # Buffers
//!
//! Both grids work on any `B: AsRef<[u8]> + AsMut<[u8]>`: a caller's `&mut [u8]` or an owned
//! array such as `[u8; 512]`. The buffer is the memory budget: it must hold at least
//! [`Rasteriser::byte_len`] bytes; the grid uses that prefix. `as_ref` and `as_mut` MUST
//! return the same bytes every time (slices and arrays do).

use crate::error::GridError;
use crate::raster::{Cell, GridKind, Rasteriser};
use crate::trig::{BuiltinSineTable, SineTable};

/// The state of a cell of a [`TernaryGrid`]; the discriminants are its two bits.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
#[repr(u8)]
pub enum CellState {
    /// No beam has reached the cell.
    Unknown = 0,
    /// A beam passed through the cell.
    Free = 1,
    /// A beam ended in the cell.
    Occupied = 2,
}

impl CellState {
    /// The state of two packed bits (`bits & 3`); 3, never written, reads as occupied.
    #[must_use]
    pub const fn from_bits(bits: u8) -> Self {
        match bits & 0b11 {
            0 => Self::Unknown,
            1 => Self::Free,
            _ => Self::Occupied,
        }
    }

    /// The two packed bits.
    #[must_use]
    pub const fn to_bits(self) -> u8 {
        self as u8
    }
}

/// The used prefix of a buffer; empty if a misbehaving buffer shrank.
fn prefix(buffer: &[u8], len: u16) -> &[u8] {
    buffer.get(..usize::from(len)).unwrap_or(&[])
}

/// The used prefix of a buffer, mutable.
fn prefix_mut(buffer: &mut [u8], len: u16) -> &mut [u8] {
    buffer.get_mut(..usize::from(len)).unwrap_or(&mut [])
}

/// Takes a buffer for a grid of `kind`: checks its size, zeroes the used prefix.
fn claim<B: AsMut<[u8]>, T: SineTable>(
    rasteriser: &Rasteriser<T>,
    kind: GridKind,
    mut buffer: B,
) -> Result<B, GridError> {
    let needed_bytes = rasteriser.check_budget(kind, buffer.as_mut().len())?;
    prefix_mut(buffer.as_mut(), needed_bytes).fill(0);
    Ok(buffer)
}

/// The seed's local map (§5.1.1): one bit per cell, 1 = obstacle.
///
/// [`insert`](Self::insert) sets the bit of the reading's cell; readings without a return or
/// beyond `l_mmax` change nothing. The [packed layout](self) is the map's wire format.
///
/// # Size
///
/// The buffer plus the 10-byte [`Rasteriser`]: `OccupancyGrid<[u8; 512]>` (the firmware's
/// 64 × 64 map) is 522 bytes on the AVR; `OccupancyGrid<&mut [u8]>` is 14 bytes next to its
/// buffer (a slice reference is 4 bytes there).
///
/// # Example
///
/// ```
/// use emr_localmap::{Cell, OccupancyGrid, Rasteriser};
///
/// let mut grid = OccupancyGrid::try_new(Rasteriser::try_new(800, 25)?, [0u8; 512])?;
/// grid.insert(0, 400); // 400 mm straight ahead
/// assert_eq!(grid.get(32, 48), Some(true));
/// assert_eq!(grid.occupied_cells().collect::<Vec<_>>(), [Cell::new(32, 48)]);
/// // Cell 48·64 + 32 = 3104: byte 388, bit 0.
/// assert_eq!(grid.as_bytes()[388], 0b0000_0001);
/// # Ok::<(), emr_localmap::GridError>(())
/// ```
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub struct OccupancyGrid<B, T = BuiltinSineTable> {
    rasteriser: Rasteriser<T>,
    buffer: B,
}

impl<B: AsRef<[u8]> + AsMut<[u8]>, T: SineTable> OccupancyGrid<B, T> {
    /// An empty grid of `rasteriser`'s geometry in `buffer` (its first
    /// [`byte_len`](Rasteriser::byte_len) bytes are zeroed).
    ///
    /// # Errors
    ///
    /// [`GridError::BufferTooSmall`] when the buffer (the memory budget) holds fewer bytes than
    /// the grid.
    pub fn try_new(rasteriser: Rasteriser<T>, buffer: B) -> Result<Self, GridError> {
        let buffer = claim(&rasteriser, GridKind::Occupancy, buffer)?;
        Ok(Self { rasteriser, buffer })
    }

    /// The geometry.
    #[must_use]
    pub fn rasteriser(&self) -> &Rasteriser<T> {
        &self.rasteriser
    }

    /// Cells per row (and rows), `W`.
    #[must_use]
    pub fn width_cells(&self) -> u16 {
        self.rasteriser.width_cells()
    }

    /// The cell of a reading; see [`Rasteriser::cell_of`].
    #[must_use]
    pub fn cell_of(&self, angle_cdeg: i16, range_mm: u16) -> Option<Cell> {
        self.rasteriser.cell_of(angle_cdeg, range_mm)
    }

    /// Marks the cell of the reading `(angle_cdeg, range_mm)` as an obstacle and returns it;
    /// `None`, and no change, for a reading without a return (range 0) or beyond `l_mmax`.
    ///
    /// # Units
    ///
    /// As [`Rasteriser::cell_of`].
    pub fn insert(&mut self, angle_cdeg: i16, range_mm: u16) -> Option<Cell> {
        if range_mm == 0 {
            return None;
        }
        let cell = self.rasteriser.cell_of(angle_cdeg, range_mm)?;
        let index = self.rasteriser.cell_index_unchecked(cell);
        let len = self.rasteriser.byte_len(GridKind::Occupancy);
        if let Some(byte) = prefix_mut(self.buffer.as_mut(), len).get_mut(usize::from(index >> 3)) {
            *byte |= 1 << (index & 7);
        }
        Some(cell)
    }

    /// The cell at column `x`, row `y`: `true` for an obstacle; `None` outside the grid.
    #[must_use]
    pub fn get(&self, x: u16, y: u16) -> Option<bool> {
        let index = self.rasteriser.cell_index(Cell::new(x, y))?;
        let byte = self.as_bytes().get(usize::from(index >> 3))?;
        Some((byte >> (index & 7)) & 1 == 1)
    }

    /// The packed grid, [`byte_len`](Rasteriser::byte_len) bytes.
    #[must_use]
    pub fn as_bytes(&self) -> &[u8] {
        prefix(self.buffer.as_ref(), self.rasteriser.byte_len(GridKind::Occupancy))
    }

    /// Empties the grid.
    pub fn clear(&mut self) {
        let len = self.rasteriser.byte_len(GridKind::Occupancy);
        prefix_mut(self.buffer.as_mut(), len).fill(0);
    }

    /// The obstacle cells, in index order (row by row, along +x within a row).
    #[must_use]
    pub fn occupied_cells(&self) -> OccupiedCells<'_> {
        OccupiedCells::new(self.as_bytes(), GridKind::Occupancy, self.width_cells())
    }

    /// The buffer back.
    #[must_use]
    pub fn into_buffer(self) -> B {
        self.buffer
    }
}

/// A local map with two bits per cell: unknown, free or occupied.
///
/// [`insert`](Self::insert) traces the reading's [`Beam`](crate::Beam) with Bresenham from
/// the origin cell: the cells before a hit become free (unless already occupied), the hit
/// cell occupied; a reading without a return (range 0) or beyond `l_mmax` frees the whole
/// beam up to `l_mmax` and marks nothing occupied. See the [merge rule](self).
///
/// # Cost
///
/// Per reading: one [`Rasteriser::cell_of`] and one step per cell of the beam (at most 129
/// cells; additions and a comparison per step, one 8×8-bit multiplication for the index).
///
/// # Example
///
/// ```
/// use emr_localmap::{CellState, Rasteriser, TernaryGrid};
///
/// let mut grid = TernaryGrid::try_new(Rasteriser::try_new(800, 25)?, [0u8; 1024])?;
/// grid.insert(0, 100); // an obstacle 100 mm ahead: cells (32, 32 … 35) free, (32, 36) hit
/// assert_eq!(grid.get(32, 33), Some(CellState::Free));
/// assert_eq!(grid.get(32, 36), Some(CellState::Occupied));
/// assert_eq!(grid.get(32, 37), Some(CellState::Unknown));
/// grid.insert(9000, 0); // nothing seen to the right: free up to 800 mm
/// assert_eq!(grid.get(63, 32), Some(CellState::Free));
/// # Ok::<(), emr_localmap::GridError>(())
/// ```
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub struct TernaryGrid<B, T = BuiltinSineTable> {
    rasteriser: Rasteriser<T>,
    buffer: B,
}

impl<B: AsRef<[u8]> + AsMut<[u8]>, T: SineTable> TernaryGrid<B, T> {
    /// An empty (all unknown) grid of `rasteriser`'s geometry in `buffer` (its first
    /// [`byte_len`](Rasteriser::byte_len) bytes are zeroed).
    ///
    /// # Errors
    ///
    /// [`GridError::BufferTooSmall`] when the buffer (the memory budget) holds fewer bytes than
    /// the grid.
    pub fn try_new(rasteriser: Rasteriser<T>, buffer: B) -> Result<Self, GridError> {
        let buffer = claim(&rasteriser, GridKind::Ternary, buffer)?;
        Ok(Self { rasteriser, buffer })
    }

    /// The geometry.
    #[must_use]
    pub fn rasteriser(&self) -> &Rasteriser<T> {
        &self.rasteriser
    }

    /// Cells per row (and rows), `W`.
    #[must_use]
    pub fn width_cells(&self) -> u16 {
        self.rasteriser.width_cells()
    }

    /// The cell of a reading; see [`Rasteriser::cell_of`].
    #[must_use]
    pub fn cell_of(&self, angle_cdeg: i16, range_mm: u16) -> Option<Cell> {
        self.rasteriser.cell_of(angle_cdeg, range_mm)
    }

    /// Traces the reading `(angle_cdeg, range_mm)`: frees the cells of its beam, marks the hit
    /// occupied and returns it; `None` for a reading without a return or beyond `l_mmax`
    /// (whose beam is freed up to `l_mmax`).
    ///
    /// # Units
    ///
    /// As [`Rasteriser::cell_of`].
    pub fn insert(&mut self, angle_cdeg: i16, range_mm: u16) -> Option<Cell> {
        let beam = self.rasteriser.beam(angle_cdeg, range_mm);
        let end = beam.cells.end();
        let len = self.rasteriser.byte_len(GridKind::Ternary);
        let width = self.rasteriser.width_cells();
        let bytes = prefix_mut(self.buffer.as_mut(), len);
        for cell in beam.cells {
            let state = if beam.hit && cell == end { CellState::Occupied } else { CellState::Free };
            // Beam cells are inside the grid: y·W + x ≤ 65024.
            let index = cell.y.wrapping_mul(width).wrapping_add(cell.x);
            raise(bytes, index, state);
        }
        beam.hit.then_some(end)
    }

    /// The state of the cell at column `x`, row `y`; `None` outside the grid.
    #[must_use]
    pub fn get(&self, x: u16, y: u16) -> Option<CellState> {
        let index = self.rasteriser.cell_index(Cell::new(x, y))?;
        let byte = self.as_bytes().get(usize::from(index >> 2))?;
        Some(CellState::from_bits(byte >> ((index & 3) << 1)))
    }

    /// The packed grid, [`byte_len`](Rasteriser::byte_len) bytes.
    #[must_use]
    pub fn as_bytes(&self) -> &[u8] {
        prefix(self.buffer.as_ref(), self.rasteriser.byte_len(GridKind::Ternary))
    }

    /// Makes every cell unknown.
    pub fn clear(&mut self) {
        let len = self.rasteriser.byte_len(GridKind::Ternary);
        prefix_mut(self.buffer.as_mut(), len).fill(0);
    }

    /// The occupied cells, in index order (row by row, along +x within a row).
    #[must_use]
    pub fn occupied_cells(&self) -> OccupiedCells<'_> {
        OccupiedCells::new(self.as_bytes(), GridKind::Ternary, self.width_cells())
    }

    /// The buffer back.
    #[must_use]
    pub fn into_buffer(self) -> B {
        self.buffer
    }
}

/// Raises cell `index` of a packed 2-bit grid to at least `state`.
pub(crate) fn raise(bytes: &mut [u8], index: u16, state: CellState) {
    raise_field(bytes, index >> 2, (index & 3) << 1, 0b11, state.to_bits());
}

/// Raises the bit field `mask << shift` of byte `byte_index` to at least `value << shift`
/// (`shift < 8`, `value ≤ mask`): one routine for the 1-bit and the 2-bit packing. Comparing
/// the masked bytes in place compares the fields.
pub(crate) fn raise_field(bytes: &mut [u8], byte_index: u16, shift: u16, mask: u8, value: u8) {
    let Some(byte) = bytes.get_mut(usize::from(byte_index)) else { return };
    let mask = mask.wrapping_shl(u32::from(shift));
    let value = value.wrapping_shl(u32::from(shift));
    if value > *byte & mask {
        *byte = (*byte & !mask) | value;
    }
}

/// The obstacle cells of a packed grid, in index order.
#[derive(Debug, Clone)]
pub struct OccupiedCells<'a> {
    bytes: &'a [u8],
    kind: GridKind,
    width_cells: u16,
    cell: Cell,
    index: u32,
    count: u32,
}

impl<'a> OccupiedCells<'a> {
    fn new(bytes: &'a [u8], kind: GridKind, width_cells: u16) -> Self {
        Self {
            bytes,
            kind,
            width_cells,
            cell: Cell::new(0, 0),
            index: 0,
            count: u32::from(width_cells).wrapping_mul(u32::from(width_cells)),
        }
    }

    fn is_occupied(&self, index: u32) -> bool {
        let (byte_index, shift) = match self.kind {
            GridKind::Occupancy => (index >> 3, index & 7),
            GridKind::Ternary => (index >> 2, ((index & 3) << 1).wrapping_add(1)),
        };
        let Ok(byte_index) = usize::try_from(byte_index) else { return false };
        self.bytes.get(byte_index).is_some_and(|byte| (byte >> shift) & 1 == 1)
    }
}

impl Iterator for OccupiedCells<'_> {
    type Item = Cell;

    fn next(&mut self) -> Option<Cell> {
        while self.index < self.count {
            let cell = self.cell;
            let occupied = self.is_occupied(self.index);
            self.index = self.index.wrapping_add(1);
            self.cell.x = self.cell.x.wrapping_add(1);
            if self.cell.x >= self.width_cells {
                self.cell.x = 0;
                self.cell.y = self.cell.y.wrapping_add(1);
            }
            if occupied {
                return Some(cell);
            }
        }
        None
    }
}

impl core::iter::FusedIterator for OccupiedCells<'_> {}

#[cfg(test)]
mod tests {
    use super::*;

    fn rasteriser() -> Rasteriser {
        Rasteriser::try_new(800, 25).unwrap()
    }

    #[test]
    fn occupancy_grid_should_check_its_budget() {
        assert_eq!(
            OccupancyGrid::try_new(rasteriser(), [0u8; 511]).err(),
            Some(GridError::BufferTooSmall { needed_bytes: 512 })
        );
        let mut buffer = [0xFFu8; 600];
        let grid = OccupancyGrid::try_new(rasteriser(), &mut buffer[..]).unwrap();
        assert_eq!(grid.as_bytes().len(), 512);
        assert!(grid.as_bytes().iter().all(|&byte| byte == 0));
        assert_eq!(buffer[512], 0xFF, "bytes past the grid are not the grid's");
    }

    #[test]
    fn occupancy_grid_should_set_the_bit_of_the_hit() {
        let mut grid = OccupancyGrid::try_new(rasteriser(), [0u8; 512]).unwrap();
        assert_eq!(grid.insert(9000, 400), Some(Cell::new(48, 32)));
        // 32·64 + 48 = 2096: byte 262, bit 0. Then (49, 32): bit 1.
        assert_eq!(grid.as_bytes()[262], 0b01);
        assert_eq!(grid.insert(9000, 425), Some(Cell::new(49, 32)));
        assert_eq!(grid.as_bytes()[262], 0b11);
        assert_eq!(grid.get(48, 32), Some(true));
        assert_eq!(grid.get(47, 32), Some(false));
        assert_eq!(grid.get(64, 0), None);
        assert_eq!(grid.as_bytes().iter().map(|byte| byte.count_ones()).sum::<u32>(), 2);
        grid.clear();
        assert!(grid.as_bytes().iter().all(|&byte| byte == 0));
    }

    #[test]
    fn occupancy_grid_should_ignore_readings_without_a_return() {
        let mut grid = OccupancyGrid::try_new(rasteriser(), [0u8; 512]).unwrap();
        assert_eq!(grid.insert(0, 0), None);
        assert_eq!(grid.insert(0, 801), None);
        assert!(grid.as_bytes().iter().all(|&byte| byte == 0));
    }

    #[test]
    fn occupied_cells_should_list_hits_in_index_order() {
        let mut grid = OccupancyGrid::try_new(rasteriser(), [0u8; 512]).unwrap();
        grid.insert(0, 400);
        grid.insert(18_000, 400);
        grid.insert(9000, 800);
        let cells: Vec<Cell> = grid.occupied_cells().collect();
        assert_eq!(cells, [Cell::new(32, 16), Cell::new(63, 32), Cell::new(32, 48)]);
    }

    #[test]
    fn ternary_grid_should_free_the_beam_and_occupy_the_hit() {
        let mut grid = TernaryGrid::try_new(rasteriser(), [0u8; 1024]).unwrap();
        assert_eq!(grid.insert(0, 100), Some(Cell::new(32, 36)));
        for y in 32..36 {
            assert_eq!(grid.get(32, y), Some(CellState::Free), "row {y}");
        }
        assert_eq!(grid.get(32, 36), Some(CellState::Occupied));
        assert_eq!(grid.get(32, 37), Some(CellState::Unknown));
        assert_eq!(grid.get(31, 33), Some(CellState::Unknown));
        // Cell (32, 32) = 2080: byte 520, bits 0–1 → free.
        assert_eq!(grid.as_bytes()[520], 0b01);
        // (32, 36) = 2336: byte 584, bits 0–1 → occupied.
        assert_eq!(grid.as_bytes()[584], 0b10);
        assert_eq!(grid.occupied_cells().collect::<Vec<_>>(), [Cell::new(32, 36)]);
    }

    #[test]
    fn ternary_grid_should_keep_obstacles_against_later_and_earlier_beams() {
        // A hit at (32, 36), then a longer beam straight through it: the hit stays.
        let mut later = TernaryGrid::try_new(rasteriser(), [0u8; 1024]).unwrap();
        later.insert(0, 100);
        later.insert(0, 300);
        assert_eq!(later.get(32, 36), Some(CellState::Occupied));
        assert_eq!(later.get(32, 40), Some(CellState::Free));
        assert_eq!(later.get(32, 44), Some(CellState::Occupied));
        // The other order gives the same grid.
        let mut earlier = TernaryGrid::try_new(rasteriser(), [0u8; 1024]).unwrap();
        earlier.insert(0, 300);
        earlier.insert(0, 100);
        assert_eq!(earlier.as_bytes(), later.as_bytes());
        // A beam without a return does not clear an obstacle either.
        later.insert(0, 0);
        assert_eq!(later.get(32, 36), Some(CellState::Occupied));
        assert_eq!(later.get(32, 63), Some(CellState::Free));
    }

    #[test]
    fn ternary_grid_should_free_to_the_limit_without_a_return() {
        let mut grid = TernaryGrid::try_new(rasteriser(), [0u8; 1024]).unwrap();
        assert_eq!(grid.insert(-9000, 0), None);
        assert_eq!(grid.insert(18_000, 900), None); // beyond the map: seen free up to 800 mm
        for x in 0..=32 {
            assert_eq!(grid.get(x, 32), Some(CellState::Free), "column {x}");
        }
        for y in 0..=32 {
            assert_eq!(grid.get(32, y), Some(CellState::Free), "row {y}");
        }
        assert_eq!(grid.occupied_cells().count(), 0);
        assert_eq!(grid.get(33, 32), Some(CellState::Unknown));
    }

    #[test]
    fn ternary_grid_should_occupy_a_hit_in_the_origin_cell() {
        let mut grid = TernaryGrid::try_new(rasteriser(), [0u8; 1024]).unwrap();
        assert_eq!(grid.insert(4500, 10), Some(Cell::new(32, 32)));
        assert_eq!(grid.get(32, 32), Some(CellState::Occupied));
        assert_eq!(grid.as_bytes().iter().filter(|&&byte| byte != 0).count(), 1);
    }

    #[test]
    fn cell_state_should_round_trip_its_bits() {
        for state in [CellState::Unknown, CellState::Free, CellState::Occupied] {
            assert_eq!(CellState::from_bits(state.to_bits()), state);
        }
        assert_eq!(CellState::from_bits(3), CellState::Occupied);
    }
}
