//! Frames: sequence number, opcode, payload and CRC ([protocol §2](../../../docs/protocol.md#2-frames)),
//! and their two transports, UART ([§1](../../../docs/protocol.md#1-uart-transport)) and I²C
//! ([§5](../../../docs/protocol.md#5-ic-transport)).
//!
//! ```text
//! request:  seq | op        | args …           | crc16 (LE)
//! response: seq | op | 0x80 | status | payload | crc16 (LE)
//! ```
//! The CRC covers every byte before it.

use crate::crc::crc16;
use crate::request::Request;
use crate::response::Response;
use crate::wire::{BufferTooSmall, Writer};
use crate::{ErrorCode, ErrorReply, MAX_FRAME_LEN, MAX_PAYLOAD};

/// Byte positions in a frame ([protocol §2.1](../../../docs/protocol.md#21-layout)).
pub mod field {
    /// A range of byte positions.
    pub type Field = core::ops::Range<usize>;
    /// The sequence number.
    pub const SEQ: usize = 0;
    /// The opcode (with bit 7 set in a response).
    pub const OP: usize = 1;
    /// The status byte of a response.
    pub const STATUS: usize = 2;
    /// The CRC's length, at the end of the frame.
    pub const CRC_LEN: usize = 2;
    /// The shortest request: seq, op, CRC.
    pub const MIN_REQUEST: usize = 4;
    /// The shortest response: seq, op, status, CRC.
    pub const MIN_RESPONSE: usize = 5;
}

/// Bit 7 of the opcode byte marks a response.
pub const RESPONSE_BIT: u8 = 0x80;

/// The sequence number of events (unsolicited frames from the module, protocol §2.2). Hosts use
/// 1 … 255 for requests.
pub const EVENT_SEQ: u8 = 0;

/// Why a received frame could not be used: thrown away while it was decoded from COBS
/// ([`cobs::Decoder`](crate::cobs::Decoder): [`TooLong`](Self::TooLong),
/// [`Malformed`](Self::Malformed)), or refused as a frame once decoded
/// ([`Frame::new_checked`], [`ResponseFrame::parse`]: the others).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FrameError {
    /// More decoded bytes arrived than the receive buffer holds (protocol §1.4).
    TooLong,
    /// The COBS structure was broken: a block ended early at a delimiter.
    Malformed,
    /// Shorter than a header plus CRC.
    TooShort,
    /// The CRC does not match.
    BadCrc,
    /// A response where a request was expected, or the other way round.
    WrongDirection,
}

impl core::fmt::Display for FrameError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(match self {
            Self::TooLong => "frame longer than the receive buffer",
            Self::Malformed => "broken COBS structure",
            Self::TooShort => "frame too short",
            Self::BadCrc => "frame CRC mismatch",
            Self::WrongDirection => "frame of the wrong direction",
        })
    }
}

impl core::error::Error for FrameError {}

/// A view of a decoded frame (COBS already removed), checked once so that no accessor panics.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Frame<T: AsRef<[u8]>> {
    buffer: T,
}

impl<T: AsRef<[u8]>> Frame<T> {
    /// Wraps `buffer` without any check. Accessors return `0` or empty slices for missing bytes
    /// instead of panicking, so this is safe to use on anything, merely not meaningful.
    pub const fn new_unchecked(buffer: T) -> Self {
        Self { buffer }
    }

    /// Wraps `buffer` after [`Frame::check_len`] and the CRC check.
    ///
    /// # Errors
    /// [`FrameError::TooShort`] or [`FrameError::BadCrc`].
    pub fn new_checked(buffer: T) -> Result<Self, FrameError> {
        let frame = Self::new_unchecked(buffer);
        frame.check_len()?;
        if !frame.crc_ok() {
            return Err(FrameError::BadCrc);
        }
        Ok(frame)
    }

