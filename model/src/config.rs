//! Loading and validating the TOML configuration shipped in `config/`.
//!
//! Every file is parsed with serde (unknown keys are refused, so a typo cannot silently fall
//! back to a default) and then validated; an error names the file, the key and what is wrong.
//! The files in the repository are compiled in, so the binaries need no working directory.

use std::path::Path;

use serde::Deserialize;
use serde::de::DeserializeOwned;

use crate::params::{ActuatorLimits, Range, TireParams, TireSets, Vehicle};

/// The shipped vehicle file, `config/vehicle.toml`.
pub const VEHICLE_TOML: &str = include_str!("../../config/vehicle.toml");
/// The shipped tire sets, `config/tires.toml`.
pub const TIRES_TOML: &str = include_str!("../../config/tires.toml");

/// A configuration file that could not be used.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// The file could not be read.
    #[error("{file}: cannot read: {source}")]
    Io {
        file: String,
        #[source]
        source: std::io::Error,
    },
    /// The file is not valid TOML or does not have the expected keys and types.
    #[error("{file}: {message}")]
    Parse { file: String, message: String },
    /// A value is present but not acceptable.
    #[error("{file}: `{key}` {problem}")]
    Invalid {
        file: String,
        key: String,
        problem: String,
    },
}

/// Collects the first validation failure with the file and dotted key it belongs to.
pub struct Validator<'a> {
    file: &'a str,
}

impl<'a> Validator<'a> {
    /// A validator for values read from `file`.
    pub fn new(file: &'a str) -> Self {
        Self { file }
    }

    /// An `Invalid` error for `key`.
    pub fn invalid(&self, key: &str, problem: impl Into<String>) -> ConfigError {
        ConfigError::Invalid {
            file: self.file.to_owned(),
            key: key.to_owned(),
            problem: problem.into(),
        }
    }

    /// `value` must be a finite number.
    pub fn finite(&self, key: &str, value: f64) -> Result<(), ConfigError> {
        if value.is_finite() {
            Ok(())
        } else {
            Err(self.invalid(key, format!("must be a finite number, got {value}")))
        }
    }

    /// `value` must be finite and strictly positive.
    pub fn positive(&self, key: &str, value: f64) -> Result<(), ConfigError> {
        self.finite(key, value)?;
        if value > 0.0 {
            Ok(())
        } else {
            Err(self.invalid(key, format!("must be positive, got {value}")))
        }
    }

    /// `value` must be finite and within `[lo, hi]`, or `(lo, hi]` when `open_lo`.
    pub fn within(
        &self,
        key: &str,
        value: f64,
        lo: f64,
        hi: f64,
        open_lo: bool,
    ) -> Result<(), ConfigError> {
        self.finite(key, value)?;
        let above = if open_lo { value > lo } else { value >= lo };
        if above && value <= hi {
            Ok(())
        } else {
            let open = if open_lo { '(' } else { '[' };
            Err(self.invalid(key, format!("must be in {open}{lo}, {hi}], got {value}")))
        }
    }

    /// A range must have finite, ordered ends: `min < max`.
    pub fn range(&self, key: &str, r: &Range) -> Result<(), ConfigError> {
        self.finite(&format!("{key}.min"), r.min)?;
        self.finite(&format!("{key}.max"), r.max)?;
        if r.min < r.max {
            Ok(())
        } else {
            Err(self.invalid(
                key,
                format!(
                    "must have min < max, got min = {} and max = {}",
                    r.min, r.max
                ),
            ))
        }
    }

    /// Tire parameters: friction in (0, 2], positive stiffness.
    pub fn tire(&self, key: &str, t: &TireParams) -> Result<(), ConfigError> {
        self.within(&format!("{key}.mu_f"), t.mu_f, 0.0, 2.0, true)?;
        self.within(&format!("{key}.mu_r"), t.mu_r, 0.0, 2.0, true)?;
        self.positive(&format!("{key}.stiffness_f_n"), t.c_f)?;
        self.positive(&format!("{key}.stiffness_r_n"), t.c_r)
    }
}

/// Parse TOML text into `T`, naming `file` in the error.
pub fn parse_toml<T: DeserializeOwned>(file: &str, text: &str) -> Result<T, ConfigError> {
    toml::from_str(text).map_err(|e| ConfigError::Parse {
        file: file.to_owned(),
        message: e.to_string().trim_end().replace('\n', "\n  "),
    })
}

