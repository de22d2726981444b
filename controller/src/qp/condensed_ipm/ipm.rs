//! Mehrotra's predictor–corrector interior-point method on the condensed QP
//!
//! ```text
//! min ½ wᵀ H w + fᵀ w   s.t.  G w + s = h,  s ≥ 0,   multipliers z ≥ 0,
//! ```
//!
//! with residuals `r_d = H w + f + Gᵀ z`, `r_p = G w + s − h` and `μ = sᵀz / m` over the `m`
//! finite sides. Each iteration factors the normal matrix `H + Gᵀ Z S⁻¹ G` once (`normal`) and
//! solves it several times with that factor: the affine-scaling (predictor) direction, the
//! combined direction with Mehrotra's centering `σ = (μ_aff / μ)³` and second-order term
//! `Δs_aff ∘ Δz_aff`, then up to `centrality_correctors` Gondzio correctors, each kept only
//! if it lengthens the step (on the tests' random QPs they save ~10% of the iterations at the
//! cost of one solve each). One step length for primal and dual, a fraction
//! `η = clamp(1 − μ, step_fraction, 0.999)` of the way to the boundary: with a fixed `η` the
//! gap could shrink by at most `1/(1 − η)` per iteration at the end; much closer to 1 the last
//! slacks fall to `~1e-16` and the normal equations lose the last digits.
//!
//! # Accuracy
//! The normal equations' rounding error grows like `eps·max(z/s)`, which reaches `1e13` as the
//! gap closes; the first block row of the Newton system then goes wrong by that much, straight
//! into the next dual residual. When any `z/s > 1e6` the final direction of an iteration is
//! repaired (see [`repair`]): simple bounds absorb their variable's residual exactly, iterative
//! refinement takes the rest. The CVaR sum row enters by Sherman–Morrison after the other
//! eliminations (`normal`), so its weight never multiplies into the others.
//!
//! # Work per iteration
//! The factorization dominates; each solve costs two passes over the row matrix (`Gᵀq` for the
//! right-hand side, `GΔw` for `Δs`), and the side loops divide once per side (`1/s`, `1/z`
//! at the start of the iteration). `G w` is carried along (`G w ← G w + α(−r_p − Δs)`, exact
//! since every direction satisfies `G Δw + Δs = −r_p`) and recomputed from scratch before
//! convergence is accepted; the pass for `Gᵀz` is fused with the predictor's `Gᵀq`.
//!
//! # Start
//! Cold: the least-squares point of CVXOPT's `coneqp` — solve the normal equations with
//! `D = I`, i.e. `min ½wᵀHw + fᵀw + ½‖G w − h‖²`, set `s = h − G w`, `z = G w − h`, and shift
//! `s` and `z` by `1 + max(−s)` (resp. `−z`) where that is needed to make them positive.
//! Warm (a setting): see [`warm_start`].
//!
//! # Termination
//! * Solved: `‖r_p‖∞ ≤ tol_feas·max(1, ‖h‖∞, ‖G w‖∞)`, `‖r_d‖∞ ≤ tol_feas·max(1, ‖f‖∞,
//!   ‖H w‖∞, ‖Gᵀ z‖∞)` and `sᵀz ≤ tol_gap_abs` or `sᵀz ≤ tol_gap_rel·max(1, |objective|)`,
//!   and then the full-space stationarity within `max(tol_feas, tol_full_space)` relative to
//!   the full-space terms (the caller's check; `recover`). The second test is needed because
//!   the condensed `f` and `H w` are sums over the chains' free responses: on long unstable
//!   chains they reach `1e5`–`1e9` while they cancel to full-space terms of order 10, so the
//!   first test alone can admit a dual residual far above what `tol_feas` means in the full
//!   space. An iterate that passes the first test and fails the second gets at most
//!   [`FULL_SPACE_RETRIES`] more iterations, then ends AlmostSolved; a non-finite full-space
//!   value is a numerical error. AlmostSolved otherwise: the first test with the reduced
//!   tolerances, when the iteration stalls or runs out.
//! * Going backwards (clarabel's rule, [`went_backwards`], with
//!   `CondensedIpmSettings::stop_going_backwards`): once an iterate has met the reduced
//!   tolerances, a step that multiplies a residual by more than 100 ends the solve with the
//!   last iterate that met them, AlmostSolved.
//! * Primal infeasible: the duals approach a Farkas certificate — with `ẑ = z/‖z‖∞`,
//!   `hᵀẑ < −tol_infeas` and `‖Gᵀẑ‖∞ ≤ tol_infeas·|hᵀẑ|` while the primal residual is not
//!   converged. For a feasible problem `hᵀz ≥ wᵀGᵀz` at any feasible `w`, so this cannot hold
//!   unless a feasible point has norm `≳ 1/tol_infeas`. When the step length collapses the same
//!   test is applied with the reduced tolerance.
//! * Dual infeasible (unbounded): `‖w‖∞` beyond `1e10` along a direction `ŵ = w/‖w‖∞` with
//!   `H ŵ ≈ 0`, `fᵀŵ < 0` and `G ŵ ≤ 0` (to `tol_infeas`).
//! * Numerical error: a non-finite iterate, or a normal matrix that stays indefinite after the
//!   regularization retries, or a collapsed step with none of the above. If an earlier
//!   iterate met the reduced tolerances, that one is returned instead, as AlmostSolved (also
//!   when the iteration limit is reached).

