//! What every process does around the end of its loop: the loop driven with steady-state
//! allocation accounting, then the peer monitor stopped and the latency report written.

use std::path::{Path, PathBuf};
use std::thread::JoinHandle;

use latency::{Histograms, Report};
use pool_alloc::{Pool, SteadyState, SteadyTotals};

use crate::driver::{DriveSettings, ProcessLoop, drive};
use crate::ipc::IpcFailure;
use crate::signal;

/// How a driven loop ended.
#[derive(Debug)]
pub struct LoopEnd {
    /// Allocations and messages from warm-up to the last normal iteration.
    pub steady: SteadyTotals,
    /// The iceoryx2 call that ended the loop, if one did (otherwise a shutdown signal).
    pub failure: Option<IpcFailure>,
}

impl LoopEnd {
    /// The report's `steady_state` block.
    pub fn steady_json(&self) -> serde_json::Value {
        serde_json::json!({
            "loop_allocations": self.steady.allocations,
            "messages": self.steady.messages,
            "pool_allocations": self.steady.pooled,
            "system_allocations": self.steady.system,
        })
    }

    /// The loop's failure as the process's result.
    ///
    /// # Errors
    ///
    /// The failure's message.
    pub fn into_result(self) -> Result<(), String> {
        match self.failure {
            Some(e) => Err(e.to_string()),
            None => Ok(()),
        }
    }
}

/// [`drive`] `process`, counting the loop thread's allocations (the binary's counting
/// allocator, [`alloc_counter::so_far`]) and what `pool` served, from warm-up on;
/// `on_warm_up` runs once, when the loop first counts as warmed up.
pub fn drive_counted<P: ProcessLoop>(
    process: &mut P,
    settings: &DriveSettings<'_>,
    pool: &Pool,
    mut on_warm_up: impl FnMut(),
) -> LoopEnd {
    let mut steady = SteadyState::default();
    let failure = drive(process, settings, |warm, messages| {
        if steady.observe(warm, alloc_counter::so_far(), messages, pool.stats()) {
            on_warm_up();
        }
    });
    LoopEnd {
        steady: steady.totals(),
        failure,
    }
}

/// Stop the peer monitor, then write process `name`'s latency report (with `extra`) to
/// `dir` and print its table. Returns the report's path.
///
/// # Errors
///
/// The report could not be written.
pub fn write_report(
    name: &str,
    histograms: &Histograms,
    dir: &Path,
    monitor: Option<JoinHandle<()>>,
    extra: serde_json::Value,
) -> Result<PathBuf, String> {
    signal::request();
    if let Some(m) = monitor {
        let _ = m.join();
    }
    let report = Report::new(name, histograms, extra);
    let path = report.write(dir).map_err(|e| e.to_string())?;
    eprint!("{}", report.table());
    Ok(path)
}
