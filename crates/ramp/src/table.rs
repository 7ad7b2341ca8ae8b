//! Setup: the support points of the interval-versus-step curve of the acceleration phase.
//!
//! # Method
//!
//! Each [`Profile`] is a rate curve `n(t)` over the ramp time, parameterised by `u ∈ [0, 1]`
//! (Q16.16, `u = t / T`; for the exponential ramp `t = 5τ·u`). [`Shape::eval`] returns, for a
//! `u`, the distance travelled `x(u)` (steps, Q24.8, from the closed-form integral of `n`) and
//! the rate `n(u)` (steps per second, Q.8). A support point is `(k, c)` with `k = floor(x)` and
//! `c = ceil(timer_hz / n)`: the interval the planner uses at ramp step `k`.
//!
//! The points are placed adaptively: start with the two ends `(0, c_s)` and `(J, c_0)`, then
//! repeatedly split the segment whose chord is furthest (relatively) from the curve at the
//! segment's time midpoint, until the planner's table is full or every chord is within one
//! tick. So the points crowd where the curve bends: near the start of a linear ramp, at both
//! ends of the S-curve.
//!
//! # Cost
//!
//! About `2·POINTS` evaluations of the curve (more when a time midpoint rounds onto an
//! existing step and is bisected further), each a handful of `u64` multiplications and one
//! or two `u64` divisions; the exponential profile adds up to 19 `u64` products per evaluation.

use crate::fixed::{ONE_Q31, div_ceil, exp_neg_q31};
use crate::{MAX_RATE_STEPS_PER_S, Params, PlanError, Profile};

/// One in Q16.16: the end of the ramp parameter `u`.
pub(crate) const UNIT_Q16: u32 = 1 << 16;

/// Where in its time span a segment is probed for a split, in quarters: only the middle. (Also
/// probing ¼ and ¾ improved the worst deviation by well under a percentage point, at 2.5 times
/// the setup cost.)
const PROBES: [u32; 1] = [2];

/// The exponential ramp is cut at `t = EXP_HORIZON_TAU · τ`.
const EXP_HORIZON_TAU: u32 = 5;

/// A profile with its parameters in the units its evaluation needs.
#[derive(Debug, Clone, Copy)]
pub(crate) enum Shape {
    Linear { start: u64, delta: u64, accel: u64 },
    SCurve { start: u64, delta: u64, accel: u64 },
    Exponential { target: u64, delta: u64, tau_ms: u64 },
}

impl Shape {
    pub(crate) fn from_params(params: &Params) -> Result<Self, PlanError> {
        let start = u64::from(params.start_stop_rate_steps_per_s);
        let target = u64::from(params.target_rate_steps_per_s);
        let delta = target.checked_sub(start).ok_or(PlanError::StartRateAboveTarget)?;
        Ok(match params.profile {
            Profile::Linear { accel_steps_per_s2: 0 }
            | Profile::SCurve { accel_steps_per_s2: 0 } => {
                return Err(PlanError::ZeroAcceleration);
            }
            Profile::Exponential { tau_ms: 0 } => return Err(PlanError::ZeroTimeConstant),
            Profile::Linear { accel_steps_per_s2 } => {
                Self::Linear { start, delta, accel: u64::from(accel_steps_per_s2) }
            }
            Profile::SCurve { accel_steps_per_s2 } => {
                Self::SCurve { start, delta, accel: u64::from(accel_steps_per_s2) }
            }
            Profile::Exponential { tau_ms } => {
                Self::Exponential { target, delta, tau_ms: u64::from(tau_ms) }
            }
        })
    }

    /// The ramp duration `T` in seconds as a fraction `(numerator, denominator)`: `u = t / T`.
    fn duration_s(self) -> (u64, u64) {
        match self {
            Self::Linear { delta, accel, .. } => (delta, accel),
            // Δ <= 2^20 and a <= 2^32: no product wraps.
            Self::SCurve { delta, accel, .. } => (delta.wrapping_mul(3), accel.wrapping_mul(2)),
            Self::Exponential { tau_ms, .. } => {
                (tau_ms.wrapping_mul(u64::from(EXP_HORIZON_TAU)), 1000)
            }
        }
    }

