//! Writes the binary seeds of the fuzz corpus (`fuzz/corpus/<target>/seed-*`) with the crates'
//! own encoders, so that every seed is a valid input of today's formats:
//!
//! - `proto_decoder`: request and response frames as they travel on the UART (every message
//!   kind, from `emr_proto::testing`'s strategies with a fixed seed), alone and after garbage;
//! - `eeprom_image`: network images (`ImageHeader::emit`: scalar with and without compiled
//!   pieces, i8 and i16 weights, a seed bits network), a directory, start-up variables and a
//!   map header.
//!
//! Run from `fuzz/`: `cargo run -p emr-fuzz-seeds`. Re-running rewrites the same files.

use std::fs;
use std::path::{Path, PathBuf};

use emr_eeprom::image::{ImageHeader, NetKind};
use emr_eeprom::{Directory, MapHeader, StartupVariables};
use emr_mlp::{Activation, InputEncoding, Layer, Network, OutputEncoding, WeightWidth};
use emr_proto::frame::write_uart_frame;
use emr_proto::testing::{error_reply, motor, request, response};
use emr_proto::{MAX_FRAME_LEN, RequestFrame, ResponseFrame};
use proptest::strategy::{Strategy, ValueTree};
use proptest::test_runner::TestRunner;

fn uart(raw: &[u8]) -> Vec<u8> {
    let mut wire = Vec::new();
    write_uart_frame(raw, |b| wire.push(b));
    wire
}

fn write(dir: &Path, name: &str, bytes: &[u8]) {
    fs::write(dir.join(format!("seed-{name}")), bytes).expect("write a seed");
}

fn sample<S: Strategy>(runner: &mut TestRunner, strategy: &S) -> S::Value {
    strategy.new_tree(runner).expect("a value").current()
}

fn proto_seeds(dir: &Path) {
    let mut runner = TestRunner::deterministic();
    let mut all = Vec::new();
    let mut buffer = [0u8; MAX_FRAME_LEN];
    for i in 0..24_u8 {
        let owned = sample(&mut runner, &request());
        let frame = RequestFrame { seq: i + 1, request: owned.as_request() };
        let len = frame.emit(&mut buffer).expect("a request frame");
        let mut seed = vec![i.wrapping_mul(37)];
        seed.extend(uart(&buffer[..len]));
        write(dir, &format!("request-{i:02}"), &seed);
        all.extend(uart(&buffer[..len]));
    }
    for i in 0..24_u8 {
        let owned = sample(&mut runner, &response());
        let op = owned.opcode(sample(&mut runner, &motor()));
        let frame = ResponseFrame { seq: i + 1, op, outcome: Ok(owned.as_response()) };
        let len = frame.emit(&mut buffer).expect("a response frame");
        let mut seed = vec![i.wrapping_mul(53)];
        seed.extend(uart(&buffer[..len]));
        write(dir, &format!("response-{i:02}"), &seed);
    }
    for i in 0..4_u8 {
        let reply = sample(&mut runner, &error_reply());
        let frame = ResponseFrame { seq: 200 + i, op: b'a' + i, outcome: Err(reply) };
        let len = frame.emit(&mut buffer).expect("an error frame");
        let mut seed = vec![i];
        seed.extend(uart(&buffer[..len]));
        write(dir, &format!("error-{i}"), &seed);
    }
    // Several requests back to back, then garbage before and after.
    let mut stream = vec![0x21];
    stream.extend(&all);
    write(dir, "stream", &stream);
    let mut garbage = vec![0x7F, 0x05, 0x11, 0x00, 0xFF];
    garbage.extend((1..=120_u8).map(|b| b | 1));
    garbage.push(0x00);
    garbage.extend(&all[..all.len().min(64)]);
    garbage.extend([0x03, 0x01]);
    write(dir, "garbage", &garbage);
}

fn scalar_network(hidden: u8, width: WeightWidth, window: (u16, u16), shift: u8) -> Network {
    let layers = [
        Layer::new(1, hidden, Activation::Relu, width, 0, 0),
        Layer::new(hidden, 1, Activation::Identity, width, 0, 0),
    ];
    Network::try_new(
        InputEncoding::Scalar { shift },
        OutputEncoding::Scalar { unit_mm: 1 },
        window.0..=window.1,
        &layers,
    )
    .expect("a valid scalar network")
}

fn image(header: &ImageHeader, weights: &[u8]) -> Vec<u8> {
    let mut out = vec![0u8; header.buffer_len(weights)];
    let len = header.emit(weights, &mut out).expect("an image");
    out.truncate(len);
    out
}

