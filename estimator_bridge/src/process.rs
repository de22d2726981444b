//! The `estimator_bridge` process loop: wake on an INS event, estimate, publish the state and
//! wake the controller.
//!
//! ```text
//! ins event ─▶ receive every InsSample ─▶ Estimator::step ─▶ publish VehicleState ─▶ notify state event
//! (no INS within wake_timeout) ─▶ Estimator::check_stale ─▶ publish the Stale-flagged state
//! ```
//!
//! With a fault plan ([`EstimatorProcess::with_faults`], the estimator part of a
//! `faults::FaultPlan`) each received sample goes through the [`Injector`] before the
//! estimator, on the clock of the time since the first sample: withheld (a dropout: nothing
//! is estimated or published for it) or altered (NaN fields, garbage, a position jump, an
//! old stamp). The estimator's checks are the same for every sample, altered or not.

use core::time::Duration;
use std::sync::Arc;

use faults::{Injector, InsFate};

use latency::{Histograms, Metric, MetricId};
use rt_process::health::{HEALTH_PERIOD_NS, HealthCounters, HealthReporter};
use rt_process::ipc::{self, IpcFailure, IpcNode, Listener, Notifier, Pub, Sub, port};
use serde::Serialize;
use shared_types::rt::now_ns;
use shared_types::{
    HealthState, InsSample, ServiceKind, ServiceNames, Source, StateValidity, VehicleState,
};

use crate::Estimator;

pub use rt_process::ipc::SetupError;

/// The metrics of this process (span names and values).
pub const METRICS: &[Metric] = &[
    Metric::span("ins_intake", "receive and copy one INS sample"),
    Metric::span("estimate", "Estimator::step on one sample"),
    Metric::span("publish", "publish the state and notify the controller"),
    Metric::value(
        "ipc.ins",
        "INS sample stamp to its receipt here (event wake-up included)",
    ),
];

/// Counters of the loop, written into the report.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct EstimatorLoopStats {
    /// Wake-ups (listener waits that returned).
    pub wakeups: u64,
    /// INS samples received.
    pub samples: u64,
    /// Samples rejected by the estimator.
    pub rejected: u64,
    /// States published (accepted, rejected and stale-flagged).
    pub published: u64,
    /// Waits that timed out with no sample (each runs the stale check).
    pub timeouts: u64,
    /// "Notifier dead" events: the INS publisher's node died and was cleaned up.
    pub dead_publisher_events: u64,
}

/// What the fault plan did in this process (the report's `faults`).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct EstimatorFaultStats {
    /// Samples withheld from the estimator (dropouts).
    pub ins_dropped: u64,
    /// Samples altered before the estimator.
    pub ins_corrupted: u64,
    /// Altered samples the estimator rejected, and accepted.
    pub corrupted_rejected: u64,
    pub corrupted_accepted: u64,
    /// When the first fault window began [s since the first sample].
    pub fault_start_s: Option<f64>,
}

/// The ports, the estimator and the measurements of the `estimator_bridge` process.
pub struct EstimatorProcess {
    estimator: Estimator,
    ins: Sub<InsSample>,
    ins_events: Listener,
    states: Pub<VehicleState>,
    state_events: Notifier,
    out: VehicleState,
    wake_timeout: Duration,
    hist: Arc<Histograms>,
    ipc_ins: MetricId,
    stats: EstimatorLoopStats,
    health: HealthReporter,
    max_step_ns: u64,
    /// The fault plan's injector, if any, its clock's zero (the first sample) [ns] and its
    /// counters.
    faults: Option<Injector>,
    clock0_ns: Option<u64>,
    fault_stats: EstimatorFaultStats,
}

impl EstimatorProcess {
    /// Opens the ports on `node` and takes `estimator`; `hist` must hold [`METRICS`].
    /// `wake_timeout` bounds each wait for an INS event (after it, the stale check runs).
    ///
    /// # Errors
    ///
    /// [`SetupError`] if a service or port cannot be opened.
    pub fn new(
        node: &IpcNode,
        names: &ServiceNames,
        estimator: Estimator,
        wake_timeout: Duration,
        hist: Arc<Histograms>,
    ) -> Result<Self, SetupError> {
        let ins = names
            .open_or_create::<InsSample, _>(node)
            .map_err(port("ins service"))?
            .subscriber_builder()
            .buffer_size(8)
            .create()
            .map_err(port("ins subscriber"))?;
        let ins_events = ipc::open_event(node, names, ServiceKind::Ins)?
            .listener_builder()
            .create()
            .map_err(port("ins listener"))?;
        let states = names
            .open_or_create::<VehicleState, _>(node)
            .map_err(port("state service"))?
            .publisher_builder()
            .create()
            .map_err(port("state publisher"))?;
        let state_events = ipc::open_event(node, names, ServiceKind::State)?
            .notifier_builder()
            .default_event_id(ipc::EVENT_NEW_SAMPLE)
            .create()
            .map_err(port("state notifier"))?;
        let ipc_ins = hist.id("ipc.ins").map_err(port("metrics"))?;
        let health = HealthReporter::new(node, names, Source::Estimator, HEALTH_PERIOD_NS)
            .map_err(SetupError::Health)?;
        Ok(Self {
            estimator,
            ins,
            ins_events,
            states,
            state_events,
            out: VehicleState::default(),
            wake_timeout,
            hist,
            ipc_ins,
            stats: EstimatorLoopStats::default(),
            health,
            max_step_ns: 0,
            faults: None,
            clock0_ns: None,
            fault_stats: EstimatorFaultStats::default(),
        })
    }

