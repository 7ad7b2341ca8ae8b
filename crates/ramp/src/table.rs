//! Setup: the support points of the interval-versus-step curve of the acceleration phase.
//!
//! # Method
//!
//! Each [`Profile`] is a rate curve over the ramp time `t = u·T`, `u ∈ [0, 1]`, written with
//! a dimensionless shape: the rate `n(u) = n_s + Δ·s(u)` (`Δ = n_0 − n_s`) and the distance
//! `x(u) = J·(α·u + (1 − α)·Â(u))`, where `J` is the length of the ramp in steps, `Â` the
//! area under `s` as a fraction of its total and `α = n_s / n̄` the share of the distance
//! that the start-stop rate alone would cover (`n̄` is the mean rate over the ramp):
//!
//! | profile | `s(u)` | `Â(u)` | `n̄` | `T` |
//! |---|---|---|---|---|
//! | linear | `u` | `u²` | `(n_s + n_0)/2` | `Δ/a` |
//! | S-curve | `3u² − 2u³` | `2u³ − u⁴` | `(n_s + n_0)/2` | `1.5·Δ/a` |
//! | exponential | `1 − e^{−5u}` | `(5u − s) / (5·A)` | `n_s + Δ·A` | `5τ` |
//!
//! with `A = 1 − (1 − e^{−5})/5` and `J = T·n̄`. The support points are placed by distance:
//!
//! 1. The first interior point is step 1, so that the chord from `(0, c_s)` does not have to
//!    stand for the steep start of a ramp from a low start-stop rate.
//! 2. The others are spaced geometrically in `x + x_0` up to `J`, with `x_0 = n_s²/(2·a_0)`
//!    for the acceleration `a_0` (the peak `a` of the linear ramp and the S-curve, `Δ/τ` at
//!    the start of the exponential): the distance a ramp with that acceleration would need
//!    from standstill to `n_s`. For the
//!    linear ramp, `c ∝ 1/√(x + x_0)`, so this is a geometric spacing of the intervals, the
//!    same ratio for every segment; the other ramps bend most near their start too. The
//!    logarithms are Mitchell's piecewise-linear ones: only the spacing depends on them.
//! 3. At each chosen step `k`, a bisection on `u` finds where the curve is at `x = k + ½`,
//!    and the point's interval is the one at the rate there: the midpoint-rule estimate of the
//!    time from step `k` to `k + 1`. Points that land on a step already taken are dropped.
//!    The last point is `(J, c_0)`.
//!
//! # Precision
//!
//! Near the start a fraction of a step changes the rate most, and `x` is a small difference
//! of large terms, so `Â` and the weighted sum are kept in Q32, and the exponential's `Â` at
//! `5u < 1` comes from the series of `e^{−v} − 1 + v`, not from a difference of exponentials.
//!
//! # Cost
//!
//! No `u64`: wide products go through [`mul_div_floor`] and [`mul_q16`]. Sixteen evaluations
//! of the curve per support point, each a few 16×16-bit products (more for the exponential).

use crate::fixed::{
    ONE_Q16, div_ceil, exp2_mitchell, high_half, log2_mitchell_q16, low_half, min, mul_div_floor,
    mul_fraction, mul_q16, mul_q32, mul16,
};
use crate::{MAX_RATE_STEPS_PER_S, Params, PlanError, Profile};

/// `round(A · 2^16)` with `A = 1 − (1 − e^{−5})/5`, the exponential ramp's mean rate fraction.
const EXP_AREA_Q16: u16 = 52_517;
/// `round((1/A − 1) · 2^16)`: `Â = a + a·(1/A − 1)` for an area `a`.
const EXP_AREA_EXCESS_Q16: u16 = 16_246;
/// `round(2^16 / 5)`.
const ONE_FIFTH_Q16: u16 = 13_107;
/// `round(2^16 / (5·A))`.
const EXP_AREA_SCALE_Q16: u16 = 16_356;
/// `round(e^{−1} · 2^16)`.
const EXP_MINUS_ONE_Q16: u16 = 24_109;
/// `round(2^16 / k!)` for `k = 2 ..= 7`: the series `(e^{−w} − 1 + w)/w² = Σ (−w)^j/(j + 2)!`.
const FACTORIALS_Q16: [u16; 6] = [32_768, 10_923, 2731, 546, 91, 13];

