//! `controller`: the MPC process. Wakes on each vehicle state (an iceoryx2 event), runs one
//! real-time SQP iteration at the controller's rate on the newest state and publishes the plan
//! (DESIGN.md §5, docs/stack.md).
//!
//! ```sh
//! controller [--controller nominal|nominal-low-mu|risk-averse] [--config FILE] [--faults FILE] ...
//! ```
//!
//! Runs until SIGINT or SIGTERM, then writes its latency report. With `--faults FILE` (a
//! `faults::FaultPlan`) it injects the plan's controller part into its own ticks
//! (docs/faults.md, "Faults inside the processes").

use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;

use clap::Parser;
use controller::process::{ControllerProcess, ControllerTiming, METRICS};
use controller::reference::ReferenceFile;
use controller::spec::{self, BackendKind, ControllerKind, ControllerSpec};
use faults::{FaultPlan, ProcessFaults};
use model::{TireSets, VehicleConfig};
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

const NAME: &str = "controller";
const BUILTIN: &str = include_str!("../../config/stack/controller.toml");
/// The default tick budget as a share of the tick period.
const TICK_BUDGET_OF_PERIOD: f64 = 0.8;
/// Plans published before the loop counts as warmed up (allocation baseline).
const WARM_UP: u64 = 20;

/// The MPC process of ramp.
#[derive(Debug, Parser)]
#[command(name = NAME, version, about)]
struct Args {
    #[command(flatten)]
    common: CommonArgs,
    /// Overrides `[controller] kind`: nominal, nominal-low-mu or risk-averse.
    #[arg(long)]
    controller: Option<String>,
    /// Overrides `[controller] rate_hz` (Hz).
    #[arg(long)]
    rate_hz: Option<f64>,
    /// Overrides `[controller] tick_budget_ms` (ms).
    #[arg(long)]
    tick_budget_ms: Option<f64>,
    /// Overrides `[controller] backend`: condensed-ipm or clarabel.
    #[arg(long)]
    backend: Option<String>,
    /// Reference file; default: the built-in racing line.
    #[arg(long, value_name = "FILE")]
    reference: Option<PathBuf>,
    /// Vehicle TOML file; default: the built-in config/vehicle.toml.
    #[arg(long, value_name = "FILE")]
    vehicle: Option<PathBuf>,
    /// Fault plan (TOML, docs/faults.md) whose `controller` part this process injects into
    /// its ticks; overrides `[controller] faults`.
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
    controller: ControllerTable,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct ControllerTable {
    #[serde(default = "default_kind")]
    kind: String,
    #[serde(default)]
    rate_hz: Option<f64>,
    #[serde(default)]
    tick_budget_ms: Option<f64>,
    #[serde(default = "default_backend")]
    backend: String,
    #[serde(default = "default_prime")]
    prime_iterations: usize,
    #[serde(default = "default_wake_timeout_ms")]
    wake_timeout_ms: u64,
    #[serde(default)]
    faults: Option<PathBuf>,
}

fn default_kind() -> String {
    "nominal".to_owned()
}
fn default_backend() -> String {
    "condensed-ipm".to_owned()
}
fn default_prime() -> usize {
    100
}
fn default_wake_timeout_ms() -> u64 {
    20
}

impl Default for ControllerTable {
    fn default() -> Self {
        Self {
            kind: default_kind(),
            rate_hz: None,
            tick_budget_ms: None,
            backend: default_backend(),
            prime_iterations: default_prime(),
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
        "config/stack/controller.toml",
        BUILTIN,
    )
    .map_err(|e| e.to_string())?;
    let common = Common::from_tables(file.services, file.process, &args.common, &file_name)?;
    let table = file.controller;
    let kind: ControllerKind = args
        .controller
        .as_deref()
        .unwrap_or(&table.kind)
        .parse()
        .map_err(|e| format!("{file_name}: `controller.kind`: {e}"))?;
    let backend: BackendKind = args
        .backend
        .as_deref()
        .unwrap_or(&table.backend)
        .parse()
        .map_err(|e| format!("{file_name}: `controller.backend`: {e}"))?;
    let rate = args
        .rate_hz
        .or(table.rate_hz)
        .unwrap_or(kind.default_rate_hz());
    if !(rate.is_finite() && rate > 0.0 && rate <= 1000.0) {
        return Err(format!(
            "{file_name}: `controller.rate_hz` must be in (0, 1000] Hz, got {rate}"
        ));
    }
    // A tick must leave the rest of its period for publishing and the scheduler's jitter.
    let budget_ms = args
        .tick_budget_ms
        .or(table.tick_budget_ms)
        .unwrap_or(TICK_BUDGET_OF_PERIOD * 1e3 / rate);
    let budget = spec::tick_budget_from_ms(budget_ms)
        .map_err(|e| format!("{file_name}: `controller.tick_budget_ms` {e}"))?;
    if !(1..=1000).contains(&table.wake_timeout_ms) {
        return Err(format!(
            "{file_name}: `controller.wake_timeout_ms` must be in 1..=1000, got {}",
            table.wake_timeout_ms
        ));
    }
    let vehicle = match &args.vehicle {
        Some(p) => VehicleConfig::load(p).map_err(|e| e.to_string())?,
        None => VehicleConfig::builtin(),
    };
    let tires = TireSets::builtin();
    let mut spec = ControllerSpec::new(kind);
    spec.backend = backend;
    spec.tick_budget = Some(budget);
    let reference_file = match &args.reference {
        Some(p) => ReferenceFile::load(p).map_err(|e| e.to_string())?,
        None => ReferenceFile::builtin(),
    };
    let reference = reference_file
        .reference("the reference file", spec.mpc.planning_margin_m)
        .map_err(|e| e.to_string())?;
    let planner = spec::build(&spec, &vehicle, &tires, &reference)
        .map_err(|e| format!("building the {kind} controller: {e}"))?;
    let faults = args
        .faults
        .as_ref()
        .or(table.faults.as_ref())
        .map(|path| {
            ProcessFaults::load(
                path,
                FaultPlan::controller_part,
                reference.lap_m(),
                "controller",
            )
        })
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
        &["estimator_bridge", "actuator_bridge"],
    )?;
    let hist = Arc::clone(&started.histograms);
    let timing = ControllerTiming {
        period_ns: (1e9 / rate).round() as u64,
        wake_timeout: core::time::Duration::from_millis(table.wake_timeout_ms),
        prime_iterations: table.prime_iterations,
        lap_m: reference.lap_m(),
    };
    let mut process = ControllerProcess::new(
        &started.node,
        &common.services,
        planner,
        timing,
        Arc::clone(&hist),
    )
    .map_err(|e| e.to_string())?;
    if let Some(f) = faults {
        process = process.with_faults(f.announced(NAME));
    }
    eprintln!(
        "{NAME}: {kind} at {rate} Hz ({}, tick budget {budget_ms} ms), waiting for states on {}",
        backend_name(backend),
        common.services.state
    );

    // From here on the loop thread's small allocations come from the pool.
    GLOBAL.0.enable_current_thread();
    let silent_peer = format!(
        "no state yet on {} after {} s; still waiting (is estimator_bridge up?)",
        common.services.state, common.process.peer_timeout_s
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
            "{NAME}: faults: {} ticks dropped, {} busy, {} stalls ({:.1} ms), {} restarts",
            f.ticks_dropped, f.ticks_busy, f.stalls, f.stalled_ms, f.restarts
        );
    }
    let extra = serde_json::json!({
        "controller": kind.name(),
        "rate_hz": rate,
        "tick_budget_ms": budget_ms,
        "stats": process.stats(),
        "faults": faults,
        "steady_state": end.steady_json(),
        "failure": end.failure.as_ref().map(ToString::to_string),
    });
    started.write_report(NAME, &common.process.report_dir, extra)?;
    end.into_result()
}

fn backend_name(b: BackendKind) -> &'static str {
    match b {
        BackendKind::CondensedIpm => "condensed-ipm",
        BackendKind::Clarabel => "clarabel",
    }
}
