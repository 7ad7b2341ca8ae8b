//! Layout of the module's 24C256 EEPROM: network images, slots, A/B commits, records.
//!
//! The byte layout is specified in `docs/eeprom.md`; each type links its section.
//!
//! - [`layout`]: the memory map (§2): where each region starts.
//! - [`directory`]: the directory (§3): sensor input → bank, the committed copy of each bank,
//!   in two copies with a generation, and the commit protocol (§3.2).
//! - [`image`]: one network image (§4): header, layer descriptors, weights, CRC.
//! - [`startup`]: the start-up variables (§5).
//! - [`map`]: the last local map's header (§6).
//!
//! Access goes through two small traits, [`EepromRead`] and [`EepromWrite`], so that the
//! firmware's TWI driver and a host buffer ([`RamEeprom`]) fit alike. The functions
//! [`load_image`], [`upload_image`], [`assign_slots`], [`read_startup`] and
//! [`write_startup`] implement the protocols on top of them without allocating.
//!
//! Every parser returns an error for any input and never panics; a CRC mismatch is always an
//! error ([`image::ImageError::BadChecksum`], [`RecordError::BadChecksum`]).
//!
//! ```
//! use emr_eeprom::{RamEeprom, assign_slots, load_image, upload_image, layout};
//! # use emr_eeprom::image::{ImageHeader, NetKind};
//! # use emr_mlp::{Activation, InputEncoding, Layer, Network, OutputEncoding, WeightWidth};
//! # let layers = [Layer::new(1, 1, Activation::Relu, WeightWidth::I8, 0, 0)];
//! # let network = Network::try_new(InputEncoding::Scalar { shift: 0 },
//! #     OutputEncoding::Scalar { unit_mm: 1 }, 0..=1023, &layers)?;
//! # let header = ImageHeader { sensor_model: 4, adc_kind: 0, net_kind: NetKind::Scalar, network };
//! # let mut image = [0_u8; 64];
//! # let len = header.emit(&[0x9C, 0xFF, 2], &mut image).unwrap();
//! // An erased 24C256 reads 0xFF everywhere.
//! let mut memory = vec![0xFF_u8; usize::from(layout::CAPACITY_BYTES)];
//! let mut eeprom = RamEeprom::new(&mut memory);
//! upload_image(&mut eeprom, 0, &image[..len])?; // bank 0, copy A
//! let mut slots = [0xFF_u8; 32];
//! slots[0] = 0; // sensor input 1 uses bank 0
//! assign_slots(&mut eeprom, slots)?;
//! let mut buffer = [0_u8; layout::IMAGE_MAX_BYTES as usize];
//! let loaded = load_image(&mut eeprom, 1, &mut buffer)?;
//! assert_eq!(loaded.forward(300).distance_mm(), Some(500));
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
#![cfg_attr(not(test), no_std)]
#![deny(unsafe_code)]
#![deny(missing_docs, rustdoc::broken_intra_doc_links)]
// Reason: addresses and lengths come from untrusted bytes; an overflow must be a refused
// record, never a debug-build panic or a release-build wrap (STYLE §5, §6).
#![deny(clippy::arithmetic_side_effects)]
// Reason: a narrowing cast of an address or a length would silently read the wrong bytes.
#![deny(clippy::cast_possible_truncation, clippy::cast_possible_wrap, clippy::cast_sign_loss)]

use core::fmt;

pub mod directory;
pub mod image;
pub mod layout;
pub mod map;
pub mod startup;

pub use directory::Directory;
pub use image::{ImageError, ImageHeader, NetKind, NetworkImage};
pub use map::MapHeader;
pub use startup::StartupVariables;

