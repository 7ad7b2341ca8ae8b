//! AVR firmware of the emr-scanner module: wiring only. All decisions are made by
//! `emr_module::Module`; this crate connects its traits to the MCU's registers.
//!
//! | file | what |
//! |---|---|
//! | `chip/` | the MCU's registers and pins, one module per family (registers, package) |
//! | `shared.rs` | the one type of state shared with the interrupt handlers |
//! | `board.rs` | the module's board traits on those peripherals |
//! | `uart.rs` | interrupt-driven receive ring buffer, blocking transmit |
//! | `twi.rs` | I²C master with bounded waits, and the interrupt-driven I²C slave (protocol §5) |
//! | `clock.rs` | 1 kHz tick |
//! | `stepper.rs` | Timer1 step interrupts and the two axes |
//! | `vectors.rs` | the two step vectors, one handler body for both |
#![no_std]
#![no_main]
#![deny(unsafe_code)]
#![feature(abi_avr_interrupt, asm_experimental_arch)]

mod board;
mod chip;
mod clock;
mod progmem;
mod shared;
mod sine;
mod stepper;
mod twi;
mod uart;
mod vectors;

use emr_module::{Identity, Module, parse_version_part};
use emr_proto::ResetCause;

/// The version reported in the status: this crate's `Cargo.toml` version.
const FIRMWARE_VERSION: [u8; 3] = [
    parse_version_part(env!("CARGO_PKG_VERSION_MAJOR")),
    parse_version_part(env!("CARGO_PKG_VERSION_MINOR")),
    parse_version_part(env!("CARGO_PKG_VERSION_PATCH")),
];

/// The module's logic lives in a static, not on the stack: its size is then part of the static
/// SRAM figure that `cargo xtask firmware` checks against the budget. It starts with every byte
/// zero (`Identity::UNKNOWN`), so it sits in `.bss` and costs no program memory; `main` sets the
/// identity.
static mut MODULE: Module = Module::new(Identity::UNKNOWN);

#[avr_device::entry]
fn main() -> ! {
    // First: after a watchdog reset the watchdog runs at its shortest period until WDRF is clear.
    let reset_cause = ResetCause(chip::take_reset_cause());
    chip::watchdog_enable(chip::WATCHDOG_1S);
    let mut board = board::AvrBoard::new();
    #[allow(unsafe_code)] // Reason: the handlers only touch their own Mutex-guarded statics.
    unsafe {
        avr_device::interrupt::enable()
    };
    #[allow(unsafe_code, static_mut_refs)] // Reason: `main` is the only user, and it never returns.
    let module = unsafe { &mut MODULE };
    module.set_identity(Identity { mcu: chip::MCU, firmware_version: FIRMWARE_VERSION });
    module.start(&mut board, reset_cause);
    loop {
        module.poll(&mut board);
        // A request written over I²C (protocol §5): the same handling, the answer for the
        // master's next read.
        if let Some(request) = twi::pending_request() {
            // SAFETY: the reply is the module's buffer for I²C, in the static `MODULE`; it is
            // written again only by `handle_frame`, for the next pending request.
            #[allow(unsafe_code)] // Reason: the slave sends the module's reply in place.
            unsafe {
                twi::answer(module.handle_frame(request, &mut board));
            }
            if module.restart_pending() {
                // `z`: restart once the master has read the answer (at most 100 ms).
                let asked_ms = clock::now_ms();
                while !twi::response_delivered() && clock::now_ms().wrapping_sub(asked_ms) < 100 {}
                emr_module::board::System::restart(&mut board);
            }
        }
        // Everything received is handled: sleep until the next interrupt — a byte, the
        // millisecond tick (which paces scans and timeouts), a step (energy management, seed
        // §6.5.1). A byte that arrives just before `sleep` waits at most one tick.
        emr_module::board::System::idle(&mut board);
    }
}

/// Declares an interrupt handler for the MCU that is built: `vector!(NAME: mcus => body)`.
macro_rules! vector {
    ($name:ident: $($mcu:literal => $pac:ident),+ => $body:expr) => {
        $(#[cfg_attr(feature = $mcu, avr_device::interrupt($pac))])+
        #[cfg(any($(feature = $mcu),+))]
        fn $name() {
            $body;
        }
    };
}

// The receive and tick vectors have different names on the older parts.
vector!(USART_RX: "atmega328p" => atmega328p => uart::on_receive());
vector!(USART0_RX: "atmega1284p" => atmega1284p => uart::on_receive());
vector!(USART_RXC: "atmega16" => atmega16, "atmega32" => atmega32a => uart::on_receive());
vector!(TIMER0_COMPA: "atmega328p" => atmega328p, "atmega1284p" => atmega1284p => clock::on_tick());
vector!(TIMER0_COMP: "atmega16" => atmega16, "atmega32" => atmega32a => clock::on_tick());
vector!(TWI: "atmega328p" => atmega328p, "atmega1284p" => atmega1284p, "atmega16" => atmega16,
    "atmega32" => atmega32a => twi::on_interrupt());


/// A panic halts the module with interrupts off and no message: formatting code would not fit,
/// and the watchdog (not fed any more) restarts the module within a second.
#[panic_handler]
fn panic(_info: &core::panic::PanicInfo<'_>) -> ! {
    avr_device::interrupt::disable();
    loop {
        core::hint::spin_loop();
    }
}
