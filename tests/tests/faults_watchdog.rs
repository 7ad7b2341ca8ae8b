//! A firmware that hangs is restarted by its watchdog (`docs/reliability.md`): the real firmware
//! in simavr is made to spin for ever with its interrupts on, or sent into its panic handler,
//! and must come back within about a second with a ready event whose status names the watchdog
//! as the reset cause, and answer requests again.

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)] // Reason: test code; a failure is a failed test.

use emr_avrsim::faults::Hang;
use emr_avrsim::{Avr, Mcu};
use emr_proto::{ModuleState, Request, ResetCause, Response, ResponseFrame, StatusFlags};
use emr_tests::{Sim, firmware_present, symbol_address, test_firmware};

/// The watchdog's period as the firmware sets it (WDP = 0b110: 128 Ki cycles of the 128 kHz
/// watchdog oscillator).
const WATCHDOG_MS: u64 = 1024;

fn status_of(frame: &[u8]) -> emr_proto::Status {
    match ResponseFrame::parse(frame).unwrap().outcome {
        Ok(Response::Status(status)) => status,
        other => panic!("not a status: {other:?}"),
    }
}

/// Hangs the booted firmware with `hang`, checks that nothing answers meanwhile, and that the
/// watchdog restarts it at its period.
fn watchdog_should_restart(hang: impl FnOnce(&Avr) -> Hang) {
    let mcu = Mcu::Atmega328p;
    let (mut sim, ready) =
        Sim::start(mcu, vec![Box::new(emr_avrsim::devices::Eeprom24c256::new(0x50))], |_| {});
    assert_eq!(status_of(&ready).reset_cause, ResetCause::POWER_ON);
    sim.avr.run_for_ms(30).unwrap();
    let hang = hang(&sim.avr);
    sim.avr.hang(hang).unwrap();
    // A request now reaches the receive interrupt but no answer comes.
    sim.send(Request::Status);
    let mut waited_ms = 0;
    let ready = loop {
        match sim.next_frame(1) {
            Ok(frame) => {
                assert_eq!(&frame[..2], &[0x00, 0xA1], "only a ready event may come: {frame:?}");
                break frame;
            }
            Err(emr_avrsim::SimError::Timeout { .. }) => waited_ms += 1,
            Err(error) => panic!("{error}"),
        }
        assert!(waited_ms < 2 * WATCHDOG_MS, "no restart within {waited_ms} ms");
    };
    // The last feed was at most one main-loop turn before the hang.
    assert!(
        waited_ms + 5 >= WATCHDOG_MS * 9 / 10,
        "the restart came after {waited_ms} ms, before the watchdog's period"
    );
    let status = status_of(&ready);
    assert_eq!(status.reset_cause, ResetCause::WATCHDOG, "{status:?}");
    assert_eq!(status.state, ModuleState::Ready);
    assert!(status.uptime_ms < 100, "the ready event comes right after the start: {status:?}");
    assert!(status.flags.contains(StatusFlags::EEPROM_PRESENT));
    // It answers again, and its status says why it restarted.
    let frame = sim.request(Request::Status);
    let later = status_of(&frame);
    assert_eq!(later.reset_cause, ResetCause::WATCHDOG);
    assert_eq!(later.state, ModuleState::Ready);
    eprintln!("restarted by the watchdog {waited_ms} ms after the hang");
}

#[test]
fn endless_loop_with_interrupts_on_should_be_ended_by_the_watchdog() {
    if !firmware_present(Mcu::Atmega328p) {
        return;
    }
    watchdog_should_restart(|_| Hang::Spin);
}

#[test]
fn panic_should_be_ended_by_the_watchdog() {
    if !firmware_present(Mcu::Atmega328p) {
        return;
    }
    let elf = test_firmware(Mcu::Atmega328p);
    let handler = symbol_address(&elf, "rust_begin_unwind").expect("the panic handler is linked");
    watchdog_should_restart(|_| Hang::JumpTo(handler));
}
