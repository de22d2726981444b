//! Sequential quadratic programming with a Gauss–Newton Hessian and an ℓ1 merit line search
//! (Nocedal & Wright, ch. 18), generic over the QP backend.
//!
//! One [`Sqp::step`] is one SQP iteration: linearize at the iterate, solve the QP, choose the
//! penalty, backtrack on `φ(z) = cost(z) + ν ‖c(z)‖₁` until Armijo's condition holds, and move.
//! The real-time controller calls it once per tick; [`Sqp::solve`] repeats it to convergence
//! for offline problems. Every buffer is allocated in [`Sqp::new`].

use std::time::Instant;

use crate::ocp::{Evaluation, Iterate, Ocp};
use crate::qp::{MpcQp, QpBackend, QpSolution, QpStatus, SetupError};
use crate::reference::Reference;
use crate::worker::Worker;

/// Settings of the SQP.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SqpSettings {
    /// Iteration limit of [`Sqp::solve`].
    pub max_iterations: usize,
    /// Converged when the scaled step's ∞-norm is below this…
    pub tol_step: f64,
    /// …and the largest scaled constraint violation is below this.
    pub tol_feasibility: f64,
    /// Armijo sufficient-decrease constant `η`.
    pub armijo: f64,
    /// Backtracking factor.
    pub backtrack: f64,
    /// Largest number of step reductions before the shortest step is taken anyway.
    pub max_backtracks: u32,
    /// Backtrack to the minimizer of the quadratic through `φ(0)`, `φ'(0)` and the rejected
    /// trial's `φ(α)`, kept within `[0.1 α, backtrack · α]` (N&W §3.5), instead of by the
    /// factor `backtrack` alone: fewer trials where a trial is expensive.
    pub interpolate_backtracking: bool,
    /// Initial and smallest penalty `ν`.
    pub penalty_min: f64,
    /// `ν ≥ margin · ‖multipliers‖_∞`.
    pub penalty_margin: f64,
    /// When the full step fails the merit test, try one second-order correction (one more
    /// QP solve with corrected right-hand sides) before backtracking.
    pub second_order_correction: bool,
    /// Risk-averse problems: re-simulate the particles under their feedback law at the
    /// iterate and at every line-search trial, and settle the risk variables on them
    /// ([`Ocp::simulate_particles`], [`Ocp::settle_risk_variables`]). The QP keeps the
    /// particles as variables (multiple shooting, paper §IV); the merit function sees them
    /// as what they are, functions of `(x̄, ū)`.
    pub shoot_particles: bool,
    /// With particle shooting: stop simulating a trial's particles as soon as a lower bound
    /// on its merit shows that it will be rejected and what the next trial will be
    /// ([`Ocp::simulate_trial_particles_bounded`]). The plans are the same; the rejected
    /// trials, in which particles slide and are lost, are the line search's most expensive.
    pub bounded_trials: bool,
    /// Threads for the particles' work (simulation, linearization) and the QP's Gram updates
    /// ([`QpBackend::solve_on`]): 1 (default) runs everything on the calling thread; 2 starts
    /// one persistent helper ([`crate::worker`]) in [`Sqp::new`] that takes half of the
    /// particles and half of each Gram update's output columns, with bit-identical results.
    /// Two pay only when the helper has a core of its own (docs/mpc-log.md, "One thread or two").
    pub threads: usize,
}

impl Default for SqpSettings {
    fn default() -> Self {
        Self {
            max_iterations: 200,
            tol_step: 1e-6,
            tol_feasibility: 1e-7,
            armijo: 1e-4,
            backtrack: 0.5,
            max_backtracks: 8,
            interpolate_backtracking: false,
            penalty_min: 1.0,
            penalty_margin: 2.0,
            second_order_correction: false,
            shoot_particles: true,
            bounded_trials: true,
            threads: 1,
        }
    }
}

/// Outcome of an SQP solve or iteration. `#[repr(u8)]` so it can ride in messages.
#[repr(u8)]
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SqpStatus {
    /// Step and constraint violation below tolerance.
    Converged = 0,
    /// A step was taken (the normal real-time outcome) or the iteration limit was reached.
    IterationLimit = 1,
    /// The QP had no usable solution; the iterate is unchanged.
    QpFailed = 2,
    /// The starting iterate holds a non-finite number; nothing was done.
    InfeasibleStart = 3,
}

