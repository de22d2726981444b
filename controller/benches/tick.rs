//! One real-time tick of the nominal MPC (clarabel backend), from a state advancing along the
//! shipped racing line at 100 Hz, so every tick shifts its warm start.
//!
//! `cargo bench -p controller --bench tick`

use std::hint::black_box;

use controller::ocp::{Ocp, Scaling};
use controller::qp::clarabel::{ClarabelBackend, ClarabelSettings};
use controller::reference::ReferenceFile;
use controller::rti::Rti;
use controller::settings::MpcSettings;
use controller::sqp::SqpSettings;
use criterion::{Criterion, criterion_group, criterion_main};
use model::vehicle::ix;
use model::{TireSets, VehicleConfig};

fn nominal_tick(c: &mut Criterion) {
    let veh = VehicleConfig::builtin();
    let settings = MpcSettings::default();
    let reference = ReferenceFile::builtin()
        .reference("builtin", settings.planning_margin_m)
        .unwrap();
    let ocp = Ocp::new(
        veh.chassis,
        veh.limits,
        vec![TireSets::builtin().nominal],
        settings.ocp(),
        Scaling::default(),
    )
    .unwrap();
    let mut rti: Rti<ClarabelBackend> = Rti::new(
        ocp,
        reference.clone(),
        &ClarabelSettings::default(),
        SqpSettings::default(),
    )
    .unwrap();
    let lap = reference.lap_m();
    let mut s = 0.0;
    let state = |s: f64| {
        let mut x = reference.at(s).x;
        x[ix::T] = s;
        x
    };
    for _ in 0..50 {
        rti.tick(&state(s));
        s += 0.25;
    }
    c.bench_function("nominal tick (clarabel, N = 32)", |b| {
        b.iter(|| {
            s += 0.25;
            if s > 40.0 * lap {
                s = 0.0;
            }
            black_box(rti.tick(&state(s)).status)
        })
    });
}

criterion_group!(benches, nominal_tick);
criterion_main!(benches);
