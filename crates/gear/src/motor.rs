//! Stepper motor step angle, steps per revolution and speed (seed §3.3.3).

use crate::{GearError, Ratio};

/// Whether the driver (the L297's HALF/FULL input, seed §6.5.3) makes full or half steps.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum StepMode {
    /// Full step: `S = 2p·m` steps per revolution.
    Full,
    /// Half step: `S = 4p·m` steps per revolution.
    Half,
}

/// A stepper motor as the controller sees it: steps per revolution in the chosen mode.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct Motor {
    full_steps_per_rev: u32,
    mode: StepMode,
}

impl Motor {
    /// A motor with `pole_pairs` (`p`, so `2p` poles) and `phases` (`m`) driven in `mode`.
    ///
    /// Full step gives `S = 2p·m` steps per revolution and a step angle `360°/(2p·m)`; half step
    /// gives `S = 4p·m` and `360°/(4p·m)` (seed §3.3.3). The seed's 3.6° Minebea motor (§6.2) is
    /// `p = 25, m = 2`, 100 full steps per revolution.
    ///
    /// # Errors
    ///
    /// - [`GearError::ZeroPolePairs`] or [`GearError::ZeroPhases`] for a zero count.
    /// - [`GearError::Overflow`] if `4p·m` does not fit in `u32`.
    pub const fn try_new(pole_pairs: u16, phases: u16, mode: StepMode) -> Result<Self, GearError> {
        if pole_pairs == 0 {
            return Err(GearError::ZeroPolePairs);
        }
        if phases == 0 {
            return Err(GearError::ZeroPhases);
        }
        // 2·p·m <= 2·65535² < 2^33: checked, and the half-step count 4·p·m too.
        let full_steps_per_rev = match (pole_pairs as u32).checked_mul(phases as u32) {
            Some(product) => product.checked_mul(2),
            None => None,
        };
        match full_steps_per_rev {
            Some(full_steps_per_rev) => Self::try_from_full_steps_per_rev(full_steps_per_rev, mode),
            None => Err(GearError::Overflow),
        }
    }

    /// A motor from its nameplate: `full_steps_per_rev` full steps per revolution (100 for a
    /// 3.6° motor, 200 for a 1.8° one), driven in `mode`.
    ///
    /// # Errors
    ///
    /// - [`GearError::ZeroStepsPerRev`] if `full_steps_per_rev == 0`.
    /// - [`GearError::Overflow`] if twice the count (half step) does not fit in `u32`.
    pub const fn try_from_full_steps_per_rev(
        full_steps_per_rev: u32,
        mode: StepMode,
    ) -> Result<Self, GearError> {
        if full_steps_per_rev == 0 {
            return Err(GearError::ZeroStepsPerRev);
        }
        if full_steps_per_rev.checked_mul(2).is_none() {
            return Err(GearError::Overflow);
        }
        Ok(Self { full_steps_per_rev, mode })
    }

    /// The same motor driven in another mode.
    #[must_use]
    pub const fn with_mode(self, mode: StepMode) -> Self {
        Self { full_steps_per_rev: self.full_steps_per_rev, mode }
    }

    /// The step mode.
    #[must_use]
    pub const fn mode(self) -> StepMode {
        self.mode
    }

    /// Steps per motor revolution `S` in the current mode (seed §3.3.3), never zero.
    ///
    /// # Units
    ///
    /// Steps per revolution.
    #[must_use]
    pub const fn steps_per_rev(self) -> u32 {
        match self.mode {
            StepMode::Full => self.full_steps_per_rev,
            // Checked at construction.
            StepMode::Half => self.full_steps_per_rev.wrapping_mul(2),
        }
    }

    /// The step angle `360°/S` as an exact fraction of millidegrees (3600/1 for 3.6°).
    ///
    /// # Units
    ///
    /// Millidegrees per step.
    ///
    /// # Rounding
    ///
    /// Exact.
    #[must_use]
    pub const fn step_angle_mdeg(self) -> Ratio {
        Ratio::reduced(crate::MDEG_PER_REV, self.steps_per_rev())
    }

