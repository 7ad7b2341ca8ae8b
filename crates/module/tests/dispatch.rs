//! The command loop against the reference board: one response per request, typed errors,
//! retransmission, garbage.

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)] // Reason: test code; a failure is a failed test.

use emr_module::testing::TestBoard;
use emr_module::{Identity, Module};
use emr_proto::crc::crc16;
use emr_proto::testing::request;
use emr_proto::{
    ErrorCode, ErrorReply, Mcu, ModuleState, Request, RequestFrame, ResetCause, Response,
    ResponseFrame, StatusFlags,
};
use proptest::prelude::*;

fn started() -> (Module, TestBoard) {
    let mut board = TestBoard::new();
    let mut module =
        Module::new(Identity { mcu: Mcu::HostSimulation, firmware_version: [1, 2, 3] });
    module.start(&mut board, ResetCause::POWER_ON);
    assert_eq!(board.take_frames().len(), 1, "the ready event");
    (module, board)
}

fn exchange(module: &mut Module, board: &mut TestBoard) -> Vec<Vec<u8>> {
    module.poll(board);
    board.take_frames()
}

/// Frames a raw request with a correct CRC.
fn with_crc(body: &[u8]) -> Vec<u8> {
    let mut raw = body.to_vec();
    raw.extend(crc16(body).to_le_bytes());
    raw
}

#[test]
fn start_should_announce_readiness_with_the_status() {
    let mut board = TestBoard::new();
    board.now_ms = 1000;
    let mut module = Module::new(Identity { mcu: Mcu::Atmega328p, firmware_version: [0, 1, 0] });
    assert_eq!(module.state(), ModuleState::Starting);
    module.start(&mut board, ResetCause::WATCHDOG);
    let frames = board.take_frames();
    let event = ResponseFrame::parse(&frames[0]).unwrap();
    assert_eq!((event.seq, event.op), (0, b'!'));
    let Ok(Response::Status(status)) = event.outcome else { panic!("status payload") };
    assert_eq!(status.state, ModuleState::Ready);
    assert_eq!(status.reset_cause, ResetCause::WATCHDOG);
    assert!(status.flags.contains(StatusFlags::EEPROM_PRESENT));
    assert_eq!(status.uptime_ms, 0);
    assert_eq!(status.mcu, Mcu::Atmega328p);
    assert_eq!(status.firmware_version, [0, 1, 0]);
    // The module writes the status in place: byte for byte what `Status::emit` makes of it.
    let mut expected = [0u8; emr_proto::Status::LEN];
    status.emit(&mut expected).unwrap();
    let raw = &frames[0];
    assert_eq!(&raw[3..3 + emr_proto::Status::LEN], &expected[..]);
}

#[test]
fn start_should_report_a_missing_eeprom() {
    let mut board = TestBoard::new();
    board.bus = emr_module::testing::MemoryBus::empty();
    let mut module = Module::new(Identity { mcu: Mcu::Atmega328p, firmware_version: [0, 1, 0] });
    module.start(&mut board, ResetCause::POWER_ON);
    let frames = board.take_frames();
    let Ok(Response::Status(status)) = ResponseFrame::parse(&frames[0]).unwrap().outcome else {
        panic!()
    };
    assert!(!status.flags.contains(StatusFlags::EEPROM_PRESENT));
}

#[test]
fn status_should_echo_the_sequence_number_and_count_uptime() {
    let (mut module, mut board) = started();
    board.now_ms = 2500;
    board.send_request(RequestFrame { seq: 77, request: Request::Status });
    let frames = exchange(&mut module, &mut board);
    assert_eq!(frames.len(), 1);
    let response = ResponseFrame::parse(&frames[0]).unwrap();
    assert_eq!((response.seq, response.op), (77, b's'));
    let Ok(Response::Status(status)) = response.outcome else { panic!() };
    assert_eq!(status.uptime_ms, 2500);
    assert_eq!(status.firmware_version, [1, 2, 3]);
}

#[test]
fn bad_crc_should_be_answered_with_the_received_seq_and_op() {
    let (mut module, mut board) = started();
    let mut raw = with_crc(&[5, b's']);
    raw[2] ^= 0xFF;
    board.send_raw(&raw);
    let frames = exchange(&mut module, &mut board);
    let response = ResponseFrame::parse(&frames[0]).unwrap();
    assert_eq!((response.seq, response.op), (5, b's'));
    assert_eq!(response.outcome, Err(ErrorReply::new(ErrorCode::BadCrc, 0)));
}

#[test]
fn oversized_frame_should_be_answered_frame_too_long() {
    let (mut module, mut board) = started();
    let mut body = vec![9, b'w'];
    body.extend([0x55; 100]);
    board.send_raw(&with_crc(&body));
    let frames = exchange(&mut module, &mut board);
    let response = ResponseFrame::parse(&frames[0]).unwrap();
    assert_eq!((response.seq, response.op), (9, b'w'));
    assert_eq!(response.outcome.map_err(|e| e.code), Err(ErrorCode::FrameTooLong));
}

#[test]
fn unknown_opcode_and_bad_sensor_should_get_their_codes() {
    let (mut module, mut board) = started();
    board.send_raw(&with_crc(&[1, b'Q']));
    board.send_raw(&with_crc(&[2, b'a', b'Q']));
    board.send_raw(&with_crc(&[3, b'b', b'0']));
    let frames = exchange(&mut module, &mut board);
    let outcomes: Vec<_> =
        frames.iter().map(|f| ResponseFrame::parse(f).unwrap().outcome).collect();
    assert_eq!(
        outcomes,
        [
            Err(ErrorReply::new(ErrorCode::UnknownOpcode, b'Q')),
            Err(ErrorReply::bad_argument(0)),
            Err(ErrorReply::bad_argument(0)),
        ]
    );
}

