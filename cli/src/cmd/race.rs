//! `ramp race`: closed-loop runs of one controller on one scenario, in the lock-step
//! simulator, with a summary table (and JSON).

use std::path::PathBuf;

use anyhow::Context;
use closed_loop::experiment::{ControllerConfig, Lab, PerturbationRange, Plan, Record, Summary};
use closed_loop::{BackendKind, ComputeDelay, ControllerKind};

use crate::cmd::args::{IterationArgs, TickBudgetArg, VehicleArg};
use crate::cmd::experiment::{print_progress, scenarios, summary_text, write_json};

/// Race a controller on a scenario: `--runs` runs of `--laps` flying laps each. With more than
/// one run, the runs differ by a seeded perturbation (initial speed ±0.5 m/s, patch friction
/// ±4 %); a single run is the scenario as shipped.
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
    #[command(flatten)]
    pub iterations: IterationArgs,
    /// MPC horizon N (intervals of 3 m; default 32 as in the paper).
    #[arg(long)]
    pub horizon: Option<usize>,
    /// Risk-averse: least rear-wheel-speed gain of the particles' rear torque feedback
    /// [N m per rad/s] (`LqrSettings::wheel_speed_gain_min`; default 1000; 0 keeps the LQR's).
    #[arg(long)]
    pub wheel_speed_gain: Option<f64>,
    /// Override the MPC's sideslip weight `Q_β` [1/rad²] (default: 1 for the nominal MPCs, 10
    /// for the risk-averse one); it weighs every chain, the risk-averse MPC's particles included.
    #[arg(long)]
    pub q_beta: Option<f64>,
    /// Apply the plans' controls alone, not their feedback law (the paper's tracking;
    /// `shared_types::plan_flags::FEEDBACK`; the risk-averse MPC's default is the law).
    #[arg(long, conflicts_with = "plan_feedback")]
    pub no_plan_feedback: bool,
    /// Track the plans with their feedback law even for a nominal MPC (a control experiment:
    /// its plan does not assume the law).
    #[arg(long)]
    pub plan_feedback: bool,
    /// When a tick's plan reaches the actuator: a fixed delay in whole milliseconds (default
    /// 5, deterministic), or `measured` (the tick's own wall time, which depends on the machine).
    #[arg(long, default_value = "5", value_parser = parse_compute_delay)]
    pub compute_delay_ms: ComputeDelay,
    /// Also write the summary as JSON to this file.
    #[arg(long, value_name = "FILE")]
    pub json: Option<PathBuf>,
    /// QP backend: condensed-ipm (default) or clarabel.
    #[arg(long, default_value = "condensed-ipm")]
    pub backend: String,
    #[command(flatten)]
    pub tick_budget: TickBudgetArg,
    #[command(flatten)]
    pub vehicle: VehicleArg,
}

/// Run the races and return their records and summary.
pub fn races(args: &Args) -> anyhow::Result<(Vec<Record>, Summary)> {
    let kind: ControllerKind = args.controller.parse()?;
    let backend: BackendKind = args.backend.parse()?;
    anyhow::ensure!(
        args.laps >= 1 && args.runs >= 1,
        "--laps and --runs must be at least 1"
    );
    let lab = Lab::builtin(args.vehicle.load()?)?;
    let mut controller = ControllerConfig::paper(kind);
    controller.spec.backend = backend;
    args.iterations.apply(&mut controller.spec)?;
    if args.no_plan_feedback || args.plan_feedback {
        controller.spec.plan_feedback = args.plan_feedback;
    }
    if let Some(gain) = args.wheel_speed_gain {
        controller.spec.lqr.wheel_speed_gain_min = gain;
    }
    if let Some(q) = args.q_beta {
        controller.spec.mpc.weights.q[model::vehicle::ix::BETA] = q;
    }
    if let Some(n) = args.horizon {
        controller.spec.mpc.horizon = n;
    }
    if let Some(rate) = args.rate_hz {
        controller.rate_hz = rate;
    }
    controller.spec.tick_budget = args.tick_budget.budget()?;
    let scenario = scenarios(
        std::slice::from_ref(&args.scenario),
        lab.world.track.lap_length(),
    )?;
    let mut plan = Plan::new(scenario, vec![controller], args.runs, args.laps, args.seed);
    if args.runs == 1 {
        plan.perturbation = PerturbationRange::NONE;
    }
    plan.trace_every_ms = 0;
    plan.compute_delay = args.compute_delay_ms;
    let records = lab
        .execute(&plan, &plan.runs(), &print_progress)
        .context("running the closed loop")?;
    let summary = Summary::new(&plan, &lab.tires, &records);
    Ok((records, summary))
}

/// `measured`, or whole milliseconds in 0..=1000.
fn parse_compute_delay(s: &str) -> Result<ComputeDelay, String> {
    if s == "measured" {
        return Ok(ComputeDelay::Measured);
    }
    match s.parse::<u64>() {
        Ok(ms) if ms <= 1000 => Ok(ComputeDelay::Fixed(ms * 1_000_000)),
        _ => Err(format!(
            "expected `measured` or whole milliseconds in 0..=1000, got `{s}`"
        )),
    }
}

pub fn run_cmd(args: Args) -> anyhow::Result<()> {
    let (_, summary) = races(&args)?;
    print!("{}", summary_text(&summary));
    if let Some(path) = &args.json {
        write_json(path, &summary)?;
        println!("wrote {}", path.display());
    }
    Ok(())
}
