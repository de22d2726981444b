//! The risk-averse pieces of the assembler: particles that equal the nominal reproduce the
//! nominal plan, re-simulated particles satisfy their dynamics, and the particles' control
//! saturation is C¹ and stays within the actuator limits.

use controller::lqr::{self, LqrSettings};
use controller::ocp::{Iterate, soft_clamp};
use controller::planner::Planner;
use controller::qp::VecX;
use controller::qp::clarabel::{ClarabelBackend, ClarabelSettings};
use controller::risk::RiskAverse;
use controller::rti::Rti;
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
