//! The emr-scanner module's client for robots and tools on a computer: typed requests over any
//! [`Transport`], with timeouts, retries and typed errors ([protocol](https://github.com/emr-scanner/emr-scanner/blob/main/docs/protocol.md)).
//!
//! A [`Scanner`] numbers its requests, waits for the response with the same sequence number,
//! and repeats a request — with the *same* number, so that the module does not execute it twice
//! (protocol §2.2) — when the response is damaged, refused for a bad CRC, or late. It never waits
//! longer than its timeout per attempt. The request logic is [`emr_link`]'s, the same that the
//! `no_std` driver `emr-driver` runs on a microcontroller.
//!
//! Transports: [`serial::SerialTransport`] (a UART, e.g. `/dev/ttyUSB0`; feature `serial`, on by
//! default), `i2c::I2cTransport` (Linux i2c-dev, the module as a slave; feature `i2c`), or your
//! own: a [`Transport`] moves raw frames.
//!
//! # Scans
//!
//! Like the host drivers of scanning rangers: [`Scanner::start_scan`], [`Scanner::is_done`],
//! [`Scanner::stop_scan`], [`Scanner::grab_scan`] with a timeout, [`Scanner::scans`] for one
//! scan after the other, and [`Scanner::info`] for the device's identity and health in one call.
//! A [`LocalScan`] carries the host's time of its first sample and each sample's offset.
//!
//! ```no_run
//! use std::time::Duration;
//! use emr_client::{Scanner, serial::SerialTransport};
//!
//! let mut scanner = Scanner::new(SerialTransport::open("/dev/ttyUSB0")?);
//! scanner.start_scan()?;
//! let scan = scanner.grab_scan(Duration::from_secs(30))?;
//! for (sample, offset) in scan.samples.iter().zip(scan.sample_offsets()) {
//!     println!("{:?} {:>7.2}° {:>5} mm", offset, f64::from(sample.angle_cdeg) / 100.0, sample.range_mm);
//! }
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
#![deny(unsafe_code)]
#![deny(missing_docs, rustdoc::broken_intra_doc_links)]

#[cfg(all(feature = "i2c", target_os = "linux"))]
pub mod i2c;
pub mod ops;
#[cfg(feature = "serial")]
pub mod serial;

pub use ops::{Cell, DeviceInfo, Health, LocalGrid, LocalScan, ScanProgress, Scans};

use std::time::Duration;

use emr_link::{Requester, UartFramer, Verdict};
use emr_proto::frame::write_uart_frame;
use emr_proto::{
    ErrorCode, ErrorReply, FaultReport, FaultSource, MAX_FRAME_LEN, MotorCommand, MotorId,
    MotorStatus, PowerCommand, PowerStatus, Request, Response, ResponseFrame, ScanConfig, ScanEnd,
    SensorId, Status,
};

/// Moves raw frames (COBS already removed) between the host and the module.
pub trait Transport {
    /// Sends one raw frame; the transport adds its own framing.
    ///
    /// # Errors
    /// [`TransportError`] when the link fails.
    fn send_frame(&mut self, raw: &[u8]) -> Result<(), TransportError>;

    /// The next raw frame from the module, waiting at most `timeout`; `None` on timeout.
    ///
    /// # Errors
    /// [`TransportError`] when the link fails.
    fn receive_frame(&mut self, timeout: Duration) -> Result<Option<Vec<u8>>, TransportError>;

    /// Ends the session: flushes what the link holds and saves what must survive it (a
    /// simulated module's EEPROM, for one). Dropping a transport without closing it loses
    /// nothing a real module holds.
    ///
    /// # Errors
    /// [`TransportError`] when the flush or the save fails.
    fn close(&mut self) -> Result<(), TransportError> {
        Ok(())
    }

    /// The host's clock as it goes for this transport's module: the wall clock, or, for a
    /// simulated module, a clock that runs with its simulated time (so that the times the
    /// client works out from the module's own clock, such as [`LocalScan::first_sample_at`],
    /// keep their order however fast the simulation runs).
    fn now(&self) -> std::time::SystemTime {
        std::time::SystemTime::now()
    }
}

