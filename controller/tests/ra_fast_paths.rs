//! The risk-averse tick's fast paths compute what the plain ones do: two threads plan
//! bit-identically to one, the fused shoot-and-linearize gives the iterate and the QP of
//! simulate → settle → linearize, bit for bit, the line-search trials' chord simulation
//! finds full Newton's particles to the Newton tolerance, trials stopped at the merit
//! bound leave the SQP's steps bit for bit as they were, and a QP whose node 0 moved after
//! it was linearized needs only its initial intervals redone.

mod mpc_support;

use controller::ocp::{Iterate, Ocp};
use controller::planner::Planner;
use controller::qp::condensed_ipm::CondensedIpm;
use controller::qp::{MpcQp, QpBackend, QpSolution, VecX};
use controller::reference::Reference;
use controller::rti::Plan;
use controller::settings::MpcSettings;
use controller::sqp::SqpSettings;
use model::TireSets;

fn thetas(m: usize) -> Vec<model::TireParams> {
    let tires = TireSets::builtin();
    std::iter::once(tires.nominal)
        .chain(tires.mpc_samples(m, 1).unwrap())
        .collect()
}

/// Everything of a plan but its timings.
fn same_plan(a: &Plan, b: &Plan) -> bool {
    a.s0 == b.s0
        && a.u == b.u
        && a.x == b.x
        && a.status == b.status
        && a.qp_status == b.qp_status
        && a.alpha == b.alpha
        && a.step == b.step
        && a.qp_iterations == b.qp_iterations
        && a.max_defect == b.max_defect
        && a.particles_lost == b.particles_lost
}

#[test]
fn two_threads_plan_bit_identically_to_one() {
    let settings = MpcSettings::default();
    let reference = mpc_support::reference(&settings);
    // M = 10 through turn 1 (particles lost and QPs failing on the way), and an odd M.
    for (m, ticks) in [(10, 60), (5, 20)] {
        let one = SqpSettings::default();
        let two = SqpSettings {
            threads: 2,
            ..SqpSettings::default()
        };
        let mut a = mpc_support::risk_averse_with(&settings, thetas(m), one);
        let mut b = mpc_support::risk_averse_with(&settings, thetas(m), two);
        let start = mpc_support::state_on_line(&reference, 10.0);
        assert!(same_plan(a.prime(&start, 20), b.prime(&start, 20)));
        let mut s = 10.0;
        for t in 0..ticks {
            let x = mpc_support::state_on_line(&reference, s);
            let (pa, pb) = (a.tick(&x).clone(), b.tick(&x));
            assert!(same_plan(&pa, pb), "M = {m}, tick {t}: plans differ");
            s += 1.5;
        }
    }
}

#[test]
fn one_or_two_threads_only() {
    let settings = MpcSettings::default();
    let ocp = mpc_support::ocp(&settings, thetas(2));
    for threads in [0, 3] {
        let sqp = SqpSettings {
            threads,
            ..SqpSettings::default()
        };
        let r = controller::sqp::Sqp::<controller::qp::condensed_ipm::CondensedIpm>::new(
            &ocp,
            &Default::default(),
            sqp,
        );
        assert!(r.is_err(), "threads = {threads} accepted");
    }
}

/// A planner's assembler and iterate after `ticks` ticks along the racing line from 10 m
/// (gains installed, a linearization and a QP solution in place).
fn warmed_up(
    m: usize,
    ticks: usize,
) -> (
    controller::risk::RiskAverse<controller::qp::condensed_ipm::CondensedIpm>,
    Reference,
) {
    let settings = MpcSettings::default();
    let reference = mpc_support::reference(&settings);
    let mut ra = mpc_support::risk_averse(&settings, thetas(m));
    let mut s = 10.0;
    for _ in 0..ticks {
        ra.tick(&mpc_support::state_on_line(&reference, s));
        s += 1.5;
    }
    (ra, reference)
}

