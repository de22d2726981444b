//! `8 × 8` block algebra (`NX = 8` rows) with fused multiply–adds: the inverse of the chord
//! method's iteration matrices and the product of a chord iteration ([`crate::ocp`]), and
//! condensing's particle blocks (`C⁻¹` and the products with it, `qp::condensed_ipm::condense`).
//!
//! On [`Isa::Avx512`] a column of eight `f64` is one 512-bit register: a product is a chain of
//! fused multiply–adds per output column, and the inverse is Gauss–Jordan elimination with
//! partial pivoting on the sixteen columns of `[A | I]`, a row operation being one
//! multiply–add per column. On [`Isa::Avx2Fma`] the same operations in the same order run in
//! two 256-bit registers a column (rows 0–3 and 4–7): every operation is an IEEE one with one
//! rounding, lane by lane (the pivot search and the row swaps are exact), so the two give the
//! same bits on finite blocks. Both round differently from [`dense`]'s nalgebra-identical
//! loops (fused multiply–adds; Gauss–Jordan instead of LU and two triangular solves); the
//! tests below hold them within a few ulps of nalgebra. [`Isa::Portable`] uses [`dense`] and
//! keeps nalgebra's bits. A chord iteration evaluates its residual exactly, so the inverse's
//! rounding can only change how fast it converges, not what it converges to; the condensed
//! IPM checks its solution in the full space, so condensing's rounding cannot make a `Solved`
//! one worse than its tolerance. docs/mpc-log.md, "The chord iterations in 512-bit registers",
//! "The full-space check" and "The 8 × 8 blocks with AVX2", has the measurements.

use nalgebra::SMatrix;

use crate::dense;
use crate::qp::MatXX;
use crate::qp::condensed_ipm::Isa;

/// Rows of every block: the state dimension.
const R: usize = 8;

/// The eight steps of Gauss–Jordan elimination on `[m | x]`, `true` if all found a pivot:
/// instances of the calling module's const-generic `gauss_jordan_step`, so that every index
/// is a constant.
macro_rules! gauss_jordan {
    ($m:expr, $x:expr) => {
        gauss_jordan_step::<0>($m, $x)
            && gauss_jordan_step::<1>($m, $x)
            && gauss_jordan_step::<2>($m, $x)
            && gauss_jordan_step::<3>($m, $x)
            && gauss_jordan_step::<4>($m, $x)
            && gauss_jordan_step::<5>($m, $x)
            && gauss_jordan_step::<6>($m, $x)
            && gauss_jordan_step::<7>($m, $x)
    };
}

/// `A B` for an `8 × 8` `A` and an `8 × C` `B`, in 512-bit registers if `isa` is
/// [`Isa::Avx512`] and the CPU has it, in 256-bit ones (the same bits) for any other `isa`
/// but [`Isa::Portable`] on a CPU with AVX2 and FMA, else by [`dense::mul`].
#[inline]
pub fn mul<const C: usize>(isa: Isa, a: &MatXX, b: &SMatrix<f64, R, C>) -> SMatrix<f64, R, C> {
    #[cfg(target_arch = "x86_64")]
    if isa == Isa::Avx512 && std::is_x86_feature_detected!("avx512f") {
        // SAFETY: the CPU has AVX-512F (checked: `isa` is the caller's word only; the check
        // is a cached load).
        return unsafe { avx512::mul(a, b) };
    }
    #[cfg(target_arch = "x86_64")]
    if isa != Isa::Portable && has_fma() {
        // SAFETY: the CPU has AVX2 and FMA (checked).
        return unsafe { fma::mul(a, b) };
    }
    let _ = isa;
    dense::mul(a, b)
}

/// `A⁻¹`, or `None` if a pivot is zero (partial pivoting: the largest magnitude in the
/// column, the first such row on ties), in registers as [`mul`]; on [`Isa::Portable`], or a
/// CPU without AVX2 and FMA, [`dense::inverse`].
#[inline]
pub fn inverse(isa: Isa, a: &MatXX) -> Option<MatXX> {
    #[cfg(target_arch = "x86_64")]
    if isa == Isa::Avx512 && std::is_x86_feature_detected!("avx512f") {
        // SAFETY: as in `mul`.
        return unsafe { avx512::inverse(a) };
    }
    #[cfg(target_arch = "x86_64")]
    if isa != Isa::Portable && has_fma() {
        // SAFETY: as in `mul`.
        return unsafe { fma::inverse(a) };
    }
    let _ = isa;
    dense::inverse(a)
}