/// Sensor model ids stored in a network image ([eeprom §4.4](../../../docs/eeprom.md#44-ids)).
pub mod sensor_model {
    /// A sensor described only by a calibration file.
    pub const CUSTOM: u8 = 0;
    /// Sharp GP2D12 (10–80 cm).
    pub const GP2D12: u8 = 1;
    /// Sharp GP2D120 (4–30 cm).
    pub const GP2D120: u8 = 2;
    /// Sharp GP2Y0A21YK0F (10–80 cm).
    pub const GP2Y0A21YK0F: u8 = 3;
    /// Sharp GP2Y0A02YK0F (20–150 cm).
    pub const GP2Y0A02YK0F: u8 = 4;
    /// Sharp GP2Y0A41SK0F (4–30 cm).
    pub const GP2Y0A41SK0F: u8 = 5;
    /// Sharp GP2Y0A710K0F (100–550 cm).
    pub const GP2Y0A710K0F: u8 = 6;
}

/// ADC kind ids stored in a network image ([eeprom §4.4](../../../docs/eeprom.md#44-ids)).
pub mod adc_kind {
    /// The AVR's 10-bit ADC with a 5 V reference (AVcc).
    pub const AVR_10BIT_5V: u8 = 0;
    /// The AVR's 10-bit ADC with a 3.3 V reference.
    pub const AVR_10BIT_3V3: u8 = 1;
    /// The AVR's 10-bit ADC with the internal 2.56 V reference (ATmega8535/16/32).
    pub const AVR_10BIT_2V56: u8 = 2;
    /// The PCF8591's 8-bit ADC with a 5 V reference.
    pub const PCF8591_8BIT_5V: u8 = 3;
}

/// Reads from the EEPROM.
///
/// # Contract
/// - `read` MUST fill all of `buf` with the bytes at `address ..` (sequential read), or return
///   an error; it MUST NOT return `Ok` with part of `buf` unread.
/// - A range that runs past the end of the memory MUST be an error, not a wrap to address 0
///   (the 24C256 itself wraps; a driver checks the range first).
/// - It MUST NOT panic.
pub trait EepromRead {
    /// The bus or driver error.
    type Error;

    /// Reads `buf.len()` bytes from `address`.
    ///
    /// # Errors
    /// The driver's error.
    fn read(&mut self, address: u16, buf: &mut [u8]) -> Result<(), Self::Error>;
}

/// Writes to the EEPROM.
///
/// # Contract
/// - `write_page` MUST be given bytes that stay inside one 64-byte page
///   ([`layout::within_page`]); an implementation MUST return an error otherwise (the chip
///   would wrap to the start of the page).
/// - It MUST NOT return before the write cycle (≤ 6 ms on the 24C256) has finished, so that
///   the next read sees the new bytes (a driver polls for the chip's acknowledge).
/// - It MUST NOT panic.
pub trait EepromWrite: EepromRead {
    /// Writes `data` at `address` within one page.
    ///
    /// # Errors
    /// The driver's error, or a page crossing.
    fn write_page(&mut self, address: u16, data: &[u8]) -> Result<(), Self::Error>;
}

/// The reference EEPROM: a byte buffer (the host's images and the tests).
#[derive(Debug, PartialEq, Eq)]
pub struct RamEeprom<'a> {
    bytes: &'a mut [u8],
    page_writes: u32,
}

/// Errors of [`RamEeprom`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RamError {
    /// The range runs past the end of the buffer.
    OutOfBounds,
    /// A page write crosses a page boundary.
    PageCrossing,
}

impl fmt::Display for RamError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Self::OutOfBounds => "EEPROM address out of range",
            Self::PageCrossing => "page write crosses a page boundary",
        })
    }
}

impl core::error::Error for RamError {}

impl<'a> RamEeprom<'a> {
    /// Wraps `bytes` (normally [`layout::CAPACITY_BYTES`] of them).
    #[must_use]
    pub fn new(bytes: &'a mut [u8]) -> Self {
        Self { bytes, page_writes: 0 }
    }

    /// The memory.
    #[must_use]
    pub fn as_bytes(&self) -> &[u8] {
        self.bytes
    }

    /// The number of page writes so far (a measure of the upload time: ≤ 6 ms each).
    #[must_use]
    pub const fn page_writes(&self) -> u32 {
        self.page_writes
    }
}

