//! The command loop: frames in, exactly one response out for each request, and the module's
//! state. The work behind each request lives in its subsystem's file: [`crate::sensors`]
//! (readings, power), [`crate::images`] (network images, EEPROM access), [`crate::motors`],
//! [`crate::scan`], [`crate::options`], [`crate::startup`], `status.rs` (the identity and the
//! status).

use emr_proto::cobs::{self, Decoded};
use emr_proto::frame::{EVENT_SEQ, write_uart_frame};
use emr_proto::request::opcode;
use emr_proto::{
    ErrorCode, ErrorReply, FaultReport, MAX_FRAME_LEN, MAX_PAYLOAD, ModuleState, MotorCommand,
    MotorId, Refusal, Request, RequestFrame, ResetCause, ScanEnd, SlotStates, StatusFlags,
};

use crate::board::{Board, SerialLink};
use crate::images::{Images, UNLOCK_MS};
use crate::motors::MotorState;
use crate::options::Options;
use crate::scan::Scan;
use crate::sensors::Supply;
use crate::status::Identity;

/// The 7-bit I²C address of the 24C256 EEPROM (A0–A2 tied low).
pub const EEPROM_ADDRESS: u8 = crate::eeprom::ADDRESS;

/// The transport a frame came on: each keeps its own retransmission state (protocol §2.2), so a
/// request on one is never taken for a repetition of the other's.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Transport {
    /// The UART (COBS frames).
    Uart,
    /// The I²C slave (protocol §5).
    I2c,
}

/// The module's logic and state.
///
/// Feed it with [`Module::poll`] (UART bytes) or [`Module::handle_frame`] (a frame from the I²C
/// slave). It answers every request with exactly one response and never panics, whatever the
/// bytes.
///
/// The receive buffer and the response buffers live here, not on the stack: on the AVR a stack
/// frame beyond 63 bytes makes every access to it several instructions long. Long payloads
/// (EEPROM bytes, the 32 readings) are written straight into the response buffer.
#[derive(Debug, Clone)]
pub struct Module {
    decoder: cobs::Decoder<MAX_FRAME_LEN>,
    /// The last response on each transport, by [`Transport`].
    replies: [Reply; 2],
    state: State,
}

/// The last response on one transport, kept for a retransmitted request (protocol §2.2).
#[derive(Debug, Clone)]
struct Reply {
    buffer: [u8; MAX_FRAME_LEN],
    len: usize,
    /// Sequence number and CRC of the request `buffer` answers.
    answered: Option<(u8, u16)>,
}

impl Reply {
    const EMPTY: Self = Self { buffer: [0; MAX_FRAME_LEN], len: 0, answered: None };

    /// The raw response.
    fn bytes(&self) -> &[u8] {
        self.buffer.get(..self.len).unwrap_or(&[])
    }
}

/// Everything but the buffers: each subsystem's state, and what the status reports.
#[derive(Debug, Clone)]
pub(crate) struct State {
    /// The identity as the status carries it ([`Identity::to_bytes`]).
    pub identity: [u8; 4],
    pub state: ModuleState,
    pub reset_cause: ResetCause,
    pub flags: StatusFlags,
    pub started_ms: u32,
    pub counters: FaultReport,
    pub restart_pending: bool,
    /// The network images: directory, banks, slot states, the converter in use.
    pub images: Images,
    /// The sensor supply.
    pub supply: Supply,
    /// EEPROM writes are allowed until this time (protocol §3.12).
    pub unlocked_until_ms: Option<u32>,
    /// The scan.
    pub scan: Scan,
    /// Per motor: what the module keeps beside the axis.
    pub motors: [MotorState; 2],
    /// The options of protocol §3.11, in effect.
    pub options: Options,
    /// The 32 bytes of the local map the scan streams into the EEPROM at a time: here, not on
    /// the stack, where they pushed the map's other locals beyond the AVR's 63-byte reach from
    /// the frame pointer (every access there costs five instructions instead of one).
    pub map_chunk: [u8; 32],
}

