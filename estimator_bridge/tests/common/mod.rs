//! Fixtures shared by the estimator's integration tests.
#![allow(dead_code)]

use model::track::{Path, Track};
use model::vehicle::{NX, ix};
use model::{TireSets, VehicleConfig};
use plant::{CarState, Command, Plant, PlantSettings};
use shared_types::{Header, InsSample, InsValid, Source, StateValidity, VehicleState};

/// INS period of the tests: 250 Hz.
pub const DT_NS: u64 = 4_000_000;

/// What an ideal INS reports for `car`, with sequence number `seq` and stamp `stamp_ns`.
pub fn ins_from_car(car: &CarState, seq: u64, stamp_ns: u64, valid: InsValid) -> InsSample {
    let (sb, cb) = car.beta.sin_cos();
    InsSample {
        header: Header::new(Source::Plant, seq, stamp_ns),
        x_m: car.x,
        y_m: car.y,
        heading_rad: car.psi,
        vx_mps: car.v * cb,
        vy_mps: car.v * sb,
        yaw_rate_radps: car.r,
        omega_r_radps: car.omega_r,
        d_fz_n: if valid.contains(InsValid::LOAD_TRANSFER) {
            car.d_fz
        } else {
            0.0
        },
        valid,
        reserved: [0; 4],
    }
}

/// The oval's centerline.
pub fn oval() -> Path {
    Track::oval().centerline
}

/// A path state `(r, v, β, ω_r, ΔF_z, e, Δφ, s)` at `s` on a gentle weave around the path at
/// constant speed `v`.
pub fn weave(s: f64, v: f64) -> [f64; NX] {
    let mut x = [0.0; NX];
    x[ix::R] = 0.1 * (s / 30.0).sin();
    x[ix::V] = v;
    x[ix::BETA] = 0.02 * (s / 20.0).cos();
    x[ix::OMEGA_R] = v / 0.36;
    x[ix::D_FZ] = 300.0 * (s / 40.0).sin();
    x[ix::E] = 2.0 * (s / 50.0).sin();
    x[ix::D_PHI] = 0.04 * (s / 50.0).cos();
    x[ix::S] = s;
    x
}

/// Sample `k` of a synthetic run along `path` at constant speed `v`: stamps `k DT_NS` from
/// `t0_ns`, seq `k + 1`, the weave at `s = s0 + v k dt`. Returns the sample and the true
/// unwrapped `s`.
pub fn synthetic(path: &Path, k: u64, v: f64, s0: f64, t0_ns: u64) -> (InsSample, f64) {
    let s = s0 + v * (k * DT_NS) as f64 * 1e-9;
    let car = CarState::from_path_state(path, &weave(s, v));
    let valid = InsValid::POSE | InsValid::VELOCITY | InsValid::YAW_RATE | InsValid::WHEEL_SPEED;
    (ins_from_car(&car, k + 1, t0_ns + k * DT_NS, valid), s)
}

/// A plant at speed `v` [m/s] on the oval's centerline at `s` [m], stepping at 1 kHz.
pub fn plant_at(s: f64, v: f64) -> Plant {
    let track = Track::oval();
    let cfg = VehicleConfig::builtin();
    let start = CarState::free_rolling(track.centerline.pose(s, 0.0), v, cfg.chassis.r_w);
    let sc = model::Scenario::resolve("dry", track.lap_length()).unwrap();
    Plant::new(
        &cfg,
        TireSets::builtin().nominal,
        track,
        sc,
        PlantSettings::default(),
        start,
    )
    .unwrap()
}

/// A crude lane keeper on the plant's centerline with a feed-forward steer and torques.
pub fn lane_keeper(p: &Plant, steer_ff: f64, tau_r: f64, tau_f: f64) -> Command {
    let f = p.frenet();
    Command {
        delta_rad: steer_ff - 0.05 * f.n - 0.5 * f.dphi,
        tau_comb_r_nm: tau_r,
        tau_brake_f_nm: tau_f,
    }
}

/// The validity of a published state.
pub fn validity(out: &VehicleState) -> StateValidity {
    out.validity().unwrap()
}
