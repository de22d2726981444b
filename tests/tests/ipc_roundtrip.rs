//! Every message type through iceoryx2 between two processes: this test spawns its own
//! binary as an echo process (`echo_child`, active only with `RAMP_ECHO_PREFIX` set), which
//! subscribes to the five services under one prefix and republishes each message unchanged
//! under another; the parent sends three of each type and checks that exactly those come
//! back, in order, bit-identical and valid.

use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use iceoryx2::prelude::*;
use rt_process::ipc::{self, IpcNode, Pub, Sub};
use shared_types::rt::now_ns;
use shared_types::{
    ActuatorCommand, CommandMode, Header, Health, HealthState, InsSample, InsValid, Message, Plan,
    PlanStatus, ServiceNames, Source, StateValidity, VehicleState,
};

const ENV: &str = "RAMP_ECHO_PREFIX";
const COUNT: usize = 3;

fn names(prefix: &str, leg: &str) -> ServiceNames {
    ServiceNames::with_prefix(&format!("{prefix}/{leg}")).unwrap()
}

fn node(name: &str) -> IpcNode {
    let config = ipc::config("ramp_test_").unwrap();
    ipc::create_node(name, &config).unwrap().0
}

fn sub<M: Message>(node: &IpcNode, names: &ServiceNames) -> Sub<M> {
    names
        .open_or_create::<M, _>(node)
        .unwrap()
        .subscriber_builder()
        .buffer_size(8)
        .create()
        .unwrap()
}

fn publisher<M: Message>(node: &IpcNode, names: &ServiceNames) -> Pub<M> {
    names
        .open_or_create::<M, _>(node)
        .unwrap()
        .publisher_builder()
        .create()
        .unwrap()
}

/// Forwards every message of type `M` from `from` to `to`; returns how many.
fn forward<M: Message>(from: &Sub<M>, to: &Pub<M>) -> usize {
    ipc::receive_all(from, |m: M| {
        ipc::publish(to, &m).unwrap();
    })
    .unwrap()
}

/// The echo process: runs only when spawned by the parent test.
#[test]
fn echo_child() {
    let Ok(prefix) = std::env::var(ENV) else {
        return;
    };
    let node = node("echo_child");
    let (a, b) = (names(&prefix, "out"), names(&prefix, "back"));
    let (s1, p1) = (
        sub::<InsSample>(&node, &a),
        publisher::<InsSample>(&node, &b),
    );
    let (s2, p2) = (
        sub::<VehicleState>(&node, &a),
        publisher::<VehicleState>(&node, &b),
    );
    let (s3, p3) = (sub::<Plan>(&node, &a), publisher::<Plan>(&node, &b));
    let (s4, p4) = (
        sub::<ActuatorCommand>(&node, &a),
        publisher::<ActuatorCommand>(&node, &b),
    );
    let (s5, p5) = (sub::<Health>(&node, &a), publisher::<Health>(&node, &b));
    let started = Instant::now();
    let mut echoed = 0;
    while echoed < 5 * COUNT && started.elapsed() < Duration::from_secs(30) {
        echoed += forward(&s1, &p1)
            + forward(&s2, &p2)
            + forward(&s3, &p3)
            + forward(&s4, &p4)
            + forward(&s5, &p5);
        std::thread::sleep(Duration::from_micros(200));
    }
    // Stay until the parent has received the last echoes.
    std::thread::sleep(Duration::from_millis(500));
    assert_eq!(echoed, 5 * COUNT);
}

fn messages(k: u64) -> (InsSample, VehicleState, Plan, ActuatorCommand, Health) {
    let t = now_ns();
    let ins = InsSample {
        header: Header::new(Source::Plant, k, t),
        x_m: 1.5 * k as f64,
        vx_mps: 30.0,
        omega_r_radps: 83.0,
        valid: InsValid::ALL,
        ..InsSample::default()
    };
    let state = VehicleState {
        header: Header::new(Source::Estimator, k, t),
        speed_mps: 30.0,
        s_m: 100.0 + k as f64,
        ins_stamp_ns: t,
        ins_seq: k,
        validity: StateValidity::Valid.into(),
        ..VehicleState::default()
    };
    let mut plan = Plan {
        header: Header::new(Source::Controller, k, t),
        state_seq: k,
        ins_stamp_ns: t,
        s0_m: 100.0,
        ds_m: 3.0,
        n_nodes: shared_types::N_NODES_MAX as u32,
        status: PlanStatus::Converged.into(),
        ..Plan::default()
    };
    for (j, (u, x)) in plan.controls.iter_mut().zip(&mut plan.states).enumerate() {
        *u = [0.001 * j as f64, 10.0 * k as f64, -(j as f64)];
        *x = [j as f64; 8];
    }
    let mut cmd = ActuatorCommand {
        header: Header::new(Source::Actuator, k, t),
        delta_rad: 0.01 * k as f64,
        tau_brake_f_nm: -50.0,
        plan_seq: k,
        mode: CommandMode::Tracking.into(),
        ..ActuatorCommand::default()
    };
    cmd.set_tau_comb_r(-300.0);
    let health = Health {
        header: Header::new(Source::Controller, k, t),
        ticks: 10 * k,
        misses: k,
        pid: std::process::id(),
        state: HealthState::Running.into(),
        ..Health::default()
    };
    (ins, state, plan, cmd, health)
}

