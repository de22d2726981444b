//! `ramp analyze`: the trajectory analysis of paper §V (Figs. 4–5).
//!
//! From a state on the racing line before a turn, it solves to convergence (a) the OCP with
//! θ̄ and (b) the OCP with θ¹ (μ = 0.7), and the RA-OCP with the five trajectory-analysis
//! samples of Table I; then it runs each sample θ^i under each solution's feedback law
//! (`controller::analysis`). Writes `analysis_a.{png,svg}`, `analysis_b.{png,svg}` (e with
//! the track bounds, v, β and the torques against s; nominal bold, particles thin; OCP dashed,
//! RA-OCP solid) and `analysis.json`, and prints the tables.

use std::path::PathBuf;

use anyhow::Context;
use controller::analysis::{
    Evaluation, Metrics, ParticleEnd, Problem, SPIN_OUT_BETA_RAD, Solution, Trajectory,
};
use controller::lqr::LqrSettings;
use controller::reference::{Reference, ReferenceFile};
use controller::settings::MpcSettings;
use controller::sqp::SqpSettings;
use model::params::{TireParams, TireSets};
use model::vehicle::ix;
use serde::{Deserialize, Serialize};

use crate::cmd::args::{OutDirArg, VehicleArg};
use crate::plot::{LegendPosition, LineChart, PALETTE, RGBColor, Series, save_panels};

/// Options of `ramp analyze`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Path position of the start state on the racing line [m] (the reference's arc length,
    /// lap 579.35 m). The default, on the back straight, puts turn 2's braking zone and entry
    /// in the horizon.
    #[arg(
        long = "s",
        value_name = "M",
        default_value_t = 340.0,
        allow_negative_numbers = true
    )]
    pub s: f64,
    /// Horizon N (intervals of 3 m), 1..=64.
    #[arg(long, default_value_t = 48)]
    pub horizon: usize,
    /// SQP iteration limit of each solve (it stops earlier at convergence).
    #[arg(long, default_value_t = 1000)]
    pub iterations: usize,
    /// CVaR level α of the RA-OCP, in (0, 1].
    #[arg(long, default_value_t = 0.1)]
    pub alpha: f64,
    #[command(flatten)]
    pub out: OutDirArg,
    #[command(flatten)]
    pub vehicle: VehicleArg,
    /// Tire-set TOML file (θ̄ and the Table I samples); default: the built-in
    /// config/tires.toml.
    #[arg(long, value_name = "FILE")]
    pub tires: Option<PathBuf>,
}

/// How a solve ended, as written to `analysis.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SolveJson {
    /// `OCP(θ̄)`, `OCP(θ¹)` or `RA-OCP`.
    pub name: String,
    /// `(μ_f, μ_r, C_f [N], C_r [N])` of the nominal chain.
    pub theta: [f64; 4],
    /// Plan status of the last iteration (`Converged`, `Updated`, …).
    pub status: String,
    pub iterations: usize,
    /// Last scaled step `α ‖Δ‖_∞`.
    pub step: f64,
    /// Largest scaled dynamics defect.
    pub max_defect: f64,
    /// Particles lost in the solve's own simulation.
    pub particles_lost: u32,
    /// CVaR auxiliary ξ [m], elastic slack σ [m], excesses y^i [m].
    pub xi_m: f64,
    pub sigma_m: f64,
    pub y_m: Vec<f64>,
    /// Final time t_N of the nominal [s].
    pub t_final_s: f64,
    /// Wall time of the solve [s].
    pub wall_s: f64,
}

/// One row of the table: a trajectory of a solution.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RowJson {
    /// The solution's name.
    pub solution: String,
    /// `nominal` or `θ^i` (i = 1..5).
    pub trajectory: String,
    /// `(μ_f, μ_r, C_f [N], C_r [N])` it runs under.
    pub theta: [f64; 4],
    /// Largest track-bound violation [m] (negative: the smallest margin to the edge).
    pub max_violation_m: f64,
    /// Largest |β| [rad].
    pub max_abs_beta_rad: f64,
    /// Time at its last node [s].
    pub t_final_s: f64,
    /// Whether the whole horizon was simulated (false: the particle spun).
    pub complete: bool,
    /// Nodes simulated (N + 1 when complete).
    pub simulated_nodes: usize,
    /// How its simulation ended: `Complete`, `Spun` or `NotConverged`.
    pub end: String,
    /// What happened to the car: `ok`, `spun` (|β| beyond the spin-out limit), `off track`
    /// (beyond a track edge) or `spun, off track`.
    pub outcome: String,
    /// The trajectory: path position [m], states `(r, v, β, ω_r, ΔF_z, e, Δφ, t)` and
    /// controls `(δ, τ_comb,r, τ_brakes,f)` per simulated node (SI units).
    pub s_m: Vec<f64>,
    pub x: Vec<[f64; 8]>,
    pub u: Vec<[f64; 3]>,
}

