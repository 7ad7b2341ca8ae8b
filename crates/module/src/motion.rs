//! The two steppers (seed §6.5.3, §6.6.4): a ramp planner per motor, driven by a step timer,
//! the position in steps, the step mode and the driver's home state.
//!
//! An [`Axis`] is shared between the main loop (commands) and the step timer's interrupt
//! ([`Axis::next_step`]); the board keeps both axes and lends them through
//! [`crate::board::Motors::with_axis`], holding the interrupt off meanwhile. Everything slow —
//! building a planner from new parameters — happens outside that lock.
//!
//! # Units
//! Positions are steps of the current step mode from the zero position; the timer counts
//! [`TIMER_HZ`] ticks per second (ATmega Timer1 at clk/64). Head angles are hundredths of a
//! degree, positive clockwise seen from above (the local map's convention), and a step
//! "right" (clockwise) counts up.

use emr_gear::{Drive, GearTrain, Motor, Stage, StepMode, gcd};
use emr_proto::request::MAX_RAMP_POINTS;
use emr_proto::{MotorFlags, MotorStatus, RampConfig, RampProfile, RampTable};
use emr_ramp::{Direction, Params, PlanError, Planner, Profile};

/// Step timer ticks per second: 16 MHz / 64, 4 µs per tick (the protocol's
/// [`emr_proto::request::MOTOR_TIMER_HZ`]).
pub const TIMER_HZ: u32 = emr_proto::request::MOTOR_TIMER_HZ;

/// Half-steps in one cycle of the driver's phase sequence (seed Table 16); the L297's home
/// state is phase 0.
pub const PHASES: u8 = 8;

/// The head's drive: seed §3.2.2, gears 10/40 · 5/80 behind a 3.6° (25 pole pairs, 2 phases)
/// motor in full-step mode, 1:64, 0.05625° per step. Worked out by `emr_gear` when the module
/// is compiled: the firmware carries only the result.
pub const HEAD_DRIVE: Drive = {
    let Ok(motor) = Motor::try_new(25, 2, StepMode::Full) else { panic!("motor") };
    let Ok(train) = GearTrain::try_new(&[Stage::new(10, 40), Stage::new(5, 80)]) else {
        panic!("gear train")
    };
    let Ok(drive) = Drive::try_new(motor, train) else { panic!("drive") };
    drive
};

/// Full steps per head revolution of [`HEAD_DRIVE`]: 6400.
pub const HEAD_FULL_STEPS_PER_REV: u32 = {
    let steps = HEAD_DRIVE.head_steps_per_rev();
    assert!(steps.is_integer(), "a whole number of steps per head revolution");
    steps.numerator()
};
const _: () = assert!(HEAD_FULL_STEPS_PER_REV == 6400);

/// The ramp a motor starts with (and returns to when the start-up variables hold none).
///
/// For the seed's head (a 3.6° hybrid stepper behind 1:64, run from 12 V through a chopper):
/// 500 steps/s start-stop (28.1°/s of the head), 2500 steps/s cruise (140.6°/s), 20,000
/// steps/s². `docs/motion.md` explains how to choose them for another motor.
pub const DEFAULT_RAMP: RampConfig = RampConfig {
    profile: RampProfile::Linear,
    start_rate_sps: 500,
    max_rate_sps: 2500,
    accel: 20_000,
};

/// [`DEFAULT_RAMP`]'s support points as `m c` carries them (four bytes each, the first
/// `.1` of them), worked out by the compiler: the module installs them without the ramp setup's
/// code (which runs on the host for any other ramp).
pub const DEFAULT_POINTS: ([u8; 4 * MAX_RAMP_POINTS], usize) =
    match Planner::<MAX_RAMP_POINTS>::try_new(Axis::params(&DEFAULT_RAMP)) {
        Ok(planner) => planner.points_le_bytes(),
        Err(_) => panic!("the default ramp plans"),
    };

/// The support points of `config`'s ramp for the module's timer, as `m c` carries them: the
/// ramp setup of `emr-ramp`, run by the host.
///
/// # Errors
/// [`MotionError::BadRamp`] for parameters the planner refuses.
pub fn ramp_table(config: &RampConfig) -> Result<RampTable, MotionError> {
    let planner = Axis::plan(config)?;
    RampTable::from_points(planner.support_points().map(|p| (p.step, p.interval_ticks)))
        .ok_or(MotionError::BadRamp(PlanError::TooManySupportPoints))
}