/// Whether the CPU has AVX2 and FMA (cached loads after the first call).
#[cfg(target_arch = "x86_64")]
#[inline]
fn has_fma() -> bool {
    std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma")
}

/// The [`avx512`] kernels' arithmetic in two 256-bit registers a column (rows 0–3 and
/// 4–7): every fused multiply–add of theirs is one here, lane for lane, so the same bits on
/// CPUs without AVX-512 (module docs).
#[cfg(target_arch = "x86_64")]
mod fma {
    use std::arch::x86_64::{
        __m256d, _mm256_add_pd, _mm256_fmadd_pd, _mm256_fnmadd_pd, _mm256_loadu_pd, _mm256_mul_pd,
        _mm256_set1_pd, _mm256_storeu_pd,
    };

    use nalgebra::{ArrayStorage, SMatrix};

    use super::R;
    use crate::qp::MatXX;

    /// A column's two halves.
    #[target_feature(enable = "avx2,fma")]
    #[inline]
    fn load(col: &[f64; R]) -> [__m256d; 2] {
        // SAFETY: four `f64` from offsets 0 and 4 of an eight-entry array; unaligned loads
        // are allowed.
        unsafe {
            [
                _mm256_loadu_pd(col.as_ptr()),
                _mm256_loadu_pd(col[4..].as_ptr()),
            ]
        }
    }

    #[target_feature(enable = "avx2,fma")]
    #[inline]
    fn store(col: &mut [f64; R], v: [__m256d; 2]) {
        // SAFETY: as in `load`.
        unsafe {
            _mm256_storeu_pd(col.as_mut_ptr(), v[0]);
            _mm256_storeu_pd(col[4..].as_mut_ptr(), v[1]);
        }
    }

    /// [`super::mul`]: output column `c` is `Σ_k A_k b_kc`, two chains of fused
    /// multiply–adds (even and odd `k`) added at the end, as `avx512::mul`.
    #[target_feature(enable = "avx2,fma")]
    pub(super) fn mul<const C: usize>(a: &MatXX, b: &SMatrix<f64, R, C>) -> SMatrix<f64, R, C> {
        let ac: [[__m256d; 2]; R] = std::array::from_fn(|k| load(&a.data.0[k]));
        let mut out = [[0.0; R]; C];
        for (o, bc) in out.iter_mut().zip(&b.data.0) {
            let (b0, b1) = (_mm256_set1_pd(bc[0]), _mm256_set1_pd(bc[1]));
            let mut even = [_mm256_mul_pd(ac[0][0], b0), _mm256_mul_pd(ac[0][1], b0)];
            let mut odd = [_mm256_mul_pd(ac[1][0], b1), _mm256_mul_pd(ac[1][1], b1)];
            for k in (2..R).step_by(2) {
                let (bk, bk1) = (_mm256_set1_pd(bc[k]), _mm256_set1_pd(bc[k + 1]));
                for h in 0..2 {
                    even[h] = _mm256_fmadd_pd(ac[k][h], bk, even[h]);
                    odd[h] = _mm256_fmadd_pd(ac[k + 1][h], bk1, odd[h]);
                }
            }
            store(
                o,
                [
                    _mm256_add_pd(even[0], odd[0]),
                    _mm256_add_pd(even[1], odd[1]),
                ],
            );
        }
        SMatrix::from_data(ArrayStorage(out))
    }

    /// [`super::inverse`] by Gauss–Jordan elimination on `[A | I]`, step by step as
    /// `avx512::inverse`.
    #[target_feature(enable = "avx2,fma")]
    pub(super) fn inverse(a: &MatXX) -> Option<MatXX> {
        let mut m = a.data.0;
        let mut x = MatXX::identity().data.0;
        let done = gauss_jordan!(&mut m, &mut x);
        done.then_some(SMatrix::from_data(ArrayStorage(x)))
    }

