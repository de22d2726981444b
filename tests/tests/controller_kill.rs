//! Issue 8 over the real processes: `ramp stack` runs `plant_sim`, `estimator_bridge`,
//! `controller` and `actuator_bridge` over iceoryx2 (nominal MPC, dry, starting 30 m before
//! the line) and SIGKILLs the `controller` 2 s after the car is released, at ≈ 33 m/s on the
//! main straight. The actuator bridge must fall back within its 400 ms plan-age threshold
//! and its safe stop must stop the car on track (the plant's outcome); restarted, the new
//! controller's plans must bring the actuator back to tracking and the car must complete
//! its lap (restarted 1 s after the kill). The same for the `estimator_bridge`: with no
//! state at all the actuator dead-reckons along the path and stops the car blind; restarted,
//! states, plans and racing resume. The runs share the machine's two cores, so they run one
//! at a time (≈ 10–30 s of wall time each).

mod common;

use ramp::cmd::stack::{Args, StackSummary, run_stack};

/// The actuator's expiry threshold [ns].
const EXPIRE_NS: f64 = 400e6;

fn run(name: &str, restart_after_s: Option<f64>, max_time_s: f64) -> StackSummary {
    run_killing("controller", name, restart_after_s, max_time_s)
}

fn run_killing(
    process: &str,
    name: &str,
    restart_after_s: Option<f64>,
    max_time_s: f64,
) -> StackSummary {
    let _one = common::STACK.lock().unwrap_or_else(|e| e.into_inner());
    let args = Args {
        kill: process.into(),
        kill_after_s: Some(2.0),
        restart_after_s,
        ..common::nominal_dry_lap(name, max_time_s)
    };
    let report_dir = args.report_dir.clone();
    let summary = run_stack(&args).expect("the stack runs");
    ramp::cmd::stack::print_summary(&summary);
    let _ = std::fs::remove_dir_all(&report_dir);
    summary
}

/// The plant's command timeout in the stack's configuration [µs]
/// (`deploy/etc/ramp/plant_sim.toml`, `command_timeout_ms`).
const COMMAND_TIMEOUT_US: f64 = 50e3;

/// Every command the plant applied was fresh: no stale step, unless the actuator's own loop
/// was once held off its core for longer than the plant's command timeout. That is the
/// host stalling (the shared test machine has done so for 80 ms), not the fallback failing
/// to command; a fallback that stops commanding while its loop runs on time still fails.
fn assert_commands_fresh(summary: &StackSummary, run: &serde_json::Value) {
    let stale = run["stale_command_steps"].as_u64().unwrap();
    let late_us = summary
        .report("actuator_bridge")
        .expect("actuator report")
        .metrics
        .iter()
        .find(|m| m.name == "loop.lateness")
        .map_or(0.0, |m| m.max_us);
    assert!(
        stale == 0 || late_us > COMMAND_TIMEOUT_US,
        "{stale} stale command steps with the actuator at most {late_us:.0} µs late: {run}"
    );
}

/// `(first fallback, first tracking after it)` of the actuator's report [ns].
fn actuator_times(summary: &StackSummary) -> (Option<u64>, Option<u64>) {
    let extra = &summary
        .report("actuator_bridge")
        .expect("actuator report")
        .extra;
    let a = &extra["actuator"];
    (
        a["first_fallback_ns"].as_u64(),
        a["first_tracking_after_fallback_ns"].as_u64(),
    )
}

fn check_fallback(summary: &StackSummary) -> u64 {
    let kill = summary.kill.clone().expect("the controller was killed");
    assert!(
        kill.killed_ns > kill.released_ns && kill.released_ns > 0,
        "{kill:?}"
    );
    let (fallback, _) = actuator_times(summary);
    let fallback = fallback.expect("the actuator fell back");
    // The last plan's state is at most a controller period and the plan's trip older than
    // the kill; the actuator expires it 400 ms after that state, at its next 1 ms tick.
    let after = fallback as f64 - kill.killed_ns as f64;
    eprintln!("fallback {:.1} ms after the SIGKILL", after * 1e-6);
    assert!(
        (EXPIRE_NS - 100e6..=EXPIRE_NS + 20e6).contains(&after),
        "fallback {:.1} ms after the kill",
        after * 1e-6
    );
    fallback
}

