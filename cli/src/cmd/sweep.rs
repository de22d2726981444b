//! `ramp sweep`: the risk-averse MPC's risk/performance trade-off — lap time and failure rate
//! against the CVaR level α and the sample count M — run in shards and merged.

use std::path::{Path, PathBuf};

use anyhow::Context;
use closed_loop::experiment::sweep::{
    Grid, Merged, PART_VERSION, Part, PartRun, Shard, merge, part_files, point_table,
};
use closed_loop::experiment::{Lab, PerturbationRange, Plan};

use crate::cmd::args::{OutDirArg, VehicleArg};
use crate::cmd::experiment::{print_progress, scenarios, write_json};
use crate::plot::{LegendPosition, LineChart, Series, save_panels};

/// Sweep α (and M) of the risk-averse MPC: `--runs` perturbed runs at each grid point. A
/// shard (`--shard K/N`) runs its share of the grid and writes `sweep-part-K-of-N.json`;
/// `ramp sweep merge DIR...` combines the parts. Without `--shard` the sweep is merged at once.
#[derive(Debug, clap::Args)]
#[command(args_conflicts_with_subcommands = true)]
pub struct Args {
    #[command(subcommand)]
    pub command: Option<Command>,
    #[command(flatten)]
    pub grid: GridArgs,
}

#[derive(Debug, clap::Subcommand)]
pub enum Command {
    /// Merge sweep parts (files, or directories holding sweep-part-*.json): check that they
    /// belong to one grid and cover it, write sweep.json, sweep.md and the curves.
    Merge(MergeArgs),
}

/// The grid and the shard to run.
#[derive(Debug, clap::Args)]
pub struct GridArgs {
    /// Scenario: a shipped name (dry, wet) or a TOML file.
    #[arg(long, default_value = "wet")]
    pub scenario: String,
    /// CVaR levels α, comma-separated, each in (0, 1].
    #[arg(long, value_delimiter = ',', default_value = "0.05,0.1,0.2,0.5")]
    pub alpha: Vec<f64>,
    /// Sample counts M, comma-separated, each in 1..=200 (beyond ten, seeded draws from the box Table I spans).
    #[arg(long, value_delimiter = ',', default_value = "10")]
    pub samples: Vec<usize>,
    /// Runs at each grid point.
    #[arg(long, default_value_t = 3)]
    pub runs: u32,
    /// Flying laps per run.
    #[arg(long, default_value_t = 1)]
    pub laps: u32,
    /// Seed of the perturbations.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Controller rate [Hz] (the paper's risk-averse rate by default).
    #[arg(long, default_value_t = 20.0)]
    pub rate_hz: f64,
    /// Which part of the grid to run, K/N with 1 ≤ K ≤ N (for a job array).
    #[arg(long, value_name = "K/N", default_value = "1/1")]
    pub shard: String,
    /// Simulated-time limit per run [s] (default 30 s + 45 s per lap).
    #[arg(long)]
    pub max_time_s: Option<f64>,
    #[command(flatten)]
    pub out: OutDirArg,
    #[command(flatten)]
    pub vehicle: VehicleArg,
}

/// What to merge.
#[derive(Debug, clap::Args)]
pub struct MergeArgs {
    /// Part files, or directories holding sweep-part-*.json.
    #[arg(required = true, value_name = "PART")]
    pub parts: Vec<PathBuf>,
    /// Where to write the merged sweep (default: the first directory given, or the first
    /// file's directory).
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    match args.command {
        Some(Command::Merge(m)) => merge_cmd(&m).map(|_| ()),
        None => shard(&args.grid).map(|_| ()),
    }
}

/// Run one shard of the grid and write its part; an unsharded sweep is merged too. Returns
/// the part's path.
pub fn shard(args: &GridArgs) -> anyhow::Result<PathBuf> {
    let shard: Shard = args.shard.parse()?;
    let lab = Lab::builtin(args.vehicle.load()?)?;
    let lap = lab.world.track.lap_length();
    let scenario = scenarios(std::slice::from_ref(&args.scenario), lap)?.remove(0);
    let grid = Grid {
        scenario: args.scenario.clone(),
        alphas: args.alpha.clone(),
        samples: args.samples.clone(),
        runs: args.runs,
        laps: args.laps,
        seed: args.seed,
        rate_hz: args.rate_hz,
        perturbation: PerturbationRange::DEFAULT,
        max_time_s: args
            .max_time_s
            .unwrap_or(Plan::default_max_time_s(args.laps)),
    };
    grid.validate(model::MAX_MPC_SAMPLES)?;
    let plan = grid.plan(scenario);
    plan.validate()?;
    let all = plan.runs();
    let indices: Vec<usize> = shard.indices(grid.len()).collect();
    let mine: Vec<_> = indices.iter().map(|&i| all[i]).collect();
    let dir = args.out.create()?;
    eprintln!(
        "sweep {} on {}: shard {shard} runs {} of the grid's {} runs",
        grid.scenario,
        plan.controllers.len(),
        mine.len(),
        grid.len()
    );
    let records = lab
        .execute(&plan, &mine, &print_progress)
        .context("running the sweep")?;
    let runs = indices
        .iter()
        .zip(records)
        .map(|(&index, r)| {
            let p = grid.point(index);
            PartRun {
                index,
                alpha: p.alpha,
                samples: p.samples,
                summary: r.summary,
            }
        })
        .collect();
    let part = Part {
        version: PART_VERSION,
        grid,
        shard,
        runs,
    };
    let path = dir.join(Part::file_name(shard));
    part.save(&path)?;
    println!("wrote {}", path.display());
    if shard.count == 1 {
        let merged = merge(vec![(path.display().to_string(), part)])?;
        write_merged(dir, &merged)?;
    } else {
        println!(
            "when every shard is done: ramp sweep merge {}",
            dir.display()
        );
    }
    Ok(path)
}

