//! Dense kernels on column-major `f64` buffers: register-tiled `C += A·Bᵀ` products, the
//! staircase Gram update, an in-place Cholesky factorization and the triangular solves.
//!
//! Nothing here allocates (nalgebra's dynamic GEMM goes through `matrixmultiply`, which
//! allocates its packing buffers on every call). Element `(i, j)` of a buffer with leading
//! dimension `ld` is `buf[i + j·ld]`.
//!
//! # Tiles and padding
//! The products work on `MR × NR` output tiles, so row counts are rounded up to `MR` and
//! column counts to `NR`: callers pad their buffers (leading dimensions are multiples of `MR`)
//! and keep the padding zero, which makes the extra rows and columns compute zeros.
//!
//! # Instruction sets
//! The tile loops are written once, generic over how a multiply–add is done, and compiled
//! twice: portable (`a·b + c`, SSE2 on x86-64) and, on x86-64 CPUs that have them, with AVX2
//! and FMA enabled (`mul_add`, four lanes). [`Isa::detect`] picks one at setup.

/// Rows of an output tile (two AVX2 registers).
pub const MR: usize = 8;
/// Columns of an output tile.
pub const NR: usize = 4;

/// Instruction set of the kernels, chosen once by [`Isa::detect`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Isa {
    /// Baseline code of the target.
    Portable,
    /// x86-64 AVX2 + FMA (only ever detected on x86-64).
    Avx2Fma,
}

impl Isa {
    /// The best instruction set this CPU supports.
    pub fn detect() -> Self {
        #[cfg(target_arch = "x86_64")]
        if std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma") {
            return Isa::Avx2Fma;
        }
        Isa::Portable
    }
}

/// Round `n` up to a multiple of `m`.
pub const fn round_up(n: usize, m: usize) -> usize {
    n.div_ceil(m) * m
}

/// How a multiply–add is computed.
trait Madd {
    fn madd(a: f64, b: f64, c: f64) -> f64;
}

/// `a·b + c` with two roundings: fast everywhere.
struct Unfused;

impl Madd for Unfused {
    #[inline(always)]
    fn madd(a: f64, b: f64, c: f64) -> f64 {
        a * b + c
    }
}

/// Fused `a·b + c`: one instruction where FMA is enabled, a slow library call elsewhere.
#[cfg(target_arch = "x86_64")]
struct Fused;

#[cfg(target_arch = "x86_64")]
impl Madd for Fused {
    #[inline(always)]
    fn madd(a: f64, b: f64, c: f64) -> f64 {
        a.mul_add(b, c)
    }
}

type Tile = [[f64; MR]; NR];

/// `Σ_{r ∈ r0..r1} (w_r·A[ai.., r]) ⊗ B[bi.., r]` as an `MR × NR` tile (`w_r = 1` unless
/// `WEIGHTED`). `A`, `B` column-major with leading dimensions `lda`, `ldb`.
#[inline(always)]
fn tile<F: Madd, const WEIGHTED: bool>(
    a: &[f64],
    lda: usize,
    ai: usize,
    b: &[f64],
    ldb: usize,
    bi: usize,
    w: &[f64],
    r0: usize,
    r1: usize,
) -> Tile {
    let mut acc = [[0.0; MR]; NR];
    if r1 <= r0 {
        return acc;
    }
    let cols_a = a[r0 * lda + ai..].chunks(lda).take(r1 - r0);
    let cols_b = b[r0 * ldb + bi..].chunks(ldb);
    for (r, (ca, cb)) in cols_a.zip(cols_b).enumerate() {
        let ar: &[f64; MR] = ca[..MR].try_into().expect("MR rows");
        let br: &[f64; NR] = cb[..NR].try_into().expect("NR rows");
        let mut av = *ar;
        if WEIGHTED {
            let wr = w[r0 + r];
            for x in &mut av {
                *x *= wr;
            }
        }
        for j in 0..NR {
            let bj = br[j];
            for i in 0..MR {
                acc[j][i] = F::madd(av[i], bj, acc[j][i]);
            }
        }
    }
    acc
}

