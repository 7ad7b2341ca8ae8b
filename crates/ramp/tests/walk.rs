//! The per-step walk against references that share none of its code (seeded, reproducible):
//! every interval against `c(j) = c_i − floor((c_i − c_{i+1})·(j − k_i) / (k_{i+1} − k_i))`
//! computed in `i128` from the support points, and every step's change of ramp index and
//! direction against the plan's parts worked out afresh from the rules after each command.
#![allow(clippy::unwrap_used, clippy::panic, clippy::expect_used)] // Reason: test code.

use std::collections::VecDeque;

use emr_ramp::{Direction, Params, Planner, Profile, SupportPoint};
use proptest::prelude::*;
use proptest::test_runner::{Config, RngSeed};

mod common;
use common::{Command, command, percent_rate};

/// `c(j)` from the support points, in `i128`.
fn closed_form(points: &[SupportPoint], index: u16) -> i128 {
    if points.len() == 1 {
        return i128::from(points[0].interval_ticks);
    }
    // The segment with k_i <= j < k_{i+1}; J itself ends the last one.
    let segment = points[..points.len() - 1].iter().rposition(|p| p.step <= index).unwrap();
    let (a, b) = (points[segment], points[segment + 1]);
    let drop = i128::from(a.interval_ticks) - i128::from(b.interval_ticks);
    let length = i128::from(b.step) - i128::from(a.step);
    let offset = i128::from(index) - i128::from(a.step);
    i128::from(a.interval_ticks) - (drop * offset).div_euclid(length)
}

/// What a step does to the ramp index.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Move {
    Up,
    Level,
    Down,
}

/// The steps of the plan for `remaining` steps to go at ramp index `j` under `cap`: brake d₁
/// (then reverse if the target is behind), accelerate a, cruise c, decelerate d₂, each step
/// with whether the direction turned before it.
fn parts(remaining: i64, j: u16, cap: u16) -> VecDeque<(Move, bool)> {
    let mut steps = VecDeque::new();
    let mut margin = remaining - i64::from(j);
    let mut base = i64::from(j);
    let mut turn = false;
    if j != 0 && (margin <= 0 || j > cap) {
        let brake = if margin <= 0 { i64::from(j) } else { i64::from(j - cap) };
        steps.extend((0..brake).map(|_| (Move::Down, false)));
        if margin <= 0 {
            turn = margin != 0;
            margin = -margin;
            base = 0;
        } else {
            base = i64::from(cap);
        }
    } else if margin < 0 {
        turn = true;
        margin = -margin;
    }
    let accelerate = (i64::from(cap) - base).clamp(0, i64::MAX).min(margin / 2);
    let cruise = margin - 2 * accelerate;
    let later = (0..accelerate)
        .map(|_| Move::Up)
        .chain((0..cruise).map(|_| Move::Level))
        .chain((0..base + accelerate).map(|_| Move::Down));
    for (index, step) in later.enumerate() {
        steps.push_back((step, turn && index == 0));
    }
    steps
}

fn sign(direction: Direction) -> i64 {
    match direction {
        Direction::Forward => 1,
        Direction::Backward => -1,
    }
}

fn planner() -> impl Strategy<Value = Planner> {
    let profile = prop_oneof![
        (300u32..=60_000).prop_map(|accel_steps_per_s2| Profile::Linear { accel_steps_per_s2 }),
        (5u16..=600).prop_map(|tau_ms| Profile::Exponential { tau_ms }),
        (300u32..=60_000).prop_map(|accel_steps_per_s2| Profile::SCurve { accel_steps_per_s2 }),
    ];
    let timer = prop_oneof![Just(250_000u32), Just(1_000_000)];
    (profile, timer, 0u32..=1500, 0u32..=9000).prop_filter_map(
        "valid",
        |(profile, timer_hz, start, extra)| {
            let start = timer_hz.div_ceil(u32::from(u16::MAX)) + start;
            Planner::try_new(Params {
                profile,
                start_stop_rate_steps_per_s: start,
                target_rate_steps_per_s: start + extra,
                timer_hz,
            })
            .ok()
        },
    )
}

proptest! {
    #![proptest_config(Config { cases: 256, rng_seed: RngSeed::Fixed(0x7761_6c6b), ..Config::default() })]

    #[test]
    fn walk_must_follow_the_closed_form_and_the_planned_parts(
        planner in planner(),
        script in prop::collection::vec((command(5000, 3000), 0usize..900), 1..12),
    ) {
        let mut planner = planner;
        let points: Vec<_> = planner.support_points().collect();
        let top = planner.ramp_steps();
        let mut cap = top;
        let script = script.into_iter().chain([(Command::MoveBy(0), 100_000)]);
        for (command, steps) in script {
            match command {
                Command::MoveTo(target) => planner.move_to(target),
                Command::MoveBy(distance) => planner.move_by(distance),
                Command::Stop => planner.stop(),
                Command::SpeedPercent(percent) => {
                    let rate = percent_rate(&planner, percent);
                    if planner.try_set_speed(rate).is_ok() {
                        // The highest index whose closed-form interval is long enough.
                        let limit = i128::from(planner.timer_hz().div_ceil(rate));
                        cap = (0..=top).rev().find(|&j| closed_form(&points, j) >= limit).unwrap_or(0);
                    }
                }
            }
            let remaining = (i64::from(planner.target_steps()) - i64::from(planner.position_steps()))
                * sign(planner.direction());
            let mut expected = parts(remaining, planner.ramp_index(), cap);
            // The direction of the step before (a turn at standstill happens at the command).
            let mut direction = planner.direction();
            for _ in 0..steps {
                let before = planner.ramp_index();
                let Some(step) = planner.next_interval() else {
                    prop_assert!(expected.is_empty(), "stopped with {} steps planned", expected.len());
                    break;
                };
                let after = planner.ramp_index();
                let (planned, turned) = expected.pop_front().expect("a step beyond the plan");
                let moved = match i32::from(after) - i32::from(before) {
                    1 => Move::Up,
                    0 => Move::Level,
                    -1 => Move::Down,
                    other => panic!("the ramp index moved by {other}"),
                };
                prop_assert_eq!(moved, planned);
                prop_assert_eq!(step.direction != direction, turned);
                direction = step.direction;
                // Accelerating and cruising emit c(j) before the step, decelerating after it.
                let index = if moved == Move::Down { after } else { before };
                prop_assert_eq!(i128::from(step.interval_ticks), closed_form(&points, index));
            }
        }
        prop_assert!(planner.is_idle());
    }
}
