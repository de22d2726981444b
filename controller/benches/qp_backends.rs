//! Solve times of the QP backends on real MPC QPs at N = 32, M = 0, 1, 10, 100 particles.
//!
//! `cargo bench -p controller --bench qp_backends` (add `-- --quick` for fewer solves).
//!
//! The QPs are those of a risk-averse real-time iteration (driven by the condensed backend)
//! along the shipped racing line, with the car pushed laterally on a slow sine, and particles
//! under the paper's sample tire parameters (cycled and perturbed for M > 10) with a simple
//! constant feedback gain on `e` and `Δφ` (so the particle blocks `Bn`, `Dn` are nonzero, as
//! with the LQR gains). Each backend solves the whole sequence several times; the table gives
//! p50 / p99 / max wall time per solve on one core, and the mean iteration count.
//!
//! It also prints the condensed backend's flop count per solve (condensing + per-iteration
//! normal matrix and factorization, from the dimensions) against its measured time.

use std::time::Instant;

use controller::ocp::{Gain, Iterate, Ocp, Scaling};
use controller::qp::clarabel::{ClarabelBackend, ClarabelSettings};
use controller::qp::condensed_ipm::{CondensedIpm, CondensedIpmSettings};
use controller::qp::{MpcQp, QpBackend, QpDims, QpSolution, kkt};
use controller::reference::ReferenceFile;
use controller::rti::Rti;
use controller::settings::MpcSettings;
use controller::sqp::SqpSettings;
use model::vehicle::ix;
use model::{NU, NX, TireParams, TireSets, VehicleConfig};

/// `m` particle parameter sets: the paper's ten, then perturbed copies.
fn particles(m: usize) -> Vec<TireParams> {
    let mpc = TireSets::builtin().mpc;
    (0..m)
        .map(|i| {
            let t = mpc[i % mpc.len()];
            let f = 1.0 + 0.02 * ((i / mpc.len()) as f64) * if i % 2 == 0 { 1.0 } else { -1.0 };
            TireParams::new(t.mu_f * f, t.mu_r * f, t.c_f, t.c_r)
        })
        .collect()
}

/// The QPs of `ticks` real-time iterations with `m` particles.
fn real_qps(m: usize, ticks: usize) -> Vec<MpcQp> {
    let veh = VehicleConfig::builtin();
    let settings = MpcSettings::default();
    let mut theta = vec![TireSets::builtin().nominal];
    theta.extend(particles(m));
    let mut ocp = Ocp::new(
        veh.chassis,
        veh.limits,
        theta,
        settings.ocp(),
        Scaling::default(),
    )
    .expect("ocp");
    let mut gain = Gain::zeros();
    gain[(0, ix::E)] = 0.05;
    gain[(0, ix::D_PHI)] = 0.5;
    for i in 1..=m {
        for k in 0..=settings.horizon {
            ocp.set_gain(i, k, &gain);
        }
    }
    let reference = ReferenceFile::builtin()
        .reference("builtin", settings.planning_margin_m)
        .expect("reference");
    let mut lin = ocp.clone();
    let d = *ocp.dims();
    let mut rti: Rti<CondensedIpm> = Rti::new(
        ocp,
        reference.clone(),
        &CondensedIpmSettings::default(),
        SqpSettings::default(),
    )
    .expect("rti");
    let mut it = Iterate::new(&d);
    let mut out = Vec::with_capacity(ticks);
    let mut s = 40.0;
    for tick in 0..ticks + 5 {
        let mut x = reference.at(s).x;
        x[ix::T] = s;
        x[ix::E] += 0.5 * (tick as f64 * 0.2).sin();
        rti.tick(&x);
        s += 0.5;
        if tick >= 5 {
            it.copy_from(rti.iterate());
            let mut qp = MpcQp::new(d).expect("qp");
            lin.linearize(&it, &reference, &mut qp);
            out.push(qp);
        }
    }
    out
}

struct Stats {
    p50: f64,
    p99: f64,
    max: f64,
    iterations: f64,
    unusable: usize,
    worst_kkt: f64,
}

