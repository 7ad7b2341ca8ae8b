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

/// The firmware ELF the fault tests run: `$EMR_FIRMWARE_DIR/emr-firmware-<mcu>.elf` when that
/// variable is set (a build kept elsewhere), else the one `cargo xtask firmware` leaves
/// ([`firmware_elf`]).
#[must_use]
pub fn test_firmware(mcu: Mcu) -> PathBuf {
    match std::env::var_os("EMR_FIRMWARE_DIR") {
        Some(dir) => PathBuf::from(dir).join(format!("emr-firmware-{}.elf", mcu.name())),
        None => firmware_elf(mcu),
    }
}

/// Whether the ELF for `mcu` ([`test_firmware`]) is there. Without it a test says so and is
/// skipped, unless `EMR_REQUIRE_FIRMWARE=1`, which makes a missing ELF a failure (CI).
///
/// # Panics
/// When the ELF is missing and `EMR_REQUIRE_FIRMWARE=1`.
#[must_use]
pub fn firmware_present(mcu: Mcu) -> bool {
    let elf = test_firmware(mcu);
    if elf.exists() {
        return true;
    }
    let message = format!(
        "{} is missing: build it with `cargo xtask firmware --mcu {}`",
        elf.display(),
        mcu.name()
    );
    if std::env::var_os("EMR_REQUIRE_FIRMWARE").is_some_and(|v| v == "1") {
        panic!("{message}");
    }
    eprintln!("SKIPPED: {message} (EMR_REQUIRE_FIRMWARE=1 makes this a failure)");
    false
}

impl Sim {
    /// Loads [`test_firmware`] for `mcu`, lets `prepare` change the MCU before its first
    /// instruction (paint its SRAM, say), puts `devices` on the I²C bus, and runs until the
    /// ready event (returned).
    ///
    /// # Panics
    /// When the ELF cannot be loaded or the firmware does not announce itself within 2 s.
    #[must_use]
    pub fn start(
        mcu: Mcu,
        devices: Vec<Box<dyn emr_avrsim::TwiDevice>>,
        prepare: impl FnOnce(&mut Avr),
    ) -> (Self, Vec<u8>) {
        let elf = test_firmware(mcu);
        let mut avr = Avr::load(mcu, &elf).unwrap_or_else(|e| panic!("{e}"));
        prepare(&mut avr);
        for device in devices {
            avr.attach_twi(device);
        }
        let mut sim = Self { avr, decoder: Decoder::new(), frames: Default::default(), seq: 0 };
        let ready = sim.next_frame(2000).expect("the firmware announces readiness");
        (sim, ready)
    }

    /// Runs until the module's ready event (a restart) or `max_ms` of simulated time; frames
    /// before it are dropped. Returns the event.
    ///
    /// # Errors
    /// [`SimError::Timeout`] or a crash.
    pub fn next_ready(&mut self, max_ms: u64) -> Result<Vec<u8>, SimError> {
        // The cycle counter restarts at a reset: count the time in slices instead.
        let mut left_ms = max_ms;
        loop {
            match self.next_frame(1) {
                Ok(frame) if frame.first() == Some(&0) && frame.get(1) == Some(&0xA1) => {
                    return Ok(frame);
                }
                Ok(_) => {}
                Err(SimError::Timeout { .. }) if left_ms > 0 => left_ms -= 1,
                Err(error) => return Err(error),
            }
        }
    }

    /// Sends `request` and returns the decoded outcome of its response (see [`Sim::request`]).
    ///
    /// # Panics
    /// As [`Sim::request`], and when the response does not parse.
    pub fn outcome(
        &mut self,
        request: Request<'_>,
    ) -> Result<OwnedResponse, emr_proto::ErrorReply> {
        let frame = self.request(request);
        let parsed = ResponseFrame::parse(&frame).expect("a well-formed response");
        match parsed.outcome {
            Ok(_) => Ok(OwnedResponse(frame)),
            Err(reply) => Err(reply),
        }
    }
}

/// A successful response frame, kept as its bytes.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct OwnedResponse(pub Vec<u8>);