/// Read a file to a string, naming it in the error.
pub fn read_file(path: &Path) -> Result<String, ConfigError> {
    std::fs::read_to_string(path).map_err(|source| ConfigError::Io {
        file: path.display().to_string(),
        source,
    })
}

/// The vehicle file: chassis parameters and actuator limits.
#[derive(Clone, Copy, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VehicleConfig {
    pub chassis: Vehicle,
    pub limits: ActuatorLimits,
}

impl VehicleConfig {
    /// Parse and validate vehicle TOML text; `file` names it in errors.
    pub fn from_toml(file: &str, text: &str) -> Result<Self, ConfigError> {
        let cfg: Self = parse_toml(file, text)?;
        cfg.validate(file)?;
        Ok(cfg)
    }

    /// Load and validate a vehicle file.
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        Self::from_toml(&path.display().to_string(), &read_file(path)?)
    }

    /// The vehicle shipped in `config/vehicle.toml`.
    pub fn builtin() -> Self {
        Self::from_toml("config/vehicle.toml (built in)", VEHICLE_TOML)
            .expect("the shipped vehicle file is valid (tested)")
    }

    /// Check every value; the error names the first bad key.
    pub fn validate(&self, file: &str) -> Result<(), ConfigError> {
        let v = Validator::new(file);
        let c = &self.chassis;
        v.positive("chassis.mass_kg", c.m)?;
        v.positive("chassis.yaw_inertia_kgm2", c.i_z)?;
        v.positive("chassis.cg_to_front_axle_m", c.a)?;
        v.positive("chassis.cg_to_rear_axle_m", c.b)?;
        v.positive("chassis.cg_height_m", c.h_cg)?;
        v.positive("chassis.wheel_radius_m", c.r_w)?;
        v.positive("chassis.rear_axle_inertia_kgm2", c.i_w)?;
        v.positive("chassis.load_transfer_rate_per_s", c.c)?;
        v.positive("chassis.gravity_mps2", c.g)?;
        let l = &self.limits;
        v.range("limits.steer_rad", &l.delta)?;
        v.range("limits.rear_torque_nm", &l.tau_comb_r)?;
        v.range("limits.front_brake_torque_nm", &l.tau_brake_f)?;
        if l.tau_brake_f.max > 0.0 {
            return Err(v.invalid(
                "limits.front_brake_torque_nm.max",
                format!(
                    "must be ≤ 0 (a brake only decelerates), got {}",
                    l.tau_brake_f.max
                ),
            ));
        }
        for (key, r) in [
            ("limits.steer_rad", &l.delta),
            ("limits.rear_torque_nm", &l.tau_comb_r),
        ] {
            if !r.contains(0.0) {
                return Err(v.invalid(key, "must contain 0 (straight, no torque)"));
            }
        }
        Ok(())
    }
}

impl TireSets {
    /// Parse and validate tire-set TOML text; `file` names it in errors.
    pub fn from_toml(file: &str, text: &str) -> Result<Self, ConfigError> {
        let sets: Self = parse_toml(file, text)?;
        sets.validate(file)?;
        Ok(sets)
    }

