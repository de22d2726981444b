//! `ramp bench`: tick latency of a controller over a closed-loop lap, in process.

use anyhow::Context;
use closed_loop::experiment::Lab;
use closed_loop::shadow::Shadow;
use closed_loop::{
    BackendKind, ControllerKind, ControllerSpec, ErrorPercentiles, Percentiles, RunResult, RunSpec,
    TickRecord, TickStats, controllers, run,
};
use model::scenario::Scenario;
use serde::Serialize;

use crate::cmd::args::{IterationArgs, TickBudgetArg, VehicleArg};
use crate::plot::{LineChart, Series};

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
    /// QP backend: condensed-ipm (default) or clarabel; both, comma-separated
    /// (`condensed-ipm,clarabel`), run them side by side in shadow mode on the same states.
    #[arg(long, value_delimiter = ',', default_value = "condensed-ipm")]
    pub backend: Vec<String>,
    /// Shadow mode: the nominal MPC drives the car at 100 Hz and the controller under test
    /// plans on the same states at its own rate, measured but not applied — a whole lap of
    /// realistic states whatever that controller would do with them.
    #[arg(long)]
    pub shadow: bool,
    /// Latency against M: run the risk-averse MPC in shadow mode once per sample count
    /// (comma-separated, each in 1..=200) and write a table, `bench_samples.json` and a plot
    /// to `--out`.
    #[arg(long, value_delimiter = ',')]
    pub samples_sweep: Vec<usize>,
    /// Threads of the risk-averse MPC's particle work and QP Gram updates (1 or 2; 2 starts
    /// one helper thread, see `controller::worker`; the plans are the same).
    #[arg(long, default_value_t = 1)]
    pub threads: usize,
    #[command(flatten)]
    pub iterations: IterationArgs,
    /// Shadow mode: write the states the shadow planner ticked on to this file, one tick a
    /// line (8 numbers), to replay them offline (`cargo bench -p controller --bench ra_tick`).
    #[arg(long)]
    pub dump_states: Option<std::path::PathBuf>,
    /// Closed loop, one run: write every tick to this CSV file, one tick a row (simulated
    /// time, `s`, the tick's and its stages' wall times, the preparation after it, status,
    /// iterations, whether it solved the prepared QP, the prediction error, the step length
    /// and the particles lost): where the tail of the latency comes from.
    #[arg(long)]
    pub tick_log: Option<std::path::PathBuf>,
    /// Directory for the sweep's table, JSON and plot.
    #[arg(long, default_value = "out")]
    pub out: std::path::PathBuf,
    /// Pin the benchmark (plant and controller, one thread) to this CPU, as the deployed
    /// controller process is pinned: on a shared machine it keeps the scheduler from moving
    /// it mid-tick. Not with `--threads 2` (the helper would share the CPU).
    #[arg(long)]
    pub core: Option<usize>,
    #[command(flatten)]
    pub tick_budget: TickBudgetArg,
    #[command(flatten)]
    pub vehicle: VehicleArg,
    /// Run the benchmark this many times, one after the other, and print each run's
    /// percentiles and their spread (1..=100). Without a tick budget every run does the same
    /// ticks, so what differs is the machine. One backend, no `--samples-sweep`.
    #[arg(long, default_value_t = 1)]
    pub repeat: u32,
}

impl Args {
    /// One shadow-mode run of these arguments with `backend` and `samples`: what the
    /// side-by-side and the sample sweep measure per point.
    fn shadow_point(&self, backend: String, samples: Option<usize>) -> Args {
        Args {
            backend: vec![backend],
            samples,
            shadow: true,
            samples_sweep: Vec::new(),
            dump_states: None,
            tick_log: None,
            controller: self.controller.clone(),
            scenario: self.scenario.clone(),
            out: self.out.clone(),
            vehicle: self.vehicle.clone(),
            ..*self
        }
    }
}

