//! `ramp stack`: the real-time stack as separate processes over iceoryx2 — `plant_sim`,
//! `estimator_bridge`, `controller`, `actuator_bridge` — run in real time for one scenario,
//! stopped cleanly, and their results and latency reports gathered (docs/stack.md).
//!
//! With `--faults FILE` (a fault plan, docs/faults.md) the controller injects the plan's
//! controller faults into its ticks and the estimator bridge its INS faults into the samples
//! ("Faults inside the processes"); the plan is validated here before any process starts.
//!
//! The four binaries are looked for in `--bin-dir`, else next to the running executable (and
//! its parent directory, for a test binary in `target/<profile>/deps/`): build them with
//! `cargo build --release -p plant -p estimator_bridge -p controller -p actuator_bridge`.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use closed_loop::World;
use controller::reference::ReferenceFile;
use controller::spec::{ControllerKind, ControllerSpec};
use latency::Report;
use model::TireSets;
use model::scenario::Scenario;
use rt_process::ipc;
use serde::Serialize;
use shared_types::{Health, HealthState, ServiceNames, Source};

use crate::cmd::args::VehicleArg;

/// The process binaries, in start order (the plant last: it holds the car until the others
/// track a plan, but the order does not matter for correctness).
pub const PROCESSES: [&str; 4] = [
    "actuator_bridge",
    "controller",
    "estimator_bridge",
    "plant_sim",
];

/// Run the stack of processes in real time on a scenario.
#[derive(Debug, Clone, clap::Args)]
pub struct Args {
    /// Scenario: a shipped name (dry, wet) or a TOML file.
    #[arg(long, default_value = "wet")]
    pub scenario: String,
    /// nominal, nominal-low-mu or risk-averse.
    #[arg(long, default_value = "nominal")]
    pub controller: String,
    /// Flying laps after the out-lap.
    #[arg(long, default_value_t = 1)]
    pub laps: u32,
    /// Where the car starts, on the racing line [m of its arc length].
    #[arg(long, default_value_t = closed_loop::runner::DEFAULT_START_S_M)]
    pub start_s: f64,
    /// Controller rate [Hz] (default: the paper's for the controller).
    #[arg(long)]
    pub rate_hz: Option<f64>,
    /// QP backend: condensed-ipm or clarabel.
    #[arg(long, default_value = "condensed-ipm")]
    pub backend: String,
    /// Simulated time limit [s].
    #[arg(long, default_value_t = 120.0)]
    pub max_time_s: f64,
    /// Directory of the processes' reports and logs.
    #[arg(long, value_name = "DIR", default_value = "out/stack")]
    pub report_dir: PathBuf,
    /// Directory of the process binaries (default: next to this executable).
    #[arg(long, value_name = "DIR")]
    pub bin_dir: Option<PathBuf>,
    /// Service-name prefix of this stack (default `ramp-stack-<pid>`, so that stacks and
    /// tests can run side by side).
    #[arg(long)]
    pub service_prefix: Option<String>,
    /// Prefix of iceoryx2's resource files.
    #[arg(long, default_value = "ramp_")]
    pub iceoryx2_prefix: String,
    /// Pin the processes: plant and estimator on CPU 0, controller and actuator on CPU 1
    /// (the configs' `[process] cpu` otherwise).
    #[arg(long)]
    pub pin: bool,
    /// Run under SCHED_FIFO: actuator 80, plant 75, estimator 70, controller 60 (each
    /// process warns and runs on if refused).
    #[arg(long)]
    pub rt: bool,
    /// Also run the same start, scenario and controller in the lock-step simulator (after the
    /// stack) and print both outcomes.
    #[arg(long)]
    pub compare_lockstep: bool,
    /// Also write the summary as JSON to this file.
    #[arg(long, value_name = "FILE")]
    pub json: Option<PathBuf>,
    #[command(flatten)]
    pub vehicle: VehicleArg,
    /// Fault injection (issue 8): the process `--kill-after-s` SIGKILLs: controller
    /// (default), estimator_bridge or actuator_bridge.
    #[arg(long, value_name = "PROCESS", default_value = "controller")]
    pub kill: String,
    /// SIGKILL the `--kill` process this long [s of wall time] after the car is released
    /// (the actuator's first `Running` health report).
    #[arg(long, value_name = "S", alias = "kill-controller-after-s")]
    pub kill_after_s: Option<f64>,
    /// With `--kill-after-s`: start a new one this long [s] after the kill.
    #[arg(
        long,
        value_name = "S",
        requires = "kill_after_s",
        alias = "restart-controller-after-s"
    )]
    pub restart_after_s: Option<f64>,
    /// Fault plan (TOML, docs/faults.md): the controller injects its `controller` part into
    /// its ticks, the estimator bridge its `estimator` part into the INS samples. Times are
    /// counted from each process's first input.
    #[arg(long, value_name = "FILE")]
    pub faults: Option<PathBuf>,
}

