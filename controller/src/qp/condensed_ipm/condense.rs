//! Condensing: eliminate the states of every chain, leaving a dense QP in `w` (workspace docs).
//!
//! Each chain is the implicit recursion `A Δx_k + C Δx_{k+1} + B Δū_k + D Δū_{k+1}
//! + Bn Δx̄_k + Dn Δx̄_{k+1} = rhs` with `C` invertible, so with `P = −C⁻¹A`, `Bu = −C⁻¹B`,
//! `Du = −C⁻¹D`, `Q = −C⁻¹Bn`, `R = −C⁻¹Dn`:
//!
//! ```text
//! nominal:   x̄_{k+1} = P̄ x̄_k + B̄u ū_k + D̄u ū_{k+1} + C̄⁻¹ rhs      (Ā = a + bn, C̄ = c + dn)
//! particle:  x_{k+1} = P x_k + Q x̄_k + R x̄_{k+1} + Bu ū_k + Du ū_{k+1} + C⁻¹ rhs
//!                    = P x_k + (Q + R P̄) x̄_k + (Bu + R B̄u) ū_k + (Du + R D̄u) ū_{k+1} + …
//! ```
//!
//! and `Δx_k = S_k Δū + c_k` with `S_k` (`NX × 3N`) nonzero only in the columns of
//! `ū_1..ū_k`. The `S_kᵀ` are stored as `ld × NX` blocks (column `j` = state `j`'s row of
//! `S_k`), so the recursion is `S_{k+1}ᵀ = S_kᵀ Pᵀ + S̄_kᵀ (Q + R P̄)ᵀ + …`, two tiled products
//! of `3k × NX` by `NX × NX`; the state Hessian `Σ_k S_kᵀ diag(hx_k) S_k` of a chain is one
//! staircase Gram update over its `NX·N` columns; the CVaR rows' gradients are the `e` columns.
//! Per chain that is about `3·NX²·N²` flops per product of the recursion (one for the nominal
//! chain, two for a particle) and `NX·3N³` for the Gram: 1.0–1.2 Mflop at N = 32.
//!
//! # Chains too unstable to condense
//! A particle that slides can have a linearization so unstable that its `S_k` grow like
//! `‖P‖^k`: `1e15` after 32 intervals has been seen at M = 100. Its `Sᵀ diag(hx) S` then puts
//! `1e13`–`1e21` on the Hessian's diagonal, whose smallest curvature is `1e-3`: the sum has
//! lost that curvature to rounding, no regularization the factorization can afford brings it
//! back, and an IPM run on it either fails after many iterations or ends `AlmostSolved` with
//! steps of `1e18`. Condensing therefore stops at the first `S_k` with an entry beyond
//! [`super::CondensedIpmSettings::sensitivity_cap`]: the QP is a `NumericalError` at once, and
//! the real-time iteration keeps its last plan and restarts the particles, as after any
//! failed QP. Below the cap nothing changes, to the bit.

use model::{NU, NX};

use aligned_vec::AVec;

use super::kernels::{self, gemm_nt, gram_lower};
use super::workspace::IpmWorkspace;
use crate::block8;
use crate::dense::{self, mul};
use crate::qp::{MatXU, MatXX, MpcQp, VecX};
use crate::worker::Worker;

/// The QP cannot be condensed: a `C` block was singular, or a particle's sensitivities
/// passed the cap (module docs, "Chains too unstable to condense").
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Uncondensable;

/// Condense `qp` into `ws.h`, `ws.f`, `ws.at` and the sides' right-hand sides and mask.
/// With `worker`, the chains' Gram updates split their output columns with it
/// ([`kernels::gram_lower`]; the same bits).
pub fn condense_in_place(
    ws: &mut IpmWorkspace,
    qp: &MpcQp,
    worker: Option<&Worker>,
) -> Result<(), Uncondensable> {
    let l = ws.layout;
    ws.h.fill(0.0);
    ws.f.fill(0.0);
    ws.f0 = 0.0;
    nominal_chain(ws, qp, worker)?;
    for i in 1..=l.m {
        particle_chain(ws, qp, i, worker)?;
    }
    controls_and_risk(ws, qp);
    controls_and_risk_vectors(ws, qp);
    // full storage: `H w` by columns, and the normal matrix copies it whole anyway
    kernels::symmetrize(&mut ws.h, l.ld, l.nz);
    sides(ws, qp);
    Ok(())
}