/// `C[ci.., cj..] (+)= alpha · tile`.
#[inline(always)]
fn store(c: &mut [f64], ldc: usize, ci: usize, cj: usize, t: &Tile, alpha: f64, accumulate: bool) {
    for (j, tj) in t.iter().enumerate() {
        let col = &mut c[(cj + j) * ldc + ci..][..MR];
        for (ce, &v) in col.iter_mut().zip(tj) {
            *ce = if accumulate {
                *ce + alpha * v
            } else {
                alpha * v
            };
        }
    }
}

#[inline(always)]
fn gemm_nt_impl<F: Madd>(
    c: &mut [f64],
    ldc: usize,
    rows: usize,
    cols: usize,
    a: &[f64],
    lda: usize,
    b: &[f64],
    ldb: usize,
    depth: usize,
    alpha: f64,
    accumulate: bool,
) {
    for cj in (0..cols).step_by(NR) {
        for ci in (0..rows).step_by(MR) {
            let t = tile::<F, false>(a, lda, ci, b, ldb, cj, &[], 0, depth);
            store(c, ldc, ci, cj, &t, alpha, accumulate);
        }
    }
}

/// Column layout of a staircase matrix: columns in groups of `per_step`, group `k` (0-based)
/// nonzero only in rows `0..rows_per_step·(k + 1)`, then `tail` full columns.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Staircase {
    /// Columns per step (time node).
    pub per_step: usize,
    /// Rows each step adds (`NU`).
    pub rows_per_step: usize,
    /// Number of steps.
    pub steps: usize,
    /// Full columns after the steps.
    pub tail: usize,
}

impl Staircase {
    /// Total columns.
    pub fn cols(&self) -> usize {
        self.per_step * self.steps + self.tail
    }

    /// First column that may be nonzero in a row `≥ row`.
    pub fn first_col(&self, row: usize) -> usize {
        (row / self.rows_per_step).min(self.steps) * self.per_step
    }

    /// Number of leading rows that can be nonzero in column `col`.
    pub fn len(&self, col: usize, full: usize) -> usize {
        if col < self.per_step * self.steps {
            self.rows_per_step * (col / self.per_step + 1)
        } else {
            full
        }
    }
}

#[inline(always)]
fn gram_lower_impl<F: Madd>(
    c: &mut [f64],
    ldc: usize,
    rows: usize,
    a: &[f64],
    lda: usize,
    w: &[f64],
    shape: Staircase,
) {
    let end = shape.cols();
    for ci in (0..rows).step_by(MR) {
        let r0 = shape.first_col(ci);
        for cj in (0..ci + MR).step_by(NR) {
            let t = tile::<F, true>(a, lda, ci, a, lda, cj, w, r0, end);
            store(c, ldc, ci, cj, &t, 1.0, true);
        }
    }
}

/// `C[0..rows, 0..cols] (+)= alpha · A[0..rows, 0..depth] · B[0..cols, 0..depth]ᵀ`; overwrites
/// unless `accumulate`. `rows` is rounded up to [`MR`] and `cols` to [`NR`]: the buffers must
/// hold those rows and columns.
pub fn gemm_nt(
    isa: Isa,
    c: &mut [f64],
    ldc: usize,
    rows: usize,
    cols: usize,
    a: &[f64],
    lda: usize,
    b: &[f64],
    ldb: usize,
    depth: usize,
    alpha: f64,
    accumulate: bool,
) {
    let (rows, cols) = (round_up(rows, MR), round_up(cols, NR));
    match isa {
        #[cfg(target_arch = "x86_64")]
        Isa::Avx2Fma => {
            // SAFETY: `Isa::Avx2Fma` is only constructed after detecting AVX2 and FMA.
            unsafe { avx2::gemm_nt(c, ldc, rows, cols, a, lda, b, ldb, depth, alpha, accumulate) }
        }
        _ => gemm_nt_impl::<Unfused>(c, ldc, rows, cols, a, lda, b, ldb, depth, alpha, accumulate),
    }
}

