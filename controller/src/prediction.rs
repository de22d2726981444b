//! Where the car will be at the next tick: the plan in force run forward under its feedback
//! law on the nominal model.
//!
//! The preparation phase of the real-time iteration works at the state the next tick is
//! predicted to start from ([`crate::rti::Rti::prepare_at`]). Reading that state off the plan's
//! own nominal states assumes the car follows them. After a short SQP step it cannot: the
//! plan's first interval still carries a defect (`x̄₁ ≠ f(x̄₀, ū₀)`), and the car, tracking
//! `x̄(s)` with `u = ū(s) − K(s) (x − x̄(s))` as the actuator does
//! (`actuator_bridge::feedback`), ends up where the dynamics take it, not where the plan
//! says. [`tracked_state`] simulates that law instead.

use model::vehicle::ix;
use model::{NU, NX};

use crate::lqr::GainSchedule;
use crate::ocp::Ocp;
use crate::reference::Reference;
use crate::rti::Plan;

/// RK4 step \[s\]: the plant's and the actuator's 1 ms. The rear wheel's slip mode is stiff,
/// and much longer steps along the path make the wheel speed, and with it everything,
/// wrong.
const STEP_S: f64 = 1e-3;

/// Most RK4 steps of one prediction (1 s).
const MAX_STEPS: usize = 1000;

/// The state `dt` \[s\] after the path state `x0` (time entry 0) at path position `s0` \[m\], of
/// a car that runs `plan` under the feedback law `u = ū(s) − K(s) (x − x̄(s))` of `gains`,
/// clamped to the actuator limits and held over each 1 ms step as the actuator holds its
/// command, on `ocp`'s nominal model (tire parameters `θ̄`): RK4 along the path, each step
/// the path length of 1 ms at the step's start, the last step cut at `dt`. The 8th entry of
/// the result is the path position \[m\], as the planners' states have it. `None` for a
/// negative or NaN `dt`, and when the simulation leaves the model's range or does not reach
/// `dt` within 1000 steps.
pub fn tracked_state(
    ocp: &Ocp,
    reference: &Reference,
    plan: &Plan,
    gains: &GainSchedule,
    x0: &[f64; NX],
    s0: f64,
    dt: f64,
) -> Option<[f64; NX]> {
    if dt == 0.0 {
        let mut at = *x0;
        at[ix::T] = s0;
        return Some(at);
    }
    if !(dt.is_finite() && dt > 0.0) {
        return None;
    }
    let mut x = *x0;
    x[ix::T] = 0.0;
    let mut s = s0;
    for _ in 0..MAX_STEPS {
        let u = tracked_control(ocp, plan, gains, &x, s);
        let f = |x: &[f64; NX], s: f64| ocp.nominal_path_derivative(x, &u, reference, s);
        let add = |x: &[f64; NX], d: &[f64; NX], w: f64| -> [f64; NX] {
            std::array::from_fn(|r| x[r] + w * d[r])
        };
        let k1 = f(&x, s);
        // `x'[T]` is `dt/ds`: the path length of one step
        let h = STEP_S / k1[ix::T];
        if !(h > 0.0 && h.is_finite()) {
            return None;
        }
        let k2 = f(&add(&x, &k1, 0.5 * h), s + 0.5 * h);
        let k3 = f(&add(&x, &k2, 0.5 * h), s + 0.5 * h);
        let k4 = f(&add(&x, &k3, h), s + h);
        let next: [f64; NX] =
            std::array::from_fn(|r| x[r] + h / 6.0 * (k1[r] + 2.0 * (k2[r] + k3[r]) + k4[r]));
        // time runs forward: a finite, growing time state
        let moved = next[ix::T].is_finite() && next[ix::T] > x[ix::T];
        if !(moved && crate::ocp::particle_in_model_range(&next)) {
            return None;
        }
        if next[ix::T] >= dt {
            // the step that passes `dt`, cut there by linear interpolation in time
            let w = (dt - x[ix::T]) / (next[ix::T] - x[ix::T]);
            let mut out: [f64; NX] = std::array::from_fn(|r| x[r] * (1.0 - w) + next[r] * w);
            out[ix::T] = s + w * h;
            return out.iter().all(|v| v.is_finite()).then_some(out);
        }
        x = next;
        s += h;
    }
    None
}

/// The control the actuator applies at path position `s` \[m\] in state `x`: the plan's
/// controls interpolated at `s` plus `−K(s) (x − x̄(s))`, clamped to the actuator limits.
fn tracked_control(
    ocp: &Ocp,
    plan: &Plan,
    gains: &GainSchedule,
    x: &[f64; NX],
    s: f64,
) -> [f64; NU] {
    let planned = plan.state_at(s);
    let k = gains.gain_at(s);
    let mut u = plan.control_at(s);
    for (r, ur) in u.iter_mut().enumerate() {
        // the time is not fed back
        for c in 0..ix::T {
            *ur -= k[(r, c)] * (x[c] - planned[c]);
        }
    }
    ocp.limits().clamp(u)
}
