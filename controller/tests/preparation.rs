//! The real-time iteration's preparation phase (`Rti::predict`, `Rti::prepare_at`): the
//! prediction follows the plan in time, preparing leaves the plan in force alone, a tick
//! after a preparation starts closer to its solution than one without, and a tick near the
//! prediction solves the QP the preparation linearized and plans what linearizing would.

use std::time::Duration;

use controller::planner::Planner;
use controller::qp::condensed_ipm::{CondensedIpm, CondensedIpmSettings};
use controller::risk::RiskAverse;
use controller::rti::{Plan, Preparation, Rti};
use controller::settings::MpcSettings;
use controller::sqp::SqpSettings;
use model::vehicle::ix;
use model::{NX, TireSets};

mod mpc_support;

use mpc_support::state_on_line;

/// The nominal MPC's tick period.
const DT: Duration = Duration::from_millis(10);

/// The risk-averse MPC's tick period.
const RA_DT: Duration = Duration::from_millis(50);

/// The nominal MPC on the condensed IPM, with `prepare` SQP iterations between ticks and
/// `per_tick` in each tick.
fn nominal(prepare: usize, per_tick: usize) -> Rti<CondensedIpm> {
    let settings = MpcSettings::default();
    let mut rti = Rti::new(
        mpc_support::nominal_ocp(&settings),
        mpc_support::reference(&settings),
        &CondensedIpmSettings::default(),
        SqpSettings::default(),
    )
    .unwrap();
    rti.set_preparation_iterations(prepare);
    rti.set_iterations_per_tick(per_tick);
    rti
}

/// The risk-averse MPC over three samples with two preparation iterations, linearizing at
/// the end of the preparation or in the tick.
fn risk_averse(linearize_in_preparation: bool) -> RiskAverse<CondensedIpm> {
    let tires = TireSets::builtin();
    let thetas = std::iter::once(tires.nominal)
        .chain(tires.mpc_samples(3, 1).unwrap())
        .collect();
    let mut ra = mpc_support::risk_averse(&MpcSettings::default(), thetas);
    ra.rti_mut().set_preparation_iterations(2);
    ra.rti_mut()
        .set_linearize_in_preparation(linearize_in_preparation);
    ra
}

fn controls(plan: &Plan) -> Vec<f64> {
    plan.u.iter().flatten().copied().collect()
}

fn states(plan: &Plan) -> Vec<f64> {
    plan.x.iter().flatten().copied().collect()
}

fn max_diff(a: &[f64], b: &[f64]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f64::max)
}

#[test]
fn the_prediction_follows_the_plan_in_time() {
    let mut rti = nominal(0, 1);
    assert_eq!(rti.predict(DT), None, "no plan yet, nothing to predict");
    let reference = rti.reference().clone();
    let state = state_on_line(&reference, 60.0);
    for _ in 0..5 {
        rti.tick(&state);
    }
    let plan = rti.plan().clone();
    let path_state = |k: usize| {
        let mut x = plan.x[k];
        x[ix::T] = plan.s0 + k as f64 * plan.ds;
        x
    };
    // at node 0 the prediction is the state ticked on
    let at0 = rti.predict(Duration::ZERO).unwrap();
    assert!(max_diff(&at0, &path_state(0)) < 1e-12, "{at0:?}");
    assert!(max_diff(&at0, &state) < 1e-9);
    // at node 3's time it is node 3, half way to node 4's the mean of the two
    let (t3, t4) = (plan.x[3][ix::T], plan.x[4][ix::T]);
    assert!(t3 > 0.0 && t4 > t3);
    let at3 = rti.predict(Duration::from_secs_f64(t3)).unwrap();
    // `Duration` holds whole nanoseconds: at 40 m/s, 1 ns is 4e-8 m
    assert!(max_diff(&at3, &path_state(3)) < 1e-6, "{at3:?}");
    let mid = rti
        .predict(Duration::from_secs_f64(0.5 * (t3 + t4)))
        .unwrap();
    let mean: [f64; NX] = std::array::from_fn(|r| 0.5 * (path_state(3)[r] + path_state(4)[r]));
    assert!(max_diff(&mid, &mean) < 1e-6, "{mid:?} against {mean:?}");
    // beyond the horizon there is no prediction
    let end = plan.x[plan.x.len() - 1][ix::T];
    assert_eq!(rti.predict(Duration::from_secs_f64(end + 0.1)), None);
}