/// Lower triangle (by tiles: some entries above the diagonal are written too) of
/// `C[0..rows, 0..rows] += Σ_r w_r a_r a_rᵀ`, `a_r` the columns of the staircase `A` (shape
/// `shape`), skipping the zero part of the staircase. `rows` is rounded up to [`MR`].
pub fn gram_lower(
    isa: Isa,
    c: &mut [f64],
    ldc: usize,
    rows: usize,
    a: &[f64],
    lda: usize,
    w: &[f64],
    shape: Staircase,
) {
    debug_assert!(w.len() >= shape.cols());
    let rows = round_up(rows, MR);
    match isa {
        #[cfg(target_arch = "x86_64")]
        Isa::Avx2Fma => {
            // SAFETY: `Isa::Avx2Fma` is only constructed after detecting AVX2 and FMA.
            unsafe { avx2::gram_lower(c, ldc, rows, a, lda, w, shape) }
        }
        _ => gram_lower_impl::<Unfused>(c, ldc, rows, a, lda, w, shape),
    }
}

#[cfg(target_arch = "x86_64")]
mod avx2 {
    use super::{
        Fused, Staircase, axpy_impl, axpys_impl, dot_impl, dots_impl, gemm_nt_impl, gram_lower_impl,
    };

    #[target_feature(enable = "avx2,fma")]
    pub(super) fn dot(a: &[f64], b: &[f64]) -> f64 {
        dot_impl::<Fused>(a, b)
    }

    #[target_feature(enable = "avx2,fma")]
    pub(super) fn axpy(k: f64, x: &[f64], y: &mut [f64]) {
        axpy_impl::<Fused>(k, x, y);
    }

    #[target_feature(enable = "avx2,fma")]
    pub(super) fn staircase_dots(
        a: &[f64],
        lda: usize,
        shape: Staircase,
        full: usize,
        x: &[f64],
        out: &mut [f64],
    ) {
        dots_impl::<Fused>(a, lda, shape, full, x, out);
    }

    #[target_feature(enable = "avx2,fma")]
    pub(super) fn staircase_axpy(
        a: &[f64],
        lda: usize,
        shape: Staircase,
        full: usize,
        coef: &[f64],
        coef2: &[f64],
        y: &mut [f64],
        y2: &mut [f64],
    ) {
        axpys_impl::<Fused>(a, lda, shape, full, coef, coef2, y, y2);
    }

    #[target_feature(enable = "avx2,fma")]
    pub(super) fn gemm_nt(
        c: &mut [f64],
        ldc: usize,
        rows: usize,
        cols: usize,
        a: &[f64],
        lda: usize,
        b: &[f64],
        ldb: usize,
        depth: usize,
        alpha: f64,
        accumulate: bool,
    ) {
        gemm_nt_impl::<Fused>(c, ldc, rows, cols, a, lda, b, ldb, depth, alpha, accumulate);
    }

    #[target_feature(enable = "avx2,fma")]
    pub(super) fn gram_lower(
        c: &mut [f64],
        ldc: usize,
        rows: usize,
        a: &[f64],
        lda: usize,
        w: &[f64],
        shape: Staircase,
    ) {
        gram_lower_impl::<Fused>(c, ldc, rows, a, lda, w, shape);
    }
}

