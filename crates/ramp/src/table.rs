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
//! | exponential | `1 − e^{−5u}` | `(u − s/5) / A` | `n_s + Δ·A` | `5τ` |
//!
//! with `A = 1 − (1 − e^{−5})/5` and `J = T·n̄`. The support points are placed by **rate**:
//!
//! 1. The first one is where the ramp has made between one and two steps, found by bisection
//!    (so that it lands on step 1 wherever the first step changes the rate much).
//! 2. The others are spaced evenly from there in `log n − log(n_top + ε − n)` (`n_top` is the
//!    top of the curve, `ε` a profile constant times `Δ`): geometric in the rate at the bottom,
//!    where the interval-versus-step curve bends most, and geometric in the rate's distance
//!    from the top near the end, where the S-curve and the exponential flatten out. The
//!    logarithms are Mitchell's piecewise-linear ones: only the spacing depends on them.
//! 3. For each rate, the curve gives `u` (the inverse of `s`: the identity, a bisection of the
//!    cubic, or `−ln(1 − σ)/5`), then the distance `x`, the step `k = floor(x)` and, by one
//!    Newton step with the profile's acceleration, the rate at `k + ½`: the midpoint-rule
//!    estimate of the time from step `k` to `k + 1`. Points that land on a step already taken
//!    are dropped. The last point is `(J, c_0)`.
//!
//! # Cost
//!
//! No `u64`: wide products go through [`mul_div_floor`] and [`mul_q16`]. About 10 to 15
//! evaluations of the curve for the default 12 points, each some 32-bit divisions' worth of
//! work.

use crate::fixed::{
    ONE_Q16, exp2_mitchell_ratio, log2_mitchell_q16, mul_div_floor, mul_q16, mul16, neg_log2_q16,
};
use crate::{MAX_RATE_STEPS_PER_S, Params, PlanError, Profile};

/// `round(ln 2 / 5 · 2^16)`: converts `−log2(1 − σ)` into `u = −ln(1 − σ) / 5`.
const LN2_OVER_FIVE_Q16: u16 = 9085;
/// `round(A · 2^16)` with `A = 1 − (1 − e^{−5})/5`, the exponential ramp's mean rate fraction.
const EXP_AREA_Q16: u16 = 52_517;
/// `round((1/A − 1) · 2^16)`: `Â = a + a·(1/A − 1)` for an area `a`.
const EXP_AREA_EXCESS_Q16: u16 = 16_246;
/// `round(e^{−5} · 2^16)`: the exponential ramp stops this fraction of `Δ` below `n_0`.
const EXP_TAIL_Q16: u16 = 442;
/// `round(2^16 / 5)`.
const ONE_FIFTH_Q16: u16 = 13_107;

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
    /// `a` (linear, S-curve; steps/s²) or `τ` (exponential; ms).
    steepness: u32,
    start_rate: u32,
    target_rate: u32,
    /// `Δ = n_0 − n_s >= 1`.
    span: u32,
    /// `α` in Q16.
    start_share_q16: u16,
    /// `J` in Q8 steps, below `2^24`.
    length_q8: u32,
}