#[test]
fn preparing_moves_the_iterate_and_leaves_the_plan_in_force() {
    let mut rti = nominal(2, 1);
    let reference = rti.reference().clone();
    let state = state_on_line(&reference, 60.0);
    // nothing to prepare from before the first tick
    assert_eq!(Planner::prepare(&mut rti, DT), Preparation::default());
    rti.tick(&state);
    let plan = rti.plan().clone();
    let predicted = rti.predict(DT).unwrap();
    let prep = Planner::prepare(&mut rti, DT);
    assert_eq!(rti.plan(), &plan, "preparing changed the plan in force");
    assert!(prep.ns > 0);
    assert!(
        (1..=2).contains(&prep.sqp_iterations) && !prep.qp_failed && prep.linearized,
        "{prep:?}"
    );
    // the iterate now starts at the predicted state, the car one period on
    let it = rti.iterate();
    assert_eq!(it.s0, predicted[ix::T]);
    assert!(it.s0 > plan.s0 + 0.1, "the prediction should move on");
    let mut x0 = predicted;
    x0[ix::T] = 0.0;
    assert_eq!(it.x[0], x0);

    // no preparation iterations: the iterate is not touched
    let mut idle = nominal(0, 1);
    idle.tick(&state);
    let before = idle.iterate().clone();
    assert_eq!(Planner::prepare(&mut idle, DT), Preparation::default());
    assert_eq!(idle.iterate().x, before.x);
    assert_eq!(idle.iterate().s0, before.s0);
}

/// A car that moves exactly as the plan predicts, off the racing line at first: with two
/// preparation iterations the tick's one SQP iteration takes a far smaller step, and its plan
/// is closer to the converged one, than the tick of the plain real-time iteration.
#[test]
fn a_prepared_tick_starts_closer_to_its_solution() {
    let mut prepared = nominal(2, 1);
    let mut plain = nominal(0, 1);
    let mut converged = nominal(0, 30);
    let reference = prepared.reference().clone();
    let mut state = state_on_line(&reference, 60.0);
    state[ix::E] += 0.6;
    state[ix::D_PHI] += 0.03;
    let (mut steps_prepared, mut steps_plain) = (0.0, 0.0);
    let (mut err_prepared, mut err_plain) = (0.0, 0.0);
    for tick in 0..25 {
        let p = prepared.tick(&state).clone();
        let q = plain.tick(&state).clone();
        let c = converged.tick(&state).clone();
        assert!(p.status.is_fresh() && q.status.is_fresh() && c.status.is_fresh());
        if tick >= 1 {
            // from the second tick on, the prepared iterate was prepared for this state
            steps_prepared += p.step;
            steps_plain += q.step;
            let u = |plan: &controller::rti::Plan| -> Vec<f64> {
                plan.u.iter().flatten().copied().collect()
            };
            err_prepared += max_diff(&u(&p), &u(&c));
            err_plain += max_diff(&u(&q), &u(&c));
        }
        state = prepared.predict(DT).unwrap();
        Planner::prepare(&mut prepared, DT);
        assert!(!prepared.preparation().qp_failed);
    }
    println!(
        "steps: prepared {steps_prepared:.3e}, plain {steps_plain:.3e}; control error against \
         the converged plan, summed over the ticks: prepared {err_prepared:.3e}, plain \
         {err_plain:.3e}"
    );
    assert!(
        steps_prepared < 0.3 * steps_plain,
        "prepared steps {steps_prepared:.3e} against {steps_plain:.3e}"
    );
    assert!(
        err_prepared < 0.5 * err_plain,
        "prepared error {err_prepared:.3e} against {err_plain:.3e}"
    );
}