/// Sends a raw frame over the link as a UART frame (one copy of the COBS encoder for the
/// module's three senders).
#[inline(never)]
fn send_uart<B: Board>(board: &mut B, raw: &[u8]) {
    write_uart_frame(raw, |byte| board.link().write_byte(byte));
}

/// Adds one to a counter, saturating (one routine for the module's many counters).
#[inline(never)]
fn count(counter: &mut u16) {
    *counter = counter.saturating_add(1);
}

/// The payload length an `emit` reports (every payload the module builds fits its buffer).
pub(crate) fn written(result: Result<usize, emr_proto::BufferTooSmall>) -> usize {
    result.unwrap_or(0)
}

/// What a request handler answers: the length of the payload it wrote into the response buffer,
/// or the error to send.
pub(crate) type Answer = Result<usize, ErrorReply>;

/// The payload area of a response buffer.
fn payload(buffer: &mut [u8; MAX_FRAME_LEN]) -> &mut [u8; MAX_PAYLOAD] {
    // The buffer holds 3 header bytes, the largest payload and the CRC.
    const _: () = assert!(MAX_FRAME_LEN >= 3 + MAX_PAYLOAD + 2);
    match buffer
        .get_mut(3..3 + MAX_PAYLOAD)
        .and_then(|a| <&mut [u8; MAX_PAYLOAD]>::try_from(a).ok())
    {
        Some(area) => area,
        None => unreachable!("the frame buffer has room for the largest payload"),
    }
}

impl Module {
    /// A module that has not started yet. Every byte but the identity's is zero; the defaults
    /// (the scan configuration, the ramps, the options) are put in place by [`Module::start`].
    #[must_use]
    pub const fn new(identity: Identity) -> Self {
        Self {
            decoder: cobs::Decoder::new(),
            replies: [Reply::EMPTY, Reply::EMPTY],
            state: State {
                identity: identity.to_bytes(),
                state: ModuleState::Starting,
                reset_cause: ResetCause(0),
                flags: StatusFlags(0),
                started_ms: 0,
                counters: FaultReport::CLEAR,
                restart_pending: false,
                images: Images::NONE,
                supply: Supply::new(),
                unlocked_until_ms: None,
                scan: Scan::UNSET,
                motors: [MotorState::NEW; 2],
                // Zero here, the defaults at `start`: a non-zero byte would move the whole
                // module from `.bss` to `.data`, and its image into the flash.
                options: Options::UNSET,
                map_chunk: [0; 32],
            },
        }
    }

    /// Replaces the identity given to [`Module::new`] (for a module that was made with
    /// [`Identity::UNKNOWN`]); call it before [`Module::start`].
    pub fn set_identity(&mut self, identity: Identity) {
        self.state.identity = identity.to_bytes();
    }

    /// The start-up sequence (seed §6.6.2): the interfaces are up when this is called; it puts
    /// the defaults in place, waits for the EEPROM, loads the network images and the start-up
    /// variables, then announces readiness with the ready event (protocol §2.2).
    pub fn start<B: Board>(&mut self, board: &mut B, reset_cause: ResetCause) {
        let state = &mut self.state;
        state.reset_cause = reset_cause;
        state.started_ms = board.now_ms();
        board.select_power(None);
        let reply = &mut self.replies[0];
        state.start_up(board, &mut reply.buffer);
        state.state = ModuleState::Ready;
        let len = state.status(board, payload(&mut reply.buffer));
        reply.len =
            emr_proto::frame::finish_in_place(&mut reply.buffer, EVENT_SEQ, opcode::READY, len)
                .unwrap_or(0);
        reply.answered = None;
        send_uart(board, reply.bytes());
    }

