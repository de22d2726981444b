//! The controllers of the experiments (paper §VI) and how to build them from configuration.

use std::str::FromStr;
use std::time::Duration;

use crate::lqr::{self, LqrSettings};
use crate::ocp::{Ocp, Scaling};
use crate::planner::Planner;
use crate::qp::clarabel::{ClarabelBackend, ClarabelSettings};
use crate::qp::condensed_ipm::{CondensedIpm, CondensedIpmSettings};
use crate::qp::{QpBackend, SetupError};
use crate::reference::Reference;
use crate::risk::RiskAverse;
use crate::rti::Rti;
use crate::settings::{MpcSettings, SettingsError};
use crate::sqp::SqpSettings;
use model::{TireParams, TireSets, VehicleConfig};

/// The controllers compared in the paper.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum ControllerKind {
    /// The nominal MPC, planning with `θ̄`.
    Nominal,
    /// The nominal MPC planning with the low-friction `θ¹` of Table I (top: μ = 0.7).
    NominalLowMu,
    /// The risk-averse MPC over the MPC samples of Table I (bottom).
    RiskAverse,
}

impl ControllerKind {
    pub const ALL: [ControllerKind; 3] = [Self::Nominal, Self::NominalLowMu, Self::RiskAverse];

    pub fn name(self) -> &'static str {
        match self {
            Self::Nominal => "nominal",
            Self::NominalLowMu => "nominal-low-mu",
            Self::RiskAverse => "risk-averse",
        }
    }

    /// The paper's rates: nominal about 100 Hz, risk-averse 20 Hz.
    pub fn default_rate_hz(self) -> f64 {
        match self {
            Self::Nominal | Self::NominalLowMu => 100.0,
            Self::RiskAverse => 20.0,
        }
    }
}

/// An unknown controller name.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("unknown controller `{0}`: expected one of nominal, nominal-low-mu, risk-averse")]
pub struct UnknownController(pub String);

impl FromStr for ControllerKind {
    type Err = UnknownController;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Self::ALL
            .into_iter()
            .find(|k| k.name() == s)
            .ok_or_else(|| UnknownController(s.to_owned()))
    }
}

impl std::fmt::Display for ControllerKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// The QP backend of the real-time controller.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum BackendKind {
    /// The structure-exploiting condensed interior-point solver (the default).
    #[default]
    CondensedIpm,
    /// clarabel on the full-space sparse QP (the reference).
    Clarabel,
}

/// An unknown backend name.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("unknown QP backend `{0}`: expected condensed-ipm or clarabel")]
pub struct UnknownBackend(pub String);

impl FromStr for BackendKind {
    type Err = UnknownBackend;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "condensed-ipm" => Ok(Self::CondensedIpm),
            "clarabel" => Ok(Self::Clarabel),
            _ => Err(UnknownBackend(s.to_owned())),
        }
    }
}

/// How the preparation predicts the state the next tick will start from
/// ([`Rti::prepare_at`]).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Prediction {
    /// The plan's nominal states, interpolated in time ([`Rti::predict`]).
    #[default]
    Plan,
    /// The plan run under its feedback law on the nominal model, as the actuator runs it
    /// ([`Rti::predict_tracked`]); for plans tracked with their feedback law, the plan's
    /// states otherwise.
    Tracked,
}

/// An unknown prediction name.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("unknown prediction `{0}`: expected plan or tracked")]
pub struct UnknownPrediction(pub String);

impl FromStr for Prediction {
    type Err = UnknownPrediction;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "plan" => Ok(Self::Plan),
            "tracked" => Ok(Self::Tracked),
            _ => Err(UnknownPrediction(s.to_owned())),
        }
    }
}

/// Seed of the samples drawn beyond Table I's ten ([`TireSets::mpc_samples`]): fixed, so
/// that a controller with M samples is the same controller in every run, as in the paper.
pub const SAMPLE_SEED: u64 = 0x5eed_7ab1;