/// `analysis.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct AnalysisJson {
    /// Start position on the racing line [m].
    pub s0_m: f64,
    pub horizon: usize,
    pub ds_m: f64,
    pub alpha: f64,
    /// The three solves.
    pub solves: Vec<SolveJson>,
    /// Every solution's nominal and its particles under each θ^i.
    pub rows: Vec<RowJson>,
}

const SUP: [&str; 10] = ["⁰", "¹", "²", "³", "⁴", "⁵", "⁶", "⁷", "⁸", "⁹"];

fn sample_name(i: usize) -> String {
    let sup: String = i
        .to_string()
        .bytes()
        .map(|d| SUP[usize::from(d - b'0')])
        .collect();
    format!("θ{sup}")
}

/// What happened to the car along a trajectory (DESIGN.md §2: |β| > 0.35 rad is a
/// spin-out, the CG beyond a track edge is off track).
fn outcome(t: &Trajectory, m: &Metrics) -> &'static str {
    let spun = t.end == ParticleEnd::Spun || m.max_abs_beta_rad > SPIN_OUT_BETA_RAD;
    match (spun, m.max_violation_m > 0.0) {
        (false, false) => "ok",
        (true, false) => "spun",
        (false, true) => "off track",
        (true, true) => "spun, off track",
    }
}

/// A solution's name for the figures: θ̄ as θ⁰ (Table I's θ̄ = θ⁰), since plotters does not
/// render the combining macron.
fn plot_name(name: &str) -> String {
    name.replace("θ̄", "θ⁰")
}

fn theta_array(t: &TireParams) -> [f64; 4] {
    [t.mu_f, t.mu_r, t.c_f, t.c_r]
}

/// A solved problem, its evaluation under the analysis samples and their metrics.
pub struct Analysed {
    pub name: String,
    pub solution: Solution,
    pub evaluation: Evaluation,
    pub nominal: Metrics,
    pub particles: Vec<Metrics>,
}

/// Check the arguments before any work: each error names its flag.
pub fn validate(args: &Args) -> anyhow::Result<()> {
    anyhow::ensure!(
        args.s.is_finite(),
        "--s must be a finite path position in metres (got {})",
        args.s
    );
    anyhow::ensure!(
        (1..=64).contains(&args.horizon),
        "--horizon must be in 1..=64 (got {})",
        args.horizon
    );
    anyhow::ensure!(
        args.iterations >= 1,
        "--iterations must be at least 1 (got 0)"
    );
    anyhow::ensure!(
        args.alpha > 0.0 && args.alpha <= 1.0,
        "--alpha must be in (0, 1] (got {})",
        args.alpha
    );
    Ok(())
}

/// Solve the three problems and evaluate every solution's particles.
pub fn analyse(args: &Args) -> anyhow::Result<(Problem, Vec<Analysed>)> {
    validate(args)?;
    let vehicle = args.vehicle.load()?;
    let sets = match &args.tires {
        Some(p) => TireSets::load(p).context("loading the tire sets (--tires)")?,
        None => TireSets::builtin(),
    };
    anyhow::ensure!(
        !sets.analysis.is_empty(),
        "the tire sets hold no trajectory-analysis samples"
    );
    let mpc = MpcSettings {
        horizon: args.horizon,
        alpha: args.alpha,
        ..MpcSettings::default()
    };
    let file = ReferenceFile::builtin();
    let problem = Problem {
        veh: vehicle.chassis,
        limits: vehicle.limits,
        reference: file.reference("builtin", mpc.planning_margin_m)?,
        edges: file.reference("builtin", 0.0)?,
        mpc,
        sqp: SqpSettings::default(),
        lqr: LqrSettings::default(),
    };
    let mut state = problem.reference.at(args.s).x;
    state[ix::T] = args.s;
    let samples = &sets.analysis;
    let problems = [
        ("OCP(θ̄)".to_owned(), sets.nominal, &[][..]),
        (format!("OCP({})", sample_name(1)), samples[0], &[][..]),
        ("RA-OCP".to_owned(), sets.nominal, &samples[..]),
    ];
    let mut out = Vec::new();
    for (name, nominal, particles) in problems {
        let solution = problem
            .solve(nominal, particles, &state, args.iterations)
            .with_context(|| format!("solving {name}"))?;
        let r = &solution.report;
        eprintln!(
            "{name}: {:?} after {} iterations ({:.1} s), step {:.1e}, defect {:.1e}",
            r.status, r.iterations, r.wall_s, r.step, r.max_defect
        );
        let evaluation = problem
            .evaluate(&solution, samples)
            .with_context(|| format!("evaluating the particles of {name}"))?;
        out.push(Analysed {
            nominal: problem.metrics(&evaluation.nominal),
            particles: evaluation
                .particles
                .iter()
                .map(|p| problem.metrics(p))
                .collect(),
            name,
            solution,
            evaluation,
        });
    }
    Ok((problem, out))
}

