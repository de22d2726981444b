//! End-to-end tests of the `ramp model eval` binary: stdin to stdout, exit status, messages.
//!
//! The physics is checked against an independent reading of the paper in
//! `tests/tests/model_eval.rs` (through the same library function); here the binary must give
//! byte for byte what that function gives, and behave as a command-line tool.

use std::io::{BufRead, BufReader, Write};
use std::path::PathBuf;
use std::process::{Command, Output, Stdio};
use std::sync::mpsc;
use std::time::Duration;

use ramp::cmd::model::eval::eval_stream;
use rand::rngs::StdRng;
use rand::{RngExt, SeedableRng};

fn ramp() -> Command {
    Command::new(env!("CARGO_BIN_EXE_ramp"))
}

/// Run `ramp args…` with `stdin` as its input.
fn run(args: &[&str], stdin: &str) -> Output {
    let mut child = ramp()
        .args(args)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawn ramp");
    let mut pipe = child.stdin.take().unwrap();
    let input = stdin.to_owned();
    // Write on a thread: a large input would otherwise fill the pipes both ways and deadlock.
    let writer = std::thread::spawn(move || pipe.write_all(input.as_bytes()));
    let out = child.wait_with_output().expect("wait for ramp");
    // A command that fails before reading (a bad `--vehicle`) closes its stdin: a broken
    // pipe is then expected, any other write error is not.
    if let Err(e) = writer.join().unwrap() {
        assert_eq!(e.kind(), std::io::ErrorKind::BrokenPipe, "write stdin: {e}");
    }
    out
}

fn library(veh: &model::Vehicle, input: &str) -> (String, String) {
    let (mut out, mut err) = (Vec::new(), Vec::new());
    eval_stream(veh, input.as_bytes(), &mut out, &mut err).unwrap();
    (
        String::from_utf8(out).unwrap(),
        String::from_utf8(err).unwrap(),
    )
}

/// Random cases over the whole operating range (regimes are the concern of the physics test).
fn random_input(n: usize, seed: u64) -> String {
    let mut rng = StdRng::seed_from_u64(seed);
    let thetas = [[1.02, 1.08, 115e3, 280e3], [0.75, 0.75, 95e3, 250e3]];
    (0..n)
        .map(|_| {
            let v: f64 = rng.random_range(2.0..75.0);
            let x = [
                rng.random_range(-1.5..1.5),
                v,
                rng.random_range(-0.6..0.6),
                rng.random_range(0.0..3.0 * v / 0.36),
                rng.random_range(-3000.0..3000.0),
                rng.random_range(-6.0..6.0),
                rng.random_range(-0.5..0.5),
                rng.random_range(0.0..601.33),
            ];
            let u = [
                rng.random_range(-0.5..0.5),
                rng.random_range(-4000.0..3500.0),
                rng.random_range(-3000.0..=0.0),
            ];
            let theta = thetas[rng.random_range(0..2)];
            let kappa = [0.0, 1.0 / 40.0, -1.0 / 40.0][rng.random_range(0..3)];
            format!(
                "{}\n",
                serde_json::json!({"x": x, "u": u, "theta": theta, "kappa": kappa})
            )
        })
        .collect()
}

#[test]
fn binary_output_equals_the_library_byte_for_byte() {
    let input = random_input(2000, 11);
    let out = run(&["model", "eval"], &input);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        out.status.success(),
        "status {:?}, stderr:\n{stderr}",
        out.status
    );
    assert_eq!(stderr, "");
    let (expected, _) = library(&model::VehicleConfig::builtin().chassis, &input);
    let got = String::from_utf8(out.stdout).unwrap();
    assert_eq!(got.lines().count(), 2000);
    assert!(got == expected, "binary and library outputs differ");
    // Each line is the documented object with full-precision numbers.
    let first: serde_json::Value = serde_json::from_str(got.lines().next().unwrap()).unwrap();
    let keys: Vec<&str> = first
        .as_object()
        .unwrap()
        .keys()
        .map(|k| k.as_str())
        .collect();
    assert_eq!(keys.len(), 3);
    for (k, n) in [("forces", 4), ("dxdt", 8), ("dxds", 8)] {
        assert_eq!(first[k].as_array().map(|a| a.len()), Some(n), "{k}");
    }
}

