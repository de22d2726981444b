//! The `[process]` table of a process's configuration file, and the loader.

use std::path::{Path, PathBuf};

use model::config::{ConfigError, Validator, parse_toml, read_file};
use serde::Deserialize;
use serde::de::DeserializeOwned;

/// Settings every process has, from the `[process]` table of its TOML file:
///
/// ```toml
/// [process]
/// iceoryx2_prefix = "ramp_"   # prefix of iceoryx2's files in /dev/shm and /tmp/iceoryx2
/// cpu = 1                     # pin the process to this CPU (omit: no pinning)
/// fifo_priority = 80          # SCHED_FIFO priority 1..=99 (omit: the normal scheduler)
/// lock_memory = true          # mlockall(MCL_CURRENT | MCL_FUTURE)
/// report_dir = "out/stack"    # where the latency report is written on exit
/// peer_timeout_s = 30.0       # wait for peers at start-up (s): then give up or warn
/// ```
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ProcessSettings {
    /// Prefix of iceoryx2's resource files; processes of one stack share it. Default `ramp_`.
    #[serde(default = "default_iceoryx2_prefix")]
    pub iceoryx2_prefix: String,
    /// CPU to pin the process to (`None`: no pinning). Default none.
    #[serde(default)]
    pub cpu: Option<usize>,
    /// SCHED_FIFO priority in `1..=99` (`None`: the default scheduler). Default none.
    #[serde(default)]
    pub fifo_priority: Option<i32>,
    /// Lock all current and future pages in RAM (`mlockall`). Default false.
    #[serde(default)]
    pub lock_memory: bool,
    /// Directory of the latency report. Default `out/stack`.
    #[serde(default = "default_report_dir")]
    pub report_dir: PathBuf,
    /// How long to wait for peers at start-up (s): `plant_sim` gives up after it, the
    /// others print a warning and go on waiting. Default 30.
    #[serde(default = "default_peer_timeout_s")]
    pub peer_timeout_s: f64,
}

fn default_iceoryx2_prefix() -> String {
    "ramp_".to_owned()
}

fn default_report_dir() -> PathBuf {
    PathBuf::from("out/stack")
}

fn default_peer_timeout_s() -> f64 {
    30.0
}

impl Default for ProcessSettings {
    fn default() -> Self {
        Self {
            iceoryx2_prefix: default_iceoryx2_prefix(),
            cpu: None,
            fifo_priority: None,
            lock_memory: false,
            report_dir: default_report_dir(),
            peer_timeout_s: default_peer_timeout_s(),
        }
    }
}

impl ProcessSettings {
    /// Checks the values: a prefix iceoryx2 accepts as a file-name prefix (ASCII letters,
    /// digits, `_`, `-`, `.`, at most 32 bytes), a CPU that exists, a priority in `1..=99`, a
    /// positive finite timeout.
    ///
    /// # Errors
    ///
    /// [`ConfigError::Invalid`] naming `file` and the key.
    pub fn validate(&self, file: &str) -> Result<(), ConfigError> {
        let v = Validator::new(file);
        let p = &self.iceoryx2_prefix;
        if p.is_empty()
            || p.len() > 32
            || !p
                .bytes()
                .all(|b| b.is_ascii_alphanumeric() || matches!(b, b'_' | b'-' | b'.'))
        {
            return Err(v.invalid(
                "process.iceoryx2_prefix",
                format!("must be 1 to 32 ASCII letters, digits, '_', '-' or '.', got {p:?}"),
            ));
        }
        if let Some(cpu) = self.cpu {
            let n = std::thread::available_parallelism().map_or(1, |n| n.get());
            let online = core_affinity::get_core_ids().map_or(n, |ids| ids.len().max(n));
            if cpu >= online {
                return Err(v.invalid(
                    "process.cpu",
                    format!("is {cpu}, but this machine has CPUs 0..={}", online - 1),
                ));
            }
        }
        if let Some(prio) = self.fifo_priority
            && !(1..=99).contains(&prio)
        {
            return Err(v.invalid(
                "process.fifo_priority",
                format!("must be in 1..=99, got {prio}"),
            ));
        }
        v.positive("process.peer_timeout_s", self.peer_timeout_s)
    }
}

/// Loads a process's configuration: the TOML file at `path`, or the built-in text
/// `builtin` (named `builtin_name` in errors) when `path` is `None`. Unknown keys are errors.
///
/// # Errors
///
/// [`ConfigError`] naming the file (and key) that could not be read or parsed.
pub fn load_config<T: DeserializeOwned>(
    path: Option<&Path>,
    builtin_name: &str,
    builtin: &str,
) -> Result<(T, String), ConfigError> {
    match path {
        Some(p) => {
            let name = p.display().to_string();
            let text = read_file(p)?;
            Ok((parse_toml(&name, &text)?, name))
        }
        None => {
            let name = format!("{builtin_name} (built in)");
            Ok((parse_toml(&name, builtin)?, name))
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Deserialize)]
    #[serde(deny_unknown_fields)]
    struct File {
        process: ProcessSettings,
    }

    fn parse(text: &str) -> Result<ProcessSettings, ConfigError> {
        let f: File = parse_toml("t.toml", text)?;
        f.process.validate("t.toml")?;
        Ok(f.process)
    }

    #[test]
    fn defaults_and_errors_name_the_key() {
        let p = parse("[process]\n").unwrap();
        assert_eq!(p, ProcessSettings::default());
        let e = parse("[process]\nfifo_priority = 0\n")
            .unwrap_err()
            .to_string();
        assert!(e.contains("process.fifo_priority"), "{e}");
        let e = parse("[process]\ncpu = 4096\n").unwrap_err().to_string();
        assert!(e.contains("process.cpu"), "{e}");
        let e = parse("[process]\niceoryx2_prefix = \"a/b\"\n")
            .unwrap_err()
            .to_string();
        assert!(e.contains("iceoryx2_prefix"), "{e}");
        let e = parse("[process]\nlock_memroy = true\n")
            .unwrap_err()
            .to_string();
        assert!(e.contains("lock_memroy"), "{e}");
        let e = parse("[process]\npeer_timeout_s = -1\n")
            .unwrap_err()
            .to_string();
        assert!(e.contains("peer_timeout_s"), "{e}");
    }
}
