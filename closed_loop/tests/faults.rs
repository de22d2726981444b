//! The fault matrix in the lock-step loop, nominal MPC on the dry oval (and the risk-averse
//! MPC on the wet one for random drops): each case asserts its outcome (on track, no spin,
//! fallback within its threshold, recovery), not just that nothing panicked. The runs are
//! short; see docs/faults.md for the full matrix.

use closed_loop::experiment::{ControllerConfig, Lab};
use closed_loop::fault_matrix::{Case, CaseResult, TURN2_ENTRY_S_M, Verdict, run_case};
use closed_loop::faults::{At, Burst, FaultPlan, InsFault, InsFaultKind, Kill};
use closed_loop::{ControllerKind, RunError, RunSpec, run};
use model::VehicleConfig;
use model::scenario::Scenario;

/// The actuator's expiry threshold [s] and period [s].
const EXPIRE_S: f64 = 0.4;
const ACTUATOR_PERIOD_S: f64 = 1e-3;

fn run_nominal_dry(
    name: &'static str,
    faults: FaultPlan,
    laps: u32,
    max_time_s: f64,
) -> CaseResult {
    run_on(
        ControllerKind::Nominal,
        "dry",
        name,
        faults,
        laps,
        max_time_s,
    )
}

fn run_on(
    kind: ControllerKind,
    scenario: &str,
    name: &'static str,
    faults: FaultPlan,
    laps: u32,
    max_time_s: f64,
) -> CaseResult {
    let lab = Lab::builtin(VehicleConfig::builtin()).unwrap();
    let scenario = Scenario::resolve(scenario, lab.world.track.lap_length()).unwrap();
    let controller = ControllerConfig::paper(kind);
    let case = Case {
        name,
        faults,
        laps,
        max_time_s,
    };
    run_case(&lab, &controller, &scenario, &case).unwrap()
}

fn ins_fault(kind: InsFaultKind, t_s: f64, duration_s: f64) -> FaultPlan {
    FaultPlan {
        seed: 3,
        estimator: vec![InsFault {
            kind,
            at: At::time(t_s),
            duration_s,
        }],
        ..FaultPlan::none()
    }
}

#[test]
fn thirty_percent_random_drops_still_complete_the_lap() {
    let mut faults = FaultPlan {
        seed: 1,
        ..FaultPlan::none()
    };
    faults.controller.drop_probability = 0.3;
    let r = run_nominal_dry("30 %", faults, 1, 45.0);
    assert_eq!(r.verdict, Verdict::Completed, "{r:?}");
    assert!(r.min_margin_m > 0.0 && r.max_abs_beta_rad < 0.12, "{r:?}");
    // About 30 % of ≈ 3200 ticks were lost, and the actuator never fell back.
    let lost = r.faults.ticks_dropped as f64;
    assert!((700.0..1300.0).contains(&lost), "dropped {lost}");
    assert!(!r.faults.went_fallback, "{:?}", r.faults);
}

#[test]
fn thirty_percent_of_risk_averse_ticks_dropped_still_complete_the_wet_lap() {
    let mut faults = FaultPlan {
        seed: 1,
        ..FaultPlan::none()
    };
    faults.controller.drop_probability = 0.3;
    let r = run_on(ControllerKind::RiskAverse, "wet", "30 %", faults, 1, 45.0);
    assert_eq!(r.verdict, Verdict::Completed, "{r:?}");
    assert!(r.min_margin_m > 0.0 && r.max_abs_beta_rad < 0.35, "{r:?}");
    // About 30 % of ≈ 690 ticks at 20 Hz were lost; a plan covers 96 m, so the actuator
    // never ran out of plan.
    let lost = r.faults.ticks_dropped as f64;
    assert!((150.0..270.0).contains(&lost), "dropped {lost}");
    assert!(!r.faults.went_fallback, "{:?}", r.faults);
}

