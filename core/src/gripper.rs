//! The parallel-jaw gripper: jaw width and friction coefficient.
//!
//! ```
//! use grasp_core::gripper::{GripperConfig, JawWidth};
//! let gripper = GripperConfig::default();                 // w = 0.25 D_max, mu = 0.7
//! assert_eq!(gripper.jaw_width.resolve(80.0), 20.0);
//! assert!((gripper.friction_half_angle() - 0.7f64.atan()).abs() < 1e-15);
//! assert!(GripperConfig { jaw_width: JawWidth::Absolute(0.0), ..gripper }.validate().is_err());
//! ```

use serde::{Deserialize, Serialize};

use crate::params::{InvalidParameter, check_range};
use crate::part::MAX_COORDINATE;

/// Width of each jaw face. In JSON: `{"fraction_of_d_max": 0.25}` or `{"absolute": 20.0}`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", deny_unknown_fields)]
pub enum JawWidth {
    /// A fraction of the part's D_max.
    FractionOfDMax(f64),
    /// A length in part units.
    Absolute(f64),
}

impl JawWidth {
    pub fn resolve(self, d_max: f64) -> f64 {
        match self {
            JawWidth::FractionOfDMax(f) => f * d_max,
            JawWidth::Absolute(a) => a,
        }
    }
}

/// The gripper of a job.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GripperConfig {
    pub jaw_width: JawWidth,
    /// Coulomb friction coefficient mu between jaws and part (a conservative estimate).
    pub mu: f64,
}

/// The default jaw width, a fraction of D_max.
pub const DEFAULT_JAW_WIDTH_FRACTION: f64 = 0.25;

impl Default for GripperConfig {
    /// The paper's defaults: w = 0.25 D_max, mu = 0.7.
    fn default() -> Self {
        GripperConfig {
            jaw_width: JawWidth::FractionOfDMax(DEFAULT_JAW_WIDTH_FRACTION),
            mu: 0.7,
        }
    }
}

impl GripperConfig {
    pub fn validate(&self) -> Result<(), InvalidParameter> {
        match self.jaw_width {
            JawWidth::FractionOfDMax(f) => check_range(
                "jaw-width",
                f,
                f64::MIN_POSITIVE,
                10.0,
                "the jaw width is a fraction of D_max in (0, 10]",
            )?,
            JawWidth::Absolute(a) => check_range(
                "jaw-width-abs",
                a,
                f64::MIN_POSITIVE,
                MAX_COORDINATE,
                "the jaw width must be a length > 0",
            )?,
        }
        check_range(
            "mu",
            self.mu,
            0.0,
            1e3,
            "the friction coefficient must be a number in [0, 1000]",
        )
    }

    /// The friction cone's half-angle alpha = atan(mu).
    pub fn friction_half_angle(&self) -> f64 {
        self.mu.atan()
    }
}
