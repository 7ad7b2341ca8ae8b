//! The client's scan API on the native simulated module: start, poll, grab with a timeout,
//! stop, cancel from the progress callback, one scan after another, the samples' times, the
//! device's identity and health in one call.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)] // Reason: test code.

use std::ops::ControlFlow;
use std::time::Duration;

use emr_client::{ClientError, Scanner, Transport};
use emr_host::sim::{SimConfig, SimModule};
use emr_proto::{GridKind, ModuleState, ScanEnd};

fn scanner() -> Scanner<SimModule> {
    Scanner::new(SimModule::new(SimConfig::default()).unwrap())
}

#[test]
fn grab_scan_should_wait_for_the_scan_and_time_its_samples() {
    let mut scanner = scanner();
    // The simulated module's clock on the host's side (`Transport::now`).
    let before = scanner.transport_mut().now();
    let started = scanner.start_scan().unwrap();
    assert!(!scanner.is_done().unwrap());
    // Too short a wait: a timeout, and the scan goes on.
    let error = scanner.grab_scan(Duration::from_millis(300)).unwrap_err();
    assert!(matches!(error, ClientError::Timeout { opcode: 'e', .. }), "{error}");
    let scan = scanner.grab_scan(Duration::from_secs(60)).unwrap();
    let after = scanner.transport_mut().now();
    assert_eq!(scan.samples.len(), usize::from(started.points));
    let offsets: Vec<Duration> = scan.sample_offsets().collect();
    assert_eq!(offsets.len(), scan.samples.len());
    assert_eq!(offsets[0], Duration::ZERO);
    assert_eq!(offsets[100], Duration::from_millis(u64::from(scan.scan_ms)));
    assert!(offsets.windows(2).all(|w| w[0] < w[1]), "increasing");
    // The module's clock at the first sample: after the start, before the end.
    let status = scanner.status().unwrap();
    assert!(scan.first_sample_uptime_ms + scan.scan_ms <= status.uptime_ms);
    // On the host's side, after the start and before the end (the estimate of the end is
    // uncertain by half the 100 ms between two polls).
    assert!(scan.first_sample_at >= before, "{:?} before {before:?}", scan.first_sample_at);
    assert!(scan.first_sample_at + Duration::from_millis(u64::from(scan.scan_ms)) <= after);
    assert_eq!(scan.sample_time(0), Some(scan.first_sample_at));
    assert_eq!(scan.sample_time(101), None);
}

#[test]
fn a_cancelling_callback_should_stop_the_scan() {
    let mut scanner = scanner();
    let mut calls = 0;
    let error = scanner
        .scan(GridKind::Occupancy, |fraction| {
            calls += 1;
            if fraction > 0.2 { ControlFlow::Break(()) } else { ControlFlow::Continue(()) }
        })
        .unwrap_err();
    assert!(matches!(error, ClientError::Cancelled), "{error}");
    assert!(calls > 1);
    scanner.pause(Duration::from_secs(5)).unwrap();
    let status = scanner.status().unwrap();
    assert_eq!(status.state, ModuleState::Ready);
    assert_eq!(status.scan_end, ScanEnd::Stopped);
    // Nothing is pending any more.
    assert!(scanner.poll().is_err());
}

#[test]
fn scans_should_yield_one_scan_after_another() {
    let mut scanner = scanner();
    let scans: Vec<_> =
        scanner.scans(GridKind::Occupancy).take(2).collect::<Result<_, _>>().unwrap();
    assert_eq!(scans.len(), 2);
    assert!(scans[1].first_sample_uptime_ms > scans[0].first_sample_uptime_ms + scans[0].scan_ms);
    assert_eq!(scans[0].samples.len(), scans[1].samples.len());
}

#[test]
fn info_should_return_the_identity_and_the_health() {
    let mut scanner = scanner();
    let info = scanner.info().unwrap();
    assert_eq!(info.status.state, ModuleState::Ready);
    assert_eq!(info.status.protocol_version, emr_proto::PROTOCOL_VERSION);
    assert!(info.health.is_ok(), "{:?}", info.health);
    assert_eq!(info.health.faults.crc_errors, 0);
}
