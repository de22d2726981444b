//! `ramp racing-line`: the offline minimum-time reference line (DESIGN.md §3).

use std::path::PathBuf;

use anyhow::Context;
use controller::racing_line::{self, RacingLineSettings};
use controller::reference::ReferenceFile;
use model::TireSets;
use model::scenario::Scenario;
use model::track::Track;
use model::vehicle::{iu, ix};

use crate::cmd::args::VehicleArg;
use crate::cmd::track::track_chart;
use crate::plot::{LineChart, Series, save_panels};

/// Solve the periodic minimum-time lap for θ̄ and write the reference file.
#[derive(Debug, clap::Args)]
pub struct Args {
    #[command(flatten)]
    pub vehicle: VehicleArg,
    /// Tire sets TOML (the nominal set θ̄ is used); default: the built-in config/tires.toml.
    #[arg(long, value_name = "FILE")]
    pub tires: Option<PathBuf>,
    /// Where to write the reference file (JSON, versioned).
    #[arg(long, value_name = "FILE", default_value = "out/racing_line.json")]
    pub out: PathBuf,
    /// Also draw the line on the track, its speed profile and controls into this directory.
    #[arg(long, value_name = "DIR")]
    pub plot: Option<PathBuf>,
    /// Print every SQP iteration.
    #[arg(long)]
    pub verbose: bool,
}

/// Solve and convert to the reference file (what `run` writes).
pub fn compute(args: &Args) -> anyhow::Result<(racing_line::RacingLine, ReferenceFile)> {
    let veh = args.vehicle.load()?;
    let tires = match &args.tires {
        Some(p) => TireSets::load(p).context("loading the tire sets (--tires)")?,
        None => TireSets::builtin(),
    };
    let track = Track::oval();
    let settings = RacingLineSettings::default();
    let verbose = args.verbose;
    let line = racing_line::solve_with(
        &veh.chassis,
        &veh.limits,
        &tires.nominal,
        &track,
        &settings,
        |i, r| {
            if verbose || i % 20 == 0 {
                eprintln!(
                    "  SQP {i:3}: t_N + reg {:.4} s, step {:.1e}, alpha {:.3}, max defect {:.1e}, max infeasibility {:.1e}",
                    r.eval.cost, r.step_norm, r.alpha, r.eval.max_defect, r.eval.max_infeasibility
                );
            }
        },
    )
    .context("solving the racing line")?;
    let file = line
        .to_reference_file(&track, settings.reference_grid_m)
        .context("building the reference from the racing line")?;
    Ok((line, file))
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let (line, file) = compute(&args)?;
    if let Some(parent) = args.out.parent().filter(|p| !p.as_os_str().is_empty()) {
        std::fs::create_dir_all(parent)
            .with_context(|| format!("creating {}", parent.display()))?;
    }
    file.save(&args.out)?;
    let vmax = line.x.iter().map(|x| x[ix::V]).fold(f64::MIN, f64::max);
    let vmin = line.x.iter().map(|x| x[ix::V]).fold(f64::MAX, f64::min);
    let beta = line.x.iter().map(|x| x[ix::BETA].abs()).fold(0.0, f64::max);
    println!(
        "racing line: lap time {:.3} s over {:.2} m ({} SQP iterations); speed {vmin:.2}–{vmax:.2} m/s, max |β| {beta:.3} rad",
        line.lap_time_s, file.lap_m, line.iterations
    );
    println!("wrote {}", args.out.display());
    if let Some(dir) = &args.plot {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
        plot(&line, &file, dir)?;
    }
    Ok(())
}

fn plot(
    line: &racing_line::RacingLine,
    file: &ReferenceFile,
    dir: &std::path::Path,
) -> anyhow::Result<()> {
    let track = Track::oval();
    let dry = Scenario::resolve("dry", track.lap_length())?;
    let mut chart = track_chart(
        &format!("Racing line, lap time {:.3} s", line.lap_time_s),
        &track,
        &dry,
    );
    let mut pts: Vec<(f64, f64)> = file
        .x_m
        .iter()
        .copied()
        .zip(file.y_m.iter().copied())
        .collect();
    pts.push(pts[0]);
    chart.push(Series::new("racing line", pts).width(2));
    println!("wrote {}", chart.save(dir, "racing_line_track")?);
    let s: Vec<f64> = (0..line.x.len()).map(|k| k as f64 * line.ds_m).collect();
    let series = |idx: usize, scale: f64, states: bool| {
        s.iter()
            .enumerate()
            .map(|(k, &sk)| {
                (
                    sk,
                    scale
                        * if states {
                            line.x[k][idx]
                        } else {
                            line.u[k][idx]
                        },
                )
            })
            .collect::<Vec<_>>()
    };
    let charts = [
        LineChart::new("Speed")
            .x_axis("s", "m")
            .y_axis("v", "m/s")
            .series(Series::new("v", series(ix::V, 1.0, true))),
        LineChart::new("Lateral offset from the centerline")
            .x_axis("s", "m")
            .y_axis("e", "m")
            .series(Series::new("e", series(ix::E, 1.0, true))),
        LineChart::new("Sideslip")
            .x_axis("s", "m")
            .y_axis("β", "rad")
            .series(Series::new("β", series(ix::BETA, 1.0, true))),
        LineChart::new("Steering")
            .x_axis("s", "m")
            .y_axis("δ", "rad")
            .series(Series::new("δ", series(iu::DELTA, 1.0, false))),
        LineChart::new("Torques")
            .x_axis("s", "m")
            .y_axis("τ", "kN m")
            .series(Series::new("τ_comb,r", series(iu::TAU_R, 1e-3, false)))
            .series(Series::new("τ_brakes,f", series(iu::TAU_BF, 1e-3, false))),
    ];
    println!(
        "wrote {}",
        save_panels(dir, "racing_line_profiles", &charts, (1200, 320))?
    );
    Ok(())
}
