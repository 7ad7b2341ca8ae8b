//! Consistent Overhead Byte Stuffing ([protocol §1.1](../../../docs/protocol.md#11-cobs-framing)):
//! the encoder and a streaming, panic-free decoder.
//!
//! A COBS-encoded frame contains no `0x00` byte, so `0x00` delimits frames on the serial line.
//! The overhead is one byte per started block of 254 data bytes.

// The crate's one error of each kind, re-exported here, where the encoder and the decoder return
// them.
pub use crate::frame::FrameError;
pub use crate::wire::BufferTooSmall;

/// The frame delimiter on the UART.
pub const DELIMITER: u8 = 0x00;

/// The largest encoded length of `raw_len` bytes (without the delimiter).
#[must_use]
pub const fn max_encoded_len(raw_len: usize) -> usize {
    // One code byte per started block of 254 bytes, and one for an empty input.
    raw_len + raw_len / 254 + 1
}

/// Encodes `raw` and hands every encoded byte to `sink`, followed by the delimiter.
///
/// Streaming: no output buffer is needed, which matters on a 2 KiB-SRAM MCU.
///
/// ```
/// let mut out = Vec::new();
/// emr_proto::cobs::encode_with(&[0x11, 0x00, 0x22], |b| out.push(b));
/// assert_eq!(out, [0x02, 0x11, 0x02, 0x22, 0x00]);
/// ```
pub fn encode_with(raw: &[u8], mut sink: impl FnMut(u8)) {
    let mut rest = raw;
    loop {
        // A block holds at most 254 non-zero bytes and ends at a zero, at 254 bytes or at the end.
        let run = rest.iter().take(254).position(|&b| b == 0).unwrap_or(rest.len().min(254));
        let (block, tail) = rest.split_at(run);
        // `run` ≤ 254, so the code fits in a byte.
        sink(u8::try_from(run + 1).unwrap_or(0xFF));
        block.iter().for_each(|&b| sink(b));
        if run == 254 {
            // A full block implies no zero; the next block starts right after it.
            if tail.is_empty() {
                break;
            }
            rest = tail;
        } else if let Some((_zero, after)) = tail.split_first() {
            rest = after;
        } else {
            break;
        }
    }
    sink(DELIMITER);
}

/// Encodes `raw` into `out` (delimiter included) and returns the number of bytes written.
///
/// # Errors
/// [`BufferTooSmall`] when `out` is shorter than [`max_encoded_len`]`(raw.len()) + 1`.
pub fn encode_into(raw: &[u8], out: &mut [u8]) -> Result<usize, BufferTooSmall> {
    if out.len() < max_encoded_len(raw.len()) + 1 {
        return Err(BufferTooSmall);
    }
    let mut written = 0;
    encode_with(raw, |byte| {
        if let Some(slot) = out.get_mut(written) {
            *slot = byte;
            written += 1;
        }
    });
    Ok(written)
}

/// What one byte fed to the [`Decoder`] completed.
#[derive(Debug, PartialEq, Eq)]
pub enum Decoded<'a> {
    /// A complete frame (decoded bytes, CRC not yet checked).
    Frame(&'a [u8]),
    /// A frame was discarded. `head` holds its first decoded bytes (up to two: the sequence
    /// number and the opcode), so that the error response can echo them.
    Discarded {
        /// Why.
        error: FrameError,
        /// The first decoded bytes of the discarded frame.
        head: &'a [u8],
    },
}

/// A streaming COBS decoder with an `N`-byte frame buffer.
///
/// Feed it one byte at a time with [`Decoder::push`]. It never panics, whatever the bytes: a
/// frame longer than `N` is discarded up to the next delimiter, a broken block is reported, and
/// decoding resynchronises at the next `0x00`. Empty frames (repeated delimiters) are skipped.
///
/// ```
/// use emr_proto::cobs::{Decoder, Decoded};
/// let mut decoder = Decoder::<16>::new();
/// let mut frames = 0;
/// for &byte in &[0x05, 0x42, 0x00, 0x02, 0x11, 0x02, 0x22, 0x00] {
///     if let Some(Decoded::Frame(frame)) = decoder.push(byte) {
///         assert_eq!(frame, [0x11, 0x00, 0x22]);
///         frames += 1;
///     }
/// }
/// assert_eq!(frames, 1); // the first, broken frame was reported and dropped
/// ```
#[derive(Debug, Clone)]
pub struct Decoder<const N: usize> {
    buffer: [u8; N],
    len: usize,
    /// Data bytes left in the current block; 0 means the next byte is a code byte.
    remaining: u8,
    /// Whether the current block ends with an implied zero (code < 0xFF).
    zero_pending: bool,
    /// Whether any byte of the current frame has arrived.
    in_frame: bool,
    overflowed: bool,
    head: [u8; 2],
    head_len: u8,
}

impl<const N: usize> Decoder<N> {
    /// An idle decoder.
    #[must_use]
    pub const fn new() -> Self {
        Self {
            buffer: [0; N],
            len: 0,
            remaining: 0,
            zero_pending: false,
            in_frame: false,
            overflowed: false,
            head: [0; 2],
            head_len: 0,
        }
    }

    /// Forgets any partial frame.
    pub fn reset(&mut self) {
        self.len = 0;
        self.remaining = 0;
        self.zero_pending = false;
        self.in_frame = false;
        self.overflowed = false;
        self.head_len = 0;
    }

    /// Whether a frame is partly received.
    #[must_use]
    pub const fn is_mid_frame(&self) -> bool {
        self.in_frame
    }

