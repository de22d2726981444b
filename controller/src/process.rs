//! The `controller` process loop: wake on a state event, keep the newest valid state, run one
//! RTI tick at the controller's rate, publish the plan.
//!
//! ```text
//! state event ─▶ receive every VehicleState (keep the newest valid) ─▶ at t ≥ next tick:
//!     Planner::tick ─▶ wire::write_plan ─▶ publish Plan          (next tick += period)
//! ```
//!
//! The first valid state primes the planner (`Planner::prime`, up to `prime_iterations` SQP
//! iterations) before the first tick, as the lock-step runner does before its clock starts.
//! Ticks run on an absolute schedule (`next += period`), each on the newest state at or after
//! its time, so the mean rate is the configured one.
//!
//! With a fault plan ([`ControllerProcess::with_faults`], the controller's part of a
//! `faults::FaultPlan`) each due tick asks the [`Injector`] first, on the clock of the time
//! since the first state: a dropped tick (every k-th, random, a burst, a kill) computes and
//! publishes nothing; a stalled tick computes, then really sleeps `delay_ms` before it
//! publishes, so the actuator sees a late plan; a restart after a kill resets the planner
//! and primes it cold on the state at hand.

use core::time::Duration;
use std::sync::Arc;

use faults::{FaultReport, Injector, TickFate};

use latency::{Histograms, Metric, MetricId};
use rt_process::health::{HEALTH_PERIOD_NS, HealthCounters, HealthReporter};
use rt_process::ipc::{self, IpcFailure, IpcNode, Listener, Pub, Sub, port};
use serde::Serialize;
use shared_types::rt::now_ns;
use shared_types::{
    Header, HealthState, N_NODES_MAX, Plan, ServiceKind, ServiceNames, Source, StateValidity,
    VehicleState,
};

use crate::planner::Planner;
use crate::wire;

pub use rt_process::ipc::SetupError;

/// The metrics of this process (span names and values).
pub const METRICS: &[Metric] = &[
    Metric::span("state_intake", "receive and check the queued states"),
    Metric::span("tick", "one RTI tick (Planner::tick)"),
    Metric::span("publish", "write the plan message and publish it"),
    Metric::span(
        "prepare",
        "the preparation phase after publishing, for the next tick (Planner::prepare)",
    ),
    Metric::span(
        "sqp.linearize",
        "particle simulation, linearization and QP assembly (span in Sqp::step; ticks and \
         preparations)",
    ),
    Metric::span(
        "sqp.qp_solve",
        "the QP backend's solve (span in Sqp::step; ticks and preparations)",
    ),
    Metric::span(
        "sqp.line_search",
        "merit line search, particles re-simulated per trial (span in Sqp::step; ticks and \
         preparations)",
    ),
    Metric::value(
        "tick.linearize",
        "linearize and assemble (as timed by the planner)",
    ),
    Metric::value("tick.qp_solve", "QP solve (as timed by the planner)"),
    Metric::value("tick.line_search", "line search (as timed by the planner)"),
    Metric::value(
        "ipc.state",
        "state stamp to its receipt here (event wake-up included)",
    ),
    Metric::value(
        "state_age_at_tick",
        "INS stamp of the state ticked on to the tick's start",
    ),
];

/// Counters of the loop, written into the report.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct ControllerLoopStats {
    /// Wake-ups.
    pub wakeups: u64,
    /// States received.
    pub states: u64,
    /// States that failed validation or were flagged rejected/stale.
    pub invalid_states: u64,
    /// Ticks run.
    pub ticks: u64,
    /// Ticks whose plan was fresh (computed from this tick's state).
    pub fresh: u64,
    /// Ticks that reached the planner's tick budget (`Plan::over_budget`).
    pub over_budget: u64,
    /// Plans published.
    pub published: u64,
    /// Preparation phases run after a published plan ([`Planner::prepare`]).
    pub prepared: u64,
    /// "Notifier dead" events: the estimator's node died and was cleaned up.
    pub dead_publisher_events: u64,
    /// Tick periods that passed with no valid state newer than the last tick's (held: no
    /// tick, the plan in force ages).
    pub ticks_held: u64,
}

/// What the fault plan did in this process (the report's `faults`).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct ControllerFaultStats {
    /// Due ticks the injector dropped (every k-th, random, bursts, the kill).
    pub ticks_dropped: u64,
    /// Tick periods that passed while a stalled tick slept.
    pub ticks_busy: u64,
    /// Cold restarts after a kill.
    pub restarts: u32,
    /// Stalled ticks, and their total extra delay as slept \[ms\].
    pub stalls: u64,
    pub stalled_ms: f64,
    /// When the first fault began [s since the first state].
    pub fault_start_s: Option<f64>,
}

