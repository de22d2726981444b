//! Dense kernels on the small fixed-size matrices of the per-interval hot loops: LU
//! factorization with partial pivoting (the particles' `8 × 8` Newton matrices), the inverse
//! (the `C` blocks condensing eliminates) and products, and the portable fallback of
//! [`crate::block8`], which does the chord iterations' blocks with fused multiply–adds in
//! AVX2 or AVX-512 registers.
//!
//! nalgebra's versions are generic over views and dimensions, and on `8 × 8` matrices spend
//! much of their time outside the arithmetic (about a tenth of a risk-averse tick went to
//! its LU factorizations, solves and inverses). These are the same algorithms on plain
//! arrays with the **same floating-point operations in the same order** (the same pivots,
//! the multipliers scaled by the pivot's reciprocal, every update `y − c·x` as one product
//! and one difference, every entry of a product summed over `k` in order, no fused
//! multiply–add), so every result is bit for bit nalgebra's: switching changed no plan of the
//! validated controller. The tests compare the two on random, pivoting and singular matrices.

use nalgebra::{ArrayStorage, SMatrix, SVector};

/// `A B`, as nalgebra's `&a * &b` on static matrices computes it: entry `(r, c)` is
/// `Σ_k A_rk B_kc` accumulated from `k = 0` up.
pub fn mul<const R: usize, const K: usize, const C: usize>(
    a: &SMatrix<f64, R, K>,
    b: &SMatrix<f64, K, C>,
) -> SMatrix<f64, R, C> {
    let (a, b) = (&a.data.0, &b.data.0);
    let mut out = [[0.0; R]; C];
    for (o, bc) in out.iter_mut().zip(b) {
        for (k, (ak, &bkc)) in a.iter().zip(bc).enumerate() {
            for (or, &ark) in o.iter_mut().zip(ak) {
                *or = if k == 0 { ark * bkc } else { *or + ark * bkc };
            }
        }
    }
    SMatrix::from_data(ArrayStorage(out))
}

/// `P A = L U` of an `N × N` matrix: `L` unit lower triangular below the diagonal of `lu`,
/// `U` on and above it, both column-major (`lu[column][row]`, nalgebra's layout).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Lu<const N: usize> {
    lu: [[f64; N]; N],
    /// Row `i` was swapped with row `piv[i] ≥ i` at step `i`.
    piv: [usize; N],
}

impl<const N: usize> Lu<N> {
    /// Factor `a`. A column with no nonzero pivot is skipped, as nalgebra's `LU::new` does;
    /// [`Lu::solve`] then reports the matrix singular.
    pub fn new(a: &SMatrix<f64, N, N>) -> Self {
        let mut lu = a.data.0;
        let mut piv = [0; N];
        for (i, p) in piv.iter_mut().enumerate() {
            *p = i;
            let Some(r) = pivot_row(&lu, i) else {
                continue;
            };
            *p = r;
            eliminate(&mut lu, i, r);
        }
        Self { lu, piv }
    }

    /// The solution of `A x = b`, or `None` if `U` has a zero on its diagonal.
    pub fn solve(&self, b: &SVector<f64, N>) -> Option<SVector<f64, N>> {
        let mut x = b.data.0[0];
        for (i, &r) in self.piv.iter().enumerate() {
            x.swap(i, r);
        }
        self.solve_permuted(&mut x)
            .then(|| SVector::from_column_slice(&x))
    }

    /// `L U x = b` in place (`b` already permuted); `false` if `U` is singular.
    fn solve_permuted(&self, x: &mut [f64; N]) -> bool {
        let lu = &self.lu;
        for i in 0..N {
            // nalgebra divides by the unit diagonal too; `x / 1.0` is exact.
            let c = x[i];
            for r in i + 1..N {
                x[r] -= c * lu[i][r];
            }
        }
        for i in (0..N).rev() {
            let d = lu[i][i];
            if d == 0.0 {
                return false;
            }
            let c = x[i] / d;
            x[i] = c;
            for r in 0..i {
                x[r] -= c * lu[i][r];
            }
        }
        true
    }
}

