//! CARMEN logs: `emr_host::mapping::carmen::parse_bytes` (plain text, or gzip by its magic).
//!
//! Input: the log's bytes.
//!
//! Checked: nothing panics; an error names a line of the input; an accepted log has at least
//! one scan, in increasing line order, each with 1 … 100,000 finite, non-negative ranges, a
//! finite reference pose, and beam angles in −π/2 … π/2; for a log of everyday coordinates
//! (all below 1e6 m) the odometry poses are finite and the first scan's odometry pose equals its
//! reference pose (the anchoring rule of the module documentation).
#![no_main]

use emr_host::mapping::carmen::{CarmenError, parse_bytes};
use emr_host::mapping::pose::{Pose, to_xy_yaw};
use libfuzzer_sys::fuzz_target;

fn finite(pose: &Pose) -> bool {
    to_xy_yaw(pose).iter().all(|v| v.is_finite())
}

fn small(pose: &Pose) -> bool {
    let [x, y, _] = to_xy_yaw(pose);
    x.abs() < 1e6 && y.abs() < 1e6
}

fuzz_target!(|data: &[u8]| {
    let scans = match parse_bytes(data) {
        Ok(scans) => scans,
        Err(error) => {
            if let CarmenError::Line { line, .. } = &error {
                // A gzip log's lines are those of the decompressed text, not of the input.
                if !data.starts_with(&[0x1f, 0x8b]) {
                    let lines = data.split(|&b| b == b'\n').count();
                    assert!((1..=lines).contains(line), "{error} (of {lines} lines)");
                }
            }
            assert!(!error.to_string().is_empty());
            return;
        }
    };
    assert!(!scans.is_empty());
    let mut previous_line = 0;
    for scan in &scans {
        assert!(scan.line > previous_line, "scan lines out of order");
        previous_line = scan.line;
        assert!((1..=100_000).contains(&scan.ranges_m.len()));
        assert!(scan.ranges_m.iter().all(|r| r.is_finite() && *r >= 0.0));
        assert!(finite(&scan.reference), "reference pose {:?}", scan.reference);
        let n = scan.ranges_m.len();
        for i in [0, n / 2, n - 1] {
            let angle = scan.beam_angle_rad(i);
            let half = std::f64::consts::FRAC_PI_2;
            assert!((-half..=half).contains(&angle), "beam {i} of {n} at {angle}");
        }
    }
    // Everyday coordinates: nothing overflows, and the anchoring holds.
    if scans.iter().all(|s| small(&s.reference)) && plain_small_numbers(data) {
        for scan in &scans {
            assert!(finite(&scan.odometry), "odometry {:?} at line {}", scan.odometry, scan.line);
        }
        let first = &scans[0];
        let [x, y, yaw] = to_xy_yaw(&first.odometry);
        let [rx, ry, ryaw] = to_xy_yaw(&first.reference);
        let turn = (yaw - ryaw).rem_euclid(std::f64::consts::TAU);
        assert!(
            (x - rx).abs() < 1e-6
                && (y - ry).abs() < 1e-6
                && turn.min(std::f64::consts::TAU - turn) < 1e-6,
            "first scan's odometry {:?} is not its reference {:?}",
            first.odometry,
            first.reference
        );
    }
});

/// Whether every number on the `ODOM` and `FLASER` lines of a plain log is below 1e6 in size.
fn plain_small_numbers(data: &[u8]) -> bool {
    if data.starts_with(&[0x1f, 0x8b]) {
        return false;
    }
    let Ok(text) = std::str::from_utf8(data) else { return false };
    text.lines().all(|line| {
        let mut fields = line.split_whitespace();
        match fields.next() {
            Some("ODOM" | "FLASER") => {
                fields.all(|f| f.parse::<f64>().map_or(true, |v| v.abs() < 1e6))
            }
            _ => true,
        }
    })
}
