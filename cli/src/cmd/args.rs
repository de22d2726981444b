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
