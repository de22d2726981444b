//! The particles' LQR gains (`controller::lqr`) on the shipped racing line, for θ̄ and the
//! ten Table I MPC samples: the Riccati recursions converge to their fixed points, the lap's
//! closed loop contracts (monodromy, and a simulated deviation), the frozen gains contract at
//! every node, the periodic gains cost no more than the frozen ones, the `t` column is zero,
//! the schedule interpolates periodically, `install` writes what it should, and bad settings
//! are refused. docs/lqr.md reports the numbers these tests print (`--nocapture`).

use std::time::Instant;

use controller::lqr::{
    self, GainL, GainSchedule, InstallError, IntervalModel, LapLqr, LinearModel, LqrError,
    LqrMethod, LqrSettings, LqrSettingsError, MatL, NXL,
};
use controller::ocp::{Ocp, Scaling};
use controller::reference::{Reference, ReferenceFile};
use controller::settings::MpcSettings;
use model::vehicle::ix;
use model::{NU, NX, TireParams, TireSets, Vehicle, VehicleConfig};
use nalgebra::{SMatrix, SVector};

const RACING_LINE: &str = include_str!("../../config/reference/racing_line.json");

fn reference() -> Reference {
    ReferenceFile::from_json("racing_line.json", RACING_LINE)
        .unwrap()
        .reference("racing_line.json", 0.0)
        .unwrap()
}

fn vehicle() -> Vehicle {
    VehicleConfig::builtin().chassis
}

/// θ̄ then the 10 MPC samples of Table I, each with a label.
fn thetas() -> Vec<(String, TireParams)> {
    let sets = TireSets::builtin();
    let mut out = vec![("θ̄".to_owned(), sets.nominal)];
    out.extend(
        sets.mpc
            .iter()
            .enumerate()
            .map(|(i, t)| (format!("θ^{}", i + 1), *t)),
    );
    out
}

/// Spectral radius of a real square matrix (eigenvalues from its real Schur form).
fn spectral_radius(m: &MatL) -> f64 {
    m.complex_eigenvalues()
        .iter()
        .map(|z| z.norm())
        .fold(0.0, f64::max)
}

fn max(it: impl Iterator<Item = f64>) -> f64 {
    it.fold(f64::NEG_INFINITY, f64::max)
}

fn min(it: impl Iterator<Item = f64>) -> f64 {
    it.fold(f64::INFINITY, f64::min)
}

/// One θ's lap model and its LQR.
struct Solved {
    name: String,
    model: LinearModel,
    lqr: LapLqr,
}

impl Solved {
    fn n(&self) -> usize {
        self.lqr.gains.len()
    }

    fn iv(&self, k: usize) -> &IntervalModel {
        &self.model.intervals()[k]
    }

    /// Closed loop of the zero-order-hold design model at node `k`, `Φ_k − Γ_k K_k`.
    fn zoh(&self, k: usize) -> MatL {
        self.iv(k).closed_loop(&self.lqr.gains[k])
    }

    /// The RA-OCP's own (implicit trapezoidal) closed loop of interval `k`.
    fn implicit(&self, k: usize) -> MatL {
        let next = &self.lqr.gains[(k + 1) % self.n()];
        self.iv(k)
            .implicit_closed_loop(&self.lqr.gains[k], next)
            .expect("E − D K is invertible")
    }

    /// Product of the closed loops of one lap, node 0 → node n ≡ 0.
    fn monodromy(&self, step: fn(&Self, usize) -> MatL) -> MatL {
        (0..self.n()).fold(MatL::identity(), |acc, k| step(self, k) * acc)
    }
}

fn solve_all(settings: &LqrSettings) -> Vec<Solved> {
    let (veh, reference) = (vehicle(), reference());
    thetas()
        .into_iter()
        .map(|(name, theta)| {
            let model = LinearModel::lap(&veh, &reference, &theta, settings.grid_m).unwrap();
            let lqr = lqr::lap_lqr(&model, settings).unwrap_or_else(|e| panic!("{name}: {e}"));
            Solved { name, model, lqr }
        })
        .collect()
}

