//! Reference backend: clarabel's interior-point method on the full-space sparse QP.
//!
//! [`ClarabelBackend::setup`] builds the CSC patterns of `P` (upper triangle) and `A` once from
//! [`QpDims`], records for every entry of every [`MpcQp`] block its index in the CSC value
//! arrays, and constructs the clarabel solver. [`ClarabelBackend::solve`] only scatters values
//! through those maps, hands them to clarabel's `update_P/q/A/b` (same pattern, no
//! allocation) and solves. Structural zeros of the blocks stay in the pattern.
//!
//! # Layout
//! Columns, stage by stage, then the risk variables:
//! `[Δx⁰_0 … Δx^M_0, Δū_0,  Δx⁰_1 … Δx^M_1, Δū_1,  …,  Δū_N,  Δξ, Δy_1 … Δy_M]`
//! (no `Δξ, Δy` when `M = 0`).
//!
//! Rows of `Ax + s = b`: first the equalities (`s ∈ {0}`) — the dynamics `[interval(i, k)]`,
//! then node 0 (Fixed: `Δx^i_0 = 0` per chain and `Δū_0 = 0`; Periodic: the `x` link then the
//! `u` link) — then every inequality (`s ≥ 0`): for each control bound and node row an upper
//! row `+row ≤ hi` followed by a lower row `−row ≤ −lo`, the CVaR `+Δe` rows, the `−Δe` rows,
//! the sum row and the rows `−Δy_i ≤ −y_lo_i`.
//!
//! # Infinite bounds
//! The pattern is fixed, so a side that is infinite keeps its row, with its coefficients set
//! to zero and `b = 1`: the row reads `0 ≤ 1`, is always strictly satisfied with `s = 1`,
//! and its multiplier (which clarabel drives to zero) is reported as exactly zero. Unlike a
//! large finite bound, this puts no huge number into `b`, where it would inflate clarabel's
//! `‖b‖` in the relative termination tests and the conditioning of the slack scaling.
//!
//! # Signs
//! Clarabel solves `min ½xᵀPx + qᵀx s.t. Ax + s = b, s ∈ K` with the optimality condition
//! `Px + q + Aᵀz = 0`, `z ∈ K*`, i.e. the Lagrangian `f + zᵀ(Ax − b)` for equality rows
//! (zero cone, `z` free) and inequality rows alike. That is [`QpSolution`]'s convention with
//! `λ = z` on the equality rows; a two-sided row's `μ = z_upper − z_lower`.
//!
//! # Equilibration
//! Clarabel computes its Ruiz equilibration once, in the solver's constructor, and reapplies
//! it to every update. Here the constructor sees only placeholder values, so equilibration is
//! off: the assembler's scaled units (`ocp`) are what conditions the problem. (On random and
//! near-LP test data, a fresh solver equilibrated on the real values took the same number of
//! iterations: `examples/qp_clarabel_timing.rs`.)

use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Instant;

use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettings, DefaultSettingsBuilder, DefaultSolver, IPSolver, SolverStatus, SupportedConeT,
};
use model::{NU, NX, vehicle::ix};
use nalgebra::SMatrix;

use super::{InitialNode, MpcQp, QpBackend, QpDims, QpSolution, QpStatus, SetupError};

/// Settings of [`ClarabelBackend`] (the clarabel settings it exposes).
#[derive(Clone, Debug, PartialEq)]
pub struct ClarabelSettings {
    /// Interior-point iteration limit.
    pub max_iter: u32,
    /// Wall-time limit of one solve in seconds; `f64::INFINITY` for none.
    pub time_limit: f64,
    /// Absolute duality-gap tolerance.
    pub tol_gap_abs: f64,
    /// Relative duality-gap tolerance.
    pub tol_gap_rel: f64,
    /// Primal and dual feasibility tolerance (relative to the data norms).
    pub tol_feas: f64,
    /// Absolute tolerance of the infeasibility certificates.
    pub tol_infeas_abs: f64,
    /// Relative tolerance of the infeasibility certificates.
    pub tol_infeas_rel: f64,
    /// Tolerance on the homogeneous-embedding ratio `κ/τ`.
    pub tol_ktratio: f64,
    /// Static regularization added to the KKT diagonal.
    pub static_regularization: f64,
    /// Print clarabel's iteration log to stdout (allocates; off in the loop).
    pub verbose: bool,
}