impl<T: Transport + ?Sized> Transport for Box<T> {
    fn send_frame(&mut self, raw: &[u8]) -> Result<(), TransportError> {
        (**self).send_frame(raw)
    }

    fn receive_frame(&mut self, timeout: Duration) -> Result<Option<Vec<u8>>, TransportError> {
        (**self).receive_frame(timeout)
    }

    fn close(&mut self) -> Result<(), TransportError> {
        (**self).close()
    }

    fn now(&self) -> std::time::SystemTime {
        (**self).now()
    }
}

/// Where a real module is.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Endpoint {
    /// A serial port (`/dev/ttyUSB0`, `COM3`, a simulator's pseudo-terminal).
    Serial(String),
    /// The module as an I²C slave: `/dev/i2c-BUS`, 7-bit address (Linux).
    I2c {
        /// Bus number.
        bus: u32,
        /// 7-bit address.
        address: u8,
    },
}

/// Parses `BUS:ADDR` (`1:0x2a`, `1:42`): the bus number of `/dev/i2c-BUS` and the 7-bit address,
/// which must not be a reserved one (`0000xxx`, `1111xxx`; seed Table 8).
///
/// # Errors
/// A message naming what is wrong.
pub fn parse_target(text: &str) -> Result<(u32, u8), String> {
    let (bus, address) =
        text.split_once(':').ok_or_else(|| format!("`{text}`: expected BUS:ADDR, e.g. 1:0x2a"))?;
    let bus: u32 = bus.parse().map_err(|_| format!("`{bus}` is not a bus number"))?;
    let address = match address.strip_prefix("0x").or_else(|| address.strip_prefix("0X")) {
        Some(hex) => u8::from_str_radix(hex, 16),
        None => address.parse(),
    }
    .map_err(|_| format!("`{address}` is not an address"))?;
    if !(0x08..=0x77).contains(&address) {
        return Err(format!("address {address:#04x} is reserved or not 7-bit (use 0x08 … 0x77)"));
    }
    Ok((bus, address))
}

/// Opens the transport to `endpoint`.
///
/// # Errors
/// [`TransportError`] when the port or bus cannot be opened, or its transport was not built
/// into this program (features `serial`, `i2c`).
pub fn open(endpoint: &Endpoint) -> Result<Box<dyn Transport>, TransportError> {
    match endpoint {
        #[cfg(feature = "serial")]
        Endpoint::Serial(port) => Ok(Box::new(serial::SerialTransport::open(port)?)),
        #[cfg(not(feature = "serial"))]
        Endpoint::Serial(port) => Err(TransportError::Unsupported(format!(
            "serial port {port}: this program was built without emr-client's `serial` feature"
        ))),
        #[cfg(all(feature = "i2c", target_os = "linux"))]
        Endpoint::I2c { bus, address } => Ok(Box::new(i2c::I2cTransport::open(*bus, *address)?)),
        #[cfg(not(all(feature = "i2c", target_os = "linux")))]
        Endpoint::I2c { bus, .. } => Err(TransportError::Unsupported(format!(
            "/dev/i2c-{bus}: I²C needs Linux's i2c-dev and emr-client's `i2c` feature"
        ))),
    }
}