fn frozen() -> LqrSettings {
    LqrSettings {
        method: LqrMethod::Frozen,
        ..LqrSettings::default()
    }
}

/// Bryson scaling `diag(1 / tolerated deviation)` of the regulated states.
fn bryson_scale() -> MatL {
    MatL::from_diagonal(&SVector::from(
        lqr::DEFAULT_STATE_DEVIATION.map(|d| 1.0 / d),
    ))
}

#[test]
fn lap_grid_is_about_the_mpc_step() {
    let s = LqrSettings::default();
    let r = reference();
    let m = LinearModel::lap(&vehicle(), &r, &TireSets::builtin().nominal, s.grid_m).unwrap();
    let n = m.intervals().len();
    assert!((n as f64 * m.ds_m() - r.lap_m()).abs() < 1e-9);
    assert!((m.ds_m() - 3.0).abs() < 0.02, "Δs = {}", m.ds_m());
    assert!((150..=250).contains(&n), "{n} intervals");
}

#[test]
fn seven_state_model_is_the_full_model_reduced() {
    // The 8-state zero-order-hold model's leading blocks equal the 7-state model: t feeds
    // nothing, and t itself is carried over unchanged (its column of Φ is e_t).
    let (veh, r) = (vehicle(), reference());
    let theta = TireSets::builtin().mpc[0];
    for s in [0.0, 123.0, 240.0, 470.0] {
        let (p0, p1) = (r.at(s), r.at(s + 3.0));
        let lin = model::trapezoid::linearize_interval(
            &veh, 3.0, &p0.x, &p0.u, &p1.x, &p1.u, &theta, p0.kappa, p1.kappa,
        );
        let iv = IntervalModel::from_interval(&lin).unwrap();
        let e_inv = lin.dx_k1.try_inverse().unwrap();
        let phi = -e_inv * lin.dx_k;
        let gamma = -e_inv * (lin.du_k + lin.du_k1);
        let close = |a: f64, b: f64, scale: f64| (a - b).abs() <= 1e-9 * (1.0 + scale);
        for i in 0..NXL {
            for j in 0..NXL {
                assert!(close(phi[(i, j)], iv.phi[(i, j)], phi.abs().max()));
            }
            for j in 0..NU {
                assert!(close(gamma[(i, j)], iv.gamma[(i, j)], gamma.abs().max()));
            }
        }
        for i in 0..NX {
            let expect = if i == ix::T { 1.0 } else { 0.0 };
            assert!((phi[(i, ix::T)] - expect).abs() < 1e-12);
        }
    }
}

/// `K = (R + ΓᵀPΓ)⁻¹ΓᵀPΦ` and `Q + ΦᵀPΦ − ΦᵀPΓ K` (the textbook form, not the Joseph form
/// the module uses), for an independent check of the fixed points.
fn textbook_step(iv: &IntervalModel, s: &LqrSettings, p: &MatL) -> (GainL, MatL) {
    let (q, r) = (s.q(), s.r());
    let k = (r + iv.gamma.transpose() * p * iv.gamma)
        .try_inverse()
        .unwrap()
        * iv.gamma.transpose()
        * p
        * iv.phi;
    let p_new = q + iv.phi.transpose() * p * iv.phi - iv.phi.transpose() * p * iv.gamma * k;
    (k, p_new)
}

