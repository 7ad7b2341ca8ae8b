//! The ADCs that read the sensors: code ↔ volts.
//!
//! A code `c` of an `n`-bit converter with reference `V_ref` stands for the input interval
//! `[c, c + 1) · V_ref / 2^n` (ATmega328P datasheet §24.7: `ADC = V_in · 1024 / V_ref`,
//! truncated; PCF8591 likewise with 256 steps). The trainer takes the interval's centre as the
//! code's voltage.

use std::fmt;
use std::str::FromStr;

/// A converter and its reference.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
pub enum AdcKind {
    /// The AVR's 10-bit ADC referenced to AVcc = 5 V.
    Avr10Bit5V,
    /// The AVR's 10-bit ADC with a 3.3 V reference on AREF.
    Avr10Bit3V3,
    /// The 10-bit ADC with the internal 2.56 V reference of the ATmega8535/16/32 (the
    /// ATmega328P's internal reference is 1.1 V instead; inputs above the reference read as
    /// the top code).
    Avr10Bit2V56,
    /// The PCF8591's 8-bit ADC referenced to 5 V (seed §6.5.4).
    Pcf8591_8Bit5V,
}

impl AdcKind {
    /// Every kind, in id order.
    pub const ALL: [Self; 4] =
        [Self::Avr10Bit5V, Self::Avr10Bit3V3, Self::Avr10Bit2V56, Self::Pcf8591_8Bit5V];

    /// The id stored in network images ([`emr_eeprom::adc_kind`]).
    #[must_use]
    pub const fn id(self) -> u8 {
        match self {
            Self::Avr10Bit5V => emr_eeprom::adc_kind::AVR_10BIT_5V,
            Self::Avr10Bit3V3 => emr_eeprom::adc_kind::AVR_10BIT_3V3,
            Self::Avr10Bit2V56 => emr_eeprom::adc_kind::AVR_10BIT_2V56,
            Self::Pcf8591_8Bit5V => emr_eeprom::adc_kind::PCF8591_8BIT_5V,
        }
    }

    /// The kind for an id.
    #[must_use]
    pub fn from_id(id: u8) -> Option<Self> {
        Self::ALL.into_iter().find(|kind| kind.id() == id)
    }

    /// The resolution in bits.
    #[must_use]
    pub const fn bits(self) -> u8 {
        match self {
            Self::Pcf8591_8Bit5V => 8,
            Self::Avr10Bit5V | Self::Avr10Bit3V3 | Self::Avr10Bit2V56 => 10,
        }
    }

    /// The number of codes (`2^bits`).
    #[must_use]
    pub const fn codes(self) -> u16 {
        1 << self.bits()
    }

    /// The largest code.
    #[must_use]
    pub const fn max_code(self) -> u16 {
        self.codes() - 1
    }

    /// The reference voltage.
    #[must_use]
    pub const fn reference_volts(self) -> f64 {
        match self {
            Self::Avr10Bit5V | Self::Pcf8591_8Bit5V => 5.0,
            Self::Avr10Bit3V3 => 3.3,
            Self::Avr10Bit2V56 => 2.56,
        }
    }

    /// Volts per code step.
    #[must_use]
    pub fn volts_per_code(self) -> f64 {
        self.reference_volts() / f64::from(self.codes())
    }

    /// The centre of the input interval of `code`.
    #[must_use]
    pub fn code_to_volts(self, code: u16) -> f64 {
        (f64::from(code) + 0.5) * self.volts_per_code()
    }

    /// The code the converter reads for `volts` (truncating, clamped to 0 ..= max).
    #[must_use]
    pub fn volts_to_code(self, volts: f64) -> u16 {
        let steps = (volts / self.volts_per_code()).floor();
        if steps.is_nan() || steps <= 0.0 {
            0
        } else if steps >= f64::from(self.max_code()) {
            self.max_code()
        } else {
            // In 0 .. max_code (< 1024) after the checks above.
            #[allow(clippy::cast_possible_truncation, clippy::cast_sign_loss)]
            let code = steps as u16;
            code
        }
    }

    /// The command-line name.
    #[must_use]
    pub const fn name(self) -> &'static str {
        match self {
            Self::Avr10Bit5V => "avr5v",
            Self::Avr10Bit3V3 => "avr3v3",
            Self::Avr10Bit2V56 => "avr2v56",
            Self::Pcf8591_8Bit5V => "pcf8591",
        }
    }
}

impl fmt::Display for AdcKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// The error of parsing an [`AdcKind`] name.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("unknown ADC kind {0:?} (expected avr5v, avr3v3, avr2v56 or pcf8591)")]
pub struct UnknownAdc(pub String);

impl FromStr for AdcKind {
    type Err = UnknownAdc;

    fn from_str(text: &str) -> Result<Self, Self::Err> {
        Self::ALL
            .into_iter()
            .find(|kind| kind.name().eq_ignore_ascii_case(text))
            .ok_or_else(|| UnknownAdc(text.to_owned()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn adc_should_round_trip_code_centres() {
        for kind in AdcKind::ALL {
            for code in 0..kind.codes() {
                assert_eq!(kind.volts_to_code(kind.code_to_volts(code)), code);
            }
        }
    }

    #[test]
    fn adc_should_saturate_above_the_reference() {
        assert_eq!(AdcKind::Avr10Bit2V56.volts_to_code(3.0), 1023);
        assert_eq!(AdcKind::Pcf8591_8Bit5V.volts_to_code(-1.0), 0);
        assert_eq!(AdcKind::Avr10Bit5V.volts_to_code(2.5), 512);
    }

    #[test]
    fn adc_should_parse_names_and_ids() {
        assert_eq!("PCF8591".parse::<AdcKind>(), Ok(AdcKind::Pcf8591_8Bit5V));
        assert!("avr1v1".parse::<AdcKind>().is_err());
        for kind in AdcKind::ALL {
            assert_eq!(AdcKind::from_id(kind.id()), Some(kind));
        }
    }
}
