//! Plant settings and the errors of building a plant.

/// How the plant integrates and when a run ends.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PlantSettings {
    /// Step length \[s\] of [`crate::Plant::step`], the zero-order-hold period of the command.
    /// In (0, 0.01]; 1 ms by default (DESIGN.md §5: RK4 at 1 kHz or finer).
    pub dt_s: f64,
    /// Spin-out threshold on `|β|` \[rad\], in (0, π/2); 0.35 by default (DESIGN.md §2).
    pub spin_beta_rad: f64,
    /// Below this speed [m/s] the run is `Stalled` and integration stops, because the model
    /// divides by `v` (slip angles, slip ratio, `β̇`). Positive; 1 m/s by default.
    pub stall_speed_mps: f64,
}

impl Default for PlantSettings {
    fn default() -> Self {
        Self {
            dt_s: 1e-3,
            spin_beta_rad: 0.35,
            stall_speed_mps: 1.0,
        }
    }
}

impl PlantSettings {
    /// Check every field; the error names the first bad one.
    pub fn validate(&self) -> Result<(), PlantError> {
        let bad = |key, value, expected| PlantError::Setting {
            key,
            value,
            expected,
        };
        if !(self.dt_s.is_finite() && self.dt_s > 0.0 && self.dt_s <= 0.01) {
            return Err(bad("dt_s", self.dt_s, "in (0, 0.01] s"));
        }
        if !(self.spin_beta_rad > 0.0 && self.spin_beta_rad < std::f64::consts::FRAC_PI_2) {
            return Err(bad("spin_beta_rad", self.spin_beta_rad, "in (0, π/2) rad"));
        }
        if !(self.stall_speed_mps.is_finite() && self.stall_speed_mps > 0.0) {
            return Err(bad(
                "stall_speed_mps",
                self.stall_speed_mps,
                "finite and positive",
            ));
        }
        Ok(())
    }
}

/// Why a plant could not be built or reset.
#[derive(Clone, Copy, Debug, PartialEq, thiserror::Error)]
pub enum PlantError {
    /// A setting is out of range.
    #[error("plant setting `{key}` = {value} must be {expected}")]
    Setting {
        key: &'static str,
        value: f64,
        expected: &'static str,
    },
    /// A component of the initial state is not acceptable.
    #[error("initial state `{key}` = {value} must be {expected}")]
    InitialState {
        key: &'static str,
        value: f64,
        expected: &'static str,
    },
    /// A nominal tire parameter is not acceptable.
    #[error("nominal tire parameter `{key}` = {value} must be {expected}")]
    Nominal {
        key: &'static str,
        value: f64,
        expected: &'static str,
    },
    /// The track's half-width is not a positive finite number \[m\].
    #[error("track half-width = {0} m must be finite and positive")]
    HalfWidth(f64),
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_valid_and_bad_values_are_named() {
        assert_eq!(PlantSettings::default().validate(), Ok(()));
        for (s, key) in [
            (
                PlantSettings {
                    dt_s: 0.0,
                    ..Default::default()
                },
                "dt_s",
            ),
            (
                PlantSettings {
                    dt_s: f64::NAN,
                    ..Default::default()
                },
                "dt_s",
            ),
            (
                PlantSettings {
                    dt_s: 0.1,
                    ..Default::default()
                },
                "dt_s",
            ),
            (
                PlantSettings {
                    spin_beta_rad: -0.1,
                    ..Default::default()
                },
                "spin_beta_rad",
            ),
            (
                PlantSettings {
                    stall_speed_mps: 0.0,
                    ..Default::default()
                },
                "stall_speed_mps",
            ),
        ] {
            let e = s.validate().unwrap_err();
            assert!(
                matches!(e, PlantError::Setting { key: k, .. } if k == key),
                "{e}"
            );
            assert!(e.to_string().contains(key));
        }
    }
}
