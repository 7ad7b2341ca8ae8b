//! The emr-scanner module's portable logic: start-up, command dispatch, state.
//!
//! The module's firmware is two layers:
//!
//! - this crate, which decides everything — the start-up sequence (seed §6.6.2), decoding
//!   requests, answering them, the module's state — and is generic over the small hardware
//!   traits of [`board`];
//! - a shell that wires those traits to registers (`firmware/`, for the AVR) or to a simulated
//!   board (the host's simulator), and calls [`Module::start`] once and [`Module::poll`] in a
//!   loop.
//!
//! Both shells therefore run the same code; the agreement tests compare their bytes.
//!
//! ```
//! use emr_module::{Identity, Module, testing::TestBoard};
//! use emr_proto::{Mcu, ResetCause, Request, RequestFrame, Response, ResponseFrame};
//!
//! let mut board = TestBoard::new();
//! let mut module = Module::new(Identity { mcu: Mcu::HostSimulation, firmware_version: [0, 1, 0] });
//! module.start(&mut board, ResetCause::POWER_ON);
//! let ready = board.take_frames();
//! assert_eq!(ready.len(), 1); // the readiness event
//!
//! board.send_request(RequestFrame { seq: 1, request: Request::Status });
//! module.poll(&mut board);
//! let frames = board.take_frames();
//! let response = ResponseFrame::parse(&frames[0]).unwrap();
//! assert!(matches!(response.outcome, Ok(Response::Status(s)) if s.mcu == Mcu::HostSimulation));
//! ```
#![cfg_attr(not(test), no_std)]
#![deny(unsafe_code)]
#![deny(missing_docs, rustdoc::broken_intra_doc_links)]

pub mod board;
pub mod convert;
pub mod eeprom;
pub mod images;
mod module;
pub mod motion;
pub mod motors;
pub mod options;
pub mod scan;
pub mod sensors;
mod startup;
mod status;
#[cfg(feature = "testing")]
pub mod testing;

pub use module::{EEPROM_ADDRESS, Module, Transport};
pub use status::Identity;

/// Parses a decimal version component at compile time (`"12"` → 12); non-digits end it.
#[must_use]
pub const fn parse_version_part(text: &str) -> u8 {
    let bytes = text.as_bytes();
    let mut value: u8 = 0;
    let mut index = 0;
    while index < bytes.len() {
        let digit = bytes[index];
        if !digit.is_ascii_digit() {
            break;
        }
        value = value.saturating_mul(10).saturating_add(digit - b'0');
        index += 1;
    }
    value
}
