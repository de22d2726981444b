//! The real-time task contract and the monotonic clock shared by every process.
//!
//! # Clock
//!
//! Every `stamp_ns` in ramp is `CLOCK_MONOTONIC` in nanoseconds, read with
//! `clock_gettime(2)` through the `libc` crate ([`now_ns`]). That clock is one per host, so
//! stamps written by different processes can be compared and subtracted (a plan's age in
//! `actuator_bridge`, a state's latency in `controller`). `std::time::Instant` reads the same
//! clock on Linux but exposes no absolute value, and an `Instant` measured against a
//! per-process epoch is *not* comparable across processes. `libc` was chosen because iceoryx2
//! already depends on it (no extra build cost) and the two calls needed are thin FFI; on Linux
//! `clock_gettime(CLOCK_MONOTONIC)` is served by the vDSO: no system call, no allocation.
//!
//! # Task lifecycle
//!
//! ```text
//! new() ─▶ start() ─▶ ┌─ step(&in, &mut out) ─▶ after_step() ─┐ ─▶ stop()
//!                     └──────────────── loop ◀────────────────┘
//! ```
//!
//! See [`Task`].

use core::fmt::Debug;
use core::sync::atomic::{AtomicU64, Ordering};

/// Heap allocations that iceoryx2 0.10 makes per `Publisher::loan_uninit` (and so per
/// `send_copy` and `loan`) once a publisher is connected: one small block (the `Rc` of the
/// sample's shared state), freed when the sample is sent or dropped. `send` and `receive` make
/// none. A loop that publishes `k` messages per iteration therefore allocates exactly
/// `k * IPC_ALLOCATIONS_PER_LOAN` times per iteration outside of [`Task::step`]; no-allocation
/// tests of whole loops can assert that number. Pinned by `tests/alloc_pubsub.rs`.
pub const IPC_ALLOCATIONS_PER_LOAN: u64 = 1;

/// Nanoseconds per second.
const NS_PER_S: u64 = 1_000_000_000;

/// The current `CLOCK_MONOTONIC` time in nanoseconds (since an unspecified point, usually boot;
/// never decreases; the same clock in every process on the host).
///
/// Does not allocate and does not enter the kernel on Linux (vDSO).
#[inline]
pub fn now_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `ts` is a valid, writable `timespec` for the duration of the call, and
    // `CLOCK_MONOTONIC` is a clock id every Linux kernel supports.
    let rc = unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    debug_assert_eq!(rc, 0, "clock_gettime(CLOCK_MONOTONIC) failed");
    // Both fields are non-negative for CLOCK_MONOTONIC (tv_nsec < 1e9).
    ts.tv_sec as u64 * NS_PER_S + ts.tv_nsec as u64
}

/// Why [`sleep_until_ns`] returned before its deadline.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum SleepError {
    /// A signal handler ran (e.g. SIGINT/SIGTERM): check the shutdown flag, then sleep again.
    Interrupted,
    /// `clock_nanosleep` failed otherwise; the value is its error number.
    Os(i32),
}

impl core::fmt::Display for SleepError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        write!(f, "SleepError::{self:?}")
    }
}

impl core::error::Error for SleepError {}

/// Sleeps until `CLOCK_MONOTONIC` reaches `deadline_ns` (an absolute deadline, as for a 1 kHz
/// loop: `deadline += period`, so that lateness does not accumulate). Returns at once if the
/// deadline has passed.
///
/// # Errors
///
/// [`SleepError::Interrupted`] if a signal arrived first; [`SleepError::Os`] otherwise.
pub fn sleep_until_ns(deadline_ns: u64) -> Result<(), SleepError> {
    let ts = libc::timespec {
        tv_sec: (deadline_ns / NS_PER_S) as libc::time_t,
        tv_nsec: (deadline_ns % NS_PER_S) as libc::c_long,
    };
    // SAFETY: `ts` is a valid `timespec` for the duration of the call and the remainder pointer
    // may be null with TIMER_ABSTIME.
    let rc = unsafe {
        libc::clock_nanosleep(
            libc::CLOCK_MONOTONIC,
            libc::TIMER_ABSTIME,
            &ts,
            core::ptr::null_mut(),
        )
    };
    match rc {
        0 => Ok(()),
        libc::EINTR => Err(SleepError::Interrupted),
        e => Err(SleepError::Os(e)),
    }
}

