//! Scans on the reference board: step-and-measure and continuous, the stored ranges, the maps.

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)] // Reason: test code; a failure is a failed test.

mod common;

use common::{Bench, image};
use emr_eeprom::{adc_kind, sensor_model};
use emr_localmap::{BuiltinSineTable, OccupancyGrid, Rasteriser, TernaryGrid};
use emr_proto::{
    ErrorCode, ErrorReply, FaultSource, GridKind, ModuleState, MotorCommand, MotorFlags, MotorId,
    Quality, Request, Response, ScanConfig, ScanEnd, ScanMode,
};

fn scan_bench() -> Bench {
    let mut bench = Bench::new();
    bench
        .upload(
            0,
            sensor_model::GP2Y0A02YK0F,
            1,
            0,
            &image(sensor_model::GP2Y0A02YK0F, adc_kind::AVR_10BIT_5V),
        )
        .unwrap();
    // Code 400: 200 mm from the test network.
    bench.board.adc[0] = Some(400);
    bench
}

fn run_scan(bench: &mut Bench) -> emr_proto::ScanStarted {
    let frame = bench.ask(Request::Scan).unwrap();
    let Response::ScanStarted(started) = Bench::response(&frame) else { panic!() };
    for _ in 0..200 {
        bench.run_ms(200);
        if bench.status().state != ModuleState::Scanning {
            return started;
        }
    }
    panic!("the scan did not finish");
}

fn all_ranges(bench: &mut Bench) -> Vec<emr_proto::RangeSample> {
    let mut samples = Vec::new();
    loop {
        let frame = bench.ask(Request::Ranges { first: samples.len() as u16 }).unwrap();
        let Response::Ranges(chunk) = Bench::response(&frame) else { panic!() };
        if chunk.is_empty() {
            return samples;
        }
        samples.extend(chunk.samples());
    }
}

fn whole_grid(bench: &mut Bench, kind: GridKind) -> Vec<u8> {
    let mut bytes = Vec::new();
    loop {
        let frame = bench.ask(Request::Grid { kind, offset: bytes.len() as u16 }).unwrap();
        let Response::Grid(chunk) = Bench::response(&frame) else { panic!() };
        assert_eq!(usize::from(chunk.offset), bytes.len());
        bytes.extend_from_slice(chunk.data);
        if bytes.len() >= usize::from(chunk.total_bytes) || chunk.data.is_empty() {
            return bytes;
        }
    }
}

#[test]
fn step_scan_should_store_every_point_and_rasterise_them_as_the_host_does() {
    let mut bench = scan_bench();
    assert_eq!(bench.ask(Request::Ranges { first: 0 }), Err(ErrorReply::new(ErrorCode::NoData, 0)));
    let started = run_scan(&mut bench);
    assert_eq!(started.points, 101);
    assert_eq!(started.seed_formula_ms, 13_650, "180·(0.06/1.8 + 0.0425) s");
    let status = bench.status();
    assert_eq!(status.scan_points, 101);
    assert!(
        status.scan_ms > 0 && status.scan_ms < started.estimate_ms * 2,
        "{} ms, estimated {}",
        status.scan_ms,
        started.estimate_ms
    );
    assert_eq!(bench.board.power_line, None, "the head sensor is off after the scan");
    let samples = all_ranges(&mut bench);
    assert_eq!(samples.len(), 101);
    for (index, sample) in samples.iter().enumerate() {
        assert_eq!(
            i32::from(sample.angle_cdeg),
            -9000 + 180 * index as i32,
            "angle of point {index}"
        );
        assert_eq!(sample.range_mm, 200);
        assert!(!sample.quality.contains(Quality::OUT_OF_RANGE));
    }
    // The maps equal the host rasteriser's for the same samples, each 20 mm further out (the
    // sensor's face from the axis, option 7's default).
    let rasteriser = Rasteriser::try_new(1500, 50).unwrap();
    let mut occupancy = OccupancyGrid::try_new(rasteriser, vec![0u8; 2048]).unwrap();
    let mut ternary =
        TernaryGrid::try_new(Rasteriser::try_new(1500, 50).unwrap(), vec![0u8; 4096]).unwrap();
    for s in &samples {
        occupancy.insert(s.angle_cdeg, s.range_mm + 20);
        ternary.insert(s.angle_cdeg, s.range_mm + 20);
    }
    assert_eq!(whole_grid(&mut bench, GridKind::Occupancy), occupancy.as_bytes());
    // The two-bit map is the host's to draw from the samples (protocol §3.8).
    assert_eq!(
        bench.ask(Request::Grid { kind: GridKind::Ternary, offset: 0 }),
        Err(ErrorReply::new(ErrorCode::NotImplemented, 0))
    );
    assert!(ternary.as_bytes().iter().any(|&b| b != 0));
    // The head is back at zero, and a second later its motor is reset and off.
    let _ = BuiltinSineTable;
    bench.run_ms(1500);
    let frame = bench.ask(Request::Motor(MotorId::One, MotorCommand::Query)).unwrap();
    let Response::Motor(motor) = Bench::response(&frame) else { panic!() };
    assert_eq!(motor.position_steps, 0);
    assert!(!motor.flags.contains(MotorFlags::ENABLED), "{motor:?}");
    assert!(!motor.flags.contains(MotorFlags::MOVING), "{motor:?}");
}

