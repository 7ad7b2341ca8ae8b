//! Training data: the ideal distance of every ADC code (seed §4.2.1).
//!
//! For each code the converter can produce, the code's voltage (the centre of its interval,
//! [`AdcKind::code_to_volts`]) is converted by a [`Transfer`] (a sensor model's typical curve
//! or a calibration fit). A code is **in range** if that distance lies in the rated range;
//! every other code is class 0: the far end beyond the rated maximum, the near end below the
//! minimum, every voltage above the peak (only the rising branch or nothing produces it), and
//! the top code (the input is at or above the reference, so the voltage is unknown).

use serde::Serialize;

use crate::adc::AdcKind;
use crate::sensor::Transfer;

/// The ideal conversion of one code.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Sample {
    /// The ADC code.
    pub code: u16,
    /// The code's voltage.
    pub volts: f64,
    /// The ideal distance, cm, if the code is in range.
    pub distance_cm: Option<f64>,
}

impl Sample {
    /// The seed design's class: the distance rounded to whole output units (cm for the seed
    /// network), or 0 out of range.
    #[must_use]
    pub fn class(&self, unit_cm: f64) -> u16 {
        self.distance_cm.map_or(0, |d| round_to_u16(d / unit_cm).max(1))
    }
}

/// `x` rounded half away from zero and clamped to the `u16` range.
#[must_use]
pub fn round_to_u16(x: f64) -> u16 {
    let rounded = x.round().clamp(0.0, f64::from(u16::MAX));
    // In 0 ..= 65535 after the clamp.
    #[allow(clippy::cast_possible_truncation, clippy::cast_sign_loss)]
    let value = rounded as u16;
    value
}

/// The training set of one sensor on one ADC.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TrainingSet {
    /// The converter.
    pub adc: AdcKind,
    /// The rated range, cm.
    pub rated_range_cm: (f64, f64),
    /// One sample per code, in code order.
    pub samples: Vec<Sample>,
}

impl TrainingSet {
    /// The ideal conversion of every code of `adc` through `transfer`.
    #[must_use]
    pub fn new(transfer: &impl Transfer, adc: AdcKind) -> Self {
        let (min, max) = transfer.rated_range_cm();
        let samples = (0..adc.codes())
            .map(|code| {
                let volts = adc.code_to_volts(code);
                let distance_cm = if code == adc.max_code() {
                    None
                } else {
                    transfer.distance_cm(volts).filter(|d| (min..=max).contains(d))
                };
                Sample { code, volts, distance_cm }
            })
            .collect();
        Self { adc, rated_range_cm: (min, max), samples }
    }

    /// The in-range samples.
    pub fn in_range(&self) -> impl Iterator<Item = &Sample> {
        self.samples.iter().filter(|s| s.distance_cm.is_some())
    }

    /// The smallest and largest in-range code (the scalar network's window), if any.
    #[must_use]
    pub fn window(&self) -> Option<(u16, u16)> {
        let first = self.in_range().next()?.code;
        let last = self.in_range().last()?.code;
        Some((first, last))
    }

    /// The number of in-range codes.
    #[must_use]
    pub fn codes_in_range(&self) -> usize {
        self.in_range().count()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sensor::SensorModel;

    #[test]
    fn training_set_should_put_out_of_range_codes_in_class_zero() {
        let set = TrainingSet::new(&SensorModel::Gp2d12, AdcKind::Avr10Bit5V);
        assert_eq!(set.samples.len(), 1024);
        let (first, last) = set.window().unwrap();
        // 80 cm ≈ 0.42 V ≈ code 86; 10 cm = 2.45 V ≈ code 501.
        assert!((84..=88).contains(&first), "first in-range code {first}");
        assert!((498..=503).contains(&last), "last in-range code {last}");
        assert_eq!(set.samples[0].class(1.0), 0);
        assert_eq!(set.samples[1023].class(1.0), 0);
        // The window is contiguous: the ideal curve is monotone over the rated range.
        assert_eq!(set.codes_in_range(), usize::from(last - first + 1));
        // The thesis counts 498 codes of class 0 for the GP2D12 at 10–80 cm; the typical
        // curve used here gives a similar number.
        let class_zero = 1024 - set.codes_in_range();
        assert!((560..=650).contains(&class_zero), "{class_zero} codes out of range");
    }

    #[test]
    fn training_set_should_respect_a_low_reference() {
        // At 2.56 V the GP2D120's near end (2.72 V at 4 cm) saturates the converter.
        let set = TrainingSet::new(&SensorModel::Gp2d120, AdcKind::Avr10Bit2V56);
        let nearest = set.in_range().map(|s| s.distance_cm.unwrap()).fold(f64::INFINITY, f64::min);
        assert!(nearest > 4.0);
        assert_eq!(set.samples[1023].distance_cm, None);
    }
}
