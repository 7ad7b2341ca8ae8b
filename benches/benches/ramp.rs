//! Time per step of the ramp planners on the host: `emr_ramp`'s three profiles and, in the same
//! run, the `ramp-maker` and `stepgen` crates on a comparable trapezoid (8000 steps/s², up to
//! 3000 steps/s, a 10 000-step move), plus the setup cost of `emr_ramp`'s table.
//!
//! The host numbers rank the planners; the AVR cycles come from the simulator.

// Reason: a failed set-up has nothing to measure; stopping with its message is the right end.
#![allow(clippy::unwrap_used)]

use std::hint::black_box;
use std::time::Duration;

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use emr_ramp::{Params, Planner, Profile};
use fixed::FixedU32;
use fixed::types::extra::U16;
use ramp_maker::{MotionProfile, Trapezoidal};

const MOVE_STEPS: u32 = 10_000;
const ACCEL_STEPS_PER_S2: u32 = 8000;
const TARGET_RATE_STEPS_PER_S: u32 = 3000;
const TIMER_HZ: u32 = 1_000_000;

fn params(profile: Profile) -> Params {
    Params {
        profile,
        start_stop_rate_steps_per_s: 50,
        target_rate_steps_per_s: TARGET_RATE_STEPS_PER_S,
        timer_hz: TIMER_HZ,
    }
}

fn profiles() -> [(&'static str, Profile); 3] {
    [
        ("linear", Profile::Linear { accel_steps_per_s2: ACCEL_STEPS_PER_S2 }),
        ("exponential", Profile::Exponential { tau_ms: 120 }),
        ("s-curve", Profile::SCurve { accel_steps_per_s2: ACCEL_STEPS_PER_S2 }),
    ]
}

fn per_step(c: &mut Criterion) {
    let mut group = c.benchmark_group("ramp per step");
    group.throughput(Throughput::Elements(u64::from(MOVE_STEPS)));
    for (name, profile) in profiles() {
        let planner: Planner = Planner::try_new(params(profile)).unwrap();
        group.bench_function(format!("emr-ramp {name}"), |b| {
            b.iter(|| {
                let mut planner = black_box(planner);
                planner.move_to(black_box(i32::try_from(MOVE_STEPS).unwrap()));
                let mut ticks = 0u64;
                while let Some(step) = planner.next_interval() {
                    ticks += u64::from(step.interval_ticks);
                }
                ticks
            });
        });
    }
    group.bench_function("ramp-maker trapezoidal (default Q16.16)", |b| {
        let accel = FixedU32::<U16>::from_num(ACCEL_STEPS_PER_S2);
        let max_velocity = FixedU32::<U16>::from_num(TARGET_RATE_STEPS_PER_S);
        b.iter(|| {
            let mut profile = Trapezoidal::new(black_box(accel));
            profile.enter_position_mode(black_box(max_velocity), MOVE_STEPS);
            // With its default Q16.16 numbers this profile never ends (it keeps yielding the
            // minimum delay past the last step), so time exactly the move's steps.
            let mut seconds = FixedU32::<U16>::ZERO;
            for delay in (0..MOVE_STEPS).map_while(|_| profile.next_delay()) {
                seconds = seconds.wrapping_add(delay);
            }
            seconds
        });
    });
    group.bench_function("ramp-maker trapezoidal (f32)", |b| {
        b.iter(|| {
            let mut profile = Trapezoidal::new(black_box(ACCEL_STEPS_PER_S2 as f32));
            profile.enter_position_mode(black_box(TARGET_RATE_STEPS_PER_S as f32), MOVE_STEPS);
            let mut seconds = 0.0f32;
            while let Some(delay) = profile.next_delay() {
                seconds += delay;
            }
            seconds
        });
    });
    group.bench_function("stepgen", |b| {
        b.iter(|| {
            let mut stepper = stepgen::Stepgen::new(TIMER_HZ);
            stepper.set_acceleration(black_box(ACCEL_STEPS_PER_S2) << 8).unwrap();
            stepper.set_target_speed(black_box(TARGET_RATE_STEPS_PER_S) << 8).unwrap();
            stepper.set_target_step(MOVE_STEPS).unwrap();
            // Delays in 24.8 fixed point ticks.
            stepper.map(u64::from).sum::<u64>()
        });
    });
    group.finish();
}

fn setup(c: &mut Criterion) {
    let mut group = c.benchmark_group("ramp setup");
    for (name, profile) in profiles() {
        group.bench_function(format!("emr-ramp {name}"), |b| {
            b.iter(|| Planner::<12>::try_new(black_box(params(profile))).unwrap());
        });
    }
    group.finish();
}

criterion_group! {
    name = benches;
    config = Criterion::default()
        .warm_up_time(Duration::from_millis(500))
        .measurement_time(Duration::from_secs(2))
        .sample_size(30);
    targets = per_step, setup
}
criterion_main!(benches);