#[test]
fn periodic_riccati_converges_to_its_fixed_point() {
    let s = LqrSettings::default();
    for sol in solve_all(&s) {
        let n = sol.n();
        assert!(
            sol.lqr.iterations <= 10,
            "{}: {} laps",
            sol.name,
            sol.lqr.iterations
        );
        assert!(
            sol.lqr.change <= s.tolerance,
            "{}: {}",
            sol.name,
            sol.lqr.change
        );
        // One more lap from the converged P_{k+1} reproduces every P_k and K_k.
        let (mut dp, mut dk) = (0.0_f64, 0.0_f64);
        for k in 0..n {
            let (gain, p) = textbook_step(sol.iv(k), &s, &sol.lqr.cost_to_go[(k + 1) % n]);
            let pk = &sol.lqr.cost_to_go[k];
            dp = dp.max((p - pk).norm() / pk.norm());
            dk = dk.max((gain - sol.lqr.gains[k]).norm() / sol.lqr.gains[k].norm());
            // P_k is symmetric positive definite (Q has no zero weight by default).
            assert!((pk - pk.transpose()).norm() <= 1e-12 * pk.norm());
            assert!(
                pk.cholesky().is_some(),
                "{}: P_{k} not positive definite",
                sol.name
            );
        }
        println!(
            "{}: {} laps, last change {:.1e}, fixed-point residual P {dp:.1e} K {dk:.1e}",
            sol.name, sol.lqr.iterations, sol.lqr.change
        );
        assert!(
            dp < 1e-7 && dk < 1e-6,
            "{}: P {dp:.1e}, K {dk:.1e}",
            sol.name
        );
    }
}

#[test]
fn frozen_riccati_converges_at_every_node() {
    let s = frozen();
    for sol in solve_all(&s) {
        assert!(sol.lqr.change <= s.tolerance);
        for k in 0..sol.n() {
            let (_, p) = textbook_step(sol.iv(k), &s, &sol.lqr.cost_to_go[k]);
            let pk = &sol.lqr.cost_to_go[k];
            assert!((p - pk).norm() <= 1e-6 * pk.norm(), "{} node {k}", sol.name);
        }
        println!(
            "{}: at most {} iterations per node",
            sol.name, sol.lqr.iterations
        );
    }
}

#[test]
fn lap_closed_loop_contracts() {
    // The monodromy (product of the n closed-loop matrices of one lap) has spectral radius
    // well below 1, for the design model and for the RA-OCP's implicit trapezoidal closed loop.
    for (label, settings) in [("periodic", LqrSettings::default()), ("frozen", frozen())] {
        for sol in solve_all(&settings) {
            let rz = spectral_radius(&sol.monodromy(Solved::zoh));
            let ri = spectral_radius(&sol.monodromy(Solved::implicit));
            println!(
                "{label} {}: monodromy ρ zoh {rz:.2e} implicit {ri:.2e}",
                sol.name
            );
            assert!(
                rz < 1e-3 && ri < 1e-3,
                "{label} {}: {rz:.2e} {ri:.2e}",
                sol.name
            );
        }
    }
}

#[test]
fn every_horizon_of_the_lap_contracts_under_the_particles_feedback() {
    // Issue 4: the gains stabilize each particle's linearized closed loop along the horizon.
    // The product of the RA-OCP's implicit closed loops over every window of N = 32 intervals
    // (one MPC horizon, wherever on the lap it starts) has spectral radius below 1, for θ̄
    // and every Table I sample, though single nodes in the turns may expand (docs/lqr.md).
    const HORIZON: usize = 32;
    for sol in solve_all(&LqrSettings::default()) {
        let n = sol.n();
        let worst = max((0..n).map(|k0| {
            let window =
                (k0..k0 + HORIZON).fold(MatL::identity(), |acc, k| sol.implicit(k % n) * acc);
            spectral_radius(&window)
        }));
        println!("{}: worst horizon ρ {worst:.3}", sol.name);
        assert!(
            worst < 1.0,
            "{}: a horizon's closed loop has ρ = {worst:.3}",
            sol.name
        );
    }
}

#[test]
fn a_deviation_shrinks_over_one_lap() {
    // Simulate the implicit closed loop δx_{k+1} = M_k δx_k around one lap from a deviation of
    // one tolerated unit in every state (alternating signs), started at several nodes; the
    // Bryson-weighted norm shrinks by orders of magnitude.
    let w = bryson_scale();
    let x0 = SVector::<f64, NXL>::from_fn(|i, _| {
        lqr::DEFAULT_STATE_DEVIATION[i] * if i % 2 == 0 { 1.0 } else { -1.0 }
    });
    for sol in solve_all(&LqrSettings::default()) {
        let n = sol.n();
        for start in [0, n / 4, n / 3, n / 2, 3 * n / 4] {
            let mut x = x0;
            let mut peak = 0.0_f64;
            for j in 0..n {
                x = sol.implicit((start + j) % n) * x;
                peak = peak.max((w * x).norm());
            }
            let ratio = (w * x).norm() / (w * x0).norm();
            assert!(
                ratio < 1e-2,
                "{} from node {start}: ratio {ratio:.2e}",
                sol.name
            );
            assert!(peak.is_finite());
        }
    }
}

