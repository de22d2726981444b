//! The lock-step closed loop of ramp (paper §VI in simulation): the plant, its INS, the
//! estimator, a controller and the actuator interpolator on one simulated clock, and the
//! controllers of the experiments.

pub mod runner;

/// The controllers of the experiments; they live in `controller::spec` so that the controller
/// process builds them the same way.
pub use controller::spec as controllers;
pub use controller::spec::{BackendKind, ControllerKind, ControllerSpec};
pub use runner::{
    ComputeDelay, Outcome, Percentiles, RunResult, RunSpec, StageStats, TickStats, World, run,
};