/// The step to output, as the step interrupt drives it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct StepOut {
    /// Timer ticks from the previous step to this one.
    pub interval_ticks: u16,
    /// Direction of this step (clockwise = [`Direction::Forward`]).
    pub direction: Direction,
    /// The driver's phase after this step, in half-steps (0 … 7).
    pub phase: u8,
}

/// One motor's motion state.
///
/// [`Axis::NEW`] has no ramp yet: install one ([`Axis::install`]) before the first move. The
/// module installs [`DEFAULT_RAMP`] when it starts.
// `repr(C)`, small fields first: the AVR reaches 63 bytes from a pointer with one instruction,
// so the flags and the planner's per-step fields (at its start) stay within reach.
#[repr(C)]
#[derive(Debug, Clone)]
pub struct Axis {
    /// Step interrupt running (set by the board's timer, read by the logic).
    pub running: bool,
    flags: MotorFlags,
    /// Half-steps mod 8 since the driver's home state.
    phase: u8,
    /// `m a` was asked: reset and disable once the homing move is over.
    disable_when_idle: bool,
    config: RampConfig,
    planner: Planner,
}

/// Why a motor command cannot be carried out.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MotionError {
    /// The ramp parameters are invalid (zero rate, n_s > n_0, …).
    BadRamp(PlanError),
    /// The motor moves; the command needs it standing.
    Moving,
    /// A target outside the position range.
    OutOfRange,
    /// A fault switched the motor off.
    Fault,
}

impl Axis {
    /// A motor without a ramp yet ([`Planner::UNBUILT`], a zero ramp configuration), switched
    /// off, full-step mode, at phase 0. Every byte is zero, so the firmware's `static` of the
    /// axes costs no program memory.
    pub const NEW: Self = Self {
        planner: Planner::UNBUILT,
        config: RampConfig {
            profile: RampProfile::Linear,
            start_rate_sps: 0,
            max_rate_sps: 0,
            accel: 0,
        },
        flags: MotorFlags(0),
        phase: 0,
        disable_when_idle: false,
        running: false,
    };

    /// The planner parameters of `config` for the module's timer.
    #[allow(clippy::cast_lossless)] // Reason: a `const fn`, where `u32::from` is not callable.
    pub const fn params(config: &RampConfig) -> Params {
        let accel = config.accel as u32;
        let profile = match config.profile {
            RampProfile::Linear => Profile::Linear { accel_steps_per_s2: accel },
            RampProfile::SCurve => Profile::SCurve { accel_steps_per_s2: accel },
            RampProfile::Exponential => Profile::Exponential { tau_ms: config.accel },
        };
        Params {
            profile,
            start_stop_rate_steps_per_s: config.start_rate_sps as u32,
            target_rate_steps_per_s: config.max_rate_sps as u32,
            timer_hz: TIMER_HZ,
        }
    }

    /// Builds the planner of `config` with the ramp setup (on the host: the module takes the
    /// support points instead, [`Axis::configure`]).
    ///
    /// # Errors
    /// [`MotionError::BadRamp`].
    pub fn plan(config: &RampConfig) -> Result<Planner, MotionError> {
        Planner::try_new(Self::params(config)).map_err(MotionError::BadRamp)
    }

    /// Installs the ramp whose support points are `points` (four bytes each, as `m c` carries
    /// them: the host planned them for `config`, [`ramp_table`]), keeping the position;
    /// remembers `config` as the motor's ramp. The points must begin at `config`'s start-stop
    /// interval and end at its cruise interval (`⌈TIMER_HZ / n⌉`; a single point, for a ramp
    /// shorter than a step, at the start-stop interval), rise in ramp index from 0
    /// and never rise in interval. The axis is unchanged on an error. Cheap (a division per
    /// point).
    ///
    /// # Errors
    /// [`MotionError::Moving`] while a move runs, else [`MotionError::BadRamp`] for points
    /// that are no ramp of `config`.
    pub fn configure(&mut self, config: &RampConfig, points: &[u8]) -> Result<(), MotionError> {
        if self.is_moving() {
            return Err(MotionError::Moving);
        }
        let interval = |at: usize| match points.get(at..at + 2) {
            Some(&[low, high]) => u32::from(u16::from_le_bytes([low, high])),
            _ => 0,
        };
        // The planner's out-of-line division: `u32::div_ceil` inlined twice here cost 100 B.
        let of_rate = |rate: u16| emr_ramp::interval_ticks(TIMER_HZ, u32::from(rate.max(1)));
        let last = points.len().wrapping_sub(2);
        // One point: a ramp shorter than a step, which cruises at the start-stop rate (the
        // planner's table for a top rate within a step of the start rate).
        let cruise = if points.len() == 4 { config.start_rate_sps } else { config.max_rate_sps };
        if config.start_rate_sps == 0
            || interval(2) != of_rate(config.start_rate_sps)
            || interval(last) != of_rate(cruise)
        {
            return Err(MotionError::BadRamp(PlanError::BadSupportPoints));
        }
        let position = self.position_steps();
        self.planner.try_rebuild_from_points(points, TIMER_HZ).map_err(MotionError::BadRamp)?;
        self.planner.set_position(position);
        self.config = *config;
        Ok(())
    }

