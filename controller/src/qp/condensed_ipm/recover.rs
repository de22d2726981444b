//! The full-space solution from the condensed one: the state steps by forward substitution
//! through the dynamics, the inequality multipliers from the sides' duals, and the dynamics
//! multipliers by a backward adjoint recursion per chain.
//!
//! # Adjoint
//! Stationarity in `Δx^i_k` (`k ≥ 1`) reads
//! `hx ∘ x_k + gx_k + A_kᵀ λ_k + C_{k−1}ᵀ λ_{k−1} + (row terms) = 0` (no `λ_N`), so
//! `λ_{k−1} = −C_{k−1}⁻ᵀ (hx ∘ x_k + gx_k + A_kᵀ λ_k + …)` from `k = N` down (the nominal chain's
//! `A`, `C` include its `Bn`, `Dn`). The particles go first: their row terms are the CVaR
//! multipliers on `e`. The nominal chain then collects the node rows' `cx μ` and every
//! particle's coupling `Bn_kᵀ λ^p_k + Dn_{k−1}ᵀ λ^p_{k−1}`.

use super::workspace::IpmWorkspace;
use crate::qp::{MpcQp, QpSolution, VecU, VecX, kkt};
use model::NU;

/// Write the steps, multipliers and objective of the IPM iterate in `ws` into `sol` (all but
/// `iterations`). Returns the full-space stationarity, relative as [`kkt::relative_residuals`]
/// has it: the state rows hold by construction of `λ` (to rounding), so only the other rows
/// are evaluated, against the magnitude of every term including the state rows' (of a
/// nominal row, the particles' coupling terms count as their sum).
pub fn recover(ws: &mut IpmWorkspace, qp: &MpcQp, sol: &mut QpSolution) -> f64 {
    let l = ws.layout;
    let (d, n, m) = (&l.dims, l.n, l.m);

    multipliers(ws, sol);
    // states, nominal first: x_{k+1} = C⁻¹ (rhs − A x_k − B u_k − D u_{k+1} − Bn x̄_k − Dn x̄_{k+1})
    forward(ws, qp, sol, 0);
    // Each particle's adjoint right after its states, while its blocks are in cache (they are
    // most of the QP's memory); its coupling to the nominal chain is collected per node.
    ws.couple.fill(VecX::zeros());
    let e = qp.cvar.as_ref().map_or(0, |c| c.e_index);
    // the largest term of the state rows' gradients
    let mut mag = 0f64;
    let amax = |v: &VecX| v.amax();
    for i in 1..=m {
        forward(ws, qp, sol, i);
        for k in (1..=n).rev() {
            let node = d.node(i, k);
            let hx = qp.hx[node].component_mul(&sol.dx[node]);
            let mut g = hx + qp.gx[node];
            mag = mag.max(amax(&hx)).max(amax(&qp.gx[node]));
            if k < n {
                let iv = d.interval(i, k);
                let t = qp.dynamics[iv].a.tr_mul(&sol.lambda_dyn[iv]);
                mag = mag.max(amax(&t));
                g += t;
            }
            let c = d.cvar(i, k);
            g[e] += sol.mu_cvar_plus[c] - sol.mu_cvar_minus[c];
            // `Cᵀλ = −g`
            mag = mag.max(amax(&g));
            let iv = d.interval(i, k - 1);
            let lam = -ws.c_inv[iv].tr_mul(&g);
            sol.lambda_dyn[iv] = lam;
            // interval k − 1 couples x̄_{k−1} (through Bn) and x̄_k (through Dn)
            let b = &qp.dynamics[iv];
            ws.couple[k - 1] += b.bn.tr_mul(&lam);
            ws.couple[k] += b.dn.tr_mul(&lam);
        }
    }
    for k in (1..=n).rev() {
        let node = d.node(0, k);
        let hx = qp.hx[node].component_mul(&sol.dx[node]);
        let mut g = hx + qp.gx[node] + ws.couple[k];
        mag = mag
            .max(amax(&hx))
            .max(amax(&qp.gx[node]))
            .max(amax(&ws.couple[k]));
        if k < n {
            let (b, lam) = (
                &qp.dynamics[d.interval(0, k)],
                &sol.lambda_dyn[d.interval(0, k)],
            );
            let t = (b.a + b.bn).tr_mul(lam);
            mag = mag.max(amax(&t));
            g += t;
        }
        for j in 0..l.nr {
            let r = d.node_row(k, j);
            let t = qp.node_rows[r].cx * sol.mu_node[r];
            mag = mag.max(amax(&t));
            g += t;
        }
        mag = mag.max(amax(&g));
        let iv = d.interval(0, k - 1);
        sol.lambda_dyn[iv] = -ws.c_inv[iv].tr_mul(&g);
    }
    sol.objective = kkt::objective(qp, sol);
    kkt::relative_free_stationarity(qp, sol, mag)
}

