//! The simulated car: the time-domain single-track model of `model::vehicle` (paper eq. 1)
//! integrated in global coordinates by classic RK4 on a [`model::Track`], with the tire
//! parameters θ of a [`model::Scenario`] friction map (DESIGN.md §2, §5).
//!
//! The plant stands where the car and its INS stand: it knows nothing of the reference path,
//! only of the track's centerline (for the friction map and the off-track test). Converting
//! its global state to the path state of the controller is [`CarState::to_path_state`].
//!
//! [`process`] holds the real-time loop of the plant simulator process over iceoryx2
//! (`src/bin/plant_sim.rs` is its binary).

pub mod dynamics;
pub mod ins;
pub mod plant;
pub mod process;
pub mod settings;
pub mod state;

pub use ins::{Ins, InsNoise};
pub use plant::{Command, Frenet, Plant, Status};
pub use settings::{PlantError, PlantSettings};
pub use state::CarState;
