//! The QP of one SQP iteration, and the backends that solve it.
//!
//! [`MpcQp`] is the linearized (RA-)OCP in *step* variables, in the structure the MPC has:
//! `1 + M` state chains (the nominal `x̄ = x⁰` and the particles `x^i`) over nodes
//! `k = 0..=N`, one shared control sequence `ū`, and, when `M ≥ 1`, the CVaR risk variables
//! `(ξ, y)`. It holds small dense blocks, not a sparse matrix, so that each backend can use
//! the structure its own way: the clarabel backend scatters the blocks into a CSC pattern
//! built once at setup; the condensed interior-point backend eliminates the states.
//!
//! All quantities are in the scaled units chosen by the assembler (`ocp`); the QP knows
//! nothing about physics.
//!
//! # The problem
//! Variables: `Δx^i_k ∈ ℝ^NX` (`i = 0..=M`, `k = 0..=N`), `Δū_k ∈ ℝ^NU` (`k = 0..=N`),
//! `Δξ ∈ ℝ`, `Δy ∈ ℝ^M`.
//!
//! ```text
//! min  Σ_{i,k} ½ Δx^i_kᵀ diag(hx) Δx^i_k + gxᵀ Δx^i_k
//!    + Σ_k ½ Δū_kᵀ diag(hu) Δū_k + guᵀ Δū_k + Σ_{k<N} Δū_kᵀ diag(hu_next_k) Δū_{k+1}
//!    + ½ h_xi Δξ² + g_xi Δξ + Σ_i ½ h_y Δy_i² + g_y,i Δy_i
//! s.t. for every chain i and interval k (NX rows):
//!        A Δx^i_k + C Δx^i_{k+1} + B Δū_k + D Δū_{k+1} + Bn Δx̄_k + Dn Δx̄_{k+1} = dyn_rhs
//!        (Bn, Dn couple a particle to the nominal through its feedback law; zero for i = 0 —
//!        were they not, for i = 0 they would add to A and C, since x̄ = x⁰)
//!      node 0: Δx^i_0 = 0, Δū_0 = 0                              (InitialNode::Fixed)
//!          or  Δx̄_N − Δx̄_0 = link_x (t row: Δx̄_0[t] = link_x[t]),
//!              Δū_N − Δū_0 = link_u                                (InitialNode::Periodic)
//!      u_lo_k ≤ Δū_k ≤ u_hi_k                                      k = 1..=N
//!      node_lo − Δs_kj ≤ cxᵀ Δx̄_k + cuᵀ Δū_k ≤ node_hi + Δs_kj   (node_rows per node,
//!        k = 1..=N), with the row's elastic slack `Δs_kj ≥ node_slack_lo` costing
//!        `soft_weight · Δs` when the row is soft (`soft_weight > 0`); a hard row has none
//!      CVaR (M ≥ 1), for i = 1..=M, k = 1..=N:
//!        +Δe^i_k − Δξ − Δy_i ≤ b_plus,   −Δe^i_k − Δξ − Δy_i ≤ b_minus,
//!        Mα Δξ + Σ_i Δy_i − Δσ ≤ b_sum,   Δy_i ≥ y_lo_i,   Δσ ≥ sigma_lo
//!      with the elastic slack σ of the sum row costing `slack_weight · Δσ` (exact ℓ1
//!      penalty); when `slack_weight = 0` the row is hard and σ does not enter it.
//! ```
//! Bounds may be infinite (`f64::INFINITY`) for one-sided rows.

pub mod clarabel;
pub mod condensed_ipm;
pub mod kkt;

use std::time::Instant;

use crate::worker::Worker;
use model::{NU, NX};
use nalgebra::{SMatrix, SVector};

/// `NX`-vector.
pub type VecX = SVector<f64, NX>;
/// `NU`-vector.
pub type VecU = SVector<f64, NU>;
/// `NX × NX` block.
pub type MatXX = SMatrix<f64, NX, NX>;
/// `NX × NU` block.
pub type MatXU = SMatrix<f64, NX, NU>;

