//! A SIGKILLed peer and its restart: the test plays the plant (INS samples along the racing
//! line, with events) and the controller (reads the states) around a real `estimator_bridge`
//! process. After SIGKILL, iceoryx2 lists the killed node as dead; the restarted process
//! removes its stale resources at start-up (which sends the "notifier dead" event to the
//! state listeners), opens the same services and serves states again;
//! SIGTERM then stops it cleanly with its latency report. Its health reports say `Running`
//! while it serves and `Stopping` last.

use std::io::Read;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use controller::reference::ReferenceFile;
use iceoryx2::prelude::*;
use rt_process::ipc::{self, Notifier, Pub, Sub};
use shared_types::rt::now_ns;
use shared_types::{
    Header, Health, HealthState, InsSample, InsValid, ServiceKind, ServiceNames, Source,
    VehicleState,
};

/// Its own iceoryx2 prefix, so that the dead nodes it sees are its own.
const IOX_PREFIX: &str = "ramp_t_kill_";

fn spawn(prefix: &str, report_dir: &std::path::Path) -> Child {
    Command::new(ramp_tests::stack_bin_dir().join("estimator_bridge"))
        .args(["--service-prefix", prefix, "--iceoryx2-prefix", IOX_PREFIX])
        .arg("--report-dir")
        .arg(report_dir)
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .expect("starting estimator_bridge")
}

struct Harness {
    path: model::Path,
    ins: Pub<InsSample>,
    notify: Notifier,
    states: Sub<VehicleState>,
    seq: u64,
    s: f64,
}

impl Harness {
    /// Feeds INS samples at 250 Hz (a car at 20 m/s on the racing line) for up to `limit`,
    /// until `want` states arrive; returns the states received.
    fn run(&mut self, want: usize, limit: Duration) -> Vec<VehicleState> {
        let mut got = Vec::new();
        let started = Instant::now();
        while got.len() < want && started.elapsed() < limit {
            self.seq += 1;
            self.s += 20.0 * 0.004;
            let p = self.path.pose(self.s, 0.0);
            let ins = InsSample {
                header: Header::new(Source::Harness, self.seq, now_ns()),
                x_m: p.x,
                y_m: p.y,
                heading_rad: p.psi,
                vx_mps: 20.0,
                omega_r_radps: 20.0 / 0.36,
                valid: InsValid::POSE
                    | InsValid::VELOCITY
                    | InsValid::YAW_RATE
                    | InsValid::WHEEL_SPEED,
                ..InsSample::default()
            };
            ipc::publish(&self.ins, &ins).unwrap();
            self.notify.notify().unwrap();
            std::thread::sleep(Duration::from_millis(4));
            ipc::receive_all(&self.states, |s: VehicleState| got.push(s)).unwrap();
        }
        got
    }
}

fn dead_nodes(config: &iceoryx2::config::Config) -> usize {
    let mut dead = 0;
    Node::<ipc::Service>::list(config, |state| {
        if let NodeState::Dead(_) = state {
            dead += 1;
        }
        CallbackProgression::Continue
    })
    .unwrap();
    dead
}

#[test]
fn sigkilled_estimator_is_detected_cleaned_up_and_restarted() {
    let prefix = format!("ramp-test/{}/kill", std::process::id());
    let names = ServiceNames::with_prefix(&prefix).unwrap();
    let report_dir = std::env::temp_dir().join(format!("ramp-kill-test-{}", std::process::id()));
    let config = ipc::config(IOX_PREFIX).unwrap();
    // Leftovers of an earlier, interrupted run of this test.
    ipc::remove_dead_nodes(&config).unwrap();
    let (node, _) = ipc::create_node("kill_harness", &config).unwrap();
    let path = ReferenceFile::builtin().path("builtin").unwrap();
    let mut h = Harness {
        path,
        ins: names
            .open_or_create::<InsSample, _>(&node)
            .unwrap()
            .publisher_builder()
            .create()
            .unwrap(),
        notify: ipc::open_event(&node, &names, ServiceKind::Ins)
            .unwrap()
            .notifier_builder()
            .create()
            .unwrap(),
        states: names
            .open_or_create::<VehicleState, _>(&node)
            .unwrap()
            .subscriber_builder()
            .buffer_size(8)
            .create()
            .unwrap(),
        seq: 0,
        s: 100.0,
    };

    // The estimator notifies on the state event; iceoryx2 tells this listener when the
    // notifier's node is found dead and cleaned up.
    let state_events = ipc::open_event(&node, &names, ServiceKind::State)
        .unwrap()
        .listener_builder()
        .create()
        .unwrap();
    let health = names
        .open_or_create::<Health, _>(&node)
        .unwrap()
        .subscriber_builder()
        .buffer_size(8)
        .create()
        .unwrap();

    // First life.
    let mut first = spawn(&prefix, &report_dir);
    let states = h.run(50, Duration::from_secs(30));
    assert_eq!(
        states.len(),
        50,
        "no states from the first estimator_bridge"
    );
    assert!(states.iter().all(|s| s.validate().is_ok()));
    first.kill().unwrap(); // SIGKILL: no cleanup of its own.
    first.wait().unwrap();
    assert_eq!(dead_nodes(&config), 1, "the killed node is listed as dead");

    // The peer is gone: samples go unanswered.
    assert!(h.run(10, Duration::from_millis(200)).is_empty());

    // Second life: it removes the dead node's resources and takes over the same services.
    let mut second = spawn(&prefix, &report_dir);
    let states = h.run(50, Duration::from_secs(30));
    assert_eq!(
        states.len(),
        50,
        "no states from the restarted estimator_bridge"
    );
    assert_eq!(states[0].header.seq, 1, "a new process numbers from 1");
    assert!(states.iter().all(|s| s.validate().is_ok()));
    assert_eq!(
        dead_nodes(&config),
        0,
        "the dead node's resources were removed"
    );
    let mut dead_events = 0;
    let until = Instant::now() + Duration::from_secs(2);
    while dead_events == 0 && Instant::now() < until {
        dead_events += ipc::wait_events(&state_events, Duration::from_millis(50))
            .unwrap()
            .1;
    }
    assert!(
        dead_events > 0,
        "no notifier-dead event for the killed estimator"
    );

    let mut reports = Vec::new();
    ipc::receive_all(&health, |h: Health| reports.push(h)).unwrap();
    assert!(
        reports
            .iter()
            .any(|h| h.header.source == Source::Estimator.as_u8()
                && h.state == HealthState::Running.as_u8()
                && h.validate().is_ok()),
        "no Running health report: {reports:?}"
    );

    // SIGTERM: a clean exit with a report.
    // SAFETY: plain system call on our child.
    unsafe {
        libc::kill(second.id() as i32, libc::SIGTERM);
    }
    let status = second.wait().unwrap();
    let mut log = String::new();
    second
        .stderr
        .take()
        .unwrap()
        .read_to_string(&mut log)
        .unwrap();
    assert!(status.success(), "exit {status:?}: {log}");
    assert!(log.contains("dead node(s)"), "{log}");
    let mut last = None;
    ipc::receive_all(&health, |h: Health| last = Some(h)).unwrap();
    let last = last.expect("health reports after SIGTERM");
    assert_eq!(last.state, HealthState::Stopping.as_u8(), "{last:?}");
    assert_eq!(last.pid, second.id());
    let report = latency::Report::read(&report_dir.join("estimator_bridge.latency.json")).unwrap();
    assert!(report.metric("estimate").unwrap().count >= 50);
    let _ = std::fs::remove_dir_all(&report_dir);
}
