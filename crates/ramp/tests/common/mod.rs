//! What the property tests of the walk share: the commands a script sends the planner.
#![allow(dead_code)] // Reason: each test file uses the part it needs.

use emr_ramp::Planner;
use proptest::prelude::*;

/// A command of a test script.
#[derive(Debug, Clone)]
pub enum Command {
    MoveTo(i32),
    MoveBy(i32),
    Stop,
    /// A speed limit this far (0–100 %) from the start-stop rate to the cruise rate.
    SpeedPercent(u32),
}

/// Commands with targets within `±move_to` and distances within `±move_by`.
pub fn command(move_to: i32, move_by: i32) -> impl Strategy<Value = Command> {
    prop_oneof![
        (-move_to..=move_to).prop_map(Command::MoveTo),
        (-move_by..=move_by).prop_map(Command::MoveBy),
        Just(Command::Stop),
        (0u32..=100).prop_map(Command::SpeedPercent),
    ]
}

/// The rate of [`Command::SpeedPercent`] for `planner`, steps/s.
pub fn percent_rate(planner: &Planner, percent: u32) -> u32 {
    let slow = planner.timer_hz().div_ceil(u32::from(planner.start_stop_interval_ticks()));
    let fast = planner.timer_hz() / u32::from(planner.cruise_interval_ticks());
    slow + fast.saturating_sub(slow) * percent / 100
}
