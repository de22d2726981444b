//! The real-time iteration's preparation phase (`Rti::predict`, `Rti::prepare_at`): the
//! prediction follows the plan in time, preparing leaves the plan in force alone, and a tick
//! after a preparation starts closer to its solution than one without.

use std::time::Duration;

use controller::planner::Planner;
use controller::qp::condensed_ipm::{CondensedIpm, CondensedIpmSettings};
use controller::rti::{Preparation, Rti};
use controller::settings::MpcSettings;
use controller::sqp::SqpSettings;
use model::NX;
use model::vehicle::ix;

mod mpc_support;

use mpc_support::state_on_line;

/// The nominal MPC's tick period.
const DT: Duration = Duration::from_millis(10);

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
        (1..=2).contains(&prep.sqp_iterations) && !prep.qp_failed,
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

/// The car a little behind where the plan predicted it: the tick still starts from the
/// prepared iterate (shifted back), not from the reference.
#[test]
fn a_tick_a_little_behind_the_prediction_keeps_the_warm_start() {
    let mut rti = nominal(2, 1);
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
    // 0.1 m to the side (e's scale is 1 m): within the tolerance
    state = rti.predict(DT).unwrap();
    Planner::prepare(&mut rti, DT);
    state[ix::E] += 0.1;
    let near = rti.tick(&state);
    assert!((near.prediction_error.unwrap() - 0.1).abs() < 1e-9);
    assert_eq!(near.sqp_iterations, 1);
    // 0.5 m to the side: missed
    state = rti.predict(DT).unwrap();
    Planner::prepare(&mut rti, DT);
    state[ix::E] += 0.5;
    let missed = rti.tick(&state);
    assert!((missed.prediction_error.unwrap() - 0.5).abs() < 1e-9);
    assert_eq!(missed.sqp_iterations, 3);
}