    /// Injects `faults` into the INS samples (only its estimator part acts here) from the
    /// first sample on; an inactive injector is ignored.
    #[must_use]
    pub fn with_faults(mut self, faults: Injector) -> Self {
        self.faults = faults.is_active().then_some(faults);
        self
    }

    /// What the fault plan did, if one is active.
    pub fn fault_stats(&self) -> Option<EstimatorFaultStats> {
        let r = &self.faults.as_ref()?.report;
        Some(EstimatorFaultStats {
            ins_dropped: r.ins_dropped,
            ins_corrupted: r.ins_corrupted,
            fault_start_s: r.fault_start_s,
            ..self.fault_stats
        })
    }

    /// The loop's counters.
    pub fn stats(&self) -> &EstimatorLoopStats {
        &self.stats
    }

    /// The estimator.
    pub fn estimator(&self) -> &Estimator {
        &self.estimator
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
            ticks: self.stats.wakeups,
            misses: 0,
            rejects: self.stats.rejected,
            max_step_ns: self.max_step_ns,
            last_error_code: 0,
        }
    }

    /// One wake-up: waits up to the wake timeout for an INS event, then estimates and
    /// publishes a state for every sample received; with none, runs the stale check and
    /// publishes the flagged state if the INS went stale. Returns the states published.
    /// Allocation-free apart from iceoryx2's one allocation per published state.
    ///
    /// # Errors
    ///
    /// The iceoryx2 call that failed.
    pub fn iterate(&mut self) -> Result<u64, IpcFailure> {
        let (_, dead) = ipc::wait_events(&self.ins_events, self.wake_timeout)?;
        let woke = now_ns();
        self.stats.wakeups += 1;
        self.stats.dead_publisher_events += dead;
        let mut published = 0;
        loop {
            let sample = {
                let _span = tracing::info_span!("ins_intake").entered();
                self.ins
                    .receive()
                    .map_err(|_| IpcFailure::Receive)?
                    .map(|s| {
                        let msg: InsSample = *s;
                        msg
                    })
            };
            let Some(mut ins) = sample else { break };
            let now = now_ns();
            self.hist
                .record(self.ipc_ins, now.saturating_sub(ins.header.stamp_ns));
            self.stats.samples += 1;
            let mut fate = InsFate::Clean;
            if let Some(faults) = &mut self.faults {
                let t = now.saturating_sub(*self.clock0_ns.get_or_insert(now));
                let s = self.estimator.last_good().map_or(f64::NAN, |g| g.s_m);
                faults.observe(t, s);
                fate = faults.ins(t, &mut ins);
                if fate == InsFate::Dropped {
                    continue;
                }
            }
            let accepted = {
                let _span = tracing::info_span!("estimate").entered();
                self.estimator.step(&ins, &mut self.out).is_ok()
            };
            if !accepted {
                self.stats.rejected += 1;
            }
            if fate == InsFate::Corrupted {
                if accepted {
                    self.fault_stats.corrupted_accepted += 1;
                } else {
                    self.fault_stats.corrupted_rejected += 1;
                }
            }
            self.publish()?;
            published += 1;
        }
        if published == 0 {
            self.stats.timeouts += 1;
            if self.estimator.last_good().is_some()
                && self.estimator.check_stale(now_ns(), &mut self.out).is_err()
            {
                self.publish()?;
                published += 1;
            }
        }
        let now = now_ns();
        self.max_step_ns = self.max_step_ns.max(now - woke);
        let state = if self.out.validity == StateValidity::Valid.as_u8() {
            HealthState::Running
        } else {
            HealthState::Degraded
        };
        let counters = self.counters();
        self.health.report(now, state, &counters, false)?;
        Ok(published)
    }

    fn publish(&mut self) -> Result<(), IpcFailure> {
        let _span = tracing::info_span!("publish").entered();
        ipc::publish(&self.states, &self.out)?;
        self.state_events.notify().map_err(|_| IpcFailure::Notify)?;
        self.stats.published += 1;
        Ok(())
    }
}

impl rt_process::driver::ProcessLoop for EstimatorProcess {
    fn iterate_once(&mut self) -> Result<(), IpcFailure> {
        self.iterate().map(|_| ())
    }

    fn inputs(&self) -> u64 {
        self.stats.samples
    }

    fn progress(&self) -> u64 {
        self.stats.published
    }

    fn messages(&self) -> u64 {
        self.stats.published + self.health_published()
    }

    fn report_stopping(&mut self) -> Result<(), IpcFailure> {
        EstimatorProcess::report_stopping(self)
    }
}