use std::time::Instant;

use super::CondensedIpmSettings;
use super::kernels;
use super::normal;
use super::rows::Rows;
use super::workspace::{Direction, IpmWorkspace};
use crate::worker::Worker;

/// How the iteration ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Outcome {
    Solved,
    AlmostSolved,
    MaxIterations,
    /// The deadline passed before the next iteration.
    MaxTime,
    PrimalInfeasible,
    DualInfeasible,
    NumericalError,
}

/// Residual norms of the current iterate.
#[derive(Clone, Copy, Debug, Default)]
pub struct Measure {
    /// Relative primal and dual residuals.
    pub pres: f64,
    pub dres: f64,
    /// `sᵀz`, and relative to the objective.
    pub gap: f64,
    pub gap_rel: f64,
    /// `sᵀz / m`.
    pub mu: f64,
    /// Scale of the dual residual, `max(1, ‖f‖∞, ‖H w‖∞, ‖Gᵀ z‖∞)`.
    pub dscale: f64,
    /// Whether every residual is finite.
    pub finite: bool,
}

impl Measure {
    fn converged(&self, feas: f64, gap_abs: f64, gap_rel: f64) -> bool {
        self.finite
            && self.pres <= feas
            && self.dres <= feas
            && (self.gap <= gap_abs || self.gap_rel <= gap_rel)
    }
}

/// The rows of the QP in `ws`, borrowing only the fields they read (so that the scratch
/// fields stay writable).
macro_rules! rows {
    ($ws:expr) => {
        Rows {
            l: &$ws.layout,
            at: &$ws.at,
            on: &$ws.on,
            m_alpha: $ws.m_alpha,
            sum_sigma: $ws.sum_sigma,
            node_soft: &$ws.node_soft,
            isa: $ws.isa,
        }
    };
}

fn amax(v: &[f64]) -> f64 {
    v.iter().fold(0.0, |m, x| m.max(x.abs()))
}

/// `out = H w` over all of `w` (the `(Δy, Δσ, t)` Hessian is diagonal; `ws.h` is stored
/// full).
fn hessian_times(ws: &IpmWorkspace, w: &[f64], out: &mut [f64]) {
    let l = &ws.layout;
    kernels::gemv(ws.isa, &ws.h, l.ld, l.nz, w, out);
    if l.m > 0 {
        for i in 1..=l.m {
            out[l.y(i)] = ws.h_y * w[l.y(i)];
        }
        out[l.sigma()] = ws.h_sigma * w[l.sigma()];
    }
    for r in 0..l.nt {
        out[l.slack(r)] = ws.h_slack * w[l.slack(r)];
    }
}

/// Residuals of the current iterate (from the carried `G w`): `r_p`, the weights `d = z/s`,
/// `Gᵀz` and `r_d`, and in the same pass over the rows the predictor's right-hand side
/// `Gᵀ(z − D r_p) − r_d` into `ws.rhs`.
fn measure(ws: &mut IpmWorkspace) -> Measure {
    let l = ws.layout;
    let mut gap = 0.0;
    let (mut rp, mut hn, mut gn, mut dmax) = (0f64, 0f64, 0f64, 0f64);
    let n = l.sides;
    // slices of one length: no bounds checks, no reloads of the fields in the loop
    let (mask, g_w, h_side) = (&ws.on[..n], &ws.g_w[..n], &ws.h_side[..n]);
    let (sv, zv) = (&ws.it.s[..n], &ws.it.z[..n]);
    let (r_p, inv_sv, inv_zv) = (&mut ws.r_p[..n], &mut ws.inv_s[..n], &mut ws.inv_z[..n]);
    let (dv, q) = (&mut ws.d[..n], &mut ws.q[..n]);
    for s in 0..n {
        let on = mask[s];
        let v = on * (g_w[s] + sv[s] - h_side[s]);
        r_p[s] = v;
        rp = rp.max(v.abs());
        hn = hn.max(h_side[s].abs());
        gn = gn.max(g_w[s].abs());
        gap += on * sv[s] * zv[s];
        // one division per side and iteration; everything else multiplies
        let inv_s = 1.0 / sv[s];
        inv_sv[s] = inv_s;
        inv_zv[s] = if on > 0.0 { 1.0 / zv[s] } else { 0.0 };
        let d = on * zv[s] * inv_s;
        dv[s] = d;
        dmax = dmax.max(d);
        // the predictor's r_c = s∘z: q = r_c/s − d r_p
        q[s] = on * zv[s] - d * v;
    }
    ws.stiff = dmax > STIFF;
    rows!(ws).apply_t2(&ws.it.z, &ws.q, &mut ws.t_col, &mut ws.gt_z, &mut ws.rhs);
    let mut hw = std::mem::take(&mut ws.hw);
    hessian_times(ws, &ws.it.w, &mut hw);
    ws.hw = hw;
    let mut pobj = 0.0;
    let nw = l.nw;
    let (hw, f, gt_z, w) = (&ws.hw[..nw], &ws.f[..nw], &ws.gt_z[..nw], &ws.it.w[..nw]);
    let (r_d, rhs) = (&mut ws.r_d[..nw], &mut ws.rhs[..nw]);
    for i in 0..nw {
        let rd = hw[i] + f[i] + gt_z[i];
        r_d[i] = rd;
        rhs[i] -= rd;
        pobj += w[i] * (0.5 * hw[i] + f[i]);
    }
    let dscale = 1f64.max(amax(&ws.f)).max(amax(&ws.hw)).max(amax(&ws.gt_z));
    let m = Measure {
        pres: rp / 1f64.max(hn).max(gn),
        dres: amax(&ws.r_d) / dscale,
        gap,
        gap_rel: gap / 1f64.max((pobj + ws.f0).abs()),
        mu: if ws.n_on > 0 {
            gap / ws.n_on as f64
        } else {
            0.0
        },
        dscale,
        finite: false,
    };
    Measure {
        finite: [m.pres, m.dres, m.gap, pobj].iter().all(|v| v.is_finite()),
        ..m
    }
}

