//! Shadow mode: one planner drives the car while another plans on the same states and is
//! only measured — how a new controller is first run in a car.
//!
//! The benchmarks use it to time the risk-averse MPC over a whole lap of realistic states
//! whatever that controller would do with them: the nominal MPC drives, the risk-averse
//! planner ticks at its own rate on the state the driver gets, and its plan goes nowhere.

use std::time::Duration;

use controller::planner::Planner;
use controller::rti::{Plan, Preparation};
use model::NX;

/// Per-tick timings of the shadow planner.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ShadowTimes {
    /// Whole tick \[ns\].
    pub tick_ns: Vec<u64>,
    pub linearize_ns: Vec<u64>,
    pub solve_ns: Vec<u64>,
    pub line_search_ns: Vec<u64>,
    pub qp_iterations: Vec<u32>,
    /// SQP iterations of each tick.
    pub sqp_iterations: Vec<u32>,
    /// The preparation phase after each tick \[ns\] (0 where none ran).
    pub prepare_ns: Vec<u64>,
    /// The states the shadow planner ticked on (to replay them offline, e.g. in
    /// `controller/benches/ra_tick.rs`).
    pub states: Vec<[f64; NX]>,
    /// Ticks whose plan was fresh (not held after a failed QP or an invalid state).
    pub fresh: u64,
    /// Ticks that reached the planner's tick budget (`Plan::over_budget`).
    pub over_budget: u64,
    /// Each tick's prediction error, where it had one (`Plan::prediction_error`). The
    /// shadow's plans do not drive the car, so these measure how far the driver's car
    /// strays from the shadow's plans, not a predictor.
    pub prediction_errors: Vec<f64>,
    /// Ticks that solved the QP their preparation linearized (`Plan::prepared_qp`).
    pub prepared_qp: u64,
}

/// A planner that drives with `driver` and runs `shadow` on every `every`-th state.
pub struct Shadow {
    driver: Box<dyn Planner>,
    shadow: Box<dyn Planner>,
    every: u32,
    /// Time from one shadow tick to the next.
    period: Duration,
    count: u32,
    times: ShadowTimes,
}

impl Shadow {
    /// `every`: driver ticks per shadow tick (at least 1), e.g. 5 for a 20 Hz shadow beside
    /// a 100 Hz driver; `period`: the time between shadow ticks (for its preparation phase).
    /// `capacity`: shadow ticks to reserve room for, so that recording does not allocate
    /// inside the loop.
    pub fn new(
        driver: Box<dyn Planner>,
        shadow: Box<dyn Planner>,
        every: u32,
        period: Duration,
        capacity: usize,
    ) -> Self {
        let times = ShadowTimes {
            tick_ns: Vec::with_capacity(capacity),
            linearize_ns: Vec::with_capacity(capacity),
            solve_ns: Vec::with_capacity(capacity),
            line_search_ns: Vec::with_capacity(capacity),
            qp_iterations: Vec::with_capacity(capacity),
            sqp_iterations: Vec::with_capacity(capacity),
            prepare_ns: Vec::with_capacity(capacity),
            states: Vec::with_capacity(capacity),
            fresh: 0,
            over_budget: 0,
            prediction_errors: Vec::with_capacity(capacity),
            prepared_qp: 0,
        };
        Self {
            driver,
            shadow,
            every: every.max(1),
            period,
            count: 0,
            times,
        }
    }

    /// The shadow planner's timings so far.
    pub fn times(&self) -> &ShadowTimes {
        &self.times
    }

    /// The shadow planner.
    pub fn shadow(&self) -> &dyn Planner {
        self.shadow.as_ref()
    }
}

impl Planner for Shadow {
    fn tick(&mut self, state: &[f64; NX]) -> &Plan {
        if self.count.is_multiple_of(self.every) {
            let p = self.shadow.tick(state);
            let t = &mut self.times;
            t.tick_ns.push(p.tick_ns);
            t.linearize_ns.push(p.times.linearize_ns);
            t.solve_ns.push(p.times.solve_ns);
            t.line_search_ns.push(p.times.line_search_ns);
            t.qp_iterations.push(p.qp_iterations);
            t.sqp_iterations.push(p.sqp_iterations);
            t.states.push(*state);
            t.fresh += u64::from(p.status.is_fresh());
            t.over_budget += u64::from(p.over_budget);
            t.prediction_errors.extend(p.prediction_error);
            t.prepared_qp += u64::from(p.prepared_qp);
            // the shadow's plan goes nowhere, so it prepares its next tick at once
            let prep = self.shadow.prepare(self.period);
            self.times.prepare_ns.push(prep.ns);
        }
        self.count = self.count.wrapping_add(1);
        self.driver.tick(state)
    }

    fn prepare(&mut self, dt: Duration) -> Preparation {
        self.driver.prepare(dt)
    }

    fn plan(&self) -> &Plan {
        self.driver.plan()
    }

    fn prime(&mut self, state: &[f64; NX], iterations: usize) -> &Plan {
        self.shadow.prime(state, iterations);
        self.driver.prime(state, iterations)
    }

    fn reset(&mut self) {
        self.shadow.reset();
        self.driver.reset();
        self.count = 0;
    }

    fn backend_name(&self) -> &'static str {
        self.shadow.backend_name()
    }

    fn particles(&self) -> usize {
        self.shadow.particles()
    }
}
