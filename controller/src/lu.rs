//! LU factorization with partial pivoting of the particles' `NX × NX` Newton matrices.
//!
//! The particle simulation factors an `8 × 8` iteration matrix `I − Δs/2 (A − B D K)` for
//! every interval it solves and back-substitutes once per Newton or chord step: about a tenth
//! of a risk-averse tick (`perf` of `ramp bench --controller risk-averse --shadow`) went to
//! nalgebra's `LU::new` and `LU::solve`, whose generic code walks dynamically sized views
//! even for a `Const<8>` matrix. [`Lu`] does the same arithmetic on fixed-size arrays:
//! the same pivot choice (the first entry of largest magnitude), the multipliers scaled by the
//! reciprocal of the pivot, the same update and substitution order, so its results are
//! bit-identical to nalgebra's (the tests check it), and the plans with them.

use model::NX;

use crate::qp::{MatXX, VecX};

/// `P A = L U` of an `NX × NX` matrix, `L` unit lower triangular, stored column-major in one
/// array as nalgebra's `LU` stores it.
#[derive(Clone, Copy, Debug)]
pub struct Lu {
    /// Column `c` of `L − I + U`: `lu[c][r]`.
    lu: [[f64; NX]; NX],
    /// The row swaps `(i, piv)`, in order; only the first `swaps` are used.
    perm: [(u8, u8); NX],
    swaps: usize,
}

impl Lu {
    /// Factor `a`. A column without a nonzero pivot is skipped (as nalgebra does): the factor
    /// is then singular and [`Lu::solve`] returns `None`.
    pub fn new(a: &MatXX) -> Self {
        let mut lu: [[f64; NX]; NX] = std::array::from_fn(|c| std::array::from_fn(|r| a[(r, c)]));
        let mut perm = [(0u8, 0u8); NX];
        let mut swaps = 0;
        for i in 0..NX {
            let mut piv = i;
            let mut largest = lu[i][i].abs();
            for r in i + 1..NX {
                let v = lu[i][r].abs();
                if v > largest {
                    largest = v;
                    piv = r;
                }
            }
            let diag = lu[i][piv];
            if diag == 0.0 {
                continue;
            }
            if piv != i {
                perm[swaps] = (i as u8, piv as u8);
                swaps += 1;
                for col in lu.iter_mut() {
                    col.swap(i, piv);
                }
            }
            let inv_diag = 1.0 / diag;
            let (left, right) = lu.split_at_mut(i + 1);
            let coeffs = &mut left[i];
            for v in &mut coeffs[i + 1..] {
                *v *= inv_diag;
            }
            for col in right.iter_mut() {
                let p = col[i];
                for r in i + 1..NX {
                    col[r] += -p * coeffs[r];
                }
            }
        }
        Self { lu, perm, swaps }
    }

    /// `A⁻¹ b`, or `None` if `U` has a zero on its diagonal.
    pub fn solve(&self, b: &VecX) -> Option<VecX> {
        let mut x: [f64; NX] = (*b).into();
        for &(i, j) in &self.perm[..self.swaps] {
            x.swap(usize::from(i), usize::from(j));
        }
        // L y = P b (unit diagonal)
        for i in 0..NX - 1 {
            let coeff = x[i];
            let col = &self.lu[i];
            for r in i + 1..NX {
                x[r] += -coeff * col[r];
            }
        }
        // U x = y
        for i in (0..NX).rev() {
            let col = &self.lu[i];
            let diag = col[i];
            if diag == 0.0 {
                return None;
            }
            let coeff = x[i] / diag;
            x[i] = coeff;
            for r in 0..i {
                x[r] += -coeff * col[r];
            }
        }
        Some(VecX::from(x))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn lcg(seed: &mut u64) -> f64 {
        *seed = seed
            .wrapping_mul(6_364_136_223_846_793_005)
            .wrapping_add(1_442_695_040_888_963_407);
        (*seed >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
    }

    fn bits(v: &VecX) -> [u64; NX] {
        std::array::from_fn(|r| v[r].to_bits())
    }

    /// The same solutions as nalgebra's LU to the last bit, on well- and ill-conditioned
    /// matrices with pivoting, on matrices like the Newton matrices (near the identity), and
    /// the same refusal on singular ones.
    #[test]
    fn solves_bit_for_bit_as_nalgebra() {
        let mut seed = 7;
        for case in 0..2000 {
            let mut a = MatXX::from_fn(|_, _| lcg(&mut seed));
            match case % 4 {
                // a Newton matrix: identity minus a small Jacobian step
                1 => a = MatXX::identity() - a * 0.05,
                // badly scaled rows and columns
                2 => {
                    for r in 0..NX {
                        a.row_mut(r).scale_mut(10f64.powi(r as i32 - 4));
                    }
                }
                // a zero column below the diagonal, a singular matrix
                3 => {
                    a.column_mut(case % NX).fill(0.0);
                }
                _ => {}
            }
            let b = VecX::from_fn(|_, _| lcg(&mut seed));
            let ours = Lu::new(&a).solve(&b);
            let theirs = a.lu().solve(&b);
            match (ours, theirs) {
                (Some(x), Some(y)) => assert_eq!(bits(&x), bits(&y), "case {case}"),
                (None, None) => {}
                (x, y) => panic!("case {case}: ours {x:?}, nalgebra {y:?}"),
            }
        }
    }

    /// It solves: `A x = b` to rounding on a random regular matrix.
    #[test]
    fn solves_the_system() {
        let mut seed = 11;
        let a = MatXX::from_fn(|_, _| lcg(&mut seed)) + MatXX::identity() * 3.0;
        let b = VecX::from_fn(|_, _| lcg(&mut seed));
        let x = Lu::new(&a).solve(&b).expect("regular");
        assert!((a * x - b).amax() < 1e-13);
    }
}