/// A source of `CLOCK_MONOTONIC`-like nanoseconds, so that tasks can run on a mock clock in
/// deterministic lock-step experiments.
pub trait Clock {
    /// The current time (ns).
    fn now_ns(&self) -> u64;
}

/// The host's `CLOCK_MONOTONIC` ([`now_ns`]).
#[derive(Debug, Clone, Copy, Default)]
pub struct MonotonicClock;

impl Clock for MonotonicClock {
    #[inline]
    fn now_ns(&self) -> u64 {
        now_ns()
    }
}

/// A clock that moves only when told to (for lock-step simulation and tests). Shareable
/// between threads.
#[derive(Debug, Default)]
pub struct ManualClock {
    now_ns: AtomicU64,
}

impl ManualClock {
    /// A clock reading `start_ns`.
    pub const fn new(start_ns: u64) -> Self {
        Self {
            now_ns: AtomicU64::new(start_ns),
        }
    }

    /// Sets the time.
    #[inline]
    pub fn set_ns(&self, now_ns: u64) {
        self.now_ns.store(now_ns, Ordering::Relaxed);
    }

    /// Moves the time forward by `dt_ns`.
    #[inline]
    pub fn advance_ns(&self, dt_ns: u64) {
        self.now_ns.fetch_add(dt_ns, Ordering::Relaxed);
    }
}

impl Clock for ManualClock {
    #[inline]
    fn now_ns(&self) -> u64 {
        self.now_ns.load(Ordering::Relaxed)
    }
}

/// A periodic or event-driven unit of work with one call inside the deadline.
///
/// The controller, the actuator bridge and the plant simulator implement it; a process's
/// `main` (or a lock-step harness) owns the loop, the ports and the clock, and calls:
///
/// 1. the implementor's constructor: size and allocate every buffer (the only allocations);
/// 2. [`start`](Task::start) once, before the first step: warm-up, first solve, anything that
///    may allocate or block;
/// 3. per iteration, [`step`](Task::step) with the newest input and the output slot (often
///    the loaned shared-memory sample itself), then, after the output has been sent,
///    [`after_step`](Task::after_step);
/// 4. [`stop`](Task::stop) once on shutdown.
///
/// The loop, not the task, receives and sends messages, so a task runs unchanged against
/// iceoryx2 ports, in-process channels or a lock-step simulator.
pub trait Task {
    /// What one step reads (e.g. a [`VehicleState`](crate::VehicleState)).
    type In;
    /// What one step writes (e.g. a [`Plan`](crate::Plan)).
    type Out;
    /// Why a call failed: `Copy`, no heap data, so it can leave `step` without allocating.
    type Error: Copy + Debug;

    /// Called once before the first [`step`](Task::step). May allocate, block and log.
    ///
    /// # Errors
    ///
    /// The task cannot run; the process should not enter its loop.
    fn start(&mut self) -> Result<(), Self::Error> {
        Ok(())
    }

    /// The only call inside the deadline: read `input`, write every field of `out` that the
    /// consumer reads. It must not allocate, block, take locks shared with other threads, or
    /// format strings (`tracing` spans with static names and numeric fields are fine).
    ///
    /// # Errors
    ///
    /// The step could not produce an output; whether `out` may still be sent is up to the
    /// task's documentation (an MPC reports solver outcomes in `out` as a status instead).
    fn step(&mut self, input: &Self::In, out: &mut Self::Out) -> Result<(), Self::Error>;

    /// Called after each step's output has been sent, outside the deadline: statistics,
    /// health reports, log flushes, parameter reloads.
    ///
    /// # Errors
    ///
    /// The housekeeping failed; the loop decides whether to go on.
    fn after_step(&mut self) -> Result<(), Self::Error> {
        Ok(())
    }

    /// Called once on shutdown, after the last step.
    ///
    /// # Errors
    ///
    /// Cleanup failed.
    fn stop(&mut self) -> Result<(), Self::Error> {
        Ok(())
    }
}
