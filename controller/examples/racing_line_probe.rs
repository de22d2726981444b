use controller::racing_line::{RacingLineSettings, solve_with};
use model::config::VehicleConfig;
use model::params::TireSets;
use model::track::Track;

fn main() {
    let v = VehicleConfig::builtin();
    let theta = TireSets::builtin().nominal;
    let track = Track::oval();
    let t = std::time::Instant::now();
    let mut s = RacingLineSettings::default();
    s.sqp.max_iterations = std::env::args()
        .nth(1)
        .map(|a| a.parse().unwrap())
        .unwrap_or(300);
    if let Some(p) = std::env::args().nth(2) {
        s.proximal = p.parse().unwrap();
    }
    match solve_with(&v.chassis, &v.limits, &theta, &track, &s, |i, r| {
        if i % 10 == 0 || i < 20 {
            println!(
                "{i:4} a={:.4} |d|={:.2e} cost={:.4} viol={:.2e} defect={:.2e} qp={:?} it={} nu={:.1}",
                r.alpha,
                r.step_norm,
                r.eval.cost,
                r.eval.violation,
                r.eval.max_defect,
                r.qp_status,
                r.qp_iterations,
                r.penalty
            )
        }
    }) {
        Ok(rl) => {
            println!(
                "lap time {:.3} s, {} iterations, {:?} in {:?}",
                rl.lap_time_s,
                rl.iterations,
                rl.report,
                t.elapsed()
            );
            let vmax = rl.x.iter().map(|x| x[1]).fold(0.0, f64::max);
            let vmin = rl.x.iter().map(|x| x[1]).fold(1e9, f64::min);
            let bmax = rl.x.iter().map(|x| x[2].abs()).fold(0.0, f64::max);
            println!("v in [{vmin:.2}, {vmax:.2}], max |beta| {bmax:.3}");
        }
        Err(e) => println!("error: {e} after {:?}", t.elapsed()),
    }
}
