//! Settings of the [`Actuator`](crate::Actuator): plan-age thresholds, dead reckoning, the
//! fallback's braking and lateral hold, and the vehicle it commands.

use model::{ActuatorLimits, TireParams, TireSets, Vehicle, VehicleConfig};

use crate::safe_stop::SafeStopSettings;
pub use shared_types::setting::SettingsError;
use shared_types::setting::{non_negative, positive};

/// Settings of the [`Actuator`](crate::Actuator), with the reason for each default.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ActuatorSettings {
    /// Chassis parameters for the fallback's braking and steering (`m`, `a`, `b`, `h_cg`,
    /// `r_w`, `g`). Default: the shipped `config/vehicle.toml`.
    pub vehicle: Vehicle,
    /// Every command is clamped into these limits. Default: the shipped `config/vehicle.toml`.
    pub limits: ActuatorLimits,
    /// A plan whose age (`now − plan.ins_stamp_ns`) is at most this is tracked
    /// ([`CommandMode::Tracking`](shared_types::CommandMode::Tracking)); beyond it the plan is
    /// still interpolated but flagged `Stale` (ns). Default 150 ms: three periods of a 20 Hz
    /// planner. A plan is already one INS period plus the solve time old when it arrives, so
    /// this tolerates two lost or late plans without a flag.
    pub stale_after_ns: u64,
    /// Beyond this age (ns) the plan is no longer followed: `Fallback`. Default 400 ms: eight
    /// planner periods, about 12 m at 30 m/s; the plan's horizon (≈ 96 m) still covers the
    /// road ahead, so the fallback's steering has a plan to follow.
    pub expire_after_ns: u64,
    /// Dead reckoning of `s` from the newest state at its speed reaches at most this far (ns);
    /// beyond it the estimator is taken as silent and the actuator goes blind (`s` and `v`
    /// integrated on at its own commanded braking, the safe stop at the friction limit, see
    /// [`Actuator`](crate::Actuator)). Default 100 ms: ten periods of a 100 Hz estimator.
    pub max_dead_reckoning_ns: u64,
    /// The safe stop's base deceleration (m/s², ≥ 0): what it brakes at where the road ahead
    /// asks for no more (the straights, far from a turn). Default 4 m/s²: firm, and well
    /// inside the ≈ 6 m/s² the safe stop allows itself on a wet road, so the rear keeps its
    /// side force; near the braking-speed profile it brakes up to the friction circle's limit.
    pub fallback_decel_mps2: f64,
    /// Deceleration (m/s², ≥ 0) before the first plan
    /// ([`CommandMode::NoPlan`](shared_types::CommandMode::NoPlan)). Default 0 (coast, zero
    /// torque): the lock-step simulator starts the car rolling and the first plan is one tick
    /// away. Set it to `fallback_decel_mps2` to brake instead (e.g. to hold a car on the grid).
    pub no_plan_decel_mps2: f64,
    /// The safe stop of `Fallback` (path following and braking; see
    /// [`SafeStop`](crate::SafeStop)).
    pub safe_stop: SafeStopSettings,
    /// Lateral hold in `NoPlan`: the steering gets
    /// `−clamp(k_e e + k_φ Δφ, ±hold_max_rad)` from the newest state. `k_e` (rad per m).
    /// Default 0.01 rad/m: for the kinematic bicycle `ë + (v k_φ / L) ė + (v² k_e / L) e = 0`
    /// this is `ω_n = v sqrt(k_e / L)` ≈ 1.5 rad/s at 25 m/s, a gentle correction on top of
    /// the plan's own steering.
    pub hold_gain_e_radpm: f64,
    /// `k_φ` (rad per rad). Default 0.2: damping `ζ = k_φ / (2 sqrt(k_e L))` ≈ 0.6 at any
    /// speed.
    pub hold_gain_dphi: f64,
    /// Largest steering correction of the lateral hold (rad). Default 0.1 rad, a fifth of the
    /// steering range: a bad state cannot steer the car hard.
    pub hold_max_rad: f64,
}

impl Default for ActuatorSettings {
    fn default() -> Self {
        Self::for_vehicle(&VehicleConfig::builtin())
    }
}