/// How node 0 enters the problem.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum InitialNode {
    /// `(x_0, u_0) = (x_init, u_init)`: the MPC.
    Fixed,
    /// Node 0 is free and wraps to node N: the periodic racing line (nominal chain only).
    Periodic,
}

/// Sizes of an [`MpcQp`]; fixed at setup.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct QpDims {
    /// Horizon `N`: intervals, with nodes `0..=N`.
    pub horizon: usize,
    /// Particles `M`; `0` is the nominal OCP (no risk variables).
    pub particles: usize,
    /// General inequality rows on each nominal node `k = 1..=N` (track bounds, adhesion…).
    pub node_rows: usize,
    /// How node 0 enters.
    pub initial: InitialNode,
}

impl QpDims {
    /// Number of state chains, `1 + M`.
    pub fn chains(&self) -> usize {
        1 + self.particles
    }

    /// Index of node `k` of chain `i` in per-node arrays (`k = 0..=N`).
    pub fn node(&self, i: usize, k: usize) -> usize {
        i * (self.horizon + 1) + k
    }

    /// Index of interval `k` of chain `i` in per-interval arrays (`k = 0..N`).
    pub fn interval(&self, i: usize, k: usize) -> usize {
        i * self.horizon + k
    }

    /// Index of CVaR row `(i, k)` for particle `i = 1..=M`, node `k = 1..=N`.
    pub fn cvar(&self, i: usize, k: usize) -> usize {
        (i - 1) * self.horizon + (k - 1)
    }

    /// Index of general row `j` at node `k = 1..=N`.
    pub fn node_row(&self, k: usize, j: usize) -> usize {
        (k - 1) * self.node_rows + j
    }

    /// Check the dimensions are usable.
    pub fn validate(&self) -> Result<(), SetupError> {
        if self.horizon == 0 {
            return Err(SetupError::Dimension {
                what: "horizon must be ≥ 1",
            });
        }
        if self.initial == InitialNode::Periodic && self.particles > 0 {
            return Err(SetupError::Unsupported {
                what: "periodic problems have no particles",
            });
        }
        Ok(())
    }
}

/// Linearized dynamics of one interval of one chain (see the module docs).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DynBlock {
    /// On `Δx^i_k`.
    pub a: MatXX,
    /// On `Δx^i_{k+1}`.
    pub c: MatXX,
    /// On `Δū_k`.
    pub b: MatXU,
    /// On `Δū_{k+1}`.
    pub d: MatXU,
    /// On the nominal `Δx̄_k` (particles only).
    pub bn: MatXX,
    /// On the nominal `Δx̄_{k+1}` (particles only).
    pub dn: MatXX,
    /// Right-hand side (minus the residual at the iterate).
    pub rhs: VecX,
}

impl DynBlock {
    /// All blocks zero.
    pub fn zeros() -> Self {
        Self {
            a: MatXX::zeros(),
            c: MatXX::zeros(),
            b: MatXU::zeros(),
            d: MatXU::zeros(),
            bn: MatXX::zeros(),
            dn: MatXX::zeros(),
            rhs: VecX::zeros(),
        }
    }
}

/// A general inequality row on a nominal node: `lo ≤ cxᵀ Δx̄_k + cuᵀ Δū_k ≤ hi`, or, when
/// `soft_weight > 0`, `lo − Δs ≤ … ≤ hi + Δs` with a slack `Δs ≥ slack_lo` that costs
/// `soft_weight` per unit (an exact penalty: zero whenever the row can be met).
///
/// Precondition of a soft row: the window at the smallest slack is not empty,
/// `lo − slack_lo ≤ hi + slack_lo`, so at most one side is active and `|μ|` is the
/// multiplier the slack sees.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct NodeRow {
    pub cx: VecX,
    pub cu: VecU,
    pub lo: f64,
    pub hi: f64,
    /// Cost per unit of the slack; `0` makes the row hard (its slack stays out of it).
    pub soft_weight: f64,
    /// Lower bound of the slack step (`−s` at the iterate).
    pub slack_lo: f64,
}

