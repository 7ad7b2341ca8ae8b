//! Golden vectors: readings and the packed grid they must give, in `tests/vectors/*.bin`.
//!
//! The files are committed; this test checks that the current code reproduces every one byte
//! for byte, in memory and streamed in 48-byte chunks. The firmware's simulator tests run the
//! same files through the AVR build. The format is in `tests/vectors/README.md`.
//!
//! Regenerate (only together with a deliberate change of the rasterisation, and a version
//! bump of the grid format):
//! `EMR_REGENERATE_VECTORS=1 cargo test -p emr-localmap --test vectors`.
#![allow(clippy::unwrap_used, clippy::panic, clippy::expect_used)] // Reason: test code.
#![allow(clippy::cast_possible_truncation, clippy::cast_sign_loss)] // Reason: f64 scene model.

use emr_localmap::{GridKind, OccupancyGrid, Rasteriser, Sample, TernaryGrid};
use std::path::{Path, PathBuf};

/// `"EMLV"`: emr local-map vector.
const MAGIC: [u8; 4] = *b"EMLV";
/// The format version of the files.
const FORMAT_VERSION: u8 = 1;
/// Bytes before the samples.
const HEADER_LEN: usize = 16;

/// One golden vector.
#[derive(Debug, PartialEq, Eq)]
struct Vector {
    kind: GridKind,
    max_range_mm: u16,
    cell_mm: u16,
    width_cells: u16,
    samples: Vec<Sample>,
    grid: Vec<u8>,
}

impl Vector {
    fn encode(&self) -> Vec<u8> {
        let mut bytes = Vec::new();
        bytes.extend_from_slice(&MAGIC);
        bytes.push(FORMAT_VERSION);
        bytes.push(self.kind.to_byte());
        bytes.extend_from_slice(&self.max_range_mm.to_le_bytes());
        bytes.extend_from_slice(&self.cell_mm.to_le_bytes());
        bytes.extend_from_slice(&self.width_cells.to_le_bytes());
        bytes.extend_from_slice(&u16::try_from(self.samples.len()).unwrap().to_le_bytes());
        bytes.extend_from_slice(&u16::try_from(self.grid.len()).unwrap().to_le_bytes());
        for sample in &self.samples {
            bytes.extend_from_slice(&sample.angle_cdeg.to_le_bytes());
            bytes.extend_from_slice(&sample.range_mm.to_le_bytes());
        }
        bytes.extend_from_slice(&self.grid);
        bytes
    }

    fn decode(bytes: &[u8]) -> Self {
        let u16_at = |offset: usize| u16::from_le_bytes([bytes[offset], bytes[offset + 1]]);
        assert_eq!(bytes[..4], MAGIC, "magic");
        assert_eq!(bytes[4], FORMAT_VERSION, "format version");
        let kind = GridKind::from_byte(bytes[5]).expect("grid kind");
        let sample_count = usize::from(u16_at(12));
        let grid_len = usize::from(u16_at(14));
        assert_eq!(bytes.len(), HEADER_LEN + 4 * sample_count + grid_len, "file length");
        let samples = (0..sample_count)
            .map(|index| {
                let offset = HEADER_LEN + 4 * index;
                Sample::new(
                    i16::from_le_bytes([bytes[offset], bytes[offset + 1]]),
                    u16_at(offset + 2),
                )
            })
            .collect();
        let grid = bytes[HEADER_LEN + 4 * sample_count..].to_vec();
        Self {
            kind,
            max_range_mm: u16_at(6),
            cell_mm: u16_at(8),
            width_cells: u16_at(10),
            samples,
            grid,
        }
    }
}

/// The packed grid of `samples`, inserted in order into an empty grid.
fn rasterise(kind: GridKind, max_range_mm: u16, cell_mm: u16, samples: &[Sample]) -> Vec<u8> {
    let rasteriser = Rasteriser::try_new(max_range_mm, cell_mm).unwrap();
    let buffer = vec![0u8; usize::from(rasteriser.byte_len(kind))];
    match kind {
        GridKind::Occupancy => {
            let mut grid = OccupancyGrid::try_new(rasteriser, buffer).unwrap();
            for sample in samples {
                grid.insert(sample.angle_cdeg, sample.range_mm);
            }
            grid.into_buffer()
        }
        GridKind::Ternary => {
            let mut grid = TernaryGrid::try_new(rasteriser, buffer).unwrap();
            for sample in samples {
                grid.insert(sample.angle_cdeg, sample.range_mm);
            }
            grid.into_buffer()
        }
    }
}

