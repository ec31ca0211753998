//! The parallel-jaw gripper: one description that every judge takes its numbers from. The
//! model (f_alpha's long-push rule, the jaw width of the closure tests, mu) and the physics
//! simulator (`grasp-sim`: the jaws' size, where they start, how far jaw 1 may push, how hard
//! jaw 2 closes) read the same [`Gripper`], and every result records it.
//!
//! Lengths are given relative to the nominal part (so one gripper file fits a 20 mm clip and a
//! 2 m beam) or in part units:
//!
//! | field | meaning | default | used by |
//! |---|---|---|---|
//! | `jaw_width` | width of each jaw face | 0.25 D_max | model, simulator |
//! | `jaw_depth` | the jaws' thickness behind their faces | 0.25 R_max | simulator |
//! | `stroke` | jaw 1's longest push after first touching the part | 2 R_max | model (`long_push`), simulator |
//! | `approach_gap` | gap between jaw 1 and the part when the push starts | 0.02 R_max | simulator |
//! | `closing_force` | jaw 2's force, in units of the force that slides the part on the table | 5 | simulator |
//! | `mu` | Coulomb friction coefficient between jaws and part | 0.7 | model, simulator |
//!
//! A gripper file and a part file's `gripper` ([`GripperSpec`]) name any of the fields; the
//! rest come from below (the command line's flags over a gripper file over the part file over
//! the defaults). result.json's `parameters.gripper` is the whole [`Gripper`]:
//!
//! ```
//! use grasp_core::gripper::{Gripper, GripperSpec, JawWidth, Length};
//!
//! let spec: GripperSpec = serde_json::from_str(r#"{"stroke": {"absolute": 120.0}}"#).unwrap();
//! let gripper = spec.over(Gripper::default());
//! assert_eq!(gripper, Gripper { stroke: Length::Absolute(120.0), ..Gripper::default() });
//! assert_eq!(gripper.jaw_width.resolve(80.0), 20.0); // 0.25 D_max
//! let jaws = gripper.resolve(80.0, 40.0);            // D_max 80, R_max 40
//! assert_eq!((jaws.stroke, jaws.approach_gap), (120.0, 0.8));
//! assert!((gripper.friction_half_angle() - 0.7f64.atan()).abs() < 1e-15);
//! assert!(Gripper { stroke: Length::Absolute(0.0), ..gripper }.validate().is_err());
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

/// Any other length of the gripper. In JSON: `{"fraction_of_r_max": 2.0}` or
/// `{"absolute": 120.0}`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", deny_unknown_fields)]
pub enum Length {
    /// A fraction of the nominal part's R_max.
    FractionOfRMax(f64),
    /// A length in part units.
    Absolute(f64),
}

impl Length {
    pub fn resolve(self, r_max: f64) -> f64 {
        match self {
            Length::FractionOfRMax(f) => f * r_max,
            Length::Absolute(a) => a,
        }
    }

    /// `Ok` if the length is in `[lo, largest relative]` (relative) or `[lo, MAX_COORDINATE]`
    /// (absolute), `lo` being 0 or the smallest positive number; the error names the flag of
    /// the form given (`name`, or `name-abs`).
    fn check(
        self,
        (name, name_abs): (&'static str, &'static str),
        positive: bool,
        largest_relative: f64,
        expected: (&'static str, &'static str),
    ) -> Result<(), InvalidParameter> {
        let lo = if positive { f64::MIN_POSITIVE } else { 0.0 };
        match self {
            Length::FractionOfRMax(f) => check_range(name, f, lo, largest_relative, expected.0),
            Length::Absolute(a) => check_range(name_abs, a, lo, MAX_COORDINATE, expected.1),
        }
    }
}

/// The gripper of a job (module doc: every field, its unit, its default and who uses it).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
// Fields in alphabetical order: the order result files print every object's keys in.
pub struct Gripper {
    pub approach_gap: Length,
    /// Jaw 2's closing force, in units of the force that slides the part on the table (its
    /// weight times the table's friction coefficient).
    pub closing_force: f64,
    pub jaw_depth: Length,
    pub jaw_width: JawWidth,
    /// Coulomb friction coefficient mu between jaws and part (a conservative estimate).
    pub mu: f64,
    pub stroke: Length,
}

