//! The real-time iteration (Diehl et al. 2005): one SQP iteration per tick, warm-started from
//! the previous solution shifted to the new path position.
//!
//! # Preparation and feedback
//! The tick is the feedback phase, the latency the car sees. Between ticks, [`Rti::prepare_at`]
//! may run further SQP iterations at the state the plan predicts for the next tick
//! ([`Rti::predict`]), so that the next tick starts from an iterate converged for nearly its
//! own state. The plan in force does not change while it prepares.
//!
//! The preparation ends as the next SQP iteration would start: it linearizes at its iterate
//! and has the QP backend condense that QP ([`Sqp::linearize`], [`Sqp::prepare_qp`]). A tick
//! whose state lies within [`Rti::set_prepared_qp_tolerance`] of the prediction, and at most
//! half a node from the prepared `s0`, then only finishes that iteration:
//! - the state is carried along the path to the prepared node 0 (one Euler step of the
//!   nominal model), which stays where it was prepared; [`Rti::predict`] counts the time the
//!   car takes to get there;
//! - node 0 of every chain moves to that state, and only the intervals that start there are
//!   linearized again ([`Sqp::linearize_initial_intervals`]): node 0 is fixed in the QP, the
//!   other nodes did not move. The particles are not re-simulated from the new node 0; their
//!   first intervals' defects stay in the QP, which closes them;
//! - the backend condenses only the QP's vectors ([`QpBackend::solve_prepared`]), then the
//!   line search runs as in any SQP iteration.
//!
//! On the car where the plan predicted it, that is the same QP, and the same plan, as
//! linearizing in the tick ([`Plan::prepared_qp`] says which a tick did).
//!
//! A tick never blocks the car: when the state is invalid or the QP fails, the previous plan
//! stays in force (shifted to the new `s0` when the state is valid) and its status says so.
//! Every buffer is allocated in [`Rti::new`]; a tick allocates nothing in this crate.
//!
//! # Tick budget
//! With [`Rti::set_tick_budget`] a tick ends at its budget, counted from its start:
//! - the QP stops at the deadline ([`QpBackend::set_deadline`]). Stopped in the tick's first
//!   SQP iteration, it is a failed QP ([`PlanStatus::HeldQpFailed`], `qp_status`
//!   [`QpStatus::MaxTime`]): the previous plan stays in force. Stopped in a later one, the
//!   plan of the iteration before stands, fresh;
//! - a further SQP iteration starts only if the longest one of this tick still fits.
//!
//! Either way [`Plan::over_budget`] says so. Linearization and the line search are not cut
//! short, so a tick can overrun its budget by the rest of one SQP iteration. A QP that ran
//! out of time does not count as failed for the warm-start restarts: it was late, not wrong.
//! Without a budget (the default, and what the lock-step experiments use) a tick does the
//! same work on every machine. The preparation after a tick shares its budget, counted from
//! the tick's start: once it is spent, nothing more is prepared.

use std::time::{Duration, Instant};

use model::vehicle::ix;
use model::{NU, NX};

use crate::lqr::GainSchedule;
use crate::ocp::{Iterate, Ocp};
use crate::qp::{QpBackend, QpStatus, SetupError};
use crate::reference::Reference;
use crate::sqp::{Sqp, SqpSettings, SqpStatus, StageTimes, StepReport};

/// Status of a plan. `#[repr(u8)]` so it can ride in messages.
#[repr(u8)]
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PlanStatus {
    /// No plan yet.
    Empty = 0,
    /// A new plan from this tick's SQP iteration.
    Updated = 1,
    /// A new plan, and the SQP iteration met its convergence tolerances.
    Converged = 2,
    /// The QP failed, or ran out of the tick budget in the tick's first SQP iteration: the
    /// previous plan, shifted to this tick's `s0`, stays in force.
    HeldQpFailed = 3,
    /// The state was invalid (non-finite or absurd): the previous plan stays, not shifted.
    HeldInvalidState = 4,
}

impl PlanStatus {
    /// Whether this tick produced a fresh plan.
    pub fn is_fresh(self) -> bool {
        matches!(self, PlanStatus::Updated | PlanStatus::Converged)
    }
}

