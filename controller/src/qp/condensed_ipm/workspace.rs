//! Sizes, index maps and every buffer of the condensed interior-point method.
//!
//! [`IpmWorkspace::new`] is the only place the backend allocates.
//!
//! # The condensed problem
//! Decision vector `w = (Δū_1 … Δū_N, Δξ, Δy_1 … Δy_M, Δσ, Δs_node)` of length
//! `nw = 3N + 2 + M + N·nr` (no `Δξ, Δy, Δσ` for `M = 0`), `Δs_node` the node rows' slacks
//! `[dims.node_row(k, j)]`. Its first `nz = 3N + 1` entries `(Δū, Δξ)` form the dense part of
//! the normal equations; the `(Δy, Δσ)` block and the slacks are eliminated in closed form
//! (see `normal`).
//!
//! # The row matrix `At`
//! The gradients (with respect to `Δū`) of the dense inequality rows are the columns of one
//! `ld × cols` staircase matrix, ordered by node so that column `c` at node `k` is nonzero only
//! in its first `3k` rows: for `k = 1..=N` the node rows `(k, j)`, then the CVaR rows `(i, k)`,
//! `i = 1..=M`; after them `M` full columns the IPM rewrites every iteration (the `Δy`
//! elimination's `v_i`).
//!
//! # Sides
//! Every finite bound is one "side" `a·w ≤ h` with a slack `s` and a dual `z`; the side arrays
//! are laid out in blocks: control upper bounds `[3(k−1) + j]`, control lower bounds, node-row
//! upper and lower sides `[dims.node_row(k, j)]`, CVaR `+Δe` and `−Δe` rows
//! `[dims.cvar(i, k)]`, the sum row, the `Δy ≥ y_lo` rows `[i − 1]`, `Δσ ≥ sigma_lo`, and the
//! node-row slack bounds `Δs ≥ slack_lo` `[dims.node_row(k, j)]`. An infinite bound's
//! side is masked out (`on = 0`, `s = 1`, `z = 0`) for the solve.

use aligned_vec::AVec;
use model::{NU, NX};

use super::kernels::{Isa, MR, Staircase, round_up};
use crate::qp::{MatXU, MatXX, QpDims, VecX};

/// Sizes and offsets, fixed at setup.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Layout {
    pub dims: QpDims,
    /// Horizon `N`.
    pub n: usize,
    /// Particles `M`.
    pub m: usize,
    /// Node rows per node.
    pub nr: usize,
    /// Control variables, `3N`.
    pub nu: usize,
    /// Dense block `(Δū, Δξ)`: `3N + 1`, or `3N` when `M = 0`.
    pub nz: usize,
    /// The eliminated block `(Δy, Δσ)`: `M + 1`, or 0 when `M = 0`.
    pub ny: usize,
    /// Node-row slacks, `N·nr`.
    pub nt: usize,
    /// All decision variables, `nz + ny + nt`.
    pub nw: usize,
    /// Leading dimension of the `nz`-row buffers (a multiple of the kernel tile).
    pub ld: usize,
    /// `At` columns per node, `nr + M`.
    pub step_cols: usize,
    /// Offsets of the side blocks.
    pub box_hi: usize,
    pub box_lo: usize,
    pub node_hi: usize,
    pub node_lo: usize,
    pub cv_plus: usize,
    pub cv_minus: usize,
    pub sum: usize,
    pub y_lo: usize,
    pub sigma_lo: usize,
    pub slack_lo: usize,
    /// Number of sides.
    pub sides: usize,
}

impl Layout {
    pub fn new(dims: &QpDims) -> Self {
        let (n, m, nr) = (dims.horizon, dims.particles, dims.node_rows);
        let nu = NU * n;
        let nz = nu + usize::from(m > 0);
        let box_hi = 0;
        let box_lo = nu;
        let node_hi = 2 * nu;
        let node_lo = node_hi + n * nr;
        let cv_plus = node_lo + n * nr;
        let cv_minus = cv_plus + m * n;
        let sum = cv_minus + m * n;
        let y_lo = sum + usize::from(m > 0);
        let sigma_lo = y_lo + m;
        let ny = if m > 0 { m + 1 } else { 0 };
        let nt = n * nr;
        let slack_lo = sigma_lo + usize::from(m > 0);
        Self {
            dims: *dims,
            n,
            m,
            nr,
            nu,
            nz,
            ny,
            nt,
            nw: nz + ny + nt,
            ld: round_up(nz, MR),
            step_cols: nr + m,
            box_hi,
            box_lo,
            node_hi,
            node_lo,
            cv_plus,
            cv_minus,
            sum,
            y_lo,
            sigma_lo,
            slack_lo,
            sides: slack_lo + nt,
        }
    }

