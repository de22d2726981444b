//! Fixtures shared by the plant's integration tests.
#![allow(dead_code)]

use model::track::{Path, Pose, Segment, Track};
use model::{Scenario, TireParams, TireSets, VehicleConfig};
use plant::{CarState, Plant, PlantSettings};

pub fn vehicle() -> VehicleConfig {
    VehicleConfig::builtin()
}

pub fn nominal() -> TireParams {
    TireSets::builtin().nominal
}

pub fn scenario(name: &str, track: &Track) -> Scenario {
    Scenario::resolve(name, track.lap_length()).unwrap()
}

/// A circular "track" of radius `radius` [m] through (0, 0) heading east, centre (0, radius),
/// wide enough that the off-track test never fires in the open-loop experiments.
pub fn skid_pad(radius: f64, half_width: f64) -> Track {
    let seg = [Segment::Arc {
        length: std::f64::consts::TAU * radius,
        kappa: 1.0 / radius,
    }];
    Track {
        centerline: Path::from_segments(Pose::default(), &seg, 0.5).unwrap(),
        half_width_m: half_width,
    }
}

/// A plant on `track` with the dry scenario, starting at `state`.
pub fn plant_on(track: Track, state: CarState, dt_s: f64) -> Plant {
    let sc = scenario("dry", &track);
    let settings = PlantSettings {
        dt_s,
        ..PlantSettings::default()
    };
    Plant::new(&vehicle(), nominal(), track, sc, settings, state).unwrap()
}

/// Free rolling at `v` [m/s] on the oval's centerline at `s` [m].
pub fn on_oval(track: &Track, s: f64, v: f64) -> CarState {
    CarState::free_rolling(track.centerline.pose(s, 0.0), v, vehicle().chassis.r_w)
}
