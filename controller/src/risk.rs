//! The risk-averse MPC (paper §IV): the real-time iteration over the nominal chain and `M`
//! particle chains, with each particle's LQR gains installed for the horizon before the tick.
//!
//! The RA-OCP itself is the shared assembler of [`crate::ocp`] with `M ≥ 1`; this module only
//! adds what the particles need at run time: their feedback gains along the current horizon,
//! precomputed along the lap ([`crate::lqr`]).

use std::time::Duration;

use model::NX;
use model::vehicle::ix;

use crate::lqr::{self, GainSchedule};
use crate::planner::Planner;
use crate::qp::QpBackend;
use crate::rti::{Plan, Preparation, Rti};

/// The risk-averse planner: the RTI over `1 + M` chains plus the gain schedules.
pub struct RiskAverse<B: QpBackend> {
    rti: Rti<B>,
    schedules: Vec<GainSchedule>,
    /// The plans' feedback law `K(s)` (the LQR of `θ̄`), when the preparation predicts the
    /// next tick's state by running the plan under it ([`Rti::predict_tracked`]).
    tracking: Option<GainSchedule>,
}

/// Why the risk-averse planner could not be built.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
pub enum RiskSetupError {
    #[error("{schedules} gain schedules for {particles} particles")]
    ParticleCount { particles: usize, schedules: usize },
}

impl<B: QpBackend> RiskAverse<B> {
    /// Wrap `rti` (built with `1 + M` tire parameter sets) with one schedule per particle.
    pub fn new(rti: Rti<B>, schedules: Vec<GainSchedule>) -> Result<Self, RiskSetupError> {
        let particles = rti.ocp().dims().particles;
        if schedules.len() != particles {
            return Err(RiskSetupError::ParticleCount {
                particles,
                schedules: schedules.len(),
            });
        }
        Ok(Self {
            rti,
            schedules,
            tracking: None,
        })
    }

    pub fn rti(&self) -> &Rti<B> {
        &self.rti
    }

    /// The real-time iteration, to configure it (e.g. [`Rti::set_preparation_iterations`]).
    pub fn rti_mut(&mut self) -> &mut Rti<B> {
        &mut self.rti
    }

    /// Predict the next tick's state for the preparation by running the plan in force under
    /// the feedback law of `gains` on the nominal model ([`Rti::predict_tracked`]), or with
    /// `None` (the default) read it off the plan's states ([`Rti::predict`]). The gains
    /// should be the actuator's (`actuator_bridge::plan_feedback_gains`).
    pub fn set_tracked_prediction(&mut self, gains: Option<GainSchedule>) {
        self.tracking = gains;
    }

    pub fn schedules(&self) -> &[GainSchedule] {
        &self.schedules
    }
}

impl<B: QpBackend> Planner for RiskAverse<B> {
    fn tick(&mut self, state: &[f64; NX]) -> &Plan {
        if state[ix::T].is_finite() {
            // Counts were checked in `new`, so installing cannot fail.
            let _ = lqr::install(self.rti.ocp_mut(), &self.schedules, state[ix::T]);
        }
        self.rti.tick(state)
    }

    fn prepare(&mut self, dt: Duration) -> Preparation {
        // where the tracked simulation fails (the car leaving the model's range) the plan's
        // own states are the better guess, and the tick measures the miss either way
        let predicted = match &self.tracking {
            Some(gains) => self
                .rti
                .predict_tracked(dt, gains)
                .or_else(|| self.rti.predict(dt)),
            None => self.rti.predict(dt),
        };
        match predicted {
            Some(x) => {
                let _ = lqr::install(self.rti.ocp_mut(), &self.schedules, x[ix::T]);
                *self.rti.prepare_at(&x)
            }
            None => Preparation::default(),
        }
    }

    fn plan(&self) -> &Plan {
        self.rti.plan()
    }

    fn prime(&mut self, state: &[f64; NX], iterations: usize) -> &Plan {
        if state[ix::T].is_finite() {
            let _ = lqr::install(self.rti.ocp_mut(), &self.schedules, state[ix::T]);
        }
        self.rti.prime(state, iterations)
    }

    fn reset(&mut self) {
        self.rti.reset()
    }

    fn backend_name(&self) -> &'static str {
        self.rti.backend_name()
    }

    fn particles(&self) -> usize {
        self.rti.ocp().dims().particles
    }
}
