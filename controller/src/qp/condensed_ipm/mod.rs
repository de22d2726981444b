//! Real-time backend: condensing plus a dense primal–dual interior-point method.
//!
//! Every solve
//! 1. condenses the states away (`condense`): with node 0 fixed, each chain's states are
//!    affine in the controls, `Δx^i_k = S^i_k Δū + c^i_k`, which leaves a dense QP in
//!    `w = (Δū_1..Δū_N, Δξ, Δy, Δσ, Δs_node)` whose rows are the control boxes (simple
//!    bounds), the nominal node rows and the CVaR rows (dense, through `S`), the sum row and
//!    the bounds of `Δy`, `Δσ` and the node-row slacks;
//! 2. runs Mehrotra's predictor–corrector method with Gondzio's centrality correctors on it
//!    (`ipm`), factoring the normal matrix `H + GᵀDG` of the `3N + 1` dense variables once
//!    per iteration, the other variables eliminated in closed form (`normal`);
//! 3. recovers the states by forward substitution and every multiplier in [`QpSolution`]'s
//!    convention, the dynamics multipliers by an adjoint recursion (`recover`). An iterate
//!    that meets the condensed tolerances is recovered at once and is `Solved` only if it is
//!    stationary in the full space as well (`tol_full_space`; `ipm`, "Termination").
//!
//! Step 1 depends mostly on the QP's matrices. [`QpBackend::prepare_matrices`] does it ahead
//! of the solve, and [`QpBackend::solve_prepared`] of a QP whose vectors alone changed since
//! (the prepared tick's QP, a second-order correction's) then condenses only those: the
//! affine parts `c^i_k`, the gradient and the sides, from the chains' `C⁻¹`, `P`, `Q`, `R`
//! and `S^i` kept in the workspace, ≈ 0.5 Mflop at M = 10 against 13, with the same bits.
//!
//! # Cost (N = 32)
//! Condensing is `≈ 1.0 + 1.2·M` Mflop (the `S` recursion and each chain's state Hessian as a
//! staircase Gram update); an iteration is `≈ 0.4 + 0.14·M` Mflop (the CVaR rows' Gram update
//! dominates for `M ≥ 10`; the `97 × 97` Cholesky factor is 0.3 Mflop). The `S_k` have
//! nonzeros only in the columns of `ū_1..ū_k`, and every kernel skips the zero part, which
//! saves about two thirds of the work. Measured in `benches/qp_backends.rs`.
//!
//! # Why condensing
//! The particles share all of `ū`, so a Riccati recursion on the uncondensed problem must
//! carry the stacked state (`8(M + 1) + 1` wide) and its dense cost-to-go: `≈ 80 n²` flops a
//! stage, quadratic in `M`, where an iteration here is linear in `M`. At `M = 10` one such
//! sweep takes longer than this whole solve (`tests/riccati_alternative.rs`, docs/mpc.md).
//!
//! [`IpmWorkspace::new`] allocates everything at setup; `solve` allocates nothing
//! (`tests/alloc_condensed_ipm.rs`). The dense products run on register-tiled kernels
//! (`kernels`), with AVX2/FMA or AVX-512 where the CPU has them.
//!
//! Only [`InitialNode::Fixed`] is supported.

mod condense;
mod ipm;
mod kernels;
mod normal;
mod recover;
mod rows;
#[cfg(test)]
mod test_util;
mod workspace;

pub use kernels::Isa;
pub use workspace::{IpmStats, IpmWorkspace};

use std::time::{Duration, Instant};

use model::vehicle::ix;

use super::{InitialNode, MpcQp, QpBackend, QpDims, QpSolution, QpStatus, SetupError, kkt};
use crate::worker::Worker;
use ipm::Outcome;

/// [`CondensedIpmSettings::sensitivity_cap`]'s default. On the dry lap at M = 100 the largest
/// entry of a particle's `S_k` was below `1e2` in 96 % of the condensings and reached `1e15`;
/// every cold start whose factorization failed even at the largest regularization had a
/// condensed Hessian diagonal of `1e13`–`1e21`, a chain's `S` of `1e6` or more. At M = 10 on
/// the same lap no chain passed `1e6`.
pub const SENSITIVITY_CAP: f64 = 1e6;