/// The benchmark's report.
#[derive(Debug, Serialize)]
pub struct Report {
    pub controller: String,
    pub backend: String,
    /// Whether the controller ran in shadow mode (the nominal MPC drove).
    pub shadow: bool,
    pub samples: usize,
    /// Threads of the particle work (`--threads`).
    pub threads: usize,
    /// SQP iterations per tick.
    pub iterations_per_tick: usize,
    /// SQP iterations of the preparation phase between ticks (0: none).
    pub preparation_iterations: usize,
    pub horizon: usize,
    pub rate_hz: f64,
    pub scenario: String,
    pub outcome: String,
    pub ticks: u64,
    pub fresh_ticks: u64,
    /// The tick budget [ms] (`--tick-budget-ms`; none by default), and the ticks that
    /// reached it.
    pub tick_budget_ms: Option<f64>,
    pub over_budget_ticks: u64,
    pub tick: Percentiles,
    pub linearize: Percentiles,
    pub qp_solve: Percentiles,
    pub line_search: Percentiles,
    /// The preparation phase after each tick, off the latency path (zero without one).
    pub prepare: Percentiles,
    pub qp_iterations_mean: f64,
    pub qp_iterations_max: u32,
    /// SQP iterations per tick, mean (fewer than `iterations_per_tick` where a tick
    /// converged, failed or stopped after a short step).
    pub sqp_iterations_mean: f64,
    /// How far the car was from where each tick's preparation predicted it (in shadow mode
    /// the driver's car against the shadow's plans), and the ticks that solved the QP their
    /// preparation linearized.
    pub prediction_error: ErrorPercentiles,
    pub prepared_qp_ticks: u64,
}

impl Report {
    /// The report of a run of `args` with `spec` (the planner's kind, backend name and
    /// sample count in `planner`) that ended as `result`, whose measured ticks are `ticks`:
    /// the run's own, or in `shadow` mode the shadow planner's.
    fn new(
        args: &Args,
        spec: &ControllerSpec,
        planner: (ControllerKind, String, usize),
        shadow: bool,
        result: &RunResult,
        ticks: &TickStats,
        rate_hz: f64,
    ) -> Self {
        let (kind, backend, samples) = planner;
        let t = ticks;
        Report {
            controller: kind.to_string(),
            backend,
            shadow,
            samples,
            threads: spec.sqp.threads,
            iterations_per_tick: spec.iterations_per_tick,
            preparation_iterations: spec.preparation_iterations,
            horizon: spec.mpc.horizon,
            rate_hz,
            scenario: args.scenario.clone(),
            outcome: result.outcome.label().to_owned(),
            ticks: t.ticks,
            fresh_ticks: t.fresh,
            tick_budget_ms: args.tick_budget.ms,
            over_budget_ticks: t.over_budget,
            tick: Percentiles {
                p50_ms: t.p50_ms,
                p99_ms: t.p99_ms,
                max_ms: t.max_ms,
            },
            linearize: t.stages.linearize,
            qp_solve: t.stages.qp_solve,
            line_search: t.stages.line_search,
            prepare: t.stages.prepare,
            qp_iterations_mean: t.stages.qp_iterations_mean,
            qp_iterations_max: t.stages.qp_iterations_max,
            sqp_iterations_mean: t.stages.sqp_iterations_mean,
            prediction_error: t.prediction_error,
            prepared_qp_ticks: t.prepared_qp,
        }
    }
}

/// Run the benchmark and return its report.
pub fn measure(args: &Args) -> anyhow::Result<Report> {
    let kind: ControllerKind = args.controller.parse()?;
    let [backend] = args.backend.as_slice() else {
        anyhow::bail!("measure runs one backend; `side_by_side` runs several");
    };
    let backend: BackendKind = backend.parse()?;
    let lab = Lab::builtin(args.vehicle.load()?)?;
    let world = &lab.world;
    let mut spec = ControllerSpec::new(kind);
    spec.samples = args.samples;
    spec.backend = backend;
    spec.sqp.threads = args.threads;
    spec.tick_budget = args.tick_budget.budget()?;
    args.iterations.apply(&mut spec)?;
    let reference = lab.reference(spec.mpc.planning_margin_m)?;
    let scenario = Scenario::resolve(&args.scenario, world.track.lap_length())
        .context("loading the scenario")?;
    let rate = args.rate_hz.unwrap_or(kind.default_rate_hz());
    anyhow::ensure!(
        rate.is_finite() && rate > 0.0 && rate <= 1000.0,
        "--rate-hz must be in (0, 1000]"
    );
    let mut planner = controllers::build(&spec, &lab.vehicle, &lab.tires, &reference)
        .context("building the controller")?;
    if args.shadow {
        return shadow(args, &lab, &spec, planner, scenario, rate);
    }
    let run_spec = RunSpec::new(scenario, args.laps, rate);
    let result = run(world, &run_spec, planner.as_mut()).context("running the closed loop")?;
    if let Some(path) = &args.tick_log {
        write_tick_log(path, &result.tick_log)
            .with_context(|| format!("writing the tick log {}", path.display()))?;
    }
    let backend = planner.backend_name().to_owned();
    Ok(Report::new(
        args,
        &spec,
        (kind, backend, planner.particles()),
        false,
        &result,
        &result.ticks,
        rate,
    ))
}

