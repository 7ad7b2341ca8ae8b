//! Constants kept in flash and read with `lpm`: as plain statics or constants they would be
//! copied into SRAM at reset (`.data`), a byte of SRAM for each byte.
#![allow(unsafe_code)] // Reason: `lpm` reads of program memory.

use emr_proto::request::MAX_RAMP_POINTS;

/// The default ramp's support points as `m c` carries them (`emr_module::motion::DEFAULT_POINTS`).
#[unsafe(link_section = ".progmem.data")]
static DEFAULT_RAMP_POINTS: [u8; 4 * MAX_RAMP_POINTS] = emr_module::motion::DEFAULT_POINTS.0;

/// The byte of flash at `address` (a `.progmem` static's address is its byte address in flash).
fn read_byte(address: *const u8) -> u8 {
    let byte: u8;
    // SAFETY: the callers pass addresses inside a `.progmem` static; `lpm` only reads program
    // memory.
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

/// Copies the first bytes of [`DEFAULT_RAMP_POINTS`] into `out`, as many as it holds.
pub fn default_ramp_points(out: &mut [u8]) {
    let start = DEFAULT_RAMP_POINTS.as_ptr();
    for (index, byte) in out.iter_mut().take(DEFAULT_RAMP_POINTS.len()).enumerate() {
        *byte = read_byte(start.wrapping_add(index));
    }
}
