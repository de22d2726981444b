//! Backend-independent optimality check of a [`QpSolution`] against its [`MpcQp`].
//!
//! Everything is computed from the structured blocks, with no sparse matrix and no allocation,
//! so any backend (and the SQP) can judge a solution the same way. The Lagrangian and the
//! multiplier signs are those documented on [`QpSolution`]:
//!
//! ```text
//! L = cost + Σ λᵀ(rows − rhs) + Σ μ (row − bound)
//! ```
//!
//! with a two-sided row's `μ` positive on its upper side and negative on its lower, and the
//! one-sided CVaR rows read in `≤` form with `μ ≥ 0`.
//!
//! The node-0 rows of [`InitialNode::Fixed`] fix `Δx^i_0` and `Δū_0` and carry no multiplier:
//! those variables are eliminated, so stationarity is checked on all the other variables and
//! the fixing rows count in `primal_equality`. The periodic links carry `lambda_link_*`, and
//! stationarity is checked at node 0 as at every other node.
//!
//! For `M = 0` there are no risk variables: `d_xi`, `h_xi` and `g_xi` are ignored.

use super::{InitialNode, MpcQp, QpSolution, VecX};
use model::{NX, vehicle::ix};

/// ∞-norms of the KKT conditions of an [`MpcQp`] at a [`QpSolution`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct KktResiduals {
    /// `∇L` over every free variable.
    pub stationarity: f64,
    /// Dynamics rows and node-0 rows (fixing or periodic links).
    pub primal_equality: f64,
    /// Violation of the bounds, the node rows and the CVaR rows (`0` when all hold).
    pub primal_inequality: f64,
    /// Multipliers of the wrong sign, including any multiplier on an infinite side.
    pub dual_sign: f64,
    /// `|μ| · |row − bound|` on the side each multiplier belongs to.
    pub complementarity: f64,
}

impl KktResiduals {
    /// All residuals infinite: what a solution of the wrong shape gets.
    pub const INFINITE: Self = Self {
        stationarity: f64::INFINITY,
        primal_equality: f64::INFINITY,
        primal_inequality: f64::INFINITY,
        dual_sign: f64::INFINITY,
        complementarity: f64::INFINITY,
    };

    /// The largest of the five (NaN if any is NaN).
    pub fn max(&self) -> f64 {
        let all = [
            self.stationarity,
            self.primal_equality,
            self.primal_inequality,
            self.dual_sign,
            self.complementarity,
        ];
        if all.iter().any(|v| v.is_nan()) {
            return f64::NAN;
        }
        all.into_iter().fold(0.0, f64::max)
    }
}

/// Absolute KKT residuals (∞-norms) of `sol` for `qp`.
///
/// Shapes that do not match `qp.dims` give [`KktResiduals::INFINITE`]; nothing panics.
pub fn residuals(qp: &MpcQp, sol: &QpSolution) -> KktResiduals {
    let r = evaluate(qp, sol);
    KktResiduals {
        stationarity: r.stationarity.abs,
        primal_equality: r.primal_equality.abs,
        primal_inequality: r.primal_inequality.abs,
        dual_sign: r.dual_sign.abs,
        complementarity: r.complementarity.abs,
    }
}

/// Scale-aware KKT residuals: each absolute residual divided by `1 +` the largest magnitude
/// among the terms it is made of (e.g. stationarity by `1 + max(|H Δ|, |g|, |Jᵀλ|, …)`), so
/// a fixed tolerance means the same on problems of any scale.
pub fn relative_residuals(qp: &MpcQp, sol: &QpSolution) -> KktResiduals {
    let r = evaluate(qp, sol);
    KktResiduals {
        stationarity: r.stationarity.relative(),
        primal_equality: r.primal_equality.relative(),
        primal_inequality: r.primal_inequality.relative(),
        dual_sign: r.dual_sign.relative(),
        complementarity: r.complementarity.relative(),
    }
}

/// Stationarity of the variables that are not states (controls, risk variables, node-row
/// slacks) relative to `1 +` the largest of its terms and `state_terms` (the magnitude of the
/// terms of the state rows, which the caller computed). For a solver whose state rows hold by
/// construction (the condensed IPM's adjoint recursion), this is [`relative_residuals`]'s
/// `stationarity` without evaluating those rows again. Shapes that do not match give ∞.
pub fn relative_free_stationarity(qp: &MpcQp, sol: &QpSolution, state_terms: f64) -> f64 {
    if !shapes_match(qp, sol) {
        return f64::INFINITY;
    }
    let mut st = Acc::default();
    st.scale(state_terms);
    free_stationarity(qp, sol, &mut st);
    st.relative()
}

