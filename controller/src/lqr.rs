//! The particles' feedback gains `K^i`: a periodic, time-varying LQR along the reference lap
//! (paper §IV, eq. 7–8; DESIGN.md §4; docs/lqr.md).
//!
//! The RA-OCP drives particle `i` with `u^i_k = ū_k − K^i_k (x^i_k − x̄_k)`, where `K^i_k`
//! solves an LQR problem around `(x_ref, u_ref)` under `θ^i`. Here:
//!
//! 1. **Discrete model.** The trapezoidal residual
//!    `f = x_{k+1} − x_k − Δs/2 (x'_k + x'_{k+1})` linearized at the reference nodes
//!    `(s_k, s_{k+1} = s_k + Δs)` under `θ` gives, for deviations from the reference,
//!    the implicit relation `E δx_{k+1} + A δx_k + B δu_k + D δu_{k+1} = 0` with
//!    `E = ∂f/∂x_{k+1}`, `A = ∂f/∂x_k`, `B = ∂f/∂u_k`, `D = ∂f/∂u_{k+1}`
//!    ([`model::trapezoid::interval_from_nodes`]).
//! 2. **Zero-order hold.** For the LQR the control is held over the interval,
//!    `δu_{k+1} = δu_k`, which makes the model explicit:
//!    `δx_{k+1} = Φ_k δx_k + Γ_k δu_k`, `Φ_k = −E⁻¹A`, `Γ_k = −E⁻¹(B + D)`.
//! 3. **Seven states.** The time `t` (the 8th state) is not read by `x'`, so `A` and `E` have
//!    the `t` column `∓e_t`, the `t` row of `Φ` only *reads* the others and the block of the
//!    other 7 states is exactly `Φ₇ = −E₇⁻¹A₇`, `Γ₇ = −E₇⁻¹(B₇ + D₇)` (the 7 × 7 / 7 × 3
//!    leading blocks). The LQR runs on these 7 states; `t`'s closed-loop eigenvalue is 1
//!    whatever the gain, so it is left out, and `K`'s `t` column is zero.
//! 4. **Periodic Riccati.** The reference is a closed lap, so the discrete Riccati recursion
//!    runs backwards around the lap, lap after lap, until the cost-to-go matrices stop
//!    changing; the gains of the last lap are the periodic LQR gains at every node
//!    ([`LqrMethod::Periodic`], the default). The alternative [`LqrMethod::Frozen`] takes at
//!    each node the infinite-horizon LQR of that node's model alone.
//!
//! Gains are computed once per `θ^i` at start-up on the reference grid resampled to about the
//! MPC's `Δs` ([`GainSchedule`]); each tick [`install`] interpolates them at the horizon's
//! nodes into the [`Ocp`], without allocating.

use model::trapezoid::{self, IntervalLinearization, NodeLinearization};
use model::{NU, NX, TireParams, Vehicle};
use nalgebra::{SMatrix, SVector};
use serde::{Deserialize, Serialize};

use crate::ocp::{Gain, Ocp};
use crate::reference::Reference;

/// Number of states the LQR regulates: `(r, v, β, ω_r, ΔF_z, e, Δφ)`, all but the time `t`.
pub const NXL: usize = NX - 1;

/// `NXL × NXL` matrix on the regulated states.
pub type MatL = SMatrix<f64, NXL, NXL>;
/// `NXL × NU` matrix (regulated states × controls).
pub type MatLU = SMatrix<f64, NXL, NU>;
/// `NU × NXL` gain on the regulated states (physical units).
pub type GainL = SMatrix<f64, NU, NXL>;

/// Tolerated deviations `(r, v, β, ω_r, ΔF_z, e, Δφ)` behind the default `Q` (Bryson's rule,
/// `Q_ii = 1 / dev_i²`) [rad/s, m/s, rad, rad/s, N, m, rad].
pub const DEFAULT_STATE_DEVIATION: [f64; NXL] = [0.1, 1.0, 0.02, 5.0, 1000.0, 1.0, 0.05];
/// Tolerated deviations `(δ, τ_comb,r, τ_brakes,f)` behind the default `R` (Bryson's rule)
/// [rad, N m, N m].
pub const DEFAULT_CONTROL_DEVIATION: [f64; NU] = [0.05, 1000.0, 1000.0];

