//! Random structured QPs for the backend tests and examples: feasible by construction.
//!
//! A random point `p` (respecting node 0) is drawn first; the dynamics right-hand sides, the
//! periodic links and every bound are then set so that `p` satisfies them, with random margins
//! (so many bounds end up active at the optimum once the gradients pull) or infinite sides.

#![allow(dead_code)]

use controller::qp::{
    CvarData, DynBlock, InitialNode, MatXU, MatXX, MpcQp, NodeRow, QpDims, QpSolution, VecU, VecX,
};
use model::{NU, vehicle::ix};
use rand::{RngExt, SeedableRng, rngs::StdRng};

/// Knobs of [`random_qp`].
#[derive(Clone, Copy, Debug)]
pub struct Shape {
    /// Scale of the gradients (pull towards the bounds).
    pub gradient: f64,
    /// Largest distance from `p` to a finite bound.
    pub margin: f64,
    /// Probability that a bound side is infinite.
    pub p_infinite: f64,
    /// Size of the off-identity part of `C` (and of `A + I`).
    pub coupling: f64,
}

impl Default for Shape {
    fn default() -> Self {
        Self {
            gradient: 3.0,
            margin: 1.0,
            p_infinite: 0.2,
            coupling: 0.15,
        }
    }
}

pub fn rng(seed: u64) -> StdRng {
    StdRng::seed_from_u64(seed)
}

fn vec_x(rng: &mut StdRng, lo: f64, hi: f64) -> VecX {
    VecX::from_fn(|_, _| rng.random_range(lo..hi))
}

fn vec_u(rng: &mut StdRng, lo: f64, hi: f64) -> VecU {
    VecU::from_fn(|_, _| rng.random_range(lo..hi))
}

/// A bound pair around `v`: finite sides at a random margin, or infinite.
fn bounds(rng: &mut StdRng, v: f64, s: &Shape) -> (f64, f64) {
    let mut side = |sign: f64| {
        if rng.random_bool(s.p_infinite) {
            sign * f64::INFINITY
        } else {
            v + sign * rng.random_range(0.01..s.margin)
        }
    };
    let lo = side(-1.0);
    let hi = side(1.0);
    (lo, hi)
}

