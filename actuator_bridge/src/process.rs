//! The `actuator_bridge` process loop: 1 kHz on absolute deadlines, reading its subscribers
//! without waiting.
//!
//! ```text
//! every 1 ms (deadline += period, clock_nanosleep TIMER_ABSTIME):
//!     receive every Plan (set_plan) ─▶ receive every VehicleState (keep the newest)
//!     ─▶ Actuator::step ─▶ publish ActuatorCommand
//! ```
//!
//! A deadline missed by more than one period is skipped rather than caught up (a burst of
//! commands would be no use to an actuator); it is counted in `missed_deadlines`.

use std::sync::Arc;

use latency::{Histograms, Metric, MetricId};
use rt_process::health::{HEALTH_PERIOD_NS, HealthCounters, HealthReporter};
use rt_process::ipc::{self, IpcFailure, IpcNode, Pub, Sub, port};
use serde::Serialize;
use shared_types::rt::{now_ns, sleep_until_ns};
use shared_types::{
    ActuatorCommand, CommandMode, HealthState, Plan, ServiceNames, Source, VehicleState,
};

use crate::Actuator;

pub use rt_process::ipc::SetupError;

/// The metrics of this process (span names and values).
pub const METRICS: &[Metric] = &[
    Metric::span("plan_intake", "receive and take the queued plans"),
    Metric::span("state_intake", "receive the queued states"),
    Metric::span(
        "interpolate",
        "Actuator::step: dead reckoning and interpolation",
    ),
    Metric::span("publish", "publish the command"),
    Metric::value("loop.lateness", "wake-up time minus the 1 kHz deadline"),
    Metric::value(
        "ipc.plan",
        "plan stamp to its receipt here (polled at 1 kHz)",
    ),
    Metric::value(
        "ipc.state",
        "state stamp to its receipt here (polled at 1 kHz)",
    ),
    Metric::value(
        "e2e.ins_to_command",
        "INS stamp of a fresh plan's state to the first command computed from that plan",
    ),
];

/// Counters of the loop, written into the report.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct ActuatorLoopStats {
    /// Loop iterations (commands published).
    pub iterations: u64,
    /// Deadlines skipped because the loop woke more than a period late.
    pub missed_deadlines: u64,
    /// Plans received.
    pub plans: u64,
    /// Plans the actuator refused (invalid, not newer, from the future).
    pub plans_rejected: u64,
    /// States received.
    pub states: u64,
    /// Iterations per [`CommandMode`] (by discriminant).
    pub mode_iterations: [u64; 4],
}

/// The ports, the actuator and the measurements of the `actuator_bridge` process.
pub struct ActuatorProcess {
    actuator: Actuator,
    plans: Sub<Plan>,
    states: Sub<VehicleState>,
    commands: Pub<ActuatorCommand>,
    plan_buf: Box<Plan>,
    state: Option<VehicleState>,
    cmd: ActuatorCommand,
    period_ns: u64,
    deadline_ns: u64,
    /// `header.seq` of a plan taken whose first command is still to be sent.
    pending_e2e: Option<u64>,
    hist: Arc<Histograms>,
    ids: [MetricId; 4],
    stats: ActuatorLoopStats,
    health: HealthReporter,
    max_step_ns: u64,
}

impl ActuatorProcess {
    /// Opens the ports on `node` and takes `actuator`; `hist` must hold [`METRICS`];
    /// `period_ns` is the loop period (1 ms).
    ///
    /// # Errors
    ///
    /// [`SetupError`] if a service or port cannot be opened.
    pub fn new(
        node: &IpcNode,
        names: &ServiceNames,
        actuator: Actuator,
        period_ns: u64,
        hist: Arc<Histograms>,
    ) -> Result<Self, SetupError> {
        let plans = names
            .open_or_create::<Plan, _>(node)
            .map_err(port("plan service"))?
            .subscriber_builder()
            .buffer_size(4)
            .create()
            .map_err(port("plan subscriber"))?;
        let states = names
            .open_or_create::<VehicleState, _>(node)
            .map_err(port("state service"))?
            .subscriber_builder()
            .buffer_size(4)
            .create()
            .map_err(port("state subscriber"))?;
        let commands = names
            .open_or_create::<ActuatorCommand, _>(node)
            .map_err(port("command service"))?
            .publisher_builder()
            .create()
            .map_err(port("command publisher"))?;
        let id = |n: &str| hist.id(n).map_err(port("metrics"));
        let ids = [
            id("loop.lateness")?,
            id("ipc.plan")?,
            id("ipc.state")?,
            id("e2e.ins_to_command")?,
        ];
        let health = HealthReporter::new(node, names, Source::Actuator, HEALTH_PERIOD_NS)
            .map_err(SetupError::Health)?;
        Ok(Self {
            actuator,
            plans,
            states,
            commands,
            plan_buf: Box::default(),
            state: None,
            cmd: ActuatorCommand::default(),
            period_ns: period_ns.max(1),
            deadline_ns: now_ns(),
            pending_e2e: None,
            hist,
            ids,
            stats: ActuatorLoopStats::default(),
            health,
            max_step_ns: 0,
        })
    }

    /// The loop's counters.
    pub fn stats(&self) -> &ActuatorLoopStats {
        &self.stats
    }

