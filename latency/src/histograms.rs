//! The fixed table of histograms of one process.

use core::fmt;
use std::sync::Mutex;

use hdrhistogram::Histogram;
use serde::{Deserialize, Serialize};

/// Largest value a histogram holds (ns): 10 s. Larger values are recorded as this.
pub const MAX_RECORDED_NS: u64 = 10_000_000_000;

/// What a metric measures.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum MetricKind {
    /// The duration of a `tracing` span, from enter to exit (recorded by
    /// [`SpanLatencyLayer`](crate::SpanLatencyLayer)).
    Span,
    /// A value the loop measures itself and records with [`Histograms::record`].
    Value,
}

/// One metric of a process: a name and what it means.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct Metric {
    /// For a [`MetricKind::Span`], the span's name as given to `tracing::span!`.
    pub name: &'static str,
    /// Span or value.
    pub kind: MetricKind,
    /// One line on what is measured, for the report.
    pub doc: &'static str,
}

impl Metric {
    /// A span metric.
    pub const fn span(name: &'static str, doc: &'static str) -> Self {
        Self {
            name,
            kind: MetricKind::Span,
            doc,
        }
    }

    /// A value metric.
    pub const fn value(name: &'static str, doc: &'static str) -> Self {
        Self {
            name,
            kind: MetricKind::Value,
            doc,
        }
    }
}

/// The index of a metric in its [`Histograms`], looked up once at start-up.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct MetricId(pub(crate) usize);

/// A metric name that was not registered.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct UnknownMetric(pub String);

impl fmt::Display for UnknownMetric {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "no metric named `{}` was registered", self.0)
    }
}

impl core::error::Error for UnknownMetric {}

/// One histogram per [`Metric`], all allocated by [`Histograms::new`]. Recording takes an
/// uncontended lock (the loop is the only writer; the report is read after it stops) and
/// never allocates: values are clamped into `1..=MAX_RECORDED_NS`.
#[derive(Debug)]
pub struct Histograms {
    metrics: Vec<Metric>,
    hists: Vec<Mutex<Histogram<u64>>>,
    /// Values above [`MAX_RECORDED_NS`], per metric.
    clamped: Vec<Mutex<u64>>,
}

impl Histograms {
    /// Histograms for `metrics` (names must be unique; a repeated name is recorded under
    /// its first entry).
    pub fn new(metrics: &[Metric]) -> Self {
        let hists = metrics
            .iter()
            .map(|_| {
                let h = Histogram::<u64>::new_with_bounds(1, MAX_RECORDED_NS, 3)
                    .expect("1 ns .. 10 s at 3 significant digits is a valid histogram");
                Mutex::new(h)
            })
            .collect();
        Self {
            metrics: metrics.to_vec(),
            hists,
            clamped: metrics.iter().map(|_| Mutex::new(0)).collect(),
        }
    }

    /// The metrics, in registration order.
    pub fn metrics(&self) -> &[Metric] {
        &self.metrics
    }

    /// The id of the metric `name`.
    ///
    /// # Errors
    ///
    /// [`UnknownMetric`] if no metric has that name.
    pub fn id(&self, name: &str) -> Result<MetricId, UnknownMetric> {
        self.metrics
            .iter()
            .position(|m| m.name == name)
            .map(MetricId)
            .ok_or_else(|| UnknownMetric(name.to_owned()))
    }

    /// The id of the span metric `name`, if registered (used by the layer).
    pub(crate) fn span_id(&self, name: &str) -> Option<MetricId> {
        self.metrics
            .iter()
            .position(|m| m.kind == MetricKind::Span && m.name == name)
            .map(MetricId)
    }

    /// Records `ns` nanoseconds under `id`. Allocation-free.
    #[inline]
    pub fn record(&self, id: MetricId, ns: u64) {
        let v = ns.clamp(1, MAX_RECORDED_NS);
        if ns > MAX_RECORDED_NS
            && let Ok(mut c) = self.clamped[id.0].lock()
        {
            *c += 1;
        }
        if let Ok(mut h) = self.hists[id.0].lock() {
            // In bounds by the clamp: cannot fail, cannot resize.
            let _ = h.record(v);
        }
    }

    /// Number of values recorded under `id`.
    pub fn count(&self, id: MetricId) -> u64 {
        self.hists[id.0].lock().map_or(0, |h| h.len())
    }

    /// Forgets every recorded value (e.g. after a warm-up).
    pub fn reset(&self) {
        for h in &self.hists {
            if let Ok(mut h) = h.lock() {
                h.reset();
            }
        }
        for c in &self.clamped {
            if let Ok(mut c) = c.lock() {
                *c = 0;
            }
        }
    }

    /// A snapshot of `id`: `(count, p50, p99, p99.9, max, mean)` in ns, and the number of
    /// values above [`MAX_RECORDED_NS`].
    pub(crate) fn summary(&self, id: MetricId) -> (u64, [u64; 4], f64, u64) {
        let clamped = self.clamped[id.0].lock().map_or(0, |c| *c);
        match self.hists[id.0].lock() {
            Ok(h) if !h.is_empty() => (
                h.len(),
                [
                    h.value_at_quantile(0.5),
                    h.value_at_quantile(0.99),
                    h.value_at_quantile(0.999),
                    h.max(),
                ],
                h.mean(),
                clamped,
            ),
            _ => (0, [0; 4], 0.0, clamped),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn records_and_summarises() {
        let h = Histograms::new(&[Metric::value("a", ""), Metric::span("b", "")]);
        let a = h.id("a").unwrap();
        for v in 1..=1000u64 {
            h.record(a, v * 1000);
        }
        h.record(a, u64::MAX);
        let (n, [p50, p99, p999, max], _, clamped) = h.summary(a);
        assert_eq!((n, clamped), (1001, 1));
        assert!((p50 as f64 - 500_000.0).abs() < 2500.0, "{p50}");
        assert!((p99 as f64 - 990_000.0).abs() < 5000.0, "{p99}");
        assert!(p999 >= p99);
        assert!((max as f64 - MAX_RECORDED_NS as f64).abs() < 1e7);
        assert!(h.id("zz").is_err());
        assert_eq!(h.span_id("a"), None);
        assert_eq!(h.span_id("b"), Some(MetricId(1)));
        h.reset();
        assert_eq!(h.count(a), 0);
    }
}