impl EepromRead for RamEeprom<'_> {
    type Error = RamError;

    fn read(&mut self, address: u16, buf: &mut [u8]) -> Result<(), RamError> {
        let start = usize::from(address);
        let end = start.checked_add(buf.len()).ok_or(RamError::OutOfBounds)?;
        buf.copy_from_slice(self.bytes.get(start..end).ok_or(RamError::OutOfBounds)?);
        Ok(())
    }
}

impl EepromWrite for RamEeprom<'_> {
    fn write_page(&mut self, address: u16, data: &[u8]) -> Result<(), RamError> {
        if !layout::within_page(address, data.len()) {
            return Err(RamError::PageCrossing);
        }
        let start = usize::from(address);
        let end = start.checked_add(data.len()).ok_or(RamError::OutOfBounds)?;
        self.bytes.get_mut(start..end).ok_or(RamError::OutOfBounds)?.copy_from_slice(data);
        self.page_writes = self.page_writes.wrapping_add(1);
        Ok(())
    }
}

/// Why a fixed-format record (directory, start-up variables, map header) was refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RecordError {
    /// The buffer is shorter than the record.
    Truncated,
    /// The magic does not match (an erased page reads `FF`).
    BadMagic,
    /// A version this crate does not read.
    UnsupportedVersion(u8),
    /// The CRC does not match the bytes.
    BadChecksum,
    /// A field is out of its range.
    BadField,
}

impl fmt::Display for RecordError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Truncated => f.write_str("record truncated"),
            Self::BadMagic => f.write_str("bad record magic"),
            Self::UnsupportedVersion(v) => write!(f, "unsupported record version {v}"),
            Self::BadChecksum => f.write_str("record CRC mismatch"),
            Self::BadField => f.write_str("record field out of range"),
        }
    }
}

impl core::error::Error for RecordError {}

/// Why a network could not be loaded for a sensor input.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LoadError<E> {
    /// The EEPROM driver failed.
    Io(E),
    /// Neither directory copy is valid (a blank or corrupted EEPROM).
    NoDirectory,
    /// The sensor input is not 1 ..= 32, has no bank, or its bank holds no image.
    NoImage,
    /// The buffer is shorter than the image.
    BufferTooSmall,
    /// The committed image is invalid.
    Image(ImageError),
}

impl<E: fmt::Debug> fmt::Display for LoadError<E> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Io(error) => write!(f, "EEPROM read failed: {error:?}"),
            Self::NoDirectory => f.write_str("no valid EEPROM directory"),
            Self::NoImage => f.write_str("no network image for this sensor input"),
            Self::BufferTooSmall => f.write_str("buffer too small for the network image"),
            Self::Image(error) => write!(f, "bad network image: {error}"),
        }
    }
}

impl<E: fmt::Debug> core::error::Error for LoadError<E> {}

/// Why an upload or a slot assignment failed; the previous state is then still committed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum UploadError<E> {
    /// The EEPROM driver failed.
    Io(E),
    /// The image to upload is invalid.
    Image(ImageError),
    /// The bank does not exist, or a slot names one that does not.
    BadBank,
    /// The image is larger than a bank copy.
    TooLarge,
    /// The bytes read back differ from the bytes written.
    VerifyFailed,
}

impl<E: fmt::Debug> fmt::Display for UploadError<E> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Io(error) => write!(f, "EEPROM access failed: {error:?}"),
            Self::Image(error) => write!(f, "bad network image: {error}"),
            Self::BadBank => f.write_str("no such bank"),
            Self::TooLarge => f.write_str("network image larger than a bank copy"),
            Self::VerifyFailed => f.write_str("read-back differs from the written bytes"),
        }
    }
}

impl<E: fmt::Debug> core::error::Error for UploadError<E> {}