    /// Step `I`: pivot on column `I` of `m`, the first row `r ≥ I` of largest magnitude, and
    /// eliminate it from every other row of `[m | x]`. `false` if the pivot is zero, or a
    /// candidate is NaN. (`I` a constant, so that every index is one.)
    #[target_feature(enable = "avx2,fma")]
    #[inline]
    fn gauss_jordan_step<const I: usize>(m: &mut [[f64; R]; R], x: &mut [[f64; R]; R]) -> bool {
        let i = I;
        let (mut best, mut at) = (0.0, None);
        for (r, v) in m[i].iter().enumerate().skip(i) {
            let mag = v.abs();
            if mag.is_nan() {
                return false;
            }
            if mag > best {
                (best, at) = (mag, Some(r));
            }
        }
        let Some(r) = at else {
            return false;
        };
        if r != i {
            for col in m[i..].iter_mut().chain(x.iter_mut()) {
                col.swap(i, r);
            }
        }
        // Row `i` over the pivot `p`, and from every other row its multiple of it, in one
        // multiply–add per entry: `v − g_r v_i` with `g_r = m_ri / p` (r ≠ i) and
        // `g_i = (p − 1) / p`. Column `i` itself is not read again.
        let p = m[i][i];
        let g = load(&std::array::from_fn(|q| {
            (if q == i { p - 1.0 } else { m[i][q] }) / p
        }));
        for col in m[i + 1..].iter_mut().chain(x.iter_mut()) {
            let (v, v_i) = (load(col), _mm256_set1_pd(col[i]));
            store(
                col,
                [
                    _mm256_fnmadd_pd(g[0], v_i, v[0]),
                    _mm256_fnmadd_pd(g[1], v_i, v[1]),
                ],
            );
        }
        true
    }
}

#[cfg(target_arch = "x86_64")]
mod avx512 {
    use std::arch::x86_64::{
        __m512d, _CMP_EQ_OQ, _mm512_abs_pd, _mm512_add_pd, _mm512_cmp_pd_mask, _mm512_div_pd,
        _mm512_fmadd_pd, _mm512_fnmadd_pd, _mm512_loadu_pd, _mm512_mask_blend_pd,
        _mm512_mask_mov_epi64, _mm512_mul_pd, _mm512_permutexvar_pd, _mm512_reduce_max_pd,
        _mm512_set_epi64, _mm512_set1_epi64, _mm512_set1_pd, _mm512_setzero_pd, _mm512_storeu_pd,
        _mm512_sub_pd,
    };

    use nalgebra::{ArrayStorage, SMatrix};

    use super::R;
    use crate::qp::MatXX;

    /// The columns of a column-major block, one register each.
    #[target_feature(enable = "avx512f")]
    fn load<const C: usize>(m: &[[f64; R]; C]) -> [__m512d; C] {
        let mut v = [_mm512_setzero_pd(); C];
        for (v, col) in v.iter_mut().zip(m) {
            // SAFETY: eight `f64` in a row; unaligned loads are allowed.
            *v = unsafe { _mm512_loadu_pd(col.as_ptr()) };
        }
        v
    }

    #[target_feature(enable = "avx512f")]
    fn store<const C: usize>(v: &[__m512d; C]) -> SMatrix<f64, R, C> {
        let mut m = [[0.0; R]; C];
        for (col, v) in m.iter_mut().zip(v) {
            // SAFETY: as in `load`.
            unsafe { _mm512_storeu_pd(col.as_mut_ptr(), *v) };
        }
        SMatrix::from_data(ArrayStorage(m))
    }

    /// [`super::mul`]: output column `c` is `Σ_k A_k b_kc`, two chains of fused
    /// multiply–adds (even and odd `k`) added at the end.
    #[target_feature(enable = "avx512f")]
    pub(super) fn mul<const C: usize>(a: &MatXX, b: &SMatrix<f64, R, C>) -> SMatrix<f64, R, C> {
        let ac = load(&a.data.0);
        let mut out = [_mm512_setzero_pd(); C];
        for (o, bc) in out.iter_mut().zip(&b.data.0) {
            let mut even = _mm512_mul_pd(ac[0], _mm512_set1_pd(bc[0]));
            let mut odd = _mm512_mul_pd(ac[1], _mm512_set1_pd(bc[1]));
            for k in (2..R).step_by(2) {
                even = _mm512_fmadd_pd(ac[k], _mm512_set1_pd(bc[k]), even);
                odd = _mm512_fmadd_pd(ac[k + 1], _mm512_set1_pd(bc[k + 1]), odd);
            }
            *o = _mm512_add_pd(even, odd);
        }
        store(&out)
    }