/// How the gains along the lap are computed (docs/lqr.md compares the two).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum LqrMethod {
    /// The periodic time-varying LQR of the lap: the Riccati recursion swept backwards around
    /// the lap until it converges. Optimal for the lap's linear model; a single node's closed
    /// loop may expand (the gain can defer to nodes with more control authority).
    #[default]
    Periodic,
    /// At every node, the infinite-horizon LQR of that node's model frozen in `s` (its own
    /// algebraic Riccati equation, solved by iteration). Every node's closed loop contracts by
    /// construction; higher cost over the lap than [`LqrMethod::Periodic`].
    Frozen,
}

/// Settings of the particles' LQR. Weights are diagonal and in physical units.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LqrSettings {
    /// Periodic (default) or frozen-in-`s` gains.
    pub method: LqrMethod,
    /// Diagonal of `Q` on `(r, v, β, ω_r, ΔF_z, e, Δφ)`, each ≥ 0
    /// [1/(rad/s)², 1/(m/s)², 1/rad², 1/(rad/s)², 1/N², 1/m², 1/rad²].
    pub state_weights: [f64; NXL],
    /// Diagonal of `R` on `(δ, τ_comb,r, τ_brakes,f)`, each > 0 [1/rad², 1/(N m)², 1/(N m)²].
    pub control_weights: [f64; NU],
    /// Target grid spacing \[m\]: the lap is split into `round(L / grid_m)` equal intervals.
    pub grid_m: f64,
    /// Convergence of the Riccati recursion: largest relative change of a cost-to-go matrix
    /// (Frobenius norm) from one sweep to the next [-].
    pub tolerance: f64,
    /// Sweeps before giving up: laps of the periodic recursion, or Riccati iterations per node
    /// for the frozen gains.
    pub max_iterations: usize,
    /// Least rear-wheel-speed gain of the rear torque, `K[τ_comb,r, ω_r] ≥` this
    /// [N m per rad/s] (0: the LQR's own gain, the paper's). The LQR around the dry line,
    /// where the rear tire adheres and its slip stiffness damps the wheel, chooses a *negative*
    /// gain (more torque when the wheel turns faster than the nominal's, more brake when it is
    /// slower); for a sample whose rear tire slides under the nominal's torques that feedback
    /// runs the wheel away (the particle's ω_r reached +1000 and −980 rad/s). A positive floor
    /// is a wheel-slip (traction/ABS) feedback in the particles' control law.
    pub wheel_speed_gain_min: f64,
}

impl Default for LqrSettings {
    fn default() -> Self {
        Self::bryson(&DEFAULT_STATE_DEVIATION, &DEFAULT_CONTROL_DEVIATION)
    }
}

/// Why LQR settings are unusable.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
pub enum LqrSettingsError {
    /// A state weight is negative or not finite (index into `(r, v, β, ω_r, ΔF_z, e, Δφ)`).
    #[error("LQR state weight {0} must be finite and ≥ 0")]
    StateWeight(usize),
    /// A control weight is not positive or not finite (index into `(δ, τ_comb,r, τ_brakes,f)`).
    #[error("LQR control weight {0} must be finite and > 0")]
    ControlWeight(usize),
    /// The grid spacing is not positive and finite.
    #[error("LQR grid spacing must be finite and > 0")]
    Grid,
    /// The tolerance is not positive and finite.
    #[error("LQR tolerance must be finite and > 0")]
    Tolerance,
    /// `max_iterations` is zero.
    #[error("LQR max_iterations must be ≥ 1")]
    MaxIterations,
    /// The wheel-speed gain floor is negative or not finite.
    #[error("LQR wheel_speed_gain_min must be finite and ≥ 0")]
    WheelSpeedGain,
}