/// The car a little behind where the plan predicted it, and the tick linearizing itself: it
/// still starts from the prepared iterate (shifted back), not from the reference.
#[test]
fn a_tick_a_little_behind_the_prediction_keeps_the_warm_start() {
    let mut rti = nominal(2, 1);
    rti.set_linearize_in_preparation(false);
    let reference = rti.reference().clone();
    // off the line, so that the reference is a poor start
    let mut state = state_on_line(&reference, 60.0);
    state[ix::E] += 0.6;
    for _ in 0..10 {
        rti.tick(&state);
        state = rti.predict(DT).unwrap();
        Planner::prepare(&mut rti, DT);
    }
    let mut behind = state;
    behind[ix::T] -= 0.5;
    let warm = rti.tick(&behind).clone();
    assert!(warm.status.is_fresh());
    assert!((warm.s0 - behind[ix::T]).abs() < 1e-12);
    // a cold start on the same state moves its iterate much further
    let mut cold = nominal(0, 1);
    let first = cold.tick(&behind).clone();
    println!("step {:.3e}, a cold start's {:.3e}", warm.step, first.step);
    assert!(
        warm.step < 0.2 * first.step,
        "step {:.3e} against a cold start's {:.3e}",
        warm.step,
        first.step
    );
}

/// The tick budget counts from the tick's start and bounds the preparation after it: one
/// already spent prepares nothing, a far one changes nothing.
#[test]
fn the_tick_budget_bounds_the_preparation_too() {
    let mut free = nominal(2, 1);
    let mut far = nominal(2, 1);
    far.set_tick_budget(Some(Duration::from_secs(60)));
    let reference = free.reference().clone();
    let mut state = state_on_line(&reference, 60.0);
    state[ix::E] += 0.4;
    for _ in 0..3 {
        free.tick(&state);
        far.tick(&state);
        let (a, b) = (
            Planner::prepare(&mut free, DT),
            Planner::prepare(&mut far, DT),
        );
        assert_eq!(a.sqp_iterations, b.sqp_iterations);
        assert_eq!(free.iterate().x, far.iterate().x);
        assert_eq!(free.iterate().u, far.iterate().u);
        state = free.predict(DT).unwrap();
    }
    // the budget of the last tick is over before its preparation starts
    let mut spent = nominal(2, 1);
    spent.tick(&state);
    spent.set_tick_budget(Some(Duration::from_nanos(1)));
    let before = spent.iterate().clone();
    assert_eq!(Planner::prepare(&mut spent, DT), Preparation::default());
    assert_eq!(spent.iterate(), &before);
}

/// A tick that finds the car where its preparation assumed runs its one iteration; one that
/// was not prepared, or finds the car further off than the tolerance, runs the preparation's
/// iterations too.
#[test]
fn a_tick_that_the_prediction_missed_runs_the_preparation_itself() {
    let mut rti = nominal(2, 1);
    rti.set_prediction_tolerance(0.2);
    let reference = rti.reference().clone();
    // the first tick was not prepared
    let first = rti.tick(&state_on_line(&reference, 60.0));
    assert_eq!(first.prediction_error, None);
    assert_eq!(first.sqp_iterations, 3);
    // the car where the plan said
    let mut state = rti.predict(DT).unwrap();
    Planner::prepare(&mut rti, DT);
    let hit = rti.tick(&state);
    assert!(hit.prediction_error.unwrap() < 1e-12, "{hit:?}");
    assert_eq!(hit.sqp_iterations, 1);
    assert!(hit.prepared_qp);
    // 0.1 m to the side (e's scale is 1 m): within the tolerance
    state = rti.predict(DT).unwrap();
    Planner::prepare(&mut rti, DT);
    state[ix::E] += 0.1;
    let near = rti.tick(&state);
    assert!((near.prediction_error.unwrap() - 0.1).abs() < 1e-9);
    assert_eq!(near.sqp_iterations, 1);
    assert!(near.prepared_qp);
    // 0.5 m to the side: missed
    state = rti.predict(DT).unwrap();
    Planner::prepare(&mut rti, DT);
    state[ix::E] += 0.5;
    let missed = rti.tick(&state);
    assert!((missed.prediction_error.unwrap() - 0.5).abs() < 1e-9);
    assert_eq!(missed.sqp_iterations, 3);
    assert!(
        !missed.prepared_qp,
        "a missed prediction's QP is linearized anew"
    );
}