/// A failure of the link itself.
#[derive(Debug, thiserror::Error)]
pub enum TransportError {
    /// The serial port could not be opened or used.
    #[error("serial port {port}: {message}")]
    Serial {
        /// The port.
        port: String,
        /// What the OS said.
        message: String,
    },
    /// The simulator failed (the firmware crashed, or its ELF is missing).
    #[error("simulator: {0}")]
    Simulator(String),
    /// The transport was not built into this program.
    #[error("{0}")]
    Unsupported(String),
    /// Any other I/O failure.
    #[error("I/O: {0}")]
    Io(#[from] std::io::Error),
}

/// What a request can end in, other than its response.
#[derive(Debug, thiserror::Error)]
pub enum ClientError {
    /// The link failed.
    #[error(transparent)]
    Transport(#[from] TransportError),
    /// No usable response arrived, after every attempt.
    #[error(
        "no response from the module to `{opcode}` after {attempts} attempts of {timeout_ms} ms (is it connected and powered?)"
    )]
    Timeout {
        /// The request's opcode.
        opcode: char,
        /// Attempts made.
        attempts: u32,
        /// The timeout of each.
        timeout_ms: u64,
    },
    /// The module refused the request.
    #[error("the module refused `{opcode}`: {}", explain(reply))]
    Refused {
        /// The request's opcode.
        opcode: char,
        /// Its error code and detail.
        reply: ErrorReply,
    },
    /// A scan that had started ended without data (protocol §4.3: `scan_end`).
    #[error(
        "the scan ended without data at sample {sample} of {points}: {end}{}",
        if matches!(end, ScanEnd::Fault(FaultSource::Sensor)) {
            " (`emr sensors` diagnoses the inputs)"
        } else {
            ""
        }
    )]
    ScanEnded {
        /// What ended it.
        end: ScanEnd,
        /// The sample it was taking.
        sample: u16,
        /// The samples the scan was to take.
        points: u16,
    },
    /// The caller's progress callback cancelled the scan (the head was stopped).
    #[error("the scan was cancelled")]
    Cancelled,
    /// The response does not fit the request (a protocol mismatch).
    #[error("unexpected response to `{opcode}`: {what}")]
    Unexpected {
        /// The request's opcode.
        opcode: char,
        /// What came instead.
        what: String,
    },
}

/// An error reply in words: the code, and what its detail byte names (protocol §2.3).
#[must_use]
pub fn explain(reply: &ErrorReply) -> String {
    match reply.code {
        ErrorCode::HardwareFault => match FaultSource::from_byte(reply.detail) {
            Some(source) => format!("hardware fault of {}", source.name()),
            None => format!("hardware fault (unknown source {})", reply.detail),
        },
        ErrorCode::NoData if reply.detail != 0 => {
            format!(
                "no data: the last scan ended without data ({})",
                ScanEnd::from_byte(reply.detail)
            )
        }
        ErrorCode::NoData => "no data (no scan has finished yet, or one is running)".to_string(),
        _ => reply.to_string(),
    }
}

impl ClientError {
    /// The module's error code, when it refused the request.
    #[must_use]
    pub fn code(&self) -> Option<ErrorCode> {
        match self {
            Self::Refused { reply, .. } => Some(reply.code),
            _ => None,
        }
    }
}

/// A successful response, owned.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Reply {
    raw: Vec<u8>,
}

impl Reply {
    /// The decoded payload.
    ///
    /// # Panics
    /// Never: a `Reply` is only built from a frame that parsed with an `Ok` outcome.
    #[must_use]
    pub fn response(&self) -> Response<'_> {
        match ResponseFrame::parse(&self.raw).map(|f| f.outcome) {
            Ok(Ok(response)) => response,
            _ => unreachable!("a Reply holds a parsed successful response"),
        }
    }

    /// The raw frame.
    #[must_use]
    pub fn raw(&self) -> &[u8] {
        &self.raw
    }
}

/// Frames for the UART: `0x00`, COBS, `0x00` (protocol §1.1).
#[must_use]
pub fn uart_bytes(raw: &[u8]) -> Vec<u8> {
    let mut wire = Vec::with_capacity(raw.len() + 4);
    write_uart_frame(raw, |b| wire.push(b));
    wire
}

/// Collects raw frames from a UART byte stream ([`emr_link::UartFramer`]).
#[derive(Debug, Clone, Default)]
pub struct FrameCollector {
    framer: UartFramer,
}

