//! The command loop: frames in, exactly one response out for each request.

use emr_proto::cobs::{self, Decoded};
use emr_proto::frame::{EVENT_SEQ, write_uart_frame};
use emr_proto::request::opcode;
use emr_proto::{
    ErrorCode, ErrorReply, FaultReport, MAX_FRAME_LEN, Mcu, ModuleState, PROTOCOL_VERSION, Refusal,
    Request, RequestFrame, ResetCause, Response, ResponseFrame, SlotState, Status, StatusFlags,
};

use crate::board::{Board, SerialLink};

/// The 7-bit I²C address of the 24C256 EEPROM (A0–A2 tied low).
pub const EEPROM_ADDRESS: u8 = 0x50;

/// What the firmware says of itself in the status.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Identity {
    /// The MCU it was built for.
    pub mcu: Mcu,
    /// Its version: major, minor, patch.
    pub firmware_version: [u8; 3],
}

/// The module's logic and state.
///
/// Feed it with [`Module::poll`] (UART bytes) or [`Module::handle_frame`] (a frame from another
/// transport, such as I²C). It answers every request with exactly one response and never
/// panics, whatever the bytes.
#[derive(Debug, Clone)]
pub struct Module {
    identity: Identity,
    state: ModuleState,
    reset_cause: ResetCause,
    flags: StatusFlags,
    started_ms: u32,
    decoder: cobs::Decoder<MAX_FRAME_LEN>,
    /// The last response sent, kept for a retransmitted request (protocol §2.2).
    response: [u8; MAX_FRAME_LEN],
    response_len: usize,
    /// Sequence number and CRC of the request `response` answers.
    answered: Option<(u8, u16)>,
    counters: FaultReport,
    restart_pending: bool,
}

impl Module {
    /// A module that has not started yet.
    #[must_use]
    pub const fn new(identity: Identity) -> Self {
        Self {
            identity,
            state: ModuleState::Starting,
            reset_cause: ResetCause(0),
            flags: StatusFlags(0),
            started_ms: 0,
            decoder: cobs::Decoder::new(),
            response: [0; MAX_FRAME_LEN],
            response_len: 0,
            answered: None,
            counters: FaultReport {
                flags: emr_proto::FaultFlags(0),
                faulty_sensors: 0,
                frames_ok: 0,
                crc_errors: 0,
                malformed: 0,
                too_long: 0,
                rx_overruns: 0,
                last_error: [0; 2],
            },
            restart_pending: false,
        }
    }

    /// The start-up sequence (seed §6.6.2): the interfaces are up when this is called; it probes
    /// the EEPROM, then announces readiness with the ready event (protocol §2.2).
    pub fn start<B: Board>(&mut self, board: &mut B, reset_cause: ResetCause) {
        self.reset_cause = reset_cause;
        self.started_ms = board.now_ms();
        let present = eeprom_present(board.bus());
        self.flags = self.flags.with(StatusFlags::EEPROM_PRESENT, present);
        board.feed_watchdog();
        self.state = ModuleState::Ready;
        let status = self.status(board);
        self.respond(EVENT_SEQ, opcode::READY, Ok(Response::Status(status)));
        self.answered = None;
        self.send_response(board.link());
    }

    /// One turn of the main loop: handles every byte the link has received, answering each
    /// complete request, then restarts the MCU if a `z` request asked for it.
    pub fn poll<B: Board>(&mut self, board: &mut B) {
        board.feed_watchdog();
        let overruns = board.link().take_overruns();
        self.counters.rx_overruns = self.counters.rx_overruns.saturating_add(overruns);
        while let Some(byte) = board.link().read_byte() {
            if let Some(answer) = self.push_byte(byte, board) {
                if answer {
                    self.send_response(board.link());
                }
                if self.restart_pending {
                    board.restart();
                    return;
                }
            }
        }
    }

    /// Feeds one UART byte; `Some(true)` when a response is ready in the buffer, `Some(false)`
    /// when a frame ended without an answer.
    fn push_byte<B: Board>(&mut self, byte: u8, board: &mut B) -> Option<bool> {
        let refusal = match self.decoder.push(byte)? {
            Decoded::Frame(raw) => {
                // Copy the frame out of the decoder so that it can be parsed while `self` is
                // borrowed mutably.
                let mut frame = [0u8; MAX_FRAME_LEN];
                let len = raw.len().min(MAX_FRAME_LEN);
                frame[..len].copy_from_slice(&raw[..len]);
                return Some(self.handle_frame(&frame[..len], board).is_some());
            }
            Decoded::Discarded { error, head } => {
                let code = match error {
                    cobs::FrameError::TooLong => {
                        self.counters.too_long = self.counters.too_long.saturating_add(1);
                        ErrorCode::FrameTooLong
                    }
                    cobs::FrameError::Malformed => {
                        self.counters.malformed = self.counters.malformed.saturating_add(1);
                        ErrorCode::Malformed
                    }
                };
                match *head {
                    [seq, op, ..] => {
                        Refusal { seq, op: op & 0x7F, reply: ErrorReply::new(code, 0) }
                    }
                    _ => return Some(false),
                }
            }
        };
        self.refuse(refusal);
        Some(true)
    }

