//! Motor plus gear train: exact head-angle/step conversions (seed §3.2.2).
//!
//! # Contract
//!
//! - The head angle per motor step is an exact [`Ratio`] of millidegrees, `num/den`, reduced.
//! - `*_floor` conversions round toward negative infinity; `*_round` conversions round to the
//!   nearest value with halves rounded **up** (toward positive infinity), the `_round` of STYLE
//!   §5 (`add half, then floor`). Half-up, unlike half-away-from-zero, commutes with whole-step
//!   shifts (`round(x + k) = round(x) + k`), which is what lets [`StepAccumulator`] carry a
//!   remainder and still agree bit for bit with the absolute conversion.
//! - Intermediates are `i64`: conversions run once per move, never per step. Any result or
//!   intermediate that does not fit is a [`GearError::Overflow`].

use crate::{GearError, GearTrain, Motor, Ratio};

/// Millidegrees in one revolution.
pub const MDEG_PER_REV: u32 = 360_000;

/// `floor(numerator / denominator)` for a positive denominator, `None` on overflow.
fn div_floor(numerator: i64, denominator: i64) -> Option<i64> {
    numerator.checked_div_euclid(denominator)
}

/// `floor(numerator / denominator + 1/2)` for a positive denominator, `None` on overflow.
fn div_round_half_up(numerator: i64, denominator: i64) -> Option<i64> {
    let twice = numerator.checked_mul(2)?.checked_add(denominator)?;
    div_floor(twice, denominator.checked_mul(2)?)
}

/// A motor and the gear train between it and the sensor head.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct Drive {
    motor: Motor,
    train: GearTrain,
    mdeg_per_step: Ratio,
    steps_per_head_rev: Ratio,
}

impl Drive {
    /// Combines a motor and a train: `α_sensor/step = Π n_k / n_{k+1} · α_motor/step`
    /// (seed §3.2.2).
    ///
    /// # Rounding
    ///
    /// Exact.
    ///
    /// # Errors
    ///
    /// [`GearError::Overflow`] if the reduced head angle per step (in millidegrees) or the
    /// reduced steps per head revolution does not fit in `u32 / u32`.
    pub const fn try_new(motor: Motor, train: GearTrain) -> Result<Self, GearError> {
        let mdeg_per_step = tri!(motor.step_angle_mdeg().try_mul(train.ratio()));
        // S / ratio: motor steps per head turn.
        let steps_per_head_rev =
            tri!(train.reduction().try_mul(Ratio::reduced(motor.steps_per_rev(), 1)));
        Ok(Self { motor, train, mdeg_per_step, steps_per_head_rev })
    }

    /// The motor.
    #[must_use]
    pub const fn motor(self) -> Motor {
        self.motor
    }

    /// The gear train.
    #[must_use]
    pub const fn train(self) -> GearTrain {
        self.train
    }

    /// Head angle per motor step; `225/4` (56.25 mdeg = 0.05625°) for the seed example.
    ///
    /// # Units
    ///
    /// Millidegrees per motor step.
    ///
    /// # Rounding
    ///
    /// Exact.
    #[must_use]
    pub const fn head_mdeg_per_step(self) -> Ratio {
        self.mdeg_per_step
    }

    /// Head angle per motor step in degrees; `9/160` (0.05625°) for the seed example.
    ///
    /// # Units
    ///
    /// Degrees per motor step.
    ///
    /// # Rounding
    ///
    /// Exact.
    ///
    /// # Errors
    ///
    /// [`GearError::Overflow`] if the reduced denominator times 1000 does not fit in `u32`.
    pub const fn try_head_deg_per_step(self) -> Result<Ratio, GearError> {
        self.mdeg_per_step.try_mul(Ratio::reduced(1, 1000))
    }

    /// Motor steps per head revolution; `6400/1` for the seed example.
    ///
    /// # Units
    ///
    /// Motor steps per head revolution.
    ///
    /// # Rounding
    ///
    /// Exact.
    #[must_use]
    pub const fn head_steps_per_rev(self) -> Ratio {
        self.steps_per_head_rev
    }

    fn mdeg_fraction(self) -> (i64, i64) {
        (i64::from(self.mdeg_per_step.numerator()), i64::from(self.mdeg_per_step.denominator()))
    }