/// The one-bit map of the last scan as the host's rasteriser draws `samples`, each range
/// `offset_mm` further out.
fn expected_map(samples: &[emr_proto::RangeSample], offset_mm: u16) -> Vec<u8> {
    let rasteriser = Rasteriser::try_new(1500, 50).unwrap();
    let mut occupancy = OccupancyGrid::try_new(rasteriser, vec![0u8; 2048]).unwrap();
    for s in samples {
        occupancy.insert(s.angle_cdeg, s.range_mm + offset_mm);
    }
    occupancy.as_bytes().to_vec()
}

#[test]
fn map_should_place_each_reading_the_sensors_offset_from_the_axis() {
    use emr_proto::OptionCommand;
    use emr_proto::request::option_key::HEAD_OFFSET_MM;
    let mut bench = scan_bench();
    let get = |bench: &mut Bench| {
        let frame = bench.ask(Request::Option(OptionCommand::Get { key: HEAD_OFFSET_MM }));
        match Bench::response(&frame.unwrap()) {
            Response::OptionValue { key, value } => (key, value),
            other => panic!("{other:?}"),
        }
    };
    assert_eq!(get(&mut bench), (HEAD_OFFSET_MM, 20));
    for offset in [0u16, 55, 255] {
        bench
            .ask(Request::Option(OptionCommand::Set { key: HEAD_OFFSET_MM, value: offset }))
            .unwrap();
        assert_eq!(get(&mut bench), (HEAD_OFFSET_MM, offset));
        run_scan(&mut bench);
        let samples = all_ranges(&mut bench);
        let map = whole_grid(&mut bench, GridKind::Occupancy);
        assert_eq!(map, expected_map(&samples, offset), "offset {offset} mm");
        assert_ne!(map, expected_map(&samples, offset + 50), "offset {offset} mm: the map moves");
    }
    // A byte's worth: 256 mm is refused and the offset kept.
    assert_eq!(
        bench.ask(Request::Option(OptionCommand::Set { key: HEAD_OFFSET_MM, value: 256 })),
        Err(ErrorReply::bad_argument(1))
    );
    assert_eq!(get(&mut bench), (HEAD_OFFSET_MM, 255));
}

#[test]
fn continuous_scan_should_be_faster_and_tag_angles_in_order() {
    let mut bench = scan_bench();
    let config = ScanConfig { mode: ScanMode::Continuous, ..emr_module::scan::DEFAULT_CONFIG };
    bench.ask(Request::SetScanConfig(config)).unwrap();
    let started = run_scan(&mut bench);
    let status = bench.status();
    let samples = all_ranges(&mut bench);
    assert!(samples.len() >= 95, "{} samples", samples.len());
    assert!(status.scan_ms < 5_000, "a 180° continuous scan took {} ms", status.scan_ms);
    assert!(status.scan_ms < started.seed_formula_ms / 2);
    for pair in samples.windows(2) {
        let gap = i32::from(pair[1].angle_cdeg) - i32::from(pair[0].angle_cdeg);
        assert!(
            (150..=210).contains(&gap),
            "angles {} → {}",
            pair[0].angle_cdeg,
            pair[1].angle_cdeg
        );
    }
}

