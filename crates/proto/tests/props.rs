//! Property tests of the codec: round trips, garbage, resynchronisation.

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)] // Reason: test code; a failure is a failed test.

use emr_proto::cobs::{Decoded, Decoder};
use emr_proto::frame::write_uart_frame;
use emr_proto::testing::{error_reply, motor, request, response};
use emr_proto::{MAX_FRAME_LEN, MAX_UART_FRAME_LEN, Request, RequestFrame, ResponseFrame};
use proptest::prelude::*;

fn uart_bytes(raw: &[u8]) -> Vec<u8> {
    let mut wire = Vec::new();
    write_uart_frame(raw, |b| wire.push(b));
    wire
}

/// Feeds `bytes` and collects the frames (owned) and the number of discarded ones.
fn decode_stream(bytes: &[u8]) -> (Vec<Vec<u8>>, usize) {
    let mut decoder = Decoder::<MAX_FRAME_LEN>::new();
    let mut frames = Vec::new();
    let mut discarded = 0;
    for &b in bytes {
        match decoder.push(b) {
            Some(Decoded::Frame(frame)) => frames.push(frame.to_vec()),
            Some(Decoded::Discarded { .. }) => discarded += 1,
            None => {}
        }
    }
    (frames, discarded)
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 2000, ..ProptestConfig::default() })]

    #[test]
    fn requests_must_round_trip(owned in request(), seq in 1..=255u8) {
        let frame = RequestFrame { seq, request: owned.as_request() };
        let mut raw = [0u8; MAX_FRAME_LEN];
        let len = frame.emit(&mut raw).unwrap();
        prop_assert_eq!(len, frame.request.buffer_len() + 3);
        let wire = uart_bytes(&raw[..len]);
        prop_assert!(wire.len() <= MAX_UART_FRAME_LEN);
        let (frames, discarded) = decode_stream(&wire);
        prop_assert_eq!(discarded, 0);
        prop_assert_eq!(frames.len(), 1);
        prop_assert_eq!(RequestFrame::parse(&frames[0]), Ok(frame));
    }

    #[test]
    fn responses_must_round_trip(owned in response(), seq in 0..=255u8, m in motor()) {
        let frame = ResponseFrame { seq, op: owned.opcode(m), outcome: Ok(owned.as_response()) };
        let mut raw = [0u8; MAX_FRAME_LEN];
        let len = frame.emit(&mut raw).unwrap();
        let (frames, _) = decode_stream(&uart_bytes(&raw[..len]));
        prop_assert_eq!(frames.len(), 1);
        prop_assert_eq!(ResponseFrame::parse(&frames[0]), Ok(frame));
    }

    #[test]
    fn error_responses_must_round_trip(reply in error_reply(), seq in 0..=255u8, op in 0x20..0x7Fu8) {
        let frame = ResponseFrame { seq, op, outcome: Err(reply) };
        let mut raw = [0u8; MAX_FRAME_LEN];
        let len = frame.emit(&mut raw).unwrap();
        prop_assert_eq!(ResponseFrame::parse(&raw[..len]), Ok(frame));
    }

    #[test]
    fn request_parse_must_accept_or_refuse_any_arguments(op in any::<u8>(), args in proptest::collection::vec(any::<u8>(), 0..70)) {
        // Whatever the bytes: a request that re-emits to the same bytes, or a typed refusal.
        if let Ok(request) = Request::parse(op, &args) {
            let mut buffer = [0u8; 80];
            let len = request.emit(&mut buffer).unwrap();
            prop_assert_eq!(&buffer[..len], &[&[op][..], &args[..]].concat()[..]);
        }
    }

    #[test]
    fn valid_frame_after_garbage_must_still_decode(
        garbage in proptest::collection::vec(any::<u8>(), 0..300),
        owned in request(),
        seq in 1..=255u8,
    ) {
        let frame = RequestFrame { seq, request: owned.as_request() };
        let mut raw = [0u8; MAX_FRAME_LEN];
        let len = frame.emit(&mut raw).unwrap();
        let mut stream = garbage.clone();
        stream.extend(uart_bytes(&raw[..len]));
        let (frames, _) = decode_stream(&stream);
        let last = frames.last().expect("the valid frame is decoded");
        prop_assert_eq!(RequestFrame::parse(last), Ok(frame));
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 10_000, ..ProptestConfig::default() })]

    #[test]
    fn random_streams_must_never_panic(stream in proptest::collection::vec(any::<u8>(), 0..400)) {
        let mut decoder = Decoder::<MAX_FRAME_LEN>::new();
        for &b in &stream {
            if let Some(Decoded::Frame(frame)) = decoder.push(b) {
                prop_assert!(frame.len() <= MAX_FRAME_LEN);
                let _ = RequestFrame::parse(frame);
                let _ = ResponseFrame::parse(frame);
            }
        }
    }
}

proptest! {
    /// The axis range: the sensor's range plus the face's offset, saturating; none (0) for a
    /// sample without a return, whatever its range field holds.
    #[test]
    fn axis_range_should_add_the_offset_to_returns_only(
        angle in any::<i16>(), range in any::<u16>(), quality in any::<u8>(), offset in any::<u16>()
    ) {
        let sample = emr_proto::RangeSample { angle_cdeg: angle, range_mm: range, quality: emr_proto::Quality(quality) };
        let axis = sample.axis_range_mm(offset);
        if quality & emr_proto::Quality::OUT_OF_RANGE.0 != 0 || range == 0 {
            prop_assert_eq!(axis, 0);
        } else {
            prop_assert_eq!(u32::from(axis), (u32::from(range) + u32::from(offset)).min(65_535));
        }
    }
}

#[test]
fn a_clear_fault_report_should_be_the_default_and_all_zero_bytes() {
    assert_eq!(emr_proto::FaultReport::CLEAR, emr_proto::FaultReport::default());
    let mut bytes = [0xAAu8; emr_proto::FaultReport::LEN];
    emr_proto::FaultReport::CLEAR.emit(&mut bytes).unwrap();
    // Every counter and flag zero, and the scan end "complete" is byte 0 too.
    assert!(bytes.iter().all(|&b| b == 0), "{bytes:?}");
}
