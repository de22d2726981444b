//! Single-track vehicle dynamics with wheelspeed and load transfer (paper eq. 1 and eq. 3).
//!
//! States, in time: `x̃ = (r, v, β, ω_r, ΔF_z, e, Δφ, s)`; in path progress the 8th state is the
//! time `t`. Controls in both: `u = (δ, τ_comb,r, τ_brakes,f)`. Angles in rad, speeds in m/s,
//! torques in N m at the wheels, forces in N.
//!
//! The paper's four time-domain actuators split the combined rear torque as
//! `τ_engine = max(0, τ_comb,r)`, `τ_brakes,r = min(0, τ_comb,r)`. In eq. 1 the two only ever
//! appear as their sum `τ_engine + τ_brakes,r = τ_comb,r`, so the model takes `τ_comb,r`
//! directly: exact and smooth, with no approximation of the split (see [`split_rear_torque`]).

use crate::params::{TireParams, Vehicle};
use crate::scalar::{Scalar, sin_cos};
use crate::tire::{self, AxleForce};

/// Number of states.
pub const NX: usize = 8;
/// Number of controls.
pub const NU: usize = 3;

/// Indices into the state vector.
pub mod ix {
    /// Yaw rate `r` [rad/s].
    pub const R: usize = 0;
    /// Speed `v` [m/s] (magnitude of the CG velocity).
    pub const V: usize = 1;
    /// Sideslip `β` \[rad\].
    pub const BETA: usize = 2;
    /// Rear wheelspeed `ω_r` [rad/s].
    pub const OMEGA_R: usize = 3;
    /// Load transferred from the front to the rear axle `ΔF_z` \[N\].
    pub const D_FZ: usize = 4;
    /// Lateral deviation from the path `e` \[m\], positive to the left.
    pub const E: usize = 5;
    /// Angle of the velocity to the path tangent `Δφ` \[rad\].
    pub const D_PHI: usize = 6;
    /// Path progress `s` \[m\] (time domain).
    pub const S: usize = 7;
    /// Time `t` \[s\] (path-progress domain).
    pub const T: usize = 7;
}

/// Indices into the control vector.
pub mod iu {
    /// Road-wheel steering angle `δ` \[rad\].
    pub const DELTA: usize = 0;
    /// Combined rear torque `τ_comb,r` [N m]: engine when positive, rear brake when negative.
    pub const TAU_R: usize = 1;
    /// Front brake torque `τ_brakes,f ≤ 0` [N m].
    pub const TAU_BF: usize = 2;
}

/// The tire forces `(F_xf, F_yf, F_xr, F_yr)` \[N\], each axle in its wheel frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Forces<D> {
    pub front: AxleForce<D>,
    pub rear: AxleForce<D>,
}

impl<D: Scalar> Forces<D> {
    /// In the paper's order `(F_xf, F_yf, F_xr, F_yr)`.
    pub fn to_array(&self) -> [D; 4] {
        [self.front.fx, self.front.fy, self.rear.fx, self.rear.fy]
    }
}

/// Slip quantities of both axles.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Slips<D> {
    /// `tan α_f = (v sin β + a r)/(v cos β) − δ` [-].
    pub tan_alpha_f: D,
    /// `tan α_r = (v sin β − b r)/(v cos β)` [-].
    pub tan_alpha_r: D,
    /// Rear slip ratio `κ_r = (r_w ω_r − v)/v` [-].
    pub kappa_r: D,
}

/// Slip angles and ratio from the chassis states `(r, v, β, ω_r)` and the steering `δ`.
pub fn slips<D: Scalar>(veh: &Vehicle, r: D, v: D, beta: D, omega_r: D, delta: D) -> Slips<D> {
    slips_at(veh, r, v, sin_cos(beta), omega_r, delta)
}

/// [`slips`] with `(sin β, cos β)` given: [`time_derivative`] shares them with the chassis
/// rates (a call of `libm`'s `sincos` is opaque to the optimizer, which cannot merge two).
fn slips_at<D: Scalar>(
    veh: &Vehicle,
    r: D,
    v: D,
    (sb, cb): (D, D),
    omega_r: D,
    delta: D,
) -> Slips<D> {
    let vx = v * cb;
    let vy = v * sb;
    Slips {
        tan_alpha_f: (vy + r * veh.a) / vx - delta,
        tan_alpha_r: (vy - r * veh.b) / vx,
        kappa_r: (omega_r * veh.r_w - v) / v,
    }
}

/// Axle loads `(F_zf, F_zr) = (F_nom,zf − ΔF_z, F_nom,zr + ΔF_z)` \[N\].
pub fn axle_loads<D: Scalar>(veh: &Vehicle, d_fz: D) -> (D, D) {
    (-d_fz + veh.f_nom_zf(), d_fz + veh.f_nom_zr())
}