/// Settings of [`CondensedIpm`].
#[derive(Clone, Debug, PartialEq)]
pub struct CondensedIpmSettings {
    /// Interior-point iteration limit.
    pub max_iter: u32,
    /// Relative primal and dual residual tolerance (see `ipm` for the scaling).
    pub tol_feas: f64,
    /// Absolute and relative tolerances on the complementarity gap `sᵀz`.
    pub tol_gap_abs: f64,
    pub tol_gap_rel: f64,
    /// Full-space stationarity of a Solved iterate, relative as in
    /// [`kkt::relative_residuals`]; the check uses `max(tol_feas, tol_full_space)`. The
    /// condensed QP's terms can be `1e4` times the full space's (on long unstable chains), and
    /// their rounding leaves `1e-8`–`1e-7` there, so this cannot be much tighter (`ipm`).
    pub tol_full_space: f64,
    /// Tolerances for [`QpStatus::AlmostSolved`] when the iteration stalls or runs out.
    pub reduced_tol_feas: f64,
    pub reduced_tol_gap_abs: f64,
    pub reduced_tol_gap_rel: f64,
    /// Tolerance of the primal- and dual-infeasibility certificates.
    pub tol_infeas: f64,
    /// Fraction `η` of the step to the boundary of the positive orthant.
    pub step_fraction: f64,
    /// Added to the diagonal of every normal matrix (then ×100 per failed factorization,
    /// four times).
    pub regularization: f64,
    /// Most Gondzio centrality correctors per iteration (each one more solve with the same
    /// factorization; kept only while it lengthens the step).
    pub centrality_correctors: u32,
    /// The same for the nominal QP (M = 0), whose factorization is cheap: there a corrector
    /// costs about what the iteration it saves does (docs/mpc-log.md, "Warm start of the
    /// condensed IPM").
    pub centrality_correctors_nominal: u32,
    /// Most iterative-refinement steps of an iteration's final direction when the weights are
    /// stiff (each about a tenth of an iteration's work; taken only while the dual-residual
    /// block is off by more than `0.1·tol_feas`).
    pub refine_steps: u32,
    /// Start from the previous solve's duals and the new QP's margins (with a zero step)
    /// instead of the cold least-squares point: in the real-time iteration it saves about half
    /// of the iterations (see `ipm::warm_start`). The first solve after setup or
    /// [`CondensedIpm::reset_warm_start`], and any after an unusable one, starts cold.
    pub warm_start: bool,
    /// Smallest slack, and smallest complementarity product `s·z`, of a warm start.
    pub warm_start_floor: f64,
    /// Instruction set of the dense kernels; `None` picks the best the CPU has (a specific one
    /// is for benchmarks and tests, and must be available).
    pub isa: Option<Isa>,
    /// Largest entry of a particle's condensed sensitivities `S_k` (scaled units) that
    /// condensing accepts; beyond it the QP is a [`QpStatus::NumericalError`] at once
    /// (`condense`, "Chains too unstable to condense"). `∞`: no cap.
    pub sensitivity_cap: f64,
    /// End the solve at the first step that goes backwards once an iterate has met the
    /// reduced tolerances, returning the last such iterate as [`QpStatus::AlmostSolved`]
    /// (clarabel's rule; `ipm::went_backwards`). Off, the default, the iteration goes on to
    /// its limit or its collapse and returns that iterate then. On, the risk-averse tick's p99
    /// at M = 10 falls by a quarter, but the closed loop completed 476 of 480 runs against 479
    /// (docs/mpc-log.md, "The IPM going backwards").
    pub stop_going_backwards: bool,
}

impl Default for CondensedIpmSettings {
    fn default() -> Self {
        Self {
            max_iter: 100,
            tol_feas: 1e-8,
            tol_gap_abs: 1e-8,
            tol_gap_rel: 1e-8,
            tol_full_space: 1e-7,
            reduced_tol_feas: 1e-5,
            reduced_tol_gap_abs: 5e-5,
            reduced_tol_gap_rel: 5e-5,
            tol_infeas: 1e-8,
            step_fraction: 0.99,
            regularization: 1e-11,
            centrality_correctors: 4,
            centrality_correctors_nominal: 0,
            refine_steps: 3,
            warm_start: true,
            warm_start_floor: 1e-2,
            isa: None,
            sensitivity_cap: SENSITIVITY_CAP,
            stop_going_backwards: false,
        }
    }
}