/// Everything that defines a controller of an experiment.
#[derive(Clone, Debug, PartialEq)]
pub struct ControllerSpec {
    pub kind: ControllerKind,
    pub mpc: MpcSettings,
    /// Risk-averse: how many samples to plan over (`None`: Table I's ten; beyond ten,
    /// [`TireSets::mpc_samples`] draws more).
    pub samples: Option<usize>,
    pub lqr: LqrSettings,
    pub sqp: SqpSettings,
    pub backend: BackendKind,
    /// SQP iterations per tick (1: the paper's real-time iteration).
    pub iterations_per_tick: usize,
    /// SQP iterations of the preparation phase between ticks, at the state the plan
    /// predicts for the next one ([`Rti::prepare_at`]); 0: none.
    pub preparation_iterations: usize,
    /// The largest prediction error at which a tick trusts its preparation
    /// ([`Rti::set_prediction_tolerance`]); `f64::INFINITY`: always.
    pub prediction_tolerance: f64,
    /// The largest prediction error at which a tick solves the QP its preparation linearized
    /// ([`Rti::set_prepared_qp_tolerance`]); `f64::INFINITY`: whenever it trusts the
    /// preparation.
    pub prepared_qp_tolerance: f64,
    /// Whether a preparation ends by linearizing for the next tick, which then only solves
    /// and searches ([`Rti::set_linearize_in_preparation`]); with no preparation, moot.
    pub linearize_in_preparation: bool,
    /// Whether the condensed IPM ends a solve at a step that goes backwards
    /// ([`CondensedIpmSettings::stop_going_backwards`]; off by default).
    pub qp_stop_going_backwards: bool,
    /// Whether the plans ask the actuator to track them with their feedback law
    /// (`shared_types::plan_flags::FEEDBACK`).
    pub plan_feedback: bool,
    /// How the preparation predicts the next tick's state: [`Prediction::Plan`] for every
    /// controller; `Tracked` lost wet runs (docs/mpc.md, "Predicting the next tick").
    pub prediction: Prediction,
    /// Wall time a tick may take ([`Rti::set_tick_budget`]); `None`: no limit, so that a
    /// tick does the same work on every machine (the lock-step experiments). The
    /// `controller` process sets one from its configuration.
    pub tick_budget: Option<Duration>,
}

/// The risk-averse MPC's sideslip weight `Q_β` [1/rad²] (the nominal MPC keeps
/// [`MpcSettings`]' 1). With 1, the low-μ particles plan to slide at |β| 0.30–0.36 rad inside
/// the CVaR bound and the wet patch spins the car (docs/mpc.md, "Closed loop").
pub const RISK_AVERSE_Q_BETA: f64 = 10.0;

/// The least gain of the particles' rear torque on the rear wheel speed [N m per rad/s]
/// ([`LqrSettings::wheel_speed_gain_min`]). The periodic LQR's own gain is −16 … −30 before
/// turn 2; harmless while the rear tire adheres, it runs a sliding low-μ particle's wheel away
/// (docs/mpc.md, "Closed loop", item 5).
pub const RISK_AVERSE_WHEEL_SPEED_GAIN_MIN: f64 = 1000.0;

/// SQP iterations of the risk-averse MPC's preparation phase, between one tick and the next
/// ([`crate::rti::Rti::prepare_at`]); the tick itself runs one, the paper's real-time
/// iteration. A feasible RA-OCP exists only 3–5 ticks after the CVaR first bites
/// (`closed_loop/examples/feas_probe.rs`): one SQP iteration per period does not keep up with
/// it, three do. Run in the tick, the three made it 3 times as long; two of them run ahead of
/// the tick, at the state the plan predicts for it, and complete as many races (docs/mpc.md,
/// "Preparation and feedback").
pub const RISK_AVERSE_PREPARATION_ITERATIONS: usize = 2;

/// The largest prediction error (`Plan::prediction_error`, scaled) at which a risk-averse
/// tick trusts its preparation; a tick that finds the car further from the predicted state
/// runs the preparation's iterations itself. Typical errors are 0.01–0.05, and 0.15 on the
/// wet patch. Errors of 0.2–0.9 come when the SQP stalls and the car drifts off its plans:
/// on a dry lap with only the one iteration there, the car slowed and drifted off the
/// track (docs/mpc.md, "Preparation and feedback").
pub const RISK_AVERSE_PREDICTION_TOLERANCE: f64 = 0.2;

/// The largest prediction error at which a risk-averse tick solves the QP its preparation
/// linearized, rather than linearizing at the state it ticks on. Solving it whenever the
/// preparation was trusted (up to 0.2), two of 240 closed-loop runs (and two more in a
/// variant) stalled in a slow corner of low-μ laps, where predictions missed by 0.1–0.2 tick
/// after tick, and drifted off the track (docs/mpc.md, "Preparation and feedback").
pub const RISK_AVERSE_PREPARED_QP_TOLERANCE: f64 = 0.1;