    /// Feeds one received byte; returns what it completed, if anything.
    pub fn push(&mut self, byte: u8) -> Option<Decoded<'_>> {
        if byte == DELIMITER {
            return self.finish();
        }
        self.in_frame = true;
        if self.remaining == 0 {
            // A code byte: the previous block's implied zero becomes data now that the frame
            // goes on.
            if self.zero_pending {
                self.store(0);
            }
            self.remaining = byte - 1; // byte ≠ 0 here
            self.zero_pending = byte != 0xFF;
        } else {
            self.store(byte);
            self.remaining -= 1;
        }
        None
    }

    fn store(&mut self, byte: u8) {
        if let Some(slot) = self.head.get_mut(usize::from(self.head_len)) {
            *slot = byte;
            self.head_len += 1;
        }
        match self.buffer.get_mut(self.len) {
            Some(slot) if !self.overflowed => {
                *slot = byte;
                self.len += 1;
            }
            _ => self.overflowed = true,
        }
    }

    fn finish(&mut self) -> Option<Decoded<'_>> {
        let was_in_frame = self.in_frame;
        let broken = self.remaining != 0;
        let overflowed = self.overflowed;
        let len = self.len;
        let head_len = usize::from(self.head_len);
        self.reset();
        if !was_in_frame {
            return None;
        }
        let error = if overflowed {
            FrameError::TooLong
        } else if broken {
            FrameError::Malformed
        } else {
            return Some(Decoded::Frame(&self.buffer[..len]));
        };
        Some(Decoded::Discarded { error, head: &self.head[..head_len] })
    }
}

impl<const N: usize> Default for Decoder<N> {
    fn default() -> Self {
        Self::new()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn encode(raw: &[u8]) -> Vec<u8> {
        let mut out = Vec::new();
        encode_with(raw, |b| out.push(b));
        out
    }

    fn decode_all<const N: usize>(
        decoder: &mut Decoder<N>,
        bytes: &[u8],
    ) -> Vec<Result<Vec<u8>, FrameError>> {
        let mut out = Vec::new();
        for &b in bytes {
            match decoder.push(b) {
                Some(Decoded::Frame(f)) => out.push(Ok(f.to_vec())),
                Some(Decoded::Discarded { error, .. }) => out.push(Err(error)),
                None => {}
            }
        }
        out
    }

    #[test]
    fn encoder_should_match_the_published_examples() {
        assert_eq!(encode(&[]), [0x01, 0x00]);
        assert_eq!(encode(&[0x00]), [0x01, 0x01, 0x00]);
        assert_eq!(encode(&[0x00, 0x00]), [0x01, 0x01, 0x01, 0x00]);
        assert_eq!(encode(&[0x11, 0x22, 0x00, 0x33]), [0x03, 0x11, 0x22, 0x02, 0x33, 0x00]);
        assert_eq!(encode(&[0x11, 0x00, 0x00, 0x00]), [0x02, 0x11, 0x01, 0x01, 0x01, 0x00]);
    }

    #[test]
    fn encoder_should_split_long_runs_into_254_byte_blocks() {
        let raw: Vec<u8> = (1..=254).collect();
        let out = encode(&raw);
        assert_eq!(out[0], 0xFF);
        assert_eq!(out.len(), 1 + 254 + 1);
        let raw: Vec<u8> = (0..300).map(|i| (i % 255 + 1) as u8).collect();
        let out = encode(&raw);
        assert_eq!(out.len(), max_encoded_len(300) + 1);
        let mut decoder = Decoder::<512>::new();
        assert_eq!(decode_all(&mut decoder, &out), [Ok(raw)]);
    }

    #[test]
    fn decoder_should_round_trip_zeros_at_every_position() {
        for len in 0..20 {
            for zero_at in 0..len {
                let mut raw: Vec<u8> = (1..=len as u8).collect();
                raw[zero_at] = 0;
                let mut decoder = Decoder::<32>::new();
                assert_eq!(decode_all(&mut decoder, &encode(&raw)), [Ok(raw.clone())]);
            }
        }
    }

    #[test]
    fn decoder_should_discard_a_frame_longer_than_its_buffer_and_resynchronise() {
        let mut decoder = Decoder::<4>::new();
        let mut stream = encode(&[9, 8, 7, 6, 5]);
        stream.extend(encode(&[1, 2]));
        assert_eq!(decode_all(&mut decoder, &stream), [Err(FrameError::TooLong), Ok(vec![1, 2])]);
    }

    #[test]
    fn decoder_should_report_the_head_of_a_discarded_frame() {
        let mut decoder = Decoder::<4>::new();
        let stream = encode(&[0x2A, b's', 3, 4, 5, 6]);
        let mut head = None;
        for &b in &stream {
            if let Some(Decoded::Discarded { head: h, error }) = decoder.push(b) {
                assert_eq!(error, FrameError::TooLong);
                head = Some(h.to_vec());
            }
        }
        assert_eq!(head, Some(vec![0x2A, b's']));
    }

    #[test]
    fn decoder_should_report_a_block_cut_short_by_a_delimiter() {
        let mut decoder = Decoder::<8>::new();
        assert_eq!(decode_all(&mut decoder, &[0x05, 0x11, 0x00]), [Err(FrameError::Malformed)]);
        assert_eq!(decode_all(&mut decoder, &[0x02, 0x11, 0x00]), [Ok(vec![0x11])]);
    }

    #[test]
    fn decoder_should_skip_repeated_delimiters() {
        let mut decoder = Decoder::<8>::new();
        assert_eq!(decode_all(&mut decoder, &[0, 0, 0, 0x02, 0x11, 0, 0]), [Ok(vec![0x11])]);
    }
}