/// Condense `qp` again after only its vectors changed (the dynamics' right-hand sides, the
/// gradients, the bounds and the rows' right-hand sides) since `ws` condensed a QP with the
/// same matrices: the affine parts `c_k`, `ws.f`, `ws.f0` and the sides from the chains'
/// matrices kept in `ws`, the same bits as [`condense_in_place`] at ≈ 1/20 of its flops
/// (no `C⁻¹`, no `S_kᵀ` recursion, no Gram update). With other matrices the result is
/// wrong: the caller keeps track ([`super::CondensedIpm`]).
pub fn recondense_vectors(ws: &mut IpmWorkspace, qp: &MpcQp) {
    let l = ws.layout;
    ws.f.fill(0.0);
    ws.f0 = 0.0;
    ws.c_nom[0] = VecX::zeros();
    for k in 0..l.n {
        nominal_vectors(ws, qp, k);
    }
    for i in 1..=l.m {
        ws.c_part[0] = VecX::zeros();
        for k in 0..l.n {
            particle_vectors(ws, qp, i, k);
        }
    }
    controls_and_risk_vectors(ws, qp);
    sides(ws, qp);
}

fn inverse(c: &MatXX) -> Result<MatXX, Uncondensable> {
    finite(dense::inverse(c))
}

/// [`inverse`] by [`block8`] (AVX2 or AVX-512 registers where the CPU has them).
fn block_inverse(isa: kernels::Isa, c: &MatXX) -> Result<MatXX, Uncondensable> {
    finite(block8::inverse(isa, c))
}

fn finite(inv: Option<MatXX>) -> Result<MatXX, Uncondensable> {
    let inv = inv.ok_or(Uncondensable)?;
    if inv.iter().all(|v| v.is_finite()) {
        Ok(inv)
    } else {
        Err(Uncondensable)
    }
}

/// Add `Mᵀ` (`NX × NU`) into rows `row..row + NU` of the `ld × NX` block `blk`.
fn add_rows(blk: &mut [f64], ld: usize, row: usize, m: &MatXU, assign: bool) {
    for j in 0..NX {
        for a in 0..NU {
            let e = &mut blk[j * ld + row + a];
            *e = if assign { m[(j, a)] } else { *e + m[(j, a)] };
        }
    }
}

/// `S_{k+1}ᵀ` (block `k`) from block `k − 1` of the same buffer: `S_kᵀ Pᵀ`, overwriting.
fn propagate(ws_isa: kernels::Isa, s: &mut [f64], ld: usize, k: usize, p: &MatXX) {
    let blk = ld * NX;
    let (prev, cur) = s.split_at_mut(k * blk);
    gemm_nt(
        ws_isa,
        &mut cur[..blk],
        ld,
        NU * k,
        NX,
        &prev[(k - 1) * blk..],
        ld,
        p.as_slice(),
        NX,
        NX,
        1.0,
        false,
    );
}

/// Node `k` of a chain whose `S_kᵀ` is `blk` and affine part `c`: the state weights, the
/// gradient `S_kᵀ (hx ∘ c + gx)` into `f` and the constant `½ cᵀ hx c + gxᵀ c` into `f0`.
fn node_cost(
    isa: kernels::Isa,
    f: &mut [f64],
    f0: &mut f64,
    chain_w: &mut [f64],
    blk: &[f64],
    ld: usize,
    k: usize,
    hx: &VecX,
    gx: &VecX,
    c: &VecX,
) {
    let len = NU * k;
    chain_w[NX * (k - 1)..NX * k].copy_from_slice(hx.as_slice());
    *f0 += c.dot(&(0.5 * hx.component_mul(c) + gx));
    let g = hx.component_mul(c) + gx;
    for j in 0..NX {
        if g[j] != 0.0 {
            kernels::axpy(isa, g[j], &blk[j * ld..j * ld + len], &mut f[..len]);
        }
    }
}

