//! The clarabel backend against the backend-independent KKT check.

mod qp_support;

use controller::qp::clarabel::{ClarabelBackend, ClarabelSettings};
use controller::qp::kkt;
use controller::qp::{
    InitialNode, MatXX, MpcQp, QpBackend, QpDims, QpSolution, QpStatus, SetupError, VecU, VecX,
};
use model::vehicle::ix;
use qp_support::{Shape, active_count, max_diff, random_qp, rng, spoiled};

const TOL: f64 = 1e-6;

fn dims(horizon: usize, particles: usize, node_rows: usize, initial: InitialNode) -> QpDims {
    QpDims {
        horizon,
        particles,
        node_rows,
        initial,
    }
}

fn backend(d: &QpDims) -> ClarabelBackend {
    ClarabelBackend::setup(d, &ClarabelSettings::default()).expect("setup")
}

/// Solve and check: solved, KKT residuals small (scale-aware and absolute), objective agrees.
fn solve_checked(b: &mut ClarabelBackend, qp: &MpcQp, what: &str) -> QpSolution {
    let mut sol = QpSolution::new(&qp.dims);
    let status = b.solve(qp, &mut sol);
    assert_eq!(status, QpStatus::Solved, "{what}");
    let rel = kkt::relative_residuals(qp, &sol);
    assert!(rel.max() <= TOL, "{what}: relative {rel:?}");
    let abs = kkt::residuals(qp, &sol);
    assert!(abs.max() <= 1e2 * TOL, "{what}: absolute {abs:?}");
    let f = kkt::objective(qp, &sol);
    assert!(
        (sol.objective - f).abs() <= 1e-8 * (1.0 + f.abs()),
        "{what}: {} vs {f}",
        sol.objective
    );
    assert!(sol.iterations > 0);
    sol
}

#[test]
fn random_structured_qps_satisfy_kkt() {
    let cases = [
        (0, InitialNode::Fixed),
        (1, InitialNode::Fixed),
        (3, InitialNode::Fixed),
        (0, InitialNode::Periodic),
    ];
    let mut active = 0;
    let mut seed = 0;
    for (m, init) in cases {
        for n in 3..=8 {
            for node_rows in [0, 2] {
                let d = dims(n, m, node_rows, init);
                let mut b = backend(&d);
                for _ in 0..3 {
                    seed += 1;
                    let (qp, _) = random_qp(&mut rng(seed), d, &Shape::default());
                    let sol = solve_checked(&mut b, &qp, &format!("seed {seed} {d:?}"));
                    active += active_count(&sol);
                }
            }
        }
    }
    // the bounds must actually bite, or the test proves little
    assert!(active > 500, "only {active} active rows");
}

#[test]
fn hand_made_qp_has_its_closed_form_solution() {
    // N = 1, M = 0: Δx_1 = r by the dynamics (C = I, A = B = D = 0); Δu_1 minimizes
    // ½ hu u² + gu u inside [lo, hi]: component 0 pushed above hi, 1 below lo, 2 interior.
    let d = dims(1, 0, 0, InitialNode::Fixed);
    let mut qp = MpcQp::new(d).unwrap();
    let r = VecX::from_fn(|j, _| j as f64 - 3.0);
    qp.dynamics[0].c = MatXX::identity();
    qp.dynamics[0].rhs = r;
    qp.hx[1] = VecX::repeat(2.0);
    qp.gx[1] = VecX::repeat(1.0);
    qp.hu[1] = VecU::new(1.0, 2.0, 4.0);
    qp.gu[1] = VecU::new(-10.0, 10.0, 1.0);
    qp.u_lo[0] = VecU::new(-1.0, -1.0, -1.0);
    qp.u_hi[0] = VecU::new(1.0, 1.0, 1.0);
    // node 0 carries cost too, but is fixed at zero
    qp.gx[0] = VecX::repeat(5.0);
    qp.gu[0] = VecU::repeat(5.0);

    let mut b = backend(&d);
    let sol = solve_checked(&mut b, &qp, "hand-made");
    let u = VecU::new(1.0, -1.0, -0.25);
    // x_1: 2 x + 1 + λ = 0 → λ = −(2 r + 1)
    let lambda = -(r * 2.0 + VecX::repeat(1.0));
    // u: hu u + gu + μ = 0 → μ = −(hu u + gu): +9 (upper active), −8 (lower active), 0
    let mu = VecU::new(9.0, -8.0, 0.0);
    let f = r.dot(&r) + r.sum() + (0.5 - 10.0) + (1.0 - 10.0) + (0.125 - 0.25);
    assert!((sol.dx[1] - r).amax() < 1e-8);
    assert!(sol.dx[0].amax() < 1e-8 && sol.du[0].amax() < 1e-8);
    assert!((sol.du[1] - u).amax() < 1e-7, "{:?}", sol.du[1]);
    assert!(
        (sol.lambda_dyn[0] - lambda).amax() < 1e-7,
        "{:?}",
        sol.lambda_dyn[0]
    );
    assert!((sol.mu_u[0] - mu).amax() < 1e-6, "{:?}", sol.mu_u[0]);
    assert!((sol.objective - f).abs() < 1e-7, "{} vs {f}", sol.objective);
}

