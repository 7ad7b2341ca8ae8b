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

/// A PCF8591 8-bit A/D and D/A converter: four analog inputs, one analog output, I²C at
/// `0x48 + (A2 A1 A0)`.
///
/// Datasheet behaviour modelled (NXP PCF8591, §8): the first byte of a write transfer is the
/// control byte — channel (bits 1–0), auto-increment (bit 2), input programming (bits 5–4:
/// four single-ended inputs, three differential against AIN3, two single-ended and one
/// differential, two differential), analog output enable (bit 6); further bytes of the
/// transfer set the D/A value. A conversion starts at each acknowledge clock of a read
/// transfer (its address and every data byte) and is sent in the *next* byte, so the first
/// byte of a read is the result of the previous read transfer's last conversion, `0x80` after
/// power-on. With auto-increment the channel advances after each conversion.
///
/// The analog side is [`Pcf8591::inputs_mv`], set by the owner before a transfer: the
/// conversion samples it at the byte it belongs to. Codes are `floor(V · 256 / V_ref)`,
/// clamped to 0 … 255 (differential channels: two's complement, −128 … 127).
#[derive(Debug, Clone)]
pub struct Pcf8591 {
    /// The chip's 7-bit address (`0x48` … `0x4F`).
    pub address: u8,
    /// The four inputs AIN0 … AIN3, millivolts.
    pub inputs_mv: [u32; 4],
    /// The reference voltage V_REF − V_AGND, millivolts.
    pub reference_mv: u32,
    /// The last control byte written.
    pub control: u8,
    /// The D/A converter's value.
    pub dac: u8,
    /// Conversions made (one per acknowledge clock of a read transfer).
    pub conversions: u32,
    /// The channel the next conversion reads.
    channel: u8,
    /// The byte the next read sends.
    shown: u8,
    /// The conversion in progress, sent after `shown`.
    converting: u8,
    /// Bytes written in the current write transfer.
    written: u32,
}

impl Pcf8591 {
    /// The power-on value of the data register.
    pub const POWER_ON_RESULT: u8 = 0x80;

    /// A converter at `address` with its inputs at 0 V and a 5 V reference.
    #[must_use]
    pub fn new(address: u8) -> Self {
        Self {
            address,
            inputs_mv: [0; 4],
            reference_mv: 5000,
            control: 0,
            dac: 0,
            conversions: 0,
            channel: 0,
            shown: Self::POWER_ON_RESULT,
            converting: Self::POWER_ON_RESULT,
            written: 0,
        }
    }

    /// Channels of the current input programming (bits 5–4 of the control byte).
    const fn channel_count(&self) -> u8 {
        match (self.control >> 4) & 0x03 {
            0 => 4,
            1 | 2 => 3,
            _ => 2,
        }
    }

    /// The channel the next conversion reads.
    #[must_use]
    pub const fn channel(&self) -> u8 {
        self.channel
    }

    /// Whether the analog output is on (control bit 6).
    #[must_use]
    pub const fn analog_output_enabled(&self) -> bool {
        self.control & 0x40 != 0
    }

    fn single_ended(&self, input: usize) -> u8 {
        let reference = u64::from(self.reference_mv.max(1));
        let code = u64::from(self.inputs_mv[input]) * 256 / reference;
        u8::try_from(code.min(255)).unwrap_or(u8::MAX)
    }

    fn differential(&self, positive: usize, negative: usize) -> u8 {
        let reference = i64::from(self.reference_mv.max(1));
        let difference = i64::from(self.inputs_mv[positive]) - i64::from(self.inputs_mv[negative]);
        let code = (difference * 256).div_euclid(reference).clamp(-128, 127);
        // Two's complement in one byte.
        i8::try_from(code).unwrap_or(0).to_le_bytes()[0]
    }

    /// Converts the current channel now, then advances it if auto-increment is on.
    fn convert(&mut self) -> u8 {
        let channel = usize::from(self.channel);
        let code = match ((self.control >> 4) & 0x03, channel) {
            (0, c) => self.single_ended(c),
            (1, c) => self.differential(c, 3),
            (2, 0 | 1) => self.single_ended(channel),
            (2, _) | (3, 1) => self.differential(2, 3),
            _ => self.differential(0, 1),
        };
        self.conversions = self.conversions.wrapping_add(1);
        if self.control & 0x04 != 0 {
            self.channel = (self.channel + 1) % self.channel_count();
        }
        code
    }
}

impl TwiDevice for Pcf8591 {
    fn responds_to(&self, address: u8) -> bool {
        address == self.address
    }

    fn start(&mut self, _address: u8, read: bool) -> bool {
        if read {
            // The conversion started at the last acknowledge of the previous read is done; a
            // new one starts at this address's acknowledge.
            self.shown = self.converting;
            self.converting = self.convert();
        } else {
            self.written = 0;
        }
        true
    }

    fn write(&mut self, _address: u8, byte: u8) -> bool {
        if self.written == 0 {
            self.control = byte;
            // An invalid channel for the programming selects the last valid one.
            self.channel = (byte & 0x03).min(self.channel_count() - 1);
        } else {
            self.dac = byte;
        }
        self.written = self.written.saturating_add(1);
        true
    }

    fn read(&mut self, _address: u8, _ack: bool) -> u8 {
        let byte = self.shown;
        self.shown = self.converting;
        // The acknowledge clock of this byte starts the next conversion, acknowledged or not.
        self.converting = self.convert();
        byte
    }

    fn stop(&mut self, _address: u8) {}
}
