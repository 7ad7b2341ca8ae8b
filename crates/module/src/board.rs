//! The hardware the module's logic needs, as small traits.
//!
//! The firmware implements them on the AVR's registers (`firmware/src/board.rs`); the host's
//! simulator implements them on a model of the board; [`crate::testing`] has plain reference
//! implementations. The logic never touches a register, a pin or a clock directly.

use emr_proto::{DriveMode, MotorId};

use crate::motion::{Axis, StepOut};
use crate::motors::DriverLines;

/// A byte-oriented serial link: the UART.
///
/// # Contract
/// - [`SerialLink::read_byte`] MUST NOT block: it returns a byte already received (from an
///   interrupt-filled ring buffer on the firmware) or `None`.
/// - [`SerialLink::write_byte`] MAY block until the byte is accepted by the transmitter, but
///   MUST NOT lose it.
/// - Bytes MUST come out of `read_byte` in the order they arrived. Bytes lost to a full receive
///   buffer MUST be counted and reported by [`SerialLink::take_overruns`].
///
/// ```
/// use emr_module::board::SerialLink;
/// use std::collections::VecDeque;
///
/// struct Loop { rx: VecDeque<u8>, tx: Vec<u8> }
/// impl SerialLink for Loop {
///     fn read_byte(&mut self) -> Option<u8> { self.rx.pop_front() }
///     fn write_byte(&mut self, byte: u8) { self.tx.push(byte) }
///     fn take_overruns(&mut self) -> u16 { 0 }
/// }
/// ```
pub trait SerialLink {
    /// The next received byte, if any.
    fn read_byte(&mut self) -> Option<u8>;
    /// Sends one byte.
    fn write_byte(&mut self, byte: u8);
    /// Bytes lost since the last call (the receive buffer was full), resetting the count.
    fn take_overruns(&mut self) -> u16;
}

/// Time and the MCU's own services.
///
/// # Contract
/// - [`System::now_ms`] MUST count milliseconds since start-up, monotonically, wrapping at
///   `u32::MAX`; it MUST NOT fail.
/// - [`System::restart`] MUST restart the MCU (on the firmware: through the watchdog, so that
///   the reset cause says so) and MAY return first (the simulation returns and marks the
///   board as restarting).
/// - [`System::feed_watchdog`] MUST be cheap; the logic calls it at least every 100 ms.
/// - [`System::delay_us`] MUST wait at least `us` microseconds (interrupts keep running) and
///   SHOULD not wait much longer; [`System::now_ms`] advances meanwhile.
/// - [`System::idle`] MUST put the MCU in its idle sleep until the next interrupt (a received
///   byte, the millisecond tick, a step); [`System::asleep_ms`] MUST count the milliseconds
///   spent there since start-up.
pub trait System {
    /// Sleeps until the next interrupt.
    fn idle(&mut self);
    /// Milliseconds spent in [`System::idle`] since start-up.
    fn asleep_ms(&mut self) -> u32;
    /// Milliseconds since start-up.
    fn now_ms(&mut self) -> u32;
    /// Busy-waits.
    fn delay_us(&mut self, us: u16);
    /// Restarts the MCU.
    fn restart(&mut self);
    /// Resets the watchdog timer.
    fn feed_watchdog(&mut self);
}

/// The sensors' analog side: the MCU's ADC and the sensor supply switch.
///
/// # Contract
/// - [`Sensors::read_adc`] MUST return a fresh 10-bit conversion (0 … 1023) of the ADC channel
///   wired to sensor input `input` (1 … 8), or `None` when that input has no channel on this
///   board. It MAY block for one conversion (≈ 110 µs).
/// - [`Sensors::select_power`] MUST power supply line `line` (1 … 15) of the 74HCT4514 alone,
///   or no line for `None` (decoder address 0), within a microsecond.
pub trait Sensors {
    /// Converts the ADC channel of input 1 … 8.
    fn read_adc(&mut self, input: u8) -> Option<u16>;
    /// Powers one supply line, or none.
    fn select_power(&mut self, line: Option<u8>);
}

