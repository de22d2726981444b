//! The nominal minimum-time MPC on clarabel: KKT conditions at convergence, the real-time
//! iteration's fixed point and recovery from a perturbation, and clear statuses for states
//! it cannot plan from.

use controller::ocp::{Iterate, Ocp};
use controller::qp::clarabel::{ClarabelBackend, ClarabelSettings};
use controller::qp::{MpcQp, QpStatus, kkt};
use controller::reference::Reference;
use controller::rti::{PlanStatus, Rti};
use controller::settings::MpcSettings;
use controller::sqp::{Sqp, SqpSettings, SqpStatus};
use model::VehicleConfig;
use model::vehicle::ix;
use std::time::{Duration, Instant};

mod mpc_support;

use mpc_support::{nominal_ocp, state_on_line};

fn setup() -> (Ocp, Reference, MpcSettings) {
    let settings = MpcSettings::default();
    (
        nominal_ocp(&settings),
        mpc_support::reference(&settings),
        settings,
    )
}

/// The nominal MPC with `settings`, on clarabel.
fn rti_with(settings: &MpcSettings) -> Rti<ClarabelBackend> {
    let reference = mpc_support::reference(settings);
    Rti::new(
        nominal_ocp(settings),
        reference,
        &ClarabelSettings::default(),
        SqpSettings::default(),
    )
    .unwrap()
}

fn rti() -> Rti<ClarabelBackend> {
    rti_with(&MpcSettings::default())
}

/// The nominal MPC with hard track bounds (no elastic slack).
fn rti_hard_bounds() -> Rti<ClarabelBackend> {
    rti_with(&MpcSettings {
        track_slack_weight: 0.0,
        ..MpcSettings::default()
    })
}

#[test]
fn converged_ocp_satisfies_kkt() {
    let (mut ocp, reference, _) = setup();
    let mut rti = rti();
    // Start the iterate the way the controller does: from the reference at s0.
    let mut state = state_on_line(&reference, 140.0);
    state[ix::E] += 0.3;
    rti.tick(&state);
    let mut it = Iterate::new(ocp.dims());
    it.copy_from(rti.iterate());
    let mut sqp: Sqp<ClarabelBackend> =
        Sqp::new(&ocp, &ClarabelSettings::default(), SqpSettings::default()).unwrap();
    let (report, iterations) = sqp.solve(&mut ocp, &mut it, &reference);
    assert_eq!(
        report.status,
        SqpStatus::Converged,
        "after {iterations}: {report:?}"
    );
    assert!(report.eval.max_defect < 1e-7 && report.eval.max_infeasibility < 1e-7);

    // KKT of the NLP: the QP linearized at the solution, with zero step and the last
    // multipliers, is stationary, feasible and complementary.
    let mut qp = MpcQp::new(*ocp.dims()).unwrap();
    ocp.linearize(&it, &reference, &mut qp);
    let mut sol = sqp.solution().clone();
    sol.dx.iter_mut().for_each(|v| v.fill(0.0));
    sol.du.iter_mut().for_each(|v| v.fill(0.0));
    let r = kkt::residuals(&qp, &sol);
    assert!(r.stationarity < 1e-4, "{r:?}");
    assert!(
        r.primal_equality < 1e-6 && r.primal_inequality < 1e-6,
        "{r:?}"
    );
    assert!(r.dual_sign < 1e-9 && r.complementarity < 1e-5, "{r:?}");
    // The plan respects the track bounds and the actuator limits.
    let veh = VehicleConfig::builtin();
    for k in 1..=ocp.dims().horizon {
        let x = it.x[ocp.dims().node(0, k)];
        let p = reference.at(it.s0 + k as f64 * ocp.settings().ds_m);
        assert!(p.e_min - 1e-6 <= x[ix::E] && x[ix::E] <= p.e_max + 1e-6);
        for r in 0..3 {
            assert!(
                veh.limits.lower()[r] - 1e-6 <= it.u[k][r]
                    && it.u[k][r] <= veh.limits.upper()[r] + 1e-6
            );
        }
    }
}