impl Curve {
    /// `(u, x)` where the curve runs at `rate` (clamped to its range): the time in Q16 and the
    /// distance in Q8 steps.
    ///
    /// # Rounding
    ///
    /// Down throughout, and monotone in `rate`.
    fn place(&self, rate: u32) -> (u16, u32) {
        // σ = (n − n_s)/Δ in Q16, below one.
        let sigma = mul_div_floor(rate.saturating_sub(self.start_rate), ONE_Q16, self.span)
            .and_then(|sigma| u16::try_from(sigma).ok())
            .unwrap_or(u16::MAX);
        let (time, area) = match self.shape {
            Shape::Linear => (sigma, square_q16(sigma)),
            Shape::SCurve => {
                // The largest u with 3u² − 2u³ <= σ, bit by bit from the top.
                let mut time: u16 = 0;
                let mut bit: u16 = 1 << 15;
                while bit != 0 {
                    if s_curve_q16(time | bit) <= u32::from(sigma) {
                        time |= bit;
                    }
                    bit >>= 1;
                }
                // Â = 2u³ − u⁴ <= 1 for u < 1 (2u³ − u⁴ is increasing on [0, 1]).
                let cube = cube_q16(time);
                let fourth = mul16(cube, time) >> 16;
                let area = (u32::from(cube) << 1).saturating_sub(fourth);
                (time, u16::try_from(area).unwrap_or(u16::MAX))
            }
            Shape::Exponential => {
                // u = −ln(1 − σ)/5; the area ∫s = u − σ/5, scaled by 1/A.
                let logarithm = neg_log2_q16(ONE_Q16.wrapping_sub(u32::from(sigma)));
                let time = u16::try_from(mul_q16(logarithm, LN2_OVER_FIVE_Q16))
                    .unwrap_or(u16::MAX);
                let area = u32::from(time).saturating_sub(mul16(sigma, ONE_FIFTH_Q16) >> 16);
                let area = area.wrapping_add(mul_q16(area, EXP_AREA_EXCESS_Q16));
                (time, u16::try_from(area).unwrap_or(u16::MAX))
            }
        };
        // x / J = α·u + (1 − α)·Â; u, Â < 2^16 and the weights add up to 2^16, so the sum is
        // below 2^32.
        let rest = ONE_Q16.wrapping_sub(u32::from(self.start_share_q16));
        let share = mul16(self.start_share_q16, time)
            .wrapping_add(rest.wrapping_mul(u32::from(area)))
            >> 16;
        let distance_q8 = mul_q16(self.length_q8, u16::try_from(share).unwrap_or(u16::MAX));
        (time, distance_q8)
    }

    /// The acceleration at time `u` and `rate`, in steps per second squared.
    ///
    /// # Rounding
    ///
    /// Down; saturating.
    fn acceleration(&self, time: u16, rate: u32) -> u32 {
        match self.shape {
            Shape::Linear => self.steepness,
            // a_peak·4u(1 − u); u·(1 − u) <= 2^30, times 4 in Q16 is at most one.
            Shape::SCurve => {
                let bell = mul16(time, u16::MAX.wrapping_sub(time)) >> 14;
                mul_q16(self.steepness, u16::try_from(bell).unwrap_or(u16::MAX))
            }
            // (n_0 − n)/τ, τ in ms.
            Shape::Exponential => {
                mul_div_floor(self.target_rate.saturating_sub(rate), 1000, self.steepness)
                    .unwrap_or(u32::MAX)
            }
        }
    }
}

/// `u²` in Q16.
fn square_q16(value: u16) -> u16 {
    u16::try_from(mul16(value, value) >> 16).unwrap_or(u16::MAX)
}

/// `u³` in Q16.
fn cube_q16(value: u16) -> u16 {
    u16::try_from(mul16(square_q16(value), value) >> 16).unwrap_or(u16::MAX)
}

/// `3u² − 2u³` in Q16 (at most one).
fn s_curve_q16(value: u16) -> u32 {
    // u³ <= u², so the difference is not negative; 3u² < 2^18.
    let square = u32::from(square_q16(value));
    square.wrapping_mul(3).wrapping_sub(u32::from(cube_q16(value)) << 1)
}

/// The validated parameters: the ends of the table and, unless it is flat, the curve.
#[derive(Debug, Clone, Copy)]
struct Setup {
    start_interval: u16,
    cruise_interval: u16,
    curve: Option<Curve>,
}

