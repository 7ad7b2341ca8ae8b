//! The two steppers: their axes, shared with Timer1's compare interrupts, and the module's
//! [`emr_module::board::Motors`] on them.

use core::cell::RefCell;

use avr_device::interrupt::{self, Mutex};
use emr_module::motion::{Axis, StepOut};
use emr_ramp::Direction;

use crate::chip;

static AXES: Mutex<RefCell<[Axis; 2]>> = Mutex::new(RefCell::new([Axis::NEW, Axis::NEW]));

/// Sets up Timer1 and the driver lines.
pub fn init() {
    chip::stepper_init();
}

/// Called by motor `index`'s compare interrupt: the hardware has just raised its STEP line at
/// the planned tick. Plans the next step, then ends the pulse (its width is this handler's
/// run time, several microseconds, above the L297's and A4988's minimum).
pub fn on_compare(index: usize) {
    interrupt::free(|cs| {
        let mut axes = AXES.borrow(cs).borrow_mut();
        match axes[index].next_step() {
            Some(step) => {
                chip::stepper_direction(index, step.direction == Direction::Forward);
                chip::stepper_schedule(index, step.interval_ticks, false);
            }
            None => chip::stepper_halt(index),
        }
    });
    chip::stepper_force(index, false);
}

/// Runs `f` on motor `index`'s axis with the interrupts held off.
pub fn with_axis<R>(index: usize, f: impl FnOnce(&mut Axis) -> R) -> R {
    interrupt::free(|cs| f(&mut AXES.borrow(cs).borrow_mut()[index]))
}

/// Starts stepping the planned move if the timer does not step this motor already.
pub fn start(index: usize) {
    interrupt::free(|cs| {
        let mut axes = AXES.borrow(cs).borrow_mut();
        let axis = &mut axes[index];
        if axis.running {
            return;
        }
        if let Some(step) = axis.next_step() {
            axis.running = true;
            chip::stepper_direction(index, step.direction == Direction::Forward);
            chip::stepper_schedule(index, step.interval_ticks, true);
        }
    });
}

/// One step now, outside the timer's schedule.
pub fn single(index: usize, step: StepOut) {
    chip::stepper_direction(index, step.direction == Direction::Forward);
    // DIR set-up time before the edge: a microsecond is ample for the L297 and the A4988.
    avr_device::asm::delay_cycles(16);
    chip::stepper_force(index, true);
    avr_device::asm::delay_cycles(32);
    chip::stepper_force(index, false);
}
