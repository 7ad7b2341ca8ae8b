//! Integer helpers of the setup: products and quotients wider than 32 bits computed with
//! 32-bit operations only, and base-2 logarithms.
//!
//! None of this runs per step. Nothing here uses `u64`: on AVR a 64-bit multiplication or
//! division is a library call of several hundred bytes and thousands of cycles, while these
//! need only the 16×16-bit multiplier and 32-bit additions, shifts and comparisons.

/// One in Q16 (16 fractional bits).
pub(crate) const ONE_Q16: u32 = 1 << 16;

/// `a·b`, exact.
///
/// # Overflow
///
/// None: the product of two 16-bit values fits 32 bits.
pub(crate) fn mul16(a: u16, b: u16) -> u32 {
    // (2^16 − 1)² < 2^32.
    u32::from(a).wrapping_mul(u32::from(b))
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
pub(crate) fn mul_q16(x: u32, y: u16) -> u32 {
    let high = u16::try_from(x >> 16).unwrap_or(u16::MAX);
    let low = u16::try_from(x & 0xFFFF).unwrap_or(u16::MAX);
    mul16(high, y).wrapping_add(mul16(low, y) >> 16)
}

/// `floor(x·y / divisor)`, exact, without a 64-bit intermediate.
///
/// Binary long multiplication modulo `divisor`: with `x = w·divisor + p` (`p < divisor`), the
/// bits of `y` are taken from the top, and the pair (quotient, remainder) of the product so far
/// is doubled and, at a set bit, increased by `(w, p)`, the remainder being reduced below
/// `divisor` after each step. The remainder never leaves `0 .. divisor`, and reductions are
/// written as comparisons against `divisor − remainder`, so no intermediate exceeds 32 bits.
///
/// # Rounding
///
/// Down.
///
/// # Errors
///
/// `None` for a zero `divisor` or a quotient above `u32::MAX`.
///
/// # Cost
///
/// One 32-bit division, then per significant bit of `y` a few 32-bit additions and
/// comparisons (about 40 AVR cycles).
pub(crate) fn mul_div_floor(x: u32, y: u32, divisor: u32) -> Option<u32> {
    let whole = x.checked_div(divisor)?;
    let part = x.checked_rem(divisor)?;
    let mut quotient: u32 = 0;
    // Invariant: (the bits of y seen so far)·x = quotient·divisor + remainder, remainder < divisor.
    let mut remainder: u32 = 0;
    let mut bit: u32 = 1 << 31;
    while bit > y {
        bit >>= 1;
    }
    while bit != 0 {
        quotient = quotient.checked_add(quotient)?;
        // remainder < divisor, so the gaps below are positive.
        let gap = divisor.wrapping_sub(remainder);
        if remainder >= gap {
            remainder = remainder.wrapping_sub(gap);
            quotient = quotient.checked_add(1)?;
        } else {
            remainder = remainder.wrapping_add(remainder);
        }
        if y & bit != 0 {
            quotient = quotient.checked_add(whole)?;
            let gap = divisor.wrapping_sub(part);
            if remainder >= gap {
                remainder = remainder.wrapping_sub(gap);
                quotient = quotient.checked_add(1)?;
            } else {
                remainder = remainder.wrapping_add(part);
            }
        }
        bit >>= 1;
    }
    Some(quotient)
}

/// Mitchell's approximation of `log2(value)` in Q16: the exponent of the leading bit plus the
/// remaining bits read as a linear fraction, `e + (value / 2^e − 1)`.
///
/// Exact at powers of two, at most 0.086 too low in between, strictly increasing, and the exact
/// inverse of [`exp2_mitchell_ratio`]'s mantissa rule: good for spacing points roughly
/// geometrically, not for arithmetic.
///
/// # Rounding
///
/// Down (bits below the 16th after the leading one are dropped). `log2(0)` is taken as 0.
pub(crate) fn log2_mitchell_q16(value: u32) -> i32 {
    let mut mantissa = value;
    let mut exponent: i32 = 16;
    if mantissa == 0 {
        return 0;
    }
    while mantissa >= 1 << 17 {
        mantissa >>= 1;
        exponent = exponent.wrapping_add(1);
    }
    while mantissa < 1 << 16 {
        mantissa <<= 1;
        exponent = exponent.wrapping_sub(1);
    }
    // exponent <= 31 and mantissa − 2^16 < 2^16: the sum stays below 2^21.
    let fraction = i32::try_from(mantissa.wrapping_sub(ONE_Q16)).unwrap_or(0);
    (exponent << 16).wrapping_add(fraction)
}

/// `scale·E / (1 + E)` with `E = 2^power` in Mitchell's approximation (`power` in Q16), the
/// inverse of a difference of two [`log2_mitchell_q16`] values.
///
/// # Rounding
///
/// Down; powers above 16 are taken as 16, and below −15 the sum `1 + E` is taken as one
/// (a relative error below `2^-15`).
pub(crate) fn exp2_mitchell_ratio(scale: u32, power_q16: i32) -> u32 {
    // E = (2^16 + f)·2^(i − 16) with f the fraction of the power and i its integer part, so
    // E / (1 + E) = P / (P + 2^(16 − i)) with P = 2^16 + f.
    let mantissa = ONE_Q16.wrapping_add(u32::try_from(power_q16 & 0xFFFF).unwrap_or(0));
    let shift = 16i32.wrapping_sub(power_q16 >> 16).max(0);
    match u32::try_from(shift.wrapping_sub(31)) {
        // 2^shift dwarfs P < 2^17.
        Ok(excess) if excess > 0 => {
            mul_div_floor(scale, mantissa, 1 << 31).unwrap_or(0) >> excess.min(31)
        }
        _ => mul_div_floor(scale, mantissa, mantissa.wrapping_add(1 << shift)).unwrap_or(scale),
    }
}

/// `−log2(value / 2^16)` in Q16 for `value` in `1 ..= 2^16` (a fraction in Q16): 0 for one,
/// 16 for the smallest value.
///
/// Normalises the value to `[1, 2)` and then takes the fractional bits one by one by
/// squaring (`log2(m²) = 2·log2(m)`).
///
/// # Rounding
///
/// Each square is truncated to 15 fractional bits; the result is within `2^-14` of the exact
/// logarithm (checked against `f64` in the tests). Values above `2^16` give 0, zero gives 16.
pub(crate) fn neg_log2_q16(value: u32) -> u32 {
    if value >= ONE_Q16 {
        return 0;
    }
    let mut mantissa = value.max(1);
    // value / 2^16 = (mantissa / 2^15) · 2^−(shifts + 1) once mantissa is in [2^15, 2^16).
    let mut result: u32 = ONE_Q16;
    while mantissa < 1 << 15 {
        mantissa <<= 1;
        result = result.wrapping_add(ONE_Q16);
    }
    let mut bit: u32 = 1 << 15;
    while bit != 0 {
        // mantissa < 2^16 (Q15 below 2.0): the square is below 2^32.
        mantissa = mantissa.wrapping_mul(mantissa) >> 15;
        if mantissa >= 1 << 16 {
            mantissa >>= 1;
            // log2 of the Q15 mantissa has this bit; it is subtracted from the result.
            result = result.wrapping_sub(bit);
        }
        bit >>= 1;
    }
    result
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mul_q16_should_equal_the_wide_product() {
        for x in [0u32, 1, 0xFFFF, 0x1_0000, 0x1234_5678, u32::MAX] {
            for y in [0u16, 1, 0x8000, 0xFFFF, 12_345] {
                let exact = (u64::from(x) * u64::from(y)) >> 16;
                assert_eq!(u64::from(mul_q16(x, y)), exact, "{x} {y}");
            }
        }
    }

    #[test]
    fn mul_div_floor_should_equal_the_wide_quotient() {
        let values = [0u32, 1, 2, 3, 255, 0xFFFF, 0x1_0001, 1_000_000, 0x7FFF_FFFF, u32::MAX];
        for x in values {
            for y in values {
                for divisor in values.iter().copied().filter(|&d| d != 0) {
                    let exact = u64::from(x) * u64::from(y) / u64::from(divisor);
                    assert_eq!(
                        mul_div_floor(x, y, divisor),
                        u32::try_from(exact).ok(),
                        "{x}·{y}/{divisor}"
                    );
                }
            }
        }
        assert_eq!(mul_div_floor(1, 1, 0), None);
    }

    #[test]
    fn log2_mitchell_should_be_exact_at_powers_of_two_and_monotone() {
        for exponent in 0..32 {
            assert_eq!(log2_mitchell_q16(1 << exponent), exponent << 16);
        }
        let mut previous = -1;
        for value in (1u32..200_000).step_by(7) {
            let log = log2_mitchell_q16(value);
            assert!(log > previous);
            let exact = f64::from(value).log2();
            assert!((exact - f64::from(log) / 65_536.0) < 0.087 && f64::from(log) / 65_536.0 <= exact + 1e-9);
            previous = log;
        }
    }

    #[test]
    fn exp2_mitchell_ratio_should_invert_the_logit() {
        // scale·E/(1+E) with E = n / (scale − n) gives n back, up to the mantissa rounding.
        let scale = 1_000_000u32;
        for n in [1u32, 10, 1000, 250_000, 500_000, 999_000] {
            let power = log2_mitchell_q16(n) - log2_mitchell_q16(scale - n);
            let back = exp2_mitchell_ratio(scale, power);
            let ratio = f64::from(back) / f64::from(n);
            assert!((0.85..1.2).contains(&ratio), "{n} {back}");
        }
    }

    #[test]
    fn neg_log2_should_match_f64() {
        for value in (1u32..=65_536).step_by(13).chain([1, 2, 441, 32_768, 65_535, 65_536]) {
            let exact = -(f64::from(value) / 65_536.0).log2();
            let got = f64::from(neg_log2_q16(value)) / 65_536.0;
            assert!((got - exact).abs() < 1.0 / 16_384.0, "{value}: {got} {exact}");
        }
    }
}
