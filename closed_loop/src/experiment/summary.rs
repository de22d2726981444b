//! What an experiment reports: per run (lap times, top speed, smallest margin to the track
//! edge, largest |β|, outcome and where) and per scenario and controller, as serde types for
//! `summary.json` and as tables.

use controller::spec::{BackendKind, ControllerKind};
use model::TireSets;
use model::scenario::Scenario;
use serde::{Deserialize, Serialize};

use super::perturbation::{Perturbation, PerturbationRange};
use super::table::Table;
use super::{ControllerConfig, Plan, Record};
use crate::runner::{Outcome, RunResult};

/// Which run a result belongs to and what it was dealt.
#[derive(Clone, Copy, Debug)]
pub struct RunIdentity<'a> {
    pub scenario: &'a str,
    pub controller: &'a str,
    /// Run number, from 1.
    pub run: u32,
    /// Seed of the INS noise.
    pub seed: u64,
    pub perturbation: Perturbation,
    /// `μ_f` of the scenario's first friction patch in this run (after the perturbation).
    pub patch_mu: Option<f64>,
}

/// One run's summary.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RunSummary {
    pub scenario: String,
    pub controller: String,
    /// Run number, from 1.
    pub run: u32,
    /// Seed of the INS noise.
    pub seed: u64,
    pub perturbation: Perturbation,
    /// `μ_f` of the scenario's first friction patch in this run (`None`: no patches).
    pub patch_mu: Option<f64>,
    pub outcome: Outcome,
    /// Where a run that did not complete ended, centerline `s` in `[0, lap)` \[m\].
    pub where_s_m: Option<f64>,
    /// Whether that point lies on a friction patch of the run's scenario.
    pub on_patch: Option<bool>,
    /// Time of each completed flying lap \[s\].
    pub lap_times_s: Vec<f64>,
    pub top_speed_mps: f64,
    /// Smallest distance of the CG to the track edge \[m\] (negative: off track).
    pub min_margin_m: f64,
    pub max_abs_beta_rad: f64,
    /// Simulated time \[s\].
    pub sim_time_s: f64,
    pub ticks: u64,
    /// Ticks that produced a fresh plan.
    pub fresh_ticks: u64,
    /// Tick wall time, median and 99th percentile \[ms\].
    pub tick_p50_ms: f64,
    pub tick_p99_ms: f64,
    /// Wall time of the whole run \[s\].
    pub wall_s: f64,
}

impl RunSummary {
    /// Summarise `result` of the run `id` on `scenario` (as perturbed for the run), on a lap
    /// of `lap_m` \[m\], which took `wall_s` \[s\].
    pub fn new(
        result: &RunResult,
        id: RunIdentity<'_>,
        scenario: &Scenario,
        lap_m: f64,
        wall_s: f64,
    ) -> Self {
        let where_s_m = result.outcome.where_s().map(|s| s.rem_euclid(lap_m));
        Self {
            scenario: id.scenario.to_owned(),
            controller: id.controller.to_owned(),
            run: id.run,
            seed: id.seed,
            perturbation: id.perturbation,
            patch_mu: id.patch_mu,
            outcome: result.outcome,
            where_s_m,
            on_patch: where_s_m.map(|s| scenario.patches.iter().any(|p| p.contains(s, lap_m))),
            lap_times_s: result.lap_times_s.clone(),
            top_speed_mps: result.top_speed_mps,
            min_margin_m: result.min_margin_m,
            max_abs_beta_rad: result.max_abs_beta_rad,
            sim_time_s: result.time_s,
            ticks: result.ticks.ticks,
            fresh_ticks: result.ticks.fresh,
            tick_p50_ms: result.ticks.p50_ms,
            tick_p99_ms: result.ticks.p99_ms,
            wall_s,
        }
    }

    /// Whether the run completed its laps.
    pub fn completed(&self) -> bool {
        self.outcome == Outcome::Completed
    }