/// What the per-step walk needs of one segment of the table, from support point `i` to `i+1`.
///
/// The entry of the last support point holds only its `start` (`J`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub(crate) struct Segment {
    /// `k_i`: ramp index where the segment starts, strictly increasing from 0.
    pub(crate) start: u16,
    /// `q = D / L` with `D = c_i − c_{i+1}` and `L = k_{i+1} − k_i`.
    pub(crate) quotient: u16,
    /// `r = D mod L`.
    pub(crate) remainder: u16,
}

/// The ends of a built table.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Ends {
    /// `c_s`.
    pub(crate) start_interval: u16,
    /// `c_0`, or `c_s` for a flat table.
    pub(crate) cruise_interval: u16,
    /// Index of the last support point.
    pub(crate) last_point: u8,
    /// `J`, the last point's ramp index.
    pub(crate) ramp_steps: u16,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Shape {
    Linear,
    SCurve,
    Exponential,
}

/// A profile with its parameters in the units its evaluation needs.
#[derive(Debug, Clone, Copy)]
struct Curve {
    shape: Shape,
    start_rate: u32,
    /// `Δ = n_0 − n_s >= 1`.
    span: u32,
    /// `α` in Q16, below one.
    start_share_q16: u16,
    /// `J` in Q8 steps, below `2^24`.
    length_q8: u32,
}

/// `(e^{−w} − 1 + w) / w²` in Q16 for `w < 1` in Q16, by Horner's scheme to `w⁵/7!`.
///
/// # Rounding
///
/// Each product down; the truncated rest is below `w⁶/8! < 2^-15`. Every partial sum is
/// positive for `w < 1`, so the subtractions do not wrap.
const fn exp_series_q16(w: u16) -> u16 {
    let [c2, c3, c4, c5, c6, c7] = FACTORIALS_Q16;
    let mut sum = c6.wrapping_sub(mul_fraction(w, c7));
    sum = c5.wrapping_sub(mul_fraction(w, sum));
    sum = c4.wrapping_sub(mul_fraction(w, sum));
    sum = c3.wrapping_sub(mul_fraction(w, sum));
    c2.wrapping_sub(mul_fraction(w, sum))
}