    /// Motor steps from the zero position to the head angle `angle_mdeg`.
    ///
    /// # Units
    ///
    /// Millidegrees in, motor steps out.
    ///
    /// # Rounding
    ///
    /// Floor (toward negative infinity).
    ///
    /// # Errors
    ///
    /// [`GearError::Overflow`] if the step count does not fit in `i32`.
    pub fn try_steps_from_mdeg_floor(self, angle_mdeg: i32) -> Result<i32, GearError> {
        let (numerator, denominator) = self.mdeg_fraction();
        let steps = i64::from(angle_mdeg)
            .checked_mul(denominator)
            .and_then(|scaled| div_floor(scaled, numerator));
        steps.and_then(|steps| i32::try_from(steps).ok()).ok_or(GearError::Overflow)
    }

    /// Motor steps from the zero position to the head angle `angle_mdeg`, to the nearest step.
    ///
    /// # Units
    ///
    /// Millidegrees in, motor steps out.
    ///
    /// # Rounding
    ///
    /// To nearest, halves up (toward positive infinity): `floor(x + 1/2)`.
    ///
    /// # Errors
    ///
    /// [`GearError::Overflow`] if the step count does not fit in `i32`.
    pub fn try_steps_from_mdeg_round(self, angle_mdeg: i32) -> Result<i32, GearError> {
        let (numerator, denominator) = self.mdeg_fraction();
        let steps = i64::from(angle_mdeg)
            .checked_mul(denominator)
            .and_then(|scaled| div_round_half_up(scaled, numerator));
        steps.and_then(|steps| i32::try_from(steps).ok()).ok_or(GearError::Overflow)
    }

    /// The head angle after `steps` motor steps from the zero position.
    ///
    /// # Units
    ///
    /// Motor steps in, millidegrees out.
    ///
    /// # Rounding
    ///
    /// Floor (toward negative infinity).
    ///
    /// # Errors
    ///
    /// [`GearError::Overflow`] if the angle does not fit in `i32`.
    pub fn try_mdeg_from_steps_floor(self, steps: i32) -> Result<i32, GearError> {
        let (numerator, denominator) = self.mdeg_fraction();
        let angle = i64::from(steps)
            .checked_mul(numerator)
            .and_then(|scaled| div_floor(scaled, denominator));
        angle.and_then(|angle| i32::try_from(angle).ok()).ok_or(GearError::Overflow)
    }

    /// The head angle after `steps` motor steps from the zero position, to the nearest mdeg.
    ///
    /// # Units
    ///
    /// Motor steps in, millidegrees out.
    ///
    /// # Rounding
    ///
    /// To nearest, halves up (toward positive infinity).
    ///
    /// # Errors
    ///
    /// [`GearError::Overflow`] if the angle does not fit in `i32`.
    pub fn try_mdeg_from_steps_round(self, steps: i32) -> Result<i32, GearError> {
        let (numerator, denominator) = self.mdeg_fraction();
        let angle = i64::from(steps)
            .checked_mul(numerator)
            .and_then(|scaled| div_round_half_up(scaled, denominator));
        angle.and_then(|angle| i32::try_from(angle).ok()).ok_or(GearError::Overflow)
    }

    /// The head's angular speed when the motor steps at `step_hz`.
    ///
    /// # Units
    ///
    /// Steps per second in, millidegrees per second out.
    ///
    /// # Rounding
    ///
    /// Floor.
    ///
    /// # Errors
    ///
    /// [`GearError::Overflow`] if the result does not fit in `u32`.
    pub fn try_head_mdeg_per_s_floor(self, step_hz: u32) -> Result<u32, GearError> {
        let numerator = u64::from(self.mdeg_per_step.numerator());
        let denominator = u64::from(self.mdeg_per_step.denominator());
        let speed =
            u64::from(step_hz).checked_mul(numerator).and_then(|s| s.checked_div(denominator));
        speed.and_then(|speed| u32::try_from(speed).ok()).ok_or(GearError::Overflow)
    }

    /// The step rate that turns the head at `head_mdeg_per_s`.
    ///
    /// # Units
    ///
    /// Millidegrees per second in, steps per second out.
    ///
    /// # Rounding
    ///
    /// To nearest, halves up.
    ///
    /// # Errors
    ///
    /// [`GearError::Overflow`] if the result does not fit in `u32`.
    pub fn try_step_hz_from_head_mdeg_per_s_round(
        self,
        head_mdeg_per_s: u32,
    ) -> Result<u32, GearError> {
        let (numerator, denominator) = self.mdeg_fraction();
        let rate = i64::from(head_mdeg_per_s)
            .checked_mul(denominator)
            .and_then(|scaled| div_round_half_up(scaled, numerator));
        rate.and_then(|rate| u32::try_from(rate).ok()).ok_or(GearError::Overflow)
    }
}

