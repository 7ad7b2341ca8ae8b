//! The scan (seed §5.1.1, §6.6.1): the head turns through the range Δφ in segments Δε, the head
//! sensor measures at each angle, the samples go to the EEPROM, and the local map is made from
//! them.
//!
//! Two modes ([`ScanMode`]):
//! - **step and measure**, the seed's: at each angle the head stands while the sensor takes the
//!   angle's measurements, then turns one segment on. Only what works is powered
//!   (docs/scanning.md): the head's driver while it turns (while it stands, as option 6 says:
//!   off, since the gearbox holds the head, or reduced or full current for a head that would
//!   slip), the head sensor from the moment the head stands (its power-on starts its first
//!   measurement, so the warm-up is that measurement) until its last result is read. Once the
//!   last measurement has sampled the scene, the head turns to the next angle while that
//!   measurement's result is still on its way: the readings are timed from the sensor's
//!   measuring cycle, measured at the first angle from the output's changes.
//! - **continuous**: the head turns at a constant rate that covers one segment per measuring
//!   cycle; one sample per cycle, tagged with the head angle at the middle of the measurement
//!   it comes from.
//!
//! Samples are stored in the EEPROM's range region as they are taken (5 bytes each, twelve to a
//! page, so no write crosses a page; `docs/eeprom.md` §7) — they need no RAM. After the last
//! sample the one-bit local map is rasterised from them in chunks into the EEPROM's map region
//! (§6). The module therefore holds no grid in RAM, whatever the cell size.
//!
//! Timing runs on the module's millisecond clock inside [`crate::Module::poll`]: nothing here
//! waits; between events the MCU sleeps.
//!
//! A scan that ends without data says why and at which sample (`ScanEnd` in the status and the
//! fault report, protocol §4.3), and `r` and `g` carry the reason in their `NoData` refusal.

use emr_eeprom::{EepromRead, EepromWrite};
use emr_localmap::{GridKind as MapKind, Rasteriser, Sample, SineTable};
use emr_mlp::Output;
use emr_proto::crc::Crc16;
use emr_proto::request::opcode;
use emr_proto::{
    ErrorCode, ErrorReply, FaultSource, GridKind, MAX_PAYLOAD, MotorCommand, MotorId, PowerCommand,
    Quality, RangeSample, Request, ScanConfig, ScanEnd, ScanMode, SensorId,
};

use crate::board::Board;
#[cfg(feature = "continuous")]
use crate::board::reached;
use crate::eeprom::Eeprom;
use crate::images::eeprom_fault;
use crate::module::State;
use crate::motion::{self, Axis};
use crate::motors::{head_half_step, head_steps};
use crate::sensors;

/// Where the scan's samples live in the EEPROM (`docs/eeprom.md` §7).
pub const RANGES_BASE: u16 = emr_eeprom::layout::RANGES;
/// Samples per EEPROM page (5 bytes each, 60 of the 64 bytes used).
pub const SAMPLES_PER_PAGE: u16 = 12;
/// The most samples a scan takes (86 pages).
pub const MAX_POINTS: u16 = 1024;
/// The most bytes of a local map the EEPROM's map region holds (`docs/eeprom.md` §6).
pub const MAP_GRID_MAX_BYTES: u16 = emr_eeprom::layout::MAP_GRID_MAX_BYTES;

const _: () = assert!(RANGES_BASE % 64 == 0);
const _: () = assert!(
    RANGES_BASE as u32 + (MAX_POINTS as u32).div_ceil(SAMPLES_PER_PAGE as u32) * 64 <= 0x8000
);

/// The scan the module starts with.
pub const DEFAULT_CONFIG: ScanConfig = ScanConfig {
    range_cdeg: 18_000,
    step_cdeg: 180,
    start_cdeg: -9_000,
    cell_mm: 50,
    samples: 3,
    mode: ScanMode::StepAndMeasure,
    grid: GridKind::Occupancy,
};

/// The index of the mode byte in the scan configuration's arguments (the detail of a refused
/// continuous mode without the `continuous` feature).
#[allow(clippy::cast_possible_truncation)] // Reason: a byte index below 16.
const MODE_BYTE: u8 = emr_proto::request::scan_config_field::MODE as u8;

/// The zero configuration of [`Scan::UNSET`] (a placeholder; not a valid one).
const NO_CONFIG: ScanConfig = ScanConfig {
    range_cdeg: 0,
    step_cdeg: 0,
    start_cdeg: 0,
    cell_mm: 0,
    samples: 0,
    mode: ScanMode::StepAndMeasure,
    grid: GridKind::Occupancy,
};

/// The EEPROM address of sample `index`.
#[must_use]
#[inline(never)]
pub const fn sample_address(index: u16) -> u16 {
    RANGES_BASE
        + (index / SAMPLES_PER_PAGE) * 64
        + (index % SAMPLES_PER_PAGE) * RangeSample::LEN as u16
}

/// The sensor's typical measuring cycle, microseconds.
#[must_use]
pub const fn cycle_us(model: u8) -> u32 {
    match model {
        emr_eeprom::sensor_model::GP2Y0A41SK0F | emr_eeprom::sensor_model::GP2Y0A710K0F => 16_500,
        _ => 38_300,
    }
}

/// The seed's scan-time formula `t = Δφ·(0.06/Δε + 0.0425)` (seconds, degrees), in
/// milliseconds: `Δφ·60/Δε + Δφ·0.425` with the angles in hundredths of a degree.
///
/// # Rounding
/// Floor.
#[must_use]
pub const fn seed_formula_ms(config: &ScanConfig) -> u32 {
    let range = config.range_cdeg as u32;
    let step = config.step_cdeg as u32;
    range * 60 / step + range * 17 / 40
}

/// The rasteriser of a configuration, for a sensor with `max_range_mm`.
///
/// # Errors
/// `None` when the map would be wider than the rasteriser allows or larger than the EEPROM's map
/// region (one-bit maps; two-bit maps are never stored).
#[must_use]
pub fn rasteriser<T: SineTable>(
    config: &ScanConfig,
    max_range_mm: u16,
    table: T,
) -> Option<Rasteriser<T>> {
    let rasteriser = Rasteriser::try_with_table(max_range_mm, config.cell_mm, table).ok()?;
    let bytes = rasteriser.byte_len(MapKind::Occupancy);
    (bytes <= MAP_GRID_MAX_BYTES).then_some(rasteriser)
}

