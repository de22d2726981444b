//! What the real-time stack tests share: the `ramp stack` arguments of their runs.
#![allow(dead_code)]

use std::path::PathBuf;
use std::sync::Mutex;

use ramp::cmd::stack::Args;

/// One stack at a time within a test binary: each is four real-time processes on the
/// machine's cores.
pub static STACK: Mutex<()> = Mutex::new(());

/// The report directory of the run `name` of this test process.
pub fn report_dir(name: &str) -> PathBuf {
    std::env::temp_dir().join(format!("ramp-{name}-test-{}", std::process::id()))
}

/// `ramp stack` for the nominal MPC's dry flying lap from s = 550 m (30 m before the line),
/// at most `max_time_s` simulated, with the test's binaries and its own services and
/// report directory (named by `name`); no faults, nothing killed.
pub fn nominal_dry_lap(name: &str, max_time_s: f64) -> Args {
    Args {
        scenario: "dry".to_owned(),
        controller: "nominal".to_owned(),
        laps: 1,
        start_s: 550.0,
        rate_hz: None,
        backend: "condensed-ipm".to_owned(),
        max_time_s,
        report_dir: report_dir(name),
        bin_dir: Some(ramp_tests::stack_bin_dir()),
        service_prefix: Some(format!("ramp-test/{}/{name}", std::process::id())),
        iceoryx2_prefix: "ramp_test_".to_owned(),
        pin: false,
        rt: false,
        compare_lockstep: false,
        json: None,
        vehicle: Default::default(),
        kill: "controller".into(),
        kill_after_s: None,
        restart_after_s: None,
        faults: None,
    }
}