impl Default for ClarabelSettings {
    /// Clarabel's own defaults, silent.
    fn default() -> Self {
        Self {
            max_iter: 200,
            time_limit: f64::INFINITY,
            tol_gap_abs: 1e-8,
            tol_gap_rel: 1e-8,
            tol_feas: 1e-8,
            tol_infeas_abs: 1e-8,
            tol_infeas_rel: 1e-8,
            tol_ktratio: 1e-6,
            static_regularization: 1e-8,
            verbose: false,
        }
    }
}

impl ClarabelSettings {
    /// Check every field is in range.
    pub fn validate(&self) -> Result<(), SetupError> {
        let bad = |what| Err(SetupError::Settings { what });
        if self.max_iter == 0 {
            return bad("clarabel max_iter must be ≥ 1");
        }
        if self.time_limit.is_nan() || self.time_limit <= 0.0 {
            return bad("clarabel time_limit must be > 0 s (INFINITY for none)");
        }
        let tols = [
            self.tol_gap_abs,
            self.tol_gap_rel,
            self.tol_feas,
            self.tol_infeas_abs,
            self.tol_infeas_rel,
            self.tol_ktratio,
        ];
        if !tols.iter().all(|t| t.is_finite() && *t > 0.0 && *t < 1.0) {
            return bad("clarabel tolerances must lie in (0, 1)");
        }
        if !(self.static_regularization.is_finite() && self.static_regularization >= 0.0) {
            return bad("clarabel static_regularization must be finite and ≥ 0");
        }
        Ok(())
    }

    fn to_clarabel(&self) -> Result<DefaultSettings<f64>, SetupError> {
        DefaultSettingsBuilder::default()
            .max_iter(self.max_iter)
            .time_limit(self.time_limit)
            .verbose(self.verbose)
            .tol_gap_abs(self.tol_gap_abs)
            .tol_gap_rel(self.tol_gap_rel)
            .tol_feas(self.tol_feas)
            .tol_infeas_abs(self.tol_infeas_abs)
            .tol_infeas_rel(self.tol_infeas_rel)
            .tol_ktratio(self.tol_ktratio)
            .static_regularization_enable(self.static_regularization > 0.0)
            .static_regularization_constant(self.static_regularization)
            // Fixed pattern, values updated in place: none of these may reshape the problem.
            .presolve_enable(false)
            .input_sparse_dropzeros(false)
            .equilibrate_enable(false)
            .direct_solve_method("qdldl".to_string())
            .max_threads(1)
            .build()
            .map_err(|_| SetupError::Settings {
                what: "clarabel rejected the settings",
            })
    }
}

/// Column and row offsets of the full-space QP (see the module docs).
#[derive(Clone, Copy, Debug)]
struct Layout {
    dims: QpDims,
    /// Columns per stage: `(1 + M)·NX + NU`.
    stage: usize,
    /// Number of variables.
    n_var: usize,
    /// First node-0 row.
    r_init: usize,
    /// Number of equality rows (the zero cone).
    n_eq: usize,
    /// First node-row row.
    r_node: usize,
    /// First CVaR `+Δe` row.
    r_plus: usize,
    /// First CVaR `−Δe` row.
    r_minus: usize,
    /// The sum row.
    r_sum: usize,
    /// First `Δy` bound row.
    r_y: usize,
    /// First node-row slack column.
    col_slack: usize,
    /// First node-row slack bound row.
    r_slack: usize,
    /// Number of rows.
    m_row: usize,
}

