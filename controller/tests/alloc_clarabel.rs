//! Allocation count of `ClarabelBackend::solve` after warm-up, pinned.
//!
//! Our scatter and extraction allocate nothing; clarabel itself allocates inside `solve` (its
//! timers re-insert their sub-timer map entries after a reset). The count is pinned exactly, so a
//! new allocation — ours or a clarabel upgrade's — fails this test.

mod qp_support;

use clarabel::algebra::CscMatrix;
use clarabel::solver::{DefaultSettingsBuilder, DefaultSolver, IPSolver, SupportedConeT};
use controller::qp::clarabel::{ClarabelBackend, ClarabelSettings};
use controller::qp::{InitialNode, QpBackend, QpDims, QpSolution, QpStatus};
use qp_support::{Shape, random_qp, rng};

#[global_allocator]
static GLOBAL: alloc_counter::Counting = alloc_counter::Counting;

/// Allocations per `solve` made inside clarabel itself (its timers), whatever the problem.
const CLARABEL_ALLOCS_PER_SOLVE: usize = 1;

const SOLVES: usize = 20;

/// One test function, so that no other test thread allocates while counting.
#[test]
fn solve_allocates_only_inside_clarabel() {
    // a bare clarabel solver on a tiny QP: what clarabel's own `solve` allocates
    let p = CscMatrix::new(2, 2, vec![0, 1, 2], vec![0, 1], vec![1.0, 1.0]);
    let a = CscMatrix::new(2, 2, vec![0, 1, 2], vec![0, 1], vec![1.0, 1.0]);
    let settings = DefaultSettingsBuilder::default()
        .verbose(false)
        .presolve_enable(false)
        .direct_solve_method("qdldl".to_string())
        .build()
        .unwrap();
    let cones = [SupportedConeT::NonnegativeConeT(2)];
    let mut bare = DefaultSolver::new(&p, &[1.0, -1.0], &a, &[1.0, 1.0], &cones, settings).unwrap();
    bare.solve();
    let bare_allocs = alloc_counter::allocations(|| {
        for _ in 0..SOLVES {
            bare.solve();
        }
    });
    println!("bare clarabel: {bare_allocs} allocations in {SOLVES} solves");
    assert_eq!(bare_allocs, CLARABEL_ALLOCS_PER_SOLVE * SOLVES);

    for (m, init) in [
        (0, InitialNode::Fixed),
        (10, InitialNode::Fixed),
        (0, InitialNode::Periodic),
    ] {
        let d = QpDims {
            horizon: 12,
            particles: m,
            node_rows: 3,
            initial: init,
        };
        let qps: Vec<_> = (0..4)
            .map(|s| random_qp(&mut rng(s), d, &Shape::default()).0)
            .collect();
        let mut b = ClarabelBackend::setup(&d, &ClarabelSettings::default()).unwrap();
        let mut sol = QpSolution::new(&d);
        // warm-up
        assert_eq!(b.solve(&qps[0], &mut sol), QpStatus::Solved);
        let mut statuses = [QpStatus::InvalidData; SOLVES];
        let allocs = alloc_counter::allocations(|| {
            for (j, s) in statuses.iter_mut().enumerate() {
                *s = b.solve(&qps[j % qps.len()], &mut sol);
            }
        });
        assert!(
            statuses.iter().all(|s| *s == QpStatus::Solved),
            "{statuses:?}"
        );
        println!("ClarabelBackend M={m} {init:?}: {allocs} allocations in {SOLVES} solves");
        assert_eq!(allocs, CLARABEL_ALLOCS_PER_SOLVE * SOLVES, "M={m} {init:?}");

        // the refusals allocate nothing at all
        let mut bad = qps[1].clone();
        bad.gx[0][0] = f64::NAN;
        let refused = alloc_counter::allocations(|| {
            for _ in 0..SOLVES {
                assert_eq!(b.solve(&bad, &mut sol), QpStatus::InvalidData);
            }
        });
        assert_eq!(refused, 0);
    }
}
