//! Bad bytes on the UART (`docs/reliability.md`): garbage, truncated, oversized and bad-CRC
//! frames, also while a scan runs and while it stores its map. Each is counted in `f`, the next
//! valid request is answered correctly and at once, and the scan completes with all its
//! samples. On the host build of the module and on the firmware in simavr (whose EEPROM's
//! write cycle is three polls: on the chip, up to 5 ms, a frame longer than the receive ring
//! may still be cut during a page write, protocol §1.4).

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)] // Reason: test code; a failure is a failed test.

use emr_host::sim::SimConfig;
use emr_proto::cobs::{Decoded, Decoder, FrameError};
use emr_proto::crc::crc16;
use emr_proto::{
    ErrorCode, MAX_FRAME_LEN, ModuleState, Request, RequestFrame, Response, ResponseFrame,
};
use emr_tests::{BoardSim, backend_name, backends, fault_test_eeprom, short_scan, status_in};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn with_crc(body: &[u8]) -> Vec<u8> {
    let mut raw = body.to_vec();
    raw.extend(crc16(body).to_le_bytes());
    raw
}

fn boot(backend: &emr_host::sim::Backend) -> BoardSim {
    let (eeprom, _, _) = fault_test_eeprom();
    let config = SimConfig {
        backend: backend.clone(),
        eeprom: Some(eeprom),
        seed: 8,
        ..SimConfig::default()
    };
    BoardSim::new(config).0
}

/// The counters a byte stream moves, by the protocol's rules (§1.2, §2.2): the host's decoder
/// and parser, the same code as the module's.
#[derive(Debug, Default, PartialEq, Eq)]
struct Expected {
    ok: u16,
    crc: u16,
    malformed: u16,
    too_long: u16,
}

fn classify(stream: &[u8]) -> Expected {
    let mut expected = Expected::default();
    let mut decoder = Decoder::<MAX_FRAME_LEN>::new();
    for &byte in stream {
        match decoder.push(byte) {
            Some(Decoded::Frame(raw)) => match RequestFrame::parse(raw) {
                Ok(_) => expected.ok += 1,
                Err(_) if raw.len() < 2 => expected.malformed += 1,
                Err(refusal) => match refusal.reply.code {
                    ErrorCode::BadCrc => expected.crc += 1,
                    ErrorCode::Malformed => expected.malformed += 1,
                    _ => expected.ok += 1,
                },
            },
            Some(Decoded::Discarded { error: FrameError::TooLong, .. }) => expected.too_long += 1,
            Some(Decoded::Discarded { error: FrameError::Malformed, .. }) => {
                expected.malformed += 1;
            }
            Some(Decoded::Discarded { error, .. }) => {
                panic!("the COBS decoder discarded a frame as {error:?}")
            }
            None => {}
        }
    }
    expected
}

/// One of each bad frame, as UART bytes, with the error code its answer must carry (`None`:
/// too short to answer).
fn bad_frames(rng: &mut ChaCha8Rng, seq: u8) -> Vec<(Vec<u8>, Option<ErrorCode>)> {
    let framed = |raw: &[u8]| {
        let mut wire = Vec::new();
        emr_proto::frame::write_uart_frame(raw, |b| wire.push(b));
        wire
    };
    let mut bad_crc = with_crc(&[seq, b's']);
    bad_crc[2] ^= 1 << rng.random_range(0..8);
    let mut oversized = vec![seq, b'w', 0x00, 0x61];
    oversized.extend((0..rng.random_range(80..200)).map(|_| rng.random_range(1..=255u8)));
    let oversized = framed(&with_crc(&oversized));
    // A frame cut short: its COBS block ends at a delimiter.
    let whole = framed(&with_crc(&[seq, b'a', b'1']));
    let truncated = [&whole[..whole.len() - 3], &[0x00]].concat();
    let short = framed(&with_crc(&[seq, b'c'])[..3]);
    vec![
        (framed(&bad_crc), Some(ErrorCode::BadCrc)),
        (oversized, Some(ErrorCode::FrameTooLong)),
        (truncated, Some(ErrorCode::Malformed)),
        (short, Some(ErrorCode::Malformed)),
        (vec![0x00, 0x07, 0x00], None),
    ]
}

/// The longest a bad frame's answer may take while a scan runs, its map's storing included:
/// the frame's own time on the wire (up to 18 ms for the longest) and a part of the module's
/// work at most (a reading's burst, a chunk's page write: under 8 ms). The module stores the
/// map a part at a time between its loop's turns (docs/scanning.md); when it stored it in one
/// go, a request waited for the whole map (0.22 s for [`short_scan`]'s 11 samples on the
/// ATmega328P).
const ANSWER_MS: u64 = 60;

#[test]
fn bad_frames_during_a_scan_should_be_counted_and_lose_nothing() {
    for backend in backends() {
        // The scan's timeline shifted against the bytes' (the module's holds and the rounds).
        for shift_ms in [0, 7, 13, 22, 30] {
            bad_frames_during_a_scan(&backend, shift_ms);
        }
    }
}