#[test]
fn scan_should_refuse_other_requests_while_it_runs() {
    let mut bench = scan_bench();
    bench.ask(Request::Scan).unwrap();
    let busy = Err(ErrorReply::new(ErrorCode::Busy, b'e'));
    assert_eq!(bench.ask(Request::Adc(emr_proto::SensorId::HEAD)).map(|_| ()), busy);
    assert_eq!(bench.ask(Request::Scan).map(|_| ()), busy);
    assert!(bench.ask(Request::Status).is_ok());
    assert!(bench.ask(Request::Faults).is_ok());
}

#[test]
fn a_map_too_large_for_the_eeprom_should_be_refused() {
    let mut bench = scan_bench();
    let fine = ScanConfig { cell_mm: 10, ..emr_module::scan::DEFAULT_CONFIG };
    assert_eq!(bench.ask(Request::SetScanConfig(fine)), Err(ErrorReply::bad_argument(6)));
    let many = ScanConfig { range_cdeg: 36_000, step_cdeg: 10, ..emr_module::scan::DEFAULT_CONFIG };
    assert_eq!(bench.ask(Request::SetScanConfig(many)), Err(ErrorReply::bad_argument(2)));
    let coarse = ScanConfig { cell_mm: 100, ..emr_module::scan::DEFAULT_CONFIG };
    assert!(bench.ask(Request::SetScanConfig(coarse)).is_ok());
}

fn faults(bench: &mut Bench) -> emr_proto::FaultReport {
    let frame = bench.ask(Request::Faults).unwrap();
    let Response::Faults(report) = Bench::response(&frame) else { panic!() };
    report
}

#[test]
fn a_head_motor_fault_should_abort_the_scan_cleanly() {
    let mut bench = scan_bench();
    bench.ask(Request::Scan).unwrap();
    bench.run_ms(2000);
    assert_eq!(bench.status().state, ModuleState::Scanning);
    bench.board.faults[0] = true;
    bench.run_ms(50);
    let status = bench.status();
    assert_eq!(status.state, ModuleState::Ready, "{status:?}");
    assert_eq!(bench.board.power_line, None, "the head sensor is off");
    assert_eq!(status.scan_end, ScanEnd::Fault(FaultSource::Motor1), "{status:?}");
    assert!(status.scan_end_sample > 0 && status.scan_end_sample < 101, "{status:?}");
    let report = faults(&mut bench);
    assert!(report.flags.contains(emr_proto::FaultFlags::SCAN_ABORTED), "{report:?}");
    assert!(report.flags.contains(emr_proto::FaultFlags::MOTOR_1), "{report:?}");
    assert_eq!(
        (report.scan_end, report.scan_end_sample),
        (status.scan_end, status.scan_end_sample)
    );
    // No map from the broken scan, and `NoData` says why; other requests are served again.
    assert_eq!(
        bench.ask(Request::Grid { kind: GridKind::Occupancy, offset: 0 }),
        Err(ErrorReply::new(ErrorCode::NoData, FaultSource::Motor1 as u8))
    );
}

