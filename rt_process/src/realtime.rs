//! CPU pinning, SCHED_FIFO priority and memory locking, each optional and each degrading to a
//! warning where the OS does not permit it (an unprivileged container, a CI machine).

use crate::config::ProcessSettings;

/// What [`apply`] achieved; the warnings say what was asked for and not granted.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Applied {
    /// The CPU the process is pinned to.
    pub pinned_cpu: Option<usize>,
    /// The SCHED_FIFO priority in force.
    pub fifo_priority: Option<i32>,
    /// Whether `mlockall` succeeded.
    pub memory_locked: bool,
    /// One line per setting that could not be applied.
    pub warnings: Vec<String>,
}

/// Pins the calling thread to CPU `cpu`; the error says why not (no such CPU available to the
/// process, or the OS refused).
pub fn pin_current_thread(cpu: usize) -> Result<(), String> {
    let found = core_affinity::get_core_ids()
        .unwrap_or_default()
        .into_iter()
        .find(|c| c.id == cpu);
    match found {
        Some(core) if core_affinity::set_for_current(core) => Ok(()),
        Some(_) => Err(format!(
            "could not pin to CPU {cpu} (sched_setaffinity refused)"
        )),
        None => Err(format!("CPU {cpu} is not available to this process")),
    }
}

/// Applies the pinning, priority and memory locking of `settings` to the calling thread (pin,
/// priority) and the process (memory). Call it on the loop's thread, at start-up.
pub fn apply(settings: &ProcessSettings) -> Applied {
    let mut out = Applied::default();
    if let Some(cpu) = settings.cpu {
        match pin_current_thread(cpu) {
            Ok(()) => out.pinned_cpu = Some(cpu),
            Err(why) => out.warnings.push(format!("{why}; not pinned")),
        }
    }
    if let Some(prio) = settings.fifo_priority {
        let param = libc::sched_param {
            sched_priority: prio,
        };
        // SAFETY: `param` is a valid `sched_param` for the duration of the call; pid 0 is the
        // calling thread.
        let rc = unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) };
        if rc == 0 {
            out.fifo_priority = Some(prio);
        } else {
            out.warnings.push(format!(
                "SCHED_FIFO priority {prio} not granted ({}); running on the normal \
                 scheduler (needs CAP_SYS_NICE or an rtprio limit, see deploy/README.md)",
                std::io::Error::last_os_error()
            ));
        }
    }
    if settings.lock_memory {
        // SAFETY: plain system call without pointers.
        let rc = unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) };
        if rc == 0 {
            out.memory_locked = true;
        } else {
            out.warnings.push(format!(
                "mlockall not granted ({}); pages may be swapped out (needs CAP_IPC_LOCK or \
                 a memlock limit, see deploy/README.md)",
                std::io::Error::last_os_error()
            ));
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nothing_asked_nothing_done() {
        assert_eq!(apply(&ProcessSettings::default()), Applied::default());
    }

    #[test]
    fn pinning_to_cpu_0_works_or_warns() {
        let a = apply(&ProcessSettings {
            cpu: Some(0),
            ..ProcessSettings::default()
        });
        assert!(a.pinned_cpu == Some(0) || a.warnings.len() == 1, "{a:?}");
    }
}
