//! The risk/performance sweep: the risk-averse MPC over a grid of CVaR levels `α` and sample
//! counts `M`, `runs` runs at each point, split into shards for a job array and merged back.
//!
//! The grid's runs are numbered `(α, M, run)`-major ([`Grid::point`]), the order of
//! [`Plan::runs`] for the plan [`Grid::plan`] builds. Shard `K/N` runs the indices
//! `K−1, K−1+N, K−1+2N, …` (round robin, so every shard gets a share of every `α`). A run's
//! perturbation and seed depend only on the grid's seed and the run's index `run`, so it is
//! the same run whatever the sharding.

use std::fmt;
use std::path::{Path, PathBuf};
use std::str::FromStr;

use controller::spec::{ControllerKind, ControllerSpec};
use model::scenario::Scenario;
use serde::{Deserialize, Serialize};

use super::perturbation::PerturbationRange;
use super::summary::{GroupSummary, RunSummary, groups};
use super::table::Table;
use super::{ControllerConfig, Plan};

/// Version of the part file layout; parts of another version are refused.
pub const PART_VERSION: u32 = 1;

/// Why a sweep could not be set up or merged.
#[derive(Debug, thiserror::Error)]
pub enum SweepError {
    #[error("--shard `{0}`: expected K/N with 1 ≤ K ≤ N, for example 2/8")]
    BadShard(String),
    #[error("sweep grid: {0}")]
    Grid(String),
    #[error("{file}: {source}")]
    Io {
        file: String,
        source: std::io::Error,
    },
    #[error("{file}: not a sweep part: {source}")]
    Json {
        file: String,
        source: serde_json::Error,
    },
    #[error("no sweep parts (sweep-part-*.json) found in {0}")]
    NoParts(String),
    #[error("{file} belongs to another sweep than {first}: their {what} differ")]
    Mismatch {
        file: String,
        first: String,
        what: &'static str,
    },
    #[error(
        "{file}: run {index} does not match the grid (expected α = {alpha}, M = {samples}, run {run})"
    )]
    Inconsistent {
        file: String,
        index: usize,
        alpha: f64,
        samples: usize,
        run: u32,
    },
    #[error("run {index} of the grid is in both {a} and {b}")]
    Duplicate { index: usize, a: String, b: String },
    #[error(
        "incomplete sweep: {missing} of {total} runs missing (the first: {first:?}); shards present: {shards}"
    )]
    Incomplete {
        missing: usize,
        total: usize,
        first: Vec<usize>,
        shards: String,
    },
}

/// One shard of a sweep, `index` of `count` (from 1).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Shard {
    pub index: u32,
    pub count: u32,
}

impl Shard {
    /// The whole grid.
    pub const ALL: Self = Self { index: 1, count: 1 };

    /// The grid indices of this shard for a grid of `len` runs.
    pub fn indices(self, len: usize) -> impl Iterator<Item = usize> {
        (self.index as usize - 1..len).step_by(self.count as usize)
    }
}

impl FromStr for Shard {
    type Err = SweepError;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let bad = || SweepError::BadShard(s.to_owned());
        let (k, n) = s.split_once('/').ok_or_else(bad)?;
        let index: u32 = k.trim().parse().map_err(|_| bad())?;
        let count: u32 = n.trim().parse().map_err(|_| bad())?;
        if index == 0 || index > count {
            return Err(bad());
        }
        Ok(Self { index, count })
    }
}

impl fmt::Display for Shard {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}/{}", self.index, self.count)
    }
}

/// A sweep's grid and the settings every run shares.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Grid {
    /// The scenario as given (a shipped name or a file path).
    pub scenario: String,
    /// CVaR levels `α` [-].
    pub alphas: Vec<f64>,
    /// Sample counts `M`.
    pub samples: Vec<usize>,
    /// Runs at each grid point, and flying laps per run.
    pub runs: u32,
    pub laps: u32,
    pub seed: u64,
    /// Controller rate \[Hz\].
    pub rate_hz: f64,
    pub perturbation: PerturbationRange,
    /// Simulated-time limit of a run \[s\].
    pub max_time_s: f64,
}

/// One run of the grid.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GridPoint {
    pub alpha: f64,
    pub samples: usize,
    /// Run index, from 0.
    pub run: u32,
}

