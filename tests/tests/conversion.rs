//! Sensor conversion in the real firmware: a network trained on the host, in a simulated
//! 24C256, converts every one of the 1024 ADC codes exactly as the host computes it.

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)] // Reason: test code; a failure is a failed test.

use emr_avrsim::Mcu;
use emr_eeprom::image::NetKind;
use emr_host::adc::AdcKind;
use emr_host::image::{BankAssignment, build_eeprom};
use emr_host::sensor::SensorModel;
use emr_host::trainer::{TrainOptions, train};
use emr_host::training::TrainingSet;
use emr_mlp::Output;
use emr_proto::{Quality, Request, Response, ResponseFrame, SensorId, SlotState};
use emr_tests::{Sim, millivolts_for_code};

fn trained(model: SensorModel) -> emr_host::trainer::TrainedNetwork {
    let set = TrainingSet::new(&model, AdcKind::Avr10Bit5V);
    train(NetKind::Scalar, &set, model.spec().id, &TrainOptions::default()).unwrap().network
}

#[test]
fn firmware_should_convert_every_code_exactly_as_the_host() {
    let network = trained(SensorModel::Gp2y0a02yk0f);
    let image = network.image().unwrap();
    let eeprom = build_eeprom(&[BankAssignment { image, inputs: vec![1] }], None).unwrap();
    let (mut sim, ready) = Sim::boot_with_eeprom(Mcu::Atmega328p, eeprom);
    let Ok(Response::Status(status)) = ResponseFrame::parse(&ready).unwrap().outcome else {
        panic!()
    };
    assert_eq!(status.slots.get(0), SlotState::ValidA, "the image is loaded at start-up");

    let mut mismatches = Vec::new();
    for code in 0..=1023u16 {
        sim.avr.set_analog_mv(0, millivolts_for_code(code));
        let frame = sim.request(Request::Distance(SensorId::HEAD));
        let Ok(Response::Distance(distance)) = ResponseFrame::parse(&frame).unwrap().outcome else {
            panic!("code {code}: {frame:?}")
        };
        assert_eq!(distance.raw, code, "the ADC reads the code the test set");
        // A code at a rail (about 20 mV or 4.9 V) is a broken cable or a shorted output: no
        // distance, flagged faulty (protocol §4.4), until `f` clears the input.
        if !(5..1000).contains(&code) {
            assert!(distance.quality.contains(Quality::FAULTY), "code {code}: {distance:?}");
            sim.request(Request::Faults);
        }
        let firmware = if distance.quality.contains(Quality::OUT_OF_RANGE) {
            Output::OutOfRange
        } else {
            Output::InRange { distance_mm: distance.distance_mm }
        };
        if firmware != network.forward(code) {
            mismatches.push((code, firmware, network.forward(code)));
        }
    }
    assert!(
        mismatches.is_empty(),
        "{} codes differ, first {:?}",
        mismatches.len(),
        &mismatches[..mismatches.len().min(5)]
    );
}

#[test]
fn firmware_should_refuse_a_damaged_image_and_say_why() {
    let network = trained(SensorModel::Gp2y0a21yk0f);
    let image = network.image().unwrap();
    let mut eeprom = build_eeprom(&[BankAssignment { image, inputs: vec![1, 2] }], None).unwrap();
    let address = usize::from(emr_eeprom::layout::image_address(0, 0).unwrap());
    eeprom[address + 40] ^= 0x04;
    let (mut sim, ready) = Sim::boot_with_eeprom(Mcu::Atmega328p, eeprom);
    let Ok(Response::Status(status)) = ResponseFrame::parse(&ready).unwrap().outcome else {
        panic!()
    };
    assert_eq!(status.slots.get(0), SlotState::BadCrc);
    assert_eq!(status.slots.get(1), SlotState::BadCrc);
    assert_eq!(status.slots.get(2), SlotState::Empty);
    // A sensor that reads mid-range (at 0 V it would be a broken cable, protocol §4.4).
    sim.avr.set_analog_mv(0, 1500);
    let frame = sim.request(Request::Distance(SensorId::HEAD));
    let Ok(Response::Distance(distance)) = ResponseFrame::parse(&frame).unwrap().outcome else {
        panic!()
    };
    assert!(distance.quality.contains(Quality::NO_IMAGE));
}
