//! Constant steer, with the rear torque that holds the speed: the plant settles on the circle
//! of the model's own steady state.

mod common;

use model::vehicle::{NU, NX, chassis_rates, forces, ix};
use model::{TireParams, Vehicle};
use nalgebra::{SMatrix, SVector};
use plant::{CarState, Command};

/// Steady-state unknowns `z = (r, β, ω_r, ΔF_z, τ_comb,r)` at speed `v` and steer `delta`.
fn rates(
    veh: &Vehicle,
    theta: &TireParams,
    v: f64,
    delta: f64,
    z: &SVector<f64, 5>,
) -> SVector<f64, 5> {
    let mut x = [0.0; NX];
    x[ix::R] = z[0];
    x[ix::V] = v;
    x[ix::BETA] = z[1];
    x[ix::OMEGA_R] = z[2];
    x[ix::D_FZ] = z[3];
    let u: [f64; NU] = [delta, z[4], 0.0];
    let f = forces(veh, &x, &u, theta);
    SVector::from(chassis_rates(veh, &x, &u, &f))
}

/// Solve `ṙ = v̇ = β̇ = ω̇_r = ΔḞ_z = 0` by Newton with a central-difference Jacobian.
fn steady_state(veh: &Vehicle, theta: &TireParams, v: f64, delta: f64) -> SVector<f64, 5> {
    let mut z = SVector::from([v * delta / veh.wheelbase(), 0.0, v / veh.r_w, 0.0, 0.0]);
    for _ in 0..50 {
        let f = rates(veh, theta, v, delta, &z);
        if f.norm() < 1e-9 {
            return z;
        }
        let mut jac = SMatrix::<f64, 5, 5>::zeros();
        for j in 0..5 {
            let h = 1e-6 * z[j].abs().max(1e-2);
            let (mut zp, mut zm) = (z, z);
            zp[j] += h;
            zm[j] -= h;
            jac.set_column(
                j,
                &((rates(veh, theta, v, delta, &zp) - rates(veh, theta, v, delta, &zm))
                    / (2.0 * h)),
            );
        }
        let step = jac.lu().solve(&f).expect("regular steady-state Jacobian");
        z -= step;
    }
    panic!("steady state did not converge");
}

/// Algebraic (Kåsa) circle fit: centre and radius [m].
fn fit_circle(points: &[(f64, f64)]) -> (f64, f64, f64) {
    let mut a = SMatrix::<f64, 3, 3>::zeros();
    let mut b = SVector::<f64, 3>::zeros();
    for &(x, y) in points {
        let row = SVector::from([x, y, 1.0]);
        a += row * row.transpose();
        b += row * -(x * x + y * y);
    }
    let p = a.lu().solve(&b).unwrap();
    let (cx, cy) = (-0.5 * p[0], -0.5 * p[1]);
    (cx, cy, (cx * cx + cy * cy - p[2]).sqrt())
}

#[test]
fn settles_on_the_steady_state_circle() {
    let veh = common::vehicle().chassis;
    let theta = common::nominal();
    let (v, delta) = (15.0, 0.05);
    let z = steady_state(&veh, &theta, v, delta);
    let radius = v / z[0];
    // Sanity: the car understeers (C_f is small), so it turns wider than the kinematic radius
    // L/δ; the linear bicycle model's δ = L/R + K a_y/g, K = F_zf/C_f − F_zr/C_r, agrees.
    let k_us = veh.f_nom_zf() / theta.c_f - veh.f_nom_zr() / theta.c_r;
    let delta_linear = veh.wheelbase() / radius + k_us * v * v / radius / veh.g;
    assert!(radius > veh.wheelbase() / delta, "R = {radius}");
    assert!(
        (delta_linear - delta).abs() < 0.05 * delta,
        "R = {radius}, linear δ {delta_linear}"
    );

    // Start straight and free rolling: the plant must find the circle by itself.
    let track = common::skid_pad(300.0, 250.0);
    let start = CarState::free_rolling(track.centerline.pose(0.0, 0.0), v, veh.r_w);
    let mut plant = common::plant_on(track, start, 1e-3);
    // The steady-state torque, plus a speed loop that removes the speed lost while turning in
    // (with the torque alone the speed mode relaxes over minutes): zero in the steady state.
    let gain = 2000.0; // N m per m/s: a 0.35 s time constant
    let mut settled = Vec::new();
    for k in 0..30_000 {
        let cmd = Command {
            delta_rad: delta,
            tau_comb_r_nm: z[4] + gain * (v - plant.state().v),
            tau_brake_f_nm: 0.0,
        };
        plant.step(&cmd);
        if k >= 20_000 && k % 10 == 0 {
            settled.push((plant.state().x, plant.state().y));
        }
    }
    assert!(plant.status().is_running(), "{:?}", plant.status());
    let (cx, cy, r_fit) = fit_circle(&settled);
    let worst = settled
        .iter()
        .map(|&(x, y)| ((x - cx).hypot(y - cy) - r_fit).abs())
        .fold(0.0, f64::max);
    let s = plant.state();
    println!(
        "R model {radius:.6} m, fit {r_fit:.6} m, off-circle {worst:.2e} m, state {s:?}, steady {z:?}"
    );
    assert!(worst < 1e-4, "not a circle: {worst} m");
    assert!(
        (r_fit - radius).abs() < 1e-5 * radius,
        "fit {r_fit} m vs steady state {radius} m"
    );
    let err = [
        s.v - v,
        s.r - z[0],
        s.beta - z[1],
        s.omega_r - z[2],
        s.d_fz - z[3],
    ];
    let tol = [1e-6, 1e-7, 1e-7, 1e-5, 1e-3];
    for (i, (e, t)) in err.iter().zip(tol).enumerate() {
        assert!(e.abs() < t, "state {i} off the steady state by {e}");
    }
}