/// The CVaR rows' data (present when `M ≥ 1`).
#[derive(Clone, Debug, PartialEq)]
pub struct CvarData {
    /// `Mα`, the weight of `Δξ` in the sum row.
    pub m_alpha: f64,
    /// Index of the lateral deviation `e` in the state. Structural, like [`QpDims`]: a
    /// backend fixes it at setup to [`MpcQp::new`]'s value (`ix::E`) and reports
    /// [`QpStatus::InvalidData`] if it changes.
    pub e_index: usize,
    /// Right-hand sides of the `+Δe` rows, `[dims.cvar(i, k)]`.
    pub b_plus: Vec<f64>,
    /// Right-hand sides of the `−Δe` rows, `[dims.cvar(i, k)]`.
    pub b_minus: Vec<f64>,
    /// Right-hand side of the sum row `Mα Δξ + Σ Δy ≤ b_sum`.
    pub b_sum: f64,
    /// Lower bounds `Δy_i ≥ y_lo_i`, `[i − 1]`.
    pub y_lo: Vec<f64>,
    /// Cost per unit of the sum row's slack `σ ≥ 0` (an exact penalty when larger than the
    /// row's multiplier); `0` makes the row hard and leaves σ out of it.
    pub slack_weight: f64,
    /// Lower bound `Δσ ≥ sigma_lo` (`−σ` at the iterate).
    pub sigma_lo: f64,
    /// Proximal weight on `Δσ`: cost `½ h_sigma Δσ²`.
    pub h_sigma: f64,
}

/// The structured QP (see the module docs). Allocated once by [`MpcQp::new`]; each SQP
/// iteration overwrites the values.
#[derive(Clone, Debug, PartialEq)]
pub struct MpcQp {
    pub dims: QpDims,
    /// Dynamics blocks, `[dims.interval(i, k)]`.
    pub dynamics: Vec<DynBlock>,
    /// Diagonal state Hessian, `[dims.node(i, k)]`.
    pub hx: Vec<VecX>,
    /// State gradient, `[dims.node(i, k)]`.
    pub gx: Vec<VecX>,
    /// Diagonal control Hessian, `[k]`, `k = 0..=N`.
    pub hu: Vec<VecU>,
    /// Diagonal coupling of `Δū_k` and `Δū_{k+1}`, `[k]`, `k = 0..N`.
    pub hu_next: Vec<VecU>,
    /// Control gradient, `[k]`.
    pub gu: Vec<VecU>,
    /// Control bounds on `Δū_k`, `[k − 1]`, `k = 1..=N`.
    pub u_lo: Vec<VecU>,
    pub u_hi: Vec<VecU>,
    /// General node rows, `[dims.node_row(k, j)]`.
    pub node_rows: Vec<NodeRow>,
    /// Proximal weight on the node-row slacks: cost `½ h_node_slack Δs²`.
    pub h_node_slack: f64,
    /// Periodic link right-hand sides (see [`InitialNode::Periodic`]).
    pub link_x: VecX,
    pub link_u: VecU,
    /// Risk-variable cost: `½ h_xi Δξ² + g_xi Δξ` and `½ h_y Δy_i² + g_y_i Δy_i`.
    pub h_xi: f64,
    pub g_xi: f64,
    pub h_y: f64,
    pub g_y: Vec<f64>,
    /// CVaR rows (`None` when `M = 0`).
    pub cvar: Option<CvarData>,
}