impl Layout {
    fn new(dims: &QpDims) -> Self {
        let (n, m, c) = (dims.horizon, dims.particles, dims.chains());
        let stage = c * NX + NU;
        // ξ, y_1..y_M and the sum row's slack σ.
        let risk = if m > 0 { 2 + m } else { 0 };
        let r_init = c * n * NX;
        let n_eq = r_init
            + match dims.initial {
                InitialNode::Fixed => c * NX + NU,
                InitialNode::Periodic => NX + NU,
            };
        let r_node = n_eq + 2 * n * NU;
        let r_plus = r_node + 2 * n * dims.node_rows;
        let r_minus = r_plus + m * n;
        let r_sum = r_minus + m * n;
        let r_y = r_sum + usize::from(m > 0);
        let r_slack = r_y + m + usize::from(m > 0);
        let slacks = n * dims.node_rows;
        Self {
            dims: *dims,
            stage,
            col_slack: (n + 1) * stage + risk,
            r_slack,
            n_var: (n + 1) * stage + risk + slacks,
            r_init,
            n_eq,
            r_node,
            r_plus,
            r_minus,
            r_sum,
            r_y,
            m_row: r_slack + slacks,
        }
    }

    fn col_x(&self, i: usize, k: usize) -> usize {
        k * self.stage + i * NX
    }

    fn col_u(&self, k: usize) -> usize {
        k * self.stage + self.dims.chains() * NX
    }

    fn col_xi(&self) -> usize {
        (self.dims.horizon + 1) * self.stage
    }

    /// Column of `Δy_i`, `i = 1..=M`.
    fn col_y(&self, i: usize) -> usize {
        self.col_xi() + i
    }

    /// Column of the sum row's slack `Δσ`.
    fn col_sigma(&self) -> usize {
        self.col_xi() + self.dims.particles + 1
    }

    /// Column of the slack of node row `idx = dims.node_row(k, j)`.
    fn col_node_slack(&self, idx: usize) -> usize {
        self.col_slack + idx
    }

    /// The slack's bound row `−Δσ ≤ −sigma_lo`, after the `Δy` bounds.
    fn r_sigma(&self) -> usize {
        self.r_y + self.dims.particles
    }

    fn r_dyn(&self, i: usize, k: usize) -> usize {
        self.dims.interval(i, k) * NX
    }

    /// Upper row of control bound `j` at node `k = 1..=N`; the lower row follows it.
    fn r_ubound(&self, k: usize, j: usize) -> usize {
        self.n_eq + 2 * ((k - 1) * NU + j)
    }

    /// Upper row of node row `j` at node `k = 1..=N`; the lower row follows it.
    fn r_node_row(&self, k: usize, j: usize) -> usize {
        self.r_node + 2 * self.dims.node_row(k, j)
    }
}

/// Coefficient factor of a bound side: `1` if it exists, `0` if it is infinite.
fn side(bound: f64) -> f64 {
    if bound.is_finite() { 1.0 } else { 0.0 }
}

/// `b` of an upper row `row ≤ hi` (`1` for the zeroed row of an infinite side).
fn b_upper(hi: f64) -> f64 {
    if hi.is_finite() { hi } else { 1.0 }
}

/// `b` of a lower row `−row ≤ −lo`.
fn b_lower(lo: f64) -> f64 {
    if lo.is_finite() { -lo } else { 1.0 }
}

/// Calls `f(row, col, value)` for every entry of `P`'s upper triangle, always in the same
/// order whatever the values (the pattern and the scatter both walk it).
fn for_each_p(l: &Layout, qp: &MpcQp, mut f: impl FnMut(usize, usize, f64)) {
    let d = &l.dims;
    let n = d.horizon;
    for k in 0..=n {
        for i in 0..d.chains() {
            let (c, h) = (l.col_x(i, k), &qp.hx[d.node(i, k)]);
            for j in 0..NX {
                f(c + j, c + j, h[j]);
            }
        }
        let c = l.col_u(k);
        for j in 0..NU {
            f(c + j, c + j, qp.hu[k][j]);
            if k < n {
                f(c + j, l.col_u(k + 1) + j, qp.hu_next[k][j]);
            }
        }
    }
    if d.particles > 0 {
        f(l.col_xi(), l.col_xi(), qp.h_xi);
        for i in 1..=d.particles {
            f(l.col_y(i), l.col_y(i), qp.h_y);
        }
        f(
            l.col_sigma(),
            l.col_sigma(),
            qp.cvar.as_ref().map_or(0.0, |c| c.h_sigma),
        );
    }
    for idx in 0..n * d.node_rows {
        f(
            l.col_node_slack(idx),
            l.col_node_slack(idx),
            qp.h_node_slack,
        );
    }
}

