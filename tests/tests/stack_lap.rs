//! The real-time stack end to end: `ramp stack` starts `plant_sim`, `estimator_bridge`,
//! `controller` and `actuator_bridge` as separate processes over iceoryx2, in real time; the
//! nominal MPC drives one dry flying lap (after a short out-lap: the car starts 30 m before
//! the line), the processes are stopped with SIGTERM, and each wrote its latency report.
//! About 25 s of wall time.

mod common;

use ramp::cmd::stack::{PROCESSES, run_stack};

#[test]
fn nominal_dry_lap_over_iceoryx2_with_a_report_from_every_process() {
    let args = common::nominal_dry_lap("stack", 40.0);
    let report_dir = args.report_dir.clone();
    let summary = run_stack(&args).expect("the stack runs");
    ramp::cmd::stack::print_summary(&summary);
    assert!(summary.completed, "lap not completed: {:?}", summary.run);
    let run = summary.run.as_ref().unwrap();
    let laps = run["lap_times_s"].as_array().unwrap();
    assert_eq!(laps.len(), 1);
    let lap = laps[0].as_f64().unwrap();
    assert!((18.0..26.0).contains(&lap), "lap time {lap} s");

    for p in PROCESSES {
        let proc = summary.processes.iter().find(|r| r.name == p).unwrap();
        assert_eq!(
            proc.exit_code,
            Some(0),
            "{p} exit code; see {}",
            proc.log.display()
        );
        assert!(!proc.killed, "{p} needed SIGKILL");
        let report = proc
            .report
            .as_ref()
            .unwrap_or_else(|| panic!("{p} wrote no report"));
        assert!(!report.metrics.is_empty());
        assert!(report_dir.join(format!("{p}.latency.txt")).is_file());
        // Every span and value of the process was recorded during the run.
        for m in &report.metrics {
            assert!(m.count > 0, "{p}: metric {} empty", m.name);
            assert!(m.p50_us <= m.p99_us && m.p99_us <= m.max_us);
        }
    }
    let act = summary.report("actuator_bridge").unwrap();
    let e2e = act.metric("e2e.ins_to_command").unwrap();
    // A plan reaches the actuator within a few controller periods of its INS sample.
    assert!(e2e.p50_us < 50_000.0, "e2e p50 {} µs", e2e.p50_us);
    // The steady-state loops allocate exactly one iceoryx2 loan per published message (data
    // and health).
    for p in PROCESSES {
        let steady = &summary.report(p).unwrap().extra["steady_state"];
        let allocs = steady["loop_allocations"].as_u64().unwrap();
        let sent = steady["messages"].as_u64().unwrap();
        assert!(sent > 0, "{p}: nothing published");
        assert!(
            allocs.abs_diff(sent) <= 1,
            "{p}: {allocs} allocations for {sent} messages"
        );
        // And they come from the pool allocator, not the system's.
        let system = steady["system_allocations"].as_u64().unwrap();
        assert!(system <= 1, "{p}: {system} system allocations in the loop");
    }
    // Every process reported its health at 10 Hz and said `stopping` last.
    for h in &summary.health {
        assert!(
            h.reports >= 20,
            "{}: {} health reports",
            h.process,
            h.reports
        );
        assert_eq!(h.last_state.as_deref(), Some("stopping"), "{h:?}");
    }
    let _ = std::fs::remove_dir_all(&report_dir);
}
