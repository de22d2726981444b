//! The `controller` process loop (`ControllerProcess::iterate`: listener wake-up, state
//! intake, one RTI tick with the condensed IPM, plan message, publish, the preparation of
//! the next tick, spans) allocates
//! nothing of its own over a thousand steady-state ticks; the only allocations are
//! iceoryx2's, exactly `IPC_ALLOCATIONS_PER_LOAN` per published plan. A harness on another
//! node plays the estimator (states along the racing line, notified) and the actuator (drains
//! the plans); its allocations are not counted. With a fault plan active (drops, a burst, a
//! stall, a kill and a cold restart) the loop allocates no more.

use std::sync::Arc;
use std::time::Duration;

use controller::process::{ControllerProcess, ControllerTiming, METRICS};
use controller::reference::ReferenceFile;
use controller::spec::{self, ControllerKind, ControllerSpec};
use faults::{At, Burst, FaultPlan, Injector, Kill, Stall};
use latency::{Histograms, SpanLatencyLayer};
use model::{TireSets, VehicleConfig};
use rt_process::ipc;
use shared_types::rt::{IPC_ALLOCATIONS_PER_LOAN, now_ns};
use shared_types::{Header, Plan, ServiceKind, ServiceNames, Source, StateValidity, VehicleState};
use tracing_subscriber::layer::SubscriberExt;

#[global_allocator]
static GLOBAL: alloc_counter::Counting = alloc_counter::Counting;

/// What a run of the loop under test counted after its warm-up.
struct Counted {
    allocations: u64,
    published: u64,
    received: u64,
    health: u64,
}

/// `n` states along the racing line from s = 300 m, 0.01 s apart in `s`, each published,
/// notified and followed by one `iterate` (a tick: the period is 1 ns); the allocations of
/// the iterations after the first `warm` are counted. With a fault plan the harness paces
/// the states 2 ms apart, so that the plan's windows (wall time) pass.
fn drive(name: &str, faults: Option<FaultPlan>, n: u64, warm: u64) -> (ControllerProcess, Counted) {
    let pace = faults.as_ref().map(|_| Duration::from_millis(2));
    let config = ipc::config("ramp_test_").unwrap();
    let names =
        ServiceNames::with_prefix(&format!("ramp-test/{}/{name}", std::process::id())).unwrap();
    let (node, _) = ipc::create_node("ctl_under_test", &config).unwrap();
    let (harness, _) = ipc::create_node("ctl_harness", &config).unwrap();
    let mut spec = ControllerSpec::new(ControllerKind::Nominal);
    // a preparation phase after every published plan, which must not allocate either
    spec.preparation_iterations = 1;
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
    if let Some(plan) = &faults {
        process = process.with_faults(Injector::new(plan, reference.lap_m()).unwrap());
    }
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
    let counted = tracing::subscriber::with_default(subscriber, || {
        let mut s = 300.0;
        let mut c = Counted {
            allocations: 0,
            published: 0,
            received: 0,
            health: 0,
        };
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
            if let Some(p) = pace {
                std::thread::sleep(p);
            }
            ipc::publish(&state_pub, &state).unwrap();
            notify.notify().unwrap();
            let h = process.health_published();
            let (sent, a) = alloc_counter::count(|| process.iterate().unwrap());
            if k >= warm {
                c.allocations += a as u64;
                c.published += u64::from(sent);
                c.health += process.health_published() - h;
            }
            c.received += ipc::receive_all(&plan_sub, |p: Plan| {
                assert_eq!(p.validate(), Ok(()));
            })
            .unwrap() as u64;
        }
        c
    });
    assert_eq!(
        hist.count(hist.id("tick").unwrap()),
        process.stats().ticks,
        "a span per tick"
    );
    assert_eq!(
        hist.count(hist.id("prepare").unwrap()),
        process.stats().published,
        "a preparation per published plan"
    );
    (process, counted)
}

#[test]
fn controller_loop_allocates_only_iceoryx2_loans() {
    let (n, warm) = (1100, 100);
    let (process, c) = drive("ctl-alloc", None, n, warm);
    assert!(process.primed());
    assert_eq!(c.published, n - warm, "a plan per state after warm-up");
    assert_eq!(
        c.received,
        n - 1,
        "the first state primes, every other ticks"
    );
    assert_eq!(
        c.allocations,
        (c.published + c.health) * IPC_ALLOCATIONS_PER_LOAN,
        "allocations in {} steady-state ticks ({} health reports)",
        c.published,
        c.health
    );
    assert!(c.health >= 1, "health reports at 10 Hz over the ticks");
    assert_eq!(process.stats().fresh, n - 1);
    assert_eq!(
        process.stats().prepared,
        n - 1,
        "every plan was followed by a preparation"
    );
    assert_eq!(process.stats().ticks, 1099);
    assert_eq!(process.fault_stats(), None);
}

#[test]
fn controller_loop_with_faults_allocates_only_iceoryx2_loans() {
    // The states advance ≈ 0.3 m each: s = 300 m to ≈ 630 m; the windows start by position.
    let at = |s_m| At {
        t_s: None,
        s_m: Some(s_m),
    };
    let mut plan = FaultPlan {
        seed: 5,
        ..FaultPlan::none()
    };
    plan.controller.drop_every = 7;
    plan.controller.drop_probability = 0.1;
    plan.controller.bursts.push(Burst {
        at: at(400.0),
        duration_s: 0.05,
    });
    plan.controller.stalls.push(Stall {
        at: at(450.0),
        delay_ms: 5.0,
    });
    plan.controller.kill = Some(Kill {
        at: at(500.0),
        restart_after_s: Some(0.1),
    });
    let (n, warm) = (1100, 100);
    let (process, c) = drive("ctl-alloc-faults", Some(plan), n, warm);
    let f = process.fault_stats().expect("faults active");
    assert!(f.ticks_dropped > 150, "{f:?}");
    assert_eq!((f.stalls, f.restarts), (1, 1), "{f:?}");
    assert!(f.stalled_ms >= 5.0, "{f:?}");
    assert!(c.published < n - warm - 150, "{}", c.published);
    assert_eq!(
        c.allocations,
        (c.published + c.health) * IPC_ALLOCATIONS_PER_LOAN,
        "allocations in {} steady-state ticks ({} health reports), faults {f:?}",
        c.published,
        c.health
    );
}