impl Grid {
    /// Check the grid; `available_samples` is how many MPC samples the tire sets hold.
    pub fn validate(&self, available_samples: usize) -> Result<(), SweepError> {
        let bad = |m: String| Err(SweepError::Grid(m));
        if self.alphas.is_empty() || self.samples.is_empty() {
            return bad("needs at least one α and one M".into());
        }
        if let Some(a) = self.alphas.iter().find(|a| !(**a > 0.0 && **a <= 1.0)) {
            return bad(format!("α = {a} is outside (0, 1]"));
        }
        if let Some(m) = self
            .samples
            .iter()
            .find(|m| **m == 0 || **m > available_samples)
        {
            return bad(format!(
                "M = {m}: M must be in 1..={available_samples} (Table I's samples, then seeded \
                 draws from the box they span)"
            ));
        }
        if has_duplicates(&self.alphas) || has_duplicates(&self.samples) {
            return bad("an α or an M is listed twice".into());
        }
        if self.runs == 0 || self.laps == 0 {
            return bad("needs at least one run and one lap".into());
        }
        Ok(())
    }

    /// The number of runs.
    pub fn len(&self) -> usize {
        self.alphas.len() * self.samples.len() * self.runs as usize
    }

    /// Whether the grid holds no runs.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Run `index` of the grid (`index < len()`).
    pub fn point(&self, index: usize) -> GridPoint {
        let runs = self.runs as usize;
        let controller = index / runs;
        GridPoint {
            alpha: self.alphas[controller / self.samples.len()],
            samples: self.samples[controller % self.samples.len()],
            run: (index % runs) as u32,
        }
    }

    /// The label of the controller at `(alpha, samples)`.
    pub fn label(alpha: f64, samples: usize) -> String {
        format!("risk-averse α={alpha} M={samples}")
    }

    /// The risk-averse controllers of the grid, `α`-major.
    pub fn controllers(&self) -> Vec<ControllerConfig> {
        let mut out = Vec::new();
        for &alpha in &self.alphas {
            for &m in &self.samples {
                let mut spec = ControllerSpec::new(ControllerKind::RiskAverse);
                spec.mpc.alpha = alpha;
                spec.samples = Some(m);
                out.push(ControllerConfig {
                    label: Self::label(alpha, m),
                    spec,
                    rate_hz: self.rate_hz,
                });
            }
        }
        out
    }

    /// The plan of the whole grid on `scenario` (the scenario this grid names), untraced.
    pub fn plan(&self, scenario: Scenario) -> Plan {
        let mut plan = Plan::new(
            vec![scenario],
            self.controllers(),
            self.runs,
            self.laps,
            self.seed,
        );
        plan.perturbation = self.perturbation;
        plan.max_time_s = self.max_time_s;
        plan.trace_every_ms = 0;
        plan
    }

    /// What differs between two grids, if anything.
    fn difference(&self, other: &Grid) -> Option<&'static str> {
        if self.scenario != other.scenario {
            Some("scenarios")
        } else if self.alphas != other.alphas {
            Some("α lists")
        } else if self.samples != other.samples {
            Some("M lists")
        } else if (self.runs, self.laps) != (other.runs, other.laps) {
            Some("runs or laps")
        } else if self.seed != other.seed {
            Some("seeds")
        } else if self != other {
            Some("rates, perturbations or time limits")
        } else {
            None
        }
    }
}

fn has_duplicates<T: PartialEq>(v: &[T]) -> bool {
    v.iter().enumerate().any(|(i, a)| v[..i].contains(a))
}

/// One run of a part: where it sits in the grid, and its summary.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PartRun {
    /// Index in the grid.
    pub index: usize,
    pub alpha: f64,
    pub samples: usize,
    #[serde(flatten)]
    pub summary: RunSummary,
}

/// What one shard writes: `sweep-part-K-of-N.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Part {
    pub version: u32,
    pub grid: Grid,
    pub shard: Shard,
    pub runs: Vec<PartRun>,
}

impl Part {
    /// The file name of shard `shard`'s part.
    pub fn file_name(shard: Shard) -> String {
        format!("sweep-part-{}-of-{}.json", shard.index, shard.count)
    }

    /// Write the part as pretty JSON to `path`.
    pub fn save(&self, path: &Path) -> Result<(), SweepError> {
        let text = serde_json::to_string_pretty(self).map_err(|source| SweepError::Json {
            file: path.display().to_string(),
            source,
        })?;
        std::fs::write(path, text + "\n").map_err(|source| SweepError::Io {
            file: path.display().to_string(),
            source,
        })
    }