/// Relative tolerance (residuals and complementarity gap) to which the condensed IPM solves
/// the nominal MPCs' QPs; the risk-averse MPC's keep [`CondensedIpmSettings`]' `1e-8`. A
/// real-time iteration takes one QP step per tick and moves on, so digits below the
/// linearization's own error buy nothing: on the nominal lap `1e-7` takes 0.5 fewer
/// interior-point iterations per QP (mean 5.9 → 5.4), the steps stay within 1e-3 (relative)
/// of an exact solve, and 48 races end as before (docs/mpc-log.md, "The nominal MPC's QP
/// tolerance"). The risk-averse MPC keeps the default: on its replayed lap `1e-7` saves 1.3 of
/// 10.2 iterations per QP, but leaves more ticks without a fresh plan and the tick's p99 no
/// shorter (docs/mpc-log.md, "Where the risk-averse tail comes from", "Tried and not kept").
pub const NOMINAL_QP_TOLERANCE: f64 = 1e-7;

/// Longest tick budget that configuration may ask for \[ms\]: a longer one is a typo.
pub const TICK_BUDGET_MAX_MS: f64 = 10_000.0;

/// A tick budget that is not a number of milliseconds in `(0, TICK_BUDGET_MAX_MS]`.
#[derive(Clone, Copy, Debug, PartialEq, thiserror::Error)]
#[error("must be in (0, {TICK_BUDGET_MAX_MS}] ms, got {0}")]
pub struct BadTickBudget(pub f64);

/// The tick budget ([`ControllerSpec::tick_budget`]) of `ms` milliseconds from configuration
/// or a command line.
pub fn tick_budget_from_ms(ms: f64) -> Result<Duration, BadTickBudget> {
    if ms.is_finite() && ms > 0.0 && ms <= TICK_BUDGET_MAX_MS {
        Ok(Duration::from_secs_f64(ms * 1e-3))
    } else {
        Err(BadTickBudget(ms))
    }
}

/// The condensed IPM's settings for a controller of `kind`.
pub fn condensed_ipm_settings(kind: ControllerKind) -> CondensedIpmSettings {
    let default = CondensedIpmSettings::default();
    match kind {
        ControllerKind::Nominal | ControllerKind::NominalLowMu => CondensedIpmSettings {
            tol_feas: NOMINAL_QP_TOLERANCE,
            tol_gap_abs: NOMINAL_QP_TOLERANCE,
            tol_gap_rel: NOMINAL_QP_TOLERANCE,
            ..default
        },
        ControllerKind::RiskAverse => default,
    }
}

impl ControllerSpec {
    /// The controller `kind` with its default settings: the paper's, and for the risk-averse
    /// MPC the changes with which it reproduces the paper's result in closed loop
    /// ([`RISK_AVERSE_Q_BETA`], [`RISK_AVERSE_WHEEL_SPEED_GAIN_MIN`],
    /// [`RISK_AVERSE_PREPARATION_ITERATIONS`]), interpolated backtracking
    /// ([`SqpSettings::interpolate_backtracking`]) and plans tracked with their feedback law
    /// ([`ControllerSpec::plan_feedback`]).
    pub fn new(kind: ControllerKind) -> Self {
        let paper = Self::paper(kind);
        match kind {
            ControllerKind::Nominal | ControllerKind::NominalLowMu => paper,
            ControllerKind::RiskAverse => {
                let mut spec = paper;
                spec.mpc.weights.q[model::vehicle::ix::BETA] = RISK_AVERSE_Q_BETA;
                spec.lqr.wheel_speed_gain_min = RISK_AVERSE_WHEEL_SPEED_GAIN_MIN;
                spec.preparation_iterations = RISK_AVERSE_PREPARATION_ITERATIONS;
                spec.prediction_tolerance = RISK_AVERSE_PREDICTION_TOLERANCE;
                spec.prepared_qp_tolerance = RISK_AVERSE_PREPARED_QP_TOLERANCE;
                // A trial re-simulates every particle: take fewer of them.
                spec.sqp.interpolate_backtracking = true;
                spec.plan_feedback = true;
                spec
            }
        }
    }

    /// The controller `kind` exactly as the paper states it: [`MpcSettings`]' weights, the
    /// LQR's own gains and one SQP iteration per tick (the real-time iteration).
    pub fn paper(kind: ControllerKind) -> Self {
        Self {
            kind,
            mpc: MpcSettings::default(),
            samples: None,
            lqr: LqrSettings::default(),
            sqp: SqpSettings::default(),
            backend: BackendKind::default(),
            iterations_per_tick: 1,
            preparation_iterations: 0,
            prediction_tolerance: f64::INFINITY,
            prepared_qp_tolerance: f64::INFINITY,
            linearize_in_preparation: true,
            qp_stop_going_backwards: false,
            plan_feedback: false,
            prediction: Prediction::Plan,
            tick_budget: None,
        }
    }