/// Writes `data` at `address`, split into page writes at the 64-byte boundaries.
///
/// # Errors
/// The driver's error (the bytes before it are written), or the address range overflowing.
pub fn write<E: EepromWrite>(eeprom: &mut E, address: u16, data: &[u8]) -> Result<(), E::Error> {
    let mut address = address;
    let mut rest = data;
    while !rest.is_empty() {
        let offset = address.checked_rem(layout::PAGE_BYTES).unwrap_or(0);
        let room = usize::from(layout::PAGE_BYTES.wrapping_sub(offset));
        let (chunk, tail) = rest.split_at(room.min(rest.len()));
        eeprom.write_page(address, chunk)?;
        // A chunk is at most 64 bytes; an address past the end fails in the driver next.
        address = address.wrapping_add(u16::try_from(chunk.len()).unwrap_or(0));
        rest = tail;
    }
    Ok(())
}

/// Reads both directory copies and returns the current one with its page index (0 or 1), or
/// `None` if neither is valid.
///
/// # Errors
/// The driver's error.
pub fn read_directory<E: EepromRead>(
    eeprom: &mut E,
) -> Result<Option<(Directory, usize)>, E::Error> {
    // One buffer for both records, parsed in turn (a small MCU's stack).
    let mut record = [0_u8; directory::RECORD_BYTES];
    eeprom.read(layout::DIRECTORY[0], &mut record)?;
    let first = Directory::parse(&record);
    eeprom.read(layout::DIRECTORY[1], &mut record)?;
    Ok(Directory::select(first, Directory::parse(&record)))
}

/// Loads and checks the committed network image of sensor input `input` (1 ..= 32) into
/// `buf` (1 KiB, [`layout::IMAGE_MAX_BYTES`], always suffices).
///
/// # Errors
/// [`LoadError`]: no directory, no image for the input, a short buffer, an invalid image
/// (CRC included), or the driver's error.
pub fn load_image<'b, E: EepromRead>(
    eeprom: &mut E,
    input: u8,
    buf: &'b mut [u8],
) -> Result<NetworkImage<&'b [u8]>, LoadError<E::Error>> {
    let (directory, _) =
        read_directory(eeprom).map_err(LoadError::Io)?.ok_or(LoadError::NoDirectory)?;
    let bank = directory.bank_of(input).ok_or(LoadError::NoImage)?;
    let copy = directory.committed_copy(bank).ok_or(LoadError::NoImage)?;
    let address = layout::image_address(bank, copy).ok_or(LoadError::NoImage)?;
    // The header first, for the length; then the whole image.
    let head = buf.get_mut(..image::HEADER_BYTES).ok_or(LoadError::BufferTooSmall)?;
    eeprom.read(address, head).map_err(LoadError::Io)?;
    if head[image::field::MAGIC] != image::MAGIC {
        return Err(LoadError::Image(ImageError::BadMagic));
    }
    let len = usize::from(read_u16(&head[image::field::LENGTH]));
    if len > usize::from(layout::IMAGE_MAX_BYTES) || len < image::HEADER_BYTES {
        return Err(LoadError::Image(ImageError::LengthMismatch));
    }
    let whole = buf.get_mut(..len).ok_or(LoadError::BufferTooSmall)?;
    eeprom.read(address, whole).map_err(LoadError::Io)?;
    NetworkImage::new_checked(&*whole).map_err(LoadError::Image)
}

/// Uploads a network image into `bank` with the A/B commit protocol
/// ([eeprom §3.2](../../../docs/eeprom.md#32-commit-protocol)): write the bank's inactive
/// copy, read it back and compare, then write the directory with that copy committed and the
/// generation advanced into the directory page that is not current, and read that back.
///
/// A power loss at any point leaves either the previous or the new image committed, never a
/// torn one. Returns the new directory.
///
/// # Errors
/// [`UploadError`]; the previous directory is then still current.
pub fn upload_image<E: EepromWrite>(
    eeprom: &mut E,
    bank: u8,
    image_bytes: &[u8],
) -> Result<Directory, UploadError<E::Error>> {
    if bank >= layout::BANK_COUNT {
        return Err(UploadError::BadBank);
    }
    let image = NetworkImage::new_checked(image_bytes).map_err(UploadError::Image)?;
    let bytes = image.as_bytes();
    if bytes.len() > usize::from(layout::IMAGE_MAX_BYTES) {
        return Err(UploadError::TooLarge);
    }
    let current = read_directory(eeprom).map_err(UploadError::Io)?;
    let (directory, page) = current.unwrap_or((Directory::EMPTY, 1));
    let copy = directory.inactive_copy(bank);
    let address = layout::image_address(bank, copy).ok_or(UploadError::BadBank)?;
    write(eeprom, address, bytes).map_err(UploadError::Io)?;
    verify(eeprom, address, bytes)?;
    commit_directory(eeprom, &directory.with_commit(bank, copy), page)
}

