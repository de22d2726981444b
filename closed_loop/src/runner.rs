//! The lock-step closed loop: plant at 1 kHz → INS → estimator → controller tick at its rate,
//! its plan taking effect after a compute delay → actuator interpolation at 1 kHz → plant.
//!
//! Everything runs on one simulated clock, so a run is deterministic for a given
//! configuration and seed (with a fixed compute delay). The estimator and the actuator are
//! the same library code the `estimator_bridge` and `actuator_bridge` processes run.

use crate::faults::{FaultError, FaultPlan, FaultReport, Injector, InsFate, TickFate};
use crate::metrics::Extremes;
use actuator_bridge::{Actuator, ActuatorSettings, StopPath};
use controller::planner::Planner;
use controller::qp::QpStatus;
use controller::reference::Reference;
use controller::rti::{Plan, PlanStatus};
use controller::wire;
use estimator_bridge::{Estimator, EstimatorSettings};
use model::scenario::Scenario;
use model::track::{Path, Track};
use model::vehicle::ix;
use model::{TireParams, VehicleConfig};
use plant::{CarState, Command, Ins, InsNoise, Plant, PlantSettings, Status};
use serde::{Deserialize, Serialize};
use shared_types::{ActuatorCommand, CommandMode, StateValidity, VehicleState};

/// Default start: the beginning of the back straight on the racing line \[m\].
pub const DEFAULT_START_S_M: f64 = 290.0;

/// When a tick's plan reaches the actuator.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum ComputeDelay {
    /// A fixed delay \[ns\] (deterministic runs).
    Fixed(u64),
    /// The tick's measured wall time, rounded up to the plant step.
    Measured,
}

/// What to run.
#[derive(Clone, Debug)]
pub struct RunSpec {
    /// The plant's friction map.
    pub scenario: Scenario,
    /// Flying laps to complete: timed between crossings of the centerline's `s = 0`, after an
    /// out-lap from `start_s_m`.
    pub laps: u32,
    /// Where the car starts, on the racing line [m of its arc length], at the line's speed.
    /// The default, the start of the back straight, has the car take turn 2 and the wet
    /// patch once before the first flying lap begins, as the paper's car arrived at it.
    pub start_s_m: f64,
    /// Controller period \[ns\] (10 ms: 100 Hz).
    pub controller_period_ns: u64,
    pub compute_delay: ComputeDelay,
    /// INS period \[ns\] (4 ms: 250 Hz).
    pub ins_period_ns: u64,
    pub ins_noise: InsNoise,
    /// Seed of the INS noise.
    pub seed: u64,
    /// Initial speed relative to the racing line's [m/s].
    pub initial_speed_offset_mps: f64,
    /// A run that has not finished by then ends as timed out \[s\].
    pub max_time_s: f64,
    /// Trace sample period \[ms\] (0: no trace).
    pub trace_every_ms: u32,
    /// SQP iterations that converge the first plan before the clock starts.
    pub prime_iterations: usize,
    /// Faults to inject (default: none, the normal path). With any fault the controller
    /// ticks as the controller process does: only on a new state flagged `Valid`.
    pub faults: FaultPlan,
}

impl RunSpec {
    /// A run of `laps` laps on `scenario` at the controller rate `rate_hz`, with the paper's
    /// INS rate and a fixed 5 ms compute delay.
    pub fn new(scenario: Scenario, laps: u32, rate_hz: f64) -> Self {
        Self {
            scenario,
            laps,
            start_s_m: DEFAULT_START_S_M,
            controller_period_ns: (1e9 / rate_hz).round() as u64,
            compute_delay: ComputeDelay::Fixed(5_000_000),
            ins_period_ns: 4_000_000,
            ins_noise: InsNoise::default(),
            seed: 0,
            initial_speed_offset_mps: 0.0,
            max_time_s: 120.0,
            trace_every_ms: 10,
            prime_iterations: 100,
            faults: FaultPlan::none(),
        }
    }
}

