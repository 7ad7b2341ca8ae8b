//! Reading the distance sensors: their supply through the 74HCT4514 decoder (seed §6.5.1: one
//! supply line at a time), the warm-up after power-on, the converters (the MCU's ADC for inputs
//! 1–8, PCF8591s on the I²C bus for 9–32), the median against the output spikes, the rails
//! that tell a broken cable (docs/reliability.md), and the requests that read them (`a`, `b`,
//! `y`, `d`) or switch their supply (`p`; protocol §3.2, §3.10).

use embedded_hal::i2c::I2c;
use emr_mlp::Output;
use emr_proto::request::SENSOR_COUNT;
use emr_proto::{
    Distance, ErrorCode, ErrorReply, FaultSource, MAX_PAYLOAD, MotorId, PowerCommand, PowerFlags,
    PowerStatus, Quality, SensorId, SlotState,
};

use crate::board::{Board, reached};
use crate::convert::warm_up_ms;
use crate::module::State;
use crate::scan::gap_ms;

/// Readings in a row, each of its own measurement, at the low rail that latch an input faulty
/// when a request reads it (`a`, `b`, `y`, `d`): a sensor that sees nothing within reach reads
/// close to 0 V as well, now and then (its far-field output is tens of millivolts, its noise
/// about 30 mV), so a first reading there is checked against the next measurements before the
/// input counts as broken. At most seven more measuring cycles (≈ 340 ms for the 38.3 ms
/// parts), and only for an input that reads at the rail.
pub const LOW_RAIL_READINGS: u8 = 8;

/// The same for the head sensor during a scan, counted over the scan's readings (which are each
/// of their own measurement): the scan does not wait for them, and it reads many more times, so
/// it needs a longer run before it stops (docs/reliability.md gives the odds).
pub const SCAN_LOW_RAIL_READINGS: u8 = 16;

/// Supply lines of the 74HCT4514 decoder: its address 0 is "no sensor", addresses 1 … 15 power
/// one line each. Input n is on line ((n − 1) mod 15) + 1, so inputs n, n + 15 and n + 30 share
/// a line (docs/hardware.md).
pub const POWER_LINES: u8 = 15;
/// The first PCF8591's 7-bit address; converter k (0 … 5) is at `0x48 + k`.
pub const PCF8591_BASE: u8 = 0x48;
/// Samples in a raw reading's median.
pub const READ_SAMPLES: u8 = 5;
/// Between two samples (the output spikes last about a millisecond).
pub const SAMPLE_SPACING_US: u16 = 800;
/// A sample further than this from the median (in 10-bit codes, ≈ 0.1 V) was a spike.
pub const SPIKE_CODES: u16 = 20;

/// A reading failed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ReadError {
    /// The input has no converter on this board (an unwired ADC channel, an absent PCF8591).
    NoConverter,
    /// The I²C bus failed while reading a PCF8591.
    Bus,
}

/// The supply line of input `input`.
#[must_use]
pub const fn power_line(input: u8) -> u8 {
    input.wrapping_sub(1) % POWER_LINES + 1
}

/// The sensor supply and when it was switched.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Supply {
    line: Option<u8>,
    since_ms: u32,
    /// Accumulated milliseconds with a line powered, up to `since_ms` of the current line.
    on_ms: u32,
}

impl Supply {
    /// Nothing powered.
    #[must_use]
    pub const fn new() -> Self {
        Self { line: None, since_ms: 0, on_ms: 0 }
    }

    /// The powered line.
    #[must_use]
    pub const fn line(&self) -> Option<u8> {
        self.line
    }

    /// Milliseconds with a sensor powered, up to `now_ms`.
    #[must_use]
    #[inline(never)] // 32-bit arithmetic: one copy for its callers.
    pub const fn on_ms(&self, now_ms: u32) -> u32 {
        match self.line {
            Some(_) => self.on_ms.wrapping_add(now_ms.wrapping_sub(self.since_ms)),
            None => self.on_ms,
        }
    }

    /// Powers `line` alone (or nothing), accounting the on-time.
    pub fn select<B: Board>(&mut self, board: &mut B, line: Option<u8>) {
        if self.line == line {
            return;
        }
        let now = board.now_ms();
        self.on_ms = self.on_ms(now);
        board.select_power(line);
        self.line = line;
        self.since_ms = now;
    }

    /// Powers the line of `input` and waits until its sensor's output is valid: `warm_up_ms`
    /// after it was switched on.
    pub fn ready<B: Board>(&mut self, board: &mut B, input: u8, warm_up_ms: u16) {
        self.select(board, Some(power_line(input)));
        loop {
            board.feed_watchdog();
            let waited = board.now_ms().wrapping_sub(self.since_ms);
            if waited > u32::from(warm_up_ms) {
                return;
            }
            board.delay_us(1000);
        }
    }
}

