//! The risk-averse pieces of the assembler: particles that equal the nominal reproduce the
//! nominal plan, re-simulated particles satisfy their dynamics, and the particles' control
//! saturation is C¹ and stays within the actuator limits.

use controller::lqr::{self, LqrSettings};
use controller::ocp::{Iterate, Ocp, soft_clamp};
use controller::planner::Planner;
use controller::qp::VecX;
use controller::qp::clarabel::{ClarabelBackend, ClarabelSettings};
use controller::reference::Reference;
use controller::risk::RiskAverse;
use controller::rti::{PlanStatus, Rti};
use controller::settings::MpcSettings;
use controller::sqp::SqpSettings;
use model::vehicle::ix;
use model::{TireParams, TireSets, VehicleConfig};

mod mpc_support;

use mpc_support::{reference, state_on_line as state_at};

fn planner(thetas: Vec<TireParams>) -> Box<dyn Planner> {
    let veh = VehicleConfig::builtin();
    let settings = MpcSettings::default();
    let reference = reference(&settings);
    let ocp = mpc_support::ocp(&settings, thetas.clone());
    let rti: Rti<ClarabelBackend> = Rti::new(
        ocp,
        reference.clone(),
        &ClarabelSettings::default(),
        SqpSettings::default(),
    )
    .unwrap();
    if thetas.len() == 1 {
        return Box::new(rti);
    }
    let schedules = lqr::gain_schedules(
        &veh.chassis,
        &reference,
        &thetas[1..],
        &LqrSettings::default(),
    )
    .unwrap();
    Box::new(RiskAverse::new(rti, schedules).unwrap())
}

#[test]
fn particles_equal_to_the_nominal_reproduce_the_nominal_plan() {
    let nominal = TireSets::builtin().nominal;
    let reference = reference(&MpcSettings::default());
    let x = state_at(&reference, 40.0);
    let mut alone = planner(vec![nominal]);
    let mut with_copies = planner(vec![nominal; 4]);
    let a = alone.prime(&x, 100).clone();
    let b = with_copies.prime(&x, 100).clone();
    // The copies' saturation bias (a quarter band at a limit, 19 N m at full throttle) keeps
    // them a hair off the nominal, so the risk-averse iteration settles more slowly.
    assert!(a.step < 1e-5, "nominal not converged: {}", a.step);
    assert!(
        b.step < 1e-2,
        "risk-averse not settled: {} {:?} {:?}",
        b.step,
        b.status,
        b.qp_status
    );
    for k in 0..a.u.len() {
        for r in 0..3 {
            // Within twice the saturation bias on the torques.
            let scale = [0.01, 40.0, 40.0][r];
            assert!(
                (a.u[k][r] - b.u[k][r]).abs() < scale,
                "node {k} control {r}: {} vs {}",
                a.u[k][r],
                b.u[k][r]
            );
        }
    }
}

#[test]
fn resimulated_particles_satisfy_their_dynamics() {
    let veh = VehicleConfig::builtin();
    let tires = TireSets::builtin();
    let settings = MpcSettings::default();
    let reference = reference(&settings);
    let thetas: Vec<TireParams> = std::iter::once(tires.nominal)
        .chain(tires.mpc[3..6].iter().copied())
        .collect();
    let mut ocp = mpc_support::ocp(&settings, thetas.clone());
    let schedules = lqr::gain_schedules(
        &veh.chassis,
        &reference,
        &thetas[1..],
        &LqrSettings::default(),
    )
    .unwrap();
    let s0 = 20.0;
    lqr::install(&mut ocp, &schedules, s0).unwrap();
    let dims = *ocp.dims();
    let mut it = Iterate::new(&dims);
    it.s0 = s0;
    let mut t = 0.0;
    for k in 0..=dims.horizon {
        let mut x = reference.at(s0 + 3.0 * k as f64).x;
        if k > 0 {
            t += 3.0 / x[ix::V];
        }
        x[ix::T] = t;
        for i in 0..dims.chains() {
            it.x[dims.node(i, k)] = x;
        }
        it.u[k] = reference.at(s0 + 3.0 * k as f64).u;
    }
    let mut f = vec![VecX::zeros(); dims.chains() * dims.horizon];
    ocp.residuals(&it, &reference, &mut f);
    let before = f[dims.horizon..]
        .iter()
        .map(|v| v.amax())
        .fold(0.0, f64::max);
    let lost = ocp.simulate_particles(&mut it, &reference);
    assert_eq!(
        lost, 0,
        "a mild particle on the straight should not be lost"
    );
    ocp.residuals(&it, &reference, &mut f);
    let after = f[dims.horizon..]
        .iter()
        .map(|v| v.amax())
        .fold(0.0, f64::max);
    assert!(
        before > 1e-3,
        "the copies of the nominal were not consistent with θ^i: {before}"
    );
    assert!(
        after < 1e-9,
        "particle defects after re-simulation: {after}"
    );
    // The particles differ from the nominal: they were simulated under their own θ.
    let d =
        (it.x[dims.node(1, dims.horizon)][ix::V] - it.x[dims.node(0, dims.horizon)][ix::V]).abs();
    assert!(d > 1e-3, "particle 1 equals the nominal");
}

