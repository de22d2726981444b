//! `plant_sim`: the simulated car and its INS as a real-time process, standing where the car
//! stands (DESIGN.md §5, docs/stack.md). Publishes INS samples at 250 Hz, applies the newest
//! actuator command at each 1 kHz step, and ends when the laps are done or the car is lost;
//! its report holds the run's outcome.
//!
//! ```sh
//! plant_sim [--scenario dry|wet|FILE] [--laps L] [--start x,y,psi,r,v,beta,omega_r,d_fz] ...
//! ```

use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;

use clap::Parser;
use model::scenario::Scenario;
use model::track::Track;
use model::{TireSets, VehicleConfig};
use plant::process::{Ending, METRICS, PlantProcess, PlantRun};
use plant::{CarState, Ins, InsNoise, Plant, PlantSettings};
use rt_process::startup::{Common, CommonArgs};
use rt_process::{ProcessSettings, load_config, signal};
use serde::Deserialize;
use shared_types::ServiceNames;

#[global_allocator]
/// Counting (for the report's steady-state allocations) over the pool allocator, which serves
/// the loop thread's small allocations (iceoryx2's loans) in bounded time.
static GLOBAL: alloc_counter::CountingOver<pool_alloc::Pool> =
    alloc_counter::CountingOver(pool_alloc::Pool::new());

const NAME: &str = "plant_sim";
const BUILTIN: &str = include_str!("../../../config/stack/plant_sim.toml");
/// Steps before the loop counts as warmed up (allocation baseline).
const WARM_UP: u64 = 1000;