/// One conversion of input `input`'s converter.
///
/// # Errors
/// [`ReadError`].
pub fn sample<B: Board>(board: &mut B, input: u8) -> Result<u16, ReadError> {
    if input <= 8 {
        return board.read_adc(input).ok_or(ReadError::NoConverter);
    }
    let index = input - 9;
    let address = PCF8591_BASE + index / 4;
    // Control byte: channel, single-ended inputs, no auto-increment, analog output off. The
    // first byte read is the previous conversion; the second is this channel's.
    let mut bytes = [0u8; 2];
    board.bus().write_read(address, &[index % 4], &mut bytes).map_err(|e| {
        match embedded_hal::i2c::Error::kind(&e) {
            embedded_hal::i2c::ErrorKind::NoAcknowledge(_) => ReadError::NoConverter,
            _ => ReadError::Bus,
        }
    })?;
    Ok(u16::from(bytes[1]))
}

/// The median of `samples` conversions spaced [`SAMPLE_SPACING_US`] apart, and whether a
/// spike was rejected.
///
/// # Errors
/// [`ReadError`].
pub fn median<B: Board>(board: &mut B, input: u8, samples: u8) -> Result<(u16, bool), ReadError> {
    let mut values = [0u16; 15];
    let count = usize::from(samples.clamp(1, 15));
    let values = &mut values[..count];
    for (taken, slot) in values.iter_mut().enumerate() {
        if taken > 0 {
            board.delay_us(SAMPLE_SPACING_US);
        }
        *slot = sample(board, input)?;
    }
    // Insertion sort: at most 15 values, and the smallest code for it.
    for i in 1..values.len() {
        let mut j = i;
        while j > 0 && values[j - 1] > values[j] {
            values.swap(j - 1, j);
            j -= 1;
        }
    }
    let middle = values[count / 2];
    let spike = if input > 8 { SPIKE_CODES / 4 } else { SPIKE_CODES };
    // Sorted: the extremes are the samples furthest from the median.
    let noisy = middle - values[0] > spike || values[count - 1] - middle > spike;
    Ok((middle, noisy))
}

impl State {
    fn warm_up_of(&self, sensor: SensorId) -> u16 {
        warm_up_ms(self.images.model_of(sensor.number()))
    }

    /// The median of `samples` conversions of `sensor` once its output is valid (`warm_up_ms`
    /// after its power-on), and whether a spike was rejected; a reading at a rail may latch the
    /// input faulty (`check_rails`).
    ///
    /// A running scan passes 0: it times its readings itself, after the measurements' results
    /// (docs/scanning.md), and a wait here would hold the main loop and the UART's receive ring
    /// (the first reading of a point with a timed cycle is due after 46 ms, where the data
    /// sheet's warm-up of the 38.3 ms class is 53 ms).
    #[inline(never)]
    pub(crate) fn raw_reading_with<B: Board>(
        &mut self,
        board: &mut B,
        sensor: SensorId,
        samples: u8,
        warm_up_ms: u16,
    ) -> Result<(u16, bool), ErrorReply> {
        self.supply.ready(board, sensor.number(), warm_up_ms);
        let mut readings = 0;
        loop {
            let reading = median(board, sensor.number(), samples).map_err(|error| match error {
                ReadError::NoConverter => {
                    ErrorReply::new(ErrorCode::HardwareFault, FaultSource::Converter as u8)
                }
                ReadError::Bus => {
                    self.counters.flags =
                        self.counters.flags.with(emr_proto::FaultFlags::I2C_BUS, true);
                    ErrorReply::new(ErrorCode::HardwareFault, FaultSource::I2cBus as u8)
                }
            })?;
            // A request's reading at the low rail is checked against the next measurements,
            // one measuring cycle apart (a scan counts its own readings instead).
            readings += 1;
            if !self.check_rails(board, sensor.number(), reading.0, readings)
                || readings >= LOW_RAIL_READINGS
                || self.scan.running()
            {
                return Ok(reading);
            }
            let until = board
                .now_ms()
                .wrapping_add(u32::from(gap_ms(self.images.model_of(sensor.number()))));
            while !reached(board.now_ms(), until) {
                board.feed_watchdog();
                board.delay_us(1000);
            }
        }
    }

    /// Checks a reading of `input` against the rails when a network is assigned to it (so a
    /// sensor is expected there); returns whether the reading sits at the low rail and is not yet
    /// decided.
    ///
    /// - Near the reference (≥ 4.9 V: output shorted high) no Sharp sensor reads (its peak is
    ///   3.2 V): the input is latched faulty at once.
    /// - Near 0 V (≤ 20 mV: broken cable, dead sensor) a live sensor also reads now and then when
    ///   nothing is within reach. The input is latched faulty when `readings` in a row (the
    ///   request's, [`LOW_RAIL_READINGS`]) or the running scan's head readings in a row
    ///   ([`SCAN_LOW_RAIL_READINGS`]) all read there.
    ///
    /// A latched input's supply is switched off and the fault reported (`f`: `SENSOR`,
    /// `faulty_sensors`); `b n` answers it as faulty until `f` has cleared it.
    fn check_rails<B: Board>(&mut self, board: &mut B, input: u8, raw: u16, readings: u8) -> bool {
        let index = usize::from(input - 1);
        if self.images.slot_state(index) == SlotState::Empty {
            return false;
        }
        // About 20 mV and 4.9 V in 10-bit codes: a PCF8591's 8-bit code counts four.
        let code = if input > 8 { raw << 2 } else { raw };
        let low = code < 5;
        let latch = if self.scan.running() {
            let run = &mut self.scan.low_rail_readings;
            *run = if low { run.saturating_add(1) } else { 0 };
            code >= 1000 || *run >= SCAN_LOW_RAIL_READINGS
        } else {
            code >= 1000 || (low && readings >= LOW_RAIL_READINGS)
        };
        if latch {
            self.counters.faulty_sensors |= 1u32 << index;
            self.counters.flags = self.counters.flags.with(emr_proto::FaultFlags::SENSOR, true);
            self.supply.select(board, None);
        }
        low && !latch
    }

