//! Real MPC QPs for the condensed backend's tests, benchmark and examples: the QPs of a
//! real-time iteration along the shipped racing line.

#![allow(dead_code)]

use controller::ocp::{Gain, Iterate, Ocp, Scaling};
use controller::qp::MpcQp;
use controller::qp::condensed_ipm::{CondensedIpm, CondensedIpmSettings};
use controller::reference::{Reference, ReferenceFile};
use controller::rti::Rti;
use controller::settings::MpcSettings;
use controller::sqp::SqpSettings;
use model::vehicle::ix;
use model::{TireParams, TireSets, VehicleConfig};

/// `m` particle parameter sets: the paper's ten, then copies with friction scaled by ±2 %,
/// ±4 %, ….
pub fn particles(m: usize) -> Vec<TireParams> {
    let mpc = TireSets::builtin().mpc;
    (0..m)
        .map(|i| {
            let t = mpc[i % mpc.len()];
            let sign = if i % 2 == 0 { 1.0 } else { -1.0 };
            let f = 1.0 + 0.02 * ((i / mpc.len()) as f64) * sign;
            TireParams::new(t.mu_f * f, t.mu_r * f, t.c_f, t.c_r)
        })
        .collect()
}

/// The MPC's assembler with `m` particles and, when `gains`, a constant feedback gain on `e`
/// and `Δφ` for every particle (so that the particles' `Bn`, `Dn` blocks are nonzero, as with
/// the LQR gains).
pub fn ocp(m: usize, gains: bool) -> (Ocp, Reference) {
    let veh = VehicleConfig::builtin();
    let settings = MpcSettings::default();
    let mut theta = vec![TireSets::builtin().nominal];
    theta.extend(particles(m));
    let mut ocp = Ocp::new(
        veh.chassis,
        veh.limits,
        theta,
        settings.ocp(),
        Scaling::default(),
    )
    .expect("ocp");
    if gains {
        let mut gain = Gain::zeros();
        gain[(0, ix::E)] = 0.05;
        gain[(0, ix::D_PHI)] = 0.5;
        for i in 1..=m {
            for k in 0..=settings.horizon {
                ocp.set_gain(i, k, &gain);
            }
        }
    }
    let reference = ReferenceFile::builtin()
        .reference("builtin", settings.planning_margin_m)
        .expect("reference");
    (ocp, reference)
}

/// The QPs of `count` ticks of a risk-averse real-time iteration with `m` particles (driven
/// by the condensed backend, warm-started), the car 40 m into the lap, advancing 0.5 m per
/// tick and pushed laterally on a slow sine. Each QP is the linearization at the iterate a
/// tick left, i.e. the next tick's QP before its shift.
pub fn sequence(m: usize, count: usize, gains: bool) -> Vec<MpcQp> {
    let (ocp, reference) = ocp(m, gains);
    let mut lin = ocp.clone();
    let d = *ocp.dims();
    let settings = CondensedIpmSettings {
        warm_start: true,
        ..CondensedIpmSettings::default()
    };
    let mut rti: Rti<CondensedIpm> =
        Rti::new(ocp, reference.clone(), &settings, SqpSettings::default()).expect("rti");
    let mut it = Iterate::new(&d);
    let mut out = Vec::with_capacity(count);
    let mut s = 40.0;
    for tick in 0..count + 5 {
        let mut x = reference.at(s).x;
        x[ix::T] = s;
        x[ix::E] += 0.5 * (tick as f64 * 0.2).sin();
        rti.tick(&x);
        s += 0.5;
        if tick >= 5 {
            it.copy_from(rti.iterate());
            let mut qp = MpcQp::new(d).expect("qp");
            lin.linearize(&it, &reference, &mut qp);
            out.push(qp);
        }
    }
    out
}
