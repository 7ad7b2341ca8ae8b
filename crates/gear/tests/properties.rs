//! Property tests of the gear maths against exact `i128` oracles (seeded, reproducible).
#![allow(clippy::unwrap_used, clippy::panic, clippy::expect_used)] // Reason: test code.

use emr_gear::{Drive, GearError, GearTrain, Motor, Ratio, Stage, StepAccumulator, StepMode, gcd};
use proptest::prelude::*;
use proptest::test_runner::{Config, RngSeed};

fn config() -> Config {
    Config { cases: 512, rng_seed: RngSeed::Fixed(0x6765_6172), ..Config::default() }
}

fn gcd_i128(mut a: i128, mut b: i128) -> i128 {
    while b != 0 {
        (a, b) = (b, a % b);
    }
    a.abs()
}

fn reduce(numerator: i128, denominator: i128) -> (i128, i128) {
    let divisor = gcd_i128(numerator, denominator);
    (numerator / divisor, denominator / divisor)
}

fn floor_div(numerator: i128, denominator: i128) -> i128 {
    numerator.div_euclid(denominator)
}

fn stages() -> impl Strategy<Value = Vec<Stage>> {
    prop::collection::vec((1u16..=120, 1u16..=120).prop_map(|(a, b)| Stage::new(a, b)), 0..4)
}

fn mode() -> impl Strategy<Value = StepMode> {
    prop_oneof![Just(StepMode::Full), Just(StepMode::Half)]
}

fn drive() -> impl Strategy<Value = Drive> {
    (stages(), 1u32..=400, mode()).prop_filter_map("reduced ratio fits", |(stages, steps, mode)| {
        let motor = Motor::try_from_full_steps_per_rev(steps, mode).ok()?;
        let train = GearTrain::try_new(&stages).ok()?;
        Drive::try_new(motor, train).ok()
    })
}

/// The head angle per step of a drive in mdeg, computed from scratch in `i128`.
fn oracle_mdeg_per_step(stages: &[Stage], steps_per_rev: u32) -> (i128, i128) {
    let mut numerator = 360_000i128;
    let mut denominator = i128::from(steps_per_rev);
    for stage in stages {
        numerator *= i128::from(stage.driving_teeth);
        denominator *= i128::from(stage.driven_teeth);
    }
    reduce(numerator, denominator)
}

