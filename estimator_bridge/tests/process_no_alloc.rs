//! The `estimator_bridge` process loop (`EstimatorProcess::iterate`: listener wake-up,
//! receive, estimate, publish, notify, spans) allocates nothing of its own over thousands of
//! steady-state iterations; the only allocations are iceoryx2's, exactly
//! `IPC_ALLOCATIONS_PER_LOAN` per published state. A harness on another node of the same
//! process plays the plant (publishes INS samples and notifies) and the controller (drains
//! the states); its allocations are not counted (the counter is per thread and counts only
//! around `iterate`).

mod common;

use std::sync::Arc;
use std::time::Duration;

use estimator_bridge::process::{EstimatorProcess, METRICS};
use estimator_bridge::{Estimator, EstimatorSettings};
use latency::{Histograms, SpanLatencyLayer};
use rt_process::ipc;
use shared_types::rt::{IPC_ALLOCATIONS_PER_LOAN, now_ns};
use shared_types::{InsSample, ServiceKind, ServiceNames, VehicleState};
use tracing_subscriber::layer::SubscriberExt;

#[global_allocator]
static GLOBAL: alloc_counter::Counting = alloc_counter::Counting;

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
    let ins_pub = names
        .open_or_create::<InsSample, _>(&harness)
        .unwrap()
        .publisher_builder()
        .create()
        .unwrap();
    let ins_notify = ipc::open_event(&harness, &names, ServiceKind::Ins)
        .unwrap()
        .notifier_builder()
        .create()
        .unwrap();
    let state_sub = names
        .open_or_create::<VehicleState, _>(&harness)
        .unwrap()
        .subscriber_builder()
        .buffer_size(8)
        .create()
        .unwrap();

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
