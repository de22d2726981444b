//! `estimator_bridge`: the state-estimate process. Wakes on each INS sample (an iceoryx2
//! event), estimates the path-relative state and publishes it (DESIGN.md §5, docs/stack.md).
//!
//! ```sh
//! estimator_bridge [--config FILE] [--faults FILE] [--service-prefix P] [--report-dir DIR] ...
//! ```
//!
//! Runs until SIGINT or SIGTERM, then writes its latency report. With `--faults FILE` (a
//! `faults::FaultPlan`) it injects the plan's estimator part into the INS samples before the
//! estimator (docs/faults.md, "Faults inside the processes").

use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;

use clap::Parser;
use controller::reference::ReferenceFile;
use estimator_bridge::process::{EstimatorProcess, METRICS};
use estimator_bridge::{Estimator, EstimatorSettings};
use faults::{FaultPlan, ProcessFaults};
use model::VehicleConfig;
use rt_process::driver::DriveSettings;
use rt_process::startup::{Common, CommonArgs};
use rt_process::{ProcessSettings, load_config};
use serde::Deserialize;
use shared_types::ServiceNames;

#[global_allocator]
/// Counting (for the report's steady-state allocations) over the pool allocator, which serves
/// the loop thread's small allocations (iceoryx2's loans) in bounded time.
static GLOBAL: alloc_counter::CountingOver<pool_alloc::Pool> =
    alloc_counter::CountingOver(pool_alloc::Pool::new());

const NAME: &str = "estimator_bridge";
const BUILTIN: &str = include_str!("../../config/stack/estimator_bridge.toml");
/// Published states before the loop counts as warmed up (allocation baseline).
const WARM_UP: u64 = 50;

/// The state-estimate process of ramp.
#[derive(Debug, Parser)]
#[command(name = NAME, version, about)]
struct Args {
    #[command(flatten)]
    common: CommonArgs,
    /// Reference file (the racing line `s, e, Δφ` refer to); default: the built-in one.
    #[arg(long, value_name = "FILE")]
    reference: Option<PathBuf>,
    /// Vehicle TOML file; default: the built-in config/vehicle.toml.
    #[arg(long, value_name = "FILE")]
    vehicle: Option<PathBuf>,
    /// Fault plan (TOML, docs/faults.md) whose `estimator` part this process injects into the
    /// INS samples; overrides `[estimator] faults`.
    #[arg(long, value_name = "FILE")]
    faults: Option<PathBuf>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct File {
    #[serde(default)]
    services: ServiceNames,
    #[serde(default)]
    process: ProcessSettings,
    #[serde(default)]
    estimator: EstimatorTable,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct EstimatorTable {
    #[serde(default = "default_wake_timeout_ms")]
    wake_timeout_ms: u64,
    #[serde(default)]
    faults: Option<PathBuf>,
}

fn default_wake_timeout_ms() -> u64 {
    20
}

impl Default for EstimatorTable {
    fn default() -> Self {
        Self {
            wake_timeout_ms: default_wake_timeout_ms(),
            faults: None,
        }
    }
}

fn main() -> ExitCode {
    rt_process::startup::exit_code(NAME, run(Args::parse()))
}

fn run(args: Args) -> Result<(), String> {
    let (file, file_name): (File, String) = load_config(
        args.common.config.as_deref(),
        "config/stack/estimator_bridge.toml",
        BUILTIN,
    )
    .map_err(|e| e.to_string())?;
    let common = Common::from_tables(file.services, file.process, &args.common, &file_name)?;
    if !(1..=1000).contains(&file.estimator.wake_timeout_ms) {
        return Err(format!(
            "{file_name}: `estimator.wake_timeout_ms` must be in 1..=1000, got {}",
            file.estimator.wake_timeout_ms
        ));
    }
    let reference = match &args.reference {
        Some(p) => ReferenceFile::load(p).map_err(|e| e.to_string())?,
        None => ReferenceFile::builtin(),
    };
    let path = reference
        .path("the reference file")
        .map_err(|e| e.to_string())?;
    let vehicle = match &args.vehicle {
        Some(p) => VehicleConfig::load(p).map_err(|e| e.to_string())?,
        None => VehicleConfig::builtin(),
    };
    let lap_m = path.length();
    let estimator = Estimator::new(path, EstimatorSettings::for_vehicle(&vehicle.chassis))
        .map_err(|e| format!("estimator settings: {e}"))?;
    let faults = args
        .faults
        .as_ref()
        .or(file.estimator.faults.as_ref())
        .map(|path| ProcessFaults::load(path, FaultPlan::estimator_part, lap_m, "INS"))
        .transpose()?;

    if args.common.check_config {
        rt_process::startup::print_checked(NAME, &file_name, &common);
        if let Some(f) = &faults {
            println!("{}", f.checked_line(NAME));
        }
        return Ok(());
    }
    let mut started = rt_process::startup::start_measured(
        NAME,
        &common.process,
        METRICS,
        &["plant_sim", "controller"],
    )?;
    let hist = Arc::clone(&started.histograms);
    let mut process = EstimatorProcess::new(
        &started.node,
        &common.services,
        estimator,
        core::time::Duration::from_millis(file.estimator.wake_timeout_ms),
        Arc::clone(&hist),
    )
    .map_err(|e| e.to_string())?;
    if let Some(f) = faults {
        process = process.with_faults(f.announced(NAME));
    }
    eprintln!("{NAME}: waiting for INS samples on {}", common.services.ins);

    // From here on the loop thread's small allocations come from the pool.
    GLOBAL.0.enable_current_thread();
    let silent_peer = format!(
        "no INS sample yet on {} after {} s; still waiting (is plant_sim or the INS driver up?)",
        common.services.ins, common.process.peer_timeout_s
    );
    let settings = DriveSettings {
        name: NAME,
        warm_up: WARM_UP,
        peer_timeout_s: common.process.peer_timeout_s,
        silent_peer: &silent_peer,
    };
    let end = rt_process::finish::drive_counted(&mut process, &settings, &GLOBAL.0, || {});
    let faults = process.fault_stats();
    if let Some(f) = &faults {
        eprintln!(
            "{NAME}: faults: {} INS samples dropped, {} altered ({} rejected, {} accepted)",
            f.ins_dropped, f.ins_corrupted, f.corrupted_rejected, f.corrupted_accepted
        );
    }
    let extra = serde_json::json!({
        "stats": process.stats(),
        "faults": faults,
        "estimator": {
            "accepted": process.estimator().stats().accepted,
        },
        "steady_state": end.steady_json(),
        "failure": end.failure.as_ref().map(ToString::to_string),
    });
    started.write_report(NAME, &common.process.report_dir, extra)?;
    end.into_result()
}