proptest! {
    #![proptest_config(config())]

    #[test]
    fn gcd_must_divide_both_and_be_greatest(a in any::<u32>(), b in any::<u32>()) {
        let divisor = gcd(a, b);
        prop_assert_eq!(i128::from(divisor), gcd_i128(i128::from(a), i128::from(b)));
    }

    #[test]
    fn ratio_mul_must_equal_the_i128_oracle(
        a in any::<u32>(), b in 1u32.., c in any::<u32>(), d in 1u32..,
    ) {
        let left = Ratio::try_new(a, b).unwrap();
        let right = Ratio::try_new(c, d).unwrap();
        let (numerator, denominator) = reduce(
            i128::from(a) * i128::from(c),
            i128::from(b) * i128::from(d),
        );
        let (numerator, denominator) = if numerator == 0 { (0, 1) } else { (numerator, denominator) };
        match left.try_mul(right) {
            Ok(product) => {
                prop_assert_eq!(i128::from(product.numerator()), numerator);
                prop_assert_eq!(i128::from(product.denominator()), denominator);
            }
            Err(error) => {
                prop_assert_eq!(error, GearError::Overflow);
                prop_assert!(numerator > i128::from(u32::MAX) || denominator > i128::from(u32::MAX));
            }
        }
    }

    #[test]
    fn drive_must_equal_the_product_formula(
        stages in stages(), steps in 1u32..=400, mode in mode(),
    ) {
        let motor = Motor::try_from_full_steps_per_rev(steps, mode).unwrap();
        let train = GearTrain::try_new(&stages).unwrap();
        let (numerator, denominator) = oracle_mdeg_per_step(&stages, motor.steps_per_rev());
        match Drive::try_new(motor, train) {
            Ok(drive) => {
                let ratio = drive.head_mdeg_per_step();
                prop_assert_eq!(i128::from(ratio.numerator()), numerator);
                prop_assert_eq!(i128::from(ratio.denominator()), denominator);
                // Steps per head revolution is 360° over the step angle.
                let (steps_numerator, steps_denominator) = reduce(360_000 * denominator, numerator);
                prop_assert_eq!(i128::from(drive.head_steps_per_rev().numerator()), steps_numerator);
                prop_assert_eq!(
                    i128::from(drive.head_steps_per_rev().denominator()), steps_denominator
                );
            }
            Err(error) => prop_assert_eq!(error, GearError::Overflow),
        }
    }

    #[test]
    fn conversion_must_equal_the_i128_oracle(drive in drive(), angle_mdeg in any::<i32>()) {
        let numerator = i128::from(drive.head_mdeg_per_step().numerator());
        let denominator = i128::from(drive.head_mdeg_per_step().denominator());
        let scaled = i128::from(angle_mdeg) * denominator;
        let floor = floor_div(scaled, numerator);
        let round = floor_div(2 * scaled + numerator, 2 * numerator);
        let expect = |value: i128| i32::try_from(value).map_err(|_| GearError::Overflow);
        prop_assert_eq!(drive.try_steps_from_mdeg_floor(angle_mdeg), expect(floor));
        prop_assert_eq!(drive.try_steps_from_mdeg_round(angle_mdeg), expect(round));
    }

    #[test]
    fn round_trip_must_stay_within_half_a_step(drive in drive(), angle_mdeg in -3_600_000i32..=3_600_000) {
        let Ok(steps) = drive.try_steps_from_mdeg_round(angle_mdeg) else { return Ok(()) };
        let numerator = i128::from(drive.head_mdeg_per_step().numerator());
        let denominator = i128::from(drive.head_mdeg_per_step().denominator());
        // |steps · num/den − angle| <= num / (2·den)
        let error = (i128::from(steps) * numerator - i128::from(angle_mdeg) * denominator).abs();
        prop_assert!(2 * error <= numerator);
    }

    #[test]
    fn accumulator_must_never_drift(
        drive in drive(),
        moves in prop::collection::vec(-200_000i32..=200_000, 0..200),
    ) {
        let mut head = StepAccumulator::new(drive);
        let mut steps_sum = 0i64;
        let mut angle_sum = 0i64;
        for delta in moves {
            let Ok(steps) = head.try_move_by_mdeg(delta) else {
                // Only a position outside i32 may fail.
                let angle = angle_sum + i64::from(delta);
                let total = i32::try_from(angle).ok().and_then(|a| drive.try_steps_from_mdeg_round(a).ok());
                prop_assert!(total.is_none());
                return Ok(());
            };
            steps_sum += i64::from(steps);
            angle_sum += i64::from(delta);
            let total = i32::try_from(angle_sum).unwrap();
            prop_assert_eq!(Ok(i32::try_from(steps_sum).unwrap()), drive.try_steps_from_mdeg_round(total));
            prop_assert_eq!(i64::from(head.position_steps()), steps_sum);
            let numerator = i64::from(drive.head_mdeg_per_step().numerator());
            prop_assert!(-numerator <= 2 * head.remainder() && 2 * head.remainder() < numerator);
        }
    }
}

#[test]
fn seed_example_must_be_exact() {
    let motor = Motor::try_new(25, 2, StepMode::Full).unwrap();
    assert_eq!(motor.step_angle_mdeg(), Ratio::try_new(3600, 1).unwrap());
    let train = GearTrain::try_new(&[Stage::new(10, 40), Stage::new(5, 80)]).unwrap();
    assert_eq!(train.reduction(), Ratio::try_new(64, 1).unwrap());
    let drive = Drive::try_new(motor, train).unwrap();
    assert_eq!(drive.try_head_deg_per_step().unwrap(), Ratio::try_new(9, 160).unwrap());
    assert_eq!(drive.head_mdeg_per_step(), Ratio::try_new(225, 4).unwrap());
    assert_eq!(drive.head_steps_per_rev(), Ratio::try_new(6400, 1).unwrap());
    // Every whole revolution in either direction is a whole number of steps.
    for turns in -10..=10 {
        assert_eq!(drive.try_steps_from_mdeg_round(turns * 360_000), Ok(turns * 6400));
        assert_eq!(drive.try_mdeg_from_steps_round(turns * 6400), Ok(turns * 360_000));
    }
    // Half-step mode doubles the resolution: 0.028125° per step, 12 800 per revolution.
    let drive = Drive::try_new(motor.with_mode(StepMode::Half), train).unwrap();
    assert_eq!(drive.head_mdeg_per_step(), Ratio::try_new(225, 8).unwrap());
    assert_eq!(drive.head_steps_per_rev(), Ratio::try_new(12_800, 1).unwrap());
}
