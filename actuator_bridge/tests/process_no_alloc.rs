//! The `actuator_bridge` process loop body (`ActuatorProcess::step_now`: plan and state
//! intake, interpolation, publish, spans) allocates nothing of its own over thousands of
//! steady-state iterations; the only allocations are iceoryx2's, exactly
//! `IPC_ALLOCATIONS_PER_LOAN` per published command. A harness on another node plays the
//! controller and the estimator; its allocations are not counted.

use std::sync::Arc;

use actuator_bridge::process::{ActuatorProcess, METRICS};
use actuator_bridge::{Actuator, ActuatorSettings};
use latency::{Histograms, SpanLatencyLayer};
use rt_process::ipc;
use shared_types::rt::{IPC_ALLOCATIONS_PER_LOAN, now_ns};
use shared_types::{
    ActuatorCommand, CommandMode, Header, Plan, PlanStatus, ServiceNames, Source, StateValidity,
    VehicleState,
};
use tracing_subscriber::layer::SubscriberExt;

#[global_allocator]
static GLOBAL: alloc_counter::Counting = alloc_counter::Counting;

fn plan(seq: u64, s0: f64, ins_stamp_ns: u64) -> Plan {
    let mut p = Plan {
        header: Header::new(Source::Controller, seq, ins_stamp_ns + 1),
        state_seq: seq,
        ins_stamp_ns,
        s0_m: s0,
        ds_m: 3.0,
        n_nodes: 33,
        status: PlanStatus::IterationLimit.into(),
        ..Plan::default()
    };
    for (k, u) in p.controls.iter_mut().take(33).enumerate() {
        *u = [0.01 * (k as f64 * 0.1).sin(), 500.0, -100.0];
    }
    p
}

fn state(seq: u64, s: f64, ins_stamp_ns: u64) -> VehicleState {
    VehicleState {
        header: Header::new(Source::Estimator, seq, ins_stamp_ns + 1),
        speed_mps: 30.0,
        omega_r_radps: 30.0 / 0.36,
        s_m: s,
        ins_stamp_ns,
        ins_seq: seq,
        validity: StateValidity::Valid.into(),
        ..VehicleState::default()
    }
}

#[test]
fn actuator_loop_allocates_only_iceoryx2_loans() {
    let config = ipc::config("ramp_test_").unwrap();
    let names =
        ServiceNames::with_prefix(&format!("ramp-test/{}/act-alloc", std::process::id())).unwrap();
    let (node, _) = ipc::create_node("act_under_test", &config).unwrap();
    let (harness, _) = ipc::create_node("act_harness", &config).unwrap();
    let hist = Arc::new(Histograms::new(METRICS));
    let actuator = Actuator::new(ActuatorSettings::default()).unwrap();
    let mut process =
        ActuatorProcess::new(&node, &names, actuator, 1_000_000, Arc::clone(&hist)).unwrap();
    let plan_pub = names
        .open_or_create::<Plan, _>(&harness)
        .unwrap()
        .publisher_builder()
        .create()
        .unwrap();
    let state_pub = names
        .open_or_create::<VehicleState, _>(&harness)
        .unwrap()
        .publisher_builder()
        .create()
        .unwrap();
    let cmd_sub = names
        .open_or_create::<ActuatorCommand, _>(&harness)
        .unwrap()
        .subscriber_builder()
        .buffer_size(8)
        .create()
        .unwrap();

    let subscriber = tracing_subscriber::registry().with(SpanLatencyLayer::new(Arc::clone(&hist)));
    tracing::subscriber::with_default(subscriber, || {
        let n = 5000u64;
        let warm = 100;
        let (mut allocations, mut published, mut tracking, mut health) = (0, 0, 0, 0);
        process.start_clock();
        for k in 0..n {
            let s = 100.0 + 0.03 * k as f64;
            if k % 4 == 0 {
                ipc::publish(&state_pub, &state(k / 4 + 1, s, now_ns())).unwrap();
            }
            if k % 10 == 0 {
                ipc::publish(&plan_pub, &plan(k / 10 + 1, s, now_ns())).unwrap();
            }
            let h = process.health_published();
            let (sent, a) = alloc_counter::count(|| process.step_now().unwrap());
            assert!(sent);
            if k >= warm {
                allocations += a as u64;
                published += 1;
                health += process.health_published() - h;
            }
            ipc::receive_all(&cmd_sub, |c: ActuatorCommand| {
                assert_eq!(c.validate(), Ok(()));
                if c.mode() == Ok(CommandMode::Tracking) {
                    tracking += 1;
                }
            })
            .unwrap();
        }
        assert_eq!(
            allocations,
            (published + health) * IPC_ALLOCATIONS_PER_LOAN,
            "allocations in {published} steady-state iterations ({health} health reports)"
        );
        assert!(process.health_published() >= 1);
        assert_eq!(tracking, n, "every command tracks a fresh plan");
        assert_eq!(process.stats().plans, n / 10);
        assert_eq!(process.stats().plans_rejected, 0);
    });
    assert_eq!(hist.count(hist.id("e2e.ins_to_command").unwrap()), 500);
    assert_eq!(hist.count(hist.id("interpolate").unwrap()), 5000);
}
