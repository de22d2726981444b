//! The standard fault matrix (`ramp faults`): named [`FaultPlan`]s on the oval, run in the
//! lock-step loop, each with its outcome and the [`FaultReport`] measurements.

use std::time::Instant;

use controller::spec;
use model::scenario::Scenario;
use serde::Serialize;

use crate::experiment::{ControllerConfig, ExperimentError, Lab, Table};
use crate::faults::{At, Burst, FaultPlan, FaultReport, InsFault, InsFaultKind, Kill, Stall};
use crate::runner::{Outcome, RunSpec, run_with_faults};

/// Centerline position just before turn 2's entry clothoid (it starts at 450.66 m) \[m\]:
/// the car is braking into the turn.
pub const TURN2_ENTRY_S_M: f64 = 445.0;

/// Time of the mid-lap faults \[s\]: about 2 s into the flying lap (which begins ≈ 10.3 s after
/// the start on the back straight), on the main straight at ≈ 35 m/s, 5 s before turn 1.
pub const MID_LAP_T_S: f64 = 12.5;

/// A later kill \[s\]: ≈ 10 s into the flying lap, out of turn 1 onto the back straight.
pub const BACK_STRAIGHT_T_S: f64 = 20.0;

/// One case of the matrix: a name for the table, its faults and how long it runs.
#[derive(Clone, Debug, PartialEq)]
pub struct Case {
    pub name: &'static str,
    pub faults: FaultPlan,
    /// Flying laps to complete.
    pub laps: u32,
    /// Simulated-time limit \[s\]: a run still going then is on track (timed out).
    pub max_time_s: f64,
}

fn case(name: &'static str, faults: FaultPlan, max_time_s: f64) -> Case {
    Case {
        name,
        faults,
        laps: 1,
        max_time_s,
    }
}

/// The standard matrix, seeded by `seed`: 30 % random drops; every third tick dropped; a
/// 300 ms burst at turn 2's entry; one tick stalled by 250 ms there;
/// the controller killed mid-lap (on the main straight and on the back straight), and killed
/// then restarted after 1 s; NaN and garbage INS
/// samples for 0.5 s; a 5 m position jump for 0.1 s; out-of-order stamps for 0.2 s; the
/// estimator silent for 200 ms.
pub fn standard(seed: u64) -> Vec<Case> {
    let full = 45.0;
    let mut random = FaultPlan {
        seed,
        ..FaultPlan::none()
    };
    random.controller.drop_probability = 0.3;
    let mut burst = FaultPlan::none();
    burst.controller.bursts.push(Burst {
        at: At::position_after(TURN2_ENTRY_S_M, 0.0),
        duration_s: 0.3,
    });
    let mut every_third = FaultPlan::none();
    every_third.controller.drop_every = 3;
    let mut stall = FaultPlan::none();
    stall.controller.stalls.push(Stall {
        at: At::position_after(TURN2_ENTRY_S_M, 0.0),
        delay_ms: 250.0,
    });
    let mut killed = FaultPlan::none();
    killed.controller.kill = Some(Kill {
        at: At::time(MID_LAP_T_S),
        restart_after_s: None,
    });
    let mut killed_later = FaultPlan::none();
    killed_later.controller.kill = Some(Kill {
        at: At::time(BACK_STRAIGHT_T_S),
        restart_after_s: None,
    });
    let mut restarted = killed.clone();
    restarted.controller.kill = Some(Kill {
        at: At::time(MID_LAP_T_S),
        restart_after_s: Some(1.0),
    });
    let ins = |kind, duration_s| FaultPlan {
        seed,
        estimator: vec![InsFault {
            kind,
            at: At::time(MID_LAP_T_S),
            duration_s,
        }],
        ..FaultPlan::none()
    };
    vec![
        case("30 % ticks dropped", random, full),
        case("every 3rd tick dropped", every_third, full),
        case("300 ms burst at turn entry", burst, full),
        case("tick stalled 250 ms at turn entry", stall, full),
        case("killed on the main straight", killed, 35.0),
        case("killed on the back straight", killed_later, 40.0),
        case("killed, restarted after 1 s", restarted, full),
        case("NaN INS fields 0.5 s", ins(InsFaultKind::Nan, 0.5), full),
        case("garbage INS 0.5 s", ins(InsFaultKind::Garbage, 0.5), full),
        case(
            "5 m position jump 0.1 s",
            ins(InsFaultKind::Jump { offset_m: 5.0 }, 0.1),
            full,
        ),
        case(
            "out-of-order stamps 0.2 s",
            ins(InsFaultKind::OutOfOrder { back_ms: 20.0 }, 0.2),
            full,
        ),
        case(
            "estimator silent 200 ms",
            ins(InsFaultKind::Dropout, 0.2),
            full,
        ),
    ]
}

/// How a faulted run ended, for the table.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Verdict {
    /// The laps were completed.
    Completed,
    /// Still on track at the time limit.
    OnTrack,
    /// Stopped (below the plant's stall speed) on track.
    StoppedOnTrack,
    SpunOut,
    OffTrack,
}

impl Verdict {
    /// From the runner's outcome.
    pub fn of(outcome: &Outcome) -> Self {
        match outcome {
            Outcome::Completed => Self::Completed,
            Outcome::TimedOut { .. } => Self::OnTrack,
            Outcome::Stalled { .. } => Self::StoppedOnTrack,
            Outcome::SpunOut { .. } => Self::SpunOut,
            Outcome::OffTrack { .. } => Self::OffTrack,
        }
    }

