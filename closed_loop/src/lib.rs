//! The lock-step closed loop of ramp (paper §VI in simulation): the plant, its INS, the
//! estimator, a controller and the actuator interpolator on one simulated clock, and the
//! controllers of the experiments.

pub mod controllers;
pub mod runner;

pub use controllers::{BackendKind, ControllerKind, ControllerSpec};
pub use runner::{
    ComputeDelay, Outcome, Percentiles, RunResult, RunSpec, StageStats, TickStats, World, run,
};
