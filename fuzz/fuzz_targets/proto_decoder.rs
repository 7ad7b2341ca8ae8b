//! The UART receive path of `emr-proto`: the streaming COBS decoder and the frame parsers.
//!
//! Input: byte 0 picks the chunk sizes, the rest is the byte stream as it arrives on the line.
//!
//! Checked, for every input:
//! - nothing panics;
//! - the streaming decoder agrees with a block-by-block reference decoder written here
//!   (frames, the discard reason, the echoed head, `is_mid_frame` at every chunk boundary);
//! - every decoded frame, re-sent through `write_uart_frame`, decodes to itself;
//! - a request or response that parses emits bytes that parse to the same value, and a request
//!   emits exactly the bytes it was parsed from (its encoding is canonical); a refusal echoes
//!   the received sequence number and opcode;
//! - after the whole stream, a valid frame sent as the module's peer sends it (leading
//!   delimiter, COBS, trailing delimiter) is received intact: the decoder resynchronises
//!   whatever garbage came before.
#![no_main]

use emr_proto::cobs::{self, Decoded, FrameError};
use emr_proto::frame::{self, RESPONSE_BIT};
use emr_proto::{MAX_FRAME_LEN, Request, RequestFrame, ResponseFrame};
use libfuzzer_sys::fuzz_target;

/// What the reference decoder says a zero-delimited segment is.
#[derive(Debug, PartialEq, Eq)]
enum Expected {
    Frame(Vec<u8>),
    Discarded { error: FrameError, head: Vec<u8> },
}

/// Decodes one segment (the bytes between two delimiters, none of them zero) block by block,
/// the textbook way: a code byte `c` is followed by `c − 1` data bytes and, unless `c` is
/// `0xFF` or the block ends the frame, by an implied zero.
fn reference_decode(segment: &[u8], capacity: usize) -> Expected {
    let mut out = Vec::new();
    let mut at = 0;
    let mut broken = false;
    while at < segment.len() {
        let code = usize::from(segment[at]);
        let data_end = at + code;
        if data_end > segment.len() {
            // The delimiter came before the block's end: keep what arrived, then give up.
            out.extend_from_slice(&segment[at + 1..]);
            broken = true;
            break;
        }
        out.extend_from_slice(&segment[at + 1..data_end]);
        at = data_end;
        if code != 0xFF && at < segment.len() {
            out.push(0);
        }
    }
    let head = out[..out.len().min(2)].to_vec();
    if out.len() > capacity {
        Expected::Discarded { error: FrameError::TooLong, head }
    } else if broken {
        Expected::Discarded { error: FrameError::Malformed, head }
    } else {
        Expected::Frame(out)
    }
}

/// Every zero-delimited, non-empty segment of `stream` that a delimiter closes.
fn reference_stream(stream: &[u8], capacity: usize) -> Vec<Expected> {
    let mut segments: Vec<&[u8]> = stream.split(|&b| b == cobs::DELIMITER).collect();
    // The last piece has no closing delimiter: it is still in the decoder.
    segments.pop();
    segments.into_iter().filter(|s| !s.is_empty()).map(|s| reference_decode(s, capacity)).collect()
}

fn owned(decoded: Decoded<'_>) -> Expected {
    match decoded {
        Decoded::Frame(frame) => Expected::Frame(frame.to_vec()),
        Decoded::Discarded { error, head } => Expected::Discarded { error, head: head.to_vec() },
    }
}

/// Decodes `bytes` with a fresh decoder and returns what it completed.
fn decode_fresh(bytes: &[u8]) -> Vec<Expected> {
    let mut decoder = cobs::Decoder::<MAX_FRAME_LEN>::new();
    bytes.iter().filter_map(|&b| decoder.push(b).map(owned)).collect()
}

fn uart(raw: &[u8]) -> Vec<u8> {
    let mut wire = Vec::new();
    frame::write_uart_frame(raw, |b| wire.push(b));
    wire
}

/// Chunk lengths 1 … 16, cycling through the nibbles of `seed`.
fn chunk_lengths(seed: u8) -> impl Iterator<Item = usize> {
    let nibbles = [usize::from(seed & 0x0F) + 1, usize::from(seed >> 4) + 1];
    nibbles.into_iter().cycle()
}