#[test]
fn frozen_gains_contract_at_every_node() {
    // By construction the frozen gain stabilizes its own node's design model.
    for sol in solve_all(&frozen()) {
        let radii: Vec<f64> = (0..sol.n()).map(|k| spectral_radius(&sol.zoh(k))).collect();
        let worst = max(radii.iter().copied());
        let imp: Vec<f64> = (0..sol.n())
            .map(|k| spectral_radius(&sol.implicit(k)))
            .collect();
        println!(
            "frozen {}: node ρ zoh [{:.3}, {worst:.3}], implicit [{:.3}, {:.3}] ({} ≥ 1)",
            sol.name,
            min(radii.iter().copied()),
            min(imp.iter().copied()),
            max(imp.iter().copied()),
            imp.iter().filter(|&&v| v >= 1.0).count(),
        );
        assert!(worst < 1.0, "{}: {worst}", sol.name);
    }
}

#[test]
fn periodic_gains_contract_at_every_node_of_the_straights() {
    // Node by node the periodic gains are contracting wherever the car is not at the limit.
    // In the turns some nodes' closed loops expand (up to ρ ≈ 1.10; docs/lqr.md): at the
    // braking entry the front axle sits at its sliding threshold (zero cornering stiffness
    // under θ̄, fully sliding under the low-μ samples), at the apex the rear one does while
    // the rear torque changes sign; the periodic LQR defers to the nodes before and after,
    // and the lap as a whole contracts (`lap_closed_loop_contracts`).
    let (r, s) = (reference(), LqrSettings::default());
    for sol in solve_all(&s) {
        let ds = sol.model.ds_m();
        let mut checked = 0;
        for k in 0..sol.n() {
            let straight = [k, k + 1]
                .iter()
                .all(|&j| r.kappa(j as f64 * ds).abs() < 1e-3);
            if straight {
                checked += 1;
                let (rz, ri) = (
                    spectral_radius(&sol.zoh(k)),
                    spectral_radius(&sol.implicit(k)),
                );
                assert!(rz < 1.0 && ri < 1.0, "{} node {k}: {rz} {ri}", sol.name);
            }
        }
        assert!(checked > 20, "{checked} straight nodes");
        let all: Vec<f64> = (0..sol.n()).map(|k| spectral_radius(&sol.zoh(k))).collect();
        let imp: Vec<f64> = (0..sol.n())
            .map(|k| spectral_radius(&sol.implicit(k)))
            .collect();
        println!(
            "periodic {}: node ρ zoh [{:.3}, {:.3}] ({} nodes ≥ 1), implicit [{:.3}, {:.3}] ({} ≥ 1)",
            sol.name,
            min(all.iter().copied()),
            max(all.iter().copied()),
            all.iter().filter(|&&v| v >= 1.0).count(),
            min(imp.iter().copied()),
            max(imp.iter().copied()),
            imp.iter().filter(|&&v| v >= 1.0).count(),
        );
    }
}

