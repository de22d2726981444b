//! Latency histograms of ramp's processes (issue 7, DESIGN.md §5).
//!
//! ```text
//! tracing span enter/exit ──▶ SpanLatencyLayer ──┐
//!                                                ├──▶ Histograms (fixed table, allocated up front) ──▶ Report (JSON + table)
//! loop code: Histograms::record(id, ns) ─────────┘
//! ```
//!
//! A process lists every metric it will record ([`Metric`]: a span name or a measured value
//! such as an IPC latency) once at start-up; [`Histograms::new`] allocates one
//! [`hdrhistogram`] per metric (1 ns to 10 s, 3 significant digits). In the loop:
//!
//! - spans (`tracing::info_span!("estimate").entered()`) are timed by [`SpanLatencyLayer`],
//!   which maps the span's callsite to its histogram through a table filled when the callsite
//!   registers (once, at the first hit) and keeps the open spans on a fixed-size thread-local
//!   stack: no allocation per span;
//! - values that are not spans (IPC latency, end-to-end latency, loop lateness) are recorded
//!   directly with [`Histograms::record`].
//!
//! On exit a process turns its histograms into a [`Report`] (p50/p99/p99.9/max per metric)
//! and writes it as JSON and as a text table ([`Report::write`]).
//!
//! All times are `CLOCK_MONOTONIC` nanoseconds ([`shared_types::rt::now_ns`]); reports give
//! microseconds.

mod histograms;
mod layer;
mod report;

pub use histograms::{Histograms, MAX_RECORDED_NS, Metric, MetricId, MetricKind, UnknownMetric};
pub use layer::{SpanLatencyLayer, install_global};
pub use report::{MetricReport, Report, ReportError};
