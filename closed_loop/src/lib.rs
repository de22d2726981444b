//! The lock-step closed loop of ramp (paper §VI in simulation): the plant, its INS, the
//! estimator, a controller and the actuator interpolator on one simulated clock, and the
//! controllers of the experiments.

pub mod experiment;
pub mod fault_matrix;
pub mod faults;
pub mod metrics;
pub mod runner;
pub mod shadow;

/// The controllers of the experiments; they live in `controller::spec` so that the controller
/// process builds them the same way.
pub use controller::spec as controllers;
pub use controller::spec::{BackendKind, ControllerKind, ControllerSpec};
pub use faults::{FaultPlan, FaultReport};
pub use runner::{
    ComputeDelay, ErrorPercentiles, Outcome, Percentiles, RunError, RunResult, RunSpec, StageStats,
    TickRecord, TickStats, TraceSample, World, run, run_with_faults,
};