fn nominal_chain(
    ws: &mut IpmWorkspace,
    qp: &MpcQp,
    worker: Option<&Worker>,
) -> Result<(), Uncondensable> {
    let l = ws.layout;
    let (d, ld, blk) = (&l.dims, l.ld, l.ld * NX);
    ws.c_nom[0] = VecX::zeros();
    for k in 0..l.n {
        let b = &qp.dynamics[d.interval(0, k)];
        let c_inv = inverse(&(b.c + b.dn))?;
        let p = -mul(&c_inv, &(b.a + b.bn));
        let bu = -mul(&c_inv, &b.b);
        let du = -mul(&c_inv, &b.d);
        ws.c_inv[d.interval(0, k)] = c_inv;
        ws.p_nom[k] = p;
        ws.bu_nom[k] = bu;
        ws.du_nom[k] = du;
        if k > 0 {
            propagate(ws.isa, &mut ws.s_nom, ld, k, &p);
            add_rows(&mut ws.s_nom[k * blk..], ld, NU * (k - 1), &bu, false);
        }
        add_rows(&mut ws.s_nom[k * blk..], ld, NU * k, &du, true);

        // node k + 1's rows through S̄
        let kk = k + 1;
        let s_blk = &ws.s_nom[k * blk..(k + 1) * blk];
        for j in 0..l.nr {
            let row = &qp.node_rows[d.node_row(kk, j)];
            let col = &mut ws.at[l.col_node(kk, j) * ld..][..ld];
            col.fill(0.0);
            for s in 0..NX {
                if row.cx[s] != 0.0 {
                    kernels::axpy(
                        ws.isa,
                        row.cx[s],
                        &s_blk[s * ld..s * ld + NU * kk],
                        &mut col[..NU * kk],
                    );
                }
            }
            for a in 0..NU {
                col[NU * k + a] += row.cu[a];
            }
        }
        nominal_vectors(ws, qp, k);
    }
    if l.m == 0 {
        let mut h = std::mem::replace(&mut ws.h, AVec::new(0));
        nominal_hessian_backward(ws, qp, &mut h);
        ws.h = h;
    } else {
        gram_lower(
            worker,
            ws.isa,
            &mut ws.h,
            ld,
            l.nu,
            &ws.s_nom,
            ld,
            &ws.chain_w,
            l.chain_shape(),
        );
    }
    Ok(())
}

/// The vectors of the nominal chain's interval `k`, from its condensed matrices: the affine
/// part `c̄_{k+1}`, node `k + 1`'s cost and its rows' right-hand sides.
fn nominal_vectors(ws: &mut IpmWorkspace, qp: &MpcQp, k: usize) {
    let l = ws.layout;
    let (d, ld, blk) = (&l.dims, l.ld, l.ld * NX);
    let b = &qp.dynamics[d.interval(0, k)];
    ws.c_nom[k + 1] = mul(&ws.p_nom[k], &ws.c_nom[k]) + mul(&ws.c_inv[d.interval(0, k)], &b.rhs);
    let kk = k + 1;
    let node = d.node(0, kk);
    node_cost(
        ws.isa,
        &mut ws.f,
        &mut ws.f0,
        &mut ws.chain_w,
        &ws.s_nom[k * blk..(k + 1) * blk],
        ld,
        kk,
        &qp.hx[node],
        &qp.gx[node],
        &ws.c_nom[kk],
    );
    for j in 0..l.nr {
        let row = &qp.node_rows[d.node_row(kk, j)];
        let offset = row.cx.dot(&ws.c_nom[kk]);
        let r = d.node_row(kk, j);
        ws.node_soft[r] = if row.soft_weight > 0.0 { -1.0 } else { 0.0 };
        ws.f[l.slack(r)] = row.soft_weight;
        set_side(
            &mut ws.h_side,
            &mut ws.on,
            l.slack_lo + r,
            -row.slack_lo,
            true,
        );
        set_side(
            &mut ws.h_side,
            &mut ws.on,
            l.node_hi + r,
            row.hi - offset,
            row.hi.is_finite(),
        );
        set_side(
            &mut ws.h_side,
            &mut ws.on,
            l.node_lo + r,
            offset - row.lo,
            row.lo.is_finite(),
        );
    }
}