/// What `--faults` did in the processes, from their reports.
#[derive(Debug, Clone, Default, Serialize)]
pub struct FaultCounters {
    /// The fault file.
    pub file: PathBuf,
    /// The controller's `faults` (ticks dropped, busy, stalls, restarts) and its ticks held
    /// for want of a new valid state.
    pub controller: Option<serde_json::Value>,
    pub controller_ticks: Option<u64>,
    pub controller_ticks_held: Option<u64>,
    /// The estimator bridge's `faults` (samples dropped, altered, rejected, accepted) and the
    /// samples it rejected in all.
    pub estimator: Option<serde_json::Value>,
    pub estimator_rejected: Option<u64>,
    /// The actuator's iterations per mode (tracking, stale, fallback, no plan) [1 ms each]
    /// and its fallback episodes.
    pub actuator_mode_iterations: Option<serde_json::Value>,
    pub actuator_fallback_episodes: Option<u64>,
}

/// What `--kill-after-s` did, in `CLOCK_MONOTONIC` ns (the clock every process stamps by, so
/// comparable with the actuator's `first_fallback_ns`).
#[derive(Debug, Clone, Default, Serialize)]
pub struct Kill {
    /// The process killed.
    pub process: String,
    /// When the car was released (the actuator's first `Running` report was received).
    pub released_ns: u64,
    /// When the SIGKILL was sent.
    pub killed_ns: u64,
    /// When the new controller was started, if it was.
    pub restarted_ns: Option<u64>,
}

/// The index in [`PROCESSES`] of the process `--kill` names (the plant is the car: killing
/// it ends the run, so it is not one of them).
fn kill_target(name: &str) -> anyhow::Result<usize> {
    PROCESSES
        .iter()
        .position(|p| *p == name && *p != "plant_sim")
        .ok_or_else(|| {
            anyhow::anyhow!(
                "--kill `{name}`: expected controller, estimator_bridge or actuator_bridge"
            )
        })
}

/// What one process left behind.
#[derive(Debug, Clone, Serialize)]
pub struct ProcessResult {
    /// The binary.
    pub name: String,
    /// Its exit code (`None`: killed by a signal).
    pub exit_code: Option<i32>,
    /// Whether it had to be SIGKILLed after SIGTERM.
    pub killed: bool,
    /// Its latency report, if it wrote one.
    pub report: Option<Report>,
    /// Its log file (stderr and stdout).
    pub log: PathBuf,
}

/// The health reports one process published during the run.
#[derive(Debug, Clone, Default, Serialize)]
pub struct HealthSummary {
    /// The process.
    pub process: String,
    /// Reports received.
    pub reports: u64,
    /// Reports in `Degraded` state.
    pub degraded: u64,
    /// The state of the last report (`starting`, `running`, `degraded`, `stopping`).
    pub last_state: Option<String>,
}

fn state_name(s: HealthState) -> &'static str {
    match s {
        HealthState::Starting => "starting",
        HealthState::Running => "running",
        HealthState::Degraded => "degraded",
        HealthState::Stopping => "stopping",
    }
}

/// The process that publishes as `source`.
fn process_of(source: Source) -> Option<&'static str> {
    Some(match source {
        Source::Plant => "plant_sim",
        Source::Estimator => "estimator_bridge",
        Source::Controller => "controller",
        Source::Actuator => "actuator_bridge",
        Source::Ins | Source::Harness => return None,
    })
}

