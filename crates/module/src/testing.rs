//! Reference implementations of the board traits, for tests (feature `testing`).
//!
//! [`TestBoard`] is a board with no hardware: the link is two byte queues, the clock is set by
//! the test, and the I²C bus holds an in-memory EEPROM. It is the "zero dependency" board for
//! unit and property tests; the host's simulator provides the faithful one.

#![allow(clippy::panic)] // Reason: test support; a panic is a failed test.

extern crate std;

use std::collections::VecDeque;
use std::vec::Vec;

use embedded_hal::i2c::{self, ErrorKind, ErrorType, NoAcknowledgeSource, Operation};
use emr_proto::cobs::{Decoded, Decoder};
use emr_proto::frame::write_uart_frame;
use emr_proto::{MAX_FRAME_LEN, RequestFrame};

use crate::EEPROM_ADDRESS;
use crate::board::{Board, Motors, Sensors, SerialLink, System};
use crate::motion::{Axis, StepOut};
use crate::motors::DriverLines;
use emr_proto::{DriveMode, MotorId};

/// A scripted converter: the reading of input `input` (`None`: no ADC channel) from the clock
/// (µs) and when the powered supply line was switched on (µs; `None`: none is).
pub type AdcScript = fn(input: u8, now_us: u64, powered_us: Option<u64>) -> Option<u16>;

/// A serial link made of two queues.
#[derive(Debug, Default, Clone)]
pub struct QueueLink {
    /// Bytes the module will read.
    pub rx: VecDeque<u8>,
    /// Bytes the module wrote.
    pub tx: Vec<u8>,
    /// Overruns to report once.
    pub overruns: u16,
}

impl SerialLink for QueueLink {
    fn read_byte(&mut self) -> Option<u8> {
        self.rx.pop_front()
    }

    fn write_byte(&mut self, byte: u8) {
        self.tx.push(byte);
    }

    fn take_overruns(&mut self) -> u16 {
        core::mem::take(&mut self.overruns)
    }
}

/// An I²C bus with a 32 KiB EEPROM at [`EEPROM_ADDRESS`] (16-bit addressing, wrapping
/// within the chip; no page or write-cycle model), or nothing when `eeprom` is `None`, and up
/// to six PCF8591 converters at `0x48 + k` whose four channels read fixed values.
#[derive(Debug, Clone)]
pub struct MemoryBus {
    /// The EEPROM's contents; `None` makes every transfer to it NACK.
    pub eeprom: Option<Vec<u8>>,
    /// PCF8591 k's channel values, `None` for an absent converter.
    pub converters: [Option<[u8; 4]>; 6],
    pointer: u16,
    channel: [u8; 6],
}

impl MemoryBus {
    /// A bus with an erased (all `0xFF`) EEPROM.
    #[must_use]
    pub fn with_eeprom() -> Self {
        Self {
            eeprom: Some(std::vec![0xFF; 32 * 1024]),
            converters: [None; 6],
            pointer: 0,
            channel: [0; 6],
        }
    }

    /// A bus with nothing on it.
    #[must_use]
    pub fn empty() -> Self {
        Self { eeprom: None, converters: [None; 6], pointer: 0, channel: [0; 6] }
    }
}

/// The bus error of [`MemoryBus`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Nack;

impl i2c::Error for Nack {
    fn kind(&self) -> ErrorKind {
        ErrorKind::NoAcknowledge(NoAcknowledgeSource::Address)
    }
}

impl ErrorType for MemoryBus {
    type Error = Nack;
}