impl FrameCollector {
    /// Feeds bytes; returns the frames they completed. Discarded frames are dropped (the client
    /// repeats its request when its response does not arrive).
    pub fn push(&mut self, bytes: &[u8]) -> Vec<Vec<u8>> {
        let mut frames = Vec::new();
        for &byte in bytes {
            if let Some(frame) = self.framer.push(byte) {
                frames.push(frame.to_vec());
            }
        }
        frames
    }
}

/// The module's client.
///
/// ```no_run
/// use emr_client::{Scanner, serial::SerialTransport};
/// let mut scanner = Scanner::new(SerialTransport::open("/dev/ttyUSB0")?);
/// let status = scanner.status()?;
/// println!("firmware {:?}, {}", status.firmware_version, status.state.name());
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
pub struct Scanner<T: Transport> {
    pub(crate) transport: T,
    requester: Requester,
    timeout: Duration,
    /// The scan started by [`Scanner::start_scan`] and not grabbed yet.
    pub(crate) pending: Option<ops::PendingScan>,
}

impl<T: Transport> Scanner<T> {
    /// A client on `transport`, with a 500 ms timeout and three attempts per request.
    pub fn new(transport: T) -> Self {
        Self {
            transport,
            requester: Requester::new(3),
            timeout: Duration::from_millis(500),
            pending: None,
        }
    }

    /// Sets the time to wait for each attempt's response.
    #[must_use]
    pub fn with_timeout(mut self, timeout: Duration) -> Self {
        self.timeout = timeout;
        self
    }

    /// Sets the number of attempts per request (1 … 255).
    #[must_use]
    pub fn with_attempts(mut self, attempts: u32) -> Self {
        self.requester.set_attempts(u8::try_from(attempts).unwrap_or(u8::MAX));
        self
    }

    /// Ends the session ([`Transport::close`]).
    ///
    /// # Errors
    /// As [`Transport::close`].
    pub fn close(mut self) -> Result<(), ClientError> {
        Ok(self.transport.close()?)
    }

    /// The transport.
    pub fn transport_mut(&mut self) -> &mut T {
        &mut self.transport
    }

    /// How many readiness events (module restarts) the client has seen.
    #[must_use]
    pub const fn restarts_seen(&self) -> u32 {
        self.requester.restarts_seen()
    }

    /// The status the module announced in its last readiness event.
    #[must_use]
    pub const fn last_ready(&self) -> Option<&Status> {
        self.requester.last_ready()
    }

    /// Waits for the module's readiness event (after power-on or a reset).
    ///
    /// # Errors
    /// [`ClientError::Timeout`] when none arrives within `timeout`.
    pub fn wait_ready(&mut self, timeout: Duration) -> Result<Status, ClientError> {
        let before = self.restarts_seen();
        let deadline = std::time::Instant::now() + timeout;
        loop {
            let left = deadline.saturating_duration_since(std::time::Instant::now());
            if self.restarts_seen() != before || left.is_zero() {
                break;
            }
            if let Some(frame) = self.transport.receive_frame(left)? {
                self.requester.note_event(&frame);
            } else {
                break;
            }
        }
        match (self.restarts_seen() != before, self.last_ready()) {
            (true, Some(status)) => Ok(*status),
            _ => Err(ClientError::Timeout {
                opcode: '!',
                attempts: 1,
                timeout_ms: duration_ms(timeout),
            }),
        }
    }

    pub(crate) fn note_event(&mut self, frame: &[u8]) -> bool {
        self.requester.note_event(frame)
    }