/// The JSON of an analysis.
pub fn to_json(args: &Args, problem: &Problem, analysed: &[Analysed]) -> AnalysisJson {
    let mut rows = Vec::new();
    let row = |a: &Analysed, name: String, t: &Trajectory, m: &Metrics| RowJson {
        solution: a.name.clone(),
        trajectory: name,
        theta: theta_array(&t.theta),
        max_violation_m: m.max_violation_m,
        max_abs_beta_rad: m.max_abs_beta_rad,
        t_final_s: m.t_final_s,
        complete: t.complete(problem.mpc.horizon),
        simulated_nodes: t.simulated_nodes,
        end: format!("{:?}", t.end),
        outcome: outcome(t, m).to_owned(),
        s_m: t.s.clone(),
        x: t.x.clone(),
        u: t.u.clone(),
    };
    for a in analysed {
        rows.push(row(a, "nominal".into(), &a.evaluation.nominal, &a.nominal));
        for (i, (t, m)) in a.evaluation.particles.iter().zip(&a.particles).enumerate() {
            rows.push(row(a, sample_name(i + 1), t, m));
        }
    }
    AnalysisJson {
        s0_m: args.s,
        horizon: problem.mpc.horizon,
        ds_m: problem.mpc.ds_m,
        alpha: problem.mpc.alpha,
        solves: analysed
            .iter()
            .map(|a| {
                let r = &a.solution.report;
                SolveJson {
                    name: a.name.clone(),
                    theta: theta_array(&a.solution.nominal),
                    status: format!("{:?}", r.status),
                    iterations: r.iterations,
                    step: r.step,
                    max_defect: r.max_defect,
                    particles_lost: r.particles_lost,
                    xi_m: r.xi,
                    sigma_m: r.sigma,
                    y_m: r.y.clone(),
                    t_final_s: a.nominal.t_final_s,
                    wall_s: r.wall_s,
                }
            })
            .collect(),
        rows,
    }
}

/// The tables as Markdown: the solves, then every trajectory's metrics.
pub fn tables(json: &AnalysisJson) -> String {
    let mut s = format!(
        "Trajectory analysis from s0 = {} m, N = {} (Δs = {} m, {:.0} m), α = {}\n\n",
        json.s0_m,
        json.horizon,
        json.ds_m,
        json.horizon as f64 * json.ds_m,
        json.alpha
    );
    s += "| solution | status | iterations | step | max defect | ξ [m] | σ [m] | t_N [s] | wall [s] |\n";
    s += "|---|---|---|---|---|---|---|---|---|\n";
    for v in &json.solves {
        s += &format!(
            "| {} | {} | {} | {:.1e} | {:.1e} | {:+.3} | {:.3} | {:.3} | {:.2} |\n",
            v.name,
            v.status,
            v.iterations,
            v.step,
            v.max_defect,
            v.xi_m,
            v.sigma_m,
            v.t_final_s,
            v.wall_s
        );
    }
    s += "\n| solution | trajectory | μ_f | C_f [kN] | max violation [m] | max \\|β\\| [rad] | t [s] | simulated | outcome |\n";
    s += "|---|---|---|---|---|---|---|---|---|\n";
    for r in &json.rows {
        let last = r.simulated_nodes.saturating_sub(1);
        let simulated = match r.end.as_str() {
            "Complete" => "all".to_owned(),
            "Spun" => format!("spun after node {last}"),
            _ => format!("Newton stalled after node {last}"),
        };
        s += &format!(
            "| {} | {} | {:.2} | {:.0} | {:+.2} | {:.3} | {:.3} | {} | {} |\n",
            r.solution,
            r.trajectory,
            r.theta[0],
            r.theta[2] / 1e3,
            r.max_violation_m,
            r.max_abs_beta_rad,
            r.t_final_s,
            simulated,
            r.outcome
        );
    }
    s
}