/// Merge the parts and write the results; returns the merged sweep.
pub fn merge_cmd(args: &MergeArgs) -> anyhow::Result<Merged> {
    let files = part_files(&args.parts)?;
    let parts = files
        .iter()
        .map(|f| Ok((f.display().to_string(), Part::load(f)?)))
        .collect::<anyhow::Result<Vec<_>>>()?;
    let merged = merge(parts)?;
    let dir = match &args.out {
        Some(d) => d.clone(),
        None if args.parts[0].is_dir() => args.parts[0].clone(),
        None => files[0]
            .parent()
            .map_or_else(|| PathBuf::from("."), Path::to_path_buf),
    };
    std::fs::create_dir_all(&dir)
        .with_context(|| format!("creating the output directory {}", dir.display()))?;
    write_merged(&dir, &merged)?;
    Ok(merged)
}

/// sweep.json, sweep.md and the curves, and the table on stdout.
fn write_merged(dir: &Path, m: &Merged) -> anyhow::Result<()> {
    let table = point_table(&m.points);
    print!("{}", table.to_text());
    let g = &m.grid;
    let md = format!(
        "# ramp sweep: risk-averse MPC on {}\n\n{} run(s) per point, {} flying lap(s) each, \
         {} Hz, seed {}. Mean lap: over every completed flying lap, failed runs' laps \
         included.\n\n{}",
        g.scenario,
        g.runs,
        g.laps,
        g.rate_hz,
        g.seed,
        table.to_markdown()
    );
    let md_path = dir.join("sweep.md");
    std::fs::write(&md_path, md).with_context(|| format!("writing {}", md_path.display()))?;
    let json = dir.join("sweep.json");
    write_json(&json, m)?;
    println!("wrote {} and {}", md_path.display(), json.display());
    let saved = curves(dir, m, "sweep_alpha", Axis::Alpha)?;
    println!("wrote {saved}");
    if g.samples.len() > 1 {
        let saved = curves(dir, m, "sweep_samples", Axis::Samples)?;
        println!("wrote {saved}");
    }
    Ok(())
}

/// What the curves run along.
#[derive(Clone, Copy, PartialEq)]
enum Axis {
    Alpha,
    Samples,
}

/// Mean lap time and failure rate against α (one curve per M) or M (one per α).
fn curves(dir: &Path, m: &Merged, stem: &str, axis: Axis) -> anyhow::Result<crate::plot::Saved> {
    let g = &m.grid;
    let (x_name, x_unit, n_curves) = match axis {
        Axis::Alpha => ("CVaR level α", "-", g.samples.len()),
        Axis::Samples => ("samples M", "-", g.alphas.len()),
    };
    // Both panels span the grid, with room for the end markers.
    let xs: Vec<f64> = match axis {
        Axis::Alpha => g.alphas.clone(),
        Axis::Samples => g.samples.iter().map(|&m| m as f64).collect(),
    };
    let (lo, hi) = xs
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &x| {
            (a.min(x), b.max(x))
        });
    let pad = if hi > lo {
        0.04 * (hi - lo)
    } else {
        0.1 * lo.abs().max(1.0)
    };
    let no_laps = m.points.iter().all(|p| p.stats.mean_lap_s.is_none());
    let mut lap = LineChart::new(format!(
        "Risk-averse MPC on {}, mean flying lap time{}",
        g.scenario,
        if no_laps {
            " (no run completed a lap)"
        } else {
            ""
        }
    ))
    .x_axis(x_name, x_unit)
    .y_axis("mean flying lap", "s")
    .x_range(lo - pad, hi + pad)
    .legend(Some(LegendPosition::MiddleRight));
    let mut fail = LineChart::new(format!("Risk-averse MPC on {}, failure rate", g.scenario))
        .x_axis(x_name, x_unit)
        .y_axis("runs spun out, off track, stalled or timed out", "fraction")
        .x_range(lo - pad, hi + pad)
        .y_range(-0.05, 1.05)
        .legend(Some(LegendPosition::MiddleRight));
    for c in 0..n_curves {
        let on_curve = |p: &&closed_loop::experiment::sweep::SweepPoint| match axis {
            Axis::Alpha => p.samples == g.samples[c],
            Axis::Samples => p.alpha == g.alphas[c],
        };
        let x = |p: &closed_loop::experiment::sweep::SweepPoint| match axis {
            Axis::Alpha => p.alpha,
            Axis::Samples => p.samples as f64,
        };
        let label = match axis {
            Axis::Alpha => format!("M = {}", g.samples[c]),
            Axis::Samples => format!("α = {}", g.alphas[c]),
        };
        let mut pts: Vec<_> = m.points.iter().filter(on_curve).collect();
        pts.sort_by(|a, b| x(a).total_cmp(&x(b)));
        // Every other curve dashed, so that equal curves stay visible.
        let style = |s: Series| if c % 2 == 1 { s.dashed() } else { s }.markers();
        lap.push(style(Series::new(
            label.clone(),
            pts.iter()
                .map(|p| (x(p), p.stats.mean_lap_s.unwrap_or(f64::NAN))),
        )));
        fail.push(style(Series::new(
            label,
            pts.iter().map(|p| (x(p), p.stats.failure_rate)),
        )));
    }
    save_panels(dir, stem, &[lap, fail], (1200, 600))
}
