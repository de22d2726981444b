//! The plant simulator process loop: the car and its INS in real time.
//!
//! ```text
//! start-up: publish INS samples of the car held at its start (250 Hz) until an actuator
//!           command in Tracking mode arrives (the stack is up and has a plan)
//! then every 1 ms (absolute deadlines): receive the newest ActuatorCommand (polling, no wait)
//!     ─▶ Plant::step (RK4, zero-order hold) ─▶ every 4th step: InsSample ─▶ publish + notify
//! until the laps are done, the car is lost, or the time limit passes.
//! ```
//!
//! A command older than `command_timeout_ns` is not applied (zero torque, straight): the
//! actuator bridge died or stalled. Simulated time advances 1 ms per deadline; a deadline missed by more than a period is
//! caught up at once (the simulated car must keep pace with the wall clock the other
//! processes stamp by), counted in `missed_deadlines`.

use std::sync::Arc;

use latency::{Histograms, Metric, MetricId};
use rt_process::health::{HEALTH_PERIOD_NS, HealthCounters, HealthReporter};
use rt_process::ipc::{self, IpcFailure, IpcNode, Notifier, Pub, Sub, port};
use serde::Serialize;
use shared_types::rt::{now_ns, sleep_until_ns};
use shared_types::{
    ActuatorCommand, CommandMode, HealthState, InsSample, ServiceKind, ServiceNames, Source,
};

use crate::{Command, Ins, Plant, Status};

pub use rt_process::ipc::SetupError;

/// The metrics of this process (span names and values).
pub const METRICS: &[Metric] = &[
    Metric::span("command_intake", "receive the queued actuator commands"),
    Metric::span("integrate", "one RK4 step of the plant"),
    Metric::span(
        "ins_publish",
        "sample the INS, publish and notify the estimator",
    ),
    Metric::value("loop.lateness", "wake-up time minus the 1 kHz deadline"),
    Metric::value(
        "ipc.command",
        "command stamp to its receipt here (polled at 1 kHz)",
    ),
];

/// What the run is to do.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlantRun {
    /// Flying laps to complete (timed between crossings of the centerline's `s = 0`, after
    /// the out-lap from the start), as in the lock-step runner.
    pub laps: u32,
    /// Simulated time limit (s).
    pub max_time_s: f64,
    /// Plant steps per INS sample (4 at 1 kHz: 250 Hz).
    pub ins_every: u32,
    /// Step length (ns); must equal the plant's `dt_s`.
    pub step_ns: u64,
    /// A command older than this (ns, by its stamp) is not applied: the car gets zero torque
    /// and straight steering, as an actuator whose controller went silent would fail safe.
    pub command_timeout_ns: u64,
}

/// How the run ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Ending {
    /// Every lap was completed.
    Completed,
    /// `|β|` passed the spin-out limit.
    SpunOut,
    /// The car left the track.
    OffTrack,
    /// The car (nearly) stopped.
    Stalled,
    /// The time limit passed first.
    TimedOut,
    /// A shutdown was requested first.
    Stopped,
}

/// The run's outcome and statistics, written into the report.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RunOutcome {
    /// How it ended.
    pub outcome: Ending,
    /// Where (centerline `s`, m) and when (simulated s) it ended, if not completed.
    pub where_s_m: Option<f64>,
    /// Simulated time at the end (s).
    pub time_s: f64,
    /// Time of each completed flying lap (s).
    pub lap_times_s: Vec<f64>,
    /// Highest speed (m/s).
    pub top_speed_mps: f64,
    /// Smallest distance of the CG to the track edge (m).
    pub min_margin_m: f64,
    /// Largest `|β|` (rad).
    pub max_abs_beta_rad: f64,
    /// Plant steps.
    pub steps: u64,
    /// Deadlines more than a period late (caught up).
    pub missed_deadlines: u64,
    /// Steps per command mode the plant applied (by [`CommandMode`] discriminant), and steps
    /// with no command yet.
    pub mode_steps: [u64; 4],
    /// Steps with no command received yet.
    pub no_command_steps: u64,
    /// Steps whose newest command was older than the command timeout (not applied).
    pub stale_command_steps: u64,
    /// INS samples published.
    pub ins_published: u64,
}

/// The ports, the plant, the INS and the measurements of the plant simulator process.
pub struct PlantProcess {
    plant: Plant,
    ins: Ins,
    run: PlantRun,
    commands: Sub<ActuatorCommand>,
    ins_pub: Pub<InsSample>,
    ins_events: Notifier,
    cmd: Option<ActuatorCommand>,
    deadline_ns: u64,
    crossings: i64,
    lap_start_s: f64,
    hist: Arc<Histograms>,
    ids: [MetricId; 2],
    out: RunOutcome,
    health: HealthReporter,
}