/// The M = 10 planner's assembler and iterate after `ticks` ticks along the line, the
/// iterate shot and linearized, and the QP step from it.
fn first_qp_step(ticks: usize) -> (Ocp, Iterate, QpSolution, Reference) {
    let (ra, reference) = warmed_up(10, ticks);
    let mut ocp = ra.rti().ocp().clone();
    let mut it = ra.rti().iterate().clone();
    let dims = *ocp.dims();
    let mut qp = MpcQp::new(dims).unwrap();
    ocp.shoot_and_linearize(&mut it, &reference, &mut qp, None);
    let mut ipm = CondensedIpm::setup(&dims, &Default::default()).unwrap();
    let mut sol = QpSolution::new(&dims);
    assert!(ipm.solve(&qp, &mut sol).is_usable());
    (ocp, it, sol, reference)
}

fn max_particle_defect(ocp: &Ocp, it: &Iterate, reference: &Reference) -> f64 {
    let dims = *ocp.dims();
    let mut f = vec![VecX::zeros(); dims.chains() * dims.horizon];
    ocp.residuals(it, reference, &mut f);
    f[dims.horizon..]
        .iter()
        .map(|v| v.amax())
        .fold(0.0, f64::max)
}

/// The prepared tick's shortcut (`Ocp::linearize_initial_intervals`): after node 0 moves,
/// updating a linearization's initial intervals gives the QP a fresh linearization at the
/// moved iterate gives, in every block the QP reads (node 0 is fixed in it).
#[test]
fn a_moved_node_0_needs_only_its_initial_intervals_relinearized() {
    let (ra, reference) = warmed_up(4, 5);
    let mut ocp = ra.rti().ocp().clone();
    let it = ra.rti().iterate().clone();
    let dims = *ocp.dims();
    let mut updated = MpcQp::new(dims).unwrap();
    ocp.linearize(&it, &reference, &mut updated);
    let before = updated.clone();
    // the car a little faster, further left and turned, as a tick finds it
    let mut moved = it.clone();
    for i in 0..dims.chains() {
        let x = &mut moved.x[dims.node(i, 0)];
        x[model::vehicle::ix::V] += 0.4;
        x[model::vehicle::ix::E] += 0.15;
        x[model::vehicle::ix::D_PHI] -= 0.01;
    }
    ocp.linearize_initial_intervals(&moved, &reference, &mut updated);
    let mut fresh = MpcQp::new(dims).unwrap();
    ocp.linearize(&moved, &reference, &mut fresh);
    let close = |a: &VecX, b: &VecX| (a - b).amax() <= 1e-12 * (1.0 + b.amax());
    for i in 0..dims.chains() {
        for k in 0..dims.horizon {
            let l = dims.interval(i, k);
            let (u, f, b) = (
                &updated.dynamics[l],
                &fresh.dynamics[l],
                &before.dynamics[l],
            );
            assert!(close(&u.rhs, &f.rhs), "rhs of chain {i} interval {k}");
            // what Δx_0 = 0 and Δū_0 = 0 leave the QP to read of interval 0
            assert_eq!((u.c, u.d, u.dn), (f.c, f.d, f.dn), "chain {i} interval {k}");
            if k == 0 {
                assert!((u.rhs - b.rhs).amax() > 1e-3, "chain {i}: the move shows");
            } else {
                assert_eq!(u, f, "chain {i} interval {k}");
            }
        }
    }
    // and the rest of the QP but node 0's unread state gradient is the same
    let mut rest = updated.clone();
    rest.dynamics.clone_from(&fresh.dynamics);
    for i in 0..dims.chains() {
        rest.gx[dims.node(i, 0)] = fresh.gx[dims.node(i, 0)];
    }
    assert!(
        rest == fresh,
        "the QPs differ beyond their initial intervals"
    );
}

