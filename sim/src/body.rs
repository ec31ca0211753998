//! The part as a rigid body, in the grasp frame: its outline cut into convex pieces for the
//! collision engine, its mass at the (perturbed) COM, and the support points through which the
//! table carries its weight.
//!
//! The grasp frame puts the nominal contact point p at the origin, the approach direction d along
//! +y and the jaw side tau along +x, in units of the nominal part's R_max. A left-side grasp is
//! mirrored into this frame (physics is mirror-symmetric), so jaw 1 always spans x in [0, w].
//!
//! ```
//! use grasp_sim::body::{GraspFrame, PartBody};
//! use grasp_core::geometry::{Point, Vector};
//! let frame = GraspFrame::new(Point::new(0.0, 0.0), Vector::new(0.0, 1.0), Vector::new(1.0, 0.0), 10.0);
//! let square = [Point::new(-5.0, 0.0), Point::new(5.0, 0.0), Point::new(5.0, 10.0), Point::new(-5.0, 10.0)];
//! let body = PartBody::new(&frame, &square, Point::new(0.0, 5.0), 32).unwrap();
//! assert!((body.com.y - 0.5).abs() < 1e-12);
//! let total: f64 = body.support.iter().map(|s| s.load).sum();
//! assert!((total - 1.0).abs() < 1e-9);
//! ```

use geo::{LineString, Polygon, TriangulateEarcut};
use grasp_core::geometry::{Point, Vector};
use rapier2d_f64::math::{Pose, Vector as V2};
use rapier2d_f64::parry::shape::SharedShape;
use rapier2d_f64::parry::transformation::hertel_mehlhorn;

/// Where the grasp frame sits in part coordinates.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GraspFrame {
    origin: Point,
    approach: Vector,
    jaw_side: Vector,
    /// Part units per frame unit (the nominal part's R_max).
    scale: f64,
}

impl GraspFrame {
    /// The frame of a grasp at `origin` approaching along `approach` with its jaw toward
    /// `jaw_side` (both unit vectors), in units of `scale` (R_max).
    pub fn new(origin: Point, approach: Vector, jaw_side: Vector, scale: f64) -> GraspFrame {
        GraspFrame {
            origin,
            approach,
            jaw_side,
            scale,
        }
    }

    /// Is the frame a mirror image of the part's (a left-side grasp)?
    pub fn mirrored(&self) -> bool {
        self.jaw_side.x * self.approach.y - self.jaw_side.y * self.approach.x < 0.0
    }

    /// A part point in the frame.
    pub fn to_frame(&self, q: Point) -> V2 {
        let r = q - self.origin;
        V2::new(r.dot(&self.jaw_side), r.dot(&self.approach)) / self.scale
    }

    /// A frame point in part coordinates.
    pub fn to_part(&self, v: V2) -> Point {
        self.origin + (self.jaw_side * v.x + self.approach * v.y) * self.scale
    }

    pub fn scale(&self) -> f64 {
        self.scale
    }
}

/// One point through which the table carries part of the weight.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SupportPoint {
    /// From the COM, in the body's frame.
    pub offset: V2,
    /// Its share of the weight (the shares sum to 1).
    pub load: f64,
}

/// The part, ready for the engine.
#[derive(Debug, Clone)]
pub struct PartBody {
    /// The outline in the grasp frame, counter-clockwise.
    pub outline: Vec<V2>,
    /// The COM in the grasp frame.
    pub com: V2,
    /// Moment of inertia about the COM for mass 1 (uniform density over the outline).
    pub inertia: f64,
    /// Convex pieces, placed relative to the COM.
    pub shape: SharedShape,
    pub support: Vec<SupportPoint>,
}

/// Why an outline cannot be simulated (a valid part never gives these).
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum Unsimulable {
    #[error("the outline cannot be triangulated")]
    NoTriangulation,
    #[error("the outline has no convex piece of positive area")]
    DegeneratePiece,
    #[error("no support point lies inside the outline")]
    NoSupport,
}

impl PartBody {
    /// The part with outline `vertices` and centre of mass `com` (part coordinates), about
    /// `support_points` support points.
    pub fn new(
        frame: &GraspFrame,
        vertices: &[Point],
        com: Point,
        support_points: usize,
    ) -> Result<PartBody, Unsimulable> {
        let mut outline: Vec<V2> = vertices.iter().map(|&v| frame.to_frame(v)).collect();
        if signed_area(&outline) < 0.0 {
            outline.reverse();
        }
        let com = frame.to_frame(com);
        let relative: Vec<V2> = outline.iter().map(|&v| v - com).collect();
        let shape = convex_pieces(&relative)?;
        let support = support_points_of(&relative, support_points)?;
        Ok(PartBody {
            inertia: polar_moment(&relative) / signed_area(&relative),
            outline,
            com,
            shape,
            support,
        })
    }
}

