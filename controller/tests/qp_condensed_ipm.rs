//! The condensed interior-point backend against clarabel and the backend-independent KKT check:
//! random structured QPs (every kind of row, active and inactive, infinite sides), real MPC
//! QPs from `Ocp::linearize`, infeasible and bad data, warm starts and the kernels' instruction
//! sets.

mod qp_support;
mod real_qps;

use controller::ocp::Iterate;
use controller::qp::clarabel::{ClarabelBackend, ClarabelSettings};
use controller::qp::condensed_ipm::{CondensedIpm, CondensedIpmSettings, Isa};
use controller::qp::kkt;
use controller::qp::{
    InitialNode, MatXX, MpcQp, QpBackend, QpDims, QpSolution, QpStatus, SetupError, VecU, VecX,
};
use controller::rti::Rti;
use controller::sqp::SqpSettings;
use model::vehicle::ix;
use qp_support::{Shape, active_count, max_diff, random_qp, rng, spoiled};
use std::time::{Duration, Instant};

fn dims(horizon: usize, particles: usize, node_rows: usize) -> QpDims {
    QpDims {
        horizon,
        particles,
        node_rows,
        initial: InitialNode::Fixed,
    }
}

fn ipm(d: &QpDims) -> CondensedIpm {
    CondensedIpm::setup(d, &CondensedIpmSettings::default()).expect("setup")
}

fn clarabel(d: &QpDims) -> ClarabelBackend {
    ClarabelBackend::setup(d, &ClarabelSettings::default()).expect("setup")
}

/// Largest difference of the primal steps, relative to `1 + ‖reference‖∞`: the states,
/// controls and node-row slacks, and apart the risk variables `(Δξ, Δy, Δσ)`.
fn primal_diff(a: &QpSolution, b: &QpSolution) -> (f64, f64) {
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
    v(&a.d_node_slack, &b.d_node_slack);
    let steps = diff / (1.0 + mag);
    let (mut diff, mut mag) = (0f64, 0f64);
    for (p, q) in a
        .d_y
        .iter()
        .chain([&a.d_xi, &a.d_sigma])
        .zip(b.d_y.iter().chain([&b.d_xi, &b.d_sigma]))
    {
        diff = diff.max((p - q).abs());
        mag = mag.max(q.abs());
    }
    (steps, diff / (1.0 + mag))
}

/// What a comparison found.
#[derive(Debug, Default, Clone, Copy)]
struct Agreement {
    primal: f64,
    risk: f64,
    objective: f64,
    kkt_rel: f64,
    kkt_abs: f64,
}

impl Agreement {
    fn worst(self, o: Agreement) -> Agreement {
        Agreement {
            primal: self.primal.max(o.primal),
            risk: self.risk.max(o.risk),
            objective: self.objective.max(o.objective),
            kkt_rel: self.kkt_rel.max(o.kkt_rel),
            kkt_abs: self.kkt_abs.max(o.kkt_abs),
        }
    }
}

/// Tolerances for the agreement checks: both backends at 1e-11, so that the primal solutions
/// are accurate to well below the 1e-6 compared. At the default 1e-8 either backend's primal
/// error on a degenerate random QP reaches a few 1e-6, and on the near-LP MPC QPs (curvature
/// only the proximal 1e-3 in some directions) 1e-10 still left 3e-6 between them.
const TIGHT: f64 = 1e-11;

fn tight_ipm() -> CondensedIpmSettings {
    CondensedIpmSettings {
        tol_feas: TIGHT,
        tol_gap_abs: TIGHT,
        tol_gap_rel: TIGHT,
        ..CondensedIpmSettings::default()
    }
}

fn tight_clarabel() -> ClarabelSettings {
    ClarabelSettings {
        tol_feas: TIGHT,
        tol_gap_abs: TIGHT,
        tol_gap_rel: TIGHT,
        ..ClarabelSettings::default()
    }
}

/// The backends to compare, at the default settings and at tight tolerances.
struct Pair {
    ours: CondensedIpm,
    theirs: ClarabelBackend,
    ours_tight: CondensedIpm,
    theirs_tight: ClarabelBackend,
}

impl Pair {
    fn new(d: &QpDims) -> Self {
        Self {
            ours: ipm(d),
            theirs: clarabel(d),
            ours_tight: CondensedIpm::setup(d, &tight_ipm()).unwrap(),
            theirs_tight: ClarabelBackend::setup(d, &tight_clarabel()).unwrap(),
        }
    }