impl i2c::I2c for MemoryBus {
    fn transaction(&mut self, address: u8, operations: &mut [Operation<'_>]) -> Result<(), Nack> {
        if let Some(index) = address.checked_sub(0x48).map(usize::from).filter(|&i| i < 6) {
            let values = self.converters[index].ok_or(Nack)?;
            for operation in operations {
                match operation {
                    Operation::Write(bytes) => {
                        if let Some(&control) = bytes.last() {
                            self.channel[index] = control & 0x03;
                        }
                    }
                    Operation::Read(buffer) => {
                        // The first byte is the previous conversion; model it as the same value.
                        buffer.fill(values[usize::from(self.channel[index])]);
                    }
                }
            }
            return Ok(());
        }
        let memory = match (&mut self.eeprom, address) {
            (Some(memory), EEPROM_ADDRESS) => memory,
            _ => return Err(Nack),
        };
        let size = memory.len();
        let mut first_write = true;
        for operation in operations {
            match operation {
                Operation::Write(bytes) => {
                    let mut data = bytes.iter().copied();
                    if first_write {
                        let high = data.next().unwrap_or(0);
                        let low = data.next().unwrap_or(0);
                        self.pointer = u16::from_be_bytes([high, low]);
                        first_write = false;
                    }
                    for byte in data {
                        memory[usize::from(self.pointer) % size] = byte;
                        self.pointer = self.pointer.wrapping_add(1);
                    }
                }
                Operation::Read(buffer) => {
                    for slot in buffer.iter_mut() {
                        *slot = memory[usize::from(self.pointer) % size];
                        self.pointer = self.pointer.wrapping_add(1);
                    }
                }
            }
        }
        Ok(())
    }
}

/// A board with no hardware.
#[derive(Debug, Clone)]
pub struct TestBoard {
    /// The serial link.
    pub link: QueueLink,
    /// The I²C bus.
    pub bus: MemoryBus,
    /// The clock, in milliseconds; tests may set it (between [`TestBoard::advance_us`] calls).
    pub now_ms: u32,
    /// Microseconds of the clock below `now_ms`.
    now_us_fraction: u16,
    /// Each motor's next step: when it falls due (µs since start) and what it is.
    pending: [Option<(u64, StepOut)>; 2],
    /// The 10-bit reading of inputs 1 … 8 (`None`: no ADC channel).
    pub adc: [Option<u16>; 8],
    /// When set, the reading of each input instead of `adc` (a sensor whose output changes).
    pub adc_script: Option<AdcScript>,
    /// The powered supply line.
    pub power_line: Option<u8>,
    /// When the powered supply line was switched on, µs.
    powered_us: Option<u64>,
    /// Every supply switch, with the time it happened.
    pub power_log: Vec<(u32, Option<u8>)>,
    /// The two motors' axes.
    pub axes: [Axis; 2],
    /// The steps each motor's timer output, in order (run by [`TestBoard::run_motors`]).
    pub steps: [Vec<StepOut>; 2],
    /// The driver inputs last set.
    pub drivers: [DriverLines; 2],
    /// How each motor's pins drive it.
    pub drive_modes: [DriveMode; 2],
    /// RESET pulses per driver.
    pub resets: [u32; 2],
    /// The fault inputs.
    pub faults: [bool; 2],
    /// The HOME inputs (`None`: not wired, as on the ATmega328P).
    pub home: [Option<bool>; 2],
    /// Milliseconds slept in `idle`.
    pub asleep_ms: u32,
    /// Restarts requested.
    pub restarts: u32,
    /// Watchdog feeds seen.
    pub watchdog_feeds: u32,
    decoder: Decoder<MAX_FRAME_LEN>,
}

impl TestBoard {
    /// A board with an erased EEPROM, at time 0.
    #[must_use]
    pub fn new() -> Self {
        Self {
            link: QueueLink::default(),
            bus: MemoryBus::with_eeprom(),
            now_ms: 0,
            now_us_fraction: 0,
            pending: [None; 2],
            adc: [Some(512); 8],
            adc_script: None,
            power_line: None,
            powered_us: None,
            power_log: Vec::new(),
            axes: [Axis::NEW, Axis::NEW],
            steps: [Vec::new(), Vec::new()],
            drivers: [DriverLines::OFF; 2],
            drive_modes: [DriveMode::Translator; 2],
            resets: [0; 2],
            faults: [false; 2],
            home: [None; 2],
            asleep_ms: 0,
            restarts: 0,
            watchdog_feeds: 0,
            decoder: Decoder::new(),
        }
    }

    /// Queues the UART bytes of a request frame for the module.
    ///
    /// # Panics
    /// If the request does not fit a frame (never for requests built from the protocol's types).
    pub fn send_request(&mut self, frame: RequestFrame<'_>) {
        let mut raw = [0u8; MAX_FRAME_LEN];
        let len = frame.emit(&mut raw).unwrap_or_else(|_| panic!("request too long"));
        self.send_raw(&raw[..len]);
    }

    /// Queues a raw frame (COBS-encoded here), whatever its bytes.
    pub fn send_raw(&mut self, raw: &[u8]) {
        let rx = &mut self.link.rx;
        write_uart_frame(raw, |b| rx.push_back(b));
    }

    /// Decodes the frames the module sent since the last call.
    pub fn take_frames(&mut self) -> Vec<Vec<u8>> {
        let mut frames = Vec::new();
        for byte in core::mem::take(&mut self.link.tx) {
            if let Some(Decoded::Frame(frame)) = self.decoder.push(byte) {
                frames.push(frame.to_vec());
            }
        }
        frames
    }
}

impl Default for TestBoard {
    fn default() -> Self {
        Self::new()
    }
}

impl System for TestBoard {
    fn now_ms(&mut self) -> u32 {
        self.now_ms
    }