#[test]
fn periodic_hand_made_links_and_their_multipliers() {
    // N = 1, nominal only, A = −I, C = I, B = D = 0: Δx_1 − Δx_0 = rhs, and the link
    // Δx_1 − Δx_0 = link_x (t row: Δx_0[t] = link_x[t]) agrees when rhs = link_x off t.
    let d = dims(1, 0, 0, InitialNode::Periodic);
    let mut qp = MpcQp::new(d).unwrap();
    qp.dynamics[0].a = -MatXX::identity();
    qp.dynamics[0].c = MatXX::identity();
    qp.dynamics[0].rhs = VecX::repeat(0.5);
    qp.link_x = VecX::repeat(0.5);
    qp.link_x[ix::T] = 2.0;
    qp.hx[0] = VecX::repeat(1.0);
    qp.hx[1] = VecX::repeat(1.0);
    qp.hu = vec![VecU::repeat(1.0); 2];
    qp.gu[1] = VecU::repeat(-1.0);
    qp.link_u = VecU::repeat(0.25);
    let mut b = backend(&d);
    let sol = solve_checked(&mut b, &qp, "periodic hand-made");
    assert!((sol.dx[0][ix::T] - 2.0).abs() < 1e-8);
    assert!((sol.dx[1][ix::T] - 2.5).abs() < 1e-8);
    // u: min ½u0² + ½u1² − u1 with u1 − u0 = 0.25 → u0 = 0.375, u1 = 0.625
    assert!((sol.du[0] - VecU::repeat(0.375)).amax() < 1e-8);
    assert!((sol.du[1] - VecU::repeat(0.625)).amax() < 1e-8);
    // stationarity at u1: u1 − 1 + ν = 0 → ν = 0.375
    assert!((sol.lambda_link_u - VecU::repeat(0.375)).amax() < 1e-7);
}

#[test]
fn contradictory_bounds_are_primal_infeasible() {
    let d = dims(4, 0, 1, InitialNode::Fixed);
    let (mut qp, _) = random_qp(&mut rng(7), d, &Shape::default());
    qp.u_lo[2][1] = 1.0;
    qp.u_hi[2][1] = 0.5;
    let mut sol = QpSolution::new(&d);
    assert_eq!(backend(&d).solve(&qp, &mut sol), QpStatus::PrimalInfeasible);
    assert!(!QpStatus::PrimalInfeasible.is_usable());
}

#[test]
fn unmeetable_cvar_sum_row_is_primal_infeasible() {
    // ±Δe − Δξ − Δy_i ≤ 0 gives Δξ + Δy_i ≥ |Δe| ≥ 0, and with Δy ≥ 0, Mα ≤ M:
    // Mα Δξ + Σ Δy ≥ 0 > −1 = b_sum.
    let d = dims(3, 2, 0, InitialNode::Fixed);
    let (mut qp, _) = random_qp(&mut rng(8), d, &Shape::default());
    let cv = qp.cvar.as_mut().unwrap();
    cv.b_plus.fill(0.0);
    cv.b_minus.fill(0.0);
    cv.y_lo.fill(0.0);
    cv.m_alpha = 2.0 * 0.3;
    cv.b_sum = -1.0;
    cv.slack_weight = 0.0;
    let mut sol = QpSolution::new(&d);
    assert_eq!(backend(&d).solve(&qp, &mut sol), QpStatus::PrimalInfeasible);

    // Elastic, the same row is met by its slack, at the least violation it can buy.
    let cv = qp.cvar.as_mut().unwrap();
    cv.slack_weight = 50.0;
    cv.sigma_lo = 0.0;
    let mut sol = QpSolution::new(&d);
    assert_eq!(backend(&d).solve(&qp, &mut sol), QpStatus::Solved);
    assert!(sol.d_sigma >= 1.0 - 1e-6, "slack {}", sol.d_sigma);
    let r = controller::qp::kkt::relative_residuals(&qp, &sol);
    assert!(r.max() < 1e-6, "{r:?}");
}