    /// [`super::inverse`] by Gauss–Jordan elimination on `[A | I]`, row `r` in lane `r` of
    /// every column's register. The eight steps are instances of [`gauss_jordan_step`], so
    /// every index is a constant and the sixteen columns stay in registers.
    #[target_feature(enable = "avx512f")]
    pub(super) fn inverse(a: &MatXX) -> Option<MatXX> {
        let mut m = load(&a.data.0);
        let mut x = load(&MatXX::identity().data.0);
        let done = gauss_jordan!(&mut m, &mut x);
        done.then(|| store(&x))
    }

    /// Step `I`: pivot on column `I` of `m`, the first row `r ≥ I` of largest magnitude, and
    /// eliminate it from every other row of `[m | x]`. `false` if the pivot is zero (or NaN).
    #[target_feature(enable = "avx512f")]
    #[inline]
    fn gauss_jordan_step<const I: usize>(m: &mut [__m512d; R], x: &mut [__m512d; R]) -> bool {
        let below = !((1u16 << I) - 1) as u8;
        let mag = _mm512_mask_blend_pd(below, _mm512_set1_pd(-1.0), _mm512_abs_pd(m[I]));
        let best = _mm512_reduce_max_pd(mag);
        let at = _mm512_cmp_pd_mask::<_CMP_EQ_OQ>(mag, _mm512_set1_pd(best)) & below;
        // a NaN `best` matches no lane
        if best <= 0.0 || at == 0 {
            return false;
        }
        let r = at.trailing_zeros() as usize;
        if r != I {
            // swap rows `I` and `r` in every column not yet reduced
            let lanes = _mm512_set_epi64(7, 6, 5, 4, 3, 2, 1, 0);
            let swap = _mm512_mask_mov_epi64(
                _mm512_mask_mov_epi64(lanes, 1 << I, _mm512_set1_epi64(r as i64)),
                1 << r,
                _mm512_set1_epi64(I as i64),
            );
            for c in I..R {
                m[c] = _mm512_permutexvar_pd(swap, m[c]);
            }
            for v in x.iter_mut() {
                *v = _mm512_permutexvar_pd(swap, *v);
            }
        }
        // Row `I` over the pivot `p`, and from every other row `r` its multiple `m_rI` of
        // it: with `g_r = m_rI / p` (r ≠ I) and `g_I = (p − 1) / p`, `v − g v_I` does both
        // in one multiply–add per column. Column `I` itself becomes `e_I` and is not read
        // again.
        let pick = _mm512_set1_epi64(I as i64);
        let p = _mm512_permutexvar_pd(pick, m[I]);
        let f = _mm512_mask_blend_pd(1 << I, m[I], _mm512_sub_pd(p, _mm512_set1_pd(1.0)));
        let g = _mm512_div_pd(f, p);
        for c in I + 1..R {
            m[c] = _mm512_fnmadd_pd(g, _mm512_permutexvar_pd(pick, m[c]), m[c]);
        }
        for v in x.iter_mut() {
            *v = _mm512_fnmadd_pd(g, _mm512_permutexvar_pd(pick, *v), *v);
        }
        true
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{RngExt, SeedableRng, rngs::StdRng};

    fn isas() -> Vec<Isa> {
        [Isa::Portable, Isa::Avx2Fma, Isa::Avx512]
            .into_iter()
            .filter(|i| i.available())
            .collect()
    }

    /// Blocks like the chord matrices `I − Δs/2 (A − B D K)` (near the identity), dense
    /// ones, ones that need row swaps at every step, and badly scaled ones.
    fn blocks(rng: &mut StdRng) -> Vec<MatXX> {
        let mut out = Vec::new();
        for _ in 0..300 {
            let dense = MatXX::from_fn(|_, _| rng.random_range(-1.0..1.0));
            out.push(MatXX::identity() + dense * 0.2);
            out.push(dense);
            out.push(MatXX::from_fn(|r, c| {
                if r <= c {
                    1e-6 * dense[(r, c)]
                } else {
                    dense[(r, c)]
                }
            }));
            let scale = MatXX::from_fn(|r, _| 10f64.powi(r as i32 - 4));
            out.push((MatXX::identity() + dense * 0.3).component_mul(&scale));
        }
        out
    }

    #[test]
    fn products_agree_with_nalgebra() {
        let mut rng = StdRng::seed_from_u64(3);
        for a in blocks(&mut rng) {
            let b8 = MatXX::from_fn(|_, _| rng.random_range(-2.0..2.0));
            let b3 = SMatrix::<f64, 8, 3>::from_fn(|_, _| rng.random_range(-2.0..2.0));
            let b1 = SMatrix::<f64, 8, 1>::from_fn(|_, _| rng.random_range(-2.0..2.0));
            for isa in isas() {
                // each entry within a few ulps of the largest term of its sum
                let tol = |r: usize, b: &[f64]| {
                    8.0 * f64::EPSILON * (0..8).map(|k| (a[(r, k)] * b[k]).abs()).sum::<f64>()
                };
                let (p8, p3, p1) = (mul(isa, &a, &b8), mul(isa, &a, &b3), mul(isa, &a, &b1));
                let (e8, e3, e1) = (a * b8, a * b3, a * b1);
                for c in 0..8 {
                    let bc: Vec<f64> = b8.column(c).iter().copied().collect();
                    for r in 0..8 {
                        assert!((p8[(r, c)] - e8[(r, c)]).abs() <= tol(r, &bc), "{isa:?}");
                        if c < 3 {
                            let bc: Vec<f64> = b3.column(c).iter().copied().collect();
                            assert!((p3[(r, c)] - e3[(r, c)]).abs() <= tol(r, &bc));
                        }
                        if c < 1 {
                            let bc: Vec<f64> = b1.iter().copied().collect();
                            assert!((p1[(r, c)] - e1[(r, c)]).abs() <= tol(r, &bc));
                        }
                    }
                }
                if isa == Isa::Portable {
                    assert_eq!(p8, e8, "the portable product is nalgebra's, bit for bit");
                }
            }
        }
    }

    /// `A A⁻¹ = I` to the accuracy the condition number allows, and within that of
    /// nalgebra's inverse.
    #[test]
    fn inverses_agree_with_nalgebra() {
        let mut rng = StdRng::seed_from_u64(4);
        for a in blocks(&mut rng) {
            let expected = a.try_inverse().expect("the test blocks are invertible");
            let cond = a.norm() * expected.norm();
            for isa in isas() {
                let inv = inverse(isa, &a).expect("invertible");
                let residual = (a * inv - MatXX::identity()).amax();
                assert!(
                    residual <= 1e-13 * cond,
                    "{isa:?}: ‖A A⁻¹ − I‖ = {residual:e}"
                );
                let err = (inv - expected).amax() / expected.amax();
                assert!(err <= 1e-14 * cond, "{isa:?}: relative difference {err:e}");
            }
        }
    }

    /// The fused kernels' algorithm spelled out on scalars, one `mul_add` per fused
    /// multiply–add: the product's two chains (even and odd `k`), and Gauss–Jordan with the
    /// first largest pivot and `v − g_r v_I` for every row.
    fn reference_mul<const C: usize>(a: &MatXX, b: &SMatrix<f64, R, C>) -> SMatrix<f64, R, C> {
        SMatrix::from_fn(|r, c| {
            let (mut even, mut odd) = (a[(r, 0)] * b[(0, c)], a[(r, 1)] * b[(1, c)]);
            for k in (2..R).step_by(2) {
                even = a[(r, k)].mul_add(b[(k, c)], even);
                odd = a[(r, k + 1)].mul_add(b[(k + 1, c)], odd);
            }
            even + odd
        })
    }

    fn reference_inverse(a: &MatXX) -> Option<MatXX> {
        let (mut m, mut x) = (*a, MatXX::identity());
        for i in 0..R {
            let mut at = None;
            for r in i..R {
                if m[(r, i)].abs() > at.map_or(0.0, |q: usize| m[(q, i)].abs()) {
                    at = Some(r);
                }
            }
            let r = at?;
            m.swap_rows(i, r);
            x.swap_rows(i, r);
            let p = m[(i, i)];
            let g: [f64; R] =
                std::array::from_fn(|q| (if q == i { p - 1.0 } else { m[(q, i)] }) / p);
            for c in 0..2 * R {
                let col = if c < R { &mut m } else { &mut x };
                let c = c % R;
                let v_i = col[(i, c)];
                for (q, g) in g.iter().enumerate() {
                    col[(q, c)] = (-g).mul_add(v_i, col[(q, c)]);
                }
            }
        }
        Some(x)
    }

    /// On AVX2 + FMA and on AVX-512 the kernels are the spelled-out algorithm bit for bit,
    /// so the two instruction sets plan the same bits (module docs).
    #[test]
    fn fused_kernels_are_the_reference_algorithm_bit_for_bit() {
        let fused: Vec<Isa> = isas().into_iter().filter(|&i| i != Isa::Portable).collect();
        assert!(
            cfg!(not(target_arch = "x86_64")) || !fused.is_empty(),
            "an x86-64 CI machine has AVX2 and FMA"
        );
        let mut rng = StdRng::seed_from_u64(6);
        for a in blocks(&mut rng) {
            let b8 = MatXX::from_fn(|_, _| rng.random_range(-2.0..2.0));
            let b3 = SMatrix::<f64, 8, 3>::from_fn(|_, _| rng.random_range(-2.0..2.0));
            let b1 = SMatrix::<f64, 8, 1>::from_fn(|_, _| rng.random_range(-2.0..2.0));
            let inv = reference_inverse(&a).expect("the test blocks are invertible");
            for &isa in &fused {
                assert_eq!(mul(isa, &a, &b8), reference_mul(&a, &b8), "{isa:?}");
                assert_eq!(mul(isa, &a, &b3), reference_mul(&a, &b3), "{isa:?}");
                assert_eq!(mul(isa, &a, &b1), reference_mul(&a, &b1), "{isa:?}");
                assert_eq!(inverse(isa, &a), Some(inv), "{isa:?}");
            }
        }
    }

    #[test]
    fn singular_and_nan_blocks_have_no_inverse() {
        let mut rng = StdRng::seed_from_u64(5);
        for isa in isas() {
            for c in 0..8 {
                let mut a = MatXX::from_fn(|_, _| rng.random_range(-1.0..1.0));
                a.set_column(c, &nalgebra::SVector::zeros());
                assert_eq!(inverse(isa, &a), None, "{isa:?}, zero column {c}");
                let mut b = MatXX::identity();
                b[(c, c)] = f64::NAN;
                assert!(
                    inverse(isa, &b).is_none_or(|m| m.iter().any(|v| !v.is_finite())),
                    "{isa:?}: a NaN block must not give a finite inverse"
                );
            }
        }
    }
}

/// Timing against `dense` on blocks near the identity, in ns per call (not a test of speed:
/// `cargo test --release -p controller --lib block8_timing -- --ignored --nocapture`).
#[cfg(test)]
mod timing {
    use super::*;
    use std::hint::black_box;
    use std::time::Instant;

