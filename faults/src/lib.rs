//! The fault model of ramp: what can go wrong between the INS, the estimator, the controller
//! and the actuator ([`FaultPlan`], TOML-able), how a run injects it ([`Injector`]), and what a
//! faulted run measured ([`FaultReport`]). The lock-step runner (`closed_loop`) and the
//! real-time processes (`controller`, `estimator_bridge`) share it, so that a plan means the
//! same in both (docs/faults.md).
//!
//! **Controller faults** act on the planner's ticks: a dropped tick computes and publishes
//! nothing (the actuator's plan ages); a burst drops every tick of a window; a kill stops the
//! controller from a time on and an optional restart brings it back cold (warm start
//! forgotten, primed again on the first valid state); a stall makes one tick's plan arrive
//! `delay_ms` late, the controller busy (no ticks) until then.
//!
//! **Estimator faults** act on the INS samples before the estimator: dropouts (no sample),
//! NaN fields (one field per sample, in turn), garbage (every field random bits), position
//! jumps (`(x, y)` offset) and out-of-order stamps (a replay of a sample older than the
//! newest delivered one).
//!
//! A window starts at a time, at the first crossing of a centerline position, or at the first
//! crossing after a time ([`At`]); windows are resolved while the run goes.

pub mod injector;
pub mod plan;
pub mod report;

pub use injector::{Injector, InsFate, ProcessFaults, TickFate};
pub use plan::{
    At, Burst, ControllerFaults, FaultError, FaultPlan, InsFault, InsFaultKind, Kill, LoadError,
    Stall,
};
pub use report::FaultReport;