/// The QP objective at `sol` (no constant term); NaN for shapes that do not match `qp.dims`.
pub fn objective(qp: &MpcQp, sol: &QpSolution) -> f64 {
    if !shapes_match(qp, sol) {
        return f64::NAN;
    }
    let d = &qp.dims;
    let n = d.horizon;
    let mut f = 0.0;
    for (idx, x) in sol.dx.iter().enumerate() {
        f += 0.5 * x.dot(&qp.hx[idx].component_mul(x)) + qp.gx[idx].dot(x);
    }
    for k in 0..=n {
        let u = &sol.du[k];
        f += 0.5 * u.dot(&qp.hu[k].component_mul(u)) + qp.gu[k].dot(u);
        if k < n {
            f += u.dot(&qp.hu_next[k].component_mul(&sol.du[k + 1]));
        }
    }
    if d.particles > 0 {
        f += 0.5 * qp.h_xi * sol.d_xi * sol.d_xi + qp.g_xi * sol.d_xi;
        for (y, g) in sol.d_y.iter().zip(&qp.g_y) {
            f += 0.5 * qp.h_y * y * y + g * y;
        }
        if let Some(cv) = &qp.cvar {
            f += 0.5 * cv.h_sigma * sol.d_sigma * sol.d_sigma + cv.slack_weight * sol.d_sigma;
        }
    }
    for (row, s) in qp.node_rows.iter().zip(&sol.d_node_slack) {
        f += 0.5 * qp.h_node_slack * s * s + row.soft_weight * s;
    }
    f
}

/// One residual: its ∞-norm and the magnitude of the terms it was computed from.
#[derive(Clone, Copy, Default)]
struct Acc {
    abs: f64,
    mag: f64,
}

impl Acc {
    /// NaN-propagating running maximum of `|v|`.
    fn push(&mut self, v: f64) {
        self.abs = nan_max(self.abs, v.abs());
    }

    fn scale(&mut self, m: f64) {
        self.mag = nan_max(self.mag, m.abs());
    }

    fn relative(&self) -> f64 {
        self.abs / (1.0 + self.mag)
    }
}

/// `v`, or NaN when the row value `r` is NaN (`f64::max` would hide it).
fn violation(r: f64, v: f64) -> f64 {
    if r.is_nan() { r } else { v }
}

fn nan_max(a: f64, b: f64) -> f64 {
    if a.is_nan() || b.is_nan() {
        f64::NAN
    } else {
        a.max(b)
    }
}

#[derive(Default)]
struct Eval {
    stationarity: Acc,
    primal_equality: Acc,
    primal_inequality: Acc,
    dual_sign: Acc,
    complementarity: Acc,
}

impl Eval {
    /// A two-sided row `lo ≤ r ≤ hi` with multiplier `mu` (`> 0` upper, `< 0` lower).
    fn two_sided(&mut self, r: f64, lo: f64, hi: f64, mu: f64) {
        // `max(0, r − hi, lo − r)`: infinite when a bound sits on the wrong side (lo = +∞).
        self.primal_inequality
            .push(violation(r, 0f64.max(r - hi).max(lo - r)));
        self.primal_inequality.scale(r);
        let (up, down) = (mu.max(0.0), (-mu).max(0.0));
        if hi.is_finite() {
            self.primal_inequality.scale(hi);
            self.complementarity.push(up * (hi - r));
            self.complementarity.scale(up * (hi.abs() + r.abs()));
        } else {
            self.dual_sign.push(up);
        }
        if lo.is_finite() {
            self.primal_inequality.scale(lo);
            self.complementarity.push(down * (r - lo));
            self.complementarity.scale(down * (lo.abs() + r.abs()));
        } else {
            self.dual_sign.push(down);
        }
        self.dual_sign.scale(mu);
        if mu.is_nan() {
            self.dual_sign.push(mu);
        }
    }

