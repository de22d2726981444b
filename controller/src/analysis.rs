//! Trajectory analysis (paper §V, Figs. 4–5): solve an OCP or RA-OCP to convergence from one
//! state, then evaluate the closed-loop particles of that solution under other tire
//! parameters.
//!
//! The solve uses the real-time planner types ([`Rti`] over [`CondensedIpm`], wrapped in
//! [`RiskAverse`] when there are particles), iterated at a fixed state as
//! [`Rti::prime`] does, so the analysed plans are the ones the MPC would start from. The OCP
//! is the `M = 0` case of the same assembler.
//!
//! The evaluation takes a solution's nominal `(x̄, ū)` and runs each `θ^i` under its
//! feedback law `u^i = ū − K^i (x^i − x̄)` (the LQR gains of [`crate::lqr`], the controls
//! saturated as in the RA-OCP), by [`Ocp::simulate_particles`] on an assembler whose particles
//! are the given `θ^i`. For a risk-averse solution evaluated under its own samples this
//! reproduces its particle chains; for an OCP solution it shows what the paper's
//! "closed-loop trajectories" of that plan look like under each `θ^i`.

use model::vehicle::{self, ix};
use model::{ActuatorLimits, NU, NX, TireParams, Vehicle};

use crate::lqr::{self, LqrError, LqrSettings};
use crate::ocp::{Iterate, Ocp, Scaling};
use crate::planner::Planner;
use crate::qp::condensed_ipm::{CondensedIpm, CondensedIpmSettings};
use crate::qp::{SetupError, VecX};
use crate::reference::Reference;
use crate::risk::{RiskAverse, RiskSetupError};
use crate::rti::{PlanStatus, Rti, state_is_plausible};
use crate::settings::{MpcSettings, SettingsError};
use crate::sqp::SqpSettings;

/// Largest scaled interval residual under which a particle's interval counts as simulated
/// (the particle Newton solve stops at 1e-9).
pub const SIMULATED_TOL: f64 = 1e-7;

/// Sideslip beyond which a car has spun out \[rad\] (DESIGN.md §2).
pub const SPIN_OUT_BETA_RAD: f64 = 0.35;

/// Fresh guesses tried for a particle whose simulation stalls in range.
const RETRIES: usize = 4;

/// RK4 sub-steps per interval of the explicit predictor.
const PREDICTOR_SUBSTEPS: usize = 8;

/// Intervals of particle `i` simulated from node 0 on (residual below [`SIMULATED_TOL`]).
fn simulated_intervals(res: &[VecX], dims: &crate::qp::QpDims, i: usize) -> usize {
    (0..dims.horizon)
        .take_while(|&k| {
            let r = res[dims.interval(i, k)].amax();
            r.is_finite() && r < SIMULATED_TOL
        })
        .count()
}

/// Overwrite particle `i`'s nodes after `from` by explicit RK4 integration of its dynamics,
/// the feedback control of each node held over its interval: a guess for the trapezoidal
/// Newton solve that does not depend on the nominal. Stops (holding the last node) when the
/// prediction leaves the model's range.
fn predict(ocp: &Ocp, reference: &Reference, it: &mut Iterate, i: usize, from: usize) {
    let dims = *ocp.dims();
    let (n, ds) = (dims.horizon, ocp.settings().ds_m);
    let theta = *ocp.theta(i);
    let h = ds / PREDICTOR_SUBSTEPS as f64;
    for k in from..n {
        let u = ocp.chain_control(it, i, k);
        let mut x = it.x[dims.node(i, k)];
        let s0 = ocp.s_node(it.s0, k);
        let f = |x: &[f64; NX], s: f64| {
            vehicle::path_derivative(ocp.vehicle(), x, &u, &theta, reference.kappa(s))
        };
        for j in 0..PREDICTOR_SUBSTEPS {
            let s = s0 + j as f64 * h;
            let add = |x: &[f64; NX], d: &[f64; NX], w: f64| -> [f64; NX] {
                std::array::from_fn(|r| x[r] + w * d[r])
            };
            let k1 = f(&x, s);
            let k2 = f(&add(&x, &k1, 0.5 * h), s + 0.5 * h);
            let k3 = f(&add(&x, &k2, 0.5 * h), s + 0.5 * h);
            let k4 = f(&add(&x, &k3, h), s + h);
            x = std::array::from_fn(|r| x[r] + h / 6.0 * (k1[r] + 2.0 * (k2[r] + k3[r]) + k4[r]));
        }
        if !crate::ocp::particle_in_model_range(&x) {
            let last = it.x[dims.node(i, k)];
            for j in k + 1..=n {
                it.x[dims.node(i, j)] = last;
            }
            return;
        }
        it.x[dims.node(i, k + 1)] = x;
    }
}