    /// Handles one raw frame (COBS removed) from any transport; returns the raw response to send,
    /// or `None` when the frame cannot be answered (too short to carry a sequence number).
    pub fn handle_frame<B: Board>(&mut self, raw: &[u8], board: &mut B) -> Option<&[u8]> {
        match RequestFrame::parse(raw) {
            Ok(frame) => {
                self.counters.frames_ok = self.counters.frames_ok.saturating_add(1);
                let crc = emr_proto::Frame::new_unchecked(raw).crc();
                if self.answered == Some((frame.seq, crc)) {
                    // A retransmission: the response is still in the buffer (protocol §2.2).
                    return Some(self.last_response());
                }
                let outcome = self.execute(frame.request, board);
                self.respond(frame.seq, frame.request.opcode(), outcome);
                self.answered = Some((frame.seq, crc));
            }
            Err(refusal) => {
                if raw.len() < 2 {
                    self.counters.malformed = self.counters.malformed.saturating_add(1);
                    return None;
                }
                match refusal.reply.code {
                    ErrorCode::BadCrc => {
                        self.counters.crc_errors = self.counters.crc_errors.saturating_add(1)
                    }
                    ErrorCode::Malformed => {
                        self.counters.malformed = self.counters.malformed.saturating_add(1)
                    }
                    _ => self.counters.frames_ok = self.counters.frames_ok.saturating_add(1),
                }
                self.refuse(refusal);
            }
        }
        Some(self.last_response())
    }

    fn refuse(&mut self, refusal: Refusal) {
        self.respond(refusal.seq, refusal.op, Err(refusal.reply));
        self.answered = None;
    }

    /// The raw response last built.
    #[must_use]
    pub fn last_response(&self) -> &[u8] {
        &self.response[..self.response_len]
    }

    /// Whether a `z` request asked for a restart.
    #[must_use]
    pub const fn restart_pending(&self) -> bool {
        self.restart_pending
    }

    /// The module's state.
    #[must_use]
    pub const fn state(&self) -> ModuleState {
        self.state
    }

    fn execute<B: Board>(
        &mut self,
        request: Request<'_>,
        board: &mut B,
    ) -> Result<Response<'static>, ErrorReply> {
        match request {
            Request::Status => Ok(Response::Status(self.status(board))),
            Request::Faults => {
                let report = self.counters;
                self.counters.flags = emr_proto::FaultFlags(0);
                Ok(Response::Faults(report))
            }
            Request::Reset => {
                self.restart_pending = true;
                Ok(Response::Done)
            }
            // Valid requests whose part of the module is not built yet.
            Request::Adc(_)
            | Request::Distance(_)
            | Request::AllAdc
            | Request::AllDistances
            | Request::Scan
            | Request::Motor(..)
            | Request::GetScanConfig
            | Request::SetScanConfig(_)
            | Request::Ranges { .. }
            | Request::Grid { .. }
            | Request::EepromRead { .. }
            | Request::Unlock
            | Request::EepromWrite { .. }
            | Request::CommitImage { .. }
            | Request::Power(_)
            | Request::Option(_) => Err(ErrorReply::new(ErrorCode::NotImplemented, 0)),
        }
    }

    fn status<B: Board>(&self, board: &mut B) -> Status {
        Status {
            protocol_version: PROTOCOL_VERSION,
            firmware_version: self.identity.firmware_version,
            mcu: self.identity.mcu,
            state: self.state,
            reset_cause: self.reset_cause,
            flags: self.flags,
            uptime_ms: board.now_ms().wrapping_sub(self.started_ms),
            last_error: self.counters.last_error[0],
            slots: [SlotState::Empty; 32],
        }
    }

    /// Builds the raw response in the buffer.
    fn respond(&mut self, seq: u8, op: u8, outcome: Result<Response<'_>, ErrorReply>) {
        if let Err(reply) = outcome {
            self.counters.last_error = [reply.code.to_byte(), reply.detail];
        }
        let frame = ResponseFrame { seq, op, outcome };
        self.response_len = match frame.emit(&mut self.response) {
            Ok(len) => len,
            // Every payload the module builds fits; should one not, say so rather than send a
            // truncated frame.
            Err(_) => ResponseFrame {
                seq,
                op,
                outcome: Err(ErrorReply::new(ErrorCode::HardwareFault, 0)),
            }
            .emit(&mut self.response)
            .unwrap_or(0),
        };
    }

    fn send_response<L: SerialLink>(&self, link: &mut L) {
        write_uart_frame(self.last_response(), |byte| link.write_byte(byte));
    }
}

/// Whether the EEPROM acknowledges its address (a one-byte read at address 0 after setting it).
fn eeprom_present<I: embedded_hal::i2c::I2c>(bus: &mut I) -> bool {
    let mut byte = [0u8; 1];
    bus.write_read(EEPROM_ADDRESS, &[0, 0], &mut byte).is_ok()
}
