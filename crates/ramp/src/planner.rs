//! The per-step planner: a walk up and down the support-point table.
//!
//! # Contract
//!
//! [`Planner::next_interval`] returns, before each step, the timer interval to wait and the
//! direction to step in, and `None` once the planner stands at its target. Between calls
//! the target ([`Planner::move_to`], [`Planner::move_by`], [`Planner::stop`]) and the speed
//! limit ([`Planner::try_set_speed`]) may change at any time. Guarantees, for every sequence
//! of calls:
//!
//! - **Exact**: the signed sum of the steps equals the distance from the start position to the
//!   last target; the planner stops only at its target.
//! - **Bounded rate**: every interval lies between the cruise interval `c_0` and the
//!   start-stop interval `c_s`, and is at least the interval of the speed limit in force when
//!   the planner accelerated to it.
//! - **Clean start, stop and reversal**: the first step from standstill, the last step before
//!   standstill, and both steps around a change of direction use exactly `c_s`; the direction
//!   only changes at the start-stop rate.
//! - **Mirrored ramps**: deceleration walks the same table as acceleration, backwards, so a
//!   move from standstill to standstill is a valley: intervals never increase while the
//!   planner speeds up and never decrease while it slows down.
//!
//! # State
//!
//! The planner's speed is a *ramp index* `j` (the number of acceleration steps it would take
//! to reach it from `n_s`), `0 ..= J`. Accelerating emits `c(j)` and moves to `j + 1`;
//! decelerating moves to `j − 1` and emits `c(j − 1)`; cruising emits `c(j)`. It decelerates
//! when the steps left to the target are at most `j` (or `j` is above the speed limit), and
//! accelerates only when at least `j + 2` steps are left, so that it can always come down to
//! `j = 0` exactly on the target. Targets behind it, or too close to stop at, make it slow down
//! to `j = 0`, pass, reverse and come back.
//!
//! # Plan
//!
//! Those rules are applied in closed form whenever a command arrives (not per step): from the
//! steps left `R`, the ramp index `j` and the speed limit, [`Planner`] computes a plan of at
//! most five parts, `brake d₁ → (reverse) → accelerate a → cruise c → decelerate d₂`, with
//! `m = R − j`, `a = min(cap − j, ⌊m/2⌋)`, `c = m − 2a`, `d₂ = j + a` (and a brake to `j = 0`
//! first when `m <= 0`, or down to the limit when `j` is above it). The current part gets its
//! count; of the later ones only the reversal, the acceleration's `a` and the cruise's length
//! are kept (the closing deceleration takes the `j` it starts from), and a cruise runs in runs
//! of at most 2^16 steps, so that starting the next part needs no 32-bit arithmetic. Per step
//! the planner then only runs the current part and counts it down.
//!
//! # Per-step cost
//!
//! Only 8- and 16-bit additions, subtractions and comparisons, one table segment at a
//! time: no multiplication, division, 32- or 64-bit value or float. `c(j)` within a segment of length
//! `L` and interval drop `D = q·L + r` advances by `q` per step plus one more tick whenever the
//! Bresenham accumulator (adding `r`, modulo `L`) wraps; walking backwards undoes exactly that,
//! so up and down are bit-for-bit mirror images.

use crate::fixed::div_ceil;
use crate::table::{Segment, build};
use crate::{Params, PlanError};

/// Which way a step turns the motor.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Direction {
    /// Towards increasing positions.
    Forward,
    /// Towards decreasing positions.
    Backward,
}

/// One step: wait `interval_ticks`, then step in `direction`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct Step {
    /// The time from the previous step (or from the start) to this one.
    ///
    /// # Units
    ///
    /// Timer ticks ([`Params::timer_hz`]).
    pub interval_ticks: u16,
    /// The direction of this step.
    pub direction: Direction,
}

/// One support point of the acceleration table.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct SupportPoint {
    /// The ramp index: acceleration steps from the start-stop rate.
    pub step: u16,
    /// The interval at that ramp index, in timer ticks.
    pub interval_ticks: u16,
}

impl SupportPoint {
    /// The point as [`Planner::try_rebuild_from_points`] takes it: `step` then
    /// `interval_ticks`, each a little-endian `u16`.
    #[must_use]
    pub const fn to_le_bytes(self) -> [u8; 4] {
        let [k0, k1] = self.step.to_le_bytes();
        let [c0, c1] = self.interval_ticks.to_le_bytes();
        [k0, k1, c0, c1]
    }
}

/// A speed limit as a ramp index of one planner's table, from [`Planner::try_speed_limit`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct SpeedLimit {
    ramp_index: u16,
}

impl SpeedLimit {
    /// The highest ramp index the planner may accelerate to.
    ///
    /// # Units
    ///
    /// Steps (of the acceleration table).
    #[must_use]
    pub fn ramp_index(self) -> u16 {
        self.ramp_index
    }
}

/// What the current part of the plan does per step.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
enum Phase {
    /// Standing at the target.
    Rest,
    /// Emit `c(j)`, then `j → j + 1`.
    Accelerate,
    /// Emit `c(j)`.
    Cruise,
    /// `j → j − 1`, then emit `c(j)`.
    Decelerate,
}