    /// Drops the rest of a move a fault interrupted: the planner stands where the motor is.
    ///
    /// # Errors
    /// [`MotionError::Moving`] while the step timer still runs.
    pub fn rest(&mut self) -> Result<(), MotionError> {
        if self.running {
            return Err(MotionError::Moving);
        }
        self.planner.halt();
        Ok(())
    }

    /// Limits the cruise rate to `rate_sps`, within the ramp's `n_s ..= n_0` (a continuous
    /// scan's sweep); the ramp below it is unchanged. Returns the ramp index of the limit: the
    /// steps to reach it from a stop.
    #[inline(never)]
    pub fn limit_rate(&mut self, rate_sps: u32) -> u16 {
        // In 16 bits (the ramp's rates are): the AVR compares 32-bit values at twice the code.
        let rate = u16::try_from(rate_sps).unwrap_or(u16::MAX).clamp(
            self.config.start_rate_sps,
            self.config.max_rate_sps.max(self.config.start_rate_sps),
        );
        match self.planner.try_speed_limit(u32::from(rate)) {
            Ok(limit) => {
                self.planner.set_speed_limit(limit);
                limit.ramp_index()
            }
            Err(_) => self.planner.ramp_steps(),
        }
    }

    /// Lifts [`Axis::limit_rate`].
    pub fn unlimit_rate(&mut self) {
        self.planner.clear_speed_limit();
    }

    /// Installs a copy of a planner built by [`Axis::plan`] from `config`, keeping the
    /// position.
    ///
    /// # Errors
    /// [`MotionError::Moving`] while a move runs.
    pub fn install(&mut self, planner: &Planner, config: RampConfig) -> Result<(), MotionError> {
        if self.is_moving() {
            return Err(MotionError::Moving);
        }
        let position = self.position_steps();
        self.planner = *planner;
        self.planner.set_position(position);
        self.config = config;
        Ok(())
    }

    /// Whether a move is running (a step is planned or the timer still steps).
    #[must_use]
    pub fn is_moving(&self) -> bool {
        // A fault ends the move at once: the plan's rest is abandoned (see `latch_fault`).
        self.running || (!self.faulted() && !self.planner.is_idle())
    }

    /// Steps the planner needs to reach its cruise rate from the start-stop rate.
    #[must_use]
    pub fn ramp_steps(&self) -> i32 {
        i32::from(self.planner.ramp_steps())
    }

    /// The steps the motor makes in `ticks` of the step timer ([`TIMER_HZ`]) at its present
    /// rate, rounded down (0 standing). In 16 bits: one short division.
    #[must_use]
    pub fn steps_within(&self, ticks: u16) -> u16 {
        match self.planner.current_interval_ticks() {
            Some(interval) if interval > 0 => ticks / interval,
            _ => 0,
        }
    }

    /// Position in steps of the current mode.
    #[must_use]
    pub fn position_steps(&self) -> i32 {
        self.planner.position_steps()
    }

    /// The driver's phase in half-steps (0 = home).
    #[must_use]
    pub const fn phase(&self) -> u8 {
        self.phase
    }

    /// Half-step mode.
    #[must_use]
    pub const fn half_step(&self) -> bool {
        self.flags.contains(MotorFlags::HALF_STEP)
    }

    /// A driver fault is latched.
    #[must_use]
    pub const fn faulted(&self) -> bool {
        self.flags.contains(MotorFlags::FAULT)
    }

    /// The driver is enabled.
    #[must_use]
    pub const fn enabled(&self) -> bool {
        self.flags.contains(MotorFlags::ENABLED)
    }

    /// The ramp parameters in use.
    #[must_use]
    pub const fn config(&self) -> RampConfig {
        self.config
    }

    /// Half-steps per step of the current mode.
    const fn phase_stride(&self) -> u8 {
        if self.half_step() { 1 } else { 2 }
    }

