//! The trainer's goals and guarantees, checked after quantisation with the firmware's forward
//! pass: accuracy of the scalar network on every model, the weight budget, and reproducible
//! bytes for a fixed seed.

// Reason: in the test helpers too, a failed unwrap is a failed test, with its location.
#![allow(clippy::unwrap_used)]

use emr_eeprom::{NetKind, NetworkImage};
use emr_host::adc::AdcKind;
use emr_host::sensor::SensorModel;
use emr_host::trainer::{self, TrainOptions};
use emr_host::training::TrainingSet;

#[test]
fn scalar_network_must_meet_the_accuracy_goal_on_every_model() {
    for model in SensorModel::ALL {
        let set = TrainingSet::new(&model, AdcKind::Avr10Bit5V);
        let outcome =
            trainer::train(NetKind::Scalar, &set, model.id(), &TrainOptions::default()).unwrap();
        let e = &outcome.evaluation;
        assert!(e.max_abs_cm <= 1.0, "{model}: max error {} cm", e.max_abs_cm);
        assert!(e.rms_cm <= 0.4, "{model}: RMS error {} cm", e.rms_cm);
        assert_eq!(e.missed_codes, 0, "{model}: in-range codes answered out of range");
        assert_eq!(e.false_distance_codes, 0, "{model}: out-of-range codes answered");
        assert!(
            outcome.network.weights.len() <= 512,
            "{model}: {} weight bytes",
            outcome.network.weights.len()
        );
        assert!(outcome.train_seconds <= 30.0, "{model}: {} s", outcome.train_seconds);
        // The compiled form the module runs converts identically.
        let pieces = emr_mlp::PiecewiseLinear::<33>::try_compile(
            &outcome.network.header.network,
            &emr_mlp::SliceWeights::new(&outcome.network.weights),
        )
        .unwrap_or_else(|| panic!("{model}: the scalar network must compile into pieces"));
        for sample in &set.samples {
            assert_eq!(
                pieces.forward(sample.code),
                outcome.network.forward(sample.code),
                "{model}"
            );
        }
        // The image parses back and converts identically.
        let image = outcome.network.image().unwrap();
        let parsed = NetworkImage::new_checked(&image[..]).unwrap();
        for sample in &set.samples {
            assert_eq!(parsed.forward(sample.code), outcome.network.forward(sample.code));
        }
    }
}

#[test]
fn scalar_network_must_work_on_the_other_adcs() {
    for adc in [AdcKind::Avr10Bit3V3, AdcKind::Avr10Bit2V56, AdcKind::Pcf8591_8Bit5V] {
        let model = SensorModel::Gp2y0a21yk0f;
        let set = TrainingSet::new(&model, adc);
        let outcome =
            trainer::train(NetKind::Scalar, &set, model.id(), &TrainOptions::default()).unwrap();
        assert!(
            outcome.evaluation.max_abs_cm <= 1.0,
            "{adc}: max {}",
            outcome.evaluation.max_abs_cm
        );
        assert_eq!(outcome.network.header.adc_kind, adc.id());
    }
}

#[test]
fn training_must_be_reproducible_for_a_seed() {
    let model = SensorModel::Gp2y0a02yk0f;
    let set = TrainingSet::new(&model, AdcKind::Avr10Bit5V);
    let options = TrainOptions { max_epochs: 30, patience: 10, ..TrainOptions::default() };
    for kind in [NetKind::Scalar, NetKind::Seed] {
        let first =
            trainer::train(kind, &set, model.id(), &options).unwrap().network.image().unwrap();
        let second =
            trainer::train(kind, &set, model.id(), &options).unwrap().network.image().unwrap();
        assert_eq!(first, second, "{kind:?}: same seed, different bytes");
    }
    let other = TrainOptions { seed: 7, ..options };
    let a = trainer::train(NetKind::Seed, &set, model.id(), &options).unwrap().network.weights;
    let b = trainer::train(NetKind::Seed, &set, model.id(), &other).unwrap().network.weights;
    assert_ne!(a, b, "the seed must matter");
}

#[test]
fn seed_network_must_fit_the_budget_and_learn_most_codes() {
    let model = SensorModel::Gp2d120;
    let set = TrainingSet::new(&model, AdcKind::Avr10Bit5V);
    let options = TrainOptions { max_epochs: 80, patience: 20, ..TrainOptions::default() };
    let outcome = trainer::train(NetKind::Seed, &set, model.id(), &options).unwrap();
    assert!(outcome.network.weights.len() <= 512);
    let e = &outcome.evaluation;
    assert!(
        e.exact_codes * 2 > e.codes_in_range,
        "{} of {} exact",
        e.exact_codes,
        e.codes_in_range
    );
}
