//! 1 kHz actuator interpolation of the newest plan (DESIGN.md §5).
//!
//! ```text
//! Plan ──set_plan──▶ ┐
//!                    Actuator::step(now, newest state) ──▶ ActuatorCommand (δ, τ_engine, τ_brake,r, τ_brake,f, mode)
//! VehicleState ────▶ ┘
//! ```
//!
//! The library logic of the `actuator_bridge` process, also called in-process by the
//! lock-step simulator: [`Actuator`] dead-reckons `s` between states, interpolates the plan's
//! controls there, splits and clamps them, and watches the plan's age: `Tracking` → `Stale`
//! (still interpolating, flagged) → `Fallback` (the [`SafeStop`]: engine off, braking inside
//! the friction circle and in time for the curves ahead, steering along the reference path,
//! blended from the last plan's), and `NoPlan` before the first plan. Plans that ask for it
//! are tracked with their feedback law ([`feedback`]). It implements
//! [`shared_types::rt::Task`]; nothing in `step` or `set_plan` allocates. See [`Actuator`] for
//! the policies and [`ActuatorSettings`] for the thresholds and their defaults.

mod actuator;
pub mod feedback;
pub mod process;
mod safe_stop;
mod settings;

pub use actuator::{Actuator, ActuatorStats, PlanReject, Tick, control_at};
pub use feedback::plan_feedback_gains;
pub use safe_stop::{
    BUILTIN_MARGIN_M, SafeStop, SafeStopSettings, StopPath, StopPathError, StopPathFileError,
    StopState, StopStep,
};
pub use settings::{ActuatorSettings, SettingsError};
