//! Property tests of the ramp planner's invariants (seeded, reproducible).
#![allow(clippy::unwrap_used, clippy::panic, clippy::expect_used)] // Reason: test code.

use emr_ramp::{Direction, Params, PlanError, Planner, Profile, Step};
use proptest::prelude::*;
use proptest::test_runner::{Config, RngSeed};

fn config() -> Config {
    Config { cases: 256, rng_seed: RngSeed::Fixed(0x7261_6d70), ..Config::default() }
}

/// Timer frequencies: the firmware's 250 kHz, a 1 MHz and a 16 MHz (no prescaler) timer.
fn timer_hz() -> impl Strategy<Value = u32> {
    prop_oneof![Just(250_000u32), Just(1_000_000), Just(16_000_000)]
}

fn profile() -> impl Strategy<Value = Profile> {
    prop_oneof![
        (100u32..=200_000).prop_map(|accel_steps_per_s2| Profile::Linear { accel_steps_per_s2 }),
        (1u16..=2000).prop_map(|tau_ms| Profile::Exponential { tau_ms }),
        (100u32..=200_000).prop_map(|accel_steps_per_s2| Profile::SCurve { accel_steps_per_s2 }),
    ]
}

/// Valid parameters: `n_s` from the smallest that fits the 16-bit timer, `n_0` up to 50 000.
fn params_with(profile: impl Strategy<Value = Profile>) -> impl Strategy<Value = Params> {
    (profile, timer_hz(), 0u32..=3000, 0u32..=50_000).prop_map(
        |(profile, timer_hz, start_extra, target_extra)| {
            let start = timer_hz.div_ceil(u32::from(u16::MAX)) + start_extra;
            let target = (start + target_extra).min(timer_hz);
            Params {
                profile,
                start_stop_rate_steps_per_s: start,
                target_rate_steps_per_s: target,
                timer_hz,
            }
        },
    )
}

fn planner_with(profile: impl Strategy<Value = Profile>) -> impl Strategy<Value = Planner> {
    params_with(profile).prop_filter_map("ramp fits in u16 steps", |params| match Planner::try_new(
        params,
    ) {
        Ok(planner) => Some(planner),
        Err(PlanError::RampTooLong) => None,
        Err(error) => panic!("valid parameters rejected: {error:?} for {params:?}"),
    })
}

fn planner() -> impl Strategy<Value = Planner> {
    planner_with(profile())
}

/// A step as observed: what `next_interval` returned and the ramp index after it.
#[derive(Debug, Clone, Copy)]
struct Observed {
    step: Step,
    ramp_index_before: u16,
    ramp_index_after: u16,
}

/// Runs `planner` until it stops or `budget` steps are taken.
fn run<const P: usize>(planner: &mut Planner<P>, budget: usize) -> Vec<Observed> {
    let mut observed = Vec::new();
    while observed.len() < budget {
        let before = planner.ramp_index();
        let Some(step) = planner.next_interval() else { break };
        observed.push(Observed {
            step,
            ramp_index_before: before,
            ramp_index_after: planner.ramp_index(),
        });
    }
    observed
}

fn budget<const P: usize>(planner: &Planner<P>, distance: i64) -> usize {
    usize::try_from(distance.unsigned_abs()).unwrap() + 4 * usize::from(planner.ramp_steps()) + 16
}

fn signed(step: &Step) -> i64 {
    match step.direction {
        Direction::Forward => 1,
        Direction::Backward => -1,
    }
}