impl LqrSettings {
    /// Weights by Bryson's rule from tolerated deviations (each > 0, in the units of
    /// [`DEFAULT_STATE_DEVIATION`] and [`DEFAULT_CONTROL_DEVIATION`]): `Q_ii = 1/dev_i²`,
    /// `R_jj = 1/dev_j²`; periodic gains, grid 3 m, tolerance 1e-9, 10 000 sweeps.
    pub fn bryson(state_dev: &[f64; NXL], control_dev: &[f64; NU]) -> Self {
        Self {
            method: LqrMethod::Periodic,
            state_weights: state_dev.map(|d| 1.0 / (d * d)),
            control_weights: control_dev.map(|d| 1.0 / (d * d)),
            grid_m: 3.0,
            tolerance: 1e-9,
            max_iterations: 10_000,
            wheel_speed_gain_min: 0.0,
        }
    }

    /// Check every field; the error names the first bad one.
    pub fn validate(&self) -> Result<(), LqrSettingsError> {
        if let Some(i) = (0..NXL).find(|&i| {
            let q = self.state_weights[i];
            !(q.is_finite() && q >= 0.0)
        }) {
            return Err(LqrSettingsError::StateWeight(i));
        }
        if let Some(j) = (0..NU).find(|&j| {
            let r = self.control_weights[j];
            !(r.is_finite() && r > 0.0)
        }) {
            return Err(LqrSettingsError::ControlWeight(j));
        }
        if !(self.grid_m.is_finite() && self.grid_m > 0.0) {
            return Err(LqrSettingsError::Grid);
        }
        if !(self.tolerance.is_finite() && self.tolerance > 0.0) {
            return Err(LqrSettingsError::Tolerance);
        }
        if self.max_iterations == 0 {
            return Err(LqrSettingsError::MaxIterations);
        }
        if !(self.wheel_speed_gain_min.is_finite() && self.wheel_speed_gain_min >= 0.0) {
            return Err(LqrSettingsError::WheelSpeedGain);
        }
        Ok(())
    }

    /// `Q`, `NXL × NXL`.
    pub fn q(&self) -> MatL {
        MatL::from_diagonal(&SVector::from(self.state_weights))
    }

    /// `R`, `NU × NU`.
    pub fn r(&self) -> SMatrix<f64, NU, NU> {
        SMatrix::from_diagonal(&SVector::from(self.control_weights))
    }
}

/// Why gains could not be computed.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
pub enum LqrError {
    /// The settings are unusable.
    #[error(transparent)]
    Settings(#[from] LqrSettingsError),
    /// A linearization or a gain is not finite at this interval.
    #[error("LQR: non-finite linearization or gain at interval {interval}")]
    NonFinite { interval: usize },
    /// `∂f/∂x_{k+1}` cannot be inverted at this interval.
    #[error("LQR: singular ∂f/∂x_(k+1) at interval {interval}")]
    SingularDynamics { interval: usize },
    /// `R + Γᵀ P Γ` is not positive definite at this interval.
    #[error("LQR: R + ΓᵀPΓ not positive definite at interval {interval}")]
    Indefinite { interval: usize },
    /// The Riccati recursion did not converge within `max_iterations` sweeps.
    #[error("LQR: Riccati recursion not converged after {iterations} sweeps")]
    NotConverged { iterations: usize },
    /// A model for the periodic LQR must have at least one interval.
    #[error("LQR: the model has no intervals")]
    Empty,
}

/// Why gains could not be installed into an [`Ocp`].
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
pub enum InstallError {
    /// One schedule per particle is needed.
    #[error("{schedules} gain schedules for {particles} particles")]
    ParticleCount { particles: usize, schedules: usize },
}

/// The linear model of one interval on the regulated states (see the module docs).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct IntervalModel {
    /// `E = ∂f/∂x_{k+1}`, `NXL × NXL`.
    pub e: MatL,
    /// `A = ∂f/∂x_k`, `NXL × NXL`.
    pub a: MatL,
    /// `B = ∂f/∂u_k`, `NXL × NU`.
    pub b: MatLU,
    /// `D = ∂f/∂u_{k+1}`, `NXL × NU`.
    pub d: MatLU,
    /// Zero-order-hold transition `Φ = −E⁻¹A`, `NXL × NXL`.
    pub phi: MatL,
    /// Zero-order-hold input matrix `Γ = −E⁻¹(B + D)`, `NXL × NU`.
    pub gamma: MatLU,
}