/// `A⁻¹`, or `None` if a pivot is zero (nalgebra's `try_inverse` for `N > 4`: the same
/// elimination with the row swaps applied to the identity, then both triangular solves).
///
/// The `N` right-hand sides are solved side by side, a row of all of them at a time: each
/// column sees nalgebra's operations in nalgebra's order, but the `N` divisions of a step
/// are independent, where column by column they form chains of dependent divisions. (One
/// right-hand side, [`Lu::solve`], is twice as fast with its own loops: this code with a
/// width of one took 72 ns against 34 in `examples/lu_timing.rs`.)
pub fn inverse<const N: usize>(a: &SMatrix<f64, N, N>) -> Option<SMatrix<f64, N, N>> {
    let mut lu = a.data.0;
    // the permuted identity, row-major: `x[r][c]` is row `r` of right-hand side `c`
    let mut x = [[0.0; N]; N];
    for (r, row) in x.iter_mut().enumerate() {
        row[r] = 1.0;
    }
    for i in 0..N {
        let r = pivot_row(&lu, i)?;
        x.swap(i, r);
        eliminate(&mut lu, i, r);
    }
    if !solve_side_by_side(&lu, &mut x) {
        return None;
    }
    let mut out = [[0.0; N]; N];
    for (r, row) in x.iter().enumerate() {
        for (c, &v) in row.iter().enumerate() {
            out[c][r] = v;
        }
    }
    Some(SMatrix::from_data(ArrayStorage(out)))
}

/// `L U X = B` in place for the `C` right-hand sides of `x` (`x[r][c]`: row `r` of
/// right-hand side `c`, already permuted), a row of all of them at a time; `false` if `U` is
/// singular. Each column sees [`Lu::solve`]'s operations in its order.
fn solve_side_by_side<const N: usize, const C: usize>(
    lu: &[[f64; N]; N],
    x: &mut [[f64; C]; N],
) -> bool {
    // L y = P b (unit diagonal), then U x = y
    for i in 0..N {
        let (done, rest) = x.split_at_mut(i + 1);
        let xi = &done[i];
        for (j, xr) in rest.iter_mut().enumerate() {
            let l = lu[i][i + 1 + j];
            for (v, &c) in xr.iter_mut().zip(xi) {
                *v -= c * l;
            }
        }
    }
    for i in (0..N).rev() {
        let d = lu[i][i];
        if d == 0.0 {
            return false;
        }
        let (rest, from_i) = x.split_at_mut(i);
        let xi = &mut from_i[0];
        for v in xi.iter_mut() {
            *v /= d;
        }
        for (r, xr) in rest.iter_mut().enumerate() {
            let u = lu[i][r];
            for (v, &c) in xr.iter_mut().zip(xi.iter()) {
                *v -= c * u;
            }
        }
    }
    true
}

/// The first row `r ≥ i` of column `i` with the largest magnitude, or `None` if the entry
/// there is zero.
fn pivot_row<const N: usize>(lu: &[[f64; N]; N], i: usize) -> Option<usize> {
    let col = &lu[i];
    let mut r = i;
    for j in i + 1..N {
        if col[j].abs() > col[r].abs() {
            r = j;
        }
    }
    (col[r] != 0.0).then_some(r)
}

