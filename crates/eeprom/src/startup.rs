//! The start-up variables: the module's configuration, loaded at power-up
//! ([eeprom §5](../../../docs/eeprom.md#5-start-up-variables)).
//!
//! One 64-byte record, kept in two copies ([`crate::layout::STARTUP`]) with a generation each:
//! the valid copy with the newer generation wins, and a change is written over the other copy.

use emr_proto::crc::crc16;

use crate::{RecordError, read_u16, write_u16};

/// The magic of a start-up record.
pub const MAGIC: [u8; 2] = *b"SV";

/// The record version this crate reads and writes.
pub const VERSION: u8 = 1;

/// Bytes of the record, CRC included (one page).
pub const RECORD_BYTES: usize = 64;

/// Byte positions of the record.
pub mod field {
    use core::ops::Range;
    /// `"SV"`.
    pub const MAGIC: Range<usize> = 0..2;
    /// [`super::VERSION`].
    pub const VERSION: usize = 2;
    /// Reserved, 0.
    pub const RESERVED: usize = 3;
    /// Generation (u16 LE, wrapping).
    pub const GENERATION: Range<usize> = 4..6;
    /// The module's 7-bit I²C slave address.
    pub const I2C_ADDRESS: usize = 6;
    /// The default scan mode ([`super::ScanMode`]).
    pub const SCAN_MODE: usize = 7;
    /// Start angle, centidegrees (i16 LE).
    pub const START_ANGLE: Range<usize> = 8..10;
    /// Scan range, centidegrees (u16 LE).
    pub const RANGE: Range<usize> = 10..12;
    /// Angle step between measurements, centidegrees (u16 LE).
    pub const STEP: Range<usize> = 12..14;
    /// Local-map cell size, millimetres (u16 LE).
    pub const CELL_SIZE: Range<usize> = 14..16;
    /// Samples per angle (median filter length).
    pub const SAMPLES: usize = 16;
    /// The sensor input of the head sensor (1 ..= 32).
    pub const HEAD_SENSOR: usize = 17;
    /// Reserved, 0.
    pub const RESERVED_A: Range<usize> = 18..20;
    /// Motor 1's ramp profile ([`super::MotorProfile`], 10 bytes).
    pub const MOTOR_1: Range<usize> = 20..30;
    /// Motor 2's ramp profile.
    pub const MOTOR_2: Range<usize> = 30..40;
    /// Reserved, 0.
    pub const RESERVED_B: Range<usize> = 40..62;
    /// CRC-16 of bytes 0 .. 62 (u16 LE).
    pub const CRC: Range<usize> = 62..64;
}

/// Byte positions inside one motor profile.
pub mod motor_field {
    use core::ops::Range;
    /// [`super::RampKind`].
    pub const RAMP: usize = 0;
    /// 0 = full step, 1 = half step.
    pub const HALF_STEP: usize = 1;
    /// Start-stop rate `n_s`, steps per second (u16 LE).
    pub const START_RATE: Range<usize> = 2..4;
    /// Target rate `n_0`, steps per second (u16 LE).
    pub const MAX_RATE: Range<usize> = 4..6;
    /// Acceleration, steps per second² (u16 LE).
    pub const ACCELERATION: Range<usize> = 6..8;
    /// Time constant `τ` of the exponential ramp, milliseconds (u16 LE; 0 otherwise).
    pub const TIME_CONSTANT: Range<usize> = 8..10;
}

/// The default scan of the module.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u8)]
pub enum ScanMode {
    /// One sweep of the head in the horizontal plane (seed §5.1.1).
    Plane = 0,
    /// Sweeps at several tilt angles with the second motor (3-D).
    Tilt = 1,
    /// No sweep: the head stays and the fixed sensors are polled round-robin (seed §6.5.1).
    Fixed = 2,
}

/// The shape of a stepper ramp (seed §6.6.4).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u8)]
pub enum RampKind {
    /// Linear: constant acceleration.
    Linear = 0,
    /// Exponential: follows the falling torque curve with time constant `τ`.
    Exponential = 1,
    /// S-curve: no jump of acceleration at either end.
    SCurve = 2,
}

