//! map_server output: PGM/YAML round trip cell by cell, and the files of a run.

// Reason: in the test helpers too, a failed unwrap is a failed test, with its location.
#![allow(clippy::unwrap_used, clippy::panic)]

use emr_host::mapping::grid::CellState;
use emr_host::mapping::mapfile::{MapFileError, MapImage};
use emr_host::mapping::run::{ClipWindow, map_tour};
use emr_host::mapping::tour::{RayScan, Tour, ray_cast_scanner, run_tour};
use emr_host::mapping::{MapperParams, pose::pose};
use emr_host::room::Room;

fn scratch_dir(name: &str) -> std::path::PathBuf {
    let dir = std::env::temp_dir().join(format!("emr-mapping-{name}-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn small_run() -> emr_host::mapping::run::MapRun {
    let room = Room::default();
    let tour = Tour {
        stops: vec![pose(0.5, 0.5, 0.0), pose(1.2, 0.6, 0.5), pose(1.8, 1.3, 1.5)],
        odometry: Default::default(),
        compass_sigma_rad: None,
        seed: 4,
    };
    let scanner =
        ray_cast_scanner(&room, RayScan { fov_rad: std::f64::consts::TAU, ..RayScan::default() });
    let stops = run_tour(&room, &tour, scanner).unwrap();
    map_tour(&room, &stops, ClipWindow::default(), MapperParams::default(), "test").unwrap()
}

#[test]
fn map_should_round_trip_cell_by_cell() {
    for cell_m in [0.05, 0.03] {
        let mut params = MapperParams::default();
        params.grid.cell_m = cell_m;
        let room = Room::default();
        let tour = Tour {
            stops: (0..6)
                .map(|k| pose(1.3 + 0.05 * f64::from(k), 1.0, 0.3 * f64::from(k)))
                .collect(),
            odometry: Default::default(),
            compass_sigma_rad: None,
            seed: 1,
        };
        let scanner = ray_cast_scanner(&room, RayScan::default());
        let stops = run_tour(&room, &tour, scanner).unwrap();
        let run = map_tour(&room, &stops, ClipWindow::default(), params, "t").unwrap();
        let grid = run.mapper.grid();
        let dir = scratch_dir(&format!("roundtrip-{cell_m}"));
        MapImage::from_grid(grid, "map.pgm").write(&dir, "map").unwrap();
        let back = MapImage::read(&dir.join("map.yaml")).unwrap();
        assert_eq!(back.resolution_m, cell_m);
        assert_eq!(back.mode, "trinary");
        assert!(!back.negate);
        let mut counts = [0usize; 3];
        for (cell, state) in back.cells() {
            assert_eq!(state, grid.state(cell), "cell {cell:?}");
            counts[state as usize] += 1;
        }
        assert!(counts.iter().all(|&n| n > 0), "{counts:?}");
        // Every cell with a known state is inside the image.
        let pictured: std::collections::BTreeSet<_> = back.cells().map(|(c, _)| c).collect();
        for (cell, _) in grid.cells().filter(|(c, _)| grid.state(*c) != CellState::Unknown) {
            assert!(pictured.contains(&cell), "{cell:?}");
        }
        std::fs::remove_dir_all(&dir).unwrap();
    }
}

#[test]
fn yaml_and_pgm_should_hold_the_map_server_conventions() {
    let run = small_run();
    let image = MapImage::from_grid(run.mapper.grid(), "map.pgm");
    let yaml = image.yaml();
    for line in [
        "image: map.pgm",
        "negate: 0",
        "occupied_thresh: 0.65",
        "free_thresh: 0.196",
        "mode: trinary",
        "resolution: 0.05",
    ] {
        assert!(yaml.contains(line), "{line} in {yaml}");
    }
    assert!(image.pixels.iter().all(|&p| p == 0 || p == 205 || p == 254));
    assert!(image.pgm().starts_with(b"P5\n"));
}

#[test]
fn outputs_should_be_written() {
    let run = small_run();
    let dir = scratch_dir("outputs");
    run.write_outputs(&dir).unwrap();
    for name in ["map.pgm", "map.yaml", "map.png", "report.json"] {
        assert!(dir.join(name).metadata().unwrap().len() > 0, "{name}");
    }
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("report.json")).unwrap()).unwrap();
    for key in [
        "mean_pos_error_odometry_m",
        "mean_pos_error_corrected_m",
        "wall_cell_precision",
        "wall_cell_recall",
        "poses",
    ] {
        assert!(report.get(key).is_some(), "{key}");
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn malformed_yaml_should_name_the_line() {
    let dir = scratch_dir("badyaml");
    std::fs::write(dir.join("m.yaml"), "image: m.pgm\nresolution: fine\norigin: [0, 0, 0]\n")
        .unwrap();
    match MapImage::read(&dir.join("m.yaml")) {
        Err(MapFileError::Yaml { line, .. }) => assert_eq!(line, 2),
        other => panic!("{other:?}"),
    }
    std::fs::write(dir.join("m.yaml"), "image: m.pgm\nresolution: 0.05\norigin: [0, 0, 0]\n")
        .unwrap();
    std::fs::write(dir.join("m.pgm"), b"P5\n4 4\n255\n\x00\x00").unwrap();
    assert!(matches!(MapImage::read(&dir.join("m.yaml")), Err(MapFileError::Pgm { .. })));
    std::fs::remove_dir_all(&dir).unwrap();
}