/// Calls `f(row, col, value)` for every entry of the dense block `v` placed at `(r, c)`.
fn block<const C: usize>(
    f: &mut impl FnMut(usize, usize, f64),
    r: usize,
    c: usize,
    v: &SMatrix<f64, NX, C>,
) {
    for jc in 0..C {
        for jr in 0..NX {
            f(r + jr, c + jc, v[(jr, jc)]);
        }
    }
}

/// Calls `f(row, col, value)` for every entry of `A`, always in the same order.
fn for_each_a(l: &Layout, qp: &MpcQp, mut f: impl FnMut(usize, usize, f64)) {
    let d = &l.dims;
    let (n, m) = (d.horizon, d.particles);
    for i in 0..d.chains() {
        for k in 0..n {
            let (r, blk) = (l.r_dyn(i, k), &qp.dynamics[d.interval(i, k)]);
            if i == 0 {
                // x̄ = x⁰: the nominal couplings add to A and C (zero by contract)
                block(&mut f, r, l.col_x(0, k), &(blk.a + blk.bn));
                block(&mut f, r, l.col_x(0, k + 1), &(blk.c + blk.dn));
            } else {
                block(&mut f, r, l.col_x(i, k), &blk.a);
                block(&mut f, r, l.col_x(i, k + 1), &blk.c);
                block(&mut f, r, l.col_x(0, k), &blk.bn);
                block(&mut f, r, l.col_x(0, k + 1), &blk.dn);
            }
            block(&mut f, r, l.col_u(k), &blk.b);
            block(&mut f, r, l.col_u(k + 1), &blk.d);
        }
    }
    let r = l.r_init;
    match d.initial {
        InitialNode::Fixed => {
            for i in 0..d.chains() {
                for j in 0..NX {
                    f(r + i * NX + j, l.col_x(i, 0) + j, 1.0);
                }
            }
            for j in 0..NU {
                f(r + d.chains() * NX + j, l.col_u(0) + j, 1.0);
            }
        }
        InitialNode::Periodic => {
            for j in 0..NX {
                if j == ix::T {
                    f(r + j, l.col_x(0, 0) + j, 1.0);
                } else {
                    f(r + j, l.col_x(0, 0) + j, -1.0);
                    f(r + j, l.col_x(0, n) + j, 1.0);
                }
            }
            for j in 0..NU {
                f(r + NX + j, l.col_u(0) + j, -1.0);
                f(r + NX + j, l.col_u(n) + j, 1.0);
            }
        }
    }
    for k in 1..=n {
        let (lo, hi) = (&qp.u_lo[k - 1], &qp.u_hi[k - 1]);
        for j in 0..NU {
            let r = l.r_ubound(k, j);
            f(r, l.col_u(k) + j, side(hi[j]));
            f(r + 1, l.col_u(k) + j, -side(lo[j]));
        }
        for j in 0..d.node_rows {
            let (r, row) = (l.r_node_row(k, j), &qp.node_rows[d.node_row(k, j)]);
            let (up, down) = (side(row.hi), -side(row.lo));
            for (jj, v) in row.cx.iter().enumerate() {
                f(r, l.col_x(0, k) + jj, up * v);
                f(r + 1, l.col_x(0, k) + jj, down * v);
            }
            for (jj, v) in row.cu.iter().enumerate() {
                f(r, l.col_u(k) + jj, up * v);
                f(r + 1, l.col_u(k) + jj, down * v);
            }
            // A soft row's slack widens both sides; a hard row keeps structural zeros.
            let idx = d.node_row(k, j);
            let soft = if row.soft_weight > 0.0 { 1.0 } else { 0.0 };
            f(r, l.col_node_slack(idx), -soft * side(row.hi));
            f(r + 1, l.col_node_slack(idx), -soft * side(row.lo));
            f(l.r_slack + idx, l.col_node_slack(idx), -1.0);
        }
    }
    if m > 0 {
        let alpha = qp.cvar.as_ref().map_or(0.0, |c| c.m_alpha);
        for i in 1..=m {
            for k in 1..=n {
                let c = d.cvar(i, k);
                for (r, sign) in [(l.r_plus + c, 1.0), (l.r_minus + c, -1.0)] {
                    f(r, l.col_x(i, k) + ix::E, sign);
                    f(r, l.col_xi(), -1.0);
                    f(r, l.col_y(i), -1.0);
                }
            }
        }
        f(l.r_sum, l.col_xi(), alpha);
        for i in 1..=m {
            f(l.r_sum, l.col_y(i), 1.0);
            f(l.r_y + i - 1, l.col_y(i), -1.0);
        }
        // A hard sum row keeps the slack's entry as a structural zero.
        let elastic = qp.cvar.as_ref().is_some_and(|c| c.slack_weight > 0.0);
        f(l.r_sum, l.col_sigma(), if elastic { -1.0 } else { 0.0 });
        f(l.r_sigma(), l.col_sigma(), -1.0);
    }
}