    /// Checks that the frame holds a header and a CRC.
    ///
    /// # Errors
    /// [`FrameError::TooShort`].
    pub fn check_len(&self) -> Result<(), FrameError> {
        let min = if self.is_response() { field::MIN_RESPONSE } else { field::MIN_REQUEST };
        if self.buffer.as_ref().len() < min { Err(FrameError::TooShort) } else { Ok(()) }
    }

    fn bytes(&self) -> &[u8] {
        self.buffer.as_ref()
    }

    /// The sequence number.
    pub fn seq(&self) -> u8 {
        self.bytes().get(field::SEQ).copied().unwrap_or(0)
    }

    /// The opcode byte as sent (bit 7 set in responses).
    pub fn op_byte(&self) -> u8 {
        self.bytes().get(field::OP).copied().unwrap_or(0)
    }

    /// The opcode without the response bit.
    pub fn opcode(&self) -> u8 {
        self.op_byte() & !RESPONSE_BIT
    }

    /// Whether this is a response or an event.
    pub fn is_response(&self) -> bool {
        self.op_byte() & RESPONSE_BIT != 0
    }

    /// The bytes between the opcode and the CRC (a response's status byte included).
    pub fn body(&self) -> &[u8] {
        let bytes = self.bytes();
        bytes.get(2..bytes.len().saturating_sub(field::CRC_LEN)).unwrap_or(&[])
    }

    /// The CRC as received.
    // Out of line: the module's request handling inlined it three times (156 B on the AVR).
    #[inline(never)]
    pub fn crc(&self) -> u16 {
        let bytes = self.bytes();
        match bytes.len().checked_sub(field::CRC_LEN).and_then(|at| bytes.get(at..)) {
            Some(&[low, high]) => u16::from_le_bytes([low, high]),
            _ => 0,
        }
    }

    /// Whether the CRC matches the bytes before it.
    pub fn crc_ok(&self) -> bool {
        let bytes = self.bytes();
        match bytes.len().checked_sub(field::CRC_LEN) {
            Some(at) => bytes.get(..at).is_some_and(|covered| crc16(covered) == self.crc()),
            None => false,
        }
    }
}

impl<'a> Frame<&'a [u8]> {
    /// Like [`Frame::body`], borrowing from the underlying buffer rather than from the view.
    pub fn into_body(self) -> &'a [u8] {
        let bytes = self.buffer;
        bytes.get(2..bytes.len().saturating_sub(field::CRC_LEN)).unwrap_or(&[])
    }
}

/// A request with its sequence number.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct RequestFrame<'a> {
    /// Sequence number, 1 … 255, echoed by the response.
    pub seq: u8,
    /// The request.
    pub request: Request<'a>,
}

/// A received request frame the module must refuse: the error response to send.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Refusal {
    /// The sequence number to echo (as received).
    pub seq: u8,
    /// The opcode to echo (as received, without the response bit).
    pub op: u8,
    /// The error.
    pub reply: ErrorReply,
}

impl<'a> RequestFrame<'a> {
    /// Parses a decoded request frame ([protocol §2](../../../docs/protocol.md#2-frames)).
    ///
    /// # Errors
    /// The [`Refusal`] to answer with: [`ErrorCode::Malformed`] (too short, or a response bit),
    /// [`ErrorCode::FrameTooLong`] (longer than [`MAX_FRAME_LEN`]: an I²C write past the limit,
    /// [protocol §5.1](../../../docs/protocol.md#51-master-write-the-request)),
    /// [`ErrorCode::BadCrc`], or the opcode's parse error.
    pub fn parse(raw: &'a [u8]) -> Result<Self, Refusal> {
        let frame = Frame::new_unchecked(raw);
        let refuse = |reply| Refusal { seq: frame.seq(), op: frame.opcode(), reply };
        if raw.len() < field::MIN_REQUEST || frame.is_response() {
            return Err(refuse(ErrorReply::new(ErrorCode::Malformed, 0)));
        }
        if raw.len() > MAX_FRAME_LEN {
            return Err(refuse(ErrorReply::new(ErrorCode::FrameTooLong, 0)));
        }
        if !frame.crc_ok() {
            return Err(refuse(ErrorReply::new(ErrorCode::BadCrc, 0)));
        }
        let request = Request::parse(frame.opcode(), frame.into_body()).map_err(refuse)?;
        Ok(Self { seq: frame.seq(), request })
    }

