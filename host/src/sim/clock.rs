//! Simulated time: cycles of the module's 16 MHz clock, the unit both backends count in.
//!
//! simavr counts CPU cycles; the native backend counts the same cycles, so that a timer tick
//! (64 cycles), a UART byte (1,360 cycles) and an I²C byte (1,440 cycles) are whole numbers in
//! both, and the two backends can be compared on one time axis.

use std::time::Duration;

/// The module's clock (a 16 MHz crystal on every supported board).
pub const CPU_HZ: u64 = 16_000_000;
/// Cycles per microsecond.
pub const CYCLES_PER_US: u64 = CPU_HZ / 1_000_000;
/// Cycles per millisecond (one tick of the firmware's millisecond clock, Timer0 in CTC mode).
pub const CYCLES_PER_MS: u64 = CPU_HZ / 1_000;
/// Cycles per step-timer tick: Timer1 at clk/64, 250 kHz
/// ([`emr_module::motion::TIMER_HZ`]).
pub const CYCLES_PER_TICK: u64 = CPU_HZ / emr_module::motion::TIMER_HZ as u64;
/// Cycles per UART bit: U2X on, UBRR = 16 (protocol §1: 117,647 baud, +2.1 % from 115,200).
pub const UART_BIT_CYCLES: u64 = 8 * (16 + 1);
/// Cycles per UART byte: start bit, eight data bits, stop bit.
pub const UART_BYTE_CYCLES: u64 = 10 * UART_BIT_CYCLES;
/// Cycles per I²C bit at 100 kHz: `16 + 2·TWBR` with TWBR = 72 (ATmega328P datasheet §22.5.2).
pub const TWI_BIT_CYCLES: u64 = 16 + 2 * 72;
/// Cycles per I²C byte: eight bits and the acknowledge.
pub const TWI_BYTE_CYCLES: u64 = 9 * TWI_BIT_CYCLES;
/// Cycles from ADSC to the sample-and-hold: 1.5 ADC clocks at clk/128 (datasheet §24.4),
/// rounded up to 2.
pub const ADC_SAMPLE_CYCLES: u64 = 2 * 128;
/// Cycles of one conversion: 13 ADC clocks at clk/128 = 104 µs (datasheet §24.4).
pub const ADC_CONVERSION_CYCLES: u64 = 13 * 128;
/// The watchdog's shortest period, which `z` restarts through: 2 K cycles of the 128 kHz
/// watchdog oscillator, 16 ms.
pub const WATCHDOG_RESTART_CYCLES: u64 = 16 * CYCLES_PER_MS;

const _: () = assert!(CYCLES_PER_TICK == 64);
const _: () = assert!(UART_BYTE_CYCLES == 1360);
const _: () = assert!(TWI_BYTE_CYCLES == 1440);

/// A duration in cycles, rounding down; saturates beyond `u64`.
#[must_use]
pub fn cycles_from_duration(duration: Duration) -> u64 {
    let nanos = duration.as_nanos();
    u64::try_from(nanos * u128::from(CPU_HZ) / 1_000_000_000).unwrap_or(u64::MAX)
}

/// Cycles as a duration, rounding down to whole nanoseconds.
#[must_use]
pub fn duration_from_cycles(cycles: u64) -> Duration {
    let nanos = u128::from(cycles) * 1_000_000_000 / u128::from(CPU_HZ);
    Duration::from_nanos(u64::try_from(nanos).unwrap_or(u64::MAX))
}

/// Cycles as seconds.
#[must_use]
pub fn seconds_from_cycles(cycles: u64) -> f64 {
    cycles as f64 / CPU_HZ as f64
}

/// Milliseconds (a float, as the datasheets give them) in cycles, rounded to the nearest.
#[must_use]
pub fn cycles_from_ms(ms: f64) -> u64 {
    let cycles = (ms * CYCLES_PER_MS as f64).round();
    if cycles.is_finite() && cycles > 0.0 {
        // Checked above: finite and positive; `as` saturates at u64::MAX.
        cycles as u64
    } else {
        0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn durations_should_convert_both_ways() {
        assert_eq!(cycles_from_duration(Duration::from_millis(1)), CYCLES_PER_MS);
        assert_eq!(duration_from_cycles(16), Duration::from_micros(1));
        assert_eq!(cycles_from_ms(38.3), 612_800);
        assert_eq!(cycles_from_ms(-1.0), 0);
    }
}
