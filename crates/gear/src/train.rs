//! Spur-gear trains of any number of stages (seed §3.2).

use crate::{GearError, Ratio};

/// One gear pair: the driving gear on one axis meshes with the driven gear on the next.
///
/// In the seed's notation (§3.2.2) this is `n_k` (driving, on axis `k`) and `n_{k+1}` (driven,
/// on axis `k+1`); the stage turns its output by `n_k / n_{k+1}` turns per input turn (§3.2.1:
/// `n_out = z_in / z_out · n_in`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct Stage {
    /// Teeth of the driving gear (the motor pinion in the first stage).
    pub driving_teeth: u16,
    /// Teeth of the driven gear.
    pub driven_teeth: u16,
}

impl Stage {
    /// A stage from its teeth counts; [`GearTrain::try_new`] checks them.
    #[must_use]
    pub const fn new(driving_teeth: u16, driven_teeth: u16) -> Self {
        Self { driving_teeth, driven_teeth }
    }
}

/// A chain of gear stages between the motor shaft and the sensor head.
///
/// Stores only the reduced overall ratio, so a train of any length is 8 bytes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct GearTrain {
    ratio: Ratio,
}

impl GearTrain {
    /// A train without gears: the head sits on the motor shaft.
    pub const DIRECT: Self = Self { ratio: Ratio::ONE };

    /// The train of `stages`, from the motor pinion to the head; an empty slice is
    /// [`GearTrain::DIRECT`].
    ///
    /// Computes `Π n_k / n_{k+1}` (seed §3.2.2), reducing by the gcd after every stage, so an
    /// overflow is reported only if the reduced ratio itself does not fit in `u32 / u32`.
    ///
    /// # Rounding
    ///
    /// Exact.
    ///
    /// # Errors
    ///
    /// - [`GearError::ZeroTeeth`] if any gear has zero teeth.
    /// - [`GearError::Overflow`] if the reduced ratio's numerator or denominator exceeds
    ///   `u32::MAX`.
    pub const fn try_new(stages: &[Stage]) -> Result<Self, GearError> {
        let mut ratio = Ratio::ONE;
        let mut index = 0;
        while index < stages.len() {
            let stage = stages[index];
            if stage.driving_teeth == 0 || stage.driven_teeth == 0 {
                return Err(GearError::ZeroTeeth);
            }
            let step = Ratio::reduced(stage.driving_teeth as u32, stage.driven_teeth as u32);
            ratio = tri!(ratio.try_mul(step));
            // `index < len <= isize::MAX`, so this cannot overflow.
            index = index.wrapping_add(1);
        }
        Ok(Self { ratio })
    }

    /// Head turns per motor turn, `Π n_k / n_{k+1}` (seed §3.2.2); `1/64` for the seed example.
    ///
    /// # Units
    ///
    /// Turns per turn (dimensionless).
    #[must_use]
    pub const fn ratio(self) -> Ratio {
        self.ratio
    }

    /// The reduction `i = ω_in / ω_out = z_out / z_in` (seed §3.2.1): motor turns per head turn,
    /// `64/1` for the seed example.
    ///
    /// # Units
    ///
    /// Turns per turn (dimensionless).
    #[must_use]
    pub const fn reduction(self) -> Ratio {
        // The ratio of a valid train is never zero (no gear has zero teeth).
        Ratio::reduced(self.ratio.denominator(), self.ratio.numerator())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn try_new_should_compute_the_seed_ratio() {
        let train = GearTrain::try_new(&[Stage::new(10, 40), Stage::new(5, 80)]).unwrap();
        assert_eq!(train.ratio(), Ratio::try_new(1, 64).unwrap());
        assert_eq!(train.reduction(), Ratio::try_new(64, 1).unwrap());
    }

    #[test]
    fn try_new_should_treat_no_stages_as_direct_drive() {
        assert_eq!(GearTrain::try_new(&[]), Ok(GearTrain::DIRECT));
    }

    #[test]
    fn try_new_should_reject_zero_teeth() {
        assert_eq!(GearTrain::try_new(&[Stage::new(10, 0)]), Err(GearError::ZeroTeeth));
        assert_eq!(
            GearTrain::try_new(&[Stage::new(10, 40), Stage::new(0, 80)]),
            Err(GearError::ZeroTeeth)
        );
    }

    #[test]
    fn try_new_should_report_overflow_of_the_reduced_ratio() {
        // Coprime primes: 65521^3 does not fit in u32.
        let stage = Stage::new(1, 65_521);
        assert_eq!(GearTrain::try_new(&[stage, stage, stage]), Err(GearError::Overflow));
    }

    #[test]
    fn try_new_should_reduce_between_stages() {
        // 60000/7 · 7/60000 · 3/3 = 1: the unreduced product 60000·7·3 / 7·60000·3 would not
        // fit in u32, the stage-by-stage reduction keeps it at 1/1.
        let train =
            GearTrain::try_new(&[Stage::new(60_000, 7), Stage::new(7, 60_000), Stage::new(3, 3)])
                .unwrap();
        assert_eq!(train, GearTrain::DIRECT);
    }
}
