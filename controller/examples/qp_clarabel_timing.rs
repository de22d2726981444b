//! Solve time and iterations of the clarabel backend at N = 32, for M = 0 and M = 10.
//!
//! Run in release: `cargo run --release -p controller --example qp_clarabel_timing`.
//! Two data sets per size: "random" (well-conditioned, unit Hessians) and "near-LP" (the
//! Gauss–Newton case of DESIGN.md §4: a 1e-3 proximal Hessian, cost mostly on `t_N`, bounds
//! biting). Also solves the near-LP data with a fresh clarabel solver that equilibrates on the
//! real data, to show what the backend's fixed (equilibration-off) setup costs or saves.

#[path = "../tests/qp_support/mod.rs"]
mod qp_support;

use std::time::Instant;

use clarabel::solver::{DefaultSettingsBuilder, DefaultSolver, IPSolver, SupportedConeT};
use controller::qp::clarabel::{ClarabelBackend, ClarabelSettings};
use controller::qp::{InitialNode, MpcQp, QpBackend, QpDims, QpSolution, VecU, VecX, kkt};
use model::vehicle::ix;
use qp_support::{Shape, random_qp, rng};

const N: usize = 32;
const NODE_ROWS: usize = 3; // track bound and the two adhesion rows
const PROBLEMS: u64 = 20;
const REPEATS: usize = 5;

/// Turn a random feasible QP into the near-LP shape of the real MPC.
fn near_lp(qp: &mut MpcQp, seed: u64) {
    let mut r = rng(seed ^ 0x5eed);
    use rand::RngExt;
    let n = qp.dims.horizon;
    for (idx, (h, g)) in qp.hx.iter_mut().zip(qp.gx.iter_mut()).enumerate() {
        *h = VecX::repeat(1e-3);
        *g = VecX::from_fn(|_, _| r.random_range(-1e-3..1e-3));
        if idx % (n + 1) == n {
            g[ix::T] = 1.0; // t_N of every chain (the expected lap time)
        }
    }
    for (h, g) in qp.hu.iter_mut().zip(qp.gu.iter_mut()) {
        *h = VecU::repeat(1e-3);
        *g = VecU::from_fn(|_, _| r.random_range(-1e-3..1e-3));
    }
    qp.hu_next.iter_mut().for_each(|h| *h = VecU::zeros());
    if qp.cvar.is_some() {
        qp.h_xi = 1e-3;
        qp.g_xi = 0.0;
        qp.h_y = 1e-3;
        qp.g_y.iter_mut().for_each(|g| *g = 0.0);
    }
}

fn stats(mut v: Vec<f64>) -> (f64, f64, f64) {
    v.sort_by(f64::total_cmp);
    let mean = v.iter().sum::<f64>() / v.len() as f64;
    (v[v.len() / 2], mean, v[v.len() - 1])
}

fn main() {
    for m in [0, 10] {
        let d = QpDims {
            horizon: N,
            particles: m,
            node_rows: NODE_ROWS,
            initial: InitialNode::Fixed,
        };
        let t0 = Instant::now();
        let mut b = ClarabelBackend::setup(&d, &ClarabelSettings::default()).expect("setup");
        let setup_ms = t0.elapsed().as_secs_f64() * 1e3;
        let (nv, nr, nnz_p, nnz_a) = b.sizes();
        let ls = &b.solver().info.linsolver;
        println!(
            "M = {m:2}, N = {N}: {nv} variables, {nr} rows, nnz P {nnz_p}, A {nnz_a}; \
             KKT nnz {} → L nnz {} ({}); setup {setup_ms:.1} ms",
            ls.nnzA, ls.nnzL, ls.name
        );
        for flavour in ["random", "near-LP"] {
            let qps: Vec<MpcQp> = (0..PROBLEMS)
                .map(|s| {
                    let shape = Shape {
                        coupling: 0.1,
                        ..Shape::default()
                    };
                    let (mut qp, _) = random_qp(&mut rng(s), d, &shape);
                    if flavour == "near-LP" {
                        near_lp(&mut qp, s);
                    }
                    qp
                })
                .collect();
            let mut sol = QpSolution::new(&d);
            let (mut times, mut iters, mut worst) = (Vec::new(), Vec::new(), 0f64);
            let mut unusable = 0;
            for qp in &qps {
                for _ in 0..REPEATS {
                    let t = Instant::now();
                    let status = b.solve(qp, &mut sol);
                    times.push(t.elapsed().as_secs_f64() * 1e3);
                    iters.push(f64::from(sol.iterations));
                    if status.is_usable() {
                        worst = worst.max(kkt::relative_residuals(qp, &sol).max());
                    } else {
                        unusable += 1;
                    }
                }
            }
            if let Some(t) = &b.solver().timers {
                println!("  {flavour} clarabel timers of the last solve:");
                t.print();
            }
            let (t_med, t_mean, t_max) = stats(times);
            let (i_med, i_mean, i_max) = stats(iters);
            println!(
                "  {flavour:8} solve ms: median {t_med:.2}, mean {t_mean:.2}, max {t_max:.2}; \
                 iterations: median {i_med}, mean {i_mean:.1}, max {i_max}; \
                 worst relative KKT {worst:.1e}; unusable {unusable}"
            );

            // the same data through a fresh, equilibrating clarabel solver
            let mut eq_iters = Vec::new();
            let mut eq_times = Vec::new();
            for qp in &qps {
                b.solve(qp, &mut sol);
                let data = &b.solver().data;
                let settings = DefaultSettingsBuilder::default()
                    .verbose(false)
                    .presolve_enable(false)
                    .direct_solve_method("qdldl".to_string())
                    .build()
                    .unwrap();
                let cones = [
                    SupportedConeT::ZeroConeT(nr - count_ineq(data.cones.as_slice())),
                    SupportedConeT::NonnegativeConeT(count_ineq(data.cones.as_slice())),
                ];
                let mut fresh =
                    DefaultSolver::new(&data.P, &data.q, &data.A, &data.b, &cones, settings)
                        .unwrap();
                let t = Instant::now();
                fresh.solve();
                eq_times.push(t.elapsed().as_secs_f64() * 1e3);
                eq_iters.push(f64::from(fresh.solution.iterations));
            }
            let (_, t_mean, _) = stats(eq_times);
            let (i_med, i_mean, i_max) = stats(eq_iters);
            println!(
                "  {flavour:8} (fresh solver, equilibrated) solve ms mean {t_mean:.2}; \
                 iterations median {i_med}, mean {i_mean:.1}, max {i_max}"
            );
        }
    }
}

fn count_ineq(cones: &[SupportedConeT<f64>]) -> usize {
    cones
        .iter()
        .map(|c| match c {
            SupportedConeT::NonnegativeConeT(n) => *n,
            _ => 0,
        })
        .sum()
}