    /// The planning model: `θ⁰` then the particles' `θ^i`.
    pub fn thetas(&self, tires: &TireSets) -> Result<Vec<TireParams>, BuildError> {
        Ok(match self.kind {
            ControllerKind::Nominal => vec![tires.nominal],
            ControllerKind::NominalLowMu => {
                vec![*tires.analysis.first().ok_or(BuildError::NoSamples)?]
            }
            ControllerKind::RiskAverse => {
                let m = self.samples.unwrap_or(tires.mpc.len());
                let samples = tires
                    .mpc_samples(m, SAMPLE_SEED)
                    .ok_or(BuildError::SampleCount { asked: m })?;
                std::iter::once(tires.nominal).chain(samples).collect()
            }
        })
    }
}

/// Why a controller could not be built.
#[derive(Debug, thiserror::Error)]
pub enum BuildError {
    #[error("the tire sets hold no samples")]
    NoSamples,
    #[error(
        "asked for {asked} risk-averse samples; M must be in 1..={}",
        model::MAX_MPC_SAMPLES
    )]
    SampleCount { asked: usize },
    #[error(transparent)]
    Settings(#[from] SettingsError),
    #[error("controller setup: {0}")]
    Setup(#[from] SetupError),
    #[error("LQR gains: {0}")]
    Lqr(#[from] lqr::LqrError),
    #[error("LQR settings: {0}")]
    LqrSettings(#[from] lqr::LqrSettingsError),
    #[error("risk-averse setup: {0}")]
    Risk(#[from] crate::risk::RiskSetupError),
}

/// Build the planner of `spec` on `reference`.
pub fn build(
    spec: &ControllerSpec,
    vehicle: &VehicleConfig,
    tires: &TireSets,
    reference: &Reference,
) -> Result<Box<dyn Planner>, BuildError> {
    match spec.backend {
        BackendKind::CondensedIpm => build_with::<CondensedIpm>(
            spec,
            vehicle,
            tires,
            reference,
            &CondensedIpmSettings {
                stop_going_backwards: spec.qp_stop_going_backwards,
                ..condensed_ipm_settings(spec.kind)
            },
        ),
        BackendKind::Clarabel => build_with::<ClarabelBackend>(
            spec,
            vehicle,
            tires,
            reference,
            &ClarabelSettings::default(),
        ),
    }
}

fn build_with<B: QpBackend + 'static>(
    spec: &ControllerSpec,
    vehicle: &VehicleConfig,
    tires: &TireSets,
    reference: &Reference,
    backend: &B::Settings,
) -> Result<Box<dyn Planner>, BuildError> {
    spec.mpc.validate()?;
    let thetas = spec.thetas(tires)?;
    let ocp = Ocp::new(
        vehicle.chassis,
        vehicle.limits,
        thetas.clone(),
        spec.mpc.ocp(),
        Scaling::default(),
    )?;
    let mut rti: Rti<B> = Rti::new(ocp, reference.clone(), backend, spec.sqp)?;
    rti.set_iterations_per_tick(spec.iterations_per_tick);
    rti.set_preparation_iterations(spec.preparation_iterations);
    rti.set_prediction_tolerance(spec.prediction_tolerance);
    rti.set_linearize_in_preparation(spec.linearize_in_preparation);
    rti.set_prepared_qp_tolerance(spec.prepared_qp_tolerance);
    rti.set_plan_feedback(spec.plan_feedback);
    rti.set_tick_budget(spec.tick_budget);
    if thetas.len() == 1 {
        return Ok(Box::new(rti));
    }
    spec.lqr.validate()?;
    let schedules = lqr::gain_schedules(&vehicle.chassis, reference, &thetas[1..], &spec.lqr)?;
    let mut ra = RiskAverse::new(rti, schedules)?;
    if spec.plan_feedback && spec.prediction == Prediction::Tracked {
        // the law the actuator tracks the plans with (`actuator_bridge::plan_feedback_gains`)
        let law = lqr::gain_schedule(&vehicle.chassis, reference, &thetas[0], &spec.lqr)?;
        ra.set_tracked_prediction(Some(law));
    }
    Ok(Box::new(ra))
}
