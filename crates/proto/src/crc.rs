//! CRC-16/IBM-3740 (also called CRC-16/CCITT-FALSE), the check sum of every frame
//! ([protocol §1.3](../../../docs/protocol.md#13-crc)) and of every EEPROM record.
//!
//! Parameters: polynomial `0x1021`, initial value `0xFFFF`, no reflection, no final XOR.
//! The check value of the ASCII string `123456789` is `0x29B1`.
//!
//! The update runs bit by bit with no table: a 512-byte table would have to live in the AVR's
//! 2 KiB SRAM (statics are copied there), and frames are short.

/// Incremental CRC-16/IBM-3740.
///
/// ```
/// use emr_proto::crc::Crc16;
/// let mut crc = Crc16::new();
/// crc.update(b"1234");
/// crc.update(b"56789");
/// assert_eq!(crc.finish(), 0x29B1);
/// assert_eq!(emr_proto::crc::crc16(b"123456789"), 0x29B1);
/// ```
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Crc16 {
    state: u16,
}

impl Crc16 {
    /// The polynomial, MSB first, without the implicit x^16 term.
    pub const POLYNOMIAL: u16 = 0x1021;
    /// The register's value before the first byte.
    pub const INITIAL: u16 = 0xFFFF;

    /// A fresh CRC register.
    #[must_use]
    pub const fn new() -> Self {
        Self { state: Self::INITIAL }
    }

    /// Feeds one byte.
    pub const fn update_byte(&mut self, byte: u8) {
        let mut state = self.state ^ ((byte as u16) << 8);
        let mut bit: u8 = 0;
        while bit < 8 {
            state = if state & 0x8000 != 0 { (state << 1) ^ Self::POLYNOMIAL } else { state << 1 };
            bit += 1;
        }
        self.state = state;
    }

    /// Feeds a slice of bytes.
    #[inline]
    pub fn update(&mut self, bytes: &[u8]) {
        self.state = updated(self.state, bytes);
    }

    /// The check sum of everything fed so far (the register is not consumed).
    #[must_use]
    pub const fn finish(&self) -> u16 {
        self.state
    }
}

impl Default for Crc16 {
    fn default() -> Self {
        Self::new()
    }
}

/// The register `state` after `bytes`: one routine for every caller (the firmware has several),
/// taking and returning the register by value, so that no caller keeps it in memory for it.
#[inline(never)]
fn updated(state: u16, bytes: &[u8]) -> u16 {
    let mut crc = Crc16 { state };
    for &byte in bytes {
        crc.update_byte(byte);
    }
    crc.state
}

/// The CRC-16/IBM-3740 of `bytes`.
#[must_use]
pub fn crc16(bytes: &[u8]) -> u16 {
    let mut crc = Crc16::new();
    crc.update(bytes);
    crc.finish()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn crc_should_match_the_catalogue_check_value() {
        assert_eq!(crc16(b"123456789"), 0x29B1);
    }

    #[test]
    fn crc_of_nothing_should_be_the_initial_value() {
        assert_eq!(crc16(&[]), 0xFFFF);
    }

    #[test]
    fn crc_should_detect_a_single_bit_flip() {
        let reference = crc16(b"emr-scanner");
        let mut bytes = *b"emr-scanner";
        for index in 0..bytes.len() {
            for bit in 0..8 {
                bytes[index] ^= 1 << bit;
                assert_ne!(crc16(&bytes), reference);
                bytes[index] ^= 1 << bit;
            }
        }
    }

    #[test]
    fn crc_should_be_the_same_in_one_piece_and_in_parts() {
        let data: [u8; 40] = core::array::from_fn(|i| (i * 37 % 251) as u8);
        let mut crc = Crc16::new();
        for chunk in data.chunks(7) {
            crc.update(chunk);
        }
        assert_eq!(crc.finish(), crc16(&data));
    }
}
