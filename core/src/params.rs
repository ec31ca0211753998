//! Typed parameter errors shared by every configuration struct: each names the parameter, the
//! value it got, and what it must be.

/// A parameter outside its domain.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("invalid {name} = {value}: {expected}")]
pub struct InvalidParameter {
    /// The parameter's name as the command line spells it (without dashes).
    pub name: &'static str,
    /// The rejected value, as text.
    pub value: String,
    /// What the parameter must be.
    pub expected: &'static str,
}

impl InvalidParameter {
    pub fn new(name: &'static str, value: impl ToString, expected: &'static str) -> Self {
        InvalidParameter {
            name,
            value: value.to_string(),
            expected,
        }
    }
}

/// `Ok` if `value` is finite and in `[lo, hi]`.
pub fn check_range(
    name: &'static str,
    value: f64,
    lo: f64,
    hi: f64,
    expected: &'static str,
) -> Result<(), InvalidParameter> {
    if value.is_finite() && value >= lo && value <= hi {
        Ok(())
    } else {
        Err(InvalidParameter::new(name, value, expected))
    }
}
