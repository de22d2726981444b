//! The condensed inequality rows `G w ≤ h` as an operator: `G w` and `Gᵀ q` per side
//! (workspace docs for the side layout), through the staircase row matrix `At`.
//!
//! Each costs one pass over `At`: `≈ (nr + M)·N·3N/2` multiply–adds.

use super::kernels::{Isa, staircase_axpy, staircase_dots};
use super::workspace::Layout;

/// The rows of one condensed QP.
#[derive(Clone, Copy)]
pub struct Rows<'a> {
    pub l: &'a Layout,
    /// Row gradients (`ld × cols`).
    pub at: &'a [f64],
    /// Side mask.
    pub on: &'a [f64],
    /// `Mα` and the `Δσ` coefficient of the sum row.
    pub m_alpha: f64,
    pub sum_sigma: f64,
    /// Slack coefficients of the node rows.
    pub node_soft: &'a [f64],
    pub isa: Isa,
}

impl Rows<'_> {
    /// `out = G w` (zero on masked sides); `t` is `[cols]` scratch.
    pub fn apply(&self, w: &[f64], t: &mut [f64], out: &mut [f64]) {
        let l = self.l;
        let d = &l.dims;
        staircase_dots(self.isa, self.at, l.ld, l.rows_shape(false), l.nz, w, t);
        for c in 0..l.nu {
            out[l.box_hi + c] = w[c];
            out[l.box_lo + c] = -w[c];
        }
        for k in 1..=l.n {
            for j in 0..l.nr {
                let (r, v) = (d.node_row(k, j), t[l.col_node(k, j)]);
                let s = w[l.slack(r)];
                out[l.node_hi + r] = v + self.node_soft[r] * s;
                out[l.node_lo + r] = -v + self.node_soft[r] * s;
                out[l.slack_lo + r] = -s;
            }
        }
        if l.m > 0 {
            let xi = w[l.xi()];
            let mut sum = self.m_alpha * xi;
            for i in 1..=l.m {
                let y = w[l.y(i)];
                sum += y;
                for k in 1..=l.n {
                    let (c, v) = (d.cvar(i, k), t[l.col_cvar(i, k)]);
                    out[l.cv_plus + c] = v - xi - y;
                    out[l.cv_minus + c] = -v - xi - y;
                }
                out[l.y_lo + i - 1] = -y;
            }
            let sigma = w[l.sigma()];
            out[l.sum] = sum + self.sum_sigma * sigma;
            out[l.sigma_lo] = -sigma;
        }
        for (o, m) in out.iter_mut().zip(self.on) {
            *o *= m;
        }
    }

    /// `out = Gᵀ q` (`[nw]`), for `q` zero on masked sides; `coef` is `[cols]` scratch.
    pub fn apply_t(&self, q: &[f64], coef: &mut [f64], out: &mut [f64]) {
        self.scatter(q, coef, out);
        let l = self.l;
        let shape = l.rows_shape(false);
        staircase_axpy(
            self.isa,
            self.at,
            l.ld,
            shape,
            l.nz,
            coef,
            &[],
            &mut out[..l.nz],
            &mut [],
        );
    }

    /// `out1 = Gᵀ q1`, `out2 = Gᵀ q2` in one pass over the rows; `coef` is `[2·cols]` scratch.
    pub fn apply_t2(
        &self,
        q1: &[f64],
        q2: &[f64],
        coef: &mut [f64],
        out1: &mut [f64],
        out2: &mut [f64],
    ) {
        let l = self.l;
        let (c1, c2) = coef.split_at_mut(l.cols());
        self.scatter(q1, c1, out1);
        self.scatter(q2, c2, out2);
        let shape = l.rows_shape(false);
        let (o1, o2) = (&mut out1[..l.nz], &mut out2[..l.nz]);
        staircase_axpy(self.isa, self.at, l.ld, shape, l.nz, c1, c2, o1, o2);
    }

    /// `Gᵀ q` but for the dense rows' `Δū` part: that part's coefficients go to `coef`.
    fn scatter(&self, q: &[f64], coef: &mut [f64], out: &mut [f64]) {
        let l = self.l;
        let d = &l.dims;
        out.fill(0.0);
        for c in 0..l.nu {
            out[c] = q[l.box_hi + c] - q[l.box_lo + c];
        }
        for k in 1..=l.n {
            for j in 0..l.nr {
                let r = d.node_row(k, j);
                let (hi, lo) = (q[l.node_hi + r], q[l.node_lo + r]);
                coef[l.col_node(k, j)] = hi - lo;
                out[l.slack(r)] = self.node_soft[r] * (hi + lo) - q[l.slack_lo + r];
            }
        }
        if l.m > 0 {
            let q_sum = q[l.sum];
            let mut xi = self.m_alpha * q_sum;
            for i in 1..=l.m {
                let mut y = q_sum - q[l.y_lo + i - 1];
                for k in 1..=l.n {
                    let c = d.cvar(i, k);
                    let (p, m) = (q[l.cv_plus + c], q[l.cv_minus + c]);
                    coef[l.col_cvar(i, k)] = p - m;
                    xi -= p + m;
                    y -= p + m;
                }
                out[l.y(i)] = y;
            }
            out[l.xi()] = xi;
            out[l.sigma()] = self.sum_sigma * q_sum - q[l.sigma_lo];
        }
    }
}
