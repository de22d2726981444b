//! `Actuator::step` and `Actuator::set_plan` do not allocate: a counting global allocator
//! (per thread, so parallel tests do not disturb it) watches 6000 ticks at 1 kHz through every
//! mode, with states at 250 Hz, plans at 20 Hz (some invalid) and a planner outage.

mod common;

use actuator_bridge::{Actuator, ActuatorSettings};
use common::{MS, plan, ramp, state};
use shared_types::{ActuatorCommand, CommandMode, Plan, VehicleState};

#[global_allocator]
static GLOBAL: alloc_counter::Counting = alloc_counter::Counting;

/// Allocations made so far on this thread.
fn allocations() -> u64 {
    alloc_counter::so_far() as u64
}

#[test]
fn step_and_set_plan_do_not_allocate() {
    let mut act = Actuator::new(ActuatorSettings::default()).unwrap();
    // Half of the plans are tracked with their feedback law.
    let reference = controller::reference::ReferenceFile::builtin()
        .reference("builtin", 0.5)
        .unwrap();
    let gains = actuator_bridge::plan_feedback_gains(
        &model::VehicleConfig::builtin().chassis,
        &reference,
        &model::TireSets::builtin().nominal,
    )
    .unwrap();
    act.set_plan_feedback(Some(gains));
    let n = 6000u64;
    let v = 25.0;
    // Inputs prepared before counting. Plans every 50 ms, except during an outage from 2 s to
    // 3 s (→ Stale, then Fallback); every fifth plan is invalid.
    let plans: Vec<(u64, Plan)> = (0..n / 50)
        .filter(|j| !(40..60).contains(j))
        .map(|j| {
            let t = j * 50 * MS;
            let mut p = plan(j + 1, t, v * t as f64 * 1e-9, 3.0, 33, ramp);
            if j % 5 == 4 {
                p.controls[3][1] = f64::NAN;
            }
            if j % 2 == 0 {
                p.flags = shared_types::plan_flags::FEEDBACK;
            }
            (t + 10 * MS, p)
        })
        .collect();
    let states: Vec<VehicleState> = (0..n / 4)
        .map(|j| {
            let t = j * 4 * MS;
            state(j + 1, t, v * t as f64 * 1e-9, v, 0.5, 0.01)
        })
        .collect();
    let mut out = ActuatorCommand::default();
    // Warm-up: one tick with no plan.
    act.step(0, None, &mut out);

    let before = allocations();
    let mut next_plan = 0;
    let mut modes = [0u64; 4];
    for k in 1..n {
        let now = k * MS;
        while next_plan < plans.len() && plans[next_plan].0 <= now {
            let _ = act.set_plan(&plans[next_plan].1, now);
            next_plan += 1;
        }
        let st = (k % 4 == 0).then(|| &states[(k / 4) as usize]);
        act.step(now, st, &mut out);
        modes[out.mode as usize] += 1;
        std::hint::black_box(&out);
    }
    let after = allocations();

    assert_eq!(after - before, 0, "allocations in step / set_plan");
    for m in [
        CommandMode::Tracking,
        CommandMode::Stale,
        CommandMode::Fallback,
        CommandMode::NoPlan,
    ] {
        assert!(modes[m.as_u8() as usize] > 0, "never in {m:?}: {modes:?}");
    }
    assert!(act.stats().plans_rejected > 0 && act.time_in_fallback_ns(n * MS) > 0);
    // The counter does count.
    let boxed = std::hint::black_box(Box::new(after));
    assert!(allocations() > after && *boxed == after);
}