/// The two steppers' drivers and their step timer (seed §6.5.3).
///
/// # Contract
/// - The board owns both [`Axis`] values. [`Motors::with_axis`] MUST run `f` with the axis's
///   step interrupt held off, and MUST NOT be called from that interrupt.
///   [`Motors::with_idle_axis`] MUST run `f` only while the axis's step timer is idle (and
///   return `None` otherwise); it MAY leave the interrupts on meanwhile, since the timer does
///   not touch an idle axis.
/// - [`Motors::start_steps`] MUST, if the motor's step timer is idle, take the axis's next
///   step ([`Axis::next_step`]) and schedule it after its interval, setting the direction
///   output first; from then on the timer MUST call [`Axis::next_step`] at each step and output
///   the step at the exact tick, until it returns `None`, and then stop and clear
///   [`Axis::running`]. If the timer runs already, it MUST do nothing.
/// - [`Motors::output_step`] MUST output one step now (a single `m s` step).
/// - [`Motors::set_driver`] MUST set the driver's ENABLE, HALF/FULL and reduced-current
///   inputs (for a motor in phase drive: its four outputs, off while disabled);
///   [`Motors::reset_driver`] MUST pulse its RESET input where one is wired (and do nothing
///   otherwise; a motor in phase drive is at its home phase).
/// - [`Motors::set_drive_mode`] MUST from then on drive the motor's pins as `mode` says: a
///   translator's STEP and DIR, or four phase outputs with the seed's sequences; the module
///   calls it only while the motor stands disabled.
/// - [`Motors::home`] MUST return the driver's HOME output, `None` where not wired;
///   [`Motors::fault`] whether the driver signals over-temperature or overload (false where
///   not wired).
pub trait Motors {
    /// Runs `f` on `motor`'s axis, the step interrupt held off.
    fn with_axis<R>(&mut self, motor: MotorId, f: impl FnOnce(&mut Axis) -> R) -> R;
    /// Runs `f` on `motor`'s axis if its step timer is idle ([`Axis::running`] clear), for work
    /// too slow to hold the step interrupts off (building a planner); `None` while the timer
    /// steps the motor. The default holds the interrupt off like [`Motors::with_axis`].
    fn with_idle_axis<R>(&mut self, motor: MotorId, f: impl FnOnce(&mut Axis) -> R) -> Option<R> {
        self.with_axis(motor, |axis| if axis.running { None } else { Some(f(axis)) })
    }
    /// Starts stepping the planned move, if the timer is idle.
    fn start_steps(&mut self, motor: MotorId);
    /// One step now.
    fn output_step(&mut self, motor: MotorId, step: StepOut);
    /// The driver's static inputs.
    fn set_driver(&mut self, motor: MotorId, lines: DriverLines);
    /// How the motor's pins drive it.
    fn set_drive_mode(&mut self, motor: MotorId, mode: DriveMode);
    /// Pulses RESET.
    fn reset_driver(&mut self, motor: MotorId);
    /// The HOME output.
    fn home(&mut self, motor: MotorId) -> Option<bool>;
    /// The fault input.
    fn fault(&mut self, motor: MotorId) -> bool;
}

/// Everything the module's logic drives, bundled so that one value is passed around.
///
/// The I²C bus is [`embedded_hal::i2c::I2c`]: the EEPROM and the PCF8591 converters sit on it,
/// with the module as the bus master.
pub trait Board: System + Sensors + Motors {
    /// The sine table the local map uses (in flash on the AVR: the table is 362 bytes).
    type Sine: emr_localmap::SineTable;
    /// The serial link to the host.
    type Link: SerialLink;
    /// The I²C bus, module as master.
    type Bus: embedded_hal::i2c::I2c;

    /// The serial link.
    fn link(&mut self) -> &mut Self::Link;
    /// The I²C bus.
    fn bus(&mut self) -> &mut Self::Bus;
    /// The sine table.
    fn sine(&self) -> Self::Sine;

    /// Copies the first bytes of [`DEFAULT_POINTS`](crate::motion::DEFAULT_POINTS) into `out`,
    /// as many as it holds. The firmware keeps them in flash: as a constant they would be
    /// copied into the AVR's SRAM at reset.
    fn default_ramp_points(&self, out: &mut [u8]) {
        for (to, from) in out.iter_mut().zip(crate::motion::DEFAULT_POINTS.0) {
            *to = from;
        }
    }
}

/// Whether the millisecond clock `now_ms` has reached `deadline_ms` (wrapping: a deadline up to
/// 24 days ahead is in the future).
#[inline(never)] // A 32-bit subtraction and comparison: one copy for its callers.
pub(crate) const fn reached(now_ms: u32, deadline_ms: u32) -> bool {
    now_ms.wrapping_sub(deadline_ms) < u32::MAX / 2
}