fn check_request(raw: &[u8]) -> Option<Vec<u8>> {
    match RequestFrame::parse(raw) {
        Ok(parsed) => {
            let mut buffer = [0u8; MAX_FRAME_LEN];
            let len = parsed.emit(&mut buffer).expect("a parsed request fits a frame");
            let emitted = &buffer[..len];
            assert_eq!(RequestFrame::parse(emitted), Ok(parsed), "request does not round-trip");
            assert_eq!(emitted, raw, "request {parsed:?} re-emits other bytes");
            assert_eq!(parsed.request.buffer_len() + 3, len, "buffer_len disagrees with emit");
            Some(emitted.to_vec())
        }
        Err(refusal) => {
            assert_eq!(refusal.seq, raw.first().copied().unwrap_or(0), "refusal's seq");
            assert_eq!(
                refusal.op,
                raw.get(1).copied().unwrap_or(0) & !RESPONSE_BIT,
                "refusal's opcode"
            );
            None
        }
    }
}

fn check_response(raw: &[u8]) {
    let Ok(parsed) = ResponseFrame::parse(raw) else { return };
    let mut buffer = [0u8; MAX_FRAME_LEN];
    let len = parsed.emit(&mut buffer).expect("a parsed response fits a frame");
    let emitted = &buffer[..len];
    assert_eq!(ResponseFrame::parse(emitted), Ok(parsed), "response does not round-trip");
    if parsed.outcome.is_ok() {
        assert_eq!(emitted, raw, "response {parsed:?} re-emits other bytes");
    }
}

fuzz_target!(|data: &[u8]| {
    let Some((&seed, stream)) = data.split_first() else { return };

    // The streaming decoder, fed in chunks; its state checked at each chunk boundary.
    let mut decoder = cobs::Decoder::<MAX_FRAME_LEN>::new();
    let mut got = Vec::new();
    let mut rest = stream;
    let mut lengths = chunk_lengths(seed);
    while !rest.is_empty() {
        let take = lengths.next().unwrap_or(1).min(rest.len());
        let (chunk, tail) = rest.split_at(take);
        for &byte in chunk {
            if let Some(decoded) = decoder.push(byte) {
                got.push(owned(decoded));
            }
        }
        let consumed = stream.len() - tail.len();
        let mid_frame = stream[..consumed].last().is_some_and(|&b| b != cobs::DELIMITER);
        assert_eq!(decoder.is_mid_frame(), mid_frame, "is_mid_frame after {consumed} bytes");
        rest = tail;
    }
    assert_eq!(got, reference_stream(stream, MAX_FRAME_LEN), "decoder disagrees with reference");

    // Every frame: re-sent, parsed as a request and as a response.
    let mut valid_request = None;
    for expected in &got {
        let Expected::Frame(raw) = expected else { continue };
        let wire = uart(raw);
        assert!(wire.len() <= frame::uart_frame_len(raw.len()), "uart_frame_len too small");
        assert!(!wire[1..wire.len() - 1].contains(&0), "a zero inside an encoded frame");
        let mut encoded = [0u8; cobs::max_encoded_len(MAX_FRAME_LEN) + 1];
        let n = cobs::encode_into(raw, &mut encoded).expect("encode_into with a full buffer");
        assert_eq!(&encoded[..n], &wire[1..], "encode_into differs from encode_with");
        assert_eq!(decode_fresh(&wire), [Expected::Frame(raw.clone())], "frame does not survive");
        if let Some(request) = check_request(raw) {
            valid_request.get_or_insert(request);
        }
        check_response(raw);
    }

    // Resynchronisation: a good frame after the garbage arrives intact.
    let good = valid_request.unwrap_or_else(|| {
        let status = RequestFrame { seq: seed.max(1), request: Request::Status };
        let mut buffer = [0u8; MAX_FRAME_LEN];
        let len = status.emit(&mut buffer).expect("status request");
        buffer[..len].to_vec()
    });
    let mut after = Vec::new();
    for byte in uart(&good) {
        if let Some(decoded) = decoder.push(byte) {
            after.push(owned(decoded));
        }
    }
    // The piece of the stream after its last delimiter is closed by the good frame's leading
    // delimiter and reported as the reference says; then comes the good frame.
    let mut expected_after = Vec::new();
    if let Some(piece) = stream.rsplit(|&b| b == cobs::DELIMITER).next()
        && !piece.is_empty()
    {
        expected_after.push(reference_decode(piece, MAX_FRAME_LEN));
    }
    expected_after.push(Expected::Frame(good.clone()));
    assert_eq!(after, expected_after, "no resynchronisation");
    assert!(RequestFrame::parse(&good).is_ok());
});