/// The states of chain `i` by forward substitution (the nominal chain's must be there for a
/// particle).
// The references are not needless (clippy's `op_ref`): by value, each product copied its
// block first, by a `memmove` call (3.1 % of the replay's profile against 1.7 %).
#[allow(clippy::op_ref)]
fn forward(ws: &IpmWorkspace, qp: &MpcQp, sol: &mut QpSolution, i: usize) {
    let d = &ws.layout.dims;
    sol.dx[d.node(i, 0)] = VecX::zeros();
    for k in 0..d.horizon {
        let b = &qp.dynamics[d.interval(i, k)];
        let x = &sol.dx[d.node(i, k)];
        let mut r = b.rhs - &b.b * &sol.du[k] - &b.d * &sol.du[k + 1];
        if i == 0 {
            r -= (b.a + b.bn) * x;
        } else {
            r -= &b.a * x + &b.bn * &sol.dx[d.node(0, k)] + &b.dn * &sol.dx[d.node(0, k + 1)];
        }
        sol.dx[d.node(i, k + 1)] = &ws.c_inv[d.interval(i, k)] * r;
    }
}

/// Controls, risk variables, slacks and every inequality multiplier from the iterate.
fn multipliers(ws: &IpmWorkspace, sol: &mut QpSolution) {
    let l = ws.layout;
    let (d, n, m) = (&l.dims, l.n, l.m);
    let (w, z) = (&ws.it.w, &ws.it.z);
    sol.du[0] = VecU::zeros();
    for k in 1..=n {
        sol.du[k] = VecU::from_column_slice(&w[NU * (k - 1)..NU * k]);
    }
    for k in 1..=n {
        for j in 0..NU {
            let c = NU * (k - 1) + j;
            sol.mu_u[k - 1][j] = z[l.box_hi + c] - z[l.box_lo + c];
        }
        for j in 0..l.nr {
            let r = d.node_row(k, j);
            sol.mu_node[r] = z[l.node_hi + r] - z[l.node_lo + r];
            sol.d_node_slack[r] = w[l.slack(r)];
            sol.mu_node_slack[r] = z[l.slack_lo + r];
        }
    }
    sol.lambda_link_x = VecX::zeros();
    sol.lambda_link_u = VecU::zeros();
    if m > 0 {
        sol.d_xi = w[l.xi()];
        for i in 1..=m {
            sol.d_y[i - 1] = w[l.y(i)];
            sol.mu_y[i - 1] = z[l.y_lo + i - 1];
        }
        let mn = m * n;
        sol.mu_cvar_plus
            .copy_from_slice(&z[l.cv_plus..l.cv_plus + mn]);
        sol.mu_cvar_minus
            .copy_from_slice(&z[l.cv_minus..l.cv_minus + mn]);
        sol.mu_sum = z[l.sum];
        sol.d_sigma = w[l.sigma()];
        sol.mu_sigma = z[l.sigma_lo];
    } else {
        sol.d_xi = 0.0;
        sol.mu_sum = 0.0;
        sol.d_sigma = 0.0;
        sol.mu_sigma = 0.0;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::qp::QpBackend;
    use crate::qp::condensed_ipm::test_util::random_qp;
    use crate::qp::condensed_ipm::{CondensedIpm, CondensedIpmSettings};

    /// The full-space stationarity `recover` returns is the KKT module's, up to the terms it
    /// leaves out: the state rows' residuals (rounding) and the particles' coupling terms
    /// counted as their sum.
    #[test]
    fn returned_stationarity_is_the_kkt_modules() {
        let mut seed = 11;
        for (n, m, nr) in [(3, 0, 1), (6, 1, 2), (12, 3, 1), (20, 2, 0)] {
            let qp = random_qp(n, m, nr, &mut seed);
            let mut ipm = CondensedIpm::setup(&qp.dims, &CondensedIpmSettings::default()).unwrap();
            let mut sol = QpSolution::new(&qp.dims);
            assert!(ipm.solve(&qp, &mut sol).is_usable(), "n={n} m={m}");
            // a few iterates along the way as well, with large residuals
            for iterations in [1, 3, 100] {
                let set = CondensedIpmSettings {
                    max_iter: iterations,
                    warm_start: false,
                    ..CondensedIpmSettings::default()
                };
                let mut ipm = CondensedIpm::setup(&qp.dims, &set).unwrap();
                ipm.solve(&qp, &mut sol);
                let ours = recover(&mut ipm.ws, &qp, &mut sol);
                let theirs = kkt::relative_residuals(&qp, &sol).stationarity;
                println!("n={n} m={m} its {iterations}: {ours:e} vs {theirs:e}");
                assert!(
                    theirs <= ours * (1.0 + 1e-9) + 1e-14 && ours <= 2.0 * theirs + 1e-14,
                    "n={n} m={m} its {iterations}: {ours:e} vs {theirs:e}"
                );
            }
        }
    }
}
