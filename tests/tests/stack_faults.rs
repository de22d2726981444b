//! Faults inside the real processes: `ramp stack --faults FILE` has the `controller` inject a
//! plan's controller faults into its own ticks and the `estimator_bridge` its INS faults into
//! the samples (docs/faults.md, "Faults inside the processes"). Nominal MPC, dry, one flying
//! lap from 30 m before the line, each ≈ 25 s of wall time, one stack at a time. The windows
//! start on the main straight, 60 m after the line (the first crossing of s = 60 m).

mod common;

use std::path::PathBuf;

use ramp::cmd::stack::{Args, PROCESSES, StackSummary, run_stack};

fn fault_file(name: &str, text: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("ramp-stack-faults-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join(format!("{name}.toml"));
    std::fs::write(&path, text).unwrap();
    path
}

fn run(name: &str, faults: &str) -> StackSummary {
    let _one = common::STACK.lock().unwrap_or_else(|e| e.into_inner());
    let args = Args {
        faults: Some(fault_file(name, faults)),
        ..common::nominal_dry_lap(name, 40.0)
    };
    let report_dir = args.report_dir.clone();
    let summary = run_stack(&args).expect("the stack runs");
    ramp::cmd::stack::print_summary(&summary);
    let _ = std::fs::remove_dir_all(&report_dir);
    // Nothing panicked: every process ended on SIGTERM (the plant on its own) with exit 0.
    for p in PROCESSES {
        let proc = summary.processes.iter().find(|r| r.name == p).unwrap();
        assert_eq!(proc.exit_code, Some(0), "{p}: {proc:?}");
        assert!(!proc.killed, "{p} needed SIGKILL");
    }
    let run = summary.run.as_ref().expect("the plant's outcome");
    assert!(summary.completed, "{run}");
    assert!(run["min_margin_m"].as_f64().unwrap() > 0.0, "{run}");
    assert!(run["max_abs_beta_rad"].as_f64().unwrap() < 0.12, "{run}");
    summary
}

fn extra<'a>(s: &'a StackSummary, process: &str) -> &'a serde_json::Value {
    &s.report(process)
        .unwrap_or_else(|| panic!("{process} wrote no report"))
        .extra
}

/// The actuator's iterations `(stale, fallback)` [1 ms each] and its fallback episodes.
fn actuator_modes(s: &StackSummary) -> (u64, u64, u64) {
    let a = extra(s, "actuator_bridge");
    let modes = &a["stats"]["mode_iterations"];
    (
        modes[1].as_u64().unwrap(),
        modes[2].as_u64().unwrap(),
        a["actuator"]["fallback_episodes"].as_u64().unwrap(),
    )
}

#[test]
fn thirty_percent_of_the_ticks_dropped_still_complete_the_lap_without_fallback() {
    let s = run("drop30", "seed = 1\n[controller]\ndrop_probability = 0.3\n");
    let c = extra(&s, "controller");
    let dropped = c["faults"]["ticks_dropped"].as_u64().unwrap() as f64;
    let ticks = c["stats"]["ticks"].as_u64().unwrap() as f64;
    let share = dropped / (dropped + ticks);
    eprintln!(
        "{dropped} of {} due ticks dropped ({:.1} %)",
        dropped + ticks,
        share * 100.0
    );
    assert!((0.26..0.34).contains(&share), "{share}: {c}");
    assert!(dropped > 500.0, "{c}");
    let (stale, fallback, episodes) = actuator_modes(&s);
    eprintln!("actuator: {stale} ms stale, {fallback} ms fallback");
    assert_eq!((fallback, episodes), (0, 0), "no fallback");
    // The estimator had nothing to inject.
    assert!(extra(&s, "estimator_bridge")["faults"].is_null());
}

