//! The last local map: a header page and a 1-bit-per-cell grid
//! ([eeprom §6](../../../docs/eeprom.md#6-local-map)).

use emr_proto::crc::crc16;

use crate::layout::MAP_GRID_MAX_BYTES;
use crate::{RecordError, read_u16, write_u16};

/// The magic of a map header.
pub const MAGIC: [u8; 2] = *b"LM";

/// The header version this crate reads and writes.
pub const VERSION: u8 = 1;

/// Bytes of the header, CRC included.
pub const HEADER_BYTES: usize = 32;

/// Byte positions of the map header.
pub mod field {
    use core::ops::Range;
    /// `"LM"`.
    pub const MAGIC: Range<usize> = 0..2;
    /// [`super::VERSION`].
    pub const VERSION: usize = 2;
    /// Reserved, 0.
    pub const RESERVED: usize = 3;
    /// The scan's sequence number (u16 LE).
    pub const SEQUENCE: Range<usize> = 4..6;
    /// Grid width in cells (u16 LE).
    pub const WIDTH: Range<usize> = 6..8;
    /// Grid height in cells (u16 LE).
    pub const HEIGHT: Range<usize> = 8..10;
    /// Cell size, millimetres (u16 LE).
    pub const CELL_SIZE: Range<usize> = 10..12;
    /// The sensor's cell, x (u16 LE): the origin shift `P_o` of seed §5.1.1.
    pub const ORIGIN_X: Range<usize> = 12..14;
    /// The sensor's cell, y (u16 LE).
    pub const ORIGIN_Y: Range<usize> = 14..16;
    /// The heading at the scan, centidegrees (i16 LE; 0 if unknown).
    pub const HEADING: Range<usize> = 16..18;
    /// Grid bytes, `ceil(width · height / 8)` (u16 LE).
    pub const GRID_BYTES: Range<usize> = 18..20;
    /// CRC-16 of the grid bytes (u16 LE).
    pub const GRID_CRC: Range<usize> = 20..22;
    /// Reserved, 0.
    pub const RESERVED_TAIL: Range<usize> = 22..30;
    /// CRC-16 of header bytes 0 .. 30 (u16 LE).
    pub const CRC: Range<usize> = 30..32;
}

/// The representation of the map header.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct MapHeader {
    /// The scan's sequence number.
    pub sequence: u16,
    /// Width in cells.
    pub width_cells: u16,
    /// Height in cells.
    pub height_cells: u16,
    /// Cell size, millimetres.
    pub cell_size_mm: u16,
    /// The sensor's cell, x.
    pub origin_x_cells: u16,
    /// The sensor's cell, y.
    pub origin_y_cells: u16,
    /// Heading at the scan, centidegrees.
    pub heading_cdeg: i16,
    /// The CRC-16 of the grid bytes.
    pub grid_crc: u16,
}

impl MapHeader {
    /// The grid's bytes, `ceil(width · height / 8)`, or `None` if over
    /// [`MAP_GRID_MAX_BYTES`].
    #[must_use]
    pub fn grid_bytes(&self) -> Option<u16> {
        let cells = u32::from(self.width_cells).checked_mul(u32::from(self.height_cells))?;
        let bytes = u16::try_from(cells.div_ceil(8)).ok()?;
        (bytes <= MAP_GRID_MAX_BYTES).then_some(bytes)
    }

    /// A header for `grid` (1 bit per cell, row-major, least significant bit first).
    ///
    /// # Errors
    /// [`RecordError::BadField`] if the grid's length is not `ceil(width · height / 8)` or too long.
    pub fn for_grid(mut self, grid: &[u8]) -> Result<Self, RecordError> {
        let bytes = self.grid_bytes().ok_or(RecordError::BadField)?;
        if usize::from(bytes) != grid.len() {
            return Err(RecordError::BadField);
        }
        self.grid_crc = crc16(grid);
        Ok(self)
    }

