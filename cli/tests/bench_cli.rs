//! `ramp bench` arguments that cannot run fail with a clear message before any work starts.

use std::process::Command;

fn ramp_bench(args: &[&str]) -> (bool, String) {
    let o = Command::new(env!("CARGO_BIN_EXE_ramp"))
        .arg("bench")
        .args(args)
        .output()
        .unwrap();
    (
        o.status.success(),
        String::from_utf8_lossy(&o.stderr).into_owned(),
    )
}

/// The reports of a `ramp bench … --json` that prints several (one per backend or run).
fn ramp_bench_json(args: &[&str]) -> Vec<serde_json::Value> {
    let o = Command::new(env!("CARGO_BIN_EXE_ramp"))
        .arg("bench")
        .args(args)
        .arg("--json")
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let reports: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    reports.as_array().expect("a list of reports").clone()
}

#[test]
fn bad_bench_arguments_are_clear_errors() {
    let (ok, err) = ramp_bench(&["--controller", "nominal", "--samples-sweep", "5"]);
    assert!(
        !ok && err.contains("--samples-sweep needs --controller risk-averse"),
        "{err}"
    );
    for m in ["0", "201"] {
        let (ok, err) = ramp_bench(&["--controller", "risk-averse", "--samples-sweep", m]);
        assert!(!ok && err.contains("must be in 1..=200"), "M = {m}: {err}");
    }
    let (ok, err) = ramp_bench(&["--controller", "risk-averse", "--samples", "500"]);
    assert!(!ok && err.contains("M must be in 1..=200"), "{err}");
    let (ok, err) = ramp_bench(&["--controller", "risk-averse", "--shadow", "--rate-hz", "30"]);
    assert!(!ok && err.contains("must divide 100 Hz"), "{err}");
    let (ok, err) = ramp_bench(&["--backend", "condensed-ipm,qpoases"]);
    assert!(!ok && err.contains("unknown QP backend `qpoases`"), "{err}");
    let (ok, err) = ramp_bench(&[
        "--controller",
        "risk-averse",
        "--backend",
        "condensed-ipm,clarabel",
        "--samples-sweep",
        "5",
    ]);
    assert!(
        !ok && err.contains("--samples-sweep takes one --backend"),
        "{err}"
    );
    let (ok, err) = ramp_bench(&["--core", "100000"]);
    assert!(
        !ok && err.contains("CPU 100000 is not available to this process"),
        "{err}"
    );
    let (ok, err) = ramp_bench(&[
        "--controller",
        "risk-averse",
        "--core",
        "0",
        "--threads",
        "2",
    ]);
    assert!(!ok && err.contains("with --threads 2"), "{err}");
    for ms in ["0", "-1", "NaN"] {
        let (ok, err) = ramp_bench(&[&format!("--tick-budget-ms={ms}")]);
        assert!(
            !ok && err.contains("--tick-budget-ms must be in (0, 10000] ms"),
            "{ms}: {err}"
        );
    }
    for k in ["0", "101"] {
        let (ok, err) = ramp_bench(&["--repeat", k]);
        assert!(
            !ok && err.contains(&format!("--repeat must be in 1..=100, got {k}")),
            "{k}: {err}"
        );
    }
    let (ok, err) = ramp_bench(&["--repeat", "2", "--backend", "condensed-ipm,clarabel"]);
    assert!(!ok && err.contains("--repeat takes one --backend"), "{err}");
    let (ok, err) = ramp_bench(&[
        "--repeat",
        "2",
        "--controller",
        "risk-averse",
        "--samples-sweep",
        "1",
    ]);
    assert!(
        !ok && err.contains("--repeat takes no --samples-sweep"),
        "{err}"
    );
    for extra in [
        &["--shadow"][..],
        &["--repeat", "2"],
        &["--backend", "condensed-ipm,clarabel"],
    ] {
        let (ok, err) = ramp_bench(&[&["--tick-log", "/tmp/never-written.csv"], extra].concat());
        assert!(
            !ok && err.contains("--tick-log writes the ticks of one closed-loop run"),
            "{extra:?}: {err}"
        );
    }
}

/// `--repeat` runs the same lap again: the same ticks and QP iterations every time, one
/// report per run; only the times may differ.
#[test]
fn repeated_runs_do_the_same_work() {
    let reports = ramp_bench_json(&[
        "--controller",
        "nominal",
        "--rate-hz",
        "20",
        "--repeat",
        "2",
    ]);
    assert_eq!(reports.len(), 2);
    for f in [
        "outcome",
        "ticks",
        "fresh_ticks",
        "qp_iterations_mean",
        "qp_iterations_max",
    ] {
        assert_eq!(reports[0][f], reports[1][f], "{f}");
    }
    assert_eq!(reports[0]["outcome"], "completed");
    assert!(reports[0]["tick"]["p99_ms"].as_f64().unwrap() > 0.0);
}

