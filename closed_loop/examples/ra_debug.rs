use controller::lqr::{self, LqrSettings};
use controller::ocp::{Ocp, Scaling};
use controller::planner::Planner;
use controller::qp::VecX;
use controller::qp::clarabel::{ClarabelBackend, ClarabelSettings};
use controller::reference::ReferenceFile;
use controller::risk::RiskAverse;
use controller::rti::Rti;
use controller::settings::MpcSettings;
use controller::sqp::SqpSettings;
use model::vehicle::ix;
use model::{TireSets, VehicleConfig};

fn main() {
    let veh = VehicleConfig::builtin();
    let tires = TireSets::builtin();
    let m: usize = std::env::args()
        .nth(1)
        .and_then(|a| a.parse().ok())
        .unwrap_or(3);
    let s0: f64 = std::env::args()
        .nth(2)
        .and_then(|a| a.parse().ok())
        .unwrap_or(0.0);
    let zero_gain = std::env::var("ZG").is_ok();
    let mut settings = MpcSettings::default();
    settings.planning_margin_m = 0.5;
    let mut thetas = vec![tires.nominal];
    thetas.extend(tires.mpc[..m].iter().copied());
    let reference = ReferenceFile::builtin().reference("b", 0.5).unwrap();
    let ocp = Ocp::new(
        veh.chassis,
        veh.limits,
        thetas.clone(),
        settings.ocp(),
        Scaling::default(),
    )
    .unwrap();
    let rti: Rti<ClarabelBackend> = Rti::new(
        ocp,
        reference.clone(),
        &ClarabelSettings::default(),
        SqpSettings::default(),
    )
    .unwrap();
    let mut sch = lqr::gain_schedules(
        &veh.chassis,
        &reference,
        &thetas[1..],
        &LqrSettings::default(),
    )
    .unwrap();
    if zero_gain {
        sch = lqr::gain_schedules(
            &veh.chassis,
            &reference,
            &thetas[1..],
            &LqrSettings {
                ..LqrSettings::default()
            },
        )
        .unwrap();
    }
    let mut p = RiskAverse::new(rti, sch).unwrap();
    let mut x = reference.at(s0).x;
    x[ix::T] = s0;
    for i in 0..40 {
        let pl = p.tick(&x);
        if i % 5 == 0 {
            println!(
                "{i}: a={:.3} step={:.2e} defect={:.2e}",
                pl.alpha, pl.step, pl.max_defect
            );
        }
    }
    let it = p.rti().iterate().clone();
    let ocp = p.rti().ocp();
    let dims = *ocp.dims();
    let mut f = vec![VecX::zeros(); dims.chains() * dims.horizon];
    ocp.residuals(&it, &reference, &mut f);
    for i in 0..dims.chains() {
        let mut worst = (0.0, 0, 0);
        for k in 0..dims.horizon {
            for r in 0..8 {
                let v = f[dims.interval(i, k)][r].abs();
                if v > worst.0 {
                    worst = (v, k, r);
                }
            }
        }
        let xs: Vec<String> = (0..=dims.horizon)
            .step_by(4)
            .map(|k| {
                let x = it.x[dims.node(i, k)];
                format!(
                    "[v{:.1} b{:.3} w{:.0} e{:.2} f{:.0}]",
                    x[1], x[2], x[3], x[5], x[4]
                )
            })
            .collect();
        let wk: Vec<String> = (0..=dims.horizon)
            .map(|k| format!("{:.0}", it.x[dims.node(i, k)][3]))
            .collect();
        println!("  omega_r: {}", wk.join(" "));
        let dk: Vec<String> = (0..dims.horizon)
            .map(|k| format!("{:.2}", f[dims.interval(i, k)].amax()))
            .collect();
        println!("  defect: {}", dk.join(" "));
        println!(
            "chain {i} theta {:?}: worst defect {:.3} at k={} state {} | {}",
            ocp.theta(i).to_array(),
            worst.0,
            worst.1,
            worst.2,
            xs.join(" ")
        );
    }
    println!("xi {:.3} y {:?}", it.xi, it.y);
    println!("gain particle1 k0: {:?}", ocp.gain(1, 0));
}