/// The simulated car and INS of ramp, in real time.
#[derive(Debug, Parser)]
#[command(name = NAME, version, about)]
struct Args {
    #[command(flatten)]
    common: CommonArgs,
    /// Overrides `[plant] scenario`: dry, wet or a scenario TOML file.
    #[arg(long)]
    scenario: Option<String>,
    /// Overrides `[plant] laps`: flying laps after the out-lap.
    #[arg(long)]
    laps: Option<u32>,
    /// Overrides `[plant] max_time_s` (simulated s).
    #[arg(long)]
    max_time_s: Option<f64>,
    /// Overrides `[plant.start]`: `x,y,psi,r,v,beta,omega_r,d_fz` (m, m, rad, rad/s, m/s,
    /// rad, rad/s, N).
    #[arg(long, value_name = "x,y,psi,r,v,beta,omega_r,d_fz")]
    start: Option<String>,
    /// Vehicle TOML file; default: the built-in config/vehicle.toml.
    #[arg(long, value_name = "FILE")]
    vehicle: Option<PathBuf>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct File {
    #[serde(default)]
    services: ServiceNames,
    #[serde(default)]
    process: ProcessSettings,
    plant: PlantTable,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct PlantTable {
    scenario: String,
    laps: u32,
    max_time_s: f64,
    ins_every_steps: u32,
    seed: u64,
    command_timeout_ms: u64,
    start: StartTable,
}

#[derive(Debug, Clone, Copy, Deserialize)]
#[serde(deny_unknown_fields)]
struct StartTable {
    x_m: f64,
    y_m: f64,
    psi_rad: f64,
    r_radps: f64,
    v_mps: f64,
    beta_rad: f64,
    omega_r_radps: f64,
    d_fz_n: f64,
}

impl StartTable {
    fn car(&self) -> CarState {
        CarState {
            x: self.x_m,
            y: self.y_m,
            psi: self.psi_rad,
            r: self.r_radps,
            v: self.v_mps,
            beta: self.beta_rad,
            omega_r: self.omega_r_radps,
            d_fz: self.d_fz_n,
        }
    }
}

fn parse_start(text: &str) -> Result<CarState, String> {
    let v: Vec<f64> = text
        .split(',')
        .map(|t| t.trim().parse::<f64>())
        .collect::<Result<_, _>>()
        .map_err(|e| format!("--start {text:?}: {e}"))?;
    let [x, y, psi, r, v, beta, omega_r, d_fz] = v[..] else {
        return Err(format!(
            "--start {text:?}: expected 8 comma-separated numbers x,y,psi,r,v,beta,omega_r,d_fz"
        ));
    };
    Ok(CarState {
        x,
        y,
        psi,
        r,
        v,
        beta,
        omega_r,
        d_fz,
    })
}

fn main() -> ExitCode {
    match run(Args::parse()) {
        Ok(true) => ExitCode::SUCCESS,
        // The run ended without completing its laps: reported, and a distinct exit code.
        Ok(false) => ExitCode::from(2),
        Err(e) => {
            eprintln!("{NAME}: error: {e}");
            ExitCode::FAILURE
        }
    }
}

fn run(args: Args) -> Result<bool, String> {
    let (file, file_name): (File, String) = load_config(
        args.common.config.as_deref(),
        "config/stack/plant_sim.toml",
        BUILTIN,
    )
    .map_err(|e| e.to_string())?;
    let common = Common::from_tables(file.services, file.process, &args.common, &file_name)?;
    let t = file.plant;
    let laps = args.laps.unwrap_or(t.laps);
    let max_time_s = args.max_time_s.unwrap_or(t.max_time_s);
    if !(1..=1000).contains(&t.ins_every_steps) {
        return Err(format!(
            "{file_name}: `plant.ins_every_steps` must be in 1..=1000, got {}",
            t.ins_every_steps
        ));
    }
    if !(1..=10_000).contains(&t.command_timeout_ms) {
        return Err(format!(
            "{file_name}: `plant.command_timeout_ms` must be in 1..=10000, got {}",
            t.command_timeout_ms
        ));
    }
    let start = match &args.start {
        Some(s) => parse_start(s)?,
        None => t.start.car(),
    };
    let vehicle = match &args.vehicle {
        Some(p) => VehicleConfig::load(p).map_err(|e| e.to_string())?,
        None => VehicleConfig::builtin(),
    };
    let track = Track::oval();
    let scenario_name = args.scenario.as_deref().unwrap_or(&t.scenario);
    let scenario = Scenario::resolve(scenario_name, track.lap_length())
        .map_err(|e| format!("scenario {scenario_name:?}: {e}"))?;
    let settings = PlantSettings::default();
    let step_ns = (settings.dt_s * 1e9).round() as u64;
    let plant = Plant::new(
        &vehicle,
        TireSets::builtin().nominal,
        track,
        scenario,
        settings,
        start,
    )
    .map_err(|e| format!("the plant: {e}"))?;

    if args.common.check_config {
        rt_process::startup::print_checked(NAME, &file_name, &common);
        return Ok(true);
    }
    let mut started = rt_process::startup::start_measured(
        NAME,
        &common.process,
        METRICS,
        &["estimator_bridge", "actuator_bridge"],
    )?;
    let hist = Arc::clone(&started.histograms);
    let run = PlantRun {
        laps,
        max_time_s,
        ins_every: t.ins_every_steps,
        step_ns,
        command_timeout_ns: t.command_timeout_ms * 1_000_000,
    };
    let mut process = PlantProcess::new(
        &started.node,
        &common.services,
        plant,
        Ins::new(InsNoise::default(), t.seed),
        run,
        Arc::clone(&hist),
    )
    .map_err(|e| e.to_string())?;
    eprintln!(
        "{NAME}: {scenario_name}, {laps} lap(s); holding the car at its start until the stack \
         tracks a plan (INS on {}, commands on {})",
        common.services.ins, common.services.command
    );
    let ready = process
        .wait_for_stack(
            (common.process.peer_timeout_s * 1e9) as u64,
            signal::requested,
        )
        .map_err(|e| e.to_string())?;
    let mut failure = None;
    let (mut allocs, mut steps, mut messages, mut pooled, mut system) = (0, 0, 0, 0, 0);
    if ready {
        eprintln!("{NAME}: the stack tracks a plan; the car is released");
        hist.reset();
        // Every message published: INS samples and health (one iceoryx2 loan each).
        let sent = |p: &PlantProcess| p.outcome().ins_published + p.health_published();
        // From here on the loop thread's small allocations come from the pool.
        GLOBAL.0.enable_current_thread();
        let mut baseline: Option<(usize, u64, u64, pool_alloc::PoolStats)> = None;
        while !signal::requested() {
            match process.iterate() {
                Ok(Some(_)) => break,
                Ok(None) => {}
                Err(e) => {
                    failure = Some(e);
                    break;
                }
            }
            let n = process.outcome().steps;
            if baseline.is_none() && n >= WARM_UP {
                baseline = Some((alloc_counter::so_far(), n, sent(&process), GLOBAL.0.stats()));
            }
        }
        if let Some((a, n, m, pool)) = baseline {
            let now = GLOBAL.0.stats();
            pooled = now.pooled - pool.pooled;
            system = now.fallbacks - pool.fallbacks;
            allocs = alloc_counter::so_far() - a;
            steps = process.outcome().steps - n;
            messages = sent(&process) - m;
        }
    } else if !signal::requested() {
        eprintln!(
            "{NAME}: error: no actuator command in Tracking mode within {} s: is the stack up \
             (estimator_bridge, controller, actuator_bridge on {:?})?",
            common.process.peer_timeout_s,
            common.services.ins.as_str()
        );
    }
    let outcome = process.outcome().clone();
    let extra = serde_json::json!({
        "scenario": scenario_name,
        "ready": ready,
        "run": outcome,
        "steady_state": {
            "loop_allocations": allocs,
            "steps": steps,
            "messages": messages,
            "pool_allocations": pooled,
            "system_allocations": system,
            "ins_published_total": outcome.ins_published,
        },
        "failure": failure.map(|e| e.to_string()),
    });
    started.write_report(NAME, &common.process.report_dir, extra)?;
    eprintln!(
        "{NAME}: {:?} after {:.2} s, laps {:?}",
        outcome.outcome, outcome.time_s, outcome.lap_times_s
    );
    if let Some(e) = failure {
        return Err(e.to_string());
    }
    if !ready {
        return Err("the stack did not come up".to_owned());
    }
    Ok(outcome.outcome == Ending::Completed)
}
