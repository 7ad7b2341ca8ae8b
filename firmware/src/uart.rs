//! The UART: an interrupt fills a ring buffer; the main loop drains it through
//! [`emr_module::board::SerialLink`]. Transmission waits on the data register (a frame of at most
//! 72 bytes takes 6.3 ms at 115200 baud); the receive interrupt keeps running meanwhile.

use core::cell::{Cell, RefCell};

use avr_device::interrupt::{self, Mutex};
use heapless::Deque;

use crate::chip;

/// Receive buffer. The main loop drains it into the frame decoder byte by byte, so it only has
/// to hold what arrives while a request executes: the host waits for each response, so that is
/// little; a flood beyond it is counted as overruns (protocol §4.4) and the frame discarded.
pub const RX_CAPACITY: usize = 48;

static RX: Mutex<RefCell<Deque<u8, RX_CAPACITY>>> = Mutex::new(RefCell::new(Deque::new()));
static OVERRUNS: Mutex<Cell<u16>> = Mutex::new(Cell::new(0));

/// Called by the receive interrupt.
pub fn on_receive() {
    let Some((byte, lost_before)) = chip::uart_take_received() else { return };
    interrupt::free(|cs| {
        let overruns = OVERRUNS.borrow(cs);
        if lost_before {
            overruns.set(overruns.get().saturating_add(1));
        }
        if RX.borrow(cs).borrow_mut().push_back(byte).is_err() {
            overruns.set(overruns.get().saturating_add(1));
        }
    });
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
        interrupt::free(|cs| RX.borrow(cs).borrow_mut().pop_front())
    }

    fn write_byte(&mut self, byte: u8) {
        chip::uart_write(byte);
    }

    fn take_overruns(&mut self) -> u16 {
        interrupt::free(|cs| OVERRUNS.borrow(cs).replace(0))
    }
}