    #[test]
    #[ignore]
    fn block8_timing() {
        let isa = Isa::detect();
        let mats: Vec<MatXX> = (0..512)
            .map(|i| {
                MatXX::identity()
                    + MatXX::from_fn(|r, c| {
                        0.1 * (((i * 31 + r * 7 + c * 3) % 17) as f64 - 8.0) / 8.0
                    })
            })
            .collect();
        let v = nalgebra::SVector::<f64, 8>::from_fn(|r, _| r as f64 - 3.5);
        for _ in 0..3 {
            let time = |f: &dyn Fn(&MatXX) -> f64| {
                let t = Instant::now();
                let mut acc = 0.0;
                for _ in 0..200 {
                    for m in &mats {
                        acc += f(black_box(m));
                    }
                }
                black_box(acc);
                t.elapsed().as_secs_f64() * 1e9 / (200.0 * mats.len() as f64)
            };
            let inv_d = time(&|m| dense::inverse(m).unwrap()[(3, 4)]);
            let inv_b = time(&|m| inverse(isa, m).unwrap()[(3, 4)]);
            let lu = time(&|m| dense::Lu::new(m).solve(&v).unwrap()[3]);
            let inv_mv = time(&|m| mul(isa, &inverse(isa, m).unwrap(), &v)[3]);
            let mul_d = time(&|m| dense::mul(m, m)[(3, 4)]);
            let mul_b = time(&|m| mul(isa, m, m)[(3, 4)]);
            println!(
                "{isa:?}: inverse dense {inv_d:.1} / block8 {inv_b:.1}; LU + solve {lu:.1}, \
                 inverse + product {inv_mv:.1}; 8 × 8 product dense {mul_d:.1} / block8 {mul_b:.1} ns"
            );
        }
    }
}