#[test]
fn retransmitted_request_should_not_execute_twice() {
    let (mut module, mut board) = started();
    board.send_request(RequestFrame { seq: 4, request: Request::Reset });
    board.send_request(RequestFrame { seq: 4, request: Request::Reset });
    let _ = exchange(&mut module, &mut board);
    // The first `z` restarts; the board's `restart` returns, so the second is a retransmission
    // the module answers from its buffer.
    assert_eq!(board.restarts, 1);
}

#[test]
fn same_seq_with_other_content_should_execute() {
    let (mut module, mut board) = started();
    board.send_request(RequestFrame { seq: 4, request: Request::Status });
    board.send_request(RequestFrame { seq: 4, request: Request::Faults });
    let frames = exchange(&mut module, &mut board);
    let ops: Vec<_> = frames.iter().map(|f| ResponseFrame::parse(f).unwrap().op).collect();
    assert_eq!(ops, [b's', b'f']);
}

#[test]
fn faults_should_count_what_went_wrong() {
    let (mut module, mut board) = started();
    board.send_raw(&[1, 2, 3, 4, 5]); // a CRC error
    board.send_raw(&[1]); // too short to answer
    board.link.rx.extend([0x07, 0x01, 0x00]); // broken COBS block
    board.link.overruns = 3;
    board.send_request(RequestFrame { seq: 9, request: Request::Faults });
    let frames = exchange(&mut module, &mut board);
    let last = ResponseFrame::parse(frames.last().unwrap()).unwrap();
    let Ok(Response::Faults(report)) = last.outcome else { panic!() };
    assert_eq!(report.crc_errors, 1);
    assert_eq!(report.malformed, 2);
    assert_eq!(report.rx_overruns, 3);
    assert_eq!(report.frames_ok, 1);
    assert_eq!(report.last_error[0], ErrorCode::BadCrc.to_byte());
}

#[test]
fn not_built_requests_should_be_not_implemented() {
    let (mut module, mut board) = started();
    board.send_request(RequestFrame {
        seq: 1,
        request: Request::Option(emr_proto::OptionCommand::Save),
    });
    let frames = exchange(&mut module, &mut board);
    let response = ResponseFrame::parse(&frames[0]).unwrap();
    assert_eq!(response.outcome, Err(ErrorReply::new(ErrorCode::NotImplemented, 0)));
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 500, ..ProptestConfig::default() })]

    #[test]
    fn every_request_must_get_exactly_one_response(owned in request(), seq in 1..=255u8) {
        let (mut module, mut board) = started();
        let frame = RequestFrame { seq, request: owned.as_request() };
        board.send_request(frame);
        let frames = exchange(&mut module, &mut board);
        prop_assert_eq!(frames.len(), 1);
        let response = ResponseFrame::parse(&frames[0]).unwrap();
        prop_assert_eq!(response.seq, seq);
        prop_assert_eq!(response.op, frame.request.opcode());
    }

    #[test]
    fn garbage_must_not_stop_the_next_request(garbage in proptest::collection::vec(any::<u8>(), 0..200)) {
        let (mut module, mut board) = started();
        board.link.rx.extend(garbage);
        board.send_request(RequestFrame { seq: 200, request: Request::Status });
        let frames = exchange(&mut module, &mut board);
        let last = ResponseFrame::parse(frames.last().unwrap()).unwrap();
        prop_assert_eq!(last.seq, 200);
        prop_assert!(matches!(last.outcome, Ok(Response::Status(_))));
    }
}

#[test]
fn options_should_read_set_check_and_refuse_saving() {
    use emr_proto::request::{OptionCommand, option_key};
    let (mut module, mut board) = started();
    let mut seq = 0u8;
    let mut option = |command| {
        seq += 1;
        board.send_request(RequestFrame { seq, request: Request::Option(command) });
        let frames = exchange(&mut module, &mut board);
        match ResponseFrame::parse(&frames[0]).unwrap().outcome {
            Ok(Response::OptionValue { key, value }) => Ok((key, value)),
            Ok(other) => panic!("{other:?}"),
            Err(reply) => Err(reply),
        }
    };
    assert_eq!(option(OptionCommand::Get { key: option_key::I2C_ADDRESS }), Ok((1, 0x2A)));
    assert_eq!(option(OptionCommand::Get { key: option_key::MOTOR_IDLE_OFF_MS }), Ok((3, 1000)));
    // The slave address is fixed in this version: setting it is refused, and it stays.
    assert_eq!(
        option(OptionCommand::Set { key: option_key::I2C_ADDRESS, value: 0x31 }),
        Err(ErrorReply::new(ErrorCode::NotImplemented, 0))
    );
    assert_eq!(option(OptionCommand::Get { key: option_key::I2C_ADDRESS }), Ok((1, 0x2A)));
    assert_eq!(
        option(OptionCommand::Set { key: option_key::MOTOR_IDLE_OFF_MS, value: 250 }),
        Ok((3, 250))
    );
    assert_eq!(option(OptionCommand::Get { key: option_key::MOTOR_IDLE_OFF_MS }), Ok((3, 250)));
    assert_eq!(
        option(OptionCommand::Set { key: option_key::DRIVE_POLL_MS, value: 0 }),
        Err(ErrorReply::bad_argument(1))
    );
    assert_eq!(option(OptionCommand::Get { key: 9 }), Err(ErrorReply::bad_argument(0)));
    assert_eq!(option(OptionCommand::Save), Err(ErrorReply::new(ErrorCode::NotImplemented, 0)));
}