impl OwnedResponse {
    /// The response, parsed again.
    ///
    /// # Panics
    /// Never for a frame [`Sim::outcome`] accepted.
    #[must_use]
    pub fn response(&self) -> emr_proto::Response<'_> {
        ResponseFrame::parse(&self.0).expect("parsed before").outcome.expect("a success")
    }
}

/// The address of the first symbol of `elf` whose (mangled) name contains `needle`, read with
/// `avr-nm` (binutils-avr).
///
/// # Panics
/// When `avr-nm` cannot run or prints garbage.
#[must_use]
pub fn symbol_address(elf: &std::path::Path, needle: &str) -> Option<u32> {
    symbols(elf).into_iter().find(|s| s.name.contains(needle)).map(|s| s.address)
}

/// One entry of an ELF's symbol table.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Symbol {
    /// Its value (a byte address; data addresses carry simavr's `0x800000` offset).
    pub address: u32,
    /// Its size in bytes, 0 where the table gives none.
    pub size: u32,
    /// `avr-nm`'s type letter (`t`/`T` code, `b`/`B` bss, `d`/`D` data, …).
    pub kind: char,
    /// The mangled name.
    pub name: String,
}

/// Every symbol of `elf`, from `avr-nm -S`.
///
/// # Panics
/// When `avr-nm` cannot run or fails.
#[must_use]
pub fn symbols(elf: &std::path::Path) -> Vec<Symbol> {
    let output = std::process::Command::new("avr-nm")
        .arg("-S")
        .arg(elf)
        .output()
        .unwrap_or_else(|e| panic!("avr-nm (binutils-avr) cannot run: {e}"));
    assert!(output.status.success(), "avr-nm failed on {}", elf.display());
    String::from_utf8_lossy(&output.stdout)
        .lines()
        .filter_map(|line| {
            let fields: Vec<&str> = line.split_whitespace().collect();
            let hex = |text: &str| u32::from_str_radix(text, 16).ok();
            match fields[..] {
                [address, size, kind, name] => Some(Symbol {
                    address: hex(address)?,
                    size: hex(size)?,
                    kind: kind.chars().next()?,
                    name: name.to_string(),
                }),
                [address, kind, name] => Some(Symbol {
                    address: hex(address)?,
                    size: 0,
                    kind: kind.chars().next()?,
                    name: name.to_string(),
                }),
                _ => None,
            }
        })
        .collect()
}

/// The simulated board (`emr_host::sim`) on either backend, spoken to in frames, its time
/// simulated: the fault tests run the same steps on the host build of the module and on the
/// firmware in simavr.
pub struct BoardSim {
    /// The simulated module and its board model.
    pub sim: emr_host::sim::SimModule,
    seq: u8,
}

/// The backends a fault test runs on: the host build always, the firmware when its ELF is
/// there ([`firmware_present`]).
#[must_use]
pub fn backends() -> Vec<emr_host::sim::Backend> {
    let mut backends = vec![emr_host::sim::Backend::Native];
    if firmware_present(Mcu::Atmega328p) {
        backends
            .push(emr_host::sim::Backend::Avr { firmware: Some(test_firmware(Mcu::Atmega328p)) });
    }
    backends
}

/// A short name of a backend for messages.
#[must_use]
pub fn backend_name(backend: &emr_host::sim::Backend) -> &'static str {
    match backend {
        emr_host::sim::Backend::Native => "native",
        emr_host::sim::Backend::Avr { .. } => "avr",
    }
}

/// A network for `model` on the MCU's 10-bit ADC, trained briefly (the fault tests need a
/// valid image, not an accurate one).
///
/// # Panics
/// When training fails.
#[must_use]
pub fn quick_network(model: emr_host::sensor::SensorModel) -> emr_host::trainer::TrainedNetwork {
    quick_network_for(model, emr_host::adc::AdcKind::Avr10Bit5V)
}

/// As [`quick_network`], for the converter `adc`.
///
/// # Panics
/// When training fails.
#[must_use]
pub fn quick_network_for(
    model: emr_host::sensor::SensorModel,
    adc: emr_host::adc::AdcKind,
) -> emr_host::trainer::TrainedNetwork {
    let set = emr_host::training::TrainingSet::new(&model, adc);
    let options = emr_host::trainer::TrainOptions {
        max_epochs: 60,
        ..emr_host::trainer::TrainOptions::default()
    };
    emr_host::trainer::train(emr_eeprom::image::NetKind::Scalar, &set, model.spec().id, &options)
        .expect("training")
        .network
}