/// Add the nominal chain's state Hessian `Σ_k S_kᵀ W_k S_k` (`W_k = diag(hx_k)`) to the lower
/// triangle of `h` by a backward recursion instead of the staircase Gram over the `NX·N`
/// columns of `S̄ᵀ` (`≈ NX·3N³/6` multiply–adds, 0.41 M at N = 32; this is ≈ 0.08 M).
///
/// With `u_j` entering `x_j` through `D̄u_{j−1}` and `x_{j+1}` through
/// `G_j = P̄_j D̄u_{j−1} + B̄u_j`, and the cost-to-go `L_N = W_N`,
/// `L_j = W_j + P̄_jᵀ L_{j+1} P̄_j`:
///
/// ```text
/// M_j  = W_j D̄u_{j−1} + P̄_jᵀ L_{j+1} G_j            (Σ_{k≥j} Φ(k,j)ᵀ W_k S_{k,j})
/// H_jj = D̄u_{j−1}ᵀ W_j D̄u_{j−1} + G_jᵀ L_{j+1} G_j
/// H_ji = M_jᵀ S_{j,i}   (i < j; S_{j,i} the rows of u_i in S̄_jᵀ)
/// ```
///
/// (no `L_{N+1}` and `G_N` terms at `j = N`). Used when `M = 0`; the particles' chains
/// couple to the nominal's `S̄` and keep the Gram (as does the nominal chain beside them, so
/// that the risk-averse QPs are condensed exactly as before).
fn nominal_hessian_backward(ws: &IpmWorkspace, qp: &MpcQp, h: &mut [f64]) {
    let l = ws.layout;
    let (d, ld, blk, n) = (&l.dims, l.ld, l.ld * NX, l.n);
    let mut l_next = MatXX::zeros();
    for j in (1..=n).rev() {
        let w = &qp.hx[d.node(0, j)];
        let du = &ws.du_nom[j - 1];
        let mut m = MatXU::from_fn(|s, a| w[s] * du[(s, a)]);
        let mut hjj = mul(&du.transpose(), &m);
        if j < n {
            let p = &ws.p_nom[j];
            let pt = p.transpose();
            let g: MatXU = mul(p, du) + ws.bu_nom[j];
            let lg: MatXU = mul(&l_next, &g);
            m += mul(&pt, &lg);
            hjj += mul(&g.transpose(), &lg);
            l_next = MatXX::from_diagonal(w) + mul(&mul(&pt, &l_next), p);
        } else {
            l_next = MatXX::from_diagonal(w);
        }
        let r0 = NU * (j - 1);
        for b in 0..NU {
            for a in b..NU {
                h[(r0 + b) * ld + r0 + a] += hjj[(a, b)];
            }
        }
        let s_blk = &ws.s_nom[(j - 1) * blk..j * blk];
        for c in 0..r0 {
            let col = &mut h[c * ld + r0..c * ld + r0 + NU];
            for (a, hv) in col.iter_mut().enumerate() {
                let mut v = 0.0;
                for st in 0..NX {
                    v += m[(st, a)] * s_blk[st * ld + c];
                }
                *hv += v;
            }
        }
    }
}