/// The same grid from the streaming mode, in chunks of 48 bytes (protocol §3.8).
fn stream(kind: GridKind, max_range_mm: u16, cell_mm: u16, samples: &[Sample]) -> Vec<u8> {
    let rasteriser = Rasteriser::try_new(max_range_mm, cell_mm).unwrap();
    let mut bytes = Vec::new();
    let mut chunk = [0u8; 48];
    loop {
        let offset = u16::try_from(bytes.len()).unwrap();
        let len = rasteriser.stream(kind, samples.iter().copied(), offset, &mut chunk);
        if len == 0 {
            return bytes;
        }
        bytes.extend_from_slice(&chunk[..len]);
    }
}

/// SplitMix64, seeded: the pseudo-random parts of the scenes.
struct SplitMix(u64);

impl SplitMix {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    }

    fn below(&mut self, bound: u64) -> u64 {
        self.next() % bound
    }
}

/// The range to the walls of a rectangular room around the head (`x` right, `y` forward,
/// millimetres) along head angle α (clockwise from +y); 0 beyond `horizon_mm`.
fn room_range_mm(
    angle_cdeg: i16,
    left: f64,
    right: f64,
    back: f64,
    front: f64,
    horizon_mm: f64,
) -> u16 {
    let radians = (f64::from(angle_cdeg) / 100.0).to_radians();
    let (dx, dy) = (radians.sin(), radians.cos());
    let mut distance = f64::INFINITY;
    if dx > 1e-9 {
        distance = distance.min(right / dx);
    }
    if dx < -1e-9 {
        distance = distance.min(-left / dx);
    }
    if dy > 1e-9 {
        distance = distance.min(front / dy);
    }
    if dy < -1e-9 {
        distance = distance.min(-back / dy);
    }
    if distance > horizon_mm { 0 } else { distance.round() as u16 }
}

/// A 180° scan (−90° … +90°, 101 readings of 1.8°) in a 1.2 m × 0.9 m room, sensor 0.3 m
/// from the back wall; a Sharp sensor that sees 1500 mm at most, mapped up to 800 mm (so some
/// readings are beyond the map), and three readings without a return.
fn room_scan() -> Vec<Sample> {
    (-50i16..=50)
        .map(|step| {
            let angle = step * 180;
            let range = if [-37, 5, 44].contains(&step) {
                Sample::NO_RETURN_MM
            } else {
                room_range_mm(angle, 520.0, 680.0, 300.0, 600.0, 1500.0)
            };
            Sample::new(angle, range)
        })
        .collect()
}

/// A full turn in 1° steps (−180° … +179°) at pseudo-random ranges, a fifth without a return
/// and a tenth beyond the map.
fn turn_scan(max_range_mm: u16, seed: u64) -> Vec<Sample> {
    let mut random = SplitMix(seed);
    (-180i16..180)
        .map(|degree| {
            let range = match random.below(10) {
                0 | 1 => 0,
                2 => max_range_mm + 1 + random.below(2000) as u16,
                _ => 1 + random.below(u64::from(max_range_mm)) as u16,
            };
            Sample::new(degree * 100, range)
        })
        .collect()
}

/// Angles and ranges at the edges: the `i16` extremes, ±180° and beyond, the axes, ±0.01°;
/// ranges 0, 1, max − 1, max, max + 1 and `u16::MAX`.
fn edge_scan(max_range_mm: u16) -> Vec<Sample> {
    let angles = [
        i16::MIN,
        i16::MAX,
        -18_001,
        -18_000,
        18_000,
        18_001,
        -9000,
        9000,
        -4500,
        4500,
        13_500,
        -13_500,
        0,
        1,
        -1,
        27_000,
        -27_000,
    ];
    let ranges =
        [0, 1, max_range_mm / 3, max_range_mm - 1, max_range_mm, max_range_mm + 1, u16::MAX];
    angles
        .iter()
        .enumerate()
        .flat_map(|(index, &angle)| {
            // Every angle gets two of the ranges, so that the beams do not all overlap.
            [ranges[index % ranges.len()], ranges[(index + 3) % ranges.len()]]
                .map(|range| Sample::new(angle, range))
        })
        .collect()
}

/// A 180° scan in 0.9° steps over a 255-wide-ish 2-bit grid (1500 mm at 12 mm: 250 cells,
/// 15 625 bytes, larger than the AVR's SRAM: the streaming case).
fn wide_scan() -> Vec<Sample> {
    (-100i16..=100)
        .map(|step| {
            let angle = step * 90;
            Sample::new(angle, room_range_mm(angle, 900.0, 1300.0, 400.0, 1100.0, 1500.0))
        })
        .collect()
}