impl PlantProcess {
    /// Opens the ports on `node`; `hist` must hold [`METRICS`].
    ///
    /// # Errors
    ///
    /// [`SetupError`] if a service or port cannot be opened or `run` is unusable.
    pub fn new(
        node: &IpcNode,
        names: &ServiceNames,
        plant: Plant,
        ins: Ins,
        run: PlantRun,
        hist: Arc<Histograms>,
    ) -> Result<Self, SetupError> {
        if run.laps == 0 || !(run.max_time_s.is_finite() && run.max_time_s > 0.0) {
            return Err(SetupError::Setting(
                "need at least one lap and a positive time limit",
            ));
        }
        if run.ins_every == 0 || run.step_ns == 0 {
            return Err(SetupError::Setting(
                "the INS divider and the step must be positive",
            ));
        }
        if (plant.settings().dt_s * 1e9 - run.step_ns as f64).abs() > 1.0 {
            return Err(SetupError::Setting("the step must equal the plant's dt_s"));
        }
        let commands = names
            .open_or_create::<ActuatorCommand, _>(node)
            .map_err(port("command service"))?
            .subscriber_builder()
            .buffer_size(4)
            .create()
            .map_err(port("command subscriber"))?;
        let ins_pub = names
            .open_or_create::<InsSample, _>(node)
            .map_err(port("ins service"))?
            .publisher_builder()
            .create()
            .map_err(port("ins publisher"))?;
        let ins_events = ipc::open_event(node, names, ServiceKind::Ins)?
            .notifier_builder()
            .default_event_id(ipc::EVENT_NEW_SAMPLE)
            .create()
            .map_err(port("ins notifier"))?;
        let id = |n: &str| hist.id(n).map_err(port("metrics"));
        let ids = [id("loop.lateness")?, id("ipc.command")?];
        let out = RunOutcome {
            outcome: Ending::Stopped,
            where_s_m: None,
            time_s: 0.0,
            lap_times_s: Vec::with_capacity(run.laps as usize + 2),
            top_speed_mps: 0.0,
            min_margin_m: f64::INFINITY,
            max_abs_beta_rad: 0.0,
            steps: 0,
            missed_deadlines: 0,
            mode_steps: [0; 4],
            no_command_steps: 0,
            stale_command_steps: 0,
            ins_published: 0,
        };
        let crossings = plant.laps_completed();
        let health = HealthReporter::new(node, names, Source::Plant, HEALTH_PERIOD_NS)
            .map_err(SetupError::Health)?;
        Ok(Self {
            plant,
            ins,
            run,
            commands,
            ins_pub,
            ins_events,
            cmd: None,
            deadline_ns: now_ns(),
            crossings,
            lap_start_s: f64::NAN,
            hist,
            ids,
            out,
            health,
        })
    }

    /// The run so far.
    pub fn outcome(&self) -> &RunOutcome {
        &self.out
    }

    /// The plant.
    pub fn plant(&self) -> &Plant {
        &self.plant
    }

    /// Health reports published so far.
    pub fn health_published(&self) -> u64 {
        self.health.published()
    }

    /// Publishes a health report in `state` if one is due (or `force`).
    ///
    /// # Errors
    ///
    /// The iceoryx2 call that failed.
    pub fn report_health(&mut self, state: HealthState, force: bool) -> Result<(), IpcFailure> {
        let counters = HealthCounters {
            ticks: self.out.steps,
            misses: self.out.missed_deadlines,
            rejects: self.out.stale_command_steps,
            max_step_ns: 0,
            last_error_code: 0,
        };
        self.health
            .report(now_ns(), state, &counters, force)
            .map(|_| ())
    }

    /// Start-up: publishes INS samples of the car held at its start every `ins_every` steps
    /// until an actuator command in [`CommandMode::Tracking`] arrives (the estimator, the
    /// controller and the actuator are up and the controller has a plan), `timeout_ns`
    /// passes, or `stop` holds. Returns whether the stack is ready.
    ///
    /// # Errors
    ///
    /// The iceoryx2 call that failed.
    pub fn wait_for_stack(
        &mut self,
        timeout_ns: u64,
        stop: impl Fn() -> bool,
    ) -> Result<bool, IpcFailure> {
        let until = now_ns().saturating_add(timeout_ns);
        let period = self.run.step_ns * self.run.ins_every as u64;
        let mut deadline = now_ns();
        while now_ns() < until && !stop() {
            let mut tracking = false;
            ipc::receive_all(&self.commands, |c: ActuatorCommand| {
                if c.mode == CommandMode::Tracking.as_u8() {
                    tracking = true;
                }
            })?;
            if tracking {
                self.deadline_ns = now_ns();
                return Ok(true);
            }
            self.publish_ins()?;
            self.report_health(HealthState::Starting, false)?;
            deadline += period;
            let _ = sleep_until_ns(deadline);
        }
        Ok(false)
    }

