//! Where the firmware's main loop stops draining the UART: runs the ATmega328P image in simavr
//! on the board model, streams frame delimiters into the UART at the line's full rate (one
//! byte per 86.8 µs at 115200 baud: empty frames, which the module ignores), runs a scan, and
//! samples the receive ring (`uart::RX`) every 50 µs. A stretch in which the ring only fills is
//! a hold of the loop; each hold longer than `--min-ms` (default 1) is printed with the
//! function the processor was in at its peak, and every byte lost (ring full, or the UART's own
//! overrun flag when the interrupts were off for two byte times) with the function at that
//! moment.
//!
//! `cargo run --release -p emr-tests --bin loop_holds -- [--points P] [--samples N] [--min-ms MS]`
//! (a full turn in `P` points, `N` readings each; default 11 and 1), or `--short` for the
//! tests' short scan, after `cargo xtask firmware`.
#![allow(clippy::print_stdout, clippy::print_stderr, clippy::unwrap_used, clippy::expect_used)] // Reason: a command-line tool.

use std::process::ExitCode;

use emr_host::sim::clock::CYCLES_PER_MS;
use emr_host::sim::{Backend, SimConfig};
use emr_proto::{Request, ScanConfig};
use emr_tests::{BoardSim, Symbol, fault_test_eeprom, firmware_elf, symbols};

/// One byte time at 115200 baud, 10 bits: 86.8 µs, in 16 MHz cycles.
const BYTE_CYCLES: u64 = 1389;
/// The sampling period: 50 µs.
const SAMPLE_CYCLES: u64 = 800;

fn value(args: &[String], name: &str, default: f64) -> Result<f64, String> {
    match args.iter().position(|a| a == name) {
        None => Ok(default),
        Some(at) => args
            .get(at + 1)
            .and_then(|v| v.parse().ok())
            .ok_or_else(|| format!("loop-holds: {name} takes a number")),
    }
}

/// The function whose code holds `pc` (a byte address).
fn function_at(code: &[Symbol], pc: u32) -> String {
    code.iter()
        .filter(|s| s.address <= pc && pc < s.address + s.size.max(2))
        .max_by_key(|s| s.address)
        .map_or_else(|| format!("0x{pc:04x}"), |s| demangle(&s.name))
}