    /// At the default settings the statuses agree and a usable solution satisfies the KKT
    /// conditions; at tight tolerances the primal steps and objectives agree.
    ///
    /// `risk_tol` bounds the risk variables' difference: in the MPC's QPs their only curvature
    /// is the proximal `1e-3`, and along `(Δξ, Δy_i) ∝ (−1, 1)` an active CVaR row and the sum
    /// row (`Mα = 1`) both stay put, so a gap `g` leaves them determined to `≈ √(g/1e-3)`.
    fn compare(&mut self, qp: &MpcQp, what: &str, risk_tol: f64) -> (QpSolution, Agreement) {
        let mut a = QpSolution::new(&qp.dims);
        let mut b = QpSolution::new(&qp.dims);
        let sa = self.ours.solve(qp, &mut a);
        let sb = self.theirs.solve(qp, &mut b);
        assert_eq!(sa, sb, "{what}: status");
        if !sa.is_usable() {
            return (a, Agreement::default());
        }
        let f = kkt::objective(qp, &a);
        assert!(
            (a.objective - f).abs() <= 1e-12 * (1.0 + f.abs()),
            "{what}: objective field"
        );
        let rel = kkt::relative_residuals(qp, &a);
        let abs = kkt::residuals(qp, &a);
        assert!(rel.max() <= 1e-6, "{what}: relative {rel:?}");
        assert!(abs.max() <= 1e-4, "{what}: absolute {abs:?}");
        assert!(
            (a.objective - b.objective).abs() <= 1e-7 * (1.0 + b.objective.abs()),
            "{what}: objectives {} vs {}",
            a.objective,
            b.objective
        );
        let mut at = QpSolution::new(&qp.dims);
        let mut bt = QpSolution::new(&qp.dims);
        let st = self.ours_tight.solve(qp, &mut at);
        assert!(
            st.is_usable(),
            "{what}: tight {st:?} after {}",
            at.iterations
        );
        assert!(
            self.theirs_tight.solve(qp, &mut bt).is_usable(),
            "{what}: clarabel tight"
        );
        let (primal, risk) = primal_diff(&at, &bt);
        let ag = Agreement {
            primal,
            risk,
            objective: (at.objective - bt.objective).abs() / (1.0 + bt.objective.abs()),
            kkt_rel: rel.max(),
            kkt_abs: abs.max(),
        };
        assert!(ag.primal <= 1e-6, "{what}: primal {ag:?}");
        assert!(ag.risk <= risk_tol, "{what}: risk variables {ag:?}");
        assert!(ag.objective <= 1e-8, "{what}: objective {ag:?}");
        (a, ag)
    }
}

#[test]
fn random_structured_qps_match_clarabel() {
    let mut seed = 1000;
    let mut active = 0;
    let mut worst = Agreement::default();
    let mut iters = (0u32, 0u32);
    for m in [0, 1, 3, 10] {
        for n in [1, 2, 4, 7, 12, 20, 32] {
            for node_rows in [0, 2] {
                let d = dims(n, m, node_rows);
                let mut pair = Pair::new(&d);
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
                    let what = format!("seed {seed} {d:?}");
                    let (sol, ag) = pair.compare(&qp, &what, 1e-6);
                    worst = worst.worst(ag);
                    active += active_count(&sol);
                    iters.0 += sol.iterations;
                    iters.1 += 1;
                }
            }
        }
    }
    println!(
        "worst agreement {worst:?}; mean iterations {:.1}; active rows {active}",
        f64::from(iters.0) / f64::from(iters.1)
    );
    assert!(active > 1000, "only {active} active rows");
}

/// `Solved` means the full-space KKT conditions hold, not only the condensed QP's: on long
/// chains the condensed terms reach `1e4`–`1e5` times the full space's, and the condensed
/// tolerance alone then admits a full-space stationarity far above `tol_full_space`. Such
/// iterates are caught (the rejection count shows it happens here) and go on or end
/// `AlmostSolved`, which still must be a good solution.
#[test]
fn solved_means_stationary_in_the_full_space() {
    let settings = CondensedIpmSettings::default();
    let tol = settings.tol_feas.max(settings.tol_full_space);
    let (mut rejected, mut solved) = (0, 0);
    let mut seed = 5000;
    for m in [1, 3, 10] {
        for n in [20, 32] {
            let d = dims(n, m, 2);
            let mut ours = CondensedIpm::setup(&d, &settings).unwrap();
            for _ in 0..12 {
                seed += 1;
                let (qp, _) = random_qp(&mut rng(seed), d, &Shape::default());
                let mut sol = QpSolution::new(&d);
                let status = ours.solve(&qp, &mut sol);
                let rel = kkt::relative_residuals(&qp, &sol);
                rejected += u32::from(ours.stats().full_space_rejections > 0);
                match status {
                    QpStatus::Solved => {
                        solved += 1;
                        assert!(rel.stationarity <= tol, "seed {seed} {d:?}: {rel:?}");
                    }
                    QpStatus::AlmostSolved => {
                        assert!(rel.max() <= 1e-4, "seed {seed} {d:?}: {rel:?}")
                    }
                    other => panic!("seed {seed} {d:?}: {other:?}"),
                }
            }
        }
    }
    println!("{solved} of 72 solved; the full-space check rejected an iterate of {rejected}");
    assert!(solved >= 36, "only {solved} of 72 solved");
    assert!(rejected > 0, "the full-space check was never exercised");
}

#[test]
fn cvar_rows_active_and_inactive() {
    // Pull Δe hard one way (CVaR rows bite) and not at all (they do not).
    for (seed, pull) in [(40, 5.0), (41, 0.0), (42, -5.0)] {
        let d = dims(10, 4, 1);
        let (mut qp, _) = random_qp(&mut rng(seed), d, &Shape::default());
        for i in 1..=4 {
            for k in 1..=10 {
                qp.gx[d.node(i, k)][ix::E] = pull;
            }
        }
        let (sol, _) = Pair::new(&d).compare(&qp, &format!("pull {pull}"), 1e-6);
        let cvar_active = sol
            .mu_cvar_plus
            .iter()
            .chain(&sol.mu_cvar_minus)
            .filter(|v| **v > 1e-4)
            .count();
        if pull != 0.0 {
            assert!(cvar_active > 0, "pull {pull}: no CVaR row active");
        }
    }
}

