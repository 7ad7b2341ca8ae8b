//! The UART: an interrupt fills a ring buffer; the main loop drains it through
//! [`emr_module::board::SerialLink`]. Transmission waits on the data register (a frame of at most
//! 72 bytes takes 6.3 ms at 115200 baud); the receive interrupt keeps running meanwhile.
//!
//! The ring is a [`Shared`]: touched by the receive interrupt (which runs with the interrupts
//! off) and by the main loop inside a critical section, so the two never overlap; a plain ring
//! with a byte index and a count replaces a `Deque`, whose general index arithmetic costs
//! several hundred bytes of flash here.
#![allow(unsafe_code)] // Reason: the receive handler's access to the ring (`Shared::in_handler`).

use crate::chip;
use crate::shared::Shared;

/// Receive buffer. The main loop drains it into the frame decoder byte by byte, so it only has
/// to hold what arrives while a request executes: the host waits for each response, so that is
/// little; a flood beyond it is counted as overruns (protocol §4.4) and the frame discarded.
pub const RX_CAPACITY: usize = 48;

/// The receive ring and the overrun count (`repr(C)`: a fixed layout, which
/// `cargo run -p emr-tests --bin loop_holds` reads in the simulator).
#[repr(C)]
struct Ring {
    bytes: [u8; RX_CAPACITY],
    /// Index of the oldest byte.
    head: u8,
    /// Bytes held.
    len: u8,
    /// Bytes lost since the main loop last asked (saturating).
    overruns: u16,
}

static RX: Shared<Ring> = Shared::new(Ring { bytes: [0; RX_CAPACITY], head: 0, len: 0, overruns: 0 });

const _: () = assert!(RX_CAPACITY < 128);

/// Called by the receive interrupt (the interrupts are off in it, so the ring needs no
/// critical section of its own).
pub fn on_receive() {
    let Some((byte, lost_before)) = chip::uart_take_received() else { return };
    // SAFETY: the receive interrupt's handler; the reference ends with it.
    let ring = unsafe { RX.in_handler() };
    let full = usize::from(ring.len) >= RX_CAPACITY;
    // A byte lost before this one, and this one if the ring is full.
    let lost = u16::from(lost_before) + u16::from(full);
    ring.overruns = ring.overruns.saturating_add(lost);
    if full {
        return;
    }
    // head, len < 48: the sum is below 96, and one subtraction wraps it.
    let mut tail = ring.head.wrapping_add(ring.len);
    if usize::from(tail) >= RX_CAPACITY {
        tail = tail.wrapping_sub(RX_CAPACITY as u8);
    }
    if let Some(slot) = ring.bytes.get_mut(usize::from(tail)) {
        *slot = byte;
    }
    ring.len = ring.len.wrapping_add(1);
}

/// The UART as the module's serial link.
pub struct Uart {
    _private: (),
}

impl Uart {
    /// Configures the UART (8N1, [`chip::BAUD`], receive interrupt on).
    pub fn new() -> Self {
        chip::uart_init();
        Self { _private: () }
    }
}

impl emr_module::board::SerialLink for Uart {
    fn read_byte(&mut self) -> Option<u8> {
        RX.with(|ring| {
            if ring.len == 0 {
                return None;
            }
            let byte = ring.bytes.get(usize::from(ring.head)).copied();
            let next = ring.head.wrapping_add(1);
            ring.head = if usize::from(next) >= RX_CAPACITY { 0 } else { next };
            ring.len = ring.len.wrapping_sub(1);
            byte
        })
    }

    fn write_byte(&mut self, byte: u8) {
        chip::uart_write(byte);
    }

    fn take_overruns(&mut self) -> u16 {
        RX.with(|ring| core::mem::take(&mut ring.overruns))
    }
}