/// A random feasible [`MpcQp`] and the point `p` it was built around.
pub fn random_qp(rng: &mut StdRng, dims: QpDims, s: &Shape) -> (MpcQp, QpSolution) {
    let mut qp = MpcQp::new(dims).expect("dims");
    let (n, m) = (dims.horizon, dims.particles);
    let fixed = dims.initial == InitialNode::Fixed;

    // the feasible point
    let mut p = QpSolution::new(&dims);
    for i in 0..dims.chains() {
        for k in 0..=n {
            if !(fixed && k == 0) {
                p.dx[dims.node(i, k)] = vec_x(rng, -1.0, 1.0);
            }
        }
    }
    for k in 0..=n {
        if !(fixed && k == 0) {
            p.du[k] = vec_u(rng, -1.0, 1.0);
        }
    }
    p.d_xi = rng.random_range(-0.5..0.5);
    p.d_y
        .iter_mut()
        .for_each(|y| *y = rng.random_range(0.0..0.5));

    // dynamics: C ≈ I, A ≈ −I, so each chain is solvable forward
    for i in 0..dims.chains() {
        for k in 0..n {
            let c = s.coupling;
            let mut blk = DynBlock::zeros();
            blk.a = -MatXX::identity() + MatXX::from_fn(|_, _| rng.random_range(-c..c));
            blk.c = MatXX::identity() + MatXX::from_fn(|_, _| rng.random_range(-c..c));
            blk.b = MatXU::from_fn(|_, _| rng.random_range(-0.5..0.5));
            blk.d = MatXU::from_fn(|_, _| rng.random_range(-0.5..0.5));
            if i > 0 {
                blk.bn = MatXX::from_fn(|_, _| rng.random_range(-0.2..0.2));
                blk.dn = MatXX::from_fn(|_, _| rng.random_range(-0.2..0.2));
            }
            blk.rhs = blk.a * p.dx[dims.node(i, k)]
                + blk.c * p.dx[dims.node(i, k + 1)]
                + blk.b * p.du[k]
                + blk.d * p.du[k + 1]
                + blk.bn * p.dx[dims.node(0, k)]
                + blk.dn * p.dx[dims.node(0, k + 1)];
            qp.dynamics[dims.interval(i, k)] = blk;
        }
    }
    if !fixed {
        let (x0, xn) = (p.dx[dims.node(0, 0)], p.dx[dims.node(0, n)]);
        qp.link_x = xn - x0;
        qp.link_x[ix::T] = x0[ix::T];
        qp.link_u = p.du[n] - p.du[0];
    }

    // cost
    for idx in 0..qp.hx.len() {
        qp.hx[idx] = vec_x(rng, 0.1, 2.0);
        qp.gx[idx] = vec_x(rng, -s.gradient, s.gradient);
    }
    for k in 0..=n {
        qp.hu[k] = vec_u(rng, 0.5, 2.0);
        qp.gu[k] = vec_u(rng, -s.gradient, s.gradient);
        if k < n {
            qp.hu_next[k] = vec_u(rng, -0.2, 0.2);
        }
    }

    // bounds and node rows
    for k in 1..=n {
        for j in 0..NU {
            let (lo, hi) = bounds(rng, p.du[k][j], s);
            qp.u_lo[k - 1][j] = lo;
            qp.u_hi[k - 1][j] = hi;
        }
        for j in 0..dims.node_rows {
            let cx = vec_x(rng, -1.0, 1.0);
            let cu = vec_u(rng, -1.0, 1.0);
            let v = cx.dot(&p.dx[dims.node(0, k)]) + cu.dot(&p.du[k]);
            let (lo, hi) = bounds(rng, v, s);
            // Every third row is soft (chosen without drawing from `rng`).
            let soft = (k + j) % 3 == 0;
            qp.node_rows[dims.node_row(k, j)] = NodeRow {
                cx,
                cu,
                lo,
                hi,
                soft_weight: if soft { 10.0 } else { 0.0 },
                // The window at the smallest slack, [lo + slack_lo, hi − slack_lo], stays
                // non-empty, as the contract requires (and the OCP's bounds have).
                slack_lo: -(0.5 * s.margin).min(0.25 * (hi - lo)),
            };
        }
    }

    qp.h_node_slack = 0.5;

    // CVaR
    if m > 0 {
        qp.h_xi = rng.random_range(0.1..1.0);
        qp.g_xi = rng.random_range(-s.gradient..s.gradient);
        qp.h_y = rng.random_range(0.1..1.0);
        qp.g_y
            .iter_mut()
            .for_each(|g| *g = rng.random_range(-s.gradient..s.gradient));
        let alpha = rng.random_range(0.1..0.5);
        let mut cv = CvarData {
            m_alpha: m as f64 * alpha,
            e_index: ix::E,
            b_plus: vec![0.0; m * n],
            b_minus: vec![0.0; m * n],
            b_sum: 0.0,
            y_lo: vec![0.0; m],
            // Even horizons have an elastic sum row (chosen without drawing from `rng`, so
            // the other data of a seed stay as they were).
            slack_weight: if n % 2 == 0 { 10.0 } else { 0.0 },
            sigma_lo: -0.5 * s.margin,
            h_sigma: 0.5,
        };
        let mut sum = cv.m_alpha * p.d_xi;
        for i in 1..=m {
            let y = p.d_y[i - 1];
            sum += y;
            cv.y_lo[i - 1] = y - rng.random_range(0.01..s.margin);
            for k in 1..=n {
                let e = p.dx[dims.node(i, k)][ix::E];
                let c = dims.cvar(i, k);
                cv.b_plus[c] = e - p.d_xi - y + rng.random_range(0.01..s.margin);
                cv.b_minus[c] = -e - p.d_xi - y + rng.random_range(0.01..s.margin);
            }
        }
        cv.b_sum = sum + rng.random_range(0.01..s.margin);
        qp.cvar = Some(cv);
    }
    (qp, p)
}

