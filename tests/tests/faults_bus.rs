//! I²C bus faults (`docs/reliability.md`): a part that does not acknowledge, and a part that
//! holds the bus (SCL or SDA low, so that no transfer completes). The module must answer every
//! request within a bounded time with a typed `HardwareFault` — never wait for ever, never be
//! restarted by its watchdog — and work again once the bus is free. On the host build of the
//! module and on the firmware in simavr.

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)] // Reason: test code; a failure is a failed test.

use emr_host::sim::SimConfig;
use emr_proto::{
    ErrorCode, ErrorReply, FaultFlags, FaultSource, Request, ResetCause, SensorId, SlotState,
    StatusFlags,
};
use emr_tests::{BoardSim, backend_name, backends, fault_test_eeprom, is_ready_event, short_scan};

const REAR: u8 = 9;
/// A reading waits for the sensor's warm-up (53 ms) before it touches the bus; a held bus may
/// cost the TWI driver's waits on top.
const BOUND_MS: u64 = 100;

fn fault(source: FaultSource) -> ErrorReply {
    ErrorReply::new(ErrorCode::HardwareFault, source as u8)
}

fn board(backend: &emr_host::sim::Backend) -> BoardSim {
    let (eeprom, _, _) = fault_test_eeprom();
    let config = SimConfig {
        backend: backend.clone(),
        eeprom: Some(eeprom),
        seed: 5,
        ..SimConfig::default()
    };
    BoardSim::new(config).0
}

/// Sends `request`; its outcome and how long the answer took, simulated ms.
fn timed(
    board: &mut BoardSim,
    request: Request<'_>,
) -> (Result<emr_tests::OwnedResponse, ErrorReply>, u64) {
    let start = board.now_ms();
    let outcome = board.outcome(request);
    (outcome, board.now_ms() - start)
}

#[test]
fn converter_that_does_not_acknowledge_should_be_a_typed_fault() {
    for backend in backends() {
        let name = backend_name(&backend);
        let mut board = board(&backend);
        let rear = SensorId::new(REAR).unwrap();
        board.distance(rear).unwrap_or_else(|e| panic!("{name}: {e:?}"));
        board.sim.model_mut().set_nack(0x48, true);
        let (outcome, ms) = timed(&mut board, Request::Distance(rear));
        assert_eq!(outcome.map(|_| ()), Err(fault(FaultSource::Converter)), "{name}");
        assert!(ms < BOUND_MS, "{name}: {ms} ms");
        board.sim.model_mut().set_nack(0x48, false);
        board.distance(rear).unwrap_or_else(|e| panic!("{name}: {e:?}"));
    }
}

#[test]
fn held_bus_should_give_bus_faults_in_bounded_time_and_recover() {
    for backend in backends() {
        let name = backend_name(&backend);
        let mut board = board(&backend);
        let rear = SensorId::new(REAR).unwrap();
        let before = board.distance(rear).unwrap_or_else(|e| panic!("{name}: {e:?}"));
        board.sim.model_mut().set_bus_held(true);
        let (outcome, ms) = timed(&mut board, Request::Distance(rear));
        assert_eq!(outcome.map(|_| ()), Err(fault(FaultSource::I2cBus)), "{name}: b 9");
        assert!(ms < BOUND_MS, "{name}: b 9 took {ms} ms");
        eprintln!("{name}: b 9 on a held bus answered in {ms} ms");
        let (outcome, ms) = timed(&mut board, Request::EepromRead { address: 0x40, len: 16 });
        assert_eq!(outcome.map(|_| ()), Err(fault(FaultSource::I2cBus)), "{name}: x");
        assert!(ms < BOUND_MS, "{name}: x took {ms} ms");
        // The MCU's own ADC still answers.
        let (outcome, _) = timed(&mut board, Request::Adc(SensorId::HEAD));
        assert!(outcome.is_ok(), "{name}: a 1 {outcome:?}");
        let report = board.faults();
        assert!(report.flags.contains(FaultFlags::I2C_BUS), "{name}: {report:?}");
        // Released: everything works again, and nothing restarted meanwhile.
        board.sim.model_mut().set_bus_held(false);
        let after = board.distance(rear).unwrap_or_else(|e| panic!("{name}: {e:?}"));
        assert_eq!(after.quality, before.quality, "{name}");
        assert!(board.outcome(Request::EepromRead { address: 0x40, len: 16 }).is_ok(), "{name}");
        let status = board.status();
        assert_eq!(status.reset_cause, ResetCause::POWER_ON, "{name}: no watchdog reset");
        assert_eq!(board.faults().flags, FaultFlags(0), "{name}");
    }
}

#[test]
fn held_bus_during_a_scan_should_end_it_without_data_and_a_start_should_still_finish() {
    for backend in backends() {
        let name = backend_name(&backend);
        let mut board = board(&backend);
        board.outcome(Request::SetScanConfig(short_scan())).unwrap();
        board.outcome(Request::Scan).unwrap();
        board.run_ms(500);
        board.sim.model_mut().set_bus_held(true);
        let status = board.await_scan_end(20_000);
        assert!(!status.flags.contains(StatusFlags::SCAN_AVAILABLE), "{name}: {status:?}");
        let report = board.faults();
        assert!(report.flags.contains(FaultFlags::EEPROM), "{name}: {report:?}");
        // A restart with the bus held: the module comes up, without its EEPROM.
        let seq = board.send(Request::Reset);
        let _ = board.response_to(seq, 100);
        let start = board.now_ms();
        let ready = board.await_ready(500);
        assert!(
            board.now_ms() - start < 200,
            "{name}: the start took {} ms",
            board.now_ms() - start
        );
        assert!(!ready.flags.contains(StatusFlags::EEPROM_PRESENT), "{name}: {ready:?}");
        assert_eq!(ready.slots.get(0), SlotState::Unreadable, "{name}");
        // Released and restarted: the images are back, a scan completes.
        board.sim.model_mut().set_bus_held(false);
        let seq = board.send(Request::Reset);
        let _ = board.response_to(seq, 100);
        let ready = board.await_ready(500);
        assert!(ready.slots.get(0).is_valid(), "{name}: {ready:?}");
        board.outcome(Request::SetScanConfig(short_scan())).unwrap();
        board.outcome(Request::Scan).unwrap();
        let status = board.await_scan_end(20_000);
        assert_eq!(status.scan_points, short_scan().points(), "{name}: {status:?}");
        // No unexpected restart: the last ready event was the requested one.
        while let Some(frame) = board.next_frame(10) {
            assert!(!is_ready_event(&frame), "{name}: an unexpected restart");
        }
    }
}