    /// A one-sided row `r ≤ b` with multiplier `mu ≥ 0`.
    fn upper(&mut self, r: f64, b: f64, mu: f64) {
        self.primal_inequality.push(violation(r, 0f64.max(r - b)));
        self.primal_inequality.scale(r);
        self.primal_inequality.scale(b);
        self.dual_sign.push((-mu).max(0.0));
        self.dual_sign.scale(mu);
        if mu.is_nan() {
            self.dual_sign.push(mu);
        }
        self.complementarity.push(mu * (b - r));
        self.complementarity.scale(mu * (b.abs() + r.abs()));
    }

    fn equality_x(&mut self, residual: &VecX, terms_mag: f64) {
        self.primal_equality.push(residual.amax_nan());
        self.primal_equality.scale(terms_mag);
    }

    fn stationary_x(&mut self, grad: &VecX, terms_mag: f64) {
        self.stationarity.push(grad.amax_nan());
        self.stationarity.scale(terms_mag);
    }
}

/// `‖v‖∞`, NaN if any entry is NaN (nalgebra's `amax` would skip it).
trait AmaxNan {
    fn amax_nan(&self) -> f64;
}

impl<const R: usize> AmaxNan for nalgebra::SVector<f64, R> {
    fn amax_nan(&self) -> f64 {
        self.iter().fold(0.0, |m, v| nan_max(m, v.abs()))
    }
}

/// A gradient block and the largest term added into it.
struct Grad<const R: usize> {
    g: nalgebra::SVector<f64, R>,
    mag: f64,
}

impl<const R: usize> Grad<R> {
    fn new() -> Self {
        Self {
            g: nalgebra::SVector::zeros(),
            mag: 0.0,
        }
    }

    fn add(&mut self, term: &nalgebra::SVector<f64, R>) {
        self.g += term;
        self.mag = nan_max(self.mag, term.amax_nan());
    }

    fn add_at(&mut self, j: usize, v: f64) {
        self.g[j] += v;
        self.mag = nan_max(self.mag, v.abs());
    }
}

/// Whether every array of `qp` and `sol` has the length `qp.dims` asks for (and `e_index < NX`).
pub(crate) fn shapes_match(qp: &MpcQp, sol: &QpSolution) -> bool {
    let d = &qp.dims;
    if d.validate().is_err() {
        return false;
    }
    let (n, m) = (d.horizon, d.particles);
    let nodes = d.chains() * (n + 1);
    let intervals = d.chains() * n;
    let rows = n * d.node_rows;
    let cvar_ok = match &qp.cvar {
        None => m == 0,
        Some(c) => {
            m > 0
                && c.e_index < NX
                && c.b_plus.len() == m * n
                && c.b_minus.len() == m * n
                && c.y_lo.len() == m
        }
    };
    cvar_ok
        && qp.dynamics.len() == intervals
        && qp.hx.len() == nodes
        && qp.gx.len() == nodes
        && qp.hu.len() == n + 1
        && qp.hu_next.len() == n
        && qp.gu.len() == n + 1
        && qp.u_lo.len() == n
        && qp.u_hi.len() == n
        && qp.node_rows.len() == rows
        && qp.g_y.len() == m
        && sol.dx.len() == nodes
        && sol.du.len() == n + 1
        && sol.d_y.len() == m
        && sol.lambda_dyn.len() == intervals
        && sol.mu_u.len() == n
        && sol.mu_node.len() == rows
        && sol.d_node_slack.len() == rows
        && sol.mu_node_slack.len() == rows
        && sol.mu_cvar_plus.len() == m * n
        && sol.mu_cvar_minus.len() == m * n
        && sol.mu_y.len() == m
}