impl IntervalModel {
    /// The regulated-state blocks of an interval linearization, or `None` if `E` is singular.
    pub fn from_interval(lin: &IntervalLinearization) -> Option<Self> {
        let e: MatL = lin.dx_k1.fixed_view::<NXL, NXL>(0, 0).into_owned();
        let a: MatL = lin.dx_k.fixed_view::<NXL, NXL>(0, 0).into_owned();
        let b: MatLU = lin.du_k.fixed_view::<NXL, NU>(0, 0).into_owned();
        let d: MatLU = lin.du_k1.fixed_view::<NXL, NU>(0, 0).into_owned();
        let lu = e.lu();
        let phi = -lu.solve(&a)?;
        let gamma = -lu.solve(&(b + d))?;
        Some(Self {
            e,
            a,
            b,
            d,
            phi,
            gamma,
        })
    }

    /// Closed loop of the zero-order-hold design model, `Φ − Γ K`, `NXL × NXL`.
    pub fn closed_loop(&self, k: &GainL) -> MatL {
        self.phi - self.gamma * k
    }

    /// Closed loop as the RA-OCP applies it, with the feedback at both ends of the interval
    /// (`δu_k = −K_k δx_k`, `δu_{k+1} = −K_{k+1} δx_{k+1}` in the implicit trapezoid):
    /// `δx_{k+1} = −(E − D K_{k+1})⁻¹ (A − B K_k) δx_k`; `None` if `E − D K_{k+1}` is singular.
    pub fn implicit_closed_loop(&self, k: &GainL, k_next: &GainL) -> Option<MatL> {
        let lhs = self.e - self.d * k_next;
        lhs.lu().solve(&(self.a - self.b * k)).map(|m| -m)
    }
}

/// Linear models of consecutive intervals on the grid `s_k = s0 + k Δs`, `k = 0..=n`.
#[derive(Clone, Debug, PartialEq)]
pub struct LinearModel {
    /// Path position of node 0 [m].
    s0_m: f64,
    /// Interval length `Δs` [m].
    ds_m: f64,
    /// Interval `k` (from `s_k` to `s_{k+1}`), `[k]`.
    intervals: Vec<IntervalModel>,
}

impl LinearModel {
    /// The closed lap of `reference` in `round(L / grid_m)` equal intervals (at least 4), with
    /// node 0 at `s = 0`; node `n` is node 0 again.
    pub fn lap(
        veh: &Vehicle,
        reference: &Reference,
        theta: &TireParams,
        grid_m: f64,
    ) -> Result<Self, LqrError> {
        if !(grid_m.is_finite() && grid_m > 0.0) {
            return Err(LqrSettingsError::Grid.into());
        }
        let lap = reference.lap_m();
        let n = ((lap / grid_m).round() as usize).max(4);
        Self::along(veh, reference, theta, 0.0, lap / n as f64, n)
    }

