//! The two steppers: their axes, shared with Timer1's compare interrupts, and the module's
//! [`emr_module::board::Motors`] on them. Each motor is driven as its [`DriveMode`] says, chosen
//! at run time (`m d`, options 4 and 5): a translator's STEP/DIR lines, or four phase outputs
//! with the seed's drive sequences (Tables 14–16).
//!
//! The axes are reached with the interrupts off only: by the compare interrupts (the AVR clears
//! the I flag on entry) and through [`with_axis`]. The main loop can only reach [`with_axis`]
//! through the one [`AxisLock`], borrowed mutably for the call, which also lets
//! [`with_idle_axis`] lend an axis whose interrupt is off with the interrupts on.
#![allow(unsafe_code)] // Reason: the idle axis is lent without a critical section (see `with_idle_axis`).

use emr_module::motion::{Axis, StepOut};
use emr_module::motors::DriverLines;
use emr_proto::DriveMode;
use emr_ramp::{Direction, PhaseSequence, phase_pattern};

use crate::chip;
use crate::shared::Shared;

/// One motor: its axis, and what its pins do.
struct Motor {
    axis: Axis,
    /// How the pins drive it.
    mode: DriveMode,
    /// In phase drive: the phase the outputs show (half-steps mod 8, as the axis counts).
    phase: u8,
    /// In phase drive: the phase of the step the timer makes next.
    next: u8,
    /// The driver's lines as the module set them (a phase-driven motor's outputs are off while
    /// it is disabled, and half-step mode picks Table 15).
    lines: DriverLines,
}

impl Motor {
    const NEW: Self =
        Self { axis: Axis::NEW, mode: DriveMode::Translator, phase: 0, next: 0, lines: DriverLines::OFF };

    /// Whether the motor is in phase drive.
    fn phased(&self) -> bool {
        self.mode != DriveMode::Translator
    }

    /// Puts the pattern of its phase on a phase-driven motor's outputs (all off while it is
    /// disabled); nothing for a translator. Interrupts off (the caller holds them).
    fn show_phase(&self, index: usize) {
        let sequence = match (self.mode, self.lines.half_step) {
            (DriveMode::Translator, _) => return,
            (DriveMode::BipolarPhases, true) => PhaseSequence::BipolarHalf,
            (DriveMode::BipolarPhases, false) => PhaseSequence::BipolarFull,
            (DriveMode::UnipolarPhases, _) => PhaseSequence::UnipolarFull,
        };
        let pattern = phase_pattern(sequence, sequence.step_of_phase(self.phase));
        chip::phase_output(index, if self.lines.enabled { pattern } else { 0 });
    }
}

/// Both motors, reached with the interrupts off (see the module docs).
static MOTORS: Shared<[Motor; 2]> = Shared::new([Motor::NEW, Motor::NEW]);

/// The right to touch the axes from the main loop; one exists, owned by the board.
pub struct AxisLock {
    _private: (),
}

/// Sets up Timer1 and the driver lines; returns the main loop's [`AxisLock`].
pub fn init() -> AxisLock {
    chip::stepper_init();
    AxisLock { _private: () }
}

/// Runs `f` on motor `index` (0 or 1; any other index is taken as 1) with the interrupts off.
#[inline(always)]
fn with_motor<R>(index: usize, f: impl FnOnce(&mut Motor) -> R) -> R {
    MOTORS.with_element(index, f)
}

/// Called by motor `index`'s compare interrupt: a translator's STEP line has just risen at the
/// planned tick (a phase-driven motor makes its step now). Plans the next step, then ends the
/// pulse (its width is this handler's run time, several microseconds, above the L297's and
/// A4988's minimum).
#[inline(never)]
pub fn on_compare(index: usize) {
    // SAFETY: an interrupt handler; the reference ends with it.
    let motor = &mut unsafe { MOTORS.in_handler() }[index & 1];
    let made = motor.next;
    let next = motor.axis.next_step();
    match next {
        Some(step) => {
            if !motor.phased() {
                chip::stepper_direction(index, step.direction == Direction::Forward);
            }
            chip::stepper_schedule(index, step.interval_ticks, false, false);
        }
        None => chip::stepper_halt(index),
    }
    if motor.phased() {
        motor.phase = made;
        if let Some(step) = next {
            motor.next = step.phase;
        }
        motor.show_phase(index);
    } else {
        chip::stepper_end_pulse(index, next.is_some());
    }
}

