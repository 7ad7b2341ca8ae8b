//! Sine and cosine of a head angle in Q1.15, from a quarter-wave table, without floats.
//!
//! # Table
//!
//! [`QUARTER_SINE_Q15`] holds `round(sin(k · 0.5°) · 2^15)` for `k = 0 ..= 180`: 181 `u16`
//! values, 362 bytes, the quarter wave 0° … 90° inclusive. Its last entry is exactly
//! `2^15` ([`ONE_Q15`]), so `sin 90° = 1` is exact and a reading straight ahead lands exactly
//! at its range. The other three quadrants are folded onto it by symmetry.
//!
//! # Lookup
//!
//! An angle in hundredths of a degree (any `i16`) is normalised to `0 ≤ a < 36000` (one
//! conditional addition of 36000), folded into the quarter wave `0 ≤ r ≤ 9000`, split into the
//! table index `i = ⌊r / 50⌋` and the fraction `f = r − 50·i` (a multiply and a shift, exact
//! over the range), and interpolated linearly:
//!
//! `s = t[i] + round((t[i+1] − t[i]) · f / 50)`, halves rounded up.
//!
//! The cosine is the sine of `90° − r`, whose index and fraction follow from `i` and `f`
//! without a second split. Cost for the pair (sine and cosine, as the rasteriser needs them):
//! four table reads, three 16×16→32 multiplications, shifts and adds;
//! no division, no `i64`, no float.
//!
//! # Accuracy
//!
//! Against the true sine of the exact angle, the error is at most **1.19 units of 2^-15**
//! (`|s − 2^15·sin α| ≤ 1.19`, i.e. below `3.7 · 10^-5`), reached near 83.83°. It is made of
//! the rounding of the table entries (½ unit), the chord's sag between two entries
//! (`h²/8 = 0.31` unit for `h = 0.5°`) and the rounding of the interpolation (½ unit). The
//! tests check every angle `i16::MIN ..= i16::MAX` against an `f64` oracle, and
//! `|sin² + cos² − 1| ≤ 8.2 · 10^-5` (reached: 8.17 · 10^-5).
//!
//! # Where the table lives
//!
//! [`BuiltinSineTable`] reads a `static` copy. On the AVR a `static` sits in `.data`, which the
//! start-up code copies into SRAM: 362 of the ATmega328P's 2048 bytes. A firmware that cannot
//! spare them implements [`SineTable`] over a copy of [`QUARTER_SINE_Q15`] in program memory
//! (read with `lpm`) and checks it with `testing::check_sine_table` (feature `testing`). The
//! maths is the same either way: it only reads entries through
//! [`SineTable::quarter_sine_q15`].

/// One in Q1.15: `2^15`.
pub const ONE_Q15: i32 = 1 << 15;

/// The angle between two entries of [`QUARTER_SINE_Q15`], hundredths of a degree (0.5°).
pub const TABLE_STEP_CDEG: u16 = 50;

/// The number of entries of [`QUARTER_SINE_Q15`]: 0° … 90° in steps of 0.5°, both ends.
pub const QUARTER_SINE_LEN: usize = 181;

/// A quarter turn, hundredths of a degree.
const QUARTER_CDEG: u16 = 9000;

/// Half a turn, hundredths of a degree.
const HALF_TURN_CDEG: u16 = 18_000;

/// Three quarters of a turn, hundredths of a degree.
const THREE_QUARTERS_CDEG: u16 = 27_000;

/// A full turn, hundredths of a degree.
const TURN_CDEG: u16 = 36_000;

