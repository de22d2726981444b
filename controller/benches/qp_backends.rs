//! Solve times of the QP backends on real MPC QPs at N = 32, M = 0, 1, 10, 100 particles, and
//! the nominal real-time tick on the condensed backend.
//!
//! `cargo bench -p controller --bench qp_backends` (`-- --quick` for fewer solves, `-- --ticks`
//! for the nominal tick only).
//!
//! The QPs are those of a risk-averse real-time iteration along the shipped racing line
//! (`tests/real_qps`): the car advances 0.5 m per tick, pushed laterally on a slow sine, the
//! particles under the paper's sample tire parameters (cycled and perturbed beyond ten) with a
//! constant feedback gain, so their `Bn`, `Dn` blocks are nonzero as with the LQR gains. Each
//! backend solves the sequence in order (as the loop would, so the warm start sees the
//! previous QP), several times over; the table gives p50 / p99 / max wall time per solve on one
//! core, the mean iterations, and the worst scale-aware KKT residual.
//!
//! For the condensed backend it also prints the stage split and the flop count per solve
//! (condensing + per-iteration normal matrix, factorization and row passes, from the
//! dimensions) against the measured time.

#[path = "../tests/real_qps/mod.rs"]
mod real_qps;

use std::time::Instant;

use controller::qp::clarabel::{ClarabelBackend, ClarabelSettings};
use controller::qp::condensed_ipm::{CondensedIpm, CondensedIpmSettings};
use controller::qp::{MpcQp, QpBackend, QpDims, QpSolution, kkt};
use controller::rti::Rti;
use controller::sqp::SqpSettings;
use model::vehicle::ix;
use model::{NU, NX};

struct Stats {
    p50: f64,
    p99: f64,
    max: f64,
    iterations: f64,
    unusable: usize,
    worst_kkt: f64,
}

fn percentiles(mut times: Vec<f64>) -> (f64, f64, f64) {
    times.sort_by(f64::total_cmp);
    let q = |p: f64| times[((times.len() - 1) as f64 * p).round() as usize];
    (q(0.5), q(0.99), times[times.len() - 1])
}

/// Time `repeats` in-order passes of `backend` over `qps` [ms per solve].
fn run<B: QpBackend>(
    backend: &mut B,
    qps: &[MpcQp],
    repeats: usize,
    mut after: impl FnMut(&B),
) -> Stats {
    let d = qps[0].dims;
    let mut sol = QpSolution::new(&d);
    backend.solve(&qps[0], &mut sol); // warm the caches
    let mut times = Vec::with_capacity(qps.len() * repeats);
    let (mut iters, mut unusable, mut worst_kkt) = (0u64, 0, 0f64);
    for _ in 0..repeats {
        for qp in qps {
            let t = Instant::now();
            let status = backend.solve(qp, &mut sol);
            times.push(t.elapsed().as_secs_f64() * 1e3);
            after(backend);
            iters += u64::from(sol.iterations);
            if status.is_usable() {
                worst_kkt = worst_kkt.max(kkt::relative_residuals(qp, &sol).max());
            } else {
                unusable += 1;
            }
        }
    }
    let n = times.len() as f64;
    let (p50, p99, max) = percentiles(times);
    Stats {
        p50,
        p99,
        max,
        iterations: iters as f64 / n,
        unusable,
        worst_kkt,
    }
}

/// Flops of one condensed solve: `(condensing, per iteration)`, a multiply–add counted as 2,
/// with the staircase savings (only the dense kernels and the row passes).
fn flops(d: &QpDims) -> (f64, f64) {
    let (n, m, nr) = (d.horizon as f64, d.particles as f64, d.node_rows as f64);
    let (nx, nu) = (NX as f64, NU as f64);
    let s1: f64 = (1..=d.horizon).map(|k| nu * k as f64).sum(); // Σ_k 3k
    let s2: f64 = (1..=d.horizon).map(|k| (nu * k as f64).powi(2)).sum(); // Σ_k (3k)²
    // S_{k+1}ᵀ = S_kᵀPᵀ (+ S̄_kᵀQ'ᵀ for a particle), then the chain's staircase Gram
    // Σ_k 8·(3k)²/2 multiply–adds
    let chain = |products: f64| 2.0 * nx * nx * s1 * products + nx * s2;
    let condensing = chain(1.0) + m * chain(2.0);
    let nz = nu * n + if d.particles > 0 { 1.0 } else { 0.0 };
    let gram = (nr + m) * s2 + m * nz * nz; // node and CVaR rows, the v_i columns (lower half)
    let cholesky = nz * nz * nz / 3.0;
    let passes = 8.0 * 2.0 * (nr + m) * s1; // ≈ 8 passes over the rows (G, Gᵀ) per iteration
    (condensing, gram + cholesky + passes)
}

