//! Reading the distance sensors: their supply through the 74HCT4514 decoder (seed §6.5.1: one
//! supply line at a time), the warm-up after power-on, the converters (the MCU's ADC for inputs
//! 1–8, PCF8591s on the I²C bus for 9–32) and the median against the output spikes.

use embedded_hal::i2c::I2c;

use crate::board::Board;

/// Supply lines of the 74HCT4514 decoder: its address 0 is "no sensor", addresses 1 … 15 power
/// one line each. Input n is on line ((n − 1) mod 15) + 1, so inputs n, n + 15 and n + 30 share
/// a line (docs/hardware.md).
pub const POWER_LINES: u8 = 15;
/// The first PCF8591's 7-bit address; converter k (0 … 5) is at `0x48 + k`.
pub const PCF8591_BASE: u8 = 0x48;
/// Samples in a raw reading's median.
pub const READ_SAMPLES: u8 = 5;
/// Between two samples (the output spikes last about a millisecond).
pub const SAMPLE_SPACING_US: u16 = 800;
/// A sample further than this from the median (in 10-bit codes, ≈ 0.1 V) was a spike.
pub const SPIKE_CODES: u16 = 20;

/// A reading failed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ReadError {
    /// The input has no converter on this board (an unwired ADC channel, an absent PCF8591).
    NoConverter,
    /// The I²C bus failed while reading a PCF8591.
    Bus,
}

/// The supply line of input `input`.
#[must_use]
pub const fn power_line(input: u8) -> u8 {
    input.wrapping_sub(1) % POWER_LINES + 1
}

/// The sensor supply and when it was switched.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Supply {
    line: Option<u8>,
    since_ms: u32,
    /// Accumulated milliseconds with a line powered, up to `since_ms` of the current line.
    on_ms: u32,
}

impl Supply {
    /// Nothing powered.
    #[must_use]
    pub const fn new() -> Self {
        Self { line: None, since_ms: 0, on_ms: 0 }
    }

    /// The powered line.
    #[must_use]
    pub const fn line(&self) -> Option<u8> {
        self.line
    }

    /// Milliseconds with a sensor powered, up to `now_ms`.
    #[must_use]
    pub const fn on_ms(&self, now_ms: u32) -> u32 {
        match self.line {
            Some(_) => self.on_ms.wrapping_add(now_ms.wrapping_sub(self.since_ms)),
            None => self.on_ms,
        }
    }

    /// Powers `line` alone (or nothing), accounting the on-time.
    pub fn select<B: Board>(&mut self, board: &mut B, line: Option<u8>) {
        if self.line == line {
            return;
        }
        let now = board.now_ms();
        self.on_ms = self.on_ms(now);
        board.select_power(line);
        self.line = line;
        self.since_ms = now;
    }

    /// Powers the line of `input` and waits until its sensor's output is valid: `warm_up_ms`
    /// after it was switched on.
    pub fn ready<B: Board>(&mut self, board: &mut B, input: u8, warm_up_ms: u16) {
        self.select(board, Some(power_line(input)));
        loop {
            board.feed_watchdog();
            let waited = board.now_ms().wrapping_sub(self.since_ms);
            if waited > u32::from(warm_up_ms) {
                return;
            }
            board.delay_us(1000);
        }
    }
}

/// One conversion of input `input`'s converter.
///
/// # Errors
/// [`ReadError`].
pub fn sample<B: Board>(board: &mut B, input: u8) -> Result<u16, ReadError> {
    if input <= 8 {
        return board.read_adc(input).ok_or(ReadError::NoConverter);
    }
    let index = input - 9;
    let address = PCF8591_BASE + index / 4;
    // Control byte: channel, single-ended inputs, no auto-increment, analog output off. The
    // first byte read is the previous conversion; the second is this channel's.
    let mut bytes = [0u8; 2];
    board.bus().write_read(address, &[index % 4], &mut bytes).map_err(|e| {
        match embedded_hal::i2c::Error::kind(&e) {
            embedded_hal::i2c::ErrorKind::NoAcknowledge(_) => ReadError::NoConverter,
            _ => ReadError::Bus,
        }
    })?;
    Ok(u16::from(bytes[1]))
}

/// The median of `samples` conversions spaced [`SAMPLE_SPACING_US`] apart, and whether a
/// spike was rejected.
///
/// # Errors
/// [`ReadError`].
pub fn median<B: Board>(board: &mut B, input: u8, samples: u8) -> Result<(u16, bool), ReadError> {
    let mut values = [0u16; 15];
    let count = usize::from(samples.clamp(1, 15));
    let values = &mut values[..count];
    for (taken, slot) in values.iter_mut().enumerate() {
        if taken > 0 {
            board.delay_us(SAMPLE_SPACING_US);
        }
        *slot = sample(board, input)?;
    }
    // Insertion sort: at most 15 values, and the smallest code for it.
    for i in 1..values.len() {
        let mut j = i;
        while j > 0 && values[j - 1] > values[j] {
            values.swap(j - 1, j);
            j -= 1;
        }
    }
    let middle = values[count / 2];
    let spike = if input > 8 { SPIKE_CODES / 4 } else { SPIKE_CODES };
    // Sorted: the extremes are the samples furthest from the median.
    let noisy = middle - values[0] > spike || values[count - 1] - middle > spike;
    Ok((middle, noisy))
}
