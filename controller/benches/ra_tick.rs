//! The risk-averse tick replayed offline on recorded states, with its stage times and its
//! plans (to check that a faster tick computes the same plans).
//!
//! `ramp bench --controller risk-averse --shadow --dump-states FILE` records the states the
//! shadow planner ticks on over a lap; this bench builds the same planner
//! (`controller::spec::build`, M samples) and replays them:
//!
//! `RA_STATES=FILE RA_M=10,100 [RA_THREADS=1] [RA_TICKS=n] [RA_DUMP=PREFIX] cargo bench -p controller --bench ra_tick`
//!
//! Each tick is followed by the controller's preparation phase for the next state, as in the
//! loops. Without `RA_STATES` the states run along the shipped racing line at 20 Hz. With `RA_DUMP`
//! every tick's plan (`u`, `x`, status) is written to `PREFIX-M.txt`; `RA_COMPARE=PREFIX`
//! compares against such a dump and prints the largest differences.

use controller::reference::ReferenceFile;
use controller::settings::MpcSettings;
use controller::spec::{self, ControllerKind, ControllerSpec};
use model::vehicle::ix;
use model::{NX, TireSets, VehicleConfig};

fn states() -> Vec<[f64; NX]> {
    if let Ok(path) = std::env::var("RA_STATES") {
        let text = std::fs::read_to_string(&path).expect("reading RA_STATES");
        return text
            .lines()
            .filter(|l| !l.trim().is_empty())
            .map(|l| {
                let v: Vec<f64> = l.split_whitespace().map(|t| t.parse().unwrap()).collect();
                std::array::from_fn(|r| v[r])
            })
            .collect();
    }
    let reference = ReferenceFile::builtin()
        .reference("builtin", MpcSettings::default().planning_margin_m)
        .unwrap();
    (0..600)
        .map(|j| {
            let s = 10.0 + 1.5 * j as f64;
            let mut x = reference.at(s).x;
            x[ix::T] = s;
            x
        })
        .collect()
}

fn pct(v: &mut [u64], q: f64) -> f64 {
    v.sort_unstable();
    let i = ((v.len() as f64 - 1.0) * q).round() as usize;
    v[i] as f64 * 1e-6
}

fn main() {
    // `cargo bench` passes `--bench`; nothing else is parsed.
    let ms: Vec<usize> = std::env::var("RA_M")
        .unwrap_or_else(|_| "10".into())
        .split(',')
        .map(|t| t.parse().unwrap())
        .collect();
    let threads: usize = std::env::var("RA_THREADS")
        .ok()
        .map_or(1, |t| t.parse().unwrap());
    let states = states();
    let ticks = std::env::var("RA_TICKS")
        .ok()
        .map_or(states.len(), |t| t.parse::<usize>().unwrap())
        .min(states.len());
    let vehicle = VehicleConfig::builtin();
    let tires = TireSets::builtin();
    let mpc = MpcSettings::default();
    let reference = ReferenceFile::builtin()
        .reference("builtin", mpc.planning_margin_m)
        .unwrap();
    for &m in &ms {
        let mut spec = ControllerSpec::new(ControllerKind::RiskAverse);
        spec.samples = Some(m);
        spec.sqp.threads = threads;
        let mut planner = spec::build(&spec, &vehicle, &tires, &reference).unwrap();
        planner.prime(&states[0], 100);
        let mut tick = Vec::with_capacity(ticks);
        let mut lin = Vec::with_capacity(ticks);
        let mut qp = Vec::with_capacity(ticks);
        let mut ls = Vec::with_capacity(ticks);
        let mut prep = Vec::with_capacity(ticks);
        let mut its = 0u64;
        let mut fresh = 0;
        let mut dump = String::new();
        for x in &states[..ticks] {
            let p = planner.tick(x);
            tick.push(p.tick_ns);
            lin.push(p.times.linearize_ns);
            qp.push(p.times.solve_ns);
            ls.push(p.times.line_search_ns);
            its += u64::from(p.qp_iterations);
            fresh += usize::from(p.status.is_fresh());
            let nums =
                p.u.iter()
                    .flatten()
                    .chain(p.x.iter().flatten())
                    .map(|v| format!("{v:e}"))
                    .collect::<Vec<_>>()
                    .join(" ");
            dump += &format!("{} {} {}\n", p.status as u8, p.alpha, nums);
            // the preparation phase for the next recorded state, 50 ms on
            prep.push(planner.prepare(std::time::Duration::from_millis(50)).ns);
        }
        let total: u64 = tick.iter().sum();
        println!(
            "M = {m:3} threads {threads}: {ticks} ticks, {fresh} fresh, QP its {:.2}, total {:.1} ms",
            its as f64 / ticks as f64,
            total as f64 * 1e-6
        );
        for (name, v) in [
            ("tick", &mut tick),
            ("linearize", &mut lin),
            ("QP solve", &mut qp),
            ("line search", &mut ls),
            ("prepare", &mut prep),
        ] {
            let mean = v.iter().sum::<u64>() as f64 / v.len() as f64 * 1e-6;
            println!(
                "  {name:<12} mean {mean:8.3}  p50 {:8.3}  p99 {:8.3}  max {:8.3} ms",
                pct(v, 0.5),
                pct(v, 0.99),
                pct(v, 1.0)
            );
        }
        if let Ok(prefix) = std::env::var("RA_DUMP") {
            std::fs::write(format!("{prefix}-{m}.txt"), &dump).unwrap();
        }
        if let Ok(prefix) = std::env::var("RA_COMPARE") {
            compare(
                &std::fs::read_to_string(format!("{prefix}-{m}.txt")).unwrap(),
                &dump,
            );
        }
    }
}

/// Largest differences between two plan dumps: status mismatches, and per tick the largest
/// absolute difference of the plans' numbers.
fn compare(a: &str, b: &str) {
    let (mut status, mut worst, mut worst_tick, mut over) = (0, 0.0_f64, 0, 0);
    for (t, (la, lb)) in a.lines().zip(b.lines()).enumerate() {
        let pa: Vec<f64> = la.split_whitespace().map(|v| v.parse().unwrap()).collect();
        let pb: Vec<f64> = lb.split_whitespace().map(|v| v.parse().unwrap()).collect();
        if pa[0] != pb[0] {
            status += 1;
        }
        let d = pa[2..]
            .iter()
            .zip(&pb[2..])
            .map(|(x, y)| (x - y).abs() / (1.0 + x.abs()))
            .fold(0.0, f64::max);
        if d > 1e-6 {
            over += 1;
        }
        if d > worst {
            (worst, worst_tick) = (d, t);
        }
    }
    println!(
        "  compare: {status} status mismatches, {over} ticks differ by > 1e-6 (relative), worst {worst:.3e} at tick {worst_tick}"
    );
}