    /// Writes the raw frame (header, arguments, CRC); returns its length.
    ///
    /// # Errors
    /// [`BufferTooSmall`].
    pub fn emit(&self, buffer: &mut [u8]) -> Result<usize, BufferTooSmall> {
        let (head, rest) = buffer.split_first_mut().ok_or(BufferTooSmall)?;
        *head = self.seq;
        let len = 1 + self.request.emit(rest)?;
        append_crc(buffer, len)
    }
}

/// A response (or an event) with its sequence number.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct ResponseFrame<'a> {
    /// The request's sequence number, or [`EVENT_SEQ`] for an event.
    pub seq: u8,
    /// The request's opcode (without the response bit).
    pub op: u8,
    /// The payload, or the error.
    pub outcome: Result<Response<'a>, ErrorReply>,
}

/// Why a received response frame could not be used.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ResponseError {
    /// The frame itself is broken.
    Frame(FrameError),
    /// The payload does not fit the opcode (detail: byte index).
    Payload(ErrorReply),
}

impl core::fmt::Display for ResponseError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            Self::Frame(error) => write!(f, "{error}"),
            Self::Payload(reply) => write!(f, "response payload does not fit its opcode ({reply})"),
        }
    }
}

impl core::error::Error for ResponseError {}

impl<'a> ResponseFrame<'a> {
    /// Parses a decoded response frame.
    ///
    /// # Errors
    /// [`ResponseError`].
    pub fn parse(raw: &'a [u8]) -> Result<Self, ResponseError> {
        let frame = Frame::new_checked(raw).map_err(ResponseError::Frame)?;
        if !frame.is_response() {
            return Err(ResponseError::Frame(FrameError::WrongDirection));
        }
        let (status, payload) =
            frame.into_body().split_first().ok_or(ResponseError::Frame(FrameError::TooShort))?;
        let op = frame.opcode();
        let outcome = match ErrorCode::from_status(*status) {
            None => Ok(Response::parse(op, payload).map_err(ResponseError::Payload)?),
            Some(code) => Err(ErrorReply::new(code, payload.first().copied().unwrap_or(0))),
        };
        Ok(Self { seq: frame.seq(), op, outcome })
    }

    /// Writes the raw frame; returns its length.
    ///
    /// # Errors
    /// [`BufferTooSmall`].
    pub fn emit(&self, buffer: &mut [u8]) -> Result<usize, BufferTooSmall> {
        let mut writer = Writer::new(buffer);
        writer.u8(self.seq)?;
        writer.u8(self.op | RESPONSE_BIT)?;
        let header = writer.len();
        let len = match &self.outcome {
            Ok(response) => {
                writer.u8(0)?;
                let body_start = header + 1;
                let payload = buffer.get_mut(body_start..).ok_or(BufferTooSmall)?;
                let payload_len = response.emit(payload)?;
                if payload_len > MAX_PAYLOAD {
                    return Err(BufferTooSmall);
                }
                body_start + payload_len
            }
            Err(reply) => return emit_error(buffer, self.seq, self.op, *reply),
        };
        append_crc(buffer, len)
    }
}

/// Writes the raw error response `reply` to request `seq`/`op` ([protocol §2.3](../../../docs/protocol.md#23-status-codes)):
/// the bytes [`ResponseFrame::emit`] writes for `Err(reply)`, without the message codecs.
/// Returns the frame's length.
///
/// # Errors
/// [`BufferTooSmall`] when `buffer` cannot hold the frame.
pub fn emit_error(
    buffer: &mut [u8],
    seq: u8,
    op: u8,
    reply: ErrorReply,
) -> Result<usize, BufferTooSmall> {
    let header = buffer.get_mut(..4).ok_or(BufferTooSmall)?;
    header.copy_from_slice(&[seq, op | RESPONSE_BIT, reply.code.to_byte(), reply.detail]);
    append_crc(buffer, 4)
}

