//! The parsers never panic on arbitrary bytes, refuse every corrupted CRC, and read back what
//! the emitters wrote.

// Reason: in the test helpers too, a failed unwrap is a failed test, with its location.
#![allow(clippy::unwrap_used)]

use emr_eeprom::image::{ImageError, ImageHeader, NetKind, NetworkImage};
use emr_eeprom::{Directory, MapHeader, RamEeprom, RecordError, StartupVariables, layout};
use emr_mlp::{Activation, InputEncoding, Layer, Network, OutputEncoding, WeightWidth};
use proptest::prelude::*;

fn scalar_image(hidden: u8, weights_seed: u8) -> (ImageHeader, Vec<u8>) {
    let layers = [
        Layer::new(1, hidden, Activation::Relu, WeightWidth::I8, 0, 0),
        Layer::new(hidden, 1, Activation::Identity, WeightWidth::I16, 3, 9),
    ];
    let network = Network::try_new(
        InputEncoding::Scalar { shift: 2 },
        OutputEncoding::Scalar { unit_mm: 1 },
        80..=520,
        &layers,
    )
    .unwrap();
    let weights: Vec<u8> = (0..network.weight_bytes())
        .map(|i| (i as u8).wrapping_mul(31).wrapping_add(weights_seed))
        .collect();
    (ImageHeader { sensor_model: 3, adc_kind: 0, net_kind: NetKind::Scalar, network }, weights)
}

fn emitted(hidden: u8, seed: u8) -> Vec<u8> {
    let (header, weights) = scalar_image(hidden, seed);
    let mut out = vec![0; header.buffer_len(&weights)];
    header.emit(&weights, &mut out).unwrap();
    out
}

proptest! {
    #[test]
    fn image_parser_must_never_panic(bytes in prop::collection::vec(any::<u8>(), 0..1200)) {
        let _ = NetworkImage::new_checked(&bytes[..]);
        let _ = Directory::parse(&bytes);
        let _ = StartupVariables::parse(&bytes);
        let _ = MapHeader::parse(&bytes);
    }

    #[test]
    fn image_parser_must_never_panic_on_a_valid_header_with_random_rest(
        hidden in 1_u8..=32, seed in any::<u8>(), position in 4_usize..200, value in any::<u8>()
    ) {
        // A mutated valid image with its CRC fixed up: the parser must still refuse or accept
        // cleanly (this reaches the topology checks past the CRC).
        let mut bytes = emitted(hidden, seed);
        let position = position % (bytes.len() - 2);
        bytes[position] = value;
        let end = bytes.len() - 2;
        let crc = emr_proto::crc::crc16(&bytes[..end]);
        bytes[end..].copy_from_slice(&crc.to_le_bytes());
        if let Ok(image) = NetworkImage::new_checked(&bytes[..]) {
            for code in [0_u16, 100, 500, 1023] {
                let _ = image.forward(code);
            }
        }
    }

    #[test]
    fn image_must_refuse_any_single_corruption(hidden in 1_u8..=32, seed in any::<u8>(), position in 10_usize..400, flip in 1_u8..=255) {
        let mut bytes = emitted(hidden, seed);
        let position = position % bytes.len();
        bytes[position] ^= flip;
        // Past the length field, every single-byte error is caught by the CRC.
        prop_assert!(NetworkImage::new_checked(&bytes[..]).is_err());
        if position >= 18 {
            prop_assert_eq!(NetworkImage::new_checked(&bytes[..]).unwrap_err(), ImageError::BadChecksum);
        }
    }

    #[test]
    fn image_must_round_trip(hidden in 1_u8..=32, seed in any::<u8>()) {
        let (header, weights) = scalar_image(hidden, seed);
        let bytes = emitted(hidden, seed);
        let image = NetworkImage::new_checked(&bytes[..]).unwrap();
        prop_assert_eq!(image.header(), &header);
        prop_assert_eq!(image.weight_bytes(), &weights[..]);
    }

    #[test]
    fn directory_must_round_trip_and_refuse_corruption(generation in any::<u16>(), slots in prop::array::uniform32(0_u8..9), active in any::<u8>(), present in any::<u8>(), position in 0_usize..48, flip in 1_u8..=255) {
        let slots = slots.map(|s| if s == 8 { 0xFF } else { s });
        let directory = Directory { generation, slots, active_copy: active, present };
        let mut bytes = [0_u8; 64];
        directory.emit(&mut bytes).unwrap();
        prop_assert_eq!(Directory::parse(&bytes), Ok(directory));
        bytes[position] ^= flip;
        prop_assert!(Directory::parse(&bytes).is_err());
    }

    #[test]
    fn upload_must_leave_a_valid_image_after_a_power_loss(cut in 0_usize..120) {
        // Upload one image, then a second one that is cut off after `cut` page writes: the
        // EEPROM must serve either the first or the second image, never a broken one.
        let first = emitted(6, 1);
        let second = emitted(12, 2);
        let mut memory = vec![0xFF_u8; usize::from(layout::CAPACITY_BYTES)];
        {
            let mut eeprom = RamEeprom::new(&mut memory);
            emr_eeprom::upload_image(&mut eeprom, 0, &first).unwrap();
            let mut slots = [0xFF_u8; 32];
            slots[0] = 0;
            emr_eeprom::assign_slots(&mut eeprom, slots).unwrap();
        }
        struct Dying<'a> { inner: RamEeprom<'a>, budget: usize }
        impl emr_eeprom::EepromRead for Dying<'_> {
            type Error = &'static str;
            fn read(&mut self, address: u16, buf: &mut [u8]) -> Result<(), &'static str> {
                self.inner.read(address, buf).map_err(|_| "read")
            }
        }
        impl emr_eeprom::EepromWrite for Dying<'_> {
            fn write_page(&mut self, address: u16, data: &[u8]) -> Result<(), &'static str> {
                if self.budget == 0 {
                    // Half of the page makes it before the power goes.
                    let half = data.len() / 2;
                    let _ = self.inner.write_page(address, &data[..half]);
                    return Err("power lost");
                }
                self.budget -= 1;
                self.inner.write_page(address, data).map_err(|_| "write")
            }
        }
        let mut dying = Dying { inner: RamEeprom::new(&mut memory), budget: cut };
        let finished = emr_eeprom::upload_image(&mut dying, 0, &second).is_ok();
        let mut buffer = [0_u8; 1024];
        let mut eeprom = RamEeprom::new(&mut memory);
        let loaded = emr_eeprom::load_image(&mut eeprom, 1, &mut buffer).unwrap();
        if finished {
            prop_assert_eq!(loaded.as_bytes(), &second[..]);
        } else {
            prop_assert!(loaded.as_bytes() == &first[..] || loaded.as_bytes() == &second[..]);
        }
    }
}

#[test]
fn startup_record_should_refuse_a_crc_mismatch() {
    let mut bytes = [0_u8; 64];
    StartupVariables::default().emit(&mut bytes).unwrap();
    bytes[62] ^= 1;
    assert_eq!(StartupVariables::parse(&bytes), Err(RecordError::BadChecksum));
}