fn evaluate(qp: &MpcQp, sol: &QpSolution) -> Eval {
    if !shapes_match(qp, sol) {
        let inf = Acc {
            abs: f64::INFINITY,
            mag: 0.0,
        };
        return Eval {
            stationarity: inf,
            primal_equality: inf,
            primal_inequality: inf,
            dual_sign: inf,
            complementarity: inf,
        };
    }
    let d = &qp.dims;
    let (n, m) = (d.horizon, d.particles);
    let periodic = d.initial == InitialNode::Periodic;
    let mut ev = Eval::default();

    // ---- primal: dynamics and node 0 ----
    for i in 0..d.chains() {
        for k in 0..n {
            let blk = &qp.dynamics[d.interval(i, k)];
            let x0 = &sol.dx[d.node(i, k)];
            let x1 = &sol.dx[d.node(i, k + 1)];
            let terms = [
                blk.a * x0,
                blk.c * x1,
                blk.b * sol.du[k],
                blk.d * sol.du[k + 1],
                blk.bn * sol.dx[d.node(0, k)],
                blk.dn * sol.dx[d.node(0, k + 1)],
            ];
            let mut res = -blk.rhs;
            let mut mag = blk.rhs.amax_nan();
            for t in &terms {
                res += t;
                mag = nan_max(mag, t.amax_nan());
            }
            ev.equality_x(&res, mag);
        }
    }
    match d.initial {
        InitialNode::Fixed => {
            for i in 0..d.chains() {
                ev.primal_equality.push(sol.dx[d.node(i, 0)].amax_nan());
            }
            ev.primal_equality.push(sol.du[0].amax_nan());
        }
        InitialNode::Periodic => {
            let (x0, xn) = (&sol.dx[d.node(0, 0)], &sol.dx[d.node(0, n)]);
            let mut res = xn - x0 - qp.link_x;
            res[ix::T] = x0[ix::T] - qp.link_x[ix::T];
            let mag = x0.amax_nan().max(xn.amax_nan()).max(qp.link_x.amax_nan());
            ev.equality_x(&res, mag);
            let res_u = sol.du[n] - sol.du[0] - qp.link_u;
            ev.primal_equality.push(res_u.amax_nan());
            ev.primal_equality.scale(
                sol.du[n]
                    .amax_nan()
                    .max(sol.du[0].amax_nan())
                    .max(qp.link_u.amax_nan()),
            );
        }
    }

    // ---- primal/dual/complementarity: inequality rows ----
    for k in 1..=n {
        let u = &sol.du[k];
        for j in 0..u.len() {
            ev.two_sided(
                u[j],
                qp.u_lo[k - 1][j],
                qp.u_hi[k - 1][j],
                sol.mu_u[k - 1][j],
            );
        }
        for j in 0..d.node_rows {
            let idx = d.node_row(k, j);
            let row = &qp.node_rows[idx];
            let r = row.cx.dot(&sol.dx[d.node(0, k)]) + row.cu.dot(u);
            // A soft row's slack widens both sides.
            let s = if row.soft_weight > 0.0 {
                sol.d_node_slack[idx]
            } else {
                0.0
            };
            ev.two_sided(r, row.lo - s, row.hi + s, sol.mu_node[idx]);
            ev.upper(
                -sol.d_node_slack[idx],
                -row.slack_lo,
                sol.mu_node_slack[idx],
            );
        }
    }
    if let Some(cv) = &qp.cvar {
        let mut sum = cv.m_alpha * sol.d_xi;
        for i in 1..=m {
            let y = sol.d_y[i - 1];
            sum += y;
            for k in 1..=n {
                let e = sol.dx[d.node(i, k)][cv.e_index];
                let c = d.cvar(i, k);
                ev.upper(e - sol.d_xi - y, cv.b_plus[c], sol.mu_cvar_plus[c]);
                ev.upper(-e - sol.d_xi - y, cv.b_minus[c], sol.mu_cvar_minus[c]);
            }
            ev.upper(-y, -cv.y_lo[i - 1], sol.mu_y[i - 1]);
        }
        if cv.slack_weight > 0.0 {
            sum -= sol.d_sigma;
        }
        ev.upper(sum, cv.b_sum, sol.mu_sum);
        ev.upper(-sol.d_sigma, -cv.sigma_lo, sol.mu_sigma);
    }

    // ---- stationarity: states ----
    for i in 0..d.chains() {
        for k in 0..=n {
            if k == 0 && d.initial == InitialNode::Fixed {
                continue;
            }
            let idx = d.node(i, k);
            let x = &sol.dx[idx];
            let mut g = Grad::<NX>::new();
            g.add(&qp.hx[idx].component_mul(x));
            g.add(&qp.gx[idx]);
            if k < n {
                let (blk, lam) = (
                    &qp.dynamics[d.interval(i, k)],
                    &sol.lambda_dyn[d.interval(i, k)],
                );
                g.add(&blk.a.tr_mul(lam));
                if i == 0 {
                    g.add(&blk.bn.tr_mul(lam));
                }
            }
            if k > 0 {
                let iv = d.interval(i, k - 1);
                let (blk, lam) = (&qp.dynamics[iv], &sol.lambda_dyn[iv]);
                g.add(&blk.c.tr_mul(lam));
                if i == 0 {
                    g.add(&blk.dn.tr_mul(lam));
                }
            }
            if i == 0 {
                for p in 1..=m {
                    if k < n {
                        let iv = d.interval(p, k);
                        g.add(&qp.dynamics[iv].bn.tr_mul(&sol.lambda_dyn[iv]));
                    }
                    if k > 0 {
                        let iv = d.interval(p, k - 1);
                        g.add(&qp.dynamics[iv].dn.tr_mul(&sol.lambda_dyn[iv]));
                    }
                }
                if k > 0 {
                    for j in 0..d.node_rows {
                        let r = d.node_row(k, j);
                        g.add(&(qp.node_rows[r].cx * sol.mu_node[r]));
                    }
                }
                if periodic {
                    let nu = &sol.lambda_link_x;
                    for j in 0..NX {
                        match (k, j == ix::T) {
                            (0, true) => g.add_at(j, nu[j]),
                            (0, false) => g.add_at(j, -nu[j]),
                            (_, false) if k == n => g.add_at(j, nu[j]),
                            _ => {}
                        }
                    }
                }
            } else if k > 0
                && let Some(cv) = &qp.cvar
            {
                let c = d.cvar(i, k);
                g.add_at(cv.e_index, sol.mu_cvar_plus[c] - sol.mu_cvar_minus[c]);
            }
            ev.stationary_x(&g.g, g.mag);
        }
    }

    free_stationarity(qp, sol, &mut ev.stationarity);
    ev
}