/// `G w` of the current iterate from scratch.
fn exact_gw(ws: &mut IpmWorkspace) {
    rows!(ws).apply(&ws.it.w, &mut ws.t_col, &mut ws.g_w);
}

/// Whether the duals are a Farkas certificate of primal infeasibility to `tol` (module docs);
/// uses `ws.gt_z` from [`measure`].
fn primal_infeasible(ws: &IpmWorkspace, tol: f64) -> bool {
    let zn = amax(&ws.it.z);
    if !(zn > 0.0 && zn.is_finite()) {
        return false;
    }
    let hz: f64 = ws
        .h_side
        .iter()
        .zip(&ws.it.z)
        .map(|(h, z)| h * z)
        .sum::<f64>()
        / zn;
    hz < -tol && amax(&ws.gt_z) / zn <= tol * -hz
}

/// Whether `w` has run off along a direction of unboundedness (module docs). Uses `ws.e`,
/// `ws.r_c` as scratch.
fn dual_infeasible(ws: &mut IpmWorkspace, tol: f64) -> bool {
    let wn = amax(&ws.it.w);
    if !(wn > 1e10 && wn.is_finite()) {
        return false;
    }
    let fw: f64 = ws.f.iter().zip(&ws.it.w).map(|(f, w)| f * w).sum::<f64>() / wn;
    if fw >= -tol {
        return false;
    }
    let hw_n = amax(&ws.hw) / wn;
    let mut e = std::mem::take(&mut ws.e);
    e.copy_from_slice(&ws.it.w);
    e.iter_mut().for_each(|v| *v /= wn);
    rows!(ws).apply(&e, &mut ws.t_col, &mut ws.r_c);
    let g_pos = ws.r_c.iter().fold(0f64, |m, v| m.max(*v));
    ws.e = e;
    hw_n <= tol && g_pos <= tol
}

/// Solve the Newton system with the current factorization into `dir`:
///
/// ```text
/// (H + GᵀDG) Δw = −r_d + Gᵀ(S⁻¹ r_c − D r_p),   Δs = −r_p − G Δw,   Δz = −S⁻¹(r_c + Z Δs)
/// ```
///
/// for the complementarity target `ws.r_c` and either the residuals `ws.r_d`, `ws.r_p`
/// (`residuals`) or zero ones (a centering correction). With `rhs_ready` the right-hand side
/// is already in `ws.rhs` (the predictor's, from [`measure`]).
fn newton(ws: &mut IpmWorkspace, dir: &mut Direction, residuals: bool, rhs_ready: bool) {
    let l = ws.layout;
    let res = if residuals { 1.0 } else { 0.0 };
    let mut rhs = std::mem::take(&mut ws.rhs);
    let n = l.sides;
    if !rhs_ready {
        let (on, r_c, inv_s) = (&ws.on[..n], &ws.r_c[..n], &ws.inv_s[..n]);
        let (d, r_p, q) = (&ws.d[..n], &ws.r_p[..n], &mut ws.q[..n]);
        for s in 0..n {
            q[s] = on[s] * r_c[s] * inv_s[s] - res * d[s] * r_p[s];
        }
        rows!(ws).apply_t(&ws.q, &mut ws.t_col, &mut rhs);
        for (x, rd) in rhs.iter_mut().zip(&ws.r_d) {
            *x -= res * rd;
        }
    }
    dir.w.copy_from_slice(&rhs);
    ws.rhs = rhs;
    normal::solve(ws, &mut dir.w);
    rows!(ws).apply(&dir.w, &mut ws.t_col, &mut ws.q);
    let (mask, r_p, q, r_c) = (&ws.on[..n], &ws.r_p[..n], &ws.q[..n], &ws.r_c[..n]);
    let (z, inv_s) = (&ws.it.z[..n], &ws.inv_s[..n]);
    let (dir_s, dir_z) = (&mut dir.s[..n], &mut dir.z[..n]);
    for s in 0..n {
        let on = mask[s];
        let ds = on * (-res * r_p[s] - q[s]);
        dir_s[s] = ds;
        dir_z[s] = on * (-r_c[s] - z[s] * ds) * inv_s[s];
    }
}

