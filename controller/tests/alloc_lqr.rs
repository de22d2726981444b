//! `lqr::install` and `GainSchedule::gain_at` run every tick: they must not allocate. A
//! counting global allocator (this file only) proves it after the schedules are built.

use controller::lqr::{self, LqrSettings};
use controller::ocp::{Ocp, Scaling};
use controller::reference::ReferenceFile;
use controller::settings::MpcSettings;
use model::{TireSets, VehicleConfig};

#[global_allocator]
static GLOBAL: alloc_counter::Counting = alloc_counter::Counting;

#[test]
fn install_and_gain_at_allocate_nothing() {
    let text = include_str!("../../config/reference/racing_line.json");
    let reference = ReferenceFile::from_json("racing_line.json", text)
        .unwrap()
        .reference("racing_line.json", 0.0)
        .unwrap();
    let cfg = VehicleConfig::builtin();
    let sets = TireSets::builtin();
    let schedules =
        lqr::gain_schedules(&cfg.chassis, &reference, &sets.mpc, &LqrSettings::default()).unwrap();
    let mut theta = vec![sets.nominal];
    theta.extend_from_slice(&sets.mpc);
    let mut ocp = Ocp::new(
        cfg.chassis,
        cfg.limits,
        theta,
        MpcSettings::default().ocp(),
        Scaling::default(),
    )
    .unwrap();
    let lap = reference.lap_m();
    // Warm-up, then 1000 ticks along two laps (wrapping at s = 0 and negative s included).
    lqr::install(&mut ocp, &schedules, 0.0).unwrap();
    let n = alloc_counter::allocations(|| {
        for tick in 0..1000 {
            let s0 = -10.0 + tick as f64 * 2.0 * lap / 1000.0;
            lqr::install(&mut ocp, &schedules, s0).unwrap();
            std::hint::black_box(schedules[tick % 10].gain_at(s0));
        }
    });
    assert_eq!(n, 0, "install allocated {n} times in 1000 ticks");
    // The gains did land: the last tick's node 0 of particle 1.
    let s_last = -10.0 + 999.0 * 2.0 * lap / 1000.0;
    assert_eq!(*ocp.gain(1, 0), schedules[0].gain_at(s_last));
}
