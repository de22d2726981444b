//! What a faulted run measured.

use serde::Serialize;

/// What a faulted run measured (times \[s\] on the run's clock: simulated time in the lock-step
/// runner, time since the first input in a process). The processes fill in only their
/// injector's counters; the actuator's side (stale, fallback, recovery) is the runner's.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct FaultReport {
    /// When the first fault began (random and periodic drops begin at 0).
    pub fault_start_s: Option<f64>,
    /// When the last fault window ended; `None` if a fault never ended (random drops, a kill
    /// without restart) or none began.
    pub fault_end_s: Option<f64>,
    /// From the fault's start to the actuator's first `Fallback` step after it \[s\].
    pub time_to_fallback_s: Option<f64>,
    /// From the fault's end to the first `Tracking` step at or after it \[s\] (0 if the actuator
    /// never left `Tracking`).
    pub time_to_recover_s: Option<f64>,
    /// Whether the actuator was ever `Stale` or `Fallback` after the fault began.
    pub went_stale: bool,
    pub went_fallback: bool,
    /// Controller ticks lost to drops, bursts and the kill.
    pub ticks_dropped: u64,
    /// Ticks skipped while a stalled tick was still computing.
    pub ticks_busy: u64,
    /// Cold restarts of the controller.
    pub restarts: u32,
    /// INS samples withheld, and altered.
    pub ins_dropped: u64,
    pub ins_corrupted: u64,
    /// Samples the estimator rejected (any reason).
    pub states_rejected: u64,
    /// Altered samples the estimator accepted.
    pub corrupted_accepted: u64,
    /// Ticks that planned from a state made of altered data or not flagged `Valid` (must be 0).
    pub plans_from_invalid: u64,
    /// Ticks the planner itself held for an implausible state (`HeldInvalidState`).
    pub planner_held_invalid: u64,
    /// Speed at the end of the run [m/s].
    pub final_speed_mps: f64,
}
