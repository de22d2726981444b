//! The latency report a process writes on exit: JSON for tools, a table for people.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::histograms::{Histograms, MetricId, MetricKind};

/// One metric's distribution (µs).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MetricReport {
    /// The metric's name (a span name or a value name such as `ipc.state`).
    pub name: String,
    /// Span or value.
    pub kind: MetricKind,
    /// What it measures.
    pub doc: String,
    /// Values recorded.
    pub count: u64,
    /// Median (µs).
    pub p50_us: f64,
    /// 99th percentile (µs).
    pub p99_us: f64,
    /// 99.9th percentile (µs).
    pub p999_us: f64,
    /// Largest (µs).
    pub max_us: f64,
    /// Mean (µs).
    pub mean_us: f64,
    /// Values above the histogram range (10 s), recorded as 10 s.
    pub clamped: u64,
}

/// What one process measured.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Report {
    /// The process (`plant_sim`, `estimator_bridge`, `controller`, `actuator_bridge`).
    pub process: String,
    /// OS process id.
    pub pid: u32,
    /// One entry per registered metric, in registration order.
    pub metrics: Vec<MetricReport>,
    /// Process-specific results (iterations, allocations in the loop, lap outcome, ...).
    pub extra: serde_json::Value,
}

/// Why a report could not be written or read.
#[derive(Debug)]
pub enum ReportError {
    /// A file could not be written or read.
    Io {
        /// The file.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// A file is not a report.
    Parse {
        /// The file.
        path: PathBuf,
        /// Why.
        message: String,
    },
}

impl std::fmt::Display for ReportError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Io { path, source } => write!(f, "{}: {source}", path.display()),
            Self::Parse { path, message } => {
                write!(f, "{}: not a latency report: {message}", path.display())
            }
        }
    }
}

impl core::error::Error for ReportError {}

fn us(ns: u64) -> f64 {
    ns as f64 * 1e-3
}

impl Report {
    /// The report of `histograms` for `process`, with `extra` results.
    pub fn new(process: &str, histograms: &Histograms, extra: serde_json::Value) -> Self {
        let metrics = histograms
            .metrics()
            .iter()
            .enumerate()
            .map(|(i, m)| {
                let (count, [p50, p99, p999, max], mean, clamped) = histograms.summary(MetricId(i));
                MetricReport {
                    name: m.name.to_owned(),
                    kind: m.kind,
                    doc: m.doc.to_owned(),
                    count,
                    p50_us: us(p50),
                    p99_us: us(p99),
                    p999_us: us(p999),
                    max_us: us(max),
                    mean_us: mean * 1e-3,
                    clamped,
                }
            })
            .collect();
        Self {
            process: process.to_owned(),
            pid: std::process::id(),
            metrics,
            extra,
        }
    }

    /// The metric `name`, if present.
    pub fn metric(&self, name: &str) -> Option<&MetricReport> {
        self.metrics.iter().find(|m| m.name == name)
    }

    /// The report as a text table (µs).
    pub fn table(&self) -> String {
        let mut s = String::new();
        let _ = writeln!(s, "latency of {} (pid {}), µs", self.process, self.pid);
        let _ = writeln!(
            s,
            "{:<24} {:>5} {:>9} {:>10} {:>10} {:>10} {:>10}",
            "metric", "kind", "count", "p50", "p99", "p99.9", "max"
        );
        for m in &self.metrics {
            let kind = match m.kind {
                MetricKind::Span => "span",
                MetricKind::Value => "value",
            };
            let _ = writeln!(
                s,
                "{:<24} {:>5} {:>9} {:>10.1} {:>10.1} {:>10.1} {:>10.1}",
                m.name, kind, m.count, m.p50_us, m.p99_us, m.p999_us, m.max_us
            );
        }
        s
    }

    /// Writes `<dir>/<process>.latency.json` and `<dir>/<process>.latency.txt` (creating
    /// `dir`) and returns the JSON file's path.
    ///
    /// # Errors
    ///
    /// [`ReportError::Io`] naming the file that could not be written.
    pub fn write(&self, dir: &Path) -> Result<PathBuf, ReportError> {
        let io = |path: &Path| {
            let path = path.to_owned();
            move |source| ReportError::Io { path, source }
        };
        std::fs::create_dir_all(dir).map_err(io(dir))?;
        let json = dir.join(format!("{}.latency.json", self.process));
        let text = serde_json::to_string_pretty(self).expect("a report serializes");
        std::fs::write(&json, text + "\n").map_err(io(&json))?;
        let txt = dir.join(format!("{}.latency.txt", self.process));
        std::fs::write(&txt, self.table()).map_err(io(&txt))?;
        Ok(json)
    }

    /// Reads a report written by [`Report::write`].
    ///
    /// # Errors
    ///
    /// [`ReportError`] naming the file.
    pub fn read(path: &Path) -> Result<Self, ReportError> {
        let text = std::fs::read_to_string(path).map_err(|source| ReportError::Io {
            path: path.to_owned(),
            source,
        })?;
        serde_json::from_str(&text).map_err(|e| ReportError::Parse {
            path: path.to_owned(),
            message: e.to_string(),
        })
    }
}
