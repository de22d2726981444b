//! The error of a process's settings, shared by the bridges: `Copy + Eq` with no heap data,
//! so it can be returned from anywhere (STYLE.md §8), and the checks every settings struct
//! uses.

use core::fmt;

/// A setting that cannot be used: which field, and what is wrong with it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct SettingsError {
    /// The field, as spelled in its settings struct.
    pub field: &'static str,
    /// What is wrong with it.
    pub problem: &'static str,
}

impl fmt::Display for SettingsError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "setting `{}` {}", self.field, self.problem)
    }
}

impl core::error::Error for SettingsError {}

/// `value` must be finite and positive.
pub fn positive(field: &'static str, value: f64) -> Result<(), SettingsError> {
    if value.is_finite() && value > 0.0 {
        Ok(())
    } else {
        Err(SettingsError {
            field,
            problem: "must be finite and positive",
        })
    }
}

/// `value` must be finite and non-negative.
pub fn non_negative(field: &'static str, value: f64) -> Result<(), SettingsError> {
    if value.is_finite() && value >= 0.0 {
        Ok(())
    } else {
        Err(SettingsError {
            field,
            problem: "must be finite and non-negative",
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn checks_name_the_field() {
        assert!(positive("a", 1.0).is_ok());
        assert_eq!(positive("a", 0.0).unwrap_err().field, "a");
        assert!(positive("a", f64::NAN).is_err());
        assert!(non_negative("b", 0.0).is_ok());
        let e = non_negative("b", -1.0).unwrap_err();
        assert_eq!(e.to_string(), "setting `b` must be finite and non-negative");
    }
}
