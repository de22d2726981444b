//! The isotropic coupled-slip brush Fiala tire (paper §II), as read in `docs/model.md`.
//!
//! Readings where the paper's typesetting is inconsistent (DESIGN.md §1):
//! - the front brake force is the brake torque over the wheel radius, `F_xf = τ_brakes,f / r_w`,
//!   and never more than the road can take: `F_xf = max(τ_brakes,f / r_w, −μ_f F_zf)`;
//! - the total slip `σ = √(tan²α + κ²)` lives in tan-space, so the sliding threshold is
//!   `σ_slip = 3 F_max / C` there, which makes `F_total` continuous with zero slope at `σ_slip`;
//! - forces are evaluated through `F_total / σ`, whose limit as `σ → 0` is `C`, so values and
//!   derivatives stay finite at zero slip.
//!
//! Every function is generic over the scalar so that forward-mode automatic differentiation
//! (num-dual) runs through the same code the plant simulates with.

use crate::scalar::Scalar;

/// Longitudinal and lateral force of one axle in the wheel frame \[N\].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AxleForce<D> {
    /// Longitudinal force `F_x` \[N\], positive forward.
    pub fx: D,
    /// Lateral force `F_y` \[N\], positive to the left.
    pub fy: D,
}

/// Total slip `σ = √(tan²α + κ²)` [-].
///
/// At exactly zero slip the derivative of the square root is unbounded, but every force is
/// `(F_total/σ)·(slip component)` and the ratio's slope times a zero component is zero, so the
/// exact derivative of the forces is obtained by giving `σ` no derivative there.
#[inline]
pub fn total_slip<D: Scalar>(tan_alpha: D, kappa: D) -> D {
    let s2 = tan_alpha * tan_alpha + kappa * kappa;
    if s2.re() > 0.0 { s2.sqrt() } else { D::zero() }
}

/// Sliding threshold in tan-space, `σ_slip = 3 F_max / C` [-].
pub fn sliding_threshold<D: Scalar>(f_max: D, c: f64) -> D {
    f_max * (3.0 / c)
}

/// Force magnitude over total slip, `F_total(σ) / σ` \[N\].
///
/// For `σ < σ_slip`: `C − C²σ/(3F_max) + C³σ²/(27F_max²)`; beyond: `F_max / σ` (full sliding).
/// Equals `C` at `σ = 0`; zero when `F_max = 0` (no grip left).
#[inline]
pub fn force_per_slip<D: Scalar>(sigma: D, c: f64, f_max: D) -> D {
    if f_max.re() <= 0.0 {
        return D::zero();
    }
    if sigma.re() < sliding_threshold(f_max, c).re() {
        // q = C σ / F_max ∈ [0, 3): the polynomial in a dimensionless form.
        let q = sigma * c / f_max;
        (q * q * (1.0 / 27.0) - q * (1.0 / 3.0) + 1.0) * c
    } else {
        f_max / sigma
    }
}

/// Force magnitude `F_total(σ)` \[N\] (for plots and tests; the model uses [`force_per_slip`]).
pub fn total_force<D: Scalar>(sigma: D, c: f64, f_max: D) -> D {
    force_per_slip(sigma, c, f_max) * sigma
}

/// Front axle force: the brake force derates the friction circle, no longitudinal slip.
///
/// - `tan_alpha`: tangent of the front slip angle [-];
/// - `fz`: front normal load \[N\] (clamped at 0: a lifted wheel has no grip);
/// - `tau_brake`: front brake torque at the wheels `τ_brakes,f ≤ 0` [N m];
/// - `r_w`: wheel radius \[m\]; `mu`, `c`: `μ_f` [-], `C_f` \[N\].
pub fn front<D: Scalar>(
    tan_alpha: D,
    fz: D,
    tau_brake: D,
    r_w: f64,
    mu: f64,
    c: f64,
) -> AxleForce<D> {
    let fz = if fz.re() > 0.0 { fz } else { D::zero() };
    let grip = fz * mu;
    // A locked wheel transmits no more than the road can take.
    let requested = tau_brake / r_w;
    let fx = if requested.re() > -grip.re() {
        requested
    } else {
        -grip
    };
    let room = grip * grip - fx * fx;
    let f_max = if room.re() > 0.0 {
        room.sqrt()
    } else {
        D::zero()
    };
    let sigma = total_slip(tan_alpha, D::zero());
    AxleForce {
        fx,
        fy: -force_per_slip(sigma, c, f_max) * tan_alpha,
    }
}

