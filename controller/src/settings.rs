//! Settings of the MPC with their defaults and validation.

use model::{NU, NX};

use crate::ocp::{OcpSettings, Weights};
use crate::qp::InitialNode;

/// Why settings are unusable. `Copy`, with the offending field named.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
pub enum SettingsError {
    #[error("MPC setting `{field}` {problem}")]
    Invalid {
        field: &'static str,
        problem: &'static str,
    },
}

/// The MPC's problem settings (paper §III–IV; DESIGN.md §4).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MpcSettings {
    /// Horizon `N` (intervals).
    pub horizon: usize,
    /// Path-progress step `Δs` \[m\].
    pub ds_m: f64,
    /// Cost weights `Q, R, W` and the time weight.
    pub weights: Weights,
    /// Proximal weight on the scaled QP step.
    pub proximal: f64,
    /// How far inside the track edges the MPC plans \[m\].
    pub planning_margin_m: f64,
    /// CVaR level `α` of the risk-averse MPC.
    pub alpha: f64,
    /// Cost [s per m] of violating the CVaR constraint (elastic slack); 0 makes it hard.
    pub cvar_slack_weight: f64,
    /// Cost [s per m] of the nominal plan leaving the planning bounds (elastic slack, per
    /// node); 0 makes the bounds hard.
    pub track_slack_weight: f64,
}

impl Default for MpcSettings {
    /// Paper values where it gives them (N = 32, Δs = 3 m, α = 0.1); weights small against
    /// the time cost, as the paper asks, and tuned in docs/tuning.md.
    fn default() -> Self {
        Self {
            horizon: 32,
            ds_m: 3.0,
            weights: Weights {
                // (r, v, β, ω_r, ΔF_z, e, Δφ, t): speed and sideslip keep the plan near the
                // racing line's adhering solution (DESIGN.md §3–4).
                q: [0.0, 2e-3, 1.0, 0.0, 0.0, 1e-3, 1e-2, 0.0],
                r: [1e-2, 1e-9, 1e-9],
                w: [4.0, 1e-8, 1e-8],
                time: 1.0,
            },
            proximal: 1e-3,
            planning_margin_m: 0.5,
            alpha: 0.1,
            // A metre of CVaR excess costs far more than any lap time it could buy, so the
            // slack is zero whenever the constraint can be met (exact penalty); when it
            // cannot, the QP still has a solution: the least risky plan.
            cvar_slack_weight: 100.0,
            // Soft track bounds: a plan from a state outside the planning bounds (the car
            // pushed wide) still exists and steers back at once, instead of an infeasible QP.
            track_slack_weight: 100.0,
        }
    }
}

impl MpcSettings {
    /// Check every value.
    pub fn validate(&self) -> Result<(), SettingsError> {
        let bad = |field, problem| Err(SettingsError::Invalid { field, problem });
        if !(1..=shared_horizon_max()).contains(&self.horizon) {
            return bad("horizon", "must be in 1..=64");
        }
        if !(self.ds_m.is_finite() && self.ds_m > 0.0) {
            return bad("ds_m", "must be positive");
        }
        let w = &self.weights;
        let weights_ok =
            w.q.iter()
                .chain(&w.r)
                .chain(&w.w)
                .all(|v| v.is_finite() && *v >= 0.0);
        if !weights_ok {
            return bad("weights", "must be finite and non-negative");
        }
        if !(w.time.is_finite() && w.time > 0.0) {
            return bad("weights.time", "must be positive");
        }
        if !(self.proximal.is_finite() && self.proximal >= 0.0) {
            return bad("proximal", "must be finite and non-negative");
        }
        if !(self.planning_margin_m.is_finite() && self.planning_margin_m >= 0.0) {
            return bad("planning_margin_m", "must be finite and non-negative");
        }
        if !(self.alpha > 0.0 && self.alpha <= 1.0) {
            return bad("alpha", "must be in (0, 1]");
        }
        if !(self.cvar_slack_weight.is_finite() && self.cvar_slack_weight >= 0.0) {
            return bad("cvar_slack_weight", "must be finite and non-negative");
        }
        if !(self.track_slack_weight.is_finite() && self.track_slack_weight >= 0.0) {
            return bad("track_slack_weight", "must be finite and non-negative");
        }
        Ok(())
    }

    /// The assembler's settings for the MPC (fixed node 0, no adhesion rows).
    pub fn ocp(&self) -> OcpSettings {
        OcpSettings {
            horizon: self.horizon,
            ds_m: self.ds_m,
            weights: self.weights,
            proximal: self.proximal,
            adhesion: false,
            initial: InitialNode::Fixed,
            alpha: self.alpha,
            cvar_slack_weight: self.cvar_slack_weight,
            track_slack_weight: self.track_slack_weight,
        }
    }
}

/// The longest horizon a plan message carries.
const fn shared_horizon_max() -> usize {
    64
}

// The state and control orders the weights refer to.
const _: () = assert!(NX == 8 && NU == 3);