    /// `(x, n)` at `u`: distance in Q.8 steps and rate in Q.8 steps per second.
    ///
    /// # Rounding
    ///
    /// Every product and quotient is floored; `x` and `n` are monotone in `u`.
    ///
    /// # Overflow
    ///
    /// Products wrap, and none can: with rates up to [`MAX_RATE_STEPS_PER_S`] (2^20, checked
    /// before), `u ≤ 2^16`, accelerations up to `u32::MAX` and `τ` up to `u16::MAX` ms, the
    /// largest product (`3Δ · (n_s·u + Δ·∫s)` of the S-curve) is below 2^59. Wrapping, not
    /// `checked_mul`: a checked 64-bit product is a 128-bit multiplication inline on AVR, and
    /// would multiply the flash size of the setup. Subtractions and divisions stay checked.
    ///
    /// # Errors
    ///
    /// `None` if a checked subtraction or division fails (not reachable for valid parameters).
    pub(crate) fn eval(self, u_q16: u32) -> Option<(u64, u64)> {
        let u = u64::from(u_q16.min(UNIT_Q16));
        match self {
            Self::Linear { start, delta, accel } => {
                // n − n_s = Δ·u; x = (n² − n_s²) / 2a = (n − n_s)(n + n_s) / 2a.
                let gain_q8 = delta.wrapping_mul(u) >> 8;
                let rate_q8 = (start << 8).checked_add(gain_q8)?;
                let sum_q8 = (start << 9).checked_add(gain_q8)?;
                let x_q8 = gain_q8.wrapping_mul(sum_q8).checked_div(accel.wrapping_mul(2 << 8))?;
                Some((x_q8, rate_q8))
            }
            Self::SCurve { start, delta, accel } => {
                // s(u) = 3u² − 2u³, ∫s = u³ − u⁴/2, T = 1.5·Δ / a.
                let u2 = u.wrapping_mul(u) >> 16;
                let u3 = u2.wrapping_mul(u) >> 16;
                let u4 = u3.wrapping_mul(u) >> 16;
                let shape = u2.wrapping_mul(3).checked_sub(u3.wrapping_mul(2))?;
                let area = u3.checked_sub(u4 >> 1)?;
                let rate_q8 = (start << 8).checked_add(delta.wrapping_mul(shape) >> 8)?;
                // x = T·(n_s·u + Δ·∫s) = 3Δ·(n_s·u + Δ·∫s) / 2a, with u and ∫s in Q16.
                let inner_q16 = start.wrapping_mul(u).checked_add(delta.wrapping_mul(area))?;
                let x_q8 = inner_q16
                    .wrapping_mul(delta.wrapping_mul(3))
                    .checked_div(accel.wrapping_mul(2 << 8))?;
                Some((x_q8, rate_q8))
            }
            Self::Exponential { target, delta, tau_ms } => {
                // v = t/τ; n = n_0 − Δ·e^{−v}; x = τ·(n_0·v − Δ·(1 − e^{−v})).
                let v_q16 = u.wrapping_mul(u64::from(EXP_HORIZON_TAU));
                let decay_q31 = exp_neg_q31(u32::try_from(v_q16).ok()?);
                let rate_q8 = (target << 8).checked_sub(delta.wrapping_mul(decay_q31) >> 23)?;
                let charged_q16 = delta.wrapping_mul(ONE_Q31.checked_sub(decay_q31)?) >> 15;
                let inner_q16 = target.wrapping_mul(v_q16).saturating_sub(charged_q16);
                let x_q8 = inner_q16.wrapping_mul(tau_ms).checked_div(1000 << 8)?;
                Some((x_q8, rate_q8))
            }
        }
    }
}

/// The interval for a Q.8 rate, `ceil(timer_hz · 256 / rate_q8)`, as ticks.
///
/// # Rounding
///
/// Up, so that the stepped rate never exceeds `rate`.
pub(crate) fn interval_ticks_ceil(timer_hz: u32, rate_q8: u64) -> Option<u64> {
    div_ceil(u64::from(timer_hz) << 8, rate_q8)
}

/// `floor(x_q8 / 256)`: the point's rate, taken at `x ∈ [k, k + 1)`, stands for the interval
/// from step `k` to step `k + 1` (midpoint rule when `x` is near `k + ½`).
fn steps_floor(x_q8: u64) -> u64 {
    x_q8 >> 8
}

/// A support point under construction.
#[derive(Debug, Clone, Copy, Default)]
struct Point {
    u_q16: u32,
    step: u16,
    interval_ticks: u16,
}