#[test]
fn soft_clamp_is_c1_and_within_limits() {
    let (lo, hi, w) = (-3000.0, 0.0, 30.0);
    let mut prev = soft_clamp(-4000.0, lo, hi, w);
    let mut u = -4000.0;
    while u < 1000.0 {
        u += 0.5;
        let (v, slope) = soft_clamp(u, lo, hi, w);
        assert!((lo..=hi).contains(&v), "{u} -> {v}");
        assert!((0.0..=1.0).contains(&slope));
        // Continuity of the value and of the slope (C¹).
        assert!((v - prev.0).abs() <= 0.5 + 1e-12);
        assert!(
            (slope - prev.1).abs() <= 0.5 / (2.0 * w) + 1e-12,
            "slope jumps at {u}"
        );
        // The slope is the derivative.
        let fd = (soft_clamp(u + 1e-6, lo, hi, w).0 - soft_clamp(u - 1e-6, lo, hi, w).0) / 2e-6;
        assert!((fd - slope).abs() < 1e-4, "{u}: {fd} vs {slope}");
        prev = (v, slope);
    }
    assert_eq!(soft_clamp(-1500.0, lo, hi, w), (-1500.0, 1.0));
    assert_eq!(soft_clamp(500.0, lo, hi, w), (0.0, 0.0));
}

/// Worst bound excess `G^i = max_k (|e^i_k − e_mid,k| − Δe_k)` of every particle [m].
fn worst_excess(ocp: &Ocp, it: &Iterate, reference: &Reference) -> Vec<f64> {
    let dims = *ocp.dims();
    (1..=dims.particles)
        .map(|i| {
            (1..=dims.horizon)
                .map(|k| {
                    let rf = reference.at(ocp.s_node(it.s0, k));
                    let (mid, half) = (0.5 * (rf.e_max + rf.e_min), 0.5 * (rf.e_max - rf.e_min));
                    (it.x[dims.node(i, k)][ix::E] - mid).abs() - half
                })
                .fold(f64::NEG_INFINITY, f64::max)
        })
        .collect()
}

/// The sample CVaR by its definition: the mean of the `Mα` largest values, the boundary one
/// weighted by its fraction (Rockafellar–Uryasev on an empirical distribution).
fn cvar_by_sorting(values: &[f64], alpha: f64) -> f64 {
    let mut v = values.to_vec();
    v.sort_by(|a, b| b.total_cmp(a));
    let tail = alpha * v.len() as f64;
    let (mut left, mut sum) = (tail, 0.0);
    for x in v {
        let w = left.min(1.0);
        if w <= 0.0 {
            break;
        }
        sum += w * x;
        left -= w;
    }
    sum / tail
}

#[test]
fn settled_risk_variables_are_the_sample_cvar_and_satisfy_every_row() {
    let tires = TireSets::builtin();
    let reference = reference(&MpcSettings::default());
    let thetas: Vec<TireParams> = std::iter::once(tires.nominal)
        .chain(tires.mpc.iter().copied())
        .collect();
    let mut rng_state = 0x2545_f491_4f6c_dd1du64;
    let mut uniform = move || {
        rng_state ^= rng_state << 13;
        rng_state ^= rng_state >> 7;
        rng_state ^= rng_state << 17;
        (rng_state >> 11) as f64 / (1u64 << 53) as f64
    };
    for alpha in [0.05, 0.1, 0.25, 0.37, 0.5, 1.0] {
        let settings = MpcSettings {
            alpha,
            ..Default::default()
        };
        let ocp = mpc_support::ocp(&settings, thetas.clone());
        let dims = *ocp.dims();
        for trial in 0..20 {
            let mut it = Iterate::new(&dims);
            it.s0 = 37.0 * trial as f64;
            // Particles scattered ±8 m around the line: some inside, some far out.
            for i in 1..=dims.particles {
                for k in 0..=dims.horizon {
                    it.x[dims.node(i, k)][ix::E] = 16.0 * (uniform() - 0.5);
                }
            }
            ocp.settle_risk_variables(&mut it, &reference);
            let g = worst_excess(&ocp, &it, &reference);
            let m_alpha = dims.particles as f64 * alpha;
            let cvar = cvar_by_sorting(&g, alpha);
            let from_variables = it.xi + it.y.iter().sum::<f64>() / m_alpha;
            assert!(
                (cvar - from_variables).abs() < 1e-9,
                "α {alpha}: CVaR {cvar} by sorting, {from_variables} from (ξ, y)"
            );
            assert!((it.sigma - (m_alpha * cvar).max(0.0)).abs() < 1e-9);
            // Every CVaR row holds: y ≥ 0, G^i − ξ ≤ y^i, Mα ξ + Σ y − σ ≤ 0.
            for (gi, yi) in g.iter().zip(&it.y) {
                assert!(*yi >= 0.0 && gi - it.xi <= yi + 1e-12);
            }
            assert!(m_alpha * it.xi + it.y.iter().sum::<f64>() - it.sigma <= 1e-9);
        }
    }
}

