//! The alternative the condensed IPM was chosen over: a Riccati recursion on the uncondensed
//! risk-averse QP (as HPIPM does), measured rather than argued (docs/mpc.md, "Why condensing
//! and not a Riccati recursion").
//!
//! Per IPM iteration, once the inequalities are folded into the stage Hessians, the KKT
//! system of the uncondensed RA-OCP is an equality-constrained LQ problem in the stacked stage
//! state `z_k = (x̄_k, x^1_k, …, x^M_k, ξ)` (`n = 8(M + 1) + 1`) and the nominal controls
//! `ū_k` (`m = 3`). The particles share every `ū_k`, and their feedback
//! `u^i = ū − K^i (x^i − x̄)` couples them to `x̄`; so the cost-to-go `P_k` is dense `n × n`
//! after one stage, whatever the sparsity of `A_k`. One backward sweep is therefore
//! `O(N n²)` even when the products exploit `A_k`'s block structure (done here): quadratic in
//! `M`, where the condensed IPM's iteration is linear in `M`.
//!
//! The sweep below is checked against the optimality conditions of the LQ problem, so the
//! timing (`cargo test --release -p controller --test riccati_alternative -- --ignored
//! --nocapture`) is of a sweep that solves the problem, not of a flop-counting stand-in.

use nalgebra::{DMatrix, DVector, Dim, Dyn, Matrix, Matrix3, Storage, StorageMut};

/// States per chain (the model's `x`).
const NX: usize = 8;
/// Nominal controls per stage.
const NU: usize = 3;

/// One stage of the stacked system: `z⁺ = A z + B u + c`, cost
/// `½ zᵀQz + qᵀz + ½ uᵀRu + rᵀu`. `A` is stored by its nonzero blocks.
struct Stage {
    /// Column block 0 of `A` (`n × 8`): the nominal's `Ā` on top, each particle's coupling
    /// `B^i K^i` to `x̄` below, zero in the `ξ` row.
    a_nominal_col: DMatrix<f64>,
    /// Each particle's closed-loop diagonal block `A^i − B^i K^i` (8 × 8).
    a_particle: Vec<DMatrix<f64>>,
    b: DMatrix<f64>,
    c: DVector<f64>,
    q_hess: DMatrix<f64>,
    q: DVector<f64>,
    r_hess: Matrix3<f64>,
    r: nalgebra::Vector3<f64>,
}

struct Problem {
    particles: usize,
    stages: Vec<Stage>,
    q_terminal: DMatrix<f64>,
    q_terminal_lin: DVector<f64>,
    z0: DVector<f64>,
}

impl Problem {
    fn n(&self) -> usize {
        NX * (self.particles + 1) + 1
    }

