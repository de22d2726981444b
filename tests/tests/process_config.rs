//! Bad configuration stops each process binary at start-up with a clear error naming the
//! file and key (exit code 1, no panic), before it touches iceoryx2; the shipped files, the
//! built-in ones and the deployment's, pass `--check-config`.

use std::process::Command;

fn run(bin: &str, args: &[&str]) -> (Option<i32>, String) {
    let out = Command::new(ramp_tests::stack_bin_dir().join(bin))
        .args(args)
        .output()
        .expect("running the binary");
    (
        out.status.code(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

fn config_file(name: &str, text: &str) -> std::path::PathBuf {
    let dir = std::env::temp_dir().join(format!("ramp-config-test-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join(name);
    std::fs::write(&path, text).unwrap();
    path
}

#[test]
fn shipped_configurations_are_usable() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    for bin in ramp_tests::STACK_BINARIES {
        // The built-in file.
        let (code, err) = run(bin, &["--check-config"]);
        assert_eq!(code, Some(0), "{bin}: {err}");
        // The deployment's (its CPUs 1-3 need not exist here).
        let file = root.join(format!("deploy/etc/ramp/{bin}.toml"));
        let (code, err) = run(
            bin,
            &[
                "--config",
                file.to_str().unwrap(),
                "--cpu",
                "-1",
                "--check-config",
            ],
        );
        assert_eq!(code, Some(0), "{bin} {}: {err}", file.display());
        let file = root.join(format!("config/stack/{bin}.toml"));
        let (code, err) = run(bin, &["--config", file.to_str().unwrap(), "--check-config"]);
        assert_eq!(code, Some(0), "{bin} {}: {err}", file.display());
    }
}

#[test]
fn bad_configuration_is_a_clear_error() {
    let bad_prio = config_file("prio.toml", "[process]\nfifo_priority = 0\n");
    let (code, err) = run("actuator_bridge", &["--config", bad_prio.to_str().unwrap()]);
    assert_eq!(code, Some(1), "{err}");
    assert!(
        err.contains("prio.toml") && err.contains("process.fifo_priority"),
        "{err}"
    );

    // The actuator's safe stop: a value out of range and an unknown key.
    let grip = config_file("grip.toml", "[safe_stop]\ngrip_use = 1.5\n");
    let (code, err) = run("actuator_bridge", &["--config", grip.to_str().unwrap()]);
    assert_eq!(code, Some(1), "{err}");
    assert!(
        err.contains("grip.toml") && err.contains("safe_stop.grip_use") && err.contains("(0, 1]"),
        "{err}"
    );
    let key = config_file("stop_key.toml", "[safe_stop]\nmu_road = 0.9\n");
    let (code, err) = run("actuator_bridge", &["--config", key.to_str().unwrap()]);
    assert_eq!(code, Some(1), "{err}");
    assert!(err.contains("unknown field `mu_road`"), "{err}");

    let typo = config_file("typo.toml", "[estimator]\nwake_timeout = 5\n");
    let (code, err) = run("estimator_bridge", &["--config", typo.to_str().unwrap()]);
    assert_eq!(code, Some(1), "{err}");
    assert!(
        err.contains("typo.toml") && err.contains("wake_timeout"),
        "{err}"
    );

    let (code, err) = run("estimator_bridge", &["--config", "/nonexistent/ramp.toml"]);
    assert_eq!(code, Some(1), "{err}");
    assert!(
        err.contains("/nonexistent/ramp.toml") && err.contains("cannot read"),
        "{err}"
    );

    let (code, err) = run("controller", &["--controller", "fastest"]);
    assert_eq!(code, Some(1), "{err}");
    assert!(err.contains("unknown controller `fastest`"), "{err}");

    // The tick budget: from the file and from the command line.
    let budget = config_file("budget.toml", "[controller]\ntick_budget_ms = -5.0\n");
    let (code, err) = run("controller", &["--config", budget.to_str().unwrap()]);
    assert_eq!(code, Some(1), "{err}");
    assert!(
        err.contains("budget.toml") && err.contains("controller.tick_budget_ms"),
        "{err}"
    );
    let (code, err) = run("controller", &["--tick-budget-ms", "NaN", "--check-config"]);
    assert_eq!(code, Some(1), "{err}");
    assert!(
        err.contains("controller.tick_budget_ms") && err.contains("got NaN"),
        "{err}"
    );

    let (code, err) = run("plant_sim", &["--start=1,2,3"]);
    assert_eq!(code, Some(1), "{err}");
    assert!(err.contains("expected 8 comma-separated numbers"), "{err}");

    let (code, err) = run("plant_sim", &["--service-prefix", "/bad"]);
    assert_eq!(code, Some(1), "{err}");
    assert!(err.contains("--service-prefix"), "{err}");

    // A bad fault plan (`--faults`): a value out of range and an unknown key, in either
    // process (each validates the whole plan), also under `--check-config`.
    let prob = config_file("prob.toml", "[controller]\ndrop_probability = 1.5\n");
    let key = config_file(
        "fault_key.toml",
        "[[estimator]]\nkind = \"nan\"\nat = { t_s = 1.0 }\nduration = 0.5\n",
    );
    for bin in ["controller", "estimator_bridge"] {
        for check in [false, true] {
            let mut args = vec!["--faults", prob.to_str().unwrap()];
            if check {
                args.push("--check-config");
            }
            let (code, err) = run(bin, &args);
            assert_eq!(code, Some(1), "{bin}: {err}");
            assert!(
                err.contains("prob.toml")
                    && err.contains("controller.drop_probability")
                    && err.contains("[0, 1]"),
                "{bin}: {err}"
            );
            assert!(!err.contains("panicked"), "{bin}: {err}");
        }
        let (code, err) = run(bin, &["--faults", key.to_str().unwrap()]);
        assert_eq!(code, Some(1), "{bin}: {err}");
        assert!(
            err.contains("fault_key.toml") && err.contains("unknown field `duration`"),
            "{bin}: {err}"
        );
        let (code, err) = run(bin, &["--faults", "/nonexistent/faults.toml"]);
        assert_eq!(code, Some(1), "{bin}: {err}");
        assert!(
            err.contains("/nonexistent/faults.toml") && err.contains("cannot read"),
            "{bin}: {err}"
        );
    }
    let good = config_file(
        "faults.toml",
        "seed = 1\n[controller]\ndrop_every = 3\n[[estimator]]\nkind = \"dropout\"\nat = { s_m = 60.0 }\nduration_s = 0.2\n",
    );
    for bin in ["controller", "estimator_bridge"] {
        let (code, err) = run(bin, &["--faults", good.to_str().unwrap(), "--check-config"]);
        assert_eq!(code, Some(0), "{bin}: {err}");
    }

    let bad_cpu = config_file("cpu.toml", "[process]\ncpu = 4096\n");
    let (code, err) = run("controller", &["--config", bad_cpu.to_str().unwrap()]);
    assert_eq!(code, Some(1), "{err}");
    assert!(err.contains("process.cpu"), "{err}");
    assert!(!err.contains("panicked"), "{err}");
}