/// The nominal real-time tick (linearize, solve, line search) on the condensed backend.
fn nominal_ticks(ticks: usize) {
    let (ocp, reference) = real_qps::ocp(0, false);
    let mut rti: Rti<CondensedIpm> = Rti::new(
        ocp,
        reference.clone(),
        &CondensedIpmSettings::default(),
        SqpSettings::default(),
    )
    .expect("rti");
    let mut s = 10.0;
    let state = |s: f64| {
        let mut x = reference.at(s).x;
        x[ix::T] = s;
        x
    };
    for _ in 0..50 {
        rti.tick(&state(s));
        s += 0.25;
    }
    let (mut total, mut solve, mut iters) = (Vec::new(), Vec::new(), Vec::new());
    for _ in 0..ticks {
        let p = rti.tick(&state(s));
        total.push(p.tick_ns as f64 * 1e-6);
        solve.push(p.times.solve_ns as f64 * 1e-6);
        iters.push(f64::from(p.qp_iterations));
        s += 0.25; // 25 m/s at 100 Hz
    }
    let (t50, t99, tmax) = percentiles(total);
    let (q50, q99, qmax) = percentiles(solve);
    let (i50, i99, imax) = percentiles(iters);
    println!(
        "nominal RTI tick on the condensed backend ({ticks} ticks): tick p50 {t50:.3} p99 {t99:.3} \
         max {tmax:.3} ms; of which QP p50 {q50:.3} p99 {q99:.3} max {qmax:.3} ms \
         (QP iterations p50 {i50} p99 {i99} max {imax})"
    );
}

fn main() {
    let quick = std::env::args().any(|a| a == "--quick");
    if std::env::args().any(|a| a == "--ticks") {
        nominal_ticks(2000);
        return;
    }
    let ticks = if quick { 20 } else { 60 };
    println!(
        "{:>4} {:>15} {:>9} {:>9} {:>9} {:>6} {:>8} {:>9}",
        "M", "backend", "p50 ms", "p99 ms", "max ms", "iter", "unusable", "worst kkt"
    );
    for m in [0, 1, 10, 100] {
        let qps = real_qps::sequence(m, if m == 100 { ticks / 2 } else { ticks }, true);
        let d = qps[0].dims;
        let row = |name: &str, s: &Stats| {
            println!(
                "{m:>4} {name:>15} {:>9.3} {:>9.3} {:>9.3} {:>6.1} {:>8} {:>9.1e}",
                s.p50, s.p99, s.max, s.iterations, s.unusable, s.worst_kkt
            );
        };
        let repeats = if quick {
            2
        } else if m == 100 {
            6
        } else {
            20
        };
        let mut warm = CondensedIpm::setup(&d, &CondensedIpmSettings::default()).unwrap();
        let mut split = [0u64; 3];
        let s_warm = run(&mut warm, &qps, repeats, |b| {
            let t = b.times();
            split[0] += t.condense_ns;
            split[1] += t.ipm_ns;
            split[2] += t.recover_ns;
        });
        row("condensed", &s_warm);
        let cold_settings = CondensedIpmSettings {
            warm_start: false,
            ..CondensedIpmSettings::default()
        };
        let mut cold = CondensedIpm::setup(&d, &cold_settings).unwrap();
        row("condensed-cold", &run(&mut cold, &qps, repeats, |_| {}));
        let mut cl = ClarabelBackend::setup(&d, &ClarabelSettings::default()).unwrap();
        let cl_qps = if m == 100 {
            &qps[..qps.len().min(4)]
        } else {
            &qps[..]
        };
        row("clarabel", &run(&mut cl, cl_qps, 1, |_| {}));
        let solves = (qps.len() * repeats) as f64;
        let ms = |ns: u64| ns as f64 * 1e-6 / solves;
        let (fc, fi) = flops(&d);
        let total = fc + s_warm.iterations * fi;
        println!(
            "{m:>4} condensed (warm) mean split: condense {:.3}, ipm {:.3}, recover {:.3} ms; \
             flops: condensing {:.2} M, per iteration {:.2} M, per solve {:.1} M \
             → {:.1} GFLOP/s at p50",
            ms(split[0]),
            ms(split[1]),
            ms(split[2]),
            fc * 1e-6,
            fi * 1e-6,
            total * 1e-6,
            total / (s_warm.p50 * 1e-3) * 1e-9
        );
    }
    nominal_ticks(if quick { 200 } else { 2000 });
}