#[test]
fn real_time_iteration_reaches_a_fixed_point_and_recovers_from_a_perturbation() {
    let (_, reference, _) = setup();
    let mut rti = rti();
    let state = state_on_line(&reference, 60.0);
    // Ticks from the same state are SQP iterations on one problem: they settle.
    let mut last = f64::INFINITY;
    for _ in 0..60 {
        let plan = rti.tick(&state);
        assert!(plan.status.is_fresh(), "{:?}", plan.status);
        last = plan.step;
    }
    assert!(last < 1e-5, "step at the end {last}");
    let settled = rti.plan().clone();
    // A converged plan is a fixed point: one more tick changes nothing.
    rti.tick(&state);
    let p = rti.plan();
    for k in 0..p.u.len() {
        for r in 0..3 {
            assert!((p.u[k][r] - settled.u[k][r]).abs() < 1e-4 * (1.0 + settled.u[k][r].abs()));
        }
    }
    // Perturb the car 0.8 m to the side; the iteration converges to the new solution.
    let mut moved = state;
    moved[ix::E] += 0.8;
    let mut steps = Vec::new();
    for _ in 0..40 {
        steps.push(rti.tick(&moved).step);
    }
    assert!(
        steps[0] > 1e-3,
        "the perturbation should move the plan: {steps:?}"
    );
    assert!(steps[39] < 1e-5, "steps {steps:?}");
    assert!(
        rti.plan().x[1][ix::E] > settled.x[1][ix::E],
        "plan did not start from the new state"
    );
}

#[test]
fn invalid_and_infeasible_states_keep_the_last_plan() {
    let (_, reference, _) = setup();
    let mut rti = rti();
    let good = state_on_line(&reference, 60.0);
    rti.tick(&good);
    let before = rti.plan().clone();
    for bad in [
        {
            let mut x = good;
            x[ix::V] = f64::NAN;
            x
        },
        {
            let mut x = good;
            x[ix::V] = -3.0;
            x
        },
        {
            let mut x = good;
            x[ix::BETA] = 3.0;
            x
        },
    ] {
        let plan = rti.tick(&bad);
        assert_eq!(plan.status, PlanStatus::HeldInvalidState);
        assert_eq!(plan.u, before.u);
        assert_eq!(plan.s0, before.s0);
    }
    // 30 m off the line is off the track: not a state to plan from.
    let mut off = good;
    off[ix::E] = 30.0;
    assert_eq!(rti.tick(&off).status, PlanStatus::HeldInvalidState);

    // With hard track bounds, 8 m to the right of the line (which runs 1 m from the right
    // edge here) no plan can be inside them at the next node:
    // the QP is infeasible, the previous plan stays (shifted) and says so.
    let mut hard = rti_hard_bounds();
    hard.tick(&good);
    let mut wide = good;
    wide[ix::E] = -8.0;
    wide[ix::T] = 63.0;
    let plan = hard.tick(&wide);
    assert_eq!(
        plan.status,
        PlanStatus::HeldQpFailed,
        "{:?}",
        plan.qp_status
    );
    assert!(plan.u.iter().flatten().all(|v| v.is_finite()));
    assert!(
        (plan.s0 - 63.0).abs() < 1e-12,
        "the held plan is shifted to the new s0"
    );
    // Back on the line, the failed RTI plans again (it restarts its warm start after
    // repeated failures instead of holding a stale plan).
    let mut recovered = false;
    for (j, s) in [66.0, 69.0].into_iter().enumerate() {
        let mut back = good;
        back[ix::T] = s;
        if hard.tick(&back).status.is_fresh() {
            recovered = true;
            assert!(j <= 1);
            break;
        }
    }
    assert!(recovered, "no fresh plan two ticks after the failure");
    // With the default soft bounds the same state gets a fresh plan that steers back.
    let plan = rti.tick(&wide);
    assert!(plan.status.is_fresh(), "{:?}", plan.status);
    assert!(
        plan.x[4][ix::E] > -8.0,
        "the plan heads back towards the line"
    );
    // And it plans again once the state is good.
    let mut back = good;
    back[ix::T] = 66.0;
    assert!(rti.tick(&back).status.is_fresh());
}

