//! The seeded perturbation that makes the runs of an experiment differ: the initial speed and
//! the friction of the scenario's patches. A run's perturbation depends only on the base seed
//! and the run's index, so every controller (and every grid point of a sweep, on any shard)
//! meets the same conditions in its run `k` — a paired comparison.

use serde::{Deserialize, Serialize};

/// How far runs are perturbed (half-widths of uniform ranges).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct PerturbationRange {
    /// Initial speed offset from the racing line's, uniform in `±speed_mps` [m/s].
    pub speed_mps: f64,
    /// Every patch's `μ_f, μ_r` scaled by `1 + u`, `u` uniform in `±patch_mu_rel` [-].
    pub patch_mu_rel: f64,
}

impl PerturbationRange {
    /// No perturbation: every run starts the same (they differ only by the INS seed).
    pub const NONE: Self = Self {
        speed_mps: 0.0,
        patch_mu_rel: 0.0,
    };

    /// The experiments' (issue 6): ±0.5 m/s of initial speed and patch μ within ±4 %, which
    /// takes the shipped wet patch's μ = 0.75 to [0.72, 0.78].
    pub const DEFAULT: Self = Self {
        speed_mps: 0.5,
        patch_mu_rel: 0.04,
    };

    /// Whether both half-widths are finite, non-negative, and μ stays positive.
    pub fn is_valid(&self) -> bool {
        self.speed_mps.is_finite()
            && self.speed_mps >= 0.0
            && self.patch_mu_rel.is_finite()
            && (0.0..1.0).contains(&self.patch_mu_rel)
    }

    /// The perturbation of run `run` (from 0) for base seed `seed`.
    pub fn draw(&self, seed: u64, run: u32) -> Perturbation {
        Perturbation {
            initial_speed_offset_mps: 2.0 * self.speed_mps * centered_unit(seed, run),
            patch_mu_scale: 1.0
                + 2.0 * self.patch_mu_rel * centered_unit(seed ^ 0xD1B5_4A32_D192_ED03, run),
        }
    }
}

/// What one run was dealt.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Perturbation {
    /// Initial speed relative to the racing line's [m/s].
    pub initial_speed_offset_mps: f64,
    /// Factor on every friction patch's `μ_f, μ_r` [-].
    pub patch_mu_scale: f64,
}

/// A deterministic value in [−0.5, 0.5) for index `k` of stream `seed` (SplitMix64).
fn centered_unit(seed: u64, k: u32) -> f64 {
    let mut z = seed.wrapping_add(0x9E37_79B9_7F4A_7C15u64.wrapping_mul(k as u64 + 1));
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^= z >> 31;
    (z >> 11) as f64 / (1u64 << 53) as f64 - 0.5
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn draws_are_deterministic_in_range_and_differ_between_runs() {
        let r = PerturbationRange::DEFAULT;
        let draws: Vec<Perturbation> = (0..200).map(|k| r.draw(7, k)).collect();
        assert_eq!(draws[3], r.draw(7, 3));
        assert_ne!(draws[3], r.draw(8, 3));
        for p in &draws {
            assert!(p.initial_speed_offset_mps.abs() <= 0.5);
            let mu = 0.75 * p.patch_mu_scale;
            assert!((0.72..=0.78).contains(&mu), "{mu}");
        }
        // The ranges are used: some draws land near each end.
        let dv = |p: &Perturbation| p.initial_speed_offset_mps;
        assert!(draws.iter().any(|p| dv(p) > 0.4) && draws.iter().any(|p| dv(p) < -0.4));
        let mu = |p: &Perturbation| p.patch_mu_scale;
        assert!(draws.iter().any(|p| mu(p) > 1.03) && draws.iter().any(|p| mu(p) < 0.97));
        // Speed and μ are not the same draw.
        assert!(
            draws
                .iter()
                .any(|p| (dv(p) / 0.5 - (mu(p) - 1.0) / 0.04).abs() > 0.5)
        );
        let none = PerturbationRange::NONE.draw(7, 3);
        assert_eq!(
            (none.initial_speed_offset_mps, none.patch_mu_scale),
            (0.0, 1.0)
        );
    }
}