#[test]
fn a_head_sensor_at_a_rail_should_abort_the_scan_and_bring_the_head_back() {
    let mut bench = scan_bench();
    bench.ask(Request::Scan).unwrap();
    bench.run_ms(2000);
    bench.board.adc[0] = Some(0);
    bench.run_ms(3000);
    let status = bench.status();
    assert_eq!(status.state, ModuleState::Ready, "{status:?}");
    assert_eq!(status.scan_end, ScanEnd::Fault(FaultSource::Sensor), "{status:?}");
    // The rail came after the samples of the first two seconds.
    assert!(status.scan_end_sample > 3, "{status:?}");
    let report = faults(&mut bench);
    assert!(report.flags.contains(emr_proto::FaultFlags::SCAN_ABORTED), "{report:?}");
    assert!(report.flags.contains(emr_proto::FaultFlags::SENSOR), "{report:?}");
    assert_eq!(report.faulty_sensors, 1);
    assert_eq!(
        bench.ask(Request::Ranges { first: 0 }),
        Err(ErrorReply::new(ErrorCode::NoData, FaultSource::Sensor as u8))
    );
    let frame = bench.ask(Request::Motor(MotorId::One, MotorCommand::Query)).unwrap();
    let Response::Motor(motor) = Bench::response(&frame) else { panic!() };
    assert_eq!(motor.position_steps, 0, "the head is back at zero");
}

/// Code 400 (200 mm) most of the time, and the low rail for one measurement in three: a head
/// that sees nothing within reach at some angles reads like this.
fn now_and_then_at_the_rail(input: u8, now_us: u64, _: Option<u64>) -> Option<u16> {
    (input <= 8).then_some(if (now_us / 40_000) % 3 == 0 { 2 } else { 400 })
}

#[test]
fn a_head_at_the_low_rail_now_and_then_should_not_end_the_scan() {
    for mode in [ScanMode::StepAndMeasure, ScanMode::Continuous] {
        let mut bench = scan_bench();
        bench.board.adc_script = Some(now_and_then_at_the_rail);
        let config = ScanConfig { mode, ..emr_module::scan::DEFAULT_CONFIG };
        bench.ask(Request::SetScanConfig(config)).unwrap();
        let started = run_scan(&mut bench);
        let status = bench.status();
        assert_eq!(status.scan_end, ScanEnd::Complete, "{mode:?}: {status:?}");
        assert_eq!(faults(&mut bench).faulty_sensors, 0, "{mode:?}");
        let samples = all_ranges(&mut bench);
        assert!(samples.len() + 5 >= usize::from(started.points), "{mode:?}: {}", samples.len());
        assert!(samples.iter().all(|s| !s.quality.contains(Quality::FAULTY)), "{mode:?}");
    }
}

#[test]
fn a_latched_head_should_refuse_the_scan_and_the_host_should_stop_one() {
    let mut bench = scan_bench();
    bench.board.adc[0] = Some(0);
    let distance = bench.distance(1).unwrap();
    assert!(distance.quality.contains(Quality::FAULTY), "{distance:?}");
    assert_eq!(
        bench.ask(Request::Scan).map(|_| ()),
        Err(ErrorReply::new(ErrorCode::HardwareFault, FaultSource::Sensor as u8))
    );
    // Repaired and cleared, a scan runs; `m x` stops it.
    bench.board.adc[0] = Some(400);
    faults(&mut bench);
    bench.ask(Request::Scan).unwrap();
    bench.run_ms(1500);
    bench.ask(Request::Motor(MotorId::One, MotorCommand::Stop)).unwrap();
    bench.run_ms(3000);
    let status = bench.status();
    assert_eq!(status.state, ModuleState::Ready, "{status:?}");
    assert_eq!(status.scan_end, ScanEnd::Stopped, "{status:?}");
    assert!(status.scan_end_sample > 0, "{status:?}");
    assert_eq!(
        bench.ask(Request::Ranges { first: 0 }),
        Err(ErrorReply::new(ErrorCode::NoData, ScanEnd::STOPPED))
    );
}

/// A head sensor timed as the data sheets allow: `cycle_us` and `delay_us` of the current case.
/// Measurement `j` starts `j` cycles after the power-on with the LED pulse's spike (1 ms,
/// +40 codes) and its result shows from the end of its cycle plus the output delay until the
/// next result.
struct SensorTiming {
    cycle_us: u64,
    delay_us: u64,
}

thread_local! {
    static TIMING: std::cell::Cell<(u64, u64)> = const { std::cell::Cell::new((38_300, 5_000)) };
    /// The head's conversions: (µs, µs since the power-on).
    static CONVERSIONS: std::cell::RefCell<Vec<(u64, u64)>> =
        const { std::cell::RefCell::new(Vec::new()) };
}

