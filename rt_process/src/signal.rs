//! SIGINT and SIGTERM set a process-wide flag that the loops poll; nothing else happens in
//! the handler (async-signal-safe: one atomic store).
//!
//! The handlers are installed without `SA_RESTART`, so a blocking call (an iceoryx2 listener
//! wait, `clock_nanosleep`) returns early on a signal and the loop sees the flag at once.
//! iceoryx2 nodes of ramp processes are created with `SignalHandlingMode::Disabled` so that
//! iceoryx2 does not install handlers of its own.

use core::sync::atomic::{AtomicBool, AtomicI32, Ordering};

static SHUTDOWN: AtomicBool = AtomicBool::new(false);
static SIGNAL: AtomicI32 = AtomicI32::new(0);

extern "C" fn on_signal(sig: libc::c_int) {
    SIGNAL.store(sig, Ordering::Relaxed);
    SHUTDOWN.store(true, Ordering::Release);
}

/// Installs the SIGINT and SIGTERM handlers (once, at start-up).
///
/// # Errors
///
/// The OS error of `sigaction`.
pub fn install() -> std::io::Result<()> {
    for sig in [libc::SIGINT, libc::SIGTERM] {
        // SAFETY: a zeroed `sigaction` is a valid value to fill in; the handler only stores
        // to atomics (async-signal-safe); the pointers are valid for the call.
        let rc = unsafe {
            let mut action: libc::sigaction = core::mem::zeroed();
            action.sa_sigaction = on_signal as extern "C" fn(libc::c_int) as usize;
            action.sa_flags = 0;
            libc::sigemptyset(&mut action.sa_mask);
            libc::sigaction(sig, &action, core::ptr::null_mut())
        };
        if rc != 0 {
            return Err(std::io::Error::last_os_error());
        }
    }
    Ok(())
}

/// Whether SIGINT or SIGTERM arrived (or [`request`] was called).
#[inline]
pub fn requested() -> bool {
    SHUTDOWN.load(Ordering::Acquire)
}

/// The signal that requested the shutdown, if one did.
pub fn signal() -> Option<i32> {
    match SIGNAL.load(Ordering::Relaxed) {
        0 => None,
        s => Some(s),
    }
}

/// Requests a shutdown from inside the process (a fatal error, the end of a run).
pub fn request() {
    SHUTDOWN.store(true, Ordering::Release);
}