/// The car where the plan predicted it: the tick solves the QP the preparation linearized,
/// without re-simulating the particles, and plans what a tick that linearizes itself plans
/// (the same iterate, the same particles: the same QP).
#[test]
fn a_tick_on_the_predicted_state_plans_what_linearizing_in_it_would() {
    let (mut prepared, mut linearizing) = (risk_averse(true), risk_averse(false));
    let reference = prepared.rti().reference().clone();
    let mut state = state_on_line(&reference, 60.0);
    state[ix::E] += 0.4;
    prepared.tick(&state);
    linearizing.tick(&state);
    for _ in 0..6 {
        state = prepared.rti().predict(RA_DT).unwrap();
        let a = Planner::prepare(&mut prepared, RA_DT);
        let b = Planner::prepare(&mut linearizing, RA_DT);
        assert!(a.linearized && !b.linearized, "{a:?} {b:?}");
        let p = prepared.tick(&state).clone();
        let q = linearizing.tick(&state).clone();
        assert!(p.status.is_fresh() && p.prepared_qp, "{p:?}");
        assert!(!q.prepared_qp);
        assert_eq!(p.s0, q.s0);
        let (du, dx) = (
            max_diff(&controls(&p), &controls(&q)),
            max_diff(&states(&p), &states(&q)),
        );
        assert!(
            du < 1e-9 && dx < 1e-9,
            "plans differ by {du:.2e} (u), {dx:.2e} (x)"
        );
    }
}

/// The car 0.5 m behind where the plan predicted it (a node is 3 m): the tick solves the
/// prepared QP, its node 0 where it was prepared and the car's state carried there. Its plan
/// is close to the one a tick that linearizes at the car's `s` makes, and so is its
/// prediction for the next tick, which counts the time the car takes to reach node 0. Two
/// metres behind, the tick linearizes at the car's `s`.
#[test]
fn a_tick_a_little_off_the_predicted_s_solves_the_prepared_qp_there() {
    let (mut prepared, mut linearizing) = (nominal(2, 1), nominal(2, 1));
    linearizing.set_linearize_in_preparation(false);
    let reference = prepared.reference().clone();
    let mut state = state_on_line(&reference, 60.0);
    state[ix::E] += 0.6;
    for _ in 0..10 {
        prepared.tick(&state);
        linearizing.tick(&state);
        state = prepared.predict(DT).unwrap();
        Planner::prepare(&mut prepared, DT);
        Planner::prepare(&mut linearizing, DT);
    }
    let mut behind = state;
    behind[ix::T] -= 0.5;
    let p = prepared.tick(&behind).clone();
    let q = linearizing.tick(&behind).clone();
    assert!(p.status.is_fresh() && p.prepared_qp && !q.prepared_qp);
    assert_eq!(p.s0, state[ix::T], "node 0 stays where it was prepared");
    assert!((q.s0 - behind[ix::T]).abs() < 1e-12);
    // the carried state: 0.5 m on, slower by what the plan's deceleration takes off there
    assert!((p.x[0][ix::V] - behind[ix::V]).abs() < 0.1);
    let du = (0..20)
        .map(|j| {
            let s = state[ix::T] + j as f64;
            max_diff(&p.control_at(s), &q.control_at(s))
        })
        .fold(0.0, f64::max);
    let (next_p, next_q) = (
        prepared.predict(DT).unwrap(),
        linearizing.predict(DT).unwrap(),
    );
    println!(
        "controls differ by {du:.2e}; predictions by {:.2e} m in s",
        next_p[ix::T] - next_q[ix::T]
    );
    assert!(du < 0.02, "controls differ by {du:.3e}");
    // without counting the time to node 0 the prediction would be 0.5 m ahead
    assert!((next_p[ix::T] - next_q[ix::T]).abs() < 0.02);

    Planner::prepare(&mut prepared, DT);
    let mut far = prepared.predict(Duration::ZERO).unwrap();
    far[ix::T] = prepared.iterate().s0 - 2.0;
    let r = prepared.tick(&far).clone();
    assert!(r.status.is_fresh() && !r.prepared_qp);
    assert!((r.s0 - far[ix::T]).abs() < 1e-12);
}