/// The tick budget (`rti` module docs): a budget never reached changes nothing; a budget of
/// zero stops the first QP, so the previous plan stays in force, shifted, and says so; a
/// budget that fits a few of many SQP iterations ends the tick early with the fresh plan of
/// the last iteration that fitted.
#[test]
fn the_tick_budget_keeps_the_last_good_plan_and_says_so() {
    let (_, reference, _) = setup();
    let state = state_on_line(&reference, 90.0);
    let mut next = state;
    next[ix::T] = 92.0;
    next[ix::E] += 0.3;
    let (mut free, mut timed) = (rti(), rti());
    timed.set_tick_budget(Some(Duration::from_secs(3600)));
    free.prime(&state, 30);
    timed.prime(&state, 30);
    let a = free.tick(&next).clone();
    let b = timed.tick(&next).clone();
    assert!(b.status.is_fresh() && !b.over_budget, "{:?}", b.status);
    assert_eq!((a.u, a.x), (b.u.clone(), b.x.clone()));

    timed.set_tick_budget(Some(Duration::ZERO));
    let mut later = next;
    later[ix::T] = 94.0;
    let held = timed.tick(&later).clone();
    assert_eq!(held.status, PlanStatus::HeldQpFailed);
    assert_eq!(held.qp_status, QpStatus::MaxTime);
    assert!(held.over_budget);
    assert!((held.s0 - 94.0).abs() < 1e-12, "the held plan is shifted");
    // the held plan's nodes are the previous plan's, interpolated at their new places
    for (k, h) in held.u.iter().enumerate() {
        let p = b.control_at(held.s0 + k as f64 * held.ds);
        for r in 0..3 {
            assert!(
                (h[r] - p[r]).abs() <= 1e-9 * (1.0 + p[r].abs()),
                "{k}: {h:?} {p:?}"
            );
        }
    }
    timed.set_tick_budget(None);
    let mut after = later;
    after[ix::T] = 96.0;
    assert!(timed.tick(&after).status.is_fresh());

    // Many iterations asked for from a perturbed state, time for about five of them (27 converge).
    let mut moved = state;
    moved[ix::E] += 0.8;
    let mut one = rti();
    one.prime(&state, 60);
    let mut longest = Duration::ZERO;
    for _ in 0..3 {
        let t = Instant::now();
        one.tick(&moved);
        longest = longest.max(t.elapsed());
    }
    let mut r = rti();
    r.prime(&state, 60);
    r.set_iterations_per_tick(400);
    r.set_tick_budget(Some(5 * longest));
    let plan = r.tick(&moved);
    println!(
        "{} SQP iterations in a budget of {:?} ({:?} for one)",
        plan.sqp_iterations,
        5 * longest,
        longest
    );
    assert!(
        plan.status.is_fresh(),
        "{:?} {:?}",
        plan.status,
        plan.qp_status
    );
    assert!(plan.over_budget);
    assert!(
        (2..400).contains(&plan.sqp_iterations),
        "{} iterations",
        plan.sqp_iterations
    );
}

#[test]
fn more_sqp_iterations_per_tick_converge_further() {
    let (_, reference, _) = setup();
    let state = state_on_line(&reference, 90.0);
    let mut moved = state;
    moved[ix::E] += 0.8;
    let mut last_step = Vec::new();
    for iterations in [1, 8] {
        let mut r = rti();
        r.set_iterations_per_tick(iterations);
        r.prime(&state, 60);
        let plan = r.tick(&moved);
        last_step.push(plan.step);
        // the tick says how many it ran: all of them, as it had not converged
        assert_eq!(
            plan.sqp_iterations as usize, iterations,
            "{:?}",
            plan.status
        );
    }
    assert!(
        last_step[1] < 0.1 * last_step[0],
        "steps after one tick: {last_step:?}"
    );
}