fn particle_chain(
    ws: &mut IpmWorkspace,
    qp: &MpcQp,
    i: usize,
    worker: Option<&Worker>,
) -> Result<(), Uncondensable> {
    let l = ws.layout;
    let (d, ld, blk) = (&l.dims, l.ld, l.ld * NX);
    let cv = qp.cvar.as_ref().expect("particles have CVaR data");
    let e = cv.e_index;
    let isa = ws.isa;
    let chain = (i - 1) * blk * l.n..i * blk * l.n;
    ws.c_part[0] = VecX::zeros();
    for k in 0..l.n {
        let b = &qp.dynamics[d.interval(i, k)];
        let c_inv = block_inverse(isa, &b.c)?;
        ws.c_inv[d.interval(i, k)] = c_inv;
        // with fused multiply–adds where the CPU has them, else nalgebra's `*` bit for bit
        let mul = |a: &MatXX, b: &MatXX| block8::mul(isa, a, b);
        let mul_u = |a: &MatXX, b: &MatXU| block8::mul(isa, a, b);
        let p = -mul(&c_inv, &b.a);
        let q = -mul(&c_inv, &b.bn);
        let r = -mul(&c_inv, &b.dn);
        // x̄_{k+1} folded in: the nominal enters through x̄_k and ū only
        let q_full: MatXX = q + mul(&r, &ws.p_nom[k]);
        let bu: MatXU = -mul_u(&c_inv, &b.b) + mul_u(&r, &ws.bu_nom[k]);
        let du: MatXU = -mul_u(&c_inv, &b.d) + mul_u(&r, &ws.du_nom[k]);
        let pk = d.interval(i, k) - l.n;
        (ws.p_part[pk], ws.q_part[pk], ws.r_part[pk]) = (p, q, r);
        let s = &mut ws.s_part[chain.clone()];
        if k > 0 {
            propagate(isa, s, ld, k, &p);
            if q_full.iter().any(|v| *v != 0.0) {
                gemm_nt(
                    isa,
                    &mut s[k * blk..(k + 1) * blk],
                    ld,
                    NU * k,
                    NX,
                    &ws.s_nom[(k - 1) * blk..],
                    ld,
                    q_full.as_slice(),
                    NX,
                    NX,
                    1.0,
                    true,
                );
            }
            add_rows(&mut s[k * blk..], ld, NU * (k - 1), &bu, false);
        }
        add_rows(&mut s[k * blk..], ld, NU * k, &du, true);
        // only the rows of `ū_1..ū_{k+1}`: the rest of the block is the staircase's zeros
        let cap = ws.sensitivity_cap;
        let rows = NU * (k + 1);
        if (0..NX).any(|j| {
            s[k * blk + j * ld..][..rows]
                .iter()
                .any(|v| v.is_nan() || v.abs() > cap)
        }) {
            return Err(Uncondensable);
        }
        // CVaR rows (i, k + 1): gradient = column e of S_{k+1}ᵀ
        ws.at[l.col_cvar(i, k + 1) * ld..][..ld]
            .copy_from_slice(&s[k * blk + e * ld..k * blk + (e + 1) * ld]);
        particle_vectors(ws, qp, i, k);
    }
    gram_lower(
        worker,
        isa,
        &mut ws.h,
        ld,
        l.nu,
        &ws.s_part[chain],
        ld,
        &ws.chain_w,
        l.chain_shape(),
    );
    Ok(())
}

/// The vectors of particle `i`'s interval `k`, from its condensed matrices: the affine part
/// `c_{k+1}` (after the nominal's), node `k + 1`'s cost and its CVaR rows' right-hand sides.
fn particle_vectors(ws: &mut IpmWorkspace, qp: &MpcQp, i: usize, k: usize) {
    let l = ws.layout;
    let (d, ld, blk) = (&l.dims, l.ld, l.ld * NX);
    let cv = qp.cvar.as_ref().expect("particles have CVaR data");
    let isa = ws.isa;
    let mul_v = |a: &MatXX, b: &VecX| block8::mul(isa, a, b);
    let b = &qp.dynamics[d.interval(i, k)];
    let pk = d.interval(i, k) - l.n;
    ws.c_part[k + 1] = mul_v(&ws.p_part[pk], &ws.c_part[k])
        + mul_v(&ws.q_part[pk], &ws.c_nom[k])
        + mul_v(&ws.r_part[pk], &ws.c_nom[k + 1])
        + mul_v(&ws.c_inv[d.interval(i, k)], &b.rhs);
    let kk = k + 1;
    let node = d.node(i, kk);
    let at = (i - 1) * blk * l.n + k * blk;
    node_cost(
        isa,
        &mut ws.f,
        &mut ws.f0,
        &mut ws.chain_w,
        &ws.s_part[at..at + blk],
        ld,
        kk,
        &qp.hx[node],
        &qp.gx[node],
        &ws.c_part[kk],
    );
    let off = ws.c_part[kk][cv.e_index];
    let c = d.cvar(i, kk);
    set_side(
        &mut ws.h_side,
        &mut ws.on,
        l.cv_plus + c,
        cv.b_plus[c] - off,
        true,
    );
    set_side(
        &mut ws.h_side,
        &mut ws.on,
        l.cv_minus + c,
        cv.b_minus[c] + off,
        true,
    );
}