/// The ramp of one stepper motor.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct MotorProfile {
    /// The ramp shape.
    pub ramp: RampKind,
    /// Half-step (true) or full-step mode.
    pub half_step: bool,
    /// Start-stop rate, steps per second.
    pub start_rate_steps_per_s: u16,
    /// Target rate, steps per second.
    pub max_rate_steps_per_s: u16,
    /// Acceleration, steps per second².
    pub acceleration_steps_per_s2: u16,
    /// Time constant of the exponential ramp, milliseconds.
    pub time_constant_ms: u16,
}

/// The representation of the start-up record.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct StartupVariables {
    /// Incremented (wrapping) by every write.
    pub generation: u16,
    /// The 7-bit I²C slave address (0x08 ..= 0x77: seed Table 8 reserves the rest).
    pub i2c_address: u8,
    /// The default scan mode.
    pub scan_mode: ScanMode,
    /// The default start angle, centidegrees (−18000 ..= 18000).
    pub start_angle_cdeg: i16,
    /// The default scan range, centidegrees (0 ..= 36000).
    pub range_cdeg: u16,
    /// The default angle step, centidegrees (≥ 1).
    pub step_cdeg: u16,
    /// The local-map cell size, millimetres (≥ 1).
    pub cell_size_mm: u16,
    /// Samples taken per angle (1 ..= 15).
    pub samples_per_angle: u8,
    /// The head sensor's input (1 ..= 32).
    pub head_sensor: u8,
    /// The two motors' ramps.
    pub motors: [MotorProfile; 2],
}

impl Default for StartupVariables {
    /// The factory defaults: address 0x20, a 180° plane sweep from −90° in 1.8° steps, 5 cm
    /// cells, 3 samples, head sensor on input 1, linear ramps 100 → 400 steps/s at 800 steps/s².
    fn default() -> Self {
        let motor = MotorProfile {
            ramp: RampKind::Linear,
            half_step: false,
            start_rate_steps_per_s: 100,
            max_rate_steps_per_s: 400,
            acceleration_steps_per_s2: 800,
            time_constant_ms: 0,
        };
        Self {
            generation: 0,
            i2c_address: 0x20,
            scan_mode: ScanMode::Plane,
            start_angle_cdeg: -9000,
            range_cdeg: 18000,
            step_cdeg: 180,
            cell_size_mm: 50,
            samples_per_angle: 3,
            head_sensor: 1,
            motors: [motor, motor],
        }
    }
}

impl StartupVariables {
    /// Parses the record.
    ///
    /// # Errors
    /// [`RecordError`] for a short buffer, bad magic, version or CRC, or a field out of range.
    pub fn parse(bytes: &[u8]) -> Result<Self, RecordError> {
        let record = bytes.get(..RECORD_BYTES).ok_or(RecordError::Truncated)?;
        if record[field::MAGIC] != MAGIC {
            return Err(RecordError::BadMagic);
        }
        if crc16(&record[..field::CRC.start]) != read_u16(&record[field::CRC]) {
            return Err(RecordError::BadChecksum);
        }
        if record[field::VERSION] != VERSION {
            return Err(RecordError::UnsupportedVersion(record[field::VERSION]));
        }
        let scan_mode = match record[field::SCAN_MODE] {
            0 => ScanMode::Plane,
            1 => ScanMode::Tilt,
            2 => ScanMode::Fixed,
            _ => return Err(RecordError::BadField),
        };
        let variables = Self {
            generation: read_u16(&record[field::GENERATION]),
            i2c_address: record[field::I2C_ADDRESS],
            scan_mode,
            start_angle_cdeg: i16::from_le_bytes([
                record[field::START_ANGLE.start],
                record[field::START_ANGLE.start.saturating_add(1)],
            ]),
            range_cdeg: read_u16(&record[field::RANGE]),
            step_cdeg: read_u16(&record[field::STEP]),
            cell_size_mm: read_u16(&record[field::CELL_SIZE]),
            samples_per_angle: record[field::SAMPLES],
            head_sensor: record[field::HEAD_SENSOR],
            motors: [parse_motor(&record[field::MOTOR_1])?, parse_motor(&record[field::MOTOR_2])?],
        };
        variables.check()?;
        Ok(variables)
    }

