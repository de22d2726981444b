//! The normal equations `(H + Gᵀ D G) Δw = r` of one interior-point iteration (`D` diagonal,
//! one weight per side), with the `Δy` block eliminated.
//!
//! # Structure
//! Ordered `[z = (Δū, Δξ) | y = (Δy, Δσ) | t]` (`t` the node-row slacks), the matrix without
//! the CVaR sum row is `K₀ = [[K_zz, V, U], [Vᵀ, D_y, 0], [Uᵀ, 0, D_t]]` with
//!
//! ```text
//! K_zz = H + diag(box d) + Σ_node (d⁺ + d⁻) n nᵀ + Σ_cvar (d⁺ + d⁻) g̃ g̃ᵀ      g̃ = (±g, −1)
//! D_i  = h_y + Σ_k (d⁺ + d⁻)_ik + d_ylo,i,   D_σ = h_σ + d_σlo
//! v_i  = (−Σ_k (d⁺ − d⁻)_ik g_ik,  Σ_k (d⁺ + d⁻)_ik)                          (column i of V)
//! ```
//!
//! A `±` CVaR pair shares its gradient `g`, so it costs one rank-1 term. The diagonal blocks
//! are eliminated in closed form: `K̃ = K_zz − Σ_i v_i v_iᵀ / D_i − (slack terms)`, which is
//! what a Cholesky factorization ordered `y, t` first would compute. The `v_i` are written as
//! the last columns of `At`, so one staircase Gram update (weights `d⁺ + d⁻` and `−1/D_i`)
//! builds all of `K̃` except its diagonal parts.
//!
//! Each node row's slack `t` (coefficient `a = −1` in both sides of a soft row, `0` in a hard
//! one) couples only to its own row: `K_tt = h_t + a²(d⁺ + d⁻) + d_tlo`, `K_ut = a(d⁺ − d⁻) n`,
//! so eliminating it changes that row's weight to `d⁺ + d⁻ − a²(d⁺ − d⁻)²/K_tt`, evaluated as
//! `(c(d⁺ + d⁻) + 4 d⁺d⁻)/(c + d⁺ + d⁻)`, `c = h_t + d_tlo`, free of cancellation.
//!
//! The sum row `a = (0, Mα, 1, …, 1, a_σ)` enters last, by Sherman–Morrison on
//! `K = K₀ + d_sum a aᵀ`: `x = x₀ − q (d_sum aᵀx₀) / (1 + d_sum aᵀq)` with `K₀ x₀ = b`,
//! `K₀ q = a`. Folding it into the `y` block instead would put `d_sum` (`1e13` once the row is
//! active) into every `v_i` and leave terms of size `d_sum²` to cancel.
//!
//! Cost per iteration: `≈ (nr + M)·3N³/2` multiply–adds for the Gram, `nz³/6` for the
//! Cholesky factor.

use super::kernels::{
    self, MR, cholesky_in_place, cholesky_solve, gram_lower, invert_diagonal_blocks,
};
use super::workspace::IpmWorkspace;
use crate::worker::Worker;

/// The factorization failed even with the largest regularization.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct NotPositiveDefinite;

/// Assemble `K̃` for the side weights `ws.d` (zero on masked sides) and factor it in place in
/// `ws.k`, adding `reg` to the diagonal; if that fails, retry with `reg` multiplied by 100
/// up to `retries` times. Returns the regularization that worked.
pub fn factor(
    ws: &mut IpmWorkspace,
    reg: f64,
    retries: u32,
    worker: Option<&Worker>,
) -> Result<f64, NotPositiveDefinite> {
    let mut reg = reg;
    for _ in 0..=retries {
        assemble(ws, reg, worker);
        let l = ws.layout;
        if cholesky_in_place(ws.isa, &mut ws.k, l.ld, l.nz).is_ok() {
            invert_diagonal_blocks(&ws.k, l.ld, l.nz, &mut ws.inv_diag);
            if l.m > 0 {
                // q = K₀⁻¹ a for the sum row
                let mut q = std::mem::take(&mut ws.q_sum);
                q.fill(0.0);
                q[l.xi()] = ws.m_alpha;
                for i in 1..=l.m {
                    q[l.y(i)] = 1.0;
                }
                q[l.sigma()] = ws.sum_sigma;
                solve_base(ws, &mut q);
                ws.gamma = sum_row(ws, &q);
                ws.q_sum = q;
            }
            return Ok(reg);
        }
        reg = if reg > 0.0 { reg * 100.0 } else { 1e-12 };
    }
    Err(NotPositiveDefinite)
}

/// `aᵀx` for the sum row's coefficients `a`.
fn sum_row(ws: &IpmWorkspace, x: &[f64]) -> f64 {
    let l = &ws.layout;
    let mut s = ws.m_alpha * x[l.xi()] + ws.sum_sigma * x[l.sigma()];
    for i in 1..=l.m {
        s += x[l.y(i)];
    }
    s
}