    /// Parses the header.
    ///
    /// # Errors
    /// [`RecordError`] for a short buffer, bad magic, version or CRC, or a grid too large.
    pub fn parse(bytes: &[u8]) -> Result<Self, RecordError> {
        let record = bytes.get(..HEADER_BYTES).ok_or(RecordError::Truncated)?;
        if record[field::MAGIC] != MAGIC {
            return Err(RecordError::BadMagic);
        }
        if crc16(&record[..field::CRC.start]) != read_u16(&record[field::CRC]) {
            return Err(RecordError::BadChecksum);
        }
        if record[field::VERSION] != VERSION {
            return Err(RecordError::UnsupportedVersion(record[field::VERSION]));
        }
        let header = Self {
            sequence: read_u16(&record[field::SEQUENCE]),
            width_cells: read_u16(&record[field::WIDTH]),
            height_cells: read_u16(&record[field::HEIGHT]),
            cell_size_mm: read_u16(&record[field::CELL_SIZE]),
            origin_x_cells: read_u16(&record[field::ORIGIN_X]),
            origin_y_cells: read_u16(&record[field::ORIGIN_Y]),
            heading_cdeg: i16::from_le_bytes(read_u16(&record[field::HEADING]).to_le_bytes()),
            grid_crc: read_u16(&record[field::GRID_CRC]),
        };
        if header.grid_bytes() != Some(read_u16(&record[field::GRID_BYTES])) {
            return Err(RecordError::BadField);
        }
        Ok(header)
    }

    /// Writes the header into the first [`HEADER_BYTES`] of `out`.
    ///
    /// # Errors
    /// [`RecordError::Truncated`] for a short buffer, [`RecordError::BadField`] for a grid too large.
    pub fn emit(&self, out: &mut [u8]) -> Result<(), RecordError> {
        let grid_bytes = self.grid_bytes().ok_or(RecordError::BadField)?;
        let record = out.get_mut(..HEADER_BYTES).ok_or(RecordError::Truncated)?;
        record.fill(0);
        record[field::MAGIC].copy_from_slice(&MAGIC);
        record[field::VERSION] = VERSION;
        write_u16(&mut record[field::SEQUENCE], self.sequence);
        write_u16(&mut record[field::WIDTH], self.width_cells);
        write_u16(&mut record[field::HEIGHT], self.height_cells);
        write_u16(&mut record[field::CELL_SIZE], self.cell_size_mm);
        write_u16(&mut record[field::ORIGIN_X], self.origin_x_cells);
        write_u16(&mut record[field::ORIGIN_Y], self.origin_y_cells);
        record[field::HEADING].copy_from_slice(&self.heading_cdeg.to_le_bytes());
        write_u16(&mut record[field::GRID_BYTES], grid_bytes);
        write_u16(&mut record[field::GRID_CRC], self.grid_crc);
        let crc = crc16(&record[..field::CRC.start]);
        write_u16(&mut record[field::CRC], crc);
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn map_header_should_round_trip() {
        let grid = [0x81_u8; 8];
        let header = MapHeader {
            sequence: 7,
            width_cells: 8,
            height_cells: 8,
            cell_size_mm: 50,
            origin_x_cells: 4,
            origin_y_cells: 0,
            heading_cdeg: -4500,
            grid_crc: 0,
        }
        .for_grid(&grid)
        .unwrap();
        let mut bytes = [0_u8; 32];
        header.emit(&mut bytes).unwrap();
        assert_eq!(&bytes[18..20], &[8, 0]);
        assert_eq!(MapHeader::parse(&bytes), Ok(header));
    }

    #[test]
    fn map_header_should_refuse_an_oversized_grid() {
        let header = MapHeader {
            sequence: 0,
            width_cells: 200,
            height_cells: 200,
            cell_size_mm: 50,
            origin_x_cells: 0,
            origin_y_cells: 0,
            heading_cdeg: 0,
            grid_crc: 0,
        };
        assert_eq!(header.grid_bytes(), None);
        assert_eq!(header.emit(&mut [0_u8; 32]), Err(RecordError::BadField));
    }
}