#[test]
fn unbounded_objective_is_dual_infeasible() {
    let d = dims(1, 0, 0, InitialNode::Fixed);
    let mut qp = MpcQp::new(d).unwrap();
    qp.dynamics[0].c = MatXX::identity();
    qp.hx[1] = VecX::repeat(1.0);
    qp.gu[1] = VecU::new(1.0, 0.0, 0.0); // Δu_1 free, linear cost, no curvature
    let mut sol = QpSolution::new(&d);
    assert_eq!(backend(&d).solve(&qp, &mut sol), QpStatus::DualInfeasible);
}

#[test]
fn bad_numbers_are_invalid_data_and_leave_the_solution_alone() {
    let d = dims(3, 1, 1, InitialNode::Fixed);
    let (qp, _) = random_qp(&mut rng(9), d, &Shape::default());
    let mut b = backend(&d);
    let untouched = QpSolution::new(&d);
    for (what, q) in spoiled(&qp) {
        let mut sol = QpSolution::new(&d);
        assert_eq!(b.solve(&q, &mut sol), QpStatus::InvalidData, "{what}");
        assert_eq!(sol, untouched, "{what}");
    }
    // other dimensions than the setup's
    let other = dims(4, 1, 1, InitialNode::Fixed);
    let (q, _) = random_qp(&mut rng(10), other, &Shape::default());
    assert_eq!(
        b.solve(&q, &mut QpSolution::new(&other)),
        QpStatus::InvalidData
    );
    // a solution buffer of the wrong size
    assert_eq!(
        b.solve(&qp, &mut QpSolution::new(&other)),
        QpStatus::InvalidData
    );
    // and the backend still works afterwards
    solve_checked(&mut b, &qp, "after bad data");
}

#[test]
fn huge_finite_numbers_do_not_panic() {
    let d = dims(3, 1, 1, InitialNode::Fixed);
    let (mut qp, _) = random_qp(&mut rng(11), d, &Shape::default());
    qp.hx[3][1] = 1e300;
    qp.gu[2][0] = -1e300;
    qp.dynamics[0].rhs[0] = 1e300;
    let mut sol = QpSolution::new(&d);
    let status = backend(&d).solve(&qp, &mut sol);
    assert!(
        !status.is_usable() || kkt::relative_residuals(&qp, &sol).max() <= TOL,
        "{status:?}"
    );
}

#[test]
fn repeated_solves_on_one_backend_match_fresh_backends() {
    for (m, init) in [
        (0, InitialNode::Fixed),
        (3, InitialNode::Fixed),
        (0, InitialNode::Periodic),
    ] {
        let d = dims(6, m, 2, init);
        let mut reused = backend(&d);
        for seed in 100..106 {
            let (qp, _) = random_qp(&mut rng(seed), d, &Shape::default());
            let a = solve_checked(&mut reused, &qp, "reused");
            let b = solve_checked(&mut backend(&d), &qp, "fresh");
            assert_eq!(a.iterations, b.iterations);
            let diff = max_diff(&a, &b);
            assert!(
                diff <= 1e-12,
                "seed {seed}: reused differs from fresh by {diff}"
            );
        }
    }
}

