//! The offline racing line: periodic, inside the bounds, adhering, plausibly fast, and the
//! shipped reference file is what `ramp racing-line` computes.

use controller::racing_line::{self, RacingLineSettings};
use controller::reference::ReferenceFile;
use model::track::Track;
use model::vehicle::{self, ix};
use model::{TireSets, VehicleConfig};

#[test]
fn racing_line_is_periodic_feasible_plausible_and_matches_the_shipped_file() {
    let veh = VehicleConfig::builtin();
    let theta = TireSets::builtin().nominal;
    let track = Track::oval();
    let settings = RacingLineSettings::default();
    let line = racing_line::solve(&veh.chassis, &veh.limits, &theta, &track, &settings).unwrap();
    let n = line.x.len() - 1;
    assert_eq!(n, settings.intervals);

    // Periodic: node N is node 0 again (but for the time), controls too.
    for r in 0..8 {
        if r != ix::T {
            let d = (line.x[n][r] - line.x[0][r]).abs();
            assert!(
                d < 1e-5 * (1.0 + line.x[0][r].abs()),
                "state {r} does not wrap: {d}"
            );
        }
    }
    for r in 0..3 {
        assert!((line.u[n][r] - line.u[0][r]).abs() < 1e-3 * (1.0 + line.u[0][r].abs()));
    }
    // Inside |e| ≤ 5 m, within the actuator limits, both axles adhering, no drift.
    for k in 0..=n {
        let (x, u) = (&line.x[k], &line.u[k]);
        assert!(
            x[ix::E].abs() <= settings.max_offset_m + 1e-5,
            "node {k}: e = {}",
            x[ix::E]
        );
        for r in 0..3 {
            assert!(veh.limits.lower()[r] - 1e-6 <= u[r] && u[r] <= veh.limits.upper()[r] + 1e-6);
        }
        let margin = vehicle::adhesion(&veh.chassis, x, u, &theta);
        assert!(
            margin[0] < 1e-5 && margin[1] < 1e-5,
            "node {k} slides: {margin:?}"
        );
        assert!(x[ix::BETA].abs() < 0.07, "node {k}: beta {}", x[ix::BETA]);
    }
    // Plausible lap time: faster than a constant-speed lap at the slowest corner speed, slower
    // than one at the top speed.
    let v_min = line.x.iter().map(|x| x[ix::V]).fold(f64::MAX, f64::min);
    let v_max = line.x.iter().map(|x| x[ix::V]).fold(f64::MIN, f64::max);
    assert!(line.lap_time_s < track.lap_length() / v_min);
    assert!(line.lap_time_s > track.lap_length() / v_max);
    assert!(
        (18.0..26.0).contains(&line.lap_time_s),
        "lap time {}",
        line.lap_time_s
    );

    // The shipped file is this computation's output.
    let shipped = ReferenceFile::builtin();
    let made = line
        .to_reference_file(&track, settings.reference_grid_m)
        .unwrap();
    assert_eq!(made.samples(), shipped.samples());
    assert!((made.lap_time_s - shipped.lap_time_s).abs() < 1e-6);
    assert!((made.lap_m - shipped.lap_m).abs() < 1e-6);
    for j in 0..made.samples() {
        assert!((made.x_m[j] - shipped.x_m[j]).abs() < 1e-4);
        assert!((made.y_m[j] - shipped.y_m[j]).abs() < 1e-4);
        assert!((made.kappa_per_m[j] - shipped.kappa_per_m[j]).abs() < 1e-5);
        for r in 0..8 {
            let (a, b) = (made.x_ref[j][r], shipped.x_ref[j][r]);
            assert!(
                (a - b).abs() < 1e-5 * (1.0 + b.abs()),
                "sample {j} state {r}: {a} vs {b}"
            );
        }
    }
}

#[test]
fn shipped_reference_has_track_edges_around_the_line() {
    let f = ReferenceFile::builtin();
    let track = Track::oval();
    let path = f.path("builtin").unwrap();
    for j in (0..f.samples()).step_by(7) {
        let s = j as f64 * f.lap_m / f.samples() as f64;
        let (left, right) = (f.edge_left_m[j], f.edge_right_m[j]);
        assert!(
            left > 0.5 && right < -0.5,
            "sample {j}: edges {left} {right}"
        );
        // The edges are at |n| = 6 m from the centerline.
        for e in [left, right] {
            let p = path.pose(s, e);
            let q = track.centerline.project(p.x, p.y, None);
            assert!(
                (q.n.abs() - track.half_width_m).abs() < 1e-3,
                "sample {j}: |n| {}",
                q.n
            );
        }
    }
    // The MPC plans inside the edges by its margin.
    let r = f.reference("builtin", 1.0).unwrap();
    let p = r.at(100.0);
    assert!(p.e_min < 0.0 && p.e_max > 0.0);
}
