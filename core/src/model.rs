//! The resolved parameters of the push and closure model for one part: friction, jaw width,
//! the conservative margins of the model notes, and the closure options.
//!
//! Margins (model notes, "The one principle"): every condition that separates success from
//! failure is tightened, and a case inside the margin fails. The defaults are the notes':
//! a numerical length tolerance of 1e-9 R_max, a physical length margin of 0.01 R_max on the
//! coverage and rotation-sense conditions, and an angle margin of 0.5 degree on friction limits.
//! No margin sits on the boundary between two successful regimes (zero-slip and conservative
//! slip), so Q stays monotone in mu.

use serde::{Deserialize, Serialize};

use crate::geometry::{Point, Vector, distance_to_region};
use crate::gripper::GripperConfig;
use crate::params::{InvalidParameter, check_range};
use crate::part::Part;

/// The conservative margins, relative to the part's scale.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Margins {
    /// Numerical length tolerance, fraction of R_max.
    pub length_tolerance: f64,
    /// Physical length margin on coverage and rotation-sense conditions, fraction of R_max.
    pub length_margin: f64,
    /// Angle margin on friction-cone limits, degrees.
    pub angle_margin_deg: f64,
}

impl Default for Margins {
    fn default() -> Self {
        Margins {
            length_tolerance: crate::LENGTH_TOLERANCE_FRACTION,
            length_margin: 0.01,
            angle_margin_deg: 0.5,
        }
    }
}

impl Margins {
    pub fn validate(&self) -> Result<(), InvalidParameter> {
        check_range(
            "length-tolerance",
            self.length_tolerance,
            0.0,
            1e-3,
            "the numerical tolerance is a fraction of R_max in [0, 0.001]",
        )?;
        check_range(
            "length-margin",
            self.length_margin,
            0.0,
            0.5,
            "the length margin is a fraction of R_max in [0, 0.5]",
        )?;
        check_range(
            "angle-margin",
            self.angle_margin_deg,
            0.0,
            45.0,
            "the angle margin is degrees in [0, 45]",
        )
    }
}

/// Which closure modes besides friction closure are tried.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ClosureOptions {
    /// Slip closure (the paper's third mode), off by default: physics checks found its simple
    /// reading unsafe, so only its conservative form is offered.
    pub slip: bool,
    /// The paper's strict vertex closure: the vertex must lie opposite a touching part of jaw 1
    /// (a zero-angle cone test) instead of the friction-cone test.
    pub strict_vertex: bool,
}

/// Everything f_alpha and f_beta need, in part units and radians.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ModelConfig {
    /// Friction coefficient mu.
    pub friction: f64,
    /// Jaw width w.
    pub jaw_width: f64,
    /// Numerical length tolerance.
    pub length_tolerance: f64,
    /// Physical length margin.
    pub length_margin: f64,
    /// Angle margin, radians.
    pub angle_margin: f64,
    pub closure: ClosureOptions,
    /// The mean distance of the nominal part's area from its COM: the spread of a uniform table
    /// pressure, which sets how fast a push turns the part (see `push::travel`).
    pub support_radius: f64,
    /// The most jaw travel a push may take to align: a gripper stroke
    /// ([`PUSH_TRAVEL_LIMIT_FRACTION`] R_max).
    pub push_travel_limit: f64,
}

/// The push travel limit as a fraction of R_max: the physics yardstick's stroke
/// (`grasp-sim`'s `max_push_travel`), a part's diameter.
pub const PUSH_TRAVEL_LIMIT_FRACTION: f64 = 2.0;

/// Cells per side of the grid on which `support_radius` averages the part's area.
const SUPPORT_GRID: usize = 64;

/// The mean distance from `com` of the area of the polygon `vertices`, on a grid of cell
/// centres over its bounding box (exact to about a cell's size).
pub fn mean_distance_of_area(vertices: &[Point], com: Point) -> f64 {
    let (mut lo, mut hi) = (vertices[0], vertices[0]);
    for v in vertices {
        lo = Point::new(lo.x.min(v.x), lo.y.min(v.y));
        hi = Point::new(hi.x.max(v.x), hi.y.max(v.y));
    }
    let cell = Vector::new(
        (hi.x - lo.x) / SUPPORT_GRID as f64,
        (hi.y - lo.y) / SUPPORT_GRID as f64,
    );
    let (mut total, mut count) = (0.0, 0usize);
    for i in 0..SUPPORT_GRID {
        for j in 0..SUPPORT_GRID {
            let x = Point::new(
                lo.x + (i as f64 + 0.5) * cell.x,
                lo.y + (j as f64 + 0.5) * cell.y,
            );
            if distance_to_region(vertices, x) == 0.0 {
                total += (x - com).norm();
                count += 1;
            }
        }
    }
    if count == 0 {
        0.0
    } else {
        total / count as f64
    }
}

impl ModelConfig {
    /// Resolve relative settings against a part's scale.
    pub fn new(
        part: &Part,
        gripper: &GripperConfig,
        margins: &Margins,
        closure: ClosureOptions,
    ) -> Result<ModelConfig, InvalidParameter> {
        gripper.validate()?;
        margins.validate()?;
        Ok(ModelConfig {
            friction: gripper.friction,
            jaw_width: gripper.jaw_width.resolve(part.d_max()),
            length_tolerance: margins.length_tolerance * part.r_max(),
            length_margin: margins.length_margin * part.r_max(),
            angle_margin: margins.angle_margin_deg.to_radians(),
            closure,
            support_radius: mean_distance_of_area(part.vertices(), part.com()),
            push_travel_limit: PUSH_TRAVEL_LIMIT_FRACTION * part.r_max(),
        })
    }

    /// The friction half-angle alpha = atan(mu).
    pub fn friction_angle(&self) -> f64 {
        self.friction.atan()
    }

    /// The friction half-angle less the angle margin: the cone every closure test uses.
    /// Negative when mu is too small for any closure.
    pub fn closure_angle(&self) -> f64 {
        self.friction_angle() - self.angle_margin
    }

    /// tan of the largest contact angle a conservative slip accepts (the friction angle less
    /// the margin); 0 when none is accepted.
    pub fn slip_tan_limit(&self) -> f64 {
        self.closure_angle().max(0.0).tan()
    }
}