/// Accuracy repair of the final direction of an iteration whose weights are stiff.
///
/// The first block row of the unreduced system, `H Δw + Gᵀ Δz = −r_d`, has the residual
/// `e = −K δ` for a rounding error `δ` of `Δw`: amplified by `d = z/s`, which reaches `1e13`
/// when the gap closes, and `e` goes straight into the next dual residual. So:
/// * each variable with a simple bound (`Δū` boxes, `Δy`, `Δσ`, node slacks) takes its `e`
///   into the dual step of its stiffest bound side (if `d > 1` there), which is exact for the
///   first block row and only costs `s·e`, with `s < z`, in the complementarity row;
/// * what is left (in directions that are not stiff) goes through up to `refine` steps of
///   iterative refinement, solving for `(δw, δs, δz)` with right-hand side `(e, 0, 0)`, while
///   `‖e‖∞ > tol`.
fn repair(ws: &mut IpmWorkspace, dir: &mut Direction, refine: u32, tol: f64) {
    let l = ws.layout;
    let mut e = std::mem::take(&mut ws.e);
    let mut hd = std::mem::take(&mut ws.hw_dir);
    for step in 0..=refine {
        // e = −r_d − H Δw − Gᵀ Δz, then into the stiff simple bounds
        rows!(ws).apply_t(&dir.z, &mut ws.t_col, &mut e);
        hessian_times(ws, &dir.w, &mut hd);
        for ((ei, hi), rd) in e.iter_mut().zip(&hd).zip(&ws.r_d) {
            *ei = -rd - hi - *ei;
        }
        absorb_into_bounds(ws, &mut e, &mut dir.z);
        // (NaN counts as done: the next measure reports it)
        if amax(&e).partial_cmp(&tol) != Some(std::cmp::Ordering::Greater) || step == refine {
            break;
        }
        normal::solve(ws, &mut e);
        ws.stats.refinements += 1;
        kernels::axpy(ws.isa, 1.0, &e, &mut dir.w);
        rows!(ws).apply(&e, &mut ws.t_col, &mut ws.q);
        let n = l.sides;
        let (on, q, z, inv_s) = (&ws.on[..n], &ws.q[..n], &ws.it.z[..n], &ws.inv_s[..n]);
        let (dir_s, dir_z) = (&mut dir.s[..n], &mut dir.z[..n]);
        for s in 0..n {
            // δs = −G δw, δz = −S⁻¹ Z δs
            let ds = -on[s] * q[s];
            dir_s[s] += ds;
            dir_z[s] -= z[s] * ds * inv_s[s];
        }
    }
    ws.e = e;
    ws.hw_dir = hd;
}

/// For every variable `v` with a simple bound side `b` (gradient `±1` on `v` only), move the
/// first-block residual `e_v` into `Δz_b` of the stiffer side when its `d > 1`, zeroing `e_v`.
fn absorb_into_bounds(ws: &IpmWorkspace, e: &mut [f64], dz: &mut [f64]) {
    let l = &ws.layout;
    let mut fold = |v: usize, sides: &[(usize, f64)]| {
        let mut best: Option<(usize, f64)> = None;
        for &(s, sign) in sides {
            if ws.on[s] > 0.0 && ws.d[s] > 1.0 && best.is_none_or(|(b, _)| ws.d[s] > ws.d[b]) {
                best = Some((s, sign));
            }
        }
        if let Some((s, sign)) = best {
            dz[s] += sign * e[v];
            e[v] = 0.0;
        }
    };
    for c in 0..l.nu {
        fold(c, &[(l.box_hi + c, 1.0), (l.box_lo + c, -1.0)]);
    }
    if l.m > 0 {
        for i in 1..=l.m {
            fold(l.y(i), &[(l.y_lo + i - 1, -1.0)]);
        }
        fold(l.sigma(), &[(l.sigma_lo, -1.0)]);
    }
    for r in 0..l.nt {
        fold(l.slack(r), &[(l.slack_lo + r, -1.0)]);
    }
}

/// `max(0, max_i −dx_i · inv_i)`: the inverse of the longest step keeping `x + α dx ≥ 0`,
/// with `inv = 1/x` (zero on masked sides, whose `dx` is zero anyway). Four lanes, no branch.
fn inverse_step(dx: &[f64], inv: &[f64]) -> f64 {
    let mut m = [0f64; 4];
    let (cd, ci) = (dx.chunks_exact(4), inv.chunks_exact(4));
    let (rd, ri) = (cd.remainder(), ci.remainder());
    for (d, i) in cd.zip(ci) {
        for j in 0..4 {
            m[j] = m[j].max(-d[j] * i[j]);
        }
    }
    for (d, i) in rd.iter().zip(ri) {
        m[0] = m[0].max(-d * i);
    }
    m[0].max(m[1]).max(m[2].max(m[3]))
}

/// Largest `α ≤ 1` keeping `s + αΔs ≥ 0` and `z + αΔz ≥ 0`.
fn step_length(ws: &IpmWorkspace, dir: &Direction) -> f64 {
    let m = inverse_step(&dir.s, &ws.inv_s).max(inverse_step(&dir.z, &ws.inv_z));
    1.0 / m.max(1.0)
}

/// Largest `d = z/s` up to which the normal equations are solved without [`repair`].
const STIFF: f64 = 1e6;
/// Largest step fraction: closer to 1, the last steps put slacks at `~1e-16` and the normal
/// equations lose the last digits (measured on the random QPs of the tests at `1e-10`).
const ETA_MAX: f64 = 0.999;