/// Where a scan is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Phase {
    /// No scan runs.
    Idle,
    /// Turning to the first angle (step mode) or to the run-up point (continuous mode).
    ToStart,
    /// Step mode, at the first angle: timing the sensor's measuring cycle from the changes of
    /// its output: the last cycle start at `start_ms` (0: none yet), the last change at
    /// `change_ms`, the output last looked at at `seen_ms`, and looked at every millisecond
    /// since `watched_ms` (all counted from the sensor's power-on, [`Scan::on_ms`]), and `run`
    /// plausible cycles in a row up to the last start, their span summed in
    /// [`Scan::cycle_qms`] (0 while no run has a watched first start).
    Timing {
        /// Plausible cycles in a row up to the last start.
        run: u8,
        /// When the last cycle started, ms after the power-on (0: no start yet).
        start_ms: u16,
        /// When the output last changed, ms after the power-on.
        change_ms: u16,
        /// When the output was last looked at, ms after the power-on.
        seen_ms: u16,
        /// Since when the output has been looked at every millisecond, ms after the power-on.
        watched_ms: u16,
    },
    /// Step mode: point `index`'s measurements are being taken (the sensor was switched on at
    /// [`Scan::on_ms`]); `moving` once the head turns on to the next point meanwhile.
    Measuring {
        /// The point.
        index: u16,
        /// The head turns to `index + 1`.
        moving: bool,
    },
    /// Step mode: turning to point `index`.
    Moving {
        /// The point.
        index: u16,
    },
    /// Continuous mode: turning; sample `index` is due one measuring cycle per sample after
    /// sample 0, which was taken at [`Scan::started_ms`].
    Sweeping {
        /// The next sample.
        index: u16,
    },
    /// After the last sample: the one-bit map is stored into the EEPROM's map region a part at
    /// a time, a part being one sample drawn or one chunk written, and each turn of the main
    /// loop doing parts until its millisecond clock moves on (so that the loop keeps
    /// answering and draining the UART): the 32-byte chunk at `offset` is being drawn,
    /// `sample` the next stored sample to add to it ([`Scan::stored`] when it is complete and
    /// due to be written), `crc` the map's check sum up to the chunk.
    Storing {
        /// The chunk's first byte in the map.
        offset: u16,
        /// The next sample to draw into the chunk.
        sample: u16,
        /// The check sum of the chunks before it.
        crc: Crc16,
    },
    /// Turning back to the start angle after the last sample.
    Returning,
}

impl Phase {
    /// The sample this phase is taking (0 when none: idle, turning to the start or back).
    #[must_use]
    pub const fn sample(self) -> u16 {
        match self {
            Self::Moving { index }
            | Self::Measuring { index, .. }
            | Self::Sweeping { index, .. } => index,
            Self::Idle
            | Self::ToStart
            | Self::Timing { .. }
            | Self::Storing { .. }
            | Self::Returning => 0,
        }
    }
}

/// The scan's state: its configuration, where it is, and the last one's results.
#[derive(Debug, Clone)]
pub struct Scan {
    /// The configuration for the next scan.
    pub config: ScanConfig,
    /// The configuration the stored samples were taken with.
    pub taken_with: ScanConfig,
    /// Where the scan is.
    pub phase: Phase,
    /// Samples stored by the last (or running) scan.
    pub stored: u16,
    /// When the running scan started, ms.
    pub started_ms: u32,
    /// The last finished scan's duration, ms (0: none yet).
    pub last_ms: u32,
    /// Scans finished since start-up (the map's sequence number).
    pub sequence: u16,
    /// A finished scan's samples and map are stored.
    pub available: bool,
    /// The readings of the current angle so far (step-and-measure mode).
    angle: AngleReadings,
    /// The head's readings in a row at the low rail ([`sensors::SCAN_LOW_RAIL_READINGS`]).
    pub low_rail_readings: u8,
    /// When the head sensor was switched on at the current angle, ms.
    pub on_ms: u32,
    /// The head sensor's measuring cycle as timed at the first angle, in quarter milliseconds,
    /// never shorter than the cycle (0: not known, the readings then wait for the data sheet's
    /// longest cycle).
    pub cycle_qms: u8,
    /// The last code seen while timing the cycle.
    last_code: u16,
    #[cfg_attr(not(feature = "continuous"), allow(dead_code))]
    /// Continuous mode: the head's position, steps, an output delay before the last sample was
    /// read (where the next sample's measurement was centred).
    centre_steps: i32,
}

impl Scan {
    /// No scan and no configuration yet (every byte zero); the module sets
    /// [`DEFAULT_CONFIG`] when it starts.
    pub const UNSET: Self = Self {
        config: NO_CONFIG,
        taken_with: NO_CONFIG,
        phase: Phase::Idle,
        stored: 0,
        started_ms: 0,
        last_ms: 0,
        sequence: 0,
        available: false,
        angle: AngleReadings::NONE,
        low_rail_readings: 0,
        on_ms: 0,
        cycle_qms: 0,
        last_code: 0,
        centre_steps: 0,
    };

    /// No scan yet, the default configuration.
    pub const NEW: Self = Self {
        config: DEFAULT_CONFIG,
        taken_with: DEFAULT_CONFIG,
        phase: Phase::Idle,
        stored: 0,
        started_ms: 0,
        last_ms: 0,
        sequence: 0,
        available: false,
        angle: AngleReadings::NONE,
        low_rail_readings: 0,
        on_ms: 0,
        cycle_qms: 0,
        last_code: 0,
        centre_steps: 0,
    };

    /// Whether a scan runs.
    #[must_use]
    pub fn running(&self) -> bool {
        self.phase != Phase::Idle
    }

    /// Whether a scan is taking its samples (running, its map not yet being stored).
    #[must_use]
    pub fn acquiring(&self) -> bool {
        !matches!(self.phase, Phase::Idle | Phase::Storing { .. } | Phase::Returning)
    }

    /// The angle of point `index` of the running scan, hundredths of a degree.
    #[must_use]
    pub fn point_cdeg(&self, index: u16) -> i32 {
        i32::from(self.config.start_cdeg) + i32::from(index) * i32::from(self.config.step_cdeg)
    }
}