/// Validates `params` and prepares the curve (`None`: no room to ramp).
fn setup(params: &Params) -> Result<Setup, PlanError> {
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
        Profile::Exponential { tau_ms } => (Shape::Exponential, u32::from(tau_ms)),
    };
    if steepness == 0 {
        return Err(if shape == Shape::Exponential {
            PlanError::ZeroTimeConstant
        } else {
            PlanError::ZeroAcceleration
        });
    }
    // Rates are non-zero, so the divisions are defined; c_0 <= c_s.
    let start_interval =
        u16::try_from(timer_hz.div_ceil(start_rate)).map_err(|_| PlanError::IntervalTooLong)?;
    let cruise_interval = u16::try_from(timer_hz.div_ceil(target_rate)).unwrap_or(u16::MAX);
    let mut setup = Setup { start_interval, cruise_interval: start_interval, curve: None };
    if start_interval == cruise_interval {
        return Ok(setup);
    }
    // Twice the mean rate n̄ (< 2^22), and J·256 = T·n̄·256 as (x, y, divisor) of x·y/divisor.
    // Rates are at most 2^20, so none of the operands overflows.
    let (double_mean, length) = match shape {
        Shape::Linear => {
            let double_mean = start_rate.wrapping_add(target_rate);
            (double_mean, (span, double_mean << 7, steepness))
        }
        Shape::SCurve => {
            let double_mean = start_rate.wrapping_add(target_rate);
            (double_mean, (span.wrapping_mul(3), double_mean << 6, steepness))
        }
        Shape::Exponential => {
            // T·n̄·256 = τ_ms/200 · n̄ · 256 = τ_ms · 2n̄ · 16 / 25.
            let double_mean = start_rate.wrapping_add(mul_q16(span, EXP_AREA_Q16)) << 1;
            (double_mean, (double_mean << 4, steepness, 25))
        }
    };
    let length_q8 = mul_div_floor(length.0, length.1, length.2)
        .filter(|&length| length < 1 << 24)
        .ok_or(PlanError::RampTooLong)?;
    if length_q8 < 1 << 8 {
        return Ok(setup);
    }
    // α = n_s / n̄ < 1 because n_0 > n_s.
    let start_share_q16 = mul_div_floor(start_rate, 1 << 17, double_mean)
        .and_then(|share| u16::try_from(share).ok())
        .unwrap_or(u16::MAX);
    setup.cruise_interval = cruise_interval;
    setup.curve = Some(Curve {
        shape,
        steepness,
        start_rate,
        target_rate,
        span,
        start_share_q16,
        length_q8,
    });
    Ok(setup)
}

/// Appends support points to the segment table.
struct Writer<'a, const N: usize> {
    segments: &'a mut [Segment; N],
    /// Index of the last point written.
    count: usize,
    last_step: u16,
    last_interval: u16,
}

impl<const N: usize> Writer<'_, N> {
    /// Closes the segment from the previous point and opens one at `step`; the steps must
    /// increase strictly and the intervals must not.
    fn push(&mut self, step: u16, interval: u16) {
        // length >= 1 and drop >= 0 by the contract.
        let length = step.wrapping_sub(self.last_step);
        let drop = self.last_interval.wrapping_sub(interval);
        if let Some(segment) = self.segments.get_mut(self.count) {
            segment.quotient = drop.checked_div(length).unwrap_or(0);
            segment.remainder = drop.checked_rem(length).unwrap_or(0);
        }
        self.count = self.count.wrapping_add(1);
        if let Some(segment) = self.segments.get_mut(self.count) {
            *segment = Segment { start: step, quotient: 0, remainder: 0 };
        }
        self.last_step = step;
        self.last_interval = interval;
    }
}