    /// Deterministic pseudo-random data of the RA-OCP's shape: stable-ish blocks, diagonal
    /// state weights with the track rows' `(e^i, ξ)` coupling, SPD control weights.
    fn new(particles: usize, horizon: usize) -> Self {
        let n = NX * (particles + 1) + 1;
        let mut seed = 0x2545_f491_4f6c_dd1du64;
        let mut rnd = move || {
            seed ^= seed << 13;
            seed ^= seed >> 7;
            seed ^= seed << 17;
            (seed >> 11) as f64 / (1u64 << 53) as f64 - 0.5
        };
        let xi = n - 1;
        let stages = (0..horizon)
            .map(|_| {
                let block = |rnd: &mut dyn FnMut() -> f64, diag: f64, off: f64| {
                    DMatrix::from_fn(NX, NX, |i, j| {
                        if i == j {
                            diag + 0.1 * rnd()
                        } else {
                            off * rnd()
                        }
                    })
                };
                let mut a_nominal_col = DMatrix::zeros(n, NX);
                a_nominal_col
                    .rows_mut(0, NX)
                    .copy_from(&block(&mut rnd, 0.9, 0.1));
                for i in 1..=particles {
                    a_nominal_col
                        .rows_mut(NX * i, NX)
                        .copy_from(&block(&mut rnd, 0.05, 0.05));
                }
                let a_particle = (0..particles).map(|_| block(&mut rnd, 0.85, 0.1)).collect();
                let b = DMatrix::from_fn(n, NU, |i, _| if i == xi { 0.0 } else { rnd() });
                let c = DVector::from_fn(n, |i, _| if i == xi { 0.0 } else { 0.1 * rnd() });
                let mut q_hess = DMatrix::zeros(n, n);
                for i in 0..xi {
                    q_hess[(i, i)] = 0.1 + rnd().abs();
                }
                q_hess[(xi, xi)] = 1.0;
                // Each particle's lateral offset `e^i` (its state 6) meets ξ in a track row.
                for i in 1..=particles {
                    let e = NX * i + 6;
                    let d = 0.1 * rnd().abs();
                    q_hess[(e, e)] += d;
                    q_hess[(xi, xi)] += d;
                    q_hess[(e, xi)] -= d;
                    q_hess[(xi, e)] -= d;
                }
                let q = DVector::from_fn(n, |_, _| rnd());
                let l = Matrix3::from_fn(|i, j| if i == j { 1.0 } else { 0.3 * rnd() });
                let r_hess = l * l.transpose();
                let r = nalgebra::Vector3::from_fn(|_, _| rnd());
                Stage {
                    a_nominal_col,
                    a_particle,
                    b,
                    c,
                    q_hess,
                    q,
                    r_hess,
                    r,
                }
            })
            .collect();
        let q_terminal = DMatrix::from_fn(n, n, |i, j| if i == j { 1.0 } else { 0.0 });
        let q_terminal_lin = DVector::from_fn(n, |_, _| rnd());
        let z0 = DVector::from_fn(n, |_, _| rnd());
        Self {
            particles,
            stages,
            q_terminal,
            q_terminal_lin,
            z0,
        }
    }

    /// `out = A v`.
    fn apply_a(&self, stage: &Stage, v: &DVector<f64>, out: &mut DVector<f64>) {
        out.gemv(1.0, &stage.a_nominal_col, &v.rows(0, NX), 0.0);
        for (i, a) in stage.a_particle.iter().enumerate() {
            let r = NX * (i + 1);
            out.rows_mut(r, NX).gemv(1.0, a, &v.rows(r, NX), 1.0);
        }
        out[self.n() - 1] += v[self.n() - 1];
    }
}

impl Stage {
    /// `out = Aᵀ X` (`X` and `out` with `n` rows), row block by row block of `A`'s blocks.
    fn tr_mul_to<C, S1, S2>(&self, x: &Matrix<f64, Dyn, C, S1>, out: &mut Matrix<f64, Dyn, C, S2>)
    where
        C: Dim,
        S1: Storage<f64, Dyn, C>,
        S2: StorageMut<f64, Dyn, C>,
    {
        out.rows_mut(0, NX)
            .gemm_tr(1.0, &self.a_nominal_col, x, 0.0);
        for (i, a) in self.a_particle.iter().enumerate() {
            let r = NX * (i + 1);
            out.rows_mut(r, NX).gemm_tr(1.0, a, &x.rows(r, NX), 0.0);
        }
        let xi = x.nrows() - 1;
        out.row_mut(xi).copy_from(&x.row(xi));
    }
}

/// Buffers of one backward sweep, allocated once.
struct Riccati {
    /// `P_k` for the stage being processed (starts as `P_N`).
    p: DMatrix<f64>,
    p_lin: DVector<f64>,
    /// `P_{k+1} A_k`.
    pa: DMatrix<f64>,
    /// `A_kᵀ P_{k+1} A_k`.
    apa: DMatrix<f64>,
    /// `P_{k+1} B_k`.
    pb: DMatrix<f64>,
    /// `A_kᵀ P_{k+1} B_k`.
    apb: DMatrix<f64>,
    /// `H⁻¹ (A_kᵀ P_{k+1} B_k)ᵀ` (3 × n).
    h_inv_apbt: DMatrix<f64>,
    h_vec: DVector<f64>,
    tmp: DVector<f64>,
    /// The feedback `u_k = K_k z_k + k_k`.
    gain: Vec<DMatrix<f64>>,
    offset: Vec<nalgebra::Vector3<f64>>,
}

