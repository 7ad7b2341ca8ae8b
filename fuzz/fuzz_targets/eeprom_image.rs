//! The EEPROM records of `emr-eeprom` and the networks of `emr-mlp` built from them.
//!
//! Input: byte 0 holds flags, the rest is the record's bytes. Random bytes almost never carry a
//! valid CRC, so the flags can repair it before parsing, which lets the fuzzer reach the checks
//! behind it:
//! - bit 0: the network image's CRC, at the place its length field names;
//! - bit 1: the CRC of a directory record (bytes 46 … 47);
//! - bit 2: the CRC of a start-up record (bytes 62 … 63);
//! - bit 3: the CRC of a map header (bytes 30 … 31).
//!
//! Checked, for every input: nothing panics (the crates build with overflow checks here, so an
//! unchecked overflow is a crash too), and
//! - an accepted network image re-emits to an image that parses to the same header and weights;
//!   its prefix parses (`ImageHeader::parse_prefix`) to the same header and layout, and, for a
//!   compiled shape, `CompiledImage::parse` agrees with it;
//! - every code outside the window is out of range, every code inside the window of a scalar
//!   network is in range (layered pass, image pieces, compiled pieces alike); the layered pass
//!   does not depend on what its scratch buffers held;
//! - where `PiecewiseLinear::try_compile` accepts the network, its pieces give exactly the
//!   layered pass's answer (checked on the window's ends, at and around every piece start, and
//!   on a grid of codes);
//! - the module's loader (`emr_module::convert::Converter`, the firmware's code) and the host's
//!   full check agree: an image both accept converts every code the same way, and the module
//!   accepts every image the host accepts whose pieces fit it;
//! - `decode_pieces` gives what `NetworkImage::compiled` gives;
//! - the directory, start-up and map records round-trip through `emit`.
#![no_main]

use emr_eeprom::image::{
    COMPILED_PREFIX_BYTES, CRC_BYTES, CompiledImage, HEADER_BYTES, MAX_PIECES, NetKind,
    PIECE_BYTES, decode_pieces, field,
};
use emr_eeprom::{Directory, ImageHeader, MapHeader, NetworkImage, RamEeprom, StartupVariables};
use emr_eeprom::{directory, layout, map, startup};
use emr_mlp::{InputEncoding, Network, Output, PiecewiseLinear, Scratch, SliceWeights};
use emr_module::convert::{Converter, MAX_PIECES as MODULE_PIECES};
use emr_proto::crc::crc16;
use libfuzzer_sys::fuzz_target;

fn read_u16(bytes: &[u8], at: usize) -> u16 {
    u16::from_le_bytes([bytes[at], bytes[at + 1]])
}

fn repair_crc(bytes: &mut [u8], len: usize) {
    if len >= CRC_BYTES && len <= bytes.len() {
        let crc = crc16(&bytes[..len - CRC_BYTES]);
        bytes[len - CRC_BYTES..len].copy_from_slice(&crc.to_le_bytes());
    }
}

/// The codes to compare two converters on: the window's ends and their neighbours, the codes
/// at and around every piece start, and an even grid of `grid` codes over the window.
fn probe_codes(network: &Network, starts: impl Iterator<Item = i32>, grid: u32) -> Vec<u16> {
    let window = network.window();
    let (low, high) = (u32::from(*window.start()), u32::from(*window.end()));
    let shift = match network.input() {
        InputEncoding::Scalar { shift } => u32::from(shift),
        InputEncoding::Bits { .. } => 0,
    };
    let mut codes = vec![0, u16::MAX];
    let mut add = |code: i64| {
        if let Ok(code) = u16::try_from(code) {
            codes.push(code);
        }
    };
    for end in [low, high] {
        for delta in -1..=1 {
            add(i64::from(end) + delta);
        }
    }
    for start in starts {
        // The first code whose input `code << shift` reaches the start, and its neighbours.
        let code = (i64::from(start) + (1_i64 << shift) - 1) >> shift;
        for delta in -1..=1 {
            add(code + delta);
        }
    }
    let span = high - low;
    if span <= grid {
        (low..=high).for_each(|c| add(i64::from(c)));
    } else {
        (0..=grid).for_each(|k| add(i64::from(low + span / grid * k)));
    }
    codes.sort_unstable();
    codes.dedup();
    codes
}

fn piece_starts<const N: usize>(pieces: &PiecewiseLinear<N>) -> Vec<i32> {
    (0..usize::from(pieces.pieces())).filter_map(|k| pieces.piece(k)).map(|p| p.0).collect()
}

/// Whether `output` is what a converter for `network` may answer for `code`.
fn check_range(network: &Network, code: u16, output: Output, what: &str) {
    let inside = network.window().contains(&code);
    if !inside {
        assert_eq!(output, Output::OutOfRange, "{what}: code {code} outside the window");
    } else if let InputEncoding::Scalar { .. } = network.input() {
        assert!(output.distance_mm().is_some(), "{what}: code {code} inside the window");
    }
}

