//! The simulated car: one [`Plant::step`] per command period.
//!
//! Each step
//! 1. reads θ from the scenario at the car's centerline `s` at the start of the step,
//! 2. holds the (clamped) command constant and integrates by classic RK4 — in substeps when
//!    the rear wheel mode is too stiff for one step (below ≈ 4.5 m/s at 1 ms; see
//!    [`crate::dynamics::substeps`]),
//! 3. projects the new position on the centerline, hinted by the previous `s`,
//! 4. checks for the end of the run, in this order: stall (`v` below the stall speed), spin-out
//!    (`|β|` above the threshold), off track (`|n|` beyond the half-width).
//!
//! Once the run has ended, `step` does nothing. Nothing in `step` allocates.

use model::track::Track;
use model::vehicle::NU;
use model::{ActuatorLimits, Scenario, TireParams, Vehicle, VehicleConfig};

use crate::dynamics::{rk4, substeps};
use crate::settings::{PlantError, PlantSettings};
use crate::state::CarState;

/// Actuator command, held constant over one step (zero-order hold).
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct Command {
    /// Road-wheel steering angle `δ` \[rad\], positive to the left.
    pub delta_rad: f64,
    /// Combined rear torque at the wheels `τ_comb,r` [N m]: engine when positive, rear brake
    /// when negative.
    pub tau_comb_r_nm: f64,
    /// Front brake torque at the wheels `τ_brakes,f ≤ 0` [N m].
    pub tau_brake_f_nm: f64,
}

impl Command {
    /// In the model's control order `u = (δ, τ_comb,r, τ_brakes,f)`.
    pub fn to_array(&self) -> [f64; NU] {
        [self.delta_rad, self.tau_comb_r_nm, self.tau_brake_f_nm]
    }

    /// From the model's control order `u = (δ, τ_comb,r, τ_brakes,f)`.
    pub fn from_array(u: &[f64; NU]) -> Self {
        Self {
            delta_rad: u[0],
            tau_comb_r_nm: u[1],
            tau_brake_f_nm: u[2],
        }
    }
}

/// How the run stands. Every end carries the centerline `s` \[m\] and time `t` \[s\] at which it
/// was detected (the end of the step that crossed the threshold).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Status {
    /// Still driving.
    Running,
    /// `|β|` exceeded the spin-out threshold.
    SpunOut { s: f64, t: f64 },
    /// `|n|` exceeded the track's half-width.
    OffTrack { s: f64, t: f64 },
    /// The speed fell below the stall speed; the model is singular at `v = 0`.
    Stalled { s: f64, t: f64 },
}

impl Status {
    /// Whether the run goes on.
    pub fn is_running(&self) -> bool {
        matches!(self, Status::Running)
    }
}

/// The car's curvilinear coordinates relative to the track centerline.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Frenet {
    /// Centerline arc length of the foot point, in `[0, L)` \[m\].
    pub s: f64,
    /// Lateral offset from the centerline \[m\], positive to the left.
    pub n: f64,
    /// Angle of the velocity to the centerline tangent, in `[−π, π]` \[rad\].
    pub dphi: f64,
}

/// The simulated car on a track.
#[derive(Clone, Debug)]
pub struct Plant {
    vehicle: Vehicle,
    limits: ActuatorLimits,
    nominal: TireParams,
    track: Track,
    scenario: Scenario,
    settings: PlantSettings,
    state: CarState,
    frenet: Frenet,
    /// Centerline `s` counted on over laps [m].
    s_unwrapped: f64,
    /// `s_unwrapped` at the start of the run [m].
    s_start: f64,
    steps: u64,
    status: Status,
    last_command: Command,
    nonfinite_commands: u64,
}

impl Plant {
    /// A plant for the vehicle (chassis and actuator limits), the nominal θ̄ that holds off
    /// the scenario's patches, the track, the scenario, the settings and the initial state.
    pub fn new(
        vehicle: &VehicleConfig,
        nominal: TireParams,
        track: Track,
        scenario: Scenario,
        settings: PlantSettings,
        initial: CarState,
    ) -> Result<Self, PlantError> {
        settings.validate()?;
        check_nominal(&nominal)?;
        if !(track.half_width_m.is_finite() && track.half_width_m > 0.0) {
            return Err(PlantError::HalfWidth(track.half_width_m));
        }
        let mut plant = Self {
            vehicle: vehicle.chassis,
            limits: vehicle.limits,
            nominal,
            track,
            scenario,
            settings,
            state: initial,
            frenet: Frenet {
                s: 0.0,
                n: 0.0,
                dphi: 0.0,
            },
            s_unwrapped: 0.0,
            s_start: 0.0,
            steps: 0,
            status: Status::Running,
            last_command: Command::default(),
            nonfinite_commands: 0,
        };
        plant.reset(initial)?;
        Ok(plant)
    }

