//! Random structured QPs for the unit tests (the integration tests have a fuller generator).

use crate::qp::{
    CvarData, DynBlock, InitialNode, MatXU, MatXX, MpcQp, NodeRow, QpDims, VecU, VecX,
};

/// A small linear congruential generator: uniform in `[−0.5, 0.5)`.
pub fn lcg(seed: &mut u64) -> f64 {
    *seed = seed
        .wrapping_mul(6364136223846793005)
        .wrapping_add(1442695040888963407);
    ((*seed >> 11) as f64 / (1u64 << 53) as f64) - 0.5
}

/// A random QP of the given sizes with every kind of row (not necessarily feasible).
pub fn random_qp(n: usize, m: usize, nr: usize, seed: &mut u64) -> MpcQp {
    let dims = QpDims {
        horizon: n,
        particles: m,
        node_rows: nr,
        initial: InitialNode::Fixed,
    };
    let mut qp = MpcQp::new(dims).unwrap();
    for (idx, b) in qp.dynamics.iter_mut().enumerate() {
        let r = |s: &mut u64| MatXX::from_fn(|_, _| 0.3 * lcg(s));
        *b = DynBlock {
            a: -MatXX::identity() + r(seed),
            c: MatXX::identity() + r(seed),
            b: MatXU::from_fn(|_, _| lcg(seed)),
            d: MatXU::from_fn(|_, _| lcg(seed)),
            bn: if idx >= n { r(seed) } else { MatXX::zeros() },
            dn: if idx >= n { r(seed) } else { MatXX::zeros() },
            rhs: VecX::from_fn(|_, _| lcg(seed)),
        };
    }
    for (h, g) in qp.hx.iter_mut().zip(qp.gx.iter_mut()) {
        *h = VecX::from_fn(|_, _| 1.0 + lcg(seed));
        *g = VecX::from_fn(|_, _| lcg(seed));
    }
    for k in 0..=n {
        qp.hu[k] = VecU::from_fn(|_, _| 1.0 + lcg(seed));
        qp.gu[k] = VecU::from_fn(|_, _| lcg(seed));
        if k < n {
            qp.hu_next[k] = VecU::from_fn(|_, _| 0.2 * lcg(seed));
        }
    }
    for k in 0..n {
        qp.u_lo[k] = VecU::repeat(-1.0);
        qp.u_hi[k] = VecU::repeat(1.0);
    }
    qp.u_hi[0][1] = f64::INFINITY;
    for (j, r) in qp.node_rows.iter_mut().enumerate() {
        *r = NodeRow {
            cx: VecX::from_fn(|_, _| lcg(seed)),
            cu: VecU::from_fn(|_, _| lcg(seed)),
            lo: -1.0,
            hi: if j % 4 == 3 { f64::INFINITY } else { 1.0 },
            soft_weight: if j % 2 == 0 { 3.0 } else { 0.0 },
            slack_lo: -0.2,
        };
    }
    qp.h_node_slack = 0.5;
    if m > 0 {
        qp.h_xi = 0.5;
        qp.g_xi = lcg(seed);
        qp.h_y = 0.5;
        qp.g_y.iter_mut().for_each(|g| *g = lcg(seed));
        qp.cvar = Some(CvarData {
            m_alpha: 0.3 * m as f64,
            e_index: model::vehicle::ix::E,
            b_plus: (0..m * n).map(|_| 1.0 + lcg(seed)).collect(),
            b_minus: (0..m * n).map(|_| 1.0 + lcg(seed)).collect(),
            b_sum: 1.0,
            y_lo: vec![-0.5; m],
            slack_weight: 4.0,
            sigma_lo: -0.3,
            h_sigma: 0.5,
        });
    }
    qp
}
