//! Command-line flags shared by the commands, and their conversion into core configurations.

use std::path::PathBuf;

use clap::Args;
use grasp_core::candidates::{CandidateConfig, evenly_spaced_angles};
use grasp_core::gripper::{GripperConfig, JawWidth};
use grasp_core::tolerance::{Sigma, ToleranceSpec};

/// The part file argument.
#[derive(Debug, Args)]
pub struct PartArg {
    /// The part file (JSON; see docs/part-format.md).
    pub part: PathBuf,
}

/// Model parameters: candidate generation, gripper, tolerance and seed.
#[derive(Debug, Clone, Args)]
pub struct ModelArgs {
    /// Filtering distance d_C for the candidate contact points, as a fraction of R_max.
    #[arg(
        long = "dc",
        allow_negative_numbers = true,
        value_name = "FRACTION",
        default_value_t = 0.0
    )]
    pub filter_distance: f64,

    /// Sample density rho: nominal contact points per mean-length edge of the filtered part.
    #[arg(
        long,
        allow_negative_numbers = true,
        value_name = "RHO",
        default_value_t = 1.5
    )]
    pub rho: f64,

    /// Number of approach angles, evenly spaced over +-`--max-angle` degrees inclusive.
    #[arg(long, value_name = "COUNT", default_value_t = 5)]
    pub angles: usize,

    /// Largest approach angle magnitude in degrees, for `--angles`.
    #[arg(
        long,
        allow_negative_numbers = true,
        value_name = "DEG",
        default_value_t = 15.0
    )]
    pub max_angle: f64,

    /// Explicit approach angles in degrees, comma-separated (overrides --angles).
    #[arg(
        long,
        value_name = "DEG,...",
        value_delimiter = ',',
        allow_hyphen_values = true
    )]
    pub angle_list: Option<Vec<f64>>,

    /// Jaw width as a fraction of D_max (the largest vertex-to-vertex distance).
    #[arg(
        long,
        allow_negative_numbers = true,
        value_name = "FRACTION",
        default_value_t = 0.25,
        conflicts_with = "jaw_width_abs"
    )]
    pub jaw_width: f64,

    /// Jaw width in part units (overrides --jaw-width).
    #[arg(long, allow_negative_numbers = true, value_name = "LENGTH")]
    pub jaw_width_abs: Option<f64>,

    /// Friction coefficient mu between jaws and part.
    #[arg(
        long,
        allow_negative_numbers = true,
        value_name = "MU",
        default_value_t = 0.7
    )]
    pub mu: f64,

    /// Vertex standard deviation as a fraction of R_max (default: the part file's, else 0.02).
    #[arg(
        long,
        allow_negative_numbers = true,
        value_name = "FRACTION",
        conflicts_with = "vertex_sigma_abs"
    )]
    pub vertex_sigma: Option<f64>,

    /// Vertex standard deviation in part units.
    #[arg(long, allow_negative_numbers = true, value_name = "LENGTH")]
    pub vertex_sigma_abs: Option<f64>,

    /// COM standard deviation as a fraction of R_max (default: the part file's, else 0.07).
    #[arg(
        long,
        allow_negative_numbers = true,
        value_name = "FRACTION",
        conflicts_with = "com_sigma_abs"
    )]
    pub com_sigma: Option<f64>,

    /// COM standard deviation in part units.
    #[arg(long, allow_negative_numbers = true, value_name = "LENGTH")]
    pub com_sigma_abs: Option<f64>,

    /// Job seed: perturbation k is drawn from the stream keyed by (seed, k).
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
}

impl ModelArgs {
    pub fn candidate_config(&self) -> CandidateConfig {
        let angles_deg = match &self.angle_list {
            Some(list) => list.clone(),
            None => evenly_spaced_angles(self.angles, self.max_angle),
        };
        CandidateConfig {
            filter_distance: self.filter_distance,
            density: self.rho,
            angles_deg,
        }
    }

    pub fn gripper(&self) -> GripperConfig {
        GripperConfig {
            jaw_width: match self.jaw_width_abs {
                Some(a) => JawWidth::Absolute(a),
                None => JawWidth::FractionOfDMax(self.jaw_width),
            },
            friction: self.mu,
        }
    }

    /// The part's own tolerance with any flags applied on top.
    pub fn tolerance(&self, from_part: ToleranceSpec) -> ToleranceSpec {
        let pick = |rel: Option<f64>, abs: Option<f64>, fallback: Sigma| match (rel, abs) {
            (_, Some(a)) => Sigma::Absolute(a),
            (Some(r), None) => Sigma::FractionOfRMax(r),
            (None, None) => fallback,
        };
        ToleranceSpec {
            vertex_sigma: pick(
                self.vertex_sigma,
                self.vertex_sigma_abs,
                from_part.vertex_sigma,
            ),
            com_sigma: pick(self.com_sigma, self.com_sigma_abs, from_part.com_sigma),
        }
    }
}