/// The default jaw width, a fraction of D_max (the paper's).
pub const DEFAULT_JAW_WIDTH_FRACTION: f64 = 0.25;
/// The default jaw depth, a fraction of R_max: thick enough that no simulation step passes a
/// feature through a jaw, thin enough not to reach features the real jaw would not.
pub const DEFAULT_JAW_DEPTH_FRACTION: f64 = 0.25;
/// The default stroke, a fraction of R_max: a part's diameter (docs/model.md, "The push
/// travel limit").
pub const DEFAULT_STROKE_FRACTION: f64 = 2.0;
/// The default approach gap, a fraction of R_max.
pub const DEFAULT_APPROACH_GAP_FRACTION: f64 = 0.02;
/// The default closing force, in units of the force that slides the part on the table.
pub const DEFAULT_CLOSING_FORCE: f64 = 5.0;
/// The default friction coefficient (the paper's).
pub const DEFAULT_MU: f64 = 0.7;

impl Default for Gripper {
    fn default() -> Self {
        Gripper {
            jaw_width: JawWidth::FractionOfDMax(DEFAULT_JAW_WIDTH_FRACTION),
            jaw_depth: Length::FractionOfRMax(DEFAULT_JAW_DEPTH_FRACTION),
            stroke: Length::FractionOfRMax(DEFAULT_STROKE_FRACTION),
            approach_gap: Length::FractionOfRMax(DEFAULT_APPROACH_GAP_FRACTION),
            closing_force: DEFAULT_CLOSING_FORCE,
            mu: DEFAULT_MU,
        }
    }
}

/// The fields a gripper file or a part file's `gripper` gives, each optional.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GripperSpec {
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub approach_gap: Option<Length>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub closing_force: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub jaw_depth: Option<Length>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub jaw_width: Option<JawWidth>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub mu: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub stroke: Option<Length>,
}

impl GripperSpec {
    /// `below` with the fields given here in place of its own.
    pub fn over(&self, below: Gripper) -> Gripper {
        Gripper {
            approach_gap: self.approach_gap.unwrap_or(below.approach_gap),
            closing_force: self.closing_force.unwrap_or(below.closing_force),
            jaw_depth: self.jaw_depth.unwrap_or(below.jaw_depth),
            jaw_width: self.jaw_width.unwrap_or(below.jaw_width),
            mu: self.mu.unwrap_or(below.mu),
            stroke: self.stroke.unwrap_or(below.stroke),
        }
    }

    /// Check the fields given (the error names the first bad one, as [`Gripper::validate`]).
    pub fn validate(&self) -> Result<(), InvalidParameter> {
        self.over(Gripper::default()).validate()
    }

    /// Parse and check the text of a gripper file (a JSON object of any of the fields).
    pub fn from_json_str(text: &str) -> Result<GripperSpec, InvalidGripper> {
        let spec: GripperSpec =
            serde_json::from_str(text).map_err(|e| InvalidGripper::Json(e.to_string()))?;
        spec.validate()?;
        Ok(spec)
    }
}

/// Why a gripper file is not a gripper.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum InvalidGripper {
    /// Not JSON, or not the gripper's fields (an unknown field, a length that is no length).
    #[error("{0}")]
    Json(String),
    /// A field's value outside its domain.
    #[error(transparent)]
    Parameter(#[from] InvalidParameter),
}

/// A gripper's numbers for one part, in part units (the closing force and mu as given).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Jaws {
    pub approach_gap: f64,
    pub closing_force: f64,
    pub depth: f64,
    pub mu: f64,
    pub stroke: f64,
    pub width: f64,
}