#[test]
fn converged_risk_averse_plan_meets_the_cvar_and_with_alpha_at_most_one_over_m_every_particle() {
    // On the back straight, with turn 2 entering the horizon: the risk constraint shapes the
    // plan but can be met (docs/mpc.md).
    let tires = TireSets::builtin();
    let settings = MpcSettings::default();
    assert!(settings.alpha * tires.mpc.len() as f64 <= 1.0 + 1e-12);
    let reference = reference(&settings);
    let thetas: Vec<TireParams> = std::iter::once(tires.nominal)
        .chain(tires.mpc.iter().copied())
        .collect();
    let x = state_at(&reference, 360.0);
    let mut ra = mpc_support::risk_averse(&settings, thetas);
    ra.prime(&x, 300);
    let plan = ra.plan();
    assert!(plan.status.is_fresh(), "{:?}", plan.status);
    assert_eq!(plan.particles_lost, 0);
    let (ocp, it) = (ra.rti().ocp(), ra.rti().iterate());
    let g = worst_excess(ocp, it, &reference);
    let cvar = cvar_by_sorting(&g, settings.alpha);
    assert!(
        cvar <= 1e-6,
        "CVaR {cvar} > 0 at the converged plan; G = {g:?}"
    );
    assert!(it.sigma <= 1e-6, "elastic slack {} in use", it.sigma);
    // Mα ≤ 1: the CVaR is the largest excess, so no particle leaves the bounds.
    for (i, gi) in g.iter().enumerate() {
        assert!(
            *gi <= 1e-6,
            "particle {} outside the bounds by {gi} m",
            i + 1
        );
    }
    // The constraint shapes the plan: the worst particle sits within a metre of its bound.
    assert!(
        g.iter().fold(f64::NEG_INFINITY, |a, b| a.max(*b)) > -1.0,
        "{g:?}"
    );
}

#[test]
fn an_infeasible_risk_constraint_is_a_status_and_keeps_the_last_plan() {
    // With the hard CVaR (no elastic slack) the particles must start inside the bounds at
    // node 1; from 8 m outside the line's bounds no plan can have them there.
    let tires = TireSets::builtin();
    let settings = MpcSettings {
        cvar_slack_weight: 0.0,
        ..Default::default()
    };
    let reference = reference(&settings);
    let thetas: Vec<TireParams> = std::iter::once(tires.nominal)
        .chain(tires.mpc[..3].iter().copied())
        .collect();
    let mut ra = mpc_support::risk_averse(&settings, thetas);
    let good = state_at(&reference, 60.0);
    assert!(ra.prime(&good, 30).status.is_fresh());
    let before = ra.plan().clone();
    let mut wide = good;
    wide[ix::E] = -8.0;
    wide[ix::T] = 61.5;
    let plan = ra.tick(&wide);
    assert_eq!(
        plan.status,
        PlanStatus::HeldQpFailed,
        "{:?}",
        plan.qp_status
    );
    assert!(plan.u.iter().flatten().all(|v| v.is_finite()));
    // The last plan stays in force, shifted to the new s0 (resampled on the shifted grid).
    assert!((plan.s0 - 61.5).abs() < 1e-12);
    for s in [63.0, 70.0, 90.0] {
        let (a, b) = (plan.control_at(s), before.control_at(s));
        assert!(
            (a[0] - b[0]).abs() < 0.02,
            "steering at {s}: {} vs {}",
            a[0],
            b[0]
        );
        assert!(
            (a[1] - b[1]).abs() < 200.0,
            "torque at {s}: {} vs {}",
            a[1],
            b[1]
        );
    }
}
