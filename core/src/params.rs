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
            value: compact_number(value.to_string()),
            expected,
        }
    }
}

/// A number printed in full that runs to many digits (`1e308` is 309 of them) in scientific
/// notation instead; any other text unchanged.
fn compact_number(text: String) -> String {
    const LONGEST: usize = 24;
    match text.parse::<f64>() {
        Ok(number) if text.len() > LONGEST => format!("{number:e}"),
        _ => text,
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

/// Worker threads a process may start per available core: more only adds start-up cost and
/// contention (the results never depend on the thread count).
pub const MAX_THREADS_PER_CORE: usize = 4;

/// The most worker threads a process may ask for here: [`MAX_THREADS_PER_CORE`] times the
/// available cores.
pub fn max_threads() -> usize {
    let cores = std::thread::available_parallelism().map_or(1, usize::from);
    MAX_THREADS_PER_CORE * cores
}

/// `Ok` if `threads` (0 meaning "all cores") is at most [`max_threads`].
pub fn check_threads(threads: usize) -> Result<(), InvalidParameter> {
    if threads <= max_threads() {
        Ok(())
    } else {
        Err(InvalidParameter::new(
            "threads",
            threads,
            "at most 4 threads per available core (0: all cores)",
        ))
    }
}
