//! The AVR board: the module's hardware traits on this MCU's peripherals.

use emr_module::board::{Board, System};

use crate::twi::Twi;
use crate::uart::Uart;
use crate::{chip, clock};

/// The board the firmware runs on.
pub struct AvrBoard {
    uart: Uart,
    twi: Twi,
}

impl AvrBoard {
    /// Brings up the interfaces (seed §6.6.2: "initialise the interfaces"). Interrupts are still
    /// off; `main` enables them.
    pub fn new() -> Self {
        clock::init();
        Self { uart: Uart::new(), twi: Twi::new() }
    }
}

impl System for AvrBoard {
    fn now_ms(&mut self) -> u32 {
        clock::now_ms()
    }

    fn restart(&mut self) {
        // The shortest watchdog period, then wait for it: the reset cause will say "watchdog".
        chip::watchdog_enable(chip::WATCHDOG_16MS);
        loop {
            core::hint::spin_loop();
        }
    }

    fn feed_watchdog(&mut self) {
        avr_device::asm::wdr();
    }
}

impl Board for AvrBoard {
    type Link = Uart;
    type Bus = Twi;

    fn link(&mut self) -> &mut Uart {
        &mut self.uart
    }

    fn bus(&mut self) -> &mut Twi {
        &mut self.twi
    }
}