#[test]
fn nan_then_garbage_ins_samples_are_rejected_and_never_planned_from() {
    let s = run(
        "bad-ins",
        r#"
        seed = 3
        [[estimator]]
        kind = "nan"
        at = { s_m = 60.0 }
        duration_s = 0.5
        [[estimator]]
        kind = "garbage"
        at = { s_m = 75.0 }
        duration_s = 0.5
        "#,
    );
    // The injector sees the estimator's last accepted `s`, which stands still while the NaN
    // samples are rejected: the garbage window starts right after the NaN one (≈ 17 m on).
    // 1 s of 250 Hz samples, every one altered and rejected.
    let e = extra(&s, "estimator_bridge");
    let f = &e["faults"];
    let corrupted = f["ins_corrupted"].as_u64().unwrap();
    eprintln!("estimator: {f}, {} rejected in all", e["stats"]["rejected"]);
    assert!((245..=255).contains(&corrupted), "{f}");
    assert_eq!(f["corrupted_rejected"].as_u64(), Some(corrupted), "{f}");
    assert_eq!(f["corrupted_accepted"].as_u64(), Some(0), "{f}");
    assert!(e["stats"]["rejected"].as_u64().unwrap() >= corrupted, "{e}");
    // The controller received them flagged invalid and ticked on none: its ticks were held
    // for ≈ the window (100 Hz).
    let c = &extra(&s, "controller")["stats"];
    eprintln!("controller: {c}");
    assert!(
        c["invalid_states"].as_u64().unwrap() >= corrupted - 10,
        "{c}"
    );
    let held = c["ticks_held"].as_u64().unwrap();
    assert!((90..=140).contains(&held), "{c}");
    // Each half second without a valid state expires the plan (400 ms): the actuator falls
    // back for ≈ 0.1 s twice (between the windows one valid state brings one fresh plan),
    // and races on once the states are valid again.
    let (stale, fallback, episodes) = actuator_modes(&s);
    eprintln!("actuator: {stale} ms stale, {fallback} ms fallback in {episodes} episodes");
    assert!((1..=2).contains(&episodes), "{episodes} fallback episodes");
    assert!((100..=400).contains(&fallback), "{fallback} ms");
    assert!(
        extra(&s, "actuator_bridge")["actuator"]["first_tracking_after_fallback_ns"].is_u64(),
        "tracking again"
    );
}

#[test]
fn a_200_ms_stall_leaves_the_plan_stale_but_never_expired() {
    let s = run(
        "stall",
        "[controller]\nstalls = [{ at = { s_m = 60.0 }, delay_ms = 200.0 }]\n",
    );
    let f = &extra(&s, "controller")["faults"];
    eprintln!("controller: {f}");
    assert_eq!(f["stalls"].as_u64(), Some(1), "{f}");
    let slept = f["stalled_ms"].as_f64().unwrap();
    assert!((200.0..210.0).contains(&slept), "{f}");
    // 20 periods of 10 ms pass while the tick is held back.
    assert!(
        (19..=21).contains(&f["ticks_busy"].as_u64().unwrap()),
        "{f}"
    );
    assert_eq!(f["ticks_dropped"].as_u64(), Some(0), "{f}");
    // The plan in force ages past the 150 ms staleness limit, but not to the 400 ms expiry:
    // the stalled plan itself is ≈ 200 ms old when it arrives, the next one fresh.
    let (stale, fallback, episodes) = actuator_modes(&s);
    eprintln!("actuator: {stale} ms stale, {fallback} ms fallback");
    assert!((40..=130).contains(&stale), "{stale} ms stale");
    assert_eq!((fallback, episodes), (0, 0), "no fallback");
}

#[test]
fn a_bad_fault_plan_stops_ramp_stack_before_any_process_starts() {
    // No binaries at all: the plan must be refused before any process is looked for.
    let args = Args {
        bin_dir: Some(std::env::temp_dir()),
        service_prefix: None,
        faults: Some(fault_file("bad", "[controller]\ndrop_probability = 1.5\n")),
        ..common::nominal_dry_lap("bad-faults", 40.0)
    };
    let report_dir = args.report_dir.clone();
    let e = format!("{:#}", run_stack(&args).unwrap_err());
    assert!(
        e.contains("--faults")
            && e.contains("bad.toml")
            && e.contains("controller.drop_probability"),
        "{e}"
    );
    assert!(!report_dir.exists(), "nothing ran");
}
