//! The safe stop: what the actuator commands once the controller's plans have expired.
//!
//! It follows the reference path the states are measured against and brakes to a standstill
//! inside the friction circle, slowing in time for the curvature ahead. Of the dead
//! controller it uses only the last plan, and only while that plan still covers the road:
//! its steering to blend from (kept while the car is faster than the safe stop's profile)
//! and its braking as a floor. See docs/faults.md ("The safe stop") for the laws, the
//! numbers and why.
//!
//! ```text
//! start-up:  StopPath (κ_ref, e_min, e_max on the reference's grid)
//!            ─▶ SafeStop::new: lateral target e_t(s), its slope, and the braking-speed
//!               profile v_p(s) (one backward pass around the lap, twice)
//! each 1 kHz fallback step (no allocation):
//!    steering  δ = w δ_plan + (1 − w) δ_ss,   δ_ss ≈ (L + K_us v²) κ_cmd − k_r (r − v κ_cmd) + countersteer,
//!              κ_cmd = κ_t(s) − (e − e_t)/ℓ² − 2ζ (Δφ − φ_t)/ℓ
//!    braking   a = a_base … a_max(v, v² κ_cmd) by v against v_p(s), at least the plan's; split
//!              front/rear by axle grip; rear released if its wheel slips or the car slides
//! ```

use std::sync::OnceLock;

use controller::reference::{ReferenceFile, ReferenceFileError};
use model::{ActuatorLimits, TireParams, Vehicle};
use shared_types::setting::{SettingsError, non_negative, positive};