fn collect<M: Message + PartialEq>(sub: &Sub<M>, got: &mut Vec<M>) {
    ipc::receive_all(sub, |m: M| got.push(m)).unwrap();
}

#[test]
fn every_message_type_round_trips_through_another_process() {
    if std::env::var(ENV).is_ok() {
        return;
    }
    let prefix = format!("ramp-test/{}/echo", std::process::id());
    let node = node("echo_parent");
    let (a, b) = (names(&prefix, "out"), names(&prefix, "back"));
    let (p1, s1) = (
        publisher::<InsSample>(&node, &a),
        sub::<InsSample>(&node, &b),
    );
    let (p2, s2) = (
        publisher::<VehicleState>(&node, &a),
        sub::<VehicleState>(&node, &b),
    );
    let (p3, s3) = (publisher::<Plan>(&node, &a), sub::<Plan>(&node, &b));
    let (p4, s4) = (
        publisher::<ActuatorCommand>(&node, &a),
        sub::<ActuatorCommand>(&node, &b),
    );
    let (p5, s5) = (publisher::<Health>(&node, &a), sub::<Health>(&node, &b));

    let mut child = Command::new(std::env::current_exe().unwrap())
        .args([
            "--exact",
            "echo_child",
            "--nocapture",
            "--test-threads",
            "1",
        ])
        .env(ENV, &prefix)
        .stdout(Stdio::null())
        .spawn()
        .unwrap();
    // Wait until the echo process subscribes to every service (the slowest: the last one).
    let factory = a.open_or_create::<Health, _>(&node).unwrap();
    let started = Instant::now();
    while factory.dynamic_config().number_of_subscribers() == 0 {
        assert!(
            started.elapsed() < Duration::from_secs(20),
            "echo never subscribed"
        );
        std::thread::sleep(Duration::from_millis(10));
    }
    // And publishes back on every one.
    let back = b.open_or_create::<Health, _>(&node).unwrap();
    while back.dynamic_config().number_of_publishers() == 0 {
        assert!(
            started.elapsed() < Duration::from_secs(20),
            "echo never published"
        );
        std::thread::sleep(Duration::from_millis(10));
    }

    let sent: Vec<_> = (1..=COUNT as u64).map(messages).collect();
    for (ins, state, plan, cmd, health) in &sent {
        ipc::publish(&p1, ins).unwrap();
        ipc::publish(&p2, state).unwrap();
        ipc::publish(&p3, plan).unwrap();
        ipc::publish(&p4, cmd).unwrap();
        ipc::publish(&p5, health).unwrap();
    }
    let (mut g1, mut g2, mut g3, mut g4, mut g5) = (vec![], vec![], vec![], vec![], vec![]);
    let started = Instant::now();
    while g1.len() + g2.len() + g3.len() + g4.len() + g5.len() < 5 * COUNT
        && started.elapsed() < Duration::from_secs(20)
    {
        collect(&s1, &mut g1);
        collect(&s2, &mut g2);
        collect(&s3, &mut g3);
        collect(&s4, &mut g4);
        collect(&s5, &mut g5);
        std::thread::sleep(Duration::from_millis(1));
    }
    let status = child.wait().unwrap();
    assert!(status.success(), "the echo process failed");
    let want = |f: fn(&(InsSample, VehicleState, Plan, ActuatorCommand, Health)) -> u64| {
        sent.iter().map(f).collect::<Vec<_>>()
    };
    assert_eq!(g1, sent.iter().map(|m| m.0).collect::<Vec<_>>());
    assert_eq!(g2, sent.iter().map(|m| m.1).collect::<Vec<_>>());
    assert_eq!(g3, sent.iter().map(|m| m.2).collect::<Vec<_>>());
    assert_eq!(g4, sent.iter().map(|m| m.3).collect::<Vec<_>>());
    assert_eq!(g5, sent.iter().map(|m| m.4).collect::<Vec<_>>());
    assert_eq!(
        g3.iter().map(|p| p.header.seq).collect::<Vec<_>>(),
        want(|m| m.2.header.seq)
    );
    for m in &g1 {
        assert_eq!(m.validate(), Ok(()));
    }
    for m in &g2 {
        assert_eq!(m.validate(), Ok(()));
    }
    for m in &g3 {
        assert_eq!(m.validate(), Ok(()));
    }
    for m in &g4 {
        assert_eq!(m.validate(), Ok(()));
    }
    for m in &g5 {
        assert_eq!(m.validate(), Ok(()));
    }
}
