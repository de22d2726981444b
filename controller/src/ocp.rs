//! Assembly of the (risk-averse) optimal control problem into the structured QP.
//!
//! One assembler for both problems of the paper: the nominal **OCP** (§III) is the case
//! `M = 0`; the sample-based **RA-OCP** (§IV) adds `M` particle chains `x^i` under `θ^i`, with
//! closed-loop controls `u^i_k = ū_k − K^i_k (x^i_k − x̄_k)`, the cost averaged over the `1 + M`
//! trajectories, and the CVaR track-bound rows on the particles. The offline racing line is
//! the case `M = 0` with a periodic node 0 and adhesion rows (DESIGN.md §3).
//!
//! The QP is in step variables and scaled units: `x = S_x x̂`, `u = S_u û` (kN m for torques,
//! kN for the load transfer, …), and each dynamics row is divided by its state's scale, so the
//! blocks are O(1) (see [`Scaling`]).

use std::sync::atomic::{AtomicBool, Ordering};

use model::trapezoid::{self, NodeLinearization};
use model::vehicle::{self, ix};
use model::{ActuatorLimits, NU, NX, TireParams, Vehicle};
use nalgebra::SMatrix;
use num_dual::DualSVec64;

use crate::block8;
use crate::dense::Lu;
use crate::qp::condensed_ipm::Isa;
use crate::qp::{
    DynBlock, InitialNode, MatXU, MatXX, MpcQp, NodeRow, QpDims, QpSolution, SetupError, VecU, VecX,
};
use crate::reference::{RefPoint, Reference};
use crate::worker::Worker;

/// Feedback gain `K` (`NU × NX`, physical units).
pub type Gain = SMatrix<f64, NU, NX>;

/// Variable scales: physical = scale × scaled.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Scaling {
    /// State scales `(r, v, β, ω_r, ΔF_z, e, Δφ, t)` [rad/s, m/s, rad, rad/s, N, m, rad, s].
    pub x: [f64; NX],
    /// Control scales `(δ, τ_comb,r, τ_brakes,f)` [rad, N m, N m].
    pub u: [f64; NU],
}

impl Default for Scaling {
    fn default() -> Self {
        Self {
            x: [0.5, 10.0, 0.1, 100.0, 1000.0, 1.0, 0.1, 1.0],
            u: [0.1, 1000.0, 1000.0],
        }
    }
}

/// Cost weights of paper eq. 5: `ℓ_T = w_t t_N`,
/// `ℓ = (x−x_ref)ᵀQ(x−x_ref) + (u−u_ref)ᵀR(u−u_ref) + (u−w)ᵀW(u−w)/Δs²`, `Q, R, W` diagonal,
/// in physical units (per squared unit of each state or control).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Weights {
    pub q: [f64; NX],
    pub r: [f64; NU],
    pub w: [f64; NU],
    /// Weight of the final time `t_N` [1/s] (1 in the paper).
    pub time: f64,
}

/// Settings of the problem (fixed at setup).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct OcpSettings {
    /// Horizon `N` (intervals).
    pub horizon: usize,
    /// Path-progress step `Δs` \[m\].
    pub ds_m: f64,
    pub weights: Weights,
    /// Proximal weight on the scaled step (regularizes the nearly linear QP; DESIGN.md §4).
    pub proximal: f64,
    /// Constrain both axles to adhere, `σ ≤ σ_slip` (the racing line).
    pub adhesion: bool,
    /// Node 0 fixed (MPC) or periodic (racing line).
    pub initial: InitialNode,
    /// CVaR level `α ∈ (0, 1]` (used when there are particles).
    pub alpha: f64,
    /// Cost per metre of the CVaR constraint's violation (its elastic slack σ), an exact
    /// penalty when larger than the constraint's multiplier; 0 makes the constraint hard.
    pub cvar_slack_weight: f64,
    /// Cost per metre of the nominal's track-bound violation (elastic slack); 0: hard.
    pub track_slack_weight: f64,
}

/// An SQP iterate in physical units: every chain's states, the nominal controls and the risk
/// variables, on the grid `s_k = s0 + k Δs`.
#[derive(Clone, Debug, PartialEq)]
pub struct Iterate {
    /// Path position of node 0 \[m\].
    pub s0: f64,
    /// States, `[dims.node(i, k)]`.
    pub x: Vec<[f64; NX]>,
    /// Nominal controls `ū_k`, `k = 0..=N`.
    pub u: Vec<[f64; NU]>,
    /// CVaR auxiliary `ξ` \[m\].
    pub xi: f64,
    /// CVaR excesses `y^i ≥ 0` \[m\], `[i − 1]`.
    pub y: Vec<f64>,
    /// Elastic slack `σ ≥ 0` of the CVaR constraint \[m\].
    pub sigma: f64,
    /// Elastic slacks `≥ 0` of the nominal node rows (track bounds) \[m\],
    /// `[dims.node_row(k, j)]`.
    pub node_slack: Vec<f64>,
}

impl Iterate {
    /// A zero iterate for `dims`.
    pub fn new(dims: &QpDims) -> Self {
        Self {
            s0: 0.0,
            x: vec![[0.0; NX]; dims.chains() * (dims.horizon + 1)],
            u: vec![[0.0; NU]; dims.horizon + 1],
            xi: 0.0,
            y: vec![0.0; dims.particles],
            sigma: 0.0,
            node_slack: vec![0.0; dims.horizon * dims.node_rows],
        }
    }

    /// Copy another iterate of the same dimensions (no allocation).
    pub fn copy_from(&mut self, other: &Iterate) {
        self.s0 = other.s0;
        self.x.copy_from_slice(&other.x);
        self.u.copy_from_slice(&other.u);
        self.xi = other.xi;
        self.y.copy_from_slice(&other.y);
        self.sigma = other.sigma;
        self.node_slack.copy_from_slice(&other.node_slack);
    }

    /// Whether every entry is finite.
    pub fn is_finite(&self) -> bool {
        self.s0.is_finite()
            && self.xi.is_finite()
            && self.sigma.is_finite()
            && self.x.iter().flatten().all(|v| v.is_finite())
            && self.u.iter().flatten().all(|v| v.is_finite())
            && self.y.iter().all(|v| v.is_finite())
            && self.node_slack.iter().all(|v| v.is_finite())
    }
}

/// The nonlinear cost and constraint violation of an iterate, for the merit function.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Evaluation {
    /// NLP objective (without the proximal term).
    pub cost: f64,
    /// ℓ1 norm of the scaled constraint violation (dynamics defects and inequalities).
    pub violation: f64,
    /// Largest scaled dynamics defect.
    pub max_defect: f64,
    /// Largest scaled inequality violation.
    pub max_infeasibility: f64,
}

/// The assembler: problem data, settings and the linearization workspace.
#[derive(Clone, Debug)]
pub struct Ocp {
    veh: Vehicle,
    limits: ActuatorLimits,
    /// `θ⁰ = θ̄` then the particles' `θ^i`.
    theta: Vec<TireParams>,
    settings: OcpSettings,
    scale: Scaling,
    dims: QpDims,
    /// Feedback gains `K^i_k`, `[(i − 1)(N + 1) + k]` (physical units).
    gains: Vec<Gain>,
    /// Node linearizations, `[dims.node(i, k)]`.
    nodes: Vec<NodeLinearization>,
    /// Reference at the nodes of the current linearization, `[k]`.
    refs: Vec<RefPoint>,
    /// Adhesion margins at the nominal nodes and their gradients, `[k][axle]`.
    adhesion: Vec<[(f64, [f64; NX + NU]); 2]>,
    /// Saturation slopes of the chains' controls at the nodes, `[dims.node(i, k)]`.
    slopes: Vec<[f64; NU]>,
    /// Nodes whose linearization and slopes the particle simulation of
    /// [`Ocp::shoot_and_linearize`] left in `nodes` and `slopes`, `[dims.node(i, k)]`.
    fresh: Vec<bool>,
    /// The chord method's iteration matrices at the particles' nodes of the last
    /// linearization, inverted, `[dims.node(i, k)]` (`i ≥ 1`, `k ≥ 1`): every line-search
    /// trial of an SQP iteration uses the same ones, so they are inverted once, in
    /// [`Ocp::linearize`].
    chord_inv: Vec<ChordInverse>,
    /// The instruction set of the chord iterations' `8 × 8` algebra ([`block8`]).
    isa: Isa,
    /// Nominal states and controls the adhesion rows were linearized at, `[k]`.
    base_x: Vec<[f64; NX]>,
    base_u: Vec<[f64; NU]>,
}

type Dz = DualSVec64<{ NX + NU }>;

/// A chord iteration matrix `I − Δs/2 (A − B D K)`, held as its inverse: a chord iteration
/// is then one product with it ([`block8`], in AVX2 or AVX-512 registers where the CPU has
/// them) instead of two triangular solves, which are chains of dependent operations. `None`
/// when the matrix is singular.
type ChordInverse = Option<MatXX>;

/// Largest scaled residual [1] at which a particle's interval counts as solved.
const NEWTON_TOL: f64 = 1e-9;