impl Curve {
    /// `(s, x)` at time `u` (Q16): the rate fraction in Q16 and the distance in Q8 steps.
    ///
    /// # Rounding
    ///
    /// Down throughout; `x` is monotone in `u` up to the rounding of the last product.
    #[inline(always)]
    const fn at(&self, time: u16) -> (u16, u32) {
        let (rise, area_q32) = match self.shape {
            Shape::Linear => (time, mul16(time, time)),
            Shape::SCurve => {
                // s = 3u² − 2u³ <= 1; Â = 2u³ − u⁴ = u³ + (u³ − u⁴) < 1 for u < 1.
                let square_q32 = mul16(time, time);
                let cube_q32 = mul_q16(square_q32, time);
                let square = high_half(square_q32) as u32;
                let rise = (square << 1)
                    .wrapping_add(square)
                    .wrapping_sub((high_half(cube_q32) as u32) << 1);
                let area = cube_q32.wrapping_add(cube_q32.wrapping_sub(mul_q16(cube_q32, time)));
                // s(u) <= 1 may round to one, which Q16 holds as 2^16 − 1.
                (low_half(min(rise, 0xFFFF)), area)
            }
            Shape::Exponential => {
                // v = 5u = whole + w with w < 1: e^{−w} = 1 − w + w²·series(w).
                let v = (time as u32).wrapping_mul(5);
                let [low, high, whole, _] = v.to_le_bytes();
                let w = u16::from_le_bytes([low, high]);
                let bend_q32 = mul_q16(mul16(w, w), exp_series_q16(w));
                if whole == 0 {
                    // s = 1 − e^{−w} = w − w²·series; 5A = v − s = w²·series.
                    let rise = high_half(((w as u32) << 16).wrapping_sub(bend_q32));
                    (rise, mul_q16(bend_q32, EXP_AREA_SCALE_Q16))
                } else {
                    // e^{−v} = e^{−w}·e^{−1}^whole, at least e^{−5} > 0 in Q16.
                    let mut decay =
                        ONE_Q16.wrapping_sub(w as u32).wrapping_add(high_half(bend_q32) as u32);
                    let mut left = whole;
                    while left != 0 {
                        decay = mul_q16(decay, EXP_MINUS_ONE_Q16);
                        left = left.wrapping_sub(1);
                    }
                    let rise = ONE_Q16.wrapping_sub(decay);
                    // A = (v − s)/5 <= A_total = 52 517 in Q16, and Â = A·(1 + excess) in Q32:
                    // A·2^16 + A·16 246 < 2^32.
                    let area = low_half(mul_q16(v.wrapping_sub(rise), ONE_FIFTH_Q16));
                    let area_q32 =
                        ((area as u32) << 16).wrapping_add(mul16(area, EXP_AREA_EXCESS_Q16));
                    (low_half(rise), area_q32)
                }
            }
        };
        // x / J = α·u + (1 − α)·Â in Q32: at most α·2^16 + (2^16 − 1 − α)·2^16 < 2^32.
        let rest = u16::MAX.wrapping_sub(self.start_share_q16);
        let share_q32 = mul16(self.start_share_q16, time).wrapping_add(mul_q16(area_q32, rest));
        (rise, mul_q32(self.length_q8, share_q32))
    }

    /// The rate where the curve has made `distance` steps (Q8), by bisection on `u`.
    ///
    /// # Rounding
    ///
    /// The rate at the largest `u` (Q16) with `x(u) < distance`; the rate fraction and the
    /// product with `Δ` round down.
    #[inline(never)]
    const fn rate_at(&self, distance_q8: u32) -> u32 {
        let mut time: u16 = 0;
        let mut rise: u16 = 0;
        let mut bit: u16 = 1 << 15;
        while bit != 0 {
            let trial = time | bit;
            let (trial_rise, trial_distance_q8) = self.at(trial);
            if trial_distance_q8 < distance_q8 {
                time = trial;
                rise = trial_rise;
            }
            bit >>= 1;
        }
        // n_s + Δ·s <= n_0 <= 2^20.
        self.start_rate.wrapping_add(mul_q16(self.span, rise))
    }
}