    /// The actuator.
    pub fn actuator(&self) -> &Actuator {
        &self.actuator
    }

    /// The last command published.
    pub fn last_command(&self) -> &ActuatorCommand {
        &self.cmd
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
            ticks: self.stats.iterations,
            misses: self.stats.missed_deadlines,
            rejects: self.stats.plans_rejected,
            max_step_ns: self.max_step_ns,
            last_error_code: self
                .actuator
                .stats()
                .last_plan_reject
                .map_or(0, |r| r.code()),
        }
    }

    /// Restarts the absolute schedule from now (call once before the loop).
    pub fn start_clock(&mut self) {
        self.deadline_ns = now_ns();
    }

    /// One period: sleeps until the next deadline (returns early, without stepping, on a
    /// signal), then takes the queued plans and states, steps the actuator and publishes the
    /// command. Returns whether a command was published. Allocation-free apart from iceoryx2's
    /// one allocation per published command.
    ///
    /// # Errors
    ///
    /// The iceoryx2 call that failed.
    pub fn iterate(&mut self) -> Result<bool, IpcFailure> {
        self.deadline_ns += self.period_ns;
        if sleep_until_ns(self.deadline_ns).is_err() {
            self.deadline_ns -= self.period_ns;
            return Ok(false);
        }
        self.step_now()
    }

    /// The work of one period at the current time, without sleeping (the loop body; tests
    /// call it directly).
    ///
    /// # Errors
    ///
    /// The iceoryx2 call that failed.
    pub fn step_now(&mut self) -> Result<bool, IpcFailure> {
        let now = now_ns();
        let late = now.saturating_sub(self.deadline_ns);
        self.hist.record(self.ids[0], late);
        if late > self.period_ns {
            let skipped = late / self.period_ns;
            self.stats.missed_deadlines += skipped;
            self.deadline_ns += skipped * self.period_ns;
        }
        {
            let _span = tracing::info_span!("plan_intake").entered();
            loop {
                let got = {
                    let sample = self.plans.receive().map_err(|_| IpcFailure::Receive)?;
                    match sample {
                        Some(s) => {
                            // Copy out of shared memory before validating (5.8 kB, in place).
                            *self.plan_buf = *s;
                            true
                        }
                        None => false,
                    }
                };
                if !got {
                    break;
                }
                self.stats.plans += 1;
                self.hist.record(
                    self.ids[1],
                    now.saturating_sub(self.plan_buf.header.stamp_ns),
                );
                match self.actuator.set_plan(&self.plan_buf, now) {
                    // Only a fresh plan was computed from its `ins_stamp_ns`; a held one
                    // carries an older state's stamp and would overstate the latency.
                    Ok(()) if self.plan_buf.status().is_ok_and(|s| s.is_fresh()) => {
                        self.pending_e2e = Some(self.plan_buf.header.seq);
                    }
                    Ok(()) => {}
                    Err(_) => self.stats.plans_rejected += 1,
                }
            }
        }
        {
            let _span = tracing::info_span!("state_intake").entered();
            let (hist, id) = (&self.hist, self.ids[2]);
            let (state, stats) = (&mut self.state, &mut self.stats);
            ipc::receive_all(&self.states, |s: VehicleState| {
                stats.states += 1;
                hist.record(id, now.saturating_sub(s.header.stamp_ns));
                *state = Some(s);
            })?;
        }
        {
            let _span = tracing::info_span!("interpolate").entered();
            self.actuator.step(now, self.state.as_ref(), &mut self.cmd);
        }
        {
            let _span = tracing::info_span!("publish").entered();
            ipc::publish(&self.commands, &self.cmd)?;
        }
        self.stats.iterations += 1;
        if let Ok(mode) = self.cmd.mode() {
            self.stats.mode_iterations[mode as usize] += 1;
            if let Some(seq) = self.pending_e2e
                && matches!(mode, CommandMode::Tracking | CommandMode::Stale)
                && self.cmd.plan_seq == seq
            {
                if let Some(plan) = self.actuator.plan() {
                    self.hist.record(
                        self.ids[3],
                        self.cmd.header.stamp_ns.saturating_sub(plan.ins_stamp_ns),
                    );
                }
                self.pending_e2e = None;
            }
        }
        // Health: Running while tracking a plan, Starting before the first one, Degraded in
        // Stale or Fallback.
        let end = now_ns();
        self.max_step_ns = self.max_step_ns.max(end.saturating_sub(now));
        let state = match self.cmd.mode() {
            Ok(CommandMode::Tracking) => HealthState::Running,
            Ok(CommandMode::NoPlan) => HealthState::Starting,
            _ => HealthState::Degraded,
        };
        let counters = self.counters();
        self.health.report(end, state, &counters, false)?;
        Ok(true)
    }
}

impl rt_process::driver::ProcessLoop for ActuatorProcess {
    fn iterate_once(&mut self) -> Result<(), IpcFailure> {
        self.iterate().map(|_| ())
    }

    fn inputs(&self) -> u64 {
        self.stats.plans
    }

    fn progress(&self) -> u64 {
        self.stats.iterations
    }

    fn messages(&self) -> u64 {
        self.stats.iterations + self.health_published()
    }

    fn report_stopping(&mut self) -> Result<(), IpcFailure> {
        ActuatorProcess::report_stopping(self)
    }
}
