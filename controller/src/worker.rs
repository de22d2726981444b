//! One persistent helper thread for the particles' work ([`crate::sqp::SqpSettings::threads`]).
//!
//! The particles are independent given the nominal, so their re-simulation and linearization
//! split into two halves: [`Worker::join`] hands one half to the helper and runs the other on
//! the calling thread. The helper is started once, in [`Worker::start`]; a join passes it a
//! pointer to a closure on the caller's stack through one preallocated slot and waits for it,
//! so the steady state allocates nothing (`tests/alloc_rti.rs`) and spawns nothing. Each
//! particle is computed by the same code whichever thread runs it, so the result is
//! bit-identical to one thread (`tests/ra_fast_paths.rs`). The QP's Gram updates split the
//! same way, by output columns (`qp::condensed_ipm`, `kernels::gram_lower`).
//!
//! The caller waits for the helper by spinning, then yielding. The helper spins for
//! [`SPIN_BEFORE_PARK`] after a job (the next one of the same SQP iteration usually follows
//! within that) and then parks, so between ticks it costs the second core nothing. Two
//! threads pay only when the helper has a core of its own: it inherits the caller's CPU
//! affinity, and a pinned controller would share its core with it.

use std::cell::{Cell, UnsafeCell};
use std::panic::{AssertUnwindSafe, catch_unwind};
use std::sync::Arc;
use std::sync::atomic::{AtomicU32, Ordering};
use std::thread::{self, JoinHandle, Thread};
use std::time::{Duration, Instant};

const IDLE: u32 = 0;
const POSTED: u32 = 1;
const DONE: u32 = 2;
const PANICKED: u32 = 3;
const QUIT: u32 = 4;

/// How long the helper keeps spinning for the next job before it parks: the jobs of one SQP
/// iteration (the particles at the iterate, their linearization, each line-search trial)
/// follow each other within tens of µs.
pub const SPIN_BEFORE_PARK: Duration = Duration::from_micros(200);

/// A job: a type-erased `&mut Option<F>` on the caller's stack and the function that runs it.
#[derive(Clone, Copy)]
struct Job {
    run: unsafe fn(*mut ()),
    data: *mut (),
}

/// The handoff between the caller and the helper.
struct Slot {
    state: AtomicU32,
    job: UnsafeCell<Option<Job>>,
}

// SAFETY: `job` is written by the caller only while the state is IDLE (the helper does not
// read it then) and read by the helper only after it saw POSTED (Acquire), which the caller
// stores (Release) after writing it; the closure it points to is `Send`.
unsafe impl Send for Slot {}
unsafe impl Sync for Slot {}

/// The helper thread. Not `Sync`: one thread at a time posts jobs, and [`Worker::join`] is
/// not reentrant (checked), so the slot holds at most one job.
pub struct Worker {
    slot: Arc<Slot>,
    thread: Thread,
    handle: Option<JoinHandle<()>>,
    /// A join is in progress.
    busy: Cell<bool>,
}

impl Worker {
    /// Start the helper thread (it inherits the caller's CPU affinity and scheduling).
    pub fn start() -> std::io::Result<Self> {
        let slot = Arc::new(Slot {
            state: AtomicU32::new(IDLE),
            job: UnsafeCell::new(None),
        });
        let theirs = Arc::clone(&slot);
        let handle = thread::Builder::new()
            .name("ramp-particles".into())
            .spawn(move || helper_loop(&theirs))?;
        Ok(Self {
            slot,
            thread: handle.thread().clone(),
            handle: Some(handle),
            busy: Cell::new(false),
        })
    }

