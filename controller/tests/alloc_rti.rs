//! Allocations per real-time tick after warm-up: none from ramp's own code, and exactly the
//! pinned number from inside clarabel (its per-solve timers), so that any new one fails.

mod mpc_support;

use controller::qp::clarabel::{ClarabelBackend, ClarabelSettings};
use controller::qp::{MpcQp, QpBackend, QpSolution};
use controller::rti::Rti;
use controller::settings::MpcSettings;
use controller::sqp::SqpSettings;

#[global_allocator]
static GLOBAL: alloc_counter::Counting = alloc_counter::Counting;

/// clarabel 0.11 allocates once per `solve()` (its timers); measured on its own below.
const CLARABEL_ALLOCATIONS_PER_SOLVE: usize = 1;

#[test]
fn nominal_tick_allocates_only_inside_clarabel() {
    let settings = MpcSettings::default();
    let ocp = mpc_support::nominal_ocp(&settings);
    let reference = mpc_support::reference(&settings);
    let mut rti: Rti<ClarabelBackend> = Rti::new(
        ocp.clone(),
        reference.clone(),
        &ClarabelSettings::default(),
        SqpSettings::default(),
    )
    .unwrap();
    // one preparation iteration between ticks, which must not allocate either
    rti.set_preparation_iterations(1);

    // The state advances along the racing line at 100 Hz, so every tick shifts the plan.
    let state_at = |s: f64| mpc_support::state_on_line(&reference, s);
    let dt = std::time::Duration::from_millis(10);
    let mut s = 10.0;
    for _ in 0..20 {
        rti.tick(&state_at(s));
        rti.prepare_at(&rti.predict(dt).unwrap());
        s += 0.25;
    }
    let ticks = 500;
    let ((fresh, prepared), total) = alloc_counter::count(|| {
        let (mut fresh, mut prepared) = (0, 0);
        for _ in 0..ticks {
            if rti.tick(&state_at(s)).status.is_fresh() {
                fresh += 1;
            }
            if let Some(x) = rti.predict(dt) {
                prepared += rti.prepare_at(&x).sqp_iterations as usize;
            }
            s += 0.25;
        }
        (fresh, prepared)
    });
    assert_eq!(fresh, ticks, "every tick should plan");
    assert_eq!(prepared, ticks, "every tick should be prepared");

    // clarabel alone, on the same QP: its own allocations per solve.
    let mut backend = ClarabelBackend::setup(ocp.dims(), &ClarabelSettings::default()).unwrap();
    let mut qp = MpcQp::new(*ocp.dims()).unwrap();
    let mut ocp2 = ocp.clone();
    ocp2.linearize(rti.iterate(), &reference, &mut qp);
    let mut sol = QpSolution::new(ocp.dims());
    backend.solve(&qp, &mut sol);
    let (_, per_solve) = alloc_counter::count(|| backend.solve(&qp, &mut sol));
    assert_eq!(
        per_solve, CLARABEL_ALLOCATIONS_PER_SOLVE,
        "clarabel's allocations per solve changed"
    );

    // One QP per tick and one per preparation: everything counted came from inside clarabel.
    assert_eq!(
        total,
        (ticks + prepared) * CLARABEL_ALLOCATIONS_PER_SOLVE,
        "ramp's own code allocated in a tick"
    );
}

