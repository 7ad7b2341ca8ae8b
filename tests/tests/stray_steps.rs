//! No STEP edge that the module did not plan: after start-up, after a ramped move and after a
//! single step, both STEP lines stay quiet for longer than a wrap of Timer1 (65,536 ticks of
//! 4 µs, 262 ms), which is when a compare output left connected would match again.

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)] // Reason: test code; a failure is a failed test.

use emr_avrsim::{Avr, Edge, Mcu, WatchId};
use emr_proto::{MotorCommand, MotorFlags, MotorId, Request, Response, ResponseFrame};
use emr_tests::Sim;

/// Longer than two wraps of Timer1 (2 · 262 ms), shorter than the idle switch-off (1 s).
const QUIET_MS: u64 = 600;

fn motor(sim: &mut Sim, motor: MotorId, command: MotorCommand) -> emr_proto::MotorStatus {
    let frame = sim.request(Request::Motor(motor, command));
    match ResponseFrame::parse(&frame).unwrap().outcome {
        Ok(Response::Motor(status)) => status,
        other => panic!("{command:?}: {other:?}"),
    }
}

fn rising(edges: &[Edge]) -> usize {
    edges.iter().filter(|e| e.high).count()
}

/// Runs `ms` and returns the edges of both lines meanwhile.
fn edges_during(sim: &mut Sim, lines: [WatchId; 2], ms: u64) -> [Vec<Edge>; 2] {
    sim.avr.run_for_ms(ms).unwrap();
    lines.map(|line| sim.avr.take_edges(line))
}

#[test]
fn step_lines_should_make_no_edge_that_was_not_planned() {
    let (mut sim, _) = Sim::boot(Mcu::Atmega328p);
    // STEP 1 is PB1 (OC1A), STEP 2 is PB2 (OC1B) (docs/hardware.md).
    let lines = [sim.avr.watch_pin('B', 1), sim.avr.watch_pin('B', 2)];

    let [one, two] = edges_during(&mut sim, lines, QUIET_MS);
    assert!(one.is_empty() && two.is_empty(), "after start-up: {one:?} {two:?}");

    // 48 full steps (a whole number of electrical periods: the move ends at the home phase,
    // so a later switch-off needs no homing step).
    let status = motor(&mut sim, MotorId::One, MotorCommand::GoTo { position_steps: 48 });
    assert!(status.flags.contains(MotorFlags::MOVING));
    let mut during = Vec::new();
    let deadline = sim.avr.cycles() + Avr::ms_to_cycles(2000);
    while rising(&during) < 48 && sim.avr.cycles() < deadline {
        sim.avr.run_for_cycles(20_000).unwrap();
        during.extend(sim.avr.take_edges(lines[0]));
    }
    assert_eq!(rising(&during), 48, "the move's steps");
    let status = motor(&mut sim, MotorId::One, MotorCommand::Query);
    assert_eq!(status.position_steps, 48);
    assert!(!status.flags.contains(MotorFlags::MOVING));
    let last_step = during.iter().rev().find(|e| e.high).unwrap().cycle;

    let [one, two] = edges_during(&mut sim, lines, QUIET_MS);
    // The falling edge of the last pulse may come in this window; no rising edge may.
    assert_eq!(rising(&one), 0, "after the move (last step at cycle {last_step}): {one:?}");
    assert!(one.iter().all(|e| !e.high && e.cycle < last_step + 1000), "{one:?}");
    assert!(two.is_empty(), "motor 2 during and after motor 1's move: {two:?}");

    // A single step of motor 2: one pulse, then quiet.
    motor(&mut sim, MotorId::Two, MotorCommand::Step);
    let [one, two] = edges_during(&mut sim, lines, QUIET_MS);
    assert!(one.is_empty(), "motor 1 after motor 2's single step: {one:?}");
    assert_eq!(two.iter().map(|e| e.high).collect::<Vec<_>>(), [true, false], "{two:?}");
    // The pulse is 2 µs wide (32 cycles) plus the port writes.
    let width = two[1].cycle - two[0].cycle;
    assert!((32..64).contains(&width), "pulse of {width} cycles");

    // And a second move on motor 1, to check that a channel comes back from being idle.
    motor(&mut sim, MotorId::One, MotorCommand::GoTo { position_steps: 0 });
    let [one, _] = edges_during(&mut sim, lines, 500);
    assert_eq!(rising(&one), 48, "the move back: {one:?}");
    let [one, two] = edges_during(&mut sim, lines, QUIET_MS);
    assert_eq!(rising(&one) + rising(&two), 0, "after the move back: {one:?} {two:?}");
}
