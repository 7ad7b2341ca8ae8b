//! The one error type of this crate.

use core::fmt;

/// Why a gear-train, motor or conversion could not be computed.
///
/// Every variant is a noun naming what was wrong; none of them is a panic in disguise.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum GearError {
    /// A gear stage has a gear with zero teeth.
    ZeroTeeth,
    /// A motor was described with zero pole pairs.
    ZeroPolePairs,
    /// A motor was described with zero phases.
    ZeroPhases,
    /// A motor was described with zero steps per revolution.
    ZeroStepsPerRev,
    /// A [`Ratio`](crate::Ratio) was given a zero denominator.
    ZeroDenominator,
    /// An intermediate product or the result does not fit its integer type.
    Overflow,
}

impl fmt::Display for GearError {
    fn fmt(&self, formatter: &mut fmt::Formatter<'_>) -> fmt::Result {
        formatter.write_str(match self {
            Self::ZeroTeeth => "a gear has zero teeth",
            Self::ZeroPolePairs => "the motor has zero pole pairs",
            Self::ZeroPhases => "the motor has zero phases",
            Self::ZeroStepsPerRev => "the motor has zero steps per revolution",
            Self::ZeroDenominator => "a ratio has a zero denominator",
            Self::Overflow => "an intermediate result overflows its integer type",
        })
    }
}

impl core::error::Error for GearError {}

#[cfg(test)]
mod tests {
    use super::GearError;

    #[test]
    fn display_should_name_the_problem() {
        assert_eq!(GearError::ZeroTeeth.to_string(), "a gear has zero teeth");
        assert_eq!(
            GearError::Overflow.to_string(),
            "an intermediate result overflows its integer type"
        );
    }
}