/// With a tolerance for the prepared QP below the prediction tolerance, a tick that trusts its
/// preparation but finds the car further off than the former linearizes at the car's state:
/// one SQP iteration, not on the prepared QP.
#[test]
fn a_tick_beyond_the_prepared_qp_tolerance_linearizes_itself() {
    let mut rti = nominal(2, 1);
    rti.set_prediction_tolerance(0.2);
    rti.set_prepared_qp_tolerance(0.05);
    let reference = rti.reference().clone();
    rti.tick(&state_on_line(&reference, 60.0));
    let mut state = rti.predict(DT).unwrap();
    Planner::prepare(&mut rti, DT);
    let hit = rti.tick(&state).clone();
    assert!(hit.prepared_qp && hit.sqp_iterations == 1, "{hit:?}");
    state = rti.predict(DT).unwrap();
    Planner::prepare(&mut rti, DT);
    state[ix::E] += 0.1;
    let near = rti.tick(&state).clone();
    assert!((near.prediction_error.unwrap() - 0.1).abs() < 1e-9);
    assert!(!near.prepared_qp && near.sqp_iterations == 1, "{near:?}");
    assert!(
        (near.s0 - state[ix::T]).abs() < 1e-12,
        "linearized at the car's s"
    );
}

/// `Rti::predict_tracked`, the plan run under its feedback law on the nominal model: none
/// without a plan, the state ticked on at `dt = 0`, and on the racing line, where the plan's
/// states and its dynamics agree, the plan's own prediction to a small part of the state's
/// scales (the risk-averse MPC trusts its preparation up to 0.2 of them). A second on is
/// beyond what it simulates.
#[test]
fn the_tracked_prediction_starts_at_the_tick_and_agrees_with_a_consistent_plan() {
    use controller::lqr::{self, LqrSettings};
    let mut ra = risk_averse(true);
    let reference = ra.rti().reference().clone();
    let vehicle = model::VehicleConfig::builtin().chassis;
    let gains = lqr::gain_schedule(
        &vehicle,
        &reference,
        &TireSets::builtin().nominal,
        &LqrSettings::default(),
    )
    .unwrap();
    assert_eq!(ra.rti().predict_tracked(RA_DT, &gains), None, "no plan yet");
    let state = state_on_line(&reference, 120.0);
    for _ in 0..8 {
        ra.tick(&state);
    }
    let rti = ra.rti();
    let at0 = rti.predict_tracked(Duration::ZERO, &gains).unwrap();
    assert_eq!(at0, state);
    let scale = controller::ocp::Scaling::default().x;
    let tracked = rti.predict_tracked(RA_DT, &gains).unwrap();
    let planned = rti.predict(RA_DT).unwrap();
    let miss = (0..ix::T)
        .map(|r| ((tracked[r] - planned[r]) / scale[r]).abs())
        .fold(0.0, f64::max);
    println!("tracked {tracked:?}\nplanned {planned:?}\nscaled difference {miss:.2e}");
    assert!(miss < 0.05, "scaled difference {miss:.2e}");
    // one period on at racing speed: 1–2 m along the path
    let ds = tracked[ix::T] - state[ix::T];
    assert!(ds > 0.5 && ds < 3.0, "{ds}");
    assert!((tracked[ix::T] - planned[ix::T]).abs() < 0.05);
    assert_eq!(rti.predict_tracked(Duration::from_secs(2), &gains), None);
}
