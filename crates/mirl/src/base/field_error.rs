//! The one error every config check returns: which field, what it must be,
//! what it was. Sections check themselves with the helpers below and name
//! their fields relative to themselves; the section above prefixes its own
//! name ([`FieldError::within`]), so `min_delay` becomes
//! `teachers.credit.min_delay` in the message a user reads.

use std::fmt::Debug;

use thiserror::Error;

/// A config value that cannot be used.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
#[error("{field} {expected} (got {got})")]
pub struct FieldError {
    /// The field's dotted path, e.g. `a2c.hidden`.
    pub field: String,
    /// What it must be, e.g. `must be at least 1`.
    pub expected: String,
    /// The value found, as written.
    pub got: String,
}

impl FieldError {
    /// `field` `expected` (got `got`).
    pub fn new(field: impl Into<String>, expected: impl Into<String>, got: impl Debug) -> Self {
        Self { field: field.into(), expected: expected.into(), got: format!("{got:?}") }
    }

    /// The same error, its field inside section `section`.
    pub fn within(mut self, section: &str) -> Self {
        self.field = if self.field.is_empty() {
            section.to_string()
        } else {
            format!("{section}.{}", self.field)
        };
        self
    }
}

/// `Ok` if `value` is finite and above 0.
pub fn positive<T: Into<f64> + Copy + Debug>(field: &str, value: T) -> Result<(), FieldError> {
    let v: f64 = value.into();
    if v > 0.0 && v.is_finite() {
        Ok(())
    } else {
        Err(FieldError::new(field, "must be a positive number", value))
    }
}

/// `Ok` if `value` is finite and at least 0.
pub fn non_negative<T: Into<f64> + Copy + Debug>(field: &str, value: T) -> Result<(), FieldError> {
    let v: f64 = value.into();
    if v >= 0.0 && v.is_finite() {
        Ok(())
    } else {
        Err(FieldError::new(field, "must be a number >= 0", value))
    }
}

/// `Ok` if `value` is in `[0, 1]`.
pub fn probability<T: Into<f64> + Copy + Debug>(field: &str, value: T) -> Result<(), FieldError> {
    if (0.0..=1.0).contains(&value.into()) {
        Ok(())
    } else {
        Err(FieldError::new(field, "must be between 0 and 1", value))
    }
}

/// `Ok` if `value` is at least 1.
pub fn at_least_one(field: &str, value: u64) -> Result<(), FieldError> {
    if value >= 1 { Ok(()) } else { Err(FieldError::new(field, "must be at least 1", value)) }
}

/// `Ok` if seeds `first_seed..first_seed + seeds` all fit in 64 bits.
pub fn seeds_fit(first_seed: u64, seeds: usize) -> Result<(), FieldError> {
    match first_seed.checked_add(seeds as u64) {
        Some(_) => Ok(()),
        None => Err(FieldError::new(
            "first_seed",
            "leaves no room for the seeds after it (first_seed + seeds must fit in 64 bits)",
            first_seed,
        )),
    }
}

/// `Ok` if `list` is not empty.
pub fn not_empty<T: Debug>(field: &str, list: &[T]) -> Result<(), FieldError> {
    if list.is_empty() {
        Err(FieldError::new(field, "must list at least one", list))
    } else {
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn messages_name_the_whole_path() {
        let e = positive("min_delay", -1.0f64).unwrap_err().within("credit").within("teachers");
        assert_eq!(e.to_string(), "teachers.credit.min_delay must be a positive number (got -1.0)");
        assert!(positive("x", f64::NAN).is_err() && positive("x", f32::INFINITY).is_err());
        assert!(non_negative("x", 0.0f32).is_ok() && probability("p", 1.5f64).is_err());
        assert!(at_least_one("n", 0).is_err() && at_least_one("n", 1).is_ok());
    }
}
