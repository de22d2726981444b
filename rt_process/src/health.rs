//! The [`Health`] report every process publishes at a low rate (10 Hz by default) on the
//! `health` service, for a supervisor, a logger or `ramp stack`.

use shared_types::{Header, Health, HealthState, ServiceNames, Source};

use crate::ipc::{self, IpcFailure, IpcNode, Pub};

/// Default period of the health report (ns): 100 ms.
pub const HEALTH_PERIOD_NS: u64 = 100_000_000;

/// Counters a process reports; see [`Health`] for their meaning.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct HealthCounters {
    /// Loop iterations so far.
    pub ticks: u64,
    /// Iterations that overran their deadline.
    pub misses: u64,
    /// Inputs rejected.
    pub rejects: u64,
    /// Longest iteration (ns).
    pub max_step_ns: u64,
    /// The process's last error code (0: none).
    pub last_error_code: u32,
}

/// Publishes a [`Health`] message when one is due. Allocation-free apart from iceoryx2's one
/// loan per published report.
pub struct HealthReporter {
    publisher: Pub<Health>,
    source: Source,
    period_ns: u64,
    next_ns: u64,
    seq: u64,
}

impl HealthReporter {
    /// A reporter for `source` publishing every `period_ns` on `names.health`.
    ///
    /// # Errors
    ///
    /// iceoryx2's error, as text, if the service or the publisher cannot be opened.
    pub fn new(
        node: &IpcNode,
        names: &ServiceNames,
        source: Source,
        period_ns: u64,
    ) -> Result<Self, String> {
        let publisher = names
            .open_or_create::<Health, _>(node)
            .map_err(|e| format!("health service: {e:?}"))?
            .publisher_builder()
            .create()
            .map_err(|e| format!("health publisher: {e:?}"))?;
        Ok(Self {
            publisher,
            source,
            period_ns: period_ns.max(1),
            next_ns: 0,
            seq: 0,
        })
    }

    /// Reports published so far.
    pub fn published(&self) -> u64 {
        self.seq
    }

    /// Publishes `state` and `counters` if a report is due at `now_ns` (or `force`, e.g. the
    /// last report, `Stopping`). Returns whether one was published.
    ///
    /// # Errors
    ///
    /// The iceoryx2 call that failed.
    pub fn report(
        &mut self,
        now_ns: u64,
        state: HealthState,
        counters: &HealthCounters,
        force: bool,
    ) -> Result<bool, IpcFailure> {
        if !force && now_ns < self.next_ns {
            return Ok(false);
        }
        self.next_ns = now_ns + self.period_ns;
        self.seq += 1;
        let msg = Health {
            header: Header::new(self.source, self.seq, now_ns),
            ticks: counters.ticks,
            misses: counters.misses.min(counters.ticks),
            rejects: counters.rejects,
            max_step_ns: counters.max_step_ns,
            last_error_code: counters.last_error_code,
            pid: std::process::id(),
            state: state.into(),
            reserved: [0; 7],
        };
        ipc::publish(&self.publisher, &msg)?;
        Ok(true)
    }
}