/// The invariants every run must keep, whatever the commands.
fn check_common<const P: usize>(
    planner: &Planner<P>,
    steps: &[Observed],
) -> Result<(), TestCaseError> {
    let start = planner.start_stop_interval_ticks();
    let cruise = planner.cruise_interval_ticks();
    for observed in steps {
        let interval = observed.step.interval_ticks;
        prop_assert!(
            (cruise..=start).contains(&interval),
            "interval {interval} outside {cruise}..={start}"
        );
    }
    // The direction changes only at the start-stop rate.
    for pair in steps.windows(2) {
        if pair[0].step.direction != pair[1].step.direction {
            prop_assert_eq!(pair[0].step.interval_ticks, start, "reversed above n_s");
            prop_assert_eq!(pair[1].step.interval_ticks, start, "reversed above n_s");
            prop_assert_eq!(pair[0].ramp_index_after, 0);
        }
    }
    // Accelerating never lengthens the interval, decelerating never shortens it.
    for pair in steps.windows(2) {
        let (a, b) = (pair[0], pair[1]);
        let accelerating =
            a.ramp_index_after > a.ramp_index_before && b.ramp_index_after > b.ramp_index_before;
        let decelerating =
            a.ramp_index_after < a.ramp_index_before && b.ramp_index_after < b.ramp_index_before;
        if accelerating {
            prop_assert!(b.step.interval_ticks <= a.step.interval_ticks);
        }
        if decelerating {
            prop_assert!(b.step.interval_ticks >= a.step.interval_ticks);
        }
    }
    Ok(())
}

/// A move from standstill to standstill: exact, starts and stops at `c_s`, is a valley.
fn check_move<const P: usize>(
    mut planner: Planner<P>,
    distance: i32,
) -> Result<Vec<Observed>, TestCaseError> {
    planner.move_to(distance);
    let steps = {
        let limit = budget(&planner, i64::from(distance));
        run(&mut planner, limit)
    };
    prop_assert_eq!(steps.len(), usize::try_from(distance.unsigned_abs()).unwrap());
    prop_assert!(planner.is_idle());
    prop_assert_eq!(planner.position_steps(), distance);
    prop_assert_eq!(planner.next_interval(), None);
    let direction = if distance > 0 { Direction::Forward } else { Direction::Backward };
    prop_assert!(steps.iter().all(|observed| observed.step.direction == direction));
    if let (Some(first), Some(last)) = (steps.first(), steps.last()) {
        prop_assert_eq!(first.step.interval_ticks, planner.start_stop_interval_ticks());
        prop_assert_eq!(last.step.interval_ticks, planner.start_stop_interval_ticks());
    }
    // Valley: once an interval has grown, none shrinks again.
    let intervals: Vec<u16> = steps.iter().map(|observed| observed.step.interval_ticks).collect();
    let bottom = intervals.windows(2).position(|pair| pair[1] > pair[0]).unwrap_or(intervals.len());
    prop_assert!(
        intervals[bottom.min(intervals.len())..].windows(2).all(|pair| pair[1] >= pair[0])
    );
    check_common(&planner, &steps)?;
    Ok(steps)
}

