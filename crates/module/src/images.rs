//! The network images in the EEPROM (seed §6.6.2: "load the conversion network from the
//! EEPROM"), their slot states, the converter in use, and the requests that read and write the
//! EEPROM (`x`, `u`, `w`, `l`; protocol §3.12).

use emr_eeprom::{Directory, EepromRead};
use emr_proto::request::{COMMIT_CHANGE_MODEL, SENSOR_COUNT};
use emr_proto::{ErrorCode, ErrorReply, FaultSource, SensorId, SlotState, SlotStates, StatusFlags};

use crate::board::Board;
use crate::board::reached;
use crate::convert::{Converter, ImageFault, adc_kind_of};
use crate::eeprom::{Eeprom, EepromError};
use crate::module::{Answer, State};

/// Network banks in the EEPROM.
const BANKS: usize = emr_eeprom::layout::BANK_COUNT as usize;

/// What the module knows of one bank's committed image.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Bank {
    /// Its check: a valid copy, or why not.
    pub state: SlotState,
    /// The ADC kind it was trained for (`emr_eeprom::adc_kind`).
    pub adc_kind: u8,
    /// Its sensor model (`emr_eeprom::sensor_model`).
    pub model: u8,
}

impl Bank {
    /// No image.
    pub const EMPTY: Self = Self { state: SlotState::Empty, adc_kind: 0, model: 0 };
}

/// The images: the directory, each bank's check, each input's slot state, the converter
/// loaded last (the head sensor's, in practice).
#[derive(Debug, Clone)]
pub struct Images {
    /// The current directory and its page, if one is valid.
    pub directory: Option<(Directory, usize)>,
    /// Per bank.
    pub banks: [Bank; BANKS],
    /// Per input.
    pub slots: SlotStates,
    /// The converter used last.
    pub cached: Converter,
}

impl Images {
    /// Nothing loaded (every byte zero).
    pub const NONE: Self = Self {
        directory: None,
        banks: [Bank::EMPTY; BANKS],
        slots: SlotStates::EMPTY,
        cached: Converter::NONE,
    };

    /// The bank of input `input` in the current directory.
    fn bank_of(&self, input: u8) -> Option<u8> {
        self.directory.as_ref().and_then(|(directory, _)| directory.bank_of(input))
    }

    /// The sensor model of the image input `input` uses (0, custom, without one).
    #[inline(never)]
    pub fn model_of(&self, input: u8) -> u8 {
        self.bank_of(input)
            .and_then(|bank| self.banks.get(usize::from(bank)))
            .map_or(0, |b| b.model)
    }

    /// The slot state of the input at zero-based `index`.
    pub fn slot_state(&self, index: usize) -> SlotState {
        self.slots.get(index)
    }
}

/// `HardwareFault` naming the EEPROM's side of `error`: the bus, or the chip.
pub(crate) fn eeprom_fault(error: &EepromError) -> ErrorReply {
    let source = match error {
        EepromError::Bus => FaultSource::I2cBus,
        _ => FaultSource::Eeprom,
    };
    ErrorReply::new(ErrorCode::HardwareFault, source as u8)
}

/// How long `u` keeps EEPROM writes unlocked after the last write (protocol §3.12).
pub const UNLOCK_MS: u32 = 10_000;

impl State {
    /// Reads the directory, checks every committed image, and sets the slot states.
    #[inline(never)]
    pub(crate) fn load_images<B: Board>(&mut self, board: &mut B) {
        let images = &mut self.images;
        *images = Images::NONE;
        images.directory = match emr_eeprom::read_directory(&mut Eeprom::new(board.bus())) {
            Ok(found) => found,
            Err(_) => {
                // Unreadable: every input that might have had an image says so.
                for index in 0..usize::from(SENSOR_COUNT) {
                    images.slots.set(index, SlotState::Unreadable);
                }
                return;
            }
        };
        let Some((directory, _)) = &images.directory else { return };
        for (bank, entry) in (0u8..).zip(images.banks.iter_mut()) {
            let Some(copy) = directory.committed_copy(bank) else { continue };
            board.feed_watchdog();
            *entry = match Converter::check(&mut Eeprom::new(board.bus()), bank, copy) {
                Ok((_, header)) => Bank {
                    state: if copy == 0 { SlotState::ValidA } else { SlotState::ValidB },
                    adc_kind: header.adc_kind,
                    model: header.sensor_model,
                },
                Err(fault) => Bank { state: fault.slot_state(), ..Bank::EMPTY },
            };
        }
        for input in 1..SENSOR_COUNT + 1 {
            let Some(bank) = directory.bank_of(input) else { continue };
            let Some(entry) = images.banks.get(usize::from(bank)) else { continue };
            let slot = match entry.state {
                valid if valid.is_valid() && entry.adc_kind != adc_kind_of(input) => {
                    SlotState::WrongModel
                }
                other => other,
            };
            images.slots.set(usize::from(input - 1), slot);
        }
    }

    /// The converter of `sensor`, from the cache or loaded now (and cached); `None` without a
    /// valid image.
    ///
    /// # Errors
    /// [`ImageFault`] when the image cannot be read back.
    #[inline(never)]
    pub(crate) fn converter<B: Board>(
        &mut self,
        board: &mut B,
        sensor: SensorId,
    ) -> Result<Option<&Converter>, ImageFault> {
        let images = &mut self.images;
        if !images.slot_state(sensor.index()).is_valid() {
            return Ok(None);
        }
        let Some((directory, _)) = &images.directory else { return Ok(None) };
        let Some(bank) = directory.bank_of(sensor.number()) else { return Ok(None) };
        let Some(copy) = directory.committed_copy(bank) else { return Ok(None) };
        if !images.cached.holds(bank, copy) {
            images.cached.load(&mut Eeprom::new(board.bus()), bank, copy)?;
        }
        Ok(Some(&images.cached))
    }