#[test]
fn contradictory_bounds_are_primal_infeasible() {
    let d = dims(4, 0, 1);
    let (mut qp, _) = random_qp(&mut rng(7), d, &Shape::default());
    qp.u_lo[2][1] = 1.0;
    qp.u_hi[2][1] = 0.5;
    let mut sol = QpSolution::new(&d);
    assert_eq!(ipm(&d).solve(&qp, &mut sol), QpStatus::PrimalInfeasible);
    // a contradiction through the dynamics: a node row that the fixed x_1 cannot meet
    let d = dims(3, 0, 1);
    let mut qp = MpcQp::new(d).unwrap();
    for b in &mut qp.dynamics {
        b.c = MatXX::identity();
        b.a = -MatXX::identity();
    }
    qp.dynamics[0].rhs = VecX::repeat(1.0); // x_1 = 1 whatever u
    qp.hx.iter_mut().for_each(|h| *h = VecX::repeat(1.0));
    qp.hu.iter_mut().for_each(|h| *h = VecU::repeat(1.0));
    qp.u_lo.iter_mut().for_each(|v| *v = VecU::repeat(-1.0));
    qp.u_hi.iter_mut().for_each(|v| *v = VecU::repeat(1.0));
    let row = &mut qp.node_rows[d.node_row(1, 0)];
    row.cx[0] = 1.0;
    row.hi = 0.0; // x_1[0] ≤ 0
    let mut sol = QpSolution::new(&d);
    let status = ipm(&d).solve(&qp, &mut sol);
    assert_eq!(status, QpStatus::PrimalInfeasible);
    assert_eq!(clarabel(&d).solve(&qp, &mut QpSolution::new(&d)), status);
    assert!(sol.dx.iter().all(|x| x.iter().all(|v| v.is_finite())));
}

#[test]
fn unmeetable_cvar_sum_row_is_primal_infeasible() {
    let d = dims(3, 2, 0);
    let (mut qp, _) = random_qp(&mut rng(8), d, &Shape::default());
    let cv = qp.cvar.as_mut().unwrap();
    cv.b_plus.fill(0.0);
    cv.b_minus.fill(0.0);
    cv.y_lo.fill(0.0);
    cv.m_alpha = 2.0 * 0.3;
    cv.b_sum = -1.0;
    let mut sol = QpSolution::new(&d);
    assert_eq!(ipm(&d).solve(&qp, &mut sol), QpStatus::PrimalInfeasible);
    assert!(sol.objective.is_nan());
    assert!(sol.du.iter().all(|u| u.iter().all(|v| v.is_finite())));
}

#[test]
fn unbounded_objective_is_not_usable() {
    let d = dims(1, 0, 0);
    let mut qp = MpcQp::new(d).unwrap();
    qp.dynamics[0].c = MatXX::identity();
    qp.hx[1] = VecX::repeat(1.0);
    qp.gu[1] = VecU::new(1.0, 0.0, 0.0);
    let mut sol = QpSolution::new(&d);
    let status = ipm(&d).solve(&qp, &mut sol);
    assert!(!status.is_usable(), "{status:?}");
}

#[test]
fn bad_numbers_are_invalid_data_and_leave_the_solution_alone() {
    let d = dims(3, 1, 1);
    let (qp, _) = random_qp(&mut rng(9), d, &Shape::default());
    let mut b = ipm(&d);
    let untouched = QpSolution::new(&d);
    for (what, q) in spoiled(&qp) {
        let mut sol = QpSolution::new(&d);
        assert_eq!(b.solve(&q, &mut sol), QpStatus::InvalidData, "{what}");
        assert_eq!(sol, untouched, "{what}");
    }
    let other = dims(4, 1, 1);
    let (q, _) = random_qp(&mut rng(10), other, &Shape::default());
    assert_eq!(
        b.solve(&q, &mut QpSolution::new(&other)),
        QpStatus::InvalidData
    );
    assert_eq!(
        b.solve(&qp, &mut QpSolution::new(&other)),
        QpStatus::InvalidData
    );
    let mut sol = QpSolution::new(&d);
    assert_eq!(b.solve(&qp, &mut sol), QpStatus::Solved, "after bad data");
}

#[test]
fn singular_dynamics_and_huge_numbers_do_not_panic() {
    let d = dims(3, 1, 1);
    let (qp, _) = random_qp(&mut rng(11), d, &Shape::default());
    let mut singular = qp.clone();
    singular.dynamics[1].c = MatXX::zeros();
    let mut sol = QpSolution::new(&d);
    assert_eq!(ipm(&d).solve(&singular, &mut sol), QpStatus::NumericalError);
    let mut huge = qp;
    huge.hx[3][1] = 1e300;
    huge.gu[2][0] = -1e300;
    huge.dynamics[0].rhs[0] = 1e300;
    let status = ipm(&d).solve(&huge, &mut sol);
    assert!(
        !status.is_usable() || kkt::relative_residuals(&huge, &sol).max() <= 1e-6,
        "{status:?}"
    );
}