/// A particle interval's trapezoidal residual at a candidate `x_{k+1}`.
#[derive(Clone, Copy, Debug)]
struct IntervalEval {
    /// `x_{k+1} − x_k − Δs/2 (x'_k + x'_{k+1})` [state units].
    f: VecX,
    /// `x'_{k+1}` [state units per m].
    xp: [f64; NX],
    /// Largest scaled residual `|f_r| / scale_r`, infinite when not finite.
    worst: f64,
}

/// What a particle's re-simulation reads: the nominal chain and controls it follows, and
/// the reference (for the curvature at the nodes of an iterate starting at `s0`).
struct ParticleSim<'a> {
    nominal: &'a [[f64; NX]],
    u: &'a [[f64; NU]],
    reference: &'a Reference,
    s0: f64,
    ds: f64,
    /// At a line-search trial, the inverted Newton matrices at the nodes of the iterate the
    /// step starts from (`[dims.node(i, k)]`): the chord method's (see
    /// [`Ocp::simulate_trial_particles_on`]).
    chord: Option<&'a [ChordInverse]>,
    /// At a trial that is of use only below a merit bound, that bound
    /// ([`Ocp::simulate_trial_particles_bounded`]).
    floor: Option<MeritFloor>,
    /// Set by the half of the particles that exceeds the bound, so that the other half
    /// stops too (the trial waits for both).
    exceeded: AtomicBool,
}

/// A bounded trial's merit `cost + ν·violation`: its part without the particles, the
/// penalty `ν`, and the bound above which the trial is of no use.
#[derive(Clone, Copy, Debug)]
struct MeritFloor {
    nominal: f64,
    nu: f64,
    bound: f64,
}

/// The largest worst bound excesses `G^i` of the particles simulated so far, for a lower
/// bound on the sample CVaR (fixed size: no allocation).
#[derive(Clone, Copy, Debug)]
struct WorstExcesses {
    /// The largest `len.min(CAP)` excesses, descending.
    top: [f64; WorstExcesses::CAP],
    len: usize,
}

impl Default for WorstExcesses {
    fn default() -> Self {
        Self {
            top: [f64::NEG_INFINITY; Self::CAP],
            len: 0,
        }
    }
}

impl WorstExcesses {
    /// Enough for `Mα ≤ 31` (M = 310 at α = 0.1); beyond, no bound is drawn.
    const CAP: usize = 32;

    fn insert(&mut self, g: f64) {
        // NaN is no excess at all; as −∞ it leaves a valid (weaker) bound.
        let g = if g.is_nan() { f64::NEG_INFINITY } else { g };
        let kept = self.len.min(Self::CAP);
        let mut j = kept.min(Self::CAP - 1);
        if kept == Self::CAP && g <= self.top[j] {
            self.len += 1;
            return;
        }
        while j > 0 && self.top[j - 1] < g {
            self.top[j] = self.top[j - 1];
            j -= 1;
        }
        self.top[j] = g;
        self.len += 1;
    }

    /// A lower bound on `min_ξ Mα ξ + Σ_i max(0, G^i − ξ)` over all particles (`Mα` =
    /// `m_alpha`), from those seen so far: the terms of the others are nonnegative, and over
    /// the ones seen the minimum is the sum of the largest `⌊Mα⌋` excesses plus the fraction
    /// `Mα − ⌊Mα⌋` of the next (the sample CVaR's upper tail). `−∞` while fewer than `Mα`
    /// have been seen (the function is then unbounded below).
    fn cvar_floor(&self, m_alpha: f64) -> f64 {
        let whole = m_alpha.floor();
        let frac = m_alpha - whole;
        let need = whole as usize + usize::from(frac > 0.0);
        if !(m_alpha.is_finite() && need <= Self::CAP && need <= self.len) {
            return f64::NEG_INFINITY;
        }
        let w = whole as usize;
        let head: f64 = self.top[..w].iter().sum();
        if frac > 0.0 {
            head + frac * self.top[w]
        } else {
            head
        }
    }
}

/// What a particle re-simulation did.
#[derive(Clone, Copy, Debug, Default)]
struct Simulated {
    /// Particles lost (see [`Ocp::simulate_particles`]).
    lost: usize,
    /// A bounded trial's merit is certain to exceed its bound; the simulation stopped.
    exceeded: bool,
}

impl ParticleSim<'_> {
    fn kappa(&self, k: usize) -> f64 {
        self.reference.kappa(self.s0 + k as f64 * self.ds)
    }
}

/// Node linearizations, saturation slopes and fresh flags of a range of chains.
type CacheSlices<'a> = (
    &'a mut [NodeLinearization],
    &'a mut [[f64; NU]],
    &'a mut [bool],
);

/// Where a particle's re-simulation leaves its nodes' linearizations for
/// [`Ocp::linearize`]: `fresh[k]` says node `k` holds the linearization at the chain's final
/// state.
struct NodeCache<'a> {
    lin: &'a mut [NodeLinearization],
    slopes: &'a mut [[f64; NU]],
    fresh: &'a mut [bool],
}

impl Ocp {
    /// An assembler for the nominal parameters `theta[0]` and `theta.len() − 1` particles.
    pub fn new(
        veh: Vehicle,
        limits: ActuatorLimits,
        theta: Vec<TireParams>,
        settings: OcpSettings,
        scale: Scaling,
    ) -> Result<Self, SetupError> {
        if theta.is_empty() {
            return Err(SetupError::Dimension {
                what: "need the nominal tire parameters",
            });
        }
        if !(settings.ds_m.is_finite() && settings.ds_m > 0.0) {
            return Err(SetupError::Dimension {
                what: "ds must be positive",
            });
        }
        if !(settings.alpha > 0.0 && settings.alpha <= 1.0) {
            return Err(SetupError::Dimension {
                what: "CVaR alpha must be in (0, 1]",
            });
        }
        if scale.x[ix::E] != 1.0 {
            // The CVaR rows of the QP take Δe in metres.
            return Err(SetupError::Dimension {
                what: "the e scale must be 1 (CVaR rows in m)",
            });
        }
        let dims = QpDims {
            horizon: settings.horizon,
            particles: theta.len() - 1,
            node_rows: if settings.adhesion { 3 } else { 1 },
            initial: settings.initial,
        };
        dims.validate()?;
        let n = settings.horizon;
        let zero_node = NodeLinearization {
            xp: Default::default(),
            jac: Default::default(),
        };
        let zero_ref = RefPoint {
            kappa: 0.0,
            x: [0.0; NX],
            u: [0.0; NU],
            e_min: -1.0,
            e_max: 1.0,
        };
        Ok(Self {
            veh,
            limits,
            settings,
            scale,
            dims,
            gains: vec![Gain::zeros(); dims.particles * (n + 1)],
            nodes: vec![zero_node; dims.chains() * (n + 1)],
            refs: vec![zero_ref; n + 1],
            adhesion: vec![[(0.0, [0.0; NX + NU]); 2]; n + 1],
            slopes: vec![[1.0; NU]; dims.chains() * (n + 1)],
            fresh: vec![false; dims.chains() * (n + 1)],
            chord_inv: vec![None; dims.chains() * (n + 1)],
            isa: Isa::detect(),
            base_x: vec![[0.0; NX]; n + 1],
            base_u: vec![[0.0; NU]; n + 1],
            theta,
        })
    }

    pub fn dims(&self) -> &QpDims {
        &self.dims
    }

    pub fn settings(&self) -> &OcpSettings {
        &self.settings
    }

    pub fn scale(&self) -> &Scaling {
        &self.scale
    }

    pub fn vehicle(&self) -> &Vehicle {
        &self.veh
    }

    pub fn limits(&self) -> &ActuatorLimits {
        &self.limits
    }

    /// Tire parameters of chain `i` (`0`: nominal).
    pub fn theta(&self, i: usize) -> &TireParams {
        &self.theta[i]
    }

    /// Replace the particles' tire parameters (same count).
    pub fn set_particle_theta(&mut self, theta: &[TireParams]) -> Result<(), SetupError> {
        if theta.len() != self.dims.particles {
            return Err(SetupError::Dimension {
                what: "particle count is fixed at setup",
            });
        }
        self.theta[1..].copy_from_slice(theta);
        Ok(())
    }

    /// Squared static sliding thresholds `(3 μ F_nom,z / C)²` of both axles under `θ̄`: the
    /// adhesion rows are divided by them so that they are O(1).
    fn adhesion_norm(&self) -> [f64; 2] {
        let th = &self.theta[0];
        [
            (3.0 * th.mu_f * self.veh.f_nom_zf() / th.c_f).powi(2),
            (3.0 * th.mu_r * self.veh.f_nom_zr() / th.c_r).powi(2),
        ]
    }

    /// Feedback gain of particle `i ≥ 1` at node `k`.
    pub fn gain(&self, i: usize, k: usize) -> &Gain {
        &self.gains[(i - 1) * (self.dims.horizon + 1) + k]
    }

    /// Set the feedback gain of particle `i ≥ 1` at node `k` (physical units).
    pub fn set_gain(&mut self, i: usize, k: usize, gain: &Gain) {
        let n = self.dims.horizon;
        self.gains[(i - 1) * (n + 1) + k] = *gain;
    }

    /// Path position of node `k` of an iterate starting at `s0`.
    pub fn s_node(&self, s0: f64, k: usize) -> f64 {
        s0 + k as f64 * self.settings.ds_m
    }

