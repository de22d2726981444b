//! The start-up every process binary shares: command line, configuration, signals, real-time
//! settings, the iceoryx2 node, the latency histograms and the peer monitor.

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::Arc;
use std::thread::JoinHandle;

use latency::{Histograms, Metric};
use serde::Deserialize;
use shared_types::ServiceNames;

use crate::config::ProcessSettings;
use crate::ipc::{self, IpcNode};
use crate::{finish, realtime};

/// The exit of process `name` whose `run` returned `result`: success, or the error printed
/// to stderr and failure.
pub fn exit_code(name: &str, result: Result<(), String>) -> ExitCode {
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("{name}: error: {e}");
            ExitCode::FAILURE
        }
    }
}

/// Flags every process takes.
#[derive(Debug, Clone, Default, clap::Args)]
pub struct CommonArgs {
    /// Configuration file (TOML); default: the built-in `config/stack/<process>.toml`.
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Overrides `[services] prefix`: the iceoryx2 services are `<prefix>/v1/<leaf>`.
    #[arg(long, value_name = "PREFIX")]
    pub service_prefix: Option<String>,
    /// Overrides `[process] iceoryx2_prefix` (iceoryx2's resource files).
    #[arg(long, value_name = "PREFIX")]
    pub iceoryx2_prefix: Option<String>,
    /// Overrides `[process] report_dir`.
    #[arg(long, value_name = "DIR")]
    pub report_dir: Option<PathBuf>,
    /// Overrides `[process] cpu` (`-1`: no pinning).
    #[arg(long, value_name = "CPU", allow_negative_numbers = true)]
    pub cpu: Option<i64>,
    /// Overrides `[process] fifo_priority` (`0`: the normal scheduler).
    #[arg(long, value_name = "PRIO")]
    pub fifo_priority: Option<i32>,
    /// Load and check the configuration (and build what it describes), print it, and exit
    /// without starting: exit code 0 if it is usable.
    #[arg(long)]
    pub check_config: bool,
}

/// The tables every process's file has besides its own: `[services]` and `[process]`.
#[derive(Debug, Clone, Default, Deserialize)]
pub struct Common {
    /// `[services]`: the service-name prefix.
    #[serde(default)]
    pub services: ServiceNames,
    /// `[process]`.
    #[serde(default)]
    pub process: ProcessSettings,
}

impl Common {
    /// The `[services]` and `[process]` tables of `file` with the command-line overrides
    /// applied and `[process]` validated ([`Common::apply_args`]).
    ///
    /// # Errors
    ///
    /// A message naming the file and key, or the bad flag.
    pub fn from_tables(
        services: ServiceNames,
        process: ProcessSettings,
        args: &CommonArgs,
        file: &str,
    ) -> Result<Self, String> {
        let mut common = Self { services, process };
        common.apply_args(args, file)?;
        Ok(common)
    }

    /// Applies the command-line overrides and validates `[process]`.
    ///
    /// # Errors
    ///
    /// A message naming the file and key, or the bad flag.
    pub fn apply_args(&mut self, args: &CommonArgs, file: &str) -> Result<(), String> {
        if let Some(p) = &args.service_prefix {
            self.services =
                ServiceNames::with_prefix(p).map_err(|e| format!("--service-prefix {p:?}: {e}"))?;
        }
        if let Some(p) = &args.iceoryx2_prefix {
            self.process.iceoryx2_prefix = p.clone();
        }
        if let Some(d) = &args.report_dir {
            self.process.report_dir = d.clone();
        }
        if let Some(cpu) = args.cpu {
            self.process.cpu = usize::try_from(cpu).ok();
        }
        if let Some(prio) = args.fifo_priority {
            self.process.fifo_priority = (prio != 0).then_some(prio);
        }
        self.process.validate(file).map_err(|e| e.to_string())
    }
}

/// For `--check-config`: prints that `file` is usable for `name` with its effective
/// `[services]` and `[process]` settings.
pub fn print_checked(name: &str, file: &str, common: &Common) {
    println!(
        "{name}: {file} is usable: services {}/…, iceoryx2 prefix {:?}, cpu {:?}, \
         SCHED_FIFO {:?}, lock memory {}, reports in {}",
        common.services.ins.as_str().trim_end_matches("/ins"),
        common.process.iceoryx2_prefix,
        common.process.cpu,
        common.process.fifo_priority,
        common.process.lock_memory,
        common.process.report_dir.display()
    );
}

