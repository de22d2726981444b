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
use model::vehicle::ix;

use crate::runner::TickRecord;

/// What the shadow planner did, tick by tick.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ShadowTimes {
    /// Each of its ticks (as [`crate::RunResult::tick_log`]; the simulated time is the
    /// shadow's ticks so far times its period). Its prediction errors measure how far the
    /// driver's car strays from the shadow's plans, not a predictor: the shadow's plans do not
    /// drive the car.
    pub ticks: Vec<TickRecord>,
    /// The states the shadow planner ticked on (to replay them offline, e.g. in
    /// `controller/benches/ra_tick.rs`).
    pub states: Vec<[f64; NX]>,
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
            ticks: Vec::with_capacity(capacity),
            states: Vec::with_capacity(capacity),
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
            let t = &mut self.times;
            let time_s = t.ticks.len() as f64 * self.period.as_secs_f64();
            let p = self.shadow.tick(state);
            t.ticks.push(TickRecord::of(p, time_s, state[ix::T]));
            t.states.push(*state);
            // the shadow's plan goes nowhere, so it prepares its next tick at once
            let prep = self.shadow.prepare(self.period);
            if let Some(last) = t.ticks.last_mut() {
                last.prepare_ns = prep.ns;
            }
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