/// Completes a successful response whose payload is already in `buffer` at bytes
/// 3 … 3 + `payload_len`: writes the header before it and the CRC after it, and returns the
/// frame's length. The bytes are those [`ResponseFrame::emit`] writes for the same payload; a
/// small-RAM sender reads the payload (EEPROM bytes, 32 readings) straight into its frame
/// buffer this way.
///
/// # Errors
/// [`BufferTooSmall`] when the payload is longer than [`MAX_PAYLOAD`] or `buffer` cannot hold
/// the frame.
pub fn finish_in_place(
    buffer: &mut [u8],
    seq: u8,
    op: u8,
    payload_len: usize,
) -> Result<usize, BufferTooSmall> {
    if payload_len > MAX_PAYLOAD {
        return Err(BufferTooSmall);
    }
    let header = buffer.get_mut(..field::STATUS + 1).ok_or(BufferTooSmall)?;
    header.copy_from_slice(&[seq, op | RESPONSE_BIT, 0]);
    append_crc(buffer, field::STATUS + 1 + payload_len)
}

fn append_crc(buffer: &mut [u8], len: usize) -> Result<usize, BufferTooSmall> {
    let crc = crc16(buffer.get(..len).ok_or(BufferTooSmall)?);
    let end = len.checked_add(field::CRC_LEN).ok_or(BufferTooSmall)?;
    if end > MAX_FRAME_LEN {
        return Err(BufferTooSmall);
    }
    buffer.get_mut(len..end).ok_or(BufferTooSmall)?.copy_from_slice(&crc.to_le_bytes());
    Ok(end)
}

/// Sends a raw frame on the UART: a leading delimiter, the COBS encoding, a trailing delimiter
/// ([protocol §1.1](../../../docs/protocol.md#11-cobs-framing)).
pub fn write_uart_frame(raw: &[u8], mut sink: impl FnMut(u8)) {
    sink(crate::cobs::DELIMITER);
    crate::cobs::encode_with(raw, sink);
}

/// The most bytes [`write_uart_frame`] sends for a frame of `raw_len` bytes.
#[must_use]
pub const fn uart_frame_len(raw_len: usize) -> usize {
    crate::cobs::max_encoded_len(raw_len) + 2
}

/// The I²C read answer when no response is ready yet ([protocol §5.2](../../../docs/protocol.md#52-master-read-the-response)).
pub const I2C_NOT_READY: u8 = 0x00;

/// The byte a module sends when the master reads past the end of the response.
pub const I2C_FILL: u8 = 0xFF;

#[cfg(test)]
mod tests {
    use super::*;
    use crate::request::SensorId;
    use crate::response::Response;

    #[test]
    fn request_frame_should_construct() {
        let frame = RequestFrame { seq: 7, request: Request::Adc(SensorId::new(1).unwrap()) };
        let mut buffer = [0u8; MAX_FRAME_LEN];
        let len = frame.emit(&mut buffer).unwrap();
        let crc = crc16(&[7, 0x61, 0x31]).to_le_bytes();
        assert_eq!(&buffer[..len], &[7, 0x61, 0x31, crc[0], crc[1]]);
        assert_eq!(RequestFrame::parse(&buffer[..len]), Ok(frame));
    }

    #[test]
    fn request_frame_with_a_bad_crc_should_be_refused_echoing_seq_and_op() {
        let mut raw = [9, b's', 0, 0];
        let crc = crc16(&raw[..2]).to_le_bytes();
        raw[2..].copy_from_slice(&crc);
        assert_eq!(RequestFrame::parse(&raw).map(|f| f.request), Ok(Request::Status));
        raw[3] ^= 0x10;
        assert_eq!(
            RequestFrame::parse(&raw),
            Err(Refusal { seq: 9, op: b's', reply: ErrorReply::new(ErrorCode::BadCrc, 0) })
        );
    }