/// The plan the controller publishes: controls and predicted nominal states on the grid
/// `s_k = s0 + k Δs`, `k = 0..=N`.
#[derive(Clone, Debug, PartialEq)]
pub struct Plan {
    /// Path position of node 0 \[m\] (unwrapped: it keeps growing over laps).
    pub s0: f64,
    /// Node spacing `Δs` \[m\].
    pub ds: f64,
    /// Nominal controls `(δ, τ_comb,r, τ_brakes,f)` per node.
    pub u: Vec<[f64; NU]>,
    /// Predicted nominal states per node (8th entry: time since node 0 \[s\]).
    pub x: Vec<[f64; NX]>,
    pub status: PlanStatus,
    /// Status of this tick's QP (`Solved` when it was not reached).
    pub qp_status: QpStatus,
    /// Step length the line search took.
    pub alpha: f64,
    /// ∞-norm of the scaled step taken, `α ‖Δ‖_∞` (zero at a fixed point).
    pub step: f64,
    /// QP iterations of this tick's last SQP iteration.
    pub qp_iterations: u32,
    /// SQP iterations this tick ran.
    pub sqp_iterations: u32,
    /// Largest scaled dynamics defect of the new iterate.
    pub max_defect: f64,
    /// Particles whose re-simulation failed this tick (they spin or leave the model's range).
    pub particles_lost: u32,
    /// Stage times of this tick.
    pub times: StageTimes,
    /// Whole tick \[ns\].
    pub tick_ns: u64,
    /// Whether the plan is to be tracked with its feedback law (`shared_types::plan_flags`).
    pub feedback: bool,
    /// Whether this tick reached its budget: a QP stopped at the deadline, an SQP iteration
    /// not started, or the last one ran past it (module docs).
    pub over_budget: bool,
    /// How far the state ticked on was from the one the preparation assumed: the largest
    /// scaled difference of `(r, v, β, ω_r, ΔF_z, e, Δφ)` ([`crate::ocp::Scaling`]); `None`
    /// when the tick was not prepared.
    pub prediction_error: Option<f64>,
    /// Whether this tick solved the QP its preparation had linearized, with only node 0's
    /// intervals brought to the state ticked on (module docs).
    pub prepared_qp: bool,
}

impl Plan {
    fn new(n: usize, ds: f64) -> Self {
        Self {
            s0: 0.0,
            ds,
            u: vec![[0.0; NU]; n + 1],
            x: vec![[0.0; NX]; n + 1],
            status: PlanStatus::Empty,
            qp_status: QpStatus::Solved,
            alpha: 0.0,
            step: 0.0,
            qp_iterations: 0,
            sqp_iterations: 0,
            max_defect: 0.0,
            particles_lost: 0,
            times: StageTimes::default(),
            tick_ns: 0,
            feedback: false,
            over_budget: false,
            prediction_error: None,
            prepared_qp: false,
        }
    }

    /// The control at path position `s`, interpolated linearly between nodes and held
    /// beyond the ends.
    pub fn control_at(&self, s: f64) -> [f64; NU] {
        self.row_at(&self.u, s)
    }

    /// The nominal state at path position `s`, interpolated linearly between nodes and held
    /// beyond the ends (the time entry too), as the actuator reads it for its feedback law.
    pub fn state_at(&self, s: f64) -> [f64; NX] {
        self.row_at(&self.x, s)
    }

    /// The node values `rows` (one per node from `s0`, `ds` apart) at path position `s`.
    fn row_at<const D: usize>(&self, rows: &[[f64; D]], s: f64) -> [f64; D] {
        let n = rows.len() - 1;
        let p = ((s - self.s0) / self.ds).clamp(0.0, n as f64);
        let k = (p.floor() as usize).min(n.saturating_sub(1));
        let w = p - k as f64;
        let (a, b) = (&rows[k], &rows[(k + 1).min(n)]);
        std::array::from_fn(|r| a[r] * (1.0 - w) + b[r] * w)
    }
}