#[test]
fn iteration_limit_is_reported() {
    let d = dims(6, 3, 2);
    let (qp, _) = random_qp(&mut rng(12), d, &Shape::default());
    let s = CondensedIpmSettings {
        max_iter: 2,
        ..CondensedIpmSettings::default()
    };
    let mut b = CondensedIpm::setup(&d, &s).unwrap();
    let mut sol = QpSolution::new(&d);
    assert_eq!(b.solve(&qp, &mut sol), QpStatus::MaxIterations);
    assert_eq!(sol.iterations, 2);
}

/// A deadline (the real-time loop's tick budget): one already past stops the solve before
/// any iteration with `MaxTime`; a far one, or none again, gives the same bits as a backend
/// that never had one; and a timed-out solve leaves the warm start of the last good one.
#[test]
fn a_deadline_stops_the_solve_and_leaves_the_warm_start() {
    for (m, count) in [(0, 4), (3, 2)] {
        let qps = real_qps(m, count);
        let d = qps[0].dims;
        let mut plain = ipm(&d);
        let mut timed = ipm(&d);
        for (j, qp) in qps.iter().enumerate() {
            let mut a = QpSolution::new(&d);
            assert_eq!(plain.solve(qp, &mut a), QpStatus::Solved);
            // stopped before condensing, or (had condensing started in time) before the
            // first iteration: either way no iteration
            for deadline in [Instant::now(), Instant::now() + Duration::from_micros(1)] {
                timed.set_deadline(Some(deadline));
                let mut c = QpSolution::new(&d);
                assert_eq!(timed.solve(qp, &mut c), QpStatus::MaxTime, "M={m} QP {j}");
                assert_eq!(c.iterations, 0);
            }
            let mut b = QpSolution::new(&d);
            timed.set_deadline(if j % 2 == 0 {
                Some(Instant::now() + Duration::from_secs(3600))
            } else {
                None
            });
            assert_eq!(timed.solve(qp, &mut b), QpStatus::Solved, "M={m} QP {j}");
            assert_eq!(a.iterations, b.iterations, "M={m} QP {j}");
            assert_eq!(
                max_diff(&a, &b),
                0.0,
                "M={m} QP {j}: the deadline changed the solve"
            );
        }
    }
    // Deadlines spread over a cold solve: each one stops it between two iterations, with
    // the best iterate so far, or lets it finish.
    let qp = &real_qps(3, 1)[0];
    let d = qp.dims;
    let cold = CondensedIpmSettings {
        warm_start: false,
        ..CondensedIpmSettings::default()
    };
    let mut b = CondensedIpm::setup(&d, &cold).unwrap();
    let mut sol = QpSolution::new(&d);
    let t = Instant::now();
    assert_eq!(b.solve(qp, &mut sol), QpStatus::Solved);
    let (full, n) = (t.elapsed(), sol.iterations);
    let mut stopped_between = 0;
    for f in 1..=40 {
        b.set_deadline(Some(Instant::now() + full * f / 40));
        let status = b.solve(qp, &mut sol);
        let k = sol.iterations;
        match status {
            QpStatus::Solved => assert_eq!(k, n),
            QpStatus::MaxTime | QpStatus::AlmostSolved => {
                assert!(k < n, "{status:?} after {k} of {n}");
                stopped_between += usize::from(k > 0);
            }
            other => panic!("deadline {f}/40: {other:?}"),
        }
    }
    assert!(
        stopped_between > 0,
        "no deadline fell between two iterations"
    );

    // clarabel the same
    let d = dims(6, 2, 1);
    let (qp, _) = random_qp(&mut rng(31), d, &Shape::default());
    let mut c = clarabel(&d);
    let mut plain = QpSolution::new(&d);
    assert_eq!(c.solve(&qp, &mut plain), QpStatus::Solved);
    c.set_deadline(Some(Instant::now()));
    let mut sol = QpSolution::new(&d);
    assert_eq!(c.solve(&qp, &mut sol), QpStatus::MaxTime);
    c.set_deadline(Some(Instant::now() + Duration::from_secs(3600)));
    assert_eq!(c.solve(&qp, &mut sol), QpStatus::Solved);
    assert_eq!(max_diff(&plain, &sol), 0.0);
}

#[test]
fn settings_and_dimensions_are_checked_at_setup() {
    let ok = dims(3, 0, 0);
    assert!(CondensedIpmSettings::default().validate().is_ok());
    let bad = [
        CondensedIpmSettings {
            max_iter: 0,
            ..Default::default()
        },
        CondensedIpmSettings {
            tol_feas: 0.0,
            ..Default::default()
        },
        CondensedIpmSettings {
            reduced_tol_feas: 1e-12,
            ..Default::default()
        },
        CondensedIpmSettings {
            step_fraction: 1.0,
            ..Default::default()
        },
        CondensedIpmSettings {
            regularization: f64::NAN,
            ..Default::default()
        },
        CondensedIpmSettings {
            warm_start_floor: 0.0,
            ..Default::default()
        },
    ];
    for s in bad {
        assert!(
            matches!(s.validate(), Err(SetupError::Settings { .. })),
            "{s:?}"
        );
        assert!(matches!(
            CondensedIpm::setup(&ok, &s),
            Err(SetupError::Settings { .. })
        ));
    }
    let periodic = QpDims {
        initial: InitialNode::Periodic,
        ..ok
    };
    assert!(matches!(
        CondensedIpm::setup(&periodic, &CondensedIpmSettings::default()),
        Err(SetupError::Unsupported { .. })
    ));
    assert!(matches!(
        CondensedIpm::setup(&dims(0, 0, 0), &CondensedIpmSettings::default()),
        Err(SetupError::Dimension { .. })
    ));
    assert_eq!(ipm(&ok).name(), "condensed-ipm");
}