/// Every vector: file name, kind, maximum range, cell size, readings.
fn cases() -> Vec<(&'static str, GridKind, u16, u16, Vec<Sample>)> {
    vec![
        ("occupancy-800-25-room.bin", GridKind::Occupancy, 800, 25, room_scan()),
        ("ternary-800-25-room.bin", GridKind::Ternary, 800, 25, room_scan()),
        ("occupancy-1000-33-turn.bin", GridKind::Occupancy, 1000, 33, turn_scan(1000, 0x3301)),
        ("ternary-1000-33-turn.bin", GridKind::Ternary, 1000, 33, turn_scan(1000, 0x3302)),
        ("occupancy-127-1-edges.bin", GridKind::Occupancy, 127, 1, edge_scan(127)),
        ("ternary-127-1-edges.bin", GridKind::Ternary, 127, 1, edge_scan(127)),
        ("occupancy-10-100-single.bin", GridKind::Occupancy, 10, 100, edge_scan(10)),
        ("ternary-10-100-single.bin", GridKind::Ternary, 10, 100, edge_scan(10)),
        ("ternary-1500-12-wide.bin", GridKind::Ternary, 1500, 12, wide_scan()),
    ]
}

fn vector_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests").join("vectors")
}

fn regenerate() {
    for (name, kind, max_range_mm, cell_mm, samples) in cases() {
        let rasteriser = Rasteriser::try_new(max_range_mm, cell_mm).unwrap();
        let grid = rasterise(kind, max_range_mm, cell_mm, &samples);
        let vector = Vector {
            kind,
            max_range_mm,
            cell_mm,
            width_cells: rasteriser.width_cells(),
            samples,
            grid,
        };
        std::fs::write(vector_dir().join(name), vector.encode()).unwrap();
    }
}

#[test]
fn vectors_should_reproduce_the_committed_grids() {
    if std::env::var_os("EMR_REGENERATE_VECTORS").is_some_and(|value| value == "1") {
        regenerate();
    }
    let mut committed: Vec<String> = std::fs::read_dir(vector_dir())
        .unwrap()
        .map(|entry| entry.unwrap().file_name().into_string().unwrap())
        .filter(|name| name.ends_with(".bin"))
        .collect();
    committed.sort();
    let mut expected: Vec<String> = cases().iter().map(|case| case.0.to_owned()).collect();
    expected.sort();
    assert_eq!(committed, expected, "the vector files and the cases differ");

    for (name, kind, max_range_mm, cell_mm, samples) in cases() {
        let bytes = std::fs::read(vector_dir().join(name)).unwrap();
        let vector = Vector::decode(&bytes);
        assert_eq!(vector.encode(), bytes, "{name}: the format round-trips");
        assert_eq!(
            (vector.kind, vector.max_range_mm, vector.cell_mm, &vector.samples),
            (kind, max_range_mm, cell_mm, &samples),
            "{name}: the inputs"
        );
        let rasteriser = Rasteriser::try_new(max_range_mm, cell_mm).unwrap();
        assert_eq!(vector.width_cells, rasteriser.width_cells(), "{name}: width");
        assert_eq!(vector.grid.len(), usize::from(rasteriser.byte_len(kind)), "{name}: grid size");
        assert_eq!(
            rasterise(kind, max_range_mm, cell_mm, &samples),
            vector.grid,
            "{name}: in memory"
        );
        assert_eq!(stream(kind, max_range_mm, cell_mm, &samples), vector.grid, "{name}: streamed");
        assert!(vector.grid.iter().any(|&byte| byte != 0), "{name}: the grid is not empty");
    }
}

#[test]
fn vector_format_should_round_trip() {
    let vector = Vector {
        kind: GridKind::Ternary,
        max_range_mm: 800,
        cell_mm: 25,
        width_cells: 64,
        samples: vec![Sample::new(-9000, 400), Sample::no_return(i16::MIN)],
        grid: vec![1, 2, 3],
    };
    let bytes = vector.encode();
    assert_eq!(
        bytes[..HEADER_LEN],
        [b'E', b'M', b'L', b'V', 1, 1, 0x20, 0x03, 25, 0, 64, 0, 2, 0, 3, 0]
    );
    assert_eq!(bytes[HEADER_LEN..HEADER_LEN + 8], [0xD8, 0xDC, 0x90, 0x01, 0x00, 0x80, 0, 0]);
    assert_eq!(Vector::decode(&bytes), vector);
}
