//! The tolerance model: independent isotropic Gaussians on every vertex and on the centre of
//! mass, each given by a standard deviation, either absolute (part units) or as a fraction of
//! the part's `R_max` (model notes, "Tolerance").
//!
//! The defaults are the model notes' reading of the paper's "0.2 : 0.7" ratio:
//! sigma_v = 0.02 R_max and sigma_c = 0.07 R_max.
//!
//! ```
//! use grasp_core::tolerance::{Sigma, ToleranceSpec};
//! let spec = ToleranceSpec { vertex_sigma: Sigma::Absolute(0.5), ..ToleranceSpec::default() };
//! let sigmas = spec.resolve(100.0);
//! assert_eq!((sigmas.vertex, sigmas.com), (0.5, 7.000000000000001));
//! ```

use serde::{Deserialize, Serialize};

/// Largest accepted relative standard deviation. At sigma = R_max almost no draw is a simple
/// polygon any more; beyond it the numbers mean nothing.
pub const MAX_RELATIVE_SIGMA: f64 = 1.0;

/// One standard deviation. In JSON: `{"fraction_of_r_max": 0.02}` or `{"absolute": 0.4}`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", deny_unknown_fields)]
pub enum Sigma {
    /// A fraction of the nominal part's R_max.
    FractionOfRMax(f64),
    /// A length in part units.
    Absolute(f64),
}

impl Sigma {
    /// The standard deviation in part units for a part of the given R_max.
    pub fn resolve(self, r_max: f64) -> f64 {
        match self {
            Sigma::FractionOfRMax(f) => f * r_max,
            Sigma::Absolute(a) => a,
        }
    }

    fn validate(self, field: &'static str) -> Result<(), InvalidTolerance> {
        let value = match self {
            Sigma::FractionOfRMax(f) | Sigma::Absolute(f) => f,
        };
        if !value.is_finite() || value < 0.0 {
            return Err(InvalidTolerance::NotANonNegativeNumber { field, value });
        }
        if let Sigma::FractionOfRMax(f) = self
            && f > MAX_RELATIVE_SIGMA
        {
            return Err(InvalidTolerance::FractionTooLarge {
                field,
                value: f,
                max: MAX_RELATIVE_SIGMA,
            });
        }
        Ok(())
    }
}

/// The tolerance of a part: one sigma for every vertex, one for the COM.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ToleranceSpec {
    pub vertex_sigma: Sigma,
    pub com_sigma: Sigma,
}

impl Default for ToleranceSpec {
    fn default() -> Self {
        ToleranceSpec {
            vertex_sigma: Sigma::FractionOfRMax(0.02),
            com_sigma: Sigma::FractionOfRMax(0.07),
        }
    }
}

/// Resolved standard deviations in part units.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sigmas {
    pub vertex: f64,
    pub com: f64,
}

impl ToleranceSpec {
    pub fn validate(&self) -> Result<(), InvalidTolerance> {
        self.vertex_sigma.validate("vertex_sigma")?;
        self.com_sigma.validate("com_sigma")
    }

    /// [`ToleranceSpec::validate`], and absolute sigmas no larger than
    /// [`MAX_RELATIVE_SIGMA`] R_max of the part they apply to (a larger one would turn every
    /// draw into an invalid outline).
    pub fn validate_for(&self, r_max: f64) -> Result<(), InvalidTolerance> {
        self.validate()?;
        for (field, sigma) in [
            ("vertex_sigma", self.vertex_sigma),
            ("com_sigma", self.com_sigma),
        ] {
            if let Sigma::Absolute(value) = sigma
                && value > MAX_RELATIVE_SIGMA * r_max
            {
                return Err(InvalidTolerance::AbsoluteTooLarge {
                    field,
                    value,
                    max: MAX_RELATIVE_SIGMA * r_max,
                });
            }
        }
        Ok(())
    }

    pub fn resolve(&self, r_max: f64) -> Sigmas {
        Sigmas {
            vertex: self.vertex_sigma.resolve(r_max),
            com: self.com_sigma.resolve(r_max),
        }
    }
}

/// A tolerance that cannot be used.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum InvalidTolerance {
    #[error("{field} must be a finite number >= 0, got {value}")]
    NotANonNegativeNumber { field: &'static str, value: f64 },
    #[error("{field} = {value} R_max is larger than the limit of {max} R_max")]
    FractionTooLarge {
        field: &'static str,
        value: f64,
        max: f64,
    },
    #[error(
        "{field} = {value:e} part units is larger than the limit of R_max = {max:e} part units"
    )]
    AbsoluteTooLarge {
        field: &'static str,
        value: f64,
        max: f64,
    },
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn json_forms() {
        let t: ToleranceSpec = serde_json::from_str(
            r#"{"vertex_sigma": {"absolute": 0.4}, "com_sigma": {"fraction_of_r_max": 0.1}}"#,
        )
        .expect("parses");
        assert_eq!(t.vertex_sigma, Sigma::Absolute(0.4));
        assert_eq!(t.com_sigma, Sigma::FractionOfRMax(0.1));
        assert!(serde_json::from_str::<ToleranceSpec>(r#"{"vertex_sigma": 0.4}"#).is_err());
    }

    #[test]
    fn validation() {
        let bad = ToleranceSpec {
            vertex_sigma: Sigma::Absolute(-1.0),
            ..ToleranceSpec::default()
        };
        assert_eq!(
            bad.validate(),
            Err(InvalidTolerance::NotANonNegativeNumber {
                field: "vertex_sigma",
                value: -1.0
            })
        );
        let bad = ToleranceSpec {
            com_sigma: Sigma::FractionOfRMax(2.0),
            ..ToleranceSpec::default()
        };
        assert!(matches!(
            bad.validate(),
            Err(InvalidTolerance::FractionTooLarge {
                field: "com_sigma",
                ..
            })
        ));
        assert_eq!(ToleranceSpec::default().validate(), Ok(()));
        let huge = ToleranceSpec {
            vertex_sigma: Sigma::Absolute(1e300),
            ..ToleranceSpec::default()
        };
        assert_eq!(huge.validate(), Ok(()));
        assert!(matches!(
            huge.validate_for(40.0),
            Err(InvalidTolerance::AbsoluteTooLarge { field: "vertex_sigma", max, .. }) if max == 40.0
        ));
        assert_eq!(
            ToleranceSpec {
                com_sigma: Sigma::Absolute(40.0),
                ..ToleranceSpec::default()
            }
            .validate_for(40.0),
            Ok(())
        );
    }
}