/// Real QPs along the closed loop of the nominal real-time iteration (driven by clarabel),
/// linearized for `m` particles (starting on the nominal, with feedback gains) at its
/// iterates.
fn real_qps(m: usize, count: usize) -> Vec<MpcQp> {
    let (ocp0, reference) = real_qps::ocp(0, false);
    let mut rti: Rti<ClarabelBackend> = Rti::new(
        ocp0,
        reference.clone(),
        &ClarabelSettings::default(),
        SqpSettings::default(),
    )
    .unwrap();
    let (mut ocp, _) = real_qps::ocp(m, true);
    let d = *ocp.dims();
    let mut it = Iterate::new(&d);
    let mut out = Vec::new();
    let mut s = 30.0;
    for tick in 0..count * 3 {
        let mut x = reference.at(s).x;
        x[ix::T] = s;
        x[ix::E] += 0.4 * (tick as f64 * 0.3).sin();
        rti.tick(&x);
        s += 2.0;
        if tick % 3 == 2 {
            let nominal = rti.iterate();
            it.s0 = nominal.s0;
            it.u.copy_from_slice(&nominal.u);
            for i in 0..=m {
                for k in 0..=d.horizon {
                    it.x[d.node(i, k)] = nominal.x[k];
                }
            }
            let mut qp = MpcQp::new(d).unwrap();
            ocp.linearize(&it, &reference, &mut qp);
            out.push(qp);
        }
    }
    out
}

#[test]
fn real_mpc_qps_match_clarabel() {
    for (m, count) in [(0, 6), (10, 2)] {
        let qps = real_qps(m, count);
        let d = qps[0].dims;
        let mut pair = Pair::new(&d);
        let mut worst = Agreement::default();
        for (j, qp) in qps.iter().enumerate() {
            let (sol, ag) = pair.compare(qp, &format!("M={m} QP {j}"), 1e-4);
            worst = worst.worst(ag);
            println!("M={m} QP {j}: {} iterations, {ag:?}", sol.iterations);
        }
        println!("M={m}: worst {worst:?}");
    }
}

#[test]
fn cold_solves_on_one_backend_match_fresh_backends() {
    let cold = CondensedIpmSettings {
        warm_start: false,
        ..CondensedIpmSettings::default()
    };
    for m in [0, 3] {
        let d = dims(6, m, 2);
        let mut reused = CondensedIpm::setup(&d, &cold).unwrap();
        for seed in 100..105 {
            let (qp, _) = random_qp(&mut rng(seed), d, &Shape::default());
            let mut a = QpSolution::new(&d);
            let mut b = QpSolution::new(&d);
            assert_eq!(reused.solve(&qp, &mut a), QpStatus::Solved);
            let mut fresh = CondensedIpm::setup(&d, &cold).unwrap();
            assert_eq!(fresh.solve(&qp, &mut b), QpStatus::Solved);
            assert_eq!(a.iterations, b.iterations);
            assert_eq!(
                max_diff(&a, &b),
                0.0,
                "seed {seed}: reused differs from fresh"
            );
        }
    }
}

#[test]
fn warm_start_takes_fewer_iterations_on_a_real_time_sequence() {
    let qps = real_qps(0, 6);
    let d = qps[0].dims;
    let cold_settings = CondensedIpmSettings {
        warm_start: false,
        ..CondensedIpmSettings::default()
    };
    let mut cold = CondensedIpm::setup(&d, &cold_settings).unwrap();
    let mut warm = ipm(&d);
    let (mut it_cold, mut it_warm) = (0, 0);
    for (j, qp) in qps.iter().enumerate() {
        let mut a = QpSolution::new(&d);
        let mut b = QpSolution::new(&d);
        assert_eq!(cold.solve(qp, &mut a), QpStatus::Solved);
        assert_eq!(warm.solve(qp, &mut b), QpStatus::Solved, "QP {j}");
        assert!(kkt::relative_residuals(qp, &b).max() <= 1e-6);
        assert!((a.objective - b.objective).abs() <= 1e-7 * (1.0 + a.objective.abs()));
        if j > 0 {
            it_cold += a.iterations;
            it_warm += b.iterations;
        }
    }
    println!("iterations after the first: cold {it_cold}, warm {it_warm}");
    assert!(it_warm < it_cold, "cold {it_cold}, warm {it_warm}");
    // a QP unlike the previous one still solves from the warm start
    let (far, _) = random_qp(&mut rng(77), d, &Shape::default());
    let mut sol = QpSolution::new(&d);
    assert_eq!(warm.solve(&far, &mut sol), QpStatus::Solved);
    assert!(kkt::relative_residuals(&far, &sol).max() <= 1e-6);
}