proptest! {
    #![proptest_config(config())]

    #[test]
    fn position_mode_must_take_exactly_the_distance(
        planner in planner(), distance in -20_000i32..=20_000,
    ) {
        check_move(planner, distance)?;
    }

    #[test]
    fn position_mode_must_take_exactly_the_distance_with_few_or_many_points(
        params in params_with(profile()), distance in -5_000i32..=5_000,
    ) {
        if let Ok(planner) = Planner::<2>::try_new(params) {
            check_move(planner, distance)?;
        }
        if let Ok(planner) = Planner::<32>::try_new(params) {
            check_move(planner, distance)?;
        }
    }

    #[test]
    fn position_mode_must_reach_the_cruise_rate_on_long_moves(planner in planner()) {
        let distance = i32::from(planner.ramp_steps()) * 2 + 10;
        let steps = check_move(planner, distance)?;
        let fastest = steps.iter().map(|observed| observed.step.interval_ticks).min().unwrap();
        prop_assert_eq!(fastest, planner.cruise_interval_ticks());
    }

    #[test]
    fn position_mode_must_make_symmetric_triangles_on_short_moves(
        planner in planner(), fraction in 0u32..=100,
    ) {
        // Shorter than two ramps: the move never reaches n_0, and the intervals read the same
        // forwards and backwards, give or take the middle step.
        let distance = i32::try_from(u32::from(planner.ramp_steps()) * 2 * fraction / 100).unwrap();
        let steps = check_move(planner, distance)?;
        let intervals: Vec<u16> = steps.iter().map(|observed| observed.step.interval_ticks).collect();
        let reversed: Vec<u16> = intervals.iter().rev().copied().collect();
        prop_assert_eq!(&intervals, &reversed);
        if distance > 0 && distance < i32::from(planner.ramp_steps()) * 2 {
            let peak = i32::from(steps.iter().map(|o| o.ramp_index_after).max().unwrap());
            prop_assert!(peak <= distance / 2 + 1);
        }
    }

    #[test]
    fn zero_distance_must_give_none_at_once(planner in planner()) {
        let mut planner = planner;
        prop_assert!(planner.is_idle());
        prop_assert_eq!(planner.next_interval(), None);
        planner.move_by(0);
        prop_assert_eq!(planner.next_interval(), None);
        prop_assert_eq!(planner.current_interval_ticks(), None);
    }

    #[test]
    fn retargeting_must_end_exactly_at_the_new_target(
        planner in planner(),
        first in -10_000i32..=10_000,
        after in 0usize..3_000,
        second in -10_000i32..=10_000,
        speed_percent in prop::option::of(0u32..=100),
    ) {
        let mut planner = planner;
        planner.move_to(first);
        let mut steps = run(&mut planner, after);
        planner.move_to(second);
        let mut limit = planner.start_stop_interval_ticks();
        let mut limited = false;
        if let Some(percent) = speed_percent {
            let slow = u64::from(planner.timer_hz()) / u64::from(planner.start_stop_interval_ticks()).max(1);
            let fast = u64::from(planner.timer_hz()) / u64::from(planner.cruise_interval_ticks());
            let rate = u32::try_from(slow + (fast - slow) * u64::from(percent) / 100).unwrap();
            if planner.try_set_speed(rate).is_ok() {
                limit = u16::try_from(u64::from(planner.timer_hz()).div_ceil(u64::from(rate))).unwrap();
                limited = true;
            }
        }
        let before = steps.len();
        let position = planner.position_steps();
        steps.extend({ let limit = budget(&planner, i64::from(second - position)) + 8; run(&mut planner, limit) });
        prop_assert!(planner.is_idle(), "not idle after {} steps", steps.len());
        prop_assert_eq!(planner.position_steps(), second);
        let travelled: i64 = steps.iter().map(|observed| signed(&observed.step)).sum();
        prop_assert_eq!(travelled, i64::from(second));
        prop_assert_eq!(steps.last().map(|o| o.step.interval_ticks).unwrap_or(limit.max(1)),
            if steps.is_empty() { limit.max(1) } else { planner.start_stop_interval_ticks() });
        check_common(&planner, &steps)?;
        // Once the planner has slowed to the new limit, it stays at or below it.
        if limited {
            let settled = steps[before..]
                .iter()
                .position(|observed| observed.step.interval_ticks >= limit)
                .map_or(steps.len(), |index| before + index);
            for observed in &steps[settled..] {
                prop_assert!(
                    observed.step.interval_ticks >= limit
                        || observed.ramp_index_after < observed.ramp_index_before,
                    "interval {} below the limit {limit}", observed.step.interval_ticks
                );
            }
        }
    }

    #[test]
    fn repeated_retargeting_must_never_lose_a_step(
        planner in planner(),
        commands in prop::collection::vec((-3_000i32..=3_000, 0usize..400), 1..8),
    ) {
        let mut planner = planner;
        let mut steps = Vec::new();
        let mut target = 0i32;
        for (distance, after) in commands {
            planner.move_by(distance);
            target += distance;
            steps.extend(run(&mut planner, after));
        }
        let position = planner.position_steps();
        steps.extend({ let limit = budget(&planner, i64::from(target - position)) + 8; run(&mut planner, limit) });
        prop_assert!(planner.is_idle());
        prop_assert_eq!(planner.position_steps(), target);
        let travelled: i64 = steps.iter().map(|observed| signed(&observed.step)).sum();
        prop_assert_eq!(travelled, i64::from(target));
        if let Some(last) = steps.last() {
            prop_assert_eq!(last.step.interval_ticks, planner.start_stop_interval_ticks());
        }
        check_common(&planner, &steps)?;
    }

    #[test]
    fn speed_limit_must_cap_the_rate(planner in planner(), percent in 0u32..=100, distance in 1i32..=20_000) {
        let mut planner = planner;
        let slow = planner.timer_hz().div_ceil(u32::from(planner.start_stop_interval_ticks()));
        let fast = planner.timer_hz() / u32::from(planner.cruise_interval_ticks());
        let rate = slow + (fast.saturating_sub(slow)) * percent / 100;
        prop_assume!(planner.try_set_speed(rate).is_ok());
        let limit = planner.timer_hz().div_ceil(rate);
        planner.move_to(distance);
        let steps = { let limit = budget(&planner, i64::from(distance)); run(&mut planner, limit) };
        prop_assert_eq!(planner.position_steps(), distance);
        for observed in &steps {
            prop_assert!(u32::from(observed.step.interval_ticks) >= limit);
        }
        check_common(&planner, &steps)?;
    }

    #[test]
    fn running_start_must_continue_from_the_given_rate(
        planner in planner(), percent in 0u32..=100, distance in 1i32..=20_000,
    ) {
        let mut planner = planner;
        let slow = planner.timer_hz().div_ceil(u32::from(planner.start_stop_interval_ticks()));
        let fast = planner.timer_hz() / u32::from(planner.cruise_interval_ticks());
        let rate = slow + (fast.saturating_sub(slow)) * percent / 100;
        planner.move_to(distance);
        prop_assume!(planner.try_set_running_speed(rate, Direction::Forward).is_ok());
        let limit = planner.timer_hz().div_ceil(rate);
        let steps = { let limit = budget(&planner, i64::from(distance)) + 8; run(&mut planner, limit) };
        prop_assert!(planner.is_idle());
        prop_assert_eq!(planner.position_steps(), distance);
        let first = steps.first().unwrap().step.interval_ticks;
        prop_assert!(u32::from(first) >= limit);
        check_common(&planner, &steps)?;
    }

    #[test]
    fn walk_must_equal_the_i128_interpolation(planner in planner()) {
        // Walking up the table with adds only gives exactly c_i − floor(D·o / L).
        let points: Vec<_> = planner.support_points().collect();
        let mut walker = planner;
        walker.move_to(i32::MAX);
        let top = planner.ramp_steps();
        let mut index = 0u16;
        while index < top {
            let segment = points.iter().rposition(|p| p.step <= index).unwrap();
            let (a, b) = (points[segment], points[segment + 1]);
            let drop = i128::from(a.interval_ticks) - i128::from(b.interval_ticks);
            let length = i128::from(b.step) - i128::from(a.step);
            let offset = i128::from(index) - i128::from(a.step);
            let expected = i128::from(a.interval_ticks) - (drop * offset).div_euclid(length);
            let step = walker.next_interval().unwrap();
            prop_assert_eq!(i128::from(step.interval_ticks), expected, "ramp index {}", index);
            prop_assert_eq!(i128::from(planner.interval_at(index)), expected);
            index += 1;
        }
        prop_assert_eq!(walker.next_interval().unwrap().interval_ticks, planner.cruise_interval_ticks());
    }

    #[test]
    fn s_curve_must_start_and_end_without_a_jump(
        params in params_with((100u32..=200_000).prop_map(|accel_steps_per_s2| Profile::SCurve { accel_steps_per_s2 })),
    ) {
        let Ok(s_curve) = Planner::<11>::try_new(params) else { return Ok(()) };
        let Profile::SCurve { accel_steps_per_s2 } = params.profile else { unreachable!() };
        let linear_params = Params { profile: Profile::Linear { accel_steps_per_s2 }, ..params };
        let Ok(linear) = Planner::<11>::try_new(linear_params) else { return Ok(()) };
        prop_assume!(s_curve.ramp_steps() >= 4);
        // With the same peak acceleration, the S-curve's first and last interval changes are
        // no bigger than the linear ramp's (whose acceleration is full right at its ends).
        let first_s = s_curve.interval_at(0) - s_curve.interval_at(1);
        let first_linear = linear.interval_at(0) - linear.interval_at(1);
        prop_assert!(first_s <= first_linear + 1, "first {first_s} vs {first_linear}");
        let top = s_curve.ramp_steps();
        let last_s = s_curve.interval_at(top - 1) - s_curve.interval_at(top);
        let top_linear = linear.ramp_steps();
        let last_linear = linear.interval_at(top_linear - 1) - linear.interval_at(top_linear);
        prop_assert!(last_s <= last_linear + 1, "last {last_s} vs {last_linear}");
        prop_assert_eq!(s_curve.interval_at(0), s_curve.start_stop_interval_ticks());
    }
}