/// Largest componentwise difference between two solutions (steps and multipliers).
pub fn max_diff(a: &QpSolution, b: &QpSolution) -> f64 {
    let mut d = 0f64;
    let mut v = |x: &[f64], y: &[f64]| {
        for (p, q) in x.iter().zip(y) {
            d = d.max((p - q).abs());
        }
    };
    for (x, y) in a.dx.iter().zip(&b.dx) {
        v(x.as_slice(), y.as_slice());
    }
    for (x, y) in a.du.iter().zip(&b.du) {
        v(x.as_slice(), y.as_slice());
    }
    for (x, y) in a.lambda_dyn.iter().zip(&b.lambda_dyn) {
        v(x.as_slice(), y.as_slice());
    }
    for (x, y) in a.mu_u.iter().zip(&b.mu_u) {
        v(x.as_slice(), y.as_slice());
    }
    v(&a.mu_node, &b.mu_node);
    v(&a.mu_cvar_plus, &b.mu_cvar_plus);
    v(&a.mu_cvar_minus, &b.mu_cvar_minus);
    v(&a.mu_y, &b.mu_y);
    v(&a.d_y, &b.d_y);
    v(&[a.d_xi, a.mu_sum], &[b.d_xi, b.mu_sum]);
    v(a.lambda_link_x.as_slice(), b.lambda_link_x.as_slice());
    v(a.lambda_link_u.as_slice(), b.lambda_link_u.as_slice());
    d
}

/// Number of inequality multipliers that are clearly nonzero (active rows).
pub fn active_count(sol: &QpSolution) -> usize {
    let big = |v: &f64| v.abs() > 1e-4;
    sol.mu_u
        .iter()
        .map(|m| m.iter().filter(|v| big(v)).count())
        .sum::<usize>()
        + sol.mu_node.iter().filter(|v| big(v)).count()
        + sol.mu_cvar_plus.iter().filter(|v| big(v)).count()
        + sol.mu_cvar_minus.iter().filter(|v| big(v)).count()
        + sol.mu_y.iter().filter(|v| big(v)).count()
        + usize::from(big(&sol.mu_sum))
}

/// Copies of `qp` each spoiled in one way that makes it invalid data for every backend: a
/// non-finite number where only finite ones make sense, a bound that no value can meet, a
/// CVaR index off the lateral offset, an array of the wrong length. Needs `M ≥ 1`, three
/// nodes and two node rows in all.
pub fn spoiled(qp: &MpcQp) -> Vec<(&'static str, MpcQp)> {
    type Spoil = fn(&mut MpcQp);
    let spoils: [(&str, Spoil); 10] = [
        ("NaN in A", |q| q.dynamics[1].a[(2, 3)] = f64::NAN),
        ("NaN in a bound", |q| q.u_lo[0][0] = f64::NAN),
        ("inf in the Hessian", |q| q.hx[2][0] = f64::INFINITY),
        ("inf in b_plus", |q| {
            q.cvar.as_mut().unwrap().b_plus[0] = f64::INFINITY
        }),
        ("NaN in b_plus", |q| {
            q.cvar.as_mut().unwrap().b_plus[0] = f64::NAN
        }),
        ("NaN in a node row", |q| q.node_rows[0].cu[1] = f64::NAN),
        ("lower bound +inf", |q| q.u_lo[1][2] = f64::INFINITY),
        ("upper bound -inf", |q| {
            q.node_rows[1].hi = f64::NEG_INFINITY
        }),
        ("e_index moved", |q| q.cvar.as_mut().unwrap().e_index = 0),
        ("short array", |q| _ = q.gx.pop()),
    ];
    spoils
        .into_iter()
        .map(|(what, spoil)| {
            let mut q = qp.clone();
            spoil(&mut q);
            (what, q)
        })
        .collect()
}