/// Time `repeats` passes of `backend` over `qps` (in order, as the real-time loop would).
fn run<B: QpBackend>(backend: &mut B, qps: &[MpcQp], repeats: usize) -> Stats {
    let d = qps[0].dims;
    let mut sol = QpSolution::new(&d);
    backend.solve(&qps[0], &mut sol); // warm caches
    let mut times = Vec::with_capacity(qps.len() * repeats);
    let (mut iters, mut unusable, mut worst_kkt) = (0u64, 0, 0f64);
    for _ in 0..repeats {
        for qp in qps {
            let t = Instant::now();
            let status = backend.solve(qp, &mut sol);
            times.push(t.elapsed().as_secs_f64() * 1e3);
            iters += u64::from(sol.iterations);
            if status.is_usable() {
                worst_kkt = worst_kkt.max(kkt::relative_residuals(qp, &sol).max());
            } else {
                unusable += 1;
            }
        }
    }
    times.sort_by(f64::total_cmp);
    let q = |p: f64| times[((times.len() - 1) as f64 * p).round() as usize];
    Stats {
        p50: q(0.5),
        p99: q(0.99),
        max: times[times.len() - 1],
        iterations: iters as f64 / times.len() as f64,
        unusable,
        worst_kkt,
    }
}

/// Flops of one condensed solve: `(condensing, per iteration)` (multiply–add = 2 flops),
/// counting only the dense kernels, with the staircase savings.
fn flops(d: &QpDims) -> (f64, f64) {
    let (n, m, nr) = (d.horizon as f64, d.particles as f64, d.node_rows as f64);
    let (nx, nu) = (NX as f64, NU as f64);
    // Σ_k (3k)^p for the staircase sums
    let s1: f64 = (1..=d.horizon).map(|k| nu * k as f64).sum();
    let s2: f64 = (1..=d.horizon).map(|k| (nu * k as f64).powi(2)).sum();
    // S_{k+1}ᵀ = S_kᵀPᵀ (+ S̄_kᵀQ'ᵀ for a particle), then the chain's staircase Gram
    // Σ_k 8 · (3k)² / 2 multiply–adds
    let chain = |products: f64| 2.0 * nx * nx * s1 * products + nx * s2;
    let condensing = chain(1.0) + m * chain(2.0);
    let nz = nu * n + if d.particles > 0 { 1.0 } else { 0.0 };
    let gram = (nr + m) * s2 + m * nz * nz; // CVaR/node rows + the v_i columns (lower half)
    let cholesky = nz * nz * nz / 3.0;
    let passes = 8.0 * 2.0 * (nr + m) * s1; // ~8 staircase passes (G, Gᵀ) per iteration
    (condensing, gram + cholesky + passes)
}

fn main() {
    let quick = std::env::args().any(|a| a == "--quick");
    let ticks = if quick { 20 } else { 60 };
    println!(
        "{:>4} {:>14} {:>8} {:>8} {:>8} {:>6} {:>9} {:>9}",
        "M", "backend", "p50 ms", "p99 ms", "max ms", "iter", "unusable", "worst kkt"
    );
    for m in [0, 1, 10, 100] {
        let qps = real_qps(m, if m == 100 { ticks / 2 } else { ticks });
        let d = qps[0].dims;
        let row = |name: &str, s: &Stats| {
            println!(
                "{m:>4} {name:>14} {:>8.3} {:>8.3} {:>8.3} {:>6.1} {:>9} {:>9.1e}",
                s.p50, s.p99, s.max, s.iterations, s.unusable, s.worst_kkt
            );
        };
        let repeats = if quick {
            2
        } else if m == 100 {
            5
        } else {
            20
        };
        let mut cold = CondensedIpm::setup(&d, &CondensedIpmSettings::default()).unwrap();
        let s_cold = run(&mut cold, &qps, repeats);
        row("condensed", &s_cold);
        let warm_settings = CondensedIpmSettings {
            warm_start: true,
            ..CondensedIpmSettings::default()
        };
        let mut warm = CondensedIpm::setup(&d, &warm_settings).unwrap();
        row("condensed-warm", &run(&mut warm, &qps, repeats));
        let mut cl = ClarabelBackend::setup(&d, &ClarabelSettings::default()).unwrap();
        let cl_qps = if m == 100 {
            &qps[..qps.len().min(4)]
        } else {
            &qps[..]
        };
        row("clarabel", &run(&mut cl, cl_qps, 1));
        let (fc, fi) = flops(&d);
        let total = fc + s_cold.iterations * fi;
        println!(
            "{m:>4} flops: condensing {:.2} M, per iteration {:.2} M, per solve {:.1} M \
             → {:.1} GFLOP/s at p50",
            fc * 1e-6,
            fi * 1e-6,
            total * 1e-6,
            total / (s_cold.p50 * 1e-3) * 1e-9
        );
    }
}
