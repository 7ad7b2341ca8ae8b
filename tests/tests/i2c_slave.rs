//! The real firmware as I²C slave of the robot (protocol §5), in simavr: the test is the bus
//! master (`emr_avrsim::master`), writes request frames without COBS and reads the answers,
//! while the module keeps using the same bus as master of its own EEPROM.

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)] // Reason: test code; a failure is a failed test.

use emr_avrsim::master::WriteOutcome;
use emr_avrsim::{Avr, Mcu};
use emr_eeprom::image::NetKind;
use emr_host::adc::AdcKind;
use emr_host::image::{BankAssignment, build_eeprom};
use emr_host::sensor::SensorModel;
use emr_host::trainer::{TrainOptions, train};
use emr_host::training::TrainingSet;
use emr_proto::crc::crc16;
use emr_proto::frame::{I2C_FILL, I2C_NOT_READY};
use emr_proto::{
    ErrorCode, MAX_FRAME_LEN, Quality, Request, RequestFrame, Response, ResponseFrame, SensorId,
};
use emr_tests::{Sim, millivolts_for_code};

/// The module's default address (protocol §3.11, option 1).
const MODULE: u8 = 0x2A;
/// What the robot reads each time (the host's I²C transport does the same): the length byte
/// and the longest frame.
const READ_LEN: usize = 1 + MAX_FRAME_LEN;

fn raw_request(seq: u8, request: Request<'_>) -> Vec<u8> {
    let mut raw = [0u8; MAX_FRAME_LEN];
    let len = RequestFrame { seq, request }.emit(&mut raw).unwrap();
    raw[..len].to_vec()
}

/// One read: the answer's frame, or `None` while it is not ready (checking the fill).
fn read_answer(avr: &mut Avr) -> Option<Vec<u8>> {
    let bytes = avr.i2c_read(MODULE, READ_LEN).unwrap().expect("the module acknowledges a read");
    assert_eq!(bytes.len(), READ_LEN);
    let len = usize::from(bytes[0]);
    assert!(bytes[1 + len..].iter().all(|&b| b == I2C_FILL), "0xFF past the end: {bytes:?}");
    (bytes[0] != I2C_NOT_READY).then(|| bytes[1..=len].to_vec())
}

/// Polls with reads, one per simulated millisecond, until the answer is there (at most `max_ms`).
/// Returns it and the number of "not ready" reads before it.
fn poll_answer(avr: &mut Avr, max_ms: u64) -> (Vec<u8>, usize) {
    for not_ready in 0..max_ms as usize {
        if let Some(frame) = read_answer(avr) {
            return (frame, not_ready);
        }
        avr.run_for_ms(1).unwrap();
    }
    panic!("no answer within {max_ms} ms");
}

fn exchange(avr: &mut Avr, raw: &[u8]) -> Vec<u8> {
    assert_eq!(avr.i2c_write(MODULE, raw).unwrap(), WriteOutcome::Acknowledged);
    poll_answer(avr, 2000).0
}

/// A status frame with its uptime (payload bytes 8 … 11) and CRC blanked.
fn blank_uptime(frame: &[u8]) -> Vec<u8> {
    let mut frame = frame.to_vec();
    frame[3 + 8..3 + 12].fill(0);
    let crc_at = frame.len() - 2;
    frame[crc_at..].fill(0);
    frame
}

#[test]
fn status_over_i2c_should_be_the_uart_answer() {
    let (mut sim, _) = Sim::boot(Mcu::Atmega328p);
    // Before any write: "not ready".
    assert_eq!(read_answer(&mut sim.avr), None);

    let uart = sim.request(Request::Status);
    let i2c = exchange(&mut sim.avr, &raw_request(1, Request::Status));
    let response = ResponseFrame::parse(&i2c).expect("a valid response frame");
    assert_eq!((response.seq, response.op), (1, b's'));
    assert!(matches!(response.outcome, Ok(Response::Status(_))), "{response:?}");
    assert_eq!(blank_uptime(&i2c), blank_uptime(&uart), "the same bytes but the uptime");

    // The answer stays readable until the next write, as often as the master asks.
    assert_eq!(read_answer(&mut sim.avr), Some(i2c.clone()));
    // A retransmission (same seq and CRC) gets the same bytes again, uptime included.
    assert_eq!(exchange(&mut sim.avr, &raw_request(1, Request::Status)), i2c);
    assert_eq!(sim.avr.i2c_violations(), 0);
}