/// Settings of the safe stop ([`SafeStop`]), with the reason for each default. Part of
/// [`ActuatorSettings`](crate::ActuatorSettings).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SafeStopSettings {
    /// Tire–road friction the stop assumes, `μ` (−). Default: the lower of the tires' `μ_f`,
    /// `μ_r`; 1.02 for the nominal tires the controller plans with. The wet patch's 0.75 everywhere was
    /// tried and is worse: in a turn entry at racing speed the lateral demand alone then
    /// exceeds the assumed circle and the stop does not brake at all (docs/faults.md).
    pub mu: f64,
    /// Share of the assumed friction the brakes may use, `η` (−, in (0, 1]). Default 0.95:
    /// a car killed in a braking zone needs nearly all of it; the profile below keeps its own
    /// shares (0.85) on top of this.
    pub grip_use: f64,
    /// Front cornering stiffness `C_f` (N per unit tan-slip) for the understeer gradient of
    /// the steering's feed-forward. Default: the nominal tires' (config/tires.toml).
    pub c_f: f64,
    /// Rear cornering stiffness `C_r` (N per unit tan-slip). Default: the nominal tires'.
    pub c_r: f64,
    /// The steering feedback's preview time `T` (s): the preview length is
    /// `ℓ = max(ℓ_min, v T)`. Default 0.8 s: `ℓ` = 24 m at 30 m/s, a lateral natural
    /// frequency `v / ℓ` = 1.25 rad/s at every speed above `ℓ_min / T`, well below the
    /// yaw mode (≈ 5–10 rad/s) that a faster law would excite.
    pub preview_time_s: f64,
    /// Shortest preview length `ℓ_min` (m). Default 8 m: at walking pace the law does not
    /// steer harder than `L/ℓ²` = 0.045 rad per metre of error.
    pub preview_min_m: f64,
    /// Damping ratio `ζ` of the lateral error dynamics `e'' + (2ζ/ℓ) e' + e/ℓ² = 0` (in
    /// distance). Default 0.9: no overshoot to speak of, and `Δφ` (which holds the sideslip)
    /// is not over-weighted.
    pub damping: f64,
    /// Largest steering the feedback adds to the feed-forward (rad). Default 0.15 rad, 30 % of
    /// the steering range: enough to pull a car 2 m off the line back at 30 m/s, not enough
    /// for a bad state to steer the car hard.
    pub steer_feedback_max_rad: f64,
    /// The steering blends linearly from the last plan's to the safe stop's over this time
    /// once the blend begins (s; see `follow_plan`). Default 0.5 s: no step in the steering,
    /// and the last plan (still ≥ 60 m long when it expires) covers the blend.
    pub blend_s: f64,
    /// Whether the steering keeps to the last plan's while the plan still covers the road,
    /// the car is above the braking-speed profile and it does not slide (`|β| ≤ slide_rad`);
    /// the blend begins when any of these ends. Without it the blend begins when the
    /// fallback does.
    /// Default true: killed in a braking zone at the grip limit, the plan's steering and
    /// braking together are what the controller found feasible for that road, and no
    /// path follower reproduces how it scrubs speed with sideslip (docs/faults.md).
    pub follow_plan: bool,
    /// The lateral target keeps this far inside the reference's bounds (m). Default 1.5 m
    /// (2 m from the edge with the MPC's 0.5 m planning margin): the racing line passes
    /// 1 m from the inside edge at the apexes, too close for a stop that may track with
    /// half a metre of error; elsewhere the target is the racing line itself.
    pub edge_margin_m: f64,
    /// The profile's corner speed uses this share of the lateral grip (−). Default 0.85:
    /// a car at the profile's speed in a turn still has `√(1 − 0.85²)` ≈ half its braking.
    pub corner_grip_share: f64,
    /// The profile is built with this share of the braking the friction circle allows (−).
    /// Default 0.85: the loop can brake harder than the profile assumed, so it catches up
    /// when it starts above the profile.
    pub profile_brake_share: f64,
    /// Speed band below the profile where braking rises from the base deceleration to the
    /// most the tires allow (m/s). Default 1.5 m/s.
    pub profile_band_mps: f64,
    /// Below this speed the deceleration tapers linearly towards `low_speed_decel_mps2`
    /// (m/s). Default 5 m/s: the last metres are gentle, with no lurch at standstill.
    pub low_speed_mps: f64,
    /// Deceleration at standstill end of the taper (m/s²). Default 1.5 m/s².
    pub low_speed_decel_mps2: f64,
    /// Below this speed the car is held (m/s). Default 0.3 m/s.
    pub hold_speed_mps: f64,
    /// Braking that holds the stopped car, as a deceleration (m/s²). Default 2 m/s²: holds
    /// it on a 20 % slope.
    pub hold_decel_mps2: f64,
    /// Yaw-rate feedback `k_r` (s): the steering gets `−k_r (r − v κ_cmd)`, countering a yaw
    /// rate beyond what the commanded curvature needs. Default 0.08 s: with the steady-state
    /// yaw gain `v / (L + K_us v²)` ≈ 3.5 1/s at 30 m/s a loop gain of ≈ 0.3, damping the yaw
    /// mode without fighting the path feedback.
    pub yaw_damping_s: f64,
    /// Countersteer per radian of sideslip beyond `slide_rad`, `k_β` (rad/rad): the steering
    /// gets `k_β (β − clamp(β, ±slide_rad))`, steering into a rear that slides out. Default
    /// 2.0: at `|β|` = 0.2 rad (a slide well under way) 0.2 rad of countersteer.
    pub sideslip_gain: f64,
    /// Sideslip (rad) that counts as a slide: beyond it the plan's steering is dropped at
    /// once (no blend: the plan no longer describes the car) and the countersteer acts.
    /// Default 0.15 rad: a car killed at the dry limit reaches 0.12 rad and recovers on its
    /// own (0.1 rad broke three dry kill times); on the wet patch the MPC's own slide passes
    /// 0.15 rad on its way to a spin.
    pub slide_rad: f64,
    /// Sideslip (rad) beyond which the rear brake starts to be released (fully at twice
    /// this). Default 0.05 rad: the racing line's sideslip stays below ≈ 0.04 rad in steady
    /// cornering; the plant counts 0.35 rad as a spin.
    pub sideslip_limit_rad: f64,
    /// The rear brake is released in proportion as the rear wheel's slip ratio
    /// `κ_r = (r_w ω_r − v)/v` passes `−rear_slip_limit` towards twice that (−). Default
    /// 0.05: below the Fiala tire's sliding slip (≈ 0.07–0.08 at these loads), so the rear
    /// never locks and keeps its side force.
    pub rear_slip_limit: f64,
}

impl SafeStopSettings {
    /// The defaults for the tires `tires`: their lower friction and their cornering
    /// stiffnesses.
    pub fn for_tires(tires: &TireParams) -> Self {
        Self {
            mu: tires.mu_f.min(tires.mu_r),
            grip_use: 0.95,
            c_f: tires.c_f,
            c_r: tires.c_r,
            preview_time_s: 0.8,
            preview_min_m: 8.0,
            damping: 0.9,
            steer_feedback_max_rad: 0.15,
            blend_s: 0.5,
            follow_plan: true,
            edge_margin_m: 1.5,
            corner_grip_share: 0.85,
            profile_brake_share: 0.85,
            profile_band_mps: 1.5,
            low_speed_mps: 5.0,
            low_speed_decel_mps2: 1.5,
            hold_speed_mps: 0.3,
            hold_decel_mps2: 2.0,
            yaw_damping_s: 0.08,
            sideslip_limit_rad: 0.05,
            sideslip_gain: 2.0,
            slide_rad: 0.15,
            rear_slip_limit: 0.05,
        }
    }