impl CondensedIpmSettings {
    /// Check every field is in range.
    pub fn validate(&self) -> Result<(), SetupError> {
        let bad = |what| Err(SetupError::Settings { what });
        if self.max_iter == 0 {
            return bad("condensed IPM max_iter must be ≥ 1");
        }
        let unit = |t: f64| t.is_finite() && t > 0.0 && t < 1.0;
        let tols = [
            self.tol_feas,
            self.tol_gap_abs,
            self.tol_gap_rel,
            self.tol_full_space,
            self.reduced_tol_feas,
            self.reduced_tol_gap_abs,
            self.reduced_tol_gap_rel,
            self.tol_infeas,
        ];
        if !tols.into_iter().all(unit) {
            return bad("condensed IPM tolerances must lie in (0, 1)");
        }
        if self.reduced_tol_feas < self.tol_feas
            || self.reduced_tol_gap_abs < self.tol_gap_abs
            || self.reduced_tol_gap_rel < self.tol_gap_rel
        {
            return bad("condensed IPM reduced tolerances must not be tighter than the tolerances");
        }
        if !unit(self.step_fraction) {
            return bad("condensed IPM step_fraction must lie in (0, 1)");
        }
        if !(self.regularization.is_finite() && self.regularization >= 0.0) {
            return bad("condensed IPM regularization must be finite and ≥ 0");
        }
        if !(self.warm_start_floor.is_finite() && self.warm_start_floor > 0.0) {
            return bad("condensed IPM warm_start_floor must be finite and > 0");
        }
        if self.sensitivity_cap.is_nan() || self.sensitivity_cap <= 0.0 {
            return bad("condensed IPM sensitivity_cap must be > 0 (∞: no cap)");
        }
        Ok(())
    }
}

/// Wall time of the stages of the last solve \[ns\]. `recover_ns` includes the recoveries of
/// the IPM's full-space checks (a Solved iterate's is its only one).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct SolveTimes {
    pub condense_ns: u64,
    pub ipm_ns: u64,
    pub recover_ns: u64,
}

/// [`QpBackend`] that condenses the states and solves the dense QP by an interior-point
/// method (module docs).
pub struct CondensedIpm {
    ws: IpmWorkspace,
    settings: CondensedIpmSettings,
    times: SolveTimes,
    /// [`QpBackend::set_deadline`]'s: checked before condensing and before every iteration.
    deadline: Option<Instant>,
    /// Whether `ws` holds the condensing of the matrices of the QP last prepared or solved
    /// ([`QpBackend::solve_prepared`] then condenses only the vectors).
    condensed: bool,
}

impl CondensedIpm {
    /// The workspace, for diagnostics.
    pub fn workspace(&self) -> &IpmWorkspace {
        &self.ws
    }

    /// Extra work of the last solve (correctors, accuracy repairs).
    pub fn stats(&self) -> IpmStats {
        self.ws.stats
    }

    /// Stage times of the last solve.
    pub fn times(&self) -> SolveTimes {
        self.times
    }

    /// Forget the previous solve (the next warm-started solve starts cold).
    pub fn reset_warm_start(&mut self) {
        self.ws.prev_valid = false;
    }

    /// Whether `qp` and `sol` have this backend's dimensions and structure and `qp` holds only
    /// numbers it may see.
    fn accepts(&self, qp: &MpcQp, sol: &QpSolution) -> bool {
        self.accepts_qp(qp) && kkt::shapes_match(qp, sol)
    }

    /// [`CondensedIpm::accepts`] without the solution.
    fn accepts_qp(&self, qp: &MpcQp) -> bool {
        let bounds_ok = |lo: f64, hi: f64| lo != f64::INFINITY && hi != f64::NEG_INFINITY;
        qp.dims == self.ws.layout.dims
            && qp.cvar.as_ref().is_none_or(|c| c.e_index == ix::E)
            && qp.is_finite()
            && qp
                .u_lo
                .iter()
                .zip(&qp.u_hi)
                .all(|(lo, hi)| lo.iter().zip(hi.iter()).all(|(&l, &h)| bounds_ok(l, h)))
            && qp.node_rows.iter().all(|r| bounds_ok(r.lo, r.hi))
    }
}

/// Whether a hard two-sided bound is contradictory: a certificate of infeasibility by itself.
fn crossed(qp: &MpcQp) -> bool {
    qp.u_lo
        .iter()
        .zip(&qp.u_hi)
        .any(|(lo, hi)| lo.iter().zip(hi.iter()).any(|(l, h)| l > h))
        || qp
            .node_rows
            .iter()
            .any(|r| r.soft_weight <= 0.0 && r.lo > r.hi)
}

impl QpBackend for CondensedIpm {
    type Settings = CondensedIpmSettings;

    fn setup(dims: &QpDims, settings: &CondensedIpmSettings) -> Result<Self, SetupError> {
        dims.validate()?;
        settings.validate()?;
        if dims.initial != InitialNode::Fixed {
            return Err(SetupError::Unsupported {
                what: "the condensed IPM needs a fixed node 0",
            });
        }
        let mut ws = IpmWorkspace::new(dims);
        ws.sensitivity_cap = settings.sensitivity_cap;
        if let Some(isa) = settings.isa {
            if !isa.available() {
                return Err(SetupError::Unsupported {
                    what: "this CPU lacks the requested instruction set",
                });
            }
            ws.isa = isa;
        }
        Ok(Self {
            ws,
            settings: settings.clone(),
            times: SolveTimes::default(),
            deadline: None,
            condensed: false,
        })
    }