    /// `At` column of node row `j` at node `k = 1..=N`.
    pub fn col_node(&self, k: usize, j: usize) -> usize {
        (k - 1) * self.step_cols + j
    }

    /// `At` column of the CVaR rows of particle `i = 1..=M` at node `k = 1..=N`.
    pub fn col_cvar(&self, i: usize, k: usize) -> usize {
        (k - 1) * self.step_cols + self.nr + (i - 1)
    }

    /// `At` column of `v_i`, `i = 1..=M`.
    pub fn col_v(&self, i: usize) -> usize {
        self.n * self.step_cols + i - 1
    }

    /// Number of `At` columns.
    pub fn cols(&self) -> usize {
        self.n * self.step_cols + self.m
    }

    /// Shape of `At`: node-ordered row and CVaR columns, then the full ones.
    pub fn rows_shape(&self, with_tail: bool) -> Staircase {
        Staircase {
            per_step: self.step_cols,
            rows_per_step: NU,
            steps: self.n,
            tail: if with_tail { self.m } else { 0 },
        }
    }

    /// Shape of one chain's `Sᵀ` buffer: `NX` columns per node.
    pub fn chain_shape(&self) -> Staircase {
        Staircase {
            per_step: NX,
            rows_per_step: NU,
            steps: self.n,
            tail: 0,
        }
    }

    /// Index of `Δξ` in `w`.
    pub fn xi(&self) -> usize {
        self.nu
    }

    /// Index of `Δy_i` (`i = 1..=M`) in `w`.
    pub fn y(&self, i: usize) -> usize {
        self.nz + i - 1
    }

    /// Index of `Δσ` in `w`.
    pub fn sigma(&self) -> usize {
        self.nz + self.m
    }

    /// Index of node row `r = dims.node_row(k, j)`'s slack in `w`.
    pub fn slack(&self, r: usize) -> usize {
        self.nz + self.ny + r
    }
}

/// One solve's iterate of the interior-point method.
#[derive(Clone, Debug)]
pub struct Iterate {
    /// Decision variables, `[nw]`.
    pub w: Vec<f64>,
    /// Slacks and duals, `[sides]`.
    pub s: Vec<f64>,
    pub z: Vec<f64>,
}

impl Iterate {
    fn new(l: &Layout) -> Self {
        Self {
            w: vec![0.0; l.nw],
            s: vec![1.0; l.sides],
            z: vec![0.0; l.sides],
        }
    }
}

/// A search direction.
#[derive(Clone, Debug, Default)]
pub struct Direction {
    pub w: Vec<f64>,
    pub s: Vec<f64>,
    pub z: Vec<f64>,
}

impl Direction {
    fn new(l: &Layout) -> Self {
        Self {
            w: vec![0.0; l.nw],
            s: vec![0.0; l.sides],
            z: vec![0.0; l.sides],
        }
    }
}

/// Counts of the last solve's extra work, for diagnostics.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct IpmStats {
    /// Centrality correctors kept.
    pub correctors: u32,
    /// Iterations whose weights were stiff enough for the accuracy repair.
    pub stiff_iterations: u32,
    /// Iterative-refinement solves.
    pub refinements: u32,
    /// Iterates that met the condensed tolerances but not the full-space stationarity.
    pub full_space_rejections: u32,
    /// The solve ended because a step went backwards (`ipm::went_backwards`).
    pub went_backwards: bool,
}

/// Every buffer of the backend (see the module docs for the layouts).
#[derive(Clone, Debug)]
pub struct IpmWorkspace {
    pub layout: Layout,
    pub isa: Isa,
    pub stats: IpmStats,

