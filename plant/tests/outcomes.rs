//! Open-loop runs that must end, and the friction map seen by the plant.

mod common;

use model::Track;
use plant::{CarState, Command, Plant, PlantSettings, Status};

#[test]
fn coasting_straight_keeps_speed_and_line() {
    let track = Track::oval();
    let start = common::on_oval(&track, 10.0, 20.0);
    let mut plant = common::plant_on(track, start, 1e-3);
    for _ in 0..6000 {
        plant.step(&Command::default());
    }
    // No drag in the model: nothing acts on a free-rolling car going straight.
    let s = plant.state();
    assert_eq!(plant.status(), Status::Running);
    assert!(
        (s.v - 20.0).abs() < 1e-12 && s.r == 0.0 && s.beta == 0.0,
        "{s:?}"
    );
    assert!(
        (s.x - 130.0).abs() < 1e-9 && s.y.abs() < 1e-12 && s.psi == 0.0,
        "{s:?}"
    );
    assert!((plant.time_s() - 6.0).abs() < 1e-12);
    assert!((plant.distance_m() - 120.0).abs() < 1e-9 && plant.frenet().n.abs() < 1e-9);
}

#[test]
fn full_throttle_with_big_steer_spins() {
    let track = Track::oval();
    let start = common::on_oval(&track, 10.0, 20.0);
    let mut plant = common::plant_on(track, start, 1e-3);
    let cmd = Command {
        delta_rad: 0.3,
        tau_comb_r_nm: 3500.0,
        tau_brake_f_nm: 0.0,
    };
    let mut steps = 0;
    while plant.status().is_running() && steps < 10_000 {
        plant.step(&cmd);
        steps += 1;
    }
    let Status::SpunOut { s, t } = plant.status() else {
        panic!(
            "expected a spin, got {:?} with {:?}",
            plant.status(),
            plant.state()
        );
    };
    println!(
        "spun at s = {s}, t = {t}, beta {}, n {}",
        plant.state().beta,
        plant.frenet().n
    );
    assert!(plant.state().beta.abs() > 0.35);
    assert_eq!(t, plant.time_s());
    assert!(
        plant.frenet().n.abs() <= 6.0,
        "left the track before spinning"
    );
    // The end is final: further steps do nothing.
    let frozen = *plant.state();
    plant.step(&cmd);
    assert_eq!(*plant.state(), frozen);
    assert_eq!(plant.time_s(), t);
}

#[test]
fn driving_straight_into_the_turn_leaves_the_track() {
    let track = Track::oval();
    let start = common::on_oval(&track, 140.0, 20.0);
    let mut plant = common::plant_on(track, start, 1e-3);
    let mut last_n = 0.0;
    while plant.status().is_running() && plant.time_s() < 10.0 {
        last_n = plant.frenet().n;
        plant.step(&Command::default());
    }
    let Status::OffTrack { s, t } = plant.status() else {
        panic!("expected off track, got {:?}", plant.status());
    };
    println!("off track at s = {s}, t = {t}");
    // The centerline turns left at s = 150; the car carries on east and leaves on the right.
    assert!(plant.frenet().n < -6.0 && last_n >= -6.0);
    assert!(s > 150.0 && s < 200.0, "s = {s}");
    assert!((s - plant.frenet().s).abs() < 1e-12);
}

#[test]
fn braking_to_a_stop_stalls() {
    let track = Track::oval();
    let start = common::on_oval(&track, 20.0, 5.0);
    let mut plant = common::plant_on(track, start, 1e-3);
    let cmd = Command {
        delta_rad: 0.0,
        tau_comb_r_nm: -1000.0,
        tau_brake_f_nm: -2000.0,
    };
    while plant.status().is_running() && plant.time_s() < 10.0 {
        plant.step(&cmd);
    }
    let Status::Stalled { t, .. } = plant.status() else {
        panic!("expected a stall, got {:?}", plant.status());
    };
    assert!(
        plant.state().v < 1.0 && plant.state().v > 0.9,
        "{:?}",
        plant.state()
    );
    assert!(t > 0.2 && t < 2.0, "t = {t}");
}