    /// `dx/ds` of the nominal model (tire parameters `θ⁰`) at path state `x`, control `u` and
    /// path position `s` on `reference`.
    pub fn nominal_path_derivative(
        &self,
        x: &[f64; NX],
        u: &[f64; NU],
        reference: &Reference,
        s: f64,
    ) -> [f64; NX] {
        vehicle::path_derivative(&self.veh, x, u, &self.theta[0], reference.kappa(s))
    }

    /// The control applied along chain `i` at node `k`: `ū_k − K^i_k (x^i_k − x̄_k)`, held
    /// within the actuator limits (see [`Ocp::chain_control_and_slope`]).
    pub fn chain_control(&self, it: &Iterate, i: usize, k: usize) -> [f64; NU] {
        self.chain_control_and_slope(it, i, k).0
    }

    /// The chain's control and, per control, the slope of its saturation (1 well inside the
    /// actuator limits, 0 well beyond them).
    ///
    /// The paper leaves the particles' closed-loop controls unconstrained (its Remark on
    /// closed-loop propagation) and mentions saturating them in the dynamics as the
    /// alternative. ramp saturates: unconstrained, the LQR feedback of a sliding particle asks
    /// for torques the car cannot make — a positive "front brake" torque, which the brake
    /// model would turn into a driving force, or more than the engine has — and the particle
    /// then runs away from anything the car could do.
    /// The clamp is smoothed over a band of 1 % of each range ([`soft_clamp`]): with a hard
    /// clamp the SQP keeps switching particles between clamped and free and the line search
    /// stalls; the smooth one costs a bias of a quarter band (≈ 19 N m on the torques) where
    /// the nominal sits exactly on a limit.
    pub fn chain_control_and_slope(
        &self,
        it: &Iterate,
        i: usize,
        k: usize,
    ) -> ([f64; NU], [f64; NU]) {
        let u = it.u[k];
        if i == 0 {
            return (u, [1.0; NU]);
        }
        let (xi, xn) = (&it.x[self.dims.node(i, k)], &it.x[self.dims.node(0, k)]);
        self.feedback_control(i, k, xi, xn, &u)
    }

    /// Re-simulate every particle from node 0 under its closed-loop law along the iterate's
    /// nominal `(x̄, ū)`: each interval's trapezoidal equation is solved for `x^i_{k+1}` by
    /// Newton's method (the feedback and its saturation included), so the particles start
    /// the SQP iteration free of dynamics defects.
    ///
    /// Why: with one SQP iteration per tick, particle defects that a step leaves behind are
    /// shifted into the next tick and pile up (DESIGN.md §4 saw "defects of several units");
    /// in the turn they grow until the QP no longer describes the particles at all.
    /// Re-simulating keeps the multiple-shooting QP of the paper but starts each tick from
    /// consistent particles. A particle whose simulation fails (Newton does not converge,
    /// or it leaves the model's range: it spins) is carried along with the nominal from its
    /// last good node on.
    /// Returns the number of particles that could not be simulated to the end.
    pub fn simulate_particles(&self, it: &mut Iterate, reference: &Reference) -> usize {
        self.simulate_particles_on(it, reference, None)
    }

    /// [`Ocp::simulate_particles`], half of the particles on `worker` when given (the
    /// result is the same).
    pub fn simulate_particles_on(
        &self,
        it: &mut Iterate,
        reference: &Reference,
        worker: Option<&Worker>,
    ) -> usize {
        self.simulate_iterate(it, reference, false, None, worker)
            .lost
    }

    /// [`Ocp::simulate_particles_on`] at a line-search trial `trial` of a step from the
    /// iterate this assembler was last linearized at. Each interval is solved by the chord
    /// method first: Newton with the iteration matrix of the linearization (the trial is a
    /// fraction of a QP step away from it), which needs no derivatives and no factorization
    /// (the linearization inverted its matrices, once for all the trials). Where the chord
    /// iteration does not contract (a particle that starts to slide), the interval is solved
    /// by full Newton from the same predictor instead. Both stop at the same residual
    /// tolerance, so the trajectories agree with [`Ocp::simulate_particles_on`]'s to that
    /// tolerance, amplified by the particles' own sensitivity (docs/mpc-log.md, "The line
    /// search's trials").
    pub fn simulate_trial_particles_on(
        &self,
        trial: &mut Iterate,
        reference: &Reference,
        worker: Option<&Worker>,
    ) -> usize {
        self.simulate_iterate(trial, reference, true, None, worker)
            .lost
    }

    /// [`Ocp::simulate_trial_particles_on`] for a trial that is of use only if its merit
    /// `φ = cost + ν·violation` ([`Ocp::evaluate`] after [`Ocp::settle_risk_variables`]) is at
    /// most `bound`. Returns `None`, the particles partly simulated, as soon as a lower bound
    /// on `φ` exceeds `bound`: the merit of the nominal chain, the controls and the nominal's
    /// rows, plus each simulated particle's cost and, for a lost particle, its dynamics
    /// defects, plus the elastic CVaR slack's cost for the sample CVaR of the particles
    /// simulated so far (`WorstExcesses`). Every part left out is nonnegative: a simulated
    /// particle's defects (below the Newton tolerance), the CVaR rows (which the settled risk
    /// variables satisfy), the cost of the particles not yet simulated (squares and a final
    /// time). The trials that fail are the expensive ones (particles that slide and are
    /// lost), and one lost particle is usually enough to show it. With `worker`, each half of
    /// the particles bounds its own share, and the first to exceed stops the other.
    pub fn simulate_trial_particles_bounded(
        &self,
        trial: &mut Iterate,
        reference: &Reference,
        worker: Option<&Worker>,
        nu: f64,
        bound: f64,
    ) -> Option<usize> {
        let ev = self.evaluate_parts(trial, reference, false);
        let nominal = ev.cost + nu * ev.violation;
        if nominal > bound {
            return None;
        }
        let floor = MeritFloor { nominal, nu, bound };
        let sim = self.simulate_iterate(trial, reference, true, Some(floor), worker);
        (!sim.exceeded).then_some(sim.lost)
    }

    /// The particles of `it` re-simulated from its nominal, by the chord method first when
    /// `chord` (with the linearization's node Jacobians) or by full Newton.
    fn simulate_iterate(
        &self,
        it: &mut Iterate,
        reference: &Reference,
        chord: bool,
        floor: Option<MeritFloor>,
        worker: Option<&Worker>,
    ) -> Simulated {
        let n1 = self.dims.horizon + 1;
        let (nominal, particles) = it.x.split_at_mut(n1);
        let sim = ParticleSim {
            nominal,
            u: &it.u,
            reference,
            s0: it.s0,
            ds: self.settings.ds_m,
            chord: chord.then_some(self.chord_inv.as_slice()),
            floor,
            exceeded: AtomicBool::new(false),
        };
        self.simulate_split(&sim, particles, None, worker)
    }

    /// All particles' re-simulation into `particles` (every particle chain, in order), the
    /// second half on `worker` when given.
    fn simulate_split(
        &self,
        sim: &ParticleSim<'_>,
        particles: &mut [[f64; NX]],
        cache: Option<CacheSlices<'_>>,
        worker: Option<&Worker>,
    ) -> Simulated {
        let (n1, m) = (self.dims.horizon + 1, self.dims.particles);
        match worker {
            Some(w) if m >= 2 => {
                let h = m / 2;
                let (xa, xb) = particles.split_at_mut(h * n1);
                let (ca, cb) = match cache {
                    Some((lin, slopes, fresh)) => {
                        let (la, lb) = lin.split_at_mut(h * n1);
                        let (sa, sb) = slopes.split_at_mut(h * n1);
                        let (fa, fb) = fresh.split_at_mut(h * n1);
                        (Some((la, sa, fa)), Some((lb, sb, fb)))
                    }
                    None => (None, None),
                };
                let mut b = Simulated::default();
                let a = w.join(
                    || b = self.simulate_range(sim, h + 1..m + 1, xb, cb),
                    || self.simulate_range(sim, 1..h + 1, xa, ca),
                );
                Simulated {
                    lost: a.lost + b.lost,
                    exceeded: a.exceeded || b.exceeded,
                }
            }
            _ => self.simulate_range(sim, 1..m + 1, particles, cache),
        }
    }