fn check_network_image(bytes: &[u8]) {
    let parsed = NetworkImage::new_checked(bytes);
    let prefix = ImageHeader::parse_prefix(bytes);
    let compiled_prefix = CompiledImage::parse(bytes);
    let Ok(image) = parsed else {
        if let Ok(compiled) = compiled_prefix {
            // A prefix the module accepts: its layout is consistent in itself.
            let layout = compiled.layout;
            assert!(layout.weights_start == COMPILED_PREFIX_BYTES);
            assert!(layout.pieces_start >= layout.weights_start);
            let end = layout.pieces_start + usize::from(layout.pieces) * PIECE_BYTES;
            assert_eq!(end + CRC_BYTES, layout.len, "CompiledImage layout");
        }
        return;
    };
    let header = *image.header();
    let network = *image.network();
    let layout = *image.layout();
    assert!(image.len() <= bytes.len() && image.len() >= HEADER_BYTES + CRC_BYTES);
    assert_eq!(image.as_bytes(), &bytes[..image.len()]);
    assert_eq!(image.crc(), crc16(&bytes[..image.len() - CRC_BYTES]));
    assert_eq!(image.weight_bytes().len(), usize::from(network.weight_bytes()));
    assert_eq!(prefix, Ok((header, layout)), "parse_prefix disagrees with new_checked");

    // The module's prefix parser agrees with the full check on the compiled shape.
    let layers = network.layers();
    let compiled_shape = header.net_kind == NetKind::Scalar
        && layers.len() == 2
        && layout.pieces > 0
        && layers[0].activation() == emr_mlp::Activation::Relu
        && layers[0].output_shift() == 0;
    match compiled_prefix {
        Ok(compiled) => {
            assert!(compiled_shape, "CompiledImage accepts a shape the module cannot use");
            assert_eq!(compiled.layout, layout);
            assert_eq!((compiled.code_min, compiled.code_max), network.window().into_inner());
            assert_eq!(compiled.output, layers[1]);
            assert_eq!(
                (compiled.sensor_model, compiled.adc_kind),
                (header.sensor_model, header.adc_kind)
            );
        }
        Err(error) => assert!(!compiled_shape, "CompiledImage refuses a compiled image: {error:?}"),
    }

    // Re-emitting the header and weights gives an image with the same network.
    let weights = image.weight_bytes();
    let mut out = vec![0_u8; usize::from(layout::IMAGE_MAX_BYTES)];
    match header.emit(weights, &mut out) {
        Ok(len) => {
            assert_eq!(len, header.buffer_len(weights));
            let again = NetworkImage::new_checked(&out[..len]).expect("an emitted image parses");
            assert_eq!(again.header(), &header);
            assert_eq!(again.weight_bytes(), weights);
            if layout.pieces == 0 && header.compiled(weights).is_none() {
                assert_eq!(&out[..len], image.as_bytes(), "an image without pieces re-emits");
            }
        }
        Err(emr_eeprom::image::EmitError::TooLarge) => {
            assert!(header.buffer_len(weights) > usize::from(layout::IMAGE_MAX_BYTES));
        }
        Err(error) => panic!("a parsed image does not re-emit: {error:?}"),
    }

    // The pieces the image carries.
    let carried = image.compiled::<MAX_PIECES>();
    let piece_bytes =
        &bytes[layout.pieces_start..layout.pieces_start + usize::from(layout.pieces) * PIECE_BYTES];
    assert_eq!(decode_pieces::<MAX_PIECES>(&network, piece_bytes), carried);
    let carried_small = image.compiled::<MODULE_PIECES>();
    if usize::from(layout.pieces) <= MODULE_PIECES {
        assert_eq!(carried_small.is_some(), carried.is_some());
    } else {
        assert!(carried_small.is_none());
    }

    // The compiler's pieces against the layered pass.
    let source = SliceWeights::new(weights);
    let compiled = PiecewiseLinear::<MAX_PIECES>::try_compile(&network, &source);
    let mut starts: Vec<i32> = Vec::new();
    if let Some(pieces) = &carried {
        starts.extend(piece_starts(pieces));
    }
    if let Some(pieces) = &compiled {
        starts.extend(piece_starts(pieces));
        assert!(usize::from(pieces.pieces()) <= usize::from(layers[0].outputs()) + 1);
    }
    // The layered pass costs up to ~4,000 multiplications a code: fewer codes for big nets.
    let grid = if network.weight_bytes() <= 200 { 512 } else { 32 };
    let codes = probe_codes(&network, starts.into_iter(), grid);
    let mut scratch = Scratch::new();
    for &code in &codes {
        let layered = network.forward(&source, code);
        check_range(&network, code, layered, "layered pass");
        assert_eq!(image.forward(code), layered);
        // A scratch that holds the previous code's values gives the same answer.
        assert_eq!(network.forward_with(&source, code, &mut scratch), layered, "scratch reuse");
        if let Some(pieces) = &compiled {
            assert_eq!(pieces.forward(code), layered, "compiled pieces differ at code {code}");
        }
        if let Some(pieces) = &carried {
            check_range(&network, code, pieces.forward(code), "image pieces");
        }
    }

    check_module_loader(&image, carried_small.as_ref(), &codes);
}

