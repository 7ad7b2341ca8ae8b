//! Reduced fractions of unsigned integers.

use crate::GearError;

/// Greatest common divisor (Euclid); `gcd(0, 0) == 0`, `gcd(a, 0) == a`.
///
/// # Rounding
///
/// Exact.
#[must_use]
pub const fn gcd(mut a: u32, mut b: u32) -> u32 {
    // `checked_rem` is `None` only for `b == 0`, which ends the loop.
    while let Some(remainder) = a.checked_rem(b) {
        a = b;
        b = remainder;
    }
    a
}

const _: () = assert!(gcd(12, 18) == 6);
const _: () = assert!(gcd(18, 12) == 6);
const _: () = assert!(gcd(7, 0) == 7);
const _: () = assert!(gcd(0, 0) == 0);

/// Divides by a divisor the caller knows to be non-zero (a gcd of a non-zero number).
const fn div_by_factor(value: u32, factor: u32) -> u32 {
    match value.checked_div(factor) {
        Some(quotient) => quotient,
        None => value,
    }
}

/// A non-negative fraction `numerator / denominator`, always reduced, denominator never zero.
///
/// Two equal values have equal fields, so `==` compares values. Zero is `0/1`.
///
/// # Units
///
/// Whatever the function returning it names: [`Drive::head_mdeg_per_step`] is millidegrees,
/// [`GearTrain::ratio`] is head turns per motor turn.
///
/// [`Drive::head_mdeg_per_step`]: crate::Drive::head_mdeg_per_step
/// [`GearTrain::ratio`]: crate::GearTrain::ratio
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct Ratio {
    numerator: u32,
    denominator: u32,
}

impl Ratio {
    /// One, `1/1`.
    pub const ONE: Self = Self { numerator: 1, denominator: 1 };

    /// Reduces `numerator / denominator` by their gcd.
    ///
    /// # Rounding
    ///
    /// Exact.
    ///
    /// # Errors
    ///
    /// [`GearError::ZeroDenominator`] if `denominator == 0`.
    pub const fn try_new(numerator: u32, denominator: u32) -> Result<Self, GearError> {
        if denominator == 0 {
            return Err(GearError::ZeroDenominator);
        }
        Ok(Self::reduced(numerator, denominator))
    }

    /// Reduces a fraction whose denominator the caller has checked to be non-zero.
    pub(crate) const fn reduced(numerator: u32, denominator: u32) -> Self {
        let divisor = gcd(numerator, denominator);
        // `divisor >= 1` because `denominator != 0`.
        Self {
            numerator: div_by_factor(numerator, divisor),
            denominator: div_by_factor(denominator, divisor),
        }
    }

    /// The numerator of the reduced fraction.
    #[must_use]
    pub const fn numerator(self) -> u32 {
        self.numerator
    }

    /// The denominator of the reduced fraction, never zero.
    #[must_use]
    pub const fn denominator(self) -> u32 {
        self.denominator
    }

    /// `true` if the fraction is a whole number.
    #[must_use]
    pub const fn is_integer(self) -> bool {
        self.denominator == 1
    }

    /// The product `self · other`, reduced.
    ///
    /// Cross-reduces before multiplying (`a/b · c/d = (a/g₁ · c/g₂) / (b/g₂ · d/g₁)` with
    /// `g₁ = gcd(a, d)`, `g₂ = gcd(c, b)`), so an overflow is reported only when the reduced
    /// result itself does not fit in `u32`.
    ///
    /// # Rounding
    ///
    /// Exact.
    ///
    /// # Errors
    ///
    /// [`GearError::Overflow`] if the reduced numerator or denominator exceeds `u32::MAX`.
    pub const fn try_mul(self, other: Self) -> Result<Self, GearError> {
        let first = gcd(self.numerator, other.denominator);
        let second = gcd(other.numerator, self.denominator);
        let numerator = div_by_factor(self.numerator, first)
            .checked_mul(div_by_factor(other.numerator, second));
        let denominator = div_by_factor(self.denominator, second)
            .checked_mul(div_by_factor(other.denominator, first));
        match (numerator, denominator) {
            // The factors are coprime pairwise after the cross-reduction, so this is reduced
            // already; `reduced` also maps `0/d` to `0/1`.
            (Some(numerator), Some(denominator)) => Ok(Self::reduced(numerator, denominator)),
            _ => Err(GearError::Overflow),
        }
    }

    /// The reciprocal `denominator / numerator`.
    ///
    /// # Rounding
    ///
    /// Exact.
    ///
    /// # Errors
    ///
    /// [`GearError::ZeroDenominator`] if `self` is zero.
    pub const fn try_recip(self) -> Result<Self, GearError> {
        Self::try_new(self.denominator, self.numerator)
    }

    /// `self · factor` for a whole factor, reduced.
    ///
    /// # Rounding
    ///
    /// Exact.
    ///
    /// # Errors
    ///
    /// [`GearError::Overflow`] if the reduced numerator exceeds `u32::MAX`.
    pub const fn try_scale(self, factor: u32) -> Result<Self, GearError> {
        self.try_mul(Self { numerator: factor, denominator: 1 })
    }

    /// The largest whole number not above the fraction.
    ///
    /// # Rounding
    ///
    /// Toward zero (the same as floor for a non-negative fraction).
    #[must_use]
    pub const fn to_integer_floor(self) -> u32 {
        div_by_factor(self.numerator, self.denominator)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn try_new_should_reduce_by_gcd() {
        let ratio = Ratio::try_new(18_000, 320_000).unwrap();
        assert_eq!((ratio.numerator(), ratio.denominator()), (9, 160));
    }

    #[test]
    fn try_new_should_reject_zero_denominator() {
        assert_eq!(Ratio::try_new(1, 0), Err(GearError::ZeroDenominator));
    }

    #[test]
    fn zero_should_be_zero_over_one() {
        assert_eq!(Ratio::try_new(0, 17).unwrap(), Ratio::try_new(0, 1).unwrap());
    }

    #[test]
    fn try_mul_should_cross_reduce_before_overflowing() {
        // (2^31 / 3) · (3 / 2^31) = 1 although 2^31 · 3 overflows u32.
        let a = Ratio::try_new(1 << 31, 3).unwrap();
        let b = Ratio::try_new(3, 1 << 31).unwrap();
        assert_eq!(a.try_mul(b), Ok(Ratio::ONE));
    }

    #[test]
    fn try_mul_should_report_overflow() {
        let big = Ratio::try_new(u32::MAX, 1).unwrap();
        assert_eq!(big.try_mul(big), Err(GearError::Overflow));
    }

    #[test]
    fn try_recip_should_reject_zero() {
        assert_eq!(Ratio::try_new(0, 5).unwrap().try_recip(), Err(GearError::ZeroDenominator));
    }

    #[test]
    fn to_integer_floor_should_truncate() {
        assert_eq!(Ratio::try_new(225, 4).unwrap().to_integer_floor(), 56);
    }
}