/// Installs the signal handlers, applies pinning, priority and memory locking (printing a
/// warning for each that is not granted), removes dead nodes' resources and creates the node
/// `name`. Prints one line per action to stderr, prefixed with `name`.
///
/// # Errors
///
/// A message if the signal handlers cannot be installed or the node cannot be created.
pub fn start(name: &str, settings: &ProcessSettings) -> Result<IpcNode, String> {
    crate::signal::install().map_err(|e| format!("installing signal handlers: {e}"))?;
    let applied = realtime::apply(settings);
    for w in &applied.warnings {
        eprintln!("{name}: warning: {w}");
    }
    eprintln!(
        "{name}: pid {}, cpu {:?}, SCHED_FIFO {:?}, memory locked {}",
        std::process::id(),
        applied.pinned_cpu,
        applied.fifo_priority,
        applied.memory_locked
    );
    let config = ipc::config(&settings.iceoryx2_prefix).map_err(|e| e.to_string())?;
    let (node, cleanup) = ipc::create_node(name, &config).map_err(|e| e.to_string())?;
    if cleanup.dead > 0 {
        eprintln!(
            "{name}: found {} dead node(s) under prefix {:?}, removed the resources of {}",
            cleanup.dead, settings.iceoryx2_prefix, cleanup.removed
        );
    }
    Ok(node)
}

/// Starts a thread that, every `period`, lists the nodes under the stack's iceoryx2
/// prefix, removes the resources of dead ones (a SIGKILLed peer) and prints to stderr when one
/// of `peers` appears, disappears or is found dead. It runs beside the loop, never in it (it
/// allocates), and stops when a shutdown is requested.
pub fn spawn_peer_monitor(
    name: &'static str,
    settings: &ProcessSettings,
    peers: &'static [&'static str],
    period: core::time::Duration,
) -> Option<std::thread::JoinHandle<()>> {
    let config = ipc::config(&settings.iceoryx2_prefix).ok()?;
    std::thread::Builder::new()
        .name(format!("{name}-peers"))
        .spawn(move || {
            let mut seen = vec![false; peers.len()];
            while !crate::signal::requested() {
                if let Ok(c) = ipc::remove_dead_nodes(&config)
                    && c.dead > 0
                {
                    eprintln!(
                        "{name}: {} dead node(s) found, resources of {} removed",
                        c.dead, c.removed
                    );
                }
                if let Ok(alive) = ipc::alive_node_names(&config) {
                    for (k, peer) in peers.iter().enumerate() {
                        let up = alive.iter().any(|n| n == peer);
                        if up != seen[k] {
                            let what = if up { "is up" } else { "is gone" };
                            eprintln!("{name}: peer {peer} {what}");
                            seen[k] = up;
                        }
                    }
                }
                // Sleep in small steps so that a shutdown is seen quickly.
                let mut left = period;
                while !left.is_zero() && !crate::signal::requested() {
                    let step = left.min(core::time::Duration::from_millis(50));
                    std::thread::sleep(step);
                    left -= step;
                }
            }
        })
        .ok()
}

/// A process started by [`start_measured`]: its node, the latency histograms its spans record
/// into, and the peer monitor.
pub struct Measured {
    /// The iceoryx2 node.
    pub node: IpcNode,
    /// The histograms of the process's metrics, installed as the global `tracing` subscriber.
    pub histograms: Arc<Histograms>,
    monitor: Option<JoinHandle<()>>,
}

/// [`start`] process `name`, with histograms for `metrics` installed as the global `tracing`
/// subscriber before and a [`spawn_peer_monitor`] of `peers` (once a second) after.
///
/// # Errors
///
/// A message if a subscriber is installed already, or from [`start`].
pub fn start_measured(
    name: &'static str,
    settings: &ProcessSettings,
    metrics: &[Metric],
    peers: &'static [&'static str],
) -> Result<Measured, String> {
    let histograms = Arc::new(Histograms::new(metrics));
    latency::install_global(Arc::clone(&histograms)).map_err(|e| e.to_string())?;
    let node = start(name, settings)?;
    let monitor = spawn_peer_monitor(name, settings, peers, core::time::Duration::from_secs(1));
    Ok(Measured {
        node,
        histograms,
        monitor,
    })
}

impl Measured {
    /// Stops the peer monitor, writes the latency report (with `extra`) to `dir` and prints
    /// its table and where it went ([`finish::write_report`]).
    ///
    /// # Errors
    ///
    /// The report could not be written.
    pub fn write_report(
        &mut self,
        name: &str,
        dir: &Path,
        extra: serde_json::Value,
    ) -> Result<(), String> {
        let path = finish::write_report(name, &self.histograms, dir, self.monitor.take(), extra)?;
        eprintln!("{name}: report written to {}", path.display());
        Ok(())
    }
}
