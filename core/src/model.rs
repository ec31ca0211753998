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

use crate::geometry::{Point, cross};
use crate::gripper::Gripper;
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
    pub mu: f64,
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
    /// The most jaw travel a push may take to align: the gripper's stroke, the same limit
    /// the simulator's jaw 1 has.
    pub push_travel_limit: f64,
}

/// The mean distance from `com` of the area of the simple polygon `vertices` (counter-clockwise),
/// exactly: the polygon is a fan of signed triangles `(com, v_i, v_i+1)`, and over each, in
/// polar coordinates about `com`, `integral of |x| dA = (h^3 / 3) integral of sec^3`, `h` the
/// distance from `com` to the edge's line. With `t` the position along the edge from the foot
/// of that perpendicular and `rho = sqrt(h^2 + t^2)`, the antiderivative is
/// `(h rho t + h^3 ln(rho + t)) / 6`.
pub fn mean_distance_of_area(vertices: &[Point], com: Point) -> f64 {
    let n = vertices.len();
    let (mut moment, mut area) = (0.0, 0.0);
    for i in 0..n {
        let (a, b) = (vertices[i] - com, vertices[(i + 1) % n] - com);
        let doubled = cross(a, b);
        area += 0.5 * doubled;
        let length = (b - a).norm();
        if length == 0.0 || doubled == 0.0 {
            continue;
        }
        let u = (b - a) / length;
        let h = cross(u, a).abs();
        let antiderivative = |t: f64| {
            let rho = (h * h + t * t).sqrt();
            // ln(rho + t) loses everything to cancellation for t << 0; there it is
            // ln(h^2) - ln(rho - t).
            let log = if t >= 0.0 {
                (rho + t).ln()
            } else {
                2.0 * h.ln() - (rho - t).ln()
            };
            (h * rho * t + h * h * h * log) / 6.0
        };
        let swept = (antiderivative(b.dot(&u)) - antiderivative(a.dot(&u))).abs();
        moment += swept * doubled.signum();
    }
    if area > 0.0 { moment / area } else { 0.0 }
}

impl ModelConfig {
    /// Resolve relative settings against a part's scale.
    pub fn new(
        part: &Part,
        gripper: &Gripper,
        margins: &Margins,
        closure: ClosureOptions,
    ) -> Result<ModelConfig, InvalidParameter> {
        gripper.validate()?;
        margins.validate()?;
        let jaws = gripper.resolve(part.d_max(), part.r_max());
        Ok(ModelConfig {
            mu: jaws.mu,
            jaw_width: jaws.width,
            length_tolerance: margins.length_tolerance * part.r_max(),
            length_margin: margins.length_margin * part.r_max(),
            angle_margin: margins.angle_margin_deg.to_radians(),
            closure,
            support_radius: mean_distance_of_area(part.vertices(), part.com()),
            push_travel_limit: jaws.stroke,
        })
    }

    /// The friction half-angle alpha = atan(mu).
    pub fn friction_angle(&self) -> f64 {
        self.mu.atan()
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

#[cfg(test)]
mod tests {
    use super::*;

    fn pts(c: &[(f64, f64)]) -> Vec<Point> {
        c.iter().map(|&(x, y)| Point::new(x, y)).collect()
    }

    #[test]
    fn mean_distance_of_a_square_and_an_l_from_a_point_outside() {
        // The unit square about its centre: (sqrt 2 + ln(1 + sqrt 2)) / 6.
        let square = pts(&[(0.0, 0.0), (1.0, 0.0), (1.0, 1.0), (0.0, 1.0)]);
        let expected = (2f64.sqrt() + (1.0 + 2f64.sqrt()).ln()) / 6.0;
        let centre = mean_distance_of_area(&square, Point::new(0.5, 0.5));
        assert!((centre - expected).abs() < 1e-12, "{centre}");
        // From a corner it is twice the centre's value for the half-size square, scaled:
        // the unit square from (0, 0) is the 2x2 square's quarter, mean 2 * expected.
        let corner = mean_distance_of_area(&square, Point::new(0.0, 0.0));
        assert!((corner - 2.0 * expected).abs() < 1e-12, "{corner}");
        // An L from its COM, which lies outside the material, against a fine grid.
        let l = crate::test_outlines::l_bracket();
        let com = Point::new(26.5, 16.5);
        let (mut total, mut count) = (0.0, 0);
        for i in 0..800 {
            for j in 0..600 {
                let x = Point::new(0.05 + 0.1 * i as f64, 0.05 + 0.1 * j as f64);
                if x.y < 10.0 || x.x < 10.0 {
                    total += (x - com).norm();
                    count += 1;
                }
            }
        }
        let grid = total / count as f64;
        let exact = mean_distance_of_area(&l, com);
        assert!((exact - grid).abs() < 1e-3 * grid, "{exact} against {grid}");
    }
}
