//! Models of the parts on the module's I²C bus, as [`TwiDevice`]s.

use crate::TwiDevice;

/// A 24C256 serial EEPROM: 32 KiB, 16-bit addressing, 64-byte pages.
///
/// Datasheet behaviour modelled: a write's address pointer wraps within its page (bytes past the
/// page end overwrite its start); a read's pointer wraps at the end of the chip; after a write
/// STOP the chip is busy for its write cycle and NACKs its address (the master polls for the
/// ACK); with write protect on, data bytes are still acknowledged but not stored. The write cycle
/// is counted in transfers, not time: the chip NACKs the next `busy_polls` START conditions.
#[derive(Debug, Clone)]
pub struct Eeprom24c256 {
    /// The contents.
    pub memory: Vec<u8>,
    /// The chip's 7-bit address (0x50 + A2..A0).
    pub address: u8,
    /// The write-protect pin.
    pub write_protected: bool,
    /// How many STARTs a write cycle NACKs.
    pub busy_polls: u32,
    /// Completed page writes (for tests of wear and of the protocol).
    pub page_writes: u32,
    pointer: u16,
    address_bytes: u8,
    wrote_data: bool,
    busy: u32,
}

impl Eeprom24c256 {
    /// Bytes in the chip.
    pub const SIZE: usize = 32 * 1024;
    /// Bytes in a page.
    pub const PAGE: usize = 64;

    /// An erased chip (all `0xFF`) at `address`.
    #[must_use]
    pub fn new(address: u8) -> Self {
        Self::with_contents(address, vec![0xFF; Self::SIZE])
    }

    /// A chip holding `memory` (padded with `0xFF` or cut to 32 KiB).
    #[must_use]
    pub fn with_contents(address: u8, mut memory: Vec<u8>) -> Self {
        memory.resize(Self::SIZE, 0xFF);
        Self {
            memory,
            address,
            write_protected: false,
            busy_polls: 3,
            page_writes: 0,
            pointer: 0,
            address_bytes: 0,
            wrote_data: false,
            busy: 0,
        }
    }
}

impl TwiDevice for Eeprom24c256 {
    fn responds_to(&self, address: u8) -> bool {
        address == self.address
    }

    fn start(&mut self, _address: u8, read: bool) -> bool {
        if self.busy > 0 {
            self.busy -= 1;
            return false;
        }
        if !read {
            self.address_bytes = 0;
            self.wrote_data = false;
        }
        true
    }

    fn write(&mut self, _address: u8, byte: u8) -> bool {
        match self.address_bytes {
            0 => {
                self.pointer = u16::from(byte & 0x7F) << 8 | (self.pointer & 0x00FF);
                self.address_bytes = 1;
            }
            1 => {
                self.pointer = (self.pointer & 0xFF00) | u16::from(byte);
                self.address_bytes = 2;
            }
            _ => {
                if !self.write_protected {
                    self.memory[usize::from(self.pointer)] = byte;
                }
                self.wrote_data = true;
                // Within the page: the low six bits wrap, the page stays.
                let page = self.pointer & !(Self::PAGE as u16 - 1);
                self.pointer = page | (self.pointer.wrapping_add(1) & (Self::PAGE as u16 - 1));
            }
        }
        true
    }

    fn read(&mut self, _address: u8, _ack: bool) -> u8 {
        let byte = self.memory[usize::from(self.pointer)];
        self.pointer = (self.pointer + 1) % Self::SIZE as u16;
        byte
    }

    fn stop(&mut self, _address: u8) {
        if self.wrote_data {
            self.wrote_data = false;
            self.busy = self.busy_polls;
            if !self.write_protected {
                self.page_writes += 1;
            }
        }
    }
}
