//! `ramp race`: closed-loop runs of one controller on one scenario, in the lock-step
//! simulator, with a summary table (and JSON).

use std::path::PathBuf;

use anyhow::Context;
use closed_loop::{
    BackendKind, ControllerKind, ControllerSpec, Outcome, RunResult, RunSpec, World, controllers,
    run,
};
use controller::reference::ReferenceFile;
use model::TireSets;
use model::scenario::Scenario;
use serde::Serialize;

use crate::cmd::args::VehicleArg;

/// Race a controller on a scenario: `--runs` runs of `--laps` flying laps each, the runs
/// differing by a seeded perturbation of the initial speed (±0.5 m/s).
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Scenario: a shipped name (dry, wet) or a TOML file.
    #[arg(long, default_value = "wet")]
    pub scenario: String,
    /// nominal, nominal-low-mu or risk-averse.
    #[arg(long, default_value = "nominal")]
    pub controller: String,
    /// Flying laps per run.
    #[arg(long, default_value_t = 1)]
    pub laps: u32,
    /// Runs.
    #[arg(long, default_value_t = 1)]
    pub runs: u32,
    /// Seed of the runs' perturbations.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Controller rate [Hz] (default: the paper's, 100 Hz nominal, 20 Hz risk-averse).
    #[arg(long)]
    pub rate_hz: Option<f64>,
    /// SQP iterations per controller tick (1: the paper's real-time iteration).
    #[arg(long, default_value_t = 1)]
    pub sqp_iterations: usize,
    /// MPC horizon N (intervals of 3 m; default 32 as in the paper).
    #[arg(long)]
    pub horizon: Option<usize>,
    /// Also write the summary as JSON to this file.
    #[arg(long, value_name = "FILE")]
    pub json: Option<PathBuf>,
    /// QP backend: condensed-ipm (default) or clarabel.
    #[arg(long, default_value = "condensed-ipm")]
    pub backend: String,
    #[command(flatten)]
    pub vehicle: VehicleArg,
}

/// One run's summary.
#[derive(Debug, Serialize)]
pub struct RunSummary {
    pub run: u32,
    pub initial_speed_offset_mps: f64,
    #[serde(flatten)]
    pub result: RunResult,
}

/// A deterministic perturbation in [−0.5, 0.5] m/s for run `k` of `seed` (SplitMix64).
fn speed_offset(seed: u64, k: u32) -> f64 {
    let mut z = seed.wrapping_add(0x9E37_79B9_7F4A_7C15u64.wrapping_mul(k as u64 + 1));
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^= z >> 31;
    (z >> 11) as f64 / (1u64 << 53) as f64 - 0.5
}

/// Run the races and return their summaries.
pub fn races(args: &Args) -> anyhow::Result<Vec<RunSummary>> {
    let kind: ControllerKind = args.controller.parse()?;
    let backend: BackendKind = args.backend.parse()?;
    anyhow::ensure!(
        args.laps >= 1 && args.runs >= 1,
        "--laps and --runs must be at least 1"
    );
    let vehicle = args.vehicle.load()?;
    let tires = TireSets::builtin();
    let mut spec = ControllerSpec::new(kind);
    spec.backend = backend;
    spec.iterations_per_tick = args.sqp_iterations;
    if let Some(n) = args.horizon {
        spec.mpc.horizon = n;
    }
    let file = ReferenceFile::builtin();
    let name = "config/reference/racing_line.json";
    let reference = file.reference(name, spec.mpc.planning_margin_m)?;
    let world = World::new(vehicle, tires.nominal, reference.clone(), file.path(name)?);
    let scenario = Scenario::resolve(&args.scenario, world.track.lap_length())
        .context("loading the scenario")?;
    let rate = args.rate_hz.unwrap_or(kind.default_rate_hz());
    anyhow::ensure!(
        rate.is_finite() && rate > 0.0 && rate <= 1000.0,
        "--rate-hz must be in (0, 1000]"
    );
    let mut planner = controllers::build(&spec, &vehicle, &tires, &reference)
        .context("building the controller")?;
    let mut out = Vec::new();
    for k in 0..args.runs {
        let mut run_spec = RunSpec::new(scenario.clone(), args.laps, rate);
        run_spec.initial_speed_offset_mps = if args.runs > 1 {
            speed_offset(args.seed, k)
        } else {
            0.0
        };
        run_spec.seed = args.seed.wrapping_add(k as u64);
        eprintln!(
            "run {}/{}: {} on {} ...",
            k + 1,
            args.runs,
            kind,
            scenario.name
        );
        let result = run(&world, &run_spec, planner.as_mut()).context("running the closed loop")?;
        out.push(RunSummary {
            run: k + 1,
            initial_speed_offset_mps: run_spec.initial_speed_offset_mps,
            result,
        });
    }
    Ok(out)
}

pub fn run_cmd(args: Args) -> anyhow::Result<()> {
    let runs = races(&args)?;
    println!(
        "{:>3} {:>12} {:>16} {:>9} {:>9} {:>9} {:>12} {:>10}",
        "run",
        "outcome",
        "where s [m]",
        "lap [s]",
        "top [m/s]",
        "margin [m]",
        "max |β| [rad]",
        "ticks p99 [ms]"
    );
    for r in &runs {
        let res = &r.result;
        let at = match res.outcome {
            Outcome::Completed => "-".to_owned(),
            o => format!("{:.1}", o.where_s().unwrap_or(f64::NAN)),
        };
        let laps: Vec<String> = res.lap_times_s.iter().map(|t| format!("{t:.2}")).collect();
        println!(
            "{:>3} {:>12} {:>16} {:>9} {:>9.2} {:>9.2} {:>12.3} {:>10.2}",
            r.run,
            res.outcome.label(),
            at,
            if laps.is_empty() {
                "-".to_owned()
            } else {
                laps.join("/")
            },
            res.top_speed_mps,
            res.min_margin_m,
            res.max_abs_beta_rad,
            res.ticks.p99_ms
        );
    }
    if let Some(path) = &args.json {
        let text = serde_json::to_string_pretty(&runs)?;
        std::fs::write(path, text + "\n").with_context(|| format!("writing {}", path.display()))?;
        println!("wrote {}", path.display());
    }
    Ok(())
}