    /// Solve `qp` into `sol`. Data that [`MpcQp::is_finite`] rejects, a bound infinite on the
    /// wrong side, or arrays or `e_index` that do not match the setup give
    /// [`QpStatus::InvalidData`] and leave `sol` untouched. A crossed bound (`lo > hi`) is
    /// [`QpStatus::PrimalInfeasible`] at once (`sol` untouched but `iterations = 0` and a NaN
    /// `objective`); otherwise `sol` holds the last iterate, with a NaN `objective` when
    /// infeasible. Past [`QpBackend::set_deadline`]'s deadline it stops before the next
    /// iteration (before condensing: with `sol` untouched and `iterations = 0`).
    fn solve(&mut self, qp: &MpcQp, sol: &mut QpSolution) -> QpStatus {
        self.solve_on(qp, sol, None)
    }

    /// [`QpBackend::solve`]; with `worker`, the Gram updates of condensing and of every
    /// normal matrix split their output columns with it (the same bits as one thread).
    fn solve_on(&mut self, qp: &MpcQp, sol: &mut QpSolution, worker: Option<&Worker>) -> QpStatus {
        self.solve_with(qp, sol, worker, false)
    }

    fn prepare_matrices(&mut self, qp: &MpcQp, worker: Option<&Worker>) {
        self.condensed =
            self.accepts_qp(qp) && condense::condense_in_place(&mut self.ws, qp, worker).is_ok();
    }

    fn solve_prepared(
        &mut self,
        qp: &MpcQp,
        sol: &mut QpSolution,
        worker: Option<&Worker>,
    ) -> QpStatus {
        let condensed = self.condensed;
        self.solve_with(qp, sol, worker, condensed)
    }

    fn set_deadline(&mut self, deadline: Option<Instant>) {
        self.deadline = deadline;
    }

    fn name(&self) -> &'static str {
        "condensed-ipm"
    }
}

impl CondensedIpm {
    /// A solve; with `condensed`, `ws` holds the condensing of `qp`'s matrices already.
    fn solve_with(
        &mut self,
        qp: &MpcQp,
        sol: &mut QpSolution,
        worker: Option<&Worker>,
        condensed: bool,
    ) -> QpStatus {
        // whatever happens below, `ws` no longer holds another QP's matrices
        self.condensed &= condensed;
        if !self.accepts(qp, sol) {
            return QpStatus::InvalidData;
        }
        if crossed(qp) {
            sol.iterations = 0;
            sol.objective = f64::NAN;
            return QpStatus::PrimalInfeasible;
        }
        let t0 = Instant::now();
        if self.deadline.is_some_and(|d| t0 >= d) {
            sol.iterations = 0;
            return QpStatus::MaxTime;
        }
        if condensed {
            condense::recondense_vectors(&mut self.ws, qp);
        } else if condense::condense_in_place(&mut self.ws, qp, worker).is_err() {
            self.condensed = false;
            sol.iterations = 0;
            sol.objective = f64::NAN;
            return QpStatus::NumericalError;
        }
        self.condensed = true;
        let t1 = Instant::now();
        // a Solved iterate was recovered into `sol` by the full-space check; its time counts
        // as recovery
        let mut checks = Duration::ZERO;
        let mut full_space = |ws: &mut IpmWorkspace| {
            let t = Instant::now();
            let stationarity = recover::recover(ws, qp, sol);
            checks += t.elapsed();
            stationarity
        };
        let (outcome, iterations) = ipm::run(
            &mut self.ws,
            &self.settings,
            worker,
            self.deadline,
            &mut full_space,
        );
        let t2 = Instant::now();
        if outcome != Outcome::Solved {
            recover::recover(&mut self.ws, qp, sol);
        }
        let ns = |d: Duration| d.as_nanos() as u64;
        self.times = SolveTimes {
            condense_ns: ns(t1 - t0),
            ipm_ns: ns((t2 - t1).saturating_sub(checks)),
            recover_ns: ns(t2.elapsed() + checks),
        };
        sol.iterations = iterations;
        let status = match outcome {
            Outcome::Solved => QpStatus::Solved,
            Outcome::AlmostSolved => QpStatus::AlmostSolved,
            Outcome::MaxIterations => QpStatus::MaxIterations,
            Outcome::MaxTime => QpStatus::MaxTime,
            Outcome::PrimalInfeasible => QpStatus::PrimalInfeasible,
            Outcome::DualInfeasible => QpStatus::DualInfeasible,
            Outcome::NumericalError => QpStatus::NumericalError,
        };
        if matches!(
            status,
            QpStatus::PrimalInfeasible | QpStatus::DualInfeasible
        ) {
            sol.objective = f64::NAN;
        }
        status
    }
}