    /// Checks every field's range.
    ///
    /// # Errors
    /// [`RecordError::BadField`] naming no field (the record is refused as a whole).
    pub fn check(&self) -> Result<(), RecordError> {
        let ok = (0x08..=0x77).contains(&self.i2c_address)
            && (-18000..=18000).contains(&self.start_angle_cdeg)
            && self.range_cdeg <= 36000
            && self.step_cdeg >= 1
            && self.cell_size_mm >= 1
            && (1..=15).contains(&self.samples_per_angle)
            && (1..=32).contains(&self.head_sensor)
            && self.motors.iter().all(|m| m.start_rate_steps_per_s <= m.max_rate_steps_per_s);
        if ok { Ok(()) } else { Err(RecordError::BadField) }
    }

    /// Writes the record into the first [`RECORD_BYTES`] of `out`.
    ///
    /// # Errors
    /// [`RecordError::Truncated`] for a short buffer, [`RecordError::BadField`] for a field
    /// out of range.
    pub fn emit(&self, out: &mut [u8]) -> Result<(), RecordError> {
        self.check()?;
        let record = out.get_mut(..RECORD_BYTES).ok_or(RecordError::Truncated)?;
        record.fill(0);
        record[field::MAGIC].copy_from_slice(&MAGIC);
        record[field::VERSION] = VERSION;
        write_u16(&mut record[field::GENERATION], self.generation);
        record[field::I2C_ADDRESS] = self.i2c_address;
        record[field::SCAN_MODE] = self.scan_mode as u8;
        record[field::START_ANGLE].copy_from_slice(&self.start_angle_cdeg.to_le_bytes());
        write_u16(&mut record[field::RANGE], self.range_cdeg);
        write_u16(&mut record[field::STEP], self.step_cdeg);
        write_u16(&mut record[field::CELL_SIZE], self.cell_size_mm);
        record[field::SAMPLES] = self.samples_per_angle;
        record[field::HEAD_SENSOR] = self.head_sensor;
        emit_motor(&self.motors[0], &mut record[field::MOTOR_1]);
        emit_motor(&self.motors[1], &mut record[field::MOTOR_2]);
        let crc = crc16(&record[..field::CRC.start]);
        write_u16(&mut record[field::CRC], crc);
        Ok(())
    }
}

fn parse_motor(bytes: &[u8]) -> Result<MotorProfile, RecordError> {
    let ramp = match bytes.get(motor_field::RAMP) {
        Some(0) => RampKind::Linear,
        Some(1) => RampKind::Exponential,
        Some(2) => RampKind::SCurve,
        _ => return Err(RecordError::BadField),
    };
    let half_step = match bytes.get(motor_field::HALF_STEP) {
        Some(0) => false,
        Some(1) => true,
        _ => return Err(RecordError::BadField),
    };
    let word = |range: core::ops::Range<usize>| bytes.get(range).map_or(0, read_u16);
    Ok(MotorProfile {
        ramp,
        half_step,
        start_rate_steps_per_s: word(motor_field::START_RATE),
        max_rate_steps_per_s: word(motor_field::MAX_RATE),
        acceleration_steps_per_s2: word(motor_field::ACCELERATION),
        time_constant_ms: word(motor_field::TIME_CONSTANT),
    })
}

fn emit_motor(motor: &MotorProfile, out: &mut [u8]) {
    out[motor_field::RAMP] = motor.ramp as u8;
    out[motor_field::HALF_STEP] = u8::from(motor.half_step);
    write_u16(&mut out[motor_field::START_RATE], motor.start_rate_steps_per_s);
    write_u16(&mut out[motor_field::MAX_RATE], motor.max_rate_steps_per_s);
    write_u16(&mut out[motor_field::ACCELERATION], motor.acceleration_steps_per_s2);
    write_u16(&mut out[motor_field::TIME_CONSTANT], motor.time_constant_ms);
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn startup_should_round_trip_the_defaults() {
        let variables = StartupVariables::default();
        let mut bytes = [0_u8; 64];
        variables.emit(&mut bytes).unwrap();
        assert_eq!(&bytes[..8], &[b'S', b'V', 1, 0, 0, 0, 0x20, 0]);
        assert_eq!(&bytes[8..10], &(-9000_i16).to_le_bytes());
        assert_eq!(StartupVariables::parse(&bytes), Ok(variables));
    }

    #[test]
    fn startup_should_refuse_a_reserved_address() {
        let variables = StartupVariables { i2c_address: 0x78, ..StartupVariables::default() };
        assert_eq!(variables.emit(&mut [0_u8; 64]), Err(RecordError::BadField));
    }
}
