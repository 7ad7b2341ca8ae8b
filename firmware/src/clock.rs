//! Milliseconds since start-up, counted by the 1 kHz tick interrupt (Timer0, see `chip.rs`).

use core::cell::Cell;

use avr_device::interrupt::{self, Mutex};

static MILLIS: Mutex<Cell<u32>> = Mutex::new(Cell::new(0));

/// Starts the tick.
pub fn init() {
    crate::chip::tick_timer_init();
}

/// Called by the tick interrupt.
pub fn on_tick() {
    interrupt::free(|cs| {
        let millis = MILLIS.borrow(cs);
        millis.set(millis.get().wrapping_add(1));
    });
}

/// Milliseconds since start-up (wrapping).
pub fn now_ms() -> u32 {
    // A u32 takes four loads on the AVR: read it with the tick interrupt held off.
    interrupt::free(|cs| MILLIS.borrow(cs).get())
}