/// The mangled name's identifiers, readable enough to tell functions apart (`avr-nm -C` of
/// binutils-avr does not know Rust's v0 mangling).
fn demangle(name: &str) -> String {
    // v0 mangling: runs of <length><identifier>; keep the identifiers.
    let mut parts = Vec::new();
    let bytes = name.as_bytes();
    let mut i = 0;
    while i < bytes.len() {
        if bytes[i].is_ascii_digit() && (i == 0 || !bytes[i - 1].is_ascii_digit()) {
            let start = i;
            while i < bytes.len() && bytes[i].is_ascii_digit() {
                i += 1;
            }
            let len: usize = name[start..i].parse().unwrap_or(0);
            if len > 0 && i + len <= bytes.len() {
                let ident = &name[i..i + len];
                if ident.chars().all(|c| c.is_ascii_alphanumeric() || c == '_')
                    && ident.chars().any(|c| c.is_ascii_lowercase())
                    && !ident.starts_with('_')
                {
                    parts.push(ident.to_string());
                }
                i += len;
                continue;
            }
        }
        i += 1;
    }
    if parts.is_empty() { name.to_string() } else { parts.join("::") }
}

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().collect();
    let (points, samples, min_ms) = match (
        value(&args, "--points", 11.0),
        value(&args, "--samples", 1.0),
        value(&args, "--min-ms", 1.0),
    ) {
        (Ok(points), Ok(samples), Ok(min_ms)) => (points as u16, samples as u8, min_ms),
        (Err(error), _, _) | (_, Err(error), _) | (_, _, Err(error)) => {
            eprintln!("{error}");
            return ExitCode::FAILURE;
        }
    };
    let elf = firmware_elf(emr_avrsim::Mcu::Atmega328p);
    if !elf.exists() {
        eprintln!("loop-holds: {} is missing: run `cargo xtask firmware` first", elf.display());
        return ExitCode::FAILURE;
    }
    let table = symbols(&elf);
    let ring = table.iter().find(|s| s.name.contains("uart2RX")).expect("the UART ring `RX`");
    let code: Vec<Symbol> = table.iter().filter(|s| matches!(s.kind, 't' | 'T')).cloned().collect();
    // `uart::Ring`, `repr(C)`: the 48 bytes, the head, the length, the overrun count (u16).
    let ring_address = u16::try_from(ring.address & 0xFFFF).expect("an SRAM address");

    let (eeprom, _, _) = fault_test_eeprom();
    let config = SimConfig {
        backend: Backend::Avr { firmware: Some(elf.clone()) },
        eeprom: Some(eeprom),
        seed: 8,
        ..SimConfig::default()
    };
    let (mut board, _) = BoardSim::new(config);
    let step_cdeg = u16::try_from(36_000 / u32::from(points.max(1))).unwrap_or(u16::MAX);
    let scan = if args.iter().any(|a| a == "--short") {
        emr_tests::short_scan()
    } else {
        ScanConfig {
            range_cdeg: step_cdeg * points.max(1),
            step_cdeg,
            start_cdeg: -18_000,
            samples,
            ..emr_tests::short_scan()
        }
    };
    board.outcome(Request::SetScanConfig(scan)).expect("the scan configuration");
    let started = board.outcome(Request::Scan).expect("the scan starts");
    let emr_proto::Response::ScanStarted(started) = started.response() else {
        eprintln!("loop-holds: not a scan's start: {:?}", started.response());
        return ExitCode::FAILURE;
    };
    // The scan, its map's storing and a margin: no request is sent meanwhile (it could be
    // lost itself).
    let run_cycles = (u64::from(started.estimate_ms) * 3 / 2 + 2000) * CYCLES_PER_MS;
    println!("scan of {} points, estimated {} ms", started.points, started.estimate_ms);

    let start = board.sim.now_cycles();
    let mut next_byte = start;
    let mut filling_since: Option<(u64, u8)> = None;
    let mut peak = (0u8, 0u32);
    let mut inside: std::collections::BTreeMap<String, u32> = std::collections::BTreeMap::new();
    let mut lost_total = 0u32;
    let mut holds = Vec::new();
    let mut last_overruns = 0u16;
    let mut longest = 0.0f64;
    let ms_of = |cycles: u64| cycles as f64 / CYCLES_PER_MS as f64;
    loop {
        let now = board.sim.now_cycles();
        while next_byte <= now {
            board.sim.send_bytes(&[0x00]);
            next_byte += BYTE_CYCLES;
        }
        board.sim.run_until(now + SAMPLE_CYCLES).expect("the simulator runs");
        let now = board.sim.now_cycles();
        let avr = board.sim.avr().expect("the AVR backend");
        let state = avr.read_data(ring_address + 48, 4);
        let (len, overruns) = (state[1], u16::from_le_bytes([state[2], state[3]]));
        let pc = avr.pc();
        if overruns > last_overruns {
            let lost = overruns - last_overruns;
            lost_total += u32::from(lost);
            println!(
                "{:9.2} ms  {lost} byte(s) lost (ring {len}/48) in {}",
                ms_of(now - start),
                function_at(&code, pc)
            );
        }
        last_overruns = overruns;
        match filling_since {
            Some((since, previous)) if len >= previous && len > 0 => {
                filling_since = Some((since, len));
                *inside.entry(function_at(&code, pc)).or_default() += 1;
                if len >= peak.0 {
                    peak = (len, pc);
                }
            }
            Some((since, _)) => {
                let ms = ms_of(now - since);
                longest = longest.max(ms);
                if ms >= min_ms {
                    let mut spent: Vec<(u32, String)> =
                        std::mem::take(&mut inside).into_iter().map(|(f, n)| (n, f)).collect();
                    spent.sort_unstable_by(|a, b| b.cmp(a));
                    let spent: Vec<String> = spent
                        .iter()
                        .take(4)
                        .map(|(n, f)| {
                            format!(
                                "{:.1} ms {f}",
                                f64::from(*n) * SAMPLE_CYCLES as f64 / CYCLES_PER_MS as f64
                            )
                        })
                        .collect();
                    holds.push((ms_of(since - start), ms, peak, spent.join("; ")));
                }
                inside.clear();
                filling_since = None;
            }
            None if len > 1 => {
                filling_since = Some((now, len));
                peak = (len, pc);
            }
            None => {}
        }
        if board.sim.now_cycles() - start > run_cycles {
            break;
        }
    }
    println!(
        "holds of the loop of {min_ms} ms or more (start, length, ring peak, function at the peak):"
    );
    for (at, ms, (len, pc), spent) in &holds {
        println!("{at:9.2} ms  {ms:6.2} ms  {len:2}/48  {}", function_at(&code, *pc));
        println!("             where: {spent}");
    }
    println!(
        "longest hold {longest:.2} ms; {} holds ≥ {min_ms} ms; {lost_total} bytes lost",
        holds.len()
    );
    ExitCode::SUCCESS
}