impl SensorTiming {
    /// The measurement whose result the output shows `age_us` after the power-on (`None`
    /// before the first result) and whether a spike is on it.
    fn at(&self, age_us: u64) -> (Option<u64>, bool) {
        let shown = (age_us >= self.cycle_us + self.delay_us)
            .then(|| (age_us - self.delay_us) / self.cycle_us - 1);
        (shown, age_us % self.cycle_us < 1_000)
    }

    fn current() -> Self {
        let (cycle_us, delay_us) = TIMING.get();
        Self { cycle_us, delay_us }
    }
}

fn timed_head(input: u8, now_us: u64, powered_us: Option<u64>) -> Option<u16> {
    if input != 1 {
        return (input <= 8).then_some(512);
    }
    let Some(on) = powered_us else { return Some(0) };
    let age = now_us - on;
    CONVERSIONS.with(|c| c.borrow_mut().push((now_us, age)));
    let (shown, spike) = SensorTiming::current().at(age);
    // Before the first result the output holds a level of its own; results alternate by a few
    // codes (noise), so that the module sees the results change as well as the spikes.
    let level = shown.map_or(300, |j| 400 + 4 * (j % 2) as u16);
    Some(level + if spike { 40 } else { 0 })
}

/// Every reading of every point of the scan just run came from a measurement of its own, a
/// later one than the reading before, outside the LED's spikes (the conversions `timed_head`
/// logged); with `exact`, reading `k` from measurement `k`, the first after the power-on
/// being 0 (what a timed cycle gives; an unknown one spaces the readings by the longest).
fn assert_readings_from_their_measurements(case: &str, samples: u8, points: u16, exact: bool) {
    let conversions = CONVERSIONS.with(|c| c.borrow().clone());
    // One power-on to time the cycle at the first angle, then one per point.
    let mut sessions: Vec<Vec<(u64, u64)>> = Vec::new();
    for &(now, age) in &conversions {
        match sessions.last_mut() {
            Some(session) if session.last().is_some_and(|&(_, a)| a <= age) => {
                session.push((now, age));
            }
            _ => sessions.push(vec![(now, age)]),
        }
    }
    assert_eq!(sessions.len(), usize::from(points) + 1, "{case}");
    let timing = SensorTiming::current();
    for (point, session) in sessions[1..].iter().enumerate() {
        // A burst: conversions less than 2 ms apart.
        let mut bursts: Vec<Vec<u64>> = Vec::new();
        for &(_, age) in session {
            match bursts.last_mut() {
                Some(burst) if age - burst.last().unwrap() < 2_000 => burst.push(age),
                _ => bursts.push(vec![age]),
            }
        }
        assert_eq!(bursts.len(), usize::from(samples), "{case}, point {point}");
        let mut before = None;
        for (k, burst) in bursts.iter().enumerate() {
            let (first, _) = timing.at(burst[0]);
            for &age in burst {
                let (shown, spike) = timing.at(age);
                let own = if exact { shown == Some(k as u64) } else { shown == first };
                assert!(own, "{case}, point {point}: reading {k} at {age} µs shows {shown:?}");
                assert!(!spike, "{case}, point {point}: reading {k} at {age} µs in a spike");
            }
            assert!(
                first.is_some() && first > before,
                "{case}, point {point}: reading {k} repeats measurement {first:?}"
            );
            before = first;
        }
    }
}

/// A bench whose head sensor runs with `cycle_us` and `delay_us`, configured for a quarter
/// turn with `samples` readings per point.
fn timed_bench(model: u8, cycle_us: u64, delay_us: u64, samples: u8) -> Bench {
    TIMING.set((cycle_us, delay_us));
    CONVERSIONS.with(|c| c.borrow_mut().clear());
    let mut bench = Bench::new();
    bench.upload(0, model, 1, 0, &image(model, adc_kind::AVR_10BIT_5V)).unwrap();
    bench.board.adc_script = Some(timed_head);
    let config = ScanConfig { range_cdeg: 900, samples, ..emr_module::scan::DEFAULT_CONFIG };
    bench.ask(Request::SetScanConfig(config)).unwrap();
    bench
}