/// The real-time controller: assembler, SQP, the warm-start iterate and the current plan.
pub struct Rti<B: QpBackend> {
    ocp: Ocp,
    sqp: Sqp<B>,
    reference: Reference,
    it: Iterate,
    shifted: Iterate,
    plan: Plan,
    initialized: bool,
    /// Consecutive ticks whose QP failed: after one the particles restart from the nominal,
    /// after two the whole warm start restarts from the reference.
    failures: u32,
    /// SQP iterations per tick (1: the real-time iteration of the paper).
    iterations_per_tick: usize,
    /// Wall time a tick may take (module docs); `None`: no limit.
    tick_budget: Option<Duration>,
    /// SQP iterations of the preparation phase ([`Rti::prepare_at`]); 0: none.
    preparation_iterations: usize,
    /// Largest [`Plan::prediction_error`] at which a tick trusts its preparation.
    prediction_tolerance: f64,
    /// Largest [`Plan::prediction_error`] at which a tick solves the QP its preparation
    /// linearized ([`Rti::set_prepared_qp_tolerance`]).
    prepared_qp_tolerance: f64,
    /// Whether the iterate was prepared at a predicted state since the last tick: the
    /// next tick may then start a little behind it.
    prepared: bool,
    /// Whether a preparation ends by linearizing at its iterate, for the next tick's QP.
    linearize_in_preparation: bool,
    /// Whether the SQP's QP is linearized at the prepared iterate (and how many particles
    /// that linearization lost): the next tick may solve it.
    linearized: Option<u32>,
    /// How long after the last tick's state the car reaches the plan's node 0 \[s\]: not
    /// zero when that tick solved a prepared QP whose node 0 is a little ahead of the car
    /// (or behind it).
    lead: f64,
    /// What the last preparation did.
    preparation: Preparation,
    /// When the last tick started.
    tick_start: Option<Instant>,
    /// The state the last tick ticked on (8th entry the unwrapped `s`).
    tick_state: Option<[f64; NX]>,
}

/// What one preparation phase did ([`Rti::prepare_at`]).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Preparation {
    /// SQP iterations run.
    pub sqp_iterations: u32,
    /// QP iterations of the last of them.
    pub qp_iterations: u32,
    /// Wall time \[ns\].
    pub ns: u64,
    /// Whether the last SQP iteration's QP failed (the iterate then stays as it was).
    pub qp_failed: bool,
    /// Whether it ended by linearizing at its iterate ([`Rti::set_linearize_in_preparation`]).
    pub linearized: bool,
}

impl<B: QpBackend> Rti<B> {
    /// Allocate everything for `ocp`'s dimensions.
    pub fn new(
        ocp: Ocp,
        reference: Reference,
        backend: &B::Settings,
        settings: SqpSettings,
    ) -> Result<Self, SetupError> {
        let dims = *ocp.dims();
        let sqp = Sqp::new(&ocp, backend, settings)?;
        Ok(Self {
            plan: Plan::new(dims.horizon, ocp.settings().ds_m),
            it: Iterate::new(&dims),
            shifted: Iterate::new(&dims),
            ocp,
            sqp,
            reference,
            initialized: false,
            failures: 0,
            iterations_per_tick: 1,
            tick_budget: None,
            preparation_iterations: 0,
            prediction_tolerance: f64::INFINITY,
            prepared_qp_tolerance: f64::INFINITY,
            prepared: false,
            linearize_in_preparation: true,
            linearized: None,
            lead: 0.0,
            preparation: Preparation::default(),
            tick_start: None,
            tick_state: None,
        })
    }

    pub fn plan(&self) -> &Plan {
        &self.plan
    }

    pub fn iterate(&self) -> &Iterate {
        &self.it
    }

    pub fn ocp(&self) -> &Ocp {
        &self.ocp
    }

    pub fn ocp_mut(&mut self) -> &mut Ocp {
        &mut self.ocp
    }

    pub fn reference(&self) -> &Reference {
        &self.reference
    }