/// Validates `params` and fills `segments` with the table. Every check comes before the first
/// write, so on an error `segments` is unchanged.
///
/// # Errors
///
/// See [`Planner::try_new`](crate::Planner::try_new).
pub(crate) const fn build<const N: usize>(
    params: &Params,
    segments: &mut [Segment; N],
) -> Result<Ends, PlanError> {
    if N < 2 {
        return Err(PlanError::TooFewSupportPoints);
    }
    if N > u8::MAX as usize {
        return Err(PlanError::TooManySupportPoints);
    }
    let timer_hz = params.timer_hz;
    if timer_hz == 0 {
        return Err(PlanError::ZeroTimerFrequency);
    }
    let start_rate = params.start_stop_rate_steps_per_s;
    let target_rate = params.target_rate_steps_per_s;
    if start_rate == 0 || target_rate == 0 {
        return Err(PlanError::ZeroRate);
    }
    let Some(span) = target_rate.checked_sub(start_rate) else {
        return Err(PlanError::StartRateAboveTarget);
    };
    if target_rate > MAX_RATE_STEPS_PER_S {
        return Err(PlanError::RateTooHigh);
    }
    if target_rate > timer_hz {
        return Err(PlanError::IntervalTooShort);
    }
    let (shape, steepness) = match params.profile {
        Profile::Linear { accel_steps_per_s2 } => (Shape::Linear, accel_steps_per_s2),
        Profile::SCurve { accel_steps_per_s2 } => (Shape::SCurve, accel_steps_per_s2),
        Profile::Exponential { tau_ms } => (Shape::Exponential, tau_ms as u32),
    };
    if steepness == 0 {
        return Err(match shape {
            Shape::Exponential => PlanError::ZeroTimeConstant,
            Shape::Linear | Shape::SCurve => PlanError::ZeroAcceleration,
        });
    }
    // Rates are non-zero and at most the timer frequency: c_0 <= c_s.
    let start_interval = div_ceil(timer_hz, start_rate);
    if start_interval > u16::MAX as u32 {
        return Err(PlanError::IntervalTooLong);
    }
    let start_interval = low_half(start_interval);
    let cruise_interval = low_half(div_ceil(timer_hz, target_rate));
    // Until the curve is known to be longer than a step: flat, c_0 = c_s.
    let mut ends =
        Ends { start_interval, cruise_interval: start_interval, last_point: 0, ramp_steps: 0 };
    let flat = start_interval == cruise_interval;
    // Twice the mean rate n̄ (< 2^22), J·256 = T·n̄·256 as (x, y, divisor) of x·y/divisor, and
    // the acceleration at the start. Rates are at most 2^20, so no operand overflows.
    let double_mean = start_rate.wrapping_add(target_rate);
    let (double_mean, length, start_acceleration) = match shape {
        Shape::Linear => (double_mean, (span, double_mean << 7, steepness), steepness),
        Shape::SCurve => {
            (double_mean, ((span << 1).wrapping_add(span), double_mean << 6, steepness), steepness)
        }
        Shape::Exponential => {
            // T·n̄·256 = τ_ms/200 · n̄ · 256 = τ_ms · 2n̄ · 16/25; a_0 = Δ/τ, at least 1.
            let double_mean = start_rate.wrapping_add(mul_q16(span, EXP_AREA_Q16)) << 1;
            let start_acceleration = match span.wrapping_mul(1000).checked_div(steepness) {
                Some(0) | None => 1,
                Some(acceleration) => acceleration,
            };
            (double_mean, (double_mean << 4, steepness, 25), start_acceleration)
        }
    };
    // A flat table has no length to check.
    let length_q8 = if flat { 0 } else { mul_div_floor(length.0, length.1, length.2) };
    if length_q8 >= 1 << 24 {
        return Err(PlanError::RampTooLong);
    }
    // Every check is done: the table is written from here on, from zero (so that a rebuilt
    // planner equals a new one).
    *segments = [Segment { start: 0, quotient: 0, remainder: 0 }; N];
    let ramp_steps = high_half(length_q8 << 8);
    if ramp_steps == 0 {
        return Ok(ends);
    }
    ends.cruise_interval = cruise_interval;
    // α = 2n_s / 2n̄ < 1 because n_0 > n_s; x_0 = n_s²·128/a_0 in Q8 (at most 2^30).
    let start_share_q16 = low_half(mul_div_floor(start_rate, 1 << 17, double_mean));
    let offset_q8 = min(mul_div_floor(start_rate, start_rate << 7, start_acceleration), 1 << 30);
    let curve = Curve { shape, start_rate, span, start_share_q16, length_q8 };

    // Step 1, then the geometric grid in x + x_0 from 1.5 to J (Q8; x_0 + J < 2^31).
    let low = log2_mitchell_q16(offset_q8.wrapping_add(3 << 7));
    let high = log2_mitchell_q16(offset_q8.wrapping_add(length_q8));
    // N − 2 >= 0 interior candidates (2 <= N <= 255: the low byte is N), spaced over
    // high − low >= 0 (the logarithm is monotone).
    let interior = N.to_le_bytes()[0].wrapping_sub(2) as u32;
    let spacing = match high.wrapping_sub(low).checked_div(interior) {
        Some(spacing) => spacing,
        None => 0,
    };
    let mut position = low;
    let mut step: u16 = 1;
    let mut last_step: u16 = 0;
    let mut last_interval = start_interval;
    let mut count: u8 = 0;
    let mut left = interior;
    loop {
        // After the interior candidates, the last point (J, c_0).
        let done = left == 0 || step >= ramp_steps;
        if done {
            step = ramp_steps;
        }
        // J is above every interior step, so the last point is always written.
        if step > last_step {
            let interval = if done {
                cruise_interval
            } else {
                // The rate at x = k + ½ is at least n_s >= 1, so the interval is at most c_s;
                // it is kept within c_0 ..= the previous interval (monotone).
                let rate = curve.rate_at(((step as u32) << 8) | 1 << 7);
                let interval = low_half(div_ceil(timer_hz, rate));
                if interval < cruise_interval {
                    cruise_interval
                } else if interval > last_interval {
                    last_interval
                } else {
                    interval
                }
            };
            // Close the segment from the previous point, then open one at `step`. The steps
            // increase strictly and the intervals do not: length >= 1, drop >= 0; at most
            // N − 1 points follow the first, so both indices are below N.
            // Each segment is written once, whole: its start is the previous point.
            let length = step.wrapping_sub(last_step);
            let drop = last_interval.wrapping_sub(interval);
            let quotient = match drop.checked_div(length) {
                Some(quotient) => quotient,
                None => 0,
            };
            if (count as usize) < N {
                segments[count as usize] = Segment {
                    start: last_step,
                    quotient,
                    remainder: match drop.checked_rem(length) {
                        Some(remainder) => remainder,
                        None => 0,
                    },
                };
            }
            count = count.wrapping_add(1);
            last_step = step;
            last_interval = interval;
        }
        if done {
            break;
        }
        left = left.wrapping_sub(1);
        position = position.wrapping_add(spacing);
        step = high_half(exp2_mitchell(position).saturating_sub(offset_q8) << 8);
    }
    // The last point, J (at most N − 1 points follow the first).
    if (count as usize) < N {
        segments[count as usize] = Segment { start: last_step, quotient: 0, remainder: 0 };
    }
    ends.last_point = count;
    ends.ramp_steps = last_step;
    Ok(ends)
}