/// Stored sample `index` as the local map takes it (for rasterising): its range from the head's
/// axis, the sensor's range plus its face's `offset_mm` from the axis (a range beyond the
/// sensor's maximum is past the map's reach and not drawn).
///
/// # Errors
/// The EEPROM's, when the read fails.
pub fn stored_sample<E: EepromRead>(
    eeprom: &mut E,
    index: u16,
    offset_mm: u8,
) -> Result<Sample, E::Error> {
    let mut bytes = [0u8; RangeSample::LEN];
    eeprom.read(sample_address(index), &mut bytes)?;
    let sample = RangeSample::from_bytes(bytes);
    let range_mm = sample.axis_range_mm(u16::from(offset_mm));
    Ok(Sample { angle_cdeg: sample.angle_cdeg, range_mm })
}

/// The requests a running scan does not refuse as busy (protocol §3.1).
pub(crate) fn allowed_while_scanning(request: &Request<'_>) -> bool {
    matches!(
        request,
        Request::Status
            | Request::Faults
            | Request::Power(PowerCommand::Query)
            | Request::Motor(_, MotorCommand::Stop | MotorCommand::Query)
            | Request::GetScanConfig
    )
}

/// The largest distance a sensor model measures, mm: the far end of its rated range (the 20–150
/// cm class for a custom calibration).
#[must_use]
pub const fn max_range_mm(model: u8) -> u16 {
    use emr_eeprom::sensor_model as m;
    match model {
        m::GP2D12 | m::GP2Y0A21YK0F => 800,
        m::GP2D120 | m::GP2Y0A41SK0F => 300,
        m::GP2Y0A710K0F => 5500,
        _ => 1500,
    }
}

/// Conversions in the burst behind one reading of a scan angle in step-and-measure mode: their
/// median rejects the sensor's output spikes (about a millisecond each).
const BURST: u8 = 3;

/// The longest delay from the end of a measurement to its result on the output, ms (the data
/// sheets: at most 5 ms).
const OUTPUT_DELAY_MS: u32 = 5;

/// The output delay in step-timer ticks.
#[cfg_attr(not(feature = "continuous"), allow(dead_code))]
const OUTPUT_DELAY_TICKS: u16 = (OUTPUT_DELAY_MS * 1000 / US_PER_TICK) as u16;

/// Microseconds per tick of the step timer.
const US_PER_TICK: u32 = 1_000_000 / motion::TIMER_HZ;
const _: () = assert!(1_000_000 % motion::TIMER_HZ == 0);

/// A reading of measurement `j` comes this long after the end of its cycle as timed: the output
/// delay, and 3 ms for the clock's whole milliseconds at the power-on and at the reading and for
/// the cycle's multiple rounded down to them (the timed cycle itself is never short).
const READ_AFTER_MS: u32 = OUTPUT_DELAY_MS + 3;

/// A change of the head sensor's output by this many codes (≈ 15 mV) while the cycle is timed:
/// the spike of the measurement's LED pulse (≈ 0.2 V) or the new result.
const CHANGE_CODES: u16 = 3;

/// Changes closer than this to the previous one belong to the same cycle (its spike and its
/// result, at most the output delay apart, each seen within a millisecond), ms: short enough
/// that the next cycle's spike starts a new one even for the fastest cycle with the longest
/// delay (12.8 ms and 5 ms: 7.8 ms after the result).
const CLUSTER_MS: u32 = OUTPUT_DELAY_MS + 1;

/// No code seen yet while timing the cycle.
const NO_CODE: u16 = u16::MAX;

/// Plausible measuring cycles in a row that time the cycle: four, so that their span in ms is
/// their mean in quarter milliseconds.
const TIMED_CYCLES: u8 = 4;

/// A sensor class's scan timing, worked out by the compiler from its measuring cycle.
#[derive(Clone, Copy)]
struct Timing {
    /// The typical cycle, µs.
    cycle_us: u16,
    /// The longest cycle (the data sheets' +25 %) and a millisecond: a reading this long after
    /// the previous one certainly comes from the next measurement, ms.
    gap_ms: u16,
    /// From power-on to the first valid result, ms ([`crate::convert::warm_up_ms`]).
    warm_up_ms: u16,
    /// The shortest and the longest cycle a timing may find, ms.
    cycle_range_ms: (u8, u8),
    /// A cycle plus the output delay, in step-timer ticks (the continuous scan's lag: half a
    /// cycle back to the middle of the measurement, the output delay, and on average half a
    /// cycle for which the result was already shown when it was read).
    #[cfg_attr(not(feature = "continuous"), allow(dead_code))]
    lag_ticks: u16,
}

/// The timing of `model`'s class: the data sheets give two measuring cycles.
fn timing(model: u8) -> &'static Timing {
    const fn of(model: u8) -> Timing {
        let cycle_us = cycle_us(model);
        // Every field below 2^16 (the slowest cycle is 38.3 ms).
        Timing {
            cycle_us: cycle_us as u16,
            gap_ms: (cycle_us / 800 + 1) as u16,
            warm_up_ms: crate::convert::warm_up_ms(model),
            cycle_range_ms: ((cycle_us * 3 / 4000 - 1) as u8, (cycle_us / 800 + 1) as u8),
            lag_ticks: ((cycle_us + OUTPUT_DELAY_MS * 1000) / US_PER_TICK) as u16,
        }
    }
    const SLOW: Timing = of(emr_eeprom::sensor_model::GP2Y0A02YK0F);
    const _: () = assert!(SLOW.cycle_us % 100 == 0 && FAST.cycle_us % 100 == 0);
    const FAST: Timing = of(emr_eeprom::sensor_model::GP2Y0A41SK0F);
    if cycle_us(model) == u32::from(FAST.cycle_us) { &FAST } else { &SLOW }
}

/// Milliseconds from one reading of `model`'s sensor to the next that certainly comes from the
/// next measurement (the measuring cycle with the data sheets' ±25 % and a millisecond).
pub(crate) fn gap_ms(model: u8) -> u16 {
    timing(model).gap_ms
}

impl AngleReadings {
    const NONE: Self = Self { taken: 0, sum: 0, noisy: false };
}