/// Converts relative head moves into motor steps, carrying the sub-step remainder.
///
/// Holds the motor position in steps and the exact error between the commanded head angle and
/// that position, in units of `1 / den` millidegrees (`num/den` = [`Drive::head_mdeg_per_step`]):
///
/// `Σ delta_mdeg · den = position_steps · num + remainder`, with `−num ≤ 2·remainder < num`.
///
/// So after any sequence of moves the position equals
/// [`Drive::try_steps_from_mdeg_round`] of the summed angle: the moves never drift.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct StepAccumulator {
    drive: Drive,
    position_steps: i32,
    remainder: i64,
}

impl StepAccumulator {
    /// An accumulator at head angle 0 and motor position 0.
    #[must_use]
    pub const fn new(drive: Drive) -> Self {
        Self { drive, position_steps: 0, remainder: 0 }
    }

    /// The drive.
    #[must_use]
    pub const fn drive(&self) -> Drive {
        self.drive
    }

    /// The motor position: the rounded conversion of all the moves so far.
    ///
    /// # Units
    ///
    /// Motor steps.
    #[must_use]
    pub const fn position_steps(&self) -> i32 {
        self.position_steps
    }

    /// The commanded angle minus the angle of [`position_steps`](Self::position_steps).
    ///
    /// # Units
    ///
    /// `1 / den` millidegrees, where `den` is the denominator of
    /// [`Drive::head_mdeg_per_step`].
    #[must_use]
    pub const fn remainder(&self) -> i64 {
        self.remainder
    }

    /// Moves the commanded head angle by `delta_mdeg`; returns the motor steps to take.
    ///
    /// # Units
    ///
    /// Millidegrees in, motor steps out (signed: negative is backwards).
    ///
    /// # Rounding
    ///
    /// The new position is the absolute commanded angle rounded to the nearest step, halves up;
    /// the rounding error is carried to the next move, not lost.
    ///
    /// # Errors
    ///
    /// [`GearError::Overflow`] if the position would leave `i32`; the accumulator is then
    /// unchanged.
    pub fn try_move_by_mdeg(&mut self, delta_mdeg: i32) -> Result<i32, GearError> {
        let (numerator, denominator) = self.drive.mdeg_fraction();
        let step_and_remainder = || -> Option<(i32, i32, i64)> {
            let value =
                i64::from(delta_mdeg).checked_mul(denominator)?.checked_add(self.remainder)?;
            let steps = div_round_half_up(value, numerator)?;
            let remainder = value.checked_sub(steps.checked_mul(numerator)?)?;
            let steps = i32::try_from(steps).ok()?;
            let position = self.position_steps.checked_add(steps)?;
            Some((steps, position, remainder))
        };
        let (steps, position_steps, remainder) = step_and_remainder().ok_or(GearError::Overflow)?;
        self.position_steps = position_steps;
        self.remainder = remainder;
        Ok(steps)
    }
}

/// The seed example (§3.2.2) must come out exactly, checked when this crate compiles.
const fn seed_example_is_exact() -> bool {
    let Ok(motor) = Motor::try_new(25, 2, crate::StepMode::Full) else { return false };
    let Ok(train) = GearTrain::try_new(&[crate::Stage::new(10, 40), crate::Stage::new(5, 80)])
    else {
        return false;
    };
    let Ok(drive) = Drive::try_new(motor, train) else { return false };
    let Ok(deg) = drive.try_head_deg_per_step() else { return false };
    drive.mdeg_per_step.numerator() == 225
        && drive.mdeg_per_step.denominator() == 4
        && deg.numerator() == 9
        && deg.denominator() == 160
        && drive.steps_per_head_rev.numerator() == 6400
        && drive.steps_per_head_rev.is_integer()
        && train.reduction().numerator() == 64
}

