//! The two steppers: their axes, shared with Timer1's compare interrupts, and the module's
//! [`emr_module::board::Motors`] on them.
//!
//! The axes live in one static that only code running with the interrupts off touches: the
//! compare interrupts (the AVR clears the I flag on entry) and [`with_axis`], which clears it
//! itself. The main loop can only reach [`with_axis`] through the one [`AxisLock`], borrowed
//! mutably for the call, so two borrows of the axes never overlap. That replaces a
//! `Mutex<RefCell<…>>`, whose borrow flag and panic path every call site would inline.
#![allow(unsafe_code)] // Reason: the axes' static, accessed with the interrupts off.

use core::cell::UnsafeCell;

use emr_module::motion::{Axis, StepOut};
use emr_ramp::{Direction, PhaseSequence, phase_pattern};

use crate::chip;

/// The axes, reachable only with the interrupts off (see the module docs).
struct Axes(UnsafeCell<[Axis; 2]>);

// SAFETY: every access happens with the interrupts off on the single core, and the accesses of
// the main loop are serialised by `AxisLock` (see the module docs).
unsafe impl Sync for Axes {}

static AXES: Axes = Axes(UnsafeCell::new([Axis::NEW, Axis::NEW]));

/// A motor in phase drive (`chip::phase_winding`): what its four outputs show.
#[derive(Clone, Copy)]
struct Phases {
    /// The driver phase the outputs show (half-steps mod 8, as the axis counts).
    phase: u8,
    /// The phase of the step the timer makes next.
    next: u8,
    /// The module has the driver enabled (else every output is off).
    enabled: bool,
    /// Half-step mode (the bipolar motor's Table 15 instead of 14).
    half: bool,
}

/// [`Phases`] of both motors, reached only with the interrupts off, like the axes.
struct PhaseOutputs(UnsafeCell<[Phases; 2]>);

// SAFETY: as `Axes`.
unsafe impl Sync for PhaseOutputs {}

static PHASES: PhaseOutputs =
    PhaseOutputs(UnsafeCell::new([Phases { phase: 0, next: 0, enabled: false, half: false }; 2]));

/// Changes what motor `index`'s phase outputs show — its phase (the step just made), the next
/// step's phase, the driver's state (enabled, half step) — and puts the pattern of its phase
/// on its pins; nothing for a motor with a translator. One routine for every caller (the step
/// interrupt, a single step, the driver's inputs, a reset), with the interrupts held off.
#[inline(never)]
fn phases(index: usize, phase: Option<u8>, next: Option<u8>, driver: Option<(bool, bool)>) {
    let Some(winding) = chip::phase_winding(index) else { return };
    let sreg = chip::interrupts_off();
    // SAFETY: the interrupts are off, and no other reference to the element is alive.
    let state = unsafe { &mut *PHASES.0.get().cast::<Phases>().add(index & 1) };
    if let Some(phase) = phase {
        state.phase = phase;
    }
    if let Some(next) = next {
        state.next = next;
    }
    if let Some((enabled, half)) = driver {
        (state.enabled, state.half) = (enabled, half);
    }
    let sequence = match (winding, state.half) {
        (chip::Winding::Bipolar, true) => PhaseSequence::BipolarHalf,
        (chip::Winding::Bipolar, false) => PhaseSequence::BipolarFull,
        (chip::Winding::Unipolar, _) => PhaseSequence::UnipolarFull,
    };
    let pattern = phase_pattern(sequence, sequence.step_of_phase(state.phase));
    chip::phase_output(index, if state.enabled { pattern } else { 0 });
    chip::interrupts_restore(sreg);
}

/// The phase of the step the timer makes next, of a phase-driven motor.
fn next_phase(index: usize) -> Option<u8> {
    chip::phase_winding(index)?;
    // SAFETY: called by the step interrupt and by `start` (interrupts off), as `phases`.
    Some(unsafe { (*PHASES.0.get().cast::<Phases>().add(index & 1)).next })
}

/// The driver's inputs: a translator's static lines, or a phase-driven motor's outputs (on,
/// with the pattern of its phase, or all off).
pub fn driver(index: usize, enabled: bool, half_step: bool, reduced_current: bool) {
    chip::stepper_driver(index, enabled, half_step, reduced_current);
    phases(index, None, None, Some((enabled, half_step)));
}

/// The translator's RESET pulse; a phase-driven motor is at the home phase (the module homes
/// it by stepping before it disables it).
pub fn reset(index: usize) {
    chip::stepper_reset(index);
    phases(index, Some(0), None, None);
}