/// Assigns the banks of the 32 sensor inputs (index n − 1 for input n, `0xFF` for none) and
/// commits the directory (the second half of the commit protocol). Returns the new directory.
///
/// # Errors
/// [`UploadError::BadBank`] for a slot naming a bank that does not exist, or the driver's error.
pub fn assign_slots<E: EepromWrite>(
    eeprom: &mut E,
    slots: [u8; layout::SENSOR_INPUTS as usize],
) -> Result<Directory, UploadError<E::Error>> {
    if slots.iter().any(|&bank| bank != directory::NO_BANK && bank >= layout::BANK_COUNT) {
        return Err(UploadError::BadBank);
    }
    let current = read_directory(eeprom).map_err(UploadError::Io)?;
    let (directory, page) = current.unwrap_or((Directory::EMPTY, 1));
    let next = Directory { slots, generation: directory.generation.wrapping_add(1), ..directory };
    commit_directory(eeprom, &next, page)
}

/// Writes `next` into the directory page other than `current_page`, and verifies it.
/// Writes `next` into the directory page that is not `current_page` and reads it back: the last
/// step of the commit protocol ([eeprom §3.2](../../../docs/eeprom.md#32-commit-protocol)). A
/// power loss during the write leaves the directory in `current_page` current.
///
/// # Errors
/// [`UploadError::VerifyFailed`] when the read-back differs, or the driver's error.
pub fn commit_directory<E: EepromWrite>(
    eeprom: &mut E,
    next: &Directory,
    current_page: usize,
) -> Result<Directory, UploadError<E::Error>> {
    let mut record = [0_u8; directory::RECORD_BYTES];
    next.emit(&mut record).map_err(|_| UploadError::VerifyFailed)?;
    let address = if current_page == 0 { layout::DIRECTORY[1] } else { layout::DIRECTORY[0] };
    eeprom.write_page(address, &record).map_err(UploadError::Io)?;
    verify(eeprom, address, &record)?;
    Ok(*next)
}

/// Reads `expected.len()` bytes at `address` in 16-byte pieces (a small MCU's stack) and
/// compares them.
fn verify<E: EepromRead>(
    eeprom: &mut E,
    address: u16,
    expected: &[u8],
) -> Result<(), UploadError<E::Error>> {
    let mut chunk = [0_u8; 16];
    let mut at = address;
    for piece in expected.chunks(chunk.len()) {
        let read_back = chunk.get_mut(..piece.len()).ok_or(UploadError::VerifyFailed)?;
        eeprom.read(at, read_back).map_err(UploadError::Io)?;
        if read_back != piece {
            return Err(UploadError::VerifyFailed);
        }
        at = at.wrapping_add(u16::try_from(piece.len()).unwrap_or(0));
    }
    Ok(())
}

/// Reads both start-up copies and returns the valid one with the newer generation, or `None`.
///
/// # Errors
/// The driver's error.
pub fn read_startup<E: EepromRead>(eeprom: &mut E) -> Result<Option<StartupVariables>, E::Error> {
    let mut first = [0_u8; startup::RECORD_BYTES];
    let mut second = [0_u8; startup::RECORD_BYTES];
    eeprom.read(layout::STARTUP[0], &mut first)?;
    eeprom.read(layout::STARTUP[1], &mut second)?;
    Ok(match (StartupVariables::parse(&first), StartupVariables::parse(&second)) {
        (Ok(a), Ok(b)) => Some(if Directory::is_newer(b.generation, a.generation) { b } else { a }),
        (Ok(a), Err(_)) => Some(a),
        (Err(_), Ok(b)) => Some(b),
        (Err(_), Err(_)) => None,
    })
}