#[test]
fn bad_frames_over_i2c_should_get_their_error_codes() {
    let (mut sim, _) = Sim::boot(Mcu::Atmega328p);
    let mut raw = raw_request(9, Request::Status);
    let crc_at = raw.len() - 1;
    raw[crc_at] ^= 0x40;
    let frame = exchange(&mut sim.avr, &raw);
    let response = ResponseFrame::parse(&frame).unwrap();
    assert_eq!((response.seq, response.op), (9, b's'), "seq and op echoed");
    assert_eq!(response.outcome.unwrap_err().code, ErrorCode::BadCrc);

    // A write past the frame limit: FrameTooLong, echoing its first two bytes.
    let mut long = vec![10, b'w', 0, 0];
    long.resize(MAX_FRAME_LEN + 5, 0x55);
    let frame = exchange(&mut sim.avr, &long);
    let response = ResponseFrame::parse(&frame).unwrap();
    assert_eq!((response.seq, response.op), (10, b'w'));
    assert_eq!(response.outcome.unwrap_err().code, ErrorCode::FrameTooLong);

    // An unknown opcode with a good CRC.
    let mut body = vec![11, b'Q'];
    body.extend(crc16(&body).to_le_bytes());
    let frame = exchange(&mut sim.avr, &body);
    let response = ResponseFrame::parse(&frame).unwrap();
    assert_eq!(response.outcome.unwrap_err().code, ErrorCode::UnknownOpcode);

    // The UART still works.
    let uart = sim.request(Request::Status);
    assert!(ResponseFrame::parse(&uart).unwrap().outcome.is_ok());
}

#[test]
fn reads_before_the_answer_should_get_not_ready() {
    let (mut sim, _) = Sim::boot(Mcu::Atmega328p);
    sim.avr.set_analog_mv(0, millivolts_for_code(400));
    // A reading waits for the sensor's warm-up (53 ms): plenty of reads find no answer yet.
    assert_eq!(
        sim.avr.i2c_write(MODULE, &raw_request(3, Request::Adc(SensorId::HEAD))).unwrap(),
        WriteOutcome::Acknowledged
    );
    // A second write while the first request runs is refused (its master tries later).
    assert_ne!(
        sim.avr.i2c_write(MODULE, &raw_request(4, Request::Status)).unwrap(),
        WriteOutcome::Acknowledged
    );
    // Each read of 70 bytes takes 6.3 ms at 100 kHz: a handful of them fall into the warm-up.
    let (frame, not_ready) = poll_answer(&mut sim.avr, 500);
    assert!(not_ready >= 5, "{not_ready} reads found no answer");
    let response = ResponseFrame::parse(&frame).unwrap();
    assert_eq!(response.seq, 3, "the answer to the first request");
    let Ok(Response::Adc { raw }) = response.outcome else { panic!("{response:?}") };
    assert_eq!(raw, 400);
    assert_eq!(sim.avr.i2c_violations(), 0);
}

/// The firmware booted with a network for `model` on input 1; the network and the EEPROM.
fn booted_with_network(model: SensorModel) -> (Sim, emr_host::trainer::TrainedNetwork, Vec<u8>) {
    let set = TrainingSet::new(&model, AdcKind::Avr10Bit5V);
    let network =
        train(NetKind::Scalar, &set, model.spec().id, &TrainOptions::default()).unwrap().network;
    let image = network.image().unwrap();
    let eeprom = build_eeprom(&[BankAssignment { image, inputs: vec![1] }], None).unwrap();
    let (sim, _) = Sim::boot_with_eeprom(Mcu::Atmega328p, eeprom.clone());
    (sim, network, eeprom)
}

