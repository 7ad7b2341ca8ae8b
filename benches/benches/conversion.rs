//! Conversion time of one ADC code on the host: the scalar network, the seed network, a 1 KiB
//! lookup table and a fitted power formula `a · V^b`, in the same run.
//!
//! The networks run through `emr_mlp`'s fixed-point forward pass, as on the module. The host
//! numbers only rank the methods; the AVR cycle counts come from the simulator.

// Reason: a failed set-up has nothing to measure; stopping with its message is the right end.
#![allow(clippy::unwrap_used)]

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use emr_eeprom::NetKind;
use emr_host::adc::AdcKind;
use emr_host::sensor::SensorModel;
use emr_host::trainer::{self, TrainOptions};
use emr_host::training::TrainingSet;
use emr_mlp::SliceWeights;

fn conversion(c: &mut Criterion) {
    let model = SensorModel::Gp2y0a21yk0f;
    let set = TrainingSet::new(&model, AdcKind::Avr10Bit5V);
    let scalar = trainer::train(NetKind::Scalar, &set, model.id(), &TrainOptions::default())
        .unwrap()
        .network;
    let seed_options = TrainOptions { max_epochs: 40, patience: 10, ..TrainOptions::default() };
    let seed = trainer::train(NetKind::Seed, &set, model.id(), &seed_options).unwrap().network;
    // The seed's rejected alternative: one byte (cm) per code.
    let table: Vec<u8> =
        set.samples.iter().map(|s| u8::try_from(s.class(1.0)).unwrap_or(0)).collect();
    // d = a·V^b, least squares in log–log over the in-range codes.
    let (mut sx, mut sy, mut sxx, mut sxy, mut n) = (0.0, 0.0, 0.0, 0.0, 0.0);
    for s in set.in_range() {
        let (x, y) = (s.volts.ln(), s.distance_cm.unwrap_or(1.0).ln());
        (sx, sy, sxx, sxy, n) = (sx + x, sy + y, sxx + x * x, sxy + x * y, n + 1.0);
    }
    let b: f64 = (n * sxy - sx * sy) / (n * sxx - sx * sx);
    let a: f64 = ((sy - b * sx) / n).exp();
    let (a, b) = (a as f32, b as f32);
    let codes: Vec<u16> = (0..1024).collect();

    let mut group = c.benchmark_group("conversion of 1024 codes");
    let scalar_weights = SliceWeights::new(&scalar.weights);
    group.bench_function("scalar network", |bench| {
        bench.iter(|| {
            codes
                .iter()
                .map(|&code| scalar.header.network.forward(&scalar_weights, black_box(code)))
                .filter(|o| o.distance_mm().is_some())
                .count()
        });
    });
    let pieces =
        emr_mlp::PiecewiseLinear::<33>::try_compile(&scalar.header.network, &scalar_weights)
            .unwrap();
    group.bench_function("scalar network, compiled pieces", |bench| {
        bench.iter(|| {
            codes
                .iter()
                .map(|&code| pieces.forward(black_box(code)))
                .filter(|o| o.distance_mm().is_some())
                .count()
        });
    });
    let seed_weights = SliceWeights::new(&seed.weights);
    group.bench_function("seed network", |bench| {
        bench.iter(|| {
            codes
                .iter()
                .map(|&code| seed.header.network.forward(&seed_weights, black_box(code)))
                .filter(|o| o.distance_mm().is_some())
                .count()
        });
    });
    group.bench_function("1 KiB lookup table", |bench| {
        bench.iter(|| {
            codes.iter().map(|&code| u32::from(table[usize::from(black_box(code))])).sum::<u32>()
        });
    });
    group.bench_function("power formula a*v.powf(b)", |bench| {
        bench.iter(|| {
            codes
                .iter()
                .map(|&code| {
                    let volts = (f32::from(black_box(code)) + 0.5) * (5.0 / 1024.0);
                    a * volts.powf(b)
                })
                .sum::<f32>()
        });
    });
    group.finish();
}

criterion_group!(benches, conversion);
criterion_main!(benches);