    /// One turn of the main loop: the motors' and the scan's background work, then every byte
    /// the link has received, answering each complete request; then restarts the MCU if a `z`
    /// request asked for it.
    pub fn poll<B: Board>(&mut self, board: &mut B) {
        board.feed_watchdog();
        self.state.motor_tasks(board);
        self.state.scan_tick(board);
        let overruns = board.link().take_overruns();
        let counters = &mut self.state.counters;
        counters.rx_overruns = counters.rx_overruns.saturating_add(overruns);
        while let Some(byte) = board.link().read_byte() {
            let answered = match self.decoder.push(byte) {
                None => continue,
                Some(Decoded::Frame(raw)) => {
                    handle(&mut self.state, &mut self.replies[0], raw, board)
                }
                Some(Decoded::Discarded { error, head }) => {
                    let counters = &mut self.state.counters;
                    // The decoder reports a frame too long or a broken COBS structure.
                    let code = if error == cobs::FrameError::TooLong {
                        count(&mut counters.too_long);
                        ErrorCode::FrameTooLong
                    } else {
                        count(&mut counters.malformed);
                        ErrorCode::Malformed
                    };
                    match *head {
                        [seq, op, ..] => {
                            let refusal =
                                Refusal { seq, op: op & 0x7F, reply: ErrorReply::new(code, 0) };
                            refuse(&mut self.replies[0], counters, refusal);
                            true
                        }
                        _ => false,
                    }
                }
            };
            if answered {
                send_uart(board, self.replies[0].bytes());
            }
            if self.state.restart_pending {
                board.restart();
                return;
            }
        }
    }

    /// Handles one raw frame (COBS removed) from the I²C slave; returns the raw response to
    /// send, or `None` when the frame cannot be answered (too short to carry a sequence
    /// number). A retransmitted request gets the same response again without being executed.
    /// The response stays in place and unchanged until the next call: the firmware's I²C slave
    /// sends it from there.
    pub fn handle_frame<B: Board>(&mut self, raw: &[u8], board: &mut B) -> Option<&[u8]> {
        let reply = &mut self.replies[1];
        if handle(&mut self.state, reply, raw, board) { Some(reply.bytes()) } else { None }
    }

    /// The raw response last built for `transport`.
    #[must_use]
    pub fn last_response(&self, transport: Transport) -> &[u8] {
        self.replies[transport as usize].bytes()
    }

    /// Whether a `z` request asked for a restart.
    #[must_use]
    pub const fn restart_pending(&self) -> bool {
        self.state.restart_pending
    }

    /// The module's state.
    #[must_use]
    pub const fn state(&self) -> ModuleState {
        self.state.state
    }
}

/// Answers one raw frame into `reply`; false when it cannot be answered.
#[inline(never)]
fn handle<B: Board>(state: &mut State, reply: &mut Reply, raw: &[u8], board: &mut B) -> bool {
    let counters = &mut state.counters;
    match RequestFrame::parse(raw) {
        Ok(frame) => {
            count(&mut counters.frames_ok);
            let view = emr_proto::Frame::new_unchecked(raw);
            let crc = view.crc();
            if reply.answered == Some((frame.seq, crc)) {
                // A retransmission: the response is still in the buffer (protocol §2.2).
                return true;
            }
            // The request's opcode, as received (a parsed request's opcode is that byte).
            let op = view.opcode();
            match state.execute(frame.request, board, payload(&mut reply.buffer)) {
                Ok(len) => {
                    reply.len =
                        emr_proto::frame::finish_in_place(&mut reply.buffer, frame.seq, op, len)
                            .unwrap_or(0);
                }
                Err(error) => build_error(reply, &mut state.counters, frame.seq, op, error),
            }
            reply.answered = Some((frame.seq, crc));
        }
        Err(refusal) => {
            if raw.len() < 2 {
                count(&mut counters.malformed);
                return false;
            }
            match refusal.reply.code {
                ErrorCode::BadCrc => count(&mut counters.crc_errors),
                ErrorCode::Malformed => count(&mut counters.malformed),
                // Only an I²C write can arrive longer than a frame (the UART's decoder drops it).
                ErrorCode::FrameTooLong => count(&mut counters.too_long),
                _ => count(&mut counters.frames_ok),
            }
            refuse(reply, counters, refusal);
        }
    }
    true
}

