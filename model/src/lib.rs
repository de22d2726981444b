//! The physics of ramp: parameters and their configuration files, the Fiala tire, the
//! single-track vehicle model in time and in path progress, and its trapezoidal
//! discretization (paper §II–III, DESIGN.md §1).

pub mod config;
pub mod params;
pub mod scalar;
pub mod scenario;
pub mod tire;
pub mod track;
pub mod trapezoid;
pub mod vehicle;

pub use config::{ConfigError, VehicleConfig};
pub use params::{ActuatorLimits, MAX_MPC_SAMPLES, Range, TireParams, TireSets, Vehicle};
pub use scenario::{Patch, Scenario};
pub use track::{Path, Pose, Projection, Segment, Track};
pub use vehicle::{NU, NX};
