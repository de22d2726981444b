//! Flags shared by several commands. Flatten them into a command's `Args` with
//! `#[command(flatten)]` so that every command spells and documents them the same way.

use std::path::{Path, PathBuf};

use anyhow::Context;
use model::VehicleConfig;

/// `--vehicle FILE`: the vehicle parameters.
#[derive(Clone, Debug, Default, clap::Args)]
pub struct VehicleArg {
    /// Vehicle TOML file (chassis and actuator limits); default: the built-in
    /// config/vehicle.toml.
    #[arg(long = "vehicle", value_name = "FILE")]
    pub path: Option<PathBuf>,
}

impl VehicleArg {
    /// The vehicle from `--vehicle FILE`, or the built-in one. The error names the file and key.
    pub fn load(&self) -> anyhow::Result<VehicleConfig> {
        match &self.path {
            Some(p) => VehicleConfig::load(p).context("loading the vehicle (--vehicle)"),
            None => Ok(VehicleConfig::builtin()),
        }
    }
}

/// `--out DIR`: where a command writes its files.
#[derive(Clone, Debug, clap::Args)]
pub struct OutDirArg {
    /// Directory for the output files (created if missing).
    #[arg(long = "out", value_name = "DIR", default_value = "out")]
    pub dir: PathBuf,
}

impl OutDirArg {
    /// Create the directory (and its parents) if needed and return it.
    pub fn create(&self) -> anyhow::Result<&Path> {
        std::fs::create_dir_all(&self.dir)
            .with_context(|| format!("creating the output directory {}", self.dir.display()))?;
        Ok(&self.dir)
    }
}

/// `--tick-budget-ms MS`: the wall time a controller tick may take.
#[derive(Clone, Copy, Debug, Default, clap::Args)]
pub struct TickBudgetArg {
    /// Wall time a controller tick may take [ms] (`controller::rti`, "Tick budget"): the QP
    /// stops at it and no SQP iteration starts that would not fit. Default: none, so that a
    /// run does the same work on every machine; with one, it depends on the machine.
    #[arg(long = "tick-budget-ms", value_name = "MS")]
    pub ms: Option<f64>,
}

impl TickBudgetArg {
    /// The budget, or a clear error for one that is not a positive number of milliseconds.
    pub fn budget(&self) -> anyhow::Result<Option<std::time::Duration>> {
        self.ms
            .map(|ms| {
                controller::spec::tick_budget_from_ms(ms)
                    .map_err(|e| anyhow::anyhow!("--tick-budget-ms {e}"))
            })
            .transpose()
    }
}

/// `--sqp-iterations`, `--prepare-iterations`, `--prediction-tolerance`,
/// `--linearize-in-tick`, `--prepared-qp-tolerance`, `--qp-stop-going-backwards`,
/// `--prediction`: how a controller spends its SQP
/// iterations between the tick and the preparation after it (`controller::rti`,
/// "Preparation and feedback").
#[derive(Clone, Copy, Debug, Default, clap::Args)]
pub struct IterationArgs {
    /// SQP iterations per controller tick (default 1, the paper's real-time iteration).
    #[arg(long)]
    pub sqp_iterations: Option<usize>,
    /// SQP iterations of the preparation phase between ticks, at the state the plan predicts
    /// for the next tick (default: the controller's, 0 for the nominal MPCs and 2 for the
    /// risk-averse one).
    #[arg(long)]
    pub prepare_iterations: Option<usize>,
    /// The largest prediction error (scaled) at which a tick trusts its preparation; a tick
    /// that misses by more runs the preparation's iterations itself (default: the
    /// controller's, 0.2 for the risk-averse MPC; `inf`: always trust it).
    #[arg(long)]
    pub prediction_tolerance: Option<f64>,
    /// Linearize in the tick, not at the end of the preparation: the tick then re-simulates
    /// the particles from the state it ticks on before its QP (the build before December 22).
    #[arg(long)]
    pub linearize_in_tick: bool,
    /// The largest prediction error (scaled) at which a tick solves the QP its preparation
    /// linearized; further off it linearizes at the state it ticks on (default: the
    /// controller's, 0.1 for the risk-averse MPC; `inf`: whenever it trusts the preparation).
    #[arg(long)]
    pub prepared_qp_tolerance: Option<f64>,
    /// End a condensed-IPM solve at a step that goes backwards, with its last iterate that met
    /// the reduced tolerances (clarabel's rule; off by default, docs/mpc-log.md, "The IPM going
    /// backwards").
    #[arg(long)]
    pub qp_stop_going_backwards: bool,
    /// How the preparation predicts the state of the next tick: `plan`, read off the plan's
    /// own states (the default), or `tracked`, the plan run under its feedback law on the
    /// nominal model (for the risk-averse MPC, whose plans the actuator tracks with that law;
    /// docs/mpc.md, "Predicting the next tick").
    #[arg(long, value_name = "plan|tracked")]
    pub prediction: Option<controller::spec::Prediction>,
}

impl IterationArgs {
    /// Override `spec`'s defaults with the flags given, or a clear error for a bad value.
    pub fn apply(&self, spec: &mut controller::spec::ControllerSpec) -> anyhow::Result<()> {
        if let Some(n) = self.sqp_iterations {
            anyhow::ensure!(n >= 1, "--sqp-iterations must be at least 1");
            spec.iterations_per_tick = n;
        }
        if let Some(n) = self.prepare_iterations {
            spec.preparation_iterations = n;
        }
        if let Some(t) = self.prediction_tolerance {
            spec.prediction_tolerance =
                tolerance("--prediction-tolerance", t, "always trust the preparation")?;
        }
        if self.linearize_in_tick {
            spec.linearize_in_preparation = false;
        }
        if self.qp_stop_going_backwards {
            spec.qp_stop_going_backwards = true;
        }
        if let Some(p) = self.prediction {
            spec.prediction = p;
        }
        if let Some(t) = self.prepared_qp_tolerance {
            spec.prepared_qp_tolerance = tolerance(
                "--prepared-qp-tolerance",
                t,
                "whenever the preparation is trusted",
            )?;
        }
        Ok(())
    }
}

/// A scaled prediction-error tolerance from `flag`: at least 0 (NaN is not), `inf` meaning
/// `infinite`.
fn tolerance(flag: &str, t: f64, infinite: &str) -> anyhow::Result<f64> {
    anyhow::ensure!(
        t >= 0.0,
        "{flag} must be at least 0 (inf: {infinite}), got {t}"
    );
    Ok(t)
}
