//! The planner against a step-by-step reference model of its rules (seeded, reproducible).
//!
//! The planner turns its rules into a plan once per command; the model applies them afresh
//! before every step, the slow and obvious way. Both must give the same steps, bit for bit.
#![allow(clippy::unwrap_used, clippy::panic, clippy::expect_used)] // Reason: test code.

use emr_ramp::{Direction, Params, Planner, Profile, Step};
use proptest::prelude::*;
use proptest::test_runner::{Config, RngSeed};

mod common;
use common::{Command, command, percent_rate};

/// The rules of the module docs, applied per step, with intervals from `Planner::interval_at`.
struct Model {
    position: i64,
    target: i64,
    level: u16,
    cap: u16,
    direction: Direction,
}

impl Model {
    fn sign(&self) -> i64 {
        match self.direction {
            Direction::Forward => 1,
            Direction::Backward => -1,
        }
    }

    fn next(&mut self, table: &Planner) -> Option<Step> {
        let mut margin = (self.target - self.position) * self.sign() - i64::from(self.level);
        if self.level == 0 && margin <= 0 {
            if margin == 0 {
                return None;
            }
            self.direction = self.direction.reversed();
            margin = -margin;
        }
        let interval = if self.level != 0 && (margin <= 0 || self.level > self.cap) {
            self.level -= 1;
            table.interval_at(self.level)
        } else {
            let interval = table.interval_at(self.level);
            if margin >= 2 && self.level < self.cap {
                self.level += 1;
            }
            interval
        };
        self.position += self.sign();
        Some(Step { interval_ticks: interval, direction: self.direction })
    }
}

fn planner() -> impl Strategy<Value = Planner> {
    let profile = prop_oneof![
        (500u32..=50_000).prop_map(|accel_steps_per_s2| Profile::Linear { accel_steps_per_s2 }),
        (10u16..=500).prop_map(|tau_ms| Profile::Exponential { tau_ms }),
        (500u32..=50_000).prop_map(|accel_steps_per_s2| Profile::SCurve { accel_steps_per_s2 }),
    ];
    (profile, 4u32..=1000, 0u32..=8000).prop_filter_map("valid", |(profile, start, extra)| {
        Planner::try_new(Params {
            profile,
            start_stop_rate_steps_per_s: start,
            target_rate_steps_per_s: start + extra,
            timer_hz: 250_000,
        })
        .ok()
    })
}

proptest! {
    #![proptest_config(Config { cases: 256, rng_seed: RngSeed::Fixed(0x6d6f_6465), ..Config::default() })]

    #[test]
    fn planner_must_match_the_step_by_step_model(
        planner in planner(),
        script in prop::collection::vec((command(4000, 2000), 0usize..600), 1..10),
    ) {
        let mut planner = planner;
        let mut model = Model {
            position: 0,
            target: 0,
            level: 0,
            cap: planner.ramp_steps(),
            direction: Direction::Forward,
        };
        let script = script.into_iter().chain([(Command::MoveBy(0), 100_000)]);
        for (command, steps) in script {
            match command {
                Command::MoveTo(target) => {
                    planner.move_to(target);
                    model.target = i64::from(target);
                }
                Command::MoveBy(distance) => {
                    planner.move_by(distance);
                    model.target += i64::from(distance);
                }
                Command::Stop => {
                    planner.stop();
                    model.target = model.position + model.sign() * i64::from(model.level);
                }
                Command::SpeedPercent(percent) => {
                    let rate = percent_rate(&planner, percent);
                    if planner.try_set_speed(rate).is_ok() {
                        // The model's limit: the highest index whose interval is long enough.
                        let limit = planner.timer_hz().div_ceil(rate);
                        model.cap = (0..=planner.ramp_steps())
                            .rev()
                            .find(|&j| u32::from(planner.interval_at(j)) >= limit)
                            .unwrap_or(0);
                    }
                }
            }
            prop_assert_eq!(i64::from(planner.target_steps()), model.target);
            for _ in 0..steps {
                let expected = model.next(&planner);
                let got = planner.next_interval();
                prop_assert_eq!(got, expected);
                prop_assert_eq!(planner.ramp_index(), model.level);
                prop_assert_eq!(i64::from(planner.position_steps()), model.position);
                if got.is_none() {
                    break;
                }
            }
        }
        prop_assert!(planner.is_idle());
    }
}