/// Stationarity of the variables that are not states (controls, risk variables, node-row
/// slacks) into `st`; `sol`'s shapes must match (`shapes_match`).
fn free_stationarity(qp: &MpcQp, sol: &QpSolution, st: &mut Acc) {
    let d = &qp.dims;
    let (n, m) = (d.horizon, d.particles);
    let periodic = d.initial == InitialNode::Periodic;
    // ---- stationarity: controls ----
    for k in 0..=n {
        if k == 0 && d.initial == InitialNode::Fixed {
            continue;
        }
        let u = &sol.du[k];
        let mut g = Grad::new();
        g.add(&qp.hu[k].component_mul(u));
        g.add(&qp.gu[k]);
        if k < n {
            g.add(&qp.hu_next[k].component_mul(&sol.du[k + 1]));
        }
        if k > 0 {
            g.add(&qp.hu_next[k - 1].component_mul(&sol.du[k - 1]));
        }
        for i in 0..d.chains() {
            if k < n {
                let iv = d.interval(i, k);
                g.add(&qp.dynamics[iv].b.tr_mul(&sol.lambda_dyn[iv]));
            }
            if k > 0 {
                let iv = d.interval(i, k - 1);
                g.add(&qp.dynamics[iv].d.tr_mul(&sol.lambda_dyn[iv]));
            }
        }
        if k > 0 {
            g.add(&sol.mu_u[k - 1]);
            for j in 0..d.node_rows {
                let r = d.node_row(k, j);
                g.add(&(qp.node_rows[r].cu * sol.mu_node[r]));
            }
        }
        if periodic {
            if k == 0 {
                g.add(&-sol.lambda_link_u);
            }
            if k == n {
                g.add(&sol.lambda_link_u);
            }
        }
        st.push(g.g.amax_nan());
        st.scale(g.mag);
    }

    // ---- stationarity: risk variables ----
    if let Some(cv) = &qp.cvar {
        let mut g_xi = Grad::<1>::new();
        g_xi.add_at(0, qp.h_xi * sol.d_xi);
        g_xi.add_at(0, qp.g_xi);
        g_xi.add_at(0, cv.m_alpha * sol.mu_sum);
        for i in 1..=m {
            let mut g_y = Grad::<1>::new();
            g_y.add_at(0, qp.h_y * sol.d_y[i - 1]);
            g_y.add_at(0, qp.g_y[i - 1]);
            g_y.add_at(0, sol.mu_sum);
            g_y.add_at(0, -sol.mu_y[i - 1]);
            for k in 1..=n {
                let c = d.cvar(i, k);
                let both = sol.mu_cvar_plus[c] + sol.mu_cvar_minus[c];
                g_xi.add_at(0, -both);
                g_y.add_at(0, -both);
            }
            st.push(g_y.g[0]);
            st.scale(g_y.mag);
        }
        st.push(g_xi.g[0]);
        st.scale(g_xi.mag);
        let mut g_sigma = Grad::<1>::new();
        g_sigma.add_at(0, cv.h_sigma * sol.d_sigma);
        g_sigma.add_at(0, cv.slack_weight);
        if cv.slack_weight > 0.0 {
            g_sigma.add_at(0, -sol.mu_sum);
        }
        g_sigma.add_at(0, -sol.mu_sigma);
        st.push(g_sigma.g[0]);
        st.scale(g_sigma.mag);
    }

    // ---- stationarity: node-row slacks ----
    for (idx, row) in qp.node_rows.iter().enumerate() {
        let mut g = Grad::<1>::new();
        g.add_at(0, qp.h_node_slack * sol.d_node_slack[idx]);
        g.add_at(0, row.soft_weight);
        if row.soft_weight > 0.0 {
            g.add_at(0, -sol.mu_node[idx].abs());
        }
        g.add_at(0, -sol.mu_node_slack[idx]);
        st.push(g.g[0]);
        st.scale(g.mag);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::qp::{QpDims, VecU};

    fn dims(initial: InitialNode, particles: usize) -> QpDims {
        QpDims {
            horizon: 2,
            particles,
            node_rows: 1,
            initial,
        }
    }

    #[test]
    fn zero_problem_zero_solution_is_optimal() {
        for (init, m) in [
            (InitialNode::Fixed, 0),
            (InitialNode::Fixed, 2),
            (InitialNode::Periodic, 0),
        ] {
            let d = dims(init, m);
            let qp = MpcQp::new(d).unwrap();
            let sol = QpSolution::new(&d);
            let r = residuals(&qp, &sol);
            assert_eq!(r.max(), 0.0, "{r:?}");
            assert_eq!(objective(&qp, &sol), 0.0);
        }
    }

    #[test]
    fn detects_each_kind_of_violation() {
        let d = dims(InitialNode::Fixed, 1);
        let mut qp = MpcQp::new(d).unwrap();
        qp.u_hi[0] = VecU::repeat(1.0);
        let base = QpSolution::new(&d);

        let mut s = base.clone();
        s.du[1][0] = 2.0; // above u_hi (no cost: hu = gu = 0, so stationarity still holds)
        assert_eq!(residuals(&qp, &s).primal_inequality, 1.0);

        let mut s = base.clone();
        s.du[2][1] = f64::NAN;
        assert!(residuals(&qp, &s).primal_inequality.is_nan());

        let mut s = base.clone();
        s.mu_u[0][1] = -0.5; // lower side of an infinite lower bound
        let r = residuals(&qp, &s);
        assert_eq!(r.dual_sign, 0.5);
        assert_eq!(r.stationarity, 0.5);

        let mut s = base.clone();
        s.mu_cvar_plus[0] = 0.25; // active sign, but the row has slack 0 − (0) = 0 → ok
        let r = residuals(&qp, &s);
        assert_eq!(r.dual_sign, 0.0);
        assert_eq!(r.complementarity, 0.0);
        assert!(r.stationarity > 0.0);

        let mut s = base.clone();
        s.mu_u[0][0] = 3.0; // upper side, row at 0, bound at 1: complementarity 3
        assert_eq!(residuals(&qp, &s).complementarity, 3.0);

        let mut s = base.clone();
        s.dx[d.node(1, 0)][2] = 1.0; // node-0 fixing violated
        assert_eq!(residuals(&qp, &s).primal_equality, 1.0);

        let mut s = base;
        s.d_xi = f64::NAN;
        assert!(residuals(&qp, &s).max().is_nan());
    }

    #[test]
    fn wrong_shapes_are_infinite_not_a_panic() {
        let d = dims(InitialNode::Fixed, 1);
        let qp = MpcQp::new(d).unwrap();
        let mut sol = QpSolution::new(&d);
        sol.dx.pop();
        assert_eq!(residuals(&qp, &sol), KktResiduals::INFINITE);
        assert!(objective(&qp, &sol).is_nan());
    }
}