    /// Run `theirs` on the helper and `ours` on this thread; return `ours`' result once both
    /// are done. A panic in `theirs` is raised here after both finished.
    pub fn join<A, B, R>(&self, theirs: A, ours: B) -> R
    where
        A: FnOnce() + Send,
        B: FnOnce() -> R,
    {
        /// Run the `Option<A>` behind `p` once.
        ///
        /// # Safety
        /// `p` must point to a live `Option<A>`.
        unsafe fn trampoline<A: FnOnce()>(p: *mut ()) {
            // SAFETY: the caller of `join` keeps the `Option<A>` alive until DONE.
            let f = unsafe { &mut *p.cast::<Option<A>>() };
            if let Some(f) = f.take() {
                f();
            }
        }
        assert!(
            !self.busy.replace(true),
            "Worker::join called from inside a join"
        );
        let mut theirs = Some(theirs);
        debug_assert_eq!(self.slot.state.load(Ordering::Acquire), IDLE);
        // SAFETY: the helper is IDLE and does not touch `job` (see `Slot`).
        unsafe {
            *self.slot.job.get() = Some(Job {
                run: trampoline::<A>,
                data: (&mut theirs as *mut Option<A>).cast(),
            });
        }
        self.slot.state.store(POSTED, Ordering::Release);
        self.thread.unpark();
        // Wait for the helper even if `ours` panics: `theirs` borrows from this frame.
        let guard = WaitGuard {
            slot: &self.slot,
            busy: &self.busy,
        };
        let out = ours();
        assert!(!guard.finish(), "the particle worker thread panicked");
        out
    }
}

impl Slot {
    /// Wait until the posted job is done; returns whether it panicked. The slot is IDLE again.
    fn wait(&self) -> bool {
        let mut spins = 0u32;
        loop {
            let s = self.state.load(Ordering::Acquire);
            if s == DONE || s == PANICKED {
                self.state.store(IDLE, Ordering::Release);
                return s == PANICKED;
            }
            spins += 1;
            if spins < 1 << 12 {
                std::hint::spin_loop();
            } else {
                thread::yield_now();
            }
        }
    }
}

/// Waits for the helper to finish the posted job, also when unwinding, and ends the join.
struct WaitGuard<'a> {
    slot: &'a Slot,
    busy: &'a Cell<bool>,
}

impl WaitGuard<'_> {
    /// Wait and end the join; returns whether the job panicked.
    fn finish(self) -> bool {
        let panicked = self.slot.wait();
        self.busy.set(false);
        std::mem::forget(self);
        panicked
    }
}

impl Drop for WaitGuard<'_> {
    fn drop(&mut self) {
        self.slot.wait();
        self.busy.set(false);
    }
}

impl Drop for Worker {
    fn drop(&mut self) {
        self.slot.state.store(QUIT, Ordering::Release);
        self.thread.unpark();
        if let Some(h) = self.handle.take() {
            let _ = h.join();
        }
    }
}

fn helper_loop(slot: &Slot) {
    let mut last_job = Instant::now();
    loop {
        match slot.state.load(Ordering::Acquire) {
            POSTED => {
                // SAFETY: POSTED was stored (Release) after `job` was written.
                let job = unsafe { (*slot.job.get()).take() };
                let ok = job.is_none_or(|job| {
                    // SAFETY: the caller waits in `join` until DONE, so `data` is live.
                    catch_unwind(AssertUnwindSafe(|| unsafe { (job.run)(job.data) })).is_ok()
                });
                slot.state
                    .store(if ok { DONE } else { PANICKED }, Ordering::Release);
                last_job = Instant::now();
            }
            QUIT => return,
            _ => {
                if last_job.elapsed() < SPIN_BEFORE_PARK {
                    std::hint::spin_loop();
                } else {
                    thread::park();
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn both_halves_run_and_the_helper_is_reused() {
        let w = Worker::start().unwrap();
        for round in 0..100u64 {
            let (mut a, mut b) = (vec![0u64; 10], vec![0u64; 10]);
            let sum = w.join(
                || a.iter_mut().for_each(|v| *v = round),
                || {
                    b.iter_mut().for_each(|v| *v = round + 1);
                    b.iter().sum::<u64>()
                },
            );
            assert_eq!(sum, 10 * (round + 1));
            assert!(a.iter().all(|&v| v == round));
        }
    }

    #[test]
    fn a_join_inside_a_join_panics_and_leaves_the_worker_usable() {
        let w = Worker::start().unwrap();
        let r = catch_unwind(AssertUnwindSafe(|| w.join(|| (), || w.join(|| (), || ()))));
        assert!(r.is_err());
        let mut x = 0;
        w.join(|| x = 7, || ());
        assert_eq!(x, 7);
    }

    #[test]
    fn a_panic_on_the_helper_reaches_the_caller() {
        let w = Worker::start().unwrap();
        let r = catch_unwind(AssertUnwindSafe(|| w.join(|| panic!("boom"), || 1)));
        assert!(r.is_err());
        // The helper survives and takes the next job.
        let mut x = 0;
        w.join(|| x = 5, || ());
        assert_eq!(x, 5);
    }
}
