//! What the experiment commands (`race`, `demo`, `sweep`) share: scenario and controller
//! names, progress on stderr, and writing a summary's files.

use std::path::Path;

use anyhow::Context;
use closed_loop::ControllerKind;
use closed_loop::experiment::summary::{group_table, run_table};
use closed_loop::experiment::{Progress, Summary};
use model::scenario::Scenario;

/// Resolve scenario names or files for a lap of `lap_m` \[m\].
pub fn scenarios(names: &[String], lap_m: f64) -> anyhow::Result<Vec<Scenario>> {
    anyhow::ensure!(!names.is_empty(), "--scenario: name at least one scenario");
    names
        .iter()
        .map(|n| Scenario::resolve(n, lap_m).with_context(|| format!("loading scenario `{n}`")))
        .collect()
}

/// Parse controller names (each one of nominal, nominal-low-mu, risk-averse; no repeats).
pub fn controller_kinds(names: &[String]) -> anyhow::Result<Vec<ControllerKind>> {
    anyhow::ensure!(
        !names.is_empty(),
        "--controller: name at least one controller"
    );
    let mut out: Vec<ControllerKind> = Vec::new();
    for n in names {
        let k: ControllerKind = n.parse().context("--controller")?;
        anyhow::ensure!(!out.contains(&k), "--controller: `{n}` is listed twice");
        out.push(k);
    }
    Ok(out)
}

/// One line on stderr per finished run.
pub fn print_progress(p: Progress<'_>) {
    let r = p.summary;
    let end = match r.where_s_m {
        Some(s) => format!(
            "{} at s = {s:.1} m{}",
            r.outcome.label(),
            if r.on_patch == Some(true) {
                " (on the patch)"
            } else {
                ""
            }
        ),
        None => r.outcome.label().to_owned(),
    };
    let width = p.total.to_string().len();
    eprintln!(
        "[{:>width$}/{}] {} {} run {}: {end}, {} lap(s), {:.1} s",
        p.done,
        p.total,
        r.scenario,
        r.controller,
        r.run,
        r.lap_times_s.len(),
        r.wall_s
    );
}

/// The summary as text: the per-group table, then the per-run table.
pub fn summary_text(summary: &Summary) -> String {
    format!(
        "{}\n{}",
        group_table(&summary.groups).to_text(),
        run_table(&summary.runs).to_text()
    )
}

/// The summary as Markdown, with a heading and the settings.
pub fn summary_markdown(title: &str, summary: &Summary) -> String {
    format!(
        "# {title}\n\n{} run(s) per scenario and controller, {} flying lap(s) each, seed {}; runs \
         perturbed by ±{} m/s of initial speed and ±{:.0} % of patch friction.\n\n\
         ## By scenario and controller\n\n{}\n## By run\n\n{}",
        summary.runs_per_group,
        summary.laps,
        summary.seed,
        summary.perturbation.speed_mps,
        100.0 * summary.perturbation.patch_mu_rel,
        group_table(&summary.groups).to_markdown(),
        run_table(&summary.runs).to_markdown()
    )
}

/// Write `value` as pretty JSON to `path`.
pub fn write_json<T: serde::Serialize>(path: &Path, value: &T) -> anyhow::Result<()> {
    let text = serde_json::to_string_pretty(value)?;
    std::fs::write(path, text + "\n").with_context(|| format!("writing {}", path.display()))
}