    /// `n` intervals of length `ds_m` \[m\] from `s0_m` \[m\], linearized at the reference under
    /// `theta` (each node linearized once and shared by its two intervals).
    pub fn along(
        veh: &Vehicle,
        reference: &Reference,
        theta: &TireParams,
        s0_m: f64,
        ds_m: f64,
        n: usize,
    ) -> Result<Self, LqrError> {
        if !(ds_m.is_finite() && ds_m > 0.0 && s0_m.is_finite()) {
            return Err(LqrSettingsError::Grid.into());
        }
        let node = |k: usize| -> ([f64; NX], NodeLinearization) {
            let p = reference.at(s0_m + k as f64 * ds_m);
            (
                p.x,
                trapezoid::linearize_node(veh, &p.x, &p.u, theta, p.kappa),
            )
        };
        let mut intervals = Vec::with_capacity(n);
        let (mut x_k, mut lin_k) = node(0);
        for k in 0..n {
            let (x_k1, lin_k1) = node(k + 1);
            let lin = trapezoid::interval_from_nodes(ds_m, &x_k, &x_k1, &lin_k, &lin_k1);
            let finite = lin
                .dx_k
                .iter()
                .chain(lin.dx_k1.iter())
                .all(|v| v.is_finite())
                && lin
                    .du_k
                    .iter()
                    .chain(lin.du_k1.iter())
                    .all(|v| v.is_finite());
            if !finite {
                return Err(LqrError::NonFinite { interval: k });
            }
            let iv = IntervalModel::from_interval(&lin)
                .ok_or(LqrError::SingularDynamics { interval: k })?;
            intervals.push(iv);
            (x_k, lin_k) = (x_k1, lin_k1);
        }
        Ok(Self {
            s0_m,
            ds_m,
            intervals,
        })
    }

    /// Path position of node 0 \[m\].
    pub fn s0_m(&self) -> f64 {
        self.s0_m
    }

    /// Interval length `Δs` \[m\].
    pub fn ds_m(&self) -> f64 {
        self.ds_m
    }

    /// The interval models, `[k]`.
    pub fn intervals(&self) -> &[IntervalModel] {
        &self.intervals
    }
}

/// One backward Riccati step from the cost-to-go `p_next` at node `k + 1`: the gain
/// `K = (R + ΓᵀPΓ)⁻¹ ΓᵀPΦ` and the cost-to-go at node `k` in Joseph form,
/// `Q + KᵀRK + (Φ − ΓK)ᵀ P (Φ − ΓK)` (symmetric and positive semi-definite by construction).
fn riccati_step(
    iv: &IntervalModel,
    q: &MatL,
    r: &SMatrix<f64, NU, NU>,
    p_next: &MatL,
) -> Option<(GainL, MatL)> {
    let pg = p_next * iv.gamma;
    let s = r + iv.gamma.transpose() * pg;
    let k = s.cholesky()?.solve(&(pg.transpose() * iv.phi));
    let acl = iv.phi - iv.gamma * k;
    let p = q + k.transpose() * r * k + acl.transpose() * p_next * acl;
    Some((k, (p + p.transpose()) * 0.5))
}

/// A step of the recursion, checked: `Indefinite` or `NonFinite` name interval `k`.
fn checked_step(
    iv: &IntervalModel,
    q: &MatL,
    r: &SMatrix<f64, NU, NU>,
    p_next: &MatL,
    k: usize,
) -> Result<(GainL, MatL), LqrError> {
    let (gain, p) = riccati_step(iv, q, r, p_next).ok_or(LqrError::Indefinite { interval: k })?;
    if gain.iter().chain(p.iter()).all(|v| v.is_finite()) {
        Ok((gain, p))
    } else {
        Err(LqrError::NonFinite { interval: k })
    }
}

/// Relative change `‖P − P_old‖_F / ‖P‖_F`.
fn relative_change(p: &MatL, p_old: &MatL) -> f64 {
    (p - p_old).norm() / p.norm().max(f64::MIN_POSITIVE)
}

/// The LQR of one closed lap: gains and cost-to-go at every node.
#[derive(Clone, Debug, PartialEq)]
pub struct LapLqr {
    /// Gains at nodes `k = 0..n` on the regulated states, `[k]` (`δu_k = −K_k δx_k`).
    pub gains: Vec<GainL>,
    /// Cost-to-go matrices `P_k` the gains were computed from, `[k]`: for
    /// [`LqrMethod::Periodic`] the lap's (`P_n = P_0`), for [`LqrMethod::Frozen`] each node's
    /// own algebraic Riccati solution.
    pub cost_to_go: Vec<MatL>,
    /// Sweeps run: laps of the periodic recursion, or the most Riccati iterations of any node.
    pub iterations: usize,
    /// Largest relative change of a `P_k` over the last sweep (Frobenius norms) [-].
    pub change: f64,
}

