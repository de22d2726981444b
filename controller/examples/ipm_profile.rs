//! Profiling driver: solve one M-particle real-ish QP repeatedly (perf record this).
#[path = "../tests/qp_support/mod.rs"]
mod qp_support;
use controller::qp::condensed_ipm::{CondensedIpm, CondensedIpmSettings};
use controller::qp::{InitialNode, QpBackend, QpDims, QpSolution};
use qp_support::{Shape, random_qp, rng};
use std::time::Instant;

fn main() {
    let m: usize = std::env::args().nth(1).map_or(10, |a| a.parse().unwrap());
    let reps: usize = std::env::args().nth(2).map_or(200, |a| a.parse().unwrap());
    let d = QpDims {
        horizon: 32,
        particles: m,
        node_rows: 1,
        initial: InitialNode::Fixed,
    };
    let (qp, _) = random_qp(&mut rng(5), d, &Shape::default());
    let mut b = CondensedIpm::setup(&d, &CondensedIpmSettings::default()).unwrap();
    let mut sol = QpSolution::new(&d);
    let t = Instant::now();
    let mut it = 0;
    for _ in 0..reps {
        let s = b.solve(&qp, &mut sol);
        assert!(s.is_usable(), "{s:?}");
        it += sol.iterations;
    }
    let el = t.elapsed().as_secs_f64() / reps as f64 * 1e3;
    println!(
        "M={m}: {el:.3} ms per solve, {:.1} iterations",
        it as f64 / reps as f64
    );
}