#[test]
fn malformed_lines_are_reported_and_the_exit_status_is_nonzero() {
    let good = random_input(1, 5);
    let good = good.trim_end();
    let input = format!(
        "{good}\n[1,2,3]\n\n{}\n{good}\n{}\n{}\n\u{feff}{good}\n{good}\r\n",
        good.replacen("\"x\":[", "\"x\":[1.0,", 1),
        good.replacen("\"kappa\"", "\"curvature\"", 1),
        good.replacen("\"theta\":[", "\"theta\":[0,", 1),
    );
    let out = run(&["model", "eval"], &input);
    assert_eq!(out.status.code(), Some(1));
    let stdout = String::from_utf8(out.stdout).unwrap();
    let stderr = String::from_utf8(out.stderr).unwrap();
    let msgs: Vec<&str> = stderr.lines().collect();
    assert!(msgs[0].starts_with("line 2: bad JSON"), "{stderr}");
    assert!(
        msgs[1].starts_with("line 4: `x` must have 8 values"),
        "{stderr}"
    );
    assert!(
        msgs[2].starts_with("line 6: bad JSON") && msgs[2].contains("curvature"),
        "{stderr}"
    );
    assert!(
        msgs[3].starts_with("line 7: `theta` must have 4 values"),
        "{stderr}"
    );
    assert!(
        msgs[4].starts_with("line 8: bad JSON"),
        "a byte-order mark is not JSON: {stderr}"
    );
    assert!(
        msgs[5].starts_with("ramp: error: model eval: 5 of 8 cases were malformed"),
        "{stderr}"
    );
    assert_eq!(msgs.len(), 6, "{stderr}");
    // Lines 1, 5 and 9 (with a CRLF ending) were answered, identically.
    let answers: Vec<&str> = stdout.lines().collect();
    assert_eq!(answers.len(), 3, "{stdout}");
    assert!(answers.iter().all(|a| *a == answers[0]));
}

#[test]
fn empty_input_is_fine() {
    let out = run(&["model", "eval"], "");
    assert!(out.status.success());
    assert!(out.stdout.is_empty() && out.stderr.is_empty());
}

#[test]
fn answers_stream_while_the_input_stays_open() {
    // A caller that writes one line and waits for its answer must get it without closing stdin.
    let mut child = ramp()
        .args(["model", "eval"])
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let mut stdin = child.stdin.take().unwrap();
    let stdout = child.stdout.take().unwrap();
    let (tx, rx) = mpsc::channel();
    let reader = std::thread::spawn(move || {
        let mut lines = BufReader::new(stdout).lines();
        while let Some(Ok(l)) = lines.next() {
            if tx.send(l).is_err() {
                break;
            }
        }
    });
    let input = random_input(2, 3);
    let mut answers = Vec::new();
    for line in input.lines() {
        writeln!(stdin, "{line}").unwrap();
        stdin.flush().unwrap();
        match rx.recv_timeout(Duration::from_secs(20)) {
            Ok(a) => answers.push(a),
            Err(_) => {
                child.kill().ok();
                panic!("no answer while stdin was open: the output is not flushed");
            }
        }
    }
    drop(stdin);
    assert!(child.wait().unwrap().success());
    reader.join().unwrap();
    let (expected, _) = library(&model::VehicleConfig::builtin().chassis, &input);
    assert_eq!(answers, expected.lines().collect::<Vec<_>>());
}

fn temp_dir(name: &str) -> PathBuf {
    let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join(format!("model_eval_cli-{name}"));
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

#[test]
fn vehicle_file_is_used_and_bad_files_are_named() {
    let dir = temp_dir("vehicle");
    let heavy = dir.join("heavy.toml");
    std::fs::write(
        &heavy,
        model::config::VEHICLE_TOML.replace("mass_kg = 1970.0", "mass_kg = 2500.0"),
    )
    .unwrap();
    let input = random_input(50, 7);
    let out = run(
        &["model", "eval", "--vehicle", heavy.to_str().unwrap()],
        &input,
    );
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let heavy_veh = model::VehicleConfig::load(&heavy).unwrap().chassis;
    assert_eq!(heavy_veh.m, 2500.0);
    let got = String::from_utf8(out.stdout).unwrap();
    assert_eq!(got, library(&heavy_veh, &input).0);
    assert_ne!(
        got,
        library(&model::VehicleConfig::builtin().chassis, &input).0
    );

    let bad = dir.join("bad.toml");
    std::fs::write(
        &bad,
        model::config::VEHICLE_TOML.replace("mass_kg = 1970.0", "mass_kg = -1.0"),
    )
    .unwrap();
    let out = run(
        &["model", "eval", "--vehicle", bad.to_str().unwrap()],
        &input,
    );
    assert_eq!(out.status.code(), Some(1));
    assert!(out.stdout.is_empty());
    let stderr = String::from_utf8(out.stderr).unwrap();
    assert!(
        stderr.contains("--vehicle") && stderr.contains("bad.toml") && stderr.contains("mass_kg"),
        "{stderr}"
    );
    let out = run(
        &["model", "eval", "--vehicle", "/nonexistent/v.toml"],
        &input,
    );
    assert_eq!(out.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&out.stderr).contains("/nonexistent/v.toml"));
}

#[test]
fn bad_arguments_get_clap_errors() {
    for args in [
        &["model", "eval", "--bogus"][..],
        &["model"][..],
        &["no-such-command"][..],
        &[][..],
        &["model", "eval", "--vehicle"][..],
    ] {
        let out = run(args, "");
        assert_eq!(out.status.code(), Some(2), "{args:?}");
        let stderr = String::from_utf8_lossy(&out.stderr);
        // An error, or the help when a subcommand is missing.
        assert!(
            stderr.starts_with("error:") || stderr.contains("Usage:"),
            "{args:?}: {stderr}"
        );
    }
    let out = run(&["--help"], "");
    assert!(out.status.success());
    let help = String::from_utf8_lossy(&out.stdout);
    assert!(
        help.contains("model") && help.contains("tire-curves"),
        "{help}"
    );
}