/// Step `i` of the elimination with pivot row `r`: swap rows `i` and `r`, scale the
/// multipliers, update the trailing block.
fn eliminate<const N: usize>(lu: &mut [[f64; N]; N], i: usize, r: usize) {
    if r != i {
        for col in lu.iter_mut() {
            col.swap(i, r);
        }
    }
    let inv = 1.0 / lu[i][i];
    let (left, right) = lu.split_at_mut(i + 1);
    let coeffs = &mut left[i];
    for c in &mut coeffs[i + 1..] {
        *c *= inv;
    }
    for col in right.iter_mut() {
        let p = col[i];
        for j in i + 1..N {
            col[j] -= p * coeffs[j];
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{RngExt, SeedableRng, rngs::StdRng};

    type M8 = SMatrix<f64, 8, 8>;
    type V8 = SVector<f64, 8>;

    fn bits<const R: usize, const C: usize>(m: &SMatrix<f64, R, C>) -> Vec<u64> {
        m.iter().map(|v| v.to_bits()).collect()
    }

    /// Random matrices of several kinds: dense, diagonally dominant (no row swaps), with a
    /// small leading block (swaps at every step), with repeated magnitudes (pivot ties),
    /// with zero columns (singular) and with entries spanning many orders of magnitude.
    fn matrices(rng: &mut StdRng) -> Vec<M8> {
        let mut out = Vec::new();
        for _ in 0..400 {
            let dense = M8::from_fn(|_, _| rng.random_range(-1.0..1.0));
            out.push(dense);
            out.push(dense + M8::identity() * 10.0);
            out.push(M8::from_fn(|r, c| {
                if r <= c {
                    1e-8 * dense[(r, c)]
                } else {
                    dense[(r, c)]
                }
            }));
            out.push(M8::from_fn(|r, c| ((r * 3 + c) % 4) as f64 - 1.5));
            let mut singular = dense;
            singular.set_column(rng.random_range(0..8), &V8::zeros());
            out.push(singular);
            out.push(M8::from_fn(|_, _| {
                rng.random_range(-1.0..1.0) * 10f64.powi(rng.random_range(-12..12))
            }));
        }
        out
    }

    #[test]
    fn solve_is_bit_for_bit_nalgebras() {
        let mut rng = StdRng::seed_from_u64(7);
        let (mut solved, mut singular) = (0, 0);
        for a in matrices(&mut rng) {
            let b = V8::from_fn(|_, _| rng.random_range(-1.0..1.0));
            let ours = Lu::new(&a).solve(&b);
            let theirs = a.lu().solve(&b);
            assert_eq!(ours.is_some(), theirs.is_some(), "{a}");
            if let (Some(x), Some(y)) = (ours, theirs) {
                assert_eq!(bits(&x), bits(&y), "{a}");
                // and it is a solution, not only the same numbers
                if a.norm() < 1e3 && a.try_inverse().is_some_and(|i| i.norm() < 1e6) {
                    assert!((a * x - b).amax() < 1e-8, "{a}");
                }
                solved += 1;
            } else {
                singular += 1;
            }
        }
        assert!(
            solved > 1500 && singular >= 400,
            "{solved} solved, {singular} singular"
        );
    }

    #[test]
    fn inverse_is_bit_for_bit_nalgebras() {
        let mut rng = StdRng::seed_from_u64(11);
        let mut inverted = 0;
        for a in matrices(&mut rng) {
            let ours = inverse(&a);
            let theirs = a.try_inverse();
            assert_eq!(ours.is_some(), theirs.is_some(), "{a}");
            if let (Some(x), Some(y)) = (ours, theirs) {
                assert_eq!(bits(&x), bits(&y), "{a}");
                inverted += 1;
            }
        }
        assert!(inverted > 1500, "{inverted}");
    }

    #[test]
    fn products_are_bit_for_bit_nalgebras() {
        let mut rng = StdRng::seed_from_u64(13);
        let all = matrices(&mut rng);
        for (a, b) in all.iter().zip(all.iter().rev()) {
            assert_eq!(bits(&mul(a, b)), bits(&(a * b)));
            let u = SMatrix::<f64, 8, 3>::from_fn(|_, _| rng.random_range(-1.0..1.0));
            assert_eq!(bits(&mul(a, &u)), bits(&(a * u)));
            let v = V8::from_fn(|_, _| rng.random_range(-1e3..1e3));
            assert_eq!(bits(&mul(a, &v)), bits(&(a * v)));
        }
        // and it is the product
        let a = M8::from_fn(|r, c| (r + 2 * c) as f64);
        let b = M8::from_fn(|r, c| (r as f64) - (c as f64));
        let by_hand = M8::from_fn(|r, c| (0..8).map(|k| a[(r, k)] * b[(k, c)]).sum());
        assert_eq!(mul(&a, &b), by_hand);
    }

    #[test]
    fn a_zero_pivot_column_is_reported_singular() {
        let mut a = M8::identity();
        a[(3, 3)] = 0.0;
        assert_eq!(Lu::new(&a).solve(&V8::repeat(1.0)), None);
        assert_eq!(inverse(&a), None);
        // zero only on the diagonal: a row swap finds a pivot
        a[(5, 3)] = 2.0;
        a[(3, 5)] = 1.0;
        a[(5, 5)] = 0.0;
        let x = Lu::new(&a)
            .solve(&V8::repeat(1.0))
            .expect("regular after pivoting");
        assert!((a * x - V8::repeat(1.0)).amax() < 1e-15);
    }
}