#[test]
fn shoot_and_linearize_is_simulate_settle_linearize() {
    for ticks in [3, 30] {
        let (ra, reference) = warmed_up(10, ticks);
        let (ocp, it) = (ra.rti().ocp(), ra.rti().iterate());
        let dims = *ocp.dims();
        // Move the particles off their solution, as the shift of a tick does.
        let mut start = it.clone();
        for v in &mut start.x[dims.horizon + 1..] {
            v[1] *= 1.0 + 1e-3;
        }
        let (mut fused, mut plain) = (ocp.clone(), ocp.clone());
        let (mut it_f, mut it_p) = (start.clone(), start.clone());
        let (mut qp_f, mut qp_p) = (MpcQp::new(dims).unwrap(), MpcQp::new(dims).unwrap());
        let lost_f = fused.shoot_and_linearize(&mut it_f, &reference, &mut qp_f, None);
        let lost_p = plain.simulate_particles(&mut it_p, &reference);
        plain.settle_risk_variables(&mut it_p, &reference);
        plain.linearize(&it_p, &reference, &mut qp_p);
        assert_eq!(lost_f, lost_p, "after {ticks} ticks");
        assert_eq!(it_f, it_p, "after {ticks} ticks: iterates differ");
        assert_eq!(qp_f, qp_p, "after {ticks} ticks: QPs differ");
        // Two threads for the simulation and the linearization: the same again.
        let worker = controller::worker::Worker::start().unwrap();
        let mut two = ocp.clone();
        let mut it_2 = start.clone();
        let mut qp_2 = MpcQp::new(dims).unwrap();
        let lost_2 = two.shoot_and_linearize(&mut it_2, &reference, &mut qp_2, Some(&worker));
        assert_eq!((lost_2, &it_2, &qp_2), (lost_f, &it_f, &qp_f));
        assert!(max_particle_defect(ocp, &it_f, &reference) < 1e-8 || lost_f > 0);
    }
}

#[test]
fn trial_chord_simulation_finds_the_newton_particles() {
    // After 3 ticks on the straight, and after 40, in turn 1 where particles slide (and the
    // chord iteration gives way to full Newton on some intervals).
    for ticks in [3, 40] {
        let (ocp, it, sol, reference) = first_qp_step(ticks);
        let worker = controller::worker::Worker::start().unwrap();
        let n1 = ocp.dims().horizon + 1;
        for alpha in [1.0, 0.25, 1.0 / 64.0] {
            let mut newton = it.clone();
            ocp.apply_step(&it, &sol, alpha, &mut newton);
            let (mut chord, mut chord_2) = (newton.clone(), newton.clone());
            let lost_n = ocp.simulate_particles_on(&mut newton, &reference, None);
            let lost_c = ocp.simulate_trial_particles_on(&mut chord, &reference, None);
            let lost_2 = ocp.simulate_trial_particles_on(&mut chord_2, &reference, Some(&worker));
            let at = format!("after {ticks} ticks, α = {alpha}");
            assert_eq!(lost_c, lost_n, "{at}: particles lost");
            assert_eq!(
                (lost_2, &chord_2),
                (lost_c, &chord),
                "{at}: two threads differ"
            );
            // Both solve every interval to a scaled residual of 1e-9; the states then agree
            // to about that, times the interval's conditioning.
            let scale = ocp.scale().x;
            let worst = newton.x[n1..]
                .iter()
                .zip(&chord.x[n1..])
                .flat_map(|(a, b)| (0..model::NX).map(move |r| ((a[r] - b[r]) / scale[r]).abs()))
                .fold(0.0, f64::max);
            assert!(
                worst < 1e-7,
                "{at}: chord and Newton particles differ by {worst:e}"
            );
            if lost_n == 0 {
                assert!(max_particle_defect(&ocp, &chord, &reference) < 1e-8, "{at}");
            }
        }
    }
}

