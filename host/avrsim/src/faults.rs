//! Faults injected into the simulated MCU (feature `simulator`), for the reliability tests
//! (`docs/reliability.md`):
//!
//! - [`Avr::hang`]: the firmware stops doing its work — it spins on one instruction with the
//!   interrupts as they were, or jumps to a given address (its panic handler) — so that only
//!   the watchdog can bring it back;
//! - [`Avr::hold_twi`]: a part on the I²C bus holds SCL (or SDA) low. On the AVR both stop the
//!   TWI: a START waits for a bus that never becomes free and a byte for a clock that never
//!   comes, so TWINT is never set and a STOP never completes. simavr's TWI exchanges whole
//!   messages and cannot be stalled from a bus device, so the hold sits between the firmware
//!   and the TWI: it takes the writes to TWCR that would move the bus and leaves TWINT clear.
#![allow(unsafe_code)] // Reason: simavr's core state is reached through its C structures.

use std::ffi::{CStr, c_void};

use simavr_ffi as ffi;

use crate::Avr;

/// How the firmware is made to hang.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Hang {
    /// An endless `rjmp .-2`, written into erased flash past the program, with the interrupt
    /// flag as it was: the interrupt handlers keep running, the main loop never comes back.
    Spin,
    /// A jump to this byte address (the panic handler, say), whatever runs there.
    JumpTo(u32),
}

/// A fault could not be injected.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum FaultError {
    /// The last flash word is used by the program, so no spin loop can be put there.
    #[error("no erased flash word at {0:#06x} for the spin loop")]
    FlashInUse(u32),
    /// The address is outside the flash.
    #[error("address {0:#06x} is outside the flash")]
    OutsideFlash(u32),
    /// The MCU has no TWI.
    #[error("the MCU has no TWI")]
    NoTwi,
}

// TWCR bits (the same on every AVR with a TWI).
const TWINT: u8 = 1 << 7;
const TWSTA: u8 = 1 << 5;
const TWSTO: u8 = 1 << 4;

/// The `Held` records installed now (their addresses): a TWCR handler whose parameter is one
/// of them is a hold. (Function pointers cannot be compared reliably.)
static HOLDS: std::sync::Mutex<Vec<usize>> = std::sync::Mutex::new(Vec::new());

fn is_hold(param: *mut c_void) -> bool {
    HOLDS.lock().is_ok_and(|holds| holds.contains(&(param as usize)))
}

/// The TWCR write handler the hold replaced, put back on release.
struct Held {
    original: ffi::avr_io_write_t,
    original_param: *mut c_void,
}

impl Avr {
    /// Makes the firmware hang from the next instruction on (see [`Hang`]). A sleeping MCU is
    /// woken to run it.
    ///
    /// # Errors
    /// [`FaultError`] when the spin loop has no room or the address is outside the flash.
    pub fn hang(&mut self, hang: Hang) -> Result<(), FaultError> {
        let core = self.raw_core();
        // SAFETY: the core is initialised and not running (`&mut self`); `flash` holds
        // `flashend + 1` bytes.
        unsafe {
            let flashend = (*core).flashend;
            let target = match hang {
                Hang::Spin => {
                    let at = flashend - 1;
                    let word = std::slice::from_raw_parts_mut((*core).flash.add(at as usize), 2);
                    if word != [0xFF, 0xFF] && word != [0xFF, 0xCF] {
                        return Err(FaultError::FlashInUse(at));
                    }
                    // `rjmp .-2`: 0xCFFF, little-endian.
                    word.copy_from_slice(&[0xFF, 0xCF]);
                    at
                }
                Hang::JumpTo(address) if address < flashend => address,
                Hang::JumpTo(address) => return Err(FaultError::OutsideFlash(address)),
            };
            (*core).pc = target;
            if (*core).state == ffi::cpu_Sleeping as i32 {
                (*core).state = ffi::cpu_Running as i32;
            }
        }
        Ok(())
    }

    /// Holds the I²C bus (`true`) or releases it (`false`). While it is held, writes to TWCR
    /// that start, continue or stop a transfer leave TWINT clear and a requested STOP pending;
    /// the others (enabling and disabling the TWI) reach simavr's TWI as usual, so a firmware
    /// that switches its TWI off and on starts clean once the bus is free again.
    ///
    /// # Errors
    /// [`FaultError::NoTwi`].
    pub fn hold_twi(&mut self, hold: bool) -> Result<(), FaultError> {
        let core = self.raw_core();
        // SAFETY: the core is not running; the io table has an entry for every I/O address;
        // the `Held` box lives while it is installed and is freed when it is removed.
        unsafe {
            let twcr = twcr_address(core).ok_or(FaultError::NoTwi)?;
            let slot = &mut (*core).io[usize::from(twcr - 32)].w;
            match (hold, is_hold(slot.param)) {
                (true, false) => {
                    let held = Box::new(Held { original: slot.c, original_param: slot.param });
                    let param = Box::into_raw(held);
                    if let Ok(mut holds) = HOLDS.lock() {
                        holds.push(param as usize);
                    }
                    slot.param = param.cast();
                    slot.c = Some(held_twcr_write);
                }
                (false, true) => {
                    if let Ok(mut holds) = HOLDS.lock() {
                        holds.retain(|&h| h != slot.param as usize);
                    }
                    let held = Box::from_raw(slot.param.cast::<Held>());
                    slot.c = held.original;
                    slot.param = held.original_param;
                }
                _ => {}
            }
        }
        Ok(())
    }

    /// Whether [`Avr::hold_twi`] holds the bus.
    #[must_use]
    pub fn twi_held(&mut self) -> bool {
        let core = self.raw_core();
        // SAFETY: as `hold_twi`.
        unsafe {
            twcr_address(core)
                .is_some_and(|twcr| is_hold((*core).io[usize::from(twcr - 32)].w.param))
        }
    }
}

/// The data address of the TWI's control register, from simavr's TWI peripheral.
///
/// # Safety
/// `core` is an initialised simavr core.
unsafe fn twcr_address(core: *mut ffi::avr_t) -> Option<u16> {
    // SAFETY: the io list holds the core's peripherals; the one of kind "twi" is an
    // `avr_twi_t`, which starts with its `avr_io_t`.
    unsafe {
        let mut io = (*core).io_port;
        while !io.is_null() {
            let kind = (*io).kind;
            if !kind.is_null() && CStr::from_ptr(kind).to_bytes() == b"twi" {
                return Some((*io.cast::<ffi::avr_twi_t>()).r_twcr);
            }
            io = (*io).next;
        }
        None
    }
}

/// simavr's write handler of TWCR while the bus is held.
unsafe extern "C" fn held_twcr_write(
    avr: *mut ffi::avr_t,
    address: ffi::avr_io_addr_t,
    value: u8,
    param: *mut c_void,
) {
    // SAFETY: `param` is the `Held` installed by `hold_twi`; `data` covers the I/O space.
    unsafe {
        let held = &*param.cast::<Held>();
        if value & (TWINT | TWSTA | TWSTO) == 0 {
            if let Some(original) = held.original {
                original(avr, address, value, held.original_param);
            }
            return;
        }
        // Writing one to TWINT clears it, and nothing on the bus sets it again; a STOP stays
        // requested.
        *(*avr).data.add(usize::from(address)) = value & !TWINT;
    }
}
