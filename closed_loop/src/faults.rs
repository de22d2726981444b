//! Fault injection for the lock-step runner: the fault model of the `faults` crate (shared
//! with the real-time processes), re-exported so that `closed_loop::faults::FaultPlan` and the
//! rest keep their paths.

pub use ::faults::{
    At, Burst, ControllerFaults, FaultError, FaultPlan, FaultReport, Injector, InsFate, InsFault,
    InsFaultKind, Kill, LoadError, Stall, TickFate,
};