#[test]
fn bad_parameters_must_be_typed_errors() {
    let good = Params {
        profile: Profile::Linear { accel_steps_per_s2: 1000 },
        start_stop_rate_steps_per_s: 100,
        target_rate_steps_per_s: 1000,
        timer_hz: 250_000,
    };
    let with = |change: fn(&mut Params)| {
        let mut params = good;
        change(&mut params);
        Planner::<11>::try_new(params).err()
    };
    assert_eq!(with(|_| {}), None);
    assert_eq!(with(|p| p.start_stop_rate_steps_per_s = 0), Some(PlanError::ZeroRate));
    assert_eq!(with(|p| p.target_rate_steps_per_s = 0), Some(PlanError::ZeroRate));
    assert_eq!(
        with(|p| p.start_stop_rate_steps_per_s = 1001),
        Some(PlanError::StartRateAboveTarget)
    );
    assert_eq!(
        with(|p| p.profile = Profile::Linear { accel_steps_per_s2: 0 }),
        Some(PlanError::ZeroAcceleration)
    );
    assert_eq!(
        with(|p| p.profile = Profile::SCurve { accel_steps_per_s2: 0 }),
        Some(PlanError::ZeroAcceleration)
    );
    assert_eq!(
        with(|p| p.profile = Profile::Exponential { tau_ms: 0 }),
        Some(PlanError::ZeroTimeConstant)
    );
    assert_eq!(with(|p| p.timer_hz = 0), Some(PlanError::ZeroTimerFrequency));
    // 250 kHz / 3 steps/s = 83 334 ticks: does not fit the 16-bit timer; 4 steps/s does.
    assert_eq!(with(|p| p.start_stop_rate_steps_per_s = 3), Some(PlanError::IntervalTooLong));
    assert_eq!(with(|p| p.start_stop_rate_steps_per_s = 4), None);
    assert_eq!(with(|p| p.target_rate_steps_per_s = 250_001), Some(PlanError::IntervalTooShort));
    assert_eq!(
        with(|p| {
            p.timer_hz = u32::MAX;
            p.start_stop_rate_steps_per_s = 70_000;
            p.target_rate_steps_per_s = 2_000_000;
        }),
        Some(PlanError::RateTooHigh)
    );
    assert_eq!(
        with(|p| p.profile = Profile::Linear { accel_steps_per_s2: 1 }),
        Some(PlanError::RampTooLong)
    );
    assert_eq!(Planner::<1>::try_new(good).err(), Some(PlanError::TooFewSupportPoints));
    assert_eq!(Planner::<0>::try_new(good).err(), Some(PlanError::TooFewSupportPoints));
    assert_eq!(Planner::<256>::try_new(good).err(), Some(PlanError::TooManySupportPoints));

    let mut planner = Planner::<11>::try_new(good).unwrap();
    assert_eq!(planner.try_set_speed(0), Err(PlanError::ZeroRate));
    assert_eq!(planner.try_set_speed(50), Err(PlanError::RateOutOfRange));
    assert_eq!(planner.try_set_speed(2000), Err(PlanError::RateOutOfRange));
    assert_eq!(planner.try_set_speed(1000), Ok(()));
    assert_eq!(
        planner.try_set_running_speed(5000, Direction::Forward),
        Err(PlanError::RateOutOfRange)
    );
}