/// The LQR of a closed-lap model (interval `n − 1` ends at node 0) by `settings.method`.
pub fn lap_lqr(model: &LinearModel, settings: &LqrSettings) -> Result<LapLqr, LqrError> {
    settings.validate()?;
    if model.intervals.is_empty() {
        return Err(LqrError::Empty);
    }
    match settings.method {
        LqrMethod::Periodic => periodic_lqr(model, settings),
        LqrMethod::Frozen => frozen_lqr(model, settings),
    }
}

/// The periodic discrete Riccati recursion: start from `P = Q`, sweep backwards around the
/// lap until no `P_k` changes by more than `settings.tolerance` (relative) from one lap to the
/// next; the gains are those of the last lap.
fn periodic_lqr(model: &LinearModel, settings: &LqrSettings) -> Result<LapLqr, LqrError> {
    let n = model.intervals.len();
    let (q, r) = (settings.q(), settings.r());
    let mut p = vec![q; n];
    let mut gains = vec![GainL::zeros(); n];
    for lap in 1..=settings.max_iterations {
        let mut change = 0.0_f64;
        for k in (0..n).rev() {
            let (gain, p_k) = checked_step(&model.intervals[k], &q, &r, &p[(k + 1) % n], k)?;
            change = change.max(relative_change(&p_k, &p[k]));
            p[k] = p_k;
            gains[k] = gain;
        }
        if lap > 1 && change <= settings.tolerance {
            return Ok(LapLqr {
                gains,
                cost_to_go: p,
                iterations: lap,
                change,
            });
        }
    }
    Err(LqrError::NotConverged {
        iterations: settings.max_iterations,
    })
}

/// At every node, iterate the Riccati map of the frozen model `(Φ_k, Γ_k)` from `P = Q` to its
/// fixed point (the algebraic Riccati solution) and take its gain.
fn frozen_lqr(model: &LinearModel, settings: &LqrSettings) -> Result<LapLqr, LqrError> {
    let (q, r) = (settings.q(), settings.r());
    let n = model.intervals.len();
    let mut out = LapLqr {
        gains: Vec::with_capacity(n),
        cost_to_go: Vec::with_capacity(n),
        iterations: 0,
        change: 0.0,
    };
    for (k, iv) in model.intervals.iter().enumerate() {
        let mut p = q;
        let mut done = None;
        for it in 1..=settings.max_iterations {
            let (gain, p_new) = checked_step(iv, &q, &r, &p, k)?;
            let change = relative_change(&p_new, &p);
            p = p_new;
            if it > 1 && change <= settings.tolerance {
                done = Some((gain, it, change));
                break;
            }
        }
        let (gain, it, change) = done.ok_or(LqrError::NotConverged {
            iterations: settings.max_iterations,
        })?;
        out.gains.push(gain);
        out.cost_to_go.push(p);
        out.iterations = out.iterations.max(it);
        out.change = out.change.max(change);
    }
    Ok(out)
}

/// Finite-horizon LQR along an open model (`n` intervals) with terminal cost-to-go `terminal`:
/// the gains at nodes `0..n`, written into `gains` (length `n`). Used to price computing gains
/// per tick along the horizon instead of precomputing them along the lap.
pub fn horizon_lqr_in_place(
    model: &LinearModel,
    settings: &LqrSettings,
    terminal: &MatL,
    gains: &mut [GainL],
) -> Result<(), LqrError> {
    debug_assert_eq!(gains.len(), model.intervals.len());
    let (q, r) = (settings.q(), settings.r());
    let mut p = *terminal;
    for (k, iv) in model.intervals.iter().enumerate().rev() {
        let (gain, p_k) =
            riccati_step(iv, &q, &r, &p).ok_or(LqrError::Indefinite { interval: k })?;
        gains[k] = gain;
        p = p_k;
    }
    Ok(())
}