/// Tire forces at chassis state `x` (only `r, v, β, ω_r, ΔF_z` are read) and control `u`.
pub fn forces<D: Scalar>(veh: &Vehicle, x: &[D; NX], u: &[D; NU], theta: &TireParams) -> Forces<D> {
    forces_at(veh, x, u, theta, sin_cos(x[ix::BETA]))
}

/// [`forces`] with `(sin β, cos β)` given (see [`slips_at`]).
fn forces_at<D: Scalar>(
    veh: &Vehicle,
    x: &[D; NX],
    u: &[D; NU],
    theta: &TireParams,
    beta_sc: (D, D),
) -> Forces<D> {
    let s = slips_at(
        veh,
        x[ix::R],
        x[ix::V],
        beta_sc,
        x[ix::OMEGA_R],
        u[iu::DELTA],
    );
    let (fzf, fzr) = axle_loads(veh, x[ix::D_FZ]);
    Forces {
        front: tire::front(
            s.tan_alpha_f,
            fzf,
            u[iu::TAU_BF],
            veh.r_w,
            theta.mu_f,
            theta.c_f,
        ),
        rear: tire::rear(s.tan_alpha_r, s.kappa_r, fzr, theta.mu_r, theta.c_r),
    }
}

/// Rates of the chassis states `(ṙ, v̇, β̇, ω̇_r, ΔḞ_z)` given the tire forces.
pub fn chassis_rates<D: Scalar>(veh: &Vehicle, x: &[D; NX], u: &[D; NU], f: &Forces<D>) -> [D; 5] {
    chassis_rates_at(veh, x, u, f, sin_cos(x[ix::BETA]))
}

/// [`chassis_rates`] with `(sin β, cos β)` given (see [`slips_at`]).
fn chassis_rates_at<D: Scalar>(
    veh: &Vehicle,
    x: &[D; NX],
    u: &[D; NU],
    f: &Forces<D>,
    (sb, cb): (D, D),
) -> [D; 5] {
    let (r, v, d_fz) = (x[ix::R], x[ix::V], x[ix::D_FZ]);
    let delta = u[iu::DELTA];
    let (fxf, fyf, fxr, fyr) = (f.front.fx, f.front.fy, f.rear.fx, f.rear.fy);
    let (sd, cd) = sin_cos(delta);
    // sin(δ − β), cos(δ − β) by the angle-difference identities: one call fewer
    let (sdb, cdb) = (sd * cb - cd * sb, cd * cb + sd * sb);
    let r_dot = ((fyf * cd + fxf * sd) * veh.a - fyr * veh.b) / veh.i_z;
    let v_dot = (-fyf * sdb + fxf * cdb + fyr * sb + fxr * cb) / veh.m;
    let beta_dot = -r + (fyf * cdb + fxf * sdb + fyr * cb - fxr * sb) / (v * veh.m);
    let omega_r_dot = (u[iu::TAU_R] - fxr * veh.r_w) / veh.i_w;
    let d_fz_dot = -(d_fz - (fxr + fxf * cd - fyf * sd) * (veh.h_cg / veh.wheelbase())) * veh.c;
    [r_dot, v_dot, beta_dot, omega_r_dot, d_fz_dot]
}

/// Time derivative of `x̃ = (r, v, β, ω_r, ΔF_z, e, Δφ, s)` (paper eq. 1), with the path's
/// curvature `kappa` [1/m] at the current `s`. `Δφ̇ = β̇ + r − κ ṡ` (the paper prints `ṙ` for
/// the yaw rate `r`; DESIGN.md §1).
pub fn time_derivative<D: Scalar>(
    veh: &Vehicle,
    x: &[D; NX],
    u: &[D; NU],
    theta: &TireParams,
    kappa: f64,
) -> [D; NX] {
    let beta_sc = sin_cos(x[ix::BETA]);
    let f = forces_at(veh, x, u, theta, beta_sc);
    let [r_dot, v_dot, beta_dot, omega_r_dot, d_fz_dot] = chassis_rates_at(veh, x, u, &f, beta_sc);
    let (v, e, d_phi) = (x[ix::V], x[ix::E], x[ix::D_PHI]);
    let (sp, cp) = sin_cos(d_phi);
    let s_dot = v * cp / (-e * kappa + 1.0);
    [
        r_dot,
        v_dot,
        beta_dot,
        omega_r_dot,
        d_fz_dot,
        v * sp,
        beta_dot + x[ix::R] - s_dot * kappa,
        s_dot,
    ]
}