impl MpcQp {
    /// A zero problem of the given dimensions.
    pub fn new(dims: QpDims) -> Result<Self, SetupError> {
        dims.validate()?;
        let (n, m) = (dims.horizon, dims.particles);
        let nodes = dims.chains() * (n + 1);
        Ok(Self {
            dims,
            dynamics: vec![DynBlock::zeros(); dims.chains() * n],
            hx: vec![VecX::zeros(); nodes],
            gx: vec![VecX::zeros(); nodes],
            hu: vec![VecU::zeros(); n + 1],
            hu_next: vec![VecU::zeros(); n],
            gu: vec![VecU::zeros(); n + 1],
            u_lo: vec![VecU::repeat(f64::NEG_INFINITY); n],
            u_hi: vec![VecU::repeat(f64::INFINITY); n],
            node_rows: vec![
                NodeRow {
                    cx: VecX::zeros(),
                    cu: VecU::zeros(),
                    lo: f64::NEG_INFINITY,
                    hi: f64::INFINITY,
                    soft_weight: 0.0,
                    slack_lo: 0.0,
                };
                n * dims.node_rows
            ],
            h_node_slack: 0.0,
            link_x: VecX::zeros(),
            link_u: VecU::zeros(),
            h_xi: 0.0,
            g_xi: 0.0,
            h_y: 0.0,
            g_y: vec![0.0; m],
            cvar: (m > 0).then(|| CvarData {
                m_alpha: 0.0,
                e_index: model::vehicle::ix::E,
                b_plus: vec![0.0; m * n],
                b_minus: vec![0.0; m * n],
                b_sum: 0.0,
                y_lo: vec![0.0; m],
                slack_weight: 0.0,
                sigma_lo: 0.0,
                h_sigma: 0.0,
            }),
        })
    }

    /// Whether every number in the problem is a number (bounds may be infinite).
    pub fn is_finite(&self) -> bool {
        #[cfg(target_arch = "x86_64")]
        if std::is_x86_feature_detected!("avx512f") {
            // SAFETY: the CPU has AVX-512F.
            return unsafe { self.is_finite_avx512() };
        }
        self.is_finite_impl()
    }

    /// [`MpcQp::is_finite`] compiled for 512-bit vectors: it reads every number of the QP
    /// once per solve, 1–2 % of a risk-averse tick in two-lane SSE2 and half that here
    /// (docs/mpc-log.md, "The QP data check in 512-bit vectors").
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx512f")]
    unsafe fn is_finite_avx512(&self) -> bool {
        self.is_finite_impl()
    }

    #[inline(always)]
    fn is_finite_impl(&self) -> bool {
        let fin = all_finite;
        let no_nan = |s: &[f64]| s.iter().all(|v| !v.is_nan());
        // A plain loop without early exit, the bulk of the QP: `Iterator::all` was not
        // inlined into the 512-bit build and ran in the baseline one.
        let mut dynamics = true;
        for d in &self.dynamics {
            dynamics &= fin(d.a.as_slice())
                & fin(d.b.as_slice())
                & fin(d.c.as_slice())
                & fin(d.d.as_slice())
                & fin(d.bn.as_slice())
                & fin(d.dn.as_slice())
                & fin(d.rhs.as_slice());
        }
        dynamics
            && self.hx.iter().chain(&self.gx).all(|v| fin(v.as_slice()))
            && self
                .hu
                .iter()
                .chain(&self.hu_next)
                .chain(&self.gu)
                .all(|v| fin(v.as_slice()))
            && self
                .u_lo
                .iter()
                .chain(&self.u_hi)
                .all(|v| no_nan(v.as_slice()))
            && self.node_rows.iter().all(|r| {
                fin(r.cx.as_slice())
                    && fin(r.cu.as_slice())
                    && !r.lo.is_nan()
                    && !r.hi.is_nan()
                    && fin(&[r.soft_weight, r.slack_lo])
            })
            && self.h_node_slack.is_finite()
            && fin(self.link_x.as_slice())
            && fin(self.link_u.as_slice())
            && fin(&[self.h_xi, self.g_xi, self.h_y])
            && fin(&self.g_y)
            && self.cvar.as_ref().is_none_or(|c| {
                fin(&c.b_plus)
                    && fin(&c.b_minus)
                    && fin(&[c.b_sum, c.m_alpha, c.slack_weight, c.sigma_lo, c.h_sigma])
                    && fin(&c.y_lo)
            })
    }
}