    /// Re-simulate particles `i ∈ range` (see [`Ocp::simulate_particles`]) into their chains
    /// `chains` (`range.len()` chains of `N + 1` nodes, in order), writing each simulated
    /// node's linearization and control-saturation slopes into `lin` and `slopes` (same
    /// layout) when given: they are what [`Ocp::linearize`] computes there, so that it need
    /// not compute them again. With `sim.floor`, stops as soon as the merit bound is
    /// exceeded (see [`Ocp::simulate_trial_particles_bounded`]).
    fn simulate_range(
        &self,
        sim: &ParticleSim<'_>,
        range: std::ops::Range<usize>,
        chains: &mut [[f64; NX]],
        mut cache: Option<CacheSlices<'_>>,
    ) -> Simulated {
        let n1 = self.dims.horizon + 1;
        let mut out = Simulated::default();
        let mut merit = sim.floor.map_or(0.0, |f| f.nominal);
        let mut worst = WorstExcesses::default();
        let m_alpha = self.dims.particles as f64 * self.settings.alpha;
        for (j, i) in range.enumerate() {
            if sim.floor.is_some() && sim.exceeded.load(Ordering::Relaxed) {
                out.exceeded = true;
                return out;
            }
            let chain = &mut chains[j * n1..(j + 1) * n1];
            let c = cache.as_mut().map(|(lin, slopes, fresh)| NodeCache {
                lin: &mut lin[j * n1..(j + 1) * n1],
                slopes: &mut slopes[j * n1..(j + 1) * n1],
                fresh: &mut fresh[j * n1..(j + 1) * n1],
            });
            let lost = !self.simulate_particle(i, sim, chain, c);
            out.lost += usize::from(lost);
            if let Some(f) = sim.floor {
                let (part, excess) = self.particle_merit_floor(i, sim, chain, lost, f.nu);
                merit += part;
                worst.insert(excess);
                let sigma = worst.cvar_floor(m_alpha).max(0.0);
                if merit + self.settings.cvar_slack_weight * sigma > f.bound {
                    sim.exceeded.store(true, Ordering::Relaxed);
                    out.exceeded = true;
                    return out;
                }
            }
        }
        out
    }

    /// A lower bound on particle `i`'s part of a trial's merit, its chain simulated into `x`
    /// ([`Ocp::simulate_trial_particles_bounded`]): its cost, as [`Ocp::evaluate`] counts it,
    /// and, when it was `lost`, `ν` times its dynamics defects. Also returns its worst bound
    /// excess `G^i` (see [`Ocp::settle_risk_variables`]). The reference at the nodes is the
    /// linearization's (a trial starts where the iterate does). This repeats `evaluate`'s
    /// terms for one chain instead of sharing its loop: `evaluate` sums all chains into the
    /// one merit the plans depend on, bit for bit, and a bound needs neither its order nor
    /// its rows.
    fn particle_merit_floor(
        &self,
        i: usize,
        sim: &ParticleSim<'_>,
        x: &[[f64; NX]],
        lost: bool,
        nu: f64,
    ) -> (f64, f64) {
        let n = self.dims.horizon;
        let w = &self.settings.weights;
        let chain_w = 1.0 / (1 + self.dims.particles) as f64;
        let mut cost = 0.0;
        let mut excess = f64::NEG_INFINITY;
        for (k, (xk, rf)) in x.iter().zip(&self.refs).enumerate() {
            if k < n {
                for r in 0..NX {
                    cost += chain_w * w.q[r] * (xk[r] - rf.x[r]).powi(2);
                }
            }
            if k > 0 {
                let (mid, half) = mid_half(rf);
                excess = excess.max((xk[ix::E] - mid).abs() - half);
            }
        }
        cost += chain_w * w.time * x[n][ix::T];
        if !lost {
            return (cost, excess);
        }
        let mut defects = 0.0;
        let mut xp_prev = [0.0; NX];
        for k in 0..=n {
            let (u, _) = self.particle_control(i, k, &x[k], sim);
            let xp =
                vehicle::path_derivative(&self.veh, &x[k], &u, &self.theta[i], self.refs[k].kappa);
            if k > 0 {
                let d = self.scaled_defects(&x[k - 1], &x[k], &xp_prev, &xp);
                defects += d.iter().map(|v| v.abs()).sum::<f64>();
            }
            xp_prev = xp;
        }
        (cost + nu * defects, excess)
    }

    /// The trapezoidal defects `(x_k − x_{k−1} − Δs/2 (x'_{k−1} + x'_k)) / scale` of one
    /// interval [1], as the merit counts them.
    fn scaled_defects(
        &self,
        x_prev: &[f64; NX],
        x: &[f64; NX],
        xp_prev: &[f64; NX],
        xp: &[f64; NX],
    ) -> [f64; NX] {
        let ds = self.settings.ds_m;
        std::array::from_fn(|r| {
            (x[r] - x_prev[r] - 0.5 * ds * (xp_prev[r] + xp[r])) / self.scale.x[r]
        })
    }

    /// One particle's re-simulation ([`Ocp::simulate_particles`]) into its chain `x`.
    /// Returns whether it reached the end of the horizon.
    fn simulate_particle(
        &self,
        i: usize,
        sim: &ParticleSim<'_>,
        x: &mut [[f64; NX]],
        mut cache: Option<NodeCache<'_>>,
    ) -> bool {
        let n = self.dims.horizon;
        let theta = self.theta[i];
        if let Some(c) = cache.as_mut() {
            c.fresh.iter_mut().for_each(|f| *f = false);
        }
        let (u0, _) = self.particle_control(i, 0, &x[0], sim);
        let mut xp_k = vehicle::path_derivative(&self.veh, &x[0], &u0, &theta, sim.kappa(0));
        for k in 0..n {
            let kappa = sim.kappa(k + 1);
            let x_k = x[k];
            // Predictor: the particle's own guess or the nominal's increment from the
            // particle's node k, whichever leaves the smaller residual.
            let (xn_k, xn_k1) = (sim.nominal[k], sim.nominal[k + 1]);
            let follow: [f64; NX] = std::array::from_fn(|r| x_k[r] + xn_k1[r] - xn_k[r]);
            // An own guess that already solves the interval (the accepted line-search trial,
            // re-simulated at the next iteration) is kept without trying the other.
            let own = x[k + 1];
            let e_own = self.interval_eval(i, k, sim, &x_k, &xp_k, &own, kappa);
            let start = if e_own.worst < NEWTON_TOL {
                e_own
            } else {
                let e_follow = self.interval_eval(i, k, sim, &x_k, &xp_k, &follow, kappa);
                if e_own.worst < e_follow.worst {
                    e_own
                } else {
                    x[k + 1] = follow;
                    e_follow
                }
            };
            let node = cache.as_mut().map(|c| {
                c.fresh[k + 1] = true;
                (&mut c.lin[k + 1], &mut c.slopes[k + 1])
            });
            let chord = sim.chord.map(|invs| &invs[self.dims.node(i, k + 1)]);
            let solved = match chord {
                Some(c) if node.is_none() => {
                    // Full Newton restarts from the predictor, not from where the chord
                    // stalled: a sliding particle's implicit interval can have more than one
                    // root, and the chord's path can lead towards another.
                    let guess = x[k + 1];
                    self.chord_interval(i, k, sim, &x_k, &xp_k, &mut x[k + 1], kappa, c, start)
                        .or_else(|| {
                            x[k + 1] = guess;
                            self.solve_interval(i, k, sim, &x_k, &xp_k, &mut x[k + 1], kappa, None)
                        })
                }
                _ => self.solve_interval(i, k, sim, &x_k, &xp_k, &mut x[k + 1], kappa, node),
            };
            match solved {
                Some(xp) if particle_in_model_range(&x[k + 1]) => xp_k = xp,
                _ => {
                    // Lost: from its last good node on, carry it along with the
                    // nominal, so that the QP never sees the diverged Newton iterate.
                    for j in k + 1..=n {
                        let xn_j = sim.nominal[j];
                        x[j] = std::array::from_fn(|r| x_k[r] + xn_j[r] - xn_k[r]);
                    }
                    if let Some(c) = cache.as_mut() {
                        c.fresh[k + 1..].iter_mut().for_each(|f| *f = false);
                    }
                    return false;
                }
            }
        }
        true
    }

    /// Particle `i`'s control at node `k` in state `x` along the nominal of `sim`, and its
    /// saturation slopes (what [`Ocp::chain_control_and_slope`] computes).
    fn particle_control(
        &self,
        i: usize,
        k: usize,
        x: &[f64; NX],
        sim: &ParticleSim<'_>,
    ) -> ([f64; NU], [f64; NU]) {
        self.feedback_control(i, k, x, &sim.nominal[k], &sim.u[k])
    }

    /// `sat(u − K^i_k (x − x̄))` and its saturation slopes.
    fn feedback_control(
        &self,
        i: usize,
        k: usize,
        xi: &[f64; NX],
        xn: &[f64; NX],
        u: &[f64; NU],
    ) -> ([f64; NU], [f64; NU]) {
        let g = self.gain(i, k);
        let mut out = *u;
        for (r, o) in out.iter_mut().enumerate() {
            for c in 0..NX {
                *o -= g[(r, c)] * (xi[c] - xn[c]);
            }
        }
        let (lo, hi) = (self.limits.lower(), self.limits.upper());
        let mut slope = [1.0; NU];
        for r in 0..NU {
            let band = SATURATION_BAND * (hi[r] - lo[r]);
            (out[r], slope[r]) = soft_clamp(out[r], lo[r], hi[r], band);
        }
        (out, slope)
    }

    /// Particle `i`'s interval `k` evaluated at `x_{k+1} = x` (see [`IntervalEval`]).
    #[allow(clippy::too_many_arguments)]
    fn interval_eval(
        &self,
        i: usize,
        k: usize,
        sim: &ParticleSim<'_>,
        x_k: &[f64; NX],
        xp_k: &[f64; NX],
        x: &[f64; NX],
        kappa: f64,
    ) -> IntervalEval {
        let (u, _) = self.particle_control(i, k + 1, x, sim);
        let xp = vehicle::path_derivative(&self.veh, x, &u, &self.theta[i], kappa);
        self.trapezoid_residual(x_k, xp_k, x, xp)
    }