/// Whether `frame` is the ready event.
#[must_use]
pub fn is_ready_event(frame: &[u8]) -> bool {
    frame.first() == Some(&emr_proto::frame::EVENT_SEQ) && frame.get(1) == Some(&0xA1)
}

/// The status a status response or a ready event carries.
///
/// # Panics
/// When `frame` is neither.
#[must_use]
pub fn status_in(frame: &[u8]) -> emr_proto::Status {
    match ResponseFrame::parse(frame).expect("a response frame").outcome {
        Ok(emr_proto::Response::Status(status)) => status,
        other => panic!("not a status: {other:?}"),
    }
}

impl BoardSim {
    /// Builds the board of `config` and takes its ready event (returned as the status).
    ///
    /// # Panics
    /// When the module cannot start.
    #[must_use]
    pub fn new(config: emr_host::sim::SimConfig) -> (Self, emr_proto::Status) {
        let mut sim = emr_host::sim::SimModule::new(config).expect("the simulated module starts");
        let ready = sim.take_frame().expect("the ready event");
        (Self { sim, seq: 0 }, status_in(&ready))
    }

    /// Simulated milliseconds since power-on.
    #[must_use]
    pub fn now_ms(&self) -> u64 {
        self.sim.now_cycles() / emr_host::sim::clock::CYCLES_PER_MS
    }

    /// Lets `ms` of simulated time pass.
    ///
    /// # Panics
    /// When the simulator stops.
    pub fn run_ms(&mut self, ms: u64) {
        let target = self.sim.now_cycles() + ms * emr_host::sim::clock::CYCLES_PER_MS;
        self.sim.run_until(target).expect("the simulator runs");
    }

    /// Sends raw UART bytes.
    pub fn send_bytes(&mut self, bytes: &[u8]) {
        self.sim.send_bytes(bytes);
    }

    /// Sends a raw frame, COBS and delimiters added.
    pub fn send_raw(&mut self, raw: &[u8]) {
        let mut wire = Vec::new();
        write_uart_frame(raw, |b| wire.push(b));
        self.sim.send_bytes(&wire);
    }

    /// Sends `request` with the next sequence number; returns the number.
    pub fn send(&mut self, request: Request<'_>) -> u8 {
        self.seq = if self.seq == 255 { 1 } else { self.seq + 1 };
        let mut raw = [0u8; MAX_FRAME_LEN];
        let len = RequestFrame { seq: self.seq, request }.emit(&mut raw).expect("request fits");
        self.send_raw(&raw[..len]);
        self.seq
    }

    /// The next frame within `max_ms` of simulated time.
    ///
    /// # Panics
    /// When the simulator stops.
    pub fn next_frame(&mut self, max_ms: u64) -> Option<Vec<u8>> {
        let deadline = self.sim.now_cycles() + max_ms * emr_host::sim::clock::CYCLES_PER_MS;
        loop {
            if let Some(frame) = self.sim.take_frame() {
                return Some(frame);
            }
            let now = self.sim.now_cycles();
            if now >= deadline {
                return None;
            }
            let step = deadline.min(now + emr_host::sim::clock::CYCLES_PER_MS / 4);
            self.sim.run_until(step).expect("the simulator runs");
        }
    }

    /// The response numbered `seq` within `max_ms`, skipping other frames.
    ///
    /// # Panics
    /// When none comes.
    pub fn response_to(&mut self, seq: u8, max_ms: u64) -> Vec<u8> {
        let deadline = self.now_ms() + max_ms;
        loop {
            let left = deadline.saturating_sub(self.now_ms());
            let frame = self
                .next_frame(left)
                .unwrap_or_else(|| panic!("no response to request {seq} within {max_ms} ms"));
            if ResponseFrame::parse(&frame).is_ok_and(|r| r.seq == seq) {
                return frame;
            }
        }
    }

