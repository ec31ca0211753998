//! Candidate grasps (Algorithm 2, steps 1 to 3): filter the part into S_C, place nominal contact
//! points on S_C's edges, map them onto the nominal part S_0, and pair each with every approach
//! angle.
//!
//! Conventions (model notes, "Frames and conventions"): a grasp is a contact point `p` on the
//! nominal boundary and an approach angle `phi`, measured from the inward normal of the filtered
//! edge the point was placed on, positive clockwise. The approach direction `d` is that normal
//! rotated clockwise by `phi`. The first jaw's near corner lies on the approach line and its face
//! extends the jaw width toward the side where the edge recedes from the face: to the right of
//! `d` for `phi > 0`, to the left for `phi <= 0`.
//!
//! The reference normal is the *filtered* edge's, so that a point mapped onto a small jog of S_0
//! is still approached square to the feature the filter kept; with `d_C = 0` the two coincide.
//!
//! ```
//! use grasp_core::candidates::{CandidateConfig, generate_candidates};
//! use grasp_core::part::Part;
//! let part = Part::from_json_str(r#"{"name":"r","vertices":[[0,0],[40,0],[40,20],[0,20]]}"#).unwrap();
//! let set = generate_candidates(&part, &CandidateConfig::default()).unwrap();
//! // rho = 1.5, mean edge 30: round(1.5 * 40/30) = 2 points on long edges, 1 on short ones.
//! assert_eq!(set.contact_points, 6);
//! assert_eq!(set.grasps.len(), 6 * 5);
//! ```

use serde::{Deserialize, Serialize};

use crate::geometry::{Point, Vector, closest_on_segment, perp_ccw, perp_cw, rotate};
use crate::params::{InvalidParameter, check_range};
use crate::part::Part;
use crate::simplify::filter_outline;

/// The most candidate grasps one job may generate; keeps memory and result files bounded.
pub const MAX_CANDIDATES: usize = 1_000_000;
/// The most approach angles in a set.
pub const MAX_ANGLES: usize = 1_000;

/// Which side of the approach direction the first jaw's face extends to.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum JawSide {
    Left,
    Right,
}

impl JawSide {
    /// The jaw-side unit vector `tau` for approach direction `d`.
    #[inline]
    pub fn direction(self, approach: Vector) -> Vector {
        match self {
            JawSide::Left => perp_ccw(approach),
            JawSide::Right => perp_cw(approach),
        }
    }

    /// The side a mirror image of the grasp has.
    pub fn mirrored(self) -> JawSide {
        match self {
            JawSide::Left => JawSide::Right,
            JawSide::Right => JawSide::Left,
        }
    }

    /// The generated candidates' rule: right of `d` for `phi > 0`, left otherwise.
    pub fn for_approach_angle(phi_rad: f64) -> JawSide {
        if phi_rad > 0.0 {
            JawSide::Right
        } else {
            JawSide::Left
        }
    }
}

/// One candidate grasp, in the part frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Grasp {
    /// Index in the candidate set.
    pub id: usize,
    /// Nominal contact point `p` on S_0.
    pub contact: Point,
    /// Unit approach direction `d` (into the part).
    pub approach: Vector,
    /// Side of `d` the jaw extends to.
    pub jaw_side: JawSide,
    /// Approach angle, radians, from the filtered edge's inward normal, positive clockwise.
    pub phi: f64,
    /// S_0 edge that holds the contact point.
    pub edge: usize,
    /// S_C edge the point was placed on.
    pub filtered_edge: usize,
}

impl Grasp {
    /// The jaw-side unit vector `tau`.
    #[inline]
    pub fn jaw_direction(&self) -> Vector {
        self.jaw_side.direction(self.approach)
    }
}

/// Parameters of candidate generation.
#[derive(Debug, Clone, PartialEq)]
pub struct CandidateConfig {
    /// Filtering distance d_C as a fraction of R_max (0: only collinear edges merged).
    pub filter_distance: f64,
    /// Sample density rho: contact points per mean-length edge of S_C.
    pub density: f64,
    /// Approach angles Phi in degrees, each in (-90, 90).
    pub angles_deg: Vec<f64>,
}

/// Approach angles in the default grid.
pub const DEFAULT_ANGLE_COUNT: usize = 5;

/// Largest approach angle magnitude of the default grid, degrees.
pub const DEFAULT_MAX_ANGLE_DEG: f64 = 15.0;

impl Default for CandidateConfig {
    /// The paper's defaults: d_C = 0, rho = 1.5, five angles evenly over +-15 degrees.
    fn default() -> Self {
        CandidateConfig {
            filter_distance: 0.0,
            density: 1.5,
            angles_deg: evenly_spaced_angles(DEFAULT_ANGLE_COUNT, DEFAULT_MAX_ANGLE_DEG),
        }
    }
}