#[test]
fn every_instruction_set_gives_the_same_solution() {
    let d = dims(9, 3, 2);
    let (qp, _) = random_qp(&mut rng(55), d, &Shape::default());
    let mut reference: Option<QpSolution> = None;
    for isa in [Isa::Portable, Isa::Avx2Fma, Isa::Avx512] {
        let s = CondensedIpmSettings {
            isa: Some(isa),
            ..tight_ipm()
        };
        let mut b = match CondensedIpm::setup(&d, &s) {
            Ok(b) => b,
            Err(e) => {
                assert!(!isa.available(), "{isa:?}: {e}");
                continue;
            }
        };
        let mut sol = QpSolution::new(&d);
        assert_eq!(b.solve(&qp, &mut sol), QpStatus::Solved, "{isa:?}");
        if let Some(r) = &reference {
            let (p, risk) = primal_diff(&sol, r);
            assert!(p <= 1e-8 && risk <= 1e-8, "{isa:?}: {p:e} {risk:e}");
        } else {
            reference = Some(sol);
        }
    }
}

#[test]
fn unconstrained_and_all_infinite_qps_match_clarabel() {
    let shape = Shape {
        p_infinite: 1.0,
        ..Shape::default()
    };
    for (m, node_rows) in [(0, 0), (0, 2), (2, 1)] {
        let d = dims(5, m, node_rows);
        let (qp, _) = random_qp(&mut rng(300 + m as u64), d, &shape);
        let (sol, _) = Pair::new(&d).compare(&qp, &format!("all infinite M={m}"), 1e-6);
        if m == 0 {
            assert_eq!(active_count(&sol), 0);
        }
    }
}

/// The nominal controllers' looser QP tolerance (`spec::NOMINAL_QP_TOLERANCE`) on the
/// real-time sequence: the KKT residuals stay within a few times that tolerance, the steps
/// within 1e-3 (relative) of a 1e-11 solve, and it takes fewer iterations than the default.
/// (Some of these QPs are nearly degenerate: their steps are off by up to 8e-4 at 1e-7 and
/// 1e-4 at 1e-8, while the objectives agree to 1e-8.)
#[test]
fn the_nominal_controllers_tolerance_solves_to_that_tolerance_in_fewer_iterations() {
    use controller::spec::{ControllerKind, NOMINAL_QP_TOLERANCE, condensed_ipm_settings};
    let qps = real_qps(0, 6);
    let d = qps[0].dims;
    let loose_settings = condensed_ipm_settings(ControllerKind::Nominal);
    loose_settings.validate().expect("valid settings");
    assert_eq!(
        condensed_ipm_settings(ControllerKind::RiskAverse),
        CondensedIpmSettings::default()
    );
    let mut exact = CondensedIpm::setup(&d, &tight_ipm()).unwrap();
    let mut default = ipm(&d);
    let mut loose = CondensedIpm::setup(&d, &loose_settings).unwrap();
    let (mut it_default, mut it_loose) = (0, 0);
    for (j, qp) in qps.iter().enumerate() {
        let mut x = QpSolution::new(&d);
        let mut a = QpSolution::new(&d);
        let mut b = QpSolution::new(&d);
        assert_eq!(exact.solve(qp, &mut x), QpStatus::Solved, "QP {j}");
        assert_eq!(default.solve(qp, &mut a), QpStatus::Solved, "QP {j}");
        assert_eq!(loose.solve(qp, &mut b), QpStatus::Solved, "QP {j}");
        let kkt = kkt::relative_residuals(qp, &b).max();
        assert!(kkt <= 10.0 * NOMINAL_QP_TOLERANCE, "QP {j}: KKT {kkt:e}");
        let (steps_default, _) = primal_diff(&a, &x);
        let (steps, _) = primal_diff(&b, &x);
        println!("QP {j}: steps off by {steps_default:e} (1e-8), {steps:e} (nominal tolerance)");
        assert!(steps <= 1e-3, "QP {j}: steps off by {steps:e}");
        let obj = (x.objective - b.objective).abs() / (1.0 + x.objective.abs());
        assert!(
            obj <= 10.0 * NOMINAL_QP_TOLERANCE,
            "QP {j}: objective off by {obj:e}"
        );
        it_default += a.iterations;
        it_loose += b.iterations;
    }
    println!("iterations: 1e-8 {it_default}, nominal tolerance {it_loose}");
    assert!(it_loose < it_default, "1e-8 {it_default}, loose {it_loose}");
}

/// `a` and `b` the same to the bit: status, iterations, objective and every primal and dual.
fn assert_same_solve(
    what: &str,
    (sa, a): (QpStatus, &QpSolution),
    (sb, b): (QpStatus, &QpSolution),
) {
    assert_eq!(sa, sb, "{what}: status");
    assert_eq!(a.iterations, b.iterations, "{what}: iterations");
    assert!(
        a.objective.to_bits() == b.objective.to_bits() || a.objective.is_nan(),
        "{what}: objective {} against {}",
        a.objective,
        b.objective
    );
    assert_eq!(max_diff(a, b), 0.0, "{what}: the solutions differ");
}

