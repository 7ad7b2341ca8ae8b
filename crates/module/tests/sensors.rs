//! Readings, conversion and image upload against the reference board.

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)] // Reason: test code; a failure is a failed test.

use emr_eeprom::image::{CompiledImage, ImageHeader, NetKind};
use emr_eeprom::{Directory, RamEeprom, adc_kind, layout, sensor_model};
use emr_mlp::{Activation, InputEncoding, Layer, Network, Output, OutputEncoding, WeightWidth};
use emr_module::testing::TestBoard;
use emr_module::{Identity, Module};
use emr_proto::{
    ErrorCode, ErrorReply, FaultSource, Mcu, Quality, Request, RequestFrame, ResetCause, Response,
    ResponseFrame, SensorId, SlotState, StatusFlags,
};

/// A scalar 1→2→1 ReLU network that compiles (distance = relu(300 − code/2)… in mm).
fn image(model: u8, adc: u8) -> Vec<u8> {
    let layers = [
        Layer::new(1, 2, Activation::Relu, WeightWidth::I8, 0, 0),
        Layer::new(2, 1, Activation::Identity, WeightWidth::I8, 0, 0),
    ];
    let network = Network::try_new(
        InputEncoding::Scalar { shift: 0 },
        OutputEncoding::Scalar { unit_mm: 1 },
        100..=900,
        &layers,
    )
    .unwrap();
    let header =
        ImageHeader { sensor_model: model, adc_kind: adc, net_kind: NetKind::Scalar, network };
    // Neuron 1: bias 600, weight −1; neuron 2: bias −700 (clamped ReLU off below 700), weight 1;
    // output: bias 0, weights 1 and 2.
    let weights = [0x58, 0x02, 0xFF, 0x44, 0xFD, 0x01, 0, 0, 1, 2];
    let mut out = vec![0; header.buffer_len(&weights)];
    let len = header.emit(&weights, &mut out).unwrap();
    out.truncate(len);
    assert!(CompiledImage::parse(&out).is_ok(), "the test image carries its pieces");
    out
}

fn network_output(image: &[u8], code: u16) -> Output {
    emr_eeprom::NetworkImage::new_checked(image).unwrap().forward(code)
}

struct Bench {
    module: Module,
    board: TestBoard,
    seq: u8,
}

impl Bench {
    fn new() -> Self {
        let mut board = TestBoard::new();
        let mut module =
            Module::new(Identity { mcu: Mcu::HostSimulation, firmware_version: [0, 1, 0] });
        module.start(&mut board, ResetCause::POWER_ON);
        board.take_frames();
        Self { module, board, seq: 0 }
    }

    fn ask(&mut self, request: Request<'_>) -> Result<Vec<u8>, ErrorReply> {
        self.seq = self.seq.wrapping_add(1).max(1);
        self.board.send_request(RequestFrame { seq: self.seq, request });
        self.module.poll(&mut self.board);
        let frames = self.board.take_frames();
        assert_eq!(frames.len(), 1, "one response");
        let frame = frames.into_iter().next().unwrap();
        let response = ResponseFrame::parse(&frame).unwrap();
        assert_eq!(response.seq, self.seq);
        match response.outcome {
            Ok(_) => Ok(frame),
            Err(reply) => Err(reply),
        }
    }

    fn response(frame: &[u8]) -> Response<'_> {
        ResponseFrame::parse(frame).unwrap().outcome.unwrap()
    }

    /// Uploads `image` into `bank`'s inactive copy through `u` and `w`, and commits it.
    fn upload(
        &mut self,
        bank: u8,
        model: u8,
        inputs: u32,
        flags: u8,
        image: &[u8],
    ) -> Result<(), ErrorReply> {
        let memory = self.board.bus.eeprom.as_mut().unwrap();
        let directory = emr_eeprom::read_directory(&mut RamEeprom::new(memory)).unwrap();
        let copy = directory.map_or(0, |(d, _)| d.inactive_copy(bank));
        let base = layout::image_address(bank, copy).unwrap();
        self.ask(Request::Unlock)?;
        let mut at = 0;
        while at < image.len() {
            let address = base + at as u16;
            let room = 64 - usize::from(address % 64);
            let end = (at + room.min(32)).min(image.len());
            self.ask(Request::EepromWrite { address, data: &image[at..end] })?;
            at = end;
        }
        self.ask(Request::CommitImage { bank, model, inputs, flags }).map(|_| ())
    }

    fn status(&mut self) -> emr_proto::Status {
        match Self::response(&self.ask(Request::Status).unwrap()) {
            Response::Status(status) => status,
            other => panic!("{other:?}"),
        }
    }

    fn distance(&mut self, input: u8) -> Result<emr_proto::Distance, ErrorReply> {
        let frame = self.ask(Request::Distance(SensorId::new(input).unwrap()))?;
        match Self::response(&frame) {
            Response::Distance(d) => Ok(d),
            other => panic!("{other:?}"),
        }
    }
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
    for code in [0, 99, 100, 101, 250, 600, 699, 700, 701, 900, 901, 1023] {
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