/// The columns of `--tick-log`, in order.
pub const TICK_LOG_COLUMNS: &str = "time_s,s_m,tick_ms,linearize_ms,qp_solve_ms,line_search_ms,\
prepare_ms,status,qp_status,sqp_iterations,qp_iterations,prepared_qp,prediction_error,alpha,\
particles_lost";

/// `ticks` as CSV (`TICK_LOG_COLUMNS`): times in ms to the nanosecond, the simulated time to
/// the plant's millisecond step; a tick that was not prepared has an empty prediction error.
fn write_tick_log(path: &std::path::Path, ticks: &[TickRecord]) -> std::io::Result<()> {
    use std::io::Write;
    let mut f = std::io::BufWriter::new(std::fs::File::create(path)?);
    writeln!(f, "{TICK_LOG_COLUMNS}")?;
    let ms = |ns: u64| ns as f64 * 1e-6;
    for t in ticks {
        let error = t.prediction_error.map_or(String::new(), |e| e.to_string());
        writeln!(
            f,
            "{:.3},{:.3},{:.6},{:.6},{:.6},{:.6},{:.6},{:?},{:?},{},{},{},{},{},{}",
            t.time_s,
            t.s_m,
            ms(t.tick_ns),
            ms(t.linearize_ns),
            ms(t.qp_solve_ns),
            ms(t.line_search_ns),
            ms(t.prepare_ns),
            t.status,
            t.qp_status,
            t.sqp_iterations,
            t.qp_iterations,
            t.prepared_qp,
            error,
            t.alpha,
            t.particles_lost
        )?;
    }
    f.flush()
}

/// The driver's rate in shadow mode [Hz] (the paper's nominal MPC).
const DRIVER_RATE_HZ: f64 = 100.0;

/// Run `planner` in shadow mode beside the nominal MPC and report the planner's timings.
fn shadow(
    args: &Args,
    lab: &Lab,
    spec: &ControllerSpec,
    planner: Box<dyn controller::planner::Planner>,
    scenario: Scenario,
    rate: f64,
) -> anyhow::Result<Report> {
    let every = (DRIVER_RATE_HZ / rate).round();
    anyhow::ensure!(
        every >= 1.0 && (DRIVER_RATE_HZ / every - rate).abs() < 1e-9,
        "in shadow mode the rate must divide {DRIVER_RATE_HZ} Hz (e.g. 20, 50 or 100 Hz)"
    );
    // The driver is always the default nominal MPC, whatever backend is measured, so that
    // every backend plans on the same states.
    let driver_spec = ControllerSpec::new(ControllerKind::Nominal);
    let reference = lab.reference(driver_spec.mpc.planning_margin_m)?;
    let driver = controllers::build(&driver_spec, &lab.vehicle, &lab.tires, &reference)
        .context("building the nominal driver")?;
    let run_spec = RunSpec::new(scenario, args.laps, DRIVER_RATE_HZ);
    let capacity = (run_spec.max_time_s * rate) as usize + 16;
    let (kind, backend, particles) = (
        spec.kind,
        planner.backend_name().to_owned(),
        planner.particles(),
    );
    let period = std::time::Duration::from_secs_f64(1.0 / rate);
    let mut sh = Shadow::new(driver, planner, every as u32, period, capacity);
    let result = run(&lab.world, &run_spec, &mut sh).context("running the closed loop")?;
    let t = sh.times();
    if let Some(path) = &args.dump_states {
        let mut text = String::new();
        for x in &t.states {
            let line: Vec<String> = x.iter().map(|v| format!("{v:e}")).collect();
            text += &line.join(" ");
            text.push('\n');
        }
        std::fs::write(path, text).with_context(|| format!("writing {}", path.display()))?;
    }
    let ticks = TickStats::of(&t.ticks, 0);
    Ok(Report::new(
        args,
        spec,
        (kind, backend, particles),
        true,
        &result,
        &ticks,
        rate,
    ))
}