impl Riccati {
    fn new(problem: &Problem) -> Self {
        let n = problem.n();
        let stages = problem.stages.len();
        Self {
            p: DMatrix::zeros(n, n),
            p_lin: DVector::zeros(n),
            pa: DMatrix::zeros(n, n),
            apa: DMatrix::zeros(n, n),
            pb: DMatrix::zeros(n, NU),
            apb: DMatrix::zeros(n, NU),
            h_inv_apbt: DMatrix::zeros(NU, n),
            h_vec: DVector::zeros(n),
            tmp: DVector::zeros(n),
            gain: vec![DMatrix::zeros(NU, n); stages],
            offset: vec![nalgebra::Vector3::zeros(); stages],
        }
    }

    /// One backward sweep: the feedback of every stage. The products use `A_k`'s blocks
    /// (column block 0 dense, the particles' diagonal blocks, `ξ` the identity), so the cost
    /// is that of the dense `P_k`: ≈ 80 n² flops a stage (4 × 16 n² in `P A` and `Aᵀ P A`,
    /// 6 n² each in `P B` and the update, 4 n² in the rest).
    fn backward(&mut self, problem: &Problem) {
        let n = problem.n();
        let xi = n - 1;
        self.p.copy_from(&problem.q_terminal);
        self.p_lin.copy_from(&problem.q_terminal_lin);
        for (k, st) in problem.stages.iter().enumerate().rev() {
            // P A: column block 0 against the dense column, the others block-diagonal.
            self.pa
                .columns_mut(0, NX)
                .gemm(1.0, &self.p, &st.a_nominal_col, 0.0);
            for (i, a) in st.a_particle.iter().enumerate() {
                let c = NX * (i + 1);
                self.pa
                    .columns_mut(c, NX)
                    .gemm(1.0, &self.p.columns(c, NX), a, 0.0);
            }
            self.pa.column_mut(xi).copy_from(&self.p.column(xi));
            st.tr_mul_to(&self.pa, &mut self.apa);
            // P B, then Aᵀ P B and H = R + Bᵀ P B.
            self.pb.gemm(1.0, &self.p, &st.b, 0.0);
            st.tr_mul_to(&self.pb, &mut self.apb);
            let mut h = st.r_hess;
            for i in 0..NU {
                for j in 0..NU {
                    h[(i, j)] += st.b.column(i).dot(&self.pb.column(j));
                }
            }
            let chol = h.cholesky().expect("R + BᵀPB is positive definite");
            // h = P c + p, then the affine term k = −H⁻¹ (r + Bᵀ h).
            self.h_vec.copy_from(&self.p_lin);
            self.h_vec.gemv(1.0, &self.p, &st.c, 1.0);
            let mut rhs = st.r;
            for i in 0..NU {
                rhs[i] += st.b.column(i).dot(&self.h_vec);
            }
            let offset = -chol.solve(&rhs);
            self.h_inv_apbt.tr_copy_from(&self.apb);
            for j in 0..n {
                let col = chol.solve(&nalgebra::Vector3::from_fn(|i, _| self.h_inv_apbt[(i, j)]));
                self.h_inv_apbt.column_mut(j).copy_from(&col);
            }
            self.gain[k].copy_from(&(-&self.h_inv_apbt));
            self.offset[k] = offset;
            // P_k = Q + AᵀPA − AᵀPB H⁻¹ BᵀPA; p_k = q + Aᵀ h + AᵀPB k.
            self.p.copy_from(&st.q_hess);
            self.p += &self.apa;
            self.p.gemm(-1.0, &self.apb, &self.h_inv_apbt, 1.0);
            st.tr_mul_to(&self.h_vec, &mut self.tmp);
            self.p_lin.copy_from(&st.q);
            self.p_lin += &self.tmp;
            self.p_lin.gemv(1.0, &self.apb, &offset, 1.0);
        }
    }