/// The right to touch the axes from the main loop; one exists, owned by the board.
pub struct AxisLock {
    _private: (),
}

/// Sets up Timer1 and the driver lines; returns the main loop's [`AxisLock`].
pub fn init() -> AxisLock {
    chip::stepper_init();
    AxisLock { _private: () }
}

/// Motor `index`'s axis (0 or 1; any other index is taken as 1).
///
/// # Safety
/// No other reference to this axis may be alive while the returned one is used: the interrupts
/// are off, or the axis is idle (see [`with_idle_axis`]). The element is reached without a
/// reference to the whole array, so the two axes may be borrowed at the same time.
unsafe fn axis(index: usize) -> &'static mut Axis {
    // SAFETY: the index is masked into the array, and the caller guarantees exclusive access to
    // that element.
    unsafe { &mut *AXES.0.get().cast::<Axis>().add(index & 1) }
}

/// Called by motor `index`'s compare interrupt: the hardware has just raised its STEP line at
/// the planned tick. Plans the next step, then ends the pulse (its width is this handler's
/// run time, several microseconds, above the L297's and A4988's minimum).
#[inline(never)]
pub fn on_compare(index: usize) {
    // SAFETY: an interrupt handler runs with the interrupts off, and the main loop holds no
    // reference while the interrupts are on.
    let axis = unsafe { axis(index) };
    // A phase-driven motor makes the step now: the pattern of the phase planned for it.
    let made = next_phase(index);
    let next = axis.next_step();
    match next {
        Some(step) => {
            chip::stepper_direction(index, step.direction == Direction::Forward);
            chip::stepper_schedule(index, step.interval_ticks, false);
        }
        None => chip::stepper_halt(index),
    }
    if made.is_some() {
        phases(index, made, next.map(|step| step.phase), None);
    } else {
        chip::stepper_end_pulse(index, next.is_some());
    }
}

/// Runs `f` on motor `index`'s axis with the interrupts held off.
#[inline(always)]
pub fn with_axis<R>(_lock: &mut AxisLock, index: usize, f: impl FnOnce(&mut Axis) -> R) -> R {
    let sreg = chip::interrupts_off();
    // SAFETY: the interrupts are off, and `_lock`, borrowed mutably for this call, is the only
    // way the main loop reaches the axes: no other reference is alive.
    let result = f(unsafe { axis(index) });
    chip::interrupts_restore(sreg);
    result
}

/// Runs `f` on motor `index`'s axis with the interrupts on, if the axis is idle; `None` while
/// the timer steps it.
///
/// An axis whose `running` flag is clear has its compare interrupt off: the handler clears the
/// flag and stops the interrupt in one go, and only [`start`] (in the main loop, interrupts off)
/// sets the flag and turns the interrupt on. So nothing but `f` touches the axis meanwhile; the
/// other motor's handler reaches only its own axis.
#[inline(always)]
pub fn with_idle_axis<R>(
    lock: &mut AxisLock,
    index: usize,
    f: impl FnOnce(&mut Axis) -> R,
) -> Option<R> {
    if with_axis(lock, index, |axis| axis.running) {
        return None;
    }
    // SAFETY: the axis is idle (see above), and `lock` is borrowed mutably for this call.
    Some(f(unsafe { axis(index) }))
}

/// Starts stepping the planned move if the timer does not step this motor already.
pub fn start(lock: &mut AxisLock, index: usize) {
    with_axis(lock, index, |axis| {
        if axis.running {
            return;
        }
        if let Some(step) = axis.next_step() {
            axis.running = true;
            chip::stepper_direction(index, step.direction == Direction::Forward);
            chip::stepper_schedule(index, step.interval_ticks, true);
            phases(index, None, Some(step.phase), None);
        }
    });
}

/// One step now, outside the timer's schedule (the motor stands: its STEP line is disconnected
/// from the timer and follows its PORT bit).
pub fn single(index: usize, step: StepOut) {
    if chip::phase_winding(index).is_some() {
        phases(index, Some(step.phase), None, None);
        return;
    }
    chip::stepper_direction(index, step.direction == Direction::Forward);
    // DIR set-up time before the edge: a microsecond is ample for the L297 and the A4988.
    avr_device::asm::delay_cycles(16);
    chip::stepper_step_line(index, true);
    avr_device::asm::delay_cycles(32);
    chip::stepper_step_line(index, false);
}