    /// The trapezoidal residual of an interval from `(x_k, x'_k)` to `(x, x')`.
    fn trapezoid_residual(
        &self,
        x_k: &[f64; NX],
        xp_k: &[f64; NX],
        x: &[f64; NX],
        xp: [f64; NX],
    ) -> IntervalEval {
        let h = 0.5 * self.settings.ds_m;
        let f = VecX::from_fn(|r, _| x[r] - x_k[r] - h * (xp_k[r] + xp[r]));
        let worst = (0..NX).fold(0.0_f64, |a, r| a.max((f[r] / self.scale.x[r]).abs()));
        IntervalEval {
            f,
            xp,
            worst: if worst.is_finite() {
                worst
            } else {
                f64::INFINITY
            },
        }
    }

    /// Solve particle `i`'s trapezoidal interval `k` for `x_{k+1}` (in `x`, from the guess
    /// it holds) by damped Newton: the wheel-slip dynamics are stiff and the tire saturates,
    /// so a full step can overshoot into a spinning wheel; the step is halved until the
    /// residual falls. Returns `x'_{k+1}`, or `None` when Newton does not converge. With
    /// `node`, the solution's node linearization and saturation slopes are written there.
    #[allow(clippy::too_many_arguments)]
    fn solve_interval(
        &self,
        i: usize,
        k: usize,
        sim: &ParticleSim<'_>,
        x_k: &[f64; NX],
        xp_k: &[f64; NX],
        x: &mut [f64; NX],
        kappa: f64,
        node: Option<(&mut NodeLinearization, &mut [f64; NU])>,
    ) -> Option<[f64; NX]> {
        let h = 0.5 * self.settings.ds_m;
        let theta = self.theta[i];
        for _ in 0..16 {
            let (u, slope) = self.particle_control(i, k + 1, x, sim);
            let lin = trapezoid::linearize_node(&self.veh, x, &u, &theta, kappa);
            let IntervalEval { f, worst, .. } =
                self.trapezoid_residual(x_k, xp_k, x, lin.xp.into());
            if !worst.is_finite() {
                return None;
            }
            if worst < NEWTON_TOL {
                if let Some((out, out_slope)) = node {
                    (*out, *out_slope) = (lin, slope);
                }
                return Some(lin.xp.into());
            }
            // ∂f/∂x_{k+1} with u_{k+1} = sat(ū − K (x − x̄)).
            let d = nalgebra::Matrix3::from_diagonal(&VecU::from(slope));
            let jac = MatXX::identity() - (lin.dx() - lin.du() * d * self.gain(i, k + 1)) * h;
            let step = Lu::new(&jac).solve(&f)?;
            let x0 = *x;
            let mut t = 1.0;
            loop {
                *x = std::array::from_fn(|r| x0[r] - t * step[r]);
                let r = self.interval_eval(i, k, sim, x_k, xp_k, x, kappa).worst;
                if r < worst || t < 1.0 / 16.0 {
                    break;
                }
                t *= 0.5;
            }
        }
        None
    }

    /// The chord method's iteration matrix `I − Δs/2 (A − B D K)` of particle `i` at node
    /// `k` for its node linearization `lin` and saturation slopes `slope`, inverted (`None`
    /// if it is singular or its inverse not finite).
    fn chord_inv(
        &self,
        i: usize,
        k: usize,
        lin: &NodeLinearization,
        slope: &[f64; NU],
    ) -> ChordInverse {
        let h = 0.5 * self.settings.ds_m;
        let d = nalgebra::Matrix3::from_diagonal(&VecU::from(*slope));
        let jac = MatXX::identity() - (lin.dx() - lin.du() * d * self.gain(i, k)) * h;
        block8::inverse(self.isa, &jac).filter(|m| m.iter().all(|v| v.is_finite()))
    }

    /// Solve particle `i`'s interval `k` as [`Ocp::solve_interval`] does, by the chord
    /// method from `start` (the interval evaluated at the guess in `x`) with the inverted
    /// iteration matrix `inv` ([`Ocp::chord_inv`] at a node linearization near the solution).
    /// Returns `None` as soon as an iteration shrinks the residual by less than the factor
    /// `RATE`, or after `ITERATIONS`: the caller then solves the interval by full Newton.
    #[allow(clippy::too_many_arguments)]
    fn chord_interval(
        &self,
        i: usize,
        k: usize,
        sim: &ParticleSim<'_>,
        x_k: &[f64; NX],
        xp_k: &[f64; NX],
        x: &mut [f64; NX],
        kappa: f64,
        inv: &ChordInverse,
        start: IntervalEval,
    ) -> Option<[f64; NX]> {
        const ITERATIONS: usize = 12;
        // A chord iteration costs about a fifth of a Newton iteration (no derivatives, no
        // factorization): contracting by less than this, it no longer pays.
        const RATE: f64 = 0.8;
        let mut e = start;
        for _ in 0..ITERATIONS {
            if e.worst < NEWTON_TOL {
                return Some(e.xp);
            }
            if !e.worst.is_finite() {
                return None;
            }
            let step = block8::mul(self.isa, inv.as_ref()?, &e.f);
            let x0 = *x;
            *x = std::array::from_fn(|r| x0[r] - step[r]);
            let next = self.interval_eval(i, k, sim, x_k, xp_k, x, kappa);
            if next.worst >= RATE * e.worst {
                *x = x0;
                return None;
            }
            e = next;
        }
        None
    }

    /// What the SQP does at the start of an iteration with particle shooting, in one pass:
    /// [`Ocp::simulate_particles`], [`Ocp::settle_risk_variables`] and [`Ocp::linearize`].
    /// The simulation's Newton iterations end with the node linearization at each solution,
    /// which is what `linearize` needs there, so the particles' nodes are linearized once.
    /// Returns the number of particles lost (as `simulate_particles`).
    pub fn shoot_and_linearize(
        &mut self,
        it: &mut Iterate,
        reference: &Reference,
        qp: &mut MpcQp,
        worker: Option<&Worker>,
    ) -> usize {
        let n1 = self.dims.horizon + 1;
        // Out of `self` while `self` simulates (no allocation: `take` leaves empty vectors).
        let mut nodes = std::mem::take(&mut self.nodes);
        let mut slopes = std::mem::take(&mut self.slopes);
        let mut fresh = std::mem::take(&mut self.fresh);
        let (nominal, particles) = it.x.split_at_mut(n1);
        let sim = ParticleSim {
            nominal,
            u: &it.u,
            reference,
            s0: it.s0,
            ds: self.settings.ds_m,
            chord: None,
            floor: None,
            exceeded: AtomicBool::new(false),
        };
        let cache = (&mut nodes[n1..], &mut slopes[n1..], &mut fresh[n1..]);
        let lost = self
            .simulate_split(&sim, particles, Some(cache), worker)
            .lost;
        self.nodes = nodes;
        self.slopes = slopes;
        self.fresh = fresh;
        self.settle_risk_variables(it, reference);
        self.linearize_on(it, reference, qp, worker);
        lost
    }

    /// Set the risk variables to their best values for the particles as they are: with
    /// `G^i = max_k g_k(x^i_k)` each particle's worst bound excess, `ξ` minimizes
    /// `Mα ξ + Σ max(0, G^i − ξ)` (a breakpoint `G^j`: the function is convex, piecewise
    /// linear, falling before the `⌈Mα⌉`-th largest `G` and rising after it), `y^i = max(0,
    /// G^i − ξ)`, and the elastic slack `σ` takes what is left, so that every CVaR row holds.
    /// `σ` is then `max(0, Mα · CVaR_α(G))`, the sample CVaR of paper eq. 6 computed
    /// directly. Without particles nothing changes. Allocates nothing (`O(M²)` for the
    /// breakpoint search, a few µs at M = 100).
    pub fn settle_risk_variables(&self, it: &mut Iterate, reference: &Reference) {
        let (n, m) = (self.dims.horizon, self.dims.particles);
        if m == 0 {
            return;
        }
        for i in 1..=m {
            let mut worst = f64::NEG_INFINITY;
            for k in 1..=n {
                let (mid, half) = mid_half(&reference.at(self.s_node(it.s0, k)));
                let e = it.x[self.dims.node(i, k)][ix::E];
                worst = worst.max((e - mid).abs() - half);
            }
            it.y[i - 1] = worst;
        }
        let m_alpha = m as f64 * self.settings.alpha;
        let h =
            |xi: f64, g: &[f64]| m_alpha * xi + g.iter().map(|gi| (gi - xi).max(0.0)).sum::<f64>();
        let xi =
            it.y.iter()
                .copied()
                .min_by(|a, b| h(*a, &it.y).total_cmp(&h(*b, &it.y)))
                .unwrap_or(0.0);
        for y in &mut it.y {
            *y = (*y - xi).max(0.0);
        }
        it.xi = xi;
        let excess = m_alpha * xi + it.y.iter().sum::<f64>();
        it.sigma = if self.settings.cvar_slack_weight > 0.0 {
            excess.max(0.0)
        } else {
            0.0
        };
    }

    /// Linearize at `it` and write every value of `qp` (its dimensions must be `self.dims()`).
    pub fn linearize(&mut self, it: &Iterate, reference: &Reference, qp: &mut MpcQp) {
        self.linearize_on(it, reference, qp, None);
    }

