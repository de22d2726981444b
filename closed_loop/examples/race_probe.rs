use closed_loop::{ControllerKind, ControllerSpec, RunSpec, World, controllers, run};
use controller::reference::ReferenceFile;
use model::scenario::Scenario;
use model::{TireSets, VehicleConfig};

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let scen = args.get(1).cloned().unwrap_or("dry".into());
    let kind: ControllerKind = args
        .get(2)
        .map(|s| s.parse().unwrap())
        .unwrap_or(ControllerKind::Nominal);
    let laps: u32 = args.get(3).and_then(|a| a.parse().ok()).unwrap_or(2);
    let rate: f64 = args
        .get(4)
        .and_then(|a| a.parse().ok())
        .unwrap_or(kind.default_rate_hz());
    let vehicle = VehicleConfig::builtin();
    let tires = TireSets::builtin();
    let file = ReferenceFile::builtin();
    let mut spec_c = ControllerSpec::new(kind);
    if let Ok(b) = std::env::var("BT") {
        spec_c.sqp.max_backtracks = b.parse().unwrap();
    }
    if let Ok(b) = std::env::var("M") {
        spec_c.samples = Some(b.parse().unwrap());
    }
    let reference = file.reference("b", spec_c.mpc.planning_margin_m).unwrap();
    let world = World::new(
        vehicle,
        tires.nominal,
        reference.clone(),
        file.path("b").unwrap(),
    );
    let mut planner = controllers::build(&spec_c, &vehicle, &tires, &reference).unwrap();
    let scenario = Scenario::resolve(&scen, world.track.lap_length()).unwrap();
    let spec = RunSpec::new(scenario, laps, rate);
    let t = std::time::Instant::now();
    let r = run(&world, &spec, planner.as_mut()).unwrap();
    println!(
        "{scen} {kind} @ {rate} Hz: {:?} laps {:?} top {:.2} margin {:.2} beta {:.3} ticks {:?} stale {:.2} fb {:.2} ({:?})",
        r.outcome,
        r.lap_times_s,
        r.top_speed_mps,
        r.min_margin_m,
        r.max_abs_beta_rad,
        r.ticks,
        r.stale_s,
        r.fallback_s,
        t.elapsed()
    );
}
