//! What the MPC tests build again and again: the nominal OCP on the shipped vehicle, the
//! shipped reference, and a state on the racing line.

#![allow(dead_code)] // each test binary uses its own subset

use controller::ocp::{Ocp, Scaling};
use controller::reference::{Reference, ReferenceFile};
use controller::settings::MpcSettings;
use model::vehicle::ix;
use model::{NX, TireParams, VehicleConfig};

/// The shipped reference with the planning margin of `settings`.
pub fn reference(settings: &MpcSettings) -> Reference {
    ReferenceFile::builtin()
        .reference("builtin", settings.planning_margin_m)
        .unwrap()
}

/// The assembler for the shipped vehicle with `thetas` (nominal first, then particles).
pub fn ocp(settings: &MpcSettings, thetas: Vec<TireParams>) -> Ocp {
    let veh = VehicleConfig::builtin();
    Ocp::new(
        veh.chassis,
        veh.limits,
        thetas,
        settings.ocp(),
        Scaling::default(),
    )
    .unwrap()
}

/// The nominal OCP (`θ̄` only).
pub fn nominal_ocp(settings: &MpcSettings) -> Ocp {
    ocp(settings, vec![model::TireSets::builtin().nominal])
}

/// The path state on the racing line at `s` (the reference's states, `s` in slot 7).
pub fn state_on_line(reference: &Reference, s: f64) -> [f64; NX] {
    let mut x = reference.at(s).x;
    x[ix::T] = s;
    x
}

/// The risk-averse planner on the condensed IPM for `thetas` (nominal first, then the
/// particles), with the default LQR gain schedules.
pub fn risk_averse(
    settings: &MpcSettings,
    thetas: Vec<TireParams>,
) -> controller::risk::RiskAverse<controller::qp::condensed_ipm::CondensedIpm> {
    risk_averse_with(settings, thetas, controller::sqp::SqpSettings::default())
}

/// [`risk_averse`] with the SQP settings `sqp` (e.g. two threads).
pub fn risk_averse_with(
    settings: &MpcSettings,
    thetas: Vec<TireParams>,
    sqp: controller::sqp::SqpSettings,
) -> controller::risk::RiskAverse<controller::qp::condensed_ipm::CondensedIpm> {
    use controller::lqr::{self, LqrSettings};
    use controller::qp::condensed_ipm::CondensedIpmSettings;
    let veh = VehicleConfig::builtin();
    let reference = reference(settings);
    let rti = controller::rti::Rti::new(
        ocp(settings, thetas.clone()),
        reference.clone(),
        &CondensedIpmSettings::default(),
        sqp,
    )
    .unwrap();
    let schedules = lqr::gain_schedules(
        &veh.chassis,
        &reference,
        &thetas[1..],
        &LqrSettings::default(),
    )
    .unwrap();
    controller::risk::RiskAverse::new(rti, schedules).unwrap()
}