/// The readings of one scan angle in step-and-measure mode, one per measurement: the sensor's
/// noise changes from one measurement to the next, so only readings of different measurements
/// average it out (docs/scanning.md).
#[derive(Debug, Clone, Copy)]
struct AngleReadings {
    /// Readings taken (each the median of one burst).
    taken: u8,
    /// Their sum, in converter codes.
    sum: u16,
    /// Whether a burst rejected a spike.
    noisy: bool,
}

impl State {
    /// The head sensor's input, converter model and the sensor's maximum range.
    pub(crate) fn head_model(&self) -> u8 {
        self.images.model_of(SensorId::HEAD.number())
    }

    #[inline(never)]
    pub(crate) fn check_scan_config<B: Board>(
        &self,
        config: &emr_proto::ScanConfig,
        board: &B,
    ) -> Result<(), ErrorReply> {
        if config.points() > MAX_POINTS {
            return Err(ErrorReply::bad_argument(2));
        }
        // Without the `continuous` feature (a build that leaves it out, docs/firmware.md) only the
        // step scan: the mode byte is refused as not implemented.
        if !cfg!(feature = "continuous") && config.mode == ScanMode::Continuous {
            return Err(ErrorReply::new(ErrorCode::NotImplemented, MODE_BYTE));
        }
        let max_range = max_range_mm(self.head_model());
        if rasteriser(config, max_range, board.sine()).is_none() {
            return Err(ErrorReply::bad_argument(6));
        }
        Ok(())
    }

    /// `e`: starts a scan with the configuration in force (protocol §3.4).
    pub(crate) fn start_scan<B: Board>(
        &mut self,
        board: &mut B,
    ) -> Result<emr_proto::ScanStarted, ErrorReply> {
        let config = self.scan.config;
        self.check_scan_config(&config, board)?;
        if board.with_axis(MotorId::One, |a| a.is_moving()) {
            return Err(ErrorReply::new(ErrorCode::Busy, opcode::MOTOR_1));
        }
        // A head sensor latched faulty would end the scan at once: refused, with the reason
        // (`f` clears the latch, and the next reading finds the fault again if it lasts).
        if self.is_faulty(SensorId::HEAD.number()) {
            return Err(ErrorReply::new(ErrorCode::HardwareFault, FaultSource::Sensor as u8));
        }
        let half = head_half_step(board);
        let start = motion::head_steps_from_cdeg(i32::from(config.start_cdeg), half)
            .ok_or(ErrorReply::bad_argument(4))?;
        let segment =
            motion::head_steps_from_cdeg(i32::from(config.step_cdeg), half).unwrap_or(1).max(1);
        let ramp = board.with_axis(MotorId::One, |a| a.config());
        let points = config.points();
        let timing = timing(self.head_model());
        let cycle_us = u32::from(timing.cycle_us);
        let cycle_ms = cycle_us / 1000;
        let (estimate_ms, first_target) = match config.mode {
            ScanMode::StepAndMeasure => {
                // A point: its measurements, the move to the next one (at most at the
                // start-stop rate); once, the timing of the sensor's cycle.
                let move_ms = u32::try_from(segment).unwrap_or(0) * 1000
                    / u32::from(ramp.start_rate_sps.max(1));
                let standing = u32::from(config.samples.clamp(1, 15) - 1) * cycle_ms + 3;
                let point = move_ms.max(cycle_ms + READ_AFTER_MS) + standing;
                let timed = u32::from(timing.warm_up_ms) + u32::from(TIMED_CYCLES + 1) * cycle_ms;
                (u32::from(points) * point + timed, start)
            }
            #[cfg(feature = "continuous")]
            ScanMode::Continuous => {
                // One segment per measuring cycle: the head's ramp, its cruise limited to the
                // sweep rate (at least its start-stop rate); run up over the ramp to that rate
                // plus a segment before the first angle.
                // segment · 10^6 / cycle, with the cycle in units of 100 µs (both data sheet
                // cycles are whole ones): a segment below 2^16 times 10^4 fits u32, with no
                // checked product.
                let segment_u16 = u16::try_from(segment).unwrap_or(u16::MAX);
                let sweep_sps =
                    u32::from(segment_u16) * 10_000 / u32::from(timing.cycle_us / 100).max(1);
                let run_up = board.with_axis(MotorId::One, |a| a.limit_rate(sweep_sps));
                (u32::from(points) * cycle_us / 1000 + 200, start - i32::from(run_up) - segment)
            }
            // Refused by `check_scan_config` without the feature.
            #[cfg(not(feature = "continuous"))]
            ScanMode::Continuous => {
                return Err(ErrorReply::new(ErrorCode::NotImplemented, MODE_BYTE));
            }
        };
        // The head's network is read from the EEPROM now, while the host waits for this
        // answer, not at the first sample, where it would hold the loop for some ms while bytes
        // arrive (protocol §1.4). A fault shows at the first sample.
        let _ = self.converter(board, SensorId::HEAD);
        self.scan.phase = Phase::ToStart;
        self.scan.stored = 0;
        self.scan.angle = AngleReadings::NONE;
        self.scan.low_rail_readings = 0;
        self.scan.cycle_qms = 0;
        self.counters.scan_end = ScanEnd::Complete;
        self.counters.scan_end_sample = 0;
        self.scan.available = false;
        self.scan.taken_with = config;
        self.scan.started_ms = board.now_ms();
        if !self.turn_head(board, first_target) {
            return Err(ErrorReply::new(ErrorCode::HardwareFault, FaultSource::Motor1 as u8));
        }
        if config.mode == ScanMode::Continuous {
            self.head_sensor(board, true);
        }
        Ok(emr_proto::ScanStarted {
            points,
            estimate_ms,
            seed_formula_ms: seed_formula_ms(&config),
        })
    }

    /// Turns the head to `target_steps` with its ramp, its driver on; false when its motor is
    /// faulted.
    #[inline(never)]
    pub(crate) fn turn_head<B: Board>(&mut self, board: &mut B, target_steps: i32) -> bool {
        let moved = board.with_axis(MotorId::One, |axis| axis.move_to(target_steps)).is_ok();
        self.drive(board, MotorId::One);
        board.start_steps(MotorId::One);
        moved
    }

