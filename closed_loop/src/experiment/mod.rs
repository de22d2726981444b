//! Experiments: a plan of independent closed-loop runs (scenario × controller × run index),
//! executed across the local cores (rayon; `RAYON_NUM_THREADS` caps the threads), with a
//! summary per run and per scenario and controller ([`summary`]).
//!
//! Runs are deterministic: run `k` of a plan gets the perturbation and INS seed of
//! `(seed, k)` whatever else the plan holds and however it is split ([`sweep`]), and the
//! runner's compute delay is fixed.

pub mod perturbation;
pub mod summary;
pub mod sweep;
pub mod table;

use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Instant;

use controller::reference::{Reference, ReferenceFile, ReferenceFileError};
use controller::settings::MpcSettings;
use controller::spec::{self, BuildError, ControllerKind, ControllerSpec};
use model::scenario::Scenario;
use model::{ConfigError, TireSets, VehicleConfig};
use rayon::prelude::*;

use crate::runner::{ComputeDelay, RunError, RunSpec, TraceSample, World, run};

pub use perturbation::{Perturbation, PerturbationRange};
pub use summary::{ControllerInfo, GroupSummary, RunSummary, Summary};
pub use table::Table;

/// The racing line every experiment plans against (compiled in).
pub const REFERENCE_NAME: &str = "config/reference/racing_line.json";

/// A controller of an experiment: what to build and how fast it ticks.
#[derive(Clone, Debug, PartialEq)]
pub struct ControllerConfig {
    /// Its name in tables and plots (unique within a plan).
    pub label: String,
    pub spec: ControllerSpec,
    /// Tick rate \[Hz\].
    pub rate_hz: f64,
}

impl ControllerConfig {
    /// The paper's controller `kind` with ramp's defaults for it ([`ControllerSpec::new`]: the
    /// risk-averse MPC's include the changes that reproduce the paper's result) at the
    /// paper's rate, labelled by its name.
    pub fn paper(kind: ControllerKind) -> Self {
        Self {
            label: kind.name().to_owned(),
            spec: ControllerSpec::new(kind),
            rate_hz: kind.default_rate_hz(),
        }
    }
}

/// What to run: every scenario × controller × run index.
#[derive(Clone, Debug)]
pub struct Plan {
    pub scenarios: Vec<Scenario>,
    pub controllers: Vec<ControllerConfig>,
    /// Runs per scenario and controller.
    pub runs: u32,
    /// Flying laps per run.
    pub laps: u32,
    /// Base seed of the perturbations and the INS noise.
    pub seed: u64,
    pub perturbation: PerturbationRange,
    /// Trace sample period \[ms\] (0: no traces).
    pub trace_every_ms: u32,
    /// Simulated-time limit of a run \[s\]; a run still going then ends as timed out.
    pub max_time_s: f64,
    /// When a tick's plan reaches the actuator (default: a fixed 5 ms, deterministic).
    pub compute_delay: ComputeDelay,
}

/// One run of a plan, by index into its scenarios and controllers.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct PlannedRun {
    pub scenario: usize,
    pub controller: usize,
    /// Run index, from 0.
    pub run: u32,
}

impl Plan {
    /// `runs` runs of `laps` flying laps of each controller on each scenario, perturbed as
    /// [`PerturbationRange::DEFAULT`], traced every 10 ms.
    pub fn new(
        scenarios: Vec<Scenario>,
        controllers: Vec<ControllerConfig>,
        runs: u32,
        laps: u32,
        seed: u64,
    ) -> Self {
        Self {
            scenarios,
            controllers,
            runs,
            laps,
            seed,
            perturbation: PerturbationRange::DEFAULT,
            trace_every_ms: 10,
            max_time_s: Self::default_max_time_s(laps),
            compute_delay: ComputeDelay::Fixed(5_000_000),
        }
    }

    /// The default time limit for `laps` flying laps \[s\]: 30 s plus 45 s a lap. An out-lap
    /// and a flying lap take about 34 s; a car at half the racing pace is as good as stopped.
    pub fn default_max_time_s(laps: u32) -> f64 {
        30.0 + 45.0 * laps as f64
    }