/// Path-progress derivative `x'(s) = (ṙ, v̇, β̇, ω̇_r, ΔḞ_z, ė, Δφ̇, 1) / ṡ` (paper eq. 3) of
/// `x = (r, v, β, ω_r, ΔF_z, e, Δφ, t)`, with the path curvature `kappa` [1/m] at this `s`.
/// The 8th state (`t`) is not read.
pub fn path_derivative<D: Scalar>(
    veh: &Vehicle,
    x: &[D; NX],
    u: &[D; NU],
    theta: &TireParams,
    kappa: f64,
) -> [D; NX] {
    let xt = time_derivative(veh, x, u, theta, kappa);
    let inv_s_dot = xt[ix::S].recip();
    let mut xp = xt.map(|d| d * inv_s_dot);
    xp[ix::T] = inv_s_dot;
    xp
}

/// Adhesion margins `(σ_f² − σ_slip,f², σ_r² − σ_slip,r²)` [-]: negative while both axles
/// grip, positive once a tire slides fully. Squared so the front's `σ_f = |tan α_f|` is smooth
/// at zero slip. The racing line constrains these to be ≤ 0 (DESIGN.md §3).
pub fn adhesion<D: Scalar>(veh: &Vehicle, x: &[D; NX], u: &[D; NU], theta: &TireParams) -> [D; 2] {
    let s = slips(
        veh,
        x[ix::R],
        x[ix::V],
        x[ix::BETA],
        x[ix::OMEGA_R],
        u[iu::DELTA],
    );
    let (fzf, fzr) = axle_loads(veh, x[ix::D_FZ]);
    let (fzf, fzr) = (clamp_load(fzf), clamp_load(fzr));
    let grip_f = fzf * theta.mu_f;
    let fxf = u[iu::TAU_BF] / veh.r_w;
    let room = grip_f * grip_f - fxf * fxf;
    let slip_f = tire::sliding_threshold(
        if room.re() > 0.0 {
            room.sqrt()
        } else {
            D::zero()
        },
        theta.c_f,
    );
    let slip_r = tire::sliding_threshold(fzr * theta.mu_r, theta.c_r);
    [
        s.tan_alpha_f * s.tan_alpha_f - slip_f * slip_f,
        s.tan_alpha_r * s.tan_alpha_r + s.kappa_r * s.kappa_r - slip_r * slip_r,
    ]
}

fn clamp_load<D: Scalar>(fz: D) -> D {
    if fz.re() > 0.0 { fz } else { D::zero() }
}

/// The plant's split of the combined rear torque into `(τ_engine ≥ 0, τ_brakes,r ≤ 0)` [N m].
pub fn split_rear_torque(tau_comb_r: f64) -> (f64, f64) {
    (tau_comb_r.max(0.0), tau_comb_r.min(0.0))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::VehicleConfig;
    use crate::params::TireSets;

    fn setup() -> (Vehicle, TireParams) {
        (
            VehicleConfig::builtin().chassis,
            TireSets::builtin().nominal,
        )
    }

    #[test]
    fn path_derivative_times_s_dot_is_time_derivative() {
        let (veh, theta) = setup();
        let x: [f64; NX] = [0.3, 22.0, 0.04, 22.0 / 0.36 * 1.03, 800.0, 1.2, 0.05, 0.0];
        let u: [f64; NU] = [0.06, 1200.0, -300.0];
        let kappa = 1.0 / 40.0;
        let xt = time_derivative(&veh, &x, &u, &theta, kappa);
        let xp = path_derivative(&veh, &x, &u, &theta, kappa);
        for i in 0..7 {
            assert!((xp[i] * xt[ix::S] - xt[i]).abs() < 1e-9 * (1.0 + xt[i].abs()));
        }
        assert!((xp[ix::T] * xt[ix::S] - 1.0).abs() < 1e-12);
    }

    #[test]
    fn straight_ahead_free_rolling_has_no_forces() {
        let (veh, theta) = setup();
        let v = 25.0;
        let x: [f64; NX] = [0.0, v, 0.0, v / veh.r_w, 0.0, 0.0, 0.0, 0.0];
        let xt = time_derivative(&veh, &x, &[0.0, 0.0, 0.0], &theta, 0.0);
        for (i, d) in xt.iter().enumerate() {
            let expect = if i == ix::S { v } else { 0.0 };
            assert!((d - expect).abs() < 1e-12, "state {i}: {d}");
        }
    }

    #[test]
    fn rear_torque_split_sums_to_the_combined_torque() {
        for tau in [-4000.0, -1.0, 0.0, 2.5, 3500.0] {
            let (eng, brk) = split_rear_torque(tau);
            assert!(eng >= 0.0 && brk <= 0.0);
            assert_eq!(eng + brk, tau);
        }
    }
}
