//! The global-coordinate time derivative and the RK4 step.
//!
//! The chassis rates are the model's own (`model::vehicle::{forces, chassis_rates}`), so the
//! plant and the optimizer share one copy of the physics; the plant adds only the kinematics
//! `Ẋ = v cos(ψ + β)`, `Ẏ = v sin(ψ + β)`, `ψ̇ = r`.

use model::vehicle::{NU, NX, chassis_rates, forces, ix};
use model::{TireParams, Vehicle};

use crate::state::{CarState, NG};

/// Largest `|λ| h` allowed in one RK4 substep, for the stiffest linear mode `λ` of the model
/// (RK4 is stable for real `λ h > −2.78`).
pub const MAX_STIFF_STEP: f64 = 2.0;

/// Time derivative of the global state `(x, y, ψ, r, v, β, ω_r, ΔF_z)` under the controls
/// `u = (δ, τ_comb,r, τ_brakes,f)` [rad, N m, N m] and tire parameters `theta`.
pub fn time_derivative(
    veh: &Vehicle,
    car: &CarState,
    u: &[f64; NU],
    theta: &TireParams,
) -> [f64; NG] {
    let mut x = [0.0; NX];
    x[ix::R] = car.r;
    x[ix::V] = car.v;
    x[ix::BETA] = car.beta;
    x[ix::OMEGA_R] = car.omega_r;
    x[ix::D_FZ] = car.d_fz;
    let f = forces(veh, &x, u, theta);
    let [r_dot, v_dot, beta_dot, omega_r_dot, d_fz_dot] = chassis_rates(veh, &x, u, &f);
    let (sc, cc) = car.course().sin_cos();
    [
        car.v * cc,
        car.v * sc,
        car.r,
        r_dot,
        v_dot,
        beta_dot,
        omega_r_dot,
        d_fz_dot,
    ]
}

/// Bound on the magnitude of the fastest decaying mode of the model at speed `v` [m/s] [1/s]:
/// the tires' steepest slope is their stiffness `C` at zero slip, which gives the rear wheel
/// mode `C_r r_w² / (I_w v)` (≈ 450 1/s at 20 m/s, the stiffest by far), the sideslip mode
/// `(C_f + C_r)/(m v)` and the yaw mode `(a² C_f + b² C_r)/(I_z v)`.
pub fn stiff_rate_bound(veh: &Vehicle, theta: &TireParams, v: f64) -> f64 {
    let v = v.abs();
    let wheel = theta.c_r * veh.r_w * veh.r_w / veh.i_w;
    let slip = (theta.c_f + theta.c_r) / veh.m;
    let yaw = (veh.a * veh.a * theta.c_f + veh.b * veh.b * theta.c_r) / veh.i_z;
    wheel.max(slip).max(yaw) / v
}

/// Number of RK4 substeps for a step of `dt` \[s\] at speed `v` [m/s]: enough that
/// `|λ| h ≤` [`MAX_STIFF_STEP`] for [`stiff_rate_bound`]. One at racing speeds with dt = 1 ms
/// (down to ≈ 4.5 m/s); the rear wheel mode stiffens as `1/v`, so slow driving takes a few.
pub fn substeps(veh: &Vehicle, theta: &TireParams, v: f64, dt: f64) -> usize {
    let n = (stiff_rate_bound(veh, theta, v) * dt / MAX_STIFF_STEP).ceil();
    if n.is_finite() && n >= 1.0 {
        n as usize
    } else {
        1
    }
}

/// One classic RK4 step of `h` \[s\] with the controls and θ held constant.
pub fn rk4(veh: &Vehicle, car: &CarState, u: &[f64; NU], theta: &TireParams, h: f64) -> CarState {
    let x0 = car.to_array();
    let at =
        |k: &[f64; NG], c: f64| CarState::from_array(&std::array::from_fn(|i| x0[i] + c * k[i]));
    let k1 = time_derivative(veh, car, u, theta);
    let k2 = time_derivative(veh, &at(&k1, 0.5 * h), u, theta);
    let k3 = time_derivative(veh, &at(&k2, 0.5 * h), u, theta);
    let k4 = time_derivative(veh, &at(&k3, h), u, theta);
    CarState::from_array(&std::array::from_fn(|i| {
        x0[i] + h / 6.0 * (k1[i] + 2.0 * (k2[i] + k3[i]) + k4[i])
    }))
}

#[cfg(test)]
mod tests {
    use super::*;
    use model::{TireSets, VehicleConfig};

    #[test]
    fn kinematics_follow_the_course() {
        let veh = VehicleConfig::builtin().chassis;
        let theta = TireSets::builtin().nominal;
        let car = CarState {
            psi: 0.3,
            beta: 0.05,
            v: 20.0,
            r: 0.2,
            omega_r: 20.0 / veh.r_w,
            ..CarState::default()
        };
        let d = time_derivative(&veh, &car, &[0.02, 100.0, 0.0], &theta);
        assert!((d[0] - 20.0 * 0.35_f64.cos()).abs() < 1e-12);
        assert!((d[1] - 20.0 * 0.35_f64.sin()).abs() < 1e-12);
        assert_eq!(d[2], 0.2);
    }

    #[test]
    fn substeps_keep_the_wheel_mode_stable() {
        let veh = VehicleConfig::builtin().chassis;
        let theta = TireSets::builtin().nominal;
        assert_eq!(substeps(&veh, &theta, 20.0, 1e-3), 1);
        assert_eq!(substeps(&veh, &theta, 1.0, 1e-3), 5);
        for v in [1.0, 2.0, 5.0, 30.0, 80.0] {
            let n = substeps(&veh, &theta, v, 1e-3);
            assert!(stiff_rate_bound(&veh, &theta, v) * 1e-3 / n as f64 <= MAX_STIFF_STEP);
        }
    }
}
