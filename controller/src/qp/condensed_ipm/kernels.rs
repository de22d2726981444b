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
//! and FMA enabled (`mul_add`, four lanes). [`Isa::detect`] picks one at setup. With
//! AVX-512 the products' tiles are `MR_WIDE × NR_WIDE` (16 × 8) away from the diagonal,
//! written with intrinsics (the compiler spills the generic tile's sixteen accumulators);
//! they give the same bits as `MR`-row tiles. The workspace's matrices sit on cache lines
//! (`workspace::Matrix`), so that no tile's load straddles two.

use std::ops::Range;

use crate::worker::Worker;

/// Rows of an output tile (two AVX2 registers).
pub const MR: usize = 8;
/// Columns of an output tile.
pub const NR: usize = 4;
/// Columns of an AVX-512 output tile.
pub const NR_WIDE: usize = 8;
/// Rows of an AVX-512 product tile away from the diagonal: `MR_WIDE × NR_WIDE` is sixteen
/// accumulators in 512-bit registers, enough to hide the multiply–add's latency, where the
/// `MR × NR_WIDE` tile's eight are not.
pub const MR_WIDE: usize = 16;

/// Instruction set of the kernels, chosen once by [`Isa::detect`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Isa {
    /// Baseline code of the target.
    Portable,
    /// x86-64 AVX2 + FMA (only ever detected on x86-64).
    Avx2Fma,
    /// x86-64 AVX-512F: the products use `16 × 8` tiles in sixteen 512-bit registers (`8 × 8`
    /// on the Gram's diagonal blocks and in the last rows); the other kernels run as with
    /// [`Isa::Avx2Fma`].
    Avx512,
}

impl Isa {
    /// The best instruction set this CPU supports.
    pub fn detect() -> Self {
        #[cfg(target_arch = "x86_64")]
        if std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma") {
            return if std::is_x86_feature_detected!("avx512f") {
                Isa::Avx512
            } else {
                Isa::Avx2Fma
            };
        }
        Isa::Portable
    }

    /// Whether this CPU can run it.
    pub fn available(self) -> bool {
        match (self, Isa::detect()) {
            (Isa::Portable, _) => true,
            (Isa::Avx2Fma, d) => d != Isa::Portable,
            (Isa::Avx512, d) => d == Isa::Avx512,
        }
    }

    /// Columns of this ISA's product tiles (and of the Cholesky panels).
    pub fn nr(self) -> usize {
        match self {
            Isa::Avx512 => NR_WIDE,
            _ => NR,
        }
    }
}

/// Round `n` up to a multiple of `m`.
pub const fn round_up(n: usize, m: usize) -> usize {
    n.div_ceil(m) * m
}

/// How a multiply–add is computed.
trait Madd {
    fn madd(a: f64, b: f64, c: f64) -> f64;

    /// [`tile`] with [`MR_WIDE`] × [`NR_WIDE`] outputs. The compiler does not keep sixteen
    /// accumulator registers of the generic tile in registers, so [`Fused512`] writes it out.
    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    fn wide_tile<const WEIGHTED: bool>(
        a: &[f64],
        lda: usize,
        ai: usize,
        b: &[f64],
        ldb: usize,
        bi: usize,
        w: &[f64],
        r0: usize,
        r1: usize,
    ) -> Tile<MR_WIDE, NR_WIDE>
    where
        Self: Sized,
    {
        tile::<Self, WEIGHTED, MR_WIDE, NR_WIDE>(a, lda, ai, b, ldb, bi, w, r0, r1)
    }

    /// [`dot4`]; [`Fused512`] writes it out in 512-bit registers.
    #[inline(always)]
    fn dot4(a: &[f64], lda: usize, c: usize, len: usize, x: &[f64]) -> [f64; 4]
    where
        Self: Sized,
    {
        dot4::<Self>(a, lda, c, len, x)
    }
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

/// [`Fused`] in code compiled with AVX-512F, with the wide tile in 512-bit registers.
#[cfg(target_arch = "x86_64")]
struct Fused512;

#[cfg(target_arch = "x86_64")]
impl Madd for Fused512 {
    #[inline(always)]
    fn madd(a: f64, b: f64, c: f64) -> f64 {
        a.mul_add(b, c)
    }

    #[inline(always)]
    fn wide_tile<const WEIGHTED: bool>(
        a: &[f64],
        lda: usize,
        ai: usize,
        b: &[f64],
        ldb: usize,
        bi: usize,
        w: &[f64],
        r0: usize,
        r1: usize,
    ) -> Tile<MR_WIDE, NR_WIDE> {
        // SAFETY: `Fused512` is only used by the `avx512` kernels, which run only after
        // AVX-512F was detected.
        unsafe { avx512::wide_tile::<WEIGHTED>(a, lda, ai, b, ldb, bi, w, r0, r1) }
    }

