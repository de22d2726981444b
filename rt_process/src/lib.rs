//! What every real-time process of ramp does around its loop (DESIGN.md §5, issue 7):
//!
//! - [`config`]: the `[process]` table every process's TOML file has (iceoryx2 resource
//!   prefix, CPU, SCHED_FIFO priority, memory locking, report directory, peer timeout) and the
//!   loader that names the file and key of a bad value;
//! - [`realtime`]: CPU pinning (core_affinity), SCHED_FIFO and `mlockall`, each degrading to a
//!   warning where the OS does not permit it;
//! - [`signal`]: SIGINT/SIGTERM set a flag the loops poll (no allocation, no lock);
//! - [`ipc`]: the iceoryx2 node (with the stale resources of dead nodes removed first), the
//!   event services that wake the event-driven loops, and waiting for peers.
//!
//! - [`health`]: the `Health` report each process publishes at 10 Hz;
//! - [`driver`]: the main loop around a process's iteration (signals, a silent peer, the
//!   steady-state samples, the last health report);
//! - [`startup`]: the flags and start-up sequence every process binary shares;
//! - [`finish`]: the loop driven with steady-state allocation accounting, and the latency
//!   report written at the end.
//!
//! The loops themselves live in their crates (`plant::process`, `estimator_bridge::process`,
//! `controller::process`, `actuator_bridge::process`).

pub mod config;
pub mod driver;
pub mod finish;
pub mod health;
pub mod ipc;
pub mod realtime;
pub mod signal;
pub mod startup;

pub use config::{ProcessSettings, load_config};
