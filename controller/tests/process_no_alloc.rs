//! The `controller` process loop (`ControllerProcess::iterate`: listener wake-up, state
//! intake, one RTI tick with the condensed IPM, plan message, publish, spans) allocates
//! nothing of its own over a thousand steady-state ticks; the only allocations are
//! iceoryx2's, exactly `IPC_ALLOCATIONS_PER_LOAN` per published plan. A harness on another
//! node plays the estimator (states along the racing line, notified) and the actuator (drains
//! the plans); its allocations are not counted.

use std::sync::Arc;
use std::time::Duration;

use controller::process::{ControllerProcess, ControllerTiming, METRICS};
use controller::reference::ReferenceFile;
use controller::spec::{self, ControllerKind, ControllerSpec};
use latency::{Histograms, SpanLatencyLayer};
use model::{TireSets, VehicleConfig};
use rt_process::ipc;
use shared_types::rt::{IPC_ALLOCATIONS_PER_LOAN, now_ns};
use shared_types::{Header, Plan, ServiceKind, ServiceNames, Source, StateValidity, VehicleState};
use tracing_subscriber::layer::SubscriberExt;

#[global_allocator]
static GLOBAL: alloc_counter::Counting = alloc_counter::Counting;

#[test]
fn controller_loop_allocates_only_iceoryx2_loans() {
    let config = ipc::config("ramp_test_").unwrap();
    let names =
        ServiceNames::with_prefix(&format!("ramp-test/{}/ctl-alloc", std::process::id())).unwrap();
    let (node, _) = ipc::create_node("ctl_under_test", &config).unwrap();
    let (harness, _) = ipc::create_node("ctl_harness", &config).unwrap();
    let spec = ControllerSpec::new(ControllerKind::Nominal);
    let file = ReferenceFile::builtin();
    let reference = file
        .reference("builtin", spec.mpc.planning_margin_m)
        .unwrap();
    let planner = spec::build(
        &spec,
        &VehicleConfig::builtin(),
        &TireSets::builtin(),
        &reference,
    )
    .unwrap();
    let hist = Arc::new(Histograms::new(METRICS));
    let timing = ControllerTiming {
        period_ns: 1,
        wake_timeout: Duration::from_millis(200),
        prime_iterations: 20,
        lap_m: reference.lap_m(),
    };
    let mut process =
        ControllerProcess::new(&node, &names, planner, timing, Arc::clone(&hist)).unwrap();
    let state_pub = names
        .open_or_create::<VehicleState, _>(&harness)
        .unwrap()
        .publisher_builder()
        .create()
        .unwrap();
    let notify = ipc::open_event(&harness, &names, ServiceKind::State)
        .unwrap()
        .notifier_builder()
        .create()
        .unwrap();
    let plan_sub = names
        .open_or_create::<Plan, _>(&harness)
        .unwrap()
        .subscriber_builder()
        .buffer_size(8)
        .create()
        .unwrap();

    let subscriber = tracing_subscriber::registry().with(SpanLatencyLayer::new(Arc::clone(&hist)));
    tracing::subscriber::with_default(subscriber, || {
        let n = 1100u64;
        let warm = 100;
        let mut s = 300.0;
        let (mut allocations, mut published, mut received, mut health) = (0, 0, 0, 0);
        for k in 0..n {
            let mut x = reference.at(s).x;
            x[7] = s;
            let stamp = now_ns();
            let mut state = VehicleState {
                header: Header::new(Source::Estimator, k + 1, stamp),
                ins_stamp_ns: stamp,
                ins_seq: k + 1,
                validity: StateValidity::Valid.into(),
                ..VehicleState::default()
            };
            state.set_from_array(&x);
            s += x[1] * 0.01;
            ipc::publish(&state_pub, &state).unwrap();
            notify.notify().unwrap();
            let h = process.health_published();
            let (sent, a) = alloc_counter::count(|| process.iterate().unwrap());
            if k >= warm {
                allocations += a as u64;
                published += u64::from(sent);
                health += process.health_published() - h;
            }
            received += ipc::receive_all(&plan_sub, |p: Plan| {
                assert_eq!(p.validate(), Ok(()));
            })
            .unwrap();
        }
        assert!(process.primed());
        assert_eq!(published, n - warm, "a plan per state after warm-up");
        assert_eq!(
            received as u64,
            n - 1,
            "the first state primes, every other ticks"
        );
        assert_eq!(
            allocations,
            (published + health) * IPC_ALLOCATIONS_PER_LOAN,
            "allocations in {published} steady-state ticks ({health} health reports)"
        );
        assert!(health >= 1, "health reports at 10 Hz over the ticks");
        assert_eq!(process.stats().fresh, n - 1);
    });
    assert_eq!(hist.count(hist.id("tick").unwrap()), 1099);
}
