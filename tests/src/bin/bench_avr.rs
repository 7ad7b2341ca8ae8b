//! `cargo xtask bench-avr`: runs the firmware's cycle benchmark (`firmware/src/bin/bench.rs`)
//! in the simulator and prints its results — AVR cycles per ramp step (per profile and
//! phase) and per sensor conversion (per trained network) — as a table, or with `--json` one
//! JSON object per line.
#![allow(clippy::print_stdout, clippy::print_stderr, clippy::unwrap_used, clippy::expect_used)] // Reason: a command-line tool.

use std::process::ExitCode;

use emr_avrsim::devices::Eeprom24c256;
use emr_avrsim::{Avr, Mcu};
use emr_eeprom::image::NetKind;
use emr_host::adc::AdcKind;
use emr_host::image::{BankAssignment, build_eeprom};
use emr_host::sensor::SensorModel;
use emr_host::trainer::{TrainOptions, train};
use emr_host::training::TrainingSet;

const MODELS: [SensorModel; 6] = [
    SensorModel::Gp2d12,
    SensorModel::Gp2d120,
    SensorModel::Gp2y0a21yk0f,
    SensorModel::Gp2y0a02yk0f,
    SensorModel::Gp2y0a41sk0f,
    SensorModel::Gp2y0a710k0f,
];

struct Record {
    kind: u8,
    index: u8,
    min: u16,
    max: u16,
    sum: u32,
    count: u32,
}

fn main() -> ExitCode {
    let json = std::env::args().any(|a| a == "--json");
    let elf = emr_tests::repository_root().join("firmware/target/emr-bench-atmega328p.elf");
    let mut banks = Vec::new();
    for model in MODELS {
        let set = TrainingSet::new(&model, AdcKind::Avr10Bit5V);
        let outcome = train(NetKind::Scalar, &set, model.spec().id, &TrainOptions::default())
            .expect("training");
        banks.push(BankAssignment {
            image: outcome.network.image().expect("image"),
            inputs: vec![],
        });
    }
    let eeprom = build_eeprom(&banks, None).expect("eeprom");
    let mut avr = match Avr::load(Mcu::Atmega328p, &elf) {
        Ok(avr) => avr,
        Err(error) => {
            eprintln!("bench-avr: {error} (run `cargo xtask bench-avr`, which builds it)");
            return ExitCode::FAILURE;
        }
    };
    avr.attach_twi(Box::new(Eeprom24c256::with_contents(0x50, eeprom)));
    let mut bytes = Vec::new();
    let deadline = Avr::ms_to_cycles(120_000);
    while !bytes.ends_with(&[0xB5, 0xFF]) {
        if avr.cycles() > deadline {
            eprintln!("bench-avr: the benchmark did not finish");
            return ExitCode::FAILURE;
        }
        avr.run_for_cycles(100_000).expect("the bench runs");
        bytes.extend(avr.uart_take());
    }
    let mut records = Vec::new();
    let mut at = 0;
    while at + 16 <= bytes.len() {
        if bytes[at] == 0xB5 && bytes[at + 1] == 0xE7 {
            let b = &bytes[at + 2..at + 16];
            records.push(Record {
                kind: b[0],
                index: b[1],
                min: u16::from_le_bytes([b[2], b[3]]),
                max: u16::from_le_bytes([b[4], b[5]]),
                sum: u32::from_le_bytes([b[6], b[7], b[8], b[9]]),
                count: u32::from_le_bytes([b[10], b[11], b[12], b[13]]),
            });
            at += 16;
        } else {
            at += 1;
        }
    }
    if !json {
        println!("| bench | item | phase | cycles min | mean | max | samples |");
        println!("|---|---|---|---|---|---|---|");
    }
    for r in &records {
        let mean = if r.count == 0 { 0.0 } else { f64::from(r.sum) / f64::from(r.count) };
        let (bench, item, phase) = match r.kind {
            1..=3 => {
                let profile = ["linear", "exponential", "s-curve"][usize::from(r.kind - 1)];
                let phase = ["accel", "cruise", "decel", "all"][usize::from(r.index.min(3))];
                ("ramp", profile.to_string(), phase)
            }
            16 => {
                ("conversion", format!("{:?}", MODELS[usize::from(r.index)]).to_lowercase(), "all")
            }
            _ => continue,
        };
        if r.count == 0 {
            continue;
        }
        if json {
            let key = if bench == "ramp" { "profile" } else { "net" };
            println!(
                "{{\"bench\":\"{bench}\",\"{key}\":\"{item}\",\"phase\":\"{phase}\",\"cycles_min\":{},\"cycles_mean\":{mean:.1},\"cycles_max\":{},\"samples\":{}}}",
                r.min, r.max, r.count
            );
        } else {
            println!(
                "| {bench} | {item} | {phase} | {} | {mean:.1} | {} | {} |",
                r.min, r.max, r.count
            );
        }
    }
    let loaded: Vec<u8> = records.iter().filter(|r| r.kind == 16).map(|r| r.index).collect();
    for (bank, model) in MODELS.iter().enumerate() {
        if !loaded.contains(&(bank as u8)) && !json {
            println!(
                "| conversion | {} | — | not loaded: its network has more pieces than the firmware holds | | | |",
                format!("{model:?}").to_lowercase()
            );
        }
    }
    ExitCode::SUCCESS
}