    /// Every run, scenario-major, then controller, then run index.
    pub fn runs(&self) -> Vec<PlannedRun> {
        let mut out = Vec::with_capacity(self.len());
        for scenario in 0..self.scenarios.len() {
            for controller in 0..self.controllers.len() {
                out.extend((0..self.runs).map(|run| PlannedRun {
                    scenario,
                    controller,
                    run,
                }));
            }
        }
        out
    }

    /// The number of runs.
    pub fn len(&self) -> usize {
        self.scenarios.len() * self.controllers.len() * self.runs as usize
    }

    /// Whether the plan holds no runs.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Check the plan before anything runs; the error names the bad part.
    pub fn validate(&self) -> Result<(), ExperimentError> {
        let bad = |m: String| Err(ExperimentError::Plan(m));
        if self.scenarios.is_empty() || self.controllers.is_empty() {
            return bad("needs at least one scenario and one controller".into());
        }
        if self.runs == 0 || self.laps == 0 {
            return bad("needs at least one run and one lap".into());
        }
        if !self.perturbation.is_valid() {
            return bad("the perturbation ranges must be finite, ≥ 0 and μ's below 100 %".into());
        }
        if !(self.max_time_s.is_finite() && self.max_time_s > 0.0) {
            return bad(format!(
                "the time limit must be positive, got {} s",
                self.max_time_s
            ));
        }
        for (i, c) in self.controllers.iter().enumerate() {
            if !(c.rate_hz.is_finite() && c.rate_hz > 0.0 && c.rate_hz <= 1000.0) {
                return bad(format!(
                    "controller {}: rate must be in (0, 1000] Hz, got {}",
                    c.label, c.rate_hz
                ));
            }
            let period_ns = (1e9 / c.rate_hz).round() as u64;
            if !period_ns.is_multiple_of(1_000_000) {
                return bad(format!(
                    "controller {}: {} Hz is not a whole number of milliseconds per tick",
                    c.label, c.rate_hz
                ));
            }
            if self.controllers[..i].iter().any(|d| d.label == c.label) {
                return bad(format!("controller label `{}` appears twice", c.label));
            }
        }
        Ok(())
    }
}

/// A finished run: its summary and its trace (empty unless the plan traces).
#[derive(Clone, Debug)]
pub struct Record {
    pub summary: RunSummary,
    pub trace: Vec<TraceSample>,
}

/// Where an experiment stands, after each finished run.
#[derive(Clone, Copy, Debug)]
pub struct Progress<'a> {
    /// Runs finished so far, this one included.
    pub done: usize,
    pub total: usize,
    pub summary: &'a RunSummary,
}

/// Why an experiment could not run.
#[derive(Debug, thiserror::Error)]
pub enum ExperimentError {
    #[error("experiment plan: {0}")]
    Plan(String),
    #[error("reference {REFERENCE_NAME}: {0}")]
    Reference(#[from] ReferenceFileError),
    #[error("{what}: building the controller: {source}")]
    Build { what: String, source: BuildError },
    #[error("{what}: perturbing the scenario: {source}")]
    Scenario { what: String, source: ConfigError },
    #[error("{what}: {source}")]
    Run { what: String, source: RunError },
}

/// What every run shares: the vehicle, the tire sets, the world and the reference file.
#[derive(Clone, Debug)]
pub struct Lab {
    pub vehicle: VehicleConfig,
    pub tires: TireSets,
    pub world: World,
    file: ReferenceFile,
}

impl Lab {
    /// The shipped tire sets, the oval and the shipped racing line, with `vehicle`.
    pub fn builtin(vehicle: VehicleConfig) -> Result<Self, ExperimentError> {
        let tires = TireSets::builtin();
        let file = ReferenceFile::builtin();
        let reference = file.reference(REFERENCE_NAME, MpcSettings::default().planning_margin_m)?;
        let world = World::new(
            vehicle,
            tires.nominal,
            reference,
            file.path(REFERENCE_NAME)?,
        );
        Ok(Self {
            vehicle,
            tires,
            world,
            file,
        })
    }

    /// The racing line as the MPC sees it, its bounds `margin_m` \[m\] inside the track edges.
    pub fn reference(&self, margin_m: f64) -> Result<Reference, ExperimentError> {
        Ok(self.file.reference(REFERENCE_NAME, margin_m)?)
    }