/// Both backends side by side plan on the same states: the same driver, so the same number
/// of shadow ticks, each backend named in its own report.
#[test]
fn both_backends_run_side_by_side_on_the_same_states() {
    let reports = ramp_bench_json(&[
        "--controller",
        "nominal",
        "--backend",
        "condensed-ipm,clarabel",
        "--rate-hz",
        "20",
    ]);
    let field = |r: &serde_json::Value, f: &str| r[f].clone();
    assert_eq!(reports.len(), 2);
    assert_eq!(field(&reports[0], "backend"), "condensed-ipm");
    assert_eq!(field(&reports[1], "backend"), "clarabel");
    for r in &reports {
        assert_eq!(field(r, "shadow"), true);
        assert_eq!(field(r, "outcome"), "completed");
        assert_eq!(field(r, "ticks"), field(&reports[0], "ticks"));
        // both solve every QP of the lap: every tick of either planner is fresh
        assert_eq!(field(r, "fresh_ticks"), field(r, "ticks"));
    }
    let ticks = field(&reports[0], "ticks").as_u64().unwrap();
    assert!((400..800).contains(&ticks), "{ticks} shadow ticks at 20 Hz");
}

/// `--tick-log` writes one row per tick of the run it reports: as many rows as ticks, the
/// same fresh and prepared ticks, the same slowest tick and largest prediction error, and
/// each tick at least as long as its QP. The risk-averse MPC with two samples, so that the
/// preparation's columns are exercised at little cost.
#[test]
fn the_tick_log_holds_every_tick_of_the_report() {
    let path = std::env::temp_dir().join(format!("ramp-tick-log-{}.csv", std::process::id()));
    let arg = path.to_str().unwrap();
    let o = Command::new(env!("CARGO_BIN_EXE_ramp"))
        .args([
            "bench",
            "--controller",
            "risk-averse",
            "--samples",
            "2",
            "--json",
        ])
        .args(["--tick-log", arg])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let r: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let text = std::fs::read_to_string(&path).unwrap();
    std::fs::remove_file(&path).unwrap();
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    assert_eq!(header.join(","), ramp::cmd::bench::TICK_LOG_COLUMNS);
    let col = |name: &str| header.iter().position(|h| *h == name).unwrap();
    let rows: Vec<Vec<&str>> = lines.map(|l| l.split(',').collect()).collect();
    assert!(rows.iter().all(|row| row.len() == header.len()));
    assert_eq!(rows.len() as u64, r["ticks"].as_u64().unwrap());
    let num = |row: &Vec<&str>, name: &str| row[col(name)].parse::<f64>().unwrap();
    let count = |name: &str, pred: &dyn Fn(&str) -> bool| {
        rows.iter().filter(|row| pred(row[col(name)])).count() as u64
    };
    let fresh = count("status", &|s| s == "Converged" || s == "Updated");
    assert_eq!(fresh, r["fresh_ticks"].as_u64().unwrap());
    let prepared = count("prepared_qp", &|s| s == "true");
    assert_eq!(prepared, r["prepared_qp_ticks"].as_u64().unwrap());
    assert!(prepared > 0, "no tick solved a prepared QP");
    // the slowest tick and the worst miss, against the report's (times to the nanosecond)
    let largest = |name: &str| {
        rows.iter()
            .filter(|row| !row[col(name)].is_empty())
            .map(|row| num(row, name))
            .fold(0.0, f64::max)
    };
    for (name, reported, tolerance) in [
        ("tick_ms", &r["tick"]["max_ms"], 1e-9),
        ("prediction_error", &r["prediction_error"]["max"], 1e-12),
    ] {
        let (logged, reported) = (largest(name), reported.as_f64().unwrap());
        assert!(
            (logged - reported).abs() < tolerance,
            "{name}: {logged} against {reported}"
        );
    }
    for row in &rows {
        assert!(num(row, "tick_ms") >= num(row, "qp_solve_ms"), "{row:?}");
    }
    let times: Vec<f64> = rows.iter().map(|row| num(row, "time_s")).collect();
    assert!(times.windows(2).all(|w| w[1] > w[0]), "ticks out of order");
    assert!(rows.iter().any(|row| num(row, "prepare_ms") > 0.0));
}
