//! `ramp demo`: the paper's experiment (§VI) in simulation — each controller on the dry and
//! the wet oval, a few perturbed runs each — with the trajectories, the signals along the
//! track (like the paper's Figs. 6–7) and the summary table.

use std::path::Path;
use std::time::Instant;

use anyhow::Context;
use closed_loop::ControllerKind;
use closed_loop::experiment::{ControllerConfig, Lab, Plan, Record, Summary};
use model::scenario::Scenario;
use model::track::Track;

use crate::cmd::args::{OutDirArg, VehicleArg};
use crate::cmd::experiment::{
    controller_kinds, print_progress, scenarios, summary_markdown, summary_text, write_json,
};
use crate::cmd::track::track_chart;
use crate::plot::{LineChart, PALETTE, RGBColor, Series, save_panels};

/// Race every controller on every scenario, `--runs` perturbed runs of `--laps` flying laps
/// each (initial speed ±0.5 m/s, wet-patch μ in [0.72, 0.78]); write plots, summary.md and
/// summary.json. Runs execute in parallel on the local cores (RAYON_NUM_THREADS caps them).
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Runs per scenario and controller.
    #[arg(long, default_value_t = 3)]
    pub runs: u32,
    /// Flying laps per run (after an out-lap from the back straight).
    #[arg(long, default_value_t = 2)]
    pub laps: u32,
    /// Seed of the perturbations.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Scenarios, comma-separated: shipped names (dry, wet) or TOML files.
    #[arg(long, value_delimiter = ',', default_value = "dry,wet")]
    pub scenario: Vec<String>,
    /// Controllers, comma-separated: nominal, nominal-low-mu, risk-averse.
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "nominal,nominal-low-mu,risk-averse"
    )]
    pub controller: Vec<String>,
    /// Simulated-time limit per run [s] (default 30 s + 45 s per lap); a run still going
    /// then ends as timed out.
    #[arg(long)]
    pub max_time_s: Option<f64>,
    #[command(flatten)]
    pub out: OutDirArg,
    #[command(flatten)]
    pub vehicle: VehicleArg,
}

/// Run the demo, write its files into `--out` and return the summary.
pub fn demo(args: &Args) -> anyhow::Result<Summary> {
    let started = Instant::now();
    let lab = Lab::builtin(args.vehicle.load()?)?;
    let lap = lab.world.track.lap_length();
    let scenarios = scenarios(&args.scenario, lap)?;
    let kinds = controller_kinds(&args.controller)?;
    let controllers: Vec<ControllerConfig> =
        kinds.iter().copied().map(ControllerConfig::paper).collect();
    let mut plan = Plan::new(scenarios, controllers, args.runs, args.laps, args.seed);
    if let Some(t) = args.max_time_s {
        plan.max_time_s = t;
    }
    plan.validate()?;
    let dir = args.out.create()?;
    eprintln!(
        "demo: {} runs ({} scenario(s) × {} controller(s) × {}) of {} lap(s) on {} thread(s)",
        plan.len(),
        plan.scenarios.len(),
        plan.controllers.len(),
        plan.runs,
        plan.laps,
        rayon::current_num_threads()
    );
    let records = lab
        .execute(&plan, &plan.runs(), &print_progress)
        .context("running the demo")?;
    let summary = Summary::new(&plan, &lab.tires, &records);
    for (i, scenario) in plan.scenarios.iter().enumerate() {
        let mine: Vec<(usize, &Record)> = plan
            .runs()
            .into_iter()
            .zip(&records)
            .filter(|(p, _)| p.scenario == i)
            .map(|(p, r)| (p.controller, r))
            .collect();
        let stem = file_stem(&scenario.name);
        let saved = trajectories(&lab.world.track, scenario, &kinds, &mine)
            .save(dir, &format!("track_{stem}"))?;
        println!("wrote {saved}");
        let saved = signals(dir, &stem, lap, scenario, &kinds, &mine)?;
        println!("wrote {saved}");
    }
    print!("{}", summary_text(&summary));
    let md = dir.join("summary.md");
    std::fs::write(&md, summary_markdown("ramp demo", &summary))
        .with_context(|| format!("writing {}", md.display()))?;
    let json = dir.join("summary.json");
    write_json(&json, &summary)?;
    println!("wrote {} and {}", md.display(), json.display());
    eprintln!("demo: {:.1} s wall", started.elapsed().as_secs_f64());
    Ok(summary)
}

pub fn run(args: Args) -> anyhow::Result<()> {
    demo(&args).map(|_| ())
}

/// The color of controller `kind`, the same in every figure (the palette's blue is the
/// patches').
fn color(kind: ControllerKind) -> RGBColor {
    let i = ControllerKind::ALL
        .iter()
        .position(|k| *k == kind)
        .unwrap_or(0);
    PALETTE[(i + 1) % PALETTE.len()]
}