    /// Checks every field (the names are prefixed `safe_stop.`).
    ///
    /// # Errors
    ///
    /// The first bad field.
    pub fn validate(&self) -> Result<(), SettingsError> {
        for (field, v) in [
            ("safe_stop.mu", self.mu),
            ("safe_stop.c_f", self.c_f),
            ("safe_stop.c_r", self.c_r),
            ("safe_stop.preview_time_s", self.preview_time_s),
            ("safe_stop.preview_min_m", self.preview_min_m),
            ("safe_stop.damping", self.damping),
            ("safe_stop.profile_band_mps", self.profile_band_mps),
            ("safe_stop.low_speed_mps", self.low_speed_mps),
            ("safe_stop.rear_slip_limit", self.rear_slip_limit),
            ("safe_stop.sideslip_limit_rad", self.sideslip_limit_rad),
            ("safe_stop.slide_rad", self.slide_rad),
        ] {
            positive(field, v)?;
        }
        for (field, v) in [
            (
                "safe_stop.steer_feedback_max_rad",
                self.steer_feedback_max_rad,
            ),
            ("safe_stop.blend_s", self.blend_s),
            ("safe_stop.yaw_damping_s", self.yaw_damping_s),
            ("safe_stop.sideslip_gain", self.sideslip_gain),
            ("safe_stop.edge_margin_m", self.edge_margin_m),
            ("safe_stop.low_speed_decel_mps2", self.low_speed_decel_mps2),
            ("safe_stop.hold_speed_mps", self.hold_speed_mps),
            ("safe_stop.hold_decel_mps2", self.hold_decel_mps2),
        ] {
            non_negative(field, v)?;
        }
        for (field, v) in [
            ("safe_stop.grip_use", self.grip_use),
            ("safe_stop.corner_grip_share", self.corner_grip_share),
            ("safe_stop.profile_brake_share", self.profile_brake_share),
        ] {
            if !(v.is_finite() && v > 0.0 && v <= 1.0) {
                return Err(SettingsError {
                    field,
                    problem: "must be in (0, 1]",
                });
            }
        }
        if self.mu > 2.0 {
            return Err(SettingsError {
                field: "safe_stop.mu",
                problem: "must be at most 2 (a road tire's friction)",
            });
        }
        if self.hold_speed_mps >= self.low_speed_mps {
            return Err(SettingsError {
                field: "safe_stop.hold_speed_mps",
                problem: "must be below safe_stop.low_speed_mps",
            });
        }
        Ok(())
    }
}

/// The reference path as the safe stop needs it: curvature `κ_ref` and the lateral bounds
/// `(e_min, e_max)` relative to it, on a uniform periodic grid `s_j = j L / n` of the path
/// the states' `(s, e, Δφ)` refer to.
#[derive(Debug, Clone, PartialEq)]
pub struct StopPath {
    lap_m: f64,
    kappa: Vec<f64>,
    e_min: Vec<f64>,
    e_max: Vec<f64>,
}

/// Why a [`StopPath`] cannot be built.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum StopPathError {
    /// Fewer than 4 samples, or arrays of different lengths.
    #[error("the stop path needs at least 4 samples and equal-length arrays")]
    Shape,
    /// The lap length is not positive and finite.
    #[error("the stop path's lap length must be positive and finite")]
    Length,
    /// A non-finite sample.
    #[error("the stop path holds a non-finite number")]
    NonFinite,
    /// `e_min ≥ 0` or `e_max ≤ 0` somewhere: the path leaves its own bounds.
    #[error("the stop path's bounds must satisfy e_min < 0 < e_max everywhere")]
    Bounds,
}

impl StopPath {
    /// From samples on the uniform grid `s_j = j lap_m / n`.
    ///
    /// # Errors
    ///
    /// [`StopPathError`] for bad samples.
    pub fn new(
        lap_m: f64,
        kappa: Vec<f64>,
        e_min: Vec<f64>,
        e_max: Vec<f64>,
    ) -> Result<Self, StopPathError> {
        let n = kappa.len();
        if n < 4 || e_min.len() != n || e_max.len() != n {
            return Err(StopPathError::Shape);
        }
        if !(lap_m.is_finite() && lap_m > 0.0) {
            return Err(StopPathError::Length);
        }
        if !kappa
            .iter()
            .chain(&e_min)
            .chain(&e_max)
            .all(|v| v.is_finite())
        {
            return Err(StopPathError::NonFinite);
        }
        if e_min
            .iter()
            .zip(&e_max)
            .any(|(lo, hi)| *lo >= 0.0 || *hi <= 0.0)
        {
            return Err(StopPathError::Bounds);
        }
        Ok(Self {
            lap_m,
            kappa,
            e_min,
            e_max,
        })
    }