/// Wall time of each stage of one iteration \[ns\].
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct StageTimes {
    pub linearize_ns: u64,
    pub solve_ns: u64,
    pub line_search_ns: u64,
}

/// What one SQP iteration did.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StepReport {
    pub status: SqpStatus,
    pub qp_status: QpStatus,
    pub qp_iterations: u32,
    /// Step length taken (0 when no step was taken).
    pub alpha: f64,
    /// ∞-norm of the scaled QP step.
    pub step_norm: f64,
    /// Penalty used in the merit function.
    pub penalty: f64,
    /// Line-search trials, and of them those whose particle simulation stopped early
    /// because their merit was certain to exceed the rejection bound
    /// ([`SqpSettings::bounded_trials`]).
    pub trials: u32,
    pub trials_stopped: u32,
    /// Particles whose simulation at the accepted iterate failed (they left the model's
    /// range: they spin); 0 without particle shooting.
    pub particles_lost: u32,
    /// Cost and violation after the step.
    pub eval: Evaluation,
    pub times: StageTimes,
}

/// The SQP driver and its workspace.
pub struct Sqp<B: QpBackend> {
    backend: B,
    qp: MpcQp,
    sol: QpSolution,
    trial: Iterate,
    /// Second-order-correction step.
    sol_soc: QpSolution,
    penalty: f64,
    settings: SqpSettings,
    /// The helper thread of `settings.threads = 2`.
    worker: Option<Worker>,
    /// Whether the backend has prepared or solved `qp` since its matrices were last written,
    /// so that a solve of it with other vectors may be [`QpBackend::solve_prepared`].
    matrices_seen: bool,
}

/// The next trial's step after `alpha` failed the merit test with `φ(α) − φ(0) = rise` and
/// `slope = φ'(0)` (see [`SqpSettings::interpolate_backtracking`]).
fn backtrack(settings: &SqpSettings, alpha: f64, rise: f64, slope: f64) -> f64 {
    let halved = alpha * settings.backtrack;
    // A merit that is not finite at the trial, or no descent, says nothing of the shape.
    if !(settings.interpolate_backtracking && rise.is_finite() && slope.is_finite() && slope < 0.0)
    {
        return halved;
    }
    // The quadratic's curvature: positive whenever the Armijo test failed.
    let curvature = (rise - slope * alpha) / (alpha * alpha);
    if !(curvature.is_finite() && curvature > 0.0) {
        return halved;
    }
    (-slope / (2.0 * curvature)).clamp(0.1 * alpha, halved)
}

/// The merit above which a trial at `alpha` is rejected *and* followed by the same next
/// step as its exact merit would give, so that its particles need not all be simulated
/// ([`Ocp::simulate_trial_particles_bounded`]): Armijo's test fails, and with interpolated
/// backtracking the rise is at least `4 |φ'(0)| α`, which puts the quadratic's minimizer at or
/// below the safeguard `0.1 α` that [`backtrack`] then returns. The margin covers the
/// different summation order of the bound.
fn rejection_bound(settings: &SqpSettings, phi0: f64, slope: f64, alpha: f64) -> f64 {
    let armijo = phi0 + settings.armijo * alpha * slope.min(0.0);
    let level = if settings.interpolate_backtracking && slope.is_finite() && slope < 0.0 {
        armijo.max(phi0 - 4.0 * slope * alpha)
    } else {
        armijo
    };
    level + 1e-9 * phi0.abs().max(1.0)
}

fn elapsed_ns(t: Instant) -> u64 {
    t.elapsed().as_nanos() as u64
}

impl<B: QpBackend> Sqp<B> {
    /// Allocate the QP, the backend and the workspaces for `ocp`'s dimensions.
    pub fn new(
        ocp: &Ocp,
        backend: &B::Settings,
        settings: SqpSettings,
    ) -> Result<Self, SetupError> {
        let dims = *ocp.dims();
        if !(1..=2).contains(&settings.threads) {
            return Err(SetupError::Settings {
                what: "SQP threads must be 1 or 2",
            });
        }
        let worker = if settings.threads == 2 {
            Some(Worker::start().map_err(|_| SetupError::Unsupported {
                what: "could not start the particle worker thread",
            })?)
        } else {
            None
        };
        Ok(Self {
            backend: B::setup(&dims, backend)?,
            qp: MpcQp::new(dims)?,
            sol: QpSolution::new(&dims),
            trial: Iterate::new(&dims),
            sol_soc: QpSolution::new(&dims),
            penalty: settings.penalty_min,
            settings,
            worker,
            matrices_seen: false,
        })
    }