/// `round(sin(k · 0.5°) · 2^15)` for `k = 0 ..= 180` (values `0 ..= 32768`).
///
/// A `const`, so that a firmware can place its own copy in program memory, for example
/// `#[link_section = ".progmem.data"] static TABLE: [u16; QUARTER_SINE_LEN] = QUARTER_SINE_Q15;`
/// and read it with `lpm` in its [`SineTable`] implementation.
pub const QUARTER_SINE_Q15: [u16; QUARTER_SINE_LEN] = [
    0, 286, 572, 858, 1144, 1429, 1715, 2000, 2286, 2571, //   0.0° …  4.5°
    2856, 3141, 3425, 3709, 3993, 4277, 4560, 4843, 5126, 5408, //   5.0° …  9.5°
    5690, 5971, 6252, 6533, 6813, 7092, 7371, 7650, 7927, 8204, //  10.0° … 14.5°
    8481, 8757, 9032, 9307, 9580, 9854, 10126, 10397, 10668, 10938, //  15.0° … 19.5°
    11207, 11476, 11743, 12010, 12275, 12540, 12803, 13066, 13328,
    13589, //  20.0° … 24.5°
    13848, 14107, 14365, 14621, 14876, 15131, 15384, 15636, 15886,
    16136, //  25.0° … 29.5°
    16384, 16631, 16877, 17121, 17364, 17606, 17847, 18086, 18324,
    18560, //  30.0° … 34.5°
    18795, 19028, 19261, 19491, 19720, 19948, 20174, 20399, 20622,
    20843, //  35.0° … 39.5°
    21063, 21281, 21498, 21713, 21926, 22138, 22348, 22556, 22763,
    22967, //  40.0° … 44.5°
    23170, 23372, 23571, 23769, 23965, 24159, 24351, 24542, 24730,
    24917, //  45.0° … 49.5°
    25102, 25285, 25466, 25645, 25822, 25997, 26170, 26341, 26510,
    26677, //  50.0° … 54.5°
    26842, 27005, 27166, 27325, 27482, 27636, 27789, 27939, 28088,
    28234, //  55.0° … 59.5°
    28378, 28520, 28660, 28797, 28932, 29066, 29197, 29325, 29452,
    29576, //  60.0° … 64.5°
    29698, 29818, 29935, 30050, 30163, 30274, 30382, 30488, 30592,
    30693, //  65.0° … 69.5°
    30792, 30888, 30983, 31075, 31164, 31251, 31336, 31419, 31499,
    31576, //  70.0° … 74.5°
    31651, 31724, 31795, 31863, 31928, 31991, 32052, 32110, 32166,
    32219, //  75.0° … 79.5°
    32270, 32319, 32365, 32408, 32449, 32488, 32524, 32557, 32588,
    32617, //  80.0° … 84.5°
    32643, 32667, 32688, 32707, 32723, 32737, 32748, 32757, 32763,
    32767, //  85.0° … 89.5°
    32768, //                                                                  90.0°
];

const _: () = assert!(QUARTER_SINE_LEN == (QUARTER_CDEG / TABLE_STEP_CDEG) as usize + 1);
const _: () = assert!(core::mem::size_of::<[u16; QUARTER_SINE_LEN]>() <= 400);
const _: () = assert!(QUARTER_SINE_Q15[QUARTER_SINE_LEN - 1] == 1 << 15);

/// Read access to the quarter-wave table [`QUARTER_SINE_Q15`], wherever it is stored.
///
/// The sine and cosine (the provided methods) are computed from the entries alone, so every
/// implementation that honours the contract gives the same bits.
///
/// # Contract
///
/// - [`quarter_sine_q15`](Self::quarter_sine_q15) MUST return `QUARTER_SINE_Q15[index]` for
///   every `index < QUARTER_SINE_LEN`, on every call.
/// - It MUST NOT panic, block or have side effects. It is never called with
///   `index ≥ QUARTER_SINE_LEN`.
///
/// # Example
///
/// An implementation over any slice holding the table's values; a firmware's program-memory
/// variant looks the same, with an `lpm` read in place of the slice access.
///
/// ```
/// use emr_localmap::{QUARTER_SINE_Q15, SineTable};
///
/// struct SliceTable<'a>(&'a [u16]);
///
/// impl SineTable for SliceTable<'_> {
///     fn quarter_sine_q15(&self, index: usize) -> u16 {
///         self.0.get(index).copied().unwrap_or(0)
///     }
/// }
///
/// let table = SliceTable(&QUARTER_SINE_Q15);
/// assert_eq!(table.sin_q15_round(3000), 16_384); // sin 30° = 1/2
/// assert_eq!(table.cos_q15_round(-18_000), -32_768); // cos(−180°) = −1
/// ```
pub trait SineTable {
    /// Entry `index` of [`QUARTER_SINE_Q15`]: `round(sin(index · 0.5°) · 2^15)`.
    fn quarter_sine_q15(&self, index: usize) -> u16;