/// Every backend of `args.backend` in shadow mode, one lap each behind the same driver: the
/// driver's trajectory does not depend on the planner it carries, so each backend plans on
/// the same states (`ticks` and the shadow planner's `fresh_ticks` differ only by what the
/// backends themselves do).
pub fn side_by_side(args: &Args) -> anyhow::Result<Vec<Report>> {
    anyhow::ensure!(
        args.samples_sweep.is_empty(),
        "--samples-sweep takes one --backend"
    );
    anyhow::ensure!(
        args.dump_states.is_none(),
        "--dump-states takes one --backend"
    );
    for b in &args.backend {
        b.parse::<BackendKind>()?;
    }
    let mut out = Vec::new();
    for b in &args.backend {
        eprintln!("backend {b} ...");
        out.push(measure(&args.shadow_point(b.clone(), args.samples))?);
    }
    Ok(out)
}

/// One stage's percentiles of a report.
type Stage = fn(&Report) -> Percentiles;

fn print_side_by_side(args: &Args, reports: &[Report]) {
    let Some(first) = reports.first() else {
        return;
    };
    println!(
        "{} MPC (M = {}, N = {}, {} SQP iteration(s) a tick and {} preparing the next, {} thread(s)) at {} Hz in shadow mode (the nominal MPC drove), {} lap(s) {}, {} ticks on the same states",
        first.controller,
        first.samples,
        first.horizon,
        first.iterations_per_tick,
        first.preparation_iterations,
        first.threads,
        first.rate_hz,
        args.laps,
        first.scenario,
        first.ticks
    );
    // a label, then one cell per backend
    let row = |label: &str, cell: &dyn Fn(&Report) -> String| {
        reports.iter().fold(format!("{label:<14}"), |line, r| {
            line + &format!(" {:>28}", cell(r))
        })
    };
    let mut head = row("stage [ms]", &|r| format!("{} p50 / p99 / max", r.backend));
    if reports.len() == 2 {
        head += &format!(" {:>16}", "ratio p50 / p99");
    }
    println!("{head}");
    let stages: [(&str, Stage); 5] = [
        ("tick", |r| r.tick),
        ("linearize", |r| r.linearize),
        ("QP solve", |r| r.qp_solve),
        ("line search", |r| r.line_search),
        ("prepare", |r| r.prepare),
    ];
    for (name, stage) in stages {
        let mut line = row(name, &|r| {
            let p = stage(r);
            format!("{:.3} / {:.3} / {:.3}", p.p50_ms, p.p99_ms, p.max_ms)
        });
        if let [a, b] = reports {
            let (pa, pb) = (stage(a), stage(b));
            let ratio = format!(
                "{:.1} / {:.1}",
                pb.p50_ms / pa.p50_ms,
                pb.p99_ms / pa.p99_ms
            );
            line += &format!(" {ratio:>16}");
        }
        println!("{line}");
    }
    println!(
        "{}",
        row("QP iterations", &|r| format!(
            "mean {:.1}, max {}",
            r.qp_iterations_mean, r.qp_iterations_max
        ))
    );
    println!(
        "{}",
        row("fresh ticks", &|r| format!(
            "{} of {}",
            r.fresh_ticks, r.ticks
        ))
    );
    println!(
        "{}",
        row("on the prepared QP", &|r| format!(
            "{} of {}",
            r.prepared_qp_ticks, r.ticks
        ))
    );
    println!(
        "{}",
        row("prediction error", &|r| format!(
            "{:.3} / {:.3} / {:.3}",
            r.prediction_error.p50, r.prediction_error.p99, r.prediction_error.max
        ))
    );
}

/// Latency against M: one shadow-mode lap per sample count.
pub fn sweep_samples(args: &Args) -> anyhow::Result<Vec<Report>> {
    let kind: ControllerKind = args.controller.parse()?;
    anyhow::ensure!(
        kind == ControllerKind::RiskAverse,
        "--samples-sweep needs --controller risk-averse"
    );
    let [backend] = args.backend.as_slice() else {
        anyhow::bail!("--samples-sweep takes one --backend");
    };
    let mut out = Vec::new();
    for &m in &args.samples_sweep {
        anyhow::ensure!(
            (1..=model::MAX_MPC_SAMPLES).contains(&m),
            "--samples-sweep: M = {m} must be in 1..={}",
            model::MAX_MPC_SAMPLES
        );
        eprintln!("M = {m} ...");
        out.push(measure(&args.shadow_point(backend.clone(), Some(m)))?);
    }
    Ok(out)
}

