//! Trapezoidal discretization in path progress (paper eq. 4) and its Jacobians.
//!
//! `f(x_{k+1}, x_k, u_k, u_{k+1}, θ) = x_{k+1} − x_k − Δs/2 (x'_k + x'_{k+1})`, with
//! `x'_k = x'(x_k, u_k, θ, κ_ref(s_k))`. Each node's derivative and its Jacobian in `(x, u)`
//! are shared by the two intervals around the node, so the expensive part, forward-mode
//! automatic differentiation of the model (num-dual, 11 directions, on the stack), runs once per
//! node and the interval Jacobians are assembled from node Jacobians. Nothing here allocates.

use nalgebra::{SMatrix, SVector};
use num_dual::DualSVec64;

use crate::params::{TireParams, Vehicle};
use crate::vehicle::{NU, NX, path_derivative};

/// Number of node variables `(x, u)`.
pub const NZ: usize = NX + NU;

/// Dual number carrying derivatives in the 11 node variables `(x, u)`.
type Dz = DualSVec64<NZ>;

/// `x'` at one node and its Jacobian `∂x'/∂(x, u)` (columns: the 8 states, then the 3 controls).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct NodeLinearization {
    /// Path-progress derivative `x'` [state unit per m].
    pub xp: SVector<f64, NX>,
    /// `∂x'/∂(x, u)`, `NX × NZ`.
    pub jac: SMatrix<f64, NX, NZ>,
}

impl NodeLinearization {
    /// `∂x'/∂x`, `NX × NX`.
    #[inline]
    pub fn dx(&self) -> SMatrix<f64, NX, NX> {
        self.jac.fixed_columns::<NX>(0).into_owned()
    }

    /// `∂x'/∂u`, `NX × NU`.
    #[inline]
    pub fn du(&self) -> SMatrix<f64, NX, NU> {
        self.jac.fixed_columns::<NU>(NX).into_owned()
    }
}

/// `x'(x, u)` and its Jacobian at one node, by forward-mode AD.
pub fn linearize_node(
    veh: &Vehicle,
    x: &[f64; NX],
    u: &[f64; NU],
    theta: &TireParams,
    kappa: f64,
) -> NodeLinearization {
    let xd: [Dz; NX] = std::array::from_fn(|i| Dz::from_re(x[i]).derivative(i));
    let ud: [Dz; NU] = std::array::from_fn(|j| Dz::from_re(u[j]).derivative(NX + j));
    let out = path_derivative(veh, &xd, &ud, theta, kappa);
    let mut lin = NodeLinearization {
        xp: SVector::zeros(),
        jac: SMatrix::zeros(),
    };
    for (i, o) in out.iter().enumerate() {
        lin.xp[i] = o.re;
        if let Some(g) = o.eps.0.as_ref() {
            lin.jac.set_row(i, &g.transpose());
        }
    }
    lin
}

/// The trapezoidal residual of one interval and its Jacobians in `(x_k, u_k, x_{k+1}, u_{k+1})`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct IntervalLinearization {
    /// `f(x_{k+1}, x_k, u_k, u_{k+1}, θ)` [state unit].
    pub f: SVector<f64, NX>,
    /// `∂f/∂x_k = −I − Δs/2 ∂x'_k/∂x`, `NX × NX`.
    pub dx_k: SMatrix<f64, NX, NX>,
    /// `∂f/∂u_k = −Δs/2 ∂x'_k/∂u`, `NX × NU`.
    pub du_k: SMatrix<f64, NX, NU>,
    /// `∂f/∂x_{k+1} = I − Δs/2 ∂x'_{k+1}/∂x`, `NX × NX`.
    pub dx_k1: SMatrix<f64, NX, NX>,
    /// `∂f/∂u_{k+1} = −Δs/2 ∂x'_{k+1}/∂u`, `NX × NU`.
    pub du_k1: SMatrix<f64, NX, NU>,
}

/// Residual from the node derivatives: `x_{k+1} − x_k − Δs/2 (x'_k + x'_{k+1})`.
pub fn residual_from_nodes(
    ds: f64,
    x_k: &[f64; NX],
    x_k1: &[f64; NX],
    xp_k: &SVector<f64, NX>,
    xp_k1: &SVector<f64, NX>,
) -> SVector<f64, NX> {
    SVector::from_fn(|i, _| x_k1[i] - x_k[i] - 0.5 * ds * (xp_k[i] + xp_k1[i]))
}

/// Assemble the interval linearization from the two node linearizations, with interval
/// length `ds` \[m\].
pub fn interval_from_nodes(
    ds: f64,
    x_k: &[f64; NX],
    x_k1: &[f64; NX],
    node_k: &NodeLinearization,
    node_k1: &NodeLinearization,
) -> IntervalLinearization {
    let h = 0.5 * ds;
    let eye = SMatrix::<f64, NX, NX>::identity();
    IntervalLinearization {
        f: residual_from_nodes(ds, x_k, x_k1, &node_k.xp, &node_k1.xp),
        dx_k: -eye - node_k.dx() * h,
        du_k: -node_k.du() * h,
        dx_k1: eye - node_k1.dx() * h,
        du_k1: -node_k1.du() * h,
    }
}

/// The trapezoidal residual `f(x_{k+1}, x_k, u_k, u_{k+1}, θ)` (paper eq. 4), with the path
/// curvature at both ends of the interval.
pub fn residual(
    veh: &Vehicle,
    ds: f64,
    x_k: &[f64; NX],
    u_k: &[f64; NU],
    x_k1: &[f64; NX],
    u_k1: &[f64; NU],
    theta: &TireParams,
    kappa_k: f64,
    kappa_k1: f64,
) -> SVector<f64, NX> {
    let xp_k = SVector::from(path_derivative(veh, x_k, u_k, theta, kappa_k));
    let xp_k1 = SVector::from(path_derivative(veh, x_k1, u_k1, theta, kappa_k1));
    residual_from_nodes(ds, x_k, x_k1, &xp_k, &xp_k1)
}

/// Residual and Jacobians of one interval (two node linearizations; prefer sharing nodes
/// through [`interval_from_nodes`] when linearizing a whole trajectory).
pub fn linearize_interval(
    veh: &Vehicle,
    ds: f64,
    x_k: &[f64; NX],
    u_k: &[f64; NU],
    x_k1: &[f64; NX],
    u_k1: &[f64; NU],
    theta: &TireParams,
    kappa_k: f64,
    kappa_k1: f64,
) -> IntervalLinearization {
    let node_k = linearize_node(veh, x_k, u_k, theta, kappa_k);
    let node_k1 = linearize_node(veh, x_k1, u_k1, theta, kappa_k1);
    interval_from_nodes(ds, x_k, x_k1, &node_k, &node_k1)
}
