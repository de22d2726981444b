//! The `tracing` layer that records span durations into [`Histograms`].

use std::cell::RefCell;
use std::sync::{Arc, RwLock};

use shared_types::rt::now_ns;
use tracing::callsite::Identifier;
use tracing::span::Id;
use tracing::subscriber::{Interest, SetGlobalDefaultError};
use tracing::{Metadata, Subscriber};
use tracing_subscriber::layer::{Context, Layer, SubscriberExt};
use tracing_subscriber::registry::LookupSpan;

use crate::histograms::{Histograms, MetricId};

/// Spans that may be open at once on one thread; deeper ones are not timed.
const MAX_OPEN: usize = 16;

/// An entered span: its id, when it was entered (ns) and its metric.
#[derive(Clone, Copy)]
struct Open {
    span: u64,
    entered_ns: u64,
    metric: Option<MetricId>,
}

/// The spans entered and not yet exited on this thread, innermost last (fixed capacity).
struct OpenSpans {
    len: usize,
    items: [Open; MAX_OPEN],
}

thread_local! {
    // `const` initialisation: first use on a thread does not allocate.
    static OPEN: RefCell<OpenSpans> = const {
        RefCell::new(OpenSpans {
            len: 0,
            items: [Open { span: 0, entered_ns: 0, metric: None }; MAX_OPEN],
        })
    };
}

/// Times every span whose name is a [`MetricKind::Span`](crate::MetricKind::Span) metric of
/// its [`Histograms`], from `enter` to `exit`, on the thread that entered it.
///
/// Callsites are matched to metrics by name once, when `tracing` registers them (the first
/// time each span is hit, which may allocate); after that a span costs a read lock, a scan of
/// a short table of callsite ids and two clock reads, and allocates nothing (with the
/// `Registry` of `tracing_subscriber`, whose span slots are pooled). Spans of other names are
/// ignored.
pub struct SpanLatencyLayer {
    histograms: Arc<Histograms>,
    callsites: RwLock<Vec<(Identifier, MetricId)>>,
}

impl SpanLatencyLayer {
    /// A layer recording into `histograms`.
    pub fn new(histograms: Arc<Histograms>) -> Self {
        Self {
            histograms,
            callsites: RwLock::new(Vec::with_capacity(64)),
        }
    }

    fn metric_of(&self, meta: &'static Metadata<'static>) -> Option<MetricId> {
        let id = meta.callsite();
        let table = self.callsites.read().ok()?;
        table.iter().find(|(c, _)| *c == id).map(|&(_, m)| m)
    }
}

impl<S> Layer<S> for SpanLatencyLayer
where
    S: Subscriber + for<'a> LookupSpan<'a>,
{
    fn register_callsite(&self, meta: &'static Metadata<'static>) -> Interest {
        if meta.is_span()
            && let Some(metric) = self.histograms.span_id(meta.name())
            && let Ok(mut table) = self.callsites.write()
            && !table.iter().any(|(c, _)| *c == meta.callsite())
        {
            table.push((meta.callsite(), metric));
        }
        Interest::always()
    }

    fn on_enter(&self, id: &Id, ctx: Context<'_, S>) {
        let metric = ctx.metadata(id).and_then(|m| self.metric_of(m));
        let entered_ns = now_ns();
        OPEN.with(|open| {
            let mut open = open.borrow_mut();
            let len = open.len;
            if len < MAX_OPEN {
                open.items[len] = Open {
                    span: id.into_u64(),
                    entered_ns,
                    metric,
                };
            }
            open.len = len + 1;
        });
    }

    fn on_exit(&self, id: &Id, _ctx: Context<'_, S>) {
        let now = now_ns();
        let span = id.into_u64();
        OPEN.with(|open| {
            let mut open = open.borrow_mut();
            if open.len == 0 {
                return;
            }
            let top = open.len - 1;
            if top < MAX_OPEN {
                // Spans exit innermost first; search down if one was exited out of order.
                if let Some(k) = (0..=top).rev().find(|&k| open.items[k].span == span) {
                    let item = open.items[k];
                    open.items.copy_within(k + 1..=top, k);
                    if let Some(m) = item.metric {
                        self.histograms
                            .record(m, now.saturating_sub(item.entered_ns));
                    }
                } else {
                    return;
                }
            }
            open.len = top;
        });
    }
}

/// Installs `Registry + SpanLatencyLayer(histograms)` as the process's global `tracing`
/// subscriber (once per process, at start-up).
///
/// # Errors
///
/// A global subscriber was already set.
pub fn install_global(histograms: Arc<Histograms>) -> Result<(), SetGlobalDefaultError> {
    let subscriber = tracing_subscriber::registry().with(SpanLatencyLayer::new(histograms));
    tracing::subscriber::set_global_default(subscriber)
}
