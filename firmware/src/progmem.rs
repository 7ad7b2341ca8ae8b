//! Constants kept in flash and read with `lpm` (the default ramp's points here, the sine table in
//! `sine.rs`): as plain statics or constants they would be copied into SRAM at reset (`.data`),
//! a byte of SRAM for each byte.
#![allow(unsafe_code)] // Reason: `lpm` reads of program memory.

use emr_proto::request::MAX_RAMP_POINTS;

/// The default ramp's support points as `m c` carries them (`emr_module::motion::DEFAULT_POINTS`).
#[unsafe(link_section = ".progmem.data")]
static DEFAULT_RAMP_POINTS: [u8; 4 * MAX_RAMP_POINTS] = emr_module::motion::DEFAULT_POINTS.0;

/// The byte of flash at `address` (a `.progmem` static's address is its byte address in flash).
///
/// # Safety
/// `address` lies inside a `.progmem` static.
unsafe fn read_byte(address: *const u8) -> u8 {
    let byte: u8;
    // SAFETY: the caller's contract; `lpm` only reads program memory.
    unsafe {
        core::arch::asm!(
            "lpm {byte}, Z",
            byte = out(reg) byte,
            in("Z") address as usize as u16,
            options(nostack, preserves_flags, readonly),
        );
    }
    byte
}

/// The little-endian `u16` of flash at `address`.
///
/// # Safety
/// `address` lies inside a `.progmem` static.
pub unsafe fn read_u16(address: *const u16) -> u16 {
    let low: u8;
    let high: u8;
    // SAFETY: the caller's contract; `lpm` only reads program memory.
    unsafe {
        core::arch::asm!(
            "lpm {low}, Z+",
            "lpm {high}, Z",
            low = out(reg) low,
            high = out(reg) high,
            inout("Z") address as usize as u16 => _,
            options(nostack, preserves_flags, readonly),
        );
    }
    u16::from_le_bytes([low, high])
}

/// Copies the first bytes of [`DEFAULT_RAMP_POINTS`] into `out`, as many as it holds.
pub fn default_ramp_points(out: &mut [u8]) {
    let start = DEFAULT_RAMP_POINTS.as_ptr();
    for (index, byte) in out.iter_mut().take(DEFAULT_RAMP_POINTS.len()).enumerate() {
        // SAFETY: `index` lies inside the table.
        *byte = unsafe { read_byte(start.wrapping_add(index)) };
    }
}
