//! `ramp analyze`: the table and JSON it writes, and clear errors for bad arguments.

use std::path::PathBuf;
use std::process::Command;

use ramp::cmd::analyze::AnalysisJson;

fn ramp(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_ramp"))
        .args(args)
        .output()
        .unwrap()
}

#[test]
fn writes_the_table_the_json_and_the_figures() {
    let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("analyze_cli/out");
    let _ = std::fs::remove_dir_all(&dir);
    let dir_s = dir.to_str().unwrap();
    // A short horizon and few iterations: this checks the files, not the convergence.
    let out = ramp(&[
        "analyze",
        "--out",
        dir_s,
        "--horizon",
        "8",
        "--iterations",
        "3",
        "--s",
        "350",
    ]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(stdout.contains("| RA-OCP | nominal |"), "{stdout}");
    assert!(stdout.contains("max violation [m]"), "{stdout}");

    let text = std::fs::read_to_string(dir.join("analysis.json")).unwrap();
    let json: AnalysisJson = serde_json::from_str(&text).expect("analysis.json parses back");
    assert_eq!((json.s0_m, json.horizon), (350.0, 8));
    let names: Vec<&str> = json.solves.iter().map(|s| s.name.as_str()).collect();
    assert_eq!(names, ["OCP(θ̄)", "OCP(θ¹)", "RA-OCP"]);
    assert_eq!(
        json.solves[2].y_m.len(),
        5,
        "RA-OCP holds the 5 analysis samples"
    );
    assert!(json.solves[..2].iter().all(|s| s.y_m.is_empty()));
    // Each solution: its nominal and the 5 samples, every number finite.
    assert_eq!(json.rows.len(), 3 * 6);
    for r in &json.rows {
        assert!(r.max_violation_m.is_finite() && r.max_abs_beta_rad.is_finite());
        assert!(r.t_final_s > 0.0, "{r:?}");
        assert_eq!(r.x.len(), r.simulated_nodes);
        assert_eq!((r.s_m.len(), r.u.len()), (r.x.len(), r.x.len()));
        assert_eq!(r.s_m[0], 350.0, "every trajectory starts at --s");
        assert!(["ok", "spun", "off track", "spun, off track"].contains(&r.outcome.as_str()));
    }
    assert_eq!(json.rows[7].trajectory, "θ¹");
    assert_eq!(json.rows[7].theta[0], 0.7);
    for stem in ["analysis_a", "analysis_b"] {
        assert!(dir.join(format!("{stem}.png")).is_file());
        let svg = std::fs::read_to_string(dir.join(format!("{stem}.svg"))).unwrap();
        assert!(svg.contains("track edges") && svg.contains("RA-OCP nominal"));
    }
}

#[test]
fn bad_arguments_are_clear_errors() {
    for (args, message) in [
        (&["--horizon", "0"][..], "--horizon must be in 1..=64"),
        (&["--horizon", "65"][..], "--horizon must be in 1..=64"),
        (&["--s", "nan"][..], "--s must be a finite path position"),
        (&["--s", "inf"][..], "--s must be a finite path position"),
        (
            &["--iterations", "0"][..],
            "--iterations must be at least 1",
        ),
        (&["--alpha", "0"][..], "--alpha must be in (0, 1]"),
    ] {
        let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("analyze_cli/bad");
        let mut all = vec!["analyze", "--out", dir.to_str().unwrap()];
        all.extend_from_slice(args);
        let out = ramp(&all);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(1), "{args:?}: {stderr}");
        assert!(stderr.contains(message), "{args:?}: {stderr}");
        assert!(!stderr.contains("panicked"), "{stderr}");
    }
    // Not a number at all: clap's own error, exit code 2.
    let out = ramp(&["analyze", "--horizon", "many"]);
    assert_eq!(out.status.code(), Some(2));
}