    pub fn backend_name(&self) -> &'static str {
        self.sqp.backend_name()
    }

    /// The SQP driver (its last QP and solution, for diagnostics).
    pub fn sqp(&self) -> &Sqp<B> {
        &self.sqp
    }

    /// Whether particles are re-simulated at every SQP iteration and line-search trial
    /// ([`SqpSettings::shoot_particles`]; default: yes).
    pub fn set_resimulate(&mut self, on: bool) {
        self.sqp.set_shoot_particles(on);
    }

    /// SQP iterations per tick (at least 1; more stop early at convergence or a failed QP).
    pub fn set_iterations_per_tick(&mut self, n: usize) {
        self.iterations_per_tick = n.max(1);
    }

    /// SQP iterations of the preparation phase ([`Rti::prepare_at`]; 0, the default: none).
    pub fn set_preparation_iterations(&mut self, n: usize) {
        self.preparation_iterations = n;
    }

    /// The largest [`Plan::prediction_error`] at which a tick trusts its preparation
    /// (default ∞). A tick whose state the preparation missed by more, or that was not
    /// prepared although preparations are on, runs the preparation's SQP iterations itself,
    /// after its own: they were spent on another state. A negative or NaN tolerance makes
    /// every tick do so.
    pub fn set_prediction_tolerance(&mut self, tolerance: f64) {
        self.prediction_tolerance = tolerance;
    }

    /// The largest [`Plan::prediction_error`] at which a tick solves the QP its preparation
    /// linearized (default ∞; it must also trust the preparation,
    /// [`Rti::set_prediction_tolerance`]). Further off, the tick linearizes at the state it
    /// ticks on: the prepared linearization holds the particles where the prediction put
    /// them, and the QP moves them only linearly.
    pub fn set_prepared_qp_tolerance(&mut self, tolerance: f64) {
        self.prepared_qp_tolerance = tolerance;
    }

    /// Whether a preparation ends by linearizing at its iterate (default: yes), so that the
    /// next tick, when the state it ticks on is near the predicted one, solves that QP with
    /// only node 0's intervals updated (module docs) instead of linearizing itself.
    pub fn set_linearize_in_preparation(&mut self, on: bool) {
        self.linearize_in_preparation = on;
    }

    /// What the last preparation did.
    pub fn preparation(&self) -> &Preparation {
        &self.preparation
    }

    /// The state the plan in force predicts `dt` after the state the last tick ticked on
    /// (path state, 8th entry the unwrapped `s`): its nominal states interpolated in their
    /// time, or `None` without a plan or when `dt` lies beyond its horizon.
    pub fn predict(&self, dt: Duration) -> Option<[f64; NX]> {
        if !self.initialized {
            return None;
        }
        // plan time runs from node 0, which the car may not have reached yet
        let t = dt.as_secs_f64() - self.lead;
        let x = &self.plan.x;
        for k in 0..x.len() - 1 {
            let (t0, t1) = (x[k][ix::T], x[k + 1][ix::T]);
            if t1 >= t && t1 > t0 {
                // before node 0 (the car not there yet) extrapolated from the first interval
                let w = ((t - t0) / (t1 - t0)).min(1.0);
                let mut p: [f64; NX] =
                    std::array::from_fn(|r| x[k][r] * (1.0 - w) + x[k + 1][r] * w);
                p[ix::T] = self.plan.s0 + (k as f64 + w) * self.plan.ds;
                return p.iter().all(|v| v.is_finite()).then_some(p);
            }
        }
        None
    }

    /// The state the car reaches `dt` after the state the last tick ticked on if it runs the
    /// plan in force under the feedback law of `gains` and the nominal model holds
    /// ([`crate::prediction::tracked_state`]; 8th entry the unwrapped `s`, as
    /// [`Rti::predict`]'s); `None` without a plan or where that simulation fails.
    pub fn predict_tracked(&self, dt: Duration, gains: &GainSchedule) -> Option<[f64; NX]> {
        let x0 = self.tick_state.filter(|_| self.initialized)?;
        crate::prediction::tracked_state(
            &self.ocp,
            &self.reference,
            &self.plan,
            gains,
            &x0,
            x0[ix::T],
            dt.as_secs_f64(),
        )
    }

    /// The preparation phase of the real-time iteration (Diehl et al. 2005): after the plan
    /// is out and before the next state arrives, move the iterate to the state the plan
    /// predicts for the next tick (`predicted`, from [`Rti::predict`]) and run
    /// `preparation_iterations` SQP iterations there. The plan in force does not change;
    /// the next tick starts from the prepared iterate.
    pub fn prepare_at(&mut self, predicted: &[f64; NX]) -> &Preparation {
        let start = Instant::now();
        self.preparation = Preparation::default();
        self.linearized = None;
        // after two failed QPs the next tick restarts from the reference anyway
        if self.preparation_iterations == 0
            || !self.initialized
            || self.failures >= 2
            || !state_is_plausible(predicted)
        {
            return &self.preparation;
        }
        let s0 = predicted[ix::T];
        let mut x0 = *predicted;
        x0[ix::T] = 0.0;
        let horizon_m = self.ocp.dims().horizon as f64 * self.ocp.settings().ds_m;
        if !((s0 - self.it.s0) >= 0.0 && (s0 - self.it.s0) < horizon_m) {
            return &self.preparation;
        }
        // one budget for the tick and the preparation after it: together they must leave
        // the next tick its slot
        let deadline = self
            .tick_budget
            .map(|b| self.tick_start.unwrap_or(start) + b);
        if deadline.is_some_and(|d| start >= d) {
            return &self.preparation;
        }
        // after a failed QP this restarts the particles, as the next tick would have
        self.shift_to(s0);
        self.set_initial_node(&x0, self.plan.control_at(s0));
        self.prepared = true;
        self.sqp.set_qp_deadline(deadline);
        let mut longest = Duration::ZERO;
        for _ in 0..self.preparation_iterations {
            let t = Instant::now();
            if deadline.is_some_and(|d| t + longest > d) {
                break;
            }
            let report = self.sqp.step(&mut self.ocp, &mut self.it, &self.reference);
            longest = longest.max(t.elapsed());
            self.preparation.sqp_iterations += 1;
            self.preparation.qp_iterations = report.qp_iterations;
            self.preparation.qp_failed = report.status == SqpStatus::QpFailed;
            if report.status == SqpStatus::QpFailed && report.qp_status == QpStatus::MaxTime {
                break;
            }
            self.failures = self.failures_after(&report);
            if report.status != SqpStatus::IterationLimit || self.failures >= 2 {
                break;
            }
        }
        self.sqp.set_qp_deadline(None);
        // the linearization the next tick's SQP iteration would start with, done now; after
        // a failed QP the next tick restarts its particles and linearizes itself
        if self.linearize_in_preparation
            && self.failures == 0
            && deadline.is_none_or(|d| Instant::now() < d)
        {
            let lost = self
                .sqp
                .linearize(&mut self.ocp, &mut self.it, &self.reference);
            self.sqp.prepare_qp();
            self.linearized = Some(lost);
            self.preparation.linearized = true;
        }
        self.preparation.ns = start.elapsed().as_nanos() as u64;
        &self.preparation
    }

    /// Wall time a tick may take (module docs); `None`, the default: no limit.
    pub fn set_tick_budget(&mut self, budget: Option<Duration>) {
        self.tick_budget = budget;
    }

    /// Mark every plan as one to track with its feedback law (`shared_types::plan_flags`).
    pub fn set_plan_feedback(&mut self, on: bool) {
        self.plan.feedback = on;
    }

    /// Forget the warm start; the next tick starts from the reference.
    pub fn reset(&mut self) {
        self.initialized = false;
        self.failures = 0;
        self.prepared = false;
        self.linearized = None;
        self.plan.status = PlanStatus::Empty;
        self.sqp.reset_penalty();
    }

    /// Prepare the warm start before the loop starts (the car waiting at the line): from the
    /// reference at the state's `s`, run up to `iterations` SQP iterations at that state, as
    /// many ticks would. Offline use; the real-time loop then continues from this plan.
    pub fn prime(&mut self, state: &[f64; NX], iterations: usize) -> &Plan {
        self.reset();
        for _ in 0..iterations.max(1) {
            let status = self.tick(state).status;
            if status == PlanStatus::Converged || !status.is_fresh() {
                break;
            }
        }
        &self.plan
    }

    /// One tick from the path state `x = (r, v, β, ω_r, ΔF_z, e, Δφ, s)` (the 8th entry is
    /// the unwrapped path position `s` \[m\]). Returns the plan in force after the tick.
    pub fn tick(&mut self, state: &[f64; NX]) -> &Plan {
        let start = Instant::now();
        self.tick_start = Some(start);
        if !state_is_plausible(state) {
            self.plan.status = PlanStatus::HeldInvalidState;
            self.plan.prediction_error = None;
            self.plan.sqp_iterations = 0;
            self.plan.over_budget = false;
            self.plan.tick_ns = start.elapsed().as_nanos() as u64;
            return &self.plan;
        }
        self.tick_state = Some(*state);
        let s0 = state[ix::T];
        let mut x_init = *state;
        x_init[ix::T] = 0.0;
        let ds = self.ocp.settings().ds_m;
        let n = self.ocp.dims().horizon;
        let u_init = if self.initialized {
            self.plan.control_at(s0)
        } else {
            self.reference.at(s0).u
        };
        let horizon_m = n as f64 * ds;
        // a prepared iterate sits where the car was predicted to be, possibly a little ahead
        let behind = if self.prepared { -ds } else { 0.0 };
        self.plan.prediction_error = self.prepared.then(|| {
            let assumed = &self.it.x[self.ocp.dims().node(0, 0)];
            let scale = &self.ocp.scale().x;
            (0..ix::T)
                .map(|r| ((state[r] - assumed[r]) / scale[r]).abs())
                .fold(0.0, f64::max)
        });
        self.prepared = false;
        let trusted = self
            .plan
            .prediction_error
            .is_some_and(|e| e <= self.prediction_tolerance);
        let close = self
            .plan
            .prediction_error
            .is_some_and(|e| e <= self.prepared_qp_tolerance);
        // the prepared QP's node 0 sits at the predicted `s`, at most half a node from the car
        let carried = match self.linearized.take() {
            Some(lost) if trusted && close && self.initialized && self.failures == 0 => self
                .carried_to(&x_init, s0, self.it.s0, 0.5 * ds)
                .map(|(x0, lead)| (x0, lead, lost)),
            _ => None,
        };
        let deadline = self.tick_budget.map(|b| start + b);
        self.sqp.set_qp_deadline(deadline);
        self.lead = carried.map_or(0.0, |(_, lead, _)| lead);
        let mut report = if let Some((x0, _, lost)) = carried {
            let t = Instant::now();
            let u0 = self.it.u[0];
            self.set_initial_node(&x0, u0);
            self.sqp
                .linearize_initial_intervals(&self.ocp, &self.it, &self.reference);
            let ns = t.elapsed().as_nanos() as u64;
            self.sqp
                .step_linearized(&mut self.ocp, &mut self.it, &self.reference, lost, ns)
        } else {
            let in_reach = (s0 - self.it.s0) >= behind && (s0 - self.it.s0) < horizon_m;
            if self.initialized && in_reach && self.failures < 2 {
                self.shift_to(s0);
            } else {
                self.warm_start_from_reference(s0, &x_init);
            }
            self.set_initial_node(&x_init, u_init);
            self.sqp.step(&mut self.ocp, &mut self.it, &self.reference)
        };
        self.plan.prepared_qp = carried.is_some();
        // set where an iteration is not started; a QP stopped at the deadline is caught below
        let mut over_budget = false;
        let mut iterations = 1;
        // the first iteration's share includes the shift: an overestimate, on the safe side
        let mut longest = start.elapsed();
        // a preparation for another state than this one was wasted: do its work here
        let per_tick = if self.preparation_iterations > 0 && !trusted {
            self.iterations_per_tick + self.preparation_iterations
        } else {
            self.iterations_per_tick
        };
        for _ in 1..per_tick {
            if report.status != SqpStatus::IterationLimit {
                break;
            }
            let t = Instant::now();
            if deadline.is_some_and(|d| t + longest > d) {
                over_budget = true;
                break;
            }
            let next = self.sqp.step(&mut self.ocp, &mut self.it, &self.reference);
            iterations += 1;
            if next.status == SqpStatus::QpFailed && next.qp_status == QpStatus::MaxTime {
                // out of time, not failed: the previous iteration's step stands (a failed QP
                // leaves the nominal iterate as it was)
                break;
            }
            report = next;
            longest = longest.max(t.elapsed());
        }
        self.sqp.set_qp_deadline(None);
        // a QP stopped at the deadline, or an iteration that ran past it
        over_budget |= deadline.is_some_and(|d| Instant::now() >= d);
        self.initialized = true;
        self.plan.s0 = self.it.s0;
        self.plan.u.copy_from_slice(&self.it.u);
        for k in 0..=n {
            self.plan.x[k] = self.it.x[self.ocp.dims().node(0, k)];
        }
        self.failures = self.failures_after(&report);
        self.plan.status = match report.status {
            SqpStatus::Converged => PlanStatus::Converged,
            SqpStatus::IterationLimit => PlanStatus::Updated,
            SqpStatus::QpFailed | SqpStatus::InfeasibleStart => PlanStatus::HeldQpFailed,
        };
        self.plan.qp_status = report.qp_status;
        self.plan.alpha = report.alpha;
        self.plan.step = report.alpha * report.step_norm;
        self.plan.qp_iterations = report.qp_iterations;
        self.plan.sqp_iterations = iterations;
        self.plan.max_defect = report.eval.max_defect;
        self.plan.particles_lost = report.particles_lost;
        self.plan.times = report.times;
        self.plan.over_budget = over_budget;
        self.plan.tick_ns = start.elapsed().as_nanos() as u64;
        &self.plan
    }

    /// The iterate shifted to `s0`; after one failed QP its particles restart from the
    /// nominal.
    fn shift_to(&mut self, s0: f64) {
        shift(&self.ocp, &self.it, s0, &mut self.shifted);
        self.it.copy_from(&self.shifted);
        if self.failures == 1 {
            self.restart_particles_from_nominal();
        }
    }

    /// `x`, the state at path position `s` (time zero), carried to the nearby `s_to` (at most
    /// `reach` away) by one explicit Euler step of the nominal model along the path, under
    /// the control in force at node 0: where the car will be, or was, at `s_to` (time zero
    /// there), and the time the car takes to get there \[s\] (negative: it is past `s_to`).
    /// `None` beyond `reach` or when the step is not finite.
    fn carried_to(&self, x: &[f64; NX], s: f64, s_to: f64, reach: f64) -> Option<([f64; NX], f64)> {
        let h = s_to - s;
        // NaN positions fail this too
        if h.is_nan() || h.abs() > reach {
            return None;
        }
        let xp = self
            .ocp
            .nominal_path_derivative(x, &self.it.u[0], &self.reference, s);
        let mut out: [f64; NX] = std::array::from_fn(|r| x[r] + h * xp[r]);
        let lead = out[ix::T];
        out[ix::T] = 0.0;
        (out.iter().all(|v| v.is_finite()) && state_is_plausible(&out)).then_some((out, lead))
    }

    /// Node 0 of every chain set to `x0` (time zero) and the control being applied, `u0`.
    fn set_initial_node(&mut self, x0: &[f64; NX], u0: [f64; NU]) {
        for i in 0..self.ocp.dims().chains() {
            self.it.x[self.ocp.dims().node(i, 0)] = *x0;
        }
        self.it.u[0] = u0;
    }

    /// The count of consecutive failed QPs after an SQP iteration that reported `report`:
    /// one more after a failed QP, none after a good one or one that ran out of time (late,
    /// not wrong).
    fn failures_after(&self, report: &StepReport) -> u32 {
        if report.status == SqpStatus::QpFailed && report.qp_status != QpStatus::MaxTime {
            self.failures.saturating_add(1)
        } else {
            0
        }
    }

    /// Every particle chain and the risk variables restart from the nominal chain (the
    /// particles are re-simulated from it at the start of the SQP iteration): after a failed
    /// QP, the particles are the likeliest culprits, and keeping them would fail again.
    fn restart_particles_from_nominal(&mut self) {
        let dims = *self.ocp.dims();
        for i in 1..dims.chains() {
            for k in 0..=dims.horizon {
                self.it.x[dims.node(i, k)] = self.it.x[dims.node(0, k)];
            }
        }
        self.it.xi = 0.0;
        self.it.y.iter_mut().for_each(|y| *y = 0.0);
        self.it.sigma = 0.0;
    }

    /// Initial guess along the reference from `s0`: reference states and controls, with the
    /// time state integrated from the reference speed.
    fn warm_start_from_reference(&mut self, s0: f64, x_init: &[f64; NX]) {
        let dims = *self.ocp.dims();
        let ds = self.ocp.settings().ds_m;
        self.it.s0 = s0;
        let mut t = 0.0;
        for k in 0..=dims.horizon {
            let rf = self.reference.at(s0 + k as f64 * ds);
            let mut x = rf.x;
            if k == 0 {
                x = *x_init;
            } else {
                let v_prev = self.it.x[dims.node(0, k - 1)][ix::V].max(1.0);
                t += ds / (0.5 * (v_prev + x[ix::V].max(1.0)));
            }
            x[ix::T] = t;
            for i in 0..dims.chains() {
                self.it.x[dims.node(i, k)] = x;
            }
            self.it.u[k] = rf.u;
        }
        self.it.xi = 0.0;
        self.it.y.iter_mut().for_each(|y| *y = 0.0);
        self.it.sigma = 0.0;
        self.it.node_slack.iter_mut().for_each(|s| *s = 0.0);
    }
}