/// Answers a frame that could not be parsed; it is never a retransmission of anything.
fn refuse(reply: &mut Reply, counters: &mut FaultReport, refusal: Refusal) {
    build_error(reply, counters, refusal.seq, refusal.op, refusal.reply);
    reply.answered = None;
}

/// Builds the raw error response in the buffer, and remembers the error for the status.
#[inline(never)]
fn build_error(reply: &mut Reply, counters: &mut FaultReport, seq: u8, op: u8, error: ErrorReply) {
    counters.last_error = [error.code.to_byte(), error.detail];
    reply.len = emr_proto::frame::emit_error(&mut reply.buffer, seq, op, error).unwrap_or(0);
}

impl State {
    /// One request: the subsystem that answers it writes its payload into `payload`.
    fn execute<B: Board>(
        &mut self,
        request: Request<'_>,
        board: &mut B,
        payload: &mut [u8; MAX_PAYLOAD],
    ) -> Answer {
        self.expire_unlock(board.now_ms());
        if self.scan.running() && !crate::scan::allowed_while_scanning(&request) {
            return Err(ErrorReply::new(ErrorCode::Busy, opcode::SCAN));
        }
        match request {
            Request::Status => Ok(self.status(board, payload)),
            Request::Faults => {
                let len = written(self.counters.emit(payload));
                self.counters.flags = emr_proto::FaultFlags(0);
                // Faulty inputs are tried again: the next reading latches them anew.
                self.counters.faulty_sensors = 0;
                Ok(len)
            }
            Request::Reset => {
                self.restart_pending = true;
                Ok(0)
            }
            Request::Adc(sensor) => {
                let raw = self.raw_reading(board, sensor)?;
                [payload[0], payload[1]] = raw.to_le_bytes();
                Ok(2)
            }
            Request::Distance(sensor) => Ok(written(self.distance(board, sensor)?.emit(payload))),
            Request::AllAdc | Request::AllDistances => {
                self.sweep(board, matches!(request, Request::AllDistances), payload);
                Ok(emr_proto::InputValues::LEN)
            }
            Request::EepromRead { address, len } => {
                let data = &mut payload[..usize::from(len).min(MAX_PAYLOAD)];
                self.eeprom_read(board, address, data)?;
                Ok(data.len())
            }
            Request::Unlock => {
                self.unlocked_until_ms = Some(board.now_ms().wrapping_add(UNLOCK_MS));
                self.flags = self.flags.with(StatusFlags::EEPROM_UNLOCKED, true);
                Ok(0)
            }
            Request::EepromWrite { address, data } => self.eeprom_write(board, address, data),
            Request::CommitImage { bank, model, inputs, flags } => {
                self.commit_image(board, bank, model, inputs, flags)?;
                self.lock();
                self.load_images(board);
                Ok(0)
            }
            Request::Motor(motor, command) => {
                let status = self.motor(board, motor, command)?;
                // `m x` during a scan stops the scan (protocol §3.4).
                if self.scan.acquiring() && motor == MotorId::One && command == MotorCommand::Stop {
                    self.abort_scan(board, ScanEnd::Stopped);
                }
                Ok(written(status.emit(payload)))
            }
            Request::Scan => Ok(written(self.start_scan(board)?.emit(payload))),
            Request::GetScanConfig => Ok(written(self.scan.config.emit(payload))),
            Request::SetScanConfig(config) => {
                self.check_scan_config(&config, board)?;
                self.scan.config = config;
                Ok(written(config.emit(payload)))
            }
            Request::Ranges { first } => self.ranges(board, first, payload),
            Request::Grid { kind, offset } => self.grid(board, kind, offset, payload),
            Request::Power(command) => Ok(written(self.power(board, command)?.emit(payload))),
            Request::Option(command) => self.option(board, command, payload),
        }
    }
}

// The payload area holds exactly the 64 bytes of 32 values.
const _: () = assert!(emr_proto::InputValues::LEN == MAX_PAYLOAD);
// The slot states are 16 bytes, as the status field.
const _: () = assert!(core::mem::size_of::<SlotStates>() == 16);