    /// Read a part from `path`.
    pub fn load(path: &Path) -> Result<Self, SweepError> {
        let file = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|source| SweepError::Io {
            file: file.clone(),
            source,
        })?;
        serde_json::from_str(&text).map_err(|source| SweepError::Json { file, source })
    }
}

/// The part files among `paths`: each file as given, each directory's `sweep-part-*.json`
/// (sorted by name).
pub fn part_files(paths: &[PathBuf]) -> Result<Vec<PathBuf>, SweepError> {
    let mut out = Vec::new();
    for p in paths {
        if !p.is_dir() {
            out.push(p.clone());
            continue;
        }
        let io = |source| SweepError::Io {
            file: p.display().to_string(),
            source,
        };
        let mut found = Vec::new();
        for entry in std::fs::read_dir(p).map_err(io)? {
            let path = entry.map_err(io)?.path();
            let name = path.file_name().and_then(|n| n.to_str()).unwrap_or("");
            if name.starts_with("sweep-part-") && name.ends_with(".json") {
                found.push(path);
            }
        }
        if found.is_empty() {
            return Err(SweepError::NoParts(p.display().to_string()));
        }
        found.sort();
        out.extend(found);
    }
    Ok(out)
}

/// A grid point's runs taken together.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SweepPoint {
    pub alpha: f64,
    pub samples: usize,
    #[serde(flatten)]
    pub stats: GroupSummary,
}

/// A complete sweep: `sweep.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Merged {
    pub grid: Grid,
    /// Every run, in grid order.
    pub runs: Vec<PartRun>,
    /// One per `(α, M)`, `α`-major.
    pub points: Vec<SweepPoint>,
}

impl Merged {
    /// The merged sweep of `runs` (complete, in grid order) of `grid`.
    fn new(grid: Grid, runs: Vec<PartRun>) -> Self {
        let summaries: Vec<RunSummary> = runs.iter().map(|r| r.summary.clone()).collect();
        let points = groups(&summaries)
            .into_iter()
            .zip(grid.controllers())
            .map(|(stats, c)| SweepPoint {
                alpha: c.spec.mpc.alpha,
                samples: c.spec.samples.unwrap_or(0),
                stats,
            })
            .collect();
        Self { grid, runs, points }
    }
}

/// One row per grid point.
pub fn point_table(points: &[SweepPoint]) -> Table {
    let mut t = Table::new([
        "α",
        "M",
        "completed",
        "failure rate",
        "failed at s [m]",
        "mean lap [s]",
        "best lap [s]",
        "mean top [m/s]",
        "min margin [m]",
        "max |β| [rad]",
    ]);
    let opt = |v: Option<f64>| v.map_or_else(|| "-".to_owned(), |v| format!("{v:.2}"));
    for p in points {
        let g = &p.stats;
        let at: Vec<String> = g.failed_at_s_m.iter().map(|s| format!("{s:.0}")).collect();
        t.push(vec![
            p.alpha.to_string(),
            p.samples.to_string(),
            format!("{}/{}", g.completed, g.runs),
            format!("{:.2}", g.failure_rate),
            if at.is_empty() {
                "-".to_owned()
            } else {
                at.join(", ")
            },
            opt(g.mean_lap_s),
            opt(g.best_lap_s),
            format!("{:.2}", g.mean_top_speed_mps),
            format!("{:.2}", g.min_margin_m),
            format!("{:.3}", g.max_abs_beta_rad),
        ]);
    }
    t
}

