//! The plans' feedback law: `u = ū(s) − K(s) (x − x̄(s))`.
//!
//! The risk-averse MPC plans its particles under this law (paper eq. 7): each particle's
//! controls are the nominal plan's plus LQR feedback on its deviation from the nominal
//! states. The plan is safe for the particles *because* of that feedback, so the car runs it
//! too between plans (at 1 kHz), instead of the plan's controls alone. Plans ask for it with
//! [`plan_flags::FEEDBACK`](shared_types::plan_flags::FEEDBACK); the nominal MPC's plans do
//! not (the paper tracks them by replanning alone).
//!
//! The gains are the periodic LQR of `θ̄` along the reference lap, with the risk-averse MPC's
//! LQR settings (its wheel-speed gain floor included: the LQR's own rear-torque gain on `ω_r`
//! is negative, docs/mpc.md "Closed loop" item 7), computed once at start-up.

use controller::lqr::{self, GainSchedule, LqrError};
use controller::reference::Reference;
use controller::spec::{ControllerKind, ControllerSpec};
use model::{TireParams, Vehicle};
use shared_types::{CONTROL_DIM, Plan, STATE_DIM};

/// Regulated states `(r, v, β, ω_r, ΔF_z, e, Δφ)` [rad/s, m/s, rad, rad/s, N, m, rad]: the
/// plan's states without the time.
pub const FEEDBACK_STATES: usize = STATE_DIM - 1;

/// The gains of the plans' feedback law for a car with `vehicle` on `theta`, along the lap of
/// `reference`. Takes a few hundred milliseconds: call it at start-up.
///
/// # Errors
///
/// The LQR's, if the reference's linear model has no stabilizing periodic solution.
pub fn plan_feedback_gains(
    vehicle: &Vehicle,
    reference: &Reference,
    theta: &TireParams,
) -> Result<GainSchedule, LqrError> {
    let settings = ControllerSpec::new(ControllerKind::RiskAverse).lqr;
    lqr::gain_schedule(vehicle, reference, theta, &settings)
}

/// The feedback term `−K(s) (x − x̄(s))` for the car's regulated states `x` at arc length `s`
/// (m) on `plan` (validated).
pub fn correction(
    gains: &GainSchedule,
    plan: &Plan,
    s: f64,
    x: &[f64; FEEDBACK_STATES],
) -> [f64; CONTROL_DIM] {
    let planned = state_at(plan, s);
    let k = gains.gain_at(s);
    core::array::from_fn(|i| {
        -(0..FEEDBACK_STATES)
            .map(|j| k[(i, j)] * (x[j] - planned[j]))
            .sum::<f64>()
    })
}

/// The predicted states of `plan` at arc length `s` (m), interpolated linearly between the
/// nodes and held beyond the ends, as [`control_at`](crate::control_at) does the controls.
pub fn state_at(plan: &Plan, s: f64) -> [f64; STATE_DIM] {
    crate::actuator::row_at(plan, &plan.states, s)
}
