//! The directory: which bank each sensor input uses and which copy of each bank is committed
//! ([eeprom §3](../../../docs/eeprom.md#3-directory)).
//!
//! Two copies live in two pages ([`crate::layout::DIRECTORY`]); the valid one with the newer
//! generation is current ([`Directory::select`]). A commit writes the other page, so a torn
//! write leaves the current one intact (the commit protocol of
//! [eeprom §3.2](../../../docs/eeprom.md#32-commit-protocol)).

use emr_proto::crc::crc16;

use crate::layout::{BANK_COUNT, SENSOR_INPUTS};
use crate::{RecordError, read_u16, write_u16};

/// The magic of a directory record.
pub const MAGIC: [u8; 2] = *b"ED";

/// The layout version the directory declares (the memory map of §2 and every record format).
pub const LAYOUT_VERSION: u8 = 1;

/// Bytes of a directory record, CRC included.
pub const RECORD_BYTES: usize = 48;

/// The slot value of a sensor input with no network.
pub const NO_BANK: u8 = 0xFF;

/// Byte positions of a directory record.
pub mod field {
    use core::ops::Range;
    /// `"ED"`.
    pub const MAGIC: Range<usize> = 0..2;
    /// [`super::LAYOUT_VERSION`].
    pub const VERSION: usize = 2;
    /// Reserved, 0.
    pub const RESERVED: usize = 3;
    /// The generation (u16 LE, wrapping).
    pub const GENERATION: Range<usize> = 4..6;
    /// Sensor input n (1 ..= 32) uses the bank in byte `SLOTS.start + n − 1`.
    pub const SLOTS: Range<usize> = 6..38;
    /// Bit b set: bank b's committed copy is B, clear: A.
    pub const ACTIVE_COPY: usize = 38;
    /// Bit b set: bank b holds a committed image.
    pub const PRESENT: usize = 39;
    /// Reserved, 0.
    pub const RESERVED_TAIL: Range<usize> = 40..46;
    /// CRC-16 of bytes 0 .. 46 (u16 LE).
    pub const CRC: Range<usize> = 46..48;
}

/// The representation of a directory record.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Directory {
    /// Incremented (wrapping) by every commit.
    pub generation: u16,
    /// The bank of sensor input n at index n − 1, or [`NO_BANK`].
    pub slots: [u8; SENSOR_INPUTS as usize],
    /// Bit b: the committed copy of bank b (0 = A, 1 = B).
    pub active_copy: u8,
    /// Bit b: bank b holds a committed image.
    pub present: u8,
}

impl Default for Directory {
    fn default() -> Self {
        Self::EMPTY
    }
}

impl Directory {
    /// A directory with no banks and no slots, at generation 0.
    pub const EMPTY: Self = Self {
        generation: 0,
        slots: [NO_BANK; SENSOR_INPUTS as usize],
        active_copy: 0,
        present: 0,
    };

    /// Parses a directory record.
    ///
    /// # Errors
    /// [`RecordError`] for a short buffer, a bad magic, version or CRC, or a slot naming a bank
    /// that does not exist.
    pub fn parse(bytes: &[u8]) -> Result<Self, RecordError> {
        let record = bytes.get(..RECORD_BYTES).ok_or(RecordError::Truncated)?;
        // Byte by byte: cheaper than comparing subslices on a small MCU.
        if record[0] != MAGIC[0] || record[1] != MAGIC[1] {
            return Err(RecordError::BadMagic);
        }
        let stored = u16::from_le_bytes([record[field::CRC.start], record[field::CRC.start + 1]]);
        if crc16(&record[..field::CRC.start]) != stored {
            return Err(RecordError::BadChecksum);
        }
        if record[field::VERSION] != LAYOUT_VERSION {
            return Err(RecordError::UnsupportedVersion(record[field::VERSION]));
        }
        let mut slots = [NO_BANK; SENSOR_INPUTS as usize];
        slots.copy_from_slice(&record[field::SLOTS]);
        if slots.iter().any(|&bank| bank != NO_BANK && bank >= BANK_COUNT) {
            return Err(RecordError::BadField);
        }
        Ok(Self {
            generation: read_u16(&record[field::GENERATION]),
            slots,
            active_copy: record[field::ACTIVE_COPY],
            present: record[field::PRESENT],
        })
    }

    /// Writes the record into the first [`RECORD_BYTES`] of `out`.
    ///
    /// # Errors
    /// [`RecordError::Truncated`] if `out` is too short.
    pub fn emit(&self, out: &mut [u8]) -> Result<(), RecordError> {
        let record = out.get_mut(..RECORD_BYTES).ok_or(RecordError::Truncated)?;
        record.fill(0);
        (record[0], record[1]) = (MAGIC[0], MAGIC[1]);
        record[field::VERSION] = LAYOUT_VERSION;
        write_u16(&mut record[field::GENERATION], self.generation);
        record[field::SLOTS].copy_from_slice(&self.slots);
        record[field::ACTIVE_COPY] = self.active_copy;
        record[field::PRESENT] = self.present;
        let crc = crc16(&record[..field::CRC.start]);
        write_u16(&mut record[field::CRC], crc);
        Ok(())
    }

