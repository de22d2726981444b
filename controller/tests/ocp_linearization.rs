//! The QP the assembler builds is the linearization of the nonlinear problem: for a small
//! step `εd` in every variable (nominal, particles, controls), the dynamics residuals change
//! by `ε · rows · d`, with the particles' feedback folded in.

use controller::lqr::{self, LqrSettings};
use controller::ocp::{Iterate, Ocp, Scaling};
use controller::qp::{MpcQp, VecX};
use controller::reference::ReferenceFile;
use controller::settings::MpcSettings;
use model::vehicle::ix;
use model::{TireSets, VehicleConfig};
use rand::rngs::StdRng;
use rand::{RngExt, SeedableRng};

#[test]
fn dynamics_rows_are_the_derivative_of_the_residuals() {
    let veh = VehicleConfig::builtin();
    let tires = TireSets::builtin();
    let settings = MpcSettings {
        horizon: 8,
        ..MpcSettings::default()
    };
    let thetas = vec![tires.nominal, tires.mpc[0], tires.mpc[1]];
    let mut ocp = Ocp::new(
        veh.chassis,
        veh.limits,
        thetas.clone(),
        settings.ocp(),
        Scaling::default(),
    )
    .unwrap();
    let reference = ReferenceFile::builtin().reference("b", 1.0).unwrap();
    let schedules = lqr::gain_schedules(
        &veh.chassis,
        &reference,
        &thetas[1..],
        &LqrSettings::default(),
    )
    .unwrap();
    let s0 = 150.0;
    lqr::install(&mut ocp, &schedules, s0).unwrap();
    let dims = *ocp.dims();

    // An iterate near the reference, every chain perturbed differently.
    let mut rng = StdRng::seed_from_u64(3);
    let mut it = Iterate::new(&dims);
    it.s0 = s0;
    for i in 0..dims.chains() {
        let mut t = 0.0;
        for k in 0..=dims.horizon {
            let mut x = reference.at(s0 + 3.0 * k as f64).x;
            if k > 0 {
                x[ix::E] += rng.random_range(-0.5..0.5);
                x[ix::V] += rng.random_range(-1.0..1.0);
                x[ix::BETA] += rng.random_range(-0.02..0.02);
                t += 3.0 / x[ix::V];
            }
            x[ix::T] = t;
            it.x[dims.node(i, k)] = x;
        }
    }
    for k in 0..=dims.horizon {
        it.u[k] = reference.at(s0 + 3.0 * k as f64).u;
        it.u[k][0] += rng.random_range(-0.02..0.02);
    }
    let mut qp = MpcQp::new(dims).unwrap();
    ocp.linearize(&it, &reference, &mut qp);

    // A random scaled direction on every free variable (node 0 is fixed).
    let mut dx = vec![VecX::zeros(); dims.chains() * (dims.horizon + 1)];
    let mut du = vec![nalgebra::Vector3::zeros(); dims.horizon + 1];
    for i in 0..dims.chains() {
        for k in 1..=dims.horizon {
            dx[dims.node(i, k)] = VecX::from_fn(|_, _| rng.random_range(-1.0..1.0));
        }
    }
    for k in 1..=dims.horizon {
        du[k] = nalgebra::Vector3::from_fn(|_, _| rng.random_range(-1.0..1.0));
    }
    let eps = 1e-6;
    let step = |sign: f64| {
        let mut p = it.clone();
        for (j, x) in p.x.iter_mut().enumerate() {
            for r in 0..8 {
                x[r] += sign * eps * ocp.scale().x[r] * dx[j][r];
            }
        }
        for (k, u) in p.u.iter_mut().enumerate() {
            for r in 0..3 {
                u[r] += sign * eps * ocp.scale().u[r] * du[k][r];
            }
        }
        let mut f = vec![VecX::zeros(); dims.chains() * dims.horizon];
        ocp.residuals(&p, &reference, &mut f);
        f
    };
    let (fp, fm) = (step(1.0), step(-1.0));
    let mut f0 = vec![VecX::zeros(); dims.chains() * dims.horizon];
    ocp.residuals(&it, &reference, &mut f0);
    for i in 0..dims.chains() {
        for k in 0..dims.horizon {
            let j = dims.interval(i, k);
            let b = &qp.dynamics[j];
            assert!((b.rhs + f0[j]).amax() < 1e-12, "rhs is minus the residual");
            let (n0, n1) = (dims.node(0, k), dims.node(0, k + 1));
            let (x0, x1) = (dims.node(i, k), dims.node(i, k + 1));
            let mut pred = b.a * dx[x0] + b.c * dx[x1] + b.b * du[k] + b.d * du[k + 1];
            if i > 0 {
                pred += b.bn * dx[n0] + b.dn * dx[n1];
            }
            let fd = (fp[j] - fm[j]) / (2.0 * eps);
            let err = (pred - fd).amax();
            assert!(
                err < 1e-5 * (1.0 + fd.amax()),
                "chain {i} interval {k}: rows·d {pred:?} vs FD {fd:?}"
            );
        }
    }
}
