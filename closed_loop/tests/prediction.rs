//! The risk-averse MPC's preparation predicts the state of the next tick, and the tick
//! measures how far the car ended up from it (`Plan::prediction_error`). In the dry the
//! nominal model is the car's, so the plan run under its feedback law
//! (`Prediction::Tracked`) must find the car where it goes; the plan's own states
//! (`Prediction::Plan`) miss where a short SQP step left the plan inconsistent with the
//! dynamics (docs/mpc.md, "Predicting the next tick").

use closed_loop::experiment::Lab;
use closed_loop::{ControllerKind, ControllerSpec, Outcome, RunResult, RunSpec, controllers, run};
use controller::spec::Prediction;
use model::VehicleConfig;
use model::scenario::Scenario;

/// The first 5 s of the dry lap from the default start, through turn 2 (the corner where the
/// plan's own states missed by up to 0.14 in a traced lap).
fn dry_stretch(prediction: Prediction) -> RunResult {
    let lab = Lab::builtin(VehicleConfig::builtin()).unwrap();
    let mut spec = ControllerSpec::new(ControllerKind::RiskAverse);
    spec.prediction = prediction;
    let reference = lab.reference(spec.mpc.planning_margin_m).unwrap();
    let mut planner = controllers::build(&spec, &lab.vehicle, &lab.tires, &reference).unwrap();
    let scenario = Scenario::resolve("dry", lab.world.track.lap_length()).unwrap();
    let mut run_spec = RunSpec::new(scenario, 1, ControllerKind::RiskAverse.default_rate_hz());
    run_spec.trace_every_ms = 0;
    run_spec.max_time_s = 5.0;
    let result = run(&lab.world, &run_spec, planner.as_mut()).unwrap();
    assert!(
        matches!(result.outcome, Outcome::TimedOut { .. }),
        "{prediction:?}: {:?}",
        result.outcome
    );
    result
}

#[test]
fn in_the_dry_the_tracked_plan_predicts_where_the_car_goes() {
    let tracked = dry_stretch(Prediction::Tracked).ticks;
    let states = dry_stretch(Prediction::Plan).ticks;
    println!(
        "prediction error p50 / p99 / max: tracked {:?}, the plan's states {:?}; ticks on the \
         prepared QP {} and {} of {}",
        tracked.prediction_error,
        states.prediction_error,
        tracked.prepared_qp,
        states.prepared_qp,
        tracked.ticks
    );
    // every tick after the first was prepared
    assert!(tracked.ticks >= 90, "{tracked:?}");
    let e = tracked.prediction_error;
    assert!(e.max > 0.0 && e.p99 < 0.03 && e.max < 0.06, "{e:?}");
    assert!(
        e.max < 0.5 * states.prediction_error.max,
        "tracked {e:?} against the plan's states {:?}",
        states.prediction_error
    );
    // so every tick after the first solves the QP its preparation linearized (within the
    // risk-averse MPC's 0.1)
    assert_eq!(tracked.prepared_qp, tracked.ticks - 1, "{tracked:?}");
    assert!(states.prepared_qp < tracked.prepared_qp);
}