    /// Ends the write window once it has expired.
    #[inline(never)]
    pub(crate) fn expire_unlock(&mut self, now_ms: u32) {
        if let Some(until) = self.unlocked_until_ms {
            if reached(now_ms, until) {
                self.lock();
            }
        }
    }

    pub(crate) fn lock(&mut self) {
        self.unlocked_until_ms = None;
        self.flags = self.flags.with(StatusFlags::EEPROM_UNLOCKED, false);
    }

    /// `x`: EEPROM bytes from `address` into `data`.
    pub(crate) fn eeprom_read<B: Board>(
        &mut self,
        board: &mut B,
        address: u16,
        data: &mut [u8],
    ) -> Result<(), ErrorReply> {
        if u32::from(address) + data.len() as u32 > crate::eeprom::SIZE_BYTES {
            return Err(ErrorReply::bad_argument(0));
        }
        Eeprom::new(board.bus()).read(address, data).map_err(|e| eeprom_fault(&e))
    }

    /// `w`: EEPROM bytes within one page, read back; needs `u` first.
    pub(crate) fn eeprom_write<B: Board>(
        &mut self,
        board: &mut B,
        address: u16,
        data: &[u8],
    ) -> Answer {
        if self.unlocked_until_ms.is_none() {
            return Err(ErrorReply::new(ErrorCode::Locked, 0));
        }
        let offset = address % crate::eeprom::PAGE_BYTES;
        if usize::from(offset) + data.len() > usize::from(crate::eeprom::PAGE_BYTES)
            || u32::from(address) + data.len() as u32 > crate::eeprom::SIZE_BYTES
        {
            return Err(ErrorReply::bad_argument(0));
        }
        let result = Eeprom::new(board.bus()).write_verified(address, data);
        self.flags = self.flags.with(
            StatusFlags::EEPROM_WRITE_PROTECTED,
            matches!(result, Err(EepromError::WriteProtected)),
        );
        result.map_err(|e| eeprom_fault(&e))?;
        self.unlocked_until_ms = Some(board.now_ms().wrapping_add(UNLOCK_MS));
        Ok(0)
    }

    /// `l`: commits the image uploaded into `bank`'s inactive copy for `inputs` (bit n − 1 is
    /// input n). The caller then locks the EEPROM and loads the images again, once this frame
    /// (about 100 bytes on the AVR: the image's header, two directories) is gone: loading and
    /// checking the images on top of it was the deepest path of all (docs/reliability.md).
    #[inline(never)]
    pub(crate) fn commit_image<B: Board>(
        &mut self,
        board: &mut B,
        bank: u8,
        model: u8,
        inputs: u32,
        flags: u8,
    ) -> Result<(), ErrorReply> {
        let bad_image = |detail| ErrorReply::new(ErrorCode::BadImage, detail);
        if self.unlocked_until_ms.is_none() {
            return Err(ErrorReply::new(ErrorCode::Locked, 0));
        }
        // Without a directory yet, the commit starts from an empty one on the first page.
        let (copy, page) = match &self.images.directory {
            Some((directory, page)) => (directory.inactive_copy(bank), *page),
            None => (0, 1),
        };
        let (_, header) = Converter::check(&mut Eeprom::new(board.bus()), bank, copy).map_err(
            |fault| match fault {
                ImageFault::Unreadable => {
                    ErrorReply::new(ErrorCode::HardwareFault, FaultSource::Eeprom as u8)
                }
                ImageFault::Invalid => bad_image(1),
                ImageFault::Unsupported => bad_image(3),
            },
        )?;
        if header.sensor_model != model {
            return Err(bad_image(2));
        }
        let mut next = match &self.images.directory {
            Some((directory, _)) => directory.with_commit(bank, copy),
            // Filled at run time: a constant of the empty directory would sit in SRAM.
            None => {
                let slots = [emr_eeprom::directory::NO_BANK; SENSOR_COUNT as usize];
                Directory { generation: 0, slots, active_copy: 0, present: 0 }
                    .with_commit(bank, copy)
            }
        };
        // Bit n − 1 is input n: shifted out one at a time (a shift by n is a loop on the AVR).
        let mut remaining = inputs;
        for (input, slot) in (1..SENSOR_COUNT + 1).zip(next.slots.iter_mut()) {
            let wanted = remaining & 1 != 0;
            remaining >>= 1;
            if !wanted {
                continue;
            }
            if adc_kind_of(input) != header.adc_kind {
                return Err(bad_image(5));
            }
            // A valid slot has a bank (and so a model).
            let valid = self.images.slot_state(usize::from(input - 1)).is_valid();
            if valid && self.images.model_of(input) != model && flags & COMMIT_CHANGE_MODEL == 0 {
                return Err(bad_image(2));
            }
            *slot = bank;
        }
        match emr_eeprom::commit_directory(&mut Eeprom::new(board.bus()), &next, page) {
            Ok(_) => Ok(()),
            Err(_) => Err(ErrorReply::new(ErrorCode::HardwareFault, FaultSource::Eeprom as u8)),
        }
    }
}
