//! Real-time backend: condensing plus a dense primal–dual interior-point method.
//!
//! Every solve
//! 1. condenses the states away (`condense`): with node 0 fixed, each chain's states are
//!    affine in the controls, `Δx^i_k = S^i_k Δū + c^i_k`, which leaves a dense QP in
//!    `w = (Δū_1..Δū_N, Δξ, Δy)` — `3N + 1 + M` variables — whose rows are the control boxes
//!    (simple bounds), the nominal node rows and the CVaR rows (dense, through `S`), the sum
//!    row and the `Δy` bounds;
//! 2. runs Mehrotra's predictor–corrector method on it (`ipm`), factoring the normal matrix
//!    `H + GᵀDG` once per iteration with the `Δy` block eliminated in closed form (`normal`);
//! 3. recovers the states by forward substitution and every multiplier in [`QpSolution`]'s
//!    convention, the dynamics multipliers by an adjoint recursion (`recover`).
//!
//! [`IpmWorkspace::new`] allocates everything at setup; `solve` allocates nothing. The dense
//! products run on register-tiled kernels (`kernels`), with AVX2/FMA where the CPU has them.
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

pub use workspace::IpmWorkspace;

use model::vehicle::ix;

use super::{InitialNode, MpcQp, QpBackend, QpDims, QpSolution, QpStatus, SetupError, kkt};
use ipm::Outcome;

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
    /// Most iterative-refinement steps per Newton solve (each about a tenth of an iteration's
    /// work; taken only while the dual-residual block is off by more than `0.1·tol_feas`).
    pub refine_steps: u32,
    /// Start from the previous solve's slacks and duals (with a zero step) instead of the
    /// cold least-squares point.
    pub warm_start: bool,
    /// Smallest slack and dual of a warm start.
    pub warm_start_floor: f64,
}

impl Default for CondensedIpmSettings {
    fn default() -> Self {
        Self {
            max_iter: 100,
            tol_feas: 1e-8,
            tol_gap_abs: 1e-8,
            tol_gap_rel: 1e-8,
            reduced_tol_feas: 1e-5,
            reduced_tol_gap_abs: 5e-5,
            reduced_tol_gap_rel: 5e-5,
            tol_infeas: 1e-8,
            step_fraction: 0.99,
            regularization: 1e-11,
            centrality_correctors: 4,
            refine_steps: 3,
            warm_start: false,
            warm_start_floor: 1e-2,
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
        Ok(())
    }
}

/// [`QpBackend`] that condenses the states and solves the dense QP by an interior-point
/// method (module docs).
pub struct CondensedIpm {
    ws: IpmWorkspace,
    settings: CondensedIpmSettings,
}

impl CondensedIpm {
    /// The workspace, for diagnostics.
    pub fn workspace(&self) -> &IpmWorkspace {
        &self.ws
    }

    /// Forget the previous solve (the next warm-started solve starts cold).
    pub fn reset_warm_start(&mut self) {
        self.ws.prev_valid = false;
    }

    /// Whether `qp` and `sol` have this backend's dimensions and structure and `qp` holds only
    /// numbers it may see.
    fn accepts(&self, qp: &MpcQp, sol: &QpSolution) -> bool {
        let bounds_ok = |lo: f64, hi: f64| lo != f64::INFINITY && hi != f64::NEG_INFINITY;
        qp.dims == self.ws.layout.dims
            && kkt::shapes_match(qp, sol)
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
        Ok(Self {
            ws: IpmWorkspace::new(dims),
            settings: settings.clone(),
        })
    }

    /// Solve `qp` into `sol`. Data that [`MpcQp::is_finite`] rejects, a bound infinite on the
    /// wrong side, or arrays or `e_index` that do not match the setup give
    /// [`QpStatus::InvalidData`] and leave `sol` untouched. A crossed bound (`lo > hi`) is
    /// [`QpStatus::PrimalInfeasible`] at once (`sol` untouched but `iterations = 0` and a NaN
    /// `objective`); otherwise `sol` holds the last iterate, with a NaN `objective` when
    /// infeasible.
    fn solve(&mut self, qp: &MpcQp, sol: &mut QpSolution) -> QpStatus {
        if !self.accepts(qp, sol) {
            return QpStatus::InvalidData;
        }
        if crossed(qp) {
            sol.iterations = 0;
            sol.objective = f64::NAN;
            return QpStatus::PrimalInfeasible;
        }
        if condense::condense_in_place(&mut self.ws, qp).is_err() {
            sol.iterations = 0;
            sol.objective = f64::NAN;
            return QpStatus::NumericalError;
        }
        let (outcome, iterations) = ipm::run(&mut self.ws, &self.settings);
        recover::recover(&self.ws, qp, sol);
        sol.iterations = iterations;
        let status = match outcome {
            Outcome::Solved => QpStatus::Solved,
            Outcome::AlmostSolved => QpStatus::AlmostSolved,
            Outcome::MaxIterations => QpStatus::MaxIterations,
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

    fn name(&self) -> &'static str {
        "condensed-ipm"
    }
}