#[test]
fn a_300_ms_burst_at_turn_entry_stays_on_track_and_recovers() {
    let mut faults = FaultPlan::none();
    faults.controller.bursts.push(Burst {
        at: At::position_after(TURN2_ENTRY_S_M, 0.0),
        duration_s: 0.3,
    });
    // Turn 2 is ≈ 5 s after the start; 9 s takes the car through it.
    let r = run_nominal_dry("burst", faults, 1, 9.0);
    assert_eq!(r.verdict, Verdict::OnTrack, "{r:?}");
    assert!(r.min_margin_m > 0.0, "{r:?}");
    let f = r.faults;
    assert!(
        f.fault_start_s.is_some_and(|t| (3.0..7.0).contains(&t)),
        "{f:?}"
    );
    // 300 ms without plans: stale (> 150 ms) but never expired (400 ms).
    assert!(f.went_stale && !f.went_fallback, "{f:?}");
    // The first plan after the burst arrives one compute delay later.
    assert!(f.time_to_recover_s.is_some_and(|t| t <= 0.02), "{f:?}");
    assert!(f.ticks_dropped >= 29, "{f:?}");
}

fn killed_at(t_s: f64, restart_after_s: Option<f64>) -> FaultPlan {
    let mut faults = FaultPlan::none();
    faults.controller.kill = Some(Kill {
        at: At::time(t_s),
        restart_after_s,
    });
    faults
}

#[test]
fn a_killed_controller_falls_back_within_the_threshold_wherever_it_dies() {
    // The fallback is a matter of plan age only: 400 ms after the last plan's state, which is
    // at most one INS period older than the kill.
    for t in [2.0, 8.0, 12.5, 20.0, 28.0] {
        let r = run_nominal_dry("killed", killed_at(t, None), 1, t + 1.0);
        let f = r.faults;
        let to_fallback = f.time_to_fallback_s.expect("fell back");
        assert!(
            (EXPIRE_S - 0.02..=EXPIRE_S + ACTUATOR_PERIOD_S).contains(&to_fallback),
            "killed at {t} s: fallback after {to_fallback} s"
        );
        assert_eq!(f.time_to_recover_s, None);
    }
}

#[test]
fn a_controller_killed_on_the_back_straight_stops_the_car_on_track() {
    // 20 s: ≈ 10 s into the flying lap, out of turn 1 onto the back straight at ≈ 35 m/s.
    let r = run_nominal_dry("killed", killed_at(20.0, None), 1, 40.0);
    let f = r.faults;
    assert_eq!(r.verdict, Verdict::StoppedOnTrack, "{r:?}");
    assert!(f.final_speed_mps < 1.0, "{f:?}");
    assert!(r.min_margin_m > 0.0 && r.max_abs_beta_rad < 0.2, "{r:?}");
}

/// The sweep of issue 8: killed every 2 s over the out-lap and the flying lap, the actuator's
/// safe stop brings the car to a standstill on track every time, without spinning (two
/// laps, so that crossing the line does not end a run before the car stops). Two threads.
#[test]
fn a_killed_controller_stops_the_car_on_track_from_anywhere_on_the_lap() {
    let kill_times: Vec<f64> = (0..15).map(|k| 2.0 + 2.0 * k as f64).collect();
    let results: Vec<(f64, CaseResult)> = std::thread::scope(|scope| {
        let halves: Vec<_> = kill_times
            .chunks(8)
            .map(|chunk| {
                scope.spawn(move || {
                    chunk
                        .iter()
                        .map(|&t| {
                            (
                                t,
                                run_nominal_dry("killed", killed_at(t, None), 2, t + 20.0),
                            )
                        })
                        .collect::<Vec<_>>()
                })
            })
            .collect();
        halves.into_iter().flat_map(|h| h.join().unwrap()).collect()
    });
    let failures: Vec<_> = results
        .iter()
        .filter(|(_, r)| {
            r.verdict != Verdict::StoppedOnTrack
                || r.max_abs_beta_rad >= 0.2
                || r.min_margin_m <= 0.0
                || !r.faults.went_fallback
        })
        .map(|(t, r)| (*t, r.outcome, r.max_abs_beta_rad, r.min_margin_m))
        .collect();
    assert!(failures.is_empty(), "{failures:?}");
}

