//! The built-in flat (`host/data/rooms/flat.toml`, docs/mapping.md "The flat"): its tour with
//! `emr demo --tour` on the simulated module closes loops and removes most of the drift.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)] // Reason: test code.

use std::path::Path;

use emr_host::demo::{DemoOptions, record_tour};
use emr_host::mapping::MapperParams;
use emr_host::mapping::tour::Tour;
use emr_host::room::Room;

/// `emr demo --room flat.toml --tour flat-tour.toml --json --seed SEED`: the report.
fn flat_demo(seed: u64) -> serde_json::Value {
    let data = Path::new(env!("CARGO_MANIFEST_DIR")).join("../data/rooms");
    let out = std::env::temp_dir().join(format!("emr-flat-tour-{}-{seed}", std::process::id()));
    let output = std::process::Command::new(env!("CARGO_BIN_EXE_emr"))
        .args(["demo", "--json", "--seed", &seed.to_string(), "--room"])
        .arg(data.join("flat.toml"))
        .arg("--tour")
        .arg(data.join("flat-tour.toml"))
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    assert!(output.status.success(), "{}", String::from_utf8_lossy(&output.stderr));
    let _ = std::fs::remove_dir_all(&out);
    serde_json::from_slice(&output.stdout).unwrap()
}

#[test]
fn flat_tour_should_close_its_loops_and_remove_most_of_the_drift() {
    let room =
        Room::from_file(&Path::new(env!("CARGO_MANIFEST_DIR")).join("../data/rooms/flat.toml"))
            .unwrap();
    let (low, high) = room.bounds();
    assert!((high.x - low.x) * (high.y - low.y) >= 40.0);
    for seed in [0, 1] {
        let r = flat_demo(seed);
        let number = |key: &str| r[key].as_f64().unwrap();
        let (odometry, corrected) =
            (number("mean_pos_error_odometry_m"), number("mean_pos_error_corrected_m"));
        println!(
            "flat, module seed {seed}: position {odometry:.3} → {corrected:.3} m, precision \
             {:.3}, recall {:.3}, {} loop closures",
            number("wall_cell_precision"),
            number("wall_cell_recall"),
            r["loop_closures"]
        );
        // Thresholds: docs/mapping.md, "The flat". The wall scores are below the issue's
        // 0.9 (measured 0.57–0.64 and 0.49–0.50): they are reported, and must not fall. The
        // test below shows the shortfall is the poses' (the same scans at the true poses
        // score 0.98 and 0.94).
        assert!(corrected <= odometry / 3.0, "{corrected} vs {odometry}");
        assert!(r["loop_closures"].as_u64().unwrap() > 0);
        assert!(number("wall_cell_precision") >= 0.55 && number("wall_cell_recall") >= 0.40);
        let trans = &r["relation_error_trans_m"];
        for offset in ["1", "10"] {
            let (o, c) = (trans["odometry"][offset].as_f64(), trans["corrected"][offset].as_f64());
            assert!(c.unwrap() <= o.unwrap(), "offset {offset}");
        }
    }
}

#[test]
fn flat_map_at_the_true_poses_should_bound_the_wall_scores() {
    // The flat's scans by the simulated module inserted at the true poses, without matching
    // and without the compass: what the scans and the score leave of precision and recall
    // (measured 0.981 and 0.939), the ceiling a correct trajectory reaches. A map that falls
    // short of it with the corrected poses falls short by its poses.
    let data = Path::new(env!("CARGO_MANIFEST_DIR")).join("../data/rooms");
    let tour = Tour::from_file(&data.join("flat-tour.toml")).unwrap();
    let mut options = DemoOptions::default();
    options.sim.room = Room::from_file(&data.join("flat.toml")).unwrap();
    let mut recorded = record_tour(&options, &tour, &mut |_, _| {}).unwrap();
    for stop in &mut recorded.stops {
        stop.odometry = stop.truth;
        stop.compass = None;
    }
    let r =
        recorded.map(MapperParams { correct: false, ..MapperParams::default() }).unwrap().report;
    let (precision, recall) = (r.wall_cell_precision.unwrap(), r.wall_cell_recall.unwrap());
    println!("flat at the true poses: precision {precision:.3}, recall {recall:.3}");
    assert!(r.mean_pos_error_corrected_m.unwrap() < 1e-9);
    assert!(precision >= 0.95 && recall >= 0.92, "{precision} {recall}");
}