/// Gondzio's multiple centrality correctors: while they lengthen the step, add to `dir` the
/// solution of `H Δ + GᵀΔz = 0`, `G Δ + Δs = 0`, `Z Δs + S Δz = t`, where `t` moves the
/// products `(s + α̃Δs)(z + α̃Δz)` at a trial step `α̃ = min(1, α + 0.2)` into
/// `[0.1, 10]·σμ`. `trial` is scratch. Returns the step length of the final direction.
fn centrality_correctors(
    ws: &mut IpmWorkspace,
    dir: &mut Direction,
    trial: &mut Direction,
    mut alpha: f64,
    target: f64,
    count: u32,
) -> f64 {
    let l = ws.layout;
    for _ in 0..count {
        if alpha >= 0.999 {
            break;
        }
        let a_t = (alpha + 0.2).min(1.0);
        let (lo, hi) = (0.1 * target, 10.0 * target);
        let n = l.sides;
        let (on, sv, zv) = (&ws.on[..n], &ws.it.s[..n], &ws.it.z[..n]);
        let (ds, dz, r_c) = (&dir.s[..n], &dir.z[..n], &mut ws.r_c[..n]);
        for s in 0..n {
            let v = (sv[s] + a_t * ds[s]) * (zv[s] + a_t * dz[s]);
            let t = if v < lo {
                lo - v
            } else if v > hi {
                (hi - v).max(-hi)
            } else {
                0.0
            };
            // Z Δs + S Δz = t, i.e. r_c = −t
            r_c[s] = -on[s] * t;
        }
        newton(ws, trial, false, false);
        for (t, d) in trial.w.iter_mut().zip(&dir.w) {
            *t += d;
        }
        for (t, d) in trial.s.iter_mut().zip(&dir.s) {
            *t += d;
        }
        for (t, d) in trial.z.iter_mut().zip(&dir.z) {
            *t += d;
        }
        let a_new = step_length(ws, trial);
        if a_new <= alpha {
            break;
        }
        std::mem::swap(dir, trial);
        alpha = a_new;
        ws.stats.correctors += 1;
    }
    alpha
}

/// Cold start (module docs). False if the `D = I` normal matrix cannot be factored.
fn cold_start(ws: &mut IpmWorkspace, set: &CondensedIpmSettings, worker: Option<&Worker>) -> bool {
    let l = ws.layout;
    ws.d.copy_from_slice(&ws.on);
    if normal::factor(ws, set.regularization, 4, worker).is_err() {
        return false;
    }
    for s in 0..l.sides {
        ws.q[s] = ws.on[s] * ws.h_side[s];
    }
    let mut rhs = std::mem::take(&mut ws.rhs);
    rows!(ws).apply_t(&ws.q, &mut ws.t_col, &mut rhs);
    for (x, f) in rhs.iter_mut().zip(&ws.f) {
        *x -= f;
    }
    normal::solve(ws, &mut rhs);
    ws.it.w.copy_from_slice(&rhs);
    ws.rhs = rhs;
    exact_gw(ws);
    for s in 0..l.sides {
        let on = ws.on[s];
        ws.it.s[s] = on * (ws.h_side[s] - ws.g_w[s]) + (1.0 - on);
        ws.it.z[s] = on * (ws.g_w[s] - ws.h_side[s]);
    }
    shift_positive(&mut ws.it.s, &ws.on);
    shift_positive(&mut ws.it.z, &ws.on);
    true
}

/// CVXOPT's shift: if `min(x) ≤ 1e-8·max(1, ‖x‖∞)`, add `1 − min(x)` to every finite side.
fn shift_positive(x: &mut [f64], on: &[f64]) {
    let (mut t, mut n) = (f64::NEG_INFINITY, 0f64);
    for (xi, m) in x.iter().zip(on) {
        if *m > 0.0 {
            t = t.max(-xi);
            n = n.max(xi.abs());
        }
    }
    if t >= -1e-8 * n.max(1.0) {
        for (xi, m) in x.iter_mut().zip(on) {
            *xi += m * (1.0 + t);
        }
    }
}

