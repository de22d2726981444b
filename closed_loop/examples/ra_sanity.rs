use closed_loop::{ControllerKind, ControllerSpec, controllers};
use controller::reference::ReferenceFile;
use model::vehicle::ix;
use model::{TireSets, VehicleConfig};

fn main() {
    let vehicle = VehicleConfig::builtin();
    let mut tires = TireSets::builtin();
    let copy = std::env::var("COPY").is_ok();
    if copy {
        tires.mpc = vec![tires.nominal; 3];
    }
    let s0: f64 = std::env::args()
        .nth(1)
        .and_then(|a| a.parse().ok())
        .unwrap_or(0.0);
    let m: usize = std::env::args()
        .nth(2)
        .and_then(|a| a.parse().ok())
        .unwrap_or(3);
    for kind in [ControllerKind::Nominal, ControllerKind::RiskAverse] {
        let mut spec = ControllerSpec::new(kind);
        spec.samples = Some(m.min(tires.mpc.len()));
        let reference = file_ref();
        let mut p = controllers::build(&spec, &vehicle, &tires, &reference).unwrap();
        let mut x = reference.at(s0).x;
        x[ix::T] = s0;
        let plan = p.prime(&x, 100).clone();
        println!(
            "{kind}: {:?} a={:.3} step={:.2e} defect={:.2e} lost={} u1={:.3?} u8={:.3?} u16={:.3?} v16={:.2} e16={:.2}",
            plan.status,
            plan.alpha,
            plan.step,
            plan.max_defect,
            plan.particles_lost,
            plan.u[1],
            plan.u[8],
            plan.u[16],
            plan.x[16][1],
            plan.x[16][5]
        );
    }
}
fn file_ref() -> controller::reference::Reference {
    ReferenceFile::builtin().reference("b", 0.5).unwrap()
}