fn bad_frames_during_a_scan(backend: &emr_host::sim::Backend, shift_ms: u64) {
    let name = &format!("{}, shifted {shift_ms} ms", backend_name(backend));
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let mut board = boot(backend);
    board.run_ms(shift_ms);
    board.outcome(Request::SetScanConfig(short_scan())).unwrap();
    // A first scan, undisturbed, says how long the scan measures.
    board.outcome(Request::Scan).unwrap();
    // Requests answered so far: the configuration, two starts, the statuses.
    let mut good = 5u16;
    while board.status().state == ModuleState::Scanning {
        good += 1;
        board.run_ms(100);
    }
    let measuring_ms = u64::from(board.status().scan_ms);
    board.outcome(Request::Scan).unwrap();
    let started_ms = board.now_ms();
    let mut sent = Vec::new();
    let mut rounds = 0;
    let mut storing_rounds = 0;
    loop {
        good += 1;
        if board.status().state != ModuleState::Scanning {
            break;
        }
        // Rounds after the scan's measuring time (it counts from after the head's move to
        // its start) fall into the map's storing.
        storing_rounds += u32::from(board.now_ms() - started_ms > measuring_ms);
        for (bytes, answer) in bad_frames(&mut rng, 0x70 + rounds) {
            sent.extend_from_slice(&bytes);
            board.send_bytes(&bytes);
            if let Some(code) = answer {
                // At once, while the map is stored too.
                let frame = board.response_to(0x70 + rounds, ANSWER_MS);
                let outcome = ResponseFrame::parse(&frame).unwrap().outcome;
                assert_eq!(outcome.map_err(|e| e.code).err(), Some(code), "{name}");
            }
            // The next valid request is answered, correctly.
            let status = board.status();
            good += 1;
            assert_eq!(status.protocol_version, emr_proto::PROTOCOL_VERSION, "{name}");
        }
        rounds += 1;
        board.run_ms(40);
    }
    assert!(rounds >= 5, "{name}: only {rounds} rounds during the scan");
    assert!(storing_rounds >= 3, "{name}: {storing_rounds} rounds while the map was stored");
    let status = board.status();
    good += 1;
    assert_eq!(status.scan_points, short_scan().points(), "{name}: {status:?}");
    let ranges = match board.outcome(Request::Ranges { first: 0 }).unwrap().response() {
        Response::Ranges(chunk) => chunk.samples().map(|s| s.angle_cdeg).collect::<Vec<_>>(),
        other => panic!("{other:?}"),
    };
    good += 1;
    let angles: Vec<i16> = (0..11).map(|i| -1800 + 360 * i).collect();
    assert_eq!(ranges, angles, "{name}: every sample, in order");
    let report = board.faults();
    let expected = classify(&sent);
    assert_eq!(report.rx_overruns, 0, "{name}");
    assert_eq!(
        (report.crc_errors, report.malformed, report.too_long),
        (expected.crc, expected.malformed, expected.too_long),
        "{name}: {report:?}"
    );
    assert_eq!(expected.crc, u16::from(rounds), "{name}");
    // The requests sent, `f` itself included; the bad frames are not among them.
    assert_eq!(report.frames_ok, good + 1, "{name}: {report:?}");
}

#[test]
fn random_garbage_should_be_counted_as_the_protocol_says() {
    for backend in backends() {
        let name = backend_name(&backend);
        let mut rng = ChaCha8Rng::seed_from_u64(12);
        let mut board = boot(&backend);
        let mut sent = Vec::new();
        for _ in 0..40 {
            // Paced below the 48-byte receive ring, zeros frequent enough to make frames.
            let chunk: Vec<u8> = (0..rng.random_range(1..40))
                .map(|_| if rng.random_bool(0.1) { 0 } else { rng.random() })
                .collect();
            sent.extend_from_slice(&chunk);
            board.send_bytes(&chunk);
            board.run_ms(6);
        }
        // Whatever the garbage left half-done, a valid request's leading delimiter ends it.
        let status = board.status();
        assert_eq!(status.state, ModuleState::Ready, "{name}");
        let report = board.faults();
        sent.push(0x00); // the status request's leading delimiter
        let expected = classify(&sent);
        assert_eq!(report.rx_overruns, 0, "{name}");
        assert_eq!(
            (report.crc_errors, report.malformed, report.too_long),
            (expected.crc, expected.malformed, expected.too_long),
            "{name}: {report:?}"
        );
        assert!(expected.crc + expected.malformed + expected.too_long > 20, "{expected:?}");
    }
}

#[test]
fn a_flood_during_a_scan_should_not_stop_it() {
    for backend in backends() {
        let name = backend_name(&backend);
        let mut rng = ChaCha8Rng::seed_from_u64(13);
        let mut board = boot(&backend);
        board.outcome(Request::SetScanConfig(short_scan())).unwrap();
        board.outcome(Request::Scan).unwrap();
        board.run_ms(300);
        let flood: Vec<u8> = (0..2000).map(|_| rng.random()).collect();
        board.send_bytes(&flood);
        board.run_ms(300);
        let status = board.await_scan_end(20_000);
        assert_eq!(status.scan_points, short_scan().points(), "{name}: {status:?}");
        let report = board.faults();
        let counted = report.crc_errors + report.malformed + report.too_long + report.rx_overruns;
        assert!(counted > 0, "{name}: {report:?}");
        assert_eq!(status_in(&board.outcome(Request::Status).unwrap().0).state, ModuleState::Ready);
    }
}