fn fill_q(l: &Layout, qp: &MpcQp, q: &mut [f64]) {
    let d = &l.dims;
    for k in 0..=d.horizon {
        for i in 0..d.chains() {
            let c = l.col_x(i, k);
            q[c..c + NX].copy_from_slice(qp.gx[d.node(i, k)].as_slice());
        }
        let c = l.col_u(k);
        q[c..c + NU].copy_from_slice(qp.gu[k].as_slice());
    }
    if d.particles > 0 {
        q[l.col_xi()] = qp.g_xi;
        q[l.col_y(1)..l.col_y(1) + d.particles].copy_from_slice(&qp.g_y);
        q[l.col_sigma()] = qp.cvar.as_ref().map_or(0.0, |c| c.slack_weight);
    }
    for (idx, row) in qp.node_rows.iter().enumerate() {
        q[l.col_node_slack(idx)] = row.soft_weight;
    }
}

fn fill_b(l: &Layout, qp: &MpcQp, b: &mut [f64]) {
    let d = &l.dims;
    let n = d.horizon;
    for i in 0..d.chains() {
        for k in 0..n {
            let r = l.r_dyn(i, k);
            b[r..r + NX].copy_from_slice(qp.dynamics[d.interval(i, k)].rhs.as_slice());
        }
    }
    let r = l.r_init;
    match d.initial {
        InitialNode::Fixed => b[r..l.n_eq].fill(0.0),
        InitialNode::Periodic => {
            b[r..r + NX].copy_from_slice(qp.link_x.as_slice());
            b[r + NX..r + NX + NU].copy_from_slice(qp.link_u.as_slice());
        }
    }
    for k in 1..=n {
        for j in 0..NU {
            let r = l.r_ubound(k, j);
            b[r] = b_upper(qp.u_hi[k - 1][j]);
            b[r + 1] = b_lower(qp.u_lo[k - 1][j]);
        }
        for j in 0..d.node_rows {
            let (r, row) = (l.r_node_row(k, j), &qp.node_rows[d.node_row(k, j)]);
            b[r] = b_upper(row.hi);
            b[r + 1] = b_lower(row.lo);
        }
    }
    if let Some(cv) = &qp.cvar {
        let mn = d.particles * n;
        b[l.r_plus..l.r_plus + mn].copy_from_slice(&cv.b_plus);
        b[l.r_minus..l.r_minus + mn].copy_from_slice(&cv.b_minus);
        b[l.r_sum] = cv.b_sum;
        for (bi, lo) in b[l.r_y..l.r_sigma()].iter_mut().zip(&cv.y_lo) {
            *bi = -lo;
        }
        b[l.r_sigma()] = -cv.sigma_lo;
    }
    for (idx, row) in qp.node_rows.iter().enumerate() {
        b[l.r_slack + idx] = -row.slack_lo;
    }
}

