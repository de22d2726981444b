//! Spans timed by `SpanLatencyLayer` and values recorded into `Histograms` allocate nothing
//! after the first hit of each callsite (a counting global allocator, per thread).

use std::sync::Arc;

use latency::{Histograms, Metric, Report, SpanLatencyLayer};
use tracing_subscriber::layer::SubscriberExt;

#[global_allocator]
static GLOBAL: alloc_counter::Counting = alloc_counter::Counting;

fn work(h: &Histograms, v: latency::MetricId, k: u64) {
    let _outer = tracing::info_span!("outer").entered();
    {
        let _inner = tracing::info_span!("inner", k).entered();
        std::hint::black_box(k);
    }
    // A span that is not a metric is ignored.
    let _other = tracing::info_span!("unregistered").entered();
    h.record(v, 1000 + k);
}

#[test]
fn spans_and_values_do_not_allocate() {
    let hists = Arc::new(Histograms::new(&[
        Metric::span("outer", "outer span"),
        Metric::span("inner", "inner span"),
        Metric::value("value", "a value"),
    ]));
    let v = hists.id("value").unwrap();
    let subscriber = tracing_subscriber::registry().with(SpanLatencyLayer::new(Arc::clone(&hists)));
    tracing::subscriber::with_default(subscriber, || {
        for k in 0..10 {
            work(&hists, v, k);
        }
        let n = alloc_counter::allocations(|| {
            for k in 0..10_000 {
                work(&hists, v, k);
            }
        });
        assert_eq!(n, 0, "allocations over 10 000 iterations");
    });
    let report = Report::new("test", &hists, serde_json::Value::Null);
    let outer = report.metric("outer").unwrap();
    let inner = report.metric("inner").unwrap();
    assert_eq!((outer.count, inner.count), (10_010, 10_010));
    assert!(outer.p50_us >= inner.p50_us, "{}", report.table());
    assert_eq!(report.metric("value").unwrap().count, 10_010);
    assert!(report.metric("unregistered").is_none());
}

#[test]
fn report_round_trips_through_files() {
    let hists = Histograms::new(&[Metric::value("x", "x")]);
    hists.record(hists.id("x").unwrap(), 2_000);
    let report = Report::new("roundtrip", &hists, serde_json::json!({"k": 1}));
    let dir = std::env::temp_dir().join(format!("latency-test-{}", std::process::id()));
    let path = report.write(&dir).unwrap();
    let back = Report::read(&path).unwrap();
    assert_eq!(back, report);
    assert!(
        std::fs::read_to_string(dir.join("roundtrip.latency.txt"))
            .unwrap()
            .contains("x")
    );
    let _ = std::fs::remove_dir_all(&dir);
    assert!(Report::read(&dir.join("missing.json")).is_err());
}