/// Timing of the controller loop.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ControllerTiming {
    /// Tick period (ns).
    pub period_ns: u64,
    /// Longest wait for a state event.
    pub wake_timeout: Duration,
    /// SQP iterations that converge the first plan.
    pub prime_iterations: usize,
    /// The reference's lap length (m), for the plan's lap counter.
    pub lap_m: f64,
}

/// The ports, the planner and the measurements of the `controller` process.
pub struct ControllerProcess {
    planner: Box<dyn Planner>,
    timing: ControllerTiming,
    states: Sub<VehicleState>,
    state_events: Listener,
    plans: Pub<Plan>,
    msg: Box<Plan>,
    newest: Option<VehicleState>,
    /// `header.seq` of the state of the last tick.
    ticked_seq: u64,
    /// `(state seq, ins stamp)` of the last fresh plan.
    fresh_from: (u64, u64),
    primed: bool,
    next_tick_ns: u64,
    seq: u64,
    hist: Arc<Histograms>,
    ids: [MetricId; 5],
    stats: ControllerLoopStats,
    health: HealthReporter,
    max_step_ns: u64,
    last_fresh: bool,
    /// Held tick periods already counted since the last tick.
    held_slots: u64,
    /// The fault plan's injector, if any, and its clock's zero (the first state) [ns].
    faults: Option<Injector>,
    clock0_ns: u64,
    stalls: u64,
    stalled_ns: u64,
}

impl ControllerProcess {
    /// Opens the ports on `node` and takes `planner`; `hist` must hold [`METRICS`].
    ///
    /// # Errors
    ///
    /// [`SetupError`] if a service or port cannot be opened or the timing is unusable.
    pub fn new(
        node: &IpcNode,
        names: &ServiceNames,
        planner: Box<dyn Planner>,
        timing: ControllerTiming,
        hist: Arc<Histograms>,
    ) -> Result<Self, SetupError> {
        if timing.period_ns == 0 || !(timing.lap_m.is_finite() && timing.lap_m > 0.0) {
            return Err(SetupError::Setting(
                "the tick period and the lap length must be positive",
            ));
        }
        let states = names
            .open_or_create::<VehicleState, _>(node)
            .map_err(port("state service"))?
            .subscriber_builder()
            .buffer_size(8)
            .create()
            .map_err(port("state subscriber"))?;
        let state_events = ipc::open_event(node, names, ServiceKind::State)?
            .listener_builder()
            .create()
            .map_err(port("state listener"))?;
        let plans = names
            .open_or_create::<Plan, _>(node)
            .map_err(port("plan service"))?
            .publisher_builder()
            .create()
            .map_err(port("plan publisher"))?;
        let id = |n: &str| hist.id(n).map_err(port("metrics"));
        let ids = [
            id("tick.linearize")?,
            id("tick.qp_solve")?,
            id("tick.line_search")?,
            id("ipc.state")?,
            id("state_age_at_tick")?,
        ];
        let health = HealthReporter::new(node, names, Source::Controller, HEALTH_PERIOD_NS)
            .map_err(SetupError::Health)?;
        let msg = Box::new(Plan {
            header: Header::new(Source::Controller, 0, 0),
            ds_m: 1.0,
            controls: [[0.0; 3]; N_NODES_MAX],
            states: [[0.0; 8]; N_NODES_MAX],
            ..Plan::default()
        });
        Ok(Self {
            planner,
            timing,
            states,
            state_events,
            plans,
            msg,
            newest: None,
            ticked_seq: 0,
            fresh_from: (0, 0),
            primed: false,
            next_tick_ns: 0,
            seq: 0,
            hist,
            ids,
            stats: ControllerLoopStats::default(),
            health,
            max_step_ns: 0,
            last_fresh: false,
            held_slots: 0,
            faults: None,
            clock0_ns: 0,
            stalls: 0,
            stalled_ns: 0,
        })
    }

    /// Injects `faults` (only its controller part acts here: an injector of a whole plan
    /// would never see an INS sample) from the first state on; an inactive injector is
    /// ignored.
    #[must_use]
    pub fn with_faults(mut self, faults: Injector) -> Self {
        self.faults = faults.is_active().then_some(faults);
        self
    }

