//! State-estimate intake: INS samples to path-relative vehicle states (DESIGN.md §5).
//!
//! ```text
//! InsSample ──▶ Estimator::step ──▶ VehicleState (r, v, β, ω_r, ΔF_z, e, Δφ, s) + validity
//! ```
//!
//! The library logic of the `estimator_bridge` process, also called in-process by the
//! lock-step simulator: [`Estimator`] converts one sample at a time against the reference
//! racing line (the [`Path`](model::Path) the MPC's `(s, e, Δφ)` are relative to), rejects
//! samples that are non-finite, out of order, implausible or jumping, keeps `s` unwrapped over
//! laps, and flags staleness. It implements [`shared_types::rt::Task`]; nothing in `step`
//! allocates. See [`Estimator`] for the policies and [`EstimatorSettings`] for the limits and
//! their defaults. [`process`] holds the loop of the `estimator_bridge` process over iceoryx2
//! (`src/main.rs` is its binary).

mod estimator;
pub mod process;
mod settings;

pub use estimator::{Estimator, EstimatorStats, Quantity, REQUIRED_GROUPS, Reject};
pub use settings::{EstimatorSettings, LoadTransferSource, SettingsError};