/// How a run ended, and where (centerline `s` \[m\], time \[s\]).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "outcome", rename_all = "snake_case")]
pub enum Outcome {
    Completed,
    SpunOut { s_m: f64, t_s: f64 },
    OffTrack { s_m: f64, t_s: f64 },
    Stalled { s_m: f64, t_s: f64 },
    TimedOut { s_m: f64, t_s: f64 },
}

impl Outcome {
    /// A short name for tables.
    pub fn label(&self) -> &'static str {
        match self {
            Outcome::Completed => "completed",
            Outcome::SpunOut { .. } => "spun out",
            Outcome::OffTrack { .. } => "off track",
            Outcome::Stalled { .. } => "stalled",
            Outcome::TimedOut { .. } => "timed out",
        }
    }

    /// Where it ended (centerline `s` \[m\]), if it did not complete.
    pub fn where_s(&self) -> Option<f64> {
        match *self {
            Outcome::Completed => None,
            Outcome::SpunOut { s_m, .. }
            | Outcome::OffTrack { s_m, .. }
            | Outcome::Stalled { s_m, .. }
            | Outcome::TimedOut { s_m, .. } => Some(s_m),
        }
    }
}

/// One recorded instant of a run.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct TraceSample {
    pub t_s: f64,
    /// Centerline arc length, unwrapped \[m\].
    pub s_m: f64,
    pub x_m: f64,
    pub y_m: f64,
    /// Lateral offset from the centerline \[m\].
    pub n_m: f64,
    pub v_mps: f64,
    pub beta_rad: f64,
    pub r_radps: f64,
    pub delta_rad: f64,
    pub tau_comb_r_nm: f64,
    pub tau_brake_f_nm: f64,
}

/// Percentiles of one stage's time over the ticks of a run \[ms\].
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct Percentiles {
    pub p50_ms: f64,
    pub p99_ms: f64,
    pub max_ms: f64,
}

impl Percentiles {
    /// From nanosecond samples (sorted in place).
    pub fn of(samples: &mut [u64]) -> Self {
        samples.sort_unstable();
        Self {
            p50_ms: percentile_ms(samples, 0.5),
            p99_ms: percentile_ms(samples, 0.99),
            max_ms: samples.last().map_or(0.0, |v| *v as f64 * 1e-6),
        }
    }
}

/// Percentiles of the ticks' prediction errors (`controller::rti::Plan::prediction_error`:
/// the largest of the state's misses, each over its scale), over the ticks that had one.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct ErrorPercentiles {
    pub p50: f64,
    pub p99: f64,
    pub max: f64,
}

impl ErrorPercentiles {
    /// From the samples (sorted in place).
    pub fn of(samples: &mut [f64]) -> Self {
        samples.sort_unstable_by(f64::total_cmp);
        let at = |p: f64| percentile(samples, p).unwrap_or(0.0);
        Self {
            p50: at(0.5),
            p99: at(0.99),
            max: samples.last().copied().unwrap_or(0.0),
        }
    }
}

/// Where a tick's time goes.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct StageStats {
    pub linearize: Percentiles,
    pub qp_solve: Percentiles,
    pub line_search: Percentiles,
    /// The preparation phase after each tick ([`Planner::prepare`]; 0 where none ran).
    pub prepare: Percentiles,
    /// QP iterations per tick (of its last SQP iteration): mean and largest.
    pub qp_iterations_mean: f64,
    pub qp_iterations_max: u32,
    /// SQP iterations per tick: mean.
    pub sqp_iterations_mean: f64,
}

/// Tick statistics of a run.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct TickStats {
    pub ticks: u64,
    /// Ticks that produced a fresh plan.
    pub fresh: u64,
    /// Ticks whose QP failed, by status: primal infeasible, iteration/time limit, other.
    pub qp_infeasible: u64,
    pub qp_limit: u64,
    pub qp_other: u64,
    /// Ticks skipped because the previous tick's plan was still being computed (its
    /// compute delay longer than the period).
    pub skipped_busy: u64,
    /// Ticks that reached the controller's tick budget (`Plan::over_budget`; 0 without one).
    pub over_budget: u64,
    pub p50_ms: f64,
    pub p99_ms: f64,
    pub max_ms: f64,
    pub stages: StageStats,
    /// How far the car was from where the preparation before each tick predicted it.
    pub prediction_error: ErrorPercentiles,
    /// Ticks that solved the QP their preparation linearized (`Plan::prepared_qp`).
    pub prepared_qp: u64,
}

