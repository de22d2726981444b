//! The plant's integrator converges at fourth order.

mod common;

use plant::{CarState, Command};

/// Length of the run [s].
const T_S: f64 = 2.0;

/// State after a turn-in transient of `T_S` (steer and throttle from straight driving).
fn run(dt: f64) -> CarState {
    let track = common::skid_pad(300.0, 250.0);
    let r_w = common::vehicle().chassis.r_w;
    let cmd = Command {
        delta_rad: 0.04,
        tau_comb_r_nm: 800.0,
        tau_brake_f_nm: -200.0,
    };
    // Start the rear wheel at the slip that carries the torque (`F_xr ≈ C_r κ`), so that the
    // stiff wheel mode (≈ −450 1/s) is hardly excited: its error is local (∝ dt⁵) and would
    // blur the accumulated fourth-order error of the motion.
    let v = 20.0;
    let kappa = cmd.tau_comb_r_nm / r_w / common::nominal().c_r;
    let start = CarState {
        omega_r: v * (1.0 + kappa) / r_w,
        ..CarState::free_rolling(track.centerline.pose(0.0, 0.0), v, r_w)
    };
    let mut plant = common::plant_on(track, start, dt);
    let steps = (T_S / dt).round() as usize;
    for _ in 0..steps {
        plant.step(&cmd);
    }
    assert!(plant.status().is_running());
    *plant.state()
}

/// Scaled distance between two states: positions in m, angles in rad, speeds in m/s, wheelspeed
/// in rad/s over 10, load transfer in N over 1000.
fn dist(a: &CarState, b: &CarState) -> f64 {
    let scale = [1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 0.1, 1e-3];
    let (a, b) = (a.to_array(), b.to_array());
    (0..8)
        .map(|i| ((a[i] - b[i]) * scale[i]).powi(2))
        .sum::<f64>()
        .sqrt()
}

#[test]
fn halving_dt_cuts_the_error_sixteenfold() {
    let reference = run(1.25e-4 / 2.0);
    let errs: Vec<f64> = [2e-3, 1e-3, 5e-4]
        .iter()
        .map(|&dt| dist(&run(dt), &reference))
        .collect();
    println!("errors {errs:?}");
    for w in errs.windows(2) {
        let ratio = w[0] / w[1];
        assert!(
            (13.0..20.0).contains(&ratio),
            "error ratio {ratio} for errors {errs:?}"
        );
    }
}