    /// `sin α` in Q1.15 (`2^15` is one) for `α = angle_cdeg / 100` degrees; any `i16`.
    ///
    /// # Units
    ///
    /// `angle_cdeg` in hundredths of a degree; the result in units of `2^-15`, in
    /// `−32768 ..= 32768`.
    ///
    /// # Rounding
    ///
    /// Linear interpolation between the 0.5° entries, halves rounded up in magnitude; the error
    /// against the true sine is at most 1.19 units (see the [module docs](self)).
    fn sin_q15_round(&self, angle_cdeg: i16) -> i32 {
        sin_cos(self, angle_cdeg).0.to_i32()
    }

    /// `cos α` in Q1.15 (`2^15` is one) for `α = angle_cdeg / 100` degrees; any `i16`.
    ///
    /// # Units
    ///
    /// As [`sin_q15_round`](Self::sin_q15_round).
    ///
    /// # Rounding
    ///
    /// As [`sin_q15_round`](Self::sin_q15_round): `cos α` is read as `sin(90° − α)` folded into
    /// the quarter wave, with the same error bound.
    fn cos_q15_round(&self, angle_cdeg: i16) -> i32 {
        sin_cos(self, angle_cdeg).1.to_i32()
    }
}

impl<T: SineTable + ?Sized> SineTable for &T {
    fn quarter_sine_q15(&self, index: usize) -> u16 {
        (**self).quarter_sine_q15(index)
    }
}

/// The table in a `static` ([`QUARTER_SINE_Q15`]); the reference implementation of
/// [`SineTable`] and the default of every generic type of this crate.
///
/// Zero-sized; the 362-byte `static` is linked once. On the AVR it occupies SRAM (see the
/// [module docs](self)).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Hash)]
pub struct BuiltinSineTable;

/// The one copy [`BuiltinSineTable`] reads.
static BUILTIN_QUARTER_SINE_Q15: [u16; QUARTER_SINE_LEN] = QUARTER_SINE_Q15;

impl SineTable for BuiltinSineTable {
    fn quarter_sine_q15(&self, index: usize) -> u16 {
        // Never out of range (the callers fold into 0 ..= 180); the fallback keeps it panic-free.
        BUILTIN_QUARTER_SINE_Q15.get(index).copied().unwrap_or(1 << 15)
    }
}

/// `sin α` in Q1.15 from [`BuiltinSineTable`]; see [`SineTable::sin_q15_round`].
///
/// # Units
///
/// `angle_cdeg` in hundredths of a degree (any `i16`); the result in units of `2^-15`.
///
/// # Rounding
///
/// Interpolated, halves up in magnitude; error at most 1.19 units.
#[must_use]
pub fn sin_q15_round(angle_cdeg: i16) -> i32 {
    BuiltinSineTable.sin_q15_round(angle_cdeg)
}

/// `cos α` in Q1.15 from [`BuiltinSineTable`]; see [`SineTable::cos_q15_round`].
///
/// # Units
///
/// `angle_cdeg` in hundredths of a degree (any `i16`); the result in units of `2^-15`.
///
/// # Rounding
///
/// Interpolated, halves up in magnitude; error at most 1.19 units.
#[must_use]
pub fn cos_q15_round(angle_cdeg: i16) -> i32 {
    BuiltinSineTable.cos_q15_round(angle_cdeg)
}