    /// The motor speed `n = f_s / S` (seed §3.3.3) for a step rate `step_hz`.
    ///
    /// # Units
    ///
    /// Revolutions per second, from steps per second.
    ///
    /// # Rounding
    ///
    /// Exact.
    #[must_use]
    pub const fn speed_rev_per_s(self, step_hz: u32) -> Ratio {
        Ratio::reduced(step_hz, self.steps_per_rev())
    }

    /// The motor speed `60 · f_s / S` in revolutions per minute.
    ///
    /// # Units
    ///
    /// Revolutions per minute, from steps per second.
    ///
    /// # Rounding
    ///
    /// Floor.
    ///
    /// # Errors
    ///
    /// [`GearError::Overflow`] if the result does not fit in `u32`.
    pub fn try_speed_rpm_floor(self, step_hz: u32) -> Result<u32, GearError> {
        // 60 · u32::MAX < 2^38 fits u64; the divisor is never zero.
        let rpm = u64::from(step_hz).wrapping_mul(60).checked_div(u64::from(self.steps_per_rev()));
        rpm.and_then(|rpm| u32::try_from(rpm).ok()).ok_or(GearError::Overflow)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn try_new_should_follow_seed_formulas() {
        let full = Motor::try_new(25, 2, StepMode::Full).unwrap();
        assert_eq!(full.steps_per_rev(), 100);
        assert_eq!(full.step_angle_mdeg(), Ratio::try_new(3600, 1).unwrap());
        let half = full.with_mode(StepMode::Half);
        assert_eq!(half.steps_per_rev(), 200);
        assert_eq!(half.step_angle_mdeg(), Ratio::try_new(1800, 1).unwrap());
    }

    #[test]
    fn try_new_should_reject_zero_counts() {
        assert_eq!(Motor::try_new(0, 2, StepMode::Full), Err(GearError::ZeroPolePairs));
        assert_eq!(Motor::try_new(25, 0, StepMode::Half), Err(GearError::ZeroPhases));
        assert_eq!(
            Motor::try_from_full_steps_per_rev(0, StepMode::Full),
            Err(GearError::ZeroStepsPerRev)
        );
    }

    #[test]
    fn try_new_should_accept_large_counts_and_report_overflow() {
        let motor = Motor::try_new(32_767, 32_767, StepMode::Half).unwrap();
        assert_eq!(u64::from(motor.steps_per_rev()), 4 * 32_767 * 32_767);
        assert_eq!(Motor::try_new(u16::MAX, u16::MAX, StepMode::Full), Err(GearError::Overflow));
        assert_eq!(
            Motor::try_from_full_steps_per_rev(u32::MAX, StepMode::Full),
            Err(GearError::Overflow)
        );
    }

    #[test]
    fn speed_should_be_step_rate_over_steps_per_rev() {
        let motor = Motor::try_new(25, 2, StepMode::Full).unwrap();
        assert_eq!(motor.speed_rev_per_s(250), Ratio::try_new(5, 2).unwrap());
        assert_eq!(motor.try_speed_rpm_floor(250), Ok(150));
        assert_eq!(motor.try_speed_rpm_floor(1), Ok(0));
        let one_step = Motor::try_from_full_steps_per_rev(1, StepMode::Full).unwrap();
        assert_eq!(one_step.try_speed_rpm_floor(u32::MAX), Err(GearError::Overflow));
    }

    #[test]
    fn step_angle_should_be_exact_for_odd_counts() {
        let motor = Motor::try_from_full_steps_per_rev(7, StepMode::Full).unwrap();
        assert_eq!(motor.step_angle_mdeg(), Ratio::try_new(360_000, 7).unwrap());
    }
}