/// Validates `params` and fills `segments` with the table.
///
/// # Errors
///
/// See [`Planner::try_new`](crate::Planner::try_new).
pub(crate) fn build<const N: usize>(
    params: &Params,
    segments: &mut [Segment; N],
) -> Result<Ends, PlanError> {
    if N < 2 {
        return Err(PlanError::TooFewSupportPoints);
    }
    if N > usize::from(u8::MAX) {
        return Err(PlanError::TooManySupportPoints);
    }
    let Setup { start_interval, cruise_interval, curve } = setup(params)?;
    segments[0] = Segment::default();
    let mut writer = Writer { segments, count: 0, last_step: 0, last_interval: start_interval };
    let Some(curve) = curve else {
        // No room to ramp: the planner runs at the start-stop rate only.
        return Ok(Ends { start_interval, cruise_interval, last_point: 0 });
    };
    let Curve { shape, start_rate, target_rate, span, length_q8, .. } = curve;
    let ramp_steps = u16::try_from(length_q8 >> 8).unwrap_or(u16::MAX);

    // The grid variable φ(n) = log n − log(n_top + ε − n), and its inverse.
    let (top_rate, margin) = match shape {
        Shape::Linear => (target_rate, span << 4),
        Shape::SCurve => (target_rate, span >> 1),
        Shape::Exponential => (target_rate.wrapping_sub(mul_q16(span, EXP_TAIL_Q16)), span >> 1),
    };
    // top_rate + margin < 2^25.
    let scale = top_rate.wrapping_add(margin.max(1));
    let grid = |rate: u32| {
        log2_mitchell_q16(rate).wrapping_sub(log2_mitchell_q16(scale.wrapping_sub(rate)))
    };
    let rate_at = |position: i32| exp2_mitchell_ratio(scale, position).clamp(start_rate, top_rate);

    // The first point: where the curve has made one to two steps.
    let mut low = grid(start_rate);
    let top = grid(top_rate);
    let mut high = top;
    for _ in 0..16 {
        // low < high, both within ±2^22: no overflow.
        let middle = low.wrapping_add(high.wrapping_sub(low) >> 1);
        let (_, distance_q8) = curve.place(rate_at(middle));
        if distance_q8 < 1 << 8 {
            low = middle;
        } else {
            high = middle;
            if distance_q8 < 2 << 8 {
                break;
            }
        }
    }

    // The interior points, from `high` in N − 2 equal steps of φ (the last one short of the top).
    let interior = i32::try_from(N.wrapping_sub(2)).unwrap_or(1).max(1);
    let spacing = top.wrapping_sub(high).checked_div(interior).unwrap_or(0);
    let mut position = high;
    for _ in 2..N {
        let rate = rate_at(position);
        position = position.wrapping_add(spacing);
        let (time, distance_q8) = curve.place(rate);
        let Ok(step) = u16::try_from(distance_q8 >> 8) else { break };
        if step >= ramp_steps {
            break;
        }
        if step <= writer.last_step {
            continue;
        }
        // One Newton step to x = k + ½: Δn = (dn/dx)·Δx = acceleration/n · Δx.
        let fraction = distance_q8 & 0xFF;
        let correction = mul_div_floor(
            curve.acceleration(time, rate),
            fraction.abs_diff(1 << 7),
            rate << 8,
        )
        .unwrap_or(u32::MAX);
        let midpoint_rate = if fraction < 1 << 7 {
            rate.saturating_add(correction)
        } else {
            rate.saturating_sub(correction)
        }
        .clamp(start_rate, target_rate);
        // The rate is at least n_s, so the interval fits c_0 ..= c_s.
        let interval = u16::try_from(params.timer_hz.div_ceil(midpoint_rate))
            .unwrap_or(u16::MAX)
            .clamp(cruise_interval, writer.last_interval);
        writer.push(step, interval);
    }
    writer.push(ramp_steps, cruise_interval);
    Ok(Ends {
        start_interval,
        cruise_interval,
        last_point: u8::try_from(writer.count).map_err(|_| PlanError::TooManySupportPoints)?,
    })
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
        assert_eq!(f64::from(LN2_OVER_FIVE_Q16), q16(core::f64::consts::LN_2 / 5.0));
        let area = 1.0 - (1.0 - (-5f64).exp()) / 5.0;
        assert_eq!(f64::from(EXP_AREA_Q16), q16(area));
        assert_eq!(f64::from(EXP_AREA_EXCESS_Q16), q16(1.0 / area - 1.0));
        assert_eq!(f64::from(EXP_TAIL_Q16), q16((-5f64).exp()));
        assert_eq!(f64::from(ONE_FIFTH_Q16), q16(0.2));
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
    fn place_should_follow_the_curves() {
        let curve = |profile| setup(&params(profile)).unwrap().curve.unwrap();
        // Linear at 1100 steps/s: (1100² − 200²)/8000 = 146.25 steps, u = 0.5.
        let (time, distance_q8) = curve(Profile::Linear { accel_steps_per_s2: 4000 }).place(1100);
        assert_eq!(time, 1 << 15);
        assert!((f64::from(distance_q8) / 256.0 - 146.25).abs() < 0.1, "{distance_q8}");
        // S-curve at the middle rate: u = ½, x = T·(n_s/2 + Δ·(1/8 − 1/32)) = 181.27 steps.
        let (time, distance_q8) = curve(Profile::SCurve { accel_steps_per_s2: 4000 }).place(1100);
        assert!((i32::from(time) - (1 << 15)).abs() <= 1, "{time}");
        let expected = 0.675 * (100.0 + 1800.0 * (0.125 - 0.031_25));
        assert!((f64::from(distance_q8) / 256.0 - expected).abs() < 0.2, "{distance_q8}");
        // Exponential at 1100 steps/s: e^{−5u} = ½, u = ln 2 / 5; x = τ·(n_0·ln 2 − Δ/2).
        let (time, distance_q8) = curve(Profile::Exponential { tau_ms: 100 }).place(1100);
        assert!((f64::from(time) / 65_536.0 - core::f64::consts::LN_2 / 5.0).abs() < 1e-4);
        let expected = 0.1 * (2000.0 * core::f64::consts::LN_2 - 900.0);
        assert!((f64::from(distance_q8) / 256.0 - expected).abs() < 0.2, "{distance_q8}");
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
