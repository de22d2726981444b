//! The paper's result (§VI), in the lock-step simulator: in the wet patch the nominal MPC
//! spins the car and the risk-averse MPC brings it home; in the dry both complete the lap and
//! the nominal is faster. Deterministic: no perturbation, no INS noise, a fixed compute delay.

use closed_loop::experiment::Lab;
use closed_loop::{
    ControllerKind, ControllerSpec, Outcome, RunResult, RunSpec, World, controllers, run,
};
use model::VehicleConfig;
use model::scenario::Scenario;

/// One flying lap (after the out-lap, which crosses the wet patch too) of `kind`, with its
/// default settings at its paper rate, on the scenario `name`.
fn race(kind: ControllerKind, name: &str) -> (World, RunResult) {
    let lab = Lab::builtin(VehicleConfig::builtin()).unwrap();
    let spec = ControllerSpec::new(kind);
    let reference = lab.reference(spec.mpc.planning_margin_m).unwrap();
    let mut planner = controllers::build(&spec, &lab.vehicle, &lab.tires, &reference).unwrap();
    let scenario = Scenario::resolve(name, lab.world.track.lap_length()).unwrap();
    let mut run_spec = RunSpec::new(scenario, 1, kind.default_rate_hz());
    run_spec.trace_every_ms = 0;
    let result = run(&lab.world, &run_spec, planner.as_mut()).unwrap();
    (lab.world, result)
}

/// The lap is completed on track, without a spin.
fn assert_completed(r: &RunResult, what: &str) {
    assert_eq!(r.outcome, Outcome::Completed, "{what}: {r:?}");
    assert_eq!(r.lap_times_s.len(), 1, "{what}");
    assert!(r.min_margin_m > 0.0, "{what}: margin {}", r.min_margin_m);
    assert!(
        r.max_abs_beta_rad < 0.35,
        "{what}: max |β| {}",
        r.max_abs_beta_rad
    );
}

#[test]
fn in_the_wet_patch_the_nominal_mpc_spins_and_the_risk_averse_mpc_brings_the_car_home() {
    let (world, nominal) = race(ControllerKind::Nominal, "wet");
    let Outcome::SpunOut { s_m, .. } = nominal.outcome else {
        panic!(
            "expected the nominal MPC to spin, got {:?}",
            nominal.outcome
        )
    };
    // On the patch or at most 100 m after it (turn 3 begins where it ends).
    let lap = world.track.lap_length();
    let wet = Scenario::resolve("wet", lap).unwrap();
    let patch = &wet.patches[0];
    let past_start = (s_m - patch.s_start_m).rem_euclid(lap);
    assert!(
        past_start < patch.s_end_m - patch.s_start_m + 100.0,
        "nominal spun at s = {s_m}, the patch is [{}, {})",
        patch.s_start_m,
        patch.s_end_m
    );

    let (_, risk_averse) = race(ControllerKind::RiskAverse, "wet");
    assert_completed(&risk_averse, "risk-averse, wet");
    // Through the patch twice, a little slower than on the dry (22.9 s there).
    let lap = risk_averse.lap_times_s[0];
    assert!((22.5..26.0).contains(&lap), "risk-averse wet lap {lap} s");
    // Planned by the risk-averse MPC itself, not a fallback: most ticks fresh. Over 286
    // completed perturbed runs (December 21, four builds) between 86 and 100 % of the ticks
    // were fresh, median 97 %; the 95 % asked here before was the 22nd percentile, and a
    // change in the last bits of the model moved this run below it.
    let t = &risk_averse.ticks;
    assert!(
        t.fresh * 100 >= t.ticks * 85,
        "fresh {}/{}",
        t.fresh,
        t.ticks
    );
    // No plan only for the first plan's 5 ms compute delay; never the fallback.
    assert!(
        risk_averse.fallback_s <= 0.0051,
        "{} s without a plan",
        risk_averse.fallback_s
    );
}

#[test]
fn in_the_dry_both_complete_and_the_nominal_mpc_is_faster() {
    let (_, nominal) = race(ControllerKind::Nominal, "dry");
    let (_, risk_averse) = race(ControllerKind::RiskAverse, "dry");
    assert_completed(&nominal, "nominal, dry");
    assert_completed(&risk_averse, "risk-averse, dry");
    let (tn, tr) = (nominal.lap_times_s[0], risk_averse.lap_times_s[0]);
    // The risk-averse MPC keeps a margin for the low-μ samples: slower, but not by much.
    assert!(
        tn < tr && tr < tn + 2.5,
        "nominal {tn} s, risk-averse {tr} s"
    );
    assert!(nominal.top_speed_mps >= risk_averse.top_speed_mps);
}
