//! `Plant::step` does not allocate: a counting global allocator watches 2000 steps.

mod common;

use model::Track;
use plant::Command;

#[global_allocator]
static GLOBAL: alloc_counter::Counting = alloc_counter::Counting;

#[test]
fn step_does_not_allocate() {
    let track = Track::oval();
    let sc = common::scenario("wet", &track);
    let start = common::on_oval(&track, 510.0, 15.0);
    let mut plant = plant::Plant::new(
        &common::vehicle(),
        common::nominal(),
        track,
        sc,
        plant::PlantSettings::default(),
        start,
    )
    .unwrap();
    // Through the wet patch's edge at s = 520, in the turn, with a bad hint now and then.
    // A crude lane keeper around the arc's steady steer keeps the car on the track.
    let steer = |p: &plant::Plant| {
        let f = p.frenet();
        Command {
            delta_rad: 0.1 - 0.05 * f.n - 0.5 * f.dphi,
            tau_comb_r_nm: 300.0,
            tau_brake_f_nm: 0.0,
        }
    };
    plant.step(&steer(&plant));
    let before = alloc_counter::so_far();
    for _ in 0..2000 {
        plant.step(&steer(&plant));
        let _ = plant.track().centerline.project(0.0, 0.0, None);
    }
    let after = alloc_counter::so_far();
    assert!(plant.status().is_running(), "{:?}", plant.status());
    assert!(
        plant.frenet().s > 520.0,
        "did not reach the patch: {:?}",
        plant.frenet()
    );
    assert_eq!(after - before, 0, "allocations in step");
    // The counter does count.
    let boxed = std::hint::black_box(Box::new(after));
    assert!(alloc_counter::so_far() > after && *boxed == after);
}