    /// Turns the head to the angle of point `index` ([`State::turn_head`]).
    #[inline(never)]
    fn turn_head_to_point<B: Board>(&mut self, board: &mut B, index: u16) {
        let target = head_steps(board, self.scan.point_cdeg(index));
        self.turn_head(board, target);
    }

    /// The head sensor on (switched on now: its first measurement starts, [`Scan::on_ms`]) or
    /// off.
    fn head_sensor<B: Board>(&mut self, board: &mut B, on: bool) {
        let line = on.then_some(sensors::power_line(SensorId::HEAD.number()));
        self.supply.select(board, None);
        self.supply.select(board, line);
        self.scan.on_ms = board.now_ms();
    }

    /// The head stands at point `index`: its driver as option 6 says, the sensor switched on
    /// (its first measurement samples the standing head).
    fn arrive<B: Board>(&mut self, board: &mut B, index: u16) -> Phase {
        if self.options.head_hold == 0 {
            // The translator keeps its phase: the next move's ENABLE finds the field where the
            // gearbox held the rotor.
            board.with_axis(MotorId::One, Axis::release);
            self.drive(board, MotorId::One);
        }
        self.head_sensor(board, true);
        self.scan.angle = AngleReadings::NONE;
        Phase::Measuring { index, moving: false }
    }

    /// `n` timed measuring cycles, whole ms (rounded down).
    #[inline(never)]
    fn cycles_ms(&self, n: u8) -> u16 {
        // At most 16 cycles of at most 50 ms.
        (u16::from(n) * u16::from(self.scan.cycle_qms)) >> 2
    }

    /// When reading `taken` of the current point is due, ms after the sensor's power-on: the
    /// end of measurement `taken`'s cycle and the output delay (the cycle timed at the first
    /// angle), or without a timed cycle one longest cycle after the warm-up per reading.
    fn reading_due(&self, taken: u8) -> u16 {
        let timing = timing(self.head_model());
        // At most 15 readings of at most 49 ms after a warm-up of at most 60 ms: far below 2^16.
        match self.scan.cycle_qms {
            0 => timing.warm_up_ms + u16::from(taken) * timing.gap_ms,
            _ => self.cycles_ms(taken + 1) + READ_AFTER_MS as u16,
        }
    }

    /// Advances a running scan; called every turn of the main loop.
    pub(crate) fn scan_tick<B: Board>(&mut self, board: &mut B) {
        if matches!(self.scan.phase, Phase::Idle) {
            return;
        }
        let now = board.now_ms();
        // Milliseconds since the head sensor's power-on (saturating: every wait within a point
        // is far shorter than a minute).
        let since_on = u16::try_from(now.wrapping_sub(self.scan.on_ms)).unwrap_or(u16::MAX);
        // What the phases need of the configuration (not a copy of all of it).
        let taken_with = &self.scan.taken_with;
        let (points, mode) = (taken_with.points(), taken_with.mode);
        let samples = taken_with.samples.clamp(1, 15);
        let standing = !board.with_axis(MotorId::One, |a| a.is_moving());
        if self.scan.acquiring() {
            let fault = if board.with_axis(MotorId::One, |a| a.faulted()) {
                Some(FaultSource::Motor1)
            } else if self.is_faulty(SensorId::HEAD.number()) {
                Some(FaultSource::Sensor)
            } else {
                None
            };
            if let Some(source) = fault {
                self.abort_scan(board, ScanEnd::Fault(source));
                return;
            }
        }
        self.scan.phase = match self.scan.phase {
            Phase::Idle => return,
            Phase::ToStart if !standing => return,
            Phase::ToStart => {
                // The acquisition starts: the scan time counts from here (docs/scanning.md).
                self.scan.started_ms = now;
                if mode == ScanMode::Continuous {
                    self.turn_head_to_point(board, points);
                    Phase::Sweeping { index: 0 }
                } else {
                    self.arrive(board, 0);
                    self.scan.last_code = NO_CODE;
                    Phase::Timing { run: 0, start_ms: 0, change_ms: 0, seen_ms: 0, watched_ms: 0 }
                }
            }
            Phase::Timing { .. } => return self.time_cycle(board, since_on),
            Phase::Moving { index } if standing => self.arrive(board, index),
            Phase::Moving { .. } => return,
            Phase::Measuring { index, moving } => {
                let taken = self.scan.angle.taken;
                let next = index + 1;
                if taken < samples {
                    let due = since_on >= self.reading_due(taken);
                    if due {
                        // One reading per measurement (each a burst's median against
                        // spikes); their mean is the angle's sample.
                        let reading = self.raw_reading_with(board, SensorId::HEAD, BURST, 0);
                        let angle = &mut self.scan.angle;
                        angle.taken += 1;
                        if let Ok((raw, noisy)) = reading {
                            angle.sum += raw;
                            angle.noisy |= noisy;
                        } else {
                            angle.taken = u8::MAX;
                        }
                    }
                    // Once the last measurement has sampled the standing head, it turns on.
                    let sampled = self.cycles_ms(samples - 1) + 3;
                    if !moving && self.scan.cycle_qms != 0 && next < points && since_on >= sampled {
                        self.turn_head_to_point(board, next);
                        return self.scan.phase = Phase::Measuring { index, moving: true };
                    }
                    // The sample is stored at the next turn of the loop, not after the reading's
                    // burst: the two together would hold it longer than an EEPROM write
                    // (protocol §1.4).
                    if due || self.scan.angle.taken < samples {
                        return;
                    }
                }
                // Every reading is in: the sample, the sensor off, on to the next point.
                let angle = self.scan.angle;
                let taken = u16::from(angle.taken.max(1));
                let mean = if angle.taken == u8::MAX {
                    Err(ErrorReply::new(ErrorCode::HardwareFault, FaultSource::Converter as u8))
                } else {
                    Ok(((angle.sum + taken / 2) / taken, angle.noisy))
                };
                self.head_sensor(board, false);
                if !self.store_sample(board, index, self.scan.point_cdeg(index), mean) {
                    self.abort_scan(board, ScanEnd::Fault(FaultSource::Eeprom));
                    return;
                }
                if next >= points {
                    self.finish_scan(board)
                } else {
                    if !moving {
                        self.turn_head_to_point(board, next);
                    }
                    Phase::Moving { index: next }
                }
            }
            #[cfg(feature = "continuous")]
            Phase::Sweeping { index } => {
                let timing = timing(self.head_model());
                let cycle_us = u32::from(timing.cycle_us);
                // A reading is the last measurement's: its middle was on average a cycle plus the
                // output delay ago (docs/scanning.md), and the head turned on meanwhile: for
                // the first sample that many steps at the sweep rate, for the others where the
                // head was an output delay before the previous sample (one cycle earlier), which
                // stays right while the head slows down at the end.
                let (position, lag_steps, delay_steps) = board.with_axis(MotorId::One, |a| {
                    (
                        a.position_steps(),
                        i32::from(a.steps_within(timing.lag_ticks)),
                        i32::from(a.steps_within(OUTPUT_DELAY_TICKS)),
                    )
                });
                if index == 0 {
                    // The first sample when the measurement behind it was centred on the first
                    // angle; the following ones one measuring cycle apart.
                    let start = head_steps(board, i32::from(self.scan.taken_with.start_cdeg));
                    if position < start + lag_steps && !standing {
                        return;
                    }
                    // The scan time counts from the first sample (docs/scanning.md).
                    self.scan.started_ms = now;
                } else {
                    let due_ms =
                        self.scan.started_ms.wrapping_add(u32::from(index) * cycle_us / 1000);
                    if !reached(now, due_ms) {
                        return;
                    }
                }
                let half = head_half_step(board);
                let centre = if index == 0 { position - lag_steps } else { self.scan.centre_steps };
                self.scan.centre_steps = position - delay_steps;
                let angle = motion::head_cdeg_from_steps(centre, half).unwrap_or(0);
                let reading = self.raw_reading_with(board, SensorId::HEAD, samples, 0);
                if !self.store_sample(board, index, angle, reading) {
                    self.abort_scan(board, ScanEnd::Fault(FaultSource::Eeprom));
                    return;
                }
                let next = index + 1;
                if next < points && !standing {
                    Phase::Sweeping { index: next }
                } else {
                    board.with_axis(MotorId::One, Axis::stop);
                    self.finish_scan(board)
                }
            }
            #[cfg(not(feature = "continuous"))]
            Phase::Sweeping { .. } => return,
            Phase::Storing { offset, sample, crc } => {
                return self.store_step(board, offset, sample, crc);
            }
            Phase::Returning if standing => {
                self.restore_ramp(board);
                Phase::Idle
            }
            Phase::Returning => return,
        };
    }

