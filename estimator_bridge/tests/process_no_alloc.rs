//! The `estimator_bridge` process loop (`EstimatorProcess::iterate`: listener wake-up,
//! receive, estimate, publish, notify, spans) allocates nothing of its own over thousands of
//! steady-state iterations; the only allocations are iceoryx2's, exactly
//! `IPC_ALLOCATIONS_PER_LOAN` per published state. A harness on another node of the same
//! process plays the plant (publishes INS samples and notifies) and the controller (drains
//! the states); its allocations are not counted (the counter is per thread and counts only
//! around `iterate`). With a fault plan active (every kind of INS fault in turn) the loop
//! allocates no more.

mod common;

use std::sync::Arc;
use std::time::Duration;

use estimator_bridge::process::{EstimatorProcess, METRICS};
use estimator_bridge::{Estimator, EstimatorSettings};
use faults::{At, FaultPlan, Injector, InsFault, InsFaultKind};
use latency::{Histograms, SpanLatencyLayer};
use rt_process::ipc;
use shared_types::rt::{IPC_ALLOCATIONS_PER_LOAN, now_ns};
use shared_types::{InsSample, ServiceKind, ServiceNames, VehicleState};
use tracing_subscriber::layer::SubscriberExt;

#[global_allocator]
static GLOBAL: alloc_counter::Counting = alloc_counter::Counting;

/// The harness's ports: the INS publisher and its notifier (the plant's side), the state
/// subscriber (the controller's side).
fn harness_ports(
    harness: &ipc::IpcNode,
    names: &ServiceNames,
) -> (ipc::Pub<InsSample>, ipc::Notifier, ipc::Sub<VehicleState>) {
    let ins_pub = names
        .open_or_create::<InsSample, _>(harness)
        .unwrap()
        .publisher_builder()
        .create()
        .unwrap();
    let ins_notify = ipc::open_event(harness, names, ServiceKind::Ins)
        .unwrap()
        .notifier_builder()
        .create()
        .unwrap();
    let state_sub = names
        .open_or_create::<VehicleState, _>(harness)
        .unwrap()
        .subscriber_builder()
        .buffer_size(8)
        .create()
        .unwrap();
    (ins_pub, ins_notify, state_sub)
}

#[test]
fn estimator_loop_allocates_only_iceoryx2_loans() {
    let config = ipc::config("ramp_test_").unwrap();
    let names =
        ServiceNames::with_prefix(&format!("ramp-test/{}/est-alloc", std::process::id())).unwrap();
    let (node, _) = ipc::create_node("est_under_test", &config).unwrap();
    let (harness, _) = ipc::create_node("est_harness", &config).unwrap();
    let hist = Arc::new(Histograms::new(METRICS));
    let path = common::oval();
    let lap = path.length();
    let estimator = Estimator::new(path.clone(), EstimatorSettings::default()).unwrap();
    let mut process = EstimatorProcess::new(
        &node,
        &names,
        estimator,
        Duration::from_millis(100),
        Arc::clone(&hist),
    )
    .unwrap();
    let (ins_pub, ins_notify, state_sub) = harness_ports(&harness, &names);

    let subscriber = tracing_subscriber::registry().with(SpanLatencyLayer::new(Arc::clone(&hist)));
    tracing::subscriber::with_default(subscriber, || {
        let t0 = now_ns();
        let n = 3000u64;
        let (mut allocations, mut published, mut received, mut health) = (0, 0, 0, 0);
        for k in 0..n {
            let (ins, _) = common::synthetic(&path, k, 30.0, lap - 30.0, t0);
            ipc::publish(&ins_pub, &ins).unwrap();
            ins_notify.notify().unwrap();
            let h = process.health_published();
            let (r, a) = alloc_counter::count(|| process.iterate().unwrap());
            if k >= 100 {
                allocations += a as u64;
                published += r;
                health += process.health_published() - h;
            }
            received += ipc::receive_all(&state_sub, |s: VehicleState| {
                assert_eq!(s.validate(), Ok(()));
            })
            .unwrap();
        }
        assert_eq!(received as u64, n, "one state per INS sample");
        assert_eq!(published, n - 100);
        assert_eq!(
            allocations,
            (published + health) * IPC_ALLOCATIONS_PER_LOAN,
            "allocations in {published} steady-state iterations ({health} health reports)"
        );
        assert!(
            process.health_published() >= 1,
            "a health report at the first wake-up"
        );
        assert_eq!(process.stats().rejected, 0);
        assert!(process.estimator().lap() >= 1, "crossed the line");
    });
    let ipc_ins = hist.id("ipc.ins").unwrap();
    assert_eq!(hist.count(ipc_ins), 3000);
    assert_eq!(hist.count(hist.id("estimate").unwrap()), 3000);
}