/// Merge `parts` (each with the name of its file): they must share one grid and together hold
/// each of its runs exactly once.
pub fn merge(parts: Vec<(String, Part)>) -> Result<Merged, SweepError> {
    let Some((first_name, first)) = parts.first() else {
        return Err(SweepError::NoParts("the arguments".into()));
    };
    let grid = first.grid.clone();
    let first_name = first_name.clone();
    let mut slots: Vec<Option<(String, PartRun)>> = vec![None; grid.len()];
    let mut shards: Vec<Shard> = Vec::new();
    for (name, part) in parts {
        if part.version != PART_VERSION {
            return Err(SweepError::Grid(format!(
                "{name}: part version {} (this ramp reads {PART_VERSION})",
                part.version
            )));
        }
        if let Some(what) = grid.difference(&part.grid) {
            return Err(SweepError::Mismatch {
                file: name,
                first: first_name,
                what,
            });
        }
        shards.push(part.shard);
        for run in part.runs {
            let i = run.index;
            let expected = (i < grid.len()).then(|| grid.point(i));
            let matches = expected.is_some_and(|p| {
                p.alpha == run.alpha
                    && p.samples == run.samples
                    && p.run + 1 == run.summary.run
                    && run.summary.controller == Grid::label(p.alpha, p.samples)
            });
            if !matches {
                let p = expected.unwrap_or(GridPoint {
                    alpha: f64::NAN,
                    samples: 0,
                    run: 0,
                });
                return Err(SweepError::Inconsistent {
                    file: name,
                    index: i,
                    alpha: p.alpha,
                    samples: p.samples,
                    run: p.run + 1,
                });
            }
            if let Some((a, _)) = &slots[i] {
                return Err(SweepError::Duplicate {
                    index: i,
                    a: a.clone(),
                    b: name,
                });
            }
            slots[i] = Some((name.clone(), run));
        }
    }
    let missing: Vec<usize> = (0..slots.len()).filter(|&i| slots[i].is_none()).collect();
    if !missing.is_empty() {
        shards.sort_by_key(|s| (s.count, s.index));
        let shards: Vec<String> = shards.iter().map(Shard::to_string).collect();
        return Err(SweepError::Incomplete {
            missing: missing.len(),
            total: slots.len(),
            first: missing.into_iter().take(5).collect(),
            shards: shards.join(", "),
        });
    }
    let runs = slots.into_iter().flatten().map(|(_, r)| r).collect();
    Ok(Merged::new(grid, runs))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::experiment::PlannedRun;
    use crate::experiment::perturbation::Perturbation;
    use crate::runner::Outcome;

    fn grid() -> Grid {
        Grid {
            scenario: "wet".into(),
            alphas: vec![0.05, 0.1, 0.2, 0.5],
            samples: vec![5, 10],
            runs: 3,
            laps: 1,
            seed: 4,
            rate_hz: 20.0,
            perturbation: PerturbationRange::DEFAULT,
            max_time_s: 60.0,
        }
    }

    /// A part as shard `shard` would write it, with made-up outcomes.
    fn part(g: &Grid, shard: Shard) -> Part {
        let runs = shard
            .indices(g.len())
            .map(|i| {
                let p = g.point(i);
                let summary = RunSummary {
                    scenario: g.scenario.clone(),
                    controller: Grid::label(p.alpha, p.samples),
                    run: p.run + 1,
                    seed: g.seed + p.run as u64,
                    perturbation: Perturbation {
                        initial_speed_offset_mps: 0.0,
                        patch_mu_scale: 1.0,
                    },
                    patch_mu: Some(0.75),
                    outcome: if p.alpha < 0.1 {
                        Outcome::Completed
                    } else {
                        Outcome::SpunOut {
                            s_m: 540.0,
                            t_s: 10.0,
                        }
                    },
                    where_s_m: (p.alpha >= 0.1).then_some(540.0),
                    on_patch: (p.alpha >= 0.1).then_some(true),
                    lap_times_s: vec![22.0 + p.alpha],
                    top_speed_mps: 39.0,
                    min_margin_m: 0.4,
                    max_abs_beta_rad: 0.1,
                    sim_time_s: 30.0,
                    ticks: 600,
                    fresh_ticks: 600,
                    tick_p50_ms: 4.0,
                    tick_p99_ms: 9.0,
                    wall_s: 3.0,
                };
                PartRun {
                    index: i,
                    alpha: p.alpha,
                    samples: p.samples,
                    summary,
                }
            })
            .collect();
        Part {
            version: PART_VERSION,
            grid: g.clone(),
            shard,
            runs,
        }
    }

    fn parts(g: &Grid, n: u32) -> Vec<(String, Part)> {
        (1..=n)
            .map(|k| {
                let s = Shard { index: k, count: n };
                (Part::file_name(s), part(g, s))
            })
            .collect()
    }

    #[test]
    fn shards_cover_the_grid_exactly_once_for_any_count() {
        let len = grid().len();
        for n in [1, 2, 3, 5, 24, 25, 40] {
            let mut seen = vec![0; len];
            for k in 1..=n {
                for i in (Shard { index: k, count: n }).indices(len) {
                    seen[i] += 1;
                }
            }
            assert!(seen.iter().all(|&c| c == 1), "N = {n}: {seen:?}");
        }
    }

    #[test]
    fn grid_points_follow_the_plan_and_runs_keep_their_seed_across_shardings() {
        let g = grid();
        let lap = model::track::OVAL_LAP_M;
        let plan = g.plan(Scenario::resolve("wet", lap).unwrap());
        let runs: Vec<PlannedRun> = plan.runs();
        assert_eq!(runs.len(), g.len());
        for (i, r) in runs.iter().enumerate() {
            let p = g.point(i);
            let c = &plan.controllers[r.controller];
            assert_eq!(c.label, Grid::label(p.alpha, p.samples));
            assert_eq!(
                (c.spec.mpc.alpha, c.spec.samples),
                (p.alpha, Some(p.samples))
            );
            assert_eq!(r.run, p.run);
        }
        // Run 2 of the first point and of the last: the same perturbation; another run: not.
        let d = |i: usize| plan.perturbation.draw(plan.seed, runs[i].run);
        assert_eq!(d(1), d(g.len() - 2));
        assert_ne!(d(0), d(1));
        // The merge of 1, 3 or 7 shards is the same sweep.
        let one = merge(parts(&g, 1)).unwrap();
        assert_eq!(merge(parts(&g, 3)).unwrap(), one);
        assert_eq!(merge(parts(&g, 7)).unwrap(), one);
        assert_eq!(one.points.len(), 8);
        assert_eq!((one.points[0].alpha, one.points[0].samples), (0.05, 5));
        assert_eq!((one.points[3].alpha, one.points[3].samples), (0.1, 10));
        assert_eq!(one.points[0].stats.failure_rate, 0.0);
        assert_eq!(one.points[3].stats.failure_rate, 1.0);
    }

    #[test]
    fn merge_refuses_incomplete_duplicated_and_foreign_parts() {
        let g = grid();
        let mut p = parts(&g, 4);
        p.remove(2);
        let e = merge(p).unwrap_err().to_string();
        assert!(
            e.contains("incomplete") && e.contains("6 of 24") && e.contains("[2, 6,"),
            "{e}"
        );
        assert!(e.contains("1/4, 2/4, 4/4"), "{e}");
        let mut p = parts(&g, 2);
        p.push(p[0].clone());
        let e = merge(p).unwrap_err().to_string();
        assert!(
            e.contains("run 0") && e.contains("sweep-part-1-of-2.json"),
            "{e}"
        );
        let mut other = g.clone();
        other.alphas[3] = 0.4;
        let mut p = parts(&g, 2);
        p[1].1 = part(&other, Shard { index: 2, count: 2 });
        let e = merge(p).unwrap_err().to_string();
        assert!(e.contains("another sweep") && e.contains("α lists"), "{e}");
        let mut p = parts(&g, 2);
        p[1].1.runs[0].alpha = 0.3;
        let e = merge(p).unwrap_err().to_string();
        assert!(e.contains("does not match the grid"), "{e}");
        assert!(merge(Vec::new()).is_err());
    }

    #[test]
    fn shard_strings_are_checked() {
        assert_eq!(
            "2/8".parse::<Shard>().unwrap(),
            Shard { index: 2, count: 8 }
        );
        for bad in ["0/4", "5/4", "2", "a/b", "1/0", "-1/4", ""] {
            let e = bad.parse::<Shard>().unwrap_err().to_string();
            assert!(e.contains("K/N") && e.contains(bad), "{bad}: {e}");
        }
    }

    #[test]
    fn grids_with_more_samples_than_the_tire_sets_are_refused() {
        let mut g = grid();
        g.samples = vec![5, 20];
        let e = g.validate(10).unwrap_err().to_string();
        assert!(e.contains("M = 20") && e.contains("1..=10"), "{e}");
        let mut g = grid();
        g.alphas = vec![0.1, 0.0];
        assert!(g.validate(10).unwrap_err().to_string().contains("α = 0"));
        grid().validate(10).unwrap();
    }

    #[test]
    fn parts_survive_a_round_trip_through_json() {
        let g = grid();
        let p = part(&g, Shard { index: 2, count: 3 });
        let dir = std::env::temp_dir().join(format!("ramp-sweep-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let file = dir.join(Part::file_name(p.shard));
        p.save(&file).unwrap();
        let back = Part::load(&file).unwrap();
        let found = part_files(std::slice::from_ref(&dir)).unwrap();
        std::fs::remove_dir_all(&dir).unwrap();
        assert_eq!(back, p);
        assert_eq!(found, vec![file]);
    }
}