    /// Times the head sensor's measuring cycle at the first angle: after its warm-up, every
    /// change of its output by [`CHANGE_CODES`] that comes more than [`CLUSTER_MS`] after the
    /// previous one starts a cycle (the LED pulse's spike, else the new result). An interval
    /// between two starts within the data sheets' range is a plausible cycle; the first
    /// [`TIMED_CYCLES`] plausible cycles in a row give the cycle (their span in ms is their mean
    /// in quarter milliseconds), the span taken 2 ms longer: each start is seen within a
    /// millisecond on a millisecond clock, so the timed cycle is never shorter than the sensor's
    /// and less than a millisecond longer. A point's readings then fall after their
    /// measurements' results and before the next cycle's spikes for every cycle and output
    /// delay of the data sheets: up to 15 readings of the 38.3 ms class, 2 of the 16.5 ms class
    /// at its fastest with the longest delay (docs/scanning.md). Four cycles, not more: a run
    /// must fit between the host's requests, whose answers hold the loop for milliseconds. A
    /// start seen after such a hold may be late: it must not begin or end a run (the span is
    /// theirs), and a run whose last start it would be takes one cycle more. An output that
    /// does not change (nothing within reach) leaves the cycle unknown. Then point 0 is
    /// measured, from a new power-on.
    fn time_cycle<B: Board>(&mut self, board: &mut B, now: u16) {
        let Phase::Timing { mut run, mut start_ms, mut change_ms, seen_ms, mut watched_ms } =
            self.scan.phase
        else {
            return;
        };
        let timing = timing(self.head_model());
        if now < timing.warm_up_ms {
            return;
        }
        // A change seen now happened after the last look: at `since` at the earliest.
        let mut since = now;
        if now.wrapping_sub(seen_ms) > 1 {
            // The loop was held (or this is the first look): the watch starts again.
            watched_ms = now;
            since = seen_ms.wrapping_add(1);
        }
        let code = sensors::sample(board, SensorId::HEAD.number()).unwrap_or(0);
        let (low, high) = timing.cycle_range_ms;
        let mut timed = false;
        if self.scan.last_code == NO_CODE {
            // The first look after the warm-up: the code to compare with.
            self.scan.last_code = code;
        } else if code.abs_diff(self.scan.last_code) >= CHANGE_CODES {
            self.scan.last_code = code;
            if start_ms == 0 || since.wrapping_sub(change_ms) > CLUSTER_MS as u16 {
                // A cycle starts: the first change after a quiet spell (surely after it: a
                // change the loop was held over may belong to the last one's cluster).
                let interval = u8::try_from(now.wrapping_sub(start_ms)).unwrap_or(u8::MAX);
                // A start is seen when it happens only if the quiet spell before it was
                // watched: a run's first and last start must be (the span is theirs). A run
                // whose last start the loop was held over takes one cycle more.
                let watched = now.wrapping_sub(watched_ms) > CLUSTER_MS as u16;
                let counts = start_ms != 0
                    && (low..=high).contains(&interval)
                    && self.scan.cycle_qms != 0
                    && run <= TIMED_CYCLES;
                if counts {
                    run += 1;
                    // At most (TIMED_CYCLES + 1) · 49 + 2 ms in all: a byte.
                    self.scan.cycle_qms = self.scan.cycle_qms.wrapping_add(interval);
                    timed = run >= TIMED_CYCLES && watched;
                }
                if !timed && (!counts || run > TIMED_CYCLES) {
                    // A start was missed (or this is the first): a new run from here, its span
                    // taken 2 ms longer; from the next start if this one was not watched.
                    run = 0;
                    self.scan.cycle_qms = if watched { 2 } else { 0 };
                }
                start_ms = now;
            }
            change_ms = now;
        }
        // Room for two runs and three longest cycles more: a missed start, or one the loop was
        // held over at a run's end, begins a new run.
        let give_up = timing.warm_up_ms + u16::from(2 * TIMED_CYCLES + 3) * u16::from(high);
        self.scan.phase = if timed || now >= give_up {
            self.scan.cycle_qms = match (timed, run > TIMED_CYCLES) {
                (false, _) => 0,
                (true, false) => self.scan.cycle_qms,
                // The span of one cycle more, in ms, times 4/5 (as 205/256, rounded up, so
                // that it stays never short: at most 0.3 ms above): the mean in quarter ms.
                (true, true) => {
                    const _: () = assert!(TIMED_CYCLES == 4, "4/5 is written as 205/256");
                    let [_, mean] = (u16::from(self.scan.cycle_qms) * 205 + 255).to_le_bytes();
                    mean
                }
            };
            // From a new power-on: its first measurement samples the standing head.
            self.arrive(board, 0)
        } else {
            Phase::Timing { run, start_ms, change_ms, seen_ms: now, watched_ms }
        };
    }