    /// The QP of the last iteration.
    pub fn qp(&self) -> &MpcQp {
        &self.qp
    }

    /// The QP solution of the last iteration.
    pub fn solution(&self) -> &QpSolution {
        &self.sol
    }

    /// The backend's name.
    pub fn backend_name(&self) -> &'static str {
        self.backend.name()
    }

    pub fn settings(&self) -> &SqpSettings {
        &self.settings
    }

    /// The helper thread of [`SqpSettings::threads`] = 2.
    pub fn worker(&self) -> Option<&Worker> {
        self.worker.as_ref()
    }

    /// Turn particle shooting on or off ([`SqpSettings::shoot_particles`]).
    pub fn set_shoot_particles(&mut self, on: bool) {
        self.settings.shoot_particles = on;
    }

    /// The QP backend's deadline for the following solves ([`QpBackend::set_deadline`]).
    pub fn set_qp_deadline(&mut self, deadline: Option<Instant>) {
        self.backend.set_deadline(deadline);
    }

    /// Reset the merit penalty (e.g. before an unrelated problem).
    pub fn reset_penalty(&mut self) {
        self.penalty = self.settings.penalty_min;
    }

    /// One SQP iteration from `it`, which is updated in place (unchanged when the QP fails):
    /// [`Sqp::linearize`] and [`Sqp::step_linearized`].
    pub fn step(&mut self, ocp: &mut Ocp, it: &mut Iterate, reference: &Reference) -> StepReport {
        if !it.is_finite() {
            return self.infeasible_start();
        }
        let t = Instant::now();
        let lost = self.linearize(ocp, it, reference);
        self.step_linearized(ocp, it, reference, lost, elapsed_ns(t))
    }

    /// The first stage of [`Sqp::step`]: linearize at `it` into the QP that the next
    /// [`Sqp::step_linearized`] solves. With particle shooting the particles are re-simulated
    /// first (so `it` changes); returns how many of them were lost.
    pub fn linearize(&mut self, ocp: &mut Ocp, it: &mut Iterate, reference: &Reference) -> u32 {
        let _span = tracing::info_span!("sqp.linearize").entered();
        self.matrices_seen = false;
        if self.shoots(ocp) {
            ocp.shoot_and_linearize(it, reference, &mut self.qp, self.worker.as_ref()) as u32
        } else {
            ocp.linearize_on(it, reference, &mut self.qp, self.worker.as_ref());
            0
        }
    }

    /// After `it`'s node 0 moved, bring the QP linearized there up to date
    /// ([`Ocp::linearize_initial_intervals`]): the QP is then the one [`Sqp::linearize`]
    /// would give at `it` without re-simulating the particles.
    pub fn linearize_initial_intervals(&mut self, ocp: &Ocp, it: &Iterate, reference: &Reference) {
        let _span = tracing::info_span!("sqp.linearize").entered();
        ocp.linearize_initial_intervals(it, reference, &mut self.qp);
    }

    /// Do now the QP backend's work that depends on the last linearization's matrices alone
    /// ([`QpBackend::prepare_matrices`]: condensing), which the next solve then skips as long
    /// as only vectors change ([`Sqp::linearize_initial_intervals`]).
    pub fn prepare_qp(&mut self) {
        let _span = tracing::info_span!("sqp.prepare_qp").entered();
        self.backend
            .prepare_matrices(&self.qp, self.worker.as_ref());
        self.matrices_seen = true;
    }

    /// The QP solved into `sol`: by [`QpBackend::solve_prepared`] when the backend has seen
    /// its matrices (the SQP alone writes them, so it knows).
    fn solve_qp(&mut self, soc: bool) -> QpStatus {
        let sol = if soc {
            &mut self.sol_soc
        } else {
            &mut self.sol
        };
        let worker = self.worker.as_ref();
        let status = if self.matrices_seen {
            self.backend.solve_prepared(&self.qp, sol, worker)
        } else {
            self.backend.solve_on(&self.qp, sol, worker)
        };
        self.matrices_seen = true;
        status
    }

    /// The rest of an SQP iteration from `it` on the QP as last linearized there: solve it,
    /// choose the penalty, search the line and move. `lost` is the particle count the
    /// linearization lost and `linearize_ns` its time, for the report.
    pub fn step_linearized(
        &mut self,
        ocp: &mut Ocp,
        it: &mut Iterate,
        reference: &Reference,
        lost: u32,
        linearize_ns: u64,
    ) -> StepReport {
        let mut times = StageTimes {
            linearize_ns,
            ..StageTimes::default()
        };
        let mut report = self.infeasible_start();
        report.particles_lost = lost;
        let shoot = self.shoots(ocp);

        let t = Instant::now();
        let span = tracing::info_span!("sqp.qp_solve").entered();
        let qp_status = self.solve_qp(false);
        drop(span);
        times.solve_ns = elapsed_ns(t);
        report.qp_status = qp_status;
        report.qp_iterations = self.sol.iterations;
        if !qp_status.is_usable() {
            report.status = SqpStatus::QpFailed;
            report.eval = ocp.evaluate(it, reference);
            report.times = times;
            return report;
        }

        let t = Instant::now();
        let _span = tracing::info_span!("sqp.line_search").entered();
        let step_norm = self.step_norm();
        let eval0 = ocp.evaluate(it, reference);
        let linear_violated = eval0.max_infeasibility > self.settings.tol_feasibility;
        self.penalty = self
            .penalty
            .max(self.settings.penalty_margin * self.multiplier_norm(linear_violated))
            .max(self.settings.penalty_min);
        let nu = self.penalty;
        let phi0 = eval0.cost + nu * eval0.violation;
        // Directional derivative of φ along the QP step (N&W eq. 18.29).
        let slope = self.cost_slope() - nu * eval0.violation;
        let mut alpha = 1.0;
        let mut eval = eval0;
        let mut soc_taken = false;
        let mut lost = report.particles_lost;
        let soc = self.settings.second_order_correction;
        for attempt in 0..=self.settings.max_backtracks {
            report.trials += 1;
            ocp.apply_step(it, &self.sol, alpha, &mut self.trial);
            if shoot {
                // A trial that may be rejected only needs enough of its particles to show
                // that it is; the last one is taken whatever its merit, and a full step
                // with a second-order correction needs its merit.
                let decidable = self.settings.bounded_trials
                    && attempt < self.settings.max_backtracks
                    && !(attempt == 0 && soc);
                let worker = self.worker.as_ref();
                if decidable {
                    let bound = rejection_bound(&self.settings, phi0, slope, alpha);
                    match ocp.simulate_trial_particles_bounded(
                        &mut self.trial,
                        reference,
                        worker,
                        nu,
                        bound,
                    ) {
                        Some(l) => lost = l as u32,
                        None => {
                            report.trials_stopped += 1;
                            alpha = backtrack(&self.settings, alpha, bound - phi0, slope);
                            continue;
                        }
                    }
                } else {
                    lost =
                        ocp.simulate_trial_particles_on(&mut self.trial, reference, worker) as u32;
                }
                ocp.settle_risk_variables(&mut self.trial, reference);
            }
            eval = ocp.evaluate(&self.trial, reference);
            let mut phi = eval.cost + nu * eval.violation;
            let eta = self.settings.armijo;
            let armijo =
                |phi: f64, a: f64| phi.is_finite() && phi <= phi0 + eta * a * slope.min(0.0);
            if attempt == 0 && !armijo(phi, 1.0) && self.settings.second_order_correction {
                // new right-hand sides, the same matrices
                ocp.second_order_correction(&self.trial, reference, &mut self.qp);
                let soc_status = self.solve_qp(true);
                if soc_status.is_usable() {
                    ocp.apply_step(it, &self.sol_soc, 1.0, &mut self.trial);
                    let soc_eval = ocp.evaluate(&self.trial, reference);
                    let soc_phi = soc_eval.cost + nu * soc_eval.violation;
                    if armijo(soc_phi, 1.0) {
                        eval = soc_eval;
                        phi = soc_phi;
                        soc_taken = true;
                    } else {
                        ocp.apply_step(it, &self.sol, alpha, &mut self.trial);
                    }
                }
            }
            if armijo(phi, alpha) || attempt == self.settings.max_backtracks {
                break;
            }
            alpha = backtrack(&self.settings, alpha, phi - phi0, slope);
        }
        if soc_taken {
            std::mem::swap(&mut self.sol, &mut self.sol_soc);
        }
        if self.trial.is_finite() && eval.cost.is_finite() {
            it.copy_from(&self.trial);
            report.particles_lost = lost;
        } else {
            alpha = 0.0;
            eval = eval0;
        }
        times.line_search_ns = elapsed_ns(t);

        let converged = alpha * step_norm <= self.settings.tol_step
            && eval.max_defect.max(eval.max_infeasibility) <= self.settings.tol_feasibility;
        report.status = if converged {
            SqpStatus::Converged
        } else {
            SqpStatus::IterationLimit
        };
        report.alpha = alpha;
        report.step_norm = step_norm;
        report.penalty = nu;
        report.eval = eval;
        report.times = times;
        report
    }

    /// The report of an iteration that did nothing: the iterate holds a non-finite number.
    fn infeasible_start(&self) -> StepReport {
        StepReport {
            status: SqpStatus::InfeasibleStart,
            qp_status: QpStatus::InvalidData,
            qp_iterations: 0,
            alpha: 0.0,
            step_norm: 0.0,
            penalty: self.penalty,
            trials: 0,
            trials_stopped: 0,
            particles_lost: 0,
            eval: Evaluation::default(),
            times: StageTimes::default(),
        }
    }

    /// Whether the particles are shot ([`SqpSettings::shoot_particles`], with particles).
    fn shoots(&self, ocp: &Ocp) -> bool {
        self.settings.shoot_particles && ocp.dims().particles > 0
    }

    /// Iterate to convergence or the iteration limit (offline use). Returns the last
    /// iteration's report and the number of iterations.
    pub fn solve(
        &mut self,
        ocp: &mut Ocp,
        it: &mut Iterate,
        reference: &Reference,
    ) -> (StepReport, usize) {
        self.solve_with(ocp, it, reference, |_, _| {})
    }

    /// [`Sqp::solve`], calling `on_step(iteration, report)` after every iteration.
    pub fn solve_with(
        &mut self,
        ocp: &mut Ocp,
        it: &mut Iterate,
        reference: &Reference,
        mut on_step: impl FnMut(usize, &StepReport),
    ) -> (StepReport, usize) {
        let mut last = self.step(ocp, it, reference);
        on_step(1, &last);
        let mut iterations = 1;
        while last.status == SqpStatus::IterationLimit && iterations < self.settings.max_iterations
        {
            last = self.step(ocp, it, reference);
            iterations += 1;
            on_step(iterations, &last);
        }
        (last, iterations)
    }

    /// ∞-norm of the scaled QP step.
    fn step_norm(&self) -> f64 {
        let s = &self.sol;
        let mut n = s.d_xi.abs().max(s.d_sigma.abs());
        for v in
            s.dx.iter()
                .flat_map(|v| v.iter())
                .chain(s.du.iter().flat_map(|v| v.iter()))
        {
            n = n.max(v.abs());
        }
        s.d_y
            .iter()
            .chain(&s.d_node_slack)
            .fold(n, |a, v| a.max(v.abs()))
    }

    /// ∞-norm of the multipliers that the merit's penalty must dominate (N&W Thm. 18.2):
    /// those of the nonlinear constraints (dynamics, hard node rows such as adhesion), and,
    /// when `linear_too` (the iterate violates an inequality), every multiplier.
    ///
    /// The linear inequalities (soft track rows and their slacks, control bounds, CVaR rows,
    /// `y, σ ≥ 0`) hold at every trial point between a feasible iterate and the QP step, so
    /// they add no violation to the merit; their multipliers are, at a slack's bound, the
    /// slack's own weight (100), and letting them set `ν` made the nominal defects 2000×
    /// dearer than they are, and the line search cut every step.
    fn multiplier_norm(&self, linear_too: bool) -> f64 {
        let s = &self.sol;
        let dynamics = s.lambda_dyn.iter().flat_map(|v| v.iter());
        let hard_rows = s
            .mu_node
            .iter()
            .zip(&self.qp.node_rows)
            .filter(|(_, row)| linear_too || row.soft_weight == 0.0)
            .map(|(mu, _)| mu);
        let nonlinear = dynamics
            .chain(hard_rows)
            .fold(0.0_f64, |a, v| a.max(v.abs()));
        if !linear_too {
            return nonlinear;
        }
        let vecs = s.mu_u.iter().flat_map(|v| v.iter());
        let scalars = s
            .mu_cvar_plus
            .iter()
            .chain(&s.mu_cvar_minus)
            .chain(&s.mu_y)
            .chain(&s.mu_node_slack)
            .chain([&s.mu_sum, &s.mu_sigma]);
        vecs.chain(scalars)
            .fold(nonlinear, |a: f64, v| a.max(v.abs()))
    }

    /// Gradient of the cost along the step: `gᵀΔ` (the QP's linear term is the cost gradient).
    fn cost_slope(&self) -> f64 {
        let (q, s) = (&self.qp, &self.sol);
        let mut d = q.g_xi * s.d_xi;
        for (g, x) in q.gx.iter().zip(&s.dx) {
            d += g.dot(x);
        }
        for (g, u) in q.gu.iter().zip(&s.du) {
            d += g.dot(u);
        }
        for (g, y) in q.g_y.iter().zip(&s.d_y) {
            d += g * y;
        }
        if let Some(cv) = &q.cvar {
            d += cv.slack_weight * s.d_sigma;
        }
        for (row, ds) in q.node_rows.iter().zip(&s.d_node_slack) {
            d += row.soft_weight * ds;
        }
        d
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn interpolating() -> SqpSettings {
        SqpSettings {
            interpolate_backtracking: true,
            ..SqpSettings::default()
        }
    }

    #[test]
    fn backtracking_finds_the_minimizer_of_a_quadratic_merit() {
        // φ(α) = 1 − 2α + cα², rejected at α; its minimizer 1/c lies within [0.1 α, 0.5 α].
        let s = interpolating();
        for (c, alpha) in [(3.0, 1.0), (8.0, 0.5), (40.0, 0.125)] {
            let phi = |a: f64| 1.0 - 2.0 * a + c * a * a;
            let next = backtrack(&s, alpha, phi(alpha) - phi(0.0), -2.0);
            assert!((next - 1.0 / c).abs() < 1e-12, "c = {c}: {next}");
        }
    }

    #[test]
    fn backtracking_stays_within_its_safeguards() {
        let s = interpolating();
        // A huge rise asks for a tiny step: no less than a tenth.
        assert_eq!(backtrack(&s, 0.5, 1e9, -1.0), 0.05);
        // A rise barely above the Armijo line asks for more than half: no more than half.
        assert_eq!(backtrack(&s, 1.0, -0.9, -1.0), 0.5);
        // No descent, or a merit that is not finite: halve.
        assert_eq!(backtrack(&s, 1.0, 1.0, 0.5), 0.5);
        assert_eq!(backtrack(&s, 1.0, f64::NAN, -1.0), 0.5);
        assert_eq!(backtrack(&s, 1.0, f64::INFINITY, -1.0), 0.5);
        // Off: halve, whatever the merit.
        assert_eq!(backtrack(&SqpSettings::default(), 1.0, 3.0, -2.0), 0.5);
    }

    #[test]
    fn a_merit_above_the_rejection_bound_is_rejected_with_the_bounds_next_step() {
        // Whatever the merit beyond the bound, Armijo's test fails and the next step is the
        // one the bound itself gives: stopping a trial there changes nothing.
        for s in [interpolating(), SqpSettings::default()] {
            for (phi0, slope, alpha) in [
                (10.0, -3.0, 1.0),
                (2e3, -1.5e3, 0.1),
                (0.5, -1e-6, 1.0 / 64.0),
                (1.0, 0.2, 1.0),
                (-4.0, -1.0, 0.5),
            ] {
                let bound = rejection_bound(&s, phi0, slope, alpha);
                let at_bound = backtrack(&s, alpha, bound - phi0, slope);
                for beyond in [1e-12, 1e-6, 1e-2, 1.0, 1e3, 1e9] {
                    let phi = bound + beyond * phi0.abs().max(1.0);
                    let armijo = phi <= phi0 + s.armijo * alpha * slope.min(0.0);
                    assert!(!armijo, "φ0 = {phi0}, slope = {slope}: φ = {phi} passes");
                    let next = backtrack(&s, alpha, phi - phi0, slope);
                    assert_eq!(next, at_bound, "φ0 = {phi0}, slope = {slope}, φ = {phi}");
                }
                if s.interpolate_backtracking && slope < 0.0 {
                    assert_eq!(at_bound, 0.1 * alpha);
                } else {
                    assert_eq!(at_bound, 0.5 * alpha);
                }
            }
        }
        // Below the bound the interpolation still picks its own step.
        let s = interpolating();
        let below = rejection_bound(&s, 10.0, -3.0, 1.0) - 5.0;
        assert!(backtrack(&s, 1.0, below - 10.0, -3.0) > 0.1);
    }
}