/// A pull-based stepper ramp planner with `POINTS` support points (seed §6.6.4).
///
/// `size_of::<Planner>()` is 117 bytes on AVR with the default 12 points (`6·POINTS + 45`;
/// 120 on a 64-bit host, padding), so two fit easily in the ATmega328P's 2 KB of SRAM. More
/// points follow the curve more closely (see the crate docs).
///
/// # Units
///
/// Positions in steps (`i32`, wrapping: a target must lie within `i32::MAX` steps of the
/// position), intervals in timer ticks (`u16`), rates in steps per second.
// `repr(C)` keeps the per-step fields first: AVR's `ldd`/`std` reach 63 bytes from a pointer.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct Planner<const POINTS: usize = 12> {
    /// The current part's per-step action.
    phase: Phase,
    /// The cached segment `i`: `k_i <= j <= k_{i+1}` (at rest after a setup: `u8::MAX`, before
    /// segment 0, with `k_{i+1} = 0`).
    segment: u8,
    direction: Direction,
    /// The parts of the plan still to come after the current one ([`REVERSE`],
    /// [`ACCELERATE`], [`CRUISE`]); a deceleration to 0 always closes the plan.
    pending: u8,
    /// Steps left in the current part; cruising, in its current run of at most 2^16 steps (0
    /// standing for 2^16 after the first run).
    phase_left: u16,
    /// The ramp index `j`.
    level: u16,
    /// Bresenham accumulator of the cached segment, `0 .. L`.
    error: u16,
    /// `c(j)`.
    interval: u16,
    /// The interval of the last step returned, 0 when stopped.
    last_interval: u16,
    /// `q` of the cached segment.
    quotient: u16,
    /// `r` of the cached segment.
    remainder: u16,
    /// `L − r` of the cached segment: the accumulator wraps when it reaches this.
    headroom: u16,
    /// `k_i` of the cached segment.
    segment_start: u16,
    /// `k_{i+1}` of the cached segment.
    segment_end: u16,
    /// The highest ramp index allowed by the speed limit.
    level_cap: u16,
    /// `c_s`.
    start_interval: u16,
    /// `c_0`.
    cruise_interval: u16,
    /// The steps of the pending acceleration.
    accelerate_steps: u16,
    /// The pending cruise's length mod 2^16 (0 standing for 2^16): its first run.
    cruise_first: u16,
    /// Further runs of 2^16 steps of the cruise (pending or running).
    cruise_runs: u16,
    /// Index of the last support point (`count − 1`).
    last_point: u8,
    target: i32,
    timer_hz: u32,
    segments: [Segment; POINTS],
}

/// [`Planner::pending`]: the direction reverses when the current part (a brake) ends.
const REVERSE: u8 = 1;
/// [`Planner::pending`]: an acceleration of [`Planner::accelerate_steps`] follows.
const ACCELERATE: u8 = 2;
/// [`Planner::pending`]: a cruise follows (after the acceleration, if one is pending).
const CRUISE: u8 = 4;

/// The low 16 bits of `value`.
fn low_bits(value: u32) -> u16 {
    let [low, high, _, _] = value.to_le_bytes();
    u16::from_le_bytes([low, high])
}

impl Direction {
    /// The other direction.
    #[must_use]
    pub fn reversed(self) -> Self {
        match self {
            Self::Forward => Self::Backward,
            Self::Backward => Self::Forward,
        }
    }
}

impl<const POINTS: usize> Planner<POINTS> {
    /// Plans the acceleration table for `params`; the planner stands still at position 0.
    ///
    /// # Errors
    ///
    /// - [`PlanError::TooFewSupportPoints`] / [`PlanError::TooManySupportPoints`] unless
    ///   `2 <= POINTS <= 255`.
    /// - [`PlanError::ZeroTimerFrequency`], [`PlanError::ZeroRate`],
    ///   [`PlanError::ZeroAcceleration`], [`PlanError::ZeroTimeConstant`] for a zero parameter.
    /// - [`PlanError::StartRateAboveTarget`] if `n_s > n_0`.
    /// - [`PlanError::RateTooHigh`] if `n_0 > MAX_RATE_STEPS_PER_S`.
    /// - [`PlanError::IntervalTooLong`] if `ceil(timer_hz / n_s) > u16::MAX` (at 250 kHz:
    ///   `n_s < 4`); [`PlanError::IntervalTooShort`] if `n_0 > timer_hz`.
    /// - [`PlanError::RampTooLong`] if the acceleration phase exceeds `u16::MAX` steps.
    ///
    /// # Cost
    ///
    /// Sixteen evaluations of the profile per support point in 16- and 32-bit arithmetic (see
    /// the crate docs for measured numbers). Not for an interrupt handler. A `const fn`: for
    /// constant parameters the compiler can build the planner instead.
    pub const fn try_new(params: Params) -> Result<Self, PlanError> {
        let mut planner = Self::UNBUILT;
        match planner.try_rebuild(params) {
            Ok(()) => Ok(planner),
            Err(error) => Err(error),
        }
    }

    /// A planner without a table: every byte is zero, so a `static` holding one costs no
    /// program memory on the AVR (it lands in `.bss`). It stands at position 0 and must get
    /// its table from [`try_rebuild`](Self::try_rebuild) before the first move: its intervals
    /// are all 0.
    pub const UNBUILT: Self = Self {
        phase: Phase::Rest,
        segment: 0,
        direction: Direction::Forward,
        pending: 0,
        phase_left: 0,
        level: 0,
        error: 0,
        interval: 0,
        last_interval: 0,
        quotient: 0,
        remainder: 0,
        headroom: 0,
        segment_start: 0,
        segment_end: 0,
        level_cap: 0,
        start_interval: 0,
        cruise_interval: 0,
        accelerate_steps: 0,
        cruise_first: 0,
        cruise_runs: 0,
        last_point: 0,
        target: 0,
        timer_hz: 0,
        segments: [Segment { start: 0, quotient: 0, remainder: 0 }; POINTS],
    };

    /// [`try_new`](Self::try_new) in place: plans the table for `params` into `self`, which
    /// then stands still at position 0. Nothing of the planner is moved or copied, which
    /// matters on an MCU where a copy of its 117 bytes is a library call.
    ///
    /// # Errors
    ///
    /// As [`try_new`](Self::try_new); `self` is then unchanged.
    pub const fn try_rebuild(&mut self, params: Params) -> Result<(), PlanError> {
        let ends = match build(&params, &mut self.segments) {
            Ok(ends) => ends,
            Err(error) => return Err(error),
        };
        self.install(ends, params.timer_hz);
        Ok(())
    }

