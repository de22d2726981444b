//! `ramp bench`: tick latency of a controller over a closed-loop lap, in process.

use anyhow::Context;
use closed_loop::{
    BackendKind, ControllerKind, ControllerSpec, Percentiles, RunSpec, World, controllers, run,
};
use controller::reference::ReferenceFile;
use model::TireSets;
use model::scenario::Scenario;
use serde::Serialize;

use crate::cmd::args::VehicleArg;

/// Measure tick latency (p50/p99/max) and where it goes over closed-loop laps on the plant.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// nominal, nominal-low-mu or risk-averse.
    #[arg(long, default_value = "nominal")]
    pub controller: String,
    /// Risk-averse: how many of the MPC samples of Table I to plan over.
    #[arg(long)]
    pub samples: Option<usize>,
    /// Scenario: a shipped name (dry, wet) or a TOML file.
    #[arg(long, default_value = "dry")]
    pub scenario: String,
    /// Laps to drive.
    #[arg(long, default_value_t = 1)]
    pub laps: u32,
    /// Controller rate [Hz] (default: the paper's, 100 Hz nominal, 20 Hz risk-averse).
    #[arg(long)]
    pub rate_hz: Option<f64>,
    /// Print JSON instead of a table.
    #[arg(long)]
    pub json: bool,
    /// QP backend: condensed-ipm (default) or clarabel.
    #[arg(long, default_value = "condensed-ipm")]
    pub backend: String,
    #[command(flatten)]
    pub vehicle: VehicleArg,
}

/// The benchmark's report.
#[derive(Debug, Serialize)]
pub struct Report {
    pub controller: String,
    pub backend: String,
    pub samples: usize,
    pub horizon: usize,
    pub rate_hz: f64,
    pub scenario: String,
    pub outcome: String,
    pub ticks: u64,
    pub fresh_ticks: u64,
    pub tick: Percentiles,
    pub linearize: Percentiles,
    pub qp_solve: Percentiles,
    pub line_search: Percentiles,
    pub qp_iterations_mean: f64,
    pub qp_iterations_max: u32,
}

/// Run the benchmark and return its report.
pub fn measure(args: &Args) -> anyhow::Result<Report> {
    let kind: ControllerKind = args.controller.parse()?;
    let backend: BackendKind = args.backend.parse()?;
    let vehicle = args.vehicle.load()?;
    let tires = TireSets::builtin();
    let mut spec = ControllerSpec::new(kind);
    spec.samples = args.samples;
    spec.backend = backend;
    let file = ReferenceFile::builtin();
    let reference = file.reference(
        "config/reference/racing_line.json",
        spec.mpc.planning_margin_m,
    )?;
    let path = file.path("config/reference/racing_line.json")?;
    let world = World::new(vehicle, tires.nominal, reference.clone(), path);
    let scenario = Scenario::resolve(&args.scenario, world.track.lap_length())
        .context("loading the scenario")?;
    let rate = args.rate_hz.unwrap_or(kind.default_rate_hz());
    anyhow::ensure!(
        rate.is_finite() && rate > 0.0 && rate <= 1000.0,
        "--rate-hz must be in (0, 1000]"
    );
    let mut planner = controllers::build(&spec, &vehicle, &tires, &reference)
        .context("building the controller")?;
    let run_spec = RunSpec::new(scenario, args.laps, rate);
    let result = run(&world, &run_spec, planner.as_mut()).context("running the closed loop")?;
    let t = result.ticks;
    Ok(Report {
        controller: kind.to_string(),
        backend: planner.backend_name().to_owned(),
        samples: planner.particles(),
        horizon: spec.mpc.horizon,
        rate_hz: rate,
        scenario: args.scenario.clone(),
        outcome: result.outcome.label().to_owned(),
        ticks: t.ticks,
        fresh_ticks: t.fresh,
        tick: Percentiles {
            p50_ms: t.p50_ms,
            p99_ms: t.p99_ms,
            max_ms: t.max_ms,
        },
        linearize: t.stages.linearize,
        qp_solve: t.stages.qp_solve,
        line_search: t.stages.line_search,
        qp_iterations_mean: t.stages.qp_iterations_mean,
        qp_iterations_max: t.stages.qp_iterations_max,
    })
}

pub fn run_cmd(args: Args) -> anyhow::Result<()> {
    let r = measure(&args)?;
    if args.json {
        println!("{}", serde_json::to_string_pretty(&r)?);
        return Ok(());
    }
    println!(
        "{} MPC (M = {}, N = {}, {}) at {} Hz, {} lap(s) {}: {}, {} ticks ({} fresh)",
        r.controller,
        r.samples,
        r.horizon,
        r.backend,
        r.rate_hz,
        args.laps,
        r.scenario,
        r.outcome,
        r.ticks,
        r.fresh_ticks
    );
    println!(
        "{:<14} {:>9} {:>9} {:>9}",
        "stage", "p50 ms", "p99 ms", "max ms"
    );
    for (name, p) in [
        ("tick", r.tick),
        ("linearize", r.linearize),
        ("QP solve", r.qp_solve),
        ("line search", r.line_search),
    ] {
        println!(
            "{name:<14} {:>9.3} {:>9.3} {:>9.3}",
            p.p50_ms, p.p99_ms, p.max_ms
        );
    }
    println!(
        "QP iterations per tick: mean {:.1}, max {}",
        r.qp_iterations_mean, r.qp_iterations_max
    );
    Ok(())
}