    /// `544.2` or `544.2 (patch)` for a failed run, `-` for a completed one.
    fn where_label(&self) -> String {
        match (self.where_s_m, self.on_patch) {
            (Some(s), Some(true)) => format!("{s:.1} (patch)"),
            (Some(s), _) => format!("{s:.1}"),
            _ => "-".to_owned(),
        }
    }
}

/// The runs of one scenario and controller taken together.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct GroupSummary {
    pub scenario: String,
    pub controller: String,
    pub runs: u32,
    pub completed: u32,
    /// Runs that did not complete, over all runs [-].
    pub failure_rate: f64,
    /// Where the failed runs ended, centerline `s` \[m\], by run.
    pub failed_at_s_m: Vec<f64>,
    /// Flying laps completed, over all runs (failed runs included).
    pub laps: u32,
    /// Mean and best of those laps \[s\] (`None`: no lap completed).
    pub mean_lap_s: Option<f64>,
    pub best_lap_s: Option<f64>,
    /// Mean over the runs of their top speed [m/s].
    pub mean_top_speed_mps: f64,
    /// Worst over the runs: smallest margin \[m\], largest |β| \[rad\].
    pub min_margin_m: f64,
    pub max_abs_beta_rad: f64,
}

impl GroupSummary {
    /// The summary of `runs` (all of one scenario and controller; at least one).
    fn of(runs: &[&RunSummary]) -> Self {
        let laps: Vec<f64> = runs
            .iter()
            .flat_map(|r| r.lap_times_s.iter().copied())
            .collect();
        let n = runs.len() as u32;
        let completed = runs.iter().filter(|r| r.completed()).count() as u32;
        Self {
            scenario: runs[0].scenario.clone(),
            controller: runs[0].controller.clone(),
            runs: n,
            completed,
            failure_rate: f64::from(n - completed) / f64::from(n.max(1)),
            failed_at_s_m: runs.iter().filter_map(|r| r.where_s_m).collect(),
            laps: laps.len() as u32,
            mean_lap_s: (!laps.is_empty()).then(|| laps.iter().sum::<f64>() / laps.len() as f64),
            best_lap_s: laps.iter().copied().reduce(f64::min),
            mean_top_speed_mps: runs.iter().map(|r| r.top_speed_mps).sum::<f64>()
                / f64::from(n.max(1)),
            min_margin_m: runs
                .iter()
                .map(|r| r.min_margin_m)
                .fold(f64::INFINITY, f64::min),
            max_abs_beta_rad: runs.iter().map(|r| r.max_abs_beta_rad).fold(0.0, f64::max),
        }
    }
}

/// `runs` grouped by scenario and controller, in order of first appearance.
pub fn groups(runs: &[RunSummary]) -> Vec<GroupSummary> {
    let mut keys: Vec<(&str, &str)> = Vec::new();
    for r in runs {
        let key = (r.scenario.as_str(), r.controller.as_str());
        if !keys.contains(&key) {
            keys.push(key);
        }
    }
    keys.into_iter()
        .map(|(s, c)| {
            let members: Vec<&RunSummary> = runs
                .iter()
                .filter(|r| r.scenario == s && r.controller == c)
                .collect();
            GroupSummary::of(&members)
        })
        .collect()
}

/// A controller as it was configured, for the record.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ControllerInfo {
    pub label: String,
    pub kind: String,
    pub rate_hz: f64,
    /// Particles `M` (0: nominal MPC).
    pub samples: usize,
    /// CVaR level `α` (risk-averse only).
    pub alpha: Option<f64>,
    pub horizon: usize,
    pub iterations_per_tick: usize,
    /// SQP iterations of the preparation phase between ticks (0: none; absent in summaries
    /// written before it existed).
    #[serde(default)]
    pub preparation_iterations: usize,
    /// Sideslip weight `Q_β` [1/rad²].
    pub q_beta: f64,
    /// Least rear-wheel-speed gain of the particles' feedback [N m per rad/s] (risk-averse
    /// only; 0: the LQR's own).
    pub wheel_speed_gain_min: Option<f64>,
    /// Whether the plans were tracked with their feedback law.
    pub plan_feedback: bool,
    pub backend: String,
}

