//! Diagnosis of a sensor input from a few raw readings (seed §5.1.2: the test program finds
//! broken cables and dead sensors).

use serde::Serialize;

/// What a sensor input looks like.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Diagnosis {
    /// The module has no converter for the input (an unwired ADC channel, an absent PCF8591).
    Absent,
    /// The output sits near 0 V: a broken cable, a dead or unpowered sensor.
    StuckLow,
    /// The output sits at the supply rail: a short or a broken ground.
    StuckHigh,
    /// The readings scatter more than a Sharp sensor's noise allows.
    Noisy,
    /// A plausible output, but no distance in the rated range (nothing in front, or too near).
    OutOfRange,
    /// A plausible, steady reading in range.
    Ok,
}

impl Diagnosis {
    /// A short English description.
    #[must_use]
    pub const fn describe(self) -> &'static str {
        match self {
            Self::Absent => "absent (no converter)",
            Self::StuckLow => "near 0 V: broken cable or dead sensor",
            Self::StuckHigh => "at the rail: short circuit or broken ground",
            Self::Noisy => "noisy",
            Self::OutOfRange => "out of range",
            Self::Ok => "ok",
        }
    }
}

/// Diagnoses an input from raw readings of a converter of `bits` bits and whether its
/// distance was in range (`None`: no network image to tell).
///
/// Thresholds: within 1 % of full scale of 0 V is "stuck low" (a Sharp output never drops
/// below ≈ 0.25 V); within 1 % of the rail is "stuck high" (it never exceeds ≈ 3.2 V at 5 V);
/// a spread above 4 % of full scale (≈ 0.2 V, more than the ±30 mV noise and the median-removed
/// LED spikes) is "noisy".
#[must_use]
pub fn diagnose(readings: &[u16], bits: u8, in_range: Option<bool>) -> Diagnosis {
    let full = (1u32 << bits) - 1;
    let (Some(&min), Some(&max)) = (readings.iter().min(), readings.iter().max()) else {
        return Diagnosis::Absent;
    };
    let (min, max) = (u32::from(min), u32::from(max));
    if max * 100 <= full {
        return Diagnosis::StuckLow;
    }
    if min * 100 >= full * 99 {
        return Diagnosis::StuckHigh;
    }
    if (max - min) * 100 > full * 4 {
        return Diagnosis::Noisy;
    }
    match in_range {
        Some(false) => Diagnosis::OutOfRange,
        _ => Diagnosis::Ok,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn diagnosis_should_tell_the_faults_apart() {
        assert_eq!(diagnose(&[], 10, None), Diagnosis::Absent);
        assert_eq!(diagnose(&[0, 3, 1], 10, None), Diagnosis::StuckLow);
        assert_eq!(diagnose(&[1023, 1020], 10, None), Diagnosis::StuckHigh);
        assert_eq!(diagnose(&[300, 420, 350], 10, Some(true)), Diagnosis::Noisy);
        assert_eq!(diagnose(&[300, 305, 302], 10, Some(false)), Diagnosis::OutOfRange);
        assert_eq!(diagnose(&[300, 305, 302], 10, Some(true)), Diagnosis::Ok);
        assert_eq!(diagnose(&[120, 121], 8, None), Diagnosis::Ok);
        assert_eq!(diagnose(&[2], 8, None), Diagnosis::StuckLow);
    }
}