#[test]
fn own_eeprom_traffic_should_work_while_the_robot_polls() {
    let (mut sim, network, eeprom) = booted_with_network(SensorModel::Gp2y0a02yk0f);

    // An EEPROM read over I²C: the module is master of its EEPROM while the robot polls it.
    let frame =
        exchange(&mut sim.avr, &raw_request(5, Request::EepromRead { address: 0x0100, len: 48 }));
    let response = ResponseFrame::parse(&frame).unwrap();
    let Ok(Response::EepromData(bytes)) = response.outcome else { panic!("{response:?}") };
    assert_eq!(bytes, &eeprom[0x0100..0x0100 + 48]);

    // A distance: the module loads the converter from the EEPROM (several hundred bytes)
    // while the robot polls every millisecond, then converts as the host does.
    let code = 300;
    sim.avr.set_analog_mv(0, millivolts_for_code(code));
    let before = sim.avr.i2c_collisions();
    assert_eq!(
        sim.avr.i2c_write(MODULE, &raw_request(6, Request::Distance(SensorId::HEAD))).unwrap(),
        WriteOutcome::Acknowledged
    );
    let (frame, polls) = poll_answer(&mut sim.avr, 2000);
    let response = ResponseFrame::parse(&frame).unwrap();
    let Ok(Response::Distance(distance)) = response.outcome else { panic!("{response:?}") };
    assert_eq!(distance.raw, code);
    assert!(!distance.quality.contains(Quality::NO_IMAGE), "{distance:?}");
    let expected = match network.forward(code) {
        emr_mlp::Output::InRange { distance_mm } => distance_mm,
        emr_mlp::Output::OutOfRange => 0,
    };
    assert_eq!(distance.distance_mm, expected);
    assert!(polls > 10, "the robot polled during the module's own traffic ({polls} reads)");
    assert_eq!(sim.avr.i2c_violations(), 0, "the module never started while addressed");
    eprintln!("arbitration lost by the module: {}", sim.avr.i2c_collisions() - before);

    // Over the UART meanwhile nothing changed.
    let uart = sim.request(Request::Distance(SensorId::HEAD));
    let Ok(Response::Distance(again)) = ResponseFrame::parse(&uart).unwrap().outcome else {
        panic!()
    };
    assert_eq!(again.distance_mm, expected);
}

#[test]
fn module_should_yield_the_bus_to_the_robot_and_retry() {
    let (mut sim, network, eeprom) = booted_with_network(SensorModel::Gp2y0a21yk0f);
    let code = 500;
    sim.avr.set_analog_mv(0, millivolts_for_code(code));
    assert_eq!(
        sim.avr.i2c_write(MODULE, &raw_request(8, Request::Distance(SensorId::HEAD))).unwrap(),
        WriteOutcome::Acknowledged
    );
    // The module reads its converter from the EEPROM after the sensor's warm-up: the robot
    // starts a read at the very moment of one of the module's STARTs, several times, and wins
    // each time (the module sees its own address, answers "not ready" and tries again).
    let mut raced = 0;
    for _ in 0..5 {
        let before = sim.avr.i2c_collisions();
        let Ok(Some(bytes)) = sim.avr.i2c_read_racing(MODULE, READ_LEN, Avr::ms_to_cycles(200))
        else {
            break;
        };
        assert_eq!(sim.avr.i2c_collisions(), before + 1);
        if bytes[0] != I2C_NOT_READY {
            break;
        }
        assert!(bytes[1..].iter().all(|&b| b == I2C_FILL), "{bytes:?}");
        raced += 1;
    }
    assert!(raced >= 3, "the robot won {raced} races");
    let (frame, _) = poll_answer(&mut sim.avr, 2000);
    let response = ResponseFrame::parse(&frame).unwrap();
    let Ok(Response::Distance(distance)) = response.outcome else { panic!("{response:?}") };
    let expected = match network.forward(code) {
        emr_mlp::Output::InRange { distance_mm } => distance_mm,
        emr_mlp::Output::OutOfRange => 0,
    };
    assert_eq!((distance.raw, distance.distance_mm), (code, expected));
    assert!(!distance.quality.contains(Quality::NO_IMAGE));
    assert_eq!(sim.avr.i2c_violations(), 0);
    // The EEPROM was not disturbed by the lost STARTs.
    let frame =
        exchange(&mut sim.avr, &raw_request(9, Request::EepromRead { address: 0x0200, len: 32 }));
    let Ok(Response::EepromData(bytes)) = ResponseFrame::parse(&frame).unwrap().outcome else {
        panic!()
    };
    assert_eq!(bytes, &eeprom[0x0200..0x0220]);
}