#[test]
fn periodic_gains_cost_no_more_than_frozen_gains() {
    // The periodic LQR is optimal for the lap: the lap cost-to-go of the frozen gains (their
    // periodic Lyapunov recursion) dominates the periodic P_k at every node.
    let (s, f) = (LqrSettings::default(), frozen());
    let (q, r) = (s.q(), s.r());
    let wi = bryson_scale().try_inverse().unwrap();
    for (per, frz) in solve_all(&s).iter().zip(solve_all(&f)) {
        let n = per.n();
        let mut p = vec![q; n];
        for _ in 0..50 {
            for k in (0..n).rev() {
                let (g, acl) = (&frz.lqr.gains[k], frz.zoh(k));
                p[k] = q + g.transpose() * r * g + acl.transpose() * p[(k + 1) % n] * acl;
            }
        }
        let mut worst = f64::INFINITY;
        for k in 0..n {
            let pp = &per.lqr.cost_to_go[k];
            let d = (p[k] - pp).symmetric_eigenvalues().min() / pp.norm();
            worst = worst.min(d);
        }
        let mean = |ps: &[MatL]| ps.iter().map(|m| (wi * m * wi).trace()).sum::<f64>() / n as f64;
        println!(
            "{}: mean tr(P) in Bryson units, periodic {:.1}, frozen {:.1}",
            per.name,
            mean(&per.lqr.cost_to_go),
            mean(&p)
        );
        assert!(worst > -1e-8, "{}: {worst:.2e}", per.name);
    }
}

#[test]
fn schedule_has_zero_t_column_and_interpolates_periodically() {
    let (veh, r, s) = (vehicle(), reference(), LqrSettings::default());
    let schedules = lqr::gain_schedules(&veh, &r, &TireSets::builtin().mpc, &s).unwrap();
    assert_eq!(schedules.len(), 10);
    for sched in &schedules {
        let (n, ds) = (sched.gains().len(), sched.ds_m());
        assert!((sched.lap_m() - r.lap_m()).abs() < 1e-9);
        for g in sched.gains() {
            assert!(g.column(ix::T).iter().all(|&v| v == 0.0));
            assert!(g.iter().all(|v| v.is_finite()));
            assert!(g.norm() > 0.0);
        }
        for j in [0, 1, n / 2, n - 1] {
            let s_j = j as f64 * ds;
            let at = sched.gain_at(s_j);
            assert!((at - sched.gains()[j]).norm() <= 1e-9 * sched.gains()[j].norm());
            let lap = sched.lap_m();
            for shift in [lap, -lap, 3.0 * lap] {
                assert!(
                    (sched.gain_at(s_j + 0.4 * ds + shift) - sched.gain_at(s_j + 0.4 * ds)).norm()
                        <= 1e-9 * sched.gains()[j].norm()
                );
            }
            let mid = sched.gain_at(s_j + 0.5 * ds);
            let expect = (sched.gains()[j] + sched.gains()[(j + 1) % n]) * 0.5;
            assert!((mid - expect).norm() <= 1e-9 * expect.norm());
        }
    }
}

fn ocp_with_particles(m: usize) -> Ocp {
    let cfg = VehicleConfig::builtin();
    let sets = TireSets::builtin();
    let mut theta = vec![sets.nominal];
    theta.extend((0..m).map(|i| sets.mpc[i % sets.mpc.len()]));
    Ocp::new(
        cfg.chassis,
        cfg.limits,
        theta,
        MpcSettings::default().ocp(),
        Scaling::default(),
    )
    .unwrap()
}

#[test]
fn install_writes_the_schedule_at_the_horizon_nodes() {
    let (veh, r, s) = (vehicle(), reference(), LqrSettings::default());
    let sets = TireSets::builtin();
    let schedules = lqr::gain_schedules(&veh, &r, &sets.mpc, &s).unwrap();
    let mut ocp = ocp_with_particles(10);
    let s0 = r.lap_m() - 40.0; // the horizon wraps past s = 0
    lqr::install(&mut ocp, &schedules, s0).unwrap();
    let dims = *ocp.dims();
    for i in 1..=dims.particles {
        for k in 0..=dims.horizon {
            let expect = schedules[i - 1].gain_at(s0 + k as f64 * ocp.settings().ds_m);
            assert_eq!(*ocp.gain(i, k), expect, "particle {i} node {k}");
        }
    }
    assert_eq!(
        lqr::install(&mut ocp, &schedules[..9], s0),
        Err(InstallError::ParticleCount {
            particles: 10,
            schedules: 9
        })
    );
}