/// `qp` with the vectors of `other` (the dynamics' right-hand sides, the gradients, the
/// control bounds and the rows' right-hand sides) and its own matrices.
fn with_vectors_of(qp: &MpcQp, other: &MpcQp) -> MpcQp {
    let mut out = qp.clone();
    for (blk, o) in out.dynamics.iter_mut().zip(&other.dynamics) {
        blk.rhs = o.rhs;
    }
    out.gx.clone_from(&other.gx);
    out.gu.clone_from(&other.gu);
    out.u_lo.clone_from(&other.u_lo);
    out.u_hi.clone_from(&other.u_hi);
    for (row, o) in out.node_rows.iter_mut().zip(&other.node_rows) {
        (row.lo, row.hi) = (o.lo, o.hi);
    }
    if let (Some(cv), Some(o)) = (&mut out.cvar, &other.cvar) {
        cv.b_plus.clone_from(&o.b_plus);
        cv.b_minus.clone_from(&o.b_minus);
        cv.b_sum = o.b_sum;
    }
    out
}

/// A solve of a QP whose matrices the backend has prepared (`prepare_matrices`) or solved
/// condenses only its vectors (`solve_prepared`), and gives the whole solve's bits: on random
/// QPs with every vector changed, warm after a solve and cold after a preparation, and on real
/// risk-averse QPs whose node 0 moved (the prepared tick's QP).
#[test]
fn a_prepared_solve_of_new_vectors_is_the_whole_solve_bit_for_bit() {
    for m in [0, 3] {
        let d = dims(6, m, 2);
        for seed in 200..204 {
            let (qp, _) = random_qp(&mut rng(seed), d, &Shape::default());
            let (other, _) = random_qp(&mut rng(seed + 50), d, &Shape::default());
            let moved = with_vectors_of(&qp, &other);
            let what = format!("M = {m}, seed {seed}");
            // warm, after a solve of the first QP
            let (mut whole, mut prepared) = (ipm(&d), ipm(&d));
            let (mut a, mut b) = (QpSolution::new(&d), QpSolution::new(&d));
            assert_same_solve(
                &what,
                (whole.solve(&qp, &mut a), &a),
                (prepared.solve(&qp, &mut b), &b),
            );
            let sa = whole.solve(&moved, &mut a);
            let sb = prepared.solve_prepared(&moved, &mut b, None);
            assert_same_solve(&format!("{what}, warm"), (sa, &a), (sb, &b));
            // cold, after a preparation
            let (mut whole, mut prepared) = (ipm(&d), ipm(&d));
            prepared.prepare_matrices(&qp, None);
            let sa = whole.solve(&moved, &mut a);
            let sb = prepared.solve_prepared(&moved, &mut b, None);
            assert_same_solve(&format!("{what}, cold"), (sa, &a), (sb, &b));
        }
    }
    let qps = real_qps(10, 2);
    let d = qps[0].dims;
    let (mut whole, mut prepared) = (ipm(&d), ipm(&d));
    let (mut a, mut b) = (QpSolution::new(&d), QpSolution::new(&d));
    for (j, qp) in qps.iter().enumerate() {
        prepared.prepare_matrices(qp, None);
        let mut moved = qp.clone();
        for i in 0..d.chains() {
            moved.dynamics[d.interval(i, 0)].rhs += VecX::repeat(0.01 * (i as f64 + 1.0));
        }
        let sa = whole.solve(&moved, &mut a);
        let sb = prepared.solve_prepared(&moved, &mut b, None);
        assert!(sa.is_usable(), "real QP {j}: {sa:?}");
        assert_same_solve(&format!("real QP {j}"), (sa, &a), (sb, &b));
    }
}

/// Without a preparation `solve_prepared` condenses the whole QP, and a preparation that
/// failed (a singular `C` block) leaves nothing prepared: the solve reports the numerical
/// error, not a solution of the matrices before.
#[test]
fn a_prepared_solve_without_a_good_preparation_condenses_the_whole_qp() {
    let d = dims(4, 2, 1);
    let (qp, _) = random_qp(&mut rng(31), d, &Shape::default());
    let (mut a, mut b) = (QpSolution::new(&d), QpSolution::new(&d));
    let sa = ipm(&d).solve(&qp, &mut a);
    let sb = ipm(&d).solve_prepared(&qp, &mut b, None);
    assert_same_solve("unprepared", (sa, &a), (sb, &b));
    let mut singular = qp.clone();
    singular.dynamics[5].c = MatXX::zeros();
    let mut backend = ipm(&d);
    backend.prepare_matrices(&qp, None);
    backend.prepare_matrices(&singular, None);
    assert_eq!(
        backend.solve_prepared(&singular, &mut b, None),
        QpStatus::NumericalError
    );
}

