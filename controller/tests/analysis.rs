//! The trajectory analysis (paper §V): a solution's closed-loop particles satisfy their own
//! dynamics from the solution's initial state, particles equal to θ̄ reproduce the nominal,
//! and a risk-averse solution evaluated under its own samples reproduces its particle chains.

use controller::analysis::{AnalysisError, Problem, Solution, Trajectory};
use controller::lqr::{self, LqrSettings};
use controller::ocp::{SATURATION_BAND, soft_clamp};
use controller::reference::ReferenceFile;
use controller::settings::MpcSettings;
use controller::sqp::SqpSettings;
use model::vehicle::{self, ix};
use model::{NU, NX, TireSets, VehicleConfig};

/// Start on the back straight, turn 2's braking zone ahead (docs/mpc.md).
const S0: f64 = 340.0;

fn problem(horizon: usize) -> Problem {
    let veh = VehicleConfig::builtin();
    let mpc = MpcSettings {
        horizon,
        ..MpcSettings::default()
    };
    let file = ReferenceFile::builtin();
    Problem {
        veh: veh.chassis,
        limits: veh.limits,
        reference: file.reference("builtin", mpc.planning_margin_m).unwrap(),
        edges: file.reference("builtin", 0.0).unwrap(),
        mpc,
        sqp: SqpSettings::default(),
        lqr: LqrSettings::default(),
    }
}

fn start(p: &Problem, s: f64) -> [f64; NX] {
    let mut x = p.reference.at(s).x;
    x[ix::T] = s;
    x
}

/// Largest scaled trapezoidal residual of a trajectory, recomputed from the model with the
/// controls it records (independently of the assembler).
fn worst_residual(p: &Problem, t: &Trajectory) -> f64 {
    let scale = controller::ocp::Scaling::default().x;
    let xp: Vec<[f64; NX]> = (0..t.x.len())
        .map(|k| {
            let kappa = p.reference.kappa(t.s[k]);
            vehicle::path_derivative(&p.veh, &t.x[k], &t.u[k], &t.theta, kappa)
        })
        .collect();
    let mut worst = 0.0_f64;
    for k in 0..t.x.len() - 1 {
        for r in 0..NX {
            let f = t.x[k + 1][r] - t.x[k][r] - 0.5 * p.mpc.ds_m * (xp[k][r] + xp[k + 1][r]);
            worst = worst.max((f / scale[r]).abs());
        }
    }
    worst
}

fn ocp_solution(p: &Problem, iterations: usize) -> Solution {
    let nominal = TireSets::builtin().nominal;
    p.solve(nominal, &[], &start(p, S0), iterations).unwrap()
}

#[test]
fn particles_of_a_solution_satisfy_their_dynamics_from_its_initial_state() {
    let p = problem(24);
    let samples = TireSets::builtin().analysis;
    let solution = ocp_solution(&p, 20);
    let ev = p.evaluate(&solution, &samples).unwrap();
    assert_eq!(ev.particles.len(), samples.len());
    let x0 = solution.iterate.x[0];
    // The nominal is the solution's own chain, node for node.
    assert_eq!(ev.nominal.x, solution.iterate.x[..=p.mpc.horizon].to_vec());
    assert_eq!(ev.nominal.u, solution.iterate.u);
    for (i, t) in ev.particles.iter().enumerate() {
        assert_eq!(t.theta, samples[i]);
        assert!(
            t.complete(p.mpc.horizon),
            "θ^{} lost on the straight",
            i + 1
        );
        assert_eq!(
            t.x[0],
            x0,
            "θ^{} does not start at the initial state",
            i + 1
        );
        let r = worst_residual(&p, t);
        assert!(r < 1e-7, "θ^{}: scaled residual {r}", i + 1);
        // Under its own θ the particle is not the nominal.
        let dv = (t.x[p.mpc.horizon][ix::V] - ev.nominal.x[p.mpc.horizon][ix::V]).abs();
        assert!(dv > 1e-3, "θ^{} equals the nominal", i + 1);
    }
    // The controls are the feedback law of paper eq. 8 with the LQR gains of θ^i,
    // saturated as in the RA-OCP.
    let schedules = lqr::gain_schedules(&p.veh, &p.reference, &samples, &p.lqr).unwrap();
    let (lo, hi) = (p.limits.lower(), p.limits.upper());
    let mut feedback = 0.0_f64;
    for (t, schedule) in ev.particles.iter().zip(&schedules) {
        for k in 0..t.x.len() {
            let gain = schedule.gain_at(t.s[k]);
            for r in 0..NU {
                let mut u = solution.iterate.u[k][r];
                for c in 0..NX {
                    u -= gain[(r, c)] * (t.x[k][c] - ev.nominal.x[k][c]);
                }
                let band = SATURATION_BAND * (hi[r] - lo[r]);
                let u = soft_clamp(u, lo[r], hi[r], band).0;
                assert!((u - t.u[k][r]).abs() < 1e-9 * (1.0 + u.abs()), "node {k}");
                feedback = feedback.max((u - solution.iterate.u[k][r]).abs());
            }
        }
    }
    assert!(feedback > 1.0, "the feedback never acted: {feedback}");
    // The nominal under the same check: the solution's own (small) defect.
    assert!(worst_residual(&p, &ev.nominal) < 1e-3);
}