#[test]
fn estimator_loop_with_ins_faults_allocates_only_iceoryx2_loans() {
    let config = ipc::config("ramp_test_").unwrap();
    let names = ServiceNames::with_prefix(&format!(
        "ramp-test/{}/est-alloc-faults",
        std::process::id()
    ))
    .unwrap();
    let (node, _) = ipc::create_node("est_faults_under_test", &config).unwrap();
    let (harness, _) = ipc::create_node("est_faults_harness", &config).unwrap();
    let hist = Arc::new(Histograms::new(METRICS));
    let path = common::oval();
    let lap = path.length();
    // From 30 m before the line at 30 m/s (0.12 m a sample): a window of each kind every
    // 10 m after the line, 20 ms of wall time each (the harness paces the samples 1 ms apart).
    let kinds = [
        InsFaultKind::Dropout,
        InsFaultKind::Nan,
        InsFaultKind::Garbage,
        InsFaultKind::Jump { offset_m: 5.0 },
        InsFaultKind::OutOfOrder { back_ms: 50.0 },
    ];
    let plan = FaultPlan {
        seed: 9,
        estimator: kinds
            .iter()
            .enumerate()
            .map(|(i, &kind)| InsFault {
                kind,
                at: At {
                    t_s: None,
                    s_m: Some(10.0 * (i + 1) as f64),
                },
                duration_s: 0.02,
            })
            .collect(),
        ..FaultPlan::none()
    };
    let estimator = Estimator::new(path.clone(), EstimatorSettings::default()).unwrap();
    let mut process = EstimatorProcess::new(
        &node,
        &names,
        estimator,
        Duration::from_millis(100),
        Arc::clone(&hist),
    )
    .unwrap()
    .with_faults(Injector::new(&plan, lap).unwrap());
    let (ins_pub, ins_notify, state_sub) = harness_ports(&harness, &names);

    let subscriber = tracing_subscriber::registry().with(SpanLatencyLayer::new(Arc::clone(&hist)));
    tracing::subscriber::with_default(subscriber, || {
        let t0 = now_ns();
        let n = 1000u64;
        let (mut allocations, mut published, mut health) = (0, 0, 0);
        for k in 0..n {
            let (ins, _) = common::synthetic(&path, k, 30.0, lap - 30.0, t0);
            std::thread::sleep(Duration::from_millis(1));
            ipc::publish(&ins_pub, &ins).unwrap();
            ins_notify.notify().unwrap();
            let h = process.health_published();
            let (r, a) = alloc_counter::count(|| process.iterate().unwrap());
            if k >= 100 {
                allocations += a as u64;
                published += r;
                health += process.health_published() - h;
            }
            ipc::receive_all(&state_sub, |s: VehicleState| {
                assert_eq!(s.validate(), Ok(()));
            })
            .unwrap();
        }
        let f = process.fault_stats().expect("faults active");
        eprintln!("{f:?}, {:?}", process.stats());
        assert!(f.ins_dropped >= 10, "{f:?}");
        assert!(f.ins_corrupted >= 40, "{f:?}");
        assert!(
            f.corrupted_rejected >= 20,
            "NaN and garbage at least: {f:?}"
        );
        assert_eq!(
            f.corrupted_rejected + f.corrupted_accepted,
            f.ins_corrupted,
            "{f:?}"
        );
        assert_eq!(process.stats().rejected, f.corrupted_rejected, "{f:?}");
        assert_eq!(
            allocations,
            (published + health) * IPC_ALLOCATIONS_PER_LOAN,
            "allocations in {published} steady-state iterations ({health} health reports)"
        );
    });
}