    // ---- condensing ----
    /// `C⁻¹` of every interval (nominal: of `c + dn`), `[dims.interval(i, k)]`.
    pub c_inv: Vec<MatXX>,
    /// Nominal `P̄ = −C̄⁻¹Ā`, `B̄u = −C̄⁻¹B̄`, `D̄u = −C̄⁻¹D̄`, `[k]`.
    pub p_nom: Vec<MatXX>,
    pub bu_nom: Vec<MatXU>,
    pub du_nom: Vec<MatXU>,
    /// Nominal `S̄_kᵀ`, `k = 1..=N`, in `ld × NX` blocks `[k − 1]` (`ld × NX·N`, staircase).
    pub s_nom: Matrix,
    /// The same for every particle, chain `i` in `[(i − 1)·ld·NX·N..]`: kept after
    /// condensing, with `p_part`, `q_part`, `r_part`, so that a QP whose vectors alone
    /// changed is condensed again by its vectors ([`crate::qp::QpBackend::solve_prepared`]).
    pub s_part: Matrix,
    /// The particles' `P = −C⁻¹A`, `Q = −C⁻¹Bn`, `R = −C⁻¹Dn`, `[dims.interval(i, k) − N]`.
    pub p_part: Vec<MatXX>,
    pub q_part: Vec<MatXX>,
    pub r_part: Vec<MatXX>,
    /// Affine parts `c_k` of the nominal and of the current particle, `[k]`, `k = 0..=N`.
    pub c_nom: Vec<VecX>,
    pub c_part: Vec<VecX>,
    /// Weights `hx` of the current chain's `Sᵀ` columns, `[NX·(k − 1) + j]`.
    pub chain_w: Vec<f64>,
    /// [`super::CondensedIpmSettings::sensitivity_cap`].
    pub sensitivity_cap: f64,

    // ---- condensed QP ----
    /// Condensed Hessian of `(Δū, Δξ)`, `ld × ld`, both triangles (the `Δy` Hessian is `h_y I`).
    pub h: Matrix,
    /// Condensed gradient, `[nw]`, and the constant the condensing drops (so that
    /// `½wᵀHw + fᵀw + f0` is the QP objective).
    pub f: Vec<f64>,
    pub f0: f64,
    /// Row gradients, `ld × cols` staircase (module docs).
    pub at: Matrix,
    /// Right-hand sides of the sides, `[sides]` (0 where masked).
    pub h_side: Vec<f64>,
    /// 1 for a finite side, 0 for a masked one, `[sides]`.
    pub on: Vec<f64>,
    /// Number of finite sides.
    pub n_on: usize,
    /// `Mα` and the `Δσ` coefficient of the sum row (`−1` elastic, `0` hard), and the
    /// diagonal Hessians `h_y`, `h_sigma` (all 0 when `M = 0`).
    pub m_alpha: f64,
    pub sum_sigma: f64,
    pub h_y: f64,
    pub h_sigma: f64,
    /// Slack coefficient of each node row's sides (`−1` soft, `0` hard), `[nt]`, and the
    /// slacks' Hessian `h_node_slack`.
    pub node_soft: Vec<f64>,
    pub h_slack: f64,

    // ---- interior point ----
    pub it: Iterate,
    /// The last iterate of this solve that met the reduced tolerances.
    pub best: Iterate,
    /// Previous usable solve's duals, for the warm start.
    pub prev_z: Vec<f64>,
    pub prev_valid: bool,
    pub aff: Direction,
    pub dir: Direction,
    /// Whether some `d = z/s` is large (see `ipm::newton`).
    pub stiff: bool,
    /// Normal matrix and its factor, `ld × ld`, and the inverses of the factor's `4 × 4`
    /// diagonal blocks, `[16·⌈nz/4⌉]`.
    pub k: Matrix,
    pub inv_diag: Vec<f64>,
    /// `At` column weights of the normal matrix, `[cols]`.
    pub col_w: Vec<f64>,
    /// `(Δy, Δσ)` block: the diagonal `D_j` and scratch, `[ny]`.
    pub d_y: Vec<f64>,
    pub y_tmp: Vec<f64>,
    /// The slack elimination: `K_tt` and `K_ut` (the coupling to the row's gradient) per node
    /// row, `[nt]`.
    pub k_tt: Vec<f64>,
    pub k_ut: Vec<f64>,
    /// The sum row's Sherman–Morrison vector `q = K₀⁻¹ a` (`[nw]`) and `γ = aᵀq`.
    pub q_sum: Vec<f64>,
    pub gamma: f64,
    /// Per-side scratch: `Gw`, primal residual, complementarity target, normal-equation
    /// weights and right-hand-side coefficients, `[sides]`.
    pub g_w: Vec<f64>,
    /// `1/s` and `1/z` of the current iterate (`1/z` zero on masked sides).
    pub inv_s: Vec<f64>,
    pub inv_z: Vec<f64>,
    pub r_p: Vec<f64>,
    pub r_c: Vec<f64>,
    pub d: Vec<f64>,
    pub q: Vec<f64>,
    /// `At`-column scratch (row values, coefficients), `[2·cols]`.
    pub t_col: Vec<f64>,
    /// `nw`-vectors: dual residual, `Gᵀz`, `H w`, right-hand side.
    pub r_d: Vec<f64>,
    pub gt_z: Vec<f64>,
    pub hw: Vec<f64>,
    pub rhs: Vec<f64>,
    /// Recovery: the particles' adjoint terms on each nominal node, `[k]`, `k = 0..=N`.
    pub couple: Vec<VecX>,
    /// Refinement residual and `H Δw`, `[nw]`.
    pub e: Vec<f64>,
    pub hw_dir: Vec<f64>,
}