    /// The racing line of a reference file, with bounds `margin_m` inside the track edges.
    ///
    /// # Errors
    ///
    /// The file's samples are unusable.
    pub fn from_reference_file(
        file: &ReferenceFile,
        name: &str,
        margin_m: f64,
    ) -> Result<Self, StopPathFileError> {
        let reference = file
            .reference(name, margin_m)
            .map_err(StopPathFileError::File)?;
        Self::from_reference(&reference).map_err(StopPathFileError::Path)
    }

    /// The controller's reference (its curvature and lateral bounds, sampled on its grid).
    ///
    /// # Errors
    ///
    /// [`StopPathError`] for unusable samples.
    pub fn from_reference(
        reference: &controller::reference::Reference,
    ) -> Result<Self, StopPathError> {
        let n = reference.samples();
        let ds = reference.grid_m();
        let at: Vec<_> = (0..n).map(|j| reference.at(j as f64 * ds)).collect();
        Self::new(
            reference.lap_m(),
            at.iter().map(|p| p.kappa).collect(),
            at.iter().map(|p| p.e_min).collect(),
            at.iter().map(|p| p.e_max).collect(),
        )
    }

    /// The shipped racing line (config/reference/racing_line.json) with the MPC's 0.5 m
    /// planning margin, parsed once per process.
    pub fn builtin() -> &'static Self {
        static PATH: OnceLock<StopPath> = OnceLock::new();
        PATH.get_or_init(|| {
            Self::from_reference_file(
                &ReferenceFile::builtin(),
                "config/reference/racing_line.json (built in)",
                BUILTIN_MARGIN_M,
            )
            .expect("the shipped reference is a valid stop path (tested)")
        })
    }

    /// Lap length (m).
    pub fn lap_m(&self) -> f64 {
        self.lap_m
    }

    /// Number of samples.
    pub fn samples(&self) -> usize {
        self.kappa.len()
    }
}

/// The margin of [`StopPath::builtin`] (m): the MPC's planning margin, so that the built-in
/// stop path and the lock-step runner's (from the controller's reference) agree.
pub const BUILTIN_MARGIN_M: f64 = 0.5;

/// Why a [`StopPath`] cannot be built from a reference file.
#[derive(Debug, thiserror::Error)]
pub enum StopPathFileError {
    /// The file's reference is unusable.
    #[error(transparent)]
    File(ReferenceFileError),
    /// Its samples are not a stop path.
    #[error(transparent)]
    Path(StopPathError),
}

/// The newest valid state, as the safe stop reads it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StopState {
    /// Arc length (m), dead-reckoned to now.
    pub s: f64,
    /// Speed (m/s).
    pub v: f64,
    /// Lateral offset (m, left positive).
    pub e: f64,
    /// Heading error of the velocity (rad).
    pub d_phi: f64,
    /// Yaw rate (rad/s).
    pub r: f64,
    /// Sideslip (rad).
    pub beta: f64,
    /// Rear wheel speed (rad/s).
    pub omega_r: f64,
}

/// What one safe-stop step decided, besides the controls (for tests and reports).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct StopStep {
    /// The deceleration asked for (m/s²).
    pub decel_mps2: f64,
    /// The most the friction circle allows now (m/s²).
    pub max_decel_mps2: f64,
    /// The braking-speed profile at `s` (m/s).
    pub profile_mps: f64,
    /// Lateral demand used (m/s²).
    pub lateral_mps2: f64,
}

/// The safe-stop controller: built once from the stop path (the tables are its only
/// allocation), then evaluated at 1 kHz without allocating.
#[derive(Debug, Clone)]
pub struct SafeStop {
    set: SafeStopSettings,
    veh: Vehicle,
    limits: ActuatorLimits,
    /// Understeer gradient `K_us = (m/L)(b/C_f − a/C_r)` (rad per m/s²).
    k_us: f64,
    lap_m: f64,
    ds: f64,
    /// Curvature of the lateral target path `κ_ref / (1 − κ_ref e_t)` (1/m).
    kappa_t: Box<[f64]>,
    /// Lateral target `e_t` (m).
    e_t: Box<[f64]>,
    /// Heading of the target against the reference, `atan(de_t/ds)` (rad).
    phi_t: Box<[f64]>,
    /// Braking-speed profile `v_p` (m/s).
    v_p: Box<[f64]>,
}