/// One controller tick of a run ([`RunResult::tick_log`]): its time by stage, and what it
/// did. The stages are those of its last SQP iteration, as in [`StageStats`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TickRecord {
    /// Simulated time of the tick \[s\].
    pub time_s: f64,
    /// The unwrapped path position `s` of the state it ticked on \[m\].
    pub s_m: f64,
    /// Wall time of the tick and of its stages \[ns\].
    pub tick_ns: u64,
    pub linearize_ns: u64,
    pub qp_solve_ns: u64,
    pub line_search_ns: u64,
    /// The preparation phase after it \[ns\] (0 where none ran).
    pub prepare_ns: u64,
    pub status: PlanStatus,
    pub qp_status: QpStatus,
    pub sqp_iterations: u32,
    pub qp_iterations: u32,
    /// Whether it solved the QP its preparation linearized (`Plan::prepared_qp`).
    pub prepared_qp: bool,
    /// How far the car was from the preparation's prediction (scaled; `None`: not prepared).
    pub prediction_error: Option<f64>,
    /// Step length of its last SQP iteration (0: no step).
    pub alpha: f64,
    /// Particles the accepted iterate lost.
    pub particles_lost: u32,
    /// Whether it reached the controller's tick budget (`Plan::over_budget`).
    pub over_budget: bool,
}

impl TickRecord {
    /// The record of a tick at simulated time `time_s` on a state at `s_m` that returned
    /// `plan`; its preparation is filled in when it has run.
    pub fn of(plan: &Plan, time_s: f64, s_m: f64) -> Self {
        Self {
            time_s,
            s_m,
            tick_ns: plan.tick_ns,
            linearize_ns: plan.times.linearize_ns,
            qp_solve_ns: plan.times.solve_ns,
            line_search_ns: plan.times.line_search_ns,
            prepare_ns: 0,
            status: plan.status,
            qp_status: plan.qp_status,
            sqp_iterations: plan.sqp_iterations,
            qp_iterations: plan.qp_iterations,
            prepared_qp: plan.prepared_qp,
            prediction_error: plan.prediction_error,
            alpha: plan.alpha,
            particles_lost: plan.particles_lost,
            over_budget: plan.over_budget,
        }
    }
}

impl TickStats {
    /// The statistics of the ticks `log`, and `skipped_busy` ticks that did not run.
    pub fn of(log: &[TickRecord], skipped_busy: u64) -> Self {
        let ns = |f: fn(&TickRecord) -> u64| log.iter().map(f).collect::<Vec<u64>>();
        let count = |f: fn(&TickRecord) -> bool| log.iter().filter(|t| f(t)).count() as u64;
        let held = |f: fn(QpStatus) -> bool| {
            log.iter()
                .filter(|t| !t.status.is_fresh() && f(t.qp_status))
                .count() as u64
        };
        let ticks = log.len().max(1) as f64;
        let tick = Percentiles::of(&mut ns(|t| t.tick_ns));
        let mut errors: Vec<f64> = log.iter().filter_map(|t| t.prediction_error).collect();
        let fresh = count(|t| t.status.is_fresh());
        let qp_infeasible = held(|s| s == QpStatus::PrimalInfeasible);
        let qp_limit = held(|s| matches!(s, QpStatus::MaxIterations | QpStatus::MaxTime));
        Self {
            ticks: log.len() as u64,
            fresh,
            qp_infeasible,
            qp_limit,
            // every other held tick
            qp_other: log.len() as u64 - fresh - qp_infeasible - qp_limit,
            skipped_busy,
            over_budget: count(|t| t.over_budget),
            p50_ms: tick.p50_ms,
            p99_ms: tick.p99_ms,
            max_ms: tick.max_ms,
            stages: StageStats {
                linearize: Percentiles::of(&mut ns(|t| t.linearize_ns)),
                qp_solve: Percentiles::of(&mut ns(|t| t.qp_solve_ns)),
                line_search: Percentiles::of(&mut ns(|t| t.line_search_ns)),
                prepare: Percentiles::of(&mut ns(|t| t.prepare_ns)),
                qp_iterations_mean: log.iter().map(|t| f64::from(t.qp_iterations)).sum::<f64>()
                    / ticks,
                qp_iterations_max: log.iter().map(|t| t.qp_iterations).max().unwrap_or(0),
                sqp_iterations_mean: log.iter().map(|t| f64::from(t.sqp_iterations)).sum::<f64>()
                    / ticks,
            },
            prediction_error: ErrorPercentiles::of(&mut errors),
            prepared_qp: count(|t| t.prepared_qp),
        }
    }
}

