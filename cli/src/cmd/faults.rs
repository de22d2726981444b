//! `ramp faults`: the standard fault matrix in the lock-step simulator (docs/faults.md), a
//! table of outcome, smallest margin, largest |β|, time to fallback and to recovery.

use anyhow::Context;
use closed_loop::experiment::{ControllerConfig, Lab};
use closed_loop::fault_matrix::{self, CaseResult};

use crate::cmd::args::VehicleArg;
use crate::cmd::experiment::{controller_kinds, scenarios, write_json};

/// Run the standard fault matrix: random tick drops, a burst of missing plans at a turn entry,
/// the controller killed (and restarted), bad INS samples, a silent estimator.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Scenarios: shipped names (dry, wet) or TOML files, comma-separated.
    #[arg(long, default_value = "dry", value_delimiter = ',')]
    pub scenario: Vec<String>,
    /// Controllers (nominal, nominal-low-mu, risk-averse), comma-separated.
    #[arg(long, default_value = "nominal,risk-averse", value_delimiter = ',')]
    pub controller: Vec<String>,
    /// Only the cases whose name contains this text (e.g. `dropped`, `killed`).
    #[arg(long, value_name = "TEXT")]
    pub case: Option<String>,
    /// Seed of the random drops and the garbage.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Also write `faults.md` and `faults.json` into this directory.
    #[arg(long, value_name = "DIR")]
    pub out: Option<std::path::PathBuf>,
    /// Print the results as JSON on stdout instead of the table.
    #[arg(long)]
    pub json: bool,
    #[command(flatten)]
    pub vehicle: VehicleArg,
}

pub fn run_cmd(args: Args) -> anyhow::Result<()> {
    let lab = Lab::builtin(args.vehicle.load()?)?;
    let controllers: Vec<ControllerConfig> = controller_kinds(&args.controller)?
        .into_iter()
        .map(ControllerConfig::paper)
        .collect();
    let scenarios = scenarios(&args.scenario, lab.world.track.lap_length())?;
    let mut cases = fault_matrix::standard(args.seed);
    if let Some(text) = &args.case {
        cases.retain(|c| c.name.contains(text.as_str()));
        anyhow::ensure!(
            !cases.is_empty(),
            "no case of the matrix has `{text}` in its name; they are: {}",
            fault_matrix::standard(args.seed)
                .iter()
                .map(|c| c.name)
                .collect::<Vec<_>>()
                .join(", ")
        );
    }
    let progress = |r: &CaseResult| {
        eprintln!(
            "{} {}: {}: {} ({:.1} s)",
            r.scenario,
            r.controller,
            r.case,
            r.verdict.label(),
            r.wall_s
        )
    };
    let results = fault_matrix::run_matrix(&lab, &controllers, &scenarios, &cases, &progress)
        .context("running the fault matrix")?;
    let table = fault_matrix::table(&results);
    if args.json {
        println!("{}", serde_json::to_string_pretty(&results)?);
    } else {
        print!("{}", table.to_text());
    }
    if let Some(dir) = &args.out {
        std::fs::create_dir_all(dir)
            .with_context(|| format!("creating the output directory {}", dir.display()))?;
        let md = dir.join("faults.md");
        std::fs::write(
            &md,
            format!(
                "# Fault matrix (seed {})\n\n{}",
                args.seed,
                table.to_markdown()
            ),
        )
        .with_context(|| format!("writing {}", md.display()))?;
        write_json(&dir.join("faults.json"), &results)?;
        eprintln!("wrote {} and faults.json", md.display());
    }
    Ok(())
}