    /// Load and validate a tire-set file.
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        Self::from_toml(&path.display().to_string(), &read_file(path)?)
    }

    /// The sets shipped in `config/tires.toml` (the paper's Table I).
    pub fn builtin() -> Self {
        Self::from_toml("config/tires.toml (built in)", TIRES_TOML)
            .expect("the shipped tire file is valid (tested)")
    }

    /// Check every value; the error names the first bad key.
    pub fn validate(&self, file: &str) -> Result<(), ConfigError> {
        let v = Validator::new(file);
        v.tire("nominal", &self.nominal)?;
        for (name, set) in [("analysis", &self.analysis), ("mpc", &self.mpc)] {
            if set.is_empty() {
                return Err(v.invalid(name, "must list at least one sample"));
            }
            for (i, t) in set.iter().enumerate() {
                v.tire(&format!("{name}[{i}]"), t)?;
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn vehicle_err(edit: impl Fn(String) -> String) -> String {
        VehicleConfig::from_toml("bad.toml", &edit(VEHICLE_TOML.to_owned()))
            .unwrap_err()
            .to_string()
    }

    fn tires_err(edit: impl Fn(String) -> String) -> String {
        TireSets::from_toml("bad.toml", &edit(TIRES_TOML.to_owned()))
            .unwrap_err()
            .to_string()
    }

    #[test]
    fn shipped_files_are_valid_and_hold_table_one() {
        let v = VehicleConfig::builtin();
        assert_eq!(v.chassis.m, 1970.0);
        assert!((v.chassis.f_nom_zf() + v.chassis.f_nom_zr() - 1970.0 * 9.81).abs() < 1e-9);
        let t = TireSets::builtin();
        assert_eq!(t.nominal, TireParams::new(1.02, 1.08, 115e3, 280e3));
        assert_eq!(t.analysis.len(), 5);
        assert_eq!(t.mpc.len(), 10);
        assert_eq!(t.analysis[0], TireParams::new(0.70, 0.70, 80e3, 240e3));
        assert_eq!(t.mpc[9], TireParams::new(0.98, 0.98, 115e3, 290e3));
    }

    #[test]
    fn negative_mass_names_file_and_key() {
        let e = vehicle_err(|s| s.replace("mass_kg = 1970.0", "mass_kg = -1.0"));
        assert!(e.contains("bad.toml"), "{e}");
        assert!(e.contains("chassis.mass_kg"), "{e}");
        assert!(e.contains("positive"), "{e}");
    }

    #[test]
    fn non_finite_value_is_refused() {
        let e = vehicle_err(|s| s.replace("cg_height_m = 0.45", "cg_height_m = nan"));
        assert!(
            e.contains("chassis.cg_height_m") && e.contains("finite"),
            "{e}"
        );
        let e = vehicle_err(|s| s.replace("yaw_inertia_kgm2 = 3900.0", "yaw_inertia_kgm2 = inf"));
        assert!(e.contains("chassis.yaw_inertia_kgm2"), "{e}");
    }

    #[test]
    fn unordered_limits_are_refused() {
        let e = vehicle_err(|s| {
            s.replace(
                "steer_rad = { min = -0.5, max = 0.5 }",
                "steer_rad = { min = 0.5, max = -0.5 }",
            )
        });
        assert!(
            e.contains("limits.steer_rad") && e.contains("min < max"),
            "{e}"
        );
    }

    #[test]
    fn positive_front_brake_is_refused() {
        let e = vehicle_err(|s| {
            s.replace(
                "front_brake_torque_nm = { min = -3000.0, max = 0.0 }",
                "front_brake_torque_nm = { min = -3000.0, max = 10.0 }",
            )
        });
        assert!(e.contains("front_brake_torque_nm.max"), "{e}");
    }

    #[test]
    fn unknown_and_missing_keys_are_refused() {
        let e = vehicle_err(|s| s.replace("mass_kg", "mass_lb"));
        assert!(e.contains("bad.toml") && e.contains("mass_lb"), "{e}");
        let e = vehicle_err(|s| s.replace("gravity_mps2 = 9.81\n", ""));
        assert!(e.contains("gravity_mps2"), "{e}");
    }

    #[test]
    fn wrong_type_is_refused() {
        let e = vehicle_err(|s| s.replace("mass_kg = 1970.0", "mass_kg = \"heavy\""));
        assert!(e.contains("bad.toml") && e.contains("mass_kg"), "{e}");
    }

    #[test]
    fn friction_out_of_range_is_refused() {
        let e = tires_err(|s| s.replacen("mu_f = 1.02", "mu_f = 2.5", 1));
        assert!(e.contains("nominal.mu_f") && e.contains("(0, 2]"), "{e}");
        let e = tires_err(|s| s.replacen("mu_r = 0.70", "mu_r = 0.0", 1));
        assert!(e.contains("analysis[0].mu_r"), "{e}");
    }

    #[test]
    fn non_positive_stiffness_is_refused() {
        let e = tires_err(|s| s.replacen("stiffness_r_n = 290e3", "stiffness_r_n = -5.0", 1));
        assert!(
            e.contains("mpc[5].stiffness_r_n") && e.contains("positive"),
            "{e}"
        );
    }

    #[test]
    fn missing_file_is_an_io_error() {
        let e = VehicleConfig::load(Path::new("/nonexistent/vehicle.toml")).unwrap_err();
        assert!(matches!(e, ConfigError::Io { .. }));
        assert!(e.to_string().contains("/nonexistent/vehicle.toml"));
    }
}
