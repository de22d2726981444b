//! `ramp track`: draw the oval, its edges and a scenario's friction patches.

use anyhow::Context;
use model::scenario::Scenario;
use model::track::{Path, Track};
use plotters::style::RGBColor;

use crate::cmd::args::OutDirArg;
use crate::plot::{LineChart, Series};

/// Draw the track: centerline, edges (|n| = half-width) and the patches of a scenario.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Scenario whose friction patches are drawn: a shipped name (dry, wet) or a TOML file.
    #[arg(long, default_value = "wet")]
    pub scenario: String,
    #[command(flatten)]
    pub out: OutDirArg,
}

/// Points of the curve at lateral offset `n` [m] from `path`, every ~1 m, closed.
pub fn offset_curve(path: &Path, n: f64) -> Vec<(f64, f64)> {
    let count = path.length().ceil() as usize;
    (0..=count)
        .map(|j| {
            let p = path.pose(j as f64 * path.length() / count as f64, n);
            (p.x, p.y)
        })
        .collect()
}

/// The track's centerline, edges and `scenario`'s patches as chart series.
pub fn track_series(track: &Track, scenario: &Scenario) -> Vec<Series> {
    let c = &track.centerline;
    let w = track.half_width_m;
    let grey = RGBColor(120, 120, 120);
    let mut out = vec![
        Series::new("centerline", offset_curve(c, 0.0))
            .dashed()
            .color(grey),
        Series::new("track edge", offset_curve(c, w)).color(RGBColor(0, 0, 0)),
        Series::new("", offset_curve(c, -w)).color(RGBColor(0, 0, 0)),
    ];
    for (i, patch) in scenario.patches.iter().enumerate() {
        let len = patch.s_end_m - patch.s_start_m;
        let steps = len.ceil().max(2.0) as usize;
        // The patch drawn as a closed outline across the full width.
        let mut pts: Vec<(f64, f64)> = (0..=steps)
            .map(|j| {
                let p = c.pose(patch.s_start_m + len * j as f64 / steps as f64, w);
                (p.x, p.y)
            })
            .collect();
        pts.extend((0..=steps).rev().map(|j| {
            let p = c.pose(patch.s_start_m + len * j as f64 / steps as f64, -w);
            (p.x, p.y)
        }));
        pts.push(pts[0]);
        let label = if i == 0 {
            format!(
                "{} patch (μ_f {:.2}, μ_r {:.2})",
                scenario.name, patch.theta.mu_f, patch.theta.mu_r
            )
        } else {
            String::new()
        };
        out.push(
            Series::new(label, pts)
                .color(RGBColor(30, 100, 220))
                .width(3),
        );
    }
    out
}

/// Equal-scale axis ranges around the track with a margin [m].
pub fn track_ranges(track: &Track, margin: f64) -> ((f64, f64), (f64, f64)) {
    let w = track.half_width_m;
    let mut pts = offset_curve(&track.centerline, w);
    pts.extend(offset_curve(&track.centerline, -w));
    let (mut x0, mut x1, mut y0, mut y1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
    for (x, y) in pts {
        x0 = x0.min(x);
        x1 = x1.max(x);
        y0 = y0.min(y);
        y1 = y1.max(y);
    }
    ((x0 - margin, x1 + margin), (y0 - margin, y1 + margin))
}

/// A chart of the track sized so that metres are square on the page.
pub fn track_chart(title: &str, track: &Track, scenario: &Scenario) -> LineChart {
    let ((x0, x1), (y0, y1)) = track_ranges(track, 8.0);
    let width = 1400;
    let height = ((width as f64) * (y1 - y0) / (x1 - x0) * 1.15) as u32 + 80;
    let mut chart = LineChart::new(title)
        .x_axis("x", "m")
        .y_axis("y", "m")
        .x_range(x0, x1)
        .y_range(y0, y1)
        .size(width, height);
    for s in track_series(track, scenario) {
        chart.push(s);
    }
    chart
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let track = Track::oval();
    let scenario =
        Scenario::resolve(&args.scenario, track.lap_length()).context("loading the scenario")?;
    let dir = args.out.create()?;
    let title = format!(
        "Oval track, lap {:.2} m, scenario {}",
        track.lap_length(),
        scenario.name
    );
    let saved = track_chart(&title, &track, &scenario).save(dir, "track")?;
    println!("wrote {saved}");
    Ok(())
}
