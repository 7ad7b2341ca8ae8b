//! Readings, conversion and image upload against the reference board.

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)] // Reason: test code; a failure is a failed test.

use emr_eeprom::{Directory, adc_kind, layout, sensor_model};
use emr_mlp::Output;
use emr_module::{Identity, Module};
use emr_proto::{
    ErrorCode, ErrorReply, FaultFlags, FaultSource, Mcu, Quality, Request, ResetCause, Response,
    SensorId, SlotState, StatusFlags,
};

mod common;

use common::{Bench, image};

fn network_output(image: &[u8], code: u16) -> Output {
    emr_eeprom::NetworkImage::new_checked(image).unwrap().forward(code)
}

#[test]
fn raw_reading_should_wait_for_the_warm_up_once() {
    let mut bench = Bench::new();
    bench.board.adc[0] = Some(321);
    let frame = bench.ask(Request::Adc(SensorId::HEAD)).unwrap();
    assert_eq!(Bench::response(&frame), Response::Adc { raw: 321 });
    assert_eq!(bench.board.power_line, Some(1));
    assert!(bench.board.now_ms >= 53, "waited {} ms", bench.board.now_ms);
    let before = bench.board.now_ms;
    bench.ask(Request::Adc(SensorId::HEAD)).unwrap();
    assert!(bench.board.now_ms - before < 10, "no second warm-up");
    // Input 16 shares line 1 with input 1: no switch, no warm-up.
    bench.ask(Request::Adc(SensorId::new(16).unwrap())).unwrap_err();
    assert_eq!(bench.board.power_log.iter().filter(|(_, line)| line.is_some()).count(), 1);
}

#[test]
fn unwired_and_absent_converters_should_be_hardware_faults() {
    let mut bench = Bench::new();
    bench.board.adc[6] = None;
    let converter = ErrorReply::new(ErrorCode::HardwareFault, FaultSource::Converter as u8);
    assert_eq!(bench.ask(Request::Adc(SensorId::new(7).unwrap())), Err(converter));
    assert_eq!(bench.ask(Request::Adc(SensorId::new(9).unwrap())), Err(converter));
    bench.board.bus.converters[1] = Some([10, 20, 30, 40]);
    let frame = bench.ask(Request::Adc(SensorId::new(15).unwrap())).unwrap();
    assert_eq!(Bench::response(&frame), Response::Adc { raw: 30 });
}

#[test]
fn all_inputs_should_be_swept() {
    let mut bench = Bench::new();
    bench.board.adc = [Some(1), Some(2), None, Some(4), Some(5), Some(6), Some(7), Some(8)];
    bench.board.bus.converters[0] = Some([90, 91, 92, 93]);
    let frame = bench.ask(Request::AllAdc).unwrap();
    let Response::AllAdc(values) = Bench::response(&frame) else { panic!() };
    let values: Vec<u16> = values.iter().collect();
    assert_eq!(&values[..13], &[1, 2, u16::MAX, 4, 5, 6, 7, 8, 90, 91, 92, 93, u16::MAX]);
}

#[test]
fn distance_without_an_image_should_say_so() {
    let mut bench = Bench::new();
    let distance = bench.distance(1).unwrap();
    assert_eq!(distance.distance_mm, 0);
    assert!(distance.quality.contains(Quality::NO_IMAGE));
}

#[test]
fn uploaded_image_should_convert_exactly_like_the_network() {
    let mut bench = Bench::new();
    let image = image(sensor_model::GP2Y0A02YK0F, adc_kind::AVR_10BIT_5V);
    bench.upload(0, sensor_model::GP2Y0A02YK0F, 0b11, 0, &image).unwrap();
    let status = bench.status();
    assert_eq!(status.slots.get(0), SlotState::ValidA);
    assert_eq!(status.slots.get(1), SlotState::ValidA);
    assert_eq!(status.slots.get(2), SlotState::Empty);
    assert!(!status.flags.contains(StatusFlags::EEPROM_UNLOCKED), "the commit locks again");
    // (Codes at the rails are a sensor fault: see the next test.)
    for code in [5, 99, 100, 101, 250, 600, 699, 700, 701, 900, 901, 999] {
        bench.board.adc[0] = Some(code);
        let distance = bench.distance(1).unwrap();
        match network_output(&image, code) {
            Output::InRange { distance_mm } => {
                assert_eq!(distance.distance_mm, distance_mm, "code {code}");
                assert!(!distance.quality.contains(Quality::OUT_OF_RANGE));
            }
            Output::OutOfRange => {
                assert!(distance.quality.contains(Quality::OUT_OF_RANGE), "code {code}")
            }
        }
        assert_eq!(distance.raw, code);
    }
}