#[test]
fn a_sigkilled_controller_falls_back_and_the_car_stops_on_track() {
    let summary = run("ctrl-kill", None, 40.0);
    check_fallback(&summary);
    let run = summary.run.as_ref().expect("the plant's outcome");
    assert_eq!(run["outcome"], "stalled", "{run}");
    assert!(run["min_margin_m"].as_f64().unwrap() > 0.0, "{run}");
    assert!(run["max_abs_beta_rad"].as_f64().unwrap() < 0.2, "{run}");
    // The plant applied the fallback's commands until the car stopped.
    let fallback_steps = run["mode_steps"][2].as_u64().unwrap();
    assert!(fallback_steps > 2000, "{run}");
    assert_commands_fresh(&summary, run);
}

#[test]
fn a_restarted_controller_resumes_its_plans_and_the_car_races_again() {
    let summary = run("ctrl-restart", Some(1.0), 60.0);
    let fallback = check_fallback(&summary);
    let kill = summary.kill.clone().unwrap();
    let restarted = kill.restarted_ns.expect("restarted");
    let (_, tracking) = actuator_times(&summary);
    let tracking = tracking.expect("the actuator tracked again");
    assert!(tracking > restarted && tracking > fallback, "{kill:?}");
    eprintln!(
        "tracking again {:.1} ms after the restart ({:.1} ms after the fallback began)",
        (tracking - restarted) as f64 * 1e-6,
        (tracking - fallback) as f64 * 1e-6
    );
    // The new controller starts, primes and plans within a few seconds.
    assert!(
        (tracking - restarted) as f64 * 1e-9 < 10.0,
        "plans resumed {:.2} s after the restart",
        (tracking - restarted) as f64 * 1e-9
    );
    let run = summary.run.as_ref().expect("the plant's outcome");
    assert!(summary.completed, "{run}");
    assert!(run["min_margin_m"].as_f64().unwrap() > 0.0, "{run}");
    assert!(run["max_abs_beta_rad"].as_f64().unwrap() < 0.2, "{run}");
}

#[test]
fn a_sigkilled_estimator_bridge_leaves_the_car_blind_and_it_is_stopped_on_track() {
    let summary = run_killing("estimator_bridge", "est-kill", None, 40.0);
    let kill = summary
        .kill
        .clone()
        .expect("the estimator bridge was killed");
    assert_eq!(kill.process, "estimator_bridge");
    let (fallback, _) = actuator_times(&summary);
    // The controller has no new state either: the last plan expires 400 ms after the last
    // state, and the actuator stops the car on the dead-reckoned path.
    let after = fallback.expect("the actuator fell back") as f64 - kill.killed_ns as f64;
    assert!(
        (EXPIRE_NS - 100e6..=EXPIRE_NS + 20e6).contains(&after),
        "fallback {:.1} ms after the kill",
        after * 1e-6
    );
    let run = summary.run.as_ref().expect("the plant's outcome");
    assert_eq!(run["outcome"], "stalled", "{run}");
    assert!(run["min_margin_m"].as_f64().unwrap() > 0.0, "{run}");
    assert!(run["max_abs_beta_rad"].as_f64().unwrap() < 0.2, "{run}");
    assert_commands_fresh(&summary, run);
}

#[test]
fn a_restarted_estimator_bridge_brings_states_plans_and_racing_back() {
    let summary = run_killing("estimator_bridge", "est-restart", Some(0.3), 60.0);
    let kill = summary.kill.clone().unwrap();
    assert!(kill.restarted_ns.is_some(), "{kill:?}");
    let run = summary.run.as_ref().expect("the plant's outcome");
    assert!(summary.completed, "{run}");
    assert!(run["min_margin_m"].as_f64().unwrap() > 0.0, "{run}");
    assert!(run["max_abs_beta_rad"].as_f64().unwrap() < 0.2, "{run}");
}