#[test]
fn a_bounded_trial_stops_only_when_its_merit_exceeds_the_bound() {
    let mut stopped = 0;
    for ticks in [3, 40] {
        let (ocp, it, sol, reference) = first_qp_step(ticks);
        let worker = controller::worker::Worker::start().unwrap();
        for alpha in [1.0, 0.25, 1.0 / 64.0] {
            let mut full = it.clone();
            ocp.apply_step(&it, &sol, alpha, &mut full);
            let start = full.clone();
            let lost = ocp.simulate_trial_particles_on(&mut full, &reference, None);
            ocp.settle_risk_variables(&mut full, &reference);
            let ev = ocp.evaluate(&full, &reference);
            for nu in [1.0, 100.0] {
                let phi = ev.cost + nu * ev.violation;
                let nominal_only = {
                    // A bound below the nominal part stops before the first particle.
                    let mut t = start.clone();
                    ocp.simulate_trial_particles_bounded(&mut t, &reference, None, nu, f64::MIN)
                };
                assert_eq!(nominal_only, None);
                for rel in [-0.5, -1e-3, 1e-9, 1e-3, 0.5] {
                    let bound = phi + rel * phi.abs();
                    for w in [None, Some(&worker)] {
                        let mut t = start.clone();
                        let at = format!(
                            "after {ticks} ticks, α = {alpha}, ν = {nu}, φ = {phi:e}, bound {rel:+e}, worker {}",
                            w.is_some()
                        );
                        match ocp.simulate_trial_particles_bounded(&mut t, &reference, w, nu, bound)
                        {
                            None => {
                                assert!(phi > bound, "{at}: stopped below the bound");
                                stopped += usize::from(w.is_none());
                            }
                            Some(l) => {
                                // Run to the end: the very particles of the full trial.
                                assert_eq!(l, lost, "{at}");
                                assert_eq!(t.x, full.x, "{at}");
                                assert!(phi <= bound || rel < 0.0, "{at}");
                            }
                        }
                    }
                    // Just below the merit, the floor (nearly the whole merit once every
                    // particle is in) must see it.
                    if rel == -1e-3 {
                        let mut t = start.clone();
                        assert_eq!(
                            ocp.simulate_trial_particles_bounded(
                                &mut t, &reference, None, nu, bound
                            ),
                            None,
                            "after {ticks} ticks, α = {alpha}, ν = {nu}: the floor misses the merit"
                        );
                    }
                }
            }
        }
    }
    assert!(stopped > 0);
}

#[test]
fn bounded_trials_step_bit_identically_to_full_ones() {
    // Along the line through turn 1, from the risk-averse planner's iterates, three SQP
    // iterations with and without the bound: the same steps, bit for bit, and some of the
    // line searches' trials stopped early.
    let settings = MpcSettings::default();
    let reference = mpc_support::reference(&settings);
    let mut ra = mpc_support::risk_averse(&settings, thetas(10));
    let bounded = SqpSettings {
        interpolate_backtracking: true,
        ..SqpSettings::default()
    };
    let full = SqpSettings {
        bounded_trials: false,
        ..bounded
    };
    let backend = Default::default();
    let mut stopped = 0;
    let mut s = 10.0;
    for tick in 0..120 {
        ra.tick(&mpc_support::state_on_line(&reference, s));
        s += 1.5;
        if tick % 4 != 0 {
            continue;
        }
        let ocp = ra.rti().ocp().clone();
        let start = ra.rti().iterate().clone();
        let mut a = controller::sqp::Sqp::<CondensedIpm>::new(&ocp, &backend, bounded).unwrap();
        let mut b = controller::sqp::Sqp::<CondensedIpm>::new(&ocp, &backend, full).unwrap();
        let (mut ocp_a, mut ocp_b) = (ocp.clone(), ocp);
        let (mut it_a, mut it_b) = (start.clone(), start);
        for j in 0..3 {
            let ra_ = a.step(&mut ocp_a, &mut it_a, &reference);
            let rb = b.step(&mut ocp_b, &mut it_b, &reference);
            let at = format!("tick {tick}, iteration {j}");
            assert_eq!(rb.trials_stopped, 0, "{at}");
            stopped += ra_.trials_stopped;
            assert_eq!(
                (
                    ra_.status,
                    ra_.alpha,
                    ra_.penalty,
                    ra_.trials,
                    ra_.particles_lost,
                    ra_.eval
                ),
                (
                    rb.status,
                    rb.alpha,
                    rb.penalty,
                    rb.trials,
                    rb.particles_lost,
                    rb.eval
                ),
                "{at}"
            );
            assert_eq!(it_a, it_b, "{at}: iterates differ");
        }
    }
    assert!(
        stopped > 0,
        "no trial was stopped early: the test shows nothing"
    );
}