    #[inline(always)]
    fn dot4(a: &[f64], lda: usize, c: usize, len: usize, x: &[f64]) -> [f64; 4] {
        // SAFETY: as for `wide_tile`.
        unsafe { avx512::dot4(a, lda, c, len, x) }
    }
}

type Tile<const R: usize, const N: usize> = [[f64; R]; N];

/// `Σ_{r ∈ r0..r1} (w_r·A[ai.., r]) ⊗ B[bi.., r]` as an `R × N` tile (`w_r = 1` unless
/// `WEIGHTED`). `A`, `B` column-major with leading dimensions `lda`, `ldb`.
#[inline(always)]
fn tile<F: Madd, const WEIGHTED: bool, const R: usize, const N: usize>(
    a: &[f64],
    lda: usize,
    ai: usize,
    b: &[f64],
    ldb: usize,
    bi: usize,
    w: &[f64],
    r0: usize,
    r1: usize,
) -> Tile<R, N> {
    let mut acc = [[0.0; R]; N];
    if r1 <= r0 {
        return acc;
    }
    // Bounds once per tile, not per product: the inner loop is the hot spot of the solver.
    assert!(
        (r1 - 1) * lda + ai + R <= a.len()
            && (r1 - 1) * ldb + bi + N <= b.len()
            && (!WEIGHTED || r1 <= w.len()),
        "tile outside its buffers"
    );
    let (pa, pb) = (a.as_ptr(), b.as_ptr());
    for r in r0..r1 {
        // SAFETY: `r < r1`, so both reads lie inside the buffers (asserted above), and `f64`
        // arrays have the alignment of `f64`.
        let (ar, br) = unsafe {
            (
                &*(pa.add(r * lda + ai) as *const [f64; R]),
                &*(pb.add(r * ldb + bi) as *const [f64; N]),
            )
        };
        let mut av = *ar;
        if WEIGHTED {
            let wr = w[r];
            for x in &mut av {
                *x *= wr;
            }
        }
        for j in 0..N {
            let bj = br[j];
            for i in 0..R {
                acc[j][i] = F::madd(av[i], bj, acc[j][i]);
            }
        }
    }
    acc
}

/// `C[ci.., cj..] (+)= alpha · tile`.
#[inline(always)]
fn store<const R: usize, const N: usize>(
    c: &mut [f64],
    ldc: usize,
    ci: usize,
    cj: usize,
    t: &Tile<R, N>,
    alpha: f64,
    accumulate: bool,
) {
    for (j, tj) in t.iter().enumerate() {
        let col = &mut c[(cj + j) * ldc + ci..][..R];
        for (ce, &v) in col.iter_mut().zip(tj) {
            *ce = if accumulate {
                *ce + alpha * v
            } else {
                alpha * v
            };
        }
    }
}

/// The tile shapes the products are instantiated with: `MR`-row tiles of any width, or
/// `MR_WIDE × NR_WIDE` wide tiles ([`Madd::wide_tile`]) with `MR`-row ones at the end.
const fn wide_or_narrow<const RB: usize, const N: usize>() -> bool {
    RB == MR || (RB == MR_WIDE && N == NR_WIDE)
}

/// `rows` (a multiple of [`MR`]) in blocks of `RB` rows, the last one or ones of `MR`.
#[inline(always)]
fn row_blocks<const RB: usize>(rows: usize) -> impl Iterator<Item = (usize, usize)> {
    let wide = if RB > MR { rows / RB * RB } else { 0 };
    (0..wide)
        .step_by(RB)
        .map(|ci| (ci, RB))
        .chain((wide..rows).step_by(MR).map(|ci| (ci, MR)))
}

/// The products' tiles have `RB` rows ([`MR`], or [`MR_WIDE`] with [`MR`] rows at the end of a
/// matrix whose rows are not a multiple of it) and `N` columns. Every entry of the result is
/// the same sum, in the same order, whatever `RB`.
#[inline(always)]
fn gemm_nt_impl<F: Madd, const RB: usize, const N: usize>(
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
    const { assert!(wide_or_narrow::<RB, N>()) };
    for cj in (0..cols).step_by(N) {
        for (ci, h) in row_blocks::<RB>(rows) {
            if h == MR_WIDE {
                let t = F::wide_tile::<false>(a, lda, ci, b, ldb, cj, &[], 0, depth);
                store(c, ldc, ci, cj, &t, alpha, accumulate);
            } else {
                let t = tile::<F, false, MR, N>(a, lda, ci, b, ldb, cj, &[], 0, depth);
                store(c, ldc, ci, cj, &t, alpha, accumulate);
            }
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

/// Columns of `A` per pass of [`gram_lower`]: `KC·ld` doubles (`≈ 200 kB` at `ld = 104`) stay
/// in the L2 cache while every tile of `C` goes over them.
const KC: usize = 256;

/// [`gram_lower`]'s tiles in the output columns `cols` (a range of multiples of [`MR`]), with
/// `c` holding those columns only (column `cols.start` first). Each tile is accumulated over
/// the same passes in the same order whatever the range, so splitting the columns between
/// calls changes no bit of the result.
///
/// Below the diagonal the tiles have `RB` rows, which read up to `RB` rows of the
/// staircase's zero part (it must hold zeros, as the padding does): the terms they add are
/// exact zeros, so every entry is the sum of [`MR`]-row tiles, bit for bit. The `RB × RB`
/// diagonal blocks keep [`MR`]-row tiles, so that no entry above an `MR × MR` diagonal block
/// is written.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn gram_lower_impl<F: Madd, const RB: usize, const N: usize>(
    c: &mut [f64],
    ldc: usize,
    rows: usize,
    a: &[f64],
    lda: usize,
    w: &[f64],
    shape: Staircase,
    cols: Range<usize>,
) {
    const { assert!(wide_or_narrow::<RB, N>()) };
    let end = shape.cols();
    for k0 in (0..end).step_by(KC) {
        let k1 = (k0 + KC).min(end);
        for (ci, h) in row_blocks::<RB>(rows) {
            let wide = h == MR_WIDE;
            let r0 = shape.first_col(ci).max(k0);
            if wide && r0 < k1 {
                for cj in (cols.start..ci.min(cols.end)).step_by(N) {
                    let t = F::wide_tile::<true>(a, lda, ci, a, lda, cj, w, r0, k1);
                    store(c, ldc, ci, cj - cols.start, &t, 1.0, true);
                }
            }
            // the diagonal block of a wide row block, or all of an `MR`-row one, by `MR`-row
            // tiles
            let first = if wide { ci } else { 0 };
            for cm in (ci..ci + h).step_by(MR) {
                let r0 = shape.first_col(cm).max(k0);
                if r0 >= k1 {
                    continue;
                }
                for cj in (first.max(cols.start)..(cm + MR).min(cols.end)).step_by(N) {
                    let t = tile::<F, true, MR, N>(a, lda, cm, a, lda, cj, w, r0, k1);
                    store(c, ldc, cm, cj - cols.start, &t, 1.0, true);
                }
            }
        }
    }
}

/// The work of [`gram_lower`]'s output column blocks `[0, split)` and `[split, rows)` is about
/// equal at the returned `split` (a multiple of [`MR`]; work ∝ tiles × their depth).
fn gram_split(rows: usize, shape: Staircase) -> usize {
    let rows = round_up(rows, MR);
    let depth = |ci: usize| shape.cols() - shape.first_col(ci).min(shape.cols());
    // work of column block cj: every row block ci ≥ cj, each of depth(ci)
    let work = |cj: usize| (cj..rows).step_by(MR).map(depth).sum::<usize>();
    let total: usize = (0..rows).step_by(MR).map(work).sum();
    let mut acc = 0;
    for cj in (0..rows).step_by(MR) {
        acc += work(cj);
        if 2 * acc >= total {
            return cj + MR;
        }
    }
    rows
}

/// `C[0..rows, 0..cols] (+)= alpha · A[0..rows, 0..depth] · B[0..cols, 0..depth]ᵀ`; overwrites
/// unless `accumulate`. `rows` is rounded up to [`MR`] and `cols` to [`Isa::nr`]: the buffers
/// must hold those rows and columns.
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
    let (rows, cols) = (round_up(rows, MR), round_up(cols, isa.nr()));
    match isa {
        #[cfg(target_arch = "x86_64")]
        Isa::Avx2Fma => {
            // SAFETY: `Isa::Avx2Fma` is only constructed after detecting AVX2 and FMA.
            unsafe { avx2::gemm_nt(c, ldc, rows, cols, a, lda, b, ldb, depth, alpha, accumulate) }
        }
        #[cfg(target_arch = "x86_64")]
        Isa::Avx512 => {
            // SAFETY: `Isa::Avx512` is only constructed after detecting AVX-512F, AVX2, FMA.
            unsafe { avx512::gemm_nt(c, ldc, rows, cols, a, lda, b, ldb, depth, alpha, accumulate) }
        }
        _ => gemm_nt_impl::<Unfused, MR, NR>(
            c, ldc, rows, cols, a, lda, b, ldb, depth, alpha, accumulate,
        ),
    }
}

/// Lower triangle (by tiles: some entries above the diagonal are written too) of
/// `C[0..rows, 0..rows] += Σ_r w_r a_r a_rᵀ`, `a_r` the columns of the staircase `A` (shape
/// `shape`), skipping the zero part of the staircase, which must hold zeros all the same (a
/// tile reads the rows below its first one from the first row's start). `rows` is rounded up
/// to [`MR`]. With `worker`, the output columns are split at [`gram_split`] between the
/// calling thread and the helper: bit for bit the same result as the calling thread alone.
#[allow(clippy::too_many_arguments)]
pub fn gram_lower(
    worker: Option<&Worker>,
    isa: Isa,
    c: &mut [f64],
    ldc: usize,
    rows: usize,
    a: &[f64],
    lda: usize,
    w: &[f64],
    shape: Staircase,
) {
    let end = round_up(rows, MR);
    if let Some(wk) = worker {
        let split = gram_split(rows, shape);
        if split < end {
            let (left, right) = c.split_at_mut(split * ldc);
            wk.join(
                || gram_lower_cols(isa, right, ldc, rows, a, lda, w, shape, split..end),
                || gram_lower_cols(isa, left, ldc, rows, a, lda, w, shape, 0..split),
            );
            return;
        }
    }
    gram_lower_cols(isa, c, ldc, rows, a, lda, w, shape, 0..end);
}

/// [`gram_lower`] for the output columns `cols` only (multiples of [`MR`]), `c` holding those
/// columns (column `cols.start` first): bit for bit the same entries, so two calls on
/// disjoint column ranges, e.g. on two threads, compute `gram_lower`'s result.
#[allow(clippy::too_many_arguments)]
fn gram_lower_cols(
    isa: Isa,
    c: &mut [f64],
    ldc: usize,
    rows: usize,
    a: &[f64],
    lda: usize,
    w: &[f64],
    shape: Staircase,
    cols: Range<usize>,
) {
    debug_assert!(w.len() >= shape.cols());
    debug_assert!(cols.start.is_multiple_of(MR) && cols.end.is_multiple_of(MR));
    let rows = round_up(rows, MR);
    match isa {
        #[cfg(target_arch = "x86_64")]
        Isa::Avx2Fma => {
            // SAFETY: `Isa::Avx2Fma` is only constructed after detecting AVX2 and FMA.
            unsafe { avx2::gram_lower(c, ldc, rows, a, lda, w, shape, cols) }
        }
        #[cfg(target_arch = "x86_64")]
        Isa::Avx512 => {
            // SAFETY: `Isa::Avx512` is only constructed after detecting AVX-512F, AVX2, FMA.
            unsafe { avx512::gram_lower(c, ldc, rows, a, lda, w, shape, cols) }
        }
        _ => gram_lower_impl::<Unfused, MR, NR>(c, ldc, rows, a, lda, w, shape, cols),
    }
}

/// The vector kernels' entry points (`cholesky_solve`, `gemv`, `dot`, `axpy`,
/// `staircase_dots`, `staircase_axpy`) compiled for the target features `$features`, each the
/// generic kernel with the module's `Fused` multiply–add. The kernels keep eight partial sums a
/// column, one 512-bit register or two 256-bit ones, so every build rounds in the same order
/// and gives the same bits.
#[cfg(target_arch = "x86_64")]
macro_rules! vector_kernels {
    ($features:literal) => {
        #[target_feature(enable = $features)]
        pub(super) fn cholesky_solve(l: &[f64], ld: usize, n: usize, inv: &[f64], x: &mut [f64]) {
            cholesky_solve_impl::<Fused>(l, ld, n, inv, x);
        }

        #[target_feature(enable = $features)]
        pub(super) fn gemv(h: &[f64], ld: usize, n: usize, x: &[f64], y: &mut [f64]) {
            gemv_impl::<Fused>(h, ld, n, x, y);
        }

        #[target_feature(enable = $features)]
        pub(super) fn dot(a: &[f64], b: &[f64]) -> f64 {
            dot_impl::<Fused>(a, b)
        }

        #[target_feature(enable = $features)]
        pub(super) fn axpy(k: f64, x: &[f64], y: &mut [f64]) {
            axpy_impl::<Fused>(k, x, y);
        }

        #[target_feature(enable = $features)]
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

        #[target_feature(enable = $features)]
        #[allow(clippy::too_many_arguments)]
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
    };
}

#[cfg(target_arch = "x86_64")]
mod avx2 {
    use super::{
        Fused, MR, NR, Range, Staircase, axpy_impl, axpys_impl, cholesky_impl, cholesky_solve_impl,
        dot_impl, dots_impl, gemm_nt_impl, gemv_impl, gram_lower_impl,
    };

    vector_kernels!("avx2,fma");

    #[target_feature(enable = "avx2,fma")]
    pub(super) fn cholesky_in_place(k: &mut [f64], ld: usize, n: usize) -> Result<(), usize> {
        cholesky_impl::<Fused, MR, NR>(k, ld, n)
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
        gemm_nt_impl::<Fused, MR, NR>(c, ldc, rows, cols, a, lda, b, ldb, depth, alpha, accumulate);
    }

    #[target_feature(enable = "avx2,fma")]
    #[allow(clippy::too_many_arguments)]
    pub(super) fn gram_lower(
        c: &mut [f64],
        ldc: usize,
        rows: usize,
        a: &[f64],
        lda: usize,
        w: &[f64],
        shape: Staircase,
        cols: Range<usize>,
    ) {
        gram_lower_impl::<Fused, MR, NR>(c, ldc, rows, a, lda, w, shape, cols);
    }
}

#[cfg(target_arch = "x86_64")]
mod avx512 {
    use std::arch::x86_64::{
        __m512d, _mm_add_pd, _mm_cvtsd_f64, _mm_unpackhi_pd, _mm_unpacklo_pd, _mm256_add_pd,
        _mm256_castpd256_pd128, _mm256_extractf128_pd, _mm512_castpd512_pd256,
        _mm512_extractf64x4_pd, _mm512_fmadd_pd, _mm512_loadu_pd, _mm512_mul_pd, _mm512_set1_pd,
        _mm512_setzero_pd, _mm512_storeu_pd,
    };

    use super::{
        Fused512 as Fused, MR_WIDE, NR_WIDE, Range, Staircase, Tile, axpy_impl, axpys_impl,
        cholesky_impl, cholesky_solve_impl, dot_impl, dots_impl, gemm_nt_impl, gemv_impl,
        gram_lower_impl,
    };

    vector_kernels!("avx512f,avx2,fma");

    /// [`super::tile`] with `MR_WIDE × NR_WIDE` outputs in sixteen 512-bit accumulators: the
    /// same roundings (`w_r·a` rounded, then fused multiply–adds in the order of `r`), so the
    /// same bits.
    #[target_feature(enable = "avx512f")]
    #[allow(clippy::too_many_arguments)]
    pub(super) fn wide_tile<const WEIGHTED: bool>(
        a: &[f64],
        lda: usize,
        ai: usize,
        b: &[f64],
        ldb: usize,
        bi: usize,
        w: &[f64],
        r0: usize,
        r1: usize,
    ) -> Tile<MR_WIDE, NR_WIDE> {
        let mut lo: [__m512d; NR_WIDE] = [_mm512_setzero_pd(); NR_WIDE];
        let mut hi: [__m512d; NR_WIDE] = [_mm512_setzero_pd(); NR_WIDE];
        if r1 > r0 {
            assert!(
                (r1 - 1) * lda + ai + MR_WIDE <= a.len()
                    && (r1 - 1) * ldb + bi + NR_WIDE <= b.len()
                    && (!WEIGHTED || r1 <= w.len()),
                "tile outside its buffers"
            );
            let (pa, pb) = (a.as_ptr(), b.as_ptr());
            for r in r0..r1 {
                // SAFETY: `r < r1`, so every read lies inside the buffers (asserted above).
                unsafe {
                    let ar = pa.add(r * lda + ai);
                    let (mut a0, mut a1) = (_mm512_loadu_pd(ar), _mm512_loadu_pd(ar.add(8)));
                    if WEIGHTED {
                        let wr = _mm512_set1_pd(*w.get_unchecked(r));
                        a0 = _mm512_mul_pd(a0, wr);
                        a1 = _mm512_mul_pd(a1, wr);
                    }
                    let br = pb.add(r * ldb + bi);
                    for j in 0..NR_WIDE {
                        let bj = _mm512_set1_pd(*br.add(j));
                        lo[j] = _mm512_fmadd_pd(a0, bj, lo[j]);
                        hi[j] = _mm512_fmadd_pd(a1, bj, hi[j]);
                    }
                }
            }
        }
        let mut t = [[0.0; MR_WIDE]; NR_WIDE];
        for (tj, (l, h)) in t.iter_mut().zip(lo.iter().zip(&hi)) {
            // SAFETY: `tj` holds `MR_WIDE = 16` doubles.
            unsafe {
                _mm512_storeu_pd(tj.as_mut_ptr(), *l);
                _mm512_storeu_pd(tj.as_mut_ptr().add(8), *h);
            }
        }
        t
    }

    /// [`super::dot4`] with each column's eight partial sums in one register, reduced as
    /// there, `((s0 + s4) + (s1 + s5)) + ((s2 + s6) + (s3 + s7))`, then the remainder added
    /// one product at a time: the same bits.
    #[target_feature(enable = "avx512f")]
    pub(super) fn dot4(a: &[f64], lda: usize, c: usize, len: usize, x: &[f64]) -> [f64; 4] {
        let cols: [&[f64]; 4] = std::array::from_fn(|j| &a[(c + j) * lda..(c + j) * lda + len]);
        let x = &x[..len];
        let chunks = len / 8;
        let mut acc = [_mm512_setzero_pd(); 4];
        for q in 0..chunks {
            // SAFETY: `8q + 8 ≤ len`, the length of `x` and of every column.
            unsafe {
                let xv = _mm512_loadu_pd(x.as_ptr().add(8 * q));
                for (acc, col) in acc.iter_mut().zip(&cols) {
                    *acc = _mm512_fmadd_pd(_mm512_loadu_pd(col.as_ptr().add(8 * q)), xv, *acc);
                }
            }
        }
        std::array::from_fn(|j| {
            let s = acc[j];
            let t = _mm256_add_pd(_mm512_castpd512_pd256(s), _mm512_extractf64x4_pd::<1>(s));
            let (lo, hi) = (_mm256_castpd256_pd128(t), _mm256_extractf128_pd::<1>(t));
            let u = _mm_add_pd(_mm_unpacklo_pd(lo, hi), _mm_unpackhi_pd(lo, hi));
            let mut t = _mm_cvtsd_f64(u) + _mm_cvtsd_f64(_mm_unpackhi_pd(u, u));
            for i in 8 * chunks..len {
                t += cols[j][i] * x[i];
            }
            t
        })
    }

    #[target_feature(enable = "avx512f,avx2,fma")]
    pub(super) fn cholesky_in_place(k: &mut [f64], ld: usize, n: usize) -> Result<(), usize> {
        cholesky_impl::<Fused, MR_WIDE, NR_WIDE>(k, ld, n)
    }

    #[target_feature(enable = "avx512f,avx2,fma")]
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
        gemm_nt_impl::<Fused, MR_WIDE, NR_WIDE>(
            c, ldc, rows, cols, a, lda, b, ldb, depth, alpha, accumulate,
        );
    }

    #[target_feature(enable = "avx512f,avx2,fma")]
    #[allow(clippy::too_many_arguments)]
    pub(super) fn gram_lower(
        c: &mut [f64],
        ldc: usize,
        rows: usize,
        a: &[f64],
        lda: usize,
        w: &[f64],
        shape: Staircase,
        cols: Range<usize>,
    ) {
        gram_lower_impl::<Fused, MR_WIDE, NR_WIDE>(c, ldc, rows, a, lda, w, shape, cols);
    }
}

/// Cholesky factorization `K = L Lᵀ` in place on the lower triangle of `K[0..n, 0..n]`
/// (leading dimension `ld`, a multiple of [`MR`], `≥ round_up(n, MR)`); the strict upper
/// triangle is scratch. Left-looking by panels of [`Isa::nr`] columns: each panel is first updated
/// by all previous columns with [`gemm_nt`], then factored.
///
/// Returns the index of the first pivot that is not positive and finite.
pub fn cholesky_in_place(isa: Isa, k: &mut [f64], ld: usize, n: usize) -> Result<(), usize> {
    debug_assert!(ld.is_multiple_of(MR) && ld >= round_up(n, MR) && k.len() >= ld * ld);
    match isa {
        #[cfg(target_arch = "x86_64")]
        Isa::Avx2Fma => {
            // SAFETY: `Isa::Avx2Fma` is only constructed after detecting AVX2 and FMA.
            unsafe { avx2::cholesky_in_place(k, ld, n) }
        }
        #[cfg(target_arch = "x86_64")]
        Isa::Avx512 => {
            // SAFETY: `Isa::Avx512` is only constructed after detecting AVX-512F, AVX2, FMA.
            unsafe { avx512::cholesky_in_place(k, ld, n) }
        }
        _ => cholesky_impl::<Unfused, MR, NR>(k, ld, n),
    }
}

#[inline(always)]
fn cholesky_impl<F: Madd, const RB: usize, const N: usize>(
    k: &mut [f64],
    ld: usize,
    n: usize,
) -> Result<(), usize> {
    let nb = N;
    for j0 in (0..n).step_by(nb) {
        if j0 > 0 {
            // K[·, j0..j0+nb] −= L[·, 0..j0] · L[j0..j0+nb, 0..j0]ᵀ, rows from the tile that
            // holds row j0 (the rows above it land in the scratch upper triangle).
            let (left, right) = k.split_at_mut(j0 * ld);
            let top = j0 / MR * MR;
            let rows = round_up(n, MR) - top;
            gemm_nt_impl::<F, RB, N>(
                &mut right[top..],
                ld,
                rows,
                nb,
                &left[top..],
                ld,
                &left[j0..],
                ld,
                j0,
                -1.0,
                true,
            );
        }
        for j in j0..(j0 + nb).min(n) {
            for p in j0..j {
                let ljp = k[p * ld + j];
                let (head, tail) = k.split_at_mut(j * ld);
                let src = &head[p * ld + j..p * ld + n];
                axpy_impl::<F>(-ljp, src, &mut tail[j..n]);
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

/// Inverses of the `4 × 4` diagonal blocks of the factor `L[0..n, 0..n]` into `inv`
/// (`16` per block, column-major; the last block may be smaller, padded with the identity),
/// so that the triangular solves have no division and no short dependency chain.
pub fn invert_diagonal_blocks(l: &[f64], ld: usize, n: usize, inv: &mut [f64]) {
    for (b, j0) in (0..n).step_by(4).enumerate() {
        let m = (n - j0).min(4);
        let blk = &mut inv[16 * b..16 * b + 16];
        blk.fill(0.0);
        // forward substitution on the unit vectors: column c of L_bb⁻¹
        for c in 0..4 {
            if c >= m {
                blk[4 * c + c] = 1.0;
                continue;
            }
            for i in 0..m {
                let mut v = if i == c { 1.0 } else { 0.0 };
                for k in c..i {
                    v -= l[(j0 + k) * ld + j0 + i] * blk[4 * c + k];
                }
                blk[4 * c + i] = v / l[(j0 + i) * ld + j0 + i];
            }
        }
    }
}

/// Solve `L Lᵀ x = b` in place (`x` holds `b` on entry), `L` from [`cholesky_in_place`] and
/// `inv` from [`invert_diagonal_blocks`].
pub fn cholesky_solve(isa: Isa, l: &[f64], ld: usize, n: usize, inv: &[f64], x: &mut [f64]) {
    match isa {
        #[cfg(target_arch = "x86_64")]
        Isa::Avx2Fma => {
            // SAFETY: `Isa::Avx2Fma` is only constructed after detecting AVX2 and FMA.
            unsafe { avx2::cholesky_solve(l, ld, n, inv, x) }
        }
        #[cfg(target_arch = "x86_64")]
        Isa::Avx512 => {
            // SAFETY: `Isa::Avx512` is only constructed after detecting AVX-512F, AVX2, FMA.
            unsafe { avx512::cholesky_solve(l, ld, n, inv, x) }
        }
        _ => cholesky_solve_impl::<Unfused>(l, ld, n, inv, x),
    }
}

#[inline(always)]
fn cholesky_solve_impl<F: Madd>(l: &[f64], ld: usize, n: usize, inv: &[f64], x: &mut [f64]) {
    // L y = b by blocks of four: y_b = L_bb⁻¹ y_b, then one pass over the rest of y
    for (b, j0) in (0..n).step_by(4).enumerate() {
        let m = (n - j0).min(4);
        let blk: &[f64; 16] = inv[16 * b..16 * b + 16].try_into().expect("16");
        let mut v = [0.0; 4];
        v[..m].copy_from_slice(&x[j0..j0 + m]);
        let y: [f64; 4] = std::array::from_fn(|i| (0..4).map(|c| blk[4 * c + i] * v[c]).sum());
        x[j0..j0 + m].copy_from_slice(&y[..m]);
        let j1 = j0 + m;
        if j1 < n {
            let (head, tail) = x.split_at_mut(j1);
            let coef = [-head[j0], -head[j0 + 1], -head[j0 + 2], -head[j0 + 3]];
            axpy4::<F, false>(&l[j1..], ld, j0, n - j1, &coef, &[0.0; 4], tail, &mut []);
        }
    }
    // Lᵀ x = y from the end: four dot products in one pass, then x_b = L_bb⁻ᵀ x_b
    let blocks = n.div_ceil(4);
    for b in (0..blocks).rev() {
        let j0 = 4 * b;
        let m = (n - j0).min(4);
        let j1 = j0 + m;
        let mut v = [0.0; 4];
        v[..m].copy_from_slice(&x[j0..j1]);
        if j1 < n {
            let d = F::dot4(&l[j1..], ld, j0, n - j1, &x[j1..n]);
            for k in 0..4 {
                v[k] -= d[k];
            }
        }
        let blk: &[f64; 16] = inv[16 * b..16 * b + 16].try_into().expect("16");
        let y: [f64; 4] = std::array::from_fn(|c| (0..4).map(|i| blk[4 * c + i] * v[i]).sum());
        x[j0..j1].copy_from_slice(&y[..m]);
    }
}

/// `y = H x` for a full (both triangles stored) `H[0..n, 0..n]`, by columns: no reduction
/// chain, four columns per pass over `y`.
pub fn gemv(isa: Isa, h: &[f64], ld: usize, n: usize, x: &[f64], y: &mut [f64]) {
    match isa {
        #[cfg(target_arch = "x86_64")]
        Isa::Avx2Fma => {
            // SAFETY: `Isa::Avx2Fma` is only constructed after detecting AVX2 and FMA.
            unsafe { avx2::gemv(h, ld, n, x, y) }
        }
        #[cfg(target_arch = "x86_64")]
        Isa::Avx512 => {
            // SAFETY: `Isa::Avx512` is only constructed after detecting AVX-512F, AVX2, FMA.
            unsafe { avx512::gemv(h, ld, n, x, y) }
        }
        _ => gemv_impl::<Unfused>(h, ld, n, x, y),
    }
}

#[inline(always)]
fn gemv_impl<F: Madd>(h: &[f64], ld: usize, n: usize, x: &[f64], y: &mut [f64]) {
    y[..n].fill(0.0);
    let mut j = 0;
    while j + 4 <= n {
        let coef = [x[j], x[j + 1], x[j + 2], x[j + 3]];
        axpy4::<F, false>(h, ld, j, n, &coef, &[0.0; 4], y, &mut []);
        j += 4;
    }
    for j in j..n {
        axpy_impl::<F>(x[j], &h[j * ld..j * ld + n], &mut y[..n]);
    }
}

/// Copy the lower triangle of `H[0..n, 0..n]` into the upper one.
pub fn symmetrize(h: &mut [f64], ld: usize, n: usize) {
    for j in 0..n {
        for i in j + 1..n {
            h[i * ld + j] = h[j * ld + i];
        }
    }
}

/// `y = H x` for symmetric `H[0..n, 0..n]` stored in its lower triangle (the tests' check).
#[cfg(test)]
fn symv_lower(h: &[f64], ld: usize, n: usize, x: &[f64], y: &mut [f64]) {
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

/// Four dot products `A[0..len, c + j] · x[0..len]`, `j < 4`, in one pass over `x`.
#[inline(always)]
fn dot4<F: Madd>(a: &[f64], lda: usize, c: usize, len: usize, x: &[f64]) -> [f64; 4] {
    let col = |j: usize| &a[(c + j) * lda..(c + j) * lda + len];
    let cols = [col(0), col(1), col(2), col(3)];
    let x = &x[..len];
    let mut acc = [[0.0; 8]; 4];
    let chunks = len / 8;
    for q in 0..chunks {
        let xv: &[f64; 8] = x[8 * q..8 * q + 8].try_into().expect("8");
        for j in 0..4 {
            let cv: &[f64; 8] = cols[j][8 * q..8 * q + 8].try_into().expect("8");
            for i in 0..8 {
                acc[j][i] = F::madd(cv[i], xv[i], acc[j][i]);
            }
        }
    }
    let reduce = |j: usize| {
        let s = &acc[j];
        let mut t = ((s[0] + s[4]) + (s[1] + s[5])) + ((s[2] + s[6]) + (s[3] + s[7]));
        for i in 8 * chunks..len {
            t += cols[j][i] * x[i];
        }
        t
    };
    [reduce(0), reduce(1), reduce(2), reduce(3)]
}

/// `y[0..len] += Σ_j coef_j A[0..len, c + j]` (and the same with `coef2` into `y2` when
/// `TWO`), `j < 4`, in one pass over `y`.
#[inline(always)]
fn axpy4<F: Madd, const TWO: bool>(
    a: &[f64],
    lda: usize,
    c: usize,
    len: usize,
    coef: &[f64; 4],
    coef2: &[f64; 4],
    y: &mut [f64],
    y2: &mut [f64],
) {
    let col = |j: usize| &a[(c + j) * lda..(c + j) * lda + len];
    let cols = [col(0), col(1), col(2), col(3)];
    let y = &mut y[..len];
    let y2 = if TWO { &mut y2[..len] } else { &mut y2[..0] };
    let chunks = len / 8;
    for q in 0..chunks {
        let yv: &mut [f64; 8] = (&mut y[8 * q..8 * q + 8]).try_into().expect("8");
        let mut y2v = [0.0; 8];
        if TWO {
            y2v.copy_from_slice(&y2[8 * q..8 * q + 8]);
        }
        for j in 0..4 {
            let cv: &[f64; 8] = cols[j][8 * q..8 * q + 8].try_into().expect("8");
            for i in 0..8 {
                yv[i] = F::madd(coef[j], cv[i], yv[i]);
                if TWO {
                    y2v[i] = F::madd(coef2[j], cv[i], y2v[i]);
                }
            }
        }
        if TWO {
            y2[8 * q..8 * q + 8].copy_from_slice(&y2v);
        }
    }
    for i in 8 * chunks..len {
        for j in 0..4 {
            y[i] += coef[j] * cols[j][i];
            if TWO {
                y2[i] += coef2[j] * cols[j][i];
            }
        }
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
    // columns of one step share their length: four at a time
    let groups = (0..shape.steps)
        .map(|k| {
            (
                k * shape.per_step,
                shape.per_step,
                shape.rows_per_step * (k + 1),
            )
        })
        .chain(std::iter::once((
            shape.steps * shape.per_step,
            shape.tail,
            full,
        )));
    for (c0, count, len) in groups {
        let mut c = c0;
        while c + 4 <= c0 + count {
            out[c..c + 4].copy_from_slice(&F::dot4(a, lda, c, len, x));
            c += 4;
        }
        for c in c..c0 + count {
            out[c] = dot_impl::<F>(&a[c * lda..c * lda + len], &x[..len]);
        }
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
    let groups = (0..shape.steps)
        .map(|k| {
            (
                k * shape.per_step,
                shape.per_step,
                shape.rows_per_step * (k + 1),
            )
        })
        .chain(std::iter::once((
            shape.steps * shape.per_step,
            shape.tail,
            full,
        )));
    for (c0, count, len) in groups {
        let mut c = c0;
        while c + 4 <= c0 + count {
            let k1: [f64; 4] = coef[c..c + 4].try_into().expect("4");
            if two {
                let k2: [f64; 4] = coef2[c..c + 4].try_into().expect("4");
                axpy4::<F, true>(a, lda, c, len, &k1, &k2, y, y2);
            } else {
                axpy4::<F, false>(a, lda, c, len, &k1, &[0.0; 4], y, y2);
            }
            c += 4;
        }
        for c in c..c0 + count {
            let col = &a[c * lda..c * lda + len];
            axpy_impl::<F>(coef[c], col, &mut y[..len]);
            if two {
                axpy_impl::<F>(coef2[c], col, &mut y2[..len]);
            }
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
        #[cfg(target_arch = "x86_64")]
        Isa::Avx512 => {
            // SAFETY: `Isa::Avx512` is only constructed after detecting AVX-512F, AVX2, FMA.
            unsafe { avx512::staircase_dots(a, lda, shape, full, x, out) }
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
        #[cfg(target_arch = "x86_64")]
        Isa::Avx512 => {
            // SAFETY: `Isa::Avx512` is only constructed after detecting AVX-512F, AVX2, FMA.
            unsafe { avx512::staircase_axpy(a, lda, shape, full, coef, coef2, y, y2) }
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
        #[cfg(target_arch = "x86_64")]
        Isa::Avx512 => {
            // SAFETY: `Isa::Avx512` is only constructed after detecting AVX-512F, AVX2, FMA.
            unsafe { avx512::dot(a, b) }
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
        #[cfg(target_arch = "x86_64")]
        Isa::Avx512 => {
            // SAFETY: `Isa::Avx512` is only constructed after detecting AVX-512F, AVX2, FMA.
            unsafe { avx512::axpy(k, x, y) }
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

    /// Every instruction set this CPU can run.
    fn isas() -> Vec<Isa> {
        match Isa::detect() {
            Isa::Portable => vec![Isa::Portable],
            Isa::Avx2Fma => vec![Isa::Portable, Isa::Avx2Fma],
            Isa::Avx512 => vec![Isa::Portable, Isa::Avx2Fma, Isa::Avx512],
        }
    }

    #[test]
    fn gemm_nt_matches_naive() {
        let mut s = 1;
        for isa in isas() {
            for (rows, cols, depth) in [(8, 4, 3), (13, 8, 8), (24, 5, 17), (1, 1, 1)] {
                let (ldc, lda, ldb) = (round_up(rows, MR) + 8, round_up(rows, MR), 9);
                let a: Vec<f64> = (0..lda * depth).map(|_| lcg(&mut s)).collect();
                let b: Vec<f64> = (0..ldb * depth).map(|_| lcg(&mut s)).collect();
                let c0: Vec<f64> = (0..ldc * round_up(cols, NR_WIDE))
                    .map(|_| lcg(&mut s))
                    .collect();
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

    /// The CVaR rows' staircase of the risk-averse IPM at M = 10, N = 32 (`nr + M` columns a
    /// step, `M` full ones), with its `3N + 1` rows.
    const IPM_SHAPE: (Staircase, usize) = (
        Staircase {
            per_step: 11,
            rows_per_step: 3,
            steps: 32,
            tail: 10,
        },
        97,
    );

    /// A staircase `A` of `shape` with `full` rows (random where it may be nonzero, zero in
    /// the rest, as the solver keeps it), random column weights and a random `C` to add to:
    /// `(ld, a, w, c)`.
    fn staircase_case(
        shape: Staircase,
        full: usize,
        s: &mut u64,
    ) -> (usize, Vec<f64>, Vec<f64>, Vec<f64>) {
        let ld = round_up(full, MR);
        let mut a = vec![0.0; ld * shape.cols()];
        for c in 0..shape.cols() {
            for i in 0..shape.len(c, full) {
                a[c * ld + i] = lcg(s);
            }
        }
        let w = (0..shape.cols()).map(|_| lcg(s)).collect();
        let c = (0..ld * ld).map(|_| lcg(s)).collect();
        (ld, a, w, c)
    }

    #[test]
    fn the_gram_split_by_output_columns_is_the_gram_bit_for_bit() {
        let worker = crate::worker::Worker::start().unwrap();
        let mut s = 9;
        for isa in isas() {
            // the IPM's shape and a small one
            for (shape, full) in [
                IPM_SHAPE,
                (
                    Staircase {
                        per_step: 8,
                        rows_per_step: 3,
                        steps: 7,
                        tail: 0,
                    },
                    21,
                ),
            ] {
                let (ld, a, w, start) = staircase_case(shape, full, &mut s);
                let mut whole = start.clone();
                gram_lower(None, isa, &mut whole, ld, full, &a, ld, &w, shape);
                let mut on_two = start.clone();
                gram_lower(Some(&worker), isa, &mut on_two, ld, full, &a, ld, &w, shape);
                assert_eq!(whole, on_two, "{isa:?}: on two threads");
                let split = gram_split(full, shape);
                assert!(split > 0 && split < ld, "split {split} of {ld}");
                // any split, in column blocks of MR
                for at in (0..=ld).step_by(MR) {
                    let mut parts = start.clone();
                    let (left, right) = parts.split_at_mut(at * ld);
                    gram_lower_cols(isa, right, ld, full, &a, ld, &w, shape, at..ld);
                    gram_lower_cols(isa, left, ld, full, &a, ld, &w, shape, 0..at);
                    assert_eq!(whole, parts, "{isa:?}: split at {at}");
                }
            }
        }
    }

    /// The AVX-512 kernels' wide tiles below the diagonal give the bits of `MR`-row tiles:
    /// the Gram on the IPM's staircase, and the products, with rows that are and are not a
    /// multiple of `MR_WIDE`.
    #[cfg(target_arch = "x86_64")]
    #[test]
    fn wide_tiles_give_the_narrow_tiles_bits() {
        if !Isa::Avx512.available() {
            return;
        }
        let mut s = 5;
        for (shape, full) in [
            IPM_SHAPE,
            (
                Staircase {
                    per_step: 8,
                    rows_per_step: 3,
                    steps: 11,
                    tail: 0,
                },
                33,
            ),
        ] {
            let (ld, a, w, start) = staircase_case(shape, full, &mut s);
            let (mut wide, mut narrow) = (start.clone(), start.clone());
            gram_lower_impl::<Fused512, MR_WIDE, NR_WIDE>(
                &mut wide,
                ld,
                ld,
                &a,
                ld,
                &w,
                shape,
                0..ld,
            );
            gram_lower_impl::<Fused, MR, NR_WIDE>(&mut narrow, ld, ld, &a, ld, &w, shape, 0..ld);
            assert_eq!(wide, narrow, "Gram of {full} rows");
            // no entry above the `MR × MR` diagonal blocks is written
            for j in 0..ld {
                for i in 0..(j / MR * MR) {
                    assert_eq!(wide[i + j * ld], start[i + j * ld], "({i}, {j}) written");
                }
            }
            let depth = shape.cols();
            let b: Vec<f64> = (0..NR_WIDE * 2 * depth).map(|_| lcg(&mut s)).collect();
            let (mut wide, mut narrow) = (start.clone(), start.clone());
            gemm_nt_impl::<Fused512, MR_WIDE, NR_WIDE>(
                &mut wide, ld, ld, 16, &a, ld, &b, 16, depth, -0.5, true,
            );
            gemm_nt_impl::<Fused, MR, NR_WIDE>(
                &mut narrow,
                ld,
                ld,
                16,
                &a,
                ld,
                &b,
                16,
                depth,
                -0.5,
                true,
            );
            assert_eq!(wide, narrow, "product of {full} rows");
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
            gram_lower(None, isa, &mut c, ld, full, &a, ld, &w, shape);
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

    /// The plans must not depend on whether the CPU has AVX-512 beyond AVX2 in the vector
    /// kernels: the 512-bit builds of the row passes, dots, axpys, `gemv` and the Cholesky
    /// solve give the 256-bit builds' bits, remainders of every length included.
    #[test]
    fn vector_kernels_give_the_same_bits_with_avx512() {
        if !Isa::Avx512.available() {
            println!("no AVX-512 on this CPU: nothing to compare");
            return;
        }
        let (wide, narrow) = (Isa::Avx512, Isa::Avx2Fma);
        let mut s = 4;
        for (per_step, rows_per_step, steps, tail, full) in
            [(3, 8, 32, 1, 264), (5, 3, 7, 3, 22), (4, 9, 5, 2, 47)]
        {
            let shape = Staircase {
                per_step,
                rows_per_step,
                steps,
                tail,
            };
            let ld = round_up(full, MR);
            let a: Vec<f64> = (0..ld * shape.cols()).map(|_| lcg(&mut s)).collect();
            let x: Vec<f64> = (0..ld).map(|_| lcg(&mut s)).collect();
            let k1: Vec<f64> = (0..shape.cols()).map(|_| lcg(&mut s)).collect();
            let k2: Vec<f64> = (0..shape.cols()).map(|_| lcg(&mut s)).collect();
            let dots = |isa| {
                let mut out = vec![0.0; shape.cols()];
                staircase_dots(isa, &a, ld, shape, full, &x, &mut out);
                out
            };
            assert_eq!(dots(wide), dots(narrow));
            let axpys = |isa| {
                let (mut y, mut y2) = (x.clone(), x.clone());
                staircase_axpy(isa, &a, ld, shape, full, &k1, &k2, &mut y, &mut y2);
                (y, y2)
            };
            assert_eq!(axpys(wide), axpys(narrow));
        }
        for n in [1, 7, 8, 9, 31, 96, 97, 100] {
            let a: Vec<f64> = (0..n).map(|_| lcg(&mut s)).collect();
            let b: Vec<f64> = (0..n).map(|_| lcg(&mut s)).collect();
            assert_eq!(dot(wide, &a, &b).to_bits(), dot(narrow, &a, &b).to_bits());
            let axpyd = |isa| {
                let mut y = b.clone();
                axpy(isa, 0.37, &a, &mut y);
                y
            };
            assert_eq!(axpyd(wide), axpyd(narrow));
            let ld = round_up(n, MR);
            let h: Vec<f64> = (0..ld * n).map(|_| lcg(&mut s)).collect();
            let mv = |isa| {
                let mut y = vec![0.0; n];
                gemv(isa, &h, ld, n, &a, &mut y);
                y
            };
            assert_eq!(mv(wide), mv(narrow));
            let mut k = vec![0.0; ld * ld];
            for i in 0..n {
                for j in 0..n {
                    let v: f64 = (0..n).map(|r| h[i + r * ld] * h[j + r * ld]).sum();
                    k[i + j * ld] = v + if i == j { 1.0 } else { 0.0 };
                }
            }
            cholesky_in_place(narrow, &mut k, ld, n).unwrap();
            let mut inv = vec![0.0; 16 * n.div_ceil(4)];
            invert_diagonal_blocks(&k, ld, n, &mut inv);
            let solve = |isa| {
                let mut y = b.clone();
                cholesky_solve(isa, &k, ld, n, &inv, &mut y);
                y
            };
            assert_eq!(solve(wide), solve(narrow), "n = {n}");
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
                let mut inv = vec![0.0; 16 * n.div_ceil(4)];
                invert_diagonal_blocks(&k, ld, n, &mut inv);
                cholesky_solve(isa, &k, ld, n, &inv, &mut x);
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

#[cfg(test)]
mod bench {
    use super::*;

    /// The core's multiply–add peak, against which the kernels' and the QP's flop rates are
    /// read (`cargo test --release -p controller --lib fma_peak -- --ignored --nocapture`):
    /// twelve independent chains of vector FMAs, more than the latency times the ports.
    #[cfg(target_arch = "x86_64")]
    #[test]
    #[ignore]
    fn fma_peak() {
        use std::arch::x86_64::*;

        #[target_feature(enable = "avx512f")]
        fn chains512(n: usize) -> f64 {
            let mut acc = [_mm512_set1_pd(1.0); 12];
            let (b, c) = (_mm512_set1_pd(0.999_999), _mm512_set1_pd(1e-7));
            for _ in 0..n {
                for a in &mut acc {
                    *a = _mm512_fmadd_pd(*a, b, c);
                }
            }
            acc.iter().map(|a| _mm512_reduce_add_pd(*a)).sum()
        }
        #[target_feature(enable = "avx2,fma")]
        fn chains256(n: usize) -> f64 {
            let mut acc = [_mm256_set1_pd(1.0); 12];
            let (b, c) = (_mm256_set1_pd(0.999_999), _mm256_set1_pd(1e-7));
            for _ in 0..n {
                for a in &mut acc {
                    *a = _mm256_fmadd_pd(*a, b, c);
                }
            }
            let mut out = [0.0; 4];
            let mut sum = 0.0;
            for a in acc {
                // SAFETY: `out` holds four doubles.
                unsafe { _mm256_storeu_pd(out.as_mut_ptr(), a) };
                sum += out.iter().sum::<f64>();
            }
            sum
        }
        let n = 50_000_000;
        for round in 0..3 {
            let mut line = format!("round {round}:");
            if Isa::Avx2Fma.available() {
                let t = std::time::Instant::now();
                // SAFETY: AVX2 and FMA were detected.
                let s = unsafe { chains256(n) };
                let fl = (n * 12 * 4 * 2) as f64;
                line += &format!(" AVX2 {:.1} GFLOP/s", fl / t.elapsed().as_secs_f64() * 1e-9);
                assert!(s.is_finite());
            }
            if Isa::Avx512.available() {
                let t = std::time::Instant::now();
                // SAFETY: AVX-512F was detected.
                let s = unsafe { chains512(n) };
                let fl = (n * 12 * 8 * 2) as f64;
                line += &format!(
                    ", AVX-512 {:.1} GFLOP/s",
                    fl / t.elapsed().as_secs_f64() * 1e-9
                );
                assert!(s.is_finite());
            }
            println!("{line}");
        }
    }

    /// Throughput of the Gram kernel on the M = 100, N = 32 shape, and on the M = 10 and chain
    /// shapes, of the Cholesky factor and the row passes (`cargo test --release -p controller
    /// --lib gram_throughput -- --ignored --nocapture`; read against `fma_peak`).
    /// The row passes over the CVaR rows at M = 10 and M = 100 (`Gᵀx` and `G v`, as
    /// `staircase_dots` and `staircase_axpy` with two outputs), alternating the instruction
    /// sets round by round so that the machine's drift hits each alike (`cargo test --release
    /// -p controller --lib row_pass_throughput -- --ignored --nocapture`).
    #[test]
    #[ignore]
    fn row_pass_throughput() {
        let isas: Vec<Isa> = [Isa::Avx2Fma, Isa::Avx512]
            .into_iter()
            .filter(|i| i.available())
            .collect();
        for (label, per_step, tail) in [("M = 10", 11, 10), ("M = 100", 101, 100)] {
            let shape = Staircase {
                per_step,
                rows_per_step: 3,
                steps: 32,
                tail,
            };
            let full = 97;
            let ld = round_up(full, MR);
            let a: Vec<f64> = (0..ld * shape.cols())
                .map(|i| (i % 13) as f64 * 0.1)
                .collect();
            let x = vec![0.5; ld];
            let k = vec![0.25; shape.cols()];
            let (mut out, mut y, mut y2) = (vec![0.0; shape.cols()], vec![0.0; ld], vec![0.0; ld]);
            let reps = 2000;
            let mut best = vec![(f64::INFINITY, f64::INFINITY); isas.len()];
            for _round in 0..20 {
                for (i, &isa) in isas.iter().enumerate() {
                    let t = std::time::Instant::now();
                    for _ in 0..reps {
                        staircase_dots(isa, &a, ld, shape, full, &x, &mut out);
                    }
                    let dots = t.elapsed().as_secs_f64() / reps as f64;
                    let t = std::time::Instant::now();
                    for _ in 0..reps {
                        staircase_axpy(isa, &a, ld, shape, full, &k, &k, &mut y, &mut y2);
                    }
                    let axpys = t.elapsed().as_secs_f64() / reps as f64;
                    best[i] = (best[i].0.min(dots), best[i].1.min(axpys));
                }
            }
            for (isa, (dots, axpys)) in isas.iter().zip(&best) {
                println!(
                    "{label}, {isa:?}: dots {:.1} µs, two axpys {:.1} µs (best of 20 rounds)",
                    dots * 1e6,
                    axpys * 1e6
                );
            }
            assert!(out.iter().chain(&y).all(|v| v.is_finite()));
        }
    }

    #[test]
    #[ignore]
    fn gram_throughput() {
        let shape = Staircase {
            per_step: 101,
            rows_per_step: 3,
            steps: 32,
            tail: 100,
        };
        let full = 97;
        let ld = round_up(full, MR);
        // `a` on a cache line, as the workspace's matrices are, and a copy 16 bytes off one
        let mut buf = vec![0.0; ld * shape.cols() + 16];
        let base = buf.as_ptr().align_offset(64);
        for c in 0..shape.cols() {
            for i in 0..shape.len(c, full) {
                buf[base + c * ld + i] = ((c * 7 + i * 3) % 11) as f64 * 0.1;
            }
        }
        buf.copy_within(base..base + ld * shape.cols(), base + 2);
        buf[base..base + 2].fill(0.0);
        let mut a = buf.clone();
        a.copy_within(base + 2..base + 2 + ld * shape.cols(), base);
        let a = &a[base..base + ld * shape.cols()];
        let off = &buf[base + 2..base + 2 + ld * shape.cols()];
        let w = vec![0.5; shape.cols()];
        let mut k = vec![0.0; ld * ld];
        let mut fl = 0.0;
        for c in 0..shape.cols() {
            let l = shape.len(c, full) as f64;
            fl += l * (l + 1.0); // lower half, 2 flops per multiply–add
        }
        // Only instruction sets this CPU has (the kernels' safety contract).
        for isa in [Isa::Portable, Isa::Avx2Fma, Isa::Avx512]
            .into_iter()
            .filter(|i| i.available())
        {
            let reps = 200;
            let t = std::time::Instant::now();
            for _ in 0..reps {
                gram_lower(None, isa, &mut k, ld, full, a, ld, &w, shape);
            }
            let dt = t.elapsed().as_secs_f64() / reps as f64;
            let t = std::time::Instant::now();
            for _ in 0..reps {
                gram_lower(None, isa, &mut k, ld, full, off, ld, &w, shape);
            }
            let dt_off = t.elapsed().as_secs_f64() / reps as f64;
            println!(
                "{isa:?}: {:.3} ms per Gram, {:.1} GFLOP/s (useful); 16 bytes off a cache \
                 line {:.3} ms",
                dt * 1e3,
                fl / dt * 1e-9,
                dt_off * 1e3,
            );
            let worker = crate::worker::Worker::start().unwrap();
            for (label, shape, rows) in [
                ("IPM, M = 100", shape, full),
                (
                    "IPM, M = 10",
                    Staircase {
                        per_step: 11,
                        tail: 10,
                        ..shape
                    },
                    full,
                ),
                (
                    "a chain",
                    Staircase {
                        per_step: 8,
                        tail: 0,
                        ..shape
                    },
                    96,
                ),
            ] {
                let t = std::time::Instant::now();
                for _ in 0..reps {
                    gram_lower(None, isa, &mut k, ld, rows, a, ld, &w, shape);
                }
                let one = t.elapsed().as_secs_f64() / reps as f64;
                let t = std::time::Instant::now();
                for _ in 0..reps {
                    gram_lower(Some(&worker), isa, &mut k, ld, rows, a, ld, &w, shape);
                }
                let two = t.elapsed().as_secs_f64() / reps as f64;
                let fl: f64 = (0..shape.cols())
                    .map(|c| {
                        let l = shape.len(c, rows) as f64;
                        l * (l + 1.0)
                    })
                    .sum();
                println!(
                    "  {label}: one thread {:.1} µs ({:.1} GFLOP/s useful), two {:.1} µs",
                    one * 1e6,
                    fl / one * 1e-9,
                    two * 1e6
                );
                let split = gram_split(rows, shape);
                let t = std::time::Instant::now();
                for _ in 0..reps {
                    gram_lower_cols(isa, &mut k, ld, rows, a, ld, &w, shape, 0..split);
                }
                let left = t.elapsed().as_secs_f64() / reps as f64;
                let t = std::time::Instant::now();
                for _ in 0..reps {
                    gram_lower_cols(
                        isa,
                        &mut k,
                        ld,
                        rows,
                        a,
                        ld,
                        &w,
                        shape,
                        split..round_up(rows, MR),
                    );
                }
                let right = t.elapsed().as_secs_f64() / reps as f64;
                println!(
                    "    halves at {split}: {:.1} + {:.1} µs",
                    left * 1e6,
                    right * 1e6
                );
            }
            let rows = Staircase { tail: 0, ..shape };
            let x = vec![0.3; ld];
            let mut t = vec![0.0; shape.cols()];
            let mut y = vec![0.0; ld];
            let mut y2 = vec![0.0; ld];
            let reps = 2000;
            let t0 = std::time::Instant::now();
            for _ in 0..reps {
                staircase_dots(isa, a, ld, rows, full, &x, &mut t);
            }
            let t1 = t0.elapsed().as_secs_f64() / reps as f64;
            let t0 = std::time::Instant::now();
            for _ in 0..reps {
                staircase_axpy(isa, a, ld, rows, full, &w, &[], &mut y, &mut []);
            }
            let t2 = t0.elapsed().as_secs_f64() / reps as f64;
            let t0 = std::time::Instant::now();
            for _ in 0..reps {
                staircase_axpy(isa, a, ld, rows, full, &w, &w, &mut y, &mut y2);
            }
            let t3 = t0.elapsed().as_secs_f64() / reps as f64;
            println!(
                "   dots {:.1} us, axpy {:.1} us, axpy2 {:.1} us",
                t1 * 1e6,
                t2 * 1e6,
                t3 * 1e6
            );
            // the M = 0 normal matrix: 96 × 96
            let n = 96;
            let ld = 96;
            let mut spd = vec![0.0; ld * ld];
            for i in 0..n {
                for j in 0..n {
                    spd[i + j * ld] = if i == j {
                        n as f64
                    } else {
                        1.0 / (1.0 + (i + j) as f64)
                    };
                }
            }
            let mut kk = spd.clone();
            let reps = 5000;
            let t0 = std::time::Instant::now();
            for _ in 0..reps {
                kk.copy_from_slice(&spd);
                cholesky_in_place(isa, &mut kk, ld, n).unwrap();
            }
            let tc = t0.elapsed().as_secs_f64() / reps as f64;
            let mut inv = vec![0.0; 16 * n.div_ceil(4)];
            invert_diagonal_blocks(&kk, ld, n, &mut inv);
            let mut x = vec![1.0; n];
            let t0 = std::time::Instant::now();
            for _ in 0..reps {
                cholesky_solve(isa, &kk, ld, n, &inv, &mut x);
            }
            let ts = t0.elapsed().as_secs_f64() / reps as f64;
            let mut y = vec![0.0; n];
            let t0 = std::time::Instant::now();
            for _ in 0..reps {
                gemv(isa, &spd, ld, n, &x, &mut y);
            }
            let tg = t0.elapsed().as_secs_f64() / reps as f64;
            println!(
                "   n = 96: cholesky {:.2} us ({:.1} GFLOP/s), solve {:.2} us, gemv {:.2} us",
                tc * 1e6,
                (n * n * n) as f64 / 3.0 / tc * 1e-9,
                ts * 1e6,
                tg * 1e6
            );
        }
    }
}
