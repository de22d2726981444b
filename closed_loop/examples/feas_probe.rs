//! Recursive-feasibility probe: run the risk-averse MPC in the lock-step loop (dry, 20 Hz),
//! record the measured states, then from the closed-loop states in a window of `s` solve
//! offline, to convergence: OCP(θ^i) alone (the particle's own best open-loop plan: if even it
//! leaves the bounds, no feedback law can keep θ^i inside) and the RA-OCP.
//! `feas_probe [SAMPLES] [N_OFFLINE] [S_FROM] [S_TO]`
use closed_loop::{ControllerKind, ControllerSpec, RunSpec, World, run};
use controller::analysis::Problem;
use controller::lqr;
use controller::ocp::{Ocp, Scaling};
use controller::planner::Planner;
use controller::qp::condensed_ipm::CondensedIpm;
use controller::reference::{Reference, ReferenceFile};
use controller::risk::RiskAverse;
use controller::rti::{Plan, Rti};
use model::vehicle::ix;
use model::{NX, Scenario, TireSets, VehicleConfig};

struct Rec {
    inner: RiskAverse<CondensedIpm>,
    states: Vec<[f64; NX]>,
}
impl Planner for Rec {
    fn tick(&mut self, state: &[f64; NX]) -> &Plan {
        self.states.push(*state);
        self.inner.tick(state)
    }
    fn prepare(&mut self, dt: std::time::Duration) -> controller::rti::Preparation {
        self.inner.prepare(dt)
    }
    fn plan(&self) -> &Plan {
        self.inner.plan()
    }
    fn prime(&mut self, s: &[f64; NX], n: usize) -> &Plan {
        self.inner.prime(s, n)
    }
    fn reset(&mut self) {
        self.inner.reset()
    }
    fn backend_name(&self) -> &'static str {
        self.inner.backend_name()
    }
    fn particles(&self) -> usize {
        self.inner.particles()
    }
}

fn worst(
    it: &controller::ocp::Iterate,
    chain: usize,
    n: usize,
    ds: f64,
    r: &Reference,
) -> (f64, f64) {
    let (mut w, mut b) = (f64::NEG_INFINITY, 0.0_f64);
    for k in 1..=n {
        let rf = r.at(it.s0 + k as f64 * ds);
        let x = it.x[chain * (n + 1) + k];
        w = w.max((x[ix::E] - 0.5 * (rf.e_max + rf.e_min)).abs() - 0.5 * (rf.e_max - rf.e_min));
        b = b.max(x[ix::BETA].abs());
    }
    (w, b)
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let pick = args.first().cloned().unwrap_or("1".into());
    let n_off: usize = args.get(1).map(|s| s.parse()).transpose()?.unwrap_or(32);
    let s_from: f64 = args.get(2).map(|s| s.parse()).transpose()?.unwrap_or(370.0);
    let s_to: f64 = args.get(3).map(|s| s.parse()).transpose()?.unwrap_or(405.0);
    let mut spec = ControllerSpec::new(ControllerKind::RiskAverse);
    if let Ok(v) = std::env::var("RAMP_WHEEL_GAIN") {
        spec.lqr.wheel_speed_gain_min = v.parse()?;
    }
    let (vehicle, tires) = (VehicleConfig::builtin(), TireSets::builtin());
    let file = ReferenceFile::builtin();
    let reference = file.reference("builtin", spec.mpc.planning_margin_m)?;
    let world = World::new(
        vehicle,
        tires.nominal,
        reference.clone(),
        file.path("builtin")?,
    );
    let scenario = Scenario::resolve("dry", world.track.lap_length())?;
    let all = spec.thetas(&tires)?;
    let mut thetas = vec![all[0]];
    for v in pick.split(',') {
        thetas.push(all[v.parse::<usize>()?]);
    }
    let ocp = Ocp::new(
        vehicle.chassis,
        vehicle.limits,
        thetas.clone(),
        spec.mpc.ocp(),
        Scaling::default(),
    )?;
    let schedules = lqr::gain_schedules(&vehicle.chassis, &reference, &thetas[1..], &spec.lqr)?;
    let rti: Rti<CondensedIpm> = Rti::new(ocp, reference.clone(), &Default::default(), spec.sqp)?;
    let mut rec = Rec {
        inner: RiskAverse::new(rti, schedules)?,
        states: vec![],
    };
    let mut run_spec = RunSpec::new(scenario, 1, 20.0);
    run_spec.trace_every_ms = 0;
    let result = run(&world, &run_spec, &mut rec)?;
    eprintln!("closed loop: {:?}", result.outcome);
    let mut mpc = spec.mpc;
    mpc.horizon = n_off;
    let problem = Problem {
        veh: vehicle.chassis,
        limits: vehicle.limits,
        reference: reference.clone(),
        edges: file.reference("builtin", 0.0)?,
        mpc,
        sqp: spec.sqp,
        lqr: spec.lqr,
    };
    let ds = mpc.ds_m;
    let mut last = f64::NEG_INFINITY;
    for st in rec
        .states
        .iter()
        .filter(|x| x[ix::T] >= s_from && x[ix::T] <= s_to)
    {
        if st[ix::T] - last < 4.0 {
            continue;
        }
        last = st[ix::T];
        let mut line = *st;
        let rf = reference.at(st[ix::T]);
        line[..7].copy_from_slice(&rf.x[..7]);
        print!(
            "s {:6.1} v {:5.2} (line {:5.2}) |",
            st[ix::T],
            st[ix::V],
            rf.x[ix::V]
        );
        for th in &thetas[1..] {
            let sol = problem.solve(*th, &[], st, 1000)?;
            let (w, b) = worst(&sol.iterate, 0, n_off, ds, &reference);
            print!(
                " OCP(θ μ{:.2}) {:?} it {} excess {:+.2} |β| {:.2} v_N {:.1} |",
                th.mu_f,
                sol.report.status,
                sol.report.iterations,
                w,
                b,
                sol.iterate.x[n_off][ix::V]
            );
        }
        let sol = problem.solve(thetas[0], &thetas[1..], st, 1000)?;
        let (w, b) = (1..thetas.len())
            .map(|i| worst(&sol.iterate, i, n_off, ds, &reference))
            .fold((f64::NEG_INFINITY, 0.0_f64), |a, c| {
                (a.0.max(c.0), a.1.max(c.1))
            });
        println!(
            " RA {:?} it {} σ {:.2} worst {:+.2} |β|p {:.2} v̄_N {:.1}",
            sol.report.status,
            sol.report.iterations,
            sol.report.sigma,
            w,
            b,
            sol.iterate.x[n_off][ix::V]
        );
    }
    Ok(())
}