#[test]
fn particles_equal_to_the_nominal_follow_the_nominal() {
    let p = problem(24);
    let nominal = TireSets::builtin().nominal;
    let solution = ocp_solution(&p, 20);
    let ev = p.evaluate(&solution, &[nominal; 2]).unwrap();
    let n = p.mpc.horizon;
    for t in &ev.particles {
        assert!(t.complete(n));
        for k in 0..=n {
            let (a, b) = (&t.x[k], &ev.nominal.x[k]);
            // The particles' controls are saturated smoothly (a quarter of a 75 N m band
            // where the nominal sits at full throttle), so they run a hair off the nominal.
            assert!(
                (a[ix::V] - b[ix::V]).abs() < 0.05,
                "node {k}: v {a:?} {b:?}"
            );
            assert!((a[ix::E] - b[ix::E]).abs() < 0.01, "node {k}: e");
            assert!((a[ix::BETA] - b[ix::BETA]).abs() < 1e-3, "node {k}: β");
            assert!((a[ix::T] - b[ix::T]).abs() < 2e-3, "node {k}: t");
        }
    }
}

#[test]
fn a_risk_averse_solution_under_its_own_samples_reproduces_its_particles() {
    let p = problem(16);
    let tires = TireSets::builtin();
    let samples = [tires.analysis[1], tires.analysis[4]];
    let solution = p.solve(tires.nominal, &samples, &start(&p, S0), 4).unwrap();
    assert_eq!(solution.report.y.len(), 2);
    let ev = p.evaluate(&solution, &samples).unwrap();
    let n = p.mpc.horizon;
    for (i, t) in ev.particles.iter().enumerate() {
        assert!(t.complete(n));
        for k in 0..=n {
            let own = solution.iterate.x[(i + 1) * (n + 1) + k];
            for r in 0..NX {
                assert!(
                    (t.x[k][r] - own[r]).abs() < 1e-6 * (1.0 + own[r].abs()),
                    "θ^{} node {k} state {r}: {} vs {}",
                    i + 1,
                    t.x[k][r],
                    own[r]
                );
            }
        }
    }
}

#[test]
fn bad_inputs_are_errors() {
    let p = problem(8);
    let nominal = TireSets::builtin().nominal;
    let mut x = start(&p, S0);
    assert_eq!(
        p.solve(nominal, &[], &x, 0).unwrap_err(),
        AnalysisError::NoIterations
    );
    x[ix::V] = f64::NAN;
    assert_eq!(
        p.solve(nominal, &[], &x, 3).unwrap_err(),
        AnalysisError::InvalidState
    );
    let zero = problem(0);
    assert!(matches!(
        zero.solve(nominal, &[], &start(&zero, S0), 3),
        Err(AnalysisError::Settings(_))
    ));
    let solution = p.solve(nominal, &[], &start(&p, S0), 2).unwrap();
    assert!(matches!(
        problem(9).evaluate(&solution, &[nominal]),
        Err(AnalysisError::Horizon { .. })
    ));
}