/// Warm start: `w = 0` (a real-time iteration's next QP is in the step from the iterate the
/// previous step has just moved to), `s = max(|h|, floor)` — exactly feasible for `w = 0` on
/// every side that `w = 0` satisfies, with a margin above the floor — and the previous solve's
/// duals, raised so that every product `s·z ≥ floor`: `z = max(z_prev, floor/s)`. Returns
/// false when there is nothing to start from.
///
/// A side that `w = 0` violates (`h < 0`) starts at `s = −h` rather than at the floor. In the
/// nominal real-time loop a quarter of the QPs have such sides: the condensed prediction
/// `c_N` of the last node, the previous plan's small defects propagated open loop through
/// 96 m of unstable dynamics, lies metres beyond a track bound (median 15 m, in scaled
/// units). With `s = floor` those sides and their neighbours started at `(s, z) = (floor, 1)`
/// and the first 3–5 steps were cut to `α` of 0.03–0.7 by the neighbours' `z` (the sides the
/// control step moves away from); with `s = −h` the iterations per solve of the closed-loop
/// lap (`ramp bench --controller nominal`) went from mean 6.5, 99th percentile 12, max 14 to
/// 5.8, 9, 11. Scaled variants (`s = c·|h|`, `c` = 0.25–4, or `floor + |h|`) gave the same;
/// making such a soft row feasible through its elastic slack instead (`Δt = floor − h`) gave
/// mean 7.2, 99th percentile 15: the optimum steers back rather than paying for the slack.
///
/// The lower bounds of the elastic variables (node-row slacks, `Δy`, `Δσ`) whose variable
/// sits at the bound (`h = 0` when the slack is zero) carry a dual of about the slack's
/// weight (100): at `s = floor` their products (≈ 1) were 100 times the others' and set the
/// starting `μ ≈ 0.12` of the nominal QPs. Such a side with `z_prev > 1` starts at
/// `s = max(h, floor/√z_prev)`: same lap, iterations mean 5.8 → 5.5, 99th percentile 9 → 8,
/// max 11; the risk-averse wet lap (`--controller risk-averse --scenario wet`, 2400 QPs)
/// 8.8 → 8.2 (99th percentile 23–24, max 45 → 49, no `NumericalError` instead of 8).
/// Tried: `floor/z_prev` (products exactly `floor`): a nominal QP of 23 iterations; the same
/// rule on every side: risk-averse mean 8.7, 99th percentile 28, max 56; on the control
/// boxes and node rows only: no change on the nominal, risk-averse max 100.
///
/// Measured on real MPC QP sequences (`benches/qp_backends.rs`, N = 32), iterations per
/// solve cold → warm: 10.9 → 4.7 (M = 0), 16.7 → 8.4 (M = 10), 34.5 → 18.5 (M = 100).
/// Alternatives tried: the previous slacks instead of the margins (6.5, 9.4, 25.4 iterations);
/// the margins with `z = max(z_prev, floor)` (4.3, 9.8, 22.6, and 14 instead of 12 at the
/// 99th percentile of the nominal real-time tick); floors `3e-3` and `1e-1` (4.4, 8.6, 19.9 and
/// 6.1, 8.6, 18.3).
fn warm_start(ws: &mut IpmWorkspace, set: &CondensedIpmSettings) -> bool {
    if !ws.prev_valid {
        return false;
    }
    let floor = set.warm_start_floor;
    ws.it.w.fill(0.0);
    let elastic = ws.layout.y_lo;
    // The two rules below are the nominal QP's (M = 0). The risk-averse QPs keep the margins
    // `s = max(h, floor)`: with the rules their closed loop changed, one wet demo run of three
    // spinning in turn 2 (docs/mpc-log.md, "Warm start of the condensed IPM").
    let nominal = ws.layout.m == 0;
    for s in 0..ws.layout.sides {
        let on = ws.on[s];
        let (h, z_prev) = (ws.h_side[s], ws.prev_z[s]);
        let sv = if !nominal {
            h.max(floor)
        } else if s >= elastic && h >= 0.0 && z_prev > 1.0 {
            // an elastic variable at its bound, its dual ≈ its weight: s·z = floor·√z_prev
            h.max(floor / z_prev.sqrt())
        } else {
            // a side violated at `w = 0` starts as far inside as it is violated
            h.abs().max(floor)
        };
        ws.it.s[s] = on * sv + (1.0 - on);
        // every product s·z at least `floor`: centred at μ ≈ floor on the inactive sides
        ws.it.z[s] = on * z_prev.max(floor / sv);
    }
    exact_gw(ws);
    true
}

/// More iterations after the first iterate that meets the condensed tolerances but not the
/// full-space stationarity. On the replayed lap (M = 10) 10 of the 72 such QPs got there, each
/// within two; the rest end at the rounding floor of their condensed terms, where more
/// iterations only cost (docs/mpc-log.md, "The full-space check").
const FULL_SPACE_RETRIES: u32 = 2;

/// Growth of a residual in one step that counts as going backwards ([`went_backwards`]).
const BACKWARDS_GROWTH: f64 = 100.0;

/// Whether the step from the iterate measured `prev` to the one measured `m` went backwards:
/// a residual grew by more than [`BACKWARDS_GROWTH`] to beyond `BACKWARDS_GROWTH · tol_feas`.
/// Clarabel's rule ("going backwards", `check_termination`). Near the end of a solve the
/// weights `z/s` reach `1e13` and a direction's dual-residual block can be wrong by far more
/// than the residual it should remove. The iterations after such a step wander: on the dry
/// lap at M = 10, 5 % of the QPs went on for up to 70 more iterations and then collapsed,
/// to be returned as their last iterate that met the reduced tolerances. With the setting,
/// once one has, the solve ends at the first such step and returns the last one
/// (docs/mpc-log.md, "The IPM going backwards").
fn went_backwards(m: &Measure, prev: &Measure, tol_feas: f64) -> bool {
    let grew = |now: f64, before: f64| {
        now > BACKWARDS_GROWTH * tol_feas && now > BACKWARDS_GROWTH * before
    };
    grew(m.dres, prev.dres) || grew(m.pres, prev.pres)
}