#[test]
fn the_wheel_speed_gain_floor_bounds_the_rear_torque_gain_and_nothing_else() {
    let (veh, r, theta) = (vehicle(), reference(), TireSets::builtin().mpc[0]);
    let plain = lqr::gain_schedule(&veh, &r, &theta, &LqrSettings::default()).unwrap();
    let floored = LqrSettings {
        wheel_speed_gain_min: 300.0,
        ..LqrSettings::default()
    };
    let floored = lqr::gain_schedule(&veh, &r, &theta, &floored).unwrap();
    let (tau_r, omega_r) = (model::vehicle::iu::TAU_R, model::vehicle::ix::OMEGA_R);
    // The LQR around the dry line picks a negative wheel-speed gain somewhere (docs/mpc.md).
    assert!(plain.gains().iter().any(|k| k[(tau_r, omega_r)] < 0.0));
    for (p, f) in plain.gains().iter().zip(floored.gains()) {
        for row in 0..p.nrows() {
            for col in 0..p.ncols() {
                let want = if (row, col) == (tau_r, omega_r) {
                    p[(row, col)].max(300.0)
                } else {
                    p[(row, col)]
                };
                assert_eq!(f[(row, col)], want, "gain ({row}, {col})");
            }
        }
    }
}

#[test]
fn bad_settings_are_refused() {
    fn copy_error<E: Copy + Eq + std::error::Error>(e: E) -> E {
        e
    }
    let ok = LqrSettings::default();
    assert_eq!(ok.validate(), Ok(()));
    let cases: [(LqrSettings, LqrSettingsError); 10] = [
        (
            LqrSettings {
                state_weights: [1.0, 1.0, -1.0, 1.0, 1.0, 1.0, 1.0],
                ..ok
            },
            LqrSettingsError::StateWeight(2),
        ),
        (
            LqrSettings {
                state_weights: [1.0, 1.0, 1.0, 1.0, 1.0, f64::NAN, 1.0],
                ..ok
            },
            LqrSettingsError::StateWeight(5),
        ),
        (
            LqrSettings {
                control_weights: [1.0, 0.0, 1.0],
                ..ok
            },
            LqrSettingsError::ControlWeight(1),
        ),
        (
            LqrSettings {
                control_weights: [f64::INFINITY, 1.0, 1.0],
                ..ok
            },
            LqrSettingsError::ControlWeight(0),
        ),
        (LqrSettings { grid_m: 0.0, ..ok }, LqrSettingsError::Grid),
        (
            LqrSettings {
                grid_m: f64::NAN,
                ..ok
            },
            LqrSettingsError::Grid,
        ),
        (
            LqrSettings {
                tolerance: -1e-9,
                ..ok
            },
            LqrSettingsError::Tolerance,
        ),
        (
            LqrSettings {
                max_iterations: 0,
                ..ok
            },
            LqrSettingsError::MaxIterations,
        ),
        (
            LqrSettings {
                wheel_speed_gain_min: -1.0,
                ..ok
            },
            LqrSettingsError::WheelSpeedGain,
        ),
        (
            LqrSettings {
                wheel_speed_gain_min: f64::INFINITY,
                ..ok
            },
            LqrSettingsError::WheelSpeedGain,
        ),
    ];
    let (veh, r, theta) = (vehicle(), reference(), TireSets::builtin().nominal);
    for (bad, want) in cases {
        assert_eq!(bad.validate().map_err(copy_error), Err(want));
        assert_eq!(
            lqr::gain_schedule(&veh, &r, &theta, &bad).map_err(copy_error),
            Err(LqrError::Settings(want))
        );
    }
    // A zero state weight is allowed (a state left unregulated).
    let zero_q = LqrSettings {
        state_weights: [0.0, 1.0, 1.0, 0.0, 0.0, 1.0, 1.0],
        ..ok
    };
    assert!(lqr::gain_schedule(&veh, &r, &theta, &zero_q).is_ok());
    // Too few laps to converge is reported, not returned as gains.
    let short = LqrSettings {
        max_iterations: 1,
        ..ok
    };
    assert_eq!(
        lqr::gain_schedule(&veh, &r, &theta, &short),
        Err(LqrError::NotConverged { iterations: 1 })
    );
}

