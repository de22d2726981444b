//! The commands, one module per command group.
//!
//! # Adding a command
//! 1. Write `cmd/<name>.rs` with a clap `Args` struct (doc comments become the help text) and
//!    `pub fn run(args: Args) -> anyhow::Result<()>`. A group of subcommands (like `model`) is a
//!    directory `cmd/<name>/` whose `mod.rs` holds a `Subcommand` enum with its own `run`.
//! 2. Add `pub mod <name>;` and a variant to [`Command`] below, with its arm in
//!    [`Command::run`].
//!
//! Reuse the shared flags in [`args`] (`--vehicle FILE`, `--out DIR`, …) with
//! `#[command(flatten)]` so that every command spells them the same way, and [`crate::plot`]
//! for figures. Print results to stdout, diagnostics to stderr; return an error (with
//! `anyhow::Context` naming what was being done) for a non-zero exit.

pub mod analyze;
pub mod args;
pub mod bench;
pub mod demo;
pub mod experiment;
pub mod faults;
pub mod model;
pub mod race;
pub mod racing_line;
pub mod stack;
pub mod sweep;
pub mod tire_curves;
pub mod track;

use clap::Subcommand;

/// The top-level commands of `ramp`.
#[derive(Debug, Subcommand)]
pub enum Command {
    /// Evaluate the vehicle model: tire forces and state derivatives.
    #[command(subcommand)]
    Model(model::Command),
    /// Plot the front lateral tire force over slip angle for several θ (paper Fig. 3).
    TireCurves(tire_curves::Args),
    /// Draw the oval track, its edges and a scenario's friction patches.
    Track(track::Args),
    /// Compute the offline minimum-time racing line and write the reference file.
    RacingLine(racing_line::Args),
    /// Tick latency of a controller over a closed-loop lap (p50/p99/max, by stage).
    Bench(bench::Args),
    /// Closed-loop runs of a controller on a scenario in the lock-step simulator.
    Race(race::Args),
    /// The paper's experiment: every controller on the dry and the wet oval, with plots and
    /// a summary table.
    Demo(demo::Args),
    /// Lap time and failure rate of the risk-averse MPC against α and M, sharded and merged.
    Sweep(sweep::Args),
    /// The real-time stack: plant, estimator, controller and actuator as processes over
    /// iceoryx2, in real time, with latency reports.
    Stack(stack::Args),
    /// The trajectory analysis of paper §V: OCP against RA-OCP from a state before a turn,
    /// with every solution's closed-loop particles under the Table I samples (Figs. 4–5).
    Analyze(analyze::Args),
    /// The standard fault matrix: dropped ticks, bursts, a killed and restarted controller,
    /// bad INS samples, a silent estimator; outcome, margin, |β|, fallback and recovery.
    Faults(faults::Args),
}

impl Command {
    /// Run the chosen command.
    pub fn run(self) -> anyhow::Result<()> {
        match self {
            Self::Model(c) => c.run(),
            Self::TireCurves(a) => tire_curves::run(a),
            Self::Track(a) => track::run(a),
            Self::RacingLine(a) => racing_line::run(a),
            Self::Bench(a) => bench::run_cmd(a),
            Self::Race(a) => race::run_cmd(a),
            Self::Demo(a) => demo::run(a),
            Self::Sweep(a) => sweep::run(a),
            Self::Stack(a) => stack::run_cmd(a),
            Self::Analyze(a) => analyze::run(a),
            Self::Faults(a) => faults::run_cmd(a),
        }
    }
}
