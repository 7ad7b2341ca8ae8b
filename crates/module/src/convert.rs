//! Sensor conversion: the network images in the EEPROM, checked at start-up (seed §6.6.2) and
//! turned into distances (seed §6.6.3).
//!
//! An image is checked without holding it in RAM: the header and layer descriptors are parsed
//! from a small buffer, the rest streams through the CRC. A scalar network's image carries its
//! linear pieces, compiled on the host (`docs/eeprom.md` §4.5, [`emr_mlp::PiecewiseLinear`]):
//! they are read into RAM and convert exactly — the same result as the layered forward pass
//! for every code — in ~750 AVR cycles.
//!
//! Images without pieces (the seed's bits-in/bits-out network, or a scalar one with more pieces
//! than [`MAX_PIECES`]) are valid but not used: their slot reports `unsupported`. The layered
//! forward pass costs 3,000–28,000 AVR cycles per conversion and its code does not fit the
//! flash budget next to the rest of the module; the host runs those networks for comparison.

use emr_eeprom::image::{
    COMPILED_PREFIX_BYTES, CRC_BYTES, CompiledImage, ImageError, PIECE_BYTES, field,
};
use emr_eeprom::{EepromRead, adc_kind, layout, sensor_model};
use emr_mlp::{Output, PiecewiseLinear};
use emr_proto::SlotState;
use emr_proto::crc::Crc16;

/// Linear pieces a compiled converter holds (12 bytes each in RAM): a 1 → 8 → 1 network, the
/// largest the trainer makes for the 20–150 cm head sensor, has at most 9.
pub const MAX_PIECES: usize = 9;
/// Bytes the streamed check reads at a time.
const CHUNK: usize = 32;

/// A checked network image of one bank, ready to convert.
#[derive(Debug, Clone)]
pub struct Converter {
    /// Whether a checked image is loaded (the fields below describe it).
    loaded: bool,
    /// The bank (0 … 7).
    pub bank: u8,
    /// Which copy of the bank (0 = A, 1 = B).
    pub copy: u8,
    /// The image's sensor model id (`emr_eeprom::sensor_model`).
    pub model: u8,
    /// The image's ADC kind (`emr_eeprom::adc_kind`).
    pub adc_kind: u8,
    pieces: PiecewiseLinear<MAX_PIECES>,
}

/// Why an image cannot be used.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ImageFault {
    /// The EEPROM could not be read.
    Unreadable,
    /// The image's format, topology or CRC is wrong.
    Invalid,
    /// The image is valid but carries no compiled pieces this module can use.
    Unsupported,
}

impl ImageFault {
    /// The slot state that reports it.
    #[must_use]
    pub const fn slot_state(self) -> SlotState {
        match self {
            Self::Unreadable => SlotState::Unreadable,
            Self::Invalid => SlotState::BadCrc,
            Self::Unsupported => SlotState::Unsupported,
        }
    }
}

impl Converter {
    /// No image: every code is out of range. Every byte is zero (no program memory for a
    /// `static` holding one on the AVR).
    pub const NONE: Self = Self {
        loaded: false,
        bank: 0,
        copy: 0,
        model: 0,
        adc_kind: 0,
        pieces: PiecewiseLinear::EMPTY,
    };

    /// Whether a checked image is loaded.
    #[must_use]
    pub const fn is_loaded(&self) -> bool {
        self.loaded
    }

    /// Whether it holds copy `copy` of `bank`.
    #[must_use]
    pub const fn holds(&self, bank: u8, copy: u8) -> bool {
        self.loaded && self.bank == bank && self.copy == copy
    }

    /// Reads and checks the image of `bank`, copy `copy`, into `self` (in place: no second copy
    /// on the stack). On failure `self` holds no image.
    ///
    /// # Errors
    /// [`ImageFault`].
    pub fn load<E: EepromRead>(
        &mut self,
        eeprom: &mut E,
        bank: u8,
        copy: u8,
    ) -> Result<(), ImageFault> {
        self.loaded = false;
        let (address, image) = Self::check(eeprom, bank, copy)?;
        let layout = image.layout;
        if !self.pieces.reset_scalar(
            image.code_min,
            image.code_max,
            image.input_shift,
            image.unit_mm,
            &image.output,
        ) {
            return Err(ImageFault::Unsupported);
        }
        let mut at = address.wrapping_add(layout.pieces_start as u16);
        let mut piece = [0u8; PIECE_BYTES];
        for _ in 0..layout.pieces {
            eeprom.read(at, &mut piece).map_err(|_| ImageFault::Unreadable)?;
            let word =
                |k: usize| i32::from_le_bytes([piece[k], piece[k + 1], piece[k + 2], piece[k + 3]]);
            if !self.pieces.push_piece(word(0), word(4), word(8)) {
                return Err(ImageFault::Unsupported);
            }
            at = at.wrapping_add(PIECE_BYTES as u16);
        }
        if !self.pieces.finish() {
            return Err(ImageFault::Unsupported);
        }
        (self.loaded, self.bank, self.copy, self.model, self.adc_kind) =
            (true, bank, copy, image.sensor_model, image.adc_kind);
        Ok(())
    }

