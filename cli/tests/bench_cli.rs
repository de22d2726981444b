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
}
