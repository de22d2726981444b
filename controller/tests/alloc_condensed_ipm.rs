//! `CondensedIpm::solve` allocates nothing after setup: not on random structured QPs of every
//! kind of row, not with the warm start, not on refused data, and not in a real-time loop.

mod qp_support;

mod mpc_support;

use controller::qp::condensed_ipm::{CondensedIpm, CondensedIpmSettings};
use controller::qp::{InitialNode, QpBackend, QpDims, QpSolution, QpStatus};
use controller::rti::Rti;
use controller::settings::MpcSettings;
use controller::sqp::SqpSettings;
use qp_support::{Shape, random_qp, rng};

#[global_allocator]
static GLOBAL: alloc_counter::Counting = alloc_counter::Counting;

const SOLVES: usize = 12;

#[test]
fn solve_allocates_nothing() {
    for (m, warm) in [(0, false), (3, false), (10, false), (10, true)] {
        let d = QpDims {
            horizon: 12,
            particles: m,
            node_rows: 3,
            initial: InitialNode::Fixed,
        };
        let qps: Vec<_> = (0..4)
            .map(|s| random_qp(&mut rng(s), d, &Shape::default()).0)
            .collect();
        let settings = CondensedIpmSettings {
            warm_start: warm,
            ..CondensedIpmSettings::default()
        };
        let mut b = CondensedIpm::setup(&d, &settings).unwrap();
        let mut sol = QpSolution::new(&d);
        assert_eq!(b.solve(&qps[0], &mut sol), QpStatus::Solved);
        let mut statuses = [QpStatus::InvalidData; SOLVES];
        let allocs = alloc_counter::allocations(|| {
            for (j, s) in statuses.iter_mut().enumerate() {
                *s = b.solve(&qps[j % qps.len()], &mut sol);
            }
        });
        assert!(
            statuses.iter().all(|s| s.is_usable()),
            "M={m}: {statuses:?}"
        );
        assert_eq!(allocs, 0, "M={m} warm={warm}: {allocs} allocations");

        // refusals and failures allocate nothing either
        let mut bad = qps[1].clone();
        bad.gx[0][0] = f64::NAN;
        let mut crossed = qps[2].clone();
        crossed.u_lo[3][1] = 2.0;
        crossed.u_hi[3][1] = 1.0;
        let refused = alloc_counter::allocations(|| {
            assert_eq!(b.solve(&bad, &mut sol), QpStatus::InvalidData);
            assert_eq!(b.solve(&crossed, &mut sol), QpStatus::PrimalInfeasible);
        });
        assert_eq!(refused, 0, "M={m}");
    }

    // the nominal real-time iteration on this backend: nothing allocates in a tick
    let settings = MpcSettings::default();
    let ocp = mpc_support::nominal_ocp(&settings);
    let reference = mpc_support::reference(&settings);
    let ipm = CondensedIpmSettings {
        warm_start: true,
        ..CondensedIpmSettings::default()
    };
    let mut rti: Rti<CondensedIpm> =
        Rti::new(ocp, reference.clone(), &ipm, SqpSettings::default()).unwrap();
    let state_at = |s: f64| mpc_support::state_on_line(&reference, s);
    let mut s = 10.0;
    for _ in 0..20 {
        rti.tick(&state_at(s));
        s += 0.25;
    }
    let ticks = 100;
    let mut fresh = 0;
    let allocs = alloc_counter::allocations(|| {
        for _ in 0..ticks {
            if rti.tick(&state_at(s)).status.is_fresh() {
                fresh += 1;
            }
            s += 0.25;
        }
    });
    assert_eq!(fresh, ticks, "every tick should plan");
    assert_eq!(allocs, 0, "{allocs} allocations in {ticks} real-time ticks");
}
