//! What can go wrong, as a plan: controller faults ([`ControllerFaults`]: drops, bursts,
//! stalls, a kill) and INS faults ([`InsFault`]), each window starting [`At`] a time or a
//! centerline position. TOML-able and validated ([`FaultPlan::from_toml`]).

use serde::{Deserialize, Serialize};

/// Where a fault window starts: at `t_s` \[s\], at the first crossing of the centerline
/// position `s_m` [m, in `[0, L)`], or (both given) at the first crossing of `s_m` at or after
/// `t_s`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct At {
    /// Time \[s\] from the run's start (simulated time in the lock-step runner; in a process,
    /// since its first input).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub t_s: Option<f64>,
    /// Centerline arc length \[m\] (taken modulo the lap).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub s_m: Option<f64>,
}

impl At {
    /// At time `t_s` \[s\].
    pub fn time(t_s: f64) -> Self {
        Self {
            t_s: Some(t_s),
            s_m: None,
        }
    }

    /// At the first crossing of centerline position `s_m` \[m\] at or after `t_s` \[s\].
    pub fn position_after(s_m: f64, t_s: f64) -> Self {
        Self {
            t_s: Some(t_s),
            s_m: Some(s_m),
        }
    }

    fn validate(&self, what: &'static str) -> Result<(), FaultError> {
        if self.t_s.is_none() && self.s_m.is_none() {
            return Err(FaultError::new(what, "needs `t_s`, `s_m` or both"));
        }
        if let Some(t) = self.t_s {
            non_negative(what, "t_s", t)?;
        }
        if let Some(s) = self.s_m {
            non_negative(what, "s_m", s)?;
        }
        Ok(())
    }
}

/// A window of missing plans: every controller tick in `[start, start + duration_s)` is lost.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Burst {
    /// Its start.
    pub at: At,
    /// Length \[s\].
    pub duration_s: f64,
}

/// One stalled tick: the first tick at or after `at` delivers its plan `delay_ms` \[ms\] later
/// than normal; the controller runs no other tick meanwhile.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Stall {
    /// When: the first tick at or after it is the stalled one.
    pub at: At,
    /// Extra delay \[ms\].
    pub delay_ms: f64,
}

/// The controller killed at `at`; restarted `restart_after_s` \[s\] later if given (cold: the
/// warm start is forgotten and primed again on the first valid state).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Kill {
    /// When the controller dies.
    pub at: At,
    /// Dead time before the cold restart \[s\]; none: dead for good.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub restart_after_s: Option<f64>,
}

/// Faults of the controller's ticks.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ControllerFaults {
    /// Drop every k-th tick (0: none).
    pub drop_every: u32,
    /// Drop each tick with this probability, in `[0, 1]` (seeded by [`FaultPlan::seed`]).
    pub drop_probability: f64,
    /// Windows of dropped ticks.
    pub bursts: Vec<Burst>,
    /// Single late ticks.
    pub stalls: Vec<Stall>,
    /// A kill, with an optional restart.
    pub kill: Option<Kill>,
}

/// What happens to the INS samples of an [`InsFault`] window.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", deny_unknown_fields)]
pub enum InsFaultKind {
    /// No sample reaches the estimator.
    Dropout,
    /// One float field per sample is NaN, the fields in turn.
    Nan,
    /// Every field of the sample (header and flags included) is random bits.
    Garbage,
    /// The position is offset by `offset_m` \[m\] along x and y each.
    Jump {
        /// Offset \[m\].
        offset_m: f64,
    },
    /// The sample carries the stamp `back_ms` \[ms\] before the newest stamp delivered before
    /// the window (a replayed old sample).
    OutOfOrder {
        /// How far back \[ms\].
        back_ms: f64,
    },
}

impl InsFaultKind {
    /// A short name for tables.
    pub fn label(&self) -> &'static str {
        match self {
            Self::Dropout => "dropout",
            Self::Nan => "NaN fields",
            Self::Garbage => "garbage",
            Self::Jump { .. } => "position jump",
            Self::OutOfOrder { .. } => "out-of-order",
        }
    }
}

/// A window of faulty INS samples.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct InsFault {
    /// What happens to the samples.
    pub kind: InsFaultKind,
    /// Its start.
    pub at: At,
    /// Length \[s\].
    pub duration_s: f64,
}