    /// [`Ocp::linearize`], the second half of the chains on `worker` when given (the result
    /// is the same).
    pub fn linearize_on(
        &mut self,
        it: &Iterate,
        reference: &Reference,
        qp: &mut MpcQp,
        worker: Option<&Worker>,
    ) {
        debug_assert_eq!(qp.dims, self.dims);
        let (n, m) = (self.dims.horizon, self.dims.particles);
        let n1 = n + 1;
        for k in 0..=n {
            self.refs[k] = reference.at(self.s_node(it.s0, k));
        }
        let mut nodes = std::mem::take(&mut self.nodes);
        let mut slopes = std::mem::take(&mut self.slopes);
        let mut fresh = std::mem::take(&mut self.fresh);
        let mut invs = std::mem::take(&mut self.chord_inv);
        let this = &*self;
        match worker {
            Some(w) if m >= 2 => {
                // The nominal chain and the first half of the particles here.
                let c = 1 + m / 2;
                let (na, nb) = nodes.split_at_mut(c * n1);
                let (sa, sb) = slopes.split_at_mut(c * n1);
                let (fa, fb) = fresh.split_at_mut(c * n1);
                let (la, lb) = invs.split_at_mut(c * n1);
                let (da, db) = qp.dynamics.split_at_mut(c * n);
                w.join(
                    || this.linearize_chains(it, c..m + 1, (nb, sb, fb), lb, db),
                    || this.linearize_chains(it, 0..c, (na, sa, fa), la, da),
                );
            }
            _ => this.linearize_chains(
                it,
                0..m + 1,
                (&mut nodes, &mut slopes, &mut fresh),
                &mut invs,
                &mut qp.dynamics,
            ),
        }
        self.nodes = nodes;
        self.slopes = slopes;
        self.fresh = fresh;
        self.chord_inv = invs;
        self.fill_cost(it, qp);
        self.fill_bounds(it, qp);
        self.fill_cvar(it, qp);
        if self.dims.initial == InitialNode::Periodic {
            let (x0, xn) = (&it.x[self.dims.node(0, 0)], &it.x[self.dims.node(0, n)]);
            for r in 0..NX {
                qp.link_x[r] = if r == ix::T { -x0[r] } else { -(xn[r] - x0[r]) } / self.scale.x[r];
            }
            for r in 0..NU {
                qp.link_u[r] = -(it.u[n][r] - it.u[0][r]) / self.scale.u[r];
            }
        }
    }

    /// After node 0 of every chain moved (the state ticked on differs a little from the one
    /// `qp` was linearized at), rewrite what depends on it: the right-hand sides of every
    /// chain's interval 0. Node 0 is fixed in the QP (`Δx_0 = 0`, `Δū_0 = 0`), so its
    /// Jacobians enter nothing, and the other nodes, the controls and the risk variables are
    /// where they were: `qp` is then what [`Ocp::linearize_on`] gives at `it`, without the
    /// particles re-simulated from the new node 0 (their interval-0 defects stay in the QP).
    /// `2 (1 + M)` model evaluations; allocates nothing.
    pub fn linearize_initial_intervals(&self, it: &Iterate, reference: &Reference, qp: &mut MpcQp) {
        debug_assert_eq!(qp.dims, self.dims);
        let (k0, k1) = (self.s_node(it.s0, 0), self.s_node(it.s0, 1));
        let (kappa0, kappa1) = (reference.kappa(k0), reference.kappa(k1));
        for i in 0..=self.dims.particles {
            let (a, b) = (&it.x[self.dims.node(i, 0)], &it.x[self.dims.node(i, 1)]);
            let (u0, u1) = (self.chain_control(it, i, 0), self.chain_control(it, i, 1));
            let xp0 = vehicle::path_derivative(&self.veh, a, &u0, &self.theta[i], kappa0);
            let xp1 = vehicle::path_derivative(&self.veh, b, &u1, &self.theta[i], kappa1);
            let f = trapezoid::residual_from_nodes(
                self.settings.ds_m,
                a,
                b,
                &VecX::from(xp0),
                &VecX::from(xp1),
            );
            qp.dynamics[self.dims.interval(i, 0)].rhs =
                -VecX::from_fn(|r, _| (1.0 / self.scale.x[r]) * f[r]);
        }
    }

    /// The node linearizations (except those the particle simulation left fresh) and the
    /// dynamics blocks of chains `range`, into `cache` and `blocks` (the range's part of
    /// `nodes`/`slopes`/`fresh` and of `qp.dynamics`). `self.refs` must be current.
    fn linearize_chains(
        &self,
        it: &Iterate,
        range: std::ops::Range<usize>,
        cache: CacheSlices<'_>,
        chord_inv: &mut [ChordInverse],
        blocks: &mut [DynBlock],
    ) {
        let n = self.dims.horizon;
        let n1 = n + 1;
        let (nodes, slopes, fresh) = cache;
        for (j, i) in range.clone().enumerate() {
            for k in 0..=n {
                let l = j * n1 + k;
                if !std::mem::take(&mut fresh[l]) {
                    let (u, slope) = self.chain_control_and_slope(it, i, k);
                    slopes[l] = slope;
                    nodes[l] = trapezoid::linearize_node(
                        &self.veh,
                        &it.x[self.dims.node(i, k)],
                        &u,
                        &self.theta[i],
                        self.refs[k].kappa,
                    );
                }
                if i > 0 && k > 0 {
                    chord_inv[l] = self.chord_inv(i, k, &nodes[l], &slopes[l]);
                }
            }
        }
        let ds = self.settings.ds_m;
        // The scalings are diagonal: `diag(row) · M · diag(col)` entry by entry, which is what
        // the dense products compute (their other terms are exact zeros) at a tenth of the work.
        let (sx, su) = (self.scale.x, self.scale.u);
        let row = self.scale.x.map(|v| 1.0 / v);
        let xx = |m: &MatXX| MatXX::from_fn(|r, c| row[r] * m[(r, c)] * sx[c]);
        let xu = |m: &MatXU| MatXU::from_fn(|r, c| row[r] * m[(r, c)] * su[c]);
        for (j, i) in range.enumerate() {
            for k in 0..n {
                let (a_idx, b_idx) = (self.dims.node(i, k), self.dims.node(i, k + 1));
                let (a_l, b_l) = (j * n1 + k, j * n1 + k + 1);
                let lin = trapezoid::interval_from_nodes(
                    ds,
                    &it.x[a_idx],
                    &it.x[b_idx],
                    &nodes[a_l],
                    &nodes[b_l],
                );
                let blk = &mut blocks[j * n + k];
                // Through a clamped control the chain does not feel ū or the feedback.
                let sat = |m: &MatXU, l: usize| MatXU::from_fn(|r, c| m[(r, c)] * slopes[l][c]);
                let du_k = sat(&lin.du_k, a_l);
                let du_k1 = sat(&lin.du_k1, b_l);
                if i == 0 {
                    blk.a = xx(&lin.dx_k);
                    blk.c = xx(&lin.dx_k1);
                    blk.bn = MatXX::zeros();
                    blk.dn = MatXX::zeros();
                } else {
                    // Δu^i = Δū − K (Δx^i − Δx̄): the feedback folds into the state blocks.
                    let bk: MatXX = du_k * self.gain(i, k);
                    let dk: MatXX = du_k1 * self.gain(i, k + 1);
                    blk.a = xx(&(lin.dx_k - bk));
                    blk.c = xx(&(lin.dx_k1 - dk));
                    blk.bn = xx(&bk);
                    blk.dn = xx(&dk);
                }
                blk.b = xu(&du_k);
                blk.d = xu(&du_k1);
                blk.rhs = -VecX::from_fn(|r, _| row[r] * lin.f[r]);
            }
        }
    }

    fn fill_cost(&self, it: &Iterate, qp: &mut MpcQp) {
        let (n, m) = (self.dims.horizon, self.dims.particles);
        let w = &self.settings.weights;
        let (sx, su) = (&self.scale.x, &self.scale.u);
        let rho = self.settings.proximal;
        let chain_w = 1.0 / (1 + m) as f64;
        for i in 0..=m {
            for k in 0..=n {
                let idx = self.dims.node(i, k);
                let x = &it.x[idx];
                let (h, g) = (&mut qp.hx[idx], &mut qp.gx[idx]);
                for r in 0..NX {
                    let (hq, gq) = if k < n {
                        let d = x[r] - self.refs[k].x[r];
                        (2.0 * w.q[r] * sx[r] * sx[r], 2.0 * w.q[r] * sx[r] * d)
                    } else {
                        (0.0, 0.0)
                    };
                    h[r] = chain_w * hq + rho;
                    g[r] = chain_w * gq;
                }
                if k == n {
                    g[ix::T] += chain_w * w.time * sx[ix::T];
                }
            }
        }
        let c_w = 2.0 / (self.settings.ds_m * self.settings.ds_m);
        for k in 0..=n {
            qp.hu[k] = VecU::repeat(rho);
            qp.gu[k] = VecU::zeros();
        }
        for k in 0..n {
            let (u, u1) = (&it.u[k], &it.u[k + 1]);
            for r in 0..NU {
                let s2 = su[r] * su[r];
                qp.hu[k][r] += 2.0 * w.r[r] * s2;
                qp.gu[k][r] += 2.0 * w.r[r] * su[r] * (u[r] - self.refs[k].u[r]);
                let cw = c_w * w.w[r];
                qp.hu[k][r] += cw * s2;
                qp.hu[k + 1][r] += cw * s2;
                qp.hu_next[k][r] = -cw * s2;
                let d = cw * su[r] * (u[r] - u1[r]);
                qp.gu[k][r] += d;
                qp.gu[k + 1][r] -= d;
            }
        }
        qp.h_xi = rho;
        qp.h_node_slack = rho;
        qp.g_xi = 0.0;
        qp.h_y = rho;
        qp.g_y.iter_mut().for_each(|g| *g = 0.0);
    }

