//! Forward-mode AD Jacobians of the model against central finite differences, at random
//! points in every regime: grip, front and rear sliding, braking up to a locked front wheel,
//! wheelspin and rear lock.

use model::config::VehicleConfig;
use model::params::{TireParams, Vehicle};
use model::trapezoid::{NZ, linearize_interval, linearize_node, residual};
use model::vehicle::{NU, NX, path_derivative};
use rand::rngs::StdRng;
use rand::{RngExt, SeedableRng};

fn random_case(rng: &mut StdRng, veh: &Vehicle) -> ([f64; NX], [f64; NU], TireParams, f64) {
    let v = rng.random_range(8.0..40.0);
    let slip_ratio = match rng.random_range(0..4) {
        0 => rng.random_range(-0.02..0.02), // rolling
        1 => rng.random_range(0.05..0.6),   // wheelspin
        2 => rng.random_range(-0.9..-0.05), // rear braking towards lock
        _ => rng.random_range(-0.2..0.2),
    };
    let x = [
        rng.random_range(-0.8..0.8),
        v,
        rng.random_range(-0.3..0.3),
        v * (1.0 + slip_ratio) / veh.r_w,
        rng.random_range(-3000.0..3000.0),
        rng.random_range(-5.0..5.0),
        rng.random_range(-0.4..0.4),
        rng.random_range(0.0..50.0),
    ];
    let u = [
        rng.random_range(-0.5..0.5),
        rng.random_range(-4000.0..3500.0),
        if rng.random_bool(0.3) {
            0.0
        } else {
            rng.random_range(-3000.0..0.0)
        },
    ];
    let theta = if rng.random_bool(0.5) {
        TireParams::new(1.02, 1.08, 115e3, 280e3)
    } else {
        TireParams::new(
            rng.random_range(0.6..1.1),
            rng.random_range(0.6..1.1),
            rng.random_range(80e3..160e3),
            rng.random_range(240e3..320e3),
        )
    };
    let kappa = rng.random_range(-1.0 / 40.0..1.0 / 40.0);
    (x, u, theta, kappa)
}

/// Relative step for central differences, scaled to the variable's magnitude.
fn step(z: f64) -> f64 {
    1e-6 * z.abs().max(1.0)
}

fn close(ad: f64, fd: f64, scale: f64) -> bool {
    (ad - fd).abs() <= 1e-5 * (scale + ad.abs())
}

#[test]
fn node_jacobian_matches_central_differences() {
    let veh = VehicleConfig::builtin().chassis;
    let mut rng = StdRng::seed_from_u64(7);
    let mut checked = 0;
    for case in 0..400 {
        let (x, u, theta, kappa) = random_case(&mut rng, &veh);
        let lin = linearize_node(&veh, &x, &u, &theta, kappa);
        let xp = path_derivative(&veh, &x, &u, &theta, kappa);
        for i in 0..NX {
            assert!((lin.xp[i] - xp[i]).abs() <= 1e-12 * (1.0 + xp[i].abs()));
        }
        for j in 0..NZ {
            let h = step(if j < NX { x[j] } else { u[j - NX] });
            let eval = |d: f64| {
                let (mut xx, mut uu) = (x, u);
                if j < NX {
                    xx[j] += d
                } else {
                    uu[j - NX] += d
                }
                path_derivative(&veh, &xx, &uu, &theta, kappa)
            };
            let (fp, fm) = (eval(h), eval(-h));
            for i in 0..NX {
                let fd = (fp[i] - fm[i]) / (2.0 * h);
                // Column scale: how large this row's entries are in the units of the state.
                let scale = lin.jac.row(i).amax() * 1e-3 + 1e-9;
                assert!(
                    close(lin.jac[(i, j)], fd, scale),
                    "case {case}: d x'[{i}] / d z[{j}]: AD {} vs FD {fd} at x={x:?} u={u:?}",
                    lin.jac[(i, j)]
                );
                checked += 1;
            }
        }
    }
    assert_eq!(checked, 400 * NZ * NX);
}

#[test]
fn interval_jacobians_match_central_differences() {
    let veh = VehicleConfig::builtin().chassis;
    let mut rng = StdRng::seed_from_u64(11);
    let ds = 3.0;
    for case in 0..200 {
        let (x0, u0, theta, k0) = random_case(&mut rng, &veh);
        let (mut x1, u1, _, k1) = random_case(&mut rng, &veh);
        x1[1] = x0[1] + rng.random_range(-1.0..1.0); // neighbouring nodes have similar speed
        let lin = linearize_interval(&veh, ds, &x0, &u0, &x1, &u1, &theta, k0, k1);
        let f = residual(&veh, ds, &x0, &u0, &x1, &u1, &theta, k0, k1);
        assert!((lin.f - f).amax() < 1e-12 * (1.0 + f.amax()));
        // Perturb each of the 22 interval variables in turn: (x_k, u_k, x_{k+1}, u_{k+1}).
        for j in 0..2 * NZ {
            let base = [x0.as_slice(), u0.as_slice(), x1.as_slice(), u1.as_slice()].concat();
            let h = step(base[j]);
            let eval = |d: f64| {
                let mut z = base.clone();
                z[j] += d;
                let xa: [f64; NX] = z[0..NX].try_into().unwrap();
                let ua: [f64; NU] = z[NX..NZ].try_into().unwrap();
                let xb: [f64; NX] = z[NZ..NZ + NX].try_into().unwrap();
                let ub: [f64; NU] = z[NZ + NX..].try_into().unwrap();
                residual(&veh, ds, &xa, &ua, &xb, &ub, &theta, k0, k1)
            };
            let fd = (eval(h) - eval(-h)) / (2.0 * h);
            for i in 0..NX {
                let ad = match j {
                    j if j < NX => lin.dx_k[(i, j)],
                    j if j < NZ => lin.du_k[(i, j - NX)],
                    j if j < NZ + NX => lin.dx_k1[(i, j - NZ)],
                    j => lin.du_k1[(i, j - NZ - NX)],
                };
                let scale = 1e-3 * (lin.dx_k.row(i).amax() + lin.dx_k1.row(i).amax()) + 1e-9;
                assert!(
                    close(ad, fd[i], scale),
                    "case {case}: df[{i}]/dz[{j}]: AD {ad} vs FD {}",
                    fd[i]
                );
            }
        }
    }
}

#[test]
fn jacobian_is_finite_at_zero_slip() {
    // Straight ahead, free rolling: both tires at exactly zero slip, where sqrt has no slope.
    let veh = VehicleConfig::builtin().chassis;
    let v = 20.0;
    let x = [0.0, v, 0.0, v / veh.r_w, 0.0, 0.0, 0.0, 0.0];
    let lin = linearize_node(
        &veh,
        &x,
        &[0.0; NU],
        &TireParams::new(1.02, 1.08, 115e3, 280e3),
        0.0,
    );
    assert!(lin.jac.iter().all(|j| j.is_finite()));
    // d(r')/d(delta) = a C_f / (I_z s_dot): the front tire's stiffness acting through the arm a.
    let expect = veh.a * 115e3 / veh.i_z / v;
    assert!((lin.jac[(0, NX)] - expect).abs() < 1e-9 * expect);
}