/// The firmware's loader on the same bytes, from bank 0, copy A of an erased EEPROM.
fn check_module_loader(
    image: &NetworkImage<&[u8]>,
    host_pieces: Option<&PiecewiseLinear<MODULE_PIECES>>,
    codes: &[u16],
) {
    if image.len() > usize::from(layout::IMAGE_MAX_BYTES) {
        return;
    }
    let address = usize::from(layout::image_address(0, 0).expect("bank 0, copy A"));
    let mut memory = vec![0xFF_u8; usize::from(layout::CAPACITY_BYTES)];
    memory[address..address + image.len()].copy_from_slice(image.as_bytes());
    let mut eeprom = RamEeprom::new(&mut memory);
    let mut converter = Converter::NONE;
    let loaded = converter.load(&mut eeprom, 0, 0);
    match host_pieces {
        Some(pieces) => {
            assert_eq!(loaded, Ok(()), "the module refuses an image the host accepts");
            assert_eq!(
                (converter.model, converter.adc_kind),
                (image.header().sensor_model, image.header().adc_kind)
            );
            for &code in codes {
                assert_eq!(converter.convert(code), pieces.forward(code), "module, code {code}");
            }
        }
        None => assert!(loaded.is_err(), "the module uses an image the host cannot convert"),
    }
}

/// The module's loader on an image the host's full check may refuse: it must not panic, and
/// what it accepts converts inside its window only.
fn check_module_alone(bytes: &[u8]) {
    let Ok(compiled) = CompiledImage::parse(bytes) else { return };
    let len = compiled.layout.len;
    if len > bytes.len() || len > usize::from(layout::IMAGE_MAX_BYTES) {
        return;
    }
    let address = usize::from(layout::image_address(1, 1).expect("bank 1, copy B"));
    let mut memory = vec![0xFF_u8; usize::from(layout::CAPACITY_BYTES)];
    memory[address..address + len].copy_from_slice(&bytes[..len]);
    let mut eeprom = RamEeprom::new(&mut memory);
    let mut converter = Converter::NONE;
    if converter.load(&mut eeprom, 1, 1).is_ok() {
        for code in [0, compiled.code_min, compiled.code_max, u16::MAX] {
            let output = converter.convert(code);
            if !(compiled.code_min..=compiled.code_max).contains(&code) {
                assert_eq!(output, Output::OutOfRange, "module converts code {code} outside");
            } else {
                assert!(output.distance_mm().is_some(), "module: code {code} inside the window");
            }
        }
    }
}

fn check_records(bytes: &[u8]) {
    if let Ok(record) = Directory::parse(bytes) {
        let mut out = [0_u8; directory::RECORD_BYTES];
        record.emit(&mut out).expect("directory emit");
        assert_eq!(Directory::parse(&out), Ok(record));
        for input in 0..=33 {
            if let Some(bank) = record.bank_of(input) {
                assert!(bank < layout::BANK_COUNT, "bank {bank} of input {input}");
            }
        }
        for bank in 0..=8 {
            let copy = record.inactive_copy(bank);
            assert!(copy <= 1);
            if let Some(committed) = record.committed_copy(bank) {
                assert!(committed <= 1 && layout::image_address(bank, committed).is_some());
                let next = record.with_commit(bank, copy);
                assert_eq!(next.committed_copy(bank), Some(copy));
                assert!(Directory::is_newer(next.generation, record.generation));
            }
        }
    }
    if let Ok(record) = StartupVariables::parse(bytes) {
        let mut out = [0_u8; startup::RECORD_BYTES];
        record.emit(&mut out).expect("a parsed start-up record emits");
        assert_eq!(StartupVariables::parse(&out), Ok(record));
    }
    if let Ok(record) = MapHeader::parse(bytes) {
        let mut out = [0_u8; map::HEADER_BYTES];
        record.emit(&mut out).expect("a parsed map header emits");
        assert_eq!(MapHeader::parse(&out), Ok(record));
        assert!(record.grid_bytes().is_some_and(|b| b <= layout::MAP_GRID_MAX_BYTES));
    }
}

fuzz_target!(|data: &[u8]| {
    let Some((&flags, rest)) = data.split_first() else { return };
    let mut bytes = rest.to_vec();
    if flags & 1 != 0 && bytes.len() >= HEADER_BYTES {
        let len = usize::from(read_u16(&bytes, field::LENGTH.start));
        repair_crc(&mut bytes, len);
    }
    if flags & 2 != 0 {
        repair_crc(&mut bytes, directory::RECORD_BYTES);
    }
    if flags & 4 != 0 {
        repair_crc(&mut bytes, startup::RECORD_BYTES);
    }
    if flags & 8 != 0 {
        repair_crc(&mut bytes, map::HEADER_BYTES);
    }
    check_network_image(&bytes);
    check_module_alone(&bytes);
    check_records(&bytes);
});