    /// Sends `request` and returns its outcome (waiting at most 5 s of simulated time).
    ///
    /// # Panics
    /// When no parseable response comes.
    pub fn outcome(
        &mut self,
        request: Request<'_>,
    ) -> Result<OwnedResponse, emr_proto::ErrorReply> {
        let seq = self.send(request);
        let frame = self.response_to(seq, 5000);
        match ResponseFrame::parse(&frame).expect("a well-formed response").outcome {
            Ok(_) => Ok(OwnedResponse(frame)),
            Err(reply) => Err(reply),
        }
    }

    /// `s`.
    ///
    /// # Panics
    /// When it fails.
    pub fn status(&mut self) -> emr_proto::Status {
        let frame = self.outcome(Request::Status).expect("a status");
        status_in(&frame.0)
    }

    /// `f`: the fault report (which clears the latched faults).
    ///
    /// # Panics
    /// When it fails.
    pub fn faults(&mut self) -> emr_proto::FaultReport {
        match self.outcome(Request::Faults).expect("a fault report").response() {
            emr_proto::Response::Faults(report) => report,
            other => panic!("{other:?}"),
        }
    }

    /// `b n`.
    ///
    /// # Errors
    /// The module's refusal.
    pub fn distance(
        &mut self,
        sensor: emr_proto::SensorId,
    ) -> Result<emr_proto::Distance, emr_proto::ErrorReply> {
        match self.outcome(Request::Distance(sensor))?.response() {
            emr_proto::Response::Distance(distance) => Ok(distance),
            other => panic!("{other:?}"),
        }
    }

    /// Runs until the ready event (a restart) within `max_ms`; returns its status.
    ///
    /// # Panics
    /// When none comes.
    pub fn await_ready(&mut self, max_ms: u64) -> emr_proto::Status {
        let deadline = self.now_ms() + max_ms;
        loop {
            let left = deadline.saturating_sub(self.now_ms());
            let frame = self.next_frame(left).expect("a ready event");
            if is_ready_event(&frame) {
                return status_in(&frame);
            }
        }
    }

    /// Runs until the status no longer says `scanning` (at most `max_ms`); returns it.
    ///
    /// # Panics
    /// When the scan does not end in time.
    pub fn await_scan_end(&mut self, max_ms: u64) -> emr_proto::Status {
        let deadline = self.now_ms() + max_ms;
        loop {
            let status = self.status();
            if status.state != emr_proto::ModuleState::Scanning {
                return status;
            }
            assert!(self.now_ms() < deadline, "the scan did not end within {max_ms} ms");
            self.run_ms(50);
        }
    }
}

/// The EEPROM of most fault tests: a GP2Y0A02YK0F network on the head (input 1, the MCU's
/// ADC) and a GP2Y0A21YK0F network on the rear sensor (input 9, a PCF8591), as in
/// `SensorMount::defaults`; with the two networks.
///
/// # Panics
/// When training or the image fails.
#[must_use]
pub fn fault_test_eeprom()
-> (Vec<u8>, emr_host::trainer::TrainedNetwork, emr_host::trainer::TrainedNetwork) {
    use emr_host::image::{BankAssignment, build_eeprom};
    use emr_host::sensor::SensorModel;
    let head = quick_network(SensorModel::Gp2y0a02yk0f);
    let rear = quick_network_for(SensorModel::Gp2y0a21yk0f, emr_host::adc::AdcKind::Pcf8591_8Bit5V);
    let eeprom = build_eeprom(
        &[
            BankAssignment { image: head.image().expect("image"), inputs: vec![1] },
            BankAssignment { image: rear.image().expect("image"), inputs: vec![9] },
        ],
        None,
    )
    .expect("an EEPROM image");
    (eeprom, head, rear)
}

/// A short scan for the fault tests: 11 angles 3.6° apart from −18°, one reading each.
#[must_use]
pub const fn short_scan() -> emr_proto::ScanConfig {
    emr_proto::ScanConfig {
        range_cdeg: 3600,
        step_cdeg: 360,
        start_cdeg: -1800,
        cell_mm: 50,
        samples: 1,
        mode: emr_proto::ScanMode::StepAndMeasure,
        grid: emr_proto::GridKind::Occupancy,
    }
}
