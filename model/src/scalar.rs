//! The scalar the model is written in: `f64` for simulation, a first-order num-dual number
//! for the MPC's Jacobians, so that both run through the same code.
//!
//! The model's angles go through [`sin_cos`], the `libm` crate's `sincos` (musl's algorithm,
//! within an ulp like glibc's). glibc's `sincos` saves and restores the rounding mode on every
//! call; it was ≈ 7 % of a risk-averse tick, and the `libm` crate's takes half its time
//! (docs/mpc-log.md, "The model's sines and cosines").

use num_dual::{Dual64, DualNum, DualSVec64};

/// A scalar the model can be evaluated with: `f64`, [`Dual64`] or [`DualSVec64`].
///
/// Only first-order numbers: the model never needs second derivatives, and [`sin_cos`] is
/// written out for each type by the chain rule of its order.
pub trait Scalar: DualNum<Primitive = f64> + Copy {
    /// `(sin x, cos x)` of `x` \[rad\]; see [`sin_cos`].
    fn libm_sin_cos(self) -> (Self, Self);
}

/// `(sin x, cos x)` of an angle `x` \[rad\] and their derivatives, by the `libm` crate.
#[inline]
pub fn sin_cos<D: Scalar>(x: D) -> (D, D) {
    x.libm_sin_cos()
}

impl Scalar for f64 {
    #[inline]
    fn libm_sin_cos(self) -> (Self, Self) {
        libm::sincos(self)
    }
}

impl Scalar for Dual64 {
    #[inline]
    fn libm_sin_cos(self) -> (Self, Self) {
        let (s, c) = libm::sincos(self.re);
        (Dual64::new(s, self.eps * c), Dual64::new(c, self.eps * -s))
    }
}

impl<const N: usize> Scalar for DualSVec64<N> {
    #[inline]
    fn libm_sin_cos(self) -> (Self, Self) {
        let (s, c) = libm::sincos(self.re);
        (
            DualSVec64::new(s, self.eps * c),
            DualSVec64::new(c, self.eps * -s),
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Values within an ulp of the standard library's, derivatives by num-dual's own rule.
    #[test]
    fn agrees_with_std_and_num_dual() {
        for i in -40..=40 {
            let x = 0.0789 * f64::from(i);
            let (s, c) = sin_cos(x);
            let (s_std, c_std) = x.sin_cos();
            assert!((s - s_std).abs() <= f64::EPSILON * s_std.abs().max(1e-300));
            assert!((c - c_std).abs() <= f64::EPSILON * c_std.abs());

            let xd = Dual64::from_re(x).derivative();
            let ((s, c), (s_nd, c_nd)) = (sin_cos(xd), DualNum::sin_cos(&xd));
            assert!((s.eps - s_nd.eps).abs() <= 2.0 * f64::EPSILON);
            assert!((c.eps - c_nd.eps).abs() <= 2.0 * f64::EPSILON);
            assert_eq!((s.re, c.re), sin_cos(x));

            let xv = DualSVec64::<3>::from_re(x).derivative(1) * 2.0;
            let ((s, c), (s_nd, c_nd)) = (sin_cos(xv), DualNum::sin_cos(&xv));
            for (a, b) in [(s, s_nd), (c, c_nd)] {
                let (da, db) = (a.eps.0.unwrap(), b.eps.0.unwrap());
                assert!((da - db).amax() <= 4.0 * f64::EPSILON, "{da} {db}");
                assert_eq!((da[0], da[2]), (0.0, 0.0));
            }
        }
    }
}