/// Writes `variables` over the older (or invalid) start-up copy with the next generation, and
/// verifies it. Returns the record as written.
///
/// # Errors
/// [`UploadError::VerifyFailed`] for a field out of range or a bad read-back, or the driver's error.
pub fn write_startup<E: EepromWrite>(
    eeprom: &mut E,
    variables: &StartupVariables,
) -> Result<StartupVariables, UploadError<E::Error>> {
    let mut first = [0_u8; startup::RECORD_BYTES];
    let mut second = [0_u8; startup::RECORD_BYTES];
    eeprom.read(layout::STARTUP[0], &mut first).map_err(UploadError::Io)?;
    eeprom.read(layout::STARTUP[1], &mut second).map_err(UploadError::Io)?;
    let (target, generation) =
        match (StartupVariables::parse(&first), StartupVariables::parse(&second)) {
            (Ok(a), Ok(b)) if Directory::is_newer(b.generation, a.generation) => (0, b.generation),
            (Ok(a), _) => (1, a.generation),
            (Err(_), Ok(b)) => (0, b.generation),
            (Err(_), Err(_)) => (0, u16::MAX),
        };
    let next = StartupVariables { generation: generation.wrapping_add(1), ..*variables };
    let mut record = [0_u8; startup::RECORD_BYTES];
    next.emit(&mut record).map_err(|_| UploadError::VerifyFailed)?;
    let address = layout::STARTUP[target];
    eeprom.write_page(address, &record).map_err(UploadError::Io)?;
    verify(eeprom, address, &record)?;
    Ok(next)
}

/// Reads a little-endian `u16` from the first two bytes (0 for missing bytes).
pub(crate) fn read_u16(bytes: &[u8]) -> u16 {
    let low = bytes.first().copied().unwrap_or(0);
    let high = bytes.get(1).copied().unwrap_or(0);
    u16::from_le_bytes([low, high])
}

/// Writes a little-endian `u16` into the first two bytes (as many as there are).
pub(crate) fn write_u16(out: &mut [u8], value: u16) {
    let [low, high] = value.to_le_bytes();
    if let Some(slot) = out.get_mut(0) {
        *slot = low;
    }
    if let Some(slot) = out.get_mut(1) {
        *slot = high;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ram_eeprom_should_refuse_a_page_crossing() {
        let mut memory = [0_u8; 256];
        let mut eeprom = RamEeprom::new(&mut memory);
        assert_eq!(eeprom.write_page(60, &[1; 8]), Err(RamError::PageCrossing));
        assert_eq!(write(&mut eeprom, 60, &[1; 8]), Ok(()));
        assert_eq!(eeprom.page_writes(), 2);
        assert_eq!(&eeprom.as_bytes()[58..70], &[0, 0, 1, 1, 1, 1, 1, 1, 1, 1, 0, 0]);
        let mut out = [0_u8; 4];
        assert_eq!(eeprom.read(254, &mut out), Err(RamError::OutOfBounds));
    }

    #[test]
    fn startup_should_alternate_copies() {
        let mut memory = [0xFF_u8; 0x200];
        let mut eeprom = RamEeprom::new(&mut memory);
        assert_eq!(read_startup(&mut eeprom), Ok(None));
        let first = write_startup(&mut eeprom, &StartupVariables::default()).unwrap();
        assert_eq!(first.generation, 0);
        let changed = StartupVariables { i2c_address: 0x21, ..first };
        let second = write_startup(&mut eeprom, &changed).unwrap();
        assert_eq!(second.generation, 1);
        assert_eq!(read_startup(&mut eeprom), Ok(Some(second)));
        // A torn write of the newer copy falls back to the older one.
        eeprom.bytes[usize::from(layout::STARTUP[1]) + 7] ^= 1;
        assert_eq!(read_startup(&mut eeprom), Ok(Some(first)));
    }
}