/// Whether every value is finite, without a branch per value: the check runs on every QP of
/// the real-time loop, and `iter().all(f64::is_finite)` stops to test each one (a few percent
/// of the nominal QP's solve).
#[inline(always)]
fn all_finite(s: &[f64]) -> bool {
    const EXPONENT: u64 = 0x7ff0_0000_0000_0000;
    // a value is not finite exactly when its exponent bits are all set
    !s.iter()
        .fold(false, |bad, v| bad | (v.to_bits() & EXPONENT == EXPONENT))
}

/// A QP solution: the steps and the multipliers, laid out like [`MpcQp`].
///
/// Multiplier signs: the Lagrangian is `cost + Σ λᵀ(rows − rhs) + Σ μ (row − bound)`, with a
/// two-sided row's `μ` positive when its upper side is active and negative for the lower.
/// The one-sided CVaR rows are read in `≤` form (`Δy_i ≥ y_lo_i` as `−Δy_i ≤ −y_lo_i`), so
/// their multipliers are `≥ 0`. The node-0 rows of [`InitialNode::Fixed`] fix variables and
/// carry no multiplier here; the periodic links do (`lambda_link_*`).
#[derive(Clone, Debug, PartialEq)]
pub struct QpSolution {
    /// State steps, `[dims.node(i, k)]`.
    pub dx: Vec<VecX>,
    /// Control steps, `[k]`, `k = 0..=N`.
    pub du: Vec<VecU>,
    /// Risk-variable steps.
    pub d_xi: f64,
    pub d_y: Vec<f64>,
    /// Step of the sum row's slack `σ` (zero when the row is hard).
    pub d_sigma: f64,
    /// Dynamics multipliers, `[dims.interval(i, k)]`.
    pub lambda_dyn: Vec<VecX>,
    /// Control-bound multipliers, `[k − 1]`.
    pub mu_u: Vec<VecU>,
    /// Node-row multipliers, `[dims.node_row(k, j)]`.
    pub mu_node: Vec<f64>,
    /// Node-row slack steps, `[dims.node_row(k, j)]` (zero for hard rows).
    pub d_node_slack: Vec<f64>,
    /// Multipliers (`≥ 0`) of the slack bounds `−Δs ≤ −slack_lo`, `[dims.node_row(k, j)]`.
    pub mu_node_slack: Vec<f64>,
    /// CVaR row multipliers (`≥ 0`), `[dims.cvar(i, k)]`, and the sum row's and `y` bounds'.
    pub mu_cvar_plus: Vec<f64>,
    pub mu_cvar_minus: Vec<f64>,
    pub mu_sum: f64,
    /// Multipliers of `Δy_i ≥ y_lo_i` (`≥ 0`; Lagrangian term `μ_y,i (y_lo_i − Δy_i)`), `[i − 1]`.
    pub mu_y: Vec<f64>,
    /// Multiplier (`≥ 0`) of the slack bound row `−Δσ ≤ −sigma_lo`.
    pub mu_sigma: f64,
    /// Periodic link multipliers, of the rows `Δx̄_N − Δx̄_0 − link_x` (`t` row:
    /// `Δx̄_0[t] − link_x[t]`) and `Δū_N − Δū_0 − link_u`; zero for [`InitialNode::Fixed`].
    pub lambda_link_x: VecX,
    pub lambda_link_u: VecU,
    /// Objective value of the QP at the solution.
    pub objective: f64,
    /// Iterations the backend used.
    pub iterations: u32,
}

