//! Friction scenarios: the plant's tire parameters θ as a function of centerline arc length
//! (DESIGN.md §2).
//!
//! A scenario file lists friction patches, each a half-open centerline interval
//! `[s_start_m, s_end_m)` and the plant's θ there; elsewhere the plant has the nominal θ̄. An
//! interval may run past the lap end and wraps (on the oval, `[520, 616.33)` covers
//! `[520, 601.33) ∪ [0, 15)`); its length is at most one lap. Patches may not overlap, so every
//! point has one θ. Edges are steps.

use std::path::Path;

use serde::Deserialize;

use crate::config::{ConfigError, Validator, parse_toml, read_file};
use crate::params::TireParams;

/// The shipped dry scenario, `config/scenarios/dry.toml`.
pub const DRY_TOML: &str = include_str!("../../config/scenarios/dry.toml");
/// The shipped wet scenario, `config/scenarios/wet.toml`.
pub const WET_TOML: &str = include_str!("../../config/scenarios/wet.toml");
/// The shipped scenarios by name, with their TOML text.
pub const BUILTIN: [(&str, &str); 2] = [("dry", DRY_TOML), ("wet", WET_TOML)];

/// A stretch of track with its own tire parameters.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Patch {
    /// Start of the interval, centerline arc length \[m\] (included).
    pub s_start_m: f64,
    /// End of the interval \[m\] (excluded); `s_end_m − s_start_m ≤` one lap, wraps over the lap end.
    pub s_end_m: f64,
    /// The plant's tire parameters on the patch.
    pub theta: TireParams,
}

impl Patch {
    /// Whether centerline arc length `s` \[m\] lies on the patch, on a lap of `lap_length` \[m\].
    pub fn contains(&self, s: f64, lap_length: f64) -> bool {
        (s - self.s_start_m).rem_euclid(lap_length) < self.s_end_m - self.s_start_m
    }
}

/// A friction map over the lap.
#[derive(Clone, Debug, PartialEq)]
pub struct Scenario {
    /// Name, as written in the file.
    pub name: String,
    /// Non-overlapping patches.
    pub patches: Vec<Patch>,
}

/// The file layout: patch keys carry their units, θ keys as in `config/tires.toml`.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct ScenarioFile {
    name: String,
    #[serde(default)]
    patches: Vec<PatchFile>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct PatchFile {
    s_start_m: f64,
    s_end_m: f64,
    mu_f: f64,
    mu_r: f64,
    stiffness_f_n: f64,
    stiffness_r_n: f64,
}

impl Scenario {
    /// Parse and validate scenario TOML text for a lap of `lap_length` \[m\]; `file` names it in
    /// errors.
    pub fn from_toml(file: &str, text: &str, lap_length: f64) -> Result<Self, ConfigError> {
        let raw: ScenarioFile = parse_toml(file, text)?;
        let scenario = Self {
            name: raw.name,
            patches: raw
                .patches
                .into_iter()
                .map(|p| Patch {
                    s_start_m: p.s_start_m,
                    s_end_m: p.s_end_m,
                    theta: TireParams::new(p.mu_f, p.mu_r, p.stiffness_f_n, p.stiffness_r_n),
                })
                .collect(),
        };
        scenario.validate(file, lap_length)?;
        Ok(scenario)
    }

    /// Load and validate a scenario file for a lap of `lap_length` \[m\].
    pub fn load(path: &Path, lap_length: f64) -> Result<Self, ConfigError> {
        Self::from_toml(&path.display().to_string(), &read_file(path)?, lap_length)
    }

    /// A shipped scenario by name (`dry`, `wet`), validated for a lap of `lap_length` \[m\].
    pub fn builtin(name: &str, lap_length: f64) -> Option<Result<Self, ConfigError>> {
        BUILTIN.iter().find(|(n, _)| *n == name).map(|(n, text)| {
            Self::from_toml(
                &format!("config/scenarios/{n}.toml (built in)"),
                text,
                lap_length,
            )
        })
    }

    /// The names of the shipped scenarios.
    pub fn builtin_names() -> [&'static str; 2] {
        BUILTIN.map(|(n, _)| n)
    }

    /// A shipped scenario if `name_or_path` is one's name, otherwise the file at that path.
    pub fn resolve(name_or_path: &str, lap_length: f64) -> Result<Self, ConfigError> {
        if let Some(s) = Self::builtin(name_or_path, lap_length) {
            return s;
        }
        let path = Path::new(name_or_path);
        if path.exists() {
            return Self::load(path, lap_length);
        }
        Err(Validator::new(name_or_path).invalid(
            "scenario",
            format!(
                "is neither a shipped scenario ({}) nor an existing file",
                Self::builtin_names().join(", ")
            ),
        ))
    }