    /// What the fault plan did, if one is active.
    pub fn fault_stats(&self) -> Option<ControllerFaultStats> {
        let r: &FaultReport = &self.faults.as_ref()?.report;
        Some(ControllerFaultStats {
            ticks_dropped: r.ticks_dropped,
            ticks_busy: r.ticks_busy,
            restarts: r.restarts,
            stalls: self.stalls,
            stalled_ms: self.stalled_ns as f64 * 1e-6,
            fault_start_s: r.fault_start_s,
        })
    }

    /// The loop's counters.
    pub fn stats(&self) -> &ControllerLoopStats {
        &self.stats
    }

    /// Whether the planner has been primed on a first state.
    pub fn primed(&self) -> bool {
        self.primed
    }

    /// Health reports published so far.
    pub fn health_published(&self) -> u64 {
        self.health.published()
    }

    /// Publishes the last health report, [`HealthState::Stopping`] (call on shutdown).
    ///
    /// # Errors
    ///
    /// The iceoryx2 call that failed.
    pub fn report_stopping(&mut self) -> Result<(), IpcFailure> {
        let counters = self.counters();
        self.health
            .report(now_ns(), HealthState::Stopping, &counters, true)
            .map(|_| ())
    }

    fn counters(&self) -> HealthCounters {
        HealthCounters {
            ticks: self.stats.ticks,
            misses: self.stats.ticks - self.stats.fresh,
            rejects: self.stats.invalid_states,
            max_step_ns: self.max_step_ns,
            last_error_code: 0,
        }
    }

    /// Publishes a health report if one is due: `Starting` before the first plan,
    /// `Degraded` while the last tick's plan was not fresh, else `Running`.
    fn report_health(&mut self) -> Result<(), IpcFailure> {
        let state = if self.stats.published == 0 {
            HealthState::Starting
        } else if self.last_fresh {
            HealthState::Running
        } else {
            HealthState::Degraded
        };
        let counters = self.counters();
        self.health.report(now_ns(), state, &counters, false)?;
        Ok(())
    }

    /// One wake-up: waits up to the wake timeout for a state event, takes every queued state
    /// (keeping the newest valid one), primes the planner on the first one, and ticks and
    /// publishes a plan when the tick is due and a state newer than the last tick's is at
    /// hand. Returns whether a plan was published. After priming, allocation-free in ramp's
    /// code (the planner's own allocations are pinned by `controller/tests/alloc_*.rs`) apart
    /// from iceoryx2's one allocation per published plan.
    ///
    /// # Errors
    ///
    /// The iceoryx2 call that failed.
    pub fn iterate(&mut self) -> Result<bool, IpcFailure> {
        let published = self.iterate_inner()?;
        self.report_health()?;
        Ok(published)
    }