impl QpSolution {
    /// A zero solution sized for `dims`.
    pub fn new(dims: &QpDims) -> Self {
        let (n, m) = (dims.horizon, dims.particles);
        Self {
            dx: vec![VecX::zeros(); dims.chains() * (n + 1)],
            du: vec![VecU::zeros(); n + 1],
            d_xi: 0.0,
            d_y: vec![0.0; m],
            d_sigma: 0.0,
            lambda_dyn: vec![VecX::zeros(); dims.chains() * n],
            mu_u: vec![VecU::zeros(); n],
            mu_node: vec![0.0; n * dims.node_rows],
            d_node_slack: vec![0.0; n * dims.node_rows],
            mu_node_slack: vec![0.0; n * dims.node_rows],
            mu_cvar_plus: vec![0.0; m * n],
            mu_cvar_minus: vec![0.0; m * n],
            mu_sum: 0.0,
            mu_y: vec![0.0; m],
            mu_sigma: 0.0,
            lambda_link_x: VecX::zeros(),
            lambda_link_u: VecU::zeros(),
            objective: 0.0,
            iterations: 0,
        }
    }
}

/// Outcome of a QP solve. `#[repr(u8)]` so it can ride in messages.
#[repr(u8)]
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum QpStatus {
    /// Solved to the backend's tolerances.
    Solved = 0,
    /// Solved to reduced tolerances; usable.
    AlmostSolved = 1,
    /// The constraints cannot be satisfied.
    PrimalInfeasible = 2,
    /// The objective is unbounded below.
    DualInfeasible = 3,
    /// Iteration limit reached first.
    MaxIterations = 4,
    /// Time budget reached first.
    MaxTime = 5,
    /// The solver broke down numerically (factorization failure, NaN in an iterate).
    NumericalError = 6,
    /// The problem data hold a NaN or an infinity where none is allowed (a bound may be
    /// infinite only on its own side: `lo < +∞`, `hi > −∞`), or do not match the dimensions
    /// and structure the backend was set up for.
    InvalidData = 7,
}

impl QpStatus {
    /// Whether the solution may be used as a step.
    pub fn is_usable(self) -> bool {
        matches!(self, QpStatus::Solved | QpStatus::AlmostSolved)
    }
}