const _: () = assert!(seed_example_is_exact());

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{Stage, StepMode};

    fn seed_drive() -> Drive {
        let motor = Motor::try_new(25, 2, StepMode::Full).unwrap();
        let train = GearTrain::try_new(&[Stage::new(10, 40), Stage::new(5, 80)]).unwrap();
        Drive::try_new(motor, train).unwrap()
    }

    #[test]
    fn drive_should_match_the_seed_example() {
        let drive = seed_drive();
        assert_eq!(drive.head_mdeg_per_step(), Ratio::try_new(225, 4).unwrap());
        assert_eq!(drive.try_head_deg_per_step(), Ok(Ratio::try_new(9, 160).unwrap()));
        assert_eq!(drive.head_steps_per_rev(), Ratio::try_new(6400, 1).unwrap());
        assert_eq!(drive.try_steps_from_mdeg_round(360_000), Ok(6400));
        assert_eq!(drive.try_mdeg_from_steps_round(6400), Ok(360_000));
        assert_eq!(drive.try_mdeg_from_steps_floor(1), Ok(56));
        assert_eq!(drive.try_mdeg_from_steps_round(1), Ok(56));
        assert_eq!(drive.try_mdeg_from_steps_round(2), Ok(113));
    }

    #[test]
    fn steps_from_mdeg_round_should_round_halves_up() {
        let drive = seed_drive();
        // Half a step is 28.125 mdeg; 28 mdeg is below half, 29 above.
        assert_eq!(drive.try_steps_from_mdeg_round(28), Ok(0));
        assert_eq!(drive.try_steps_from_mdeg_round(29), Ok(1));
        assert_eq!(drive.try_steps_from_mdeg_round(-28), Ok(0));
        assert_eq!(drive.try_steps_from_mdeg_round(-29), Ok(-1));
        // An exact half: 1.5 steps = 84.375 mdeg is not a whole mdeg, but with a 1 mdeg/step
        // drive 0.5 mdeg cannot occur either; use 2 mdeg per step: 1 mdeg is half a step.
        let motor = Motor::try_from_full_steps_per_rev(180_000, StepMode::Full).unwrap();
        let drive = Drive::try_new(motor, GearTrain::DIRECT).unwrap();
        assert_eq!(drive.head_mdeg_per_step(), Ratio::try_new(2, 1).unwrap());
        assert_eq!(drive.try_steps_from_mdeg_round(1), Ok(1));
        assert_eq!(drive.try_steps_from_mdeg_round(-1), Ok(0));
        assert_eq!(drive.try_steps_from_mdeg_round(-3), Ok(-1));
    }

    #[test]
    fn steps_from_mdeg_floor_should_round_toward_negative_infinity() {
        let drive = seed_drive();
        assert_eq!(drive.try_steps_from_mdeg_floor(56), Ok(0));
        assert_eq!(drive.try_steps_from_mdeg_floor(57), Ok(1));
        assert_eq!(drive.try_steps_from_mdeg_floor(-1), Ok(-1));
    }

    #[test]
    fn conversions_should_report_overflow() {
        let drive = seed_drive();
        // i32::MAX mdeg is 38 million steps: fits. The reverse direction overflows.
        assert!(drive.try_steps_from_mdeg_round(i32::MAX).is_ok());
        assert_eq!(drive.try_mdeg_from_steps_round(i32::MAX), Err(GearError::Overflow));
        assert_eq!(drive.try_mdeg_from_steps_floor(i32::MIN), Err(GearError::Overflow));
    }

    #[test]
    fn speeds_should_convert_both_ways() {
        let drive = seed_drive();
        // 400 steps/s · 56.25 mdeg = 22 500 mdeg/s.
        assert_eq!(drive.try_head_mdeg_per_s_floor(400), Ok(22_500));
        assert_eq!(drive.try_step_hz_from_head_mdeg_per_s_round(22_500), Ok(400));
        assert_eq!(drive.try_step_hz_from_head_mdeg_per_s_round(22_529), Ok(401));
    }

    #[test]
    fn accumulator_should_not_drift_over_a_revolution() {
        let mut head = StepAccumulator::new(seed_drive());
        let mut steps = 0;
        // 1 mdeg at a time: each is 0.0178 steps.
        for _ in 0..360_000 {
            steps += head.try_move_by_mdeg(1).unwrap();
        }
        assert_eq!(steps, 6400);
        assert_eq!(head.position_steps(), 6400);
        assert_eq!(head.remainder(), 0);
    }

    #[test]
    fn accumulator_should_leave_state_unchanged_on_overflow() {
        let mut head = StepAccumulator::new(seed_drive());
        head.try_move_by_mdeg(i32::MAX).unwrap();
        head.try_move_by_mdeg(i32::MAX).unwrap();
        let before = head;
        // 2 · i32::MAX mdeg is 76 million steps; keep adding until the i32 position overflows.
        let mut result = Ok(0);
        for _ in 0..200 {
            result = head.try_move_by_mdeg(i32::MAX);
            if result.is_err() {
                break;
            }
        }
        assert_eq!(result, Err(GearError::Overflow));
        assert_ne!(head, before);
        let stuck = head;
        assert_eq!(head.try_move_by_mdeg(i32::MAX), Err(GearError::Overflow));
        assert_eq!(head, stuck);
    }
}