/// Fills `segments` with the table whose support points are in `points` — `(k_i, c_i)` from
/// `(0, c_s)` to `(J, c_0)`, four little-endian bytes each (`k: u16, c: u16`), as
/// [`SupportPoint::to_le_bytes`](crate::SupportPoint::to_le_bytes) writes them — for a planner
/// whose setup ran elsewhere (on a host, with [`build`]): the same segments, so the same steps.
/// Every check comes before the first write.
///
/// # Errors
///
/// [`PlanError::TooFewSupportPoints`] for no point (or a length that is not a multiple of 4),
/// [`PlanError::TooManySupportPoints`] for more than `N`, [`PlanError::BadSupportPoints`]
/// unless the ramp indices rise strictly from 0 and the intervals never rise,
/// [`PlanError::ZeroRate`] for an interval of 0.
pub(crate) fn from_points<const N: usize>(
    points: &[u8],
    segments: &mut [Segment; N],
) -> Result<Ends, PlanError> {
    let point = |index: usize| match points
        .get(index.wrapping_mul(4)..index.wrapping_mul(4).wrapping_add(4))
    {
        Some(&[k0, k1, c0, c1]) => (u16::from_le_bytes([k0, k1]), u16::from_le_bytes([c0, c1])),
        _ => (0, 0),
    };
    let count = points.len() / 4;
    if count == 0 || points.len() % 4 != 0 {
        return Err(PlanError::TooFewSupportPoints);
    }
    if count > N || N > u8::MAX as usize {
        return Err(PlanError::TooManySupportPoints);
    }
    let (first_step, start_interval) = point(0);
    let (_, cruise_interval) = point(count.wrapping_sub(1));
    if cruise_interval == 0 {
        return Err(PlanError::ZeroRate);
    }
    if first_step != 0 {
        return Err(PlanError::BadSupportPoints);
    }
    let mut index = 1;
    while index < count {
        let (step, interval) = point(index);
        let (before_step, before_interval) = point(index.wrapping_sub(1));
        if step <= before_step || interval > before_interval {
            return Err(PlanError::BadSupportPoints);
        }
        index = index.wrapping_add(1);
    }
    // Each segment: its start k_i and its drop per step, D = c_i − c_{i+1} over L = k_{i+1} − k_i
    // (L >= 1, D >= 0 as checked); the last point's entry holds its start only, the rest zeros.
    let mut index = 0;
    while index < N {
        let (step, interval) = point(index);
        let (next_step, next_interval) = point(index.wrapping_add(1));
        let inner = index.wrapping_add(1) < count;
        let length = next_step.wrapping_sub(step);
        let drop = interval.wrapping_sub(next_interval);
        segments[index] = Segment {
            start: step,
            quotient: if inner { drop.checked_div(length).unwrap_or(0) } else { 0 },
            remainder: if inner { drop.checked_rem(length).unwrap_or(0) } else { 0 },
        };
        index = index.wrapping_add(1);
    }
    let (ramp_steps, _) = point(count.wrapping_sub(1));
    Ok(Ends {
        start_interval,
        cruise_interval,
        last_point: count.wrapping_sub(1).to_le_bytes()[0],
        ramp_steps,
    })
}