/// The controls' and risk variables' Hessian terms.
fn controls_and_risk(ws: &mut IpmWorkspace, qp: &MpcQp) {
    let l = ws.layout;
    let ld = l.ld;
    for k in 1..=l.n {
        for j in 0..NU {
            let c = NU * (k - 1) + j;
            ws.h[c * ld + c] += qp.hu[k][j];
            if k < l.n {
                ws.h[c * ld + c + NU] += qp.hu_next[k][j];
            }
        }
    }
    if qp.cvar.is_some() {
        let xi = l.xi();
        ws.h[xi * ld + xi] = qp.h_xi;
    }
}

/// The controls' and risk variables' gradients, and the scalars of the rows and of the
/// diagonal Hessian blocks.
fn controls_and_risk_vectors(ws: &mut IpmWorkspace, qp: &MpcQp) {
    let l = ws.layout;
    for k in 1..=l.n {
        for j in 0..NU {
            ws.f[NU * (k - 1) + j] += qp.gu[k][j];
        }
    }
    ws.h_slack = qp.h_node_slack;
    ws.m_alpha = 0.0;
    ws.sum_sigma = 0.0;
    ws.h_y = 0.0;
    ws.h_sigma = 0.0;
    if let Some(cv) = &qp.cvar {
        ws.m_alpha = cv.m_alpha;
        ws.sum_sigma = if cv.slack_weight > 0.0 { -1.0 } else { 0.0 };
        ws.h_y = qp.h_y;
        ws.h_sigma = cv.h_sigma;
        ws.f[l.xi()] = qp.g_xi;
        for i in 1..=l.m {
            ws.f[l.y(i)] = qp.g_y[i - 1];
        }
        ws.f[l.sigma()] = cv.slack_weight;
    }
}

fn set_side(h: &mut [f64], on: &mut [f64], s: usize, value: f64, finite: bool) {
    h[s] = if finite { value } else { 0.0 };
    on[s] = if finite { 1.0 } else { 0.0 };
}

