//! Integer helpers of the setup: rounding divisions and a fixed-point `e^{−v}`.
//!
//! None of this runs per step.

/// `ceil(numerator / denominator)`, `None` for a zero denominator.
///
/// # Rounding
///
/// Up (toward positive infinity).
pub(crate) fn div_ceil(numerator: u64, denominator: u64) -> Option<u64> {
    let quotient = numerator.checked_div(denominator)?;
    let remainder = numerator.checked_rem(denominator)?;
    if remainder == 0 { Some(quotient) } else { quotient.checked_add(1) }
}

/// One in Q1.31.
pub(crate) const ONE_Q31: u64 = 1 << 31;

/// `round(e^{−2^k / 65536} · 2^31)` for `k = 0 ..= 18`: the factors of [`exp_neg_q31`].
const EXP_NEG_BITS_Q31: [u64; 19] = [
    0x7fff_8000, // e^-(1/65536)
    0x7fff_0001, // e^-(2/65536)
    0x7ffe_0004,
    0x7ffc_0010,
    0x7ff8_0040,
    0x7ff0_0100,
    0x7fe0_0400,
    0x7fc0_0ffd,
    0x7f80_3feb,
    0x7f00_ff56,
    0x7e03_fab0,
    0x7c0f_d5aa,
    0x783e_afef,
    0x70f5_a894,
    0x63af_be7b, // e^-(1/4)
    0x4da2_cbf2, // e^-(1/2)
    0x2f16_ac6c, // e^-1
    0x1152_aaa4, // e^-2
    0x0258_2ab7, // e^-4
];

/// `e^{−v}` for `v` in Q16.16, as Q1.31 (`2^31` is one).
///
/// Multiplies the factors `e^{−2^k/65536}` of the set bits of `v`; `v >= 8` (`2^19` in Q16)
/// gives 0. The relative error is below `2^-26` (each of at most 19 products rounds by at most
/// half an ulp of Q31; checked against `f64` in the tests).
///
/// # Rounding
///
/// Each product to nearest, halves up.
pub(crate) fn exp_neg_q31(v_q16: u32) -> u64 {
    if v_q16 >> EXP_NEG_BITS_Q31.len() != 0 {
        return 0;
    }
    let mut value = ONE_Q31;
    for (bit, factor) in EXP_NEG_BITS_Q31.iter().enumerate() {
        if (v_q16 >> bit) & 1 == 1 {
            // value <= 2^31 and factor < 2^31: the product is below 2^62.
            value = value.wrapping_mul(*factor).wrapping_add(1 << 30) >> 31;
        }
    }
    value
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn div_ceil_should_round_up() {
        assert_eq!(div_ceil(10, 5), Some(2));
        assert_eq!(div_ceil(11, 5), Some(3));
        assert_eq!(div_ceil(0, 5), Some(0));
        assert_eq!(div_ceil(1, 0), None);
    }

    #[test]
    fn exp_neg_q31_should_match_f64() {
        for v_q16 in (0..(8 << 16)).step_by(97).chain([0, 1, 65_536, 5 << 16, (8 << 16) - 1]) {
            let exact = (-f64::from(v_q16) / 65_536.0).exp() * 2f64.powi(31);
            let got = exp_neg_q31(v_q16) as f64;
            assert!((got - exact).abs() <= exact * 2f64.powi(-26) + 2.0, "v={v_q16} {got} {exact}");
        }
        assert_eq!(exp_neg_q31(8 << 16), 0);
        assert_eq!(exp_neg_q31(0), ONE_Q31);
    }
}
