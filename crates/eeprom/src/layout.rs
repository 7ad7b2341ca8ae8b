//! Where everything lives in the 24C256 ([eeprom §2](../../../docs/eeprom.md#2-memory-map)).
//!
//! Every region starts on a 64-byte page boundary, so that a record that fits one page is
//! written with one page write, and nothing written here ever straddles two regions.

/// Bytes in the 24C256 (256 kbit).
pub const CAPACITY_BYTES: u16 = 0x8000;

/// Bytes per page write; a page write wraps inside its page, so it must not cross a boundary.
pub const PAGE_BYTES: u16 = 64;

/// The two copies of the directory ([eeprom §3](../../../docs/eeprom.md#3-directory)).
pub const DIRECTORY: [u16; 2] = [0x0040, 0x0080];

/// The two copies of the start-up variables ([eeprom §5](../../../docs/eeprom.md#5-start-up-variables)).
pub const STARTUP: [u16; 2] = [0x00C0, 0x0100];

/// The first byte of the network banks ([eeprom §4](../../../docs/eeprom.md#4-network-image)).
pub const BANKS_BASE: u16 = 0x0400;

/// The number of network banks (distinct networks the 32 sensor inputs can share).
pub const BANK_COUNT: u8 = 8;

/// Bytes reserved for one copy of a network image (16 pages).
pub const IMAGE_MAX_BYTES: u16 = 0x0400;

/// The local-map header page ([eeprom §6](../../../docs/eeprom.md#6-local-map)).
pub const MAP_HEADER: u16 = 0x4400;

/// The first byte of the local-map grid.
pub const MAP_GRID: u16 = 0x4440;

/// The largest local-map grid in bytes (1 bit per cell).
pub const MAP_GRID_MAX_BYTES: u16 = 0x0800;

/// The samples of the last scan ([eeprom §7](../../../docs/eeprom.md#7-scan-samples)).
pub const RANGES: u16 = 0x4C40;

/// Pages of the sample region: 12 samples of 5 bytes per page, at most 1,024 samples.
pub const RANGES_PAGES: u16 = 86;

/// The first byte after the regions this layout defines (the rest is free).
pub const FREE_BASE: u16 = RANGES + RANGES_PAGES * PAGE_BYTES;

/// The number of sensor inputs a directory maps (1 ..= 32).
pub const SENSOR_INPUTS: u8 = 32;

/// The address of copy `copy` (0 = A, 1 = B) of bank `bank`, or `None` for a bank or copy
/// that does not exist.
#[must_use]
pub fn image_address(bank: u8, copy: u8) -> Option<u16> {
    if bank >= BANK_COUNT || copy > 1 {
        return None;
    }
    let index = u16::from(bank).checked_mul(2)?.checked_add(u16::from(copy))?;
    BANKS_BASE.checked_add(index.checked_mul(IMAGE_MAX_BYTES)?)
}

/// Whether `address .. address + len` stays inside one page (an empty range always does).
#[must_use]
pub fn within_page(address: u16, len: usize) -> bool {
    let room = PAGE_BYTES.wrapping_sub(address.checked_rem(PAGE_BYTES).unwrap_or(0));
    len <= usize::from(room)
}

// The map of §2, checked at compile time.
const _: () = assert!(DIRECTORY[0] % PAGE_BYTES == 0 && DIRECTORY[1] % PAGE_BYTES == 0);
const _: () = assert!(STARTUP[0] % PAGE_BYTES == 0 && STARTUP[1] % PAGE_BYTES == 0);
const _: () = assert!(STARTUP[1] + PAGE_BYTES <= BANKS_BASE);
const _: () = assert!(BANKS_BASE + 2 * (BANK_COUNT as u16) * IMAGE_MAX_BYTES == MAP_HEADER);
const _: () = assert!(MAP_HEADER + PAGE_BYTES == MAP_GRID);
const _: () = assert!(MAP_GRID + MAP_GRID_MAX_BYTES == RANGES);
const _: () = assert!(FREE_BASE <= CAPACITY_BYTES);
const _: () = assert!(IMAGE_MAX_BYTES % PAGE_BYTES == 0 && BANKS_BASE % PAGE_BYTES == 0);

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn image_address_should_place_banks_back_to_back() {
        assert_eq!(image_address(0, 0), Some(0x0400));
        assert_eq!(image_address(0, 1), Some(0x0800));
        assert_eq!(image_address(7, 1), Some(0x4000));
        assert_eq!(image_address(8, 0), None);
        assert_eq!(image_address(0, 2), None);
    }

    #[test]
    fn within_page_should_detect_crossings() {
        assert!(within_page(0x40, 64));
        assert!(!within_page(0x41, 64));
        assert!(within_page(0x7F, 1));
        assert!(within_page(0x7F, 0));
    }
}
