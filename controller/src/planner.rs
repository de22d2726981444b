//! The controller as the loops see it: a state goes in, the plan in force comes out.
//!
//! [`Planner`] hides the QP backend and the kind of problem (nominal or risk-averse) behind
//! one object-safe trait, so that the lock-step runner and the controller process choose
//! them from configuration at run time.

use std::time::Duration;

use model::NX;

use crate::qp::QpBackend;
use crate::rti::{Plan, Preparation, Rti};

/// A real-time planner: one tick per new state.
pub trait Planner {
    /// One tick from the path state `(r, v, β, ω_r, ΔF_z, e, Δφ, s)` (unwrapped `s`).
    fn tick(&mut self, state: &[f64; NX]) -> &Plan;
    /// The preparation phase for the next tick, `dt` after this one ([`Rti::prepare_at`]):
    /// what it did (nothing, all zero, without a plan to predict from).
    fn prepare(&mut self, dt: Duration) -> Preparation;
    /// The plan in force.
    fn plan(&self) -> &Plan;
    /// Converge the warm start at `state` before the loop starts (up to `iterations`).
    fn prime(&mut self, state: &[f64; NX], iterations: usize) -> &Plan;
    /// Forget the warm start.
    fn reset(&mut self);
    /// The QP backend's name, for reports.
    fn backend_name(&self) -> &'static str;
    /// Number of particles `M` (0 for the nominal MPC).
    fn particles(&self) -> usize;
}

impl<B: QpBackend> Planner for Rti<B> {
    fn tick(&mut self, state: &[f64; NX]) -> &Plan {
        Rti::tick(self, state)
    }

    fn prepare(&mut self, dt: Duration) -> Preparation {
        match self.predict(dt) {
            Some(x) => *self.prepare_at(&x),
            None => Preparation::default(),
        }
    }

    fn plan(&self) -> &Plan {
        Rti::plan(self)
    }

    fn prime(&mut self, state: &[f64; NX], iterations: usize) -> &Plan {
        Rti::prime(self, state, iterations)
    }

    fn reset(&mut self) {
        Rti::reset(self)
    }

    fn backend_name(&self) -> &'static str {
        Rti::backend_name(self)
    }

    fn particles(&self) -> usize {
        self.ocp().dims().particles
    }
}
