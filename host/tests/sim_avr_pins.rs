//! The avr backend's wiring: a small AVR program drives the ATmega328P's STEP, DIR, ENABLE,
//! HALF and decoder pins the way `firmware/src/chip.rs` does (Timer1's compare output with a
//! forced clear in the interrupt), and the board model must see every step at its cycle.
//!
//! It also pins down what that Timer1 usage does on an idle motor: the compare output stays in
//! "set on match" mode, so 65,536 ticks (262 ms) after the last step the compare matches again
//! and raises STEP once more — a step the module never planned — and the other channel's STEP
//! rises at the first wrap after start-up.
//!
//! The program is built with `avr-gcc` (as the firmware's C runtime is); without it the test
//! says so and passes, unless `EMR_REQUIRE_FIRMWARE=1`.
#![cfg(feature = "avr")]
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)] // Reason: test code; a failure is a failed test.

use std::cell::RefCell;
use std::path::PathBuf;
use std::process::Command;
use std::rc::Rc;

use emr_host::sim::avr::AvrSim;
use emr_host::sim::clock::{CYCLES_PER_MS, CYCLES_PER_TICK};
use emr_host::sim::{BoardModel, SimConfig};

const PROGRAM: &str = r#"
#include <avr/io.h>
#include <avr/interrupt.h>
#define STEPS 40
#define INTERVAL 1000
volatile uint8_t done = 0;
/* firmware/src/chip.rs stepper_force: a forced compare in set or clear mode, then back to set. */
static void force(uint8_t high) {
    uint8_t a = TCCR1A & ~(3 << 6);
    TCCR1A = a | (high ? (3 << 6) : (2 << 6));
    TCCR1C = 1 << 7;
    TCCR1A = a | (3 << 6);
}
ISR(TIMER1_COMPA_vect) {
    done++;
    if (done < STEPS) { OCR1A += INTERVAL; } else { TIMSK1 &= ~(1 << 1); }
    force(0);
}
int main(void) {
    PORTB &= ~0x3f; DDRB |= 0x3f; PORTD &= ~0xfc; DDRD |= 0xfc;
    TCCR1A = (3 << 6) | (3 << 4);
    TCCR1B = 3;
    PORTD |= 5 << 4;                  /* 74HCT4514 address 5 on PD4-PD7 */
    PORTB |= (1 << 4) | (1 << 0);     /* ENABLE1, HALF1 */
    PORTD |= 1 << 2;                  /* DIR1: clockwise */
    OCR1A = TCNT1 + INTERVAL; TIFR1 = 1 << 1; TIMSK1 |= 1 << 1;
    sei();
    while (done < STEPS) {}
    for (volatile uint16_t i = 0; i < 2000; i++) {}
    /* chip.rs stepper single: DIR, a microsecond, a forced high, two microseconds, a forced low */
    PORTD &= ~(1 << 2);
    __builtin_avr_delay_cycles(16);
    force(1);
    __builtin_avr_delay_cycles(32);
    force(0);
    for (;;) {}
}
"#;

fn build() -> Option<PathBuf> {
    let dir = std::env::temp_dir().join(format!("emr-sim-pins-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let source = dir.join("pins.c");
    let elf = dir.join("pins.elf");
    std::fs::write(&source, PROGRAM).unwrap();
    let status = Command::new("avr-gcc")
        .args(["-mmcu=atmega328p", "-Os", "-o"])
        .arg(&elf)
        .arg(&source)
        .status();
    match status {
        Ok(status) if status.success() => Some(elf),
        Ok(status) => panic!("avr-gcc failed: {status}"),
        Err(error) => {
            let message = format!("avr-gcc is not available ({error})");
            if std::env::var_os("EMR_REQUIRE_FIRMWARE").is_some_and(|v| v == "1") {
                panic!("{message}");
            }
            eprintln!("SKIPPED: {message}");
            None
        }
    }
}

#[test]
fn steps_driver_inputs_and_the_decoder_should_reach_the_board_model() {
    let Some(elf) = build() else { return };
    let model = Rc::new(RefCell::new(BoardModel::new(&SimConfig::default().model_config())));
    let mut avr = AvrSim::load(Rc::clone(&model), &elf).unwrap();
    // Follow the steps millisecond by millisecond.
    let mut step_times = Vec::new();
    let mut seen = 0;
    while avr.now() < 200 * CYCLES_PER_MS {
        avr.run_until(avr.now() + CYCLES_PER_MS / 4).unwrap();
        let state = model.borrow().stepper(0).unwrap();
        if state.steps > seen {
            seen = state.steps;
            step_times.push(state.last_step_cycles.unwrap());
        }
    }
    let board = model.borrow();
    assert_eq!(board.decoder_address(), 5);
    let head = board.stepper(0).unwrap();
    assert!(head.enabled && head.half_step, "{head:?}");
    // Forty half-steps clockwise, one back (the single step), all followed by the rotor.
    assert_eq!(head.steps, 41);
    assert_eq!(head.field_half_steps, 39);
    assert_eq!(head.rotor_half_steps, 39.0);
    assert_eq!(head.slips, 0);
    // The planned steps 4 ms apart, give or take the compare interrupt's few cycles.
    for pair in step_times[..40].windows(2) {
        let interval = pair[1] - pair[0];
        assert!(interval.abs_diff(1000 * CYCLES_PER_TICK) < 100, "{interval} cycles");
    }
    drop(board);

    // A quarter of a second later: one more step on each line that nobody scheduled.
    avr.run_until(600 * CYCLES_PER_MS).unwrap();
    let board = model.borrow();
    let head = board.stepper(0).unwrap();
    assert_eq!(head.steps, 42, "the compare matched again after Timer1 wrapped");
    assert_eq!(head.field_half_steps, 38, "counter-clockwise, as DIR was left");
    let last = head.last_step_cycles.unwrap();
    let planned_last = step_times[39];
    assert!(
        (last - planned_last).abs_diff(65_536 * CYCLES_PER_TICK) < 200,
        "the stray step came {} ticks after the last",
        (last - planned_last) / CYCLES_PER_TICK
    );
    let second = board.stepper(1).unwrap();
    assert_eq!(second.steps, 1, "OCR1B = 0 matched at the first wrap: {second:?}");
    assert!(!second.enabled);
}