/// The curve of `params` (for the tests).
#[cfg(test)]
fn curve_of(params: &Params) -> Curve {
    let mut segments = [Segment::default(); 2];
    build(params, &mut segments).unwrap();
    let (shape, steepness) = match params.profile {
        Profile::Linear { accel_steps_per_s2 } => (Shape::Linear, accel_steps_per_s2),
        Profile::SCurve { accel_steps_per_s2 } => (Shape::SCurve, accel_steps_per_s2),
        Profile::Exponential { tau_ms } => (Shape::Exponential, u32::from(tau_ms)),
    };
    let start_rate = params.start_stop_rate_steps_per_s;
    let span = params.target_rate_steps_per_s.wrapping_sub(start_rate);
    let double_mean = match shape {
        Shape::Exponential => start_rate.wrapping_add(mul_q16(span, EXP_AREA_Q16)) << 1,
        _ => start_rate.wrapping_add(params.target_rate_steps_per_s),
    };
    let length_q8 = match shape {
        Shape::Linear => mul_div_floor(span, double_mean << 7, steepness),
        Shape::SCurve => mul_div_floor(span.wrapping_mul(3), double_mean << 6, steepness),
        Shape::Exponential => mul_div_floor(double_mean << 4, steepness, 25),
    };
    let start_share_q16 = u16::try_from(mul_div_floor(start_rate, 1 << 17, double_mean)).unwrap();
    Curve { shape, start_rate, span, start_share_q16, length_q8 }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn params(profile: Profile) -> Params {
        Params {
            profile,
            start_stop_rate_steps_per_s: 200,
            target_rate_steps_per_s: 2000,
            timer_hz: 250_000,
        }
    }

    fn table(profile: Profile) -> (Vec<Segment>, Ends) {
        let mut segments = [Segment::default(); 12];
        let ends = build(&params(profile), &mut segments).unwrap();
        (segments[..=usize::from(ends.last_point)].to_vec(), ends)
    }

    #[test]
    fn constants_should_match_their_formulas() {
        let q16 = |value: f64| (value * 65_536.0).round();
        let area = 1.0 - (1.0 - (-5f64).exp()) / 5.0;
        assert_eq!(f64::from(EXP_AREA_Q16), q16(area));
        assert_eq!(f64::from(EXP_AREA_EXCESS_Q16), q16(1.0 / area - 1.0));
        assert_eq!(f64::from(ONE_FIFTH_Q16), q16(0.2));
        assert_eq!(f64::from(EXP_AREA_SCALE_Q16), q16(1.0 / (5.0 * area)));
        assert_eq!(f64::from(EXP_MINUS_ONE_Q16), q16((-1f64).exp()));
        let mut factorial = 1.0;
        for (index, term) in FACTORIALS_Q16.iter().enumerate() {
            factorial *= (index + 2) as f64;
            assert_eq!(f64::from(*term), q16(1.0 / factorial));
        }
    }

    #[test]
    fn exp_series_should_match_f64() {
        for w in (1u16..u16::MAX).step_by(101) {
            let x = f64::from(w) / 65_536.0;
            let exact = ((-x).exp() - 1.0 + x) / (x * x);
            let got = f64::from(exp_series_q16(w)) / 65_536.0;
            assert!((got - exact).abs() < 1e-4, "{w}: {got} {exact}");
        }
    }

    #[test]
    fn ramp_length_should_match_the_closed_forms() {
        // (2000² − 200²) / (2·4000) = 495 steps.
        let (segments, _) = table(Profile::Linear { accel_steps_per_s2: 4000 });
        assert_eq!(segments.last().unwrap().start, 495);
        // T = 1.5·1800/4000 = 0.675 s; x = T·(n_s + Δ/2) = 742.5 steps.
        let (segments, _) = table(Profile::SCurve { accel_steps_per_s2: 4000 });
        assert_eq!(segments.last().unwrap().start, 742);
        // x = τ·(n_0·5 − Δ·(1 − e^{−5})) = 0.1 · (10000 − 1787.87) = 821.2 steps.
        let (segments, _) = table(Profile::Exponential { tau_ms: 100 });
        assert_eq!(segments.last().unwrap().start, 821);
    }

    #[test]
    fn curves_should_match_the_closed_forms() {
        for profile in [
            Profile::Linear { accel_steps_per_s2: 4000 },
            Profile::SCurve { accel_steps_per_s2: 4000 },
            Profile::Exponential { tau_ms: 100 },
        ] {
            let curve = curve_of(&params(profile));
            type Shape = fn(f64) -> f64;
            let (duration, rise, area): (f64, Shape, Shape) = match profile {
                Profile::Linear { .. } => (0.45, |u| u, |u| u * u / 2.0),
                Profile::SCurve { .. } => {
                    (0.675, |u| 3.0 * u * u - 2.0 * u.powi(3), |u| u.powi(3) - u.powi(4) / 2.0)
                }
                Profile::Exponential { .. } => {
                    (0.5, |u| 1.0 - (-5.0 * u).exp(), |u| u - (1.0 - (-5.0 * u).exp()) / 5.0)
                }
            };
            for time in
                (0..u16::MAX).step_by(997).chain([1, 3, 100, 13_107, 13_108, 65_534, 65_535])
            {
                let u = f64::from(time) / 65_536.0;
                let (got_rise, got_distance) = curve.at(time);
                let distance = duration * (200.0 * u + 1800.0 * area(u));
                assert!((f64::from(got_rise) / 65_536.0 - rise(u)).abs() < 1e-4, "{profile:?} {u}");
                // Within a hundredth of a step near the start, a thousandth of the ramp later.
                let tolerance = (distance * 1e-3).max(0.01);
                assert!(
                    (f64::from(got_distance) / 256.0 - distance).abs() < tolerance,
                    "{profile:?} u={u}: {} {distance}",
                    f64::from(got_distance) / 256.0
                );
            }
        }
    }

    #[test]
    fn build_should_place_points_densely_where_the_curve_bends() {
        let (segments, ends) = table(Profile::Linear { accel_steps_per_s2: 4000 });
        assert_eq!(segments.len(), 12);
        assert_eq!(segments[0].start, 0);
        assert_eq!(ends.start_interval, 1250);
        assert_eq!(ends.cruise_interval, 125);
        // The first point is the first step; the segments grow towards the top.
        assert_eq!(segments[1].start, 1);
        assert!(segments[2].start - segments[1].start < segments[11].start - segments[10].start);
        for window in segments.windows(2) {
            assert!(window[0].start < window[1].start);
        }
    }

    #[test]
    fn build_should_use_one_point_without_room_to_ramp() {
        let mut flat = params(Profile::Linear { accel_steps_per_s2: 4000 });
        flat.target_rate_steps_per_s = 200;
        let mut segments = [Segment::default(); 11];
        let ends = build(&flat, &mut segments).unwrap();
        assert_eq!(ends.last_point, 0);
        assert_eq!(ends.start_interval, 1250);
        assert_eq!(ends.cruise_interval, 1250);
    }
}