/// Feedback gains along the lap on a uniform periodic grid `s_j = j Δs`, `j = 0..n`
/// (`n Δs = L`), in physical units, with a zero `t` column.
#[derive(Clone, Debug, PartialEq)]
pub struct GainSchedule {
    /// Grid spacing `Δs` [m].
    ds_m: f64,
    /// `K(s_j)`, `NU × NX` each, `[j]`.
    gains: Vec<Gain>,
}

impl GainSchedule {
    /// The schedule of a lap LQR on a lap grid of spacing `ds_m` \[m\] (the `t` column
    /// zero). Panics if `lqr` has no gains or `ds_m` is not positive.
    pub fn from_lqr(lqr: &LapLqr, ds_m: f64) -> Self {
        assert!(!lqr.gains.is_empty() && ds_m > 0.0);
        let gains = lqr
            .gains
            .iter()
            .map(|k| {
                let mut g = Gain::zeros();
                g.fixed_columns_mut::<NXL>(0).copy_from(k);
                g
            })
            .collect();
        Self { ds_m, gains }
    }

    /// Grid spacing `Δs` \[m\].
    pub fn ds_m(&self) -> f64 {
        self.ds_m
    }

    /// Lap length `n Δs` \[m\].
    pub fn lap_m(&self) -> f64 {
        self.ds_m * self.gains.len() as f64
    }

    /// The gains at the grid nodes, `[j]`.
    pub fn gains(&self) -> &[Gain] {
        &self.gains
    }

    /// `K(s)`, interpolated linearly between grid nodes, periodic in `s` (any real `s`).
    pub fn gain_at(&self, s: f64) -> Gain {
        let n = self.gains.len();
        let pos = (s / self.ds_m).rem_euclid(n as f64);
        let j = (pos.floor() as usize).min(n - 1);
        let w = (pos - j as f64).clamp(0.0, 1.0);
        self.gains[j] * (1.0 - w) + self.gains[(j + 1) % n] * w
    }
}

/// The gain schedule of one `θ` along the closed lap of `reference`.
pub fn gain_schedule(
    veh: &Vehicle,
    reference: &Reference,
    theta: &TireParams,
    settings: &LqrSettings,
) -> Result<GainSchedule, LqrError> {
    settings.validate()?;
    let model = LinearModel::lap(veh, reference, theta, settings.grid_m)?;
    let mut lqr = lap_lqr(&model, settings)?;
    let (tau_r, omega_r) = (model::vehicle::iu::TAU_R, model::vehicle::ix::OMEGA_R);
    if settings.wheel_speed_gain_min > 0.0 {
        for k in &mut lqr.gains {
            k[(tau_r, omega_r)] = k[(tau_r, omega_r)].max(settings.wheel_speed_gain_min);
        }
    }
    Ok(GainSchedule::from_lqr(&lqr, model.ds_m))
}

/// One schedule per particle, `[i − 1]` for `θ^i = thetas[i − 1]`.
pub fn gain_schedules(
    veh: &Vehicle,
    reference: &Reference,
    thetas: &[TireParams],
    settings: &LqrSettings,
) -> Result<Vec<GainSchedule>, LqrError> {
    thetas
        .iter()
        .map(|theta| gain_schedule(veh, reference, theta, settings))
        .collect()
}

/// Write the gains of a horizon starting at `s0` \[m\] into `ocp`: for particle `i = 1..=M` and
/// node `k = 0..=N`, `K^i_k = schedules[i − 1].gain_at(s0 + k Δs)`. Allocation-free.
pub fn install(ocp: &mut Ocp, schedules: &[GainSchedule], s0: f64) -> Result<(), InstallError> {
    let dims = *ocp.dims();
    if schedules.len() != dims.particles {
        return Err(InstallError::ParticleCount {
            particles: dims.particles,
            schedules: schedules.len(),
        });
    }
    for (i, schedule) in schedules.iter().enumerate() {
        for k in 0..=dims.horizon {
            let g = schedule.gain_at(ocp.s_node(s0, k));
            ocp.set_gain(i + 1, k, &g);
        }
    }
    Ok(())
}
