//! `ramp demo` and `ramp sweep` as a user runs them: short real runs (a few simulated seconds)
//! that write their files, and bad arguments that fail with a clear message.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use closed_loop::Outcome;
use closed_loop::experiment::Summary;
use closed_loop::experiment::sweep::Merged;

fn dir(name: &str) -> PathBuf {
    let d = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join(name);
    let _ = std::fs::remove_dir_all(&d);
    d
}

fn ramp(args: &[&str], out: &Path) -> Output {
    Command::new(env!("CARGO_BIN_EXE_ramp"))
        .args(args)
        .arg("--out")
        .arg(out)
        .output()
        .unwrap()
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

#[test]
fn a_short_demo_writes_a_summary_that_parses_back_and_its_plots() {
    let out = dir("demo_cli");
    let o = ramp(
        &[
            "demo",
            "--scenario",
            "dry",
            "--controller",
            "nominal",
            "--runs",
            "1",
            "--laps",
            "1",
            "--max-time-s",
            "2",
        ],
        &out,
    );
    assert!(o.status.success(), "{}", stderr(&o));
    // Progress on stderr, the table on stdout.
    assert!(
        stderr(&o).contains("[1/1] dry nominal run 1: timed out"),
        "{}",
        stderr(&o)
    );
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(
        stdout.contains("timed out") && stdout.contains("max |β| [rad]"),
        "{stdout}"
    );

    let text = std::fs::read_to_string(out.join("summary.json")).unwrap();
    let s: Summary = serde_json::from_str(&text).expect("summary.json parses back");
    assert_eq!((s.runs.len(), s.groups.len(), s.laps), (1, 1, 1));
    let r = &s.runs[0];
    assert_eq!(
        (r.scenario.as_str(), r.controller.as_str()),
        ("dry", "nominal")
    );
    assert!(
        matches!(r.outcome, Outcome::TimedOut { .. }),
        "{:?}",
        r.outcome
    );
    assert!((r.sim_time_s - 2.0).abs() < 0.01, "{}", r.sim_time_s);
    // Two seconds on the back straight at the racing line's pace: well inside the track,
    // speeding up from about 27 m/s, hardly any sideslip; 100 Hz ticks.
    assert!(
        r.top_speed_mps > 25.0 && r.top_speed_mps < 40.0,
        "{}",
        r.top_speed_mps
    );
    assert!(
        r.min_margin_m > 0.5 && r.min_margin_m < 6.0,
        "{}",
        r.min_margin_m
    );
    assert!(r.max_abs_beta_rad < 0.1, "{}", r.max_abs_beta_rad);
    assert!((199..=201).contains(&r.ticks), "{}", r.ticks);
    assert!(r.perturbation.initial_speed_offset_mps.abs() <= 0.5);
    assert_eq!(s.groups[0].failure_rate, 1.0);
    assert_eq!(s.controllers[0].rate_hz, 100.0);

    let md = std::fs::read_to_string(out.join("summary.md")).unwrap();
    assert!(md.contains("| dry | nominal |"), "{md}");
    for f in ["track_dry", "signals_dry"] {
        let img = image::open(out.join(format!("{f}.png"))).expect("the PNG decodes");
        assert!(img.width() > 1000, "{f}");
        let svg = std::fs::read_to_string(out.join(format!("{f}.svg"))).unwrap();
        assert!(
            svg.contains("nominal"),
            "{f}: the controller is in the legend"
        );
    }
}

#[test]
fn a_sharded_sweep_merges_back_and_an_incomplete_one_is_refused() {
    let out = dir("sweep_cli");
    let grid = [
        "sweep",
        "--scenario",
        "dry",
        "--alpha",
        "0.1,0.5",
        "--samples",
        "1",
        "--runs",
        "1",
        "--laps",
        "1",
        "--max-time-s",
        "0.5",
    ];
    for shard in ["1/2", "2/2"] {
        let mut args = grid.to_vec();
        args.extend(["--shard", shard]);
        let o = ramp(&args, &out);
        assert!(o.status.success(), "{shard}: {}", stderr(&o));
    }
    assert!(
        !out.join("sweep.json").exists(),
        "shards alone do not merge"
    );

    // One part alone is incomplete.
    let lonely = dir("sweep_cli_lonely");
    std::fs::create_dir_all(&lonely).unwrap();
    std::fs::copy(
        out.join("sweep-part-2-of-2.json"),
        lonely.join("sweep-part-2-of-2.json"),
    )
    .unwrap();
    let o = Command::new(env!("CARGO_BIN_EXE_ramp"))
        .args(["sweep", "merge"])
        .arg(&lonely)
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(1));
    let e = stderr(&o);
    assert!(
        e.contains("incomplete sweep: 1 of 2 runs missing") && e.contains("2/2"),
        "{e}"
    );

    let o = Command::new(env!("CARGO_BIN_EXE_ramp"))
        .args(["sweep", "merge"])
        .arg(&out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let m: Merged =
        serde_json::from_str(&std::fs::read_to_string(out.join("sweep.json")).unwrap()).unwrap();
    assert_eq!(m.runs.len(), 2);
    assert_eq!(m.points.len(), 2);
    assert_eq!((m.points[0].alpha, m.points[1].alpha), (0.1, 0.5));
    // Both points met the same perturbation: the seed does not depend on the shard.
    assert_eq!(
        m.runs[0].summary.perturbation,
        m.runs[1].summary.perturbation
    );
    assert!(out.join("sweep_alpha.png").exists() && out.join("sweep.md").exists());
}

#[test]
fn bad_names_and_shards_are_clear_errors() {
    let out = dir("experiment_cli_bad");
    let cases: [(&[&str], &[&str]); 6] = [
        (&["demo", "--scenario", "puddle"], &["puddle", "dry, wet"]),
        (
            &["demo", "--controller", "fast"],
            &["unknown controller `fast`"],
        ),
        (
            &["demo", "--controller", "nominal,nominal"],
            &["listed twice"],
        ),
        (&["sweep", "--shard", "5/4"], &["--shard `5/4`", "K/N"]),
        (&["sweep", "--shard", "two"], &["--shard `two`", "K/N"]),
        (&["sweep", "--samples", "5,201"], &["M = 201", "1..=200"]),
    ];
    for (args, needles) in cases {
        let o = ramp(args, &out);
        assert_eq!(o.status.code(), Some(1), "{args:?}");
        let e = stderr(&o);
        for n in needles {
            assert!(e.contains(n), "{args:?}: {e}");
        }
        assert!(!e.contains("panicked"), "{args:?}: {e}");
    }
    // `race` overrides: a bad compute delay or a count that is not a number is refused by the argument
    // parser (exit 2), a zero iteration count or a NaN tolerance before any run starts
    // (exit 1).
    let race: [(&[&str], i32, &str); 6] = [
        (
            &["race", "--compute-delay-ms", "1.5"],
            2,
            "whole milliseconds",
        ),
        (&["race", "--compute-delay-ms", "2000"], 2, "0..=1000"),
        (&["race", "--sqp-iterations", "0"], 1, "--sqp-iterations"),
        (
            &["race", "--prediction-tolerance", "nan"],
            1,
            "--prediction-tolerance must be at least 0",
        ),
        (
            &["race", "--prepare-iterations", "x"],
            2,
            "--prepare-iterations",
        ),
        (
            &["race", "--prepared-qp-tolerance=-1"],
            1,
            "--prepared-qp-tolerance must be at least 0",
        ),
    ];
    for (args, code, needle) in race {
        let o = Command::new(env!("CARGO_BIN_EXE_ramp"))
            .args(args)
            .output()
            .unwrap();
        assert_eq!(o.status.code(), Some(code), "{args:?}");
        let e = stderr(&o);
        assert!(
            e.contains(needle) && !e.contains("panicked"),
            "{args:?}: {e}"
        );
    }
}