    /// The bank of sensor input `input` (1 ..= 32), if it has one.
    #[must_use]
    pub fn bank_of(&self, input: u8) -> Option<u8> {
        let bank = *self.slots.get(usize::from(input.checked_sub(1)?))?;
        (bank != NO_BANK).then_some(bank)
    }

    /// The committed copy (0 = A, 1 = B) of `bank`, if the bank holds an image.
    #[must_use]
    pub fn committed_copy(&self, bank: u8) -> Option<u8> {
        let bit = 1_u8.checked_shl(u32::from(bank))?;
        if bank >= BANK_COUNT || self.present & bit == 0 {
            return None;
        }
        Some(u8::from(self.active_copy & bit != 0))
    }

    /// The copy of `bank` an upload writes: the one not committed (A for an empty bank).
    #[must_use]
    pub fn inactive_copy(&self, bank: u8) -> u8 {
        match self.committed_copy(bank) {
            Some(copy) => copy ^ 1,
            None => 0,
        }
    }

    /// The directory after committing copy `copy` of `bank`: that copy becomes the bank's,
    /// and the generation advances (wrapping).
    #[must_use]
    pub fn with_commit(&self, bank: u8, copy: u8) -> Self {
        let bit = 1_u8.checked_shl(u32::from(bank)).unwrap_or(0);
        let mut next = *self;
        next.present |= bit;
        next.active_copy = if copy != 0 { next.active_copy | bit } else { next.active_copy & !bit };
        next.generation = self.generation.wrapping_add(1);
        next
    }

    /// Whether generation `a` is newer than `b` in wrapping (serial-number) order.
    #[must_use]
    pub fn is_newer(a: u16, b: u16) -> bool {
        let difference = i16::from_le_bytes(a.wrapping_sub(b).to_le_bytes());
        difference > 0
    }

    /// Picks the current directory from the two pages' parse results: the valid one, or of
    /// two valid ones the newer; returns it with the index of its page.
    #[must_use]
    pub fn select(
        first: Result<Self, RecordError>,
        second: Result<Self, RecordError>,
    ) -> Option<(Self, usize)> {
        match (first, second) {
            (Ok(a), Ok(b)) => {
                if Self::is_newer(b.generation, a.generation) {
                    Some((b, 1))
                } else {
                    Some((a, 0))
                }
            }
            (Ok(a), Err(_)) => Some((a, 0)),
            (Err(_), Ok(b)) => Some((b, 1)),
            (Err(_), Err(_)) => None,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn directory_should_round_trip() {
        let mut directory = Directory::EMPTY.with_commit(3, 1);
        directory.slots[0] = 3;
        let mut bytes = [0_u8; 64];
        directory.emit(&mut bytes).unwrap();
        assert_eq!(&bytes[..6], &[b'E', b'D', 1, 0, 1, 0]);
        assert_eq!(bytes[field::ACTIVE_COPY], 0b1000);
        assert_eq!(Directory::parse(&bytes), Ok(directory));
        assert_eq!(directory.bank_of(1), Some(3));
        assert_eq!(directory.bank_of(2), None);
        assert_eq!(directory.bank_of(0), None);
        assert_eq!(directory.committed_copy(3), Some(1));
        assert_eq!(directory.inactive_copy(3), 0);
        assert_eq!(directory.inactive_copy(2), 0);
    }

    #[test]
    fn directory_should_refuse_a_torn_record() {
        let mut bytes = [0_u8; 64];
        Directory::EMPTY.emit(&mut bytes).unwrap();
        bytes[20] = 0x00;
        assert_eq!(Directory::parse(&bytes), Err(RecordError::BadChecksum));
    }

    #[test]
    fn select_should_prefer_the_newer_valid_copy() {
        let old = Directory { generation: 0xFFFF, ..Directory::EMPTY };
        let new = Directory { generation: 0x0000, ..Directory::EMPTY };
        assert_eq!(Directory::select(Ok(old), Ok(new)), Some((new, 1)));
        assert_eq!(Directory::select(Ok(new), Ok(old)), Some((new, 0)));
        assert_eq!(Directory::select(Err(RecordError::BadChecksum), Ok(old)), Some((old, 1)));
        assert_eq!(Directory::select(Err(RecordError::BadMagic), Err(RecordError::BadMagic)), None);
    }
}
