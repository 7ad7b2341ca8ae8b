//! The AVR board: the module's hardware traits on this MCU's peripherals.

use emr_module::board::{Board, Motors, Sensors, System};
use emr_module::motion::{Axis, StepOut};
use emr_module::motors::DriverLines;
use emr_proto::{DriveMode, MotorId};

use crate::twi::Twi;
use crate::uart::Uart;
use crate::{chip, clock, stepper};

/// The board the firmware runs on.
pub struct AvrBoard {
    uart: Uart,
    twi: Twi,
    axes: stepper::AxisLock,
}

impl AvrBoard {
    /// Brings up the interfaces (seed §6.6.2: "initialise the interfaces"). Interrupts are still
    /// off; `main` enables them.
    pub fn new() -> Self {
        clock::init();
        chip::adc_init();
        chip::power_init();
        let axes = stepper::init();
        Self { uart: Uart::new(), twi: Twi::new(), axes }
    }
}

impl System for AvrBoard {
    fn now_ms(&mut self) -> u32 {
        clock::now_ms()
    }

    fn idle(&mut self) {
        clock::idle();
    }

    fn asleep_ms(&mut self) -> u32 {
        clock::asleep_ms()
    }

    fn delay_us(&mut self, us: u16) {
        // Four cycles per loop of `delay_cycles`; 16 cycles per microsecond.
        avr_device::asm::delay_cycles(u32::from(us) * (chip::CPU_HZ / 1_000_000));
    }

    fn restart(&mut self) {
        // The shortest watchdog period, then wait for it: the reset cause will say "watchdog".
        chip::watchdog_enable(chip::WATCHDOG_16MS);
        loop {
            core::hint::spin_loop();
        }
    }

    fn feed_watchdog(&mut self) {
        avr_device::asm::wdr();
    }
}

impl Sensors for AvrBoard {
    fn read_adc(&mut self, input: u8) -> Option<u16> {
        chip::adc_channel(input).map(chip::adc_read)
    }

    fn select_power(&mut self, line: Option<u8>) {
        chip::power_select(line.unwrap_or(0));
    }
}

impl Motors for AvrBoard {
    fn with_axis<R>(&mut self, motor: MotorId, f: impl FnOnce(&mut Axis) -> R) -> R {
        stepper::with_axis(&mut self.axes, motor.index(), f)
    }

    fn with_idle_axis<R>(&mut self, motor: MotorId, f: impl FnOnce(&mut Axis) -> R) -> Option<R> {
        stepper::with_idle_axis(&mut self.axes, motor.index(), f)
    }

    fn start_steps(&mut self, motor: MotorId) {
        stepper::start(&mut self.axes, motor.index());
    }

    fn output_step(&mut self, motor: MotorId, step: StepOut) {
        stepper::single(motor.index(), step);
    }

    fn set_driver(&mut self, motor: MotorId, lines: DriverLines) {
        stepper::driver(motor.index(), lines);
    }

    fn set_drive_mode(&mut self, motor: MotorId, mode: DriveMode) {
        stepper::set_drive_mode(motor.index(), mode);
    }

    fn reset_driver(&mut self, motor: MotorId) {
        stepper::reset(motor.index());
    }

    fn home(&mut self, motor: MotorId) -> Option<bool> {
        stepper::home(motor.index())
    }

    fn fault(&mut self, motor: MotorId) -> bool {
        chip::stepper_fault(motor.index())
    }
}

impl Board for AvrBoard {
    type Sine = crate::sine::FlashSine;
    type Link = Uart;
    type Bus = Twi;

    fn sine(&self) -> Self::Sine {
        crate::sine::FlashSine
    }

    fn default_ramp_points(&self, out: &mut [u8]) {
        crate::progmem::default_ramp_points(out);
    }

    fn link(&mut self) -> &mut Uart {
        &mut self.uart
    }

    fn bus(&mut self) -> &mut Twi {
        &mut self.twi
    }
}