    /// Checks an image — its compiled header and its CRC — without keeping it: the model and ADC
    /// kind of an upload before it is committed, and the slot states at start-up. Returns the
    /// image's address and header.
    ///
    /// # Errors
    /// [`ImageFault`].
    pub fn check<E: EepromRead>(
        eeprom: &mut E,
        bank: u8,
        copy: u8,
    ) -> Result<(u16, CompiledImage), ImageFault> {
        let address = layout::image_address(bank, copy).ok_or(ImageFault::Invalid)?;
        let mut prefix = [0u8; COMPILED_PREFIX_BYTES];
        eeprom.read(address, &mut prefix).map_err(|_| ImageFault::Unreadable)?;
        // The CRC first, so that a damaged byte anywhere reads as damage, not as a shape this
        // module does not support.
        let len = usize::from(u16::from_le_bytes([
            prefix[field::LENGTH.start],
            prefix[field::LENGTH.start + 1],
        ]));
        // The magic as one number: cheaper than comparing subslices on a small MCU.
        let magic = u32::from_le_bytes([prefix[0], prefix[1], prefix[2], prefix[3]]);
        if magic != u32::from_le_bytes(emr_eeprom::image::MAGIC)
            || len < COMPILED_PREFIX_BYTES
            || len > usize::from(layout::IMAGE_MAX_BYTES)
        {
            return Err(ImageFault::Invalid);
        }
        check_crc(eeprom, address, len)?;
        let image = CompiledImage::parse(&prefix).map_err(|error| match error {
            ImageError::Unsupported => ImageFault::Unsupported,
            _ => ImageFault::Invalid,
        })?;
        Ok((address, image))
    }

    /// Converts a raw reading.
    #[must_use]
    pub fn convert(&self, code: u16) -> Output {
        self.pieces.forward(code)
    }
}

/// Streams the image through CRC-16 and compares with its stored CRC. Not inlined: its chunk
/// buffer and [`Converter::check`]'s prefix together would make a stack frame beyond the AVR's
/// 63-byte reach from the frame pointer.
#[inline(never)]
fn check_crc<E: EepromRead>(eeprom: &mut E, address: u16, len: usize) -> Result<(), ImageFault> {
    let covered = len.checked_sub(CRC_BYTES).ok_or(ImageFault::Invalid)?;
    let mut crc = Crc16::new();
    let mut chunk = [0u8; CHUNK];
    let mut done = 0;
    while done < covered {
        let take = (covered - done).min(CHUNK);
        eeprom
            .read(address.wrapping_add(done as u16), &mut chunk[..take])
            .map_err(|_| ImageFault::Unreadable)?;
        crc.update(&chunk[..take]);
        done += take;
    }
    let mut stored = [0u8; 2];
    eeprom
        .read(address.wrapping_add(covered as u16), &mut stored)
        .map_err(|_| ImageFault::Unreadable)?;
    if crc.finish() == u16::from_le_bytes(stored) { Ok(()) } else { Err(ImageFault::Invalid) }
}

/// The ADC kind wired to sensor input `input` on this module: the MCU's ADC at 5 V for inputs
/// 1–8, a PCF8591 for 9–32.
#[must_use]
pub const fn adc_kind_of(input: u8) -> u8 {
    if input <= 8 { adc_kind::AVR_10BIT_5V } else { adc_kind::PCF8591_8BIT_5V }
}

/// Milliseconds from power-on to the first valid output of a sensor model: one measuring cycle
/// at its slowest plus the output delay (the data sheets: 38.3 ± 9.6 ms and 16.5 ± 3.7 ms
/// cycles, ≤ 5 ms delay), rounded up.
#[must_use]
pub const fn warm_up_ms(model: u8) -> u16 {
    match model {
        sensor_model::GP2Y0A41SK0F | sensor_model::GP2Y0A710K0F => 26,
        _ => 53,
    }
}
