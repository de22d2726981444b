//! The particles' LQR gains along the lap for a few of Table I's samples (θ¹, θ², θ⁴, θ³):
//! the rear torque's gains on v, ω_r, β, r, e, the front brake's on v, ω_r and the steering's.
//! It showed the negative wheel-speed gain `K[τ_comb,r, ω_r]` (docs/mpc.md, Closed loop, item 7).
use controller::lqr::{self, LqrSettings};
use controller::reference::ReferenceFile;
use controller::spec::{ControllerKind, ControllerSpec};
use model::vehicle::ix;
use model::{TireSets, VehicleConfig};
fn main() -> Result<(), Box<dyn std::error::Error>> {
    let (vehicle, tires) = (VehicleConfig::builtin(), TireSets::builtin());
    let file = ReferenceFile::builtin();
    let reference = file.reference("builtin", 0.5)?;
    let spec = ControllerSpec::new(ControllerKind::RiskAverse);
    let th = spec.thetas(&tires)?;
    let pick = [1usize, 2, 4, 3];
    let scheds = lqr::gain_schedules(
        &vehicle.chassis,
        &reference,
        &pick.map(|i| th[i]),
        &LqrSettings::default(),
    )?;
    for s in [
        250.0, 300.0, 340.0, 380.0, 400.0, 420.0, 450.0, 480.0, 520.0,
    ] {
        let rf = reference.at(s);
        println!(
            "s {s:5.0} v_ref {:.1} ω_ref {:.0} u_ref ({:.3},{:.0},{:.0})",
            rf.x[ix::V],
            rf.x[ix::OMEGA_R],
            rf.u[0],
            rf.u[1],
            rf.u[2]
        );
        for (j, sc) in scheds.iter().enumerate() {
            let k = sc.gain_at(s);
            println!(
                "  θ{} τr: v {:+8.1} ω {:+7.2} β {:+9.0} r {:+8.0} e {:+7.1} | τf: v {:+8.1} ω {:+7.2} | δ: v {:+.4} ω {:+.5} β {:+.3} r {:+.3} e {:+.4} Δφ {:+.3}",
                pick[j],
                k[(1, ix::V)],
                k[(1, ix::OMEGA_R)],
                k[(1, ix::BETA)],
                k[(1, ix::R)],
                k[(1, ix::E)],
                k[(2, ix::V)],
                k[(2, ix::OMEGA_R)],
                k[(0, ix::V)],
                k[(0, ix::OMEGA_R)],
                k[(0, ix::BETA)],
                k[(0, ix::R)],
                k[(0, ix::E)],
                k[(0, ix::D_PHI)]
            );
        }
    }
    Ok(())
}