/// What a stack run measured.
#[derive(Debug, Clone, Serialize)]
pub struct StackSummary {
    /// Scenario and controller.
    pub scenario: String,
    pub controller: String,
    /// The plant's run outcome (`run` of its report), if it reported.
    pub run: Option<serde_json::Value>,
    /// Whether every lap was completed.
    pub completed: bool,
    /// Wall time of the run [s].
    pub wall_s: f64,
    /// Each process, in [`PROCESSES`] order.
    pub processes: Vec<ProcessResult>,
    /// The lock-step run of the same case (`--compare-lockstep`): its outcome and lap times.
    pub lockstep: Option<serde_json::Value>,
    /// The health reports of each process, in [`PROCESSES`] order.
    pub health: Vec<HealthSummary>,
    /// The kill and restart, if asked for.
    pub kill: Option<Kill>,
    /// What `--faults` did, if given.
    pub faults: Option<FaultCounters>,
}

impl StackSummary {
    /// The report of process `name`.
    pub fn report(&self, name: &str) -> Option<&Report> {
        self.processes
            .iter()
            .find(|p| p.name == name)
            .and_then(|p| p.report.as_ref())
    }
}

/// Where the process binaries are: `dir` if given, else the directory of the running
/// executable or its parent.
///
/// # Errors
///
/// Names the binaries that were not found and how to build them.
pub fn find_binaries(dir: Option<&Path>) -> anyhow::Result<PathBuf> {
    let candidates: Vec<PathBuf> = match dir {
        Some(d) => vec![d.to_owned()],
        None => {
            let exe = std::env::current_exe().context("locating the running executable")?;
            let parent = exe.parent().map(Path::to_owned).unwrap_or_default();
            let grand = parent.parent().map(Path::to_owned);
            std::iter::once(parent).chain(grand).collect()
        }
    };
    for d in &candidates {
        if PROCESSES.iter().all(|p| d.join(p).is_file()) {
            return Ok(d.clone());
        }
    }
    bail!(
        "the process binaries {} are not in {}; build them with `cargo build -p plant -p \
         estimator_bridge -p controller -p actuator_bridge` (same profile) or pass --bin-dir",
        PROCESSES.join(", "),
        candidates
            .iter()
            .map(|d| d.display().to_string())
            .collect::<Vec<_>>()
            .join(" or ")
    )
}

fn signal(child: &Child, sig: i32) {
    if let Ok(pid) = i32::try_from(child.id()) {
        // SAFETY: plain system call on a child we spawned and have not yet reaped.
        unsafe {
            libc::kill(pid, sig);
        }
    }
}

