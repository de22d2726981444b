#[path = "../tests/qp_support/mod.rs"]
mod qp_support;
use controller::qp::clarabel::{ClarabelBackend, ClarabelSettings};
use controller::qp::condensed_ipm::{CondensedIpm, CondensedIpmSettings};
use controller::qp::{InitialNode, QpBackend, QpDims, QpSolution, kkt};
use qp_support::{Shape, random_qp, rng};

fn primal_diff(a: &QpSolution, b: &QpSolution) -> f64 {
    let mut diff = 0f64;
    let mut mag = 0f64;
    let mut v = |x: &[f64], y: &[f64]| {
        for (p, q) in x.iter().zip(y) {
            diff = diff.max((p - q).abs());
            mag = mag.max(q.abs());
        }
    };
    for (x, y) in a.dx.iter().zip(&b.dx) {
        v(x.as_slice(), y.as_slice());
    }
    for (x, y) in a.du.iter().zip(&b.du) {
        v(x.as_slice(), y.as_slice());
    }
    v(&a.d_y, &b.d_y);
    v(&[a.d_xi, a.d_sigma], &[b.d_xi, b.d_sigma]);
    v(&a.d_node_slack, &b.d_node_slack);
    diff / (1.0 + mag)
}

fn main() {
    let tol: f64 = std::env::args().nth(1).map_or(1e-8, |a| a.parse().unwrap());
    let tight = ClarabelSettings {
        tol_gap_abs: 1e-12,
        tol_gap_rel: 1e-12,
        tol_feas: 1e-12,
        ..Default::default()
    };
    let ours_set = CondensedIpmSettings {
        tol_gap_abs: tol,
        tol_gap_rel: tol,
        tol_feas: tol,
        ..Default::default()
    };
    let mut seed = 1000;
    let (mut wo, mut wc, mut wob, mut wcb) = (0f64, 0f64, 0f64, 0f64);
    let mut it = (0, 0, 0);
    for m in [0, 1, 3, 10] {
        for n in [3, 4, 7, 12, 20, 32] {
            for node_rows in [0, 2] {
                let d = QpDims {
                    horizon: n,
                    particles: m,
                    node_rows,
                    initial: InitialNode::Fixed,
                };
                for shape in [
                    Shape::default(),
                    Shape {
                        p_infinite: 0.6,
                        margin: 3.0,
                        gradient: 0.3,
                        ..Shape::default()
                    },
                ] {
                    seed += 1;
                    let (qp, _) = random_qp(&mut rng(seed), d, &shape);
                    let mut r = QpSolution::new(&d);
                    let mut o = QpSolution::new(&d);
                    let mut c = QpSolution::new(&d);
                    let sr = ClarabelBackend::setup(&d, &tight)
                        .unwrap()
                        .solve(&qp, &mut r);
                    let so = CondensedIpm::setup(&d, &ours_set)
                        .unwrap()
                        .solve(&qp, &mut o);
                    let sc = ClarabelBackend::setup(&d, &ClarabelSettings::default())
                        .unwrap()
                        .solve(&qp, &mut c);
                    let (eo, ec) = (primal_diff(&o, &r), primal_diff(&c, &r));
                    let (bo, bc) = (
                        (o.objective - r.objective).abs() / (1.0 + r.objective.abs()),
                        (c.objective - r.objective).abs() / (1.0 + r.objective.abs()),
                    );
                    it.0 += o.iterations;
                    it.1 += c.iterations;
                    it.2 += 1;
                    if eo > 1e-7 || ec > 1e-7 || bo > 3e-9 || format!("{so:?}") != format!("{sr:?}")
                    {
                        println!(
                            "seed {seed} m {m} n {n} nr {node_rows}: {so:?}/{sc:?}/{sr:?} ours {eo:.1e} obj {bo:.1e} (it {}) clarabel {ec:.1e} obj {bc:.1e} (it {}) kkt ours {:.1e}",
                            o.iterations,
                            c.iterations,
                            kkt::relative_residuals(&qp, &o).max()
                        );
                    }
                    wo = wo.max(eo);
                    wc = wc.max(ec);
                    wob = wob.max(bo);
                    wcb = wcb.max(bc);
                }
            }
        }
    }
    println!(
        "worst primal: ours {wo:.2e} clarabel {wc:.2e}; objective ours {wob:.2e} clarabel {wcb:.2e}; iterations ours {} clarabel {} over {}",
        it.0, it.1, it.2
    );
}
