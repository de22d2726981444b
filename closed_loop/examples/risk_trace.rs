//! The risk-averse MPC in the lock-step loop with one line per tick of what is inside its
//! plan: the line search's step, the particles lost in simulation, the risk variables, the
//! worst particle's bound excess and sideslip, and the plan's speed against the reference.
//! It is how the findings in docs/mpc.md were traced.
//!
//! `cargo run --release -p closed_loop --example risk_trace -- [SCENARIO] [RATE_HZ] [N] [ITERS] [ALPHA] [SAMPLES] [BACKEND]`
//! (defaults: wet, 20 Hz, N = 32, one SQP iteration per tick, α = 0.1, all ten MPC samples;
//! `SAMPLES` picks some of Table I's θ^1…θ^10 by index, e.g. `4,5,6,7,8,9,10`; `BACKEND`
//! `clarabel` solves the QPs with the reference backend instead of the condensed IPM).

use closed_loop::{ControllerKind, ControllerSpec, RunSpec, World, run};
use controller::lqr;
use controller::ocp::{Ocp, Scaling};
use controller::planner::Planner;
use controller::qp::QpBackend;
use controller::qp::clarabel::ClarabelBackend;
use controller::qp::condensed_ipm::CondensedIpm;
use controller::reference::{Reference, ReferenceFile};
use controller::risk::RiskAverse;
use controller::rti::{Plan, Rti};
use model::vehicle::ix;
use model::{NX, Scenario, TireSets, VehicleConfig};

/// The risk-averse planner, printing each tick.
struct Traced<B: QpBackend> {
    inner: RiskAverse<B>,
    reference: Reference,
}

impl<B: QpBackend> Traced<B> {
    fn print(&self, state: &[f64; NX]) {
        let rti = self.inner.rti();
        let (it, plan, dims) = (rti.iterate(), rti.plan(), *rti.ocp().dims());
        let (n, ds) = (dims.horizon, rti.ocp().settings().ds_m);
        let (mut worst, mut who, mut beta) = (f64::NEG_INFINITY, 0, 0.0_f64);
        let (mut bwho, mut bk, mut bw) = (0, 0, 0.0);
        for i in 1..=dims.particles {
            for k in 1..=n {
                let rf = self.reference.at(it.s0 + k as f64 * ds);
                let x = &it.x[dims.node(i, k)];
                let g =
                    (x[ix::E] - 0.5 * (rf.e_max + rf.e_min)).abs() - 0.5 * (rf.e_max - rf.e_min);
                if g > worst {
                    (worst, who) = (g, i);
                }
                if x[ix::BETA].abs() > beta {
                    (beta, bwho, bk, bw) = (x[ix::BETA].abs(), i, k, x[ix::OMEGA_R]);
                }
            }
        }
        let v = |k: usize| it.x[dims.node(0, k)][ix::V];
        let nb = (1..=n)
            .map(|k| it.x[dims.node(0, k)][ix::BETA])
            .fold(0.0_f64, |a, b| if b.abs() > a.abs() { b } else { a });
        let v_ref = |k: usize| self.reference.at(it.s0 + k as f64 * ds).x[ix::V];
        println!(
            "s {:7.1} v {:5.2} β {:+.3} e {:+.2} | {:?} {:?} α {:.3} def {:.2e} lost {} ξ {:+.2} σ {:.2} \
             worst {:+.2} (particle {who}) |β| {:.2} (p{bwho} k{bk} ω {bw:.0}) | β̄max {nb:+.3} β̄1 {:+.3} | v_N {:.1} (ref {:.1}) u_0 ({:.3}, {:.0}, {:.0})",
            state[ix::T],
            state[ix::V],
            state[ix::BETA],
            state[ix::E],
            plan.status,
            plan.qp_status,
            plan.alpha,
            plan.max_defect,
            plan.particles_lost,
            it.xi,
            it.sigma,
            worst,
            beta,
            it.x[dims.node(0, 1)][ix::BETA],
            v(n),
            v_ref(n),
            plan.u[0][0],
            plan.u[0][1],
            plan.u[0][2],
        );
    }
}

impl<B: QpBackend> Planner for Traced<B> {
    fn tick(&mut self, state: &[f64; NX]) -> &Plan {
        self.inner.tick(state);
        self.print(state);
        self.inner.plan()
    }
    fn prepare(&mut self, dt: std::time::Duration) -> controller::rti::Preparation {
        self.inner.prepare(dt)
    }
    fn plan(&self) -> &Plan {
        self.inner.plan()
    }
    fn prime(&mut self, state: &[f64; NX], iterations: usize) -> &Plan {
        self.inner.prime(state, iterations)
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

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let arg = |i: usize, default: &str| args.get(i).cloned().unwrap_or_else(|| default.into());
    let scenario = arg(0, "wet");
    let rate: f64 = arg(1, "20").parse()?;
    let mut spec = ControllerSpec::new(ControllerKind::RiskAverse);
    spec.mpc.horizon = arg(2, "32").parse()?;
    let iterations: usize = arg(3, "1").parse()?;
    spec.mpc.alpha = arg(4, "0.1").parse()?;
    if let Ok(v) = std::env::var("RAMP_QBETA") {
        spec.mpc.weights.q[ix::BETA] = v.parse()?;
    }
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
    let scenario = Scenario::resolve(&scenario, world.track.lap_length())?;
    let mut thetas = spec.thetas(&tires)?;
    if let Some(pick) = args.get(5) {
        // A subset of Table I's MPC samples, by index θ^1…θ^10.
        let mut subset = vec![thetas[0]];
        for v in pick.split(',') {
            let i: usize = v.parse()?;
            subset.push(
                *thetas
                    .get(i)
                    .filter(|_| i > 0)
                    .ok_or("sample index out of range")?,
            );
        }
        thetas = subset;
    }
    let ocp = Ocp::new(
        vehicle.chassis,
        vehicle.limits,
        thetas.clone(),
        spec.mpc.ocp(),
        Scaling::default(),
    )?;
    let schedules = lqr::gain_schedules(&vehicle.chassis, &reference, &thetas[1..], &spec.lqr)?;
    if args.get(6).map(String::as_str) == Some("clarabel") {
        drive::<ClarabelBackend>(
            ocp, reference, &world, scenario, rate, iterations, spec, schedules,
        )
    } else {
        drive::<CondensedIpm>(
            ocp, reference, &world, scenario, rate, iterations, spec, schedules,
        )
    }
}

#[allow(clippy::too_many_arguments)]
fn drive<B: QpBackend>(
    ocp: Ocp,
    reference: Reference,
    world: &World,
    scenario: Scenario,
    rate: f64,
    iterations: usize,
    spec: ControllerSpec,
    schedules: Vec<lqr::GainSchedule>,
) -> Result<(), Box<dyn std::error::Error>> {
    let mut rti: Rti<B> = Rti::new(ocp, reference.clone(), &B::Settings::default(), spec.sqp)?;
    rti.set_iterations_per_tick(iterations);
    let mut planner = Traced {
        inner: RiskAverse::new(rti, schedules)?,
        reference,
    };
    let mut run_spec = RunSpec::new(scenario, 1, rate);
    run_spec.trace_every_ms = 0;
    let result = run(world, &run_spec, &mut planner)?;
    eprintln!(
        "outcome {:?}, laps {:?}",
        result.outcome, result.lap_times_s
    );
    Ok(())
}