/// Every fault of a run. The default is no fault at all (the runner's normal path).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FaultPlan {
    /// Seed of the random drops and of the garbage.
    pub seed: u64,
    /// Faults of the controller's ticks (the controller process applies these).
    pub controller: ControllerFaults,
    /// Faults of the INS samples (the estimator bridge applies these).
    pub estimator: Vec<InsFault>,
}

/// A bad fault specification: which field, and what is wrong.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[error("fault plan: {what}: {problem}")]
pub struct FaultError {
    /// The field, as a TOML path (`controller.drop_probability`), or `toml` for a parse error.
    pub what: String,
    /// What is wrong with it.
    pub problem: String,
}

impl FaultError {
    pub(crate) fn new(what: impl Into<String>, problem: impl Into<String>) -> Self {
        Self {
            what: what.into(),
            problem: problem.into(),
        }
    }
}

/// A fault file that cannot be used: which file, and why.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum LoadError {
    /// It cannot be read.
    #[error("{path}: cannot read the fault plan: {problem}")]
    Read {
        /// The file.
        path: String,
        /// The I/O error.
        problem: String,
    },
    /// It is not a valid plan.
    #[error("{path}: {error}")]
    Plan {
        /// The file.
        path: String,
        /// The first bad field.
        error: FaultError,
    },
}

fn non_negative(what: &str, field: &str, v: f64) -> Result<(), FaultError> {
    if v.is_finite() && v >= 0.0 {
        Ok(())
    } else {
        Err(FaultError::new(
            format!("{what}.{field}"),
            format!("must be finite and >= 0, got {v}"),
        ))
    }
}

impl FaultPlan {
    /// No faults.
    pub fn none() -> Self {
        Self::default()
    }

    /// The controller's part alone (same seed): what the controller process injects.
    pub fn controller_part(&self) -> Self {
        Self {
            seed: self.seed,
            controller: self.controller.clone(),
            estimator: Vec::new(),
        }
    }

    /// The estimator's part alone (same seed): what the estimator bridge injects.
    pub fn estimator_part(&self) -> Self {
        Self {
            seed: self.seed,
            controller: ControllerFaults::default(),
            estimator: self.estimator.clone(),
        }
    }

    /// Whether any fault is configured.
    pub fn is_empty(&self) -> bool {
        let c = &self.controller;
        c.drop_every == 0
            && c.drop_probability == 0.0
            && c.bursts.is_empty()
            && c.stalls.is_empty()
            && c.kill.is_none()
            && self.estimator.is_empty()
    }

    /// Parse and validate a TOML fault plan.
    ///
    /// # Errors
    ///
    /// The TOML error, or the first bad field ([`FaultPlan::validate`]).
    pub fn from_toml(text: &str) -> Result<Self, FaultError> {
        let plan: Self =
            toml::from_str(text).map_err(|e| FaultError::new("toml", e.to_string()))?;
        plan.validate()?;
        Ok(plan)
    }

    /// Read, parse and validate the TOML fault plan in `path` (a process's `--faults FILE`).
    ///
    /// # Errors
    ///
    /// The file that cannot be read, or the file and its first bad field.
    pub fn load(path: &std::path::Path) -> Result<Self, LoadError> {
        let text = std::fs::read_to_string(path).map_err(|e| LoadError::Read {
            path: path.display().to_string(),
            problem: e.to_string(),
        })?;
        Self::from_toml(&text).map_err(|e| LoadError::Plan {
            path: path.display().to_string(),
            error: e,
        })
    }