/// Sends SIGTERM, waits up to `grace` for the exit, then SIGKILLs. Returns `(exit code,
/// killed)`.
fn stop(child: &mut Child, grace: Duration) -> (Option<i32>, bool) {
    if let Ok(Some(status)) = child.try_wait() {
        return (status.code(), false);
    }
    signal(child, libc::SIGTERM);
    let until = Instant::now() + grace;
    while Instant::now() < until {
        if let Ok(Some(status)) = child.try_wait() {
            return (status.code(), false);
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    let _ = child.kill();
    (child.wait().ok().and_then(|s| s.code()), true)
}

fn tail(path: &Path, lines: usize) -> String {
    let text = std::fs::read_to_string(path).unwrap_or_default();
    let all: Vec<&str> = text.lines().collect();
    all[all.len().saturating_sub(lines)..].join("\n")
}

/// Runs the stack and gathers the results.
///
/// # Errors
///
/// Bad arguments, missing binaries, a process that could not start or died before the plant
/// finished (its log's tail is in the error).
pub fn run_stack(args: &Args) -> anyhow::Result<StackSummary> {
    let kind: ControllerKind = args.controller.parse()?;
    anyhow::ensure!(args.laps >= 1, "--laps must be at least 1");
    anyhow::ensure!(
        args.max_time_s.is_finite() && args.max_time_s > 0.0,
        "--max-time-s must be positive"
    );
    let vehicle = args.vehicle.load()?;
    let tires = TireSets::builtin();
    let spec = ControllerSpec::new(kind);
    let file = ReferenceFile::builtin();
    let name = "config/reference/racing_line.json";
    let reference = file.reference(name, spec.mpc.planning_margin_m)?;
    let world = World::new(vehicle, tires.nominal, reference, file.path(name)?);
    Scenario::resolve(&args.scenario, world.track.lap_length()).context("loading the scenario")?;
    anyhow::ensure!(
        args.start_s.is_finite(),
        "--start-s must be a finite arc length"
    );
    // A bad fault plan stops the run here, before any process starts.
    let fault_file = match &args.faults {
        Some(f) => {
            closed_loop::faults::FaultPlan::load(f).context("--faults")?;
            Some(std::path::absolute(f).with_context(|| format!("--faults {}", f.display()))?)
        }
        None => None,
    };
    let car = world.initial_state(args.start_s, 0.0);
    let start = format!(
        "{},{},{},{},{},{},{},{}",
        car.x, car.y, car.psi, car.r, car.v, car.beta, car.omega_r, car.d_fz
    );
    eprintln!(
        "ramp stack: start at s = {} m of the racing line: x,y,psi,r,v,beta,omega_r,d_fz = {start}",
        args.start_s
    );
    let bin_dir = find_binaries(args.bin_dir.as_deref())?;
    let prefix = args
        .service_prefix
        .clone()
        .unwrap_or_else(|| format!("ramp-stack-{}", std::process::id()));
    std::fs::create_dir_all(&args.report_dir)
        .with_context(|| format!("creating {}", args.report_dir.display()))?;
    for p in PROCESSES {
        let _ = std::fs::remove_file(args.report_dir.join(format!("{p}.latency.json")));
    }

    // Watch the processes' health reports on our own node (which also removes dead nodes'
    // resources under the prefix before anything starts).
    let names = ServiceNames::with_prefix(&prefix)
        .map_err(|e| anyhow::anyhow!("--service-prefix {prefix:?}: {e}"))?;
    let iox = ipc::config(&args.iceoryx2_prefix).map_err(|e| anyhow::anyhow!("{e}"))?;
    let (node, _) = ipc::create_node("ramp_stack", &iox).map_err(|e| anyhow::anyhow!("{e}"))?;
    let health_sub = names
        .open_or_create::<Health, _>(&node)
        .map_err(|e| anyhow::anyhow!("opening the health service: {e:?}"))?
        .subscriber_builder()
        .buffer_size(8)
        .create()
        .map_err(|e| anyhow::anyhow!("subscribing to health: {e:?}"))?;
    let mut health: Vec<HealthSummary> = PROCESSES
        .iter()
        .map(|p| HealthSummary {
            process: p.to_string(),
            ..HealthSummary::default()
        })
        .collect();
    let drain_health = |health: &mut [HealthSummary]| {
        let _ = ipc::receive_all(&health_sub, |h: Health| {
            let (Ok(source), Ok(state)) = (h.header.source(), h.state()) else {
                return;
            };
            if h.validate().is_err() {
                return;
            }
            if let Some(p) = process_of(source)
                && let Some(entry) = health.iter_mut().find(|e| e.process == p)
            {
                entry.reports += 1;
                if state == HealthState::Degraded {
                    entry.degraded += 1;
                }
                entry.last_state = Some(state_name(state).to_owned());
            }
        });
    };

    let began = Instant::now();
    let mut children: Vec<(&str, Child, PathBuf)> = Vec::new();
    let spawn_one = |k: usize, p: &'static str, log: &Path| -> anyhow::Result<Child> {
        let out =
            std::fs::File::create(log).with_context(|| format!("creating {}", log.display()))?;
        let err = out.try_clone()?;
        let mut cmd = Command::new(bin_dir.join(p));
        cmd.arg("--service-prefix")
            .arg(&prefix)
            .arg("--iceoryx2-prefix")
            .arg(&args.iceoryx2_prefix)
            .arg("--report-dir")
            .arg(&args.report_dir)
            .stdin(Stdio::null())
            .stdout(out)
            .stderr(err);
        if args.pin {
            cmd.arg("--cpu").arg(if k < 2 { "1" } else { "0" });
        }
        if args.rt {
            let prio = match p {
                "actuator_bridge" => "80",
                "plant_sim" => "75",
                "estimator_bridge" => "70",
                _ => "60",
            };
            cmd.arg("--fifo-priority").arg(prio);
        }
        if let Some(v) = &args.vehicle.path {
            cmd.arg("--vehicle").arg(v);
        }
        if let Some(f) = &fault_file
            && matches!(p, "controller" | "estimator_bridge")
        {
            cmd.arg("--faults").arg(f);
        }
        match p {
            "controller" => {
                cmd.arg("--controller").arg(kind.name());
                cmd.arg("--backend").arg(&args.backend);
                if let Some(r) = args.rate_hz {
                    cmd.arg("--rate-hz").arg(r.to_string());
                }
            }
            "plant_sim" => {
                cmd.arg("--scenario")
                    .arg(&args.scenario)
                    .arg("--laps")
                    .arg(args.laps.to_string())
                    .arg("--max-time-s")
                    .arg(args.max_time_s.to_string())
                    // `=`: the numbers may start with '-'.
                    .arg(format!("--start={start}"));
            }
            _ => {}
        }
        cmd.spawn()
            .with_context(|| format!("starting {}", bin_dir.join(p).display()))
    };
    let spawn_all = |children: &mut Vec<(&str, Child, PathBuf)>| -> anyhow::Result<()> {
        for (k, p) in PROCESSES.iter().enumerate() {
            let log = args.report_dir.join(format!("{p}.log"));
            let child = spawn_one(k, p, &log)?;
            children.push((p, child, log));
        }
        Ok(())
    };
    if let Err(e) = spawn_all(&mut children) {
        for (_, c, _) in &mut children {
            stop(c, Duration::from_secs(2));
        }
        return Err(e);
    }
    eprintln!(
        "ramp stack: {} on {}, services {prefix}/v1/*, logs and reports in {}",
        kind,
        args.scenario,
        args.report_dir.display()
    );

    // Wait for the plant to finish; any other process ending first is a failure.
    let limit = Duration::from_secs_f64(args.max_time_s + 90.0);
    let plant = children.len() - 1;
    let mut early: Option<(String, Option<i32>, PathBuf)> = None;
    let mut plant_exit = None;
    let victim = kill_target(&args.kill)?;
    let mut kill = args.kill_after_s.map(|_| Kill {
        process: PROCESSES[victim].to_owned(),
        ..Kill::default()
    });
    // Whether the victim is dead on purpose (killed, not yet restarted).
    let mut victim_dead = false;
    'wait: while began.elapsed() < limit {
        for (k, (p, c, log)) in children.iter_mut().enumerate() {
            if k == victim && victim_dead {
                continue;
            }
            if let Ok(Some(status)) = c.try_wait() {
                if k == plant {
                    plant_exit = Some(status.code());
                } else {
                    early = Some((p.to_string(), status.code(), log.clone()));
                }
                break 'wait;
            }
        }
        drain_health(&mut health);
        if let (Some(after), Some(kill)) = (args.kill_after_s, kill.as_mut()) {
            let now = shared_types::rt::now_ns();
            let actuator_running = health.iter().any(|h| {
                h.process == "actuator_bridge" && h.last_state.as_deref() == Some("running")
            });
            if kill.released_ns == 0 && actuator_running {
                kill.released_ns = now;
            }
            if kill.released_ns > 0
                && kill.killed_ns == 0
                && now >= kill.released_ns + (after * 1e9) as u64
            {
                let c = &mut children[victim].1;
                let _ = c.kill(); // SIGKILL: no cleanup of its own.
                let _ = c.wait();
                kill.killed_ns = shared_types::rt::now_ns();
                victim_dead = true;
                eprintln!("ramp stack: SIGKILLed the {}", kill.process);
            }
            if let Some(again) = args.restart_after_s
                && victim_dead
                && kill.restarted_ns.is_none()
                && now >= kill.killed_ns + (again * 1e9) as u64
            {
                let name = PROCESSES[victim];
                let log = args.report_dir.join(format!("{name}.restarted.log"));
                match spawn_one(victim, name, &log) {
                    Ok(child) => {
                        children[victim] = (name, child, log);
                        kill.restarted_ns = Some(shared_types::rt::now_ns());
                        victim_dead = false;
                        eprintln!("ramp stack: restarted the {name}");
                    }
                    Err(e) => {
                        for (_, c, _) in &mut children {
                            stop(c, Duration::from_secs(2));
                        }
                        return Err(e);
                    }
                }
            }
        }
        std::thread::sleep(Duration::from_millis(if kill.is_some() { 5 } else { 50 }));
    }
    let mut processes = Vec::new();
    for (k, (p, c, log)) in children.iter_mut().enumerate() {
        let (code, killed) = if k == plant && plant_exit.is_some() {
            (plant_exit.flatten(), false)
        } else {
            stop(c, Duration::from_secs(5))
        };
        drain_health(&mut health);
        let report = Report::read(&args.report_dir.join(format!("{p}.latency.json"))).ok();
        processes.push(ProcessResult {
            name: p.to_string(),
            exit_code: code,
            killed,
            report,
            log: log.clone(),
        });
    }
    if let Some((p, code, log)) = early {
        bail!(
            "{p} exited ({code:?}) before the run ended; the end of {}:\n{}",
            log.display(),
            tail(&log, 15)
        );
    }
    if plant_exit.is_none() {
        bail!(
            "the run did not end within {:.0} s of wall time; see the logs in {}",
            limit.as_secs_f64(),
            args.report_dir.display()
        );
    }
    let run = processes
        .iter()
        .find(|p| p.name == "plant_sim")
        .and_then(|p| p.report.as_ref())
        .and_then(|r| r.extra.get("run").cloned());
    let completed = run
        .as_ref()
        .and_then(|r| r.get("outcome"))
        .and_then(|o| o.as_str())
        == Some("completed");
    if run.is_none() {
        let log = &processes[plant].log;
        bail!(
            "plant_sim wrote no report; the end of {}:\n{}",
            log.display(),
            tail(log, 15)
        );
    }
    let wall_s = began.elapsed().as_secs_f64();
    let lockstep = if args.compare_lockstep {
        Some(lockstep(args, kind, &world, &tires)?)
    } else {
        None
    };
    let faults = fault_file.map(|file| fault_counters(file, &processes));
    Ok(StackSummary {
        scenario: args.scenario.clone(),
        controller: kind.name().to_owned(),
        run,
        completed,
        wall_s,
        processes,
        lockstep,
        health,
        kill,
        faults,
    })
}