/// Speeds above this are not limited by the profile (m/s).
const V_CAP_MPS: f64 = 100.0;

impl SafeStop {
    /// The tables for `path`: target, its curvature and heading, and the braking-speed
    /// profile (two backward passes around the lap).
    ///
    /// # Errors
    ///
    /// The first bad setting.
    pub fn new(
        set: SafeStopSettings,
        veh: Vehicle,
        limits: ActuatorLimits,
        path: &StopPath,
    ) -> Result<Self, SettingsError> {
        set.validate()?;
        let n = path.samples();
        let ds = path.lap_m / n as f64;
        let m = set.edge_margin_m;
        let e_t: Box<[f64]> = (0..n)
            .map(|j| {
                let (lo, hi) = (path.e_min[j] + m, path.e_max[j] - m);
                if lo > hi {
                    0.5 * (path.e_min[j] + path.e_max[j])
                } else {
                    0.0f64.clamp(lo, hi)
                }
            })
            .collect();
        let phi_t: Box<[f64]> = (0..n)
            .map(|j| ((e_t[(j + 1) % n] - e_t[(j + n - 1) % n]) / (2.0 * ds)).atan())
            .collect();
        let kappa_t: Box<[f64]> = (0..n)
            .map(|j| {
                let k = path.kappa[j];
                k / (1.0 - k * e_t[j]).max(0.5)
            })
            .collect();
        let k_us = veh.m / veh.wheelbase() * (veh.b / set.c_f - veh.a / set.c_r);
        let mut stop = Self {
            set,
            veh,
            limits,
            k_us,
            lap_m: path.lap_m,
            ds,
            kappa_t,
            e_t,
            phi_t,
            v_p: vec![V_CAP_MPS; n].into_boxed_slice(),
        };
        stop.build_profile();
        Ok(stop)
    }

    /// The settings.
    pub fn settings(&self) -> &SafeStopSettings {
        &self.set
    }

    /// The understeer gradient `K_us` (rad per m/s²).
    pub fn understeer_gradient(&self) -> f64 {
        self.k_us
    }

    /// Effective friction acceleration `η μ g` (m/s²).
    fn grip(&self) -> f64 {
        self.set.grip_use * self.set.mu * self.veh.g
    }

    /// `v_p(s_j) = min(v_corner(s_j), √(v_p(s_{j+1})² + 2 ds a_p(s_{j+1})))`, starting at the
    /// tightest corner and going backwards around the lap twice (the second pass settles the
    /// wrap-around).
    fn build_profile(&mut self) {
        let n = self.kappa_t.len();
        let a_lat = self.set.corner_grip_share * self.grip();
        let corner = |k: f64| {
            if k.abs() > 1e-9 {
                (a_lat / k.abs()).sqrt().min(V_CAP_MPS)
            } else {
                V_CAP_MPS
            }
        };
        let mut v: Vec<f64> = self.kappa_t.iter().map(|&k| corner(k)).collect();
        let start = (0..n).min_by(|&i, &j| v[i].total_cmp(&v[j])).unwrap_or(0);
        for step in 1..=2 * n {
            let j = (start + 2 * n - step) % n;
            let next = (j + 1) % n;
            let vn = v[next];
            let a =
                self.set.profile_brake_share * self.max_decel(vn * vn * self.kappa_t[next].abs());
            v[j] = v[j].min((vn * vn + 2.0 * self.ds * a).sqrt());
        }
        self.v_p = v.into_boxed_slice();
    }

    /// Grid index below `s` and the weight of the next sample.
    fn locate(&self, s: f64) -> (usize, usize, f64) {
        let n = self.kappa_t.len();
        let w = s.rem_euclid(self.lap_m) / self.ds;
        let j = (w.floor() as usize).min(n - 1);
        (j, (j + 1) % n, (w - j as f64).clamp(0.0, 1.0))
    }

    fn lerp(table: &[f64], (j, j1, w): (usize, usize, f64)) -> f64 {
        table[j] * (1.0 - w) + table[j1] * w
    }

    /// The braking-speed profile at `s` (m/s).
    pub fn profile_at(&self, s: f64) -> f64 {
        Self::lerp(&self.v_p, self.locate(s))
    }

    /// The lateral target at `s` (m).
    pub fn target_at(&self, s: f64) -> f64 {
        Self::lerp(&self.e_t, self.locate(s))
    }