fn write_sweep(args: &Args, reports: &[Report]) -> anyhow::Result<()> {
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;
    let json = args.out.join("bench_samples.json");
    std::fs::write(&json, serde_json::to_string_pretty(reports)?)
        .with_context(|| format!("writing {}", json.display()))?;
    let mut table = format!(
        "{:>5} {:>7} {:>9} {:>9} {:>9} {:>9} {:>9} {:>8} {:>9} {:>9}\n",
        "M",
        "ticks",
        "p50 ms",
        "p99 ms",
        "max ms",
        "QP p50",
        "lin p50",
        "QP its",
        "prep p50",
        "prep p99"
    );
    for r in reports {
        table += &format!(
            "{:>5} {:>7} {:>9.2} {:>9.2} {:>9.2} {:>9.2} {:>9.2} {:>8.1} {:>9.2} {:>9.2}\n",
            r.samples,
            r.ticks,
            r.tick.p50_ms,
            r.tick.p99_ms,
            r.tick.max_ms,
            r.qp_solve.p50_ms,
            r.linearize.p50_ms,
            r.qp_iterations_mean,
            r.prepare.p50_ms,
            r.prepare.p99_ms
        );
    }
    print!("{table}");
    std::fs::write(args.out.join("bench_samples.txt"), &table)?;
    let point = |f: fn(&Report) -> f64| -> Vec<(f64, f64)> {
        reports.iter().map(|r| (r.samples as f64, f(r))).collect()
    };
    let y_max = reports
        .iter()
        .map(|r| r.tick.max_ms)
        .filter(|v| v.is_finite())
        .fold(0.0, f64::max);
    let chart = LineChart::new(format!(
        "risk-averse tick against M: N = {}, {}, {} + {} SQP it. a tick, {} thread(s)",
        reports.first().map_or(0, |r| r.horizon),
        reports.first().map_or("", |r| r.backend.as_str()),
        reports.first().map_or(0, |r| r.iterations_per_tick),
        reports.first().map_or(0, |r| r.preparation_iterations),
        args.threads
    ))
    .x_axis("particles M", "-")
    .y_axis("tick", "ms")
    // latencies: from zero, so that the slope against M reads as it is
    .y_range(0.0, 1.05 * y_max.max(1e-3))
    .series(Series::new("p50", point(|r| r.tick.p50_ms)).markers())
    .series(Series::new("p99", point(|r| r.tick.p99_ms)).markers())
    .series(
        Series::new("max", point(|r| r.tick.max_ms))
            .markers()
            .dashed(),
    )
    .series(Series::new("QP solve p50", point(|r| r.qp_solve.p50_ms)).markers());
    let saved = chart.save(&args.out, "bench_samples")?;
    eprintln!("wrote {}, {}", json.display(), saved);
    Ok(())
}

pub fn run_cmd(args: Args) -> anyhow::Result<()> {
    anyhow::ensure!(
        args.tick_log.is_none()
            || (args.repeat == 1
                && args.backend.len() == 1
                && args.samples_sweep.is_empty()
                && !args.shadow),
        "--tick-log writes the ticks of one closed-loop run: not with --shadow, \
         --samples-sweep, two backends or --repeat"
    );
    if let Some(cpu) = args.core {
        anyhow::ensure!(
            args.threads == 1,
            "--core pins the benchmark's one thread; with --threads 2 the helper would share \
             its CPU (pin a set of CPUs with taskset instead)"
        );
        rt_process::realtime::pin_current_thread(cpu)
            .map_err(|why| anyhow::anyhow!("--core: {why}"))?;
    }
    if args.repeat != 1 {
        let reports = repeated(&args)?;
        return print_reports(&args, &reports, print_repeated);
    }
    if args.backend.len() > 1 {
        let reports = side_by_side(&args)?;
        return print_reports(&args, &reports, print_side_by_side);
    }
    if !args.samples_sweep.is_empty() {
        let reports = sweep_samples(&args)?;
        return write_sweep(&args, &reports);
    }
    let r = measure(&args)?;
    if args.json {
        println!("{}", serde_json::to_string_pretty(&r)?);
        return Ok(());
    }
    print_heading(&args, &r);
    println!(
        "{:<14} {:>9} {:>9} {:>9}",
        "stage", "p50 ms", "p99 ms", "max ms"
    );
    for (name, p) in [
        ("tick", r.tick),
        ("linearize", r.linearize),
        ("QP solve", r.qp_solve),
        ("line search", r.line_search),
        ("prepare", r.prepare),
    ] {
        println!(
            "{name:<14} {:>9.3} {:>9.3} {:>9.3}",
            p.p50_ms, p.p99_ms, p.max_ms
        );
    }
    println!(
        "QP iterations per QP (each tick's last): mean {:.1}, max {}; SQP iterations per tick: mean {:.2}",
        r.qp_iterations_mean, r.qp_iterations_max, r.sqp_iterations_mean
    );
    println!(
        "prediction error (scaled) p50 / p99 / max: {:.3} / {:.3} / {:.3}; {} of {} ticks on the prepared QP",
        r.prediction_error.p50,
        r.prediction_error.p99,
        r.prediction_error.max,
        r.prepared_qp_ticks,
        r.ticks
    );
    if let Some(ms) = r.tick_budget_ms {
        println!(
            "tick budget {ms} ms: reached in {} of {} ticks",
            r.over_budget_ticks, r.ticks
        );
    }
    Ok(())
}