/// CSC pattern of `entries` (`(row, col)`, no duplicates) and, for each entry in order, its
/// index in the value array.
fn csc_pattern(
    m: usize,
    n: usize,
    entries: &[(usize, usize)],
) -> Result<(CscMatrix<f64>, Vec<usize>), SetupError> {
    let mut order: Vec<usize> = (0..entries.len()).collect();
    order.sort_unstable_by_key(|&e| (entries[e].1, entries[e].0));
    let mut colptr = vec![0usize; n + 1];
    let mut rowval = Vec::with_capacity(entries.len());
    let mut map = vec![0usize; entries.len()];
    for (pos, &e) in order.iter().enumerate() {
        let (r, c) = entries[e];
        if r >= m || c >= n {
            return Err(SetupError::Dimension {
                what: "clarabel pattern entry out of range",
            });
        }
        if pos > 0 && entries[order[pos - 1]] == (r, c) {
            return Err(SetupError::Dimension {
                what: "clarabel pattern has a duplicate entry",
            });
        }
        colptr[c + 1] += 1;
        rowval.push(r);
        map[e] = pos;
    }
    for c in 0..n {
        colptr[c + 1] += colptr[c];
    }
    let nnz = entries.len();
    Ok((CscMatrix::new(m, n, colptr, rowval, vec![0.0; nnz]), map))
}

/// [`QpBackend`] on clarabel (qdldl, pure Rust): the reference the other backends are
/// checked against. See the module docs for the layout.
pub struct ClarabelBackend {
    layout: Layout,
    solver: DefaultSolver<f64>,
    /// CSC value index of each `P` entry, in [`for_each_p`] order.
    p_map: Vec<usize>,
    /// CSC value index of each `A` entry, in [`for_each_a`] order.
    a_map: Vec<usize>,
    p_val: Vec<f64>,
    a_val: Vec<f64>,
    q: Vec<f64>,
    b: Vec<f64>,
    /// The deadline for clarabel's termination callback, in ns after `epoch`
    /// ([`NO_DEADLINE`]: none).
    deadline_ns: Arc<AtomicU64>,
    epoch: Instant,
}

/// [`ClarabelBackend::deadline_ns`] when there is no deadline.
const NO_DEADLINE: u64 = u64::MAX;

impl ClarabelBackend {
    /// Variables and rows of the full-space QP, and nonzeros of `P` (upper) and `A`.
    pub fn sizes(&self) -> (usize, usize, usize, usize) {
        (
            self.layout.n_var,
            self.layout.m_row,
            self.p_val.len(),
            self.a_val.len(),
        )
    }

    /// The clarabel solver underneath, for diagnostics (`info`, timers, the loaded data).
    pub fn solver(&self) -> &DefaultSolver<f64> {
        &self.solver
    }

    /// Whether `qp` and `sol` have the dimensions and structure of this backend, and numbers
    /// clarabel may see.
    fn accepts(&self, qp: &MpcQp, sol: &QpSolution) -> bool {
        let bounds_ok = |lo: f64, hi: f64| lo != f64::INFINITY && hi != f64::NEG_INFINITY;
        qp.dims == self.layout.dims
            && super::kkt::shapes_match(qp, sol)
            && qp.cvar.as_ref().is_none_or(|c| c.e_index == ix::E)
            && qp.is_finite()
            && qp
                .u_lo
                .iter()
                .zip(&qp.u_hi)
                .all(|(lo, hi)| lo.iter().zip(hi.iter()).all(|(&l, &h)| bounds_ok(l, h)))
            && qp.node_rows.iter().all(|r| bounds_ok(r.lo, r.hi))
    }

    /// Scatter `qp`'s values into the CSC arrays and hand them to clarabel.
    fn load(&mut self, qp: &MpcQp) -> bool {
        let l = &self.layout;
        let (p_map, p_val) = (&self.p_map, &mut self.p_val);
        let mut e = 0;
        for_each_p(l, qp, |_, _, v| {
            p_val[p_map[e]] = v;
            e += 1;
        });
        debug_assert_eq!(e, p_map.len());
        let (a_map, a_val) = (&self.a_map, &mut self.a_val);
        let mut e = 0;
        for_each_a(l, qp, |_, _, v| {
            a_val[a_map[e]] = v;
            e += 1;
        });
        debug_assert_eq!(e, a_map.len());
        fill_q(l, qp, &mut self.q);
        fill_b(l, qp, &mut self.b);
        let s = &mut self.solver;
        s.update_P(&self.p_val).is_ok()
            && s.update_q(&self.q).is_ok()
            && s.update_A(&self.a_val).is_ok()
            && s.update_b(&self.b).is_ok()
    }