    /// Converts the head sensor's reading (a code and whether a spike was rejected) and stores
    /// it as sample `index` at `angle_cdeg`; false when the EEPROM did not take it.
    #[inline(never)]
    pub(crate) fn store_sample<B: Board>(
        &mut self,
        board: &mut B,
        index: u16,
        angle_cdeg: i32,
        reading: Result<(u16, bool), ErrorReply>,
    ) -> bool {
        let (range_mm, quality) = match reading {
            Ok((raw, noisy)) => {
                let quality = Quality(0).with(Quality::NOISY, noisy);
                match self.converter(board, SensorId::HEAD) {
                    Ok(Some(converter)) => match converter.convert(raw) {
                        Output::InRange { distance_mm } => (distance_mm, quality),
                        Output::OutOfRange => (0, quality.with(Quality::OUT_OF_RANGE, true)),
                    },
                    _ => {
                        (0, quality.with(Quality::NO_IMAGE, true).with(Quality::OUT_OF_RANGE, true))
                    }
                }
            }
            Err(_) => (0, Quality::FAULTY.with(Quality::OUT_OF_RANGE, true)),
        };
        let angle_cdeg = emr_localmap::normalise_cdeg(
            i16::try_from(angle_cdeg.clamp(-18_000, 18_000)).unwrap_or(0),
        );
        let sample = emr_proto::RangeSample { angle_cdeg, range_mm, quality };
        let stored = Eeprom::new(board.bus()).write_page(sample_address(index), &sample.to_bytes());
        if stored.is_ok() {
            self.scan.stored = index + 1;
        }
        stored.is_ok()
    }

    /// After the last sample: the sensor off, the one-bit map into the EEPROM, the head back to
    /// zero.
    #[inline(never)]
    pub(crate) fn finish_scan<B: Board>(&mut self, board: &mut B) -> Phase {
        self.scan.last_ms = board.now_ms().wrapping_sub(self.scan.started_ms);
        self.supply.select(board, None);
        self.scan.sequence = self.scan.sequence.wrapping_add(1);
        Phase::Storing { offset: 0, sample: 0, crc: Crc16::new() }
    }

    /// One turn's part of storing the map ([`Phase::Storing`]): parts until the millisecond
    /// clock moves on (one sample's read from the EEPROM is about 0.8 ms on the firmware, so
    /// the loop is held for 2 ms at most, and for a chunk's page write). Once the map is
    /// stored, or the EEPROM failed, the head turns back to zero.
    fn store_step<B: Board>(&mut self, board: &mut B, offset: u16, sample: u16, crc: Crc16) {
        let began = board.now_ms();
        let mut part = (offset, sample, crc);
        let done = loop {
            board.feed_watchdog();
            match self.store_map(board, part.0, part.1, part.2) {
                Ok(Some(next)) if board.now_ms() == began => part = next,
                Ok(Some((offset, sample, crc))) => {
                    self.scan.phase = Phase::Storing { offset, sample, crc };
                    return;
                }
                Ok(None) => break true,
                Err(_) => break false,
            }
        };
        self.scan.available = done;
        if !done {
            self.end_without_data(ScanEnd::Fault(FaultSource::Eeprom), self.scan.stored);
        }
        self.turn_head(board, 0);
        self.scan.phase = Phase::Returning;
    }

    /// Records why the scan ends without data, and at which sample (protocol §4.3), and the
    /// fault flags that go with it (§4.4).
    #[inline(never)]
    pub(crate) fn end_without_data(&mut self, end: ScanEnd, sample: u16) {
        let flag = match end {
            ScanEnd::Fault(FaultSource::Eeprom) => emr_proto::FaultFlags::EEPROM,
            _ => emr_proto::FaultFlags::SCAN_ABORTED,
        };
        self.counters.flags = self.counters.flags.with(flag, true);
        self.counters.scan_end = end;
        self.counters.scan_end_sample = sample;
    }

    /// Ends a scan that a fault (the head motor's, the head sensor's, the EEPROM's) or the host
    /// interrupted: the sensor off, no map, the reason and the sample in the status and the fault
    /// report; a working head goes back to zero.
    #[inline(never)]
    pub(crate) fn abort_scan<B: Board>(&mut self, board: &mut B, end: ScanEnd) {
        self.supply.select(board, None);
        self.scan.available = false;
        self.scan.last_ms = board.now_ms().wrapping_sub(self.scan.started_ms);
        self.end_without_data(end, self.scan.phase.sample());
        if end != ScanEnd::Fault(FaultSource::Eeprom) {
            self.counters.flags =
                self.counters.flags.with(emr_proto::FaultFlags::SCAN_ABORTED, true);
        }
        self.scan.angle = AngleReadings::NONE;
        self.scan.phase = if board.with_axis(MotorId::One, |a| a.faulted()) {
            self.restore_ramp(board);
            Phase::Idle
        } else {
            board.with_axis(MotorId::One, Axis::stop);
            self.turn_head(board, 0);
            Phase::Returning
        };
    }

    /// The head's full ramp back after a continuous scan's sweep.
    pub(crate) fn restore_ramp<B: Board>(&mut self, board: &mut B) {
        board.with_axis(MotorId::One, Axis::unlimit_rate);
    }