/// A scenario name usable in a file name.
fn file_stem(name: &str) -> String {
    name.chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '-' {
                c
            } else {
                '_'
            }
        })
        .collect()
}

/// The track with its patches, every run's path, and a dot where a run ended early.
fn trajectories(
    track: &Track,
    scenario: &Scenario,
    kinds: &[ControllerKind],
    runs: &[(usize, &Record)],
) -> LineChart {
    let title = format!("Closed-loop trajectories, scenario {}", scenario.name);
    let mut chart = track_chart(&title, track, scenario);
    for (c, kind) in kinds.iter().enumerate() {
        let mut first = true;
        for (_, r) in runs.iter().filter(|(k, _)| *k == c) {
            let label = if first { kind.name() } else { "" };
            first = false;
            chart.push(
                Series::new(label, r.trace.iter().map(|t| (t.x_m, t.y_m)))
                    .color(color(*kind))
                    .width(2),
            );
            if !r.summary.completed()
                && let Some(end) = r.trace.last()
            {
                chart.push(
                    Series::new("", [(end.x_m, end.y_m)])
                        .color(color(*kind))
                        .markers(),
                );
            }
        }
    }
    chart
}

/// Speed, sideslip, yaw rate, steering and the torques against centerline `s`, one color per
/// controller, the patch edges marked.
fn signals(
    dir: &Path,
    stem: &str,
    lap_m: f64,
    scenario: &Scenario,
    kinds: &[ControllerKind],
    runs: &[(usize, &Record)],
) -> anyhow::Result<crate::plot::Saved> {
    type Pick = fn(&closed_loop::TraceSample) -> f64;
    let panels: [(&str, &str, &str, Pick); 6] = [
        ("speed v", "m/s", "Speed", |t| t.v_mps),
        ("sideslip β", "rad", "Sideslip", |t| t.beta_rad),
        ("yaw rate r", "rad/s", "Yaw rate", |t| t.r_radps),
        ("steering δ", "rad", "Steering", |t| t.delta_rad),
        (
            "rear torque τ_comb,r",
            "kN m",
            "Rear combined torque",
            |t| t.tau_comb_r_nm * 1e-3,
        ),
        (
            "front brake torque τ_brake,f",
            "kN m",
            "Front brake torque",
            |t| t.tau_brake_f_nm * 1e-3,
        ),
    ];
    let ends = |r: &Record| {
        r.trace
            .first()
            .zip(r.trace.last())
            .map(|(a, b)| (a.s_m, b.s_m))
    };
    let (s_min, s_max) = runs
        .iter()
        .filter_map(|(_, r)| ends(r))
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), (a, b)| {
            (lo.min(a), hi.max(b))
        });
    let charts: Vec<LineChart> = panels
        .iter()
        .map(|&(name, unit, title, pick)| {
            let mut chart = LineChart::new(format!("{title}, scenario {}", scenario.name))
                .x_axis("centerline s from the start line, laps unrolled", "m")
                .y_axis(name, unit);
            for (c, kind) in kinds.iter().enumerate() {
                let mut first = true;
                for (_, r) in runs.iter().filter(|(k, _)| *k == c) {
                    let label = if first { kind.name() } else { "" };
                    first = false;
                    chart.push(
                        Series::new(label, r.trace.iter().map(|t| (t.s_m, pick(t))))
                            .color(color(*kind))
                            .width(1),
                    );
                }
            }
            let (x, y) = chart.ranges();
            chart = chart.x_range(x.start, x.end).y_range(y.start, y.end);
            patch_edges(
                &mut chart,
                scenario,
                lap_m,
                (s_min, s_max),
                (y.start, y.end),
            );
            chart
        })
        .collect();
    save_panels(dir, &format!("signals_{stem}"), &charts, (1400, 380))
}

/// Dashed vertical lines at the patches' edges on every lap within `[s_min, s_max]` [m].
fn patch_edges(
    chart: &mut LineChart,
    scenario: &Scenario,
    lap_m: f64,
    (s_min, s_max): (f64, f64),
    (y0, y1): (f64, f64),
) {
    if !(s_min.is_finite() && s_max.is_finite()) {
        return;
    }
    let blue = RGBColor(30, 100, 220);
    let mut first = true;
    let laps = (s_max / lap_m).ceil() as i64 + 1;
    for p in &scenario.patches {
        for k in -1..=laps {
            for edge in [p.s_start_m, p.s_end_m] {
                let s = edge + k as f64 * lap_m;
                if !(s_min..=s_max).contains(&s) {
                    continue;
                }
                let label = if first {
                    format!("{} patch edges", scenario.name)
                } else {
                    String::new()
                };
                first = false;
                chart.push(Series::new(label, [(s, y0), (s, y1)]).color(blue).dashed());
            }
        }
    }
}