    /// Whether `input` is latched faulty.
    pub(crate) const fn is_faulty(&self, input: u8) -> bool {
        self.counters.faulty_sensors & (1u32 << (input - 1)) != 0
    }

    /// Raw readings (`u16::MAX` without a converter) or distances (0 without one) of every
    /// input, into `out` as the payload of `y` or `d`.
    pub(crate) fn sweep<B: Board>(
        &mut self,
        board: &mut B,
        distances: bool,
        out: &mut [u8; MAX_PAYLOAD],
    ) {
        for (number, pair) in (1..SENSOR_COUNT + 1).zip(out.chunks_exact_mut(2)) {
            let value = match SensorId::new(number) {
                Some(sensor) if distances => {
                    self.distance(board, sensor).map_or(0, |d| d.distance_mm)
                }
                Some(sensor) => self.raw_reading(board, sensor).unwrap_or(u16::MAX),
                None => 0,
            };
            pair.copy_from_slice(&value.to_le_bytes());
        }
    }

    /// `a n`: the raw reading of `sensor`.
    pub(crate) fn raw_reading<B: Board>(
        &mut self,
        board: &mut B,
        sensor: SensorId,
    ) -> Result<u16, ErrorReply> {
        let warm_up = self.warm_up_of(sensor);
        self.raw_reading_with(board, sensor, READ_SAMPLES, warm_up).map(|(raw, _)| raw)
    }

    /// `b n`: the distance of `sensor` through its network (protocol §4.2).
    #[inline(never)]
    pub(crate) fn distance<B: Board>(
        &mut self,
        board: &mut B,
        sensor: SensorId,
    ) -> Result<Distance, ErrorReply> {
        let warm_up = self.warm_up_of(sensor);
        let (raw, noisy) = self.raw_reading_with(board, sensor, READ_SAMPLES, warm_up)?;
        // A faulty input gives no distance: the reading, flagged (protocol §4.4).
        if self.is_faulty(sensor.number()) {
            return Ok(Distance {
                distance_mm: 0,
                raw,
                quality: Quality::FAULTY.with(Quality::OUT_OF_RANGE, true),
            });
        }
        let mut quality = Quality(0).with(Quality::NOISY, noisy);
        let output = match self.converter(board, sensor) {
            Ok(Some(converter)) => converter.convert(raw),
            Ok(None) => {
                quality = quality.with(Quality::NO_IMAGE, true);
                Output::OutOfRange
            }
            Err(_) => {
                return Err(ErrorReply::new(ErrorCode::HardwareFault, FaultSource::Eeprom as u8));
            }
        };
        let distance_mm = match output {
            Output::InRange { distance_mm } => distance_mm,
            Output::OutOfRange => {
                if !quality.contains(Quality::NO_IMAGE) {
                    quality = quality.with(Quality::OUT_OF_RANGE, true);
                }
                0
            }
        };
        Ok(Distance { distance_mm, raw, quality })
    }

    /// `p`: sensor power and the power report (protocol §3.10, §4.9).
    pub(crate) fn power<B: Board>(
        &mut self,
        board: &mut B,
        command: PowerCommand,
    ) -> Result<PowerStatus, ErrorReply> {
        match command {
            PowerCommand::Query => {}
            PowerCommand::AllOff => self.supply.select(board, None),
            PowerCommand::Sensor(sensor) => {
                self.supply.select(board, Some(power_line(sensor.number())));
            }
            PowerCommand::Drive => return Err(ErrorReply::new(ErrorCode::NotImplemented, 0)),
        }
        let now = board.now_ms();
        let [one, two] = &self.motors;
        let flags = PowerFlags(0)
            .with(PowerFlags::MOTOR_1, board.with_axis(MotorId::One, |a| a.enabled()))
            .with(PowerFlags::MOTOR_2, board.with_axis(MotorId::Two, |a| a.enabled()))
            .with(PowerFlags::SCAN, self.scan.running());
        let awake = now.wrapping_sub(self.started_ms).wrapping_sub(board.asleep_ms());
        Ok(PowerStatus {
            sensor: self.supply.line().unwrap_or(0),
            flags,
            sensor_on_ms: self.supply.on_ms(now),
            motor_1_on_ms: one.on_ms(now),
            motor_2_on_ms: two.on_ms(now),
            mcu_awake_ms: awake,
        })
    }
}