impl ControllerInfo {
    /// The record of `c`, with `tires` for the default sample count.
    pub fn of(c: &ControllerConfig, tires: &TireSets) -> Self {
        let risk_averse = c.spec.kind == ControllerKind::RiskAverse;
        Self {
            label: c.label.clone(),
            kind: c.spec.kind.name().to_owned(),
            rate_hz: c.rate_hz,
            samples: if risk_averse {
                c.spec.samples.unwrap_or(tires.mpc.len())
            } else {
                0
            },
            alpha: risk_averse.then_some(c.spec.mpc.alpha),
            horizon: c.spec.mpc.horizon,
            iterations_per_tick: c.spec.iterations_per_tick,
            preparation_iterations: c.spec.preparation_iterations,
            q_beta: c.spec.mpc.weights.q[model::vehicle::ix::BETA],
            wheel_speed_gain_min: risk_averse.then_some(c.spec.lqr.wheel_speed_gain_min),
            plan_feedback: c.spec.plan_feedback,
            backend: match c.spec.backend {
                BackendKind::CondensedIpm => "condensed-ipm",
                BackendKind::Clarabel => "clarabel",
            }
            .to_owned(),
        }
    }
}

/// The whole experiment: `summary.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Summary {
    /// Base seed of the perturbations.
    pub seed: u64,
    /// Runs per scenario and controller, and flying laps per run.
    pub runs_per_group: u32,
    pub laps: u32,
    pub perturbation: PerturbationRange,
    pub controllers: Vec<ControllerInfo>,
    pub runs: Vec<RunSummary>,
    pub groups: Vec<GroupSummary>,
}

impl Summary {
    /// The summary of `plan`'s `records`.
    pub fn new(plan: &Plan, tires: &TireSets, records: &[Record]) -> Self {
        let runs: Vec<RunSummary> = records.iter().map(|r| r.summary.clone()).collect();
        Self {
            seed: plan.seed,
            runs_per_group: plan.runs,
            laps: plan.laps,
            perturbation: plan.perturbation,
            controllers: plan
                .controllers
                .iter()
                .map(|c| ControllerInfo::of(c, tires))
                .collect(),
            groups: groups(&runs),
            runs,
        }
    }
}

fn opt(v: Option<f64>, decimals: usize) -> String {
    v.map_or_else(|| "-".to_owned(), |v| format!("{v:.decimals$}"))
}

/// One row per run.
pub fn run_table(runs: &[RunSummary]) -> Table {
    let mut t = Table::new([
        "scenario",
        "controller",
        "run",
        "dv [m/s]",
        "patch μ",
        "outcome",
        "where s [m]",
        "laps [s]",
        "top [m/s]",
        "margin [m]",
        "max |β| [rad]",
        "tick p99 [ms]",
    ]);
    for r in runs {
        let laps: Vec<String> = r.lap_times_s.iter().map(|t| format!("{t:.2}")).collect();
        t.push(vec![
            r.scenario.clone(),
            r.controller.clone(),
            r.run.to_string(),
            format!("{:+.2}", r.perturbation.initial_speed_offset_mps),
            opt(r.patch_mu, 3),
            r.outcome.label().to_owned(),
            r.where_label(),
            if laps.is_empty() {
                "-".to_owned()
            } else {
                laps.join(" / ")
            },
            format!("{:.2}", r.top_speed_mps),
            format!("{:.2}", r.min_margin_m),
            format!("{:.3}", r.max_abs_beta_rad),
            format!("{:.2}", r.tick_p99_ms),
        ]);
    }
    t
}