impl CandidateConfig {
    pub fn validate(&self) -> Result<(), InvalidParameter> {
        check_range(
            "dc",
            self.filter_distance,
            0.0,
            1.0,
            "the filtering distance is a fraction of R_max in [0, 1]",
        )?;
        check_range(
            "rho",
            self.density,
            1e-6,
            1e4,
            "the sample density must be a number in (0, 10000]",
        )?;
        if self.angles_deg.is_empty() {
            return Err(InvalidParameter::new(
                "angles",
                "[]",
                "at least one approach angle is needed",
            ));
        }
        if self.angles_deg.len() > MAX_ANGLES {
            return Err(InvalidParameter::new(
                "angles",
                self.angles_deg.len(),
                "at most 1000 approach angles",
            ));
        }
        for &a in &self.angles_deg {
            if !(a.is_finite() && a > -90.0 && a < 90.0) {
                return Err(InvalidParameter::new(
                    "angles",
                    a,
                    "approach angles are degrees strictly between -90 and 90",
                ));
            }
        }
        Ok(())
    }
}

/// `count` angles evenly from `-max_abs_deg` to `+max_abs_deg` inclusive (just `0` for one).
pub fn evenly_spaced_angles(count: usize, max_abs_deg: f64) -> Vec<f64> {
    match count {
        0 => Vec::new(),
        1 => vec![0.0],
        _ => (0..count)
            .map(|k| -max_abs_deg + 2.0 * max_abs_deg * k as f64 / (count - 1) as f64)
            .collect(),
    }
}

/// The candidate grasp set G_1 with the filtered outline it came from.
#[derive(Debug, Clone, PartialEq)]
pub struct CandidateSet {
    /// Indices of S_0's vertices kept in S_C, counter-clockwise.
    pub filtered: Vec<usize>,
    /// |P|, the number of nominal contact points.
    pub contact_points: usize,
    /// G_1 = P x Phi, ordered by contact point, then angle.
    pub grasps: Vec<Grasp>,
}

/// Generate G_1 for a part.
pub fn generate_candidates(
    part: &Part,
    config: &CandidateConfig,
) -> Result<CandidateSet, InvalidParameter> {
    config.validate()?;
    let vertices = part.vertices();
    let n = vertices.len();
    let filtered = filter_outline(vertices, config.filter_distance * part.r_max());
    let m = filtered.len();
    let filtered_edges: Vec<(usize, usize)> = (0..m)
        .map(|k| (filtered[k], filtered[(k + 1) % m]))
        .collect();
    let lengths: Vec<f64> = filtered_edges
        .iter()
        .map(|&(a, b)| (vertices[b] - vertices[a]).norm())
        .collect();
    let mean_length = lengths.iter().sum::<f64>() / m as f64;
    let counts: Vec<usize> = lengths
        .iter()
        .map(|len| ((config.density * len / mean_length).round() as usize).max(1))
        .collect();
    let contact_points: usize = counts.iter().sum();
    let total = contact_points.saturating_mul(config.angles_deg.len());
    if total > MAX_CANDIDATES {
        return Err(InvalidParameter::new(
            "rho",
            config.density,
            "too many candidate grasps (more than 1,000,000): lower rho or the number of angles",
        ));
    }
    let mut grasps = Vec::with_capacity(total);
    for (k, &(a, b)) in filtered_edges.iter().enumerate() {
        let (start, end) = (vertices[a], vertices[b]);
        let inward = perp_ccw((end - start).normalize());
        for j in 0..counts[k] {
            let t = (j + 1) as f64 / (counts[k] + 1) as f64;
            let placed = start + (end - start) * t;
            let (contact, edge) = map_onto_chain(vertices, a, b, n, placed);
            for &angle in &config.angles_deg {
                let phi = angle.to_radians();
                grasps.push(Grasp {
                    id: grasps.len(),
                    contact,
                    approach: rotate(inward, -phi),
                    jaw_side: JawSide::for_approach_angle(phi),
                    phi,
                    edge,
                    filtered_edge: k,
                });
            }
        }
    }
    Ok(CandidateSet {
        filtered,
        contact_points,
        grasps,
    })
}

