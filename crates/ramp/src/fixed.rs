//! Integer helpers of the setup: products wider than 32 bits, Q16 fractions and Mitchell's
//! base-2 logarithm, all with 32-bit operations.
//!
//! None of this runs per step. Nothing here uses `u64`: on AVR a 64-bit multiplication or
//! division is a library call of several hundred bytes and thousands of cycles, while these
//! need only libgcc's 32-bit multiplication and division (which the firmware links anyway)
//! and 32-bit shifts, additions and comparisons. Everything is `const fn`, so a table for
//! constant parameters can also be computed by the compiler.

/// One in Q16 (16 fractional bits).
pub(crate) const ONE_Q16: u32 = 1 << 16;

/// `a·b`, exact.
///
/// # Overflow
///
/// None: the product of two 16-bit values fits 32 bits.
#[inline(never)]
pub(crate) const fn mul16(a: u16, b: u16) -> u32 {
    // (2^16 − 1)² < 2^32.
    (a as u32).wrapping_mul(b as u32)
}

/// `floor(a·b / 2^16)`: the product of two Q16 fractions.
///
/// # Rounding
///
/// Down.
pub(crate) const fn mul_fraction(a: u16, b: u16) -> u16 {
    high_half(mul16(a, b))
}

/// `floor(x·y / 2^16)`, exact, for any `x`: a 32×16-bit product scaled back to 32 bits.
///
/// # Rounding
///
/// Down. `x·y = x_hi·y·2^16 + x_lo·y`, so the quotient is `x_hi·y + floor(x_lo·y / 2^16)`.
///
/// # Overflow
///
/// None: `x_hi·y <= (2^16 − 1)²` and the second term is below `2^16`, so the sum is below
/// `2^32`.
#[inline(never)]
pub(crate) const fn mul_q16(x: u32, y: u16) -> u32 {
    mul16(high_half(x), y).wrapping_add(mul_fraction(low_half(x), y) as u32)
}

/// `x·y / 2^32` for a Q32 fraction `y`, within one of the exact floor (two floored partial
/// products).
///
/// # Rounding
///
/// Down, by up to one more unit than the exact floor.
pub(crate) const fn mul_q32(x: u32, y: u32) -> u32 {
    mul_q16(x, high_half(y)).wrapping_add(mul_q16(x, low_half(y)) >> 16)
}

/// `floor(x·y / divisor)`, exact, without a 64-bit type; `u32::MAX` when the quotient does
/// not fit (or `divisor` is zero).
///
/// The 64-bit product is formed from four 16×16-bit products as a pair of 32-bit halves, then
/// divided by restoring long division: the dividend shifts left through the pair one bit per
/// round, and quotient bits enter the low half from below.
///
/// # Rounding
///
/// Down.
///
/// # Cost
///
/// Four 16×16-bit products and 32 rounds of a 64-bit shift, a comparison and a subtraction.
#[inline(never)]
pub(crate) const fn mul_div_floor(x: u32, y: u32, divisor: u32) -> u32 {
    let (mut high, mut low) = mul_wide(x, y);
    if high >= divisor {
        return u32::MAX;
    }
    let mut rounds: u8 = 32;
    while rounds != 0 {
        // high < divisor before the shift. If its top bit falls out, the shifted value (with
        // that bit) exceeds divisor and the wrapping subtraction gives the true remainder.
        let overflow = high & 0x8000_0000 != 0;
        high <<= 1;
        if low & 0x8000_0000 != 0 {
            high |= 1;
        }
        low <<= 1;
        if overflow || high >= divisor {
            high = high.wrapping_sub(divisor);
            low |= 1;
        }
        rounds = rounds.wrapping_sub(1);
    }
    low
}

/// `x·y` as its high and low 32-bit halves.
///
/// # Overflow
///
/// None: the halves hold the exact 64-bit product.
const fn mul_wide(x: u32, y: u32) -> (u32, u32) {
    let (x_low, x_high) = (low_half(x), high_half(x));
    let (y_low, y_high) = (low_half(y), high_half(y));
    // x·y = hh·2^32 + (hl + lh)·2^16 + ll, the middle terms added at bit 16 with their carries.
    let (low, carry_low) = mul16(x_low, y_low).overflowing_add(mul16(x_high, y_low) << 16);
    let (low, carry_middle) = low.overflowing_add(mul16(x_low, y_high) << 16);
    let high = mul16(x_high, y_high)
        .wrapping_add(high_half(mul16(x_high, y_low)) as u32)
        .wrapping_add(high_half(mul16(x_low, y_high)) as u32)
        .wrapping_add(carry_low as u32)
        .wrapping_add(carry_middle as u32);
    (high, low)
}

/// `ceil(numerator / denominator)` as `(numerator − 1) / denominator + 1` for a numerator of at
/// least one: one division, no remainder. A zero denominator gives 0.
///
/// # Rounding
///
/// Up.
#[inline(never)]
pub(crate) const fn div_ceil(numerator: u32, denominator: u32) -> u32 {
    // numerator >= 1 (the callers' timer frequency), so the quotient is below u32::MAX.
    match numerator.wrapping_sub(1).checked_div(denominator) {
        Some(quotient) => quotient.wrapping_add(1),
        None => 0,
    }
}