    fn fill_bounds(&mut self, it: &Iterate, qp: &mut MpcQp) {
        let n = self.dims.horizon;
        let (lo, hi) = (self.limits.lower(), self.limits.upper());
        let (sx, su) = (self.scale.x, self.scale.u);
        for k in 1..=n {
            for r in 0..NU {
                qp.u_lo[k - 1][r] = (lo[r] - it.u[k][r]) / su[r];
                qp.u_hi[k - 1][r] = (hi[r] - it.u[k][r]) / su[r];
            }
            let x = it.x[self.dims.node(0, k)];
            let e_row = &mut qp.node_rows[self.dims.node_row(k, 0)];
            e_row.cx = VecX::zeros();
            e_row.cx[ix::E] = sx[ix::E];
            e_row.cu = VecU::zeros();
            // Soft bounds: `e_min − s ≤ e ≤ e_max + s`, in step form around the iterate. Hard
            // bounds ignore the slack (it is not a variable of theirs).
            let soft = self.settings.track_slack_weight > 0.0;
            let slack = if soft {
                it.node_slack[self.dims.node_row(k, 0)]
            } else {
                0.0
            };
            e_row.lo = self.refs[k].e_min - slack - x[ix::E];
            e_row.hi = self.refs[k].e_max + slack - x[ix::E];
            e_row.soft_weight = self.settings.track_slack_weight;
            e_row.slack_lo = -slack;
        }
        if !self.settings.adhesion {
            return;
        }
        // Normalize by the static sliding threshold so the rows are O(1).
        let th = self.theta[0];
        let norm = self.adhesion_norm();
        for k in 0..=n {
            let x = it.x[self.dims.node(0, k)];
            let u = it.u[k];
            self.base_x[k] = x;
            self.base_u[k] = u;
            let xd: [Dz; NX] = std::array::from_fn(|j| Dz::from_re(x[j]).derivative(j));
            let ud: [Dz; NU] = std::array::from_fn(|j| Dz::from_re(u[j]).derivative(NX + j));
            let g = vehicle::adhesion(&self.veh, &xd, &ud, &th);
            for axle in 0..2 {
                let grad = g[axle].eps.0.map(|v| v.into()).unwrap_or([0.0; NX + NU]);
                self.adhesion[k][axle] = (g[axle].re / norm[axle], grad.map(|v| v / norm[axle]));
            }
        }
        for k in 1..=n {
            for axle in 0..2 {
                let (g, grad) = self.adhesion[k][axle];
                let r = &mut qp.node_rows[self.dims.node_row(k, 1 + axle)];
                *r = NodeRow {
                    cx: VecX::from_fn(|j, _| grad[j] * sx[j]),
                    cu: VecU::from_fn(|j, _| grad[NX + j] * su[j]),
                    lo: f64::NEG_INFINITY,
                    hi: -g,
                    soft_weight: 0.0,
                    slack_lo: 0.0,
                };
            }
        }
    }

    fn fill_cvar(&self, it: &Iterate, qp: &mut MpcQp) {
        let (n, m) = (self.dims.horizon, self.dims.particles);
        let Some(cv) = qp.cvar.as_mut() else { return };
        cv.m_alpha = m as f64 * self.settings.alpha;
        cv.e_index = ix::E;
        let mut sum = cv.m_alpha * it.xi;
        for i in 1..=m {
            let y = it.y[i - 1];
            sum += y;
            cv.y_lo[i - 1] = -y;
            for k in 1..=n {
                let e = it.x[self.dims.node(i, k)][ix::E];
                let (mid, half) = mid_half(&self.refs[k]);
                let j = self.dims.cvar(i, k);
                cv.b_plus[j] = -((e - mid) - half - it.xi - y);
                cv.b_minus[j] = -(-(e - mid) - half - it.xi - y);
            }
        }
        let elastic = self.settings.cvar_slack_weight > 0.0;
        cv.slack_weight = self.settings.cvar_slack_weight;
        cv.sigma_lo = -it.sigma;
        cv.h_sigma = self.settings.proximal;
        cv.b_sum = -(sum - if elastic { it.sigma } else { 0.0 });
    }

    /// The scaled dynamics residuals of every chain's intervals, `out[dims.interval(i, k)]`
    /// (what the QP's dynamics rows linearize).
    pub fn residuals(&self, it: &Iterate, reference: &Reference, out: &mut [VecX]) {
        let (n, m) = (self.dims.horizon, self.dims.particles);
        let ds = self.settings.ds_m;
        for i in 0..=m {
            let mut xp_prev = [0.0; NX];
            for k in 0..=n {
                let kappa = reference.kappa(self.s_node(it.s0, k));
                let x = &it.x[self.dims.node(i, k)];
                let u = self.chain_control(it, i, k);
                let xp = vehicle::path_derivative(&self.veh, x, &u, &self.theta[i], kappa);
                if k > 0 {
                    let xk = &it.x[self.dims.node(i, k - 1)];
                    let f = &mut out[self.dims.interval(i, k - 1)];
                    for r in 0..NX {
                        f[r] = (x[r] - xk[r] - 0.5 * ds * (xp_prev[r] + xp[r])) / self.scale.x[r];
                    }
                }
                xp_prev = xp;
            }
        }
    }

    /// Cost and constraint violation of `it` (the merit function's parts), with `reference`.
    /// Evaluates the model once per node; allocates nothing.
    pub fn evaluate(&self, it: &Iterate, reference: &Reference) -> Evaluation {
        self.evaluate_parts(it, reference, true)
    }

    /// [`Ocp::evaluate`], or without `particles` only its parts that do not involve them:
    /// the nominal chain, the controls and the nominal's rows.
    fn evaluate_parts(&self, it: &Iterate, reference: &Reference, particles: bool) -> Evaluation {
        let (n, m) = (self.dims.horizon, self.dims.particles);
        let w = &self.settings.weights;
        let ds = self.settings.ds_m;
        let chain_w = 1.0 / (1 + m) as f64;
        let mut ev = Evaluation::default();
        let add_violation = |v: f64, defect: bool, ev: &mut Evaluation| {
            let v = v.max(0.0);
            ev.violation += v;
            if defect {
                ev.max_defect = ev.max_defect.max(v);
            } else {
                ev.max_infeasibility = ev.max_infeasibility.max(v);
            }
        };
        let chains = if particles { m } else { 0 };
        for i in 0..=chains {
            let mut xp_prev = [0.0; NX];
            for k in 0..=n {
                let s = self.s_node(it.s0, k);
                let rf = reference.at(s);
                let x = &it.x[self.dims.node(i, k)];
                let u = self.chain_control(it, i, k);
                let xp = vehicle::path_derivative(&self.veh, x, &u, &self.theta[i], rf.kappa);
                if k > 0 {
                    let xk = &it.x[self.dims.node(i, k - 1)];
                    for d in self.scaled_defects(xk, x, &xp_prev, &xp) {
                        add_violation(d.abs(), true, &mut ev);
                    }
                }
                xp_prev = xp;
                if k < n {
                    for r in 0..NX {
                        ev.cost += chain_w * w.q[r] * (x[r] - rf.x[r]).powi(2);
                    }
                } else {
                    ev.cost += chain_w * w.time * x[ix::T];
                }
                if k == 0 {
                    continue;
                }
                if i == 0 {
                    let slack = it.node_slack[self.dims.node_row(k, 0)];
                    let w = self.settings.track_slack_weight;
                    let s = if w > 0.0 { slack } else { 0.0 };
                    add_violation(x[ix::E] - rf.e_max - s, false, &mut ev);
                    add_violation(rf.e_min - s - x[ix::E], false, &mut ev);
                    add_violation(-slack, false, &mut ev);
                    ev.cost += w * s;
                } else {
                    let (mid, half) = mid_half(&rf);
                    let y = it.y[i - 1];
                    let g = (x[ix::E] - mid).abs() - half - it.xi - y;
                    add_violation(g, false, &mut ev);
                }
            }
        }
        for k in 0..n {
            let rf = reference.at(self.s_node(it.s0, k));
            for r in 0..NU {
                ev.cost += w.r[r] * (it.u[k][r] - rf.u[r]).powi(2);
                ev.cost += w.w[r] * (it.u[k][r] - it.u[k + 1][r]).powi(2) / (ds * ds);
            }
        }
        if m > 0 && particles {
            let sum: f64 = it.y.iter().sum();
            let (sigma, w) = (it.sigma, self.settings.cvar_slack_weight);
            let slack = if w > 0.0 { sigma } else { 0.0 };
            add_violation(
                m as f64 * self.settings.alpha * it.xi + sum - slack,
                false,
                &mut ev,
            );
            for &y in &it.y {
                add_violation(-y, false, &mut ev);
            }
            add_violation(-sigma, false, &mut ev);
            ev.cost += w * slack;
        }
        if self.settings.adhesion {
            let norm = self.adhesion_norm();
            for k in 1..=n {
                let idx = self.dims.node(0, k);
                let g = vehicle::adhesion(&self.veh, &it.x[idx], &it.u[k], &self.theta[0]);
                add_violation(g[0] / norm[0], false, &mut ev);
                add_violation(g[1] / norm[1], false, &mut ev);
            }
        }
        if self.dims.initial == InitialNode::Periodic {
            let (x0, xn) = (&it.x[self.dims.node(0, 0)], &it.x[self.dims.node(0, n)]);
            for r in 0..NX {
                let d = if r == ix::T { x0[r] } else { xn[r] - x0[r] };
                add_violation((d / self.scale.x[r]).abs(), true, &mut ev);
            }
            for r in 0..NU {
                add_violation(
                    ((it.u[n][r] - it.u[0][r]) / self.scale.u[r]).abs(),
                    true,
                    &mut ev,
                );
            }
        }
        ev
    }