/// Most runs of `--repeat`: more would only measure the same hour of the machine longer.
const REPEAT_MAX: u32 = 100;

/// `measure` `args.repeat` times, one run after the other.
pub fn repeated(args: &Args) -> anyhow::Result<Vec<Report>> {
    anyhow::ensure!(
        (1..=REPEAT_MAX).contains(&args.repeat),
        "--repeat must be in 1..={REPEAT_MAX}, got {}",
        args.repeat
    );
    anyhow::ensure!(args.backend.len() == 1, "--repeat takes one --backend");
    anyhow::ensure!(
        args.samples_sweep.is_empty(),
        "--repeat takes no --samples-sweep"
    );
    anyhow::ensure!(
        args.dump_states.is_none(),
        "--repeat takes no --dump-states"
    );
    (1..=args.repeat)
        .map(|k| {
            eprintln!("run {k} of {} ...", args.repeat);
            measure(args)
        })
        .collect()
}

/// `reports` as JSON with `--json`, else as `table` prints them.
fn print_reports(
    args: &Args,
    reports: &[Report],
    table: fn(&Args, &[Report]),
) -> anyhow::Result<()> {
    if args.json {
        println!("{}", serde_json::to_string_pretty(reports)?);
    } else {
        table(args, reports);
    }
    Ok(())
}

/// Each run's tick and QP percentiles, then the spread of each over the runs.
fn print_repeated(args: &Args, reports: &[Report]) {
    let Some(first) = reports.first() else {
        return;
    };
    print_heading(args, first);
    println!(
        "{:>4} {:>9} {:>9} {:>9} {:>9} {:>9} {:>9} {:>7}",
        "run", "tick p50", "p99", "max", "QP p50", "p99", "max", "fresh"
    );
    for (k, r) in reports.iter().enumerate() {
        println!(
            "{:>4} {:>9.3} {:>9.3} {:>9.3} {:>9.3} {:>9.3} {:>9.3} {:>7}",
            k + 1,
            r.tick.p50_ms,
            r.tick.p99_ms,
            r.tick.max_ms,
            r.qp_solve.p50_ms,
            r.qp_solve.p99_ms,
            r.qp_solve.max_ms,
            r.fresh_ticks
        );
    }
    let spread = |f: fn(&Report) -> f64| {
        let mut v: Vec<f64> = reports.iter().map(f).collect();
        v.sort_by(f64::total_cmp);
        let n = v.len();
        let median = if n % 2 == 1 {
            v[n / 2]
        } else {
            0.5 * (v[n / 2 - 1] + v[n / 2])
        };
        format!("{:.3} / {:.3} / {:.3}", v[0], median, v[n - 1])
    };
    println!("over {} runs, min / median / max [ms]:", reports.len());
    println!("  tick p50 {}", spread(|r| r.tick.p50_ms));
    println!("  tick p99 {}", spread(|r| r.tick.p99_ms));
    println!("  QP p99   {}", spread(|r| r.qp_solve.p99_ms));
}

/// The line that says what ran: controller, sizes, backend, rate, outcome, ticks.
fn print_heading(args: &Args, r: &Report) {
    println!(
        "{} MPC (M = {}, N = {}, {}, {} SQP iteration(s) a tick and {} preparing the next, {} thread(s)) at {} Hz{}, {} lap(s) {}: {}, {} ticks ({} fresh)",
        r.controller,
        r.samples,
        r.horizon,
        r.backend,
        r.iterations_per_tick,
        r.preparation_iterations,
        r.threads,
        r.rate_hz,
        if r.shadow {
            " in shadow mode (the nominal MPC drove)"
        } else {
            ""
        },
        args.laps,
        r.scenario,
        r.outcome,
        r.ticks,
        r.fresh_ticks
    );
}