    fn advance_phase(&mut self, direction: Direction) {
        let stride = self.phase_stride();
        self.phase = match direction {
            Direction::Forward => self.phase.wrapping_add(stride),
            Direction::Backward => self.phase.wrapping_add(PHASES - stride),
        } % PHASES;
    }

    /// The step interrupt's call: the next step of the planned move, or `None` when the move
    /// is over (the interrupt then stops). Constant time: the planner's walk and a phase
    /// update.
    pub fn next_step(&mut self) -> Option<StepOut> {
        if self.faulted() {
            self.running = false;
            return None;
        }
        match self.planner.next_interval() {
            Some(step) => {
                self.advance_phase(step.direction);
                Some(StepOut {
                    interval_ticks: step.interval_ticks,
                    direction: step.direction,
                    phase: self.phase,
                })
            }
            None => {
                self.running = false;
                None
            }
        }
    }

    /// Plans a move to `target_steps`; the board then starts the step timer.
    ///
    /// # Errors
    /// [`MotionError::Fault`] when the motor is faulted.
    pub fn move_to(&mut self, target_steps: i32) -> Result<(), MotionError> {
        if self.flags.contains(MotorFlags::FAULT) {
            return Err(MotionError::Fault);
        }
        self.disable_when_idle = false;
        self.flags = self.flags.with(MotorFlags::ENABLED, true);
        self.planner.move_to(target_steps);
        Ok(())
    }

    /// Decelerates to a stop.
    pub fn stop(&mut self) {
        self.planner.stop();
    }

    /// One step in the set direction, outside the ramp (`m s`). Returns the phase after it.
    ///
    /// # Errors
    /// [`MotionError::Moving`] during a move, [`MotionError::Fault`].
    pub fn single_step(&mut self) -> Result<StepOut, MotionError> {
        if self.is_moving() {
            return Err(MotionError::Moving);
        }
        if self.flags.contains(MotorFlags::FAULT) {
            return Err(MotionError::Fault);
        }
        let direction = if self.flags.contains(MotorFlags::RIGHT) {
            Direction::Forward
        } else {
            Direction::Backward
        };
        let position = self.planner.position_steps();
        let next = match direction {
            Direction::Forward => position.checked_add(1),
            Direction::Backward => position.checked_sub(1),
        }
        .ok_or(MotionError::OutOfRange)?;
        self.planner.set_position(next);
        self.advance_phase(direction);
        Ok(StepOut { interval_ticks: 0, direction, phase: self.phase })
    }

    /// Sets the direction of single steps.
    pub fn set_right(&mut self, right: bool) {
        self.flags = self.flags.with(MotorFlags::RIGHT, right);
    }

    /// Switches the driver on.
    ///
    /// # Errors
    /// [`MotionError::Fault`] while a fault is latched ([`Axis::clear_fault`] first).
    pub fn enable(&mut self) -> Result<(), MotionError> {
        if self.faulted() {
            return Err(MotionError::Fault);
        }
        self.disable_when_idle = false;
        self.flags = self.flags.with(MotorFlags::ENABLED, true);
        Ok(())
    }

    /// Forgets a latched fault (the driver's fault signal has gone); the motor stays off. Only
    /// once the planner is at rest again ([`Axis::configure`] rebuilds it there): the move the
    /// fault interrupted must not resume.
    pub fn clear_fault(&mut self) {
        if self.planner.is_idle() {
            self.flags = self.flags.with(MotorFlags::FAULT, false);
        }
    }

    /// `m a`: move to the driver's home state (the nearest phase 0), then let
    /// [`Axis::finish_disable`] reset and disable it (seed §6.5.3: the calibration survives).
    /// Returns whether a homing move was planned.
    ///
    /// While a move runs, the homing move follows it (see [`Axis::disable_due`]): the phase at
    /// its end is not known yet.
    pub fn request_disable(&mut self) -> bool {
        self.disable_when_idle = true;
        if !self.enabled() || self.phase == 0 || self.is_moving() {
            return false;
        }
        // Steps of the current mode to the nearest home state.
        // A stride of 1 or 2 half-steps: a shift by 0 or 1.
        let shift = self.phase_stride() - 1;
        let forward = i32::from((PHASES - self.phase) >> shift);
        let backward = i32::from(self.phase >> shift);
        let delta = if forward <= backward { forward } else { -backward };
        let target = self.position_steps().saturating_add(delta);
        self.planner.move_to(target);
        true
    }