/// The control boxes, sum row and `y` bounds (node and CVaR sides are set with their rows).
fn sides(ws: &mut IpmWorkspace, qp: &MpcQp) {
    let l = ws.layout;
    for k in 1..=l.n {
        for j in 0..NU {
            let c = NU * (k - 1) + j;
            let (lo, hi) = (qp.u_lo[k - 1][j], qp.u_hi[k - 1][j]);
            set_side(&mut ws.h_side, &mut ws.on, l.box_hi + c, hi, hi.is_finite());
            set_side(
                &mut ws.h_side,
                &mut ws.on,
                l.box_lo + c,
                -lo,
                lo.is_finite(),
            );
        }
    }
    if let Some(cv) = &qp.cvar {
        set_side(&mut ws.h_side, &mut ws.on, l.sum, cv.b_sum, true);
        for i in 1..=l.m {
            set_side(
                &mut ws.h_side,
                &mut ws.on,
                l.y_lo + i - 1,
                -cv.y_lo[i - 1],
                true,
            );
        }
        set_side(&mut ws.h_side, &mut ws.on, l.sigma_lo, -cv.sigma_lo, true);
    }
    ws.n_on = ws.on.iter().filter(|v| **v > 0.0).count();
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::qp::{DynBlock, InitialNode, QpDims, QpSolution, VecU};

    fn lcg(seed: &mut u64) -> f64 {
        *seed = seed
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((*seed >> 11) as f64 / (1u64 << 53) as f64) - 0.5
    }

    /// The backward recursion for the nominal state Hessian equals the staircase Gram.
    #[test]
    fn backward_nominal_hessian_matches_the_gram() {
        let mut s = 11;
        for n in [1, 2, 5, 9] {
            let dims = QpDims {
                horizon: n,
                particles: 0,
                node_rows: 1,
                initial: InitialNode::Fixed,
            };
            let mut qp = MpcQp::new(dims).unwrap();
            for b in qp.dynamics.iter_mut() {
                let r = |s: &mut u64| MatXX::from_fn(|_, _| 0.3 * lcg(s));
                *b = DynBlock {
                    a: -MatXX::identity() + r(&mut s),
                    c: MatXX::identity() + r(&mut s),
                    b: MatXU::from_fn(|_, _| lcg(&mut s)),
                    d: MatXU::from_fn(|_, _| lcg(&mut s)),
                    bn: MatXX::zeros(),
                    dn: MatXX::zeros(),
                    rhs: VecX::from_fn(|_, _| lcg(&mut s)),
                };
            }
            for hx in qp.hx.iter_mut() {
                *hx = VecX::from_fn(|_, _| lcg(&mut s) + 0.5);
            }
            let mut ws = IpmWorkspace::new(&dims);
            condense_in_place(&mut ws, &qp, None).unwrap();
            let l = ws.layout;
            let mut gram = vec![0.0; l.ld * l.ld];
            let shape = l.chain_shape();
            gram_lower(
                None,
                ws.isa,
                &mut gram,
                l.ld,
                l.nu,
                &ws.s_nom,
                l.ld,
                &ws.chain_w,
                shape,
            );
            let mut back = vec![0.0; l.ld * l.ld];
            nominal_hessian_backward(&ws, &qp, &mut back);
            for c in 0..l.nu {
                for r in c..l.nu {
                    let (g, b) = (gram[c * l.ld + r], back[c * l.ld + r]);
                    assert!(
                        (g - b).abs() <= 1e-12 * g.abs().max(1.0),
                        "n={n} ({r}, {c}): {g} vs {b}"
                    );
                }
            }
        }
    }

    /// `S w + c` of the last chain condensed equals the forward simulation of its dynamics.
    #[test]
    fn condensed_states_match_forward_simulation() {
        let mut s = 5;
        for (n, m) in [(2, 0), (2, 1), (5, 1), (6, 2)] {
            let dims = QpDims {
                horizon: n,
                particles: m,
                node_rows: 1,
                initial: InitialNode::Fixed,
            };
            let mut qp = MpcQp::new(dims).unwrap();
            for (idx, b) in qp.dynamics.iter_mut().enumerate() {
                let r = |s: &mut u64| MatXX::from_fn(|_, _| 0.3 * lcg(s));
                *b = DynBlock {
                    a: -MatXX::identity() + r(&mut s),
                    c: MatXX::identity() + r(&mut s),
                    b: MatXU::from_fn(|_, _| lcg(&mut s)),
                    d: MatXU::from_fn(|_, _| lcg(&mut s)),
                    bn: if idx >= n { r(&mut s) } else { MatXX::zeros() },
                    dn: if idx >= n { r(&mut s) } else { MatXX::zeros() },
                    rhs: VecX::from_fn(|_, _| lcg(&mut s)),
                };
            }
            let mut ws = IpmWorkspace::new(&dims);
            condense_in_place(&mut ws, &qp, None).unwrap();
            let l = ws.layout;
            let w: Vec<f64> = (0..l.nw).map(|_| lcg(&mut s)).collect();
            let mut sol = QpSolution::new(&dims);
            for k in 1..=n {
                sol.du[k] = VecU::from_column_slice(&w[3 * (k - 1)..3 * k]);
            }
            for i in 0..=m {
                for k in 0..n {
                    let b = &qp.dynamics[dims.interval(i, k)];
                    let x = sol.dx[dims.node(i, k)];
                    let mut r = b.rhs - b.b * sol.du[k] - b.d * sol.du[k + 1];
                    r -= b.a * x
                        + b.bn * sol.dx[dims.node(0, k)]
                        + b.dn * sol.dx[dims.node(0, k + 1)];
                    let c = if i == 0 { b.c + b.dn } else { b.c };
                    sol.dx[dims.node(i, k + 1)] = c.try_inverse().unwrap() * r;
                }
            }
            let (chain, buf, cs) = if m == 0 {
                (0, &ws.s_nom[..], &ws.c_nom)
            } else {
                (m, &ws.s_part[(m - 1) * l.ld * NX * n..], &ws.c_part)
            };
            for k in 1..=n {
                let blk = &buf[(k - 1) * l.ld * NX..];
                for j in 0..NX {
                    let v: f64 =
                        (0..3 * k).map(|c| blk[j * l.ld + c] * w[c]).sum::<f64>() + cs[k][j];
                    let e = sol.dx[dims.node(chain, k)][j];
                    assert!((v - e).abs() < 1e-10, "n={n} m={m} k={k} j={j}: {v} vs {e}");
                }
            }
        }
    }
}
