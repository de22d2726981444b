//! Physical parameters: the chassis, the actuator limits and the tire parameters θ.
//!
//! Inside the model the names follow the paper (`m`, `i_z`, `a`, `b`, …); in the TOML files
//! the keys carry their units (`mass_kg`, …), as serde renames below.

use serde::Deserialize;

/// Single-track chassis parameters (paper §II, DESIGN.md §1).
#[derive(Clone, Copy, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Vehicle {
    /// Mass `m` [kg].
    #[serde(rename = "mass_kg")]
    pub m: f64,
    /// Yaw inertia `I_z` [kg m²].
    #[serde(rename = "yaw_inertia_kgm2")]
    pub i_z: f64,
    /// Distance from the center of gravity to the front axle `a` [m].
    #[serde(rename = "cg_to_front_axle_m")]
    pub a: f64,
    /// Distance from the center of gravity to the rear axle `b` [m].
    #[serde(rename = "cg_to_rear_axle_m")]
    pub b: f64,
    /// Center-of-gravity height `h_cg` [m].
    #[serde(rename = "cg_height_m")]
    pub h_cg: f64,
    /// Wheel radius `r_w` [m].
    #[serde(rename = "wheel_radius_m")]
    pub r_w: f64,
    /// Rear axle rotational inertia `I_w` [kg m²].
    #[serde(rename = "rear_axle_inertia_kgm2")]
    pub i_w: f64,
    /// First-order load-transfer rate `c` [1/s].
    #[serde(rename = "load_transfer_rate_per_s")]
    pub c: f64,
    /// Gravitational acceleration `g` [m/s²].
    #[serde(rename = "gravity_mps2")]
    pub g: f64,
}

impl Vehicle {
    /// Wheelbase `a + b` [m].
    pub fn wheelbase(&self) -> f64 {
        self.a + self.b
    }

    /// Static front axle load `F_nom,zf = m g b / (a + b)` [N].
    pub fn f_nom_zf(&self) -> f64 {
        self.m * self.g * self.b / self.wheelbase()
    }

    /// Static rear axle load `F_nom,zr = m g a / (a + b)` [N].
    pub fn f_nom_zr(&self) -> f64 {
        self.m * self.g * self.a / self.wheelbase()
    }
}

/// A closed interval `[min, max]` in the unit of its key.
#[derive(Clone, Copy, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Range {
    pub min: f64,
    pub max: f64,
}

impl Range {
    /// `x` clamped into the range.
    pub fn clamp(&self, x: f64) -> f64 {
        x.clamp(self.min, self.max)
    }

    /// Whether `min ≤ x ≤ max`.
    pub fn contains(&self, x: f64) -> bool {
        self.min <= x && x <= self.max
    }
}

/// Actuator limits on the path-progress controls `u = (δ, τ_comb,r, τ_brakes,f)`.
#[derive(Clone, Copy, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ActuatorLimits {
    /// Road-wheel steering angle `δ` [rad].
    #[serde(rename = "steer_rad")]
    pub delta: Range,
    /// Combined rear torque `τ_comb,r` (engine > 0, brake < 0) at the wheels [N m].
    #[serde(rename = "rear_torque_nm")]
    pub tau_comb_r: Range,
    /// Front brake torque `τ_brakes,f ≤ 0` at the wheels [N m].
    #[serde(rename = "front_brake_torque_nm")]
    pub tau_brake_f: Range,
}

impl ActuatorLimits {
    /// Lower bounds in control order `(δ, τ_comb,r, τ_brakes,f)`.
    pub fn lower(&self) -> [f64; 3] {
        [self.delta.min, self.tau_comb_r.min, self.tau_brake_f.min]
    }

    /// Upper bounds in control order `(δ, τ_comb,r, τ_brakes,f)`.
    pub fn upper(&self) -> [f64; 3] {
        [self.delta.max, self.tau_comb_r.max, self.tau_brake_f.max]
    }

    /// `u` clamped into the limits, componentwise.
    pub fn clamp(&self, u: [f64; 3]) -> [f64; 3] {
        [
            self.delta.clamp(u[0]),
            self.tau_comb_r.clamp(u[1]),
            self.tau_brake_f.clamp(u[2]),
        ]
    }
}

/// Tire parameters `θ = (μ_f, μ_r, C_f, C_r)` (paper eq. 2).
#[derive(Clone, Copy, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TireParams {
    /// Front tire–road friction coefficient `μ_f` [-].
    pub mu_f: f64,
    /// Rear tire–road friction coefficient `μ_r` [-].
    pub mu_r: f64,
    /// Front cornering stiffness `C_f` [N per unit tan-slip].
    #[serde(rename = "stiffness_f_n")]
    pub c_f: f64,
    /// Rear cornering stiffness `C_r` [N per unit tan-slip].
    #[serde(rename = "stiffness_r_n")]
    pub c_r: f64,
}

impl TireParams {
    /// Parameters from the paper's order `(μ_f, μ_r, C_f, C_r)`.
    pub const fn new(mu_f: f64, mu_r: f64, c_f: f64, c_r: f64) -> Self {
        Self {
            mu_f,
            mu_r,
            c_f,
            c_r,
        }
    }

    /// The parameters in the paper's order `(μ_f, μ_r, C_f, C_r)`.
    pub fn to_array(self) -> [f64; 4] {
        [self.mu_f, self.mu_r, self.c_f, self.c_r]
    }
}

/// The tire parameter sets of the paper's Table I.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TireSets {
    /// `θ̄ = θ⁰`, the nominal parameters.
    pub nominal: TireParams,
    /// Table I top: the samples of the trajectory analysis (paper §V).
    pub analysis: Vec<TireParams>,
    /// Table I bottom: the samples of the risk-averse MPC (paper §VI).
    pub mpc: Vec<TireParams>,
}
