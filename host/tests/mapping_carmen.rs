//! CARMEN logs: the Intel data set clipped to the IR window, and malformed input.

// Reason: in the test helpers too, a failed unwrap is a failed test, with its location.
#![allow(clippy::unwrap_used, clippy::panic)]

use std::path::Path;

use emr_host::mapping::MapperParams;
use emr_host::mapping::carmen::{CarmenError, parse_bytes, parse_text, read_file};
use emr_host::mapping::run::{ClipWindow, map_carmen};
use proptest::prelude::*;

fn intel() -> Vec<emr_host::mapping::carmen::CarmenScan> {
    read_file(&Path::new(env!("CARGO_MANIFEST_DIR")).join("data/scans/intel-corrected.log.gz"))
        .unwrap()
}

#[test]
fn intel_log_should_parse_with_drifting_odometry() {
    let scans = intel();
    assert_eq!(scans.len(), 910);
    assert!(scans.iter().all(|s| s.ranges_m.len() == 180));
    let first = &scans[0];
    assert!((first.odometry.translation.vector - first.reference.translation.vector).norm() < 1e-9);
    let last = scans.last().unwrap();
    assert!((last.odometry.translation.vector - last.reference.translation.vector).norm() > 1.0);
}

#[test]
fn intel_correction_should_not_regress() {
    let scans = intel();
    let run = map_carmen(&scans, ClipWindow::default(), MapperParams::default(), "intel").unwrap();
    let r = &run.report;
    let odometry = r.odometry_errors.unwrap();
    let corrected = r.corrected_errors.unwrap();
    println!(
        "Intel, 0.2–1.5 m: position {:.3} → {:.3} m, heading {:.2}° → {:.2}°, \
         step {:.4} → {:.4} m, {:.3}° → {:.3}°, {} of {} matched, {:.2} s",
        odometry.mean_pos_error_m,
        corrected.mean_pos_error_m,
        odometry.mean_heading_error_deg,
        corrected.mean_heading_error_deg,
        odometry.mean_step_error_m,
        corrected.mean_step_error_m,
        odometry.mean_step_heading_error_deg,
        corrected.mean_step_heading_error_deg,
        r.matched_scans,
        r.scans,
        r.runtime_s
    );
    // Measured values in docs/mapping.md (13.40 m; 7.82 cm and 2.38° per step): the position
    // error may grow by 5 %, the step errors by 5 % and 0.1°, no more.
    assert!(corrected.mean_pos_error_m < 14.1, "{}", corrected.mean_pos_error_m);
    assert!(corrected.mean_step_error_m < 0.082, "{}", corrected.mean_step_error_m);
    assert!(corrected.mean_step_heading_error_deg < 2.48);
    assert!(corrected.mean_pos_error_m < 0.7 * odometry.mean_pos_error_m);
    assert!(corrected.mean_step_heading_error_deg < odometry.mean_step_heading_error_deg);
}

#[test]
fn gzip_and_plain_logs_should_parse_alike() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("data/scans/intel-corrected.log.gz");
    let compressed = std::fs::read(path).unwrap();
    let mut plain = Vec::new();
    std::io::Read::read_to_end(&mut flate2::read::GzDecoder::new(&compressed[..]), &mut plain)
        .unwrap();
    assert_eq!(parse_bytes(&compressed).unwrap(), parse_bytes(&plain).unwrap());
}

fn line_of(text: &str) -> (usize, String) {
    match parse_text(text.as_bytes()) {
        Err(CarmenError::Line { line, message }) => (line, message),
        other => panic!("expected a line error, got {other:?}"),
    }
}

const GOOD_FLASER: &str = "FLASER 3 1.0 1.1 1.2 0 0 0 0 0 0 1.0 host 1.0";

#[test]
fn malformed_lines_should_name_the_line() {
    let (line, message) = line_of(&format!("# comment\n{GOOD_FLASER}\nODOM 0 zero 0\n"));
    assert_eq!(line, 3);
    assert!(message.contains('y'), "{message}");
    let (line, message) = line_of("PARAM a b\nFLASER 3 1.0 1.1\n");
    assert_eq!(line, 2);
    assert!(message.contains("3 ranges"), "{message}");
    let (line, message) = line_of("FLASER -1 0 0 0 0 0 0\n");
    assert_eq!((line, message.contains("beam count")), (1, true));
    let (line, message) = line_of(&format!("{GOOD_FLASER}\n\nFLASER 2 1.0 nan 0 0 0 0 0 0\n"));
    assert_eq!(line, 3);
    assert!(message.contains("range 1"), "{message}");
    let (line, _) = line_of("ODOM 1 2\n");
    assert_eq!(line, 1);
    let mut bytes = format!("{GOOD_FLASER}\n").into_bytes();
    bytes.extend_from_slice(b"ODOM \xff 0 0\n");
    assert!(matches!(parse_text(&bytes), Err(CarmenError::Line { line: 2, .. })));
    assert_eq!(parse_text(b"ODOM 0 0 0\n"), Err(CarmenError::NoScans));
}

#[test]
fn odometry_should_chain_increments_and_skip_reanchoring() {
    // Two scans; between them the odometry drives 1 m forward, then the log re-anchors at the
    // first scan's corrected pose (a jump that is not motion).
    let text = "ODOM 0 0 0 0 0 0\n\
                FLASER 1 1.0 0.5 0 0 0 0 0 0\n\
                ODOM 0.5 0 0 0 0 0\n\
                ODOM 1.5 0 0 0 0 0\n\
                FLASER 1 1.0 1.4 0.1 0 0 0 0 0\n";
    let scans = parse_text(text.as_bytes()).unwrap();
    assert_eq!(scans[0].odometry, scans[0].reference);
    let moved = scans[1].odometry.translation.vector;
    assert!((moved.x - 1.5).abs() < 1e-12 && moved.y.abs() < 1e-12, "{moved:?}");
}

proptest! {
    #[test]
    fn random_lines_must_never_panic(lines in proptest::collection::vec(
        prop_oneof![
            "[A-Z]{0,7}( [-0-9.e]{0,6}){0,12}",
            "FLASER [0-9]{1,3}( [-0-9.na]{0,5}){0,20}",
            "ODOM( [-0-9.e]{0,8}){0,8}",
            any::<String>(),
        ],
        0..12,
    )) {
        let text = lines.join("\n");
        let _ = parse_text(text.as_bytes());
        let _ = parse_bytes(text.as_bytes());
    }

    #[test]
    fn random_bytes_must_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..400)) {
        let _ = parse_bytes(&bytes);
        let mut gzip = vec![0x1f, 0x8b];
        gzip.extend_from_slice(&bytes);
        let _ = parse_bytes(&gzip);
    }
}
