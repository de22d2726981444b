//! `actuator_bridge`: the 1 kHz actuator process. On absolute deadlines it takes the newest
//! plan and state (polling, never waiting), interpolates and publishes the actuator command
//! (DESIGN.md §5, docs/stack.md).
//!
//! ```sh
//! actuator_bridge [--config FILE] [--service-prefix P] [--report-dir DIR] ...
//! ```
//!
//! Runs until SIGINT or SIGTERM, then writes its latency report.

use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;

use actuator_bridge::process::{ActuatorProcess, METRICS};
use actuator_bridge::{Actuator, ActuatorSettings};
use clap::Parser;
use latency::{Histograms, Report};
use model::VehicleConfig;
use rt_process::driver::{DriveSettings, drive};
use rt_process::startup::{Common, CommonArgs};
use rt_process::{ProcessSettings, load_config, signal};
use serde::Deserialize;
use shared_types::ServiceNames;

#[global_allocator]
/// Counting (for the report's steady-state allocations) over the pool allocator, which serves
/// the loop thread's small allocations (iceoryx2's loans) in bounded time.
static GLOBAL: alloc_counter::CountingOver<pool_alloc::Pool> =
    alloc_counter::CountingOver(pool_alloc::Pool::new());

const NAME: &str = "actuator_bridge";
const BUILTIN: &str = include_str!("../../config/stack/actuator_bridge.toml");
/// Iterations before the loop counts as warmed up (allocation baseline).
const WARM_UP: u64 = 1000;

/// The 1 kHz actuator process of ramp.
#[derive(Debug, Parser)]
#[command(name = NAME, version, about)]
struct Args {
    #[command(flatten)]
    common: CommonArgs,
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
    #[serde(default)]
    actuator: ActuatorTable,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct ActuatorTable {
    #[serde(default = "default_period_us")]
    period_us: u64,
}

fn default_period_us() -> u64 {
    1000
}

impl Default for ActuatorTable {
    fn default() -> Self {
        Self {
            period_us: default_period_us(),
        }
    }
}

fn main() -> ExitCode {
    match run(Args::parse()) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("{NAME}: error: {e}");
            ExitCode::FAILURE
        }
    }
}

fn run(args: Args) -> Result<(), String> {
    let (file, file_name): (File, String) = load_config(
        args.common.config.as_deref(),
        "config/stack/actuator_bridge.toml",
        BUILTIN,
    )
    .map_err(|e| e.to_string())?;
    let mut common = Common {
        services: file.services,
        process: file.process,
    };
    common.apply_args(&args.common, &file_name)?;
    if !(100..=100_000).contains(&file.actuator.period_us) {
        return Err(format!(
            "{file_name}: `actuator.period_us` must be in 100..=100000, got {}",
            file.actuator.period_us
        ));
    }
    let vehicle = match &args.vehicle {
        Some(p) => VehicleConfig::load(p).map_err(|e| e.to_string())?,
        None => VehicleConfig::builtin(),
    };
    let actuator = Actuator::new(ActuatorSettings::for_vehicle(&vehicle))
        .map_err(|e| format!("actuator settings: {e}"))?;

    if args.common.check_config {
        rt_process::startup::print_checked(NAME, &file_name, &common);
        return Ok(());
    }
    let hist = Arc::new(Histograms::new(METRICS));
    latency::install_global(Arc::clone(&hist)).map_err(|e| e.to_string())?;
    let node = rt_process::startup::start(NAME, &common.process)?;
    let monitor = rt_process::startup::spawn_peer_monitor(
        NAME,
        &common.process,
        &["controller", "estimator_bridge", "plant_sim"],
        core::time::Duration::from_secs(1),
    );
    let mut process = ActuatorProcess::new(
        &node,
        &common.services,
        actuator,
        file.actuator.period_us * 1000,
        Arc::clone(&hist),
    )
    .map_err(|e| e.to_string())?;
    eprintln!(
        "{NAME}: {} µs loop, commands on {}",
        file.actuator.period_us, common.services.command
    );

    process.start_clock();
    // From here on the loop thread's small allocations come from the pool.
    GLOBAL.0.enable_current_thread();
    let silent_peer = format!(
        "no plan yet on {} after {} s; commanding the no-plan fallback (is controller up?)",
        common.services.plan, common.process.peer_timeout_s
    );
    let settings = DriveSettings {
        name: NAME,
        warm_up: WARM_UP,
        peer_timeout_s: common.process.peer_timeout_s,
        silent_peer: &silent_peer,
    };
    let mut steady = pool_alloc::SteadyState::default();
    let failure = drive(&mut process, &settings, |warm, messages| {
        if steady.observe(warm, alloc_counter::so_far(), messages, GLOBAL.0.stats()) {
            // The warm-up's lateness (page faults, first connections) is not the loop's.
            hist.reset();
        }
    });
    let totals = steady.totals();
    let (allocs, iterations, pooled, system) = (
        totals.allocations,
        totals.messages,
        totals.pooled,
        totals.system,
    );
    signal::request();
    if let Some(m) = monitor {
        let _ = m.join();
    }
    let a = process.actuator().stats();
    let extra = serde_json::json!({
        "stats": process.stats(),
        "actuator": {
            "plans_accepted": a.plans_accepted,
            "plans_rejected": a.plans_rejected,
            "fallback_episodes": a.fallback_episodes,
        },
        "steady_state": {
            "loop_allocations": allocs,
            "messages": iterations,
            "pool_allocations": pooled,
            "system_allocations": system,
        },
        "failure": failure.map(|e| e.to_string()),
    });
    let report = Report::new(NAME, &hist, extra);
    let path = report
        .write(&common.process.report_dir)
        .map_err(|e| e.to_string())?;
    eprint!("{}", report.table());
    eprintln!("{NAME}: report written to {}", path.display());
    match failure {
        Some(e) => Err(e.to_string()),
        None => Ok(()),
    }
}