    /// The state of a car exactly on the safe stop's target path at `s` with speed `v`
    /// (m, m/s): lateral target, its heading, the target curvature's yaw rate, no sideslip,
    /// a rolling rear wheel. What the stop steers by when no state has come for a while.
    pub fn on_target(&self, s: f64, v: f64) -> StopState {
        let at = self.locate(s);
        StopState {
            s,
            v,
            e: Self::lerp(&self.e_t, at),
            d_phi: Self::lerp(&self.phi_t, at),
            r: v * Self::lerp(&self.kappa_t, at),
            beta: 0.0,
            omega_r: v / self.veh.r_w,
        }
    }

    /// Grip of each axle for braking `(G_f, G_r)` (N, ≥ 0) at deceleration `a_x` and lateral
    /// acceleration `a_y`: the friction circle of `η μ F_z` with the quasi-static loads
    /// `F_zf = m (g b + a_x h)/L`, `F_zr = m (g a − a_x h)/L`, less the side forces
    /// `F_yf = m a_y b / L`, `F_yr = m a_y a / L` of steady cornering.
    fn axle_grip(&self, a_x: f64, a_y: f64) -> (f64, f64) {
        let veh = &self.veh;
        let l = veh.wheelbase();
        let mu = self.set.grip_use * self.set.mu;
        let fzf = (veh.m * (veh.g * veh.b + a_x * veh.h_cg) / l).max(0.0);
        let fzr = (veh.m * (veh.g * veh.a - a_x * veh.h_cg) / l).max(0.0);
        let (fyf, fyr) = (veh.m * a_y * veh.b / l, veh.m * a_y * veh.a / l);
        let circle = |fz: f64, fy: f64| ((mu * fz).powi(2) - fy * fy).max(0.0).sqrt();
        (circle(fzf, fyf), circle(fzr, fyr))
    }

    /// The brakes' force limits `(T_f, T_r)` (N) from the torque limits.
    fn brake_limits(&self) -> (f64, f64) {
        let r_w = self.veh.r_w;
        (
            (-self.limits.tau_brake_f.min / r_w).max(0.0),
            (-self.limits.tau_comb_r.min / r_w).max(0.0),
        )
    }

    /// Longitudinal capacity of each axle (N): its grip ([`Self::axle_grip`]) capped by its
    /// brake's torque limit.
    fn axle_capacity(&self, a_x: f64, a_y: f64) -> (f64, f64) {
        let (gf, gr) = self.axle_grip(a_x, a_y);
        let (tf, tr) = self.brake_limits();
        (gf.min(tf), gr.min(tr))
    }

    /// The largest deceleration both axles' friction circles (and brakes) allow with lateral
    /// demand `a_y` (m/s²): a fixed point of `a = (X_f(a) + X_r(a)) / m` (the loads move
    /// with `a`), four iterations from the static loads.
    pub fn max_decel(&self, a_y: f64) -> f64 {
        let mut a = 0.0;
        for _ in 0..4 {
            let (xf, xr) = self.axle_capacity(a, a_y);
            a = (xf + xr) / self.veh.m;
        }
        a
    }

    /// The braking torques `(τ_comb,r, τ_brakes,f)` (N m, ≤ 0) for deceleration `decel` with
    /// lateral demand `a_y`: the force `m a` split in proportion to each axle's grip (both
    /// axles at the same share of their friction circles: the ideal distribution, which
    /// moves to the front as the rear unloads); what the front brake's torque limit cannot
    /// take goes to the rear, never beyond the rear's grip.
    pub fn brake_split(&self, decel: f64, a_y: f64) -> (f64, f64) {
        let veh = &self.veh;
        let (gf, gr) = self.axle_grip(decel, a_y);
        let (tf, tr) = self.brake_limits();
        let force = veh.m * decel.max(0.0);
        if gf + gr <= 0.0 || force <= 0.0 {
            return (0.0, 0.0);
        }
        let mut front = force * gf / (gf + gr);
        if front > tf {
            front = tf;
        }
        let front = front.min(gf);
        let rear = (force - front).clamp(0.0, gr.min(tr));
        (-rear * veh.r_w, -front * veh.r_w)
    }