/// The best split of a segment: its point and its chord error (Q16 relative, 0 = none).
#[derive(Debug, Clone, Copy, Default)]
struct Candidate {
    point: Point,
    /// The bracket in time within which `point.step` stays the same.
    low: u32,
    high: u32,
    error_q16: u64,
}

/// The support points: `steps[i]` strictly increasing from 0, `intervals[i]` non-increasing
/// from `c_s` to `c_0`, `count` of them used (`1 ..= N`).
#[derive(Debug, Clone, Copy)]
pub(crate) struct Table<const N: usize> {
    pub(crate) steps: [u16; N],
    pub(crate) intervals: [u16; N],
    pub(crate) count: usize,
}

struct Builder {
    curve: Shape,
    timer_hz: u32,
    start_interval: u16,
    cruise_interval: u16,
}

impl Builder {
    fn point(&self, u_q16: u32) -> Result<Point, PlanError> {
        let (x_q8, rate_q8) = self.curve.eval(u_q16).ok_or(PlanError::Overflow)?;
        let step = u16::try_from(steps_floor(x_q8)).map_err(|_| PlanError::RampTooLong)?;
        let interval = interval_ticks_ceil(self.timer_hz, rate_q8).ok_or(PlanError::Overflow)?;
        // The rate lies in n_s ..= n_0, so the interval in c_0 ..= c_s; clamp the rounding.
        let interval =
            interval.clamp(u64::from(self.cruise_interval), u64::from(self.start_interval));
        Ok(Point { u_q16, step, interval_ticks: u16::try_from(interval).unwrap_or(u16::MAX) })
    }

    /// Moves `point` (whose step is `k`) in time to where the ramp has made `k + ½` steps, so
    /// that its interval is the midpoint-rule estimate of the time from step `k` to `k + 1`.
    ///
    /// Three Newton iterations on `x(u) = k + ½` with `dx/du = n·T`, kept inside
    /// `low ..= high` (the bracket in which the point's step is `k`).
    fn refine(&self, point: Point, low: u32, high: u32) -> Result<Point, PlanError> {
        let (duration_numerator, duration_denominator) = self.curve.duration_s();
        let target_q8 = (i64::from(point.step) << 8).wrapping_add(128);
        let mut u_q16 = point.u_q16;
        for _ in 0..3 {
            let (x_q8, rate_q8) = self.curve.eval(u_q16).ok_or(PlanError::Overflow)?;
            let x_q8 = i64::try_from(x_q8).map_err(|_| PlanError::Overflow)?;
            // |x − target| is below one step after the bisection; clamp for safety.
            let miss_q8 = target_q8.saturating_sub(x_q8).clamp(-1024, 1024);
            // du = Δx / (n·T), in Q16: Δx_q8 · 2^16 · T_den / (n_q8 · T_num).
            // |Δx_q8 · 2^16| <= 2^26 times T_den <= 2^33 (2·a of the S-curve), and
            // n_q8 <= 2^28 times T_num <= 2^22 (3Δ): both products are below 2^60.
            let numerator = (miss_q8 << 16).wrapping_mul(signed(duration_denominator)?);
            let denominator = signed(rate_q8.wrapping_mul(duration_numerator))?;
            let change = numerator.checked_div(denominator).unwrap_or(0);
            let moved =
                i64::from(u_q16).saturating_add(change).clamp(i64::from(low), i64::from(high));
            u_q16 = u32::try_from(moved).unwrap_or(u_q16);
        }
        let refined = self.point(u_q16)?;
        Ok(Point { step: point.step, ..refined })
    }

    /// The split point of the segment `a..b`: of the probes at [`PROBES`] of its time span
    /// (each bisected further in time until its step lies strictly inside), the one where the
    /// chord `a–b` is furthest from the curve, relatively; error 0 within a tick.
    fn candidate(&self, a: Point, b: Point) -> Result<Candidate, PlanError> {
        let mut best = Candidate::default();
        if b.step.saturating_sub(a.step) < 2 {
            return Ok(best);
        }
        // b.u > a.u, both <= 2^16: the quarter points cannot overflow.
        let span = b.u_q16.wrapping_sub(a.u_q16);
        for quarter in PROBES {
            let first = a.u_q16.wrapping_add((span >> 2).wrapping_mul(quarter));
            if let Some(candidate) = self.probe(a, b, first)? {
                if candidate.error_q16 > best.error_q16 {
                    best = candidate;
                }
            }
        }
        Ok(best)
    }