impl Gripper {
    /// Check every field; the error names the first bad one as the command line spells it
    /// (`stroke` for a relative stroke, `stroke-abs` for a length).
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
        self.jaw_depth.check(
            ("jaw-depth", "jaw-depth-abs"),
            true,
            10.0,
            (
                "the jaw depth is a fraction of R_max in (0, 10]",
                "the jaw depth must be a length > 0",
            ),
        )?;
        self.stroke.check(
            ("stroke", "stroke-abs"),
            true,
            100.0,
            (
                "the stroke is a fraction of R_max in (0, 100]",
                "the stroke must be a length > 0",
            ),
        )?;
        self.approach_gap.check(
            ("approach-gap", "approach-gap-abs"),
            false,
            1.0,
            (
                "the approach gap is a fraction of R_max in [0, 1]",
                "the approach gap must be a length >= 0",
            ),
        )?;
        check_range(
            "closing-force",
            self.closing_force,
            1e-2,
            1e4,
            "the closing force is in [0.01, 10000] times the force that slides the part",
        )?;
        check_range(
            "mu",
            self.mu,
            0.0,
            1e3,
            "the friction coefficient must be a number in [0, 1000]",
        )
    }

    /// The numbers for a part of the given D_max and R_max, in part units.
    pub fn resolve(&self, d_max: f64, r_max: f64) -> Jaws {
        Jaws {
            width: self.jaw_width.resolve(d_max),
            depth: self.jaw_depth.resolve(r_max),
            stroke: self.stroke.resolve(r_max),
            approach_gap: self.approach_gap.resolve(r_max),
            closing_force: self.closing_force,
            mu: self.mu,
        }
    }

    /// The friction cone's half-angle alpha = atan(mu).
    pub fn friction_half_angle(&self) -> f64 {
        self.mu.atan()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_spec_names_some_fields_and_unknown_fields_are_refused() {
        let empty: GripperSpec = serde_json::from_str("{}").expect("every field is optional");
        assert_eq!(empty.over(Gripper::default()), Gripper::default());
        let below = Gripper {
            mu: 0.3,
            stroke: Length::Absolute(9.0),
            ..Gripper::default()
        };
        let spec: GripperSpec = serde_json::from_str(r#"{"mu": 0.5}"#).expect("a spec");
        assert_eq!(spec.over(below), Gripper { mu: 0.5, ..below });
        let text = serde_json::to_string(&Gripper::default()).expect("serialises");
        assert_eq!(
            serde_json::from_str::<Gripper>(&text).expect("round trip"),
            Gripper::default()
        );
        let unknown = serde_json::from_str::<GripperSpec>(r#"{"strok": {"absolute": 1.0}}"#);
        assert!(unknown.expect_err("refused").to_string().contains("strok"));
        let bad = GripperSpec {
            closing_force: Some(-1.0),
            ..GripperSpec::default()
        };
        assert_eq!(bad.validate().expect_err("refused").name, "closing-force");
    }

    #[test]
    fn every_bad_value_is_named_by_its_flag() {
        let cases = [
            (
                Gripper {
                    stroke: Length::FractionOfRMax(0.0),
                    ..Gripper::default()
                },
                "stroke",
            ),
            (
                Gripper {
                    stroke: Length::Absolute(-1.0),
                    ..Gripper::default()
                },
                "stroke-abs",
            ),
            (
                Gripper {
                    jaw_width: JawWidth::Absolute(0.0),
                    ..Gripper::default()
                },
                "jaw-width-abs",
            ),
            (
                Gripper {
                    jaw_depth: Length::FractionOfRMax(f64::NAN),
                    ..Gripper::default()
                },
                "jaw-depth",
            ),
            (
                Gripper {
                    approach_gap: Length::Absolute(f64::INFINITY),
                    ..Gripper::default()
                },
                "approach-gap-abs",
            ),
            (
                Gripper {
                    closing_force: 0.0,
                    ..Gripper::default()
                },
                "closing-force",
            ),
            (
                Gripper {
                    mu: -0.1,
                    ..Gripper::default()
                },
                "mu",
            ),
        ];
        for (gripper, name) in cases {
            assert_eq!(gripper.validate().expect_err(name).name, name);
        }
        let touching = Gripper {
            approach_gap: Length::Absolute(0.0),
            ..Gripper::default()
        };
        assert!(
            touching.validate().is_ok(),
            "a zero gap is a gripper that starts touching"
        );
    }
}