    /// Rasterises the stored samples into the EEPROM's map region, 32 bytes at a time, then the
    /// header (`docs/eeprom.md` §6: grid first, so a header never describes a missing grid):
    /// the part of it at `offset` and `sample` ([`Phase::Storing`]), one sample drawn into the
    /// chunk or the chunk written; the next part, or `None` once the header is written.
    fn store_map<B: Board>(
        &mut self,
        board: &mut B,
        offset: u16,
        sample: u16,
        mut crc: Crc16,
    ) -> Result<Option<(u16, u16, Crc16)>, ErrorReply> {
        let config = self.scan.taken_with;
        let fault = ErrorReply::new(ErrorCode::HardwareFault, FaultSource::Eeprom as u8);
        // Made again for each part: kept across a turn's parts it cost 24 B of flash, for a few
        // per cent of a part's time (the EEPROM read dominates).
        let rasteriser =
            rasteriser(&config, max_range_mm(self.head_model()), board.sine()).ok_or(fault)?;
        let total = rasteriser.byte_len(MapKind::Occupancy);
        if offset < total {
            let len = usize::from(total - offset).min(self.map_chunk.len());
            let chunk = &mut self.map_chunk[..len];
            if sample == 0 {
                chunk.fill(0);
            }
            if sample < self.scan.stored {
                let mut eeprom = Eeprom::new(board.bus());
                let reading = stored_sample(&mut eeprom, sample, self.options.head_offset_mm)
                    .map_err(|_| fault)?;
                rasteriser.stream_sample(MapKind::Occupancy, reading, offset, chunk);
                return Ok(Some((offset, sample + 1, crc)));
            }
            crc.update(chunk);
            Eeprom::new(board.bus())
                .write_page(emr_eeprom::layout::MAP_GRID + offset, chunk)
                .map_err(|_| fault)?;
            return Ok(Some((offset + 32, 0, crc)));
        }
        let origin = rasteriser.origin_cell();
        let header = emr_eeprom::MapHeader {
            sequence: self.scan.sequence,
            width_cells: rasteriser.width_cells(),
            height_cells: rasteriser.height_cells(),
            cell_size_mm: config.cell_mm,
            origin_x_cells: origin.x,
            origin_y_cells: origin.y,
            heading_cdeg: 0,
            grid_crc: crc.finish(),
        };
        let mut record = [0u8; emr_eeprom::map::HEADER_BYTES];
        header.emit(&mut record).map_err(|_| fault)?;
        // Read back: a write-protected chip takes the bytes and keeps its old ones, and the
        // scan would serve an older scan's samples and map as its own.
        Eeprom::new(board.bus())
            .write_verified(emr_eeprom::layout::MAP_HEADER, &record)
            .map_err(|_| fault)?;
        Ok(None)
    }

    /// `NoData` for `r` and `g` without a stored scan: the detail byte says how the last scan
    /// ended (protocol §2.3; 0 when none has ended yet, or one is running).
    pub(crate) fn no_data(&self) -> ErrorReply {
        ErrorReply::new(ErrorCode::NoData, self.counters.scan_end.to_byte())
    }

    /// `r`: up to 12 samples from `first`, read from the EEPROM straight into the response
    /// (protocol §4.7: total, first, then 5 bytes per sample).
    pub(crate) fn ranges<B: Board>(
        &mut self,
        board: &mut B,
        first: u16,
        payload: &mut [u8; MAX_PAYLOAD],
    ) -> Result<usize, ErrorReply> {
        if !self.scan.available {
            return Err(self.no_data());
        }
        let total = self.scan.stored;
        let count = total.saturating_sub(first).min(emr_proto::RangesChunk::MAX_SAMPLES as u16);
        [payload[0], payload[1]] = total.to_le_bytes();
        [payload[2], payload[3]] = first.to_le_bytes();
        let mut at = 4;
        for index in first..first + count {
            let record = &mut payload[at..at + emr_proto::RangeSample::LEN];
            Eeprom::new(board.bus())
                .read(sample_address(index), record)
                .map_err(|e| eeprom_fault(&e))?;
            at += emr_proto::RangeSample::LEN;
        }
        Ok(at)
    }

    /// `g`: up to 48 bytes of the local map from `offset` (protocol §4.8): the one-bit map from
    /// the EEPROM's map region; the two-bit map is the host's.
    pub(crate) fn grid<B: Board>(
        &mut self,
        board: &mut B,
        kind: emr_proto::GridKind,
        offset: u16,
        payload: &mut [u8; MAX_PAYLOAD],
    ) -> Result<usize, ErrorReply> {
        if !self.scan.available {
            return Err(self.no_data());
        }
        // The two-bit map is the host's to draw from the ranges (protocol §3.8): the beams'
        // free cells would cost the module 1.2 KB of flash.
        if kind != emr_proto::GridKind::Occupancy {
            return Err(ErrorReply::new(ErrorCode::NotImplemented, 0));
        }
        let config = self.scan.taken_with;
        let fault = ErrorReply::new(ErrorCode::HardwareFault, FaultSource::Eeprom as u8);
        let rasteriser =
            rasteriser(&config, max_range_mm(self.head_model()), board.sine()).ok_or(fault)?;
        let total = rasteriser.byte_len(emr_localmap::GridKind::Occupancy);
        let (header, data) = payload.split_at_mut(11);
        let data = &mut data[..emr_proto::GridChunk::MAX_DATA];
        let len = usize::from(total.saturating_sub(offset)).min(data.len());
        let data = &mut data[..len];
        if len > 0 {
            Eeprom::new(board.bus())
                .read(emr_eeprom::layout::MAP_GRID + offset, data)
                .map_err(|e| eeprom_fault(&e))?;
        }
        // Protocol §4.8: kind, width, height, cell, total bytes, offset.
        header[0] = kind as u8;
        [header[1], header[2]] = rasteriser.width_cells().to_le_bytes();
        [header[3], header[4]] = rasteriser.height_cells().to_le_bytes();
        [header[5], header[6]] = config.cell_mm.to_le_bytes();
        [header[7], header[8]] = total.to_le_bytes();
        [header[9], header[10]] = offset.to_le_bytes();
        Ok(11 + len)
    }
}
