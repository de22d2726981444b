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
use actuator_bridge::{Actuator, ActuatorSettings, BUILTIN_MARGIN_M, StopPath};
use clap::Parser;
use controller::reference::ReferenceFile;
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
    /// Reference file (the racing line the states refer to, which the fallback's safe stop
    /// follows); default: the built-in config/reference/racing_line.json. Must be the
    /// estimator's and the controller's.
    #[arg(long, value_name = "FILE")]
    reference: Option<PathBuf>,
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
    #[serde(default)]
    safe_stop: SafeStopTable,
}

/// The `[safe_stop]` table: the fallback's safe stop (docs/faults.md). Every key is optional;
/// a missing one keeps the default of `actuator_bridge::SafeStopSettings`.
#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct SafeStopTable {
    base_decel_mps2: Option<f64>,
    mu: Option<f64>,
    grip_use: Option<f64>,
    preview_time_s: Option<f64>,
    preview_min_m: Option<f64>,
    damping: Option<f64>,
    yaw_damping_s: Option<f64>,
    steer_feedback_max_rad: Option<f64>,
    blend_s: Option<f64>,
    follow_plan: Option<bool>,
    edge_margin_m: Option<f64>,
    corner_grip_share: Option<f64>,
    profile_brake_share: Option<f64>,
    profile_band_mps: Option<f64>,
    low_speed_mps: Option<f64>,
    low_speed_decel_mps2: Option<f64>,
    hold_speed_mps: Option<f64>,
    hold_decel_mps2: Option<f64>,
    sideslip_limit_rad: Option<f64>,
    sideslip_gain: Option<f64>,
    slide_rad: Option<f64>,
    rear_slip_limit: Option<f64>,
}

impl SafeStopTable {
    /// `settings` with the keys given here.
    fn apply(&self, settings: &mut ActuatorSettings) {
        let set = &mut settings.safe_stop;
        if let Some(v) = self.base_decel_mps2 {
            settings.fallback_decel_mps2 = v;
        }
        for (key, field) in [
            (self.mu, &mut set.mu),
            (self.grip_use, &mut set.grip_use),
            (self.preview_time_s, &mut set.preview_time_s),
            (self.preview_min_m, &mut set.preview_min_m),
            (self.damping, &mut set.damping),
            (self.yaw_damping_s, &mut set.yaw_damping_s),
            (self.steer_feedback_max_rad, &mut set.steer_feedback_max_rad),
            (self.blend_s, &mut set.blend_s),
            (self.edge_margin_m, &mut set.edge_margin_m),
            (self.corner_grip_share, &mut set.corner_grip_share),
            (self.profile_brake_share, &mut set.profile_brake_share),
            (self.profile_band_mps, &mut set.profile_band_mps),
            (self.low_speed_mps, &mut set.low_speed_mps),
            (self.low_speed_decel_mps2, &mut set.low_speed_decel_mps2),
            (self.hold_speed_mps, &mut set.hold_speed_mps),
            (self.hold_decel_mps2, &mut set.hold_decel_mps2),
            (self.sideslip_limit_rad, &mut set.sideslip_limit_rad),
            (self.sideslip_gain, &mut set.sideslip_gain),
            (self.slide_rad, &mut set.slide_rad),
            (self.rear_slip_limit, &mut set.rear_slip_limit),
        ] {
            if let Some(v) = key {
                *field = v;
            }
        }
        if let Some(v) = self.follow_plan {
            set.follow_plan = v;
        }
    }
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
    rt_process::startup::exit_code(NAME, run(Args::parse()))
}

fn run(args: Args) -> Result<(), String> {
    let (file, file_name): (File, String) = load_config(
        args.common.config.as_deref(),
        "config/stack/actuator_bridge.toml",
        BUILTIN,
    )
    .map_err(|e| e.to_string())?;
    let common = Common::from_tables(file.services, file.process, &args.common, &file_name)?;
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
    let mut settings =
        ActuatorSettings::for_vehicle_and_tires(&vehicle, &TireSets::builtin().nominal);
    file.safe_stop.apply(&mut settings);
    let reference = match &args.reference {
        Some(p) => ReferenceFile::load(p).map_err(|e| e.to_string())?,
        None => ReferenceFile::builtin(),
    };
    let stop_path =
        StopPath::from_reference_file(&reference, "the reference file", BUILTIN_MARGIN_M)
            .map_err(|e| e.to_string())?;
    let mut actuator = Actuator::with_path(settings, &stop_path)
        .map_err(|e| format!("{file_name}: actuator settings: {e}"))?;
    // The gains of the plans' feedback law, for plans that ask for it (the risk-averse MPC's).
    let lap = reference
        .reference("the reference file", BUILTIN_MARGIN_M)
        .map_err(|e| e.to_string())?;
    let gains =
        actuator_bridge::plan_feedback_gains(&vehicle.chassis, &lap, &TireSets::builtin().nominal)
            .map_err(|e| format!("the plans' feedback gains: {e}"))?;
    actuator.set_plan_feedback(Some(gains));

    if args.common.check_config {
        rt_process::startup::print_checked(NAME, &file_name, &common);
        return Ok(());
    }
    let mut started = rt_process::startup::start_measured(
        NAME,
        &common.process,
        METRICS,
        &["controller", "estimator_bridge", "plant_sim"],
    )?;
    let hist = Arc::clone(&started.histograms);
    let mut process = ActuatorProcess::new(
        &started.node,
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
    // The warm-up's lateness (page faults, first connections) is not the loop's.
    let end =
        rt_process::finish::drive_counted(&mut process, &settings, &GLOBAL.0, || hist.reset());
    let a = process.actuator().stats();
    let extra = serde_json::json!({
        "stats": process.stats(),
        "actuator": {
            "plans_accepted": a.plans_accepted,
            "plans_rejected": a.plans_rejected,
            "fallback_episodes": a.fallback_episodes,
            "first_fallback_ns": a.first_fallback_ns,
            "first_tracking_after_fallback_ns": a.first_tracking_after_fallback_ns,
        },
        "steady_state": end.steady_json(),
        "failure": end.failure.as_ref().map(ToString::to_string),
    });
    started.write_report(NAME, &common.process.report_dir, extra)?;
    end.into_result()
}