#[test]
fn risk_averse_tick_allocates_nothing_for_m_10_and_100_on_one_or_two_threads() {
    use controller::planner::Planner;
    use model::TireSets;

    let settings = MpcSettings::default();
    let reference = mpc_support::reference(&settings);
    let tires = TireSets::builtin();
    let law = controller::lqr::gain_schedule(
        &model::VehicleConfig::builtin().chassis,
        &reference,
        &tires.nominal,
        &controller::lqr::LqrSettings::default(),
    )
    .unwrap();
    // Two threads: the helper is started with the planner, and a handoff allocates nothing.
    for (m, ticks, threads) in [(10, 200, 1), (100, 20, 1), (10, 100, 2)] {
        let samples = tires.mpc_samples(m, 1).unwrap();
        let thetas: Vec<_> = std::iter::once(tires.nominal).chain(samples).collect();
        let sqp = SqpSettings {
            threads,
            ..SqpSettings::default()
        };
        let mut ra = mpc_support::risk_averse_with(&settings, thetas, sqp);
        ra.rti_mut().set_preparation_iterations(2);
        // the default prediction, the plan's states, and on the two-thread run the tracked
        // one (a setting: the plan run under its feedback law)
        if threads == 2 {
            ra.set_tracked_prediction(Some(law.clone()));
        }
        let dt = std::time::Duration::from_millis(50);
        // Along the line at 20 Hz (≈ 1.5 m per tick, through turn 1 for M = 10): every tick
        // shifts the plan, and the held ticks after a failed QP must not allocate either.
        let state_at = |s: f64| mpc_support::state_on_line(&reference, s);
        let mut s = 10.0;
        for _ in 0..5 {
            ra.tick(&state_at(s));
            ra.prepare(dt);
            s += 1.5;
        }
        // The helper thread counts its own allocations (the counter is per thread).
        let on_helper = |ra: &controller::risk::RiskAverse<_>| {
            let mut n = 0;
            if let Some(w) = ra.rti().sqp().worker() {
                w.join(|| n = alloc_counter::so_far(), || ());
            }
            n
        };
        let helper_before = on_helper(&ra);
        let ((fresh, prepared, on_prepared_qp), allocations) = alloc_counter::count(|| {
            let (mut fresh, mut prepared, mut on_prepared_qp) = (0, 0, 0);
            for _ in 0..ticks {
                let plan = ra.tick(&state_at(s));
                fresh += usize::from(plan.status.is_fresh());
                on_prepared_qp += usize::from(plan.prepared_qp);
                prepared += usize::from(ra.prepare(dt).sqp_iterations > 0);
                s += 1.5;
            }
            (fresh, prepared, on_prepared_qp)
        });
        let helper = on_helper(&ra) - helper_before;
        assert_eq!(
            helper, 0,
            "M = {m}: the helper thread allocated {helper} times"
        );
        // and among them ticks on the QP their preparation linearized
        assert!(
            2 * fresh >= ticks && 2 * prepared >= ticks && on_prepared_qp > 0,
            "M = {m}, {threads} thread(s): only {fresh} of {ticks} ticks planned, \
             {prepared} prepared, {on_prepared_qp} on the prepared QP"
        );
        println!("M = {m}: {on_prepared_qp} of {ticks} ticks on the prepared QP");
        assert_eq!(
            allocations, 0,
            "M = {m}, {threads} thread(s): {allocations} allocations in {ticks} ticks"
        );
    }
}

/// The tick budget's paths (a QP stopped at the deadline, an SQP iteration not started, a
/// preparation cut short or not started) allocate nothing either: the shipped risk-averse
/// controller (M = 10, one SQP iteration a tick and two preparing the next) with budgets of
/// 3/2, a half and a tenth of its tick, measured here (the build profile's speed and the
/// machine's load vary), which leave its preparation too little time or none.
#[test]
fn ticks_cut_by_the_budget_allocate_nothing() {
    use controller::reference::ReferenceFile;
    use controller::spec::{self, ControllerKind, ControllerSpec};
    use model::{TireSets, VehicleConfig};

    let spec = ControllerSpec::new(ControllerKind::RiskAverse);
    let reference = ReferenceFile::builtin()
        .reference("builtin", spec.mpc.planning_margin_m)
        .unwrap();
    let build = |spec: &ControllerSpec| {
        spec::build(
            spec,
            &VehicleConfig::builtin(),
            &TireSets::builtin(),
            &reference,
        )
        .unwrap()
    };
    let state_at = |s: f64| mpc_support::state_on_line(&reference, s);
    let dt = std::time::Duration::from_millis(50);
    let mut free = build(&spec);
    free.prime(&state_at(10.0), 50);
    let mut tick_ns = 0;
    for j in 0..5 {
        tick_ns += free.tick(&state_at(10.0 + 1.5 * j as f64)).tick_ns;
        free.prepare(dt);
    }
    // half a tick: the later SQP iterations are not started; a tenth: the QP is stopped
    // 3/2 of a tick: the tick fits, its preparation is cut short; a half and a tenth: the
    // QP is stopped, and the preparation does not start
    for (num, den) in [(3, 2), (1, 2), (1, 10)] {
        let budgeted = ControllerSpec {
            tick_budget: Some(std::time::Duration::from_nanos(tick_ns * num / 5 / den)),
            ..spec.clone()
        };
        let mut planner = build(&budgeted);
        let mut s = 10.0;
        planner.prime(&state_at(s), 50);
        for _ in 0..5 {
            planner.tick(&state_at(s));
            planner.prepare(dt);
            s += 1.5;
        }
        let ((over, fresh, prepared), allocations) = alloc_counter::count(|| {
            let (mut over, mut fresh, mut prepared) = (0, 0, 0);
            for _ in 0..40 {
                let plan = planner.tick(&state_at(s));
                over += usize::from(plan.over_budget);
                fresh += usize::from(plan.status.is_fresh());
                prepared += planner.prepare(dt).sqp_iterations as usize;
                s += 1.5;
            }
            (over, fresh, prepared)
        });
        println!(
            "{num}/{den} of a tick, 40 ticks: {over} over budget, {fresh} fresh, {prepared} \
             preparation iterations"
        );
        assert!(
            prepared < 80 && (over > 0 || num > den),
            "no tick or preparation reached the budget: the test tests nothing"
        );
        assert_eq!(allocations, 0, "{allocations} allocations in 40 ticks");
    }
}
