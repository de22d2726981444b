//! The monotonic clock helpers and the `Task` contract.

use shared_types::rt::{Clock, ManualClock, MonotonicClock, Task, now_ns, sleep_until_ns};

#[test]
fn now_ns_is_monotonic_and_matches_std_instant_rate() {
    let t0 = now_ns();
    let i0 = std::time::Instant::now();
    let mut last = t0;
    for _ in 0..10_000 {
        let t = now_ns();
        assert!(t >= last);
        last = t;
    }
    std::thread::sleep(std::time::Duration::from_millis(5));
    let dt = now_ns() - t0;
    let di = i0.elapsed().as_nanos() as u64;
    assert!(dt >= 5_000_000, "{dt}");
    // Same clock, so the two intervals agree closely.
    assert!(dt.abs_diff(di) < 2_000_000, "{dt} vs {di}");
    assert!(MonotonicClock.now_ns() >= t0);
}

#[test]
fn now_ns_is_clock_monotonic() {
    // What another process would read: CLOCK_MONOTONIC itself.
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    let before = now_ns();
    // SAFETY: valid, writable timespec.
    assert_eq!(
        unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) },
        0
    );
    let after = now_ns();
    let raw = ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64;
    assert!(before <= raw && raw <= after);
}

#[test]
fn sleep_until_absolute_deadline() {
    // A deadline in the past returns at once.
    let t0 = now_ns();
    sleep_until_ns(t0.saturating_sub(1_000_000)).unwrap();
    sleep_until_ns(0).unwrap();
    // A deadline in the future is not returned from early.
    let deadline = now_ns() + 3_000_000;
    sleep_until_ns(deadline).unwrap();
    assert!(now_ns() >= deadline);
}

#[test]
fn manual_clock() {
    let c = ManualClock::new(100);
    assert_eq!(c.now_ns(), 100);
    c.advance_ns(1_000_000);
    assert_eq!(c.now_ns(), 1_000_100);
    c.set_ns(5);
    assert_eq!(c.now_ns(), 5);
}

/// A toy task: integrates its input, fails on a negative input.
#[derive(Default)]
struct Integrator {
    sum: f64,
    started: bool,
    housekeeping: u32,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum IntegratorError {
    Negative,
}

impl Task for Integrator {
    type In = f64;
    type Out = f64;
    type Error = IntegratorError;

    fn start(&mut self) -> Result<(), Self::Error> {
        self.started = true;
        Ok(())
    }

    fn step(&mut self, input: &f64, out: &mut f64) -> Result<(), Self::Error> {
        if *input < 0.0 {
            return Err(IntegratorError::Negative);
        }
        self.sum += input;
        *out = self.sum;
        Ok(())
    }

    fn after_step(&mut self) -> Result<(), Self::Error> {
        self.housekeeping += 1;
        Ok(())
    }
}

/// A generic loop, as a process's `main` or a lock-step harness would run it.
fn run<T: Task>(task: &mut T, inputs: &[T::In], out: &mut T::Out) -> Result<(), T::Error> {
    task.start()?;
    for input in inputs {
        task.step(input, out)?;
        task.after_step()?;
    }
    task.stop()
}

#[test]
fn task_lifecycle() {
    let mut task = Integrator::default();
    let mut out = 0.0;
    run(&mut task, &[1.0, 2.0, 3.5], &mut out).unwrap();
    assert!(task.started);
    assert_eq!(out, 6.5);
    assert_eq!(task.housekeeping, 3);
    assert_eq!(
        run(&mut task, &[1.0, -1.0], &mut out),
        Err(IntegratorError::Negative)
    );
    assert_eq!(out, 7.5);
}