/// The previous iterate moved to start at `s0`: every chain interpolated on the new grid,
/// the tail beyond the old horizon held at the last node (with time advancing at its
/// speed), and time re-zeroed at node 0.
pub fn shift(ocp: &Ocp, old: &Iterate, s0: f64, out: &mut Iterate) {
    let dims = ocp.dims();
    let (n, ds) = (dims.horizon, ocp.settings().ds_m);
    out.s0 = s0;
    let offset = (s0 - old.s0) / ds;
    let lerp = |p: f64| {
        let k = (p.floor().max(0.0) as usize).min(n - 1);
        (k, (p - k as f64).clamp(0.0, 1.0))
    };
    for i in 0..dims.chains() {
        let mut t0 = 0.0;
        for k in 0..=n {
            let p = k as f64 + offset;
            let mut x = [0.0; NX];
            if p <= n as f64 {
                let (a, w) = lerp(p);
                let (xa, xb) = (&old.x[dims.node(i, a)], &old.x[dims.node(i, a + 1)]);
                for r in 0..NX {
                    x[r] = xa[r] * (1.0 - w) + xb[r] * w;
                }
            } else {
                x = old.x[dims.node(i, n)];
                x[ix::T] += (p - n as f64) * ds / x[ix::V].max(1.0);
            }
            if k == 0 {
                t0 = x[ix::T];
            }
            x[ix::T] -= t0;
            out.x[dims.node(i, k)] = x;
        }
    }
    for k in 0..=n {
        let p = k as f64 + offset;
        out.u[k] = if p <= n as f64 {
            let (a, w) = lerp(p);
            std::array::from_fn(|r| old.u[a][r] * (1.0 - w) + old.u[a + 1][r] * w)
        } else {
            old.u[n]
        };
    }
    out.xi = old.xi;
    out.y.copy_from_slice(&old.y);
    out.sigma = old.sigma;
    // Node slacks move with their nodes; the new tail starts without slack.
    let rows = dims.node_rows;
    for k in 1..=n {
        let p = k as f64 + offset;
        let src = p.round() as usize;
        for j in 0..rows {
            out.node_slack[dims.node_row(k, j)] = if (1..=n).contains(&src) {
                old.node_slack[dims.node_row(src, j)]
            } else {
                0.0
            };
        }
    }
}

/// A state the model can be linearized at: finite, moving forward at a racing speed, with
/// wheelspeed and angles in a physical range.
pub fn state_is_plausible(x: &[f64; NX]) -> bool {
    x.iter().all(|v| v.is_finite())
        && (1.0..=120.0).contains(&x[ix::V])
        && x[ix::BETA].abs() < 1.5
        && x[ix::D_PHI].abs() < 1.5
        && x[ix::R].abs() < 5.0
        && (-50.0..=2000.0).contains(&x[ix::OMEGA_R])
        && x[ix::D_FZ].abs() < 20_000.0
        && x[ix::E].abs() <= MAX_LATERAL_OFFSET_M
}

/// Largest `|e|` \[m\] from the reference a state may have: the track is 6 m wide either side
/// of its centerline and the racing line stays within 5 m of it, so `|e| ≤ 11 m` on track;
/// beyond 20 m the pose or the map is wrong (the estimator bridge uses the same bound).
pub const MAX_LATERAL_OFFSET_M: f64 = 20.0;