    /// Switches the driver off where the motor stands, without homing or resetting it: the
    /// translator keeps its phase, and the next move switches it on again (a scan's head while
    /// it stands at an angle, held by its gearbox).
    pub fn release(&mut self) {
        if !self.is_moving() {
            self.flags = self.flags.with(MotorFlags::ENABLED, false);
        }
    }

    /// Asks for a disable without planning anything now: [`Axis::disable_due`] turns true
    /// once the motor stands (the idle switch-off, a disable asked during a move).
    pub fn request_disable_later(&mut self) {
        self.disable_when_idle = true;
    }

    /// Whether a disable is due now (asked for, and standing).
    #[must_use]
    pub fn disable_due(&self) -> bool {
        self.disable_when_idle && !self.is_moving() && self.enabled()
    }

    /// Marks the driver reset (phase 0) and disabled.
    pub fn finish_disable(&mut self) {
        self.disable_when_idle = false;
        self.phase = 0;
        self.flags = self.flags.with(MotorFlags::ENABLED, false);
    }

    /// Switches between full- and half-step mode, converting the position. A half-step
    /// position between two full steps rounds toward zero; the phase tells the driver's state.
    ///
    /// # Errors
    /// [`MotionError::Moving`].
    pub fn set_half_step(&mut self, half: bool) -> Result<(), MotionError> {
        if self.is_moving() {
            return Err(MotionError::Moving);
        }
        if half == self.half_step() {
            return Ok(());
        }
        let position = self.position_steps();
        let converted = if half {
            position.checked_add(position).ok_or(MotionError::OutOfRange)?
        } else {
            position / 2
        };
        self.planner.set_position(converted);
        self.flags = self.flags.with(MotorFlags::HALF_STEP, half);
        Ok(())
    }

    /// Makes the current position the zero position.
    ///
    /// # Errors
    /// [`MotionError::Moving`].
    pub fn zero(&mut self) -> Result<(), MotionError> {
        if self.is_moving() {
            return Err(MotionError::Moving);
        }
        self.planner.set_position(0);
        Ok(())
    }

    /// Latches a driver fault: the motor stops at once and is switched off.
    pub fn latch_fault(&mut self) {
        // The step interrupt asks `next_step` for its next step and gets none: the motor stops
        // where it is, and the position (the steps handed out) stays right. The rest of the
        // plan stays in the planner until `configure` rebuilds it at rest.
        self.flags = self.flags.with(MotorFlags::FAULT, true).with(MotorFlags::ENABLED, false);
    }

    /// The motor's state for the protocol (§4.6); `home` is the driver's HOME signal where
    /// wired.
    #[must_use]
    pub fn status(&self, home: Option<bool>) -> MotorStatus {
        let planner = &self.planner;
        let home = home.unwrap_or(self.phase == 0);
        MotorStatus {
            flags: self
                .flags
                .with(MotorFlags::MOVING, self.is_moving())
                .with(MotorFlags::REDUCED_CURRENT, self.enabled() && !self.is_moving())
                .with(MotorFlags::HOME, home),
            profile: self.config.profile,
            position_steps: self.position_steps(),
            target_steps: planner.target_steps(),
            interval_ticks: planner.current_interval_ticks().unwrap_or(0),
        }
    }
}

/// The head steps of `angle_cdeg`, rounded to the nearest step (halves up), for
/// `steps_per_rev` steps per head revolution; `None` beyond ±2^24 (±167,772°, 466 turns) or
/// for a step count that does not reduce against 36,000 to at most 63 (see `scale_round`).
///
/// # Rounding
/// Half up. Exact in 32-bit arithmetic: the ratio is reduced by its gcd first.
#[must_use]
#[inline(never)]
pub fn steps_from_cdeg(angle_cdeg: i32, steps_per_rev: u32) -> Option<i32> {
    // steps = angle · S / 36000, reduced: S / 36000 = (S / g) / (36000 / g).
    let (steps, cdeg) = reduced(steps_per_rev);
    scale_round(angle_cdeg, steps, cdeg)
}

/// The head angle of `steps`, rounded to the nearest hundredth of a degree (halves up).
#[must_use]
pub fn cdeg_from_steps(steps: i32, steps_per_rev: u32) -> Option<i32> {
    let (per_rev, cdeg) = reduced(steps_per_rev);
    scale_round(steps, cdeg, per_rev)
}

/// `(S / g, 36000 / g)` for `g = gcd(S, 36000)`.
const fn reduced(steps_per_rev: u32) -> (u32, u32) {
    let g = gcd(steps_per_rev, 36_000);
    (steps_per_rev / g, 36_000 / g)
}

