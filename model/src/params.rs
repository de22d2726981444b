//! Physical parameters: the chassis, the actuator limits and the tire parameters θ.
//!
//! Inside the model the names follow the paper (`m`, `i_z`, `a`, `b`, …); in the TOML files
//! the keys carry their units (`mass_kg`, …), as serde renames below.

use serde::Deserialize;

/// Single-track chassis parameters (paper §II, DESIGN.md §1).
#[derive(Clone, Copy, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Vehicle {
    /// Mass `m` \[kg\].
    #[serde(rename = "mass_kg")]
    pub m: f64,
    /// Yaw inertia `I_z` [kg m²].
    #[serde(rename = "yaw_inertia_kgm2")]
    pub i_z: f64,
    /// Distance from the center of gravity to the front axle `a` \[m\].
    #[serde(rename = "cg_to_front_axle_m")]
    pub a: f64,
    /// Distance from the center of gravity to the rear axle `b` \[m\].
    #[serde(rename = "cg_to_rear_axle_m")]
    pub b: f64,
    /// Center-of-gravity height `h_cg` \[m\].
    #[serde(rename = "cg_height_m")]
    pub h_cg: f64,
    /// Wheel radius `r_w` \[m\].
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
    /// Wheelbase `a + b` \[m\].
    pub fn wheelbase(&self) -> f64 {
        self.a + self.b
    }

    /// Static front axle load `F_nom,zf = m g b / (a + b)` \[N\].
    pub fn f_nom_zf(&self) -> f64 {
        self.m * self.g * self.b / self.wheelbase()
    }

    /// Static rear axle load `F_nom,zr = m g a / (a + b)` \[N\].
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
    /// Road-wheel steering angle `δ` \[rad\].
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

/// Most risk-averse samples [`TireSets::mpc_samples`] gives (ten times the paper's
/// largest problem, M = 20 in its future work, and the benchmarks' M = 200).
pub const MAX_MPC_SAMPLES: usize = 200;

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

impl TireSets {
    /// `m` samples for the risk-averse MPC: the Table I samples in order while they last,
    /// then draws (seeded, reproducible) from the box the Table I samples span — `μ_f = μ_r`
    /// uniform over their friction range, `C_f` and `C_r` uniform over their stiffness
    /// ranges, independently — so that M = 1 … 200 runs without a new config file while the
    /// first ten stay the paper's. `None` when `m` is 0 or above [`MAX_MPC_SAMPLES`].
    pub fn mpc_samples(&self, m: usize, seed: u64) -> Option<Vec<TireParams>> {
        use rand::rngs::StdRng;
        use rand::{RngExt, SeedableRng};
        if m == 0 || m > MAX_MPC_SAMPLES || self.mpc.is_empty() {
            return None;
        }
        let range = |f: fn(&TireParams) -> f64| {
            let lo = self.mpc.iter().map(f).fold(f64::INFINITY, f64::min);
            let hi = self.mpc.iter().map(f).fold(f64::NEG_INFINITY, f64::max);
            (lo, hi)
        };
        let mu = range(|t| t.mu_f.min(t.mu_r));
        let (c_f, c_r) = (range(|t| t.c_f), range(|t| t.c_r));
        let mut rng = StdRng::seed_from_u64(seed);
        let mut draw = |(lo, hi): (f64, f64)| {
            if hi > lo {
                rng.random_range(lo..=hi)
            } else {
                lo
            }
        };
        let mut out: Vec<TireParams> = self.mpc.iter().copied().take(m).collect();
        while out.len() < m {
            let mu = draw(mu);
            let (f, r) = (draw(c_f), draw(c_r));
            out.push(TireParams::new(mu, mu, f, r));
        }
        Some(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mpc_samples_start_with_table_one_and_stay_in_its_box() {
        let sets = TireSets::builtin();
        let m = MAX_MPC_SAMPLES;
        let s = sets.mpc_samples(m, 7).unwrap();
        assert_eq!(s.len(), m);
        assert_eq!(&s[..sets.mpc.len()], &sets.mpc[..]);
        let lo = |f: fn(&TireParams) -> f64| sets.mpc.iter().map(f).fold(f64::INFINITY, f64::min);
        let hi =
            |f: fn(&TireParams) -> f64| sets.mpc.iter().map(f).fold(f64::NEG_INFINITY, f64::max);
        for t in &s[sets.mpc.len()..] {
            assert_eq!(t.mu_f, t.mu_r);
            assert!((lo(|t| t.mu_f)..=hi(|t| t.mu_f)).contains(&t.mu_f), "{t:?}");
            assert!((lo(|t| t.c_f)..=hi(|t| t.c_f)).contains(&t.c_f), "{t:?}");
            assert!((lo(|t| t.c_r)..=hi(|t| t.c_r)).contains(&t.c_r), "{t:?}");
        }
        // Spread over the box, not one point: the draws' friction spans most of the range.
        let mus: Vec<f64> = s[sets.mpc.len()..].iter().map(|t| t.mu_f).collect();
        let spread = mus.iter().cloned().fold(f64::NEG_INFINITY, f64::max)
            - mus.iter().cloned().fold(f64::INFINITY, f64::min);
        assert!(
            spread > 0.8 * (hi(|t| t.mu_f) - lo(|t| t.mu_f)),
            "spread {spread}"
        );
        // Reproducible per seed, different across seeds.
        assert_eq!(sets.mpc_samples(m, 7).unwrap(), s);
        assert_ne!(sets.mpc_samples(m, 8).unwrap(), s);
        // Fewer than ten: a prefix of Table I.
        assert_eq!(sets.mpc_samples(3, 7).unwrap(), sets.mpc[..3].to_vec());
        assert!(sets.mpc_samples(0, 7).is_none());
        assert!(sets.mpc_samples(m + 1, 7).is_none());
    }
}