/// Why a backend could not be built. `Copy` with static messages (STYLE.md §8).
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
pub enum SetupError {
    /// Inconsistent or unusable dimensions.
    #[error("bad QP dimensions: {what}")]
    Dimension { what: &'static str },
    /// The backend does not handle this kind of problem.
    #[error("not supported by this QP backend: {what}")]
    Unsupported { what: &'static str },
    /// A backend setting is out of range.
    #[error("bad QP backend setting: {what}")]
    Settings { what: &'static str },
}

/// A QP solver for [`MpcQp`]: built once for fixed dimensions, then solves repeatedly.
pub trait QpBackend {
    /// Tunable settings of the backend.
    type Settings: Clone + Default;

    /// Build the solver for problems of `dims` (may allocate; nothing else does).
    fn setup(dims: &QpDims, settings: &Self::Settings) -> Result<Self, SetupError>
    where
        Self: Sized;

    /// Solve `qp` into `sol`. Problem values may change between calls; dimensions may not.
    fn solve(&mut self, qp: &MpcQp, sol: &mut QpSolution) -> QpStatus;

    /// [`QpBackend::solve`] with a helper thread for the work that splits: the result must be
    /// bit for bit `solve`'s. The default does not use it.
    fn solve_on(&mut self, qp: &MpcQp, sol: &mut QpSolution, worker: Option<&Worker>) -> QpStatus {
        let _ = worker;
        self.solve(qp, sol)
    }

    /// Do now the work of the next solve that depends on `qp`'s matrices alone (the condensed
    /// IPM condenses), so that [`QpBackend::solve_prepared`] of a QP with the same matrices
    /// does only the rest. The default does nothing.
    fn prepare_matrices(&mut self, qp: &MpcQp, worker: Option<&Worker>) {
        let _ = (qp, worker);
    }

    /// [`QpBackend::solve_on`] of a `qp` whose matrices are those of the QP last prepared
    /// ([`QpBackend::prepare_matrices`]) or solved: only its vectors (the dynamics'
    /// right-hand sides, the gradients, the bounds and the rows' right-hand sides) may differ.
    /// The same result as `solve_on`, sooner; the caller vouches for the matrices (the SQP,
    /// which alone writes its QP). The default is `solve_on`.
    fn solve_prepared(
        &mut self,
        qp: &MpcQp,
        sol: &mut QpSolution,
        worker: Option<&Worker>,
    ) -> QpStatus {
        self.solve_on(qp, sol, worker)
    }

    /// Stop the following solves at `deadline` (`None`: no limit): a solve still running then
    /// returns [`QpStatus::MaxTime`] (the condensed IPM [`QpStatus::AlmostSolved`] when its
    /// iterate already meets its reduced tolerances). The real-time loop's tick budget.
    fn set_deadline(&mut self, deadline: Option<Instant>);

    /// A short name for reports.
    fn name(&self) -> &'static str;
}

#[cfg(test)]
mod tests {
    use super::{InitialNode, MpcQp, QpDims, all_finite};

    /// Both builds of the check (512-bit and baseline) find a non-finite number wherever it
    /// is, and accept infinite bounds.
    #[test]
    fn is_finite_finds_every_spoiled_field_in_both_builds() {
        let dims = QpDims {
            horizon: 4,
            particles: 2,
            node_rows: 1,
            initial: InitialNode::Fixed,
        };
        let clean = MpcQp::new(dims).unwrap();
        let both = |q: &MpcQp| (q.is_finite(), q.is_finite_impl());
        assert_eq!(both(&clean), (true, true));
        let mut bounds = clean.clone();
        bounds.u_lo[0][1] = f64::NEG_INFINITY;
        bounds.node_rows[2].hi = f64::INFINITY;
        assert_eq!(both(&bounds), (true, true));
        type Spoil = fn(&mut MpcQp, f64);
        let spoils: [(&str, Spoil); 12] = [
            ("a", |q, v| q.dynamics[5].a[(7, 6)] = v),
            ("c", |q, v| q.dynamics[0].c[(0, 0)] = v),
            ("b", |q, v| q.dynamics[11].b[(3, 2)] = v),
            ("d", |q, v| q.dynamics[7].d[(7, 0)] = v),
            ("bn", |q, v| q.dynamics[9].bn[(4, 4)] = v),
            ("dn", |q, v| q.dynamics[4].dn[(1, 7)] = v),
            ("rhs", |q, v| q.dynamics[3].rhs[5] = v),
            ("hx", |q, v| q.hx[8][2] = v),
            ("gu", |q, v| q.gu[4][1] = v),
            ("node row", |q, v| q.node_rows[1].cx[6] = v),
            ("b_minus", |q, v| q.cvar.as_mut().unwrap().b_minus[7] = v),
            ("g_y", |q, v| q.g_y[1] = v),
        ];
        for (what, spoil) in spoils {
            for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
                let mut q = clean.clone();
                spoil(&mut q, bad);
                assert_eq!(both(&q), (false, false), "{bad} in {what}");
            }
        }
    }

    #[test]
    fn all_finite_flags_every_non_finite_value_at_every_position() {
        let finite = [
            1.0,
            -0.0,
            f64::MAX,
            -f64::MAX,
            f64::MIN_POSITIVE,
            5e-324,
            3.5,
        ];
        assert!(all_finite(&finite));
        assert!(all_finite(&[]));
        for bad in [f64::NAN, -f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
            for at in 0..finite.len() {
                let mut v = finite;
                v[at] = bad;
                assert!(!all_finite(&v), "{bad} at {at} not caught");
            }
        }
    }
}