    /// Check every value; the error names the first bad key.
    pub fn validate(&self, file: &str, lap_length: f64) -> Result<(), ConfigError> {
        let v = Validator::new(file);
        if self.name.trim().is_empty() {
            return Err(v.invalid("name", "must not be empty"));
        }
        v.positive("(lap length)", lap_length)?;
        for (i, p) in self.patches.iter().enumerate() {
            let key = format!("patches[{i}]");
            v.finite(&format!("{key}.s_start_m"), p.s_start_m)?;
            v.finite(&format!("{key}.s_end_m"), p.s_end_m)?;
            if p.s_end_m <= p.s_start_m {
                return Err(v.invalid(
                    &format!("{key}.s_end_m"),
                    format!(
                        "must be greater than s_start_m = {}, got {}",
                        p.s_start_m, p.s_end_m
                    ),
                ));
            }
            if p.s_end_m - p.s_start_m > lap_length {
                return Err(v.invalid(
                    &format!("{key}.s_end_m"),
                    format!(
                        "makes the patch {} m long, more than the lap ({lap_length} m)",
                        p.s_end_m - p.s_start_m
                    ),
                ));
            }
            v.tire(&key, &p.theta)?;
            for (j, q) in self.patches[..i].iter().enumerate() {
                // Two half-open arcs on the circle meet iff one starts inside the other.
                if p.contains(q.s_start_m, lap_length) || q.contains(p.s_start_m, lap_length) {
                    return Err(v.invalid(&key, format!("overlaps patches[{j}]")));
                }
            }
        }
        Ok(())
    }

    /// The same scenario with every patch's friction `μ_f, μ_r` multiplied by `scale` [-]
    /// (stiffnesses kept): how an experiment perturbs a wet patch between runs. The result is
    /// validated, so a scale that takes a μ out of its range is an error naming the patch.
    pub fn with_patch_mu_scale(&self, scale: f64, lap_length: f64) -> Result<Self, ConfigError> {
        let v = Validator::new(&self.name);
        v.positive("(patch μ scale)", scale)?;
        let mut out = self.clone();
        for p in &mut out.patches {
            p.theta.mu_f *= scale;
            p.theta.mu_r *= scale;
        }
        out.validate(&self.name, lap_length)?;
        Ok(out)
    }

