//! `Estimator::step` and `Estimator::check_stale` do not allocate: a counting global
//! allocator (per thread, so parallel tests do not disturb it) watches 6000 samples, good ones
//! across the lap wrap and every rejection class among them.

mod common;

use estimator_bridge::{Estimator, EstimatorSettings, LoadTransferSource};
use shared_types::{InsValid, VehicleState};

#[global_allocator]
static GLOBAL: alloc_counter::Counting = alloc_counter::Counting;

/// Allocations made so far on this thread.
fn allocations() -> u64 {
    alloc_counter::so_far() as u64
}

#[test]
fn step_does_not_allocate() {
    let path = common::oval();
    let lap = path.length();
    let settings = EstimatorSettings {
        load_transfer: LoadTransferSource::Estimate,
        ..EstimatorSettings::default()
    };
    let mut est = Estimator::new(path.clone(), settings).unwrap();
    let mut out = VehicleState::default();
    // Inputs prepared before counting; 6000 samples at 30 m/s from 30 m before the finish
    // line cover 720 m, through the wrap.
    let n = 6000u64;
    let samples: Vec<_> = (0..n)
        .map(|k| {
            let (mut ins, _) = common::synthetic(&path, k, 30.0, lap - 30.0, 0);
            match k % 50 {
                10 => ins.x_m = f64::NAN,
                20 => ins.header.stamp_ns -= 2 * common::DT_NS,
                30 => ins.y_m += 5.0,
                40 => ins.vx_mps = 500.0,
                45 => ins.valid = InsValid::POSE,
                _ => {}
            }
            ins
        })
        .collect();
    // Warm-up.
    est.step(&samples[0], &mut out).unwrap();

    let before = allocations();
    let (mut ok, mut rejected, mut stale) = (0, 0, 0);
    for ins in &samples[1..] {
        match est.step(ins, &mut out) {
            Ok(()) => ok += 1,
            Err(_) => rejected += 1,
        }
        if est
            .check_stale(ins.header.stamp_ns + 60_000_000, &mut out)
            .is_err()
        {
            stale += 1;
        }
        std::hint::black_box(&out);
    }
    let after = allocations();

    assert_eq!(after - before, 0, "allocations in step / check_stale");
    assert_eq!(rejected, 5 * n / 50);
    assert_eq!(ok + rejected, n - 1);
    assert_eq!(stale, n - 1);
    assert!(
        est.lap() >= 1,
        "did not cross the finish line: s = {}",
        out.s_m
    );
    // The counter does count.
    let boxed = std::hint::black_box(Box::new(after));
    assert!(allocations() > after && *boxed == after);
}