fn eeprom_seeds(dir: &Path) {
    let with_flags = |flags: u8, bytes: &[u8]| {
        let mut seed = vec![flags];
        seed.extend_from_slice(bytes);
        seed
    };
    // 1 → 2 → 1, i8: out = relu(code − 100) + 2·relu(code − 300); it compiles into pieces.
    let network = scalar_network(2, WeightWidth::I8, (0, 1023), 0);
    let header = ImageHeader { sensor_model: 3, adc_kind: 0, net_kind: NetKind::Scalar, network };
    let weights = [0x9C, 0xFF, 1, 0xD4, 0xFE, 1, 0, 0, 1, 2];
    let compiled = image(&header, &weights);
    write(dir, "scalar-2", &with_flags(0, &compiled));
    write(dir, "scalar-2-repair", &with_flags(1, &compiled));

    // 1 → 6 → 1, i16, a falling curve over codes 80 … 530 shifted by 4, like a trained ranger.
    let network = scalar_network(6, WeightWidth::I16, (80, 530), 4);
    let header = ImageHeader { sensor_model: 4, adc_kind: 0, net_kind: NetKind::Scalar, network };
    let mut weights = Vec::new();
    for j in 0..6_i16 {
        weights.extend((-(j + 1) * 1500).to_le_bytes()); // bias
        weights.extend((j % 3 + 1).to_le_bytes()); // weight
    }
    weights.extend(4000_i16.to_le_bytes()); // output bias
    for j in 0..6_i16 {
        weights.extend((if j % 2 == 0 { -3 } else { 2 } as i16).to_le_bytes());
    }
    write(dir, "scalar-6-i16", &with_flags(0, &image(&header, &weights)));

    // A three-layer scalar net: valid, carries no pieces.
    let layers = [
        Layer::new(1, 3, Activation::Relu, WeightWidth::I8, 2, 1),
        Layer::new(3, 2, Activation::ClampedRelu { bits: 8 }, WeightWidth::I8, 0, 1),
        Layer::new(2, 1, Activation::HardTanh { bits: 10 }, WeightWidth::I16, 0, 0),
    ];
    let network = Network::try_new(
        InputEncoding::Scalar { shift: 2 },
        OutputEncoding::Scalar { unit_mm: 2 },
        10..=1000,
        &layers,
    );
    if let Ok(network) = network {
        let header =
            ImageHeader { sensor_model: 0, adc_kind: 1, net_kind: NetKind::Scalar, network };
        let weights: Vec<u8> = (0..network.weight_bytes()).map(|i| (i * 29 % 251) as u8).collect();
        write(dir, "scalar-3-layers", &with_flags(0, &image(&header, &weights)));
    }

    // The seed design: 10 code bits in, 4 step neurons, 3 distance bits out (cm).
    let layers = [
        Layer::new(10, 4, Activation::Step, WeightWidth::I8, 0, 0),
        Layer::new(4, 3, Activation::Step, WeightWidth::I8, 0, 0),
    ];
    let network = Network::try_new(
        InputEncoding::Bits { count: 10 },
        OutputEncoding::Bits { unit_mm: 10 },
        0..=1023,
        &layers,
    )
    .expect("a seed network");
    let header = ImageHeader { sensor_model: 1, adc_kind: 3, net_kind: NetKind::Seed, network };
    let weights: Vec<u8> = (0..network.weight_bytes()).map(|i| (i * 71 % 256) as u8).collect();
    write(dir, "bits-network", &with_flags(0, &image(&header, &weights)));

    // The records.
    let mut directory = Directory::EMPTY.with_commit(0, 0).with_commit(3, 1);
    directory.slots[0] = 0;
    directory.slots[5] = 3;
    let mut record = [0u8; emr_eeprom::directory::RECORD_BYTES];
    directory.emit(&mut record).expect("a directory");
    write(dir, "directory", &with_flags(2, &record));
    let mut record = [0u8; emr_eeprom::startup::RECORD_BYTES];
    StartupVariables::default().emit(&mut record).expect("start-up variables");
    write(dir, "startup", &with_flags(4, &record));
    let map = MapHeader {
        sequence: 7,
        width_cells: 40,
        height_cells: 30,
        cell_size_mm: 50,
        origin_x_cells: 20,
        origin_y_cells: 0,
        heading_cdeg: -4500,
        grid_crc: 0x1234,
    };
    let mut record = [0u8; emr_eeprom::map::HEADER_BYTES];
    map.emit(&mut record).expect("a map header");
    write(dir, "map", &with_flags(8, &record));
}

fn main() {
    let corpus = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../corpus");
    for (target, make) in
        [("proto_decoder", proto_seeds as fn(&Path)), ("eeprom_image", eeprom_seeds as fn(&Path))]
    {
        let dir = corpus.join(target);
        fs::create_dir_all(&dir).expect("the corpus directory");
        make(&dir);
        println!("wrote the seeds of {}", dir.display());
    }
}