    /// Forward pass from `z_0`: the controls of the sweep's feedback.
    fn forward(&self, problem: &Problem) -> (Vec<nalgebra::Vector3<f64>>, Vec<DVector<f64>>) {
        let mut z = vec![problem.z0.clone()];
        let mut u = Vec::new();
        for (k, st) in problem.stages.iter().enumerate() {
            let uk = &self.gain[k] * &z[k] + DVector::from_column_slice(self.offset[k].as_slice());
            let uk = nalgebra::Vector3::from_column_slice(uk.as_slice());
            let mut next = DVector::zeros(problem.n());
            problem.apply_a(st, &z[k], &mut next);
            next += &st.b * uk + &st.c;
            u.push(uk);
            z.push(next);
        }
        (u, z)
    }
}

/// The gradient of the single-shooting cost `J(u_0, …, u_{N−1})` by the adjoint recursion
/// `λ_N = Q_N z_N + q_N`, `λ_k = Q_k z_k + q_k + A_kᵀ λ_{k+1}`: `∂J/∂u_k = R u_k + r + B_kᵀ λ_{k+1}`.
/// Independent of the Riccati sweep; zero at the optimum.
fn reduced_gradient(
    problem: &Problem,
    u: &[nalgebra::Vector3<f64>],
    z: &[DVector<f64>],
) -> Vec<nalgebra::Vector3<f64>> {
    let n_st = problem.stages.len();
    let mut lambda = &problem.q_terminal * &z[n_st] + &problem.q_terminal_lin;
    let mut grad = vec![nalgebra::Vector3::zeros(); n_st];
    let mut tmp = DVector::zeros(problem.n());
    for k in (0..n_st).rev() {
        let st = &problem.stages[k];
        grad[k] = st.r_hess * u[k] + st.r + st.b.tr_mul(&lambda).fixed_rows::<3>(0).into_owned();
        st.tr_mul_to(&lambda, &mut tmp);
        lambda = &st.q_hess * &z[k] + &st.q + &tmp;
    }
    grad
}

#[test]
fn the_riccati_sweep_solves_the_stacked_lq_problem() {
    for particles in [0, 1, 3] {
        let problem = Problem::new(particles, 8);
        let mut riccati = Riccati::new(&problem);
        riccati.backward(&problem);
        let (u, z) = riccati.forward(&problem);
        let grad = reduced_gradient(&problem, &u, &z);
        let scale = u.iter().map(|v| v.amax()).fold(1.0, f64::max);
        for (k, g) in grad.iter().enumerate() {
            assert!(
                g.amax() <= 1e-9 * scale,
                "M = {particles}, stage {k}: reduced gradient {g:?}"
            );
        }
        // Not a vacuous zero: a perturbed control has a nonzero gradient.
        let mut u_off = u.clone();
        u_off[2][1] += 1e-3;
        let mut z_off = vec![problem.z0.clone()];
        for (k, st) in problem.stages.iter().enumerate() {
            let mut next = DVector::zeros(problem.n());
            problem.apply_a(st, &z_off[k], &mut next);
            next += &st.b * u_off[k] + &st.c;
            z_off.push(next);
        }
        let grad_off = reduced_gradient(&problem, &u_off, &z_off);
        assert!(grad_off[2].amax() > 1e-6, "M = {particles}");
    }
}

/// Time of one backward sweep at the risk-averse sizes (N = 32), against its flop count.
#[test]
#[ignore]
fn riccati_sweep_throughput() {
    for particles in [0, 1, 10, 100] {
        let problem = Problem::new(particles, 32);
        let mut riccati = Riccati::new(&problem);
        let n = problem.n() as f64;
        let flops = 32.0 * 80.0 * n * n;
        let reps = if particles >= 100 { 5 } else { 50 };
        riccati.backward(&problem);
        let t = std::time::Instant::now();
        for _ in 0..reps {
            riccati.backward(&problem);
        }
        let dt = t.elapsed().as_secs_f64() / reps as f64;
        assert!(riccati.p.iter().all(|v| v.is_finite()));
        println!(
            "M = {particles:3} (n = {n}): {:.3} ms per sweep, {:.1} Mflop, {:.1} Gflop/s",
            dt * 1e3,
            flops * 1e-6,
            flops / dt * 1e-9
        );
    }
}