    /// Checks every field: probabilities in `[0, 1]`, times, lengths and delays finite and
    /// non-negative, every window with a start.
    ///
    /// # Errors
    ///
    /// The first bad field.
    pub fn validate(&self) -> Result<(), FaultError> {
        let c = &self.controller;
        let p = c.drop_probability;
        if !(p.is_finite() && (0.0..=1.0).contains(&p)) {
            return Err(FaultError::new(
                "controller.drop_probability",
                format!("must be in [0, 1], got {p}"),
            ));
        }
        for b in &c.bursts {
            b.at.validate("controller.bursts.at")?;
            non_negative("controller.bursts", "duration_s", b.duration_s)?;
        }
        for s in &c.stalls {
            s.at.validate("controller.stalls.at")?;
            non_negative("controller.stalls", "delay_ms", s.delay_ms)?;
        }
        if let Some(k) = &c.kill {
            k.at.validate("controller.kill.at")?;
            if let Some(r) = k.restart_after_s {
                non_negative("controller.kill", "restart_after_s", r)?;
            }
        }
        for f in &self.estimator {
            f.at.validate("estimator.at")?;
            non_negative("estimator", "duration_s", f.duration_s)?;
            match f.kind {
                InsFaultKind::Jump { offset_m } if !offset_m.is_finite() => {
                    return Err(FaultError::new(
                        "estimator.kind.jump.offset_m",
                        format!("must be finite, got {offset_m}"),
                    ));
                }
                InsFaultKind::OutOfOrder { back_ms } => {
                    non_negative("estimator.kind.out_of_order", "back_ms", back_ms)?;
                }
                _ => {}
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bad_specs_are_clear_errors() {
        let mut p = FaultPlan::none();
        p.controller.drop_probability = 1.5;
        let e = p.validate().unwrap_err();
        assert_eq!(e.what, "controller.drop_probability");
        p.controller.drop_probability = f64::NAN;
        assert!(p.validate().is_err());
        p.controller.drop_probability = 0.3;
        p.controller.bursts.push(Burst {
            at: At::time(1.0),
            duration_s: -0.3,
        });
        assert_eq!(
            p.validate().unwrap_err().what,
            "controller.bursts.duration_s"
        );
        p.controller.bursts[0].duration_s = 0.3;
        p.controller.bursts[0].at = At::default();
        assert!(p.validate().unwrap_err().problem.contains("t_s"));
        let e = FaultPlan::from_toml("[controller]\ndrop_probabilty = 0.3\n").unwrap_err();
        assert_eq!(e.what, "toml");
    }

    #[test]
    fn a_bad_file_names_itself_and_the_field() {
        let dir = std::env::temp_dir().join(format!("ramp-faults-load-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("bad.toml");
        std::fs::write(&path, "[controller]\ndrop_probability = 1.5\n").unwrap();
        let e = FaultPlan::load(&path).unwrap_err().to_string();
        assert!(
            e.contains("bad.toml") && e.contains("controller.drop_probability"),
            "{e}"
        );
        let e = FaultPlan::load(&dir.join("missing.toml"))
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("missing.toml") && e.contains("cannot read"),
            "{e}"
        );
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn the_example_of_the_processes_section_parses() {
        let doc = include_str!("../../docs/faults.md");
        let section = doc
            .find("## Faults inside the processes")
            .expect("the section");
        let doc = &doc[section..];
        let start = doc.find("```toml\n").expect("a TOML block") + 8;
        let len = doc[start..].find("```").expect("its end");
        let p = FaultPlan::from_toml(&doc[start..start + len]).unwrap();
        assert_eq!(p.controller.stalls[0].delay_ms, 200.0);
        assert_eq!(p.estimator_part().estimator.len(), 2);
        assert!(p.estimator_part().controller.stalls.is_empty());
        assert!(p.controller_part().estimator.is_empty());
    }

    #[test]
    fn toml_round_trips() {
        let text = r#"
            seed = 7
            [controller]
            drop_probability = 0.3
            bursts = [{ at = { s_m = 427.0 }, duration_s = 0.3 }]
            kill = { at = { t_s = 12.0 }, restart_after_s = 1.0 }
            [[estimator]]
            kind = "nan"
            at = { t_s = 5.0 }
            duration_s = 0.5
            [[estimator]]
            kind = { jump = { offset_m = 5.0 } }
            at = { t_s = 6.0 }
            duration_s = 0.1
        "#;
        let p = FaultPlan::from_toml(text).unwrap();
        assert_eq!(p.seed, 7);
        assert_eq!(p.controller.bursts[0].at.s_m, Some(427.0));
        assert_eq!(p.estimator[1].kind, InsFaultKind::Jump { offset_m: 5.0 });
        let back = FaultPlan::from_toml(&toml::to_string(&p).unwrap()).unwrap();
        assert_eq!(back, p);
    }

    #[test]
    fn the_example_in_the_docs_parses() {
        let doc = include_str!("../../docs/faults.md");
        let start = doc.find("```toml\n").expect("a TOML block") + 8;
        let len = doc[start..].find("```").expect("its end");
        let p = FaultPlan::from_toml(&doc[start..start + len]).unwrap();
        assert_eq!(p.controller.drop_every, 3);
        assert_eq!(p.estimator[0].kind, InsFaultKind::Nan);
        assert_eq!(p.controller.kill.and_then(|k| k.restart_after_s), Some(1.0));
    }
}