/// The head's `(S / g, 36000 / g)` in full- and half-step mode, worked out by the compiler.
const HEAD_RATIOS: [(u32, u32); 2] =
    [reduced(HEAD_FULL_STEPS_PER_REV), reduced(HEAD_FULL_STEPS_PER_REV * 2)];

/// [`steps_from_cdeg`] for the head ([`HEAD_DRIVE`]) in full- or half-step mode, with no
/// division but the rounding one.
#[must_use]
pub fn head_steps_from_cdeg(angle_cdeg: i32, half_step: bool) -> Option<i32> {
    let (steps, cdeg) = HEAD_RATIOS[usize::from(half_step)];
    scale_round(angle_cdeg, steps, cdeg)
}

/// [`cdeg_from_steps`] for the head in full- or half-step mode.
#[must_use]
pub fn head_cdeg_from_steps(steps: i32, half_step: bool) -> Option<i32> {
    let (per_rev, cdeg) = HEAD_RATIOS[usize::from(half_step)];
    scale_round(steps, cdeg, per_rev)
}

/// `value · numerator / denominator` rounded half up, `floor((2·v·n + d) / (2·d))`; `None`
/// for `|v| > 2^24`, `n > 63` or `d` outside `1 … 2^24` (the head's conversions have `n` ≤ 45).
///
/// # Overflow
/// Within those bounds `|2·v·n| < 2^31 − 2^24` and `d ≤ 2^24`: nothing overflows `i32`, with no
/// division spent on checking it (the AVR's 32-bit division is its slowest routine).
fn scale_round(value: i32, numerator: u32, denominator: u32) -> Option<i32> {
    const LIMIT: u32 = 1 << 24;
    if value.unsigned_abs() > LIMIT || numerator > 63 || denominator == 0 || denominator > LIMIT {
        return None;
    }
    let (n, d) = (numerator as i32, denominator as i32);
    let twice = value.wrapping_mul(n).wrapping_mul(2).wrapping_add(d);
    Some(twice.div_euclid(d.wrapping_mul(2)))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn seed_head_should_convert_angles_exactly() {
        // 0.05625° per full step: 1.8° = 32 steps, 180° = 3200, −90° = −1600.
        assert_eq!(steps_from_cdeg(180, HEAD_FULL_STEPS_PER_REV), Some(32));
        assert_eq!(steps_from_cdeg(18_000, HEAD_FULL_STEPS_PER_REV), Some(3200));
        assert_eq!(steps_from_cdeg(-9_000, HEAD_FULL_STEPS_PER_REV), Some(-1600));
        assert_eq!(cdeg_from_steps(32, HEAD_FULL_STEPS_PER_REV), Some(180));
        // 1 step = 5.625 cdeg: rounds half up to 6.
        assert_eq!(cdeg_from_steps(1, HEAD_FULL_STEPS_PER_REV), Some(6));
        assert_eq!(steps_from_cdeg(i32::MAX, HEAD_FULL_STEPS_PER_REV), None);
    }

    #[test]
    fn disable_should_home_the_phase_first() {
        let mut axis = Axis::NEW;
        axis.configure(&DEFAULT_RAMP, &DEFAULT_POINTS.0[..4 * DEFAULT_POINTS.1]).unwrap();
        axis.enable().unwrap();
        axis.set_right(true);
        for _ in 0..3 {
            axis.single_step().unwrap();
        }
        assert_eq!(axis.phase(), 6, "three full steps = six half-steps");
        assert!(axis.request_disable());
        let mut steps = 0;
        while let Some(step) = axis.next_step() {
            steps += 1;
            assert_eq!(step.direction, Direction::Forward);
        }
        assert_eq!(steps, 1, "one full step forward reaches phase 0");
        assert_eq!(axis.phase(), 0);
        assert!(axis.disable_due());
        axis.finish_disable();
        assert!(!axis.enabled());
        assert_eq!(axis.position_steps(), 4);
    }

    #[test]
    fn bad_ramps_should_be_refused() {
        let bad = RampConfig { start_rate_sps: 0, ..DEFAULT_RAMP };
        assert!(matches!(Axis::plan(&bad), Err(MotionError::BadRamp(_))));
        let inverted = RampConfig { start_rate_sps: 900, max_rate_sps: 100, ..DEFAULT_RAMP };
        assert!(matches!(
            Axis::plan(&inverted),
            Err(MotionError::BadRamp(PlanError::StartRateAboveTarget))
        ));
    }
}