/// The closest point to `placed` on the S_0 chain `a -> a+1 -> ... -> b` that the filtered edge
/// `a -> b` replaced, and the S_0 edge it lies on.
fn map_onto_chain(
    vertices: &[Point],
    a: usize,
    b: usize,
    n: usize,
    placed: Point,
) -> (Point, usize) {
    let mut best = (f64::INFINITY, placed, a);
    let mut i = a;
    while i != b {
        let next = (i + 1) % n;
        let (dist, t) = closest_on_segment(placed, vertices[i], vertices[next]);
        if dist < best.0 {
            best = (dist, vertices[i] + (vertices[next] - vertices[i]) * t, i);
        }
        i = next;
    }
    (best.1, best.2)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::part::PartSpec;

    fn part(vertices: &[[f64; 2]]) -> Part {
        Part::from_spec(PartSpec {
            name: "p".into(),
            units: "mm".into(),
            description: None,
            vertices: vertices.to_vec(),
            com: None,
            tolerance: None,
            gripper: None,
            drawing: None,
        })
        .expect("valid")
    }

    #[test]
    fn angles() {
        assert_eq!(
            evenly_spaced_angles(5, 15.0),
            vec![-15.0, -7.5, 0.0, 7.5, 15.0]
        );
        assert_eq!(evenly_spaced_angles(1, 15.0), vec![0.0]);
    }

    #[test]
    fn rectangle_candidates_and_conventions() {
        let p = part(&[[0.0, 0.0], [40.0, 0.0], [40.0, 20.0], [0.0, 20.0]]);
        let set = generate_candidates(&p, &CandidateConfig::default()).expect("valid");
        assert_eq!(set.filtered, vec![0, 1, 2, 3]);
        // Bottom edge: two points at x = 40/3 and 80/3, approached upward at phi = 0.
        let bottom: Vec<&Grasp> = set
            .grasps
            .iter()
            .filter(|g| g.edge == 0 && g.phi == 0.0)
            .collect();
        assert_eq!(bottom.len(), 2);
        assert!((bottom[0].contact - Point::new(40.0 / 3.0, 0.0)).norm() < 1e-12);
        assert!((bottom[0].approach - Vector::new(0.0, 1.0)).norm() < 1e-12);
        // phi = 0: the jaw extends to the left of d, i.e. toward -x here.
        assert_eq!(bottom[0].jaw_side, JawSide::Left);
        assert!((bottom[0].jaw_direction() - Vector::new(-1.0, 0.0)).norm() < 1e-12);
        // phi = +15 deg: d is turned clockwise (toward +x), the jaw extends to its right, the
        // side where the edge recedes from the face.
        let g = set
            .grasps
            .iter()
            .find(|g| g.edge == 0 && g.phi > 0.2)
            .expect("exists");
        assert!(g.approach.x > 0.0 && g.approach.y > 0.0);
        assert_eq!(g.jaw_side, JawSide::Right);
        let tau = g.jaw_direction();
        // Points of the edge on the jaw side lie ahead of the face.
        assert!(Vector::new(1.0, 0.0).dot(&tau) > 0.0);
        assert!(Vector::new(1.0, 0.0).dot(&g.approach) > 0.0);
        // Every contact point lies on its edge.
        for g in &set.grasps {
            let a = p.vertices()[g.edge];
            let b = p.vertices()[(g.edge + 1) % 4];
            assert!(closest_on_segment(g.contact, a, b).0 < 1e-12);
        }
    }

    #[test]
    fn filtered_points_map_onto_the_nominal_chain() {
        // A bump of 0.2 on the bottom edge, filtered away with d_C = 0.05 R_max.
        let p = part(&[
            [0.0, 0.0],
            [5.0, 0.2],
            [10.0, 0.0],
            [10.0, 10.0],
            [0.0, 10.0],
        ]);
        let config = CandidateConfig {
            filter_distance: 0.05,
            density: 1.0,
            angles_deg: vec![0.0],
        };
        let set = generate_candidates(&p, &config).expect("valid");
        assert_eq!(set.filtered, vec![0, 2, 3, 4]);
        let g = &set.grasps[0];
        // Midpoint (5, 0) of the filtered edge maps onto the bump's apex region on edge 0 or 1.
        assert!(g.edge == 0 || g.edge == 1);
        assert!(g.contact.y > 0.0);
        assert!((g.approach - Vector::new(0.0, 1.0)).norm() < 1e-12);
    }

    #[test]
    fn parameter_errors() {
        let p = part(&[[0.0, 0.0], [40.0, 0.0], [40.0, 20.0], [0.0, 20.0]]);
        let mut c = CandidateConfig::default();
        c.angles_deg.clear();
        assert_eq!(
            generate_candidates(&p, &c).map(|_| ()),
            Err(InvalidParameter::new(
                "angles",
                "[]",
                "at least one approach angle is needed"
            ))
        );
        let c = CandidateConfig {
            angles_deg: vec![90.0],
            ..CandidateConfig::default()
        };
        assert_eq!(
            generate_candidates(&p, &c).map(|_| ()).map_err(|e| e.name),
            Err("angles")
        );
        let c = CandidateConfig {
            density: -1.0,
            ..CandidateConfig::default()
        };
        assert_eq!(
            generate_candidates(&p, &c).map(|_| ()).map_err(|e| e.name),
            Err("rho")
        );
        let c = CandidateConfig {
            density: 1e4,
            angles_deg: evenly_spaced_angles(1000, 15.0),
            ..CandidateConfig::default()
        };
        assert_eq!(
            generate_candidates(&p, &c).map(|_| ()).map_err(|e| e.name),
            Err("rho")
        );
        let c = CandidateConfig {
            filter_distance: f64::NAN,
            ..CandidateConfig::default()
        };
        assert_eq!(
            generate_candidates(&p, &c).map(|_| ()).map_err(|e| e.name),
            Err("dc")
        );
    }
}