/// The polygon's signed area (positive counter-clockwise).
fn signed_area(outline: &[V2]) -> f64 {
    let n = outline.len();
    (0..n)
        .map(|i| outline[i].perp_dot(outline[(i + 1) % n]))
        .sum::<f64>()
        / 2.0
}

/// The second moment of area about the origin.
fn polar_moment(outline: &[V2]) -> f64 {
    let n = outline.len();
    (0..n)
        .map(|i| {
            let (a, b) = (outline[i], outline[(i + 1) % n]);
            a.perp_dot(b) * (a.dot(a) + a.dot(b) + b.dot(b))
        })
        .sum::<f64>()
        / 12.0
}

/// Triangulate the outline (earcut, robust to collinear vertices such as the four on one line
/// of a T) and merge the triangles into convex pieces (Hertel-Mehlhorn): an exact
/// decomposition, unlike an approximate convex cover, so the engine touches the real outline.
fn convex_pieces(outline: &[V2]) -> Result<SharedShape, Unsimulable> {
    let ring: Vec<(f64, f64)> = outline.iter().map(|v| (v.x, v.y)).collect();
    let triangulation = Polygon::new(LineString::from(ring), Vec::new()).earcut_triangulation();
    let vertices: Vec<V2> = triangulation
        .vertices
        .iter()
        .map(|&[x, y]| V2::new(x, y))
        .collect();
    // Counter-clockwise triangles of positive area: a zero-area sliver covers nothing.
    let triangles: Vec<[u32; 3]> = triangulation
        .triangle_indices
        .chunks_exact(3)
        .filter_map(|t| {
            let [a, b, c] = [t[0], t[1], t[2]];
            let area = (vertices[b] - vertices[a]).perp_dot(vertices[c] - vertices[a]);
            let [a, b, c] = [a as u32, b as u32, c as u32];
            if area > 1e-14 {
                Some([a, b, c])
            } else if area < -1e-14 {
                Some([a, c, b])
            } else {
                None
            }
        })
        .collect();
    if triangles.is_empty() {
        return Err(Unsimulable::NoTriangulation);
    }
    let shapes: Vec<(Pose, SharedShape)> = hertel_mehlhorn(&vertices, &triangles)
        .iter()
        .filter_map(|piece| SharedShape::convex_hull(piece))
        .map(|shape| (Pose::identity(), shape))
        .collect();
    if shapes.is_empty() {
        return Err(Unsimulable::DegeneratePiece);
    }
    Ok(SharedShape::compound(shapes))
}

/// Support points on a grid inside the outline, loaded so that their centre of pressure is the
/// COM (the origin): a linear pressure field fitted to the points, clipped at zero. The grid is
/// refined until it has at least half the points asked for, so thin parts are covered too.
fn support_points_of(outline: &[V2], wanted: usize) -> Result<Vec<SupportPoint>, Unsimulable> {
    let (lo, hi) = outline.iter().fold(
        (V2::splat(f64::INFINITY), V2::splat(f64::NEG_INFINITY)),
        |(lo, hi), &v| (lo.min(v), hi.max(v)),
    );
    let mut spacing = (signed_area(outline) / wanted as f64).sqrt();
    let mut points = Vec::new();
    for _ in 0..8 {
        // A grid centred on the bounding box, so a bar thinner than the spacing still has a
        // row along its middle.
        let columns = ((hi.x - lo.x) / spacing).floor() as usize + 1;
        let rows = ((hi.y - lo.y) / spacing).floor() as usize + 1;
        if columns.saturating_mul(rows) > 64 * wanted.max(1) {
            break;
        }
        let centre = (lo + hi) / 2.0;
        let corner = centre - V2::new((columns - 1) as f64, (rows - 1) as f64) * (spacing / 2.0);
        points = (0..rows)
            .flat_map(|row| (0..columns).map(move |column| (row, column)))
            .map(|(row, column)| corner + V2::new(column as f64, row as f64) * spacing)
            .filter(|&p| contains(outline, p))
            .collect();
        if 2 * points.len() >= wanted {
            break;
        }
        spacing /= std::f64::consts::SQRT_2;
    }
    if points.is_empty() {
        return Err(Unsimulable::NoSupport);
    }
    Ok(pressure_at_com(&points))
}

