//! The main loop every event- or deadline-driven process runs: iterate until a shutdown
//! signal or an error, warn once if the upstream peer stays silent, sample the steady state
//! after each iteration that ended normally, and publish the last health report.

use std::time::Instant;

use crate::ipc::IpcFailure;
use crate::signal;

/// A process loop as [`drive`] sees it.
pub trait ProcessLoop {
    /// One iteration: wait (or sleep to the deadline), step, publish.
    ///
    /// # Errors
    ///
    /// The iceoryx2 call that failed; it ends the loop.
    fn iterate_once(&mut self) -> Result<(), IpcFailure>;
    /// Inputs received from the upstream peer so far (0: it has not spoken yet).
    fn inputs(&self) -> u64;
    /// The loop's own progress, counted towards its warm-up (states, plans or commands
    /// published, or iterations).
    fn progress(&self) -> u64;
    /// Messages published so far, data and health (one iceoryx2 loan each).
    fn messages(&self) -> u64;
    /// Publishes the last health report (`Stopping`).
    ///
    /// # Errors
    ///
    /// The iceoryx2 call that failed.
    fn report_stopping(&mut self) -> Result<(), IpcFailure>;
}

/// How [`drive`] runs a loop.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DriveSettings<'a> {
    /// The process's name, for its messages.
    pub name: &'a str,
    /// Progress ([`ProcessLoop::progress`]) after which the loop counts as warmed up.
    pub warm_up: u64,
    /// Seconds without input before the one-time warning.
    pub peer_timeout_s: f64,
    /// The warning, formatted before the loop starts.
    pub silent_peer: &'a str,
}

/// Run `process` until a shutdown signal or an error and return the error, if any.
/// `sample(warm, messages)` runs after each iteration that ended with no shutdown requested
/// (the one a signal interrupts is not steady state: iceoryx2 formats an error message for
/// the interrupted wait); `warm` says whether the loop has warmed up.
pub fn drive<P: ProcessLoop>(
    process: &mut P,
    settings: &DriveSettings<'_>,
    mut sample: impl FnMut(bool, u64),
) -> Option<IpcFailure> {
    let mut failure = None;
    let started = Instant::now();
    let mut warned = false;
    while !signal::requested() {
        if let Err(e) = process.iterate_once() {
            failure = Some(e);
            break;
        }
        if signal::requested() {
            break;
        }
        if !warned
            && process.inputs() == 0
            && started.elapsed().as_secs_f64() > settings.peer_timeout_s
        {
            eprintln!("{}: warning: {}", settings.name, settings.silent_peer);
            warned = true;
        }
        sample(process.progress() >= settings.warm_up, process.messages());
    }
    if let Err(e) = process.report_stopping() {
        eprintln!("{}: warning: last health report: {e}", settings.name);
    }
    failure
}