/// Cholesky factorization `K = L Lᵀ` in place on the lower triangle of `K[0..n, 0..n]`
/// (leading dimension `ld`, a multiple of [`MR`], `≥ round_up(n, MR)`); the strict upper
/// triangle is scratch. Left-looking by panels of [`NR`] columns: each panel is first updated
/// by all previous columns with [`gemm_nt`], then factored.
///
/// Returns the index of the first pivot that is not positive and finite.
pub fn cholesky_in_place(isa: Isa, k: &mut [f64], ld: usize, n: usize) -> Result<(), usize> {
    debug_assert!(ld % MR == 0 && ld >= round_up(n, MR) && k.len() >= ld * ld);
    for j0 in (0..n).step_by(NR) {
        if j0 > 0 {
            // K[·, j0..j0+NR] −= L[·, 0..j0] · L[j0..j0+NR, 0..j0]ᵀ, rows from the tile that
            // holds row j0 (the rows above it land in the scratch upper triangle).
            let (left, right) = k.split_at_mut(j0 * ld);
            let top = j0 / MR * MR;
            let rows = round_up(n, MR) - top;
            gemm_nt(
                isa,
                &mut right[top..],
                ld,
                rows,
                NR,
                &left[top..],
                ld,
                &left[j0..],
                ld,
                j0,
                -1.0,
                true,
            );
        }
        for j in j0..(j0 + NR).min(n) {
            for p in j0..j {
                let ljp = k[p * ld + j];
                let (head, tail) = k.split_at_mut(j * ld);
                let src = &head[p * ld + j..p * ld + n];
                for (t, s) in tail[j..n].iter_mut().zip(src) {
                    *t -= s * ljp;
                }
            }
            let d = k[j * ld + j];
            if !(d > 0.0 && d.is_finite()) {
                return Err(j);
            }
            let l = d.sqrt();
            let inv = 1.0 / l;
            k[j * ld + j] = l;
            for v in &mut k[j * ld + j + 1..j * ld + n] {
                *v *= inv;
            }
        }
    }
    Ok(())
}

/// Solve `L Lᵀ x = b` in place (`x` holds `b` on entry), `L` from [`cholesky_in_place`].
pub fn cholesky_solve(l: &[f64], ld: usize, n: usize, x: &mut [f64]) {
    // L y = b, by columns
    for j in 0..n {
        let yj = x[j] / l[j * ld + j];
        x[j] = yj;
        let col = &l[j * ld + j + 1..j * ld + n];
        for (xi, li) in x[j + 1..n].iter_mut().zip(col) {
            *xi -= li * yj;
        }
    }
    // Lᵀ x = y, by dot products with the columns
    for j in (0..n).rev() {
        let col = &l[j * ld + j + 1..j * ld + n];
        let s: f64 = col.iter().zip(&x[j + 1..n]).map(|(a, b)| a * b).sum();
        x[j] = (x[j] - s) / l[j * ld + j];
    }
}

/// `y = H x` for symmetric `H[0..n, 0..n]` stored in its lower triangle.
pub fn symv_lower(h: &[f64], ld: usize, n: usize, x: &[f64], y: &mut [f64]) {
    y[..n].fill(0.0);
    for j in 0..n {
        let col = &h[j * ld + j + 1..j * ld + n];
        let xj = x[j];
        let mut s = h[j * ld + j] * xj;
        for ((yi, hi), xi) in y[j + 1..n].iter_mut().zip(col).zip(&x[j + 1..n]) {
            *yi += hi * xj;
            s += hi * xi;
        }
        y[j] += s;
    }
}

#[inline(always)]
fn dot_impl<F: Madd>(a: &[f64], b: &[f64]) -> f64 {
    let mut s = [0.0; 8];
    let (ca, cb) = (a.chunks_exact(8), b.chunks_exact(8));
    let (ra, rb) = (ca.remainder(), cb.remainder());
    for (x, y) in ca.zip(cb) {
        for i in 0..8 {
            s[i] = F::madd(x[i], y[i], s[i]);
        }
    }
    let mut t = ((s[0] + s[4]) + (s[1] + s[5])) + ((s[2] + s[6]) + (s[3] + s[7]));
    for (x, y) in ra.iter().zip(rb) {
        t += x * y;
    }
    t
}

#[inline(always)]
fn axpy_impl<F: Madd>(k: f64, x: &[f64], y: &mut [f64]) {
    for (yi, xi) in y.iter_mut().zip(x) {
        *yi = F::madd(k, *xi, *yi);
    }
}

#[inline(always)]
fn dots_impl<F: Madd>(
    a: &[f64],
    lda: usize,
    shape: Staircase,
    full: usize,
    x: &[f64],
    out: &mut [f64],
) {
    for (c, o) in out[..shape.cols()].iter_mut().enumerate() {
        let len = shape.len(c, full);
        *o = dot_impl::<F>(&a[c * lda..c * lda + len], &x[..len]);
    }
}