#[test]
fn image_should_survive_a_restart() {
    let mut bench = Bench::new();
    let image = image(sensor_model::GP2Y0A21YK0F, adc_kind::AVR_10BIT_5V);
    bench.upload(2, sensor_model::GP2Y0A21YK0F, 1, 0, &image).unwrap();
    // A new module on the same board: start-up loads the image (seed §6.6.2).
    bench.module = Module::new(Identity { mcu: Mcu::HostSimulation, firmware_version: [0, 1, 0] });
    bench.module.start(&mut bench.board, ResetCause::POWER_ON);
    bench.board.take_frames();
    assert_eq!(bench.status().slots.get(0), SlotState::ValidA);
    bench.board.adc[0] = Some(400);
    assert_eq!(
        bench.distance(1).unwrap().distance_mm,
        network_output(&image, 400).distance_mm().unwrap()
    );
}

#[test]
fn upload_should_require_unlock_a_matching_model_and_a_valid_crc() {
    let mut bench = Bench::new();
    let good = image(sensor_model::GP2Y0A02YK0F, adc_kind::AVR_10BIT_5V);
    let commit = |model, flags| Request::CommitImage { bank: 1, model, inputs: 1, flags };
    // No unlock.
    assert_eq!(
        bench.ask(Request::EepromWrite { address: 0x0C00, data: &[1, 2] }),
        Err(ErrorReply::new(ErrorCode::Locked, 0))
    );
    assert_eq!(
        bench.ask(commit(sensor_model::GP2Y0A02YK0F, 0)),
        Err(ErrorReply::new(ErrorCode::Locked, 0))
    );
    // The image claims another model than the request.
    assert_eq!(
        bench.upload(1, sensor_model::GP2D12, 1, 0, &good),
        Err(ErrorReply::new(ErrorCode::BadImage, 2))
    );
    // A corrupt image.
    let mut bad = good.clone();
    bad[30] ^= 0x01;
    assert_eq!(
        bench.upload(1, sensor_model::GP2Y0A02YK0F, 1, 0, &bad),
        Err(ErrorReply::new(ErrorCode::BadImage, 1))
    );
    // An image for the 10-bit ADC on a PCF8591 input.
    assert_eq!(
        bench.upload(1, sensor_model::GP2Y0A02YK0F, 1 << 8, 0, &good),
        Err(ErrorReply::new(ErrorCode::BadImage, 5))
    );
    assert_eq!(bench.status().slots.get(0), SlotState::Empty, "nothing committed");
    // The good one.
    bench.upload(1, sensor_model::GP2Y0A02YK0F, 1, 0, &good).unwrap();
    // Another model for the same input needs the change-model flag; the old image stays.
    let other = image(sensor_model::GP2D120, adc_kind::AVR_10BIT_5V);
    assert_eq!(
        bench.upload(1, sensor_model::GP2D120, 1, 0, &other),
        Err(ErrorReply::new(ErrorCode::BadImage, 2))
    );
    assert_eq!(bench.status().slots.get(0), SlotState::ValidA);
    bench
        .upload(1, sensor_model::GP2D120, 1, emr_proto::request::COMMIT_CHANGE_MODEL, &other)
        .unwrap();
    assert_eq!(bench.status().slots.get(0), SlotState::ValidB, "the other copy of the bank");
}

#[test]
fn writes_should_stay_within_a_page_and_read_back() {
    let mut bench = Bench::new();
    bench.ask(Request::Unlock).unwrap();
    assert_eq!(
        bench.ask(Request::EepromWrite { address: 60, data: &[0; 8] }),
        Err(ErrorReply::bad_argument(0))
    );
    bench.ask(Request::EepromWrite { address: 0x5000, data: b"hello" }).unwrap();
    let frame = bench.ask(Request::EepromRead { address: 0x5000, len: 5 }).unwrap();
    assert_eq!(Bench::response(&frame), Response::EepromData(b"hello"));
    assert_eq!(
        bench.ask(Request::EepromRead { address: 0x7FF0, len: 32 }),
        Err(ErrorReply::bad_argument(0))
    );
}

#[test]
fn unlock_should_expire() {
    let mut bench = Bench::new();
    bench.ask(Request::Unlock).unwrap();
    bench.board.now_ms += 10_001;
    assert_eq!(
        bench.ask(Request::EepromWrite { address: 0x5000, data: &[1] }),
        Err(ErrorReply::new(ErrorCode::Locked, 0))
    );
}

