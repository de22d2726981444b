#[path = "../tests/qp_support/mod.rs"]
mod qp_support;
use controller::qp::clarabel::{ClarabelBackend, ClarabelSettings};
use controller::qp::condensed_ipm::{CondensedIpm, CondensedIpmSettings};
use controller::qp::{InitialNode, QpBackend, QpDims, QpSolution, kkt};
use model::vehicle::ix;
use qp_support::{Shape, random_qp, rng};

fn main() {
    let args: Vec<usize> = std::env::args()
        .skip(1)
        .map(|a| a.parse().unwrap())
        .collect();
    let (n, m, nr, seed, pull) = (args[0], args[1], args[2], args[3] as u64, args[4] as f64);
    let d = QpDims {
        horizon: n,
        particles: m,
        node_rows: nr,
        initial: InitialNode::Fixed,
    };
    let (mut qp, _) = random_qp(&mut rng(seed), d, &Shape::default());
    if pull != 0.0 {
        for i in 1..=m {
            for k in 1..=n {
                qp.gx[d.node(i, k)][ix::E] = pull;
            }
        }
    }
    let mut a = QpSolution::new(&d);
    let mut b = QpSolution::new(&d);
    let sa = CondensedIpm::setup(&d, &CondensedIpmSettings::default())
        .unwrap()
        .solve(&qp, &mut a);
    let sb = ClarabelBackend::setup(&d, &ClarabelSettings::default())
        .unwrap()
        .solve(&qp, &mut b);
    println!(
        "ours {sa:?} it {} obj {}  clarabel {sb:?} it {} obj {}",
        a.iterations, a.objective, b.iterations, b.objective
    );
    println!("ours kkt {:?}", kkt::residuals(&qp, &a));
    println!("clar kkt {:?}", kkt::residuals(&qp, &b));
    println!("xi {} {} y {:?} {:?}", a.d_xi, b.d_xi, a.d_y, b.d_y);
    println!(
        "mu_sum {} {} mu_y {:?} {:?}",
        a.mu_sum, b.mu_sum, a.mu_y, b.mu_y
    );
    let du: f64 =
        a.du.iter()
            .zip(&b.du)
            .map(|(x, y)| (x - y).amax())
            .fold(0.0, f64::max);
    let dx: f64 =
        a.dx.iter()
            .zip(&b.dx)
            .map(|(x, y)| (x - y).amax())
            .fold(0.0, f64::max);

    println!("du diff {du:e} dx diff {dx:e}");
}
#[allow(dead_code)]
fn risk_stationarity(qp: &controller::qp::MpcQp, s: &QpSolution) {
    let cv = qp.cvar.as_ref().unwrap();
    let d = qp.dims;
    let mut gxi = qp.h_xi * s.d_xi + qp.g_xi + cv.m_alpha * s.mu_sum;
    for i in 1..=d.particles {
        let mut gy = qp.h_y * s.d_y[i - 1] + qp.g_y[i - 1] + s.mu_sum - s.mu_y[i - 1];
        for k in 1..=d.horizon {
            let c = d.cvar(i, k);
            gxi -= s.mu_cvar_plus[c] + s.mu_cvar_minus[c];
            gy -= s.mu_cvar_plus[c] + s.mu_cvar_minus[c];
            let e = s.dx[d.node(i, k)][ix::E];
            println!(
                "  i {i} k {k}: plus row {:.4} ≤ {:.4} mu {:.3e}; minus {:.4} ≤ {:.4} mu {:.3e}",
                e - s.d_xi - s.d_y[i - 1],
                cv.b_plus[c],
                s.mu_cvar_plus[c],
                -e - s.d_xi - s.d_y[i - 1],
                cv.b_minus[c],
                s.mu_cvar_minus[c]
            );
        }
        println!("  gy {i}: {gy:e}");
    }
    println!(
        "  gxi {gxi:e}; sum {} ≤ {} malpha {} hxi {} gxi {} hy {} gy {:?} ylo {:?}",
        cv.m_alpha * s.d_xi + s.d_y.iter().sum::<f64>(),
        cv.b_sum,
        cv.m_alpha,
        qp.h_xi,
        qp.g_xi,
        qp.h_y,
        qp.g_y,
        cv.y_lo
    );
}
