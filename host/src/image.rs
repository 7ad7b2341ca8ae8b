//! Network images and whole EEPROM contents, built on the host
//! ([eeprom §2–§4](../../../docs/eeprom.md#2-memory-map)).
//!
//! [`crate::trainer::TrainedNetwork::image`] gives the bytes of one A/B copy (what
//! `emr train --out` writes). [`build_eeprom`] lays out a complete 32 KiB 24C256 with the same
//! commit protocol the module uses ([`emr_eeprom::upload_image`]), so that the simulator and
//! `emr upload` start from an image the firmware accepts.

use emr_eeprom::{NetworkImage, RamEeprom, StartupVariables, UploadError, layout};

/// One network and the sensor inputs (1 ..= 32) that use it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct BankAssignment {
    /// The network image (one A/B copy's bytes).
    pub image: Vec<u8>,
    /// The sensor inputs that use it.
    pub inputs: Vec<u8>,
}

/// Why an EEPROM could not be built.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum BuildError {
    /// More networks than banks.
    #[error("{0} networks, but the EEPROM has {banks} banks", banks = layout::BANK_COUNT)]
    TooManyBanks(usize),
    /// A sensor input outside 1 ..= 32, or used twice.
    #[error("sensor input {0} is not in 1..=32 or is assigned twice")]
    BadInput(u8),
    /// A network image was refused.
    #[error("network {index}: {message}")]
    Image {
        /// The position of the network.
        index: usize,
        /// Why.
        message: String,
    },
}

fn upload_error(index: usize, error: &UploadError<emr_eeprom::RamError>) -> BuildError {
    BuildError::Image { index, message: error.to_string() }
}

/// A complete, freshly formatted 24C256: the networks in banks 0, 1, … (copy A), the slots of
/// their inputs, and the start-up variables (the defaults if `None`). Unused bytes read 0xFF, as
/// on an erased chip.
///
/// # Errors
/// [`BuildError`] for too many networks, a bad input, or an invalid image.
pub fn build_eeprom(
    banks: &[BankAssignment],
    startup: Option<&StartupVariables>,
) -> Result<Vec<u8>, BuildError> {
    if banks.len() > usize::from(layout::BANK_COUNT) {
        return Err(BuildError::TooManyBanks(banks.len()));
    }
    let mut memory = vec![0xFF_u8; usize::from(layout::CAPACITY_BYTES)];
    let mut eeprom = RamEeprom::new(&mut memory);
    let mut slots = [emr_eeprom::directory::NO_BANK; layout::SENSOR_INPUTS as usize];
    for (index, bank) in banks.iter().enumerate() {
        NetworkImage::new_checked(&bank.image[..])
            .map_err(|e| BuildError::Image { index, message: e.to_string() })?;
        let bank_id = u8::try_from(index).map_err(|_| BuildError::TooManyBanks(banks.len()))?;
        emr_eeprom::upload_image(&mut eeprom, bank_id, &bank.image)
            .map_err(|e| upload_error(index, &e))?;
        for &input in &bank.inputs {
            let slot = usize::from(input)
                .checked_sub(1)
                .filter(|&s| s < slots.len())
                .ok_or(BuildError::BadInput(input))?;
            if slots[slot] != emr_eeprom::directory::NO_BANK {
                return Err(BuildError::BadInput(input));
            }
            slots[slot] = bank_id;
        }
    }
    emr_eeprom::assign_slots(&mut eeprom, slots).map_err(|e| upload_error(0, &e))?;
    let startup = startup.copied().unwrap_or_default();
    emr_eeprom::write_startup(&mut eeprom, &startup).map_err(|e| upload_error(0, &e))?;
    Ok(memory)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::adc::AdcKind;
    use crate::sensor::SensorModel;
    use crate::trainer::{self, TrainOptions};
    use crate::training::TrainingSet;

    #[test]
    fn build_eeprom_should_serve_each_input_its_network() {
        let set = TrainingSet::new(&SensorModel::Gp2y0a41sk0f, AdcKind::Avr10Bit5V);
        let options = TrainOptions { max_epochs: 200, ..TrainOptions::default() };
        let outcome = trainer::train(
            emr_eeprom::NetKind::Scalar,
            &set,
            SensorModel::Gp2y0a41sk0f.id(),
            &options,
        )
        .unwrap();
        let image = outcome.network.image().unwrap();
        let memory =
            build_eeprom(&[BankAssignment { image: image.clone(), inputs: vec![1, 5] }], None)
                .unwrap();
        assert_eq!(memory.len(), 32_768);
        let mut copy = memory.clone();
        let mut eeprom = RamEeprom::new(&mut copy);
        let mut buffer = [0_u8; layout::IMAGE_MAX_BYTES as usize];
        let loaded = emr_eeprom::load_image(&mut eeprom, 5, &mut buffer).unwrap();
        assert_eq!(loaded.as_bytes(), &image[..]);
        for code in [0_u16, 200, 400, 1023] {
            assert_eq!(loaded.forward(code), outcome.network.forward(code));
        }
        assert!(emr_eeprom::load_image(&mut eeprom, 2, &mut buffer).is_err());
        assert!(emr_eeprom::read_startup(&mut eeprom).unwrap().is_some());
        assert_eq!(
            build_eeprom(&[BankAssignment { image, inputs: vec![33] }], None),
            Err(BuildError::BadInput(33))
        );
    }
}