/// The high 16 bits of `value`.
pub(crate) const fn high_half(value: u32) -> u16 {
    let [_, _, low, high] = value.to_le_bytes();
    u16::from_le_bytes([low, high])
}

/// The low 16 bits of `value`.
pub(crate) const fn low_half(value: u32) -> u16 {
    let [low, high, _, _] = value.to_le_bytes();
    u16::from_le_bytes([low, high])
}

/// The smaller of two values (`Ord::min` is not `const`).
pub(crate) const fn min(a: u32, b: u32) -> u32 {
    if a < b { a } else { b }
}

/// Mitchell's approximation of `log2(value)` in Q16: the position of the leading bit plus the
/// 16 bits below it read as a linear fraction, `e + (value / 2^e − 1)`.
///
/// Exact at powers of two, at most 0.086 too low in between and strictly increasing: good for
/// spacing points roughly geometrically, not for arithmetic. [`exp2_mitchell`] is its inverse.
///
/// # Rounding
///
/// Down (bits more than 16 below the leading one are dropped). Zero gives 0.
#[inline(never)]
pub(crate) const fn log2_mitchell_q16(value: u32) -> u32 {
    let mut mantissa = value;
    let mut exponent: u32 = 31 << 16;
    if mantissa == 0 {
        return 0;
    }
    while mantissa & 0x8000_0000 == 0 {
        mantissa <<= 1;
        exponent = exponent.wrapping_sub(ONE_Q16);
    }
    // The 16 bits below the leading one.
    exponent | high_half(mantissa << 1) as u32
}

/// `2^power` in Mitchell's approximation (`power` in Q16, below 32): `2^i·(1 + f)` for the
/// integer part `i` and the fraction `f`. The inverse of [`log2_mitchell_q16`] on its values.
///
/// # Rounding
///
/// Down.
#[inline(never)]
pub(crate) const fn exp2_mitchell(power_q16: u32) -> u32 {
    // 2^16 + f, shifted to 2^i·(1 + f).
    let mut value = ONE_Q16 | low_half(power_q16) as u32;
    let mut exponent = high_half(power_q16);
    if exponent >= 16 {
        while exponent != 16 {
            value <<= 1;
            exponent = exponent.wrapping_sub(1);
        }
    } else {
        while exponent != 16 {
            value >>= 1;
            exponent = exponent.wrapping_add(1);
        }
    }
    value
}

#[cfg(test)]
mod tests {
    use super::*;

    const VALUES: [u32; 12] = [
        0,
        1,
        2,
        3,
        255,
        0xFFFF,
        0x1_0000,
        0x1_0001,
        1_000_000,
        0x7FFF_FFFF,
        0x8000_0000,
        u32::MAX,
    ];

    #[test]
    fn mul_q16_should_equal_the_wide_product() {
        for x in VALUES {
            for y in [0u16, 1, 0x8000, 0xFFFF, 12_345] {
                let exact = (u64::from(x) * u64::from(y)) >> 16;
                assert_eq!(u64::from(mul_q16(x, y)), exact, "{x} {y}");
            }
            for y in VALUES {
                let exact = (u64::from(x) * u64::from(y)) >> 32;
                let got = u64::from(mul_q32(x, y));
                assert!(got <= exact && got + 1 >= exact, "{x} {y}");
            }
        }
        assert_eq!(mul_fraction(u16::MAX, u16::MAX), u16::MAX - 1);
    }

    #[test]
    fn div_ceil_should_round_up() {
        for numerator in VALUES {
            for denominator in VALUES.iter().copied().filter(|&d| d != 0) {
                if numerator != 0 {
                    assert_eq!(div_ceil(numerator, denominator), numerator.div_ceil(denominator));
                }
            }
        }
        assert_eq!(div_ceil(5, 0), 0);
    }

    #[test]
    fn mul_div_floor_should_equal_the_wide_quotient() {
        for x in VALUES {
            for y in VALUES {
                for divisor in VALUES.iter().copied().filter(|&d| d != 0) {
                    let exact = u64::from(x) * u64::from(y) / u64::from(divisor);
                    let expected = u32::try_from(exact).unwrap_or(u32::MAX);
                    assert_eq!(mul_div_floor(x, y, divisor), expected, "{x}·{y}/{divisor}");
                }
            }
        }
        assert_eq!(mul_div_floor(1, 1, 0), u32::MAX);
    }

    #[test]
    fn mitchell_should_be_exact_at_powers_of_two_monotone_and_invertible() {
        for exponent in 0..32 {
            assert_eq!(log2_mitchell_q16(1 << exponent), exponent << 16);
            assert_eq!(exp2_mitchell(exponent << 16), 1 << exponent);
        }
        let mut previous = 0;
        for value in (1u32..300_000).step_by(7) {
            let log = log2_mitchell_q16(value);
            assert!(log > previous || value == 1);
            let exact = f64::from(value).log2();
            let approximate = f64::from(log) / 65_536.0;
            assert!(exact - approximate < 0.087 && approximate <= exact + 1e-9, "{value}");
            // Exact inverse while the value has at most 17 significant bits.
            if value < 1 << 17 {
                assert_eq!(exp2_mitchell(log), value);
            }
            previous = log;
        }
    }
}