/// Run the method on the condensed QP in `ws`; returns the outcome and the iterations taken.
/// Past `deadline` no further iteration starts. An iterate that meets the tolerances is
/// Solved only if `full_space` (the full-space stationarity, relative, of the current
/// iterate) is within `max(tol_feas, tol_full_space)` as well; otherwise the iteration goes
/// on, for at most [`FULL_SPACE_RETRIES`] iterations, and then ends AlmostSolved (module docs).
pub fn run(
    ws: &mut IpmWorkspace,
    set: &CondensedIpmSettings,
    worker: Option<&Worker>,
    deadline: Option<Instant>,
    full_space: &mut dyn FnMut(&mut IpmWorkspace) -> f64,
) -> (Outcome, u32) {
    ws.stats = Default::default();
    let started = (set.warm_start && warm_start(ws, set)) || cold_start(ws, set, worker);
    if !started {
        return (Outcome::NumericalError, 0);
    }
    let converged = |m: &Measure| m.converged(set.tol_feas, set.tol_gap_abs, set.tol_gap_rel);
    let reduced = |m: &Measure| {
        m.converged(
            set.reduced_tol_feas,
            set.reduced_tol_gap_abs,
            set.reduced_tol_gap_rel,
        )
    };
    let correctors = if ws.layout.m == 0 {
        set.centrality_correctors_nominal
    } else {
        set.centrality_correctors
    };
    let mut aff = std::mem::take(&mut ws.aff);
    let mut dir = std::mem::take(&mut ws.dir);
    let mut iter = 0;
    // whether `ws.g_w` was computed from scratch for the current iterate
    let mut exact = true;
    // whether `ws.best` holds an iterate that met the reduced tolerances
    let mut best = false;
    // the previous iterate's residuals, for the rule against going backwards
    let mut prev: Option<Measure> = None;
    let outcome = loop {
        let mut m = measure(ws);
        if converged(&m) && !exact {
            exact_gw(ws);
            m = measure(ws);
        }
        if !m.finite {
            break Outcome::NumericalError;
        }
        if set.stop_going_backwards
            && best
            && prev.is_some_and(|p| went_backwards(&m, &p, set.tol_feas))
        {
            ws.stats.went_backwards = true;
            break Outcome::NumericalError; // returned below as AlmostSolved, with `ws.best`
        }
        prev = Some(m);
        if converged(&m) {
            let stationarity = full_space(ws);
            if !stationarity.is_finite() {
                break Outcome::NumericalError;
            }
            if stationarity <= set.tol_feas.max(set.tol_full_space) {
                break Outcome::Solved;
            }
            ws.stats.full_space_rejections += 1;
            if ws.stats.full_space_rejections > FULL_SPACE_RETRIES {
                break Outcome::AlmostSolved;
            }
        }
        if reduced(&m) {
            // usable already: keep it in case the last digits go wrong
            ws.best.w.copy_from_slice(&ws.it.w);
            ws.best.s.copy_from_slice(&ws.it.s);
            ws.best.z.copy_from_slice(&ws.it.z);
            best = true;
        }
        if m.pres > set.tol_feas && primal_infeasible(ws, set.tol_infeas) {
            break Outcome::PrimalInfeasible;
        }
        if dual_infeasible(ws, set.tol_infeas) {
            break Outcome::DualInfeasible;
        }
        if iter >= set.max_iter {
            break if reduced(&m) {
                Outcome::AlmostSolved
            } else {
                Outcome::MaxIterations
            };
        }
        if deadline.is_some_and(|d| Instant::now() >= d) {
            break if reduced(&m) {
                Outcome::AlmostSolved
            } else {
                Outcome::MaxTime
            };
        }
        if normal::factor(ws, set.regularization, 4, worker).is_err() {
            break if reduced(&m) {
                Outcome::AlmostSolved
            } else {
                Outcome::NumericalError
            };
        }
        // predictor (its right-hand side came with `measure`)
        let n = ws.layout.sides;
        for (rc, (s, z)) in ws.r_c[..n]
            .iter_mut()
            .zip(ws.it.s[..n].iter().zip(&ws.it.z[..n]))
        {
            *rc = s * z;
        }
        newton(ws, &mut aff, true, true);
        let a_aff = step_length(ws, &aff);
        let sigma = if ws.n_on > 0 && m.mu > 0.0 {
            let mut mu_aff = 0.0;
            let (on, sv, zv) = (&ws.on[..n], &ws.it.s[..n], &ws.it.z[..n]);
            let (ds, dz) = (&aff.s[..n], &aff.z[..n]);
            for s in 0..n {
                mu_aff += on[s] * (sv[s] + a_aff * ds[s]) * (zv[s] + a_aff * dz[s]);
            }
            (mu_aff / ws.n_on as f64 / m.mu).clamp(0.0, 1.0).powi(3)
        } else {
            0.0
        };
        // corrector
        {
            let (on, sv, zv) = (&ws.on[..n], &ws.it.s[..n], &ws.it.z[..n]);
            let (ds, dz, r_c) = (&aff.s[..n], &aff.z[..n], &mut ws.r_c[..n]);
            for s in 0..n {
                r_c[s] = sv[s] * zv[s] + ds[s] * dz[s] - on[s] * sigma * m.mu;
            }
        }
        newton(ws, &mut dir, true, false);
        let mut alpha = step_length(ws, &dir);
        alpha = centrality_correctors(ws, &mut dir, &mut aff, alpha, sigma * m.mu, correctors);
        if ws.stiff {
            ws.stats.stiff_iterations += 1;
            repair(
                ws,
                &mut dir,
                set.refine_steps,
                0.1 * set.tol_feas * m.dscale,
            );
            alpha = step_length(ws, &dir);
        }
        // towards 1 as μ → 0: with a fixed η the gap can only shrink by 1/(1 − η) per step
        let eta = set.step_fraction.max((1.0 - m.mu).min(ETA_MAX));
        let alpha = (eta * alpha).min(1.0);
        kernels::axpy(ws.isa, alpha, &dir.w, &mut ws.it.w);
        kernels::axpy(ws.isa, alpha, &dir.s, &mut ws.it.s);
        kernels::axpy(ws.isa, alpha, &dir.z, &mut ws.it.z);
        // G Δw = −r_p − Δs on the finite sides (masked ones stay 0)
        for (g, (rp, ds)) in ws.g_w[..n]
            .iter_mut()
            .zip(ws.r_p[..n].iter().zip(&dir.s[..n]))
        {
            *g -= alpha * (rp + ds);
        }
        exact = false;
        iter += 1;
        if alpha < 1e-10 {
            let m = measure(ws);
            if !converged(&m) {
                break if reduced(&m) {
                    Outcome::AlmostSolved
                } else if primal_infeasible(ws, set.reduced_tol_feas) {
                    Outcome::PrimalInfeasible
                } else {
                    Outcome::NumericalError
                };
            }
        }
    };
    ws.aff = aff;
    ws.dir = dir;
    let outcome = match outcome {
        Outcome::MaxIterations | Outcome::MaxTime | Outcome::NumericalError if best => {
            std::mem::swap(&mut ws.it, &mut ws.best);
            Outcome::AlmostSolved
        }
        o => o,
    };
    // Out of time is no sign of a bad start: the previous solve's duals stay the warm start.
    if outcome != Outcome::MaxTime {
        ws.prev_valid = matches!(outcome, Outcome::Solved | Outcome::AlmostSolved);
        if ws.prev_valid {
            ws.prev_z.copy_from_slice(&ws.it.z);
        }
    }
    (outcome, iter)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::qp::condensed_ipm::condense::condense_in_place;
    use crate::qp::condensed_ipm::test_util::{lcg, random_qp};

    /// The full-space check decides `Solved`: always passing, the solve is `Solved`; never
    /// passing, it is checked on `FULL_SPACE_RETRIES + 1` iterates and ends `AlmostSolved`;
    /// a non-finite value is never `Solved`.
    #[test]
    fn the_full_space_check_decides_solved() {
        let mut seed = 3;
        let qp = random_qp(6, 2, 1, &mut seed);
        let set = CondensedIpmSettings {
            warm_start: false,
            ..CondensedIpmSettings::default()
        };
        let mut ws = IpmWorkspace::new(&qp.dims);
        let mut run_with = |value: f64| {
            condense_in_place(&mut ws, &qp, None).unwrap();
            let mut calls = 0;
            let mut check = |_: &mut IpmWorkspace| {
                calls += 1;
                value
            };
            let (outcome, iterations) = run(&mut ws, &set, None, None, &mut check);
            (outcome, iterations, calls)
        };
        let (passing, its, calls) = run_with(0.0);
        assert_eq!((passing, calls), (Outcome::Solved, 1));
        let (failing, its_failing, calls) = run_with(1.0);
        assert_eq!(failing, Outcome::AlmostSolved);
        assert_eq!(calls, FULL_SPACE_RETRIES + 1);
        assert!(its_failing >= its && its_failing <= its + FULL_SPACE_RETRIES);
        let (nan, _, calls) = run_with(f64::NAN);
        assert_eq!(calls, 1);
        assert!(
            matches!(nan, Outcome::NumericalError | Outcome::AlmostSolved),
            "{nan:?}"
        );
    }

    /// The structured normal-equation solve equals a dense solve of `H + GᵀDG` built column by
    /// column from the operators.
    #[test]
    fn normal_equations_match_dense_assembly() {
        let mut seed = 7;
        for (n, m, nr) in [(2, 0, 1), (3, 1, 2), (4, 3, 1), (5, 2, 0)] {
            let qp = random_qp(n, m, nr, &mut seed);
            let mut ws = IpmWorkspace::new(&qp.dims);
            condense_in_place(&mut ws, &qp, None).unwrap();
            let l = ws.layout;
            for s in 0..l.sides {
                // weights over many orders of magnitude, as near a solution
                ws.d[s] = ws.on[s] * 10f64.powf(18.0 * (lcg(&mut seed) + 0.5) - 8.0);
            }
            normal::factor(&mut ws, 0.0, 0, None).unwrap();
            let nw = l.nw;
            let mut dense = vec![0.0; nw * nw];
            let mut e = vec![0.0; nw];
            let mut col = vec![0.0; nw];
            let mut gcol = vec![0.0; l.sides];
            let mut t = vec![0.0; l.cols()];
            let mut back = vec![0.0; nw];
            for j in 0..nw {
                e.fill(0.0);
                e[j] = 1.0;
                hessian_times(&ws, &e, &mut col);
                rows!(ws).apply(&e, &mut t, &mut gcol);
                for (g, d) in gcol.iter_mut().zip(&ws.d) {
                    *g *= d;
                }
                rows!(ws).apply_t(&gcol, &mut t, &mut back);
                for i in 0..nw {
                    dense[i + j * nw] = col[i] + back[i];
                }
            }
            let b: Vec<f64> = (0..nw).map(|_| lcg(&mut seed)).collect();
            let mut x = b.clone();
            normal::solve(&mut ws, &mut x);
            let mut worst = 0f64;
            for i in 0..nw {
                let r: f64 = (0..nw).map(|j| dense[i + j * nw] * x[j]).sum::<f64>() - b[i];
                let scale: f64 = (0..nw)
                    .map(|j| (dense[i + j * nw] * x[j]).abs())
                    .fold(1.0, f64::max);
                worst = worst.max(r.abs() / scale);
            }
            println!("n={n} m={m} nr={nr}: relative residual {worst:e}");
            assert!(
                worst < 1e-9,
                "n={n} m={m} nr={nr}: relative residual {worst:e}"
            );
        }
    }
}