    /// Sends `request` and returns its successful response.
    ///
    /// # Errors
    /// [`ClientError::Refused`] with the module's error code, [`ClientError::Timeout`] when no
    /// usable response arrived after every attempt, [`ClientError::Transport`].
    pub fn request(&mut self, request: Request<'_>) -> Result<Reply, ClientError> {
        let op = char::from(request.opcode());
        let mut raw = [0u8; MAX_FRAME_LEN];
        let mut exchange = self
            .requester
            .begin(request, &mut raw)
            .map_err(|e| ClientError::Unexpected { opcode: op, what: e.to_string() })?;
        while exchange.try_attempt() {
            self.transport.send_frame(&raw[..exchange.len()])?;
            let deadline = std::time::Instant::now() + self.timeout;
            loop {
                let left = deadline.saturating_duration_since(std::time::Instant::now());
                // Lost or late: again, with the same number.
                let Some(frame) = self.transport.receive_frame(left)? else { break };
                match self.requester.judge(&exchange, &frame) {
                    Verdict::Response(_) => return Ok(Reply { raw: frame }),
                    Verdict::Refused(reply) => {
                        return Err(ClientError::Refused { opcode: op, reply });
                    }
                    Verdict::Resend => break,
                    Verdict::Ignore if left.is_zero() => break,
                    Verdict::Ignore => {}
                }
            }
        }
        Err(ClientError::Timeout {
            opcode: op,
            attempts: u32::from(exchange.attempts_made()),
            timeout_ms: duration_ms(self.timeout),
        })
    }

    /// `s`: the module's status.
    ///
    /// # Errors
    /// As [`Scanner::request`].
    pub fn status(&mut self) -> Result<Status, ClientError> {
        match self.request(Request::Status)?.response() {
            Response::Status(status) => Ok(status),
            other => Err(unexpected('s', &other)),
        }
    }

    /// `f`: the fault report (clears the latched faults).
    ///
    /// # Errors
    /// As [`Scanner::request`].
    pub fn faults(&mut self) -> Result<FaultReport, ClientError> {
        match self.request(Request::Faults)?.response() {
            Response::Faults(report) => Ok(report),
            other => Err(unexpected('f', &other)),
        }
    }

    /// `a n`: the raw reading of an input.
    ///
    /// # Errors
    /// As [`Scanner::request`].
    pub fn adc(&mut self, sensor: SensorId) -> Result<u16, ClientError> {
        match self.request(Request::Adc(sensor))?.response() {
            Response::Adc { raw } => Ok(raw),
            other => Err(unexpected('a', &other)),
        }
    }

    /// `b n`: the distance of an input.
    ///
    /// # Errors
    /// As [`Scanner::request`].
    pub fn distance(&mut self, sensor: SensorId) -> Result<emr_proto::Distance, ClientError> {
        match self.request(Request::Distance(sensor))?.response() {
            Response::Distance(distance) => Ok(distance),
            other => Err(unexpected('b', &other)),
        }
    }

    /// `m …` / `n …`: a motor command; returns the motor's state after it.
    ///
    /// # Errors
    /// As [`Scanner::request`].
    pub fn motor(
        &mut self,
        motor: MotorId,
        command: MotorCommand,
    ) -> Result<MotorStatus, ClientError> {
        match self.request(Request::Motor(motor, command))?.response() {
            Response::Motor(status) => Ok(status),
            other => Err(unexpected(char::from(motor.opcode()), &other)),
        }
    }

    /// `c`: the scan configuration in force.
    ///
    /// # Errors
    /// As [`Scanner::request`].
    pub fn scan_config(&mut self) -> Result<ScanConfig, ClientError> {
        match self.request(Request::GetScanConfig)?.response() {
            Response::ScanConfig(config) => Ok(config),
            other => Err(unexpected('c', &other)),
        }
    }

    /// `p …`: power control; returns the power report.
    ///
    /// # Errors
    /// As [`Scanner::request`].
    pub fn power(&mut self, command: PowerCommand) -> Result<PowerStatus, ClientError> {
        match self.request(Request::Power(command))?.response() {
            Response::Power(status) => Ok(status),
            other => Err(unexpected('p', &other)),
        }
    }

    /// `z`: restarts the module and waits for it to announce itself again.
    ///
    /// # Errors
    /// As [`Scanner::request`]; [`ClientError::Timeout`] when it does not come back within 2 s.
    pub fn reset(&mut self) -> Result<Status, ClientError> {
        self.request(Request::Reset)?;
        self.wait_ready(Duration::from_secs(2))
    }
}