    /// Copy clarabel's `x` and `z` into `sol` (layout of the module docs).
    fn extract(&self, qp: &MpcQp, sol: &mut QpSolution) {
        let (l, d) = (&self.layout, &self.layout.dims);
        let (n, m) = (d.horizon, d.particles);
        let (x, z) = (&self.solver.solution.x, &self.solver.solution.z);
        for k in 0..=n {
            for i in 0..d.chains() {
                let c = l.col_x(i, k);
                sol.dx[d.node(i, k)]
                    .as_mut_slice()
                    .copy_from_slice(&x[c..c + NX]);
            }
            let c = l.col_u(k);
            sol.du[k].as_mut_slice().copy_from_slice(&x[c..c + NU]);
        }
        for i in 0..d.chains() {
            for k in 0..n {
                let r = l.r_dyn(i, k);
                sol.lambda_dyn[d.interval(i, k)]
                    .as_mut_slice()
                    .copy_from_slice(&z[r..r + NX]);
            }
        }
        match d.initial {
            InitialNode::Fixed => {
                sol.lambda_link_x.fill(0.0);
                sol.lambda_link_u.fill(0.0);
            }
            InitialNode::Periodic => {
                let r = l.r_init;
                sol.lambda_link_x
                    .as_mut_slice()
                    .copy_from_slice(&z[r..r + NX]);
                sol.lambda_link_u
                    .as_mut_slice()
                    .copy_from_slice(&z[r + NX..r + NX + NU]);
            }
        }
        // μ = z_upper − z_lower, with an infinite side's (zeroed) row contributing nothing
        let two_sided = |r: usize, lo: f64, hi: f64| side(hi) * z[r] - side(lo) * z[r + 1];
        for k in 1..=n {
            for j in 0..NU {
                let r = l.r_ubound(k, j);
                sol.mu_u[k - 1][j] = two_sided(r, qp.u_lo[k - 1][j], qp.u_hi[k - 1][j]);
            }
            for j in 0..d.node_rows {
                let (idx, r) = (d.node_row(k, j), l.r_node_row(k, j));
                let row = &qp.node_rows[idx];
                sol.mu_node[idx] = two_sided(r, row.lo, row.hi);
                sol.d_node_slack[idx] = x[l.col_node_slack(idx)];
                sol.mu_node_slack[idx] = z[l.r_slack + idx];
            }
        }
        if m > 0 {
            let mn = m * n;
            sol.d_xi = x[l.col_xi()];
            sol.d_y.copy_from_slice(&x[l.col_y(1)..l.col_y(1) + m]);
            sol.mu_cvar_plus
                .copy_from_slice(&z[l.r_plus..l.r_plus + mn]);
            sol.mu_cvar_minus
                .copy_from_slice(&z[l.r_minus..l.r_minus + mn]);
            sol.mu_sum = z[l.r_sum];
            sol.mu_y.copy_from_slice(&z[l.r_y..l.r_sigma()]);
            sol.d_sigma = x[l.col_sigma()];
            sol.mu_sigma = z[l.r_sigma()];
        } else {
            sol.d_xi = 0.0;
            sol.mu_sum = 0.0;
            sol.d_sigma = 0.0;
            sol.mu_sigma = 0.0;
        }
        sol.objective = self.solver.solution.obj_val;
        sol.iterations = self.solver.solution.iterations;
    }
}

fn map_status(s: SolverStatus) -> QpStatus {
    match s {
        SolverStatus::Solved => QpStatus::Solved,
        SolverStatus::AlmostSolved => QpStatus::AlmostSolved,
        SolverStatus::PrimalInfeasible | SolverStatus::AlmostPrimalInfeasible => {
            QpStatus::PrimalInfeasible
        }
        SolverStatus::DualInfeasible | SolverStatus::AlmostDualInfeasible => {
            QpStatus::DualInfeasible
        }
        SolverStatus::MaxIterations => QpStatus::MaxIterations,
        // the only callback is the deadline's
        SolverStatus::MaxTime | SolverStatus::CallbackTerminated => QpStatus::MaxTime,
        SolverStatus::NumericalError
        | SolverStatus::InsufficientProgress
        | SolverStatus::Unsolved => QpStatus::NumericalError,
    }
}

