//! Profiling driver: solve one random M-particle QP (N = 32) repeatedly; `perf record` this.
//! `cargo run --release -p controller --example ipm_profile -- M REPEATS` (`CC=k` sets the
//! number of centrality correctors, `TOL=t` the residual and gap tolerances).

#[path = "../tests/qp_support/mod.rs"]
mod qp_support;
#[path = "../tests/real_qps/mod.rs"]
mod real_qps;

use std::time::Instant;

use controller::qp::condensed_ipm::{CondensedIpm, CondensedIpmSettings, Isa};
use controller::qp::{InitialNode, QpBackend, QpDims, QpSolution};
use qp_support::{Shape, random_qp, rng};

fn main() {
    let m: usize = std::env::args().nth(1).map_or(10, |a| a.parse().unwrap());
    let reps: usize = std::env::args().nth(2).map_or(200, |a| a.parse().unwrap());
    let d = QpDims {
        horizon: 32,
        particles: m,
        node_rows: 1,
        initial: InitialNode::Fixed,
    };
    let real = std::env::var("REAL").is_ok();
    let qps = if real {
        real_qps::sequence(m, 20, true)
    } else {
        vec![random_qp(&mut rng(5), d, &Shape::default()).0]
    };
    let warm = std::env::var("WARM").is_ok();
    let cc: u32 = std::env::var("CC").ok().map_or(4, |v| v.parse().unwrap());
    let isa = match std::env::var("ISA").as_deref() {
        Ok("portable") => Some(Isa::Portable),
        Ok("avx2") => Some(Isa::Avx2Fma),
        Ok("avx512") => Some(Isa::Avx512),
        _ => None,
    };
    let set = CondensedIpmSettings {
        centrality_correctors: cc,
        centrality_correctors_nominal: cc,
        isa,
        warm_start: warm,
        warm_start_floor: std::env::var("FLOOR")
            .ok()
            .map_or(1e-2, |v| v.parse().unwrap()),
        ..Default::default()
    };
    let tol: f64 = std::env::var("TOL")
        .ok()
        .map_or(set.tol_feas, |v| v.parse().unwrap());
    let set = CondensedIpmSettings {
        tol_feas: tol,
        tol_gap_abs: tol,
        tol_gap_rel: tol,
        ..set
    };
    let mut b = CondensedIpm::setup(&d, &set).unwrap();
    let mut sol = QpSolution::new(&d);
    let (mut it, mut tt, mut st) = (0, [0u64; 3], [0u32; 3]);
    let t = Instant::now();
    for j in 0..reps {
        let s = b.solve(&qps[j % qps.len()], &mut sol);
        assert!(s.is_usable(), "{s:?}");
        it += sol.iterations;
        let t = b.times();
        tt[0] += t.condense_ns;
        tt[1] += t.ipm_ns;
        tt[2] += t.recover_ns;
        let x = b.stats();
        st[0] += x.correctors;
        st[1] += x.stiff_iterations;
        st[2] += x.refinements;
    }
    let per = |ns: u64| ns as f64 / reps as f64 * 1e-6;
    println!(
        "M={m}: {:.3} ms per solve ({:.1} iterations): condense {:.3}, ipm {:.3}, recover {:.3} ms",
        t.elapsed().as_secs_f64() / reps as f64 * 1e3,
        it as f64 / reps as f64,
        per(tt[0]),
        per(tt[1]),
        per(tt[2])
    );
    let r = reps as f64;
    println!(
        "  per solve: {:.1} correctors, {:.1} stiff iterations, {:.1} refinements",
        f64::from(st[0]) / r,
        f64::from(st[1]) / r,
        f64::from(st[2]) / r
    );
}