/// The wet oval (the nominal MPC itself spins on the wet patch at ≈ 8.5 s, s ≈ 543 m):
/// killed in turn 2 before the patch (5 s) and just before the car reaches it (7 s), the
/// safe stop stops the car on track without spinning. Killed on the back straight (3 s) or
/// on the patch itself (7.5 s) it does not; see docs/faults.md.
#[test]
fn a_controller_killed_just_before_the_wet_patch_stops_the_car_on_track() {
    let lab = Lab::builtin(VehicleConfig::builtin()).unwrap();
    let wet = Scenario::resolve("wet", lab.world.track.lap_length()).unwrap();
    let controller = ControllerConfig::paper(ControllerKind::Nominal);
    for t in [5.0, 7.0] {
        let case = Case {
            name: "killed before the wet patch",
            faults: killed_at(t, None),
            laps: 2,
            max_time_s: t + 20.0,
        };
        let r = run_case(&lab, &controller, &wet, &case).unwrap();
        assert_eq!(r.verdict, Verdict::StoppedOnTrack, "killed at {t} s: {r:?}");
        assert!(
            r.min_margin_m > 0.0 && r.max_abs_beta_rad < 0.3,
            "killed at {t} s: {r:?}"
        );
        assert!(r.faults.final_speed_mps < 1.0, "{:?}", r.faults);
    }
}

#[test]
fn a_restarted_controller_tracks_again_and_completes_the_lap() {
    let r = run_nominal_dry("restarted", killed_at(12.5, Some(1.0)), 1, 45.0);
    let f = r.faults;
    assert_eq!(f.restarts, 1, "{f:?}");
    assert!(f.went_fallback, "1 s without plans expires them: {f:?}");
    // The first plan after the restart reaches the actuator one compute delay later.
    assert!(f.time_to_recover_s.is_some_and(|t| t <= 0.02), "{f:?}");
    assert_eq!(r.verdict, Verdict::Completed, "{r:?}");
    assert!(r.min_margin_m > 0.0, "{r:?}");
}

#[test]
fn nan_and_garbage_ins_samples_are_rejected_and_never_planned_from() {
    for kind in [InsFaultKind::Nan, InsFaultKind::Garbage] {
        let r = run_nominal_dry("bad INS", ins_fault(kind, 2.0, 0.5), 1, 4.0);
        let f = r.faults;
        // 0.5 s of 250 Hz samples, every one altered and every one rejected.
        assert_eq!(f.ins_corrupted, 125, "{kind:?}: {f:?}");
        assert!(f.states_rejected >= 125, "{kind:?}: {f:?}");
        assert_eq!(f.corrupted_accepted, 0, "{kind:?}: {f:?}");
        assert_eq!(f.plans_from_invalid, 0, "{kind:?}: {f:?}");
        assert!(
            r.verdict.is_safe() && r.min_margin_m > 0.0,
            "{kind:?}: {r:?}"
        );
        // Half a second without a valid state expires the plan; it recovers on the next one.
        assert!(f.went_fallback, "{kind:?}: {f:?}");
        assert!(
            f.time_to_recover_s.is_some_and(|t| t <= 0.03),
            "{kind:?}: {f:?}"
        );
    }
}

#[test]
fn a_silent_estimator_for_200_ms_is_ridden_through() {
    let r = run_nominal_dry("silent", ins_fault(InsFaultKind::Dropout, 2.0, 0.2), 1, 4.0);
    let f = r.faults;
    assert_eq!(f.ins_dropped, 50, "{f:?}");
    assert_eq!(r.verdict, Verdict::OnTrack, "{r:?}");
    assert!(r.min_margin_m > 0.0, "{r:?}");
    assert!(!f.went_fallback, "{f:?}");
    assert!(f.time_to_recover_s.is_some_and(|t| t <= 0.03), "{f:?}");
}

#[test]
fn a_bad_fault_plan_is_a_clear_error_before_the_run() {
    let lab = Lab::builtin(VehicleConfig::builtin()).unwrap();
    let dry = Scenario::resolve("dry", lab.world.track.lap_length()).unwrap();
    let controller = ControllerConfig::paper(ControllerKind::Nominal);
    let reference = lab
        .reference(controller.spec.mpc.planning_margin_m)
        .unwrap();
    let mut planner =
        closed_loop::controllers::build(&controller.spec, &lab.vehicle, &lab.tires, &reference)
            .unwrap();
    let mut spec = RunSpec::new(dry, 1, 100.0);
    spec.faults.controller.drop_probability = -0.1;
    let Err(RunError::Faults(e)) = run(&lab.world, &spec, planner.as_mut()) else {
        panic!("expected a fault-plan error");
    };
    assert_eq!(e.what, "controller.drop_probability");
    assert!(e.to_string().contains("[0, 1]"), "{e}");
}
