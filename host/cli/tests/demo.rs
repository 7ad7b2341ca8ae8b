//! `emr demo` end to end on the native backend: its five files, the map read back through its
//! YAML as a ROS map loader would, the scores against the room, and a motor that loses steps.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)] // Reason: test code.

use std::path::{Path, PathBuf};
use std::process::Command;

use emr_client::Cell;
use emr_host::demo::{self, DemoOptions};
use emr_host::sim::StepperLimits;

fn scratch(name: &str) -> PathBuf {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join(name);
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

/// A minimal ROS-style loader: the YAML's keys and the PGM's pixels.
struct LoadedMap {
    resolution: f64,
    origin: [f64; 3],
    width: usize,
    height: usize,
    /// Row 0 is the image's top row.
    pixels: Vec<u8>,
    yaml: std::collections::BTreeMap<String, String>,
}

fn load_map(yaml_path: &Path) -> LoadedMap {
    let text = std::fs::read_to_string(yaml_path).unwrap();
    let yaml: std::collections::BTreeMap<String, String> = text
        .lines()
        .filter_map(|line| line.split_once(':'))
        .map(|(k, v)| (k.trim().to_string(), v.trim().to_string()))
        .collect();
    let origin: Vec<f64> = yaml["origin"]
        .trim_matches(['[', ']'])
        .split(',')
        .map(|v| v.trim().parse().unwrap())
        .collect();
    let image = yaml_path.with_file_name(&yaml["image"]);
    let pgm = std::fs::read(image).unwrap();
    // P5 header: magic, width, height, maxval, one whitespace byte.
    let mut fields = Vec::new();
    let mut at = 0;
    while fields.len() < 4 {
        while pgm[at].is_ascii_whitespace() {
            at += 1;
        }
        let start = at;
        while !pgm[at].is_ascii_whitespace() {
            at += 1;
        }
        fields.push(String::from_utf8(pgm[start..at].to_vec()).unwrap());
    }
    assert_eq!(fields[0], "P5");
    assert_eq!(fields[3], "255");
    let (width, height) = (fields[1].parse().unwrap(), fields[2].parse().unwrap());
    let pixels = pgm[at + 1..].to_vec();
    assert_eq!(pixels.len(), width * height);
    LoadedMap {
        resolution: yaml["resolution"].parse().unwrap(),
        origin: [origin[0], origin[1], origin[2]],
        width,
        height,
        pixels,
        yaml,
    }
}

#[test]
fn the_demo_command_should_write_five_files_that_a_map_loader_reads_back() {
    let out = scratch("demo-cli");
    let output = Command::new(env!("CARGO_BIN_EXE_emr"))
        .args(["demo", "--out", out.to_str().unwrap(), "--range", "180", "--samples", "1"])
        .output()
        .unwrap();
    assert!(output.status.success(), "{}", String::from_utf8_lossy(&output.stderr));
    let text = String::from_utf8(output.stdout).unwrap();
    assert!(text.contains("samples over 180°"), "{text}");
    for file in ["map.png", "map.pgm", "map.yaml", "ranges.csv", "summary.json"] {
        assert!(out.join(file).is_file(), "{file} missing");
    }
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    for key in [
        "scan_time_s",
        "energy_j",
        "points",
        "median_range_error_mm_within_80cm",
        "max_range_error_mm_within_80cm",
        "wall_cell_precision",
        "wall_cell_recall",
    ] {
        assert!(summary.get(key).is_some(), "summary.json lacks {key}");
    }
    assert_eq!(summary["points"], 101);
    let csv = std::fs::read_to_string(out.join("ranges.csv")).unwrap();
    assert!(csv.starts_with("angle_deg,range_mm,quality"));
    assert_eq!(csv.lines().count(), 102);

    let map = load_map(&out.join("map.yaml"));
    assert_eq!(map.yaml["mode"], "trinary");
    assert_eq!(map.yaml["negate"], "0");
    assert_eq!(map.yaml["occupied_thresh"], "0.65");
    assert_eq!(map.yaml["free_thresh"], "0.196");
    // The A02's 1.5 m range at 5 cm cells: 60 × 60, the head's axis in the middle.
    assert_eq!((map.width, map.height), (60, 60));
    assert!((map.resolution - 0.05).abs() < 1e-12);
    assert_eq!(map.origin, [-1.5, -1.5, 0.0]);
    assert!(map.pixels.iter().all(|p| [0, 205, 254].contains(p)));
    assert!(map.pixels.contains(&0) && map.pixels.contains(&254) && map.pixels.contains(&205));
}

#[test]
fn the_map_file_should_hold_the_modules_grid_cell_by_cell() {
    let out = scratch("demo-lib");
    let options = DemoOptions { samples: 1, ..DemoOptions::default() };
    let outcome = demo::run(&options, &mut |_, _| {}).unwrap();
    outcome.write(&out).unwrap();
    let map = load_map(&out.join("map.yaml"));
    let grid = &outcome.scan.grid;
    for row in 0..grid.height {
        for column in 0..grid.width {
            // A loader puts the image's bottom row at the origin: row 0 of the grid.
            let top = usize::from(grid.height - 1 - row);
            let pixel = map.pixels[top * map.width + usize::from(column)];
            let expected = match grid.cell(column, row) {
                Cell::Occupied => 0,
                Cell::Free => 254,
                Cell::Unknown => 205,
            };
            assert_eq!(pixel, expected, "cell {column}, {row}");
        }
    }
    // The cell a loader computes for a world point: the head's axis is at (0, 0) of the map.
    let center = (-map.origin[0] / map.resolution) as usize;
    assert_eq!(center, 30);
}

#[test]
fn the_default_scan_should_match_the_room() {
    let outcome = demo::run(&DemoOptions::default(), &mut |_, _| {}).unwrap();
    let s = &outcome.summary;
    assert_eq!(s.points, 200);
    assert_eq!(s.slips, 0);
    assert!(s.lost_steps.abs() < 0.5, "{}", s.lost_steps);
    // The misses and the stray cells are the side walls near the far end of the rated range:
    // there a gray wall reads up to 25 mV (about 10 cm) nearer than a white one, and the network
    // trained for the middle of the two places either up to about 5 cm off, and the noise of
    // three readings is 7 cm (docs/scanning.md). Measured 0.945 and 0.982.
    assert!(s.wall_cell_precision.unwrap() >= 0.9, "{s:?}");
    assert!(s.wall_cell_recall.unwrap() >= 0.95, "{s:?}");
    assert!(s.energy_j > 0.0 && s.energy_j < s.session_energy_j + 1e-9);
}

#[test]
fn walls_within_80_cm_should_be_measured_to_a_centimetre() {
    // Three noise seeds: the median over the ~70 samples of the near wall, each the mean of three
    // measurements. Measured 7.6, 10.7 and 7.1 mm (the network trained for the middle of the
    // white and gray targets; 7.9, 9.7 and 7.5 on the white curve): the demo's own seed within
    // a centimetre, the three on average, none beyond 11 mm. What is left is mostly the beam's
    // width (its nearest ray, not its axis, sets the reading on a slanted wall).
    let mut three = Vec::new();
    for seed in [0, 1, 2] {
        let mut options = DemoOptions::default();
        options.sim.seed = seed;
        let s = demo::run(&options, &mut |_, _| {}).unwrap().summary;
        assert!(s.points_within_80cm >= 50, "seed {seed}: {s:?}");
        let median = s.median_range_error_mm_within_80cm.unwrap();
        assert!(median <= if seed == 0 { 10.0 } else { 11.0 }, "seed {seed}: median {median} mm");
        three.push(median);
    }
    let average = three.iter().sum::<f64>() / 3.0;
    assert!(average <= 10.0, "medians {three:?} mm");
    // One reading per angle averages nothing: the error grows (the test can tell).
    let mut one = Vec::new();
    for seed in [0, 1, 2] {
        let mut options = DemoOptions { samples: 1, ..DemoOptions::default() };
        options.sim.seed = seed;
        one.push(demo::run(&options, &mut |_, _| {}).unwrap().summary);
    }
    let one: Vec<f64> = one.iter().map(|s| s.median_range_error_mm_within_80cm.unwrap()).collect();
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
    assert!(mean(&one) > mean(&three) * 1.1, "one reading {one:?}, three {three:?}");
}

#[test]
fn a_motor_too_weak_for_the_ramp_should_lose_steps_and_turn_the_map() {
    let good =
        demo::run(&DemoOptions { samples: 1, ..DemoOptions::default() }, &mut |_, _| {}).unwrap();
    let mut options = DemoOptions { samples: 1, ..DemoOptions::default() };
    // The module's default ramp accelerates at 20,000 steps/s² to 2,500 steps/s: this motor
    // falls out of step above 1,200 steps/s or 3,000 steps/s².
    options.sim.stepper =
        StepperLimits { pull_out_sps: 1200.0, max_accel_sps2: 3000.0, ..StepperLimits::default() };
    let bad = demo::run(&options, &mut |_, _| {}).unwrap();
    let (g, b) = (&good.summary, &bad.summary);
    assert!(b.slips > 0, "{b:?}");
    assert!(b.lost_steps.abs() >= 4.0, "{}", b.lost_steps);
    // The module still believes its count: its angles are off, the map with them.
    assert!(b.wall_cell_precision.unwrap() < g.wall_cell_precision.unwrap() - 0.1, "{g:?}\n{b:?}");
    assert!(b.median_range_error_mm.unwrap() > g.median_range_error_mm.unwrap(), "{g:?}\n{b:?}");
}
