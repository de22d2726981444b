//! The plant simulator process loop body (`PlantProcess::step_once`: command intake, RK4
//! step, INS publish and notify every 4th step, spans, bookkeeping) allocates nothing of its
//! own over thousands of steady-state steps; the only allocations are iceoryx2's, exactly
//! `IPC_ALLOCATIONS_PER_LOAN` per published INS sample. A harness on another node plays the
//! actuator and the estimator; its allocations are not counted.

use std::sync::Arc;

use latency::{Histograms, SpanLatencyLayer};
use model::scenario::Scenario;
use model::track::Track;
use model::{TireSets, VehicleConfig};
use plant::process::{METRICS, PlantProcess, PlantRun};
use plant::{CarState, Ins, InsNoise, Plant, PlantSettings};
use rt_process::ipc;
use shared_types::rt::{IPC_ALLOCATIONS_PER_LOAN, now_ns};
use shared_types::{ActuatorCommand, CommandMode, Header, InsSample, ServiceNames, Source};
use tracing_subscriber::layer::SubscriberExt;

#[global_allocator]
static GLOBAL: alloc_counter::Counting = alloc_counter::Counting;

#[test]
fn plant_loop_allocates_only_iceoryx2_loans() {
    let config = ipc::config("ramp_test_").unwrap();
    let names = ServiceNames::with_prefix(&format!("ramp-test/{}/plant-alloc", std::process::id()))
        .unwrap();
    let (node, _) = ipc::create_node("plant_under_test", &config).unwrap();
    let (harness, _) = ipc::create_node("plant_harness", &config).unwrap();
    let hist = Arc::new(Histograms::new(METRICS));
    let track = Track::oval();
    let lap = track.lap_length();
    let vehicle = VehicleConfig::builtin();
    let start = CarState::free_rolling(track.centerline.pose(0.0, 0.0), 20.0, vehicle.chassis.r_w);
    let plant = Plant::new(
        &vehicle,
        TireSets::builtin().nominal,
        track,
        Scenario::resolve("dry", lap).unwrap(),
        PlantSettings::default(),
        start,
    )
    .unwrap();
    let run = PlantRun {
        laps: 1,
        max_time_s: 100.0,
        ins_every: 4,
        step_ns: 1_000_000,
        command_timeout_ns: 50_000_000,
    };
    let mut process = PlantProcess::new(
        &node,
        &names,
        plant,
        Ins::new(InsNoise::default(), 0),
        run,
        Arc::clone(&hist),
    )
    .unwrap();
    let cmd_pub = names
        .open_or_create::<ActuatorCommand, _>(&harness)
        .unwrap()
        .publisher_builder()
        .create()
        .unwrap();
    let ins_sub = names
        .open_or_create::<InsSample, _>(&harness)
        .unwrap()
        .subscriber_builder()
        .buffer_size(8)
        .create()
        .unwrap();

    let subscriber = tracing_subscriber::registry().with(SpanLatencyLayer::new(Arc::clone(&hist)));
    tracing::subscriber::with_default(subscriber, || {
        let n = 4000u64;
        let warm = 100;
        let (mut allocations, mut steady_steps, mut samples, mut health) = (0, 0, 0u64, 0);
        for k in 0..n {
            let mut cmd = ActuatorCommand {
                header: Header::new(Source::Actuator, k + 1, now_ns()),
                mode: CommandMode::Tracking.into(),
                ..ActuatorCommand::default()
            };
            cmd.set_tau_comb_r(200.0);
            ipc::publish(&cmd_pub, &cmd).unwrap();
            let h = process.health_published();
            let (end, a) = alloc_counter::count(|| process.step_once(now_ns()).unwrap());
            assert_eq!(end, None, "the run goes on");
            if k >= warm {
                allocations += a as u64;
                steady_steps += 1;
                health += process.health_published() - h;
            }
            samples += ipc::receive_all(&ins_sub, |s: InsSample| {
                assert_eq!(s.validate(), Ok(()));
            })
            .unwrap() as u64;
        }
        assert_eq!(samples, n / 4, "an INS sample every 4th step");
        assert_eq!(
            allocations,
            (steady_steps / 4 + health) * IPC_ALLOCATIONS_PER_LOAN,
            "allocations in {steady_steps} steady-state steps ({health} health reports)"
        );
        assert!(process.health_published() >= 1);
        assert_eq!(process.outcome().mode_steps[0], n);
    });
    assert_eq!(hist.count(hist.id("integrate").unwrap()), 4000);
    assert_eq!(hist.count(hist.id("ipc.command").unwrap()), 4000);
}