fn assemble(ws: &mut IpmWorkspace, reg: f64, worker: Option<&Worker>) {
    let l = ws.layout;
    let (d, ld) = (&l.dims, l.ld);
    // The kernels read and write the lower triangle and the upper parts of the diagonal
    // `MR`-row tiles (scratch): column `c` from the row of its tile on. Copying only that
    // is half the bytes of the whole `ld × ld` matrix.
    for c in 0..ld {
        let col = c * ld + c / MR * MR..(c + 1) * ld;
        ws.k[col.clone()].copy_from_slice(&ws.h[col]);
    }
    for c in 0..l.nu {
        ws.k[c * ld + c] += ws.d[l.box_hi + c] + ws.d[l.box_lo + c];
    }
    for k in 1..=l.n {
        for j in 0..l.nr {
            let r = d.node_row(k, j);
            let (hi, lo) = (ws.d[l.node_hi + r], ws.d[l.node_lo + r]);
            let c = ws.h_slack + ws.d[l.slack_lo + r] + reg;
            let a = ws.node_soft[r];
            ws.k_tt[r] = c + a * a * (hi + lo);
            ws.k_ut[r] = a * (hi - lo);
            // (hi + lo) − K_ut²/K_tt, without the cancellation when both sides are large
            ws.col_w[l.col_node(k, j)] = if a == 0.0 {
                hi + lo
            } else {
                (c * (hi + lo) + 4.0 * hi * lo) / (c + hi + lo)
            };
        }
    }
    if l.m > 0 {
        let xi = l.xi();
        for i in 1..=l.m {
            let cv = l.col_v(i);
            let (before, v_and_after) = ws.at.split_at_mut(cv * ld);
            let v = &mut v_and_after[..ld];
            v.fill(0.0);
            let mut both_sum = 0.0;
            for k in 1..=l.n {
                let c = d.cvar(i, k);
                let (p, m) = (ws.d[l.cv_plus + c], ws.d[l.cv_minus + c]);
                let col = l.col_cvar(i, k);
                ws.col_w[col] = p + m;
                both_sum += p + m;
                if p != m {
                    let len = 3 * k;
                    kernels::axpy(
                        ws.isa,
                        m - p,
                        &before[col * ld..col * ld + len],
                        &mut v[..len],
                    );
                }
            }
            v[xi] = both_sum;
            let di = ws.h_y + both_sum + ws.d[l.y_lo + i - 1] + reg;
            ws.d_y[i - 1] = di;
            ws.col_w[cv] = -1.0 / di;
            // K_zz's Δξ row: Σ_k −(d⁺ − d⁻) g and Σ_k (d⁺ + d⁻), i.e. v_i
            for (c, vc) in v[..l.nu].iter().enumerate() {
                ws.k[c * ld + xi] += vc;
            }
            ws.k[xi * ld + xi] += both_sum;
        }
        ws.d_y[l.m] = ws.h_sigma + ws.d[l.sigma_lo] + reg;
    }
    gram_lower(
        worker,
        ws.isa,
        &mut ws.k,
        ld,
        l.nz,
        &ws.at,
        ld,
        &ws.col_w,
        l.rows_shape(true),
    );
    if reg > 0.0 {
        for c in 0..l.nz {
            ws.k[c * ld + c] += reg;
        }
    }
}

/// Solve the factored normal equations: `x` holds the right-hand side (`[nw]`) on entry and
/// the solution on exit.
pub fn solve(ws: &mut IpmWorkspace, x: &mut [f64]) {
    solve_base(ws, x);
    let l = ws.layout;
    if l.m > 0 {
        let d_sum = ws.d[l.sum];
        let c = d_sum * sum_row(ws, x) / (1.0 + d_sum * ws.gamma);
        kernels::axpy(ws.isa, -c, &ws.q_sum, x);
    }
}

/// Solve `K₀ x = b` in place (everything but the sum row).
fn solve_base(ws: &IpmWorkspace, x: &mut [f64]) {
    let l = ws.layout;
    let (d, ld) = (&l.dims, l.ld);
    let (xz, rest) = x.split_at_mut(l.nz);
    let (xy, xt) = rest.split_at_mut(l.ny);
    // slacks: r_z −= Σ_r (K_ut/K_tt) r_t n_r
    for k in 1..=l.n {
        for j in 0..l.nr {
            let r = d.node_row(k, j);
            let c = ws.k_ut[r] / ws.k_tt[r] * xt[r];
            if c != 0.0 {
                let col = &ws.at[l.col_node(k, j) * ld..][..3 * k];
                kernels::axpy(ws.isa, -c, col, &mut xz[..3 * k]);
            }
        }
    }
    // y: r_z −= Σ_i v_i r_y,i / D_i
    for i in 1..=l.m {
        let v = &ws.at[l.col_v(i) * ld..][..l.nz];
        kernels::axpy(ws.isa, -xy[i - 1] / ws.d_y[i - 1], v, xz);
    }
    cholesky_solve(ws.isa, &ws.k, ld, l.nz, &ws.inv_diag, xz);
    // Δy = (r_y − Vᵀ Δz) / D;  Δσ = r_σ / D_σ
    for i in 1..=l.m {
        let v = &ws.at[l.col_v(i) * ld..][..l.nz];
        xy[i - 1] = (xy[i - 1] - kernels::dot(ws.isa, v, xz)) / ws.d_y[i - 1];
    }
    if l.m > 0 {
        xy[l.m] /= ws.d_y[l.m];
    }
    // Δt = (r_t − K_ut n·Δz) / K_tt
    for k in 1..=l.n {
        for j in 0..l.nr {
            let r = d.node_row(k, j);
            let col = &ws.at[l.col_node(k, j) * ld..][..3 * k];
            xt[r] = (xt[r] - ws.k_ut[r] * kernels::dot(ws.isa, col, &xz[..3 * k])) / ws.k_tt[r];
        }
    }
}
