//! Tour files: random text and random stops never panic; errors name a line of the file.

// Reason: in the test helpers too, a failed unwrap is a failed test, with its location.
#![allow(clippy::unwrap_used, clippy::panic)]

use emr_host::mapping::tour::{RayScan, Tour, ray_cast_scanner, run_tour};
use emr_host::room::Room;
use proptest::prelude::*;

#[test]
fn error_in_a_later_stop_should_name_its_line() {
    let text = "seed = 2\n[[stop]]\nx = 0.5\ny = 0.5\nyaw_deg = 0\n[[stop]]\nx = 1.0\ny = inf\nyaw_deg = 0\n";
    let error = Tour::from_toml_str(text).unwrap_err();
    assert_eq!(error.line, 8, "{error}");
    assert!(error.to_string().starts_with("line 8"), "{error}");
}

proptest! {
    #[test]
    fn random_tour_text_must_never_panic(lines in proptest::collection::vec(
        prop_oneof![
            Just("[[stop]]".to_string()),
            Just("[odometry]".to_string()),
            Just("[compass]".to_string()),
            "(x|y|yaw_deg|seed|sigma_deg|sigma_m_per_m|sigma_rad_per_rad|sigma_rad_per_m) = [-0-9.e+]{0,8}",
            "(x|y|yaw_deg) = (nan|inf|-inf|1e308|\\\"a\\\"|\\[1\\])",
            any::<String>(),
        ],
        0..16,
    )) {
        let text = lines.join("\n");
        if let Err(error) = Tour::from_toml_str(&text) {
            prop_assert!(error.line <= text.lines().count().max(1), "{error} in {text:?}");
        }
    }

    #[test]
    fn random_stops_must_never_panic(
        stops in proptest::collection::vec((-1.0f64..4.0, -1.0f64..3.5, -720.0f64..720.0), 1..5),
        seed in 0u64..1 << 62,
    ) {
        let mut text = format!("seed = {seed}\n[compass]\nsigma_deg = 3\n");
        for (x, y, yaw) in &stops {
            text += &format!("[[stop]]\nx = {x}\ny = {y}\nyaw_deg = {yaw}\n");
        }
        let tour = Tour::from_toml_str(&text).unwrap();
        let room = Room::default();
        let scanner = ray_cast_scanner(&room, RayScan::default());
        match run_tour(&room, &tour, scanner) {
            Ok(recorded) => prop_assert_eq!(recorded.len(), stops.len()),
            Err(error) => prop_assert!(error.message.contains("not free space"), "{error}"),
        }
    }
}