    fn iterate_inner(&mut self) -> Result<bool, IpcFailure> {
        let (_, dead) = ipc::wait_events(&self.state_events, self.timing.wake_timeout)?;
        self.stats.wakeups += 1;
        self.stats.dead_publisher_events += dead;
        {
            let _span = tracing::info_span!("state_intake").entered();
            let now = now_ns();
            let (hist, ipc_id) = (&self.hist, self.ids[3]);
            let (newest, stats) = (&mut self.newest, &mut self.stats);
            ipc::receive_all(&self.states, |s: VehicleState| {
                stats.states += 1;
                hist.record(ipc_id, now.saturating_sub(s.header.stamp_ns));
                let valid = s.validate().is_ok() && s.validity == StateValidity::Valid.as_u8();
                let newer = newest.is_none_or(|n| s.ins_stamp_ns > n.ins_stamp_ns);
                if !valid {
                    stats.invalid_states += 1;
                } else if newer {
                    *newest = Some(s);
                }
            })?;
        }
        let Some(state) = self.newest else {
            return Ok(false);
        };
        let now = now_ns();
        if !self.primed {
            self.planner
                .prime(&state.to_array(), self.timing.prime_iterations);
            self.primed = true;
            self.next_tick_ns = now_ns();
            self.clock0_ns = now;
            return Ok(false);
        }
        if let Some(faults) = &mut self.faults {
            faults.observe(now.saturating_sub(self.clock0_ns), state.s_m);
        }
        if now < self.next_tick_ns {
            return Ok(false);
        }
        let period = self.timing.period_ns;
        if state.header.seq == self.ticked_seq {
            // Due, but nothing new and valid to plan from: held, counted once per period.
            let overdue = (now - self.next_tick_ns) / period + 1;
            self.stats.ticks_held += overdue.saturating_sub(self.held_slots);
            self.held_slots = self.held_slots.max(overdue);
            return Ok(false);
        }
        // the first slot after `now`, in O(1): a loop over the slots missed would spin for
        // long after a stall when the period is short
        self.next_tick_ns += ((now - self.next_tick_ns) / period + 1) * period;
        self.held_slots = 0;
        let mut stall_ns = 0;
        if let Some(faults) = &mut self.faults {
            match faults.tick(now.saturating_sub(self.clock0_ns)) {
                TickFate::Run { extra_ns } => stall_ns = extra_ns,
                TickFate::Restart => {
                    // Cold: the warm start is forgotten, primed again on this state.
                    self.planner.reset();
                    self.planner
                        .prime(&state.to_array(), self.timing.prime_iterations);
                }
                // The tick's slot is lost; the next one is due a period on.
                TickFate::Drop | TickFate::Busy => return Ok(false),
            }
        }
        self.hist
            .record(self.ids[4], now.saturating_sub(state.ins_stamp_ns));
        self.ticked_seq = state.header.seq;
        self.stats.ticks += 1;
        let plan = {
            let _span = tracing::info_span!("tick").entered();
            self.planner.tick(&state.to_array())
        };
        self.hist.record(self.ids[0], plan.times.linearize_ns);
        self.hist.record(self.ids[1], plan.times.solve_ns);
        self.hist.record(self.ids[2], plan.times.line_search_ns);
        let fresh = wire::wire_status(plan).is_some_and(|s| s.is_fresh());
        self.stats.over_budget += u64::from(plan.over_budget);
        self.max_step_ns = self.max_step_ns.max(now_ns().saturating_sub(now));
        self.last_fresh = fresh;
        if fresh {
            self.stats.fresh += 1;
            self.fresh_from = (state.header.seq, state.ins_stamp_ns);
        } else if self.fresh_from.1 == 0 {
            // No fresh plan yet: nothing trustworthy to publish.
            return Ok(false);
        }
        if stall_ns > 0 {
            // The plan is computed but held back; the periods that pass meanwhile are busy.
            let start = now_ns();
            let end = stall(stall_ns);
            self.stalls += 1;
            self.stalled_ns += end - start;
            if let Some(faults) = &mut self.faults {
                while self.next_tick_ns <= end {
                    self.next_tick_ns += period;
                    faults.report.ticks_busy += 1;
                }
            }
        }
        let _span = tracing::info_span!("publish").entered();
        let lap = (state.s_m / self.timing.lap_m)
            .floor()
            .clamp(0.0, u32::MAX as f64) as u32;
        self.seq += 1;
        let (state_seq, ins_stamp) = self.fresh_from;
        if wire::write_plan(
            plan,
            self.seq,
            now_ns(),
            state_seq,
            ins_stamp,
            lap,
            &mut self.msg,
        )
        .is_err()
        {
            self.seq -= 1;
            return Ok(false);
        }
        ipc::publish(&self.plans, &self.msg)?;
        self.stats.published += 1;
        // The plan is out: prepare the next tick while the car drives on it.
        let _span = tracing::info_span!("prepare").entered();
        let prepared = self.planner.prepare(Duration::from_nanos(period));
        self.stats.prepared += u64::from(prepared.sqp_iterations > 0);
        Ok(true)
    }
}

/// A stalled tick's hold-back: `extra_ns` [ns] slept, the last millisecond spun, so that the
/// delay is what was asked for. Returns when it ended [ns].
fn stall(extra_ns: u64) -> u64 {
    let until = now_ns().saturating_add(extra_ns);
    let coarse = extra_ns.saturating_sub(1_000_000);
    if coarse > 0 {
        std::thread::sleep(Duration::from_nanos(coarse));
    }
    let mut now = now_ns();
    while now < until {
        core::hint::spin_loop();
        now = now_ns();
    }
    now
}

impl rt_process::driver::ProcessLoop for ControllerProcess {
    fn iterate_once(&mut self) -> Result<(), IpcFailure> {
        self.iterate().map(|_| ())
    }

    fn inputs(&self) -> u64 {
        self.stats.states
    }

    fn progress(&self) -> u64 {
        self.stats.published
    }

    fn messages(&self) -> u64 {
        self.stats.published + self.health_published()
    }

    fn report_stopping(&mut self) -> Result<(), IpcFailure> {
        ControllerProcess::report_stopping(self)
    }
}