/// A column-major matrix buffer whose columns the kernels read in `MR`-row tiles: aligned
/// to a cache line, so that (with leading dimensions that are multiples of `MR`) no tile's
/// load straddles two lines. Misaligned by 16 bytes, as a large `Vec<f64>` from glibc is,
/// the AVX-512 Gram update takes 6–18 % longer (`kernels::bench::gram_throughput`).
pub type Matrix = AVec<f64>;

fn matrix(len: usize) -> Matrix {
    AVec::from_iter(0, std::iter::repeat_n(0.0, len))
}

impl IpmWorkspace {
    /// Allocate everything for `dims` (the backend's only allocation).
    pub fn new(dims: &QpDims) -> Self {
        let l = Layout::new(dims);
        let (n, c) = (l.n, dims.chains());
        let cols = l.cols();
        Self {
            layout: l,
            isa: Isa::detect(),
            stats: IpmStats::default(),
            c_inv: vec![MatXX::zeros(); c * n],
            p_nom: vec![MatXX::zeros(); n],
            bu_nom: vec![MatXU::zeros(); n],
            du_nom: vec![MatXU::zeros(); n],
            s_nom: matrix(l.ld * NX * n),
            s_part: matrix(l.ld * NX * n * l.m),
            p_part: vec![MatXX::zeros(); l.m * n],
            q_part: vec![MatXX::zeros(); l.m * n],
            r_part: vec![MatXX::zeros(); l.m * n],
            c_nom: vec![VecX::zeros(); n + 1],
            c_part: vec![VecX::zeros(); n + 1],
            chain_w: vec![0.0; NX * n],
            sensitivity_cap: f64::INFINITY,
            h: matrix(l.ld * l.ld),
            f: vec![0.0; l.nw],
            f0: 0.0,
            at: matrix(l.ld * cols),
            h_side: vec![0.0; l.sides],
            on: vec![0.0; l.sides],
            n_on: 0,
            m_alpha: 0.0,
            sum_sigma: 0.0,
            h_y: 0.0,
            h_sigma: 0.0,
            node_soft: vec![0.0; l.nt],
            h_slack: 0.0,
            it: Iterate::new(&l),
            best: Iterate::new(&l),
            prev_z: vec![0.0; l.sides],
            prev_valid: false,
            aff: Direction::new(&l),
            dir: Direction::new(&l),
            stiff: false,
            k: matrix(l.ld * l.ld),
            inv_diag: vec![0.0; 16 * l.nz.div_ceil(4)],
            col_w: vec![0.0; cols],
            d_y: vec![0.0; l.ny],
            y_tmp: vec![0.0; l.ny],
            k_tt: vec![0.0; l.nt],
            k_ut: vec![0.0; l.nt],
            q_sum: vec![0.0; l.nw],
            gamma: 0.0,
            g_w: vec![0.0; l.sides],
            inv_s: vec![1.0; l.sides],
            inv_z: vec![0.0; l.sides],
            r_p: vec![0.0; l.sides],
            r_c: vec![0.0; l.sides],
            d: vec![0.0; l.sides],
            q: vec![0.0; l.sides],
            t_col: vec![0.0; 2 * cols],
            r_d: vec![0.0; l.nw],
            gt_z: vec![0.0; l.nw],
            hw: vec![0.0; l.nw],
            rhs: vec![0.0; l.nw],
            e: vec![0.0; l.nw],
            hw_dir: vec![0.0; l.nw],
            couple: vec![VecX::zeros(); n + 1],
        }
    }
}