    /// Second-order correction (Nocedal & Wright §18.3): shift the right-hand sides of the
    /// nonlinear rows of `qp` (linearized at `base`) by their linearization error at `trial`,
    /// `c(trial) − (c(base) + J·(trial − base))`, so that re-solving the same QP gives a step
    /// that also cancels the constraints' curvature. Linear rows (bounds, CVaR, links) are
    /// exact already and stay. Call [`Ocp::linearize`] again before the next iteration.
    pub fn second_order_correction(&self, trial: &Iterate, reference: &Reference, qp: &mut MpcQp) {
        let (n, m) = (self.dims.horizon, self.dims.particles);
        let ds = self.settings.ds_m;
        for i in 0..=m {
            let mut xp_prev = [0.0; NX];
            for k in 0..=n {
                let kappa = reference.kappa(self.s_node(trial.s0, k));
                let x = &trial.x[self.dims.node(i, k)];
                let u = self.chain_control(trial, i, k);
                let xp = vehicle::path_derivative(&self.veh, x, &u, &self.theta[i], kappa);
                if k > 0 {
                    let xk = &trial.x[self.dims.node(i, k - 1)];
                    let blk = &mut qp.dynamics[self.dims.interval(i, k - 1)];
                    for r in 0..NX {
                        // The QP's rows hold J·Δ = rhs = −c(base); at the solved step the
                        // linearization predicts c(base) + J·Δ = 0, so the error is c(trial).
                        let f = x[r] - xk[r] - 0.5 * ds * (xp_prev[r] + xp[r]);
                        blk.rhs[r] -= f / self.scale.x[r];
                    }
                }
                xp_prev = xp;
            }
        }
        if self.settings.adhesion {
            let th = self.theta[0];
            let norm = self.adhesion_norm();
            for k in 1..=n {
                let idx = self.dims.node(0, k);
                let g = vehicle::adhesion(&self.veh, &trial.x[idx], &trial.u[k], &th);
                for axle in 0..2 {
                    let (g0, grad) = self.adhesion[k][axle];
                    // Linear prediction at the trial: g0 + ∇g·(trial − base), in physical units.
                    let row = &mut qp.node_rows[self.dims.node_row(k, 1 + axle)];
                    let mut pred = g0;
                    for j in 0..NX {
                        pred += grad[j] * (trial.x[idx][j] - self.base_x[k][j]);
                    }
                    for j in 0..NU {
                        pred += grad[NX + j] * (trial.u[k][j] - self.base_u[k][j]);
                    }
                    row.hi -= g[axle] / norm[axle] - pred;
                }
            }
        }
    }

    /// `out = it + α · step` (steps in scaled units, as the QP returns them).
    pub fn apply_step(&self, it: &Iterate, sol: &QpSolution, alpha: f64, out: &mut Iterate) {
        out.s0 = it.s0;
        for (j, (o, x)) in out.x.iter_mut().zip(&it.x).enumerate() {
            for r in 0..NX {
                o[r] = x[r] + alpha * self.scale.x[r] * sol.dx[j][r];
            }
        }
        for (k, (o, u)) in out.u.iter_mut().zip(&it.u).enumerate() {
            for r in 0..NU {
                o[r] = u[r] + alpha * self.scale.u[r] * sol.du[k][r];
            }
        }
        out.xi = it.xi + alpha * sol.d_xi;
        out.sigma = it.sigma + alpha * sol.d_sigma;
        for (o, (s, d)) in out
            .node_slack
            .iter_mut()
            .zip(it.node_slack.iter().zip(&sol.d_node_slack))
        {
            *o = s + alpha * d;
        }
        for (o, (y, d)) in out.y.iter_mut().zip(it.y.iter().zip(&sol.d_y)) {
            *o = y + alpha * d;
        }
    }
}

/// Whether a simulated particle is still a car the model describes: finite, moving (the
/// model divides by `v`) and not spun (`|β|, |Δφ| < 1.5 rad`). Wheelspeed is not checked: the
/// model's signed brake torque can drive a locked wheel backwards on low grip (its tire force
/// is saturated then, so the chassis motion stays meaningful).
pub fn particle_in_model_range(x: &[f64; NX]) -> bool {
    x.iter().all(|v| v.is_finite())
        && x[ix::V] >= 1.0
        && x[ix::BETA].abs() < 1.5
        && x[ix::D_PHI].abs() < 1.5
        && x[ix::R].abs() < 5.0
}

/// Width of the smoothing band of the particles' control saturation, as a fraction of each
/// actuator range.
pub const SATURATION_BAND: f64 = 0.01;

/// `u` held within `[lo, hi]`, C¹: the identity more than `band` inside the limits, the
/// limit more than `band` beyond them, and a quadratic blend between. Returns the value and
/// its slope.
pub fn soft_clamp(u: f64, lo: f64, hi: f64, band: f64) -> (f64, f64) {
    let w = band.max(f64::MIN_POSITIVE);
    if u > hi - w {
        if u >= hi + w {
            return (hi, 0.0);
        }
        let d = u - (hi - w);
        return (u - d * d / (4.0 * w), 1.0 - d / (2.0 * w));
    }
    if u < lo + w {
        if u <= lo - w {
            return (lo, 0.0);
        }
        let d = (lo + w) - u;
        return (u + d * d / (4.0 * w), 1.0 - d / (2.0 * w));
    }
    (u, 1.0)
}

/// Midpoint and half-width of the lateral bounds (paper eq. 6).
fn mid_half(rf: &RefPoint) -> (f64, f64) {
    (
        0.5 * (rf.e_max + rf.e_min),
        0.5 * (rf.e_max - rf.e_min).abs(),
    )
}

#[cfg(test)]
mod tests {
    use super::WorstExcesses;

    /// `min_ξ Mα ξ + Σ max(0, G^i − ξ)` over the breakpoints, as `settle_risk_variables`
    /// finds it.
    fn cvar_by_breakpoints(g: &[f64], m_alpha: f64) -> f64 {
        let h = |xi: f64| m_alpha * xi + g.iter().map(|gi| (gi - xi).max(0.0)).sum::<f64>();
        g.iter().map(|&xi| h(xi)).fold(f64::INFINITY, f64::min)
    }

    #[test]
    fn the_cvar_floor_is_the_sample_cvar_of_the_particles_seen_and_bounds_it_for_all() {
        let mut seed = 7u64;
        let mut rnd = move || {
            seed = seed
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (seed >> 11) as f64 / (1u64 << 53) as f64 * 4.0 - 2.0
        };
        for (m, m_alpha) in [(10, 1.0), (10, 0.5), (100, 10.0), (37, 3.7), (40, 40.0)] {
            let g: Vec<f64> = (0..m).map(|_| rnd()).collect();
            let mut worst = WorstExcesses::default();
            for (seen, &gi) in g.iter().enumerate() {
                worst.insert(gi);
                let floor = worst.cvar_floor(m_alpha);
                let all = cvar_by_breakpoints(&g, m_alpha);
                if ((seen + 1) as f64) < m_alpha || m_alpha.ceil() as usize > WorstExcesses::CAP {
                    assert_eq!(floor, f64::NEG_INFINITY, "Mα = {m_alpha}, {seen} seen");
                    continue;
                }
                let exact = cvar_by_breakpoints(&g[..=seen], m_alpha);
                assert!(
                    (floor - exact).abs() <= 1e-12 * exact.abs().max(1.0),
                    "Mα = {m_alpha}, {} seen: {floor} against {exact}",
                    seen + 1
                );
                assert!(floor <= all + 1e-12, "Mα = {m_alpha}: {floor} above {all}");
            }
            // With every particle seen, the floor is the sample CVaR itself.
            if m_alpha.ceil() as usize <= WorstExcesses::CAP {
                let all = cvar_by_breakpoints(&g, m_alpha);
                assert!((worst.cvar_floor(m_alpha) - all).abs() <= 1e-12 * all.abs().max(1.0));
            }
        }
    }
}