pub(crate) fn unexpected(opcode: char, response: &Response<'_>) -> ClientError {
    ClientError::Unexpected { opcode, what: format!("{response:?}") }
}

fn duration_ms(duration: Duration) -> u64 {
    u64::try_from(duration.as_millis()).unwrap_or(u64::MAX)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::VecDeque;

    /// A transport in front of the host build of the module, that can damage frames.
    struct Loopback {
        module: emr_module::Module,
        board: emr_module::testing::TestBoard,
        inbox: VecDeque<Vec<u8>>,
        /// Flip a bit in the next n responses.
        damage_responses: u32,
        /// Drop the next n requests.
        drop_requests: u32,
        executed: u32,
    }

    impl Loopback {
        fn new() -> Self {
            let mut board = emr_module::testing::TestBoard::new();
            let mut module = emr_module::Module::new(emr_module::Identity {
                mcu: emr_proto::Mcu::HostSimulation,
                firmware_version: [0, 1, 0],
            });
            module.start(&mut board, emr_proto::ResetCause::POWER_ON);
            let inbox = board.take_frames().into();
            Self { module, board, inbox, damage_responses: 0, drop_requests: 0, executed: 0 }
        }
    }

    impl Transport for Loopback {
        fn send_frame(&mut self, raw: &[u8]) -> Result<(), TransportError> {
            if self.drop_requests > 0 {
                self.drop_requests -= 1;
                return Ok(());
            }
            self.board.send_raw(raw);
            let before = self.board.link.tx.len();
            self.module.poll(&mut self.board);
            if self.board.link.tx.len() > before {
                self.executed += 1;
            }
            for mut frame in self.board.take_frames() {
                if self.damage_responses > 0 {
                    self.damage_responses -= 1;
                    frame[3] ^= 0x40;
                }
                self.inbox.push_back(frame);
            }
            Ok(())
        }

        fn receive_frame(&mut self, _timeout: Duration) -> Result<Option<Vec<u8>>, TransportError> {
            Ok(self.inbox.pop_front())
        }
    }

    #[test]
    fn scanner_should_see_the_ready_event_and_get_the_status() {
        let mut scanner = Scanner::new(Loopback::new());
        let status = scanner.status().unwrap();
        assert_eq!(status.firmware_version, [0, 1, 0]);
        assert_eq!(scanner.restarts_seen(), 1);
    }

    #[test]
    fn scanner_should_retry_a_damaged_response_with_the_same_sequence_number() {
        let mut scanner = Scanner::new(Loopback::new());
        scanner.transport_mut().damage_responses = 1;
        let report = scanner.faults().unwrap();
        // The retransmission was answered from the module's buffer: the bytes are those built
        // when the request was first executed.
        assert_eq!(report.frames_ok, 1);
        assert_eq!(scanner.requester.last_seq(), 1, "both attempts carried sequence number 1");
        // The module received both frames, and executes the next request anew.
        assert_eq!(scanner.faults().unwrap().frames_ok, 3);
    }

    #[test]
    fn scanner_should_retry_a_lost_request() {
        let mut scanner = Scanner::new(Loopback::new());
        scanner.transport_mut().drop_requests = 2;
        assert!(scanner.status().is_ok());
    }

    #[test]
    fn scanner_should_give_up_with_a_timeout() {
        let mut scanner = Scanner::new(Loopback::new()).with_attempts(2);
        scanner.transport_mut().drop_requests = 5;
        let error = scanner.status().unwrap_err();
        assert!(matches!(error, ClientError::Timeout { attempts: 2, .. }), "{error}");
    }

    #[test]
    fn scanner_should_surface_the_modules_error_code() {
        let mut scanner = Scanner::new(Loopback::new());
        // Input 9 is on a PCF8591 that the reference board does not have.
        let error = scanner.adc(SensorId::new(9).unwrap()).unwrap_err();
        assert_eq!(error.code(), Some(ErrorCode::HardwareFault));
    }
}