    /// Run one planned run: build its controller afresh, perturb its scenario, race.
    pub fn run_one(&self, plan: &Plan, planned: PlannedRun) -> Result<Record, ExperimentError> {
        let scenario = &plan.scenarios[planned.scenario];
        let config = &plan.controllers[planned.controller];
        let what = format!(
            "{} on {}, run {}",
            config.label,
            scenario.name,
            planned.run + 1
        );
        let lap = self.world.track.lap_length();
        let perturbation = plan.perturbation.draw(plan.seed, planned.run);
        let perturbed = scenario
            .with_patch_mu_scale(perturbation.patch_mu_scale, lap)
            .map_err(|source| ExperimentError::Scenario {
                what: what.clone(),
                source,
            })?;
        let reference = self.reference(config.spec.mpc.planning_margin_m)?;
        let mut planner = spec::build(&config.spec, &self.vehicle, &self.tires, &reference)
            .map_err(|source| ExperimentError::Build {
                what: what.clone(),
                source,
            })?;
        let patch_mu = perturbed.patches.first().map(|p| p.theta.mu_f);
        let mut run_spec = RunSpec::new(perturbed, plan.laps, config.rate_hz);
        run_spec.initial_speed_offset_mps = perturbation.initial_speed_offset_mps;
        run_spec.seed = plan.seed.wrapping_add(planned.run as u64);
        run_spec.trace_every_ms = plan.trace_every_ms;
        run_spec.max_time_s = plan.max_time_s;
        run_spec.compute_delay = plan.compute_delay;
        let wall = Instant::now();
        let mut result = run(&self.world, &run_spec, planner.as_mut())
            .map_err(|source| ExperimentError::Run { what, source })?;
        let trace = std::mem::take(&mut result.trace);
        let summary = RunSummary::new(
            &result,
            summary::RunIdentity {
                scenario: &scenario.name,
                controller: &config.label,
                run: planned.run + 1,
                seed: run_spec.seed,
                perturbation,
                patch_mu,
            },
            &run_spec.scenario,
            lap,
            wall.elapsed().as_secs_f64(),
        );
        Ok(Record { summary, trace })
    }

    /// Run `runs` of `plan` in parallel, calling `progress` as each one finishes (in any
    /// order); the records come back in the order of `runs`. The first error ends it.
    pub fn execute(
        &self,
        plan: &Plan,
        runs: &[PlannedRun],
        progress: &(dyn Fn(Progress<'_>) + Sync),
    ) -> Result<Vec<Record>, ExperimentError> {
        plan.validate()?;
        let done = AtomicUsize::new(0);
        runs.par_iter()
            .map(|&r| {
                let record = self.run_one(plan, r)?;
                progress(Progress {
                    done: done.fetch_add(1, Ordering::Relaxed) + 1,
                    total: runs.len(),
                    summary: &record.summary,
                });
                Ok(record)
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn plan() -> Plan {
        let lap = model::track::OVAL_LAP_M;
        let dry = Scenario::resolve("dry", lap).unwrap();
        let wet = Scenario::resolve("wet", lap).unwrap();
        Plan::new(
            vec![dry, wet],
            ControllerKind::ALL
                .into_iter()
                .map(ControllerConfig::paper)
                .collect(),
            3,
            2,
            0,
        )
    }

    #[test]
    fn plans_list_every_run_once_in_order() {
        let p = plan();
        let runs = p.runs();
        assert_eq!(runs.len(), 18);
        assert_eq!(runs.len(), p.len());
        assert_eq!(
            runs[4],
            PlannedRun {
                scenario: 0,
                controller: 1,
                run: 1
            }
        );
        let mut sorted = runs.clone();
        sorted.dedup();
        assert_eq!(sorted.len(), 18);
        p.validate().unwrap();
    }

    #[test]
    fn bad_plans_are_refused_with_the_reason() {
        let mut p = plan();
        p.controllers[1].rate_hz = 30.0;
        let e = p.validate().unwrap_err().to_string();
        assert!(
            e.contains("nominal-low-mu") && e.contains("milliseconds"),
            "{e}"
        );
        let mut p = plan();
        p.controllers[2].label = "nominal".into();
        let e = p.validate().unwrap_err().to_string();
        assert!(e.contains("twice"), "{e}");
        let mut p = plan();
        p.runs = 0;
        assert!(p.validate().unwrap_err().to_string().contains("one run"));
    }
}