/// The fault counters of the processes' reports.
fn fault_counters(file: PathBuf, processes: &[ProcessResult]) -> FaultCounters {
    let extra = |name: &str| {
        processes
            .iter()
            .find(|p| p.name == name)
            .and_then(|p| p.report.as_ref())
            .map(|r| &r.extra)
    };
    let ctl = extra("controller");
    let est = extra("estimator_bridge");
    let act = extra("actuator_bridge");
    FaultCounters {
        file,
        controller: ctl.map(|e| e["faults"].clone()).filter(|v| !v.is_null()),
        controller_ticks: ctl.and_then(|e| e["stats"]["ticks"].as_u64()),
        controller_ticks_held: ctl.and_then(|e| e["stats"]["ticks_held"].as_u64()),
        estimator: est.map(|e| e["faults"].clone()).filter(|v| !v.is_null()),
        estimator_rejected: est.and_then(|e| e["stats"]["rejected"].as_u64()),
        actuator_mode_iterations: act.map(|e| e["stats"]["mode_iterations"].clone()),
        actuator_fallback_episodes: act.and_then(|e| e["actuator"]["fallback_episodes"].as_u64()),
    }
}

/// The same case in the lock-step simulator: outcome, where, lap times.
fn lockstep(
    args: &Args,
    kind: ControllerKind,
    world: &World,
    tires: &TireSets,
) -> anyhow::Result<serde_json::Value> {
    let mut spec = ControllerSpec::new(kind);
    spec.backend = args.backend.parse()?;
    let mut planner =
        closed_loop::controllers::build(&spec, &world.vehicle, tires, &world.reference)
            .context("building the lock-step controller")?;
    let scenario = Scenario::resolve(&args.scenario, world.track.lap_length())?;
    let mut run_spec = closed_loop::RunSpec::new(
        scenario,
        args.laps,
        args.rate_hz.unwrap_or(kind.default_rate_hz()),
    );
    run_spec.start_s_m = args.start_s;
    run_spec.max_time_s = args.max_time_s;
    run_spec.trace_every_ms = 0;
    let r = closed_loop::run(world, &run_spec, planner.as_mut()).context("the lock-step run")?;
    Ok(serde_json::json!({
        "outcome": r.outcome.label(),
        "where_s_m": r.outcome.where_s(),
        "lap_times_s": r.lap_times_s,
        "top_speed_mps": r.top_speed_mps,
    }))
}

