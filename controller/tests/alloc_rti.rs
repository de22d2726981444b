//! Allocations per real-time tick after warm-up: none from ramp's own code, and exactly the
//! pinned number from inside clarabel (its per-solve timers), so that any new one fails.

use controller::ocp::{Ocp, Scaling};
use controller::qp::clarabel::{ClarabelBackend, ClarabelSettings};
use controller::qp::{MpcQp, QpBackend, QpSolution};
use controller::reference::ReferenceFile;
use controller::rti::Rti;
use controller::settings::MpcSettings;
use controller::sqp::SqpSettings;
use model::vehicle::ix;
use model::{TireSets, VehicleConfig};

#[global_allocator]
static GLOBAL: alloc_counter::Counting = alloc_counter::Counting;

/// clarabel 0.11 allocates once per `solve()` (its timers); measured on its own below.
const CLARABEL_ALLOCATIONS_PER_SOLVE: usize = 1;

#[test]
fn nominal_tick_allocates_only_inside_clarabel() {
    let veh = VehicleConfig::builtin();
    let settings = MpcSettings::default();
    let ocp = Ocp::new(
        veh.chassis,
        veh.limits,
        vec![TireSets::builtin().nominal],
        settings.ocp(),
        Scaling::default(),
    )
    .unwrap();
    let file = ReferenceFile::builtin();
    let reference = file
        .reference("builtin", settings.planning_margin_m)
        .unwrap();
    let mut rti: Rti<ClarabelBackend> = Rti::new(
        ocp.clone(),
        reference.clone(),
        &ClarabelSettings::default(),
        SqpSettings::default(),
    )
    .unwrap();

    // The state advances along the racing line at 100 Hz, so every tick shifts the plan.
    let state_at = |s: f64| {
        let mut x = reference.at(s).x;
        x[ix::T] = s;
        x
    };
    let mut s = 10.0;
    for _ in 0..20 {
        rti.tick(&state_at(s));
        s += 0.25;
    }
    let ticks = 500;
    let (fresh, total) = alloc_counter::count(|| {
        let mut fresh = 0;
        for _ in 0..ticks {
            if rti.tick(&state_at(s)).status.is_fresh() {
                fresh += 1;
            }
            s += 0.25;
        }
        fresh
    });
    assert_eq!(fresh, ticks, "every tick should plan");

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

    // One QP per tick: everything counted came from inside clarabel.
    assert_eq!(
        total,
        ticks * CLARABEL_ALLOCATIONS_PER_SOLVE,
        "ramp's own code allocated in a tick"
    );
}