    fn idle(&mut self) {
        // Sleep until the next tick: the rest of this millisecond.
        let rest = 1000 - u32::from(self.now_us_fraction);
        self.advance_us(rest);
        self.asleep_ms = self.asleep_ms.saturating_add(1);
    }

    fn asleep_ms(&mut self) -> u32 {
        self.asleep_ms
    }

    fn delay_us(&mut self, us: u16) {
        self.advance_us(u32::from(us));
    }

    fn restart(&mut self) {
        self.restarts = self.restarts.saturating_add(1);
    }

    fn feed_watchdog(&mut self) {
        self.watchdog_feeds = self.watchdog_feeds.saturating_add(1);
    }
}

impl Sensors for TestBoard {
    fn read_adc(&mut self, input: u8) -> Option<u16> {
        if let Some(script) = self.adc_script {
            return script(input, self.now_us(), self.powered_us);
        }
        self.adc.get(usize::from(input).checked_sub(1)?).copied().flatten()
    }

    fn select_power(&mut self, line: Option<u8>) {
        if line != self.power_line {
            self.powered_us = line.map(|_| self.now_us());
        }
        self.power_line = line;
        self.power_log.push((self.now_ms, line));
    }
}

impl TestBoard {
    /// The clock in microseconds.
    #[must_use]
    pub fn now_us(&self) -> u64 {
        u64::from(self.now_ms) * 1000 + u64::from(self.now_us_fraction)
    }

    /// Lets `us` microseconds pass, stepping the motors at their planned ticks (4 µs each), as
    /// the firmware's step timer does.
    pub fn advance_us(&mut self, us: u32) {
        let end = self.now_us() + u64::from(us);
        loop {
            let next = self
                .pending
                .iter()
                .enumerate()
                .filter_map(|(i, p)| p.map(|(due, _)| (due, i)))
                .min();
            match next {
                Some((due, index)) if due <= end => {
                    self.set_now_us(due);
                    if let Some((_, step)) = self.pending[index].take() {
                        self.steps[index].push(step);
                    }
                    self.schedule(index);
                }
                _ => break,
            }
        }
        self.set_now_us(end);
    }

    fn set_now_us(&mut self, us: u64) {
        self.now_ms = u32::try_from(us / 1000).unwrap_or(u32::MAX);
        self.now_us_fraction = u16::try_from(us % 1000).unwrap_or(0);
    }

    /// Takes motor `index`'s next step from its axis, or stops its timer.
    fn schedule(&mut self, index: usize) {
        match self.axes[index].next_step() {
            Some(step) => {
                let due = self.now_us() + u64::from(step.interval_ticks) * 4;
                self.pending[index] = Some((due, step));
            }
            None => {
                self.pending[index] = None;
                self.axes[index].running = false;
            }
        }
    }

    /// Lets time pass until both motors stand.
    pub fn run_motors(&mut self) {
        while self.pending.iter().any(Option::is_some) {
            self.advance_us(1000);
        }
    }
}

impl Motors for TestBoard {
    fn with_axis<R>(&mut self, motor: MotorId, f: impl FnOnce(&mut Axis) -> R) -> R {
        f(&mut self.axes[motor.index()])
    }

    fn start_steps(&mut self, motor: MotorId) {
        let index = motor.index();
        if !self.axes[index].running {
            self.axes[index].running = true;
            self.schedule(index);
        }
    }

    fn output_step(&mut self, motor: MotorId, step: StepOut) {
        self.steps[motor.index()].push(step);
    }

    fn set_driver(&mut self, motor: MotorId, lines: DriverLines) {
        self.drivers[motor.index()] = lines;
    }

    fn set_drive_mode(&mut self, motor: MotorId, mode: DriveMode) {
        self.drive_modes[motor.index()] = mode;
    }

    fn reset_driver(&mut self, motor: MotorId) {
        self.resets[motor.index()] += 1;
    }

    fn home(&mut self, motor: MotorId) -> Option<bool> {
        self.home[motor.index()]
    }

    fn fault(&mut self, motor: MotorId) -> bool {
        self.faults[motor.index()]
    }
}

impl Board for TestBoard {
    type Sine = emr_localmap::BuiltinSineTable;
    type Link = QueueLink;
    type Bus = MemoryBus;

    fn sine(&self) -> Self::Sine {
        emr_localmap::BuiltinSineTable
    }

    fn link(&mut self) -> &mut QueueLink {
        &mut self.link
    }

    fn bus(&mut self) -> &mut MemoryBus {
        &mut self.bus
    }
}
