//! Cycle benchmarks of the firmware's hot paths, run in the simulator by `cargo xtask bench-avr`.
//!
//! Times, with Timer1 at clk/1, every call of
//! - `emr_ramp::Planner::next_interval` over a set of moves for each ramp profile, classified
//!   by phase (accelerating, cruising, decelerating, by the interval's trend);
//! - `Converter::convert` for all 1024 codes of each network image in the EEPROM's banks.
//!
//! Results go out on the UART as records `tag, kind, index, min: u16, max: u16, sum: u32,
//! count: u32` (little-endian, 14 bytes after the two tag bytes `0xB5 0xE7`), then `0xB5 0xFF`.
#![no_std]
#![no_main]
#![allow(unsafe_code)] // Reason: bare-metal bench; direct register access.

use avr_device::atmega328p as pac;
use core::hint::black_box;
use emr_module::convert::Converter;
use emr_module::eeprom::Eeprom;
use emr_module::motion::TIMER_HZ;
use emr_ramp::{Params, Planner, Profile};

#[panic_handler]
fn panic(_: &core::panic::PanicInfo<'_>) -> ! {
    loop {}
}

fn uart_write(dp: &pac::Peripherals, byte: u8) {
    while dp.USART0.ucsr0a.read().bits() & (1 << 5) == 0 {}
    dp.USART0.udr0.write(|w| w.bits(byte));
}

#[derive(Clone, Copy)]
struct Stats {
    min: u16,
    max: u16,
    sum: u32,
    count: u32,
}

impl Stats {
    const EMPTY: Self = Self { min: u16::MAX, max: 0, sum: 0, count: 0 };

    fn add(&mut self, cycles: u16) {
        self.min = self.min.min(cycles);
        self.max = self.max.max(cycles);
        self.sum = self.sum.wrapping_add(u32::from(cycles));
        self.count = self.count.wrapping_add(1);
    }
}

fn send(dp: &pac::Peripherals, kind: u8, index: u8, stats: &Stats) {
    for byte in [0xB5, 0xE7, kind, index] {
        uart_write(dp, byte);
    }
    for byte in stats
        .min
        .to_le_bytes()
        .into_iter()
        .chain(stats.max.to_le_bytes())
        .chain(stats.sum.to_le_bytes())
        .chain(stats.count.to_le_bytes())
    {
        uart_write(dp, byte);
    }
}

/// The cycles of `f`, measured with Timer1 at clk/1 (minus the timing overhead). Not inlined,
/// so that between the two reads of the timer there is `f` and nothing of what the caller does
/// with its result (the optimiser may move such work in front of the second read otherwise).
#[inline(never)]
fn cycles<R>(dp: &pac::Peripherals, overhead: u16, f: impl FnOnce() -> R) -> (u16, R) {
    let start = dp.TC1.tcnt1.read().bits();
    let result = f();
    let end = dp.TC1.tcnt1.read().bits();
    (end.wrapping_sub(start).wrapping_sub(overhead), result)
}