fn metric_line(report: &Report, name: &str) -> Option<String> {
    let m = report.metric(name)?;
    Some(format!(
        "  {:<18} {:<20} {:>8} {:>10.1} {:>10.1} {:>10.1} {:>10.1}",
        report.process, m.name, m.count, m.p50_us, m.p99_us, m.p999_us, m.max_us
    ))
}

/// Prints the run's outcome and the key latencies.
pub fn print_summary(s: &StackSummary) {
    let run = s.run.clone().unwrap_or_default();
    let outcome = run.get("outcome").and_then(|v| v.as_str()).unwrap_or("?");
    let laps = run
        .get("lap_times_s")
        .and_then(|v| v.as_array())
        .map(|a| {
            a.iter()
                .filter_map(|t| t.as_f64())
                .map(|t| format!("{t:.2}"))
                .collect::<Vec<_>>()
                .join("/")
        })
        .unwrap_or_default();
    println!(
        "stack: {} on {}: {outcome}{}{} (wall {:.1} s)",
        s.controller,
        s.scenario,
        if laps.is_empty() {
            String::new()
        } else {
            format!(", lap {laps} s")
        },
        run.get("where_s_m")
            .and_then(|v| v.as_f64())
            .map_or(String::new(), |w| format!(" at s = {w:.1} m")),
        s.wall_s
    );
    if let Some(l) = &s.lockstep {
        println!(
            "lock-step: {} on {}: {}{}{}",
            s.controller,
            s.scenario,
            l["outcome"].as_str().unwrap_or("?"),
            l["lap_times_s"]
                .as_array()
                .filter(|a| !a.is_empty())
                .map_or(String::new(), |a| format!(
                    ", lap {} s",
                    a.iter()
                        .filter_map(|t| t.as_f64())
                        .map(|t| format!("{t:.2}"))
                        .collect::<Vec<_>>()
                        .join("/")
                )),
            l["where_s_m"]
                .as_f64()
                .map_or(String::new(), |w| format!(" at s = {w:.1} m"))
        );
    }
    println!(
        "  {:<18} {:<20} {:>8} {:>10} {:>10} {:>10} {:>10}",
        "process", "metric [µs]", "count", "p50", "p99", "p99.9", "max"
    );
    let key = [
        ("estimator_bridge", "ipc.ins"),
        ("controller", "ipc.state"),
        ("controller", "tick"),
        ("actuator_bridge", "ipc.plan"),
        ("actuator_bridge", "ipc.state"),
        ("plant_sim", "ipc.command"),
        ("actuator_bridge", "loop.lateness"),
        ("plant_sim", "loop.lateness"),
        ("actuator_bridge", "e2e.ins_to_command"),
    ];
    for (p, m) in key {
        if let Some(line) = s.report(p).and_then(|r| metric_line(r, m)) {
            println!("{line}");
        }
    }
    for h in &s.health {
        println!(
            "  {:<18} health: {} reports, {} degraded, last {}",
            h.process,
            h.reports,
            h.degraded,
            h.last_state.as_deref().unwrap_or("-")
        );
    }
    if let Some(f) = &s.faults {
        let show =
            |v: &Option<serde_json::Value>| v.as_ref().map_or("-".to_owned(), |v| v.to_string());
        println!("  faults of {}:", f.file.display());
        println!(
            "  {:<18} {} ({} ticks run, {} held)",
            "controller",
            show(&f.controller),
            f.controller_ticks.map_or("-".to_owned(), |t| t.to_string()),
            f.controller_ticks_held
                .map_or("-".to_owned(), |t| t.to_string())
        );
        println!(
            "  {:<18} {} ({} samples rejected in all)",
            "estimator_bridge",
            show(&f.estimator),
            f.estimator_rejected
                .map_or("-".to_owned(), |t| t.to_string())
        );
        println!(
            "  {:<18} mode iterations (tracking, stale, fallback, no plan) {}, {} fallback episodes",
            "actuator_bridge",
            show(&f.actuator_mode_iterations),
            f.actuator_fallback_episodes
                .map_or("-".to_owned(), |t| t.to_string())
        );
    }
    for p in &s.processes {
        let steady = p.report.as_ref().and_then(|r| r.extra.get("steady_state"));
        println!(
            "  {:<18} exit {:?}{}, steady-state loop allocations {}",
            p.name,
            p.exit_code,
            if p.killed { " (SIGKILLed)" } else { "" },
            steady.map_or("-".to_owned(), |v| v.to_string())
        );
    }
}

/// `ramp stack`.
pub fn run_cmd(args: Args) -> anyhow::Result<()> {
    let summary = run_stack(&args)?;
    print_summary(&summary);
    println!(
        "reports: {}/*.latency.{{json,txt}}",
        args.report_dir.display()
    );
    if let Some(path) = &args.json {
        let text = serde_json::to_string_pretty(&summary)?;
        std::fs::write(path, text + "\n").with_context(|| format!("writing {}", path.display()))?;
        println!("wrote {}", path.display());
    }
    Ok(())
}