    /// Bisects in time from `first` until the point's step lies strictly between `a` and `b`.
    fn probe(&self, a: Point, b: Point, first: u32) -> Result<Option<Candidate>, PlanError> {
        let (mut low, mut high) = (a.u_q16, b.u_q16);
        let mut middle = first;
        loop {
            if middle <= low || middle >= high {
                return Ok(None);
            }
            let point = self.point(middle)?;
            if point.step <= a.step {
                low = middle;
            } else if point.step >= b.step {
                high = middle;
            } else {
                let error_q16 = chord_error_q16(a, b, point);
                return Ok(Some(Candidate { point, low, high, error_q16 }));
            }
            // low < high <= 2^16: no overflow.
            middle = low.wrapping_add(high) >> 1;
        }
    }
}

/// `value` as `i64`, [`PlanError::Overflow`] if it does not fit.
fn signed(value: u64) -> Result<i64, PlanError> {
    i64::try_from(value).map_err(|_| PlanError::Overflow)
}

/// The planner's interval at `point.step` on the chord `a–b`, compared with the curve.
fn chord_error_q16(a: Point, b: Point, point: Point) -> u64 {
    let drop = u64::from(a.interval_ticks.saturating_sub(b.interval_ticks));
    let length = u64::from(b.step.saturating_sub(a.step));
    let offset = u64::from(point.step.saturating_sub(a.step));
    // Exactly what the planner's Bresenham walk yields: c_a − floor(drop·offset / length).
    let chord = u64::from(a.interval_ticks)
        // drop and offset are below 2^16: the product cannot wrap.
        .saturating_sub(drop.wrapping_mul(offset).checked_div(length).unwrap_or(0));
    let actual = u64::from(point.interval_ticks);
    let difference = chord.abs_diff(actual);
    if difference <= 1 { 0 } else { (difference << 16).checked_div(actual).unwrap_or(u64::MAX) }
}