    /// A short name for tables.
    pub fn label(self) -> &'static str {
        match self {
            Self::Completed => "completed",
            Self::OnTrack => "on track",
            Self::StoppedOnTrack => "stopped on track",
            Self::SpunOut => "spun out",
            Self::OffTrack => "off track",
        }
    }

    /// On track and not spinning.
    pub fn is_safe(self) -> bool {
        matches!(self, Self::Completed | Self::OnTrack | Self::StoppedOnTrack)
    }
}

/// One case's result.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct CaseResult {
    pub case: &'static str,
    pub controller: String,
    pub scenario: String,
    pub verdict: Verdict,
    pub outcome: Outcome,
    pub lap_times_s: Vec<f64>,
    /// Smallest distance of the CG to the track edge \[m\].
    pub min_margin_m: f64,
    pub max_abs_beta_rad: f64,
    /// Time in `Stale` and `Fallback` \[s\].
    pub stale_s: f64,
    pub fallback_s: f64,
    pub faults: FaultReport,
    /// Wall time of the run \[s\].
    pub wall_s: f64,
}

/// Run `case` with a fresh `controller` on `scenario` (no perturbation, INS seed 0).
///
/// # Errors
///
/// A controller that does not build, or a run that cannot start (a bad fault plan among
/// them).
pub fn run_case(
    lab: &Lab,
    controller: &ControllerConfig,
    scenario: &Scenario,
    case: &Case,
) -> Result<CaseResult, ExperimentError> {
    let what = format!("{} on {}: {}", controller.label, scenario.name, case.name);
    let reference = lab.reference(controller.spec.mpc.planning_margin_m)?;
    let mut planner =
        spec::build(&controller.spec, &lab.vehicle, &lab.tires, &reference).map_err(|source| {
            ExperimentError::Build {
                what: what.clone(),
                source,
            }
        })?;
    let mut run_spec = RunSpec::new(scenario.clone(), case.laps, controller.rate_hz);
    run_spec.trace_every_ms = 0;
    run_spec.max_time_s = case.max_time_s;
    run_spec.faults = case.faults.clone();
    let wall = Instant::now();
    let (r, faults) = run_with_faults(&lab.world, &run_spec, planner.as_mut())
        .map_err(|source| ExperimentError::Run { what, source })?;
    Ok(CaseResult {
        case: case.name,
        controller: controller.label.clone(),
        scenario: scenario.name.clone(),
        verdict: Verdict::of(&r.outcome),
        outcome: r.outcome,
        lap_times_s: r.lap_times_s,
        min_margin_m: r.min_margin_m,
        max_abs_beta_rad: r.max_abs_beta_rad,
        stale_s: r.stale_s,
        fallback_s: r.fallback_s,
        faults,
        wall_s: wall.elapsed().as_secs_f64(),
    })
}

/// The verdict, marked when the run ended before its first fault began.
fn outcome_cell(r: &CaseResult) -> String {
    let end_t = match r.outcome {
        Outcome::Completed => f64::INFINITY,
        Outcome::SpunOut { t_s, .. }
        | Outcome::OffTrack { t_s, .. }
        | Outcome::Stalled { t_s, .. }
        | Outcome::TimedOut { t_s, .. } => t_s,
    };
    match r.faults.fault_start_s {
        Some(t0) if t0 <= end_t => r.verdict.label().to_owned(),
        _ => format!("{} (before the fault)", r.verdict.label()),
    }
}

fn ms(v: Option<f64>) -> String {
    v.map_or_else(|| "–".to_owned(), |s| format!("{:.0}", s * 1e3))
}

/// The table of results: fault, outcome, smallest margin, largest |β|, time to fallback and to
/// recovery, rejected states and plans from invalid data.
pub fn table(results: &[CaseResult]) -> Table {
    let mut t = Table::new([
        "fault",
        "controller",
        "scenario",
        "outcome",
        "min margin [m]",
        "max |β| [rad]",
        "to fallback [ms]",
        "to recover [ms]",
        "stale [s]",
        "fallback [s]",
        "rejected",
        "invalid plans",
    ]);
    for r in results {
        t.push(vec![
            r.case.to_owned(),
            r.controller.clone(),
            r.scenario.clone(),
            outcome_cell(r),
            format!("{:.2}", r.min_margin_m),
            format!("{:.3}", r.max_abs_beta_rad),
            ms(r.faults.time_to_fallback_s),
            ms(r.faults.time_to_recover_s),
            format!("{:.2}", r.stale_s),
            format!("{:.2}", r.fallback_s),
            r.faults.states_rejected.to_string(),
            r.faults.plans_from_invalid.to_string(),
        ]);
    }
    t
}

/// Run every case of `cases` for every controller on every scenario, in parallel (rayon),
/// calling `progress` as each finishes; results in scenario, controller, case order.
///
/// # Errors
///
/// The first run that could not start.
pub fn run_matrix(
    lab: &Lab,
    controllers: &[ControllerConfig],
    scenarios: &[Scenario],
    cases: &[Case],
    progress: &(dyn Fn(&CaseResult) + Sync),
) -> Result<Vec<CaseResult>, ExperimentError> {
    use rayon::prelude::*;
    let jobs: Vec<(&Scenario, &ControllerConfig, &Case)> = scenarios
        .iter()
        .flat_map(|s| {
            controllers
                .iter()
                .flat_map(move |c| cases.iter().map(move |k| (s, c, k)))
        })
        .collect();
    jobs.par_iter()
        .map(|&(s, c, k)| {
            let r = run_case(lab, c, s, k)?;
            progress(&r);
            Ok(r)
        })
        .collect()
}