/// Why an analysis could not be run.
#[derive(Clone, Copy, Debug, PartialEq, thiserror::Error)]
pub enum AnalysisError {
    #[error(transparent)]
    Settings(#[from] SettingsError),
    #[error("setting up the problem: {0}")]
    Setup(#[from] SetupError),
    #[error("computing the particles' LQR gains: {0}")]
    Lqr(#[from] LqrError),
    #[error("setting up the risk-averse planner: {0}")]
    Risk(#[from] RiskSetupError),
    #[error("the start state is not one the model can plan from (non-finite, not moving, or spun)")]
    InvalidState,
    #[error("the iteration limit must be at least 1")]
    NoIterations,
    #[error("the solution's dimensions do not match the problem (horizon {solution} vs {problem})")]
    Horizon { solution: usize, problem: usize },
}

/// What every solve and evaluation of one analysis shares.
#[derive(Clone, Debug)]
pub struct Problem {
    pub veh: Vehicle,
    pub limits: ActuatorLimits,
    /// The reference the MPC plans against (planning bounds `e_min, e_max`).
    pub reference: Reference,
    /// The same reference with the track edges as bounds (margin 0): what "leaving the track"
    /// is measured against.
    pub edges: Reference,
    pub mpc: MpcSettings,
    pub sqp: SqpSettings,
    pub lqr: LqrSettings,
}

/// How a solve ended.
#[derive(Clone, Debug, PartialEq)]
pub struct SolveReport {
    /// Status of the last plan (`Converged` when the SQP met its tolerances).
    pub status: PlanStatus,
    /// SQP iterations run.
    pub iterations: usize,
    /// ∞-norm of the last scaled step taken, `α ‖Δ‖_∞`.
    pub step: f64,
    /// Line-search step length of the last iteration.
    pub alpha: f64,
    /// Largest scaled dynamics defect of the solution.
    pub max_defect: f64,
    /// Particles whose simulation failed at the solution (they spin).
    pub particles_lost: u32,
    /// CVaR auxiliary `ξ` \[m\] (0 for an OCP).
    pub xi: f64,
    /// Elastic slack `σ` of the CVaR constraint \[m\] (0 when the constraint holds).
    pub sigma: f64,
    /// CVaR excesses `y^i` \[m\].
    pub y: Vec<f64>,
    /// Wall time of the solve \[s\].
    pub wall_s: f64,
}

/// A solved problem: the tire parameters it was solved for and its iterate.
#[derive(Clone, Debug)]
pub struct Solution {
    /// `θ` of the nominal chain (θ̄ for the RA-OCP, the assumed θ for an OCP).
    pub nominal: TireParams,
    /// The particles' `θ^i` the problem held (empty for an OCP).
    pub particles: Vec<TireParams>,
    /// The solution: nominal chain first, then the particles, on `s_k = s0 + k Δs`.
    pub iterate: Iterate,
    /// Horizon `N` and node spacing `Δs` \[m\].
    pub horizon: usize,
    pub ds_m: f64,
    pub report: SolveReport,
}

/// One state and control trajectory on the solution's grid.
#[derive(Clone, Debug, PartialEq)]
pub struct Trajectory {
    /// The tire parameters it runs under.
    pub theta: TireParams,
    /// Path position of each node \[m\].
    pub s: Vec<f64>,
    /// States `(r, v, β, ω_r, ΔF_z, e, Δφ, t)` per node (`t` from node 0 \[s\]).
    pub x: Vec<[f64; NX]>,
    /// Controls applied `(δ, τ_comb,r, τ_brakes,f)` per node (the feedback law's, saturated).
    pub u: Vec<[f64; NU]>,
    /// Nodes that satisfy the dynamics from node 0 on (`N + 1` when the whole horizon was
    /// simulated; fewer when the particle spun and its simulation stopped). `s, x, u` are
    /// truncated to these nodes.
    pub simulated_nodes: usize,
    /// How the simulation ended.
    pub end: ParticleEnd,
}

/// How a particle's simulation over the horizon ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ParticleEnd {
    /// Every interval simulated.
    Complete,
    /// The particle spun: its simulation stopped after it passed the spin-out sideslip
    /// ([`SPIN_OUT_BETA_RAD`]) or left the model's range (`|β|` or `|Δφ|` ≥ 1.5 rad, yaw
    /// rate ≥ 5 rad/s, or it stopped).
    Spun,
    /// The interval's Newton solve did not converge from any guess tried, although the
    /// state was still in range.
    NotConverged,
}

impl Trajectory {
    /// Whether the whole horizon was simulated.
    pub fn complete(&self, horizon: usize) -> bool {
        self.simulated_nodes == horizon + 1
    }
}

/// What the table of paper §V reports for one trajectory.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Metrics {
    /// Largest track-bound violation `max_k (|e_k − e_mid,k| − Δe_k)` over nodes `1..` \[m\],
    /// against the track edges: positive leaves the track, negative is the smallest margin.
    pub max_violation_m: f64,
    /// Largest `|β|` \[rad\].
    pub max_abs_beta_rad: f64,
    /// Time at the last simulated node \[s\].
    pub t_final_s: f64,
}

/// A solution's nominal and its particles under the evaluated `θ^i`.
#[derive(Clone, Debug)]
pub struct Evaluation {
    pub nominal: Trajectory,
    pub particles: Vec<Trajectory>,
}

/// The planner for `1 + M` chains on the real-time types.
enum Solver {
    Nominal(Rti<CondensedIpm>),
    RiskAverse(RiskAverse<CondensedIpm>),
}

impl Solver {
    fn planner(&mut self) -> &mut dyn Planner {
        match self {
            Solver::Nominal(r) => r,
            Solver::RiskAverse(r) => r,
        }
    }

    fn rti(&self) -> &Rti<CondensedIpm> {
        match self {
            Solver::Nominal(r) => r,
            Solver::RiskAverse(r) => r.rti(),
        }
    }
}

impl Problem {
    fn ocp(&self, thetas: Vec<TireParams>) -> Result<Ocp, AnalysisError> {
        Ok(Ocp::new(
            self.veh,
            self.limits,
            thetas,
            self.mpc.ocp(),
            Scaling::default(),
        )?)
    }

    /// Solve the OCP (`particles` empty) or RA-OCP for nominal `θ = nominal` from the path
    /// state `state = (r, v, β, ω_r, ΔF_z, e, Δφ, s)` (8th entry: path position \[m\]), with up
    /// to `max_iterations` SQP iterations from the reference, stopping at convergence.
    pub fn solve(
        &self,
        nominal: TireParams,
        particles: &[TireParams],
        state: &[f64; NX],
        max_iterations: usize,
    ) -> Result<Solution, AnalysisError> {
        self.mpc.validate()?;
        if max_iterations == 0 {
            return Err(AnalysisError::NoIterations);
        }
        if !state_is_plausible(state) {
            return Err(AnalysisError::InvalidState);
        }
        let thetas: Vec<TireParams> = std::iter::once(nominal)
            .chain(particles.iter().copied())
            .collect();
        let rti = Rti::new(
            self.ocp(thetas)?,
            self.reference.clone(),
            &CondensedIpmSettings::default(),
            self.sqp,
        )?;
        let mut solver = if particles.is_empty() {
            Solver::Nominal(rti)
        } else {
            let schedules = lqr::gain_schedules(&self.veh, &self.reference, particles, &self.lqr)?;
            Solver::RiskAverse(RiskAverse::new(rti, schedules)?)
        };
        // `prime`, counting: every tick at the same state continues from the last iterate.
        let start = std::time::Instant::now();
        let planner = solver.planner();
        planner.reset();
        let mut iterations = 0;
        for _ in 0..max_iterations {
            iterations += 1;
            let status = planner.tick(state).status;
            if status == PlanStatus::Converged || !status.is_fresh() {
                break;
            }
        }
        let wall_s = start.elapsed().as_secs_f64();
        let rti = solver.rti();
        let (plan, it) = (rti.plan(), rti.iterate());
        Ok(Solution {
            nominal,
            particles: particles.to_vec(),
            iterate: it.clone(),
            horizon: self.mpc.horizon,
            ds_m: self.mpc.ds_m,
            report: SolveReport {
                status: plan.status,
                iterations,
                step: plan.step,
                alpha: plan.alpha,
                max_defect: plan.max_defect,
                particles_lost: plan.particles_lost,
                xi: it.xi,
                sigma: it.sigma,
                y: it.y.clone(),
                wall_s,
            },
        })
    }

    /// The closed-loop particles of `solution` under each of `thetas`: its nominal `(x̄, ū)`
    /// copied into an assembler whose particles are `thetas`, their LQR gains installed for
    /// the solution's horizon, and each particle simulated from the solution's initial state.
    pub fn evaluate(
        &self,
        solution: &Solution,
        thetas: &[TireParams],
    ) -> Result<Evaluation, AnalysisError> {
        if solution.horizon != self.mpc.horizon {
            return Err(AnalysisError::Horizon {
                solution: solution.horizon,
                problem: self.mpc.horizon,
            });
        }
        let all: Vec<TireParams> = std::iter::once(solution.nominal)
            .chain(thetas.iter().copied())
            .collect();
        let mut ocp = self.ocp(all)?;
        let dims = *ocp.dims();
        let (n, src) = (dims.horizon, &solution.iterate);
        let schedules = lqr::gain_schedules(&self.veh, &self.reference, thetas, &self.lqr)?;
        lqr::install(&mut ocp, &schedules, src.s0).map_err(|_| SetupError::Dimension {
            what: "one gain schedule per particle",
        })?;
        let mut it = Iterate::new(&dims);
        it.s0 = src.s0;
        it.u.copy_from_slice(&src.u);
        // First guesses: a particle the solution itself held (same θ) starts from its own
        // chain, the others from a copy of the nominal; node 0 is the initial state.
        for i in 0..dims.chains() {
            let own = (i > 0)
                .then(|| solution.particles.iter().position(|t| *t == thetas[i - 1]))
                .flatten();
            for k in 0..=n {
                it.x[dims.node(i, k)] = match own {
                    Some(j) if k > 0 => src.x[(j + 1) * (n + 1) + k],
                    _ => src.x[k],
                };
            }
        }
        let mut res = vec![VecX::zeros(); dims.chains() * n];
        let mut ends = vec![ParticleEnd::Complete; dims.chains()];
        for attempt in 0..=RETRIES {
            ocp.simulate_particles(&mut it, &self.reference);
            ocp.residuals(&it, &self.reference, &mut res);
            let mut retry = false;
            for i in 1..=dims.particles {
                let done = simulated_intervals(&res, &dims, i);
                let spun =
                    (0..=done).any(|k| it.x[dims.node(i, k)][ix::BETA].abs() > SPIN_OUT_BETA_RAD);
                ends[i] = if done == n {
                    ParticleEnd::Complete
                } else if spun
                    || !crate::ocp::particle_in_model_range(&it.x[dims.node(i, done + 1)])
                {
                    ParticleEnd::Spun
                } else {
                    ParticleEnd::NotConverged
                };
                if ends[i] == ParticleEnd::NotConverged && attempt < RETRIES {
                    // Newton did not converge from the guess (a kink of the model: a wheel
                    // locking, an axle starting to slide). A fresh guess by explicit
                    // integration from the last good node, and again.
                    predict(&ocp, &self.reference, &mut it, i, done);
                    retry = true;
                }
            }
            if !retry {
                break;
            }
        }
        let chain = |i: usize| {
            let simulated = if i == 0 {
                n + 1
            } else {
                1 + simulated_intervals(&res, &dims, i)
            };
            Trajectory {
                theta: *ocp.theta(i),
                s: (0..simulated).map(|k| ocp.s_node(it.s0, k)).collect(),
                x: (0..simulated).map(|k| it.x[dims.node(i, k)]).collect(),
                u: (0..simulated)
                    .map(|k| ocp.chain_control(&it, i, k))
                    .collect(),
                simulated_nodes: simulated,
                end: ends[i],
            }
        };
        Ok(Evaluation {
            nominal: chain(0),
            particles: (1..=dims.particles).map(chain).collect(),
        })
    }

    /// The metrics of `traj` against the track edges.
    pub fn metrics(&self, traj: &Trajectory) -> Metrics {
        metrics(traj, &self.edges)
    }
}

/// The metrics of `traj` against the bounds of `edges` (nodes 1.. for the bound, as the CVaR
/// rows; every node for `|β|`).
pub fn metrics(traj: &Trajectory, edges: &Reference) -> Metrics {
    let mut m = Metrics {
        max_violation_m: f64::NEG_INFINITY,
        max_abs_beta_rad: 0.0,
        t_final_s: traj.x.last().map_or(0.0, |x| x[ix::T]),
    };
    for (k, (s, x)) in traj.s.iter().zip(&traj.x).enumerate() {
        m.max_abs_beta_rad = m.max_abs_beta_rad.max(x[ix::BETA].abs());
        if k > 0 {
            let rf = edges.at(*s);
            let (mid, half) = (0.5 * (rf.e_max + rf.e_min), 0.5 * (rf.e_max - rf.e_min));
            m.max_violation_m = m.max_violation_m.max((x[ix::E] - mid).abs() - half);
        }
    }
    m
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn metrics_measure_the_worst_node_against_the_edges() {
        let n = 8;
        let edges = Reference::new(
            100.0,
            vec![0.0; n],
            vec![[0.0; NX]; n],
            vec![[0.0; NU]; n],
            vec![-2.0; n],
            vec![4.0; n],
        )
        .unwrap();
        let mut x = [[0.0; NX]; 3];
        // Node 0 is outside but not counted (the initial state is given).
        x[0][ix::E] = 10.0;
        x[1][ix::E] = 4.5;
        x[2][ix::E] = -1.0;
        x[1][ix::BETA] = -0.2;
        x[2][ix::T] = 1.5;
        let traj = Trajectory {
            theta: TireParams::new(1.0, 1.0, 1e5, 1e5),
            s: vec![0.0, 3.0, 6.0],
            x: x.to_vec(),
            u: vec![[0.0; NU]; 3],
            simulated_nodes: 3,
            end: ParticleEnd::Complete,
        };
        let m = metrics(&traj, &edges);
        assert!((m.max_violation_m - 0.5).abs() < 1e-12, "{m:?}");
        assert_eq!(m.max_abs_beta_rad, 0.2);
        assert_eq!(m.t_final_s, 1.5);
        x[1][ix::E] = 3.0;
        let inside = Trajectory {
            x: x.to_vec(),
            ..traj
        };
        // The margin: 1 m from both edges at node 2 and node 1.
        assert!((metrics(&inside, &edges).max_violation_m + 1.0).abs() < 1e-12);
    }
}
