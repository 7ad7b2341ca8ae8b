//! The energy account: what the module's consumers drew, integrated over simulated time.
//!
//! Consumers and their defaults:
//!
//! - the MCU, [`EnergyParams::mcu_current_a`] (≈ 15 mA at 5 V, an ATmega328P at 16 MHz);
//! - each powered sensor, its model's typical supply current ([`crate::sensor::SensorSpec`]:
//!   33 mA for the GP2Y0A02YK0F) at 5 V;
//! - each enabled stepper, [`EnergyParams::phase_current_a`] per energised phase (0.58 A at
//!   [`EnergyParams::motor_supply_v`], 7 V; two phases on in full-step positions, one in the
//!   half-step positions between them), times [`EnergyParams::holding_fraction`] while the
//!   driver's reduced-current input is asserted (a chopper driver holds its current whatever
//!   the speed, so moving and holding differ only through that input).

/// Supply voltages and currents.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EnergyParams {
    /// The logic and sensor supply, volts.
    pub logic_supply_v: f64,
    /// The motors' supply, volts.
    pub motor_supply_v: f64,
    /// Current per energised phase at full current, amperes.
    pub phase_current_a: f64,
    /// The fraction of the phase current while the reduced-current input is asserted.
    pub holding_fraction: f64,
    /// The MCU's current, amperes.
    pub mcu_current_a: f64,
    /// Whether the board wires the drivers' reduced-current input (the ATmega16/32 pin map
    /// does, the ATmega328P's does not: there the drivers always run at full current).
    pub reduced_current_wired: bool,
}

impl Default for EnergyParams {
    /// 5 V logic, 7 V motors, 0.58 A per phase, half current when reduced, a 15 mA MCU, the
    /// ATmega328P's wiring (no reduced-current input).
    fn default() -> Self {
        Self {
            logic_supply_v: 5.0,
            motor_supply_v: 7.0,
            phase_current_a: 0.58,
            holding_fraction: 0.5,
            mcu_current_a: 0.015,
            reduced_current_wired: false,
        }
    }
}

/// Energy drawn and on-times, since the simulation started.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Energy {
    /// Simulated time, seconds.
    pub elapsed_s: f64,
    /// The MCU's energy, joules.
    pub mcu_j: f64,
    /// The sensors' energy, joules.
    pub sensors_j: f64,
    /// Each stepper's energy, joules.
    pub motors_j: [f64; 2],
    /// Time with at least one sensor powered, seconds.
    pub sensor_on_s: f64,
    /// Time each stepper's driver was enabled, seconds.
    pub motor_enabled_s: [f64; 2],
}

impl Energy {
    /// Everything, joules.
    #[must_use]
    pub fn total_j(&self) -> f64 {
        self.mcu_j + self.sensors_j + self.motors_j[0] + self.motors_j[1]
    }

    /// The mean power, watts (0 before any time has passed).
    #[must_use]
    pub fn mean_power_w(&self) -> f64 {
        if self.elapsed_s > 0.0 { self.total_j() / self.elapsed_s } else { 0.0 }
    }
}

/// The power drawn now, watts per consumer.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct PowerDraw {
    /// The MCU.
    pub mcu_w: f64,
    /// All powered sensors.
    pub sensors_w: f64,
    /// Each stepper.
    pub motors_w: [f64; 2],
    /// Whether a sensor is powered.
    pub sensor_on: bool,
    /// Whether each driver is enabled.
    pub motor_enabled: [bool; 2],
}

impl Energy {
    /// Adds `seconds` at the power `draw`.
    pub fn add(&mut self, draw: &PowerDraw, seconds: f64) {
        self.elapsed_s += seconds;
        self.mcu_j += draw.mcu_w * seconds;
        self.sensors_j += draw.sensors_w * seconds;
        for motor in 0..2 {
            self.motors_j[motor] += draw.motors_w[motor] * seconds;
            if draw.motor_enabled[motor] {
                self.motor_enabled_s[motor] += seconds;
            }
        }
        if draw.sensor_on {
            self.sensor_on_s += seconds;
        }
    }
}