/// The angle in hundredths of a degree, normalised to `−17999 ..= 18000` (−179.99° … +180°).
///
/// Every `i16` is accepted: angles beyond ±180° are reduced by one full turn (`i16` spans less
/// than two turns). This is the angle the rasteriser uses; `−18000` and `18000` are the same
/// direction and both give `18000`.
#[must_use]
pub fn normalise_cdeg(angle_cdeg: i16) -> i16 {
    let turn = normalise_turn(angle_cdeg);
    // turn < 36000, so turn − 36000 ≥ −35999 fits i32 and the result fits i16 (|·| ≤ 18000).
    let signed = if turn > HALF_TURN_CDEG {
        i32::from(turn).wrapping_sub(i32::from(TURN_CDEG))
    } else {
        i32::from(turn)
    };
    i16::try_from(signed).unwrap_or(0)
}

/// A Q1.15 value as its magnitude (`0 ..= 32768`) and sign: the form the rasteriser multiplies
/// with, so that its products stay unsigned.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct SignedQ15 {
    /// `|value| · 2^15`, at most `2^15`.
    pub magnitude: u16,
    /// The sign; a zero magnitude may carry either.
    pub negative: bool,
}

impl SignedQ15 {
    /// The value as a signed integer of `2^-15` units.
    pub(crate) fn to_i32(self) -> i32 {
        let magnitude = i32::from(self.magnitude);
        if self.negative { magnitude.wrapping_neg() } else { magnitude }
    }
}

/// The angle in `0 ..= 35999` hundredths of a degree, equivalent to `angle_cdeg`.
///
/// One conditional addition: `i16` spans −327.68° … 327.67°, so one turn is always enough.
pub(crate) fn normalise_turn(angle_cdeg: i16) -> u16 {
    let angle = i32::from(angle_cdeg);
    // −32768 + 36000 = 3232 and 32767 < 36000: the result is in 0 ..= 35999 either way.
    let turn = if angle < 0 { angle.wrapping_add(i32::from(TURN_CDEG)) } else { angle };
    u16::try_from(turn).unwrap_or(0)
}

/// `a · b` without overflow.
///
/// One routine for every 16 × 16 → 32-bit product of the crate: on the AVR it is a call of
/// libgcc's `__mulsi3` (hardware 8 × 8-bit multiplies, about 30 cycles), which the firmware
/// links anyway.
#[inline(never)]
pub(crate) fn mul_u16_wide(a: u16, b: u16) -> u32 {
    // Both factors are below 2^16: the product is below 2^32.
    u32::from(a).wrapping_mul(u32::from(b))
}

/// `⌊value / 2^16⌋`: the high half, by taking bytes (no shift, no check).
pub(crate) fn high_half(value: u32) -> u16 {
    let [_, _, third, fourth] = value.to_le_bytes();
    u16::from_le_bytes([third, fourth])
}

/// `⌊value / 50⌋` by a multiplication and a shift.
///
/// # Rounding
///
/// Down. Exact for `value ≤ 43690`: `5243 / 2^18` exceeds `1/50` by `6 / (50 · 2^18)`, so the
/// product overshoots `value / 50` by less than `1/50` (the smallest step of its fractional part)
/// while `6 · value < 2^18`. Checked for every such value in the tests.
pub(crate) fn div50_floor(value: u16) -> u16 {
    // ⌊value · 5243 / 2^18⌋: the high half of the product, shifted by two more.
    high_half(mul_u16_wide(value, 5243)) >> 2
}

