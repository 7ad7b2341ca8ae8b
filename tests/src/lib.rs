//! Harness of the simulator tests: the firmware ELF, booted in simavr, spoken to in frames.
#![allow(clippy::expect_used, clippy::panic, clippy::unwrap_used)] // Reason: test support.

use std::path::PathBuf;

use emr_avrsim::devices::Eeprom24c256;
use emr_avrsim::{Avr, Mcu, SimError};
use emr_proto::cobs::{Decoded, Decoder};
use emr_proto::frame::write_uart_frame;
use emr_proto::{MAX_FRAME_LEN, Request, RequestFrame, ResponseFrame};

/// The root of the repository.
#[must_use]
pub fn repository_root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("tests/ is inside the repository")
        .to_path_buf()
}

/// Where `cargo xtask firmware --mcu <mcu>` leaves the ELF.
#[must_use]
pub fn firmware_elf(mcu: Mcu) -> PathBuf {
    repository_root()
        .join("firmware")
        .join("target")
        .join(format!("emr-firmware-{}.elf", mcu.name()))
}

/// A booted firmware with a frame decoder on its UART.
pub struct Sim {
    /// The simulated MCU.
    pub avr: Avr,
    decoder: Decoder<MAX_FRAME_LEN>,
    frames: std::collections::VecDeque<Vec<u8>>,
    seq: u8,
}

impl Sim {
    /// Loads the firmware built for `mcu`, with an erased 24C256 on the bus, and runs it until
    /// the ready event (which is returned).
    ///
    /// # Panics
    /// When the ELF is missing (run `cargo xtask firmware` first) or the firmware does not
    /// announce itself within 200 ms.
    #[must_use]
    pub fn boot(mcu: Mcu) -> (Self, Vec<u8>) {
        let elf = firmware_elf(mcu);
        let avr = Avr::load(mcu, &elf).unwrap_or_else(|e| {
            panic!("{e}: build the firmware with `cargo xtask firmware --mcu {}` first", mcu.name())
        });
        let mut sim = Self { avr, decoder: Decoder::new(), frames: Default::default(), seq: 0 };
        sim.avr.attach_twi(Box::new(Eeprom24c256::new(0x50)));
        let ready = sim.next_frame(200).expect("the firmware announces readiness");
        (sim, ready)
    }

    /// Loads the firmware with `eeprom` (32 KiB) as the 24C256's contents instead of an erased
    /// chip; returns the ready event.
    ///
    /// # Panics
    /// As [`Sim::boot`].
    #[must_use]
    pub fn boot_with_eeprom(mcu: Mcu, eeprom: Vec<u8>) -> (Self, Vec<u8>) {
        let elf = firmware_elf(mcu);
        let avr = Avr::load(mcu, &elf).unwrap_or_else(|e| {
            panic!("{e}: build the firmware with `cargo xtask firmware --mcu {}` first", mcu.name())
        });
        let mut sim = Self { avr, decoder: Decoder::new(), frames: Default::default(), seq: 0 };
        sim.avr.attach_twi(Box::new(Eeprom24c256::with_contents(0x50, eeprom)));
        let ready = sim.next_frame(2000).expect("the firmware announces readiness");
        (sim, ready)
    }

    /// Sends a raw frame (COBS and delimiters added here), whatever its bytes.
    pub fn send_raw(&mut self, raw: &[u8]) {
        let mut wire = Vec::new();
        write_uart_frame(raw, |b| wire.push(b));
        self.avr.uart_send(&wire);
    }

    /// Sends a request with the next sequence number; returns that number.
    pub fn send(&mut self, request: Request<'_>) -> u8 {
        self.seq = if self.seq == 255 { 1 } else { self.seq + 1 };
        let mut raw = [0u8; MAX_FRAME_LEN];
        let len = RequestFrame { seq: self.seq, request }.emit(&mut raw).expect("request fits");
        self.send_raw(&raw[..len]);
        self.seq
    }

    /// Runs until a complete frame arrives or `max_ms` of simulated time pass.
    ///
    /// # Errors
    /// [`SimError::Timeout`] or a crash.
    pub fn next_frame(&mut self, max_ms: u64) -> Result<Vec<u8>, SimError> {
        let deadline = self.avr.cycles() + Avr::ms_to_cycles(max_ms);
        loop {
            if let Some(frame) = self.frames.pop_front() {
                return Ok(frame);
            }
            for byte in self.avr.uart_take() {
                if let Some(Decoded::Frame(frame)) = self.decoder.push(byte) {
                    self.frames.push_back(frame.to_vec());
                }
            }
            if self.frames.is_empty() {
                if self.avr.cycles() >= deadline {
                    return Err(SimError::Timeout {
                        what: "a frame from the firmware",
                        cycles: Avr::ms_to_cycles(max_ms),
                    });
                }
                self.avr.run_for_cycles(1000)?;
            }
        }
    }

    /// Sends `request` and returns the raw response frame with its sequence number.
    ///
    /// # Panics
    /// When no response with that number arrives within 5 s of simulated time (a sweep of all
    /// 32 inputs waits for each sensor's warm-up).
    pub fn request(&mut self, request: Request<'_>) -> Vec<u8> {
        let seq = self.send(request);
        loop {
            let frame = self.next_frame(5000).expect("a response within 5 s");
            if ResponseFrame::parse(&frame).is_ok_and(|r| r.seq == seq) {
                return frame;
            }
        }
    }
}

/// The millivolts that simavr's 10-bit ADC (AVcc = 5 V reference) converts to `code`: it
/// computes `floor(mV · 1023 / 5000)`.
#[must_use]
pub fn millivolts_for_code(code: u16) -> u32 {
    (u32::from(code) * 5000).div_ceil(1023)
}