/// Median of `reps` timings of `f` [s].
fn median_time(reps: usize, mut f: impl FnMut()) -> f64 {
    let mut t: Vec<f64> = (0..reps)
        .map(|_| {
            let t0 = Instant::now();
            f();
            t0.elapsed().as_secs_f64()
        })
        .collect();
    t.sort_by(f64::total_cmp);
    t[reps / 2]
}

#[test]
#[ignore = "timing; run with --release -- --ignored --nocapture"]
fn timing() {
    let (veh, r, s) = (vehicle(), reference(), LqrSettings::default());
    let sets = TireSets::builtin();
    let theta = sets.mpc[0];
    let model = LinearModel::lap(&veh, &r, &theta, s.grid_m).unwrap();
    let n = model.intervals().len();
    let t_model = median_time(21, || {
        std::hint::black_box(LinearModel::lap(&veh, &r, &theta, s.grid_m).unwrap());
    });
    let t_riccati = median_time(21, || {
        std::hint::black_box(lqr::lap_lqr(&model, &s).unwrap());
    });
    let t_frozen = median_time(5, || {
        std::hint::black_box(lqr::lap_lqr(&model, &frozen()).unwrap());
    });
    let t_schedule = median_time(21, || {
        std::hint::black_box(lqr::gain_schedule(&veh, &r, &theta, &s).unwrap());
    });
    println!(
        "one schedule ({n} nodes): {:.3} ms = linearize {:.3} ms + periodic Riccati {:.3} ms; \
         frozen Riccati {:.3} ms",
        t_schedule * 1e3,
        t_model * 1e3,
        t_riccati * 1e3,
        t_frozen * 1e3
    );
    // Per tick along the horizon instead: linearize N + 1 nodes and run N Riccati steps from
    // a terminal cost-to-go, per particle.
    let horizon = MpcSettings::default().horizon;
    let terminal = lqr::lap_lqr(&model, &s).unwrap().cost_to_go[0];
    let mut gains = vec![GainL::zeros(); horizon];
    let per_particle = median_time(101, || {
        let m = LinearModel::along(&veh, &r, &theta, 123.0, 3.0, horizon).unwrap();
        lqr::horizon_lqr_in_place(&m, &s, &terminal, &mut gains).unwrap();
        std::hint::black_box(&gains);
    });
    let horizon_model = LinearModel::along(&veh, &r, &theta, 123.0, 3.0, horizon).unwrap();
    let riccati_only = median_time(101, || {
        lqr::horizon_lqr_in_place(&horizon_model, &s, &terminal, &mut gains).unwrap();
        std::hint::black_box(&gains);
    });
    let schedules: Vec<GainSchedule> = lqr::gain_schedules(&veh, &r, &sets.mpc, &s).unwrap();
    let mut ocp10 = ocp_with_particles(10);
    let t_install10 = median_time(101, || lqr::install(&mut ocp10, &schedules, 321.0).unwrap());
    let many: Vec<GainSchedule> = (0..100).map(|i| schedules[i % 10].clone()).collect();
    let mut ocp100 = ocp_with_particles(100);
    let t_install100 = median_time(101, || lqr::install(&mut ocp100, &many, 321.0).unwrap());
    println!(
        "per tick along the horizon (N = {horizon}): {:.1} µs per particle ({:.1} µs of it \
         Riccati) → M = 10: {:.2} ms, M = 100: {:.1} ms; install precomputed: M = 10: {:.1} µs, \
         M = 100: {:.1} µs",
        per_particle * 1e6,
        riccati_only * 1e6,
        per_particle * 10.0 * 1e3,
        per_particle * 100.0 * 1e3,
        t_install10 * 1e6,
        t_install100 * 1e6
    );
    let _: SMatrix<f64, NU, NX> = schedules[0].gain_at(0.0);
}