/// A particle whose linearization is so unstable that its condensed sensitivities pass
/// `sensitivity_cap` (here `≈ 4¹⁶`) cannot be condensed: the solve is a `NumericalError` at
/// once, where uncapped the IPM spends its iterations on a Hessian swamped by rounding and
/// returns a step far off clarabel's. A stable QP gives the same bits with or without the cap.
#[test]
fn a_particle_beyond_the_sensitivity_cap_is_a_numerical_error_at_once() {
    let d = dims(16, 3, 1);
    let (mut qp, _) = random_qp(&mut rng(41), d, &Shape::default());
    let uncapped = CondensedIpmSettings {
        sensitivity_cap: f64::INFINITY,
        ..tight_ipm()
    };
    let mut ours = CondensedIpm::setup(&d, &tight_ipm()).unwrap();
    let mut free = CondensedIpm::setup(&d, &uncapped).unwrap();
    let (mut a, mut b) = (QpSolution::new(&d), QpSolution::new(&d));
    assert_eq!(ours.solve(&qp, &mut a), QpStatus::Solved);
    assert_eq!(free.solve(&qp, &mut b), QpStatus::Solved);
    assert_eq!(max_diff(&a, &b), 0.0);

    // particle 2: P = −C⁻¹A ≈ 4 I, so S_16 reaches ≈ 4¹⁶ ≈ 4e9
    for k in 0..d.horizon {
        qp.dynamics[d.interval(2, k)].a *= 4.0;
    }
    let mut reference = QpSolution::new(&d);
    let mut theirs = ClarabelBackend::setup(&d, &tight_clarabel()).unwrap();
    let status = theirs.solve(&qp, &mut reference);
    assert!(status.is_usable(), "clarabel: {status:?}");
    let mut rough = QpSolution::new(&d);
    let status = free.solve(&qp, &mut rough);
    assert_ne!(status, QpStatus::Solved);
    let (steps, _) = primal_diff(&rough, &reference);
    assert!(
        !status.is_usable() || steps > 1.0,
        "uncapped: {status:?}, {steps:e}"
    );

    let mut sol = QpSolution::new(&d);
    assert_eq!(ours.solve(&qp, &mut sol), QpStatus::NumericalError);
    assert_eq!(sol.iterations, 0);
}

/// A cap that is not a positive number is a setup error.
#[test]
fn a_bad_sensitivity_cap_is_a_setup_error() {
    let d = dims(8, 2, 1);
    for cap in [0.0, -1.0, f64::NAN] {
        let set = CondensedIpmSettings {
            sensitivity_cap: cap,
            ..CondensedIpmSettings::default()
        };
        assert!(
            matches!(
                CondensedIpm::setup(&d, &set),
                Err(SetupError::Settings { .. })
            ),
            "cap {cap}"
        );
    }
}

/// Near the end of a solve a step can go backwards: a residual grows by orders of magnitude
/// in one step, because the weights `z/s` reach `1e13` and the direction loses its accuracy.
/// With `stop_going_backwards`, once an iterate has met the reduced tolerances the solve stops
/// at such a step and returns the last such iterate as AlmostSolved: stationary in the full
/// space and clarabel's solution. Without the rule (the default) the same QPs end on a later
/// iterate far from stationary, or take more iterations.
#[test]
fn a_step_that_goes_backwards_ends_the_solve_with_the_iterate_before_it() {
    let off = CondensedIpmSettings::default();
    assert!(!off.stop_going_backwards);
    let on = CondensedIpmSettings {
        stop_going_backwards: true,
        ..off.clone()
    };
    let (mut found, mut worse_without) = (0, 0);
    for m in [1, 4] {
        let d = dims(32, m, 1);
        let mut with = CondensedIpm::setup(&d, &on).unwrap();
        let mut without = CondensedIpm::setup(&d, &off).unwrap();
        let mut reference = ClarabelBackend::setup(&d, &tight_clarabel()).unwrap();
        let (mut a, mut b, mut r) = (
            QpSolution::new(&d),
            QpSolution::new(&d),
            QpSolution::new(&d),
        );
        for seed in 0..300 {
            let (qp, _) = random_qp(&mut rng(seed), d, &Shape::default());
            with.reset_warm_start();
            let status = with.solve(&qp, &mut a);
            if !with.stats().went_backwards {
                continue;
            }
            found += 1;
            let what = format!("M = {m}, seed {seed}");
            assert_eq!(status, QpStatus::AlmostSolved, "{what}");
            let rel = kkt::relative_residuals(&qp, &a).max();
            assert!(rel <= 1e-5, "{what}: full-space residual {rel:e}");
            assert_eq!(reference.solve(&qp, &mut r), QpStatus::Solved, "{what}");
            let (primal, _) = primal_diff(&a, &r);
            assert!(
                primal <= 1e-6,
                "{what}: {primal:e} from clarabel's solution"
            );

            without.reset_warm_start();
            let status_without = without.solve(&qp, &mut b);
            assert!(!without.stats().went_backwards);
            assert!(
                b.iterations >= a.iterations,
                "{what}: fewer iterations without"
            );
            let rel_without = kkt::relative_residuals(&qp, &b).max();
            println!(
                "{what}: {} iterations, residual {rel:.1e}; without the rule {status_without:?} \
                 after {}, residual {rel_without:.1e}",
                a.iterations, b.iterations
            );
            if rel_without > 1e3 * rel.max(1e-7) || b.iterations > a.iterations + 5 {
                worse_without += 1;
            }
        }
    }
    assert!(found >= 3, "only {found} QPs went backwards");
    assert!(
        2 * worse_without >= found,
        "only {worse_without} of {found} were worse without the rule"
    );
}
