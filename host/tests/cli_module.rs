//! The module subcommands against the native simulated module: what they print, what they
//! keep in a simulated EEPROM file, and their exit codes.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)] // Reason: test code.

use std::path::Path;
use std::process::{Command, Output};

fn emr(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_emr")).args(args).env("RUST_BACKTRACE", "0").output().unwrap()
}

fn json(output: &Output) -> serde_json::Value {
    assert!(output.status.success(), "{}", String::from_utf8_lossy(&output.stderr));
    serde_json::from_slice(&output.stdout).unwrap()
}

fn scratch(name: &str) -> std::path::PathBuf {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join(name);
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

#[test]
fn status_of_the_native_module_should_name_the_host_build() {
    let status = json(&emr(&["status", "--sim", "--json"]));
    assert_eq!(status["mcu"], "host");
    assert_eq!(status["state"], "ready");
    assert_eq!(status["reset_cause"], serde_json::json!(["power-on"]));
}

#[test]
fn an_upload_should_survive_in_the_simulated_eeprom_file() {
    let dir = scratch("cli-upload");
    let image = dir.join("a02.img");
    let chip = dir.join("chip.bin");
    let (image_s, chip_s) = (image.to_str().unwrap(), chip.to_str().unwrap());
    let report = dir.join("a02.json");
    let output = emr(&[
        "train",
        "--model",
        "gp2y0a02yk0f",
        "--out",
        image_s,
        "--report",
        report.to_str().unwrap(),
    ]);
    assert!(output.status.success(), "{}", String::from_utf8_lossy(&output.stderr));

    // No image yet: the head's distance has none.
    let before = json(&emr(&["distance", "1", "--sim", "--sim-eeprom", chip_s, "--json"]));
    assert_eq!(before["quality"], serde_json::json!(["no-image"]));

    let upload = json(&emr(&[
        "upload",
        image_s,
        "--sensor",
        "1",
        "--sim",
        "--sim-eeprom",
        chip_s,
        "--json",
    ]));
    assert_eq!(upload["bank"], 0);
    assert_eq!(std::fs::metadata(&chip).unwrap().len(), 32 * 1024);

    // A new process, the same chip: the module loads the image at start-up.
    let after = json(&emr(&[
        "distance",
        "1",
        "--sim",
        "--sim-eeprom",
        chip_s,
        "--pose",
        "2,1.25,0",
        "--json",
    ]));
    let mm = after["distance_mm"].as_u64().unwrap();
    // Facing east 1 m from the east wall: the head's A02 sees a little less than 1 m (its
    // axis sits ahead of the robot's centre).
    assert!((850..=1050).contains(&mm), "{after}");
    let verify = json(&emr(&["eeprom", "verify", "--sim", "--sim-eeprom", chip_s, "--json"]));
    assert_eq!(verify["invalid"], 0);
    assert_eq!(verify["banks"][0]["inputs"], serde_json::json!([1]));
}

#[test]
fn a_turn_should_end_at_the_asked_angle() {
    let motor = json(&emr(&["motor", "1", "goto", "-45", "--sim", "--json"]));
    // 6400 full steps per turn of the head: −45° is −800 steps.
    assert_eq!(motor["position_steps"], -800);
    assert!(!motor["flags"].as_array().unwrap().contains(&"moving".into()));
}

#[test]
fn bad_arguments_should_exit_with_2_and_say_why() {
    for (args, needle) in [
        (&["adc", "40", "--sim"][..], "inputs are 1 … 32"),
        (&["motor", "1", "goto", "--sim"][..], "needs an angle"),
        (&["motor", "1", "on", "5", "--sim"][..], "only `step` and `goto`"),
        (&["scan", "--sim", "--step", "0"][..], "--step must be above 0°"),
        (&["status", "--i2c", "1:0x03"][..], "reserved"),
        (&["status", "--sim", "--pose", "0.75,1.85,0"][..], "inside a wall or box"),
        (&["status", "--sim", "--mcu", "atmega16"][..], "--backend bare"),
        (&["status"][..], "--port"),
    ] {
        let output = emr(args);
        assert_eq!(output.status.code(), Some(2), "{args:?}");
        let text = String::from_utf8_lossy(&output.stderr);
        assert!(text.contains(needle), "{args:?}: {text}");
    }
}

#[test]
fn a_bad_room_file_should_be_named_with_its_line() {
    let dir = scratch("cli-room");
    let room = dir.join("bad.toml");
    std::fs::write(&room, "[[wall]]\npoints = [[0.0, 0.0], [1.0, 0.0]]\n").unwrap();
    let output = emr(&["status", "--sim", "--room", room.to_str().unwrap()]);
    assert_eq!(output.status.code(), Some(1));
    let text = String::from_utf8_lossy(&output.stderr);
    assert!(text.contains("bad.toml") && text.contains("line 2"), "{text}");
}

#[test]
fn an_oversized_eeprom_file_should_be_refused_and_kept() {
    let dir = scratch("cli-eeprom-size");
    let chip = dir.join("chip.bin");
    std::fs::write(&chip, vec![0xA5; 40_000]).unwrap();
    let output = emr(&["status", "--sim", "--sim-eeprom", chip.to_str().unwrap()]);
    assert_eq!(output.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&output.stderr).contains("40000 bytes"));
    assert_eq!(std::fs::read(&chip).unwrap().len(), 40_000, "the file is left alone");
}