    #[test]
    fn frames_past_the_limit_should_be_too_long() {
        // An EEPROM write of 64 data bytes, valid CRC, is one byte too long.
        let mut raw = vec![7, b'w', 0, 0];
        raw.resize(MAX_FRAME_LEN - 1, 0x11);
        let crc = crc16(&raw).to_le_bytes();
        raw.extend(crc);
        assert_eq!(raw.len(), MAX_FRAME_LEN + 1);
        assert_eq!(
            RequestFrame::parse(&raw),
            Err(Refusal { seq: 7, op: b'w', reply: ErrorReply::new(ErrorCode::FrameTooLong, 0) })
        );
        // At the limit the frame is parsed (its 63 data bytes are refused by the opcode: 32 at
        // most).
        raw.truncate(MAX_FRAME_LEN - 2);
        let crc = crc16(&raw).to_le_bytes();
        raw.extend(crc);
        assert_eq!(
            RequestFrame::parse(&raw).map_err(|r| r.reply.code),
            Err(ErrorCode::BadArgument)
        );
    }

    #[test]
    fn short_frames_should_be_malformed() {
        for raw in [&[][..], &[1], &[1, 2], &[1, 2, 3]] {
            assert_eq!(
                RequestFrame::parse(raw).map_err(|r| r.reply.code),
                Err(ErrorCode::Malformed)
            );
        }
    }

    #[test]
    fn error_response_should_carry_code_and_detail() {
        let frame = ResponseFrame { seq: 3, op: b'a', outcome: Err(ErrorReply::bad_argument(0)) };
        let mut buffer = [0u8; MAX_FRAME_LEN];
        let len = frame.emit(&mut buffer).unwrap();
        assert_eq!(&buffer[..4], &[3, 0xE1, 2, 0]);
        assert_eq!(len, 6);
        assert_eq!(ResponseFrame::parse(&buffer[..len]), Ok(frame));
    }

    #[test]
    fn ok_response_should_deconstruct() {
        let frame = ResponseFrame { seq: 200, op: b'a', outcome: Ok(Response::Adc { raw: 0x3FF }) };
        let mut buffer = [0u8; MAX_FRAME_LEN];
        let len = frame.emit(&mut buffer).unwrap();
        assert_eq!(&buffer[..5], &[200, 0xE1, 0, 0xFF, 0x03]);
        assert_eq!(ResponseFrame::parse(&buffer[..len]), Ok(frame));
    }

    #[test]
    fn in_place_response_should_equal_the_emitted_one() {
        let payload = [1, 2, 3, 0, 5];
        let mut emitted = [0u8; MAX_FRAME_LEN];
        let len = ResponseFrame { seq: 4, op: b'x', outcome: Ok(Response::EepromData(&payload)) }
            .emit(&mut emitted)
            .unwrap();
        let mut in_place = [0u8; MAX_FRAME_LEN];
        in_place[3..8].copy_from_slice(&payload);
        assert_eq!(finish_in_place(&mut in_place, 4, b'x', 5), Ok(len));
        assert_eq!(&in_place[..len], &emitted[..len]);
        assert_eq!(finish_in_place(&mut in_place, 4, b'x', MAX_PAYLOAD + 1), Err(BufferTooSmall));
    }

    #[test]
    fn frame_view_should_not_panic_on_short_buffers() {
        for len in 0..6 {
            let bytes = [0xFFu8; 6];
            let frame = Frame::new_unchecked(&bytes[..len]);
            let _ = (frame.seq(), frame.opcode(), frame.body(), frame.crc(), frame.crc_ok());
            let _ = frame.check_len();
        }
    }
}
