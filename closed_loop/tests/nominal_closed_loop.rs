//! The nominal MPC in the lock-step closed loop: it races the dry oval at the racing line's
//! pace without drifting (its spin on the wet patch is in `paper_result.rs`).

use closed_loop::{ControllerKind, ControllerSpec, Outcome, RunSpec, World, controllers, run};
use controller::reference::ReferenceFile;
use model::scenario::Scenario;
use model::{TireSets, VehicleConfig};

fn world_and_planner() -> (World, Box<dyn controller::planner::Planner>) {
    let vehicle = VehicleConfig::builtin();
    let tires = TireSets::builtin();
    let spec = ControllerSpec::new(ControllerKind::Nominal);
    let file = ReferenceFile::builtin();
    let reference = file
        .reference("builtin", spec.mpc.planning_margin_m)
        .unwrap();
    let world = World::new(
        vehicle,
        tires.nominal,
        reference.clone(),
        file.path("builtin").unwrap(),
    );
    let planner = controllers::build(&spec, &vehicle, &tires, &reference).unwrap();
    (world, planner)
}

#[test]
fn nominal_mpc_laps_the_dry_oval_at_the_racing_line_pace() {
    let (world, mut planner) = world_and_planner();
    let dry = Scenario::resolve("dry", world.track.lap_length()).unwrap();
    let r = run(&world, &RunSpec::new(dry, 1, 100.0), planner.as_mut()).unwrap();
    assert_eq!(r.outcome, Outcome::Completed, "{r:?}");
    assert_eq!(r.lap_times_s.len(), 1);
    // The offline racing line laps in 21.82 s; the closed loop follows it closely.
    let lap = r.lap_times_s[0];
    assert!((21.0..23.0).contains(&lap), "lap time {lap}");
    // No drift: the sideslip stays near the adhering line's (≤ 0.06 rad).
    assert!(
        r.max_abs_beta_rad < 0.12,
        "max |beta| {}",
        r.max_abs_beta_rad
    );
    assert!(r.min_margin_m > 0.0, "margin {}", r.min_margin_m);
    assert_eq!(r.ticks.fresh, r.ticks.ticks, "every tick planned");
    assert!(r.top_speed_mps > 35.0);
}

#[test]
fn bad_controller_names_and_specs_are_clear_errors() {
    let e = "fast".parse::<ControllerKind>().unwrap_err().to_string();
    assert!(e.contains("fast") && e.contains("risk-averse"), "{e}");
    let (world, mut planner) = world_and_planner();
    let dry = Scenario::resolve("dry", world.track.lap_length()).unwrap();
    let mut spec = RunSpec::new(dry, 1, 100.0);
    spec.controller_period_ns = 1_500_000;
    let e = run(&world, &spec, planner.as_mut())
        .unwrap_err()
        .to_string();
    assert!(e.contains("whole milliseconds"), "{e}");
}

#[test]
fn backends_are_chosen_by_name_and_both_plan_the_same_first_move() {
    use closed_loop::BackendKind;
    let e = "osqp".parse::<BackendKind>().unwrap_err().to_string();
    assert!(
        e.contains("osqp") && e.contains("condensed-ipm") && e.contains("clarabel"),
        "{e}"
    );
    let vehicle = VehicleConfig::builtin();
    let tires = TireSets::builtin();
    let file = ReferenceFile::builtin();
    let mut plans = Vec::new();
    for backend in [BackendKind::CondensedIpm, BackendKind::Clarabel] {
        let mut spec = ControllerSpec::new(ControllerKind::Nominal);
        spec.backend = backend;
        let reference = file
            .reference("builtin", spec.mpc.planning_margin_m)
            .unwrap();
        let mut p = controllers::build(&spec, &vehicle, &tires, &reference).unwrap();
        let mut x = reference.at(80.0).x;
        x[model::vehicle::ix::T] = 80.0;
        plans.push(p.prime(&x, 50).clone());
    }
    let (a, b) = (&plans[0], &plans[1]);
    assert!(a.status.is_fresh() && b.status.is_fresh());
    for k in 0..a.u.len() {
        assert!((a.u[k][0] - b.u[k][0]).abs() < 1e-3, "node {k} steering");
        assert!((a.u[k][1] - b.u[k][1]).abs() < 5.0, "node {k} rear torque");
    }
}