/// The five panels of one comparison: `first` (drawn dashed) against `second` (solid).
pub fn figure(problem: &Problem, first: &Analysed, second: &Analysed) -> Vec<LineChart> {
    type Pick = fn(&[f64; 8], &[f64; 3]) -> f64;
    let panels: [(&str, &str, &str, Pick); 5] = [
        ("lateral offset e", "m", "e", |x, _| x[ix::E]),
        ("speed v", "m/s", "v", |x, _| x[ix::V]),
        ("sideslip β", "rad", "β", |x, _| x[ix::BETA]),
        ("rear torque τ_comb,r", "N m", "τ_comb,r", |_, u| u[1]),
        (
            "front brake torque τ_brake,f",
            "N m",
            "τ_brake,f",
            |_, u| u[2],
        ),
    ];
    let black = RGBColor(0, 0, 0);
    let points = |t: &Trajectory, pick: Pick| -> Vec<(f64, f64)> {
        t.s.iter()
            .zip(t.x.iter().zip(&t.u))
            .map(|(s, (x, u))| (*s, pick(x, u)))
            .collect()
    };
    let mut charts = Vec::new();
    for (p, (name, unit, short, pick)) in panels.into_iter().enumerate() {
        let title = if p == 0 {
            format!(
                "{} (dashed) against {} (solid): {short}; nominal bold, particles θ^i thin",
                plot_name(&first.name),
                plot_name(&second.name)
            )
        } else {
            short.to_owned()
        };
        let mut chart = LineChart::new(title)
            .x_axis("path position s", "m")
            .y_axis(name, unit)
            .legend((p == 0).then_some(LegendPosition::UpperLeft));
        let nominal = &second.evaluation.nominal;
        if p == 0 {
            let grey = RGBColor(120, 120, 120);
            let bound = |r: &Reference, upper: bool| -> Vec<(f64, f64)> {
                let at = |s: f64| r.at(s);
                nominal
                    .s
                    .iter()
                    .map(|&s| (s, if upper { at(s).e_max } else { at(s).e_min }))
                    .collect()
            };
            for (label, r, width) in [
                ("track edges", &problem.edges, 3),
                ("planning bounds", &problem.reference, 1),
            ] {
                for upper in [false, true] {
                    let s = Series::new(if upper { "" } else { label }, bound(r, upper))
                        .color(grey)
                        .width(width);
                    chart.push(if width == 1 { s.dashed() } else { s });
                }
            }
        }
        for (a, dashed) in [(first, true), (second, false)] {
            for (i, t) in a.evaluation.particles.iter().enumerate() {
                let label = if p == 0 && !dashed {
                    format!("{}: μ = {:.2}", sample_name(i + 1), t.theta.mu_f)
                } else {
                    String::new()
                };
                let s = Series::new(label, points(t, pick))
                    .color(PALETTE[i % PALETTE.len()])
                    .width(1);
                chart.push(if dashed { s.dashed() } else { s });
            }
        }
        for (a, dashed) in [(first, true), (second, false)] {
            let label = if p == 0 {
                format!("{} nominal", plot_name(&a.name))
            } else {
                String::new()
            };
            let s = Series::new(label, points(&a.evaluation.nominal, pick))
                .color(black)
                .width(4);
            chart.push(if dashed { s.dashed() } else { s });
        }
        charts.push(chart);
    }
    charts
}

/// Run `ramp analyze`.
pub fn run(args: Args) -> anyhow::Result<()> {
    validate(&args)?;
    let dir = args.out.create()?;
    let (problem, analysed) = analyse(&args)?;
    let json = to_json(&args, &problem, &analysed);
    print!("{}", tables(&json));
    let path = dir.join("analysis.json");
    let text = serde_json::to_string_pretty(&json).context("encoding analysis.json")?;
    std::fs::write(&path, text).with_context(|| format!("writing {}", path.display()))?;
    println!("wrote {}", path.display());
    let (ocp_bar, ocp_low, ra) = (&analysed[0], &analysed[1], &analysed[2]);
    for (stem, first) in [("analysis_a", ocp_bar), ("analysis_b", ocp_low)] {
        let saved = save_panels(dir, stem, &figure(&problem, first, ra), (1400, 420))
            .with_context(|| format!("analyze: writing {stem}"))?;
        println!("wrote {saved}");
    }
    Ok(())
}