/// The sine at table index `index` plus `fraction` hundredths of a degree, `fraction < 50`,
/// in Q1.15 (magnitude only); `index ≤ 180`, and `index < 180` when `fraction > 0`.
fn interpolate<T: SineTable + ?Sized>(table: &T, index: u16, fraction: u16) -> u16 {
    let index = usize::from(index);
    let low = table.quarter_sine_q15(index);
    if fraction == 0 {
        return low;
    }
    let high = table.quarter_sine_q15(index.wrapping_add(1));
    // The table rises (sine is increasing on 0° … 90°); a non-conforming table gives 0 here.
    let rise = high.saturating_sub(low);
    // rise ≤ 286 and fraction ≤ 49: the product and the half added are at most 14039, so the
    // division by 50 is exact (≤ 43690), and low + the interpolated part ≤ high ≤ 32768.
    let interpolated = div50_floor(rise.wrapping_mul(fraction).wrapping_add(TABLE_STEP_CDEG / 2));
    low.saturating_add(interpolated)
}

/// `(sin r, sin(90° − r))` for `0 ≤ r ≤ 9000` hundredths of a degree, in Q1.15 (magnitudes).
///
/// One index split serves both: with `r = 50·i + f`, `90° − r` is `50·(180 − i)` when
/// `f = 0`, else `50·(179 − i) + (50 − f)`.
fn quarter_pair<T: SineTable + ?Sized>(table: &T, r_cdeg: u16) -> (u16, u16) {
    let index = div50_floor(r_cdeg);
    // index ≤ 180, so 50 · index ≤ 9000 and 50 · index ≤ r: no wrap; fraction < 50.
    let fraction = r_cdeg.wrapping_sub(index.wrapping_mul(TABLE_STEP_CDEG));
    let last = (QUARTER_CDEG / TABLE_STEP_CDEG).saturating_sub(index); // 180 − i ≥ 0
    let (mirror_index, mirror_fraction) = if fraction == 0 {
        (last, 0)
    } else {
        // fraction ≠ 0 implies r < 9000, so i ≤ 179 and 180 − i ≥ 1.
        (last.saturating_sub(1), TABLE_STEP_CDEG.wrapping_sub(fraction))
    };
    (interpolate(table, index, fraction), interpolate(table, mirror_index, mirror_fraction))
}

