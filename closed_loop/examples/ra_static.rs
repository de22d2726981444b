use closed_loop::{ControllerKind, ControllerSpec, controllers};
use controller::reference::ReferenceFile;
use model::vehicle::ix;
use model::{TireSets, VehicleConfig};

fn main() {
    let vehicle = VehicleConfig::builtin();
    let tires = TireSets::builtin();
    let file = ReferenceFile::builtin();
    let m: usize = std::env::args()
        .nth(1)
        .and_then(|a| a.parse().ok())
        .unwrap_or(10);
    let s0: f64 = std::env::args()
        .nth(2)
        .and_then(|a| a.parse().ok())
        .unwrap_or(0.0);
    for kind in [ControllerKind::Nominal, ControllerKind::RiskAverse] {
        let mut spec = ControllerSpec::new(kind);
        if let Ok(b) = std::env::var("BT") {
            spec.sqp.max_backtracks = b.parse().unwrap();
        }
        spec.samples = Some(m);
        if let Ok(f) = std::env::var("MARGIN") {
            spec.mpc.planning_margin_m = f.parse().unwrap();
        }
        if let Ok(f) = std::env::var("RW") {
            let f: f64 = f.parse().unwrap();
            spec.lqr.control_weights.iter_mut().for_each(|w| *w *= f);
        }
        if std::env::var("FROZEN").is_ok() {
            spec.lqr.method = controller::lqr::LqrMethod::Frozen;
        }
        let reference = file.reference("b", spec.mpc.planning_margin_m).unwrap();
        let mut p = controllers::build(&spec, &vehicle, &tires, &reference).unwrap();
        let mut x = reference.at(s0).x;
        x[ix::T] = s0;
        for i in 0..25 {
            let plan = p.tick(&x);
            if i % 3 == 0 || i == 24 {
                println!(
                    "{kind} {i}: {:?} {:?} a={:.3} step={:.2e} defect={:.2e} it={} u0={:.3?} u8={:.3?} u16={:.3?} v16={:.2} e16={:.2}",
                    plan.status,
                    plan.qp_status,
                    plan.alpha,
                    plan.step,
                    plan.max_defect,
                    plan.qp_iterations,
                    plan.u[1],
                    plan.u[8],
                    plan.u[16],
                    plan.x[16][1],
                    plan.x[16][5]
                );
            }
        }
    }
}
