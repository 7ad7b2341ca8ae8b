//! Milliseconds since start-up, counted by the 1 kHz tick interrupt (Timer0, see `chip.rs`).

use core::cell::Cell;

use avr_device::interrupt::{self, Mutex};

static MILLIS: Mutex<Cell<u32>> = Mutex::new(Cell::new(0));
/// Milliseconds whose tick found the MCU asleep.
static ASLEEP: Mutex<Cell<u32>> = Mutex::new(Cell::new(0));
/// The main loop is about to sleep (set before `sleep`, cleared after).
static SLEEPING: Mutex<Cell<bool>> = Mutex::new(Cell::new(false));

/// Starts the tick.
pub fn init() {
    crate::chip::tick_timer_init();
}

/// Called by the tick interrupt.
pub fn on_tick() {
    interrupt::free(|cs| {
        let millis = MILLIS.borrow(cs);
        millis.set(millis.get().wrapping_add(1));
        if SLEEPING.borrow(cs).get() {
            let asleep = ASLEEP.borrow(cs);
            asleep.set(asleep.get().wrapping_add(1));
        }
    });
}

/// Sleeps until the next interrupt; the tick that ends it counts as a millisecond asleep.
pub fn idle() {
    interrupt::free(|cs| SLEEPING.borrow(cs).set(true));
    crate::chip::idle();
    interrupt::free(|cs| SLEEPING.borrow(cs).set(false));
}

/// Milliseconds spent asleep since start-up.
pub fn asleep_ms() -> u32 {
    interrupt::free(|cs| ASLEEP.borrow(cs).get())
}

/// Milliseconds since start-up (wrapping).
#[inline(never)]
pub fn now_ms() -> u32 {
    // A u32 takes four loads on the AVR: read it with the tick interrupt held off.
    interrupt::free(|cs| MILLIS.borrow(cs).get())
}