#[avr_device::entry]
fn main() -> ! {
    let dp = unsafe { pac::Peripherals::steal() };
    unsafe {
        dp.USART0.ubrr0.write(|w| w.bits(16));
        dp.USART0.ucsr0a.write(|w| w.bits(1 << 1));
        dp.USART0.ucsr0c.write(|w| w.bits(0b11 << 1));
        dp.USART0.ucsr0b.write(|w| w.bits(1 << 3));
        dp.TC1.tccr1a.write(|w| w.bits(0));
        dp.TC1.tccr1b.write(|w| w.bits(0b001)); // clk/1
        dp.TWI.twbr.write(|w| w.bits(72));
        dp.TWI.twcr.write(|w| w.bits(1 << 2));
    }
    let overhead = cycles(&dp, 0, || ()).0;

    // Ramp planners: kind 1 = linear, 2 = exponential, 3 = S-curve; index 0 accel, 1 cruise,
    // 2 decel, 3 all.
    let profiles = [
        Profile::Linear { accel_steps_per_s2: 4000 },
        Profile::Exponential { tau_ms: 150 },
        Profile::SCurve { accel_steps_per_s2: 4000 },
    ];
    for (kind, profile) in profiles.into_iter().enumerate() {
        let params = Params {
            profile,
            start_stop_rate_steps_per_s: 200,
            target_rate_steps_per_s: 1500,
            timer_hz: TIMER_HZ,
        };
        let Ok(mut planner) = Planner::<12>::try_new(black_box(params)) else { continue };
        let mut stats = [Stats::EMPTY; 4];
        for target in [3000, 1000, 2500, -400, 150, 6400] {
            planner.move_to(black_box(target));
            let mut previous = 0u16;
            loop {
                let (spent, step) = cycles(&dp, overhead, || planner.next_interval());
                let Some(step) = step else { break };
                let phase = match step.interval_ticks.cmp(&previous) {
                    core::cmp::Ordering::Less => 0,
                    core::cmp::Ordering::Equal => 1,
                    core::cmp::Ordering::Greater => 2,
                };
                // The first step of a move has no trend: count it as accelerating.
                let phase = if previous == 0 { 0 } else { phase };
                stats[phase].add(spent);
                stats[3].add(spent);
                previous = step.interval_ticks;
            }
        }
        for (index, s) in stats.iter().enumerate() {
            send(&dp, kind as u8 + 1, index as u8, s);
        }
    }

    // Conversions: kind 16, index = bank.
    let mut twi = BenchTwi;
    let mut converter = Converter::NONE;
    for bank in 0..8u8 {
        if converter.load(&mut Eeprom::new(&mut twi), bank, 0).is_err() {
            continue;
        }
        let mut stats = Stats::EMPTY;
        for code in 0..1024u16 {
            let (spent, _) =
                cycles(&dp, overhead, || black_box(converter.convert(black_box(code))));
            stats.add(spent);
        }
        send(&dp, 16, bank, &stats);
    }
    uart_write(&dp, 0xB5);
    uart_write(&dp, 0xFF);
    loop {}
}

/// A minimal blocking TWI master for reading the EEPROM (no error recovery: a bench).
struct BenchTwi;

#[derive(Debug)]
struct BenchError;

impl embedded_hal::i2c::Error for BenchError {
    fn kind(&self) -> embedded_hal::i2c::ErrorKind {
        embedded_hal::i2c::ErrorKind::Other
    }
}

impl embedded_hal::i2c::ErrorType for BenchTwi {
    type Error = BenchError;
}

impl embedded_hal::i2c::I2c for BenchTwi {
    fn transaction(
        &mut self,
        address: u8,
        operations: &mut [embedded_hal::i2c::Operation<'_>],
    ) -> Result<(), BenchError> {
        let dp = unsafe { pac::Peripherals::steal() };
        let twi = &dp.TWI;
        let wait = || {
            let mut polls = 20_000u16;
            while twi.twcr.read().bits() & 0x80 == 0 {
                polls = polls.checked_sub(1).ok_or(BenchError)?;
            }
            Ok::<u8, BenchError>(twi.twsr.read().bits() & 0xF8)
        };
        let mut last_read: Option<bool> = None;
        let count = operations.len();
        for index in 0..count {
            let is_read = matches!(operations[index], embedded_hal::i2c::Operation::Read(_));
            if last_read != Some(is_read) {
                unsafe { twi.twcr.write(|w| w.bits(0x80 | 0x20 | 0x04)) };
                wait()?;
                twi.twdr.write(|w| w.bits(address << 1 | u8::from(is_read)));
                unsafe { twi.twcr.write(|w| w.bits(0x80 | 0x04)) };
                match wait()? {
                    0x18 | 0x40 => {}
                    _ => {
                        unsafe { twi.twcr.write(|w| w.bits(0x80 | 0x10 | 0x04)) };
                        return Err(BenchError);
                    }
                }
            }
            let next_read =
                matches!(operations.get(index + 1), Some(embedded_hal::i2c::Operation::Read(_)));
            match &mut operations[index] {
                embedded_hal::i2c::Operation::Write(bytes) => {
                    for &byte in bytes.iter() {
                        twi.twdr.write(|w| w.bits(byte));
                        unsafe { twi.twcr.write(|w| w.bits(0x80 | 0x04)) };
                        wait()?;
                    }
                }
                embedded_hal::i2c::Operation::Read(buffer) => {
                    let len = buffer.len();
                    for (at, slot) in buffer.iter_mut().enumerate() {
                        let ack = !(at + 1 == len && !next_read);
                        unsafe {
                            twi.twcr.write(|w| w.bits(0x80 | 0x04 | if ack { 0x40 } else { 0 }))
                        };
                        wait()?;
                        *slot = twi.twdr.read().bits();
                    }
                }
            }
            last_read = Some(is_read);
        }
        unsafe { twi.twcr.write(|w| w.bits(0x80 | 0x10 | 0x04)) };
        Ok(())
    }
}