    /// One step: the controls `(δ, τ_comb,r, τ_brakes,f)` (unclamped) and what was decided.
    ///
    /// - `st`: the newest valid state (dead-reckoned `s`), or `None` (none yet: steer the
    ///   plan's `delta_plan`, brake at the base deceleration split by static loads);
    /// - `since_s`: time since the fallback began (s), for the steering blend;
    /// - `delta_plan`: the last plan's steering at `s` (rad);
    /// - `base_decel`: the deceleration on a road that asks for no more (m/s²);
    /// - `plan_brake`: the last plan's braking torques `(τ_comb,r ≤ 0, τ_brakes,f)` at `s`
    ///   while `s` is on the road the plan covers, else `None`. Where it brakes harder than
    ///   the safe stop would, it is applied as it is (its own split): the controller found
    ///   it feasible for this road at this speed, and it is what brings a car killed in a
    ///   braking zone down to the corner's speed.
    pub fn step(
        &self,
        st: Option<&StopState>,
        since_s: f64,
        delta_plan: f64,
        base_decel: f64,
        plan_brake: Option<(f64, f64)>,
    ) -> ([f64; 3], StopStep) {
        let Some(st) = st else {
            let (rear, front) = self.brake_split(base_decel, 0.0);
            return (
                [delta_plan, rear, front],
                StopStep {
                    decel_mps2: base_decel,
                    ..StopStep::default()
                },
            );
        };
        let set = &self.set;
        // A state that validated is finite, but may still be absurd (the estimator bounds
        // it; this code does not rely on that): bound what the laws read, so that every
        // product below stays finite.
        let st = &StopState {
            s: st.s,
            v: st.v.clamp(0.0, V_CAP_MPS),
            e: st.e.clamp(-100.0, 100.0),
            d_phi: st
                .d_phi
                .clamp(-core::f64::consts::PI, core::f64::consts::PI),
            r: st.r.clamp(-10.0, 10.0),
            beta: st
                .beta
                .clamp(-core::f64::consts::FRAC_PI_2, core::f64::consts::FRAC_PI_2),
            omega_r: st.omega_r.clamp(0.0, 10.0 * V_CAP_MPS / self.veh.r_w),
        };
        let v = st.v;
        let at = self.locate(st.s);
        let kappa = Self::lerp(&self.kappa_t, at);

        // Steering: curvature feed-forward plus preview feedback, as a path curvature, then
        // the steady-state steering for that curvature at this speed.
        let l = self.veh.wheelbase();
        let gain = l + self.k_us * v * v;
        let preview = (v * set.preview_time_s).max(set.preview_min_m);
        let e_err = st.e - Self::lerp(&self.e_t, at);
        let phi_err = st.d_phi - Self::lerp(&self.phi_t, at);
        let kappa_fb = -e_err / (preview * preview) - 2.0 * set.damping * phi_err / preview;
        let kappa_cmd = kappa + kappa_fb;
        let yaw_excess = st.r - v * kappa_cmd;
        let fb = (gain * kappa_fb - set.yaw_damping_s * yaw_excess)
            .clamp(-set.steer_feedback_max_rad, set.steer_feedback_max_rad);
        let slide = set.slide_rad;
        let countersteer = set.sideslip_gain * (st.beta - st.beta.clamp(-slide, slide));
        let delta_ss = gain * kappa + fb + countersteer;
        let w = if set.blend_s > 0.0 && st.beta.abs() <= slide {
            (1.0 - since_s / set.blend_s).clamp(0.0, 1.0)
        } else {
            0.0
        };
        let delta = w * delta_plan + (1.0 - w) * delta_ss;

        // Braking: the base deceleration, more as the speed nears the profile, at most what
        // the friction circle leaves beside the lateral demand, gentle at low speed.
        // The lateral demand of the curvature the steering asks for (feed-forward and
        // feedback): `v r` would count the yaw transients of a turn-in, which the sideslip
        // rate takes back, as side force.
        let a_y = v * v * kappa_cmd.abs();
        let a_max = self.max_decel(a_y);
        let profile = self.profile_at(st.s);
        let over = ((v - profile + set.profile_band_mps) / set.profile_band_mps).clamp(0.0, 1.0);
        let mut decel = base_decel + (a_max - base_decel).max(0.0) * over;
        if v < set.low_speed_mps {
            let taper = set.low_speed_decel_mps2
                + (base_decel - set.low_speed_decel_mps2) * (v / set.low_speed_mps);
            decel = decel.min(taper.max(set.low_speed_decel_mps2));
        }
        decel = decel.min(a_max);
        let (mut rear, mut front) = if v < set.hold_speed_mps {
            decel = set.hold_decel_mps2;
            self.brake_split(decel, 0.0)
        } else {
            self.brake_split(decel, a_y)
        };
        if let Some((plan_rear, plan_front)) = plan_brake
            && v >= set.low_speed_mps
        {
            let (plan_rear, plan_front) = (plan_rear.min(0.0), plan_front.min(0.0));
            if plan_rear + plan_front < rear + front {
                (rear, front) = (plan_rear, plan_front);
                decel = -(rear + front) / (self.veh.r_w * self.veh.m);
            }
        }
        // The rear's side force first: release the rear brake as its wheel slips (anti-lock)
        // or as the car's sideslip grows.
        if v > set.hold_speed_mps {
            let release = |x: f64, lim: f64| (2.0 - x / lim).clamp(0.0, 1.0);
            let slip = (v - st.omega_r * self.veh.r_w) / v;
            let keep = release(slip, set.rear_slip_limit)
                .min(release(st.beta.abs(), set.sideslip_limit_rad));
            rear *= keep;
        }
        if !(delta.is_finite() && rear.is_finite() && front.is_finite()) {
            // Unreachable with the bounds above; a non-finite command must never leave.
            let (rear, front) = self.brake_split(base_decel, 0.0);
            return ([0.0, rear, front], StopStep::default());
        }
        (
            [delta, rear, front],
            StopStep {
                decel_mps2: decel,
                max_decel_mps2: a_max,
                profile_mps: profile,
                lateral_mps2: a_y,
            },
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use model::{TireSets, VehicleConfig};

    fn stop() -> SafeStop {
        let cfg = VehicleConfig::builtin();
        let t = TireSets::builtin().nominal;
        SafeStop::new(
            SafeStopSettings::for_tires(&t),
            cfg.chassis,
            cfg.limits,
            StopPath::builtin(),
        )
        .unwrap()
    }

    #[test]
    fn the_profile_is_below_the_corner_speed_and_reachable_braking() {
        let s = stop();
        let g = s.grip();
        let n = s.v_p.len();
        for j in 0..n {
            let k = s.kappa_t[j].abs();
            if k > 1e-9 {
                assert!(s.v_p[j] <= (0.85 * g / k).sqrt() + 1e-9, "{j}");
            }
            // From each sample the next is reachable braking at most at the tires' limit.
            let (v0, v1) = (s.v_p[j], s.v_p[(j + 1) % n]);
            if v0 > v1 {
                let a = (v0 * v0 - v1 * v1) / (2.0 * s.ds);
                assert!(a <= s.max_decel(v1 * v1 * s.kappa_t[(j + 1) % n].abs()) + 1e-9);
            }
        }
        // The turns of the oval (R ≈ 30 m at the apex) are taken below ≈ 15 m/s.
        let min = s.v_p.iter().cloned().fold(f64::INFINITY, f64::min);
        assert!((10.0..16.0).contains(&min), "{min}");
    }

    #[test]
    fn braking_respects_each_axle_and_favours_the_front() {
        let s = stop();
        let veh = s.veh;
        let a = s.max_decel(0.0);
        // The front brake's torque limit (3000 N m) binds before its grip; the rear makes up
        // part of the rest: ≈ 7.5 m/s², inside the dry tires' ≈ 10.
        assert!((6.5..8.0).contains(&a), "{a}");
        let (rear, front) = s.brake_split(a, 0.0);
        let force = -(rear + front) / veh.r_w;
        assert!((force / veh.m - a).abs() < 1e-6);
        // The rear takes less than its static share (load moves forward under braking).
        assert!(
            rear / (rear + front) < veh.a / veh.wheelbase(),
            "{rear} {front}"
        );
        // In a turn there is less braking, and none at the circle's edge.
        assert!(s.max_decel(5.0) < a);
        assert_eq!(s.max_decel(9.7), 0.0);
    }

    #[test]
    fn absurd_but_finite_states_give_finite_commands() {
        let s = stop();
        for x in [1e300, -1e300, 1e-300, 0.0] {
            let st = StopState {
                s: x,
                v: x.abs(),
                e: x,
                d_phi: x,
                r: x,
                beta: x,
                omega_r: x.abs(),
            };
            let (u, _) = s.step(Some(&st), 1.0, 0.0, 4.0, Some((x, x)));
            assert!(u.iter().all(|c| c.is_finite()), "{x}: {u:?}");
            assert!(u[1] <= 0.0 && u[2] <= 0.0, "{x}: {u:?}");
        }
    }

    #[test]
    fn bad_settings_name_the_field() {
        let mut set = SafeStopSettings::for_tires(&TireSets::builtin().nominal);
        set.grip_use = 1.5;
        assert_eq!(set.validate().unwrap_err().field, "safe_stop.grip_use");
        let mut set = SafeStopSettings::for_tires(&TireSets::builtin().nominal);
        set.mu = f64::NAN;
        assert_eq!(set.validate().unwrap_err().field, "safe_stop.mu");
    }
}