    /// Restart the run at time 0 from `state` (projected on the centerline without a hint).
    pub fn reset(&mut self, state: CarState) -> Result<(), PlantError> {
        check_state(&state, self.settings.stall_speed_mps)?;
        self.state = state;
        let c = &self.track.centerline;
        let (s, n, dphi) = c.frenet(state.x, state.y, state.course(), None);
        self.frenet = Frenet { s, n, dphi };
        self.s_unwrapped = s;
        self.s_start = s;
        self.steps = 0;
        self.last_command = Command::default();
        self.nonfinite_commands = 0;
        self.status = Status::Running;
        self.update_status();
        Ok(())
    }

    /// Advance one step of `dt_s` with `cmd` held constant.
    ///
    /// The command is clamped into the vehicle's actuator limits (steering, rear torque, front
    /// brake torque), as a real actuator saturates; a non-finite component is replaced by 0
    /// (straight, no torque) and counted in [`Plant::nonfinite_commands`]. Does nothing once
    /// the run has ended.
    pub fn step(&mut self, cmd: &Command) {
        if !self.status.is_running() {
            return;
        }
        let mut u = cmd.to_array();
        for c in &mut u {
            if !c.is_finite() {
                *c = 0.0;
                self.nonfinite_commands += 1;
            }
        }
        let u = self.limits.clamp(u);
        self.last_command = Command::from_array(&u);
        let theta = self.theta();
        let dt = self.settings.dt_s;
        let n_sub = substeps(&self.vehicle, &theta, self.state.v, dt);
        let h = dt / n_sub as f64;
        for _ in 0..n_sub {
            self.state = rk4(&self.vehicle, &self.state, &u, &theta, h);
        }
        self.steps += 1;
        let c = &self.track.centerline;
        let s_prev = self.frenet.s;
        let (s, n, dphi) = c.frenet(
            self.state.x,
            self.state.y,
            self.state.course(),
            Some(s_prev),
        );
        self.s_unwrapped += c.s_diff(s, s_prev);
        self.frenet = Frenet { s, n, dphi };
        self.update_status();
    }

    fn update_status(&mut self) {
        if !self.status.is_running() {
            return;
        }
        let (s, t) = (self.frenet.s, self.time_s());
        // A non-finite state (unreachable above the stall speed, but a plant must not run on
        // NaN) ends the run as a stall.
        self.status = if self.state.v < self.settings.stall_speed_mps || !self.state.is_finite() {
            Status::Stalled { s, t }
        } else if self.state.beta.abs() > self.settings.spin_beta_rad {
            Status::SpunOut { s, t }
        } else if self.track.is_off_track(self.frenet.n) {
            Status::OffTrack { s, t }
        } else {
            Status::Running
        };
    }

    /// The car's global state.
    pub fn state(&self) -> &CarState {
        &self.state
    }

    /// How the run stands.
    pub fn status(&self) -> Status {
        self.status
    }

    /// Elapsed time since the start of the run \[s\] (steps × dt, so it does not drift).
    pub fn time_s(&self) -> f64 {
        self.steps as f64 * self.settings.dt_s
    }

    /// Steps taken since the start of the run.
    pub fn steps(&self) -> u64 {
        self.steps
    }

    /// Curvilinear coordinates relative to the centerline, as of the last step.
    pub fn frenet(&self) -> Frenet {
        self.frenet
    }

    /// Centerline arc length, counted on over laps \[m\]: the initial `s ∈ [0, L)` plus the
    /// signed progress since (each step's progress is taken modulo the lap, so it must stay
    /// below half a lap, as it does by orders of magnitude).
    pub fn s_unwrapped(&self) -> f64 {
        self.s_unwrapped
    }

    /// Signed distance travelled along the centerline since the start of the run \[m\].
    pub fn distance_m(&self) -> f64 {
        self.s_unwrapped - self.s_start
    }

    /// Net forward crossings of the start/finish line `s = 0` since the start of the run.
    pub fn laps_completed(&self) -> i64 {
        (self.s_unwrapped / self.track.lap_length()).floor() as i64
    }

