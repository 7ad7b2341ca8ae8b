//! The local map's sine table in flash: 182 bytes that a plain `static` would copy into SRAM.
#![allow(unsafe_code)] // Reason: the table's `link_section`.

use emr_localmap::{QUARTER_SINE_LEN, QUARTER_SINE_Q15, SineTable};

#[unsafe(link_section = ".progmem.data")]
static QUARTER_SINE: [u16; QUARTER_SINE_LEN] = QUARTER_SINE_Q15;

/// [`SineTable`] reading [`QUARTER_SINE`] from flash with `lpm`.
#[derive(Debug, Clone, Copy)]
pub struct FlashSine;

impl SineTable for FlashSine {
    fn quarter_sine_q15(&self, index: usize) -> u16 {
        let index = index.min(QUARTER_SINE_LEN - 1);
        // SAFETY: `index` lies inside the `.progmem` table.
        unsafe { crate::progmem::read_u16(QUARTER_SINE.as_ptr().wrapping_add(index)) }
    }
}