    fn publish_ins(&mut self) -> Result<(), IpcFailure> {
        let _span = tracing::info_span!("ins_publish").entered();
        let sample = self.ins.sample(self.plant.state(), now_ns());
        ipc::publish(&self.ins_pub, &sample)?;
        self.ins_events.notify().map_err(|_| IpcFailure::Notify)?;
        self.out.ins_published += 1;
        Ok(())
    }

    /// One period: sleeps until the next deadline (returns early on a signal), then steps.
    /// Returns the ending once the run is over.
    ///
    /// # Errors
    ///
    /// The iceoryx2 call that failed.
    pub fn iterate(&mut self) -> Result<Option<Ending>, IpcFailure> {
        self.deadline_ns += self.run.step_ns;
        if sleep_until_ns(self.deadline_ns).is_err() {
            self.deadline_ns -= self.run.step_ns;
            return Ok(None);
        }
        let now = now_ns();
        let late = now.saturating_sub(self.deadline_ns);
        self.hist.record(self.ids[0], late);
        // Catch up: one plant step per elapsed period.
        let steps = 1 + late / self.run.step_ns;
        if steps > 1 {
            self.out.missed_deadlines += steps - 1;
            self.deadline_ns += (steps - 1) * self.run.step_ns;
        }
        for _ in 0..steps {
            if let Some(end) = self.step_once(now)? {
                return Ok(Some(end));
            }
        }
        Ok(None)
    }

    /// One plant step at wall time `now` (the loop body; tests call it directly). Returns the
    /// ending once the run is over.
    ///
    /// # Errors
    ///
    /// The iceoryx2 call that failed.
    pub fn step_once(&mut self, now: u64) -> Result<Option<Ending>, IpcFailure> {
        {
            let _span = tracing::info_span!("command_intake").entered();
            let (hist, id, cmd) = (&self.hist, self.ids[1], &mut self.cmd);
            ipc::receive_all(&self.commands, |c: ActuatorCommand| {
                hist.record(id, now.saturating_sub(c.header.stamp_ns));
                if c.validate().is_ok() {
                    *cmd = Some(c);
                }
            })?;
        }
        let command = match &self.cmd {
            Some(c) if now.saturating_sub(c.header.stamp_ns) > self.run.command_timeout_ns => {
                self.out.stale_command_steps += 1;
                Command::default()
            }
            Some(c) => {
                if let Ok(mode) = c.mode() {
                    self.out.mode_steps[mode as usize] += 1;
                }
                Command {
                    delta_rad: c.delta_rad,
                    tau_comb_r_nm: c.tau_comb_r_nm,
                    tau_brake_f_nm: c.tau_brake_f_nm,
                }
            }
            None => {
                self.out.no_command_steps += 1;
                Command::default()
            }
        };
        {
            let _span = tracing::info_span!("integrate").entered();
            self.plant.step(&command);
        }
        self.out.steps += 1;
        if self.plant.steps().is_multiple_of(self.run.ins_every as u64) {
            self.publish_ins()?;
        }
        let end = self.bookkeeping();
        let state = if end.is_some() {
            HealthState::Stopping
        } else if self.out.stale_command_steps > 0
            && self.cmd.is_some_and(|c| {
                now.saturating_sub(c.header.stamp_ns) > self.run.command_timeout_ns
            })
        {
            HealthState::Degraded
        } else {
            HealthState::Running
        };
        self.report_health(state, end.is_some())?;
        Ok(end)
    }

    fn bookkeeping(&mut self) -> Option<Ending> {
        let car = *self.plant.state();
        let f = self.plant.frenet();
        let t = self.plant.time_s();
        let out = &mut self.out;
        out.time_s = t;
        out.top_speed_mps = out.top_speed_mps.max(car.v);
        out.max_abs_beta_rad = out.max_abs_beta_rad.max(car.beta.abs());
        out.min_margin_m = out
            .min_margin_m
            .min(self.plant.track().half_width_m - f.n.abs());
        let laps = self.plant.laps_completed();
        if laps > self.crossings {
            self.crossings = laps;
            if self.lap_start_s.is_finite() && out.lap_times_s.len() < out.lap_times_s.capacity() {
                out.lap_times_s.push(t - self.lap_start_s);
            }
            self.lap_start_s = t;
        }
        let end = match self.plant.status() {
            Status::Running => None,
            Status::SpunOut { s, .. } => Some((Ending::SpunOut, Some(s))),
            Status::OffTrack { s, .. } => Some((Ending::OffTrack, Some(s))),
            Status::Stalled { s, .. } => Some((Ending::Stalled, Some(s))),
        };
        let end = end.or(if out.lap_times_s.len() >= self.run.laps as usize {
            Some((Ending::Completed, None))
        } else if t >= self.run.max_time_s {
            Some((Ending::TimedOut, Some(f.s)))
        } else {
            None
        });
        end.map(|(e, s)| {
            out.outcome = e;
            out.where_s_m = s;
            e
        })
    }
}