#[test]
fn each_reading_of_a_point_should_come_from_its_own_measurement_and_miss_the_spikes() {
    // The data sheets' cycles of 38.3 ± 9.6 ms (GP2Y0A02YK0F) and 16.5 ± 3.7 ms (GP2Y0A41SK0F),
    // output delays up to 5 ms, and as many readings per point as a configuration takes (for
    // the short cycle at its fastest and with the longest delay, as many as the timing keeps
    // clear of the next spike: docs/scanning.md).
    let slow = sensor_model::GP2Y0A02YK0F;
    let fast = sensor_model::GP2Y0A41SK0F;
    let cases: [(u8, u64, u64, &[u8]); 7] = [
        (slow, 38_300, 5_000, &[1, 3, 8, 15]),
        (slow, 28_700, 5_000, &[1, 3, 8, 15]),
        (slow, 47_900, 1_000, &[1, 3, 8, 15]),
        (slow, 41_730, 3_200, &[3, 15]),
        (fast, 16_500, 5_000, &[1, 3, 5]),
        (fast, 12_800, 5_000, &[1, 2]),
        (fast, 20_200, 1_000, &[3, 8, 15]),
    ];
    for (model, cycle_us, delay_us, readings) in cases {
        for &samples in readings {
            let mut bench = timed_bench(model, cycle_us, delay_us, samples);
            let started = run_scan(&mut bench);
            let case = format!(
                "model {model}, cycle {cycle_us} µs, delay {delay_us} µs, {samples} readings"
            );
            assert_eq!(bench.status().scan_end, ScanEnd::Complete, "{case}");
            assert_readings_from_their_measurements(&case, samples, started.points, true);
        }
    }
}

#[test]
fn a_loop_held_while_the_cycle_is_timed_should_not_make_the_readings_early() {
    // The answer to a host's request holds the main loop for milliseconds (the UART sends
    // it): the module then sees an output change late. Holds of 2–5 ms, every `period` ms
    // from `phase` ms after the scan's start, while the cycle is timed and the points are
    // measured; 15 readings per point make a timed cycle short by a quarter of a millisecond
    // show (a reading of the measurement before, or a burst across a result). A timing that
    // fell back to an unknown cycle shows too: its readings, a longest cycle apart, meet the
    // spikes.
    let slow = sensor_model::GP2Y0A02YK0F;
    let fast = sensor_model::GP2Y0A41SK0F;
    for (model, cycle_us, delay_us, samples) in
        [(slow, 38_300, 5_000, 15), (slow, 28_700, 1_000, 15), (fast, 16_500, 5_000, 5)]
    {
        for (hold, period) in [(2, 41), (3, 61), (5, 97)] {
            for phase in (0..period).step_by(4) {
                let mut bench = timed_bench(model, cycle_us, delay_us, samples);
                let frame = bench.ask(Request::Scan).unwrap();
                let Response::ScanStarted(started) = Bench::response(&frame) else { panic!() };
                let start = bench.board.now_ms;
                let case = format!(
                    "model {model}, cycle {cycle_us} µs, delay {delay_us} µs, holds of {hold} \
                     ms every {period} ms from {phase} ms"
                );
                let mut finished = false;
                // At least 40 s of the module's time, a turn of its loop per ms or more.
                for turn in 1..=40_000 {
                    bench.module.poll(&mut bench.board);
                    bench.board.take_frames();
                    emr_module::board::System::idle(&mut bench.board);
                    if (bench.board.now_ms - start) % period == phase {
                        bench.board.advance_us(hold * 1000);
                    }
                    // (The bench's requests take no time: they hold nothing.)
                    if turn % 200 == 0 && bench.status().state != ModuleState::Scanning {
                        finished = true;
                        break;
                    }
                }
                assert!(finished, "{case}: the scan did not finish");
                assert_eq!(bench.status().scan_end, ScanEnd::Complete, "{case}");
                assert_readings_from_their_measurements(&case, samples, started.points, false);
            }
        }
    }
}