#[test]
fn infinite_bounds_match_far_finite_bounds() {
    let d = dims(6, 2, 2, InitialNode::Fixed);
    let shape = Shape {
        p_infinite: 0.4,
        ..Shape::default()
    };
    for seed in 200..205 {
        let (qp, _) = random_qp(&mut rng(seed), d, &shape);
        let inf = solve_checked(&mut backend(&d), &qp, "infinite");
        // replace every infinite side by a finite one far outside the solution
        let mut far = qp.clone();
        let mut count = 0;
        let mut fix = |v: &mut f64| {
            if v.is_infinite() {
                *v = v.signum() * 1e3;
                count += 1;
            }
        };
        for (lo, hi) in far.u_lo.iter_mut().zip(far.u_hi.iter_mut()) {
            lo.iter_mut().chain(hi.iter_mut()).for_each(&mut fix);
        }
        for r in &mut far.node_rows {
            fix(&mut r.lo);
            fix(&mut r.hi);
        }
        assert!(count > 5, "seed {seed}: only {count} infinite sides");
        let fin = solve_checked(&mut backend(&d), &far, "far");
        let diff = max_diff(&inf, &fin);
        // The far rows enlarge ‖b‖, which clarabel's relative stopping tests scale with, so
        // the two solutions agree to its tolerance on that larger scale.
        assert!(diff <= 5e-4, "seed {seed}: {diff}");
        // and the multipliers of the infinite sides are exactly zero
        for (k, mu) in inf.mu_u.iter().enumerate() {
            for j in 0..3 {
                if qp.u_hi[k][j] == f64::INFINITY {
                    assert!(mu[j] <= 0.0);
                }
                if qp.u_lo[k][j] == f64::NEG_INFINITY {
                    assert!(mu[j] >= 0.0);
                }
            }
        }
    }
    // all sides infinite, no CVaR: an unconstrained QP
    let d = dims(5, 0, 1, InitialNode::Fixed);
    let shape = Shape {
        p_infinite: 1.0,
        ..Shape::default()
    };
    let (qp, _) = random_qp(&mut rng(300), d, &shape);
    let sol = solve_checked(&mut backend(&d), &qp, "all infinite");
    assert_eq!(active_count(&sol), 0);
}

#[test]
fn iteration_limit_is_reported() {
    let d = dims(6, 3, 2, InitialNode::Fixed);
    let (qp, _) = random_qp(&mut rng(12), d, &Shape::default());
    let s = ClarabelSettings {
        max_iter: 2,
        ..ClarabelSettings::default()
    };
    let mut b = ClarabelBackend::setup(&d, &s).unwrap();
    let mut sol = QpSolution::new(&d);
    assert_eq!(b.solve(&qp, &mut sol), QpStatus::MaxIterations);
    assert_eq!(sol.iterations, 2);
}

#[test]
fn time_limit_is_reported() {
    let d = dims(8, 3, 2, InitialNode::Fixed);
    let (qp, _) = random_qp(&mut rng(13), d, &Shape::default());
    let s = ClarabelSettings {
        time_limit: 1e-9,
        ..ClarabelSettings::default()
    };
    let mut b = ClarabelBackend::setup(&d, &s).unwrap();
    let mut sol = QpSolution::new(&d);
    assert_eq!(b.solve(&qp, &mut sol), QpStatus::MaxTime);
}

#[test]
fn settings_and_dimensions_are_checked_at_setup() {
    let ok = dims(3, 0, 0, InitialNode::Fixed);
    assert!(ClarabelSettings::default().validate().is_ok());
    let bad = [
        ClarabelSettings {
            max_iter: 0,
            ..Default::default()
        },
        ClarabelSettings {
            time_limit: 0.0,
            ..Default::default()
        },
        ClarabelSettings {
            time_limit: f64::NAN,
            ..Default::default()
        },
        ClarabelSettings {
            tol_feas: 0.0,
            ..Default::default()
        },
        ClarabelSettings {
            tol_gap_rel: f64::NAN,
            ..Default::default()
        },
        ClarabelSettings {
            static_regularization: -1.0,
            ..Default::default()
        },
    ];
    for s in bad {
        assert!(
            matches!(s.validate(), Err(SetupError::Settings { .. })),
            "{s:?}"
        );
        assert!(matches!(
            ClarabelBackend::setup(&ok, &s),
            Err(SetupError::Settings { .. })
        ));
    }
    let periodic_particles = dims(3, 2, 0, InitialNode::Periodic);
    assert!(matches!(
        ClarabelBackend::setup(&periodic_particles, &ClarabelSettings::default()),
        Err(SetupError::Unsupported { .. })
    ));
    assert!(matches!(
        ClarabelBackend::setup(
            &dims(0, 0, 0, InitialNode::Fixed),
            &ClarabelSettings::default()
        ),
        Err(SetupError::Dimension { .. })
    ));
    let b = backend(&ok);
    assert_eq!(b.name(), "clarabel");
    // (1+M)·NX + NU columns per node, no risk variables for M = 0
    assert_eq!(b.sizes().0, 4 * 11);
}