#[test]
fn corrupt_directory_slots_should_be_reported_at_start_up() {
    let mut bench = Bench::new();
    let image = image(sensor_model::GP2Y0A02YK0F, adc_kind::AVR_10BIT_5V);
    bench.upload(0, sensor_model::GP2Y0A02YK0F, 1, 0, &image).unwrap();
    // Damage the committed image in the EEPROM, then restart.
    let memory = bench.board.bus.eeprom.as_mut().unwrap();
    memory[usize::from(layout::image_address(0, 0).unwrap()) + 25] ^= 0x80;
    let _ = Directory::EMPTY;
    bench.module = Module::new(Identity { mcu: Mcu::HostSimulation, firmware_version: [0, 1, 0] });
    bench.module.start(&mut bench.board, ResetCause::POWER_ON);
    bench.board.take_frames();
    assert_eq!(bench.status().slots.get(0), SlotState::BadCrc);
    let distance = bench.distance(1).unwrap();
    assert!(distance.quality.contains(Quality::NO_IMAGE));
}

#[test]
fn a_sensor_reading_at_a_rail_should_be_switched_off_and_reported() {
    let mut bench = Bench::new();
    let image = image(sensor_model::GP2Y0A02YK0F, adc_kind::AVR_10BIT_5V);
    bench.upload(0, sensor_model::GP2Y0A02YK0F, 0b1, 0, &image).unwrap();
    let faults = |bench: &mut Bench| {
        let frame = bench.ask(Request::Faults).unwrap();
        let Response::Faults(report) = Bench::response(&frame) else { panic!() };
        report
    };
    // Input 1 has a network: 0 V there is a broken cable. Input 2 has none: 0 V is no sensor.
    bench.board.adc[0] = Some(3);
    bench.board.adc[1] = Some(0);
    let faulty = |d: Result<emr_proto::Distance, ErrorReply>| {
        let d = d.unwrap();
        d.quality.contains(Quality::FAULTY) && d.quality.contains(Quality::OUT_OF_RANGE)
    };
    assert!(faulty(bench.distance(1)));
    assert_eq!(bench.board.power_line, None, "its supply is off");
    assert!(bench.distance(2).is_ok());
    let report = faults(&mut bench);
    assert!(report.flags.contains(FaultFlags::SENSOR), "{report:?}");
    assert_eq!(report.faulty_sensors, 0b1);
    // Still faulty after `f` when the reading stays there; a good reading after `f` is used.
    assert!(faulty(bench.distance(1)));
    faults(&mut bench);
    bench.board.adc[0] = Some(1015);
    assert!(faulty(bench.distance(1)), "shorted to the supply");
    faults(&mut bench);
    bench.board.adc[0] = Some(400);
    assert_eq!(bench.distance(1).unwrap().raw, 400);
    assert_eq!(faults(&mut bench).faulty_sensors, 0);
}

/// Until this time (ms) input 1 reads at the low rail, then 200 mm.
static RAIL_UNTIL_MS: std::sync::atomic::AtomicU32 = std::sync::atomic::AtomicU32::new(0);

fn at_the_rail_until(input: u8, now_us: u64, _: Option<u64>) -> Option<u16> {
    let now_ms = u32::try_from(now_us / 1000).unwrap();
    let until = RAIL_UNTIL_MS.load(std::sync::atomic::Ordering::Relaxed);
    (input <= 8).then_some(if input == 1 && now_ms < until { 2 } else { 400 })
}

#[test]
fn a_reading_at_the_low_rail_should_be_confirmed_by_the_next_measurements() {
    let mut bench = Bench::new();
    let image = image(sensor_model::GP2Y0A02YK0F, adc_kind::AVR_10BIT_5V);
    bench.upload(0, sensor_model::GP2Y0A02YK0F, 0b1, 0, &image).unwrap();
    bench.board.adc_script = Some(at_the_rail_until);
    // A sensor that sees nothing for a few measurements, then a target: not faulty, and the
    // answer is the target's, measured after the rail.
    for rail_ms in [40, 120, 200] {
        let start = bench.board.now_ms;
        RAIL_UNTIL_MS.store(start + rail_ms, std::sync::atomic::Ordering::Relaxed);
        let distance = bench.distance(1).unwrap();
        assert!(!distance.quality.contains(Quality::FAULTY), "{rail_ms} ms: {distance:?}");
        assert_eq!(distance.raw, 400, "{rail_ms} ms");
        assert!(bench.board.now_ms >= start + rail_ms, "it waited for the next measurements");
        let frame = bench.ask(Request::Faults).unwrap();
        let Response::Faults(report) = Bench::response(&frame) else { panic!() };
        assert_eq!(report.faulty_sensors, 0, "{rail_ms} ms");
    }
    // At the rail for good: faulty after eight measurements, about 0.4 s.
    let start = bench.board.now_ms;
    RAIL_UNTIL_MS.store(u32::MAX, std::sync::atomic::Ordering::Relaxed);
    let distance = bench.distance(1).unwrap();
    assert!(distance.quality.contains(Quality::FAULTY), "{distance:?}");
    let waited = bench.board.now_ms - start;
    assert!((300..600).contains(&waited), "{waited} ms");
}