impl ActuatorSettings {
    /// The default policy for the vehicle `config` (chassis and limits), with the shipped
    /// nominal tires' cornering stiffnesses (config/tires.toml).
    pub fn for_vehicle(config: &VehicleConfig) -> Self {
        Self::for_vehicle_and_tires(config, &TireSets::builtin().nominal)
    }

    /// The default policy for the vehicle `config` with the tires `tires` (the safe stop
    /// assumes their lower friction, and their cornering stiffnesses set its understeer
    /// gradient).
    pub fn for_vehicle_and_tires(config: &VehicleConfig, tires: &TireParams) -> Self {
        Self {
            vehicle: config.chassis,
            limits: config.limits,
            stale_after_ns: 150_000_000,
            expire_after_ns: 400_000_000,
            max_dead_reckoning_ns: 100_000_000,
            fallback_decel_mps2: 4.0,
            no_plan_decel_mps2: 0.0,
            safe_stop: SafeStopSettings::for_tires(tires),
            hold_gain_e_radpm: 0.01,
            hold_gain_dphi: 0.2,
            hold_max_rad: 0.1,
        }
    }

    /// The braking torques `(τ_comb,r, τ_brakes,f)` (N m at the wheels, both ≤ 0) that
    /// decelerate the car at `decel_mps2` with the force `m a` split between the axles by
    /// their static loads: front `b / (a + b)`, rear `a / (a + b)`, each times `r_w`.
    pub fn braking_torques(&self, decel_mps2: f64) -> (f64, f64) {
        let veh = &self.vehicle;
        let force = veh.m * decel_mps2;
        let front = force * veh.b / veh.wheelbase();
        let rear = force * veh.a / veh.wheelbase();
        (-rear * veh.r_w, -front * veh.r_w)
    }

    /// Checks every field: thresholds ordered, gains and decelerations finite and
    /// non-negative, the vehicle's mass, axle distances and wheel radius positive, the limits
    /// ordered and containing the zero command, and both braking decelerations within the
    /// limits (so that the stated deceleration is what is commanded).
    ///
    /// # Errors
    ///
    /// The first bad field, as a [`SettingsError`].
    pub fn validate(&self) -> Result<(), SettingsError> {
        let veh = &self.vehicle;
        positive("vehicle.m", veh.m)?;
        positive("vehicle.a", veh.a)?;
        positive("vehicle.b", veh.b)?;
        positive("vehicle.r_w", veh.r_w)?;
        positive("vehicle.g", veh.g)?;
        non_negative("vehicle.h_cg", veh.h_cg)?;
        let lim = &self.limits;
        for (field, r) in [
            ("limits.delta", &lim.delta),
            ("limits.tau_comb_r", &lim.tau_comb_r),
            ("limits.tau_brake_f", &lim.tau_brake_f),
        ] {
            if !(r.min.is_finite() && r.max.is_finite() && r.min <= r.max && r.contains(0.0)) {
                return Err(SettingsError {
                    field,
                    problem: "must be finite, ordered and contain 0",
                });
            }
        }
        if lim.tau_brake_f.max > 0.0 {
            return Err(SettingsError {
                field: "limits.tau_brake_f",
                problem: "must be <= 0 (a brake)",
            });
        }
        if self.stale_after_ns == 0 {
            return Err(SettingsError {
                field: "stale_after_ns",
                problem: "must be positive",
            });
        }
        if self.expire_after_ns <= self.stale_after_ns {
            return Err(SettingsError {
                field: "expire_after_ns",
                problem: "must be greater than stale_after_ns",
            });
        }
        non_negative("fallback_decel_mps2", self.fallback_decel_mps2)?;
        non_negative("no_plan_decel_mps2", self.no_plan_decel_mps2)?;
        non_negative("hold_gain_e_radpm", self.hold_gain_e_radpm)?;
        non_negative("hold_gain_dphi", self.hold_gain_dphi)?;
        non_negative("hold_max_rad", self.hold_max_rad)?;
        self.safe_stop.validate()?;
        for (field, decel) in [
            ("fallback_decel_mps2", self.fallback_decel_mps2),
            ("no_plan_decel_mps2", self.no_plan_decel_mps2),
        ] {
            let (rear, front) = self.braking_torques(decel);
            if rear < lim.tau_comb_r.min || front < lim.tau_brake_f.min {
                return Err(SettingsError {
                    field,
                    problem: "needs more brake torque than the limits allow",
                });
            }
        }
        Ok(())
    }
}