/// Runs `f` on motor `index`'s axis with the interrupts held off.
#[inline(always)]
pub fn with_axis<R>(_lock: &mut AxisLock, index: usize, f: impl FnOnce(&mut Axis) -> R) -> R {
    with_motor(index, |motor| f(&mut motor.axis))
}

/// Runs `f` on motor `index`'s axis with the interrupts on, if the axis is idle; `None` while
/// the timer steps it.
///
/// An axis whose `running` flag is clear has its compare interrupt off: the handler clears the
/// flag and stops the interrupt in one go, and only [`start`] (in the main loop, interrupts off)
/// sets the flag and turns the interrupt on. So nothing but `f` touches the axis meanwhile; the
/// other motor's handler reaches only its own element.
#[inline(always)]
pub fn with_idle_axis<R>(
    lock: &mut AxisLock,
    index: usize,
    f: impl FnOnce(&mut Axis) -> R,
) -> Option<R> {
    if with_axis(lock, index, |axis| axis.running) {
        return None;
    }
    // SAFETY: the axis is idle (see above) and `lock` is borrowed mutably for this call, so no
    // other reference to this element is alive; the element is reached without a reference to
    // the other one.
    let motor = unsafe { &mut *MOTORS.element_ptr(index) };
    Some(f(&mut motor.axis))
}

/// Starts stepping the planned move if the timer does not step this motor already.
pub fn start(lock: &mut AxisLock, index: usize) {
    let _ = lock;
    with_motor(index, |motor| {
        if motor.axis.running {
            return;
        }
        if let Some(step) = motor.axis.next_step() {
            motor.axis.running = true;
            let phased = motor.phased();
            if !phased {
                chip::stepper_direction(index, step.direction == Direction::Forward);
            }
            motor.next = step.phase;
            chip::stepper_schedule(index, step.interval_ticks, true, !phased);
        }
    });
}

/// One step now, outside the timer's schedule (the motor stands: a translator's STEP line is
/// disconnected from the timer and follows its PORT bit).
pub fn single(index: usize, step: StepOut) {
    let phased = with_motor(index, |motor| {
        if motor.phased() {
            motor.phase = step.phase;
            motor.show_phase(index);
        }
        motor.phased()
    });
    if phased {
        return;
    }
    chip::stepper_direction(index, step.direction == Direction::Forward);
    // DIR set-up time before the edge: a microsecond is ample for the L297 and the A4988.
    avr_device::asm::delay_cycles(16);
    chip::stepper_step_line(index, true);
    avr_device::asm::delay_cycles(32);
    chip::stepper_step_line(index, false);
}

/// The driver's inputs: a translator's static lines, or a phase-driven motor's outputs (on,
/// with the pattern of its phase, or all off).
pub fn driver(index: usize, lines: DriverLines) {
    let phased = with_motor(index, |motor| {
        motor.lines = lines;
        motor.show_phase(index);
        motor.phased()
    });
    if !phased {
        chip::stepper_driver(index, lines);
    }
}

/// The translator's RESET pulse; a phase-driven motor is at the home phase (the module homes
/// it by stepping before it disables it).
pub fn reset(index: usize) {
    let phased = with_motor(index, |motor| {
        motor.phase = 0;
        motor.show_phase(index);
        motor.phased()
    });
    if !phased {
        chip::stepper_reset(index);
    }
}

/// The translator's HOME output where wired; none in phase drive.
pub fn home(index: usize) -> Option<bool> {
    if with_motor(index, |motor| motor.phased()) { None } else { chip::stepper_home(index) }
}

/// How motor `index`'s pins drive it from now on (the module sets it while the motor stands
/// disabled): its pins are first put in the new mode's rest state.
pub fn set_drive_mode(index: usize, mode: DriveMode) {
    with_motor(index, |motor| {
        motor.mode = mode;
        motor.phase = 0;
        motor.next = 0;
        chip::stepper_driver(index, DriverLines::OFF);
        chip::phase_output(index, 0);
    });
}