#[test]
fn commands_are_clamped_to_the_actuator_limits() {
    let track = Track::oval();
    let start = common::on_oval(&track, 10.0, 20.0);
    let mut plant = common::plant_on(track, start, 1e-3);
    plant.step(&Command {
        delta_rad: 2.0,
        tau_comb_r_nm: -9000.0,
        tau_brake_f_nm: 500.0,
    });
    let c = plant.last_command();
    assert_eq!(
        (c.delta_rad, c.tau_comb_r_nm, c.tau_brake_f_nm),
        (0.5, -4000.0, 0.0)
    );
    plant.step(&Command {
        delta_rad: f64::NAN,
        ..Command::default()
    });
    assert_eq!(plant.last_command().delta_rad, 0.0);
    assert_eq!(plant.nonfinite_commands(), 1);
    assert!(plant.state().is_finite());
}

/// Steps of a free-rolling car from centerline `s0` until `until` steps have passed, with θ
/// before each step.
fn thetas_along(scenario: &str, s0: f64, steps: usize) -> Vec<(f64, f64)> {
    let track = Track::oval();
    let sc = common::scenario(scenario, &track);
    let start = common::on_oval(&track, s0, 20.0);
    let mut plant = Plant::new(
        &common::vehicle(),
        common::nominal(),
        track,
        sc,
        PlantSettings::default(),
        start,
    )
    .unwrap();
    let mut out = Vec::new();
    for _ in 0..steps {
        out.push((plant.frenet().s, plant.theta().mu_f));
        plant.step(&Command::default());
    }
    out
}

#[test]
fn the_wet_patch_changes_theta_at_its_edges() {
    let lap = Track::oval().lap_length();
    // Entry at s = 520 (in turn 2), and exit 15.0 m into the first straight (616.33 − lap).
    for (s0, edge) in [(519.0, 520.0), (14.0, 616.33 - lap)] {
        let seen = thetas_along("wet", s0, 100);
        for &(s, mu) in &seen {
            let on_patch = if s0 > 500.0 { s >= edge } else { s < edge };
            assert_eq!(mu, if on_patch { 0.75 } else { 1.02 }, "s = {s}");
        }
        assert!(seen.first().unwrap().0 < edge && seen.last().unwrap().0 > edge);
    }
    for &(_, mu) in &thetas_along("dry", 519.0, 100) {
        assert_eq!(mu, 1.02);
    }
}

#[test]
fn the_plant_drives_with_the_patch_theta() {
    // Same state and command on and off the patch: only θ differs, and so must the motion.
    let run = |scenario: &str| {
        let track = Track::oval();
        let sc = common::scenario(scenario, &track);
        let start = CarState {
            r: 0.5,
            beta: -0.02,
            ..common::on_oval(&track, 540.0, 20.0)
        };
        let mut plant = Plant::new(
            &common::vehicle(),
            common::nominal(),
            track,
            sc,
            PlantSettings::default(),
            start,
        )
        .unwrap();
        for _ in 0..100 {
            plant.step(&Command {
                delta_rad: 0.08,
                tau_comb_r_nm: 1500.0,
                tau_brake_f_nm: 0.0,
            });
        }
        *plant.state()
    };
    let (dry, wet) = (run("dry"), run("wet"));
    assert!((dry.r - wet.r).abs() > 1e-3, "dry {dry:?} wet {wet:?}");
}

#[test]
fn laps_are_counted_at_the_start_line() {
    let track = Track::oval();
    let lap = track.lap_length();
    let start = common::on_oval(&track, lap - 5.0, 20.0);
    let mut plant = common::plant_on(track, start, 1e-3);
    assert_eq!(plant.laps_completed(), 0);
    for _ in 0..500 {
        plant.step(&Command::default());
    }
    assert_eq!(plant.laps_completed(), 1);
    // The last 5 m are the end of a clothoid (κ ≤ 1/200), so the straight-driving car is a
    // little off the centerline and its progress a little short of its 10 m of travel.
    assert!(
        (plant.s_unwrapped() - (lap + 5.0)).abs() < 0.01,
        "{}",
        plant.s_unwrapped()
    );
    assert!((plant.frenet().s - 5.0).abs() < 0.01 && (plant.distance_m() - 10.0).abs() < 0.01);
    assert!((plant.s_unwrapped() - plant.distance_m() - (lap - 5.0)).abs() < 1e-9);
}