    /// The plant's θ at centerline arc length `s_centerline` \[m\] (any value; wrapped on a lap
    /// of `lap_length` \[m\]): the patch's θ on a patch, `nominal` elsewhere. Does not allocate.
    pub fn theta_at(&self, s_centerline: f64, nominal: &TireParams, lap_length: f64) -> TireParams {
        self.patches
            .iter()
            .find(|p| p.contains(s_centerline, lap_length))
            .map_or(*nominal, |p| p.theta)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::params::TireSets;
    use crate::track::OVAL_LAP_M;

    fn err(text: &str) -> String {
        Scenario::from_toml("bad.toml", text, OVAL_LAP_M)
            .unwrap_err()
            .to_string()
    }

    #[test]
    fn shipped_scenarios_load() {
        let dry = Scenario::builtin("dry", OVAL_LAP_M).unwrap().unwrap();
        assert_eq!(dry.name, "dry");
        assert!(dry.patches.is_empty());
        let wet = Scenario::resolve("wet", OVAL_LAP_M).unwrap();
        assert_eq!(wet.patches.len(), 1);
        assert_eq!(
            wet.patches[0].theta,
            TireParams::new(0.75, 0.75, 95e3, 250e3)
        );
    }

    #[test]
    fn wet_patch_covers_turn_two_exit_and_wraps() {
        let wet = Scenario::resolve("wet", OVAL_LAP_M).unwrap();
        let nominal = TireSets::builtin().nominal;
        let on = wet.patches[0].theta;
        for s in [
            520.0,
            530.0,
            600.0,
            601.3,
            0.0,
            5.0,
            15.0,
            5.0 + OVAL_LAP_M,
            530.0 - OVAL_LAP_M,
        ] {
            assert_eq!(wet.theta_at(s, &nominal, OVAL_LAP_M), on, "s = {s}");
        }
        for s in [519.9, 15.1, 300.0, 100.0, 15.1 + 2.0 * OVAL_LAP_M] {
            assert_eq!(wet.theta_at(s, &nominal, OVAL_LAP_M), nominal, "s = {s}");
        }
        let dry = Scenario::resolve("dry", OVAL_LAP_M).unwrap();
        assert_eq!(dry.theta_at(530.0, &nominal, OVAL_LAP_M), nominal);
    }

    #[test]
    fn bad_patches_name_the_key() {
        let base = WET_TOML.to_owned();
        let e = err(&base.replace("s_end_m = 616.33", "s_end_m = 500.0"));
        assert!(
            e.contains("bad.toml") && e.contains("patches[0].s_end_m"),
            "{e}"
        );
        let e = err(&base.replace("s_end_m = 616.33", "s_end_m = 1200.0"));
        assert!(e.contains("patches[0].s_end_m") && e.contains("lap"), "{e}");
        let e = err(&base.replace("s_start_m = 520.0", "s_start_m = nan"));
        assert!(
            e.contains("patches[0].s_start_m") && e.contains("finite"),
            "{e}"
        );
        let e = err(&base.replace("mu_r = 0.75", "mu_r = 3.0"));
        assert!(e.contains("patches[0].mu_r"), "{e}");
        let e = err(&base.replace("stiffness_f_n = 95e3", "stiffness_f_n = -1.0"));
        assert!(e.contains("patches[0].stiffness_f_n"), "{e}");
        let e = err(&base.replace("mu_f", "mu_front"));
        assert!(e.contains("bad.toml") && e.contains("mu_front"), "{e}");
        let e = err(&base.replace("name = \"wet\"", "name = \" \""));
        assert!(e.contains("`name`"), "{e}");
    }

    #[test]
    fn overlapping_patches_are_refused() {
        let second = "\n[[patches]]\ns_start_m = 10.0\ns_end_m = 20.0\nmu_f = 0.5\nmu_r = 0.5\n\
                      stiffness_f_n = 9e4\nstiffness_r_n = 2e5\n";
        let e = err(&format!("{WET_TOML}{second}"));
        assert!(
            e.contains("patches[1]") && e.contains("overlaps patches[0]"),
            "{e}"
        );
        let ok = second.replace("10.0", "15.5").replace("20.0", "30.0");
        let s = Scenario::from_toml("ok.toml", &format!("{WET_TOML}{ok}"), OVAL_LAP_M).unwrap();
        assert_eq!(s.patches.len(), 2);
    }

    #[test]
    fn patch_mu_scale_changes_only_the_patches_friction() {
        let wet = Scenario::resolve("wet", OVAL_LAP_M).unwrap();
        let scaled = wet.with_patch_mu_scale(0.72 / 0.75, OVAL_LAP_M).unwrap();
        let (a, b) = (wet.patches[0], scaled.patches[0]);
        assert!((b.theta.mu_f - 0.72).abs() < 1e-12 && (b.theta.mu_r - 0.72).abs() < 1e-12);
        assert_eq!((b.theta.c_f, b.theta.c_r), (a.theta.c_f, a.theta.c_r));
        assert_eq!((b.s_start_m, b.s_end_m), (a.s_start_m, a.s_end_m));
        let dry = Scenario::resolve("dry", OVAL_LAP_M).unwrap();
        assert_eq!(dry.with_patch_mu_scale(1.04, OVAL_LAP_M).unwrap(), dry);
        let e = wet
            .with_patch_mu_scale(3.0, OVAL_LAP_M)
            .unwrap_err()
            .to_string();
        assert!(e.contains("patches[0].mu_f"), "{e}");
        let e = wet
            .with_patch_mu_scale(f64::NAN, OVAL_LAP_M)
            .unwrap_err()
            .to_string();
        assert!(e.contains("μ scale"), "{e}");
    }

    #[test]
    fn unknown_name_lists_the_shipped_ones() {
        let e = Scenario::resolve("puddle", OVAL_LAP_M)
            .unwrap_err()
            .to_string();
        assert!(e.contains("puddle") && e.contains("dry, wet"), "{e}");
    }

    #[test]
    fn a_file_path_is_loaded() {
        let dir = std::env::temp_dir().join(format!("ramp-scenario-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let file = dir.join("puddle.toml");
        let text = "name = \"puddle\"\n[[patches]]\ns_start_m = 100.0\ns_end_m = 110.0\n\
                    mu_f = 0.4\nmu_r = 0.4\nstiffness_f_n = 6e4\nstiffness_r_n = 1.5e5\n";
        std::fs::write(&file, text).unwrap();
        let s = Scenario::resolve(file.to_str().unwrap(), OVAL_LAP_M).unwrap();
        std::fs::remove_dir_all(&dir).unwrap();
        assert_eq!(s.name, "puddle");
        let nominal = TireSets::builtin().nominal;
        assert_eq!(s.theta_at(105.0, &nominal, OVAL_LAP_M).mu_f, 0.4);
        assert_eq!(s.theta_at(110.0, &nominal, OVAL_LAP_M), nominal);
    }
}