/// Rear axle force from the slip angle and the slip ratio `κ_r = (r_w ω_r − v)/v`.
///
/// - `tan_alpha`: tangent of the rear slip angle [-]; `kappa`: slip ratio [-];
/// - `fz`: rear normal load \[N\] (clamped at 0); `mu`, `c`: `μ_r` [-], `C_r` \[N\].
pub fn rear<D: Scalar>(tan_alpha: D, kappa: D, fz: D, mu: f64, c: f64) -> AxleForce<D> {
    let fz = if fz.re() > 0.0 { fz } else { D::zero() };
    let f_max = fz * mu;
    let ratio = force_per_slip(total_slip(tan_alpha, kappa), c, f_max);
    AxleForce {
        fx: ratio * kappa,
        fy: -ratio * tan_alpha,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use num_dual::{Dual64, first_derivative};

    const C: f64 = 115e3;
    const FZ: f64 = 10_000.0;
    const MU: f64 = 1.0;

    fn fy_of_alpha(alpha: f64) -> f64 {
        front(alpha.tan(), FZ, 0.0, 0.36, MU, C).fy
    }

    #[test]
    fn slope_at_zero_slip_is_the_stiffness() {
        let (f, df) = first_derivative(
            |t: Dual64| front(t, Dual64::from(FZ), Dual64::from(0.0), 0.36, MU, C).fy,
            0.0,
        );
        assert_eq!(f, 0.0);
        assert!((df + C).abs() < 1e-9 * C, "dFy/dtan(alpha) = {df}");
        // And for the rear, with both slip components at zero.
        let (_, dk) = first_derivative(
            |k: Dual64| rear(Dual64::from(0.0), k, Dual64::from(FZ), MU, 280e3).fx,
            0.0,
        );
        assert!((dk - 280e3).abs() < 1e-6, "dFx/dkappa = {dk}");
    }

    #[test]
    fn saturates_at_the_friction_limit() {
        for alpha in [0.3_f64, 0.5, 0.8, 1.2] {
            let fy = fy_of_alpha(-alpha);
            assert!((fy - MU * FZ).abs() < 1e-9, "alpha {alpha}: {fy}");
        }
        // Combined rear slip: the magnitude is F_max whichever way it slides.
        let f = rear(0.3, -0.4, FZ, MU, 280e3);
        assert!((f.fx.hypot(f.fy) - MU * FZ).abs() < 1e-9);
    }

    #[test]
    fn odd_in_slip_angle() {
        for alpha in [0.001, 0.02, 0.05, 0.09, 0.3] {
            assert!((fy_of_alpha(alpha) + fy_of_alpha(-alpha)).abs() < 1e-9);
        }
    }

    #[test]
    fn continuous_with_zero_slope_at_sliding_threshold() {
        let f_max = MU * FZ;
        let s_slip = sliding_threshold(f_max, C);
        let below = total_force(s_slip * (1.0 - 1e-9), C, f_max);
        let above = total_force(s_slip * (1.0 + 1e-9), C, f_max);
        assert!((below - f_max).abs() < 1e-4 && (above - f_max).abs() < 1e-9);
        let (_, slope) = first_derivative(
            |s: Dual64| total_force(s, C, Dual64::from(f_max)),
            s_slip * (1.0 - 1e-7),
        );
        assert!(
            slope.abs() < 1e-3 * C,
            "slope just below sigma_slip: {slope}"
        );
    }

    #[test]
    fn front_brake_force_is_torque_over_radius_capped_by_grip() {
        let f = front(0.0, FZ, -1800.0, 0.36, MU, C);
        assert!((f.fx + 5000.0).abs() < 1e-9);
        // Asking for more than μ F_z locks the wheel: the force is capped, no lateral grip left.
        let f = front(0.05, FZ, -9000.0, 0.36, MU, C);
        assert_eq!(f.fx, -MU * FZ);
        assert_eq!(f.fy, 0.0);
    }

    #[test]
    fn brake_force_derates_lateral_capacity() {
        let free = front(-0.5, FZ, 0.0, 0.36, MU, C).fy;
        let braking = front(-0.5, FZ, -0.36 * 6000.0, 0.36, MU, C).fy;
        assert!((free - MU * FZ).abs() < 1e-9);
        assert!((braking - 8000.0).abs() < 1e-6, "{braking}");
    }

    #[test]
    fn no_load_no_force() {
        let f = rear(0.1, 0.1, -5.0, MU, 280e3);
        assert_eq!((f.fx, f.fy), (0.0, 0.0));
    }
}
