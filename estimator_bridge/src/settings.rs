//! Settings of the [`Estimator`](crate::Estimator): plausibility limits, jump envelopes,
//! staleness and the load-transfer source.

use model::{Vehicle, VehicleConfig};
pub use shared_types::setting::SettingsError;
use shared_types::setting::{non_negative, positive};

/// Where the published `ΔF_z` comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub enum LoadTransferSource {
    /// The sample's `d_fz_n` when its [`InsValid::LOAD_TRANSFER`](shared_types::InsValid::LOAD_TRANSFER)
    /// bit is set (the plant simulator knows it), otherwise the estimate of
    /// [`LoadTransferSource::Estimate`].
    #[default]
    PreferIns,
    /// Always the estimator's own estimate, ignoring the sample's `d_fz_n`: the model's
    /// first-order lag (rate `c`) of `m a_x h_cg / (a + b)`, with the body-frame longitudinal
    /// acceleration `a_x = v̇_x − r v_y` from a finite difference of consecutive accepted
    /// samples. In the single-track model the force sum that drives `ΔF_z` is exactly `m a_x`,
    /// so this is the model's own load transfer, up to the differencing.
    Estimate,
    /// Always 0 N (no load-transfer information).
    Zero,
}

/// Settings of the [`Estimator`](crate::Estimator). Every limit is a plausibility bound for
/// the Lexus-like car of DESIGN.md §1 racing on the oval, with room for a spin (the runs end at
/// `|β| > 0.35 rad`) and for INS noise; see each field for its default and the reason.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EstimatorSettings {
    /// Chassis parameters for the load-transfer estimate and the axle-load bounds (`m`, `a`,
    /// `b`, `h_cg`, `c`, `g`). Default: the shipped `config/vehicle.toml`.
    pub vehicle: Vehicle,
    /// Source of `ΔF_z`. Default [`LoadTransferSource::PreferIns`].
    pub load_transfer: LoadTransferSource,
    /// A rejected sample, or [`Estimator::check_stale`](crate::Estimator::check_stale), flags
    /// the state [`RejectReason::Stale`](shared_types::RejectReason::Stale) once the last
    /// accepted sample is older than this (ns). Default 50 ms: 5 periods of a 100 Hz INS
    /// (12 at 250 Hz), and a third of the actuator's 150 ms plan staleness, so a silent INS is
    /// flagged well before the plan built on it goes stale.
    pub stale_after_ns: u64,
    /// Largest plausible speed `v = hypot(v_x, v_y)` (m/s). Default 120 m/s (432 km/h; the car
    /// tops out far below).
    pub max_speed_mps: f64,
    /// Largest plausible `|β|` (rad). Default 1.5 rad: a car in a full spin still reports a
    /// state (the spin-out limit of the runs is 0.35 rad), a velocity pointing backwards does
    /// not.
    pub max_sideslip_rad: f64,
    /// Below this speed (m/s) the direction of the velocity is noise: `β` is not checked but
    /// clamped to `±max_sideslip_rad`, so that a car standing on the grid with a jittering INS
    /// is not rejected. Default 1 m/s.
    pub sideslip_check_min_speed_mps: f64,
    /// Largest plausible `|r|` (rad/s). Default 5 rad/s (a spinning car reaches ≈ 2–3).
    pub max_yaw_rate_radps: f64,
    /// Largest plausible `|ω_r|` (rad/s). Default 700 rad/s: 250 m/s of tire surface speed at
    /// `r_w = 0.36 m`, twice `max_speed_mps` (full wheelspin at top speed).
    pub max_wheel_speed_radps: f64,
    /// Largest plausible `|e|` from the reference path (m). Default 20 m: the track is 6 m
    /// wide either side of its centerline and the racing line stays within 5 m of it, so
    /// `|e| ≤ 11 m` on the track; 20 m means the pose or the map is wrong.
    pub max_lateral_offset_m: f64,
    /// Acceleration bound of the jump envelopes (m/s²). Default 20 m/s² (≈ 2 g; the tires
    /// give ≈ 1.1 g).
    pub max_accel_mps2: f64,
    /// Position jump: the distance from the last accepted position must not exceed
    /// `(v_last + max_accel dt) dt + jump_margin_m` (m). Default 0.5 m (INS position noise and
    /// a relocalisation step small enough to ride through).
    pub jump_margin_m: f64,
    /// Speed jump: `|v − v_last| ≤ max_accel dt + speed_jump_margin_mps` (m/s). Default 1 m/s.
    pub speed_jump_margin_mps: f64,
    /// Heading jump: `|wrap(ψ − ψ_last)| ≤ max_yaw_rate dt + heading_jump_margin_rad` (rad).
    /// Default 0.1 rad.
    pub heading_jump_margin_rad: f64,
}

impl Default for EstimatorSettings {
    fn default() -> Self {
        Self::for_vehicle(&VehicleConfig::builtin().chassis)
    }
}

impl EstimatorSettings {
    /// The default limits with the chassis `vehicle`.
    pub fn for_vehicle(vehicle: &Vehicle) -> Self {
        Self {
            vehicle: *vehicle,
            load_transfer: LoadTransferSource::PreferIns,
            stale_after_ns: 50_000_000,
            max_speed_mps: 120.0,
            max_sideslip_rad: 1.5,
            sideslip_check_min_speed_mps: 1.0,
            max_yaw_rate_radps: 5.0,
            max_wheel_speed_radps: 700.0,
            max_lateral_offset_m: 20.0,
            max_accel_mps2: 20.0,
            jump_margin_m: 0.5,
            speed_jump_margin_mps: 1.0,
            heading_jump_margin_rad: 0.1,
        }
    }

    /// Checks every field: finite, positive where a bound or a physical parameter, `β` bound
    /// below π (a larger one would accept every direction).
    ///
    /// # Errors
    ///
    /// The first bad field, as a [`SettingsError`].
    pub fn validate(&self) -> Result<(), SettingsError> {
        let veh = &self.vehicle;
        positive("vehicle.m", veh.m)?;
        positive("vehicle.a", veh.a)?;
        positive("vehicle.b", veh.b)?;
        positive("vehicle.h_cg", veh.h_cg)?;
        positive("vehicle.c", veh.c)?;
        positive("vehicle.g", veh.g)?;
        if self.stale_after_ns == 0 {
            return Err(SettingsError {
                field: "stale_after_ns",
                problem: "must be positive",
            });
        }
        positive("max_speed_mps", self.max_speed_mps)?;
        positive("max_sideslip_rad", self.max_sideslip_rad)?;
        if self.max_sideslip_rad >= core::f64::consts::PI {
            return Err(SettingsError {
                field: "max_sideslip_rad",
                problem: "must be below pi",
            });
        }
        non_negative(
            "sideslip_check_min_speed_mps",
            self.sideslip_check_min_speed_mps,
        )?;
        positive("max_yaw_rate_radps", self.max_yaw_rate_radps)?;
        positive("max_wheel_speed_radps", self.max_wheel_speed_radps)?;
        positive("max_lateral_offset_m", self.max_lateral_offset_m)?;
        positive("max_accel_mps2", self.max_accel_mps2)?;
        non_negative("jump_margin_m", self.jump_margin_m)?;
        non_negative("speed_jump_margin_mps", self.speed_jump_margin_mps)?;
        non_negative("heading_jump_margin_rad", self.heading_jump_margin_rad)?;
        Ok(())
    }
}