    /// Installs the table whose support points are in `points` — `(0, c_s)` … `(J, c_0)`, as
    /// [`support_points`](Self::support_points) lists them, four little-endian bytes each
    /// ([`SupportPoint::to_le_bytes`]) — for a timer of `timer_hz`; the planner then stands
    /// still at position 0. The table is the one a setup elsewhere built (a host running
    /// [`try_new`](Self::try_new) for the same parameters): the planner then makes the same
    /// steps, and the setup's code need not be on this machine.
    ///
    /// # Errors
    ///
    /// [`PlanError::TooFewSupportPoints`] (none, or a length that is not a multiple of 4),
    /// [`PlanError::TooManySupportPoints`] (more than `POINTS`),
    /// [`PlanError::BadSupportPoints`], [`PlanError::ZeroRate`],
    /// [`PlanError::ZeroTimerFrequency`]; `self` is then unchanged.
    pub fn try_rebuild_from_points(
        &mut self,
        points: &[u8],
        timer_hz: u32,
    ) -> Result<(), PlanError> {
        if timer_hz == 0 {
            return Err(PlanError::ZeroTimerFrequency);
        }
        let ends = crate::table::from_points(points, &mut self.segments)?;
        self.install(ends, timer_hz);
        Ok(())
    }

    /// Puts a planner with a freshly built table at rest at position 0.
    const fn install(&mut self, ends: crate::table::Ends, timer_hz: u32) {
        self.start_interval = ends.start_interval;
        self.interval = ends.start_interval;
        self.cruise_interval = ends.cruise_interval;
        self.last_point = ends.last_point;
        self.level_cap = ends.ramp_steps;
        self.timer_hz = timer_hz;
        self.phase = Phase::Rest;
        self.direction = Direction::Forward;
        self.pending = 0;
        self.phase_left = 0;
        self.level = 0;
        self.error = 0;
        self.last_interval = 0;
        self.accelerate_steps = 0;
        self.cruise_first = 0;
        self.cruise_runs = 0;
        self.target = 0;
        // The cache stands before segment 0, ending at j = 0: the first step up moves it to
        // segment 0 (a flat table is never walked).
        self.segment = u8::MAX;
        self.quotient = 0;
        self.remainder = 0;
        self.headroom = 0;
        self.segment_start = 0;
        self.segment_end = 0;
    }

    fn segment_at(&self, index: usize) -> Segment {
        self.segments.get(index).copied().unwrap_or_default()
    }

    /// `k_{i+1} − k_i`.
    fn length(&self, index: usize) -> u16 {
        self.segment_at(index.wrapping_add(1)).start.wrapping_sub(self.segment_at(index).start)
    }

    /// `D = q·L + r`, the interval drop of segment `index` (0 past the end).
    fn drop(&self, index: usize) -> u16 {
        let segment = self.segment_at(index);
        // D = c_i − c_{i+1} <= c_s < 2^16: the sum cannot wrap.
        segment.quotient.wrapping_mul(self.length(index)).wrapping_add(segment.remainder)
    }