    /// θ at the car's current centerline `s`: the one the next step will use.
    pub fn theta(&self) -> TireParams {
        self.scenario
            .theta_at(self.frenet.s, &self.nominal, self.track.lap_length())
    }

    /// The command applied in the last step, after clamping.
    pub fn last_command(&self) -> Command {
        self.last_command
    }

    /// Components of commands that were not finite and were replaced by 0.
    pub fn nonfinite_commands(&self) -> u64 {
        self.nonfinite_commands
    }

    /// The track.
    pub fn track(&self) -> &Track {
        &self.track
    }

    /// The friction scenario.
    pub fn scenario(&self) -> &Scenario {
        &self.scenario
    }

    /// The settings.
    pub fn settings(&self) -> &PlantSettings {
        &self.settings
    }

    /// The chassis parameters.
    pub fn vehicle(&self) -> &Vehicle {
        &self.vehicle
    }
}

fn check_nominal(t: &TireParams) -> Result<(), PlantError> {
    for (key, value) in [
        ("mu_f", t.mu_f),
        ("mu_r", t.mu_r),
        ("stiffness_f_n", t.c_f),
        ("stiffness_r_n", t.c_r),
    ] {
        if !(value.is_finite() && value > 0.0) {
            return Err(PlantError::Nominal {
                key,
                value,
                expected: "finite and positive",
            });
        }
    }
    Ok(())
}

fn check_state(s: &CarState, stall_speed: f64) -> Result<(), PlantError> {
    let names = ["x", "y", "psi", "r", "v", "beta", "omega_r", "d_fz"];
    for (key, value) in names.into_iter().zip(s.to_array()) {
        if !value.is_finite() {
            return Err(PlantError::InitialState {
                key,
                value,
                expected: "finite",
            });
        }
    }
    if s.v < stall_speed {
        return Err(PlantError::InitialState {
            key: "v",
            value: s.v,
            expected: "at least the stall speed",
        });
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use model::TireSets;

    fn build(
        settings: PlantSettings,
        initial: CarState,
        half_width: f64,
    ) -> Result<Plant, PlantError> {
        let mut track = Track::oval();
        track.half_width_m = half_width;
        let scenario = Scenario::resolve("dry", track.lap_length()).unwrap();
        let vehicle = VehicleConfig::builtin();
        Plant::new(
            &vehicle,
            TireSets::builtin().nominal,
            track,
            scenario,
            settings,
            initial,
        )
    }

    fn rolling(v: f64) -> CarState {
        CarState::free_rolling(Track::oval().centerline.pose(50.0, 1.0), v, 0.36)
    }

    #[test]
    fn bad_inputs_are_refused_by_name() {
        let ok = PlantSettings::default();
        let e = build(PlantSettings { dt_s: -1e-3, ..ok }, rolling(20.0), 6.0).unwrap_err();
        assert!(matches!(e, PlantError::Setting { key: "dt_s", .. }), "{e}");
        let nan = CarState {
            beta: f64::NAN,
            ..rolling(20.0)
        };
        let e = build(ok, nan, 6.0).unwrap_err();
        assert!(
            matches!(e, PlantError::InitialState { key: "beta", .. }),
            "{e}"
        );
        let e = build(ok, rolling(0.5), 6.0).unwrap_err();
        assert!(
            matches!(e, PlantError::InitialState { key: "v", .. }),
            "{e}"
        );
        assert_eq!(
            build(ok, rolling(20.0), 0.0).unwrap_err(),
            PlantError::HalfWidth(0.0)
        );
    }

    #[test]
    fn starts_projected_and_ends_at_once_if_already_out() {
        let p = build(PlantSettings::default(), rolling(20.0), 6.0).unwrap();
        let f = p.frenet();
        assert!((f.s - 50.0).abs() < 1e-9 && (f.n - 1.0).abs() < 1e-9 && f.dphi.abs() < 1e-12);
        assert!(p.status().is_running() && p.time_s() == 0.0 && p.laps_completed() == 0);
        let out = CarState::free_rolling(Track::oval().centerline.pose(50.0, -7.0), 20.0, 0.36);
        let mut p = build(PlantSettings::default(), out, 6.0).unwrap();
        assert!(matches!(p.status(), Status::OffTrack { t: 0.0, .. }));
        p.reset(rolling(20.0)).unwrap();
        assert!(p.status().is_running());
    }
}