#[inline(always)]
fn axpys_impl<F: Madd>(
    a: &[f64],
    lda: usize,
    shape: Staircase,
    full: usize,
    coef: &[f64],
    coef2: &[f64],
    y: &mut [f64],
    y2: &mut [f64],
) {
    let two = !coef2.is_empty();
    for c in 0..shape.cols() {
        let len = shape.len(c, full);
        let col = &a[c * lda..c * lda + len];
        if coef[c] != 0.0 {
            axpy_impl::<F>(coef[c], col, &mut y[..len]);
        }
        if two && coef2[c] != 0.0 {
            axpy_impl::<F>(coef2[c], col, &mut y2[..len]);
        }
    }
}

/// `out_c = A[0..len_c, c] · x[0..len_c]` for every column `c` of the staircase `A`.
pub fn staircase_dots(
    isa: Isa,
    a: &[f64],
    lda: usize,
    shape: Staircase,
    full: usize,
    x: &[f64],
    out: &mut [f64],
) {
    match isa {
        #[cfg(target_arch = "x86_64")]
        Isa::Avx2Fma => {
            // SAFETY: `Isa::Avx2Fma` is only constructed after detecting AVX2 and FMA.
            unsafe { avx2::staircase_dots(a, lda, shape, full, x, out) }
        }
        _ => dots_impl::<Unfused>(a, lda, shape, full, x, out),
    }
}

/// `y[0..len_c] += A[0..len_c, c] · coef_c` over every column `c` of the staircase `A`, and
/// the same with `coef2` into `y2` in the same pass unless `coef2` is empty.
pub fn staircase_axpy(
    isa: Isa,
    a: &[f64],
    lda: usize,
    shape: Staircase,
    full: usize,
    coef: &[f64],
    coef2: &[f64],
    y: &mut [f64],
    y2: &mut [f64],
) {
    match isa {
        #[cfg(target_arch = "x86_64")]
        Isa::Avx2Fma => {
            // SAFETY: `Isa::Avx2Fma` is only constructed after detecting AVX2 and FMA.
            unsafe { avx2::staircase_axpy(a, lda, shape, full, coef, coef2, y, y2) }
        }
        _ => axpys_impl::<Unfused>(a, lda, shape, full, coef, coef2, y, y2),
    }
}

/// `Σ a_i b_i` (eight partial sums, so independent of how `a` is aligned).
pub fn dot(isa: Isa, a: &[f64], b: &[f64]) -> f64 {
    match isa {
        #[cfg(target_arch = "x86_64")]
        Isa::Avx2Fma => {
            // SAFETY: `Isa::Avx2Fma` is only constructed after detecting AVX2 and FMA.
            unsafe { avx2::dot(a, b) }
        }
        _ => dot_impl::<Unfused>(a, b),
    }
}