impl QpBackend for ClarabelBackend {
    type Settings = ClarabelSettings;

    fn setup(dims: &QpDims, settings: &ClarabelSettings) -> Result<Self, SetupError> {
        dims.validate()?;
        settings.validate()?;
        let layout = Layout::new(dims);
        let placeholder = MpcQp::new(*dims)?;

        let mut entries = Vec::new();
        for_each_p(&layout, &placeholder, |r, c, _| entries.push((r, c)));
        let (mut p, p_map) = csc_pattern(layout.n_var, layout.n_var, &entries)?;
        entries.clear();
        for_each_a(&layout, &placeholder, |r, c, _| entries.push((r, c)));
        let (a, a_map) = csc_pattern(layout.m_row, layout.n_var, &entries)?;

        // Placeholder values: only the pattern matters (logical factorization, no
        // equilibration); a unit diagonal keeps the constructor's data tidy.
        for c in 0..p.n {
            for e in p.colptr[c]..p.colptr[c + 1] {
                p.nzval[e] = if p.rowval[e] == c { 1.0 } else { 0.0 };
            }
        }
        let q = vec![0.0; layout.n_var];
        let b = vec![0.0; layout.m_row];
        let cones = [
            SupportedConeT::ZeroConeT(layout.n_eq),
            SupportedConeT::NonnegativeConeT(layout.m_row - layout.n_eq),
        ];
        let mut solver = DefaultSolver::new(&p, &q, &a, &b, &cones, settings.to_clarabel()?)
            .map_err(|_| SetupError::Dimension {
                what: "clarabel rejected the QP dimensions",
            })?;
        if !solver.is_data_update_allowed() {
            return Err(SetupError::Unsupported {
                what: "clarabel refuses in-place updates",
            });
        }
        // The deadline, checked by clarabel before each iteration's termination tests
        // (clarabel's own `time_limit` counts from the start of each solve instead).
        let deadline_ns = Arc::new(AtomicU64::new(NO_DEADLINE));
        let epoch = Instant::now();
        let shared = Arc::clone(&deadline_ns);
        solver.set_termination_callback(move |_info| {
            let d = shared.load(Ordering::Relaxed);
            d != NO_DEADLINE && epoch.elapsed().as_nanos() >= u128::from(d)
        });
        Ok(Self {
            layout,
            solver,
            p_val: p.nzval,
            a_val: a.nzval,
            p_map,
            a_map,
            q,
            b,
            deadline_ns,
            epoch,
        })
    }

    /// Solve `qp` into `sol`. Data that [`MpcQp::is_finite`] rejects, a bound infinite on the
    /// wrong side (`lo = +∞`, `hi = −∞`), or arrays or `e_index` that do not match the setup
    /// give [`QpStatus::InvalidData`] without calling clarabel and leave `sol` untouched. For
    /// every other status `sol` holds clarabel's last iterate (for the infeasible statuses,
    /// its certificate), with `objective` NaN when infeasible.
    fn solve(&mut self, qp: &MpcQp, sol: &mut QpSolution) -> QpStatus {
        if !self.accepts(qp, sol) {
            return QpStatus::InvalidData;
        }
        if !self.load(qp) {
            return QpStatus::NumericalError;
        }
        self.solver.solve();
        self.extract(qp, sol);
        map_status(self.solver.solution.status)
    }

    fn set_deadline(&mut self, deadline: Option<Instant>) {
        let ns = deadline.map_or(NO_DEADLINE, |d| {
            // a deadline before setup is already past
            let after = d.saturating_duration_since(self.epoch).as_nanos();
            u64::try_from(after)
                .unwrap_or(NO_DEADLINE - 1)
                .min(NO_DEADLINE - 1)
        });
        self.deadline_ns.store(ns, Ordering::Relaxed);
    }

    fn name(&self) -> &'static str {
        "clarabel"
    }
}