/// Loads `w_i ~ exp(b . x_i)` whose centre of pressure is the COM (the origin): the
/// least-biased positive pressure with that centre (exponential tilting), found by Newton's
/// method on the convex `log sum exp(b . x_i)`, whose gradient is the centre of pressure. If
/// the COM lies outside the points' hull no such pressure exists, and the nearest one reached
/// in the iteration budget is used.
fn pressure_at_com(points: &[V2]) -> Vec<SupportPoint> {
    let loads_for = |b: V2| -> Vec<f64> {
        let top = points
            .iter()
            .map(|p| b.dot(*p))
            .fold(f64::NEG_INFINITY, f64::max);
        let raw: Vec<f64> = points.iter().map(|p| (b.dot(*p) - top).exp()).collect();
        let total: f64 = raw.iter().sum();
        raw.into_iter().map(|w| w / total).collect()
    };
    let centre = |loads: &[f64]| -> V2 { points.iter().zip(loads).map(|(p, w)| *p * *w).sum() };
    let mut b = V2::ZERO;
    let mut loads = loads_for(b);
    for _ in 0..64 {
        let g = centre(&loads);
        if g.length() < 1e-13 {
            break;
        }
        let (mut sxx, mut sxy, mut syy) = (0.0, 0.0, 0.0);
        for (p, w) in points.iter().zip(&loads) {
            let d = *p - g;
            sxx += w * d.x * d.x;
            sxy += w * d.x * d.y;
            syy += w * d.y * d.y;
        }
        let det = sxx * syy - sxy * sxy;
        if det.abs() < 1e-300 {
            break;
        }
        let step = V2::new((syy * g.x - sxy * g.y) / det, (sxx * g.y - sxy * g.x) / det);
        // Damped: halve the step until the centre moves toward the COM.
        let mut scale = 1.0;
        loop {
            let trial = loads_for(b - step * scale);
            if centre(&trial).length() < g.length() || scale < 1e-6 {
                b -= step * scale;
                loads = trial;
                break;
            }
            scale /= 2.0;
        }
    }
    points
        .iter()
        .zip(loads)
        .map(|(&offset, load)| SupportPoint { offset, load })
        .collect()
}

/// Is `p` inside the outline (crossing rule)?
fn contains(outline: &[V2], p: V2) -> bool {
    let n = outline.len();
    let mut inside = false;
    for i in 0..n {
        let (a, b) = (outline[i], outline[(i + 1) % n]);
        if (a.y > p.y) != (b.y > p.y) {
            let x = a.x + (p.y - a.y) / (b.y - a.y) * (b.x - a.x);
            if p.x < x {
                inside = !inside;
            }
        }
    }
    inside
}

#[cfg(test)]
mod tests {
    use super::*;

    fn frame() -> GraspFrame {
        GraspFrame::new(
            Point::origin(),
            Vector::new(0.0, 1.0),
            Vector::new(1.0, 0.0),
            1.0,
        )
    }

    #[test]
    fn a_rectangle_has_the_textbook_inertia_and_its_pressure_centre_at_the_com() {
        let rect = [
            Point::new(0.0, 0.0),
            Point::new(4.0, 0.0),
            Point::new(4.0, 2.0),
            Point::new(0.0, 2.0),
        ];
        let body = PartBody::new(&frame(), &rect, Point::new(2.0, 1.0), 32).unwrap();
        // (a^2 + b^2) / 12 for mass 1.
        assert!((body.inertia - 20.0 / 12.0).abs() < 1e-12);
        let centre: V2 = body.support.iter().map(|s| s.offset * s.load).sum();
        assert!(centre.length() < 1e-9, "{centre:?}");
        // An off-centre COM moves the pressure centre with it.
        let body = PartBody::new(&frame(), &rect, Point::new(2.6, 1.2), 32).unwrap();
        let centre: V2 = body.support.iter().map(|s| s.offset * s.load).sum();
        assert!(centre.length() < 1e-9, "{centre:?}");
    }

    #[test]
    fn a_mirrored_frame_keeps_the_outline_counter_clockwise() {
        let left = GraspFrame::new(
            Point::origin(),
            Vector::new(0.0, 1.0),
            Vector::new(-1.0, 0.0),
            1.0,
        );
        assert!(left.mirrored());
        let tri = [
            Point::new(0.0, 0.0),
            Point::new(3.0, 0.0),
            Point::new(0.0, 3.0),
        ];
        let body = PartBody::new(&left, &tri, Point::new(1.0, 1.0), 16).unwrap();
        assert!(signed_area(&body.outline) > 0.0);
        assert_eq!(
            left.to_part(left.to_frame(Point::new(1.5, 2.0))),
            Point::new(1.5, 2.0)
        );
    }

    #[test]
    fn a_thin_bar_still_gets_support_points() {
        let bar = [
            Point::new(0.0, 0.0),
            Point::new(10.0, 0.0),
            Point::new(10.0, 0.05),
            Point::new(0.0, 0.05),
        ];
        let body = PartBody::new(&frame(), &bar, Point::new(5.0, 0.025), 32).unwrap();
        assert!(body.support.len() >= 16, "{}", body.support.len());
    }
}