/// `y += k · x`.
pub fn axpy(isa: Isa, k: f64, x: &[f64], y: &mut [f64]) {
    match isa {
        #[cfg(target_arch = "x86_64")]
        Isa::Avx2Fma => {
            // SAFETY: `Isa::Avx2Fma` is only constructed after detecting AVX2 and FMA.
            unsafe { avx2::axpy(k, x, y) }
        }
        _ => axpy_impl::<Unfused>(k, x, y),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn lcg(seed: &mut u64) -> f64 {
        *seed = seed
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((*seed >> 11) as f64 / (1u64 << 53) as f64) - 0.5
    }

    fn isas() -> Vec<Isa> {
        let mut v = vec![Isa::Portable];
        if Isa::detect() != Isa::Portable {
            v.push(Isa::detect());
        }
        v
    }

    #[test]
    fn gemm_nt_matches_naive() {
        let mut s = 1;
        for isa in isas() {
            for (rows, cols, depth) in [(8, 4, 3), (13, 8, 8), (24, 5, 17), (1, 1, 1)] {
                let (ldc, lda, ldb) = (round_up(rows, MR) + 8, round_up(rows, MR), 9);
                let a: Vec<f64> = (0..lda * depth).map(|_| lcg(&mut s)).collect();
                let b: Vec<f64> = (0..ldb * depth).map(|_| lcg(&mut s)).collect();
                let c0: Vec<f64> = (0..ldc * round_up(cols, NR)).map(|_| lcg(&mut s)).collect();
                for accumulate in [false, true] {
                    let mut c = c0.clone();
                    gemm_nt(
                        isa, &mut c, ldc, rows, cols, &a, lda, &b, ldb, depth, -0.5, accumulate,
                    );
                    for i in 0..rows {
                        for j in 0..cols {
                            let mut e: f64 =
                                (0..depth).map(|r| a[i + r * lda] * b[j + r * ldb]).sum();
                            e *= -0.5;
                            if accumulate {
                                e += c0[i + j * ldc];
                            }
                            assert!((c[i + j * ldc] - e).abs() < 1e-13, "{isa:?}");
                        }
                    }
                }
            }
        }
    }

    #[test]
    fn staircase_gram_matches_naive() {
        let mut s = 2;
        for isa in isas() {
            let shape = Staircase {
                per_step: 5,
                rows_per_step: 3,
                steps: 7,
                tail: 3,
            };
            let full = 22;
            let ld = round_up(full, MR);
            let mut a = vec![0.0; ld * shape.cols()];
            for c in 0..shape.cols() {
                for i in 0..shape.len(c, full) {
                    a[c * ld + i] = lcg(&mut s);
                }
            }
            let w: Vec<f64> = (0..shape.cols()).map(|_| lcg(&mut s)).collect();
            let mut c = vec![0.0; ld * ld];
            gram_lower(isa, &mut c, ld, full, &a, ld, &w, shape);
            for i in 0..full {
                for j in 0..=i {
                    let e: f64 = (0..shape.cols())
                        .map(|r| w[r] * a[i + r * ld] * a[j + r * ld])
                        .sum();
                    assert!((c[i + j * ld] - e).abs() < 1e-13);
                }
            }
            // dots and axpys
            let x: Vec<f64> = (0..ld).map(|_| lcg(&mut s)).collect();
            let mut t = vec![0.0; shape.cols()];
            staircase_dots(isa, &a, ld, shape, full, &x, &mut t);
            let mut y = vec![0.0; ld];
            staircase_axpy(isa, &a, ld, shape, full, &w, &[], &mut y, &mut []);
            for c in 0..shape.cols() {
                let e: f64 = (0..full).map(|i| a[c * ld + i] * x[i]).sum();
                assert!((t[c] - e).abs() < 1e-13);
            }
            for i in 0..full {
                let e: f64 = (0..shape.cols()).map(|c| a[c * ld + i] * w[c]).sum();
                assert!((y[i] - e).abs() < 1e-13);
            }
        }
    }

    #[test]
    fn cholesky_solves_spd_systems_and_rejects_indefinite() {
        let mut s = 3;
        for isa in isas() {
            for n in [1, 3, 4, 9, 17, 40] {
                let ld = round_up(n, MR);
                let g: Vec<f64> = (0..n * n).map(|_| lcg(&mut s)).collect();
                let mut k = vec![0.0; ld * ld];
                for i in 0..n {
                    for j in 0..n {
                        let v: f64 = (0..n).map(|r| g[i * n + r] * g[j * n + r]).sum();
                        k[i + j * ld] = v + if i == j { 0.5 } else { 0.0 };
                    }
                }
                let k0 = k.clone();
                let b: Vec<f64> = (0..n).map(|_| lcg(&mut s)).collect();
                let mut x = b.clone();
                cholesky_in_place(isa, &mut k, ld, n).unwrap();
                cholesky_solve(&k, ld, n, &mut x);
                let mut y = vec![0.0; n];
                symv_lower(&k0, ld, n, &x, &mut y);
                for i in 0..n {
                    assert!((y[i] - b[i]).abs() < 1e-10, "{isa:?} n={n}");
                }
                let mut bad = k0.clone();
                bad[(n - 1) * ld + n - 1] = -1e3;
                assert_eq!(cholesky_in_place(isa, &mut bad, ld, n), Err(n - 1));
            }
        }
    }
}