/// What a run measured.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct RunResult {
    pub outcome: Outcome,
    /// Time of each completed lap \[s\].
    pub lap_times_s: Vec<f64>,
    pub top_speed_mps: f64,
    /// Smallest distance of the CG to the track edge \[m\] (negative: off track).
    pub min_margin_m: f64,
    pub max_abs_beta_rad: f64,
    /// Simulated time \[s\].
    pub time_s: f64,
    pub ticks: TickStats,
    /// Time the actuator spent in each mode other than tracking \[s\].
    pub stale_s: f64,
    pub fallback_s: f64,
    #[serde(skip)]
    pub trace: Vec<TraceSample>,
    /// Every controller tick, in order: what [`RunResult::ticks`] sums up.
    #[serde(skip)]
    pub tick_log: Vec<TickRecord>,
}

/// Why a run could not start.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    #[error("plant: {0}")]
    Plant(#[from] plant::PlantError),
    #[error("estimator settings: {0}")]
    Estimator(estimator_bridge::SettingsError),
    #[error("actuator settings: {0}")]
    Actuator(actuator_bridge::SettingsError),
    #[error("run settings: {0}")]
    Spec(&'static str),
    #[error(transparent)]
    Faults(#[from] FaultError),
}

/// The fixed parts of every run: vehicle, θ̄, track and the reference path.
#[derive(Clone, Debug)]
pub struct World {
    pub vehicle: VehicleConfig,
    /// The plant's tire parameters off the patches.
    pub nominal: TireParams,
    pub track: Track,
    /// The racing line the controller's `(s, e, Δφ)` refer to.
    pub path: Path,
    /// The reference along it (for the initial state).
    pub reference: Reference,
}

impl World {
    /// The shipped vehicle, θ̄, the oval and the shipped racing line.
    pub fn new(
        vehicle: VehicleConfig,
        nominal: TireParams,
        reference: Reference,
        path: Path,
    ) -> Self {
        Self {
            vehicle,
            nominal,
            track: Track::oval(),
            path,
            reference,
        }
    }

    /// The car on the racing line at `s` \[m\], at the line's speed plus `dv` [m/s].
    pub fn initial_state(&self, s: f64, dv: f64) -> CarState {
        let mut x = self.reference.at(s).x;
        let v = x[ix::V];
        x[ix::V] = v + dv;
        x[ix::OMEGA_R] *= (v + dv) / v;
        x[ix::T] = s;
        CarState::from_path_state(&self.path, &x)
    }
}

fn percentile_ms(sorted: &[u64], p: f64) -> f64 {
    percentile(sorted, p).map_or(0.0, |ns| ns as f64 * 1e-6)
}

/// The sample nearest the fraction `p` of the way through `sorted`; `None` if it is empty.
fn percentile<T: Copy>(sorted: &[T], p: f64) -> Option<T> {
    let last = sorted.len().checked_sub(1)?;
    Some(sorted[(last as f64 * p).round() as usize])
}

/// Run one closed loop with `planner` until the laps are done or the car is lost.
pub fn run(
    world: &World,
    spec: &RunSpec,
    planner: &mut dyn Planner,
) -> Result<RunResult, RunError> {
    run_with_faults(world, spec, planner).map(|(r, _)| r)
}

/// [`run`], with what the run's faults ([`RunSpec::faults`]) did ([`FaultReport`]; all
/// zero without faults).
pub fn run_with_faults(
    world: &World,
    spec: &RunSpec,
    planner: &mut dyn Planner,
) -> Result<(RunResult, FaultReport), RunError> {
    const STEP_NS: u64 = 1_000_000;
    if spec.controller_period_ns == 0
        || !spec.controller_period_ns.is_multiple_of(STEP_NS)
        || spec.ins_period_ns == 0
        || !spec.ins_period_ns.is_multiple_of(STEP_NS)
    {
        return Err(RunError::Spec(
            "controller and INS periods must be whole milliseconds",
        ));
    }
    if !(spec.max_time_s.is_finite() && spec.max_time_s > 0.0) || spec.laps == 0 {
        return Err(RunError::Spec(
            "need at least one lap and a positive time limit",
        ));
    }
    if !spec.ins_noise.is_valid()
        || !spec.initial_speed_offset_mps.is_finite()
        || !spec.start_s_m.is_finite()
    {
        return Err(RunError::Spec(
            "INS noise and the speed offset must be finite (noise ≥ 0)",
        ));
    }
    let mut faults = Injector::new(&spec.faults, world.track.lap_length())?;
    let settings = PlantSettings::default();
    let mut plant = Plant::new(
        &world.vehicle,
        world.nominal,
        world.track.clone(),
        spec.scenario.clone(),
        settings,
        world.initial_state(spec.start_s_m, spec.initial_speed_offset_mps),
    )?;
    let mut ins = Ins::new(spec.ins_noise, spec.seed);
    let mut estimator = Estimator::new(
        world.path.clone(),
        EstimatorSettings::for_vehicle(&world.vehicle.chassis),
    )
    .map_err(RunError::Estimator)?;
    // The actuator's safe stop follows the racing line the states refer to, within the
    // reference's bounds.
    let stop_path = StopPath::from_reference(&world.reference)
        .map_err(|_| RunError::Spec("the reference is not a valid stop path"))?;
    let mut actuator = Actuator::with_path(
        ActuatorSettings::for_vehicle_and_tires(&world.vehicle, &world.nominal),
        &stop_path,
    )
    .map_err(RunError::Actuator)?;
    // Plans flagged for it are tracked with their feedback law, as the actuator process does.
    let gains = actuator_bridge::plan_feedback_gains(
        &world.vehicle.chassis,
        &world.reference,
        &world.nominal,
    )
    .map_err(|_| RunError::Spec("the reference has no LQR gains for the plans' feedback"))?;
    actuator.set_plan_feedback(Some(gains));
    let start = world.initial_state(spec.start_s_m, spec.initial_speed_offset_mps);
    let mut start_state = VehicleState::default();
    estimator
        .step(
            &Ins::new(InsNoise::default(), 0).sample(&start, 0),
            &mut start_state,
        )
        .map_err(|_| RunError::Spec("the initial state is not a valid estimate"))?;
    estimator.reset();
    planner.prime(&start_state.to_array(), spec.prime_iterations);

    let mut state = VehicleState::default();
    let mut have_state = false;
    let mut state_seq = 0;
    // Fault path only: the state came from an altered sample; the state seq last ticked on.
    let mut state_tainted = false;
    let mut ticked_seq = 0;
    let mut plan_msg = blank_plan();
    let mut pending: Option<(u64, shared_types::Plan)> = None;
    let mut plan_seq = 0;
    let mut cmd = ActuatorCommand::default();
    let mut tick_log: Vec<TickRecord> = Vec::with_capacity(16_384);
    let capacity = if spec.trace_every_ms > 0 {
        (spec.max_time_s * 1000.0 / spec.trace_every_ms as f64) as usize + 1
    } else {
        0
    };
    let mut trace = Vec::with_capacity(capacity);
    let mut result = RunResult {
        outcome: Outcome::Completed,
        lap_times_s: Vec::new(),
        top_speed_mps: 0.0,
        min_margin_m: f64::INFINITY,
        max_abs_beta_rad: 0.0,
        time_s: 0.0,
        ticks: TickStats::default(),
        stale_s: 0.0,
        fallback_s: 0.0,
        trace: Vec::new(),
        tick_log: Vec::new(),
    };
    // Crossings of the start line: the first ends the out-lap, each later one a flying lap.
    let mut extremes = Extremes::new();
    let mut crossings = 0;
    let mut lap_start = f64::NAN;
    let max_steps = (spec.max_time_s * 1000.0).ceil() as u64;
    let mut skipped_busy = 0;
    for step in 0..max_steps {
        let now = step * STEP_NS;
        let mut extra_delay = 0;
        if faults.is_active() {
            faults.observe(now, plant.s_unwrapped());
        }
        if now.is_multiple_of(spec.ins_period_ns) {
            let mut sample = ins.sample(plant.state(), now);
            let fate = if faults.is_active() {
                faults.ins(now, &mut sample)
            } else {
                InsFate::Clean
            };
            if fate != InsFate::Dropped {
                if estimator.step(&sample, &mut state).is_ok() {
                    have_state = true;
                    state_seq = state.header.seq;
                    state_tainted = fate == InsFate::Corrupted;
                    faults.report.corrupted_accepted += state_tainted as u64;
                } else {
                    faults.report.states_rejected += 1;
                }
            }
        }
        // A plan that is done by now reaches the actuator before the next tick starts.
        if let Some((at, msg)) = &pending
            && *at <= now
        {
            // A rejected plan leaves the previous one in force; the actuator counts it.
            let _ = actuator.set_plan(msg, now);
            pending = None;
        }
        let mut due = now.is_multiple_of(spec.controller_period_ns) && have_state;
        if due && pending.is_some() {
            // The controller is one thread: a tick still computing makes it skip this one.
            skipped_busy += 1;
            due = false;
        }
        if due && faults.is_active() {
            let valid = state.validate().is_ok() && state.validity == StateValidity::Valid.as_u8();
            due = valid && state.header.seq != ticked_seq;
            if due {
                match faults.tick(now) {
                    TickFate::Run { extra_ns } => extra_delay = extra_ns,
                    TickFate::Restart => {
                        planner.reset();
                        planner.prime(&state.to_array(), spec.prime_iterations);
                    }
                    TickFate::Drop | TickFate::Busy => due = false,
                }
            }
            if due {
                ticked_seq = state.header.seq;
                faults.report.plans_from_invalid += state_tainted as u64;
            }
        }
        if due {
            let ticked = state.to_array();
            let plan = planner.tick(&ticked);
            if plan.status == PlanStatus::HeldInvalidState {
                faults.report.planner_held_invalid += 1;
            }
            tick_log.push(TickRecord::of(plan, now as f64 * 1e-9, ticked[ix::T]));
            plan_seq += 1;
            let delay = match spec.compute_delay {
                ComputeDelay::Fixed(d) => d,
                ComputeDelay::Measured => plan.tick_ns.div_ceil(STEP_NS) * STEP_NS,
            } + extra_delay;
            if wire::write_plan(
                plan,
                plan_seq,
                now,
                state_seq,
                state.ins_stamp_ns,
                0,
                &mut plan_msg,
            )
            .is_ok()
            {
                pending = Some((now + delay, plan_msg));
            }
            // between ticks: prepare the next one at the state this plan predicts for it
            let period = std::time::Duration::from_nanos(spec.controller_period_ns);
            let ns = planner.prepare(period).ns;
            if let Some(last) = tick_log.last_mut() {
                last.prepare_ns = ns;
            }
        }
        actuator.step(now, have_state.then_some(&state), &mut cmd);
        match cmd.mode() {
            Ok(CommandMode::Stale) => result.stale_s += 1e-3,
            Ok(CommandMode::Fallback) | Ok(CommandMode::NoPlan) => result.fallback_s += 1e-3,
            _ => {}
        }
        if faults.is_active() {
            let end = faults.fault_end_s();
            if end != faults.report.fault_end_s {
                // A later window moved the end: recovery is measured from the new one.
                faults.report.fault_end_s = end;
                faults.report.time_to_recover_s = None;
            }
            observe_mode(&mut faults.report, cmd.mode().ok(), now);
        }
        plant.step(&Command {
            delta_rad: cmd.delta_rad,
            tau_comb_r_nm: cmd.tau_comb_r_nm,
            tau_brake_f_nm: cmd.tau_brake_f_nm,
        });

        let car = *plant.state();
        let f = plant.frenet();
        extremes.observe(car.v, car.beta, f.n, world.track.half_width_m);
        if spec.trace_every_ms > 0 && step % spec.trace_every_ms as u64 == 0 {
            trace.push(TraceSample {
                t_s: plant.time_s(),
                s_m: plant.s_unwrapped(),
                x_m: car.x,
                y_m: car.y,
                n_m: f.n,
                v_mps: car.v,
                beta_rad: car.beta,
                r_radps: car.r,
                delta_rad: cmd.delta_rad,
                tau_comb_r_nm: cmd.tau_comb_r_nm,
                tau_brake_f_nm: cmd.tau_brake_f_nm,
            });
        }
        let laps = plant.laps_completed().max(0) as u32;
        if laps > crossings {
            crossings = laps;
            if lap_start.is_finite() {
                result.lap_times_s.push(plant.time_s() - lap_start);
            }
            lap_start = plant.time_s();
        }
        match plant.status() {
            Status::Running => {}
            Status::SpunOut { s, t } => {
                result.outcome = Outcome::SpunOut { s_m: s, t_s: t };
                break;
            }
            Status::OffTrack { s, t } => {
                result.outcome = Outcome::OffTrack { s_m: s, t_s: t };
                break;
            }
            Status::Stalled { s, t } => {
                result.outcome = Outcome::Stalled { s_m: s, t_s: t };
                break;
            }
        }
        if result.lap_times_s.len() >= spec.laps as usize {
            break;
        }
        if step + 1 == max_steps {
            result.outcome = Outcome::TimedOut {
                s_m: f.s,
                t_s: plant.time_s(),
            };
        }
    }
    result.time_s = plant.time_s();
    result.top_speed_mps = extremes.top_speed_mps;
    result.min_margin_m = extremes.min_margin_m;
    result.max_abs_beta_rad = extremes.max_abs_beta_rad;
    result.ticks = TickStats::of(&tick_log, skipped_busy);
    result.trace = trace;
    result.tick_log = tick_log;
    faults.report.fault_end_s = faults.fault_end_s();
    faults.report.final_speed_mps = plant.state().v;
    Ok((result, faults.report))
}

/// Fold the actuator's mode at `now_ns` into `report`: the first `Fallback` after the fault's
/// start, the first `Tracking` at or after its end.
fn observe_mode(report: &mut FaultReport, mode: Option<CommandMode>, now_ns: u64) {
    let t = now_ns as f64 * 1e-9;
    let Some(start) = report.fault_start_s.filter(|&s| t >= s) else {
        return;
    };
    match mode {
        Some(CommandMode::Stale) => report.went_stale = true,
        Some(CommandMode::Fallback) => {
            report.went_fallback = true;
            if report.time_to_fallback_s.is_none() {
                report.time_to_fallback_s = Some(t - start);
            }
        }
        Some(CommandMode::Tracking) => {
            if let Some(end) = report.fault_end_s
                && t >= end
                && report.time_to_recover_s.is_none()
            {
                report.time_to_recover_s = Some(t - end);
            }
        }
        _ => {}
    }
}

/// An empty plan message to write into.
fn blank_plan() -> shared_types::Plan {
    shared_types::Plan {
        header: shared_types::Header::new(shared_types::Source::Controller, 0, 0),
        state_seq: 0,
        ins_stamp_ns: 0,
        s0_m: 0.0,
        ds_m: 1.0,
        solve_ns: 0,
        prepare_ns: 0,
        feedback_ns: 0,
        n_nodes: 0,
        lap: 0,
        qp_iterations: 0,
        status: 0,
        flags: 0,
        reserved: [0; 2],
        controls: [[0.0; 3]; shared_types::N_NODES_MAX],
        states: [[0.0; 8]; shared_types::N_NODES_MAX],
    }
}