    /// `c_i` of every support point, from `c_s` down, in the walk's exact arithmetic.
    fn point_intervals(&self) -> impl Iterator<Item = u16> + '_ {
        let count = usize::from(self.last_point).saturating_add(1);
        (0..count).scan(self.start_interval, move |interval, index| {
            let current = *interval;
            *interval = interval.wrapping_sub(self.drop(index));
            Some(current)
        })
    }

    /// The interval before the next step and its direction, or `None` at standstill on the
    /// target. Call it once per step, e.g. from the timer's compare interrupt.
    ///
    /// # Units
    ///
    /// Timer ticks.
    ///
    /// # Cost
    ///
    /// Constant: 8/16-bit additions and comparisons only (see the crate docs for the measured
    /// AVR cycles).
    pub fn next_interval(&mut self) -> Option<Step> {
        // One straight-line routine per part keeps the registers each one saves few.
        match self.phase {
            Phase::Accelerate => self.accelerate_step(),
            Phase::Cruise => self.cruise_step(),
            Phase::Decelerate => self.decelerate_step(),
            Phase::Rest => {
                self.last_interval = 0;
                None
            }
        }
    }

    #[inline(never)]
    fn accelerate_step(&mut self) -> Option<Step> {
        let interval = self.interval;
        self.step_up();
        self.finish(interval)
    }

    #[inline(never)]
    fn cruise_step(&mut self) -> Option<Step> {
        self.finish(self.interval)
    }

    #[inline(never)]
    fn decelerate_step(&mut self) -> Option<Step> {
        self.step_down();
        self.finish(self.interval)
    }

    /// Counts the part down and returns the step.
    #[inline(always)]
    fn finish(&mut self, interval: u16) -> Option<Step> {
        self.last_interval = interval;
        let step = Step { interval_ticks: interval, direction: self.direction };
        self.phase_left = self.phase_left.wrapping_sub(1);
        if self.phase_left == 0 {
            return self.advance_after(step);
        }
        Some(step)
    }

    /// [`advance`](Self::advance), then `step`: a separate call so that the common path keeps
    /// nothing across it.
    #[inline(never)]
    fn advance_after(&mut self, step: Step) -> Option<Step> {
        self.advance();
        Some(step)
    }

    /// After a run of the cruise, starts its next run (`phase_left` is 0, so 2^16 steps) if it
    /// has one; else starts the first of the pending parts (reversing first after a brake if
    /// planned), or else the deceleration to 0 (`j` steps), or the rest at `j = 0`.
    #[inline(always)]
    fn advance(&mut self) {
        if self.phase == Phase::Cruise && self.cruise_runs != 0 {
            self.cruise_runs = self.cruise_runs.wrapping_sub(1);
            return;
        }
        let pending = self.pending;
        if pending & REVERSE != 0 {
            self.direction = self.direction.reversed();
        }
        self.pending = pending & CRUISE;
        if pending & ACCELERATE != 0 {
            self.phase = Phase::Accelerate;
            self.phase_left = self.accelerate_steps;
        } else if pending & CRUISE != 0 {
            self.pending = 0;
            self.phase = Phase::Cruise;
            self.phase_left = self.cruise_first;
        } else {
            // To 0 (at rest `phase_left` is 0, like the steps of the part).
            self.phase = if self.level != 0 { Phase::Decelerate } else { Phase::Rest };
            self.phase_left = self.level;
        }
    }

    /// Steps left to the target in the current direction (negative: it is behind), from the
    /// plan.
    #[inline(never)]
    fn remaining(&self) -> i32 {
        // Every count is below 2^31 for targets within i32::MAX, and wrapping is exact.
        let level = i32::from(self.level);
        let left = i32::from(self.phase_left);
        let pending = self.pending;
        let cruising = self.phase == Phase::Cruise;
        // The steps of the current part (accelerating or decelerating) and the ramp index where
        // it ends.
        let (current, end) = match self.phase {
            Phase::Accelerate => (left, level.wrapping_add(left)),
            Phase::Decelerate | Phase::Rest => (left, level.wrapping_sub(left)),
            Phase::Cruise => (0, level),
        };
        // Then the cruise (running or pending: a run of `first` steps, 0 standing for 2^16,
        // and 2^16 for each further run), the pending acceleration a and the deceleration from
        // end + a.
        let mut later = end;
        if cruising || pending & CRUISE != 0 {
            let first = if cruising { self.phase_left } else { self.cruise_first };
            later = later
                .wrapping_add(i32::from(self.cruise_runs).wrapping_shl(16))
                .wrapping_add(i32::from(first.wrapping_sub(1)))
                .wrapping_add(1);
        }
        if pending & ACCELERATE != 0 {
            let accelerate = i32::from(self.accelerate_steps);
            later = later.wrapping_add(accelerate).wrapping_add(accelerate);
        }
        if pending & REVERSE != 0 {
            // Still braking towards the turning point: the later parts come back.
            current.wrapping_sub(later)
        } else {
            current.wrapping_add(later)
        }
    }

    /// Replaces the plan by the one for `remaining` steps to go in the current direction,
    /// from the current ramp index and speed limit (see the module docs).
    #[inline(never)]
    fn plan(&mut self, remaining: i32) {
        let level = self.level;
        let mut margin = remaining.wrapping_sub(i32::from(level));
        let mut pending = 0;
        // The ramp index the accelerate-cruise-decelerate parts start from.
        let mut base = level;
        let braking = level != 0 && (margin <= 0 || level > self.level_cap);
        if braking {
            // Brake first: to a stop (then reverse if the target is behind), or down to the limit.
            if margin <= 0 {
                if margin != 0 {
                    pending = REVERSE;
                }
                margin = margin.saturating_neg();
                base = 0;
            } else {
                base = self.level_cap;
            }
            // base < level in both cases.
            self.phase_left = level.wrapping_sub(base);
            self.phase = Phase::Decelerate;
        } else if margin < 0 {
            // At standstill (`j = 0 <= cap` here): turn towards a target behind.
            self.direction = self.direction.reversed();
            margin = margin.saturating_neg();
        }
        // Accelerate a = min(cap − base, ⌊m/2⌋), cruise m − 2a, decelerate base + a; m >= 0.
        let room = self.level_cap.saturating_sub(base);
        // m >= 0 here, so its bits read as u32 are its value.
        let margin = u32::from_ne_bytes(margin.to_ne_bytes());
        let accelerate = low_bits((margin >> 1).min(u32::from(room)));
        if accelerate != 0 {
            pending |= ACCELERATE;
            self.accelerate_steps = accelerate;
        }
        let cruise = margin.wrapping_sub(u32::from(accelerate) << 1);
        if cruise != 0 {
            pending |= CRUISE;
            // A first run of cruise mod 2^16 (0: 2^16), then whole runs of 2^16.
            self.cruise_first = low_bits(cruise);
            self.cruise_runs = low_bits(cruise.wrapping_sub(1) >> 16);
        }
        self.pending = pending;
        if !braking {
            // With m = 0 (and so j = 0) every part is empty: the planner rests. The routine
            // that starts the next part after a step does it (the step is not used), from
            // rest, so that no run of an old cruise goes on.
            self.phase = Phase::Rest;
            let _ = self.advance_after(Step { interval_ticks: 0, direction: Direction::Forward });
        }
    }

    /// Caches segment `index` (from support point `index` to `index + 1`) for the walk, with
    /// the accumulator at 0; a flat table (one point) caches an empty segment.
    fn load_segment(&mut self, index: usize) {
        let segment = self.segment_at(index);
        let end = if index < usize::from(self.last_point) {
            self.segment_at(index.wrapping_add(1)).start
        } else {
            segment.start
        };
        self.segment = u8::try_from(index).unwrap_or(0);
        self.quotient = segment.quotient;
        self.remainder = segment.remainder;
        self.headroom = end.wrapping_sub(segment.start).wrapping_sub(segment.remainder);
        self.segment_start = segment.start;
        self.segment_end = end;
        self.error = 0;
    }

    /// Moves the cache to the next segment, at its start (where its start is the old end and
    /// the accumulator is 0, as at the old end). The walk keeps it below the last point.
    #[inline(always)]
    fn enter_next_segment(&mut self) {
        let index = self.segment.wrapping_add(1);
        self.segment = index;
        let index = usize::from(index);
        if let Some(&[segment, next]) = self.segments.get(index..index.wrapping_add(2)) {
            let start = self.segment_end;
            self.quotient = segment.quotient;
            self.remainder = segment.remainder;
            self.headroom = next.start.wrapping_sub(start).wrapping_sub(segment.remainder);
            self.segment_start = start;
            self.segment_end = next.start;
        }
    }

    /// Moves the cache to the previous segment, at its end (where its end is the old start and
    /// the accumulator is 0, as at the old start).
    #[inline(always)]
    fn enter_previous_segment(&mut self) {
        let index = self.segment.wrapping_sub(1);
        self.segment = index;
        if let Some(&segment) = self.segments.get(usize::from(index)) {
            let end = self.segment_start;
            self.quotient = segment.quotient;
            self.remainder = segment.remainder;
            self.headroom = end.wrapping_sub(segment.start).wrapping_sub(segment.remainder);
            self.segment_start = segment.start;
            self.segment_end = end;
        }
    }

    /// `j → j + 1`; the plan guarantees `j < J`. The cached segment has `j <= k_{i+1}`
    /// before; at `k_{i+1}` the cache moves on to the next segment first.
    #[inline(always)]
    fn step_up(&mut self) {
        if self.level == self.segment_end {
            self.enter_next_segment();
        }
        self.interval = self.interval.wrapping_sub(self.quotient);
        // error + r >= L, written without overflowing u16.
        if self.error >= self.headroom {
            self.error = self.error.wrapping_sub(self.headroom);
            self.interval = self.interval.wrapping_sub(1);
        } else {
            self.error = self.error.wrapping_add(self.remainder);
        }
        self.level = self.level.wrapping_add(1);
    }

    /// `j → j − 1`; the plan guarantees `j > 0`. Undoes [`step_up`](Self::step_up) exactly.
    /// The cached segment has `k_i < j` before and `k_i <= j` after; at `k_i` (but 0) the
    /// cache moves on to the previous segment, so that no step that ends a move also moves it.
    #[inline(always)]
    fn step_down(&mut self) {
        self.interval = self.interval.wrapping_add(self.quotient);
        if self.error < self.remainder {
            self.error = self.error.wrapping_add(self.headroom);
            self.interval = self.interval.wrapping_add(1);
        } else {
            self.error = self.error.wrapping_sub(self.remainder);
        }
        self.level = self.level.wrapping_sub(1);
        if self.level == self.segment_start && self.level != 0 {
            self.enter_previous_segment();
        }
    }

    /// `c(j)` for any ramp index, and the accumulator the walk would have there.
    ///
    /// # Rounding
    ///
    /// `c(j) = c_i − floor((c_i − c_{i+1})·(j − k_i) / (k_{i+1} − k_i))`, what the walk yields.
    fn seek(&mut self, level: u16) {
        let last = usize::from(self.last_point);
        let level = level.min(self.segment_at(last).start);
        // The segment with k_i < j <= k_{i+1} (segment 0 at j = 0), as deceleration needs it.
        let mut index: usize = 0;
        let mut interval = self.start_interval;
        while index.wrapping_add(1) < last && self.segment_at(index.wrapping_add(1)).start < level {
            interval = interval.wrapping_sub(self.drop(index));
            index = index.wrapping_add(1);
        }
        self.load_segment(index);
        self.level = level;
        self.interval = interval;
        if last == 0 {
            return;
        }
        let segment = self.segment_at(index);
        let length = u32::from(self.length(index));
        let offset = u32::from(level.wrapping_sub(segment.start));
        let progress = u32::from(segment.remainder).wrapping_mul(offset);
        // offset <= length <= u16::MAX, so progress < 2^32 and every result fits in u16.
        self.error = u16::try_from(progress.checked_rem(length).unwrap_or(0)).unwrap_or(0);
        let whole = u32::from(segment.quotient)
            .wrapping_mul(offset)
            .wrapping_add(progress.checked_div(length).unwrap_or(0));
        self.interval = self.interval.wrapping_sub(u16::try_from(whole).unwrap_or(0));
    }

    /// The highest ramp index whose interval is at least `min_interval` (`c_0 ..= c_s`).
    fn level_for_interval(&self, min_interval: u16) -> u16 {
        let points = self.segments.get(..=usize::from(self.last_point)).unwrap_or(&[]);
        let mut interval = self.start_interval;
        for pair in points.windows(2) {
            let &[segment, next] = pair else { break };
            let length = next.start.wrapping_sub(segment.start);
            // D = q·L + r = c_i − c_{i+1} <= c_s; c_i >= min from the previous round (c_s >= min).
            let drop = segment.quotient.wrapping_mul(length).wrapping_add(segment.remainder);
            let margin = interval.wrapping_sub(min_interval);
            if drop > margin {
                // c_{i+1} < min: the largest offset o < L with floor(D·o / L) <= c_i − min,
                // o = ((margin + 1)·L − 1) / D; (margin + 1)·L <= 2^32 − 2^17 + 1.
                let bound = u32::from(margin)
                    .wrapping_add(1)
                    .wrapping_mul(u32::from(length))
                    .wrapping_sub(1);
                let offset = bound.checked_div(u32::from(drop)).unwrap_or(0);
                return segment.start.wrapping_add(low_bits(offset));
            }
            interval = interval.wrapping_sub(drop);
        }
        points.last().map_or(0, |point| point.start)
    }

    /// The interval of `rate_steps_per_s`, `ceil(timer_hz / rate)`, checked against the
    /// ramp's `c_0 ..= c_s`.
    fn interval_for_rate(&self, rate_steps_per_s: u32) -> Result<u16, PlanError> {
        if rate_steps_per_s == 0 {
            return Err(PlanError::ZeroRate);
        }
        // Compared in 16 bits: above c_s (which is 16-bit) is out of range anyway.
        let interval = u16::try_from(div_ceil(self.timer_hz, rate_steps_per_s))
            .map_err(|_| PlanError::RateOutOfRange)?;
        if interval > self.start_interval || interval < self.cruise_interval {
            return Err(PlanError::RateOutOfRange);
        }
        Ok(interval)
    }

    /// The speed limit for `rate_steps_per_s` on this planner's ramp, for
    /// [`set_speed_limit`](Self::set_speed_limit): the highest ramp index whose interval is at
    /// least `ceil(timer_hz / rate)`. Reads the planner only, so firmware can compute it outside
    /// the critical section it shares with the step interrupt.
    ///
    /// # Units
    ///
    /// Steps per second.
    ///
    /// # Rounding
    ///
    /// The interval rounds up and the ramp index down: the rate never exceeds `rate`.
    ///
    /// # Errors
    ///
    /// [`PlanError::ZeroRate`] for 0; [`PlanError::RateOutOfRange`] if the interval of `rate`
    /// lies outside `c_0 ..= c_s` (the rate outside about `n_s ..= n_0`).
    ///
    /// # Cost
    ///
    /// One 32-bit division, a scan of the table with a 16-bit product per support point and
    /// one more division: some thousands of AVR cycles. Not for every step.
    pub fn try_speed_limit(&self, rate_steps_per_s: u32) -> Result<SpeedLimit, PlanError> {
        let interval = self.interval_for_rate(rate_steps_per_s)?;
        Ok(SpeedLimit { ramp_index: self.level_for_interval(interval) })
    }

    /// Applies a limit from [`try_speed_limit`](Self::try_speed_limit): the planner
    /// accelerates no further than its ramp index and decelerates along the ramp if it is
    /// faster. The shape of the ramp below the limit is unchanged.
    ///
    /// # Cost
    ///
    /// A replan: a few 32-bit operations (about 350 AVR cycles).
    pub fn set_speed_limit(&mut self, limit: SpeedLimit) {
        let remaining = self.remaining();
        self.level_cap = limit.ramp_index.min(self.ramp_steps());
        self.plan(remaining);
    }

    /// Stops at once where the motor is, without braking (a driver fault has stopped it): the
    /// rest of the plan is dropped, the table and the position kept.
    pub fn halt(&mut self) {
        let position = self.position_steps();
        let ends = crate::table::Ends {
            start_interval: self.start_interval,
            cruise_interval: self.cruise_interval,
            last_point: self.last_point,
            ramp_steps: self.ramp_steps(),
        };
        self.install(ends, self.timer_hz);
        self.target = position;
    }

    /// Lifts a limit of [`set_speed_limit`](Self::set_speed_limit): the planner may accelerate
    /// to the end of its table again.
    ///
    /// # Cost
    ///
    /// A replan, as [`set_speed_limit`](Self::set_speed_limit).
    pub fn clear_speed_limit(&mut self) {
        let remaining = self.remaining();
        self.level_cap = self.ramp_steps();
        self.plan(remaining);
    }

    /// The support points of the table as [`try_rebuild_from_points`](Self::try_rebuild_from_points)
    /// takes them (four little-endian bytes each; the first `count` of the array, the count
    /// returned beside), for a compiler that builds a table once: a `const` of it installs
    /// the ramp without the setup's code.
    #[must_use]
    pub const fn points_le_bytes<const BYTES: usize>(&self) -> ([u8; BYTES], usize) {
        let mut bytes = [0u8; BYTES];
        let count = (self.last_point as usize).wrapping_add(1);
        let mut interval = self.start_interval;
        let mut index = 0;
        while index < count && index < POINTS && index.wrapping_mul(4).wrapping_add(4) <= BYTES {
            let segment = self.segments[index];
            let point =
                SupportPoint { step: segment.start, interval_ticks: interval }.to_le_bytes();
            let at = index.wrapping_mul(4);
            bytes[at] = point[0];
            bytes[at.wrapping_add(1)] = point[1];
            bytes[at.wrapping_add(2)] = point[2];
            bytes[at.wrapping_add(3)] = point[3];
            // The segment's drop D = q·L + r, as the walk takes it.
            let next = index.wrapping_add(1);
            let length = if next < POINTS {
                self.segments[next].start.wrapping_sub(segment.start)
            } else {
                0
            };
            let drop = segment.quotient.wrapping_mul(length).wrapping_add(segment.remainder);
            interval = interval.wrapping_sub(drop);
            index = next;
        }
        (bytes, count)
    }

    /// [`try_speed_limit`](Self::try_speed_limit) and [`set_speed_limit`](Self::set_speed_limit)
    /// in one call.
    ///
    /// # Units
    ///
    /// Steps per second.
    ///
    /// # Errors
    ///
    /// As [`try_speed_limit`](Self::try_speed_limit); the limit is then unchanged.
    pub fn try_set_speed(&mut self, rate_steps_per_s: u32) -> Result<(), PlanError> {
        let limit = self.try_speed_limit(rate_steps_per_s)?;
        self.set_speed_limit(limit);
        Ok(())
    }

    /// Declares that the motor already runs at `rate_steps_per_s` in `direction` (handing over
    /// a running motor): the next steps continue from the ramp index of that rate towards the
    /// target. A target too close to stop at is passed and approached from the other side.
    ///
    /// # Units
    ///
    /// Steps per second.
    ///
    /// # Rounding
    ///
    /// As [`try_set_speed`](Self::try_set_speed): the index of the highest table rate not
    /// above `rate`.
    ///
    /// # Errors
    ///
    /// As [`try_set_speed`](Self::try_set_speed); the planner is then unchanged.
    pub fn try_set_running_speed(
        &mut self,
        rate_steps_per_s: u32,
        direction: Direction,
    ) -> Result<(), PlanError> {
        let interval = self.interval_for_rate(rate_steps_per_s)?;
        let mut remaining = self.remaining();
        self.seek(self.level_for_interval(interval));
        if direction != self.direction {
            remaining = remaining.wrapping_neg();
            self.direction = direction;
        }
        self.last_interval = if self.level == 0 { 0 } else { self.interval };
        self.plan(remaining);
        Ok(())
    }

    /// Sets an absolute target; the planner decelerates, reverses or accelerates as needed.
    ///
    /// # Units
    ///
    /// Steps; within `i32::MAX` of the current position.
    ///
    /// # Cost
    ///
    /// A few 32-bit operations; not for every step.
    pub fn move_to(&mut self, target_steps: i32) {
        self.move_by(target_steps.wrapping_sub(self.target));
    }

    /// Moves the target by `distance_steps` (relative to the current target, so successive
    /// relative moves add up exactly).
    ///
    /// # Units
    ///
    /// Steps.
    ///
    /// # Rounding
    ///
    /// Wrapping, like the position.
    pub fn move_by(&mut self, distance_steps: i32) {
        self.target = self.target.wrapping_add(distance_steps);
        let remaining = match self.direction {
            Direction::Forward => self.remaining().wrapping_add(distance_steps),
            Direction::Backward => self.remaining().wrapping_sub(distance_steps),
        };
        self.plan(remaining);
    }

    /// Stops as soon as the ramp allows: the target becomes the position where deceleration
    /// from the current speed ends.
    pub fn stop(&mut self) {
        // Braking takes exactly `j` steps.
        let braking = i32::from(self.level);
        let shift = braking.wrapping_sub(self.remaining());
        self.target = match self.direction {
            Direction::Forward => self.target.wrapping_add(shift),
            Direction::Backward => self.target.wrapping_sub(shift),
        };
        self.plan(braking);
    }

    /// Renames the current position to `position_steps` (e.g. after homing); the target moves
    /// by the same amount, so the motion itself is unchanged.
    ///
    /// # Units
    ///
    /// Steps.
    pub fn set_position(&mut self, position_steps: i32) {
        let shift = position_steps.wrapping_sub(self.position_steps());
        self.target = self.target.wrapping_add(shift);
    }

    /// The position after the steps returned so far.
    ///
    /// # Units
    ///
    /// Steps.
    #[must_use]
    pub fn position_steps(&self) -> i32 {
        match self.direction {
            Direction::Forward => self.target.wrapping_sub(self.remaining()),
            Direction::Backward => self.target.wrapping_add(self.remaining()),
        }
    }

    /// The target position.
    ///
    /// # Units
    ///
    /// Steps.
    #[must_use]
    pub fn target_steps(&self) -> i32 {
        self.target
    }

    /// `true` at standstill on the target: the next [`next_interval`](Self::next_interval)
    /// returns `None`.
    #[must_use]
    pub fn is_idle(&self) -> bool {
        self.phase == Phase::Rest
    }

    /// The interval of the last step returned, `None` before the first step and once stopped.
    ///
    /// # Units
    ///
    /// Timer ticks.
    #[must_use]
    pub fn current_interval_ticks(&self) -> Option<u16> {
        if self.last_interval == 0 { None } else { Some(self.last_interval) }
    }

    /// The direction of the last step (or of the next one when it is decided).
    #[must_use]
    pub fn direction(&self) -> Direction {
        self.direction
    }

    /// The ramp index `j`: acceleration steps from the start-stop rate to the current speed.
    ///
    /// # Units
    ///
    /// Steps.
    #[must_use]
    pub fn ramp_index(&self) -> u16 {
        self.level
    }

    /// `J`, the steps of a full acceleration phase from `n_s` to `n_0` (0 if they are equal).
    ///
    /// # Units
    ///
    /// Steps.
    #[must_use]
    pub fn ramp_steps(&self) -> u16 {
        self.segment_at(usize::from(self.last_point)).start
    }

    /// `c_s = ceil(timer_hz / n_s)`, the interval at the start-stop rate.
    ///
    /// # Units
    ///
    /// Timer ticks.
    #[must_use]
    pub fn start_stop_interval_ticks(&self) -> u16 {
        self.start_interval
    }

    /// `c_0 = ceil(timer_hz / n_0)`, the interval at the target rate (equal to
    /// [`start_stop_interval_ticks`](Self::start_stop_interval_ticks) for a flat ramp).
    ///
    /// # Units
    ///
    /// Timer ticks.
    #[must_use]
    pub fn cruise_interval_ticks(&self) -> u16 {
        self.cruise_interval
    }

    /// The timer frequency the intervals count.
    ///
    /// # Units
    ///
    /// Hz.
    #[must_use]
    pub fn timer_hz(&self) -> u32 {
        self.timer_hz
    }

    /// The support points in use, from `(0, c_s)` to `(J, c_0)`.
    pub fn support_points(&self) -> impl Iterator<Item = SupportPoint> + '_ {
        self.segments
            .iter()
            .zip(self.point_intervals())
            .map(|(segment, interval_ticks)| SupportPoint { step: segment.start, interval_ticks })
    }

    /// `c(j)` for a ramp index, as the walk computes it (`j` is clamped to `J`).
    ///
    /// # Units
    ///
    /// Ramp steps in, timer ticks out.
    #[must_use]
    pub fn interval_at(&self, ramp_index: u16) -> u16 {
        let mut probe = *self;
        probe.seek(ramp_index);
        probe.interval
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Profile;

    fn planner<const POINTS: usize>() -> Planner<POINTS> {
        Planner::try_new(Params {
            profile: Profile::Linear { accel_steps_per_s2: 40_000 },
            start_stop_rate_steps_per_s: 500,
            target_rate_steps_per_s: 1000,
            timer_hz: 250_000,
        })
        .unwrap()
    }

    fn intervals<const POINTS: usize>(planner: &mut Planner<POINTS>) -> Vec<u16> {
        core::iter::from_fn(|| planner.next_interval()).map(|step| step.interval_ticks).collect()
    }

    #[test]
    fn planner_should_fit_the_ram_budget() {
        assert!(core::mem::size_of::<Planner>() <= 120);
        assert_eq!(core::mem::size_of::<Segment>(), 6);
    }

    #[test]
    fn try_new_should_run_at_compile_time_like_at_run_time() {
        const PARAMS: Params = Params {
            profile: Profile::Exponential { tau_ms: 150 },
            start_stop_rate_steps_per_s: 200,
            target_rate_steps_per_s: 3000,
            timer_hz: 250_000,
        };
        const BUILT: Planner = match Planner::try_new(PARAMS) {
            Ok(planner) => planner,
            Err(_) => panic!("the parameters are valid"),
        };
        assert_eq!(BUILT, Planner::try_new(core::hint::black_box(PARAMS)).unwrap());
    }

    #[test]
    fn try_rebuild_should_equal_try_new_and_keep_the_planner_on_an_error() {
        let long = Params {
            profile: Profile::SCurve { accel_steps_per_s2: 3000 },
            start_stop_rate_steps_per_s: 100,
            target_rate_steps_per_s: 4000,
            timer_hz: 250_000,
        };
        let flat = Params { target_rate_steps_per_s: 100, ..long };
        let mut planner: Planner = Planner::try_new(long).unwrap();
        planner.move_to(500);
        planner.next_interval();
        planner.try_rebuild(flat).unwrap();
        assert_eq!(planner, Planner::try_new(flat).unwrap());
        let before = planner;
        assert_eq!(
            planner.try_rebuild(Params { start_stop_rate_steps_per_s: 0, ..long }),
            Err(PlanError::ZeroRate)
        );
        assert_eq!(planner, before);
    }

    #[test]
    fn try_new_should_build_the_fixture_table() {
        // J = (1000² − 500²) / (2·40 000) = 9.375 steps: 9 ramp steps from 500 to 1000 /s.
        let planner = planner::<4>();
        let points: Vec<_> = planner.support_points().map(|p| (p.step, p.interval_ticks)).collect();
        assert_eq!(points.first(), Some(&(0, 500)));
        assert_eq!(points.last(), Some(&(9, 250)));
        assert_eq!(points.len(), 4);
        assert_eq!(planner.ramp_steps(), 9);
    }

    #[test]
    fn move_should_be_a_mirrored_valley() {
        let mut planner = planner::<4>();
        planner.move_to(30);
        let steps = intervals(&mut planner);
        assert_eq!(steps.len(), 30);
        let ramp: Vec<u16> = (0..9).map(|j| planner.interval_at(j)).collect();
        assert_eq!(&steps[..9], &ramp[..]);
        assert!(steps[9..21].iter().all(|&interval| interval == 250));
        let braking: Vec<u16> = ramp.iter().rev().copied().collect();
        assert_eq!(&steps[21..], &braking[..]);
        assert_eq!(planner.position_steps(), 30);
        assert!(planner.is_idle());
    }

    #[test]
    fn next_interval_should_return_none_when_idle() {
        let mut planner = planner::<12>();
        assert_eq!(planner.next_interval(), None);
        assert_eq!(planner.current_interval_ticks(), None);
        planner.move_by(1);
        assert_eq!(
            planner.next_interval(),
            Some(Step { interval_ticks: 500, direction: Direction::Forward })
        );
        assert_eq!(planner.current_interval_ticks(), Some(500));
        assert_eq!(planner.next_interval(), None);
        assert_eq!(planner.current_interval_ticks(), None);
    }

    #[test]
    fn move_to_behind_should_reverse_at_the_start_stop_rate() {
        let mut planner = planner::<12>();
        planner.move_to(100);
        for _ in 0..50 {
            planner.next_interval();
        }
        assert_eq!(planner.ramp_index(), 9);
        planner.move_to(0);
        let mut previous = None;
        let mut reversals = 0;
        while let Some(step) = planner.next_interval() {
            if let Some(Step { direction, interval_ticks }) = previous {
                if direction != step.direction {
                    reversals += 1;
                    assert_eq!((interval_ticks, step.interval_ticks), (500, 500));
                }
            }
            previous = Some(step);
        }
        assert_eq!(reversals, 1);
        assert_eq!(planner.position_steps(), 0);
    }

    #[test]
    fn stop_should_brake_along_the_ramp() {
        let mut planner = planner::<12>();
        planner.move_to(1000);
        for _ in 0..20 {
            planner.next_interval();
        }
        planner.stop();
        assert_eq!(planner.target_steps(), 20 + 9);
        let steps = intervals(&mut planner);
        assert_eq!(steps.len(), 9);
        assert_eq!(steps.last(), Some(&500));
        assert_eq!(planner.position_steps(), 29);
    }

    #[test]
    fn set_position_should_keep_the_motion() {
        let mut planner = planner::<12>();
        planner.move_to(40);
        for _ in 0..10 {
            planner.next_interval();
        }
        planner.set_position(1000);
        assert_eq!(planner.position_steps(), 1000);
        assert_eq!(planner.target_steps(), 1030);
        assert_eq!(intervals(&mut planner).len(), 30);
    }

    #[test]
    fn cruise_of_whole_runs_should_keep_every_step() {
        // J = 9, so a = 9 and the cruise is exactly two runs of 2^16 steps.
        let mut planner = planner::<12>();
        let distance = 18 + 2 * 65_536;
        planner.move_to(distance);
        let mut count = 0i32;
        while planner.next_interval().is_some() {
            count += 1;
            if count % 16_384 == 0 {
                assert_eq!(planner.position_steps(), count);
            }
        }
        assert_eq!(count, distance);
        assert_eq!(planner.position_steps(), distance);
    }

    #[test]
    fn long_cruise_should_run_in_chunks_without_losing_steps() {
        let mut planner = planner::<12>();
        planner.move_to(200_000);
        let mut count = 0u32;
        while planner.next_interval().is_some() {
            count += 1;
        }
        assert_eq!(count, 200_000);
        assert_eq!(planner.position_steps(), 200_000);
    }
}