/// One row per scenario and controller.
pub fn group_table(groups: &[GroupSummary]) -> Table {
    let mut t = Table::new([
        "scenario",
        "controller",
        "completed",
        "failed at s [m]",
        "mean lap [s]",
        "best lap [s]",
        "mean top [m/s]",
        "min margin [m]",
        "max |β| [rad]",
    ]);
    for g in groups {
        let at: Vec<String> = g.failed_at_s_m.iter().map(|s| format!("{s:.0}")).collect();
        t.push(vec![
            g.scenario.clone(),
            g.controller.clone(),
            format!("{}/{}", g.completed, g.runs),
            if at.is_empty() {
                "-".to_owned()
            } else {
                at.join(", ")
            },
            opt(g.mean_lap_s, 2),
            opt(g.best_lap_s, 2),
            format!("{:.2}", g.mean_top_speed_mps),
            format!("{:.2}", g.min_margin_m),
            format!("{:.3}", g.max_abs_beta_rad),
        ]);
    }
    t
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::runner::TickStats;

    fn result(outcome: Outcome, laps: &[f64], top: f64, margin: f64, beta: f64) -> RunResult {
        RunResult {
            outcome,
            lap_times_s: laps.to_vec(),
            top_speed_mps: top,
            min_margin_m: margin,
            max_abs_beta_rad: beta,
            time_s: 30.0,
            ticks: TickStats::default(),
            stale_s: 0.0,
            fallback_s: 0.0,
            trace: Vec::new(),
            tick_log: Vec::new(),
        }
    }

    fn summary(controller: &str, run: u32, r: &RunResult) -> RunSummary {
        let lap = model::track::OVAL_LAP_M;
        let wet = Scenario::resolve("wet", lap).unwrap();
        let id = RunIdentity {
            scenario: "wet",
            controller,
            run,
            seed: 0,
            perturbation: PerturbationRange::NONE.draw(0, run),
            patch_mu: Some(0.75),
        };
        RunSummary::new(r, id, &wet, lap, 1.0)
    }

    #[test]
    fn failures_are_located_and_groups_aggregate() {
        let lap = model::track::OVAL_LAP_M;
        let spun = result(
            Outcome::SpunOut {
                s_m: 544.0 + lap,
                t_s: 12.0,
            },
            &[22.0],
            40.0,
            0.3,
            0.36,
        );
        let off = result(
            Outcome::OffTrack {
                s_m: 100.0,
                t_s: 9.0,
            },
            &[],
            38.0,
            -0.01,
            0.2,
        );
        let ok = result(Outcome::Completed, &[21.8, 21.9], 39.0, 0.5, 0.07);
        let runs = vec![
            summary("nominal", 1, &spun),
            summary("nominal", 2, &off),
            summary("risk-averse", 1, &ok),
        ];
        assert!((runs[0].where_s_m.unwrap() - 544.0).abs() < 1e-9);
        assert_eq!(runs[0].on_patch, Some(true));
        assert_eq!(runs[1].on_patch, Some(false));
        assert_eq!((runs[2].where_s_m, runs[2].on_patch), (None, None));
        let g = groups(&runs);
        assert_eq!(g.len(), 2);
        assert_eq!((g[0].runs, g[0].completed, g[0].laps), (2, 0, 1));
        assert_eq!(g[0].failure_rate, 1.0);
        assert_eq!(g[0].mean_lap_s, Some(22.0));
        assert_eq!((g[0].min_margin_m, g[0].max_abs_beta_rad), (-0.01, 0.36));
        assert_eq!(g[0].mean_top_speed_mps, 39.0);
        assert_eq!(g[1].failure_rate, 0.0);
        assert!((g[1].mean_lap_s.unwrap() - 21.85).abs() < 1e-9);
        assert_eq!(g[1].best_lap_s, Some(21.8));
        let text = run_table(&runs).to_text();
        assert!(
            text.contains("544.0 (patch)") && text.contains("21.80 / 21.90"),
            "{text}"
        );
        let text = group_table(&g).to_text();
        assert!(text.contains("0/2") && text.contains("544, 100"), "{text}");
    }
}