/// Validates `params` and computes the table; `start` and `cruise` are `c_s` and `c_0`.
pub(crate) fn build<const N: usize>(params: &Params) -> Result<Table<N>, PlanError> {
    if N < 2 {
        return Err(PlanError::TooFewSupportPoints);
    }
    if N > usize::from(u8::MAX) {
        return Err(PlanError::TooManySupportPoints);
    }
    if params.timer_hz == 0 {
        return Err(PlanError::ZeroTimerFrequency);
    }
    let start_rate = params.start_stop_rate_steps_per_s;
    let target_rate = params.target_rate_steps_per_s;
    if start_rate == 0 || target_rate == 0 {
        return Err(PlanError::ZeroRate);
    }
    if start_rate > target_rate {
        return Err(PlanError::StartRateAboveTarget);
    }
    if target_rate > MAX_RATE_STEPS_PER_S {
        return Err(PlanError::RateTooHigh);
    }
    if target_rate > params.timer_hz {
        return Err(PlanError::IntervalTooShort);
    }
    let curve = Shape::from_params(params)?;
    let interval = |rate: u32| interval_ticks_ceil(params.timer_hz, u64::from(rate) << 8);
    let start_interval = interval(start_rate)
        .and_then(|ticks| u16::try_from(ticks).ok())
        .ok_or(PlanError::IntervalTooLong)?;
    let cruise_interval = interval(target_rate)
        .and_then(|ticks| u16::try_from(ticks).ok())
        .ok_or(PlanError::Overflow)?;
    let builder = Builder { curve, timer_hz: params.timer_hz, start_interval, cruise_interval };

    let mut points = [Point::default(); N];
    let mut candidates = [Candidate::default(); N];
    points[0] = Point { u_q16: 0, step: 0, interval_ticks: start_interval };
    let end = builder.point(UNIT_Q16)?;
    if end.step == 0 || start_interval == cruise_interval {
        // No room to ramp: the planner runs at the start-stop rate only.
        let mut table = Table { steps: [0; N], intervals: [0; N], count: 1 };
        table.intervals[0] = start_interval;
        return Ok(table);
    }
    points[1] = Point { interval_ticks: cruise_interval, ..end };
    let mut count = 2;
    candidates[0] = builder.candidate(points[0], points[1])?;
    while count < N {
        // The segment whose chord is furthest from the curve.
        let Some((worst, candidate)) = candidates[..count.wrapping_sub(1)]
            .iter()
            .enumerate()
            .filter(|(_, candidate)| candidate.error_q16 > 0)
            .max_by_key(|(index, candidate)| (candidate.error_q16, core::cmp::Reverse(*index)))
            .map(|(index, candidate)| (index, *candidate))
        else {
            break;
        };
        // Insert the point after `worst`, shifting the rest up by one.
        let inserted = worst.wrapping_add(1);
        points.copy_within(inserted..count, inserted.wrapping_add(1));
        candidates.copy_within(inserted..count, inserted.wrapping_add(1));
        points[inserted] = builder.refine(candidate.point, candidate.low, candidate.high)?;
        count = count.wrapping_add(1);
        candidates[worst] = builder.candidate(points[worst], points[inserted])?;
        candidates[inserted] =
            builder.candidate(points[inserted], points[inserted.wrapping_add(1)])?;
    }
    let mut table = Table { steps: [0; N], intervals: [0; N], count };
    for (index, point) in points[..count].iter().enumerate() {
        table.steps[index] = point.step;
        table.intervals[index] = point.interval_ticks;
    }
    Ok(table)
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

    #[test]
    fn linear_eval_should_match_the_closed_form() {
        let curve =
            Shape::from_params(&params(Profile::Linear { accel_steps_per_s2: 4000 })).unwrap();
        let (x_q8, rate_q8) = curve.eval(UNIT_Q16).unwrap();
        // (2000² − 200²) / (2·4000) = 495 steps.
        assert_eq!(x_q8, 495 << 8);
        assert_eq!(rate_q8, 2000 << 8);
        assert_eq!(curve.eval(0), Some((0, 200 << 8)));
    }

    #[test]
    fn s_curve_eval_should_end_at_the_target() {
        let curve =
            Shape::from_params(&params(Profile::SCurve { accel_steps_per_s2: 4000 })).unwrap();
        let (x_q8, rate_q8) = curve.eval(UNIT_Q16).unwrap();
        // T = 1.5·1800/4000 = 0.675 s; x = T·(n_s + Δ/2) = 0.675 · 1100 = 742.5 steps.
        assert_eq!(steps_floor(x_q8), 742);
        assert_eq!(rate_q8, 2000 << 8);
    }

    #[test]
    fn exponential_eval_should_reach_99_percent_at_five_tau() {
        let curve = Shape::from_params(&params(Profile::Exponential { tau_ms: 100 })).unwrap();
        let (x_q8, rate_q8) = curve.eval(UNIT_Q16).unwrap();
        let rate = rate_q8 as f64 / 256.0;
        let expected_rate = 2000.0 - 1800.0 * (-5f64).exp();
        assert!((rate - expected_rate).abs() < 0.01, "{rate} {expected_rate}");
        // x = τ·(n_0·5 − Δ·(1 − e^{−5})) = 0.1 · (10000 − 1787.87) = 821.2 steps.
        let x = x_q8 as f64 / 256.0;
        assert!((x - 821.21).abs() < 0.05, "{x}");
    }

    #[test]
    fn build_should_place_points_densely_where_the_curve_bends() {
        let table = build::<11>(&params(Profile::Linear { accel_steps_per_s2: 4000 })).unwrap();
        assert_eq!(table.count, 11);
        assert_eq!(table.steps[0], 0);
        assert_eq!(table.intervals[0], 1250);
        assert_eq!(table.steps[10], 495);
        assert_eq!(table.intervals[10], 125);
        // The first segments are shorter than the last ones.
        assert!(table.steps[1] - table.steps[0] < table.steps[10] - table.steps[9]);
        for window in table.steps[..table.count].windows(2) {
            assert!(window[0] < window[1]);
        }
        for window in table.intervals[..table.count].windows(2) {
            assert!(window[0] >= window[1]);
        }
    }

    #[test]
    fn build_should_use_one_point_without_room_to_ramp() {
        let mut flat = params(Profile::Linear { accel_steps_per_s2: 4000 });
        flat.target_rate_steps_per_s = 200;
        let table = build::<11>(&flat).unwrap();
        assert_eq!(table.count, 1);
        assert_eq!(table.intervals[0], 1250);
    }
}