/// `(sin α, cos α)` as magnitudes and signs.
pub(crate) fn sin_cos<T: SineTable + ?Sized>(table: &T, angle_cdeg: i16) -> (SignedQ15, SignedQ15) {
    let turn = normalise_turn(angle_cdeg);
    // Quadrant q and the angle r into it, 0 ≤ r < 9000, by comparisons (no division).
    let (quadrant, r) = if turn < QUARTER_CDEG {
        (0u8, turn)
    } else if turn < HALF_TURN_CDEG {
        (1, turn.wrapping_sub(QUARTER_CDEG))
    } else if turn < THREE_QUARTERS_CDEG {
        (2, turn.wrapping_sub(HALF_TURN_CDEG))
    } else {
        (3, turn.wrapping_sub(THREE_QUARTERS_CDEG))
    };
    let (rising, falling) = quarter_pair(table, r);
    // sin: +rising, +falling, −rising, −falling; cos: +falling, −rising, −falling, +rising.
    let (sin, cos) = match quadrant {
        0 => ((rising, false), (falling, false)),
        1 => ((falling, false), (rising, true)),
        2 => ((rising, true), (falling, true)),
        _ => ((falling, true), (rising, false)),
    };
    (
        SignedQ15 { magnitude: sin.0, negative: sin.1 },
        SignedQ15 { magnitude: cos.0, negative: cos.1 },
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    fn oracle_q15(angle_cdeg: i16, cosine: bool) -> f64 {
        let radians = (f64::from(angle_cdeg) / 100.0).to_radians();
        (if cosine { radians.cos() } else { radians.sin() }) * 32768.0
    }

    #[test]
    fn table_should_match_rounded_f64_sine() {
        for (k, &entry) in QUARTER_SINE_Q15.iter().enumerate() {
            let exact = ((k as f64) * 0.5).to_radians().sin() * 32768.0;
            assert_eq!(f64::from(entry), exact.round(), "entry {k}");
        }
    }

    #[test]
    fn mul_u16_wide_should_multiply_exactly() {
        for a in (0..=u16::MAX).step_by(251).chain([u16::MAX, 255, 256, 32_768]) {
            for b in (0..=u16::MAX).step_by(257).chain([u16::MAX, 255, 256, 5243]) {
                assert_eq!(mul_u16_wide(a, b), u32::from(a) * u32::from(b), "{a}·{b}");
            }
        }
    }

    #[test]
    fn div50_floor_should_be_exact_up_to_its_bound() {
        for value in 0..=43_690u16 {
            assert_eq!(div50_floor(value), value / 50, "{value}");
        }
        // And the bound is tight: the first value past it is wrong.
        assert_ne!(div50_floor(43_699), 43_699 / 50);
    }

    #[test]
    fn sine_should_stay_within_the_stated_error_for_every_angle() {
        let mut worst = 0.0f64;
        for angle in i16::MIN..=i16::MAX {
            let sin_error = (f64::from(sin_q15_round(angle)) - oracle_q15(angle, false)).abs();
            let cos_error = (f64::from(cos_q15_round(angle)) - oracle_q15(angle, true)).abs();
            worst = worst.max(sin_error).max(cos_error);
        }
        assert!(worst <= 1.19, "worst error {worst} units of 2^-15");
        // The bound is what the code reaches, not a loose guess.
        assert!(worst > 1.18, "worst error {worst} units of 2^-15");
    }

    #[test]
    fn sine_and_cosine_should_keep_the_unit_circle() {
        let mut worst = 0.0f64;
        for angle in -18_000i16..=18_000 {
            let (sin, cos) = (f64::from(sin_q15_round(angle)), f64::from(cos_q15_round(angle)));
            worst = worst.max(((sin * sin + cos * cos) / f64::from(1u32 << 30) - 1.0).abs());
        }
        assert!(worst <= 8.2e-5, "{worst}");
        assert!(worst > 8.1e-5, "{worst}");
    }

    #[test]
    fn sine_should_be_exact_at_the_axes() {
        for (angle, sin, cos) in [
            (0, 0, ONE_Q15),
            (9000, ONE_Q15, 0),
            (18_000, 0, -ONE_Q15),
            (-18_000, 0, -ONE_Q15),
            (-9000, -ONE_Q15, 0),
            (27_000, -ONE_Q15, 0),
            (3000, ONE_Q15 / 2, 28_378),
        ] {
            assert_eq!((sin_q15_round(angle), cos_q15_round(angle)), (sin, cos), "{angle}");
        }
    }

    #[test]
    fn sine_should_be_odd_and_cosine_even() {
        for angle in -18_000i16..=18_000 {
            assert_eq!(sin_q15_round(angle), -sin_q15_round(-angle), "{angle}");
            assert_eq!(cos_q15_round(angle), cos_q15_round(-angle), "{angle}");
        }
    }

    #[test]
    fn normalise_should_fold_into_one_turn() {
        assert_eq!(normalise_cdeg(0), 0);
        assert_eq!(normalise_cdeg(18_000), 18_000);
        assert_eq!(normalise_cdeg(-18_000), 18_000);
        assert_eq!(normalise_cdeg(18_001), -17_999);
        assert_eq!(normalise_cdeg(i16::MIN), 3232);
        assert_eq!(normalise_cdeg(i16::MAX), -3233);
        assert_eq!(normalise_turn(-1), 35_999);
        for angle in i16::MIN..=i16::MAX {
            let folded = normalise_cdeg(angle);
            assert!((-17_999..=18_000).contains(&folded));
            assert_eq!((i32::from(angle) - i32::from(folded)).rem_euclid(36_000), 0);
            assert_eq!(sin_q15_round(angle), sin_q15_round(folded), "{angle}");
        }
    }
}
