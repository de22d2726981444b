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
