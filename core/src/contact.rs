//! f_C: where the first jaw actually touches a (perturbed) part.
//!
//! The jaw is a flat face of width `w`, perpendicular to the approach direction `d`, whose near
//! corner runs along the approach line through the grasp's contact point `p`. Coming from
//! infinity along `d`, it sweeps the band `{x : 0 <= (x - p).tau <= w}`; the first contact is the
//! part point in the band with the smallest travel `(x - p).d` (model notes, "f_C").
//!
//! Jaw coordinates: `u = (x - p).tau` across the face (0 at the near corner, `w` at the far
//! corner), `s = (x - p).d` along the approach. Points within `length_tolerance` of the smallest
//! travel all touch at once; that is how line and multi-point contacts are recognised, and how a
//! vertex within the tolerance of a band boundary is told apart from one strictly inside.
//!
//! ```
//! use grasp_core::candidates::{Grasp, JawSide};
//! use grasp_core::contact::{ContactKind, Jaw, first_contact};
//! use grasp_core::geometry::{Point, Vector};
//! let square = [Point::new(0.0, 0.0), Point::new(10.0, 0.0), Point::new(10.0, 10.0), Point::new(0.0, 10.0)];
//! // Push the bottom edge upward with the jaw extending to -x from p = (5, 0): a line contact.
//! let grasp = Grasp { id: 0, contact: Point::new(5.0, 0.0), approach: Vector::new(0.0, 1.0),
//!                     jaw_side: JawSide::Left, phi: 0.0, edge: 0, filtered_edge: 0 };
//! let contact = first_contact(&square, &Jaw::new(&grasp, 3.0), 1e-9).unwrap();
//! assert_eq!(contact.kind, ContactKind::Line { edge: 0 });
//! assert_eq!((contact.span.0, contact.span.1), (0.0, 3.0));
//! ```

use arrayvec::ArrayVec;

use crate::candidates::Grasp;
use crate::geometry::{Point, Vector};

/// Which corner of the jaw face touches.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum JawCorner {
    /// The corner on the approach line (`u = 0`).
    Near,
    /// The corner a jaw width away (`u = w`).
    Far,
}

/// The kind of first contact.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum ContactKind {
    /// A jaw corner touches the interior of an edge (contact normal: the edge's inward normal).
    CornerOnEdge { edge: usize, corner: JawCorner },
    /// A part vertex strictly inside the band touches the face (contact normal: `d`).
    FaceOnVertex { vertex: usize },
    /// An edge parallel to the face touches along a segment (contact angle 0).
    Line { edge: usize },
    /// Several separate points touch at once (for example two collinear edges, or two vertices
    /// at equal height); `Contact::span` covers them.
    MultiPoint,
    /// A jaw corner meets a vertex: the contact normal is undefined, the analysis fails it.
    CornerOnVertex { vertex: usize, corner: JawCorner },
}

/// The first contact of a jaw with a part.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Contact {
    pub kind: ContactKind,
    /// The touching point with the smallest `u` (for single-point contacts, the contact point).
    pub point: Point,
    /// Travel `s` of the face from the approach line's reference point `p` when it touches.
    pub travel: f64,
    /// Smallest and largest `u` of the touching points, in `[0, w]`.
    pub span: (f64, f64),
    /// tan of the contact angle theta between the face and the touched edge (theta in
    /// `[0, pi/2]`), for corner-on-edge contacts, and exactly 0 for line contacts; `None` for
    /// vertex and multi-point contacts. Kept as a tangent because the push conditions compare
    /// `r tan(theta)` with lengths, and an arctangent per contact would dominate f_C's cost.
    pub tan_theta: Option<f64>,
}

impl Contact {
    /// The contact angle theta in radians, where defined.
    pub fn theta(&self) -> Option<f64> {
        self.tan_theta.map(f64::atan)
    }
}

/// The first jaw of a grasp, as a face in the world (part) frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Jaw {
    /// The near corner's reference point on the approach line (the grasp's `p`).
    pub origin: Point,
    /// Unit approach direction `d`.
    pub approach: Vector,
    /// Unit vector `tau` from the near corner toward the far corner.
    pub across: Vector,
    /// Face width `w`.
    pub width: f64,
}

impl Jaw {
    pub fn new(grasp: &Grasp, width: f64) -> Jaw {
        Jaw {
            origin: grasp.contact,
            approach: grasp.approach,
            across: grasp.jaw_direction(),
            width,
        }
    }

    /// Jaw coordinates `(u, s)` of a point.
    #[inline]
    pub fn coordinates(&self, x: Point) -> (f64, f64) {
        let r = x - self.origin;
        (r.dot(&self.across), r.dot(&self.approach))
    }

    /// The world point at jaw coordinates `(u, s)`.
    #[inline]
    pub fn point_at(&self, u: f64, s: f64) -> Point {
        self.origin + self.across * u + self.approach * s
    }
}

/// What one end of an edge's in-band part is.
#[derive(Debug, Clone, Copy, PartialEq)]
enum EndFeature {
    Vertex(usize),
    /// The edge crosses a band boundary here: a jaw corner lies on the edge's interior.
    Boundary(JawCorner),
}

/// The in-band part of edge `a -> b` as its two ends `(u, s, feature)`, or `None` when the edge
/// lies outside the band.
#[inline]
fn clip_edge(
    (ua, sa): (f64, f64),
    (ub, sb): (f64, f64),
    a: usize,
    b: usize,
    width: f64,
) -> Option<[(f64, f64, EndFeature); 2]> {
    if (ua < 0.0 && ub < 0.0) || (ua > width && ub > width) {
        return None;
    }
    let end = |u_boundary: f64, corner: JawCorner| {
        (
            u_boundary,
            boundary_travel((ua, sa), (ub, sb), u_boundary),
            EndFeature::Boundary(corner),
        )
    };
    let start = if ua < 0.0 {
        end(0.0, JawCorner::Near)
    } else if ua > width {
        end(width, JawCorner::Far)
    } else {
        (ua, sa, EndFeature::Vertex(a))
    };
    let finish = if ub < 0.0 {
        end(0.0, JawCorner::Near)
    } else if ub > width {
        end(width, JawCorner::Far)
    } else {
        (ub, sb, EndFeature::Vertex(b))
    };
    Some([start, finish])
}

/// Travel `s` where edge `a -> b` crosses the band boundary `u = boundary` (the edge must cross
/// it). Both passes of [`first_contact`] use this one formula, so they agree to the last bit.
#[inline]
fn boundary_travel((ua, sa): (f64, f64), (ub, sb): (f64, f64), boundary: f64) -> f64 {
    sa + (sb - sa) * ((boundary - ua) / (ub - ua))
}

/// f_C: the first contact of `jaw` with the polygon `vertices` (counter-clockwise, edge `i` from
/// vertex `i` to `i + 1`), or `None` when the band misses the part.
pub fn first_contact(vertices: &[Point], jaw: &Jaw, length_tolerance: f64) -> Option<Contact> {
    let n = vertices.len();
    if n < 3 {
        return None;
    }
    let w = jaw.width;
    let tol = length_tolerance;
    let edge_before = |i: usize| if i == 0 { n - 1 } else { i - 1 };

    // One pass: the smallest travel over every edge's in-band part (s is linear along an edge,
    // so its minimum is at an end of the clipped segment), keeping the clipped edges that come
    // within the tolerance of the best so far. An edge whose nearer end is beyond that cannot
    // matter. Coordinates are computed on the fly with a carried predecessor: no buffer, no
    // bounds checks, in the hottest loop of the analysis.
    let mut records: ArrayVec<Record, MAX_RECORDS> = ArrayVec::new();
    let mut overflow = false;
    let mut travel = f64::INFINITY;
    let mut a = jaw.coordinates(vertices[n - 1]);
    for (i, v) in vertices.iter().enumerate() {
        let b = jaw.coordinates(*v);
        if a.1.min(b.1) <= travel + tol
            && let Some(ends) = clip_edge(a, b, edge_before(i), i, w)
        {
            let low = ends[0].1.min(ends[1].1);
            if low <= travel + tol {
                if low < travel - tol {
                    records.retain(|r| r.low() <= low + tol);
                }
                travel = travel.min(low);
                overflow |= records
                    .try_push(Record {
                        edge: edge_before(i),
                        ends,
                    })
                    .is_err();
            }
        }
        a = b;
    }
    if !travel.is_finite() {
        return None;
    }
    if overflow {
        // Many features within the tolerance of each other (a finely serrated edge parallel
        // to the jaw): collect them all in a second pass.
        records.clear();
        let mut all = Vec::new();
        let mut a = jaw.coordinates(vertices[n - 1]);
        for (i, v) in vertices.iter().enumerate() {
            let b = jaw.coordinates(*v);
            if let Some(ends) = clip_edge(a, b, edge_before(i), i, w) {
                all.push(Record {
                    edge: edge_before(i),
                    ends,
                });
            }
            a = b;
        }
        return classify(vertices, jaw, travel, tol, all.iter());
    }
    classify(vertices, jaw, travel, tol, records.iter())
}

/// What bounds one jaw's first contact on any outline near a nominal one: every nominal edge's
/// extent across the jaw (`u`) and its nearest travel (`s`), the edges ordered by that travel.
///
/// A vertex moved by at most `D` from its nominal place moves by at most `D` in each jaw
/// coordinate, and an edge's in-band travel is never below its nearer end's, so an edge whose
/// nominal extent lies more than `D` outside the band is not in it, and one whose nearest
/// nominal travel lies more than `D` beyond a travel already found cannot touch. With these
/// bounds [`first_contact_near`] visits the few edges that can touch instead of all of them:
/// a candidate set's jaws are fixed, so the bounds are worked out once per job.
#[derive(Debug, Clone, PartialEq)]
pub struct ContactBounds {
    /// Nominal edges in increasing order of `s_low`.
    edges: Vec<EdgeBounds>,
    /// A length beyond the rounding of any jaw coordinate of the nominal outline.
    slack: f64,
}

/// One nominal edge (from vertex `edge` to the next) in jaw coordinates.
#[derive(Debug, Clone, Copy, PartialEq)]
struct EdgeBounds {
    edge: usize,
    u_low: f64,
    u_high: f64,
    s_low: f64,
}

impl ContactBounds {
    /// The bounds of `jaw` on the outline `nominal`.
    pub fn new(nominal: &[Point], jaw: &Jaw) -> ContactBounds {
        let n = nominal.len();
        let coordinates: Vec<(f64, f64)> = nominal.iter().map(|&v| jaw.coordinates(v)).collect();
        let mut edges: Vec<EdgeBounds> = (0..n)
            .map(|edge| {
                let (ua, sa) = coordinates[edge];
                let (ub, sb) = coordinates[(edge + 1) % n];
                EdgeBounds {
                    edge,
                    u_low: ua.min(ub),
                    u_high: ua.max(ub),
                    s_low: sa.min(sb),
                }
            })
            .collect();
        edges.sort_by(|a, b| a.s_low.total_cmp(&b.s_low).then(a.edge.cmp(&b.edge)));
        // Jaw coordinates are rounded to about 1e-16 of the lengths involved; a billionth of
        // the outline's reach from the jaw's origin is far beyond that and far below any
        // tolerance the model uses.
        let reach = coordinates
            .iter()
            .map(|&(u, s)| u.abs() + s.abs())
            .fold(jaw.width, f64::max);
        ContactBounds {
            edges,
            slack: 1e-9 * (1.0 + reach),
        }
    }
}

/// [`first_contact`] on an outline whose every vertex lies within `displacement` of the nominal
/// outline `bounds` were made on (vertex for vertex): the same contact to the last bit, from the
/// edges that can touch. `first_contact`'s result depends only on the smallest in-band travel
/// and on the edges that touch within the tolerance of it, in edge order; the edges skipped
/// are out of the band or beyond that travel by more than the tolerance (see
/// [`ContactBounds`]), and the edges kept are put back in `first_contact`'s order.
pub fn first_contact_near(
    vertices: &[Point],
    jaw: &Jaw,
    length_tolerance: f64,
    bounds: &ContactBounds,
    displacement: f64,
) -> Option<Contact> {
    let n = vertices.len();
    if n < 3 || n != bounds.edges.len() || !displacement.is_finite() {
        return first_contact(vertices, jaw, length_tolerance);
    }
    let w = jaw.width;
    let tol = length_tolerance;
    let reach = displacement * (1.0 + 1e-9) + bounds.slack;
    let mut records: ArrayVec<Record, MAX_RECORDS> = ArrayVec::new();
    let mut travel = f64::INFINITY;
    for edge in &bounds.edges {
        if edge.s_low - reach > travel + tol {
            // This edge and every later one lie beyond the travel found.
            break;
        }
        if edge.u_high + reach < 0.0 || edge.u_low - reach > w {
            continue;
        }
        let (i, j) = (edge.edge, (edge.edge + 1) % n);
        let (a, b) = (jaw.coordinates(vertices[i]), jaw.coordinates(vertices[j]));
        // The tests of first_contact's pass, on this edge.
        if a.1.min(b.1) <= travel + tol
            && let Some(ends) = clip_edge(a, b, i, j, w)
        {
            let low = ends[0].1.min(ends[1].1);
            if low <= travel + tol {
                if low < travel - tol {
                    records.retain(|r| r.low() <= low + tol);
                }
                travel = travel.min(low);
                if records.try_push(Record { edge: i, ends }).is_err() {
                    return first_contact(vertices, jaw, length_tolerance);
                }
            }
        }
    }
    if !travel.is_finite() {
        return None;
    }
    // first_contact visits edge n - 1 (closing the outline) first, then 0, 1, ...
    records.sort_unstable_by_key(|r| (r.edge + 1) % n);
    classify(vertices, jaw, travel, tol, records.iter())
}

/// Most clipped edges kept near the best travel in the single pass of [`first_contact`].
const MAX_RECORDS: usize = 16;

/// An edge's in-band part.
#[derive(Debug, Clone, Copy)]
struct Record {
    edge: usize,
    ends: [(f64, f64, EndFeature); 2],
}

impl Record {
    fn low(&self) -> f64 {
        self.ends[0].1.min(self.ends[1].1)
    }
}

/// What touches the jaw at one travel: the extent of every touching point along the jaw, the
/// first edge that touches with both in-band ends, and the touching point nearest the near
/// corner.
struct Touching {
    u_lo: f64,
    u_hi: f64,
    line_edge: Option<usize>,
    /// Along the jaw, the feature it is, and its edge.
    first: (f64, EndFeature, usize),
}

impl Touching {
    /// Gather what touches within `limit` of the jaw's travel from the clipped edges.
    fn gather<'r>(
        records: impl Iterator<Item = &'r Record>,
        limit: f64,
        length_tolerance: f64,
    ) -> Option<Touching> {
        let touches = |s: f64| s <= limit;
        let mut u_lo = f64::INFINITY;
        let mut u_hi = f64::NEG_INFINITY;
        let mut line_edge = None;
        let mut lowest: Option<(f64, EndFeature, usize)> = None;
        for record in records {
            let [first, second] = record.ends;
            let edge = record.edge;
            if touches(first.1)
                && touches(second.1)
                && (second.0 - first.0).abs() > length_tolerance
            {
                line_edge.get_or_insert(edge);
            }
            for (u, s, feature) in [first, second] {
                if touches(s) {
                    u_lo = u_lo.min(u);
                    u_hi = u_hi.max(u);
                    if lowest.is_none_or(|(lu, _, _)| u < lu) {
                        lowest = Some((u, feature, edge));
                    }
                }
            }
        }
        Some(Touching {
            u_lo,
            u_hi,
            line_edge,
            first: lowest?,
        })
    }
}

/// Classify the first contact at `travel` from the clipped edges that may touch (in edge
/// order): the extent of everything touching within the tolerance, the touching point nearest
/// the near corner, and the first edge that touches along its whole in-band part.
fn classify<'r>(
    vertices: &[Point],
    jaw: &Jaw,
    travel: f64,
    length_tolerance: f64,
    records: impl Iterator<Item = &'r Record>,
) -> Option<Contact> {
    let touching = Touching::gather(records, travel + length_tolerance, length_tolerance)?;
    let Touching {
        u_lo, u_hi, first, ..
    } = touching;
    let (u_first, _, _) = first;
    let point = jaw.point_at(u_first, travel);
    let span = (u_lo.max(0.0), u_hi.min(jaw.width));
    let (kind, tan_theta) = if let Some(edge) = touching.line_edge {
        if in_band_part_covers(vertices, jaw, edge, u_lo, u_hi, length_tolerance) {
            (ContactKind::Line { edge }, Some(0.0))
        } else {
            (ContactKind::MultiPoint, None)
        }
    } else if u_hi - u_lo > length_tolerance {
        (ContactKind::MultiPoint, None)
    } else {
        point_contact(vertices, jaw, (first, point), length_tolerance)
    };
    Some(Contact {
        kind,
        point,
        travel,
        span,
        tan_theta,
    })
}

/// A contact at one point `first` (along the jaw, its feature, its edge) at `point`: a face on
/// a vertex, a jaw corner on a vertex, or a jaw corner on an edge, with the contact angle's
/// tangent where it is decided.
fn point_contact(
    vertices: &[Point],
    jaw: &Jaw,
    ((u_first, feature, edge), point): ((f64, EndFeature, usize), Point),
    length_tolerance: f64,
) -> (ContactKind, Option<f64>) {
    let n = vertices.len();
    let w = jaw.width;
    let corner_at = |u: f64| {
        if u <= length_tolerance {
            JawCorner::Near
        } else {
            JawCorner::Far
        }
    };
    match feature {
        EndFeature::Vertex(vertex)
            if u_first > length_tolerance && u_first < w - length_tolerance =>
        {
            (ContactKind::FaceOnVertex { vertex }, None)
        }
        EndFeature::Vertex(vertex) => (
            ContactKind::CornerOnVertex {
                vertex,
                corner: corner_at(u_first),
            },
            None,
        ),
        EndFeature::Boundary(corner) => {
            // A corner within the tolerance of an edge's end is a corner on that vertex: its
            // contact normal is undecided.
            let ends = [edge, (edge + 1) % n];
            match ends
                .into_iter()
                .find(|&v| (vertices[v] - point).norm() <= length_tolerance)
            {
                Some(vertex) => (ContactKind::CornerOnVertex { vertex, corner }, None),
                None => {
                    let dir = vertices[(edge + 1) % n] - vertices[edge];
                    let slope = dir.dot(&jaw.approach).abs() / dir.dot(&jaw.across).abs();
                    (ContactKind::CornerOnEdge { edge, corner }, Some(slope))
                }
            }
        }
    }
}

/// Whether all touching points lie on edge `edge`'s in-band segment (a pure line contact) rather
/// than on it and on some separate feature at the same height.
fn in_band_part_covers(
    vertices: &[Point],
    jaw: &Jaw,
    edge: usize,
    u_lo: f64,
    u_hi: f64,
    length_tolerance: f64,
) -> bool {
    let n = vertices.len();
    let (ua, _) = jaw.coordinates(vertices[edge]);
    let (ub, _) = jaw.coordinates(vertices[(edge + 1) % n]);
    let lo = ua.min(ub).max(0.0);
    let hi = ua.max(ub).min(jaw.width);
    u_lo >= lo - length_tolerance && u_hi <= hi + length_tolerance
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::candidates::JawSide;
    use crate::geometry::rotate;

    fn pts(coords: &[(f64, f64)]) -> Vec<Point> {
        coords.iter().map(|&(x, y)| Point::new(x, y)).collect()
    }

    fn grasp(p: (f64, f64), d: Vector, side: JawSide) -> Grasp {
        Grasp {
            id: 0,
            contact: Point::new(p.0, p.1),
            approach: d.normalize(),
            jaw_side: side,
            phi: 0.0,
            edge: 0,
            filtered_edge: 0,
        }
    }

    fn rectangle() -> Vec<Point> {
        pts(&[(0.0, 0.0), (40.0, 0.0), (40.0, 20.0), (0.0, 20.0)])
    }

    #[test]
    fn rectangle_bottom_edge_at_any_angle() {
        // Approach the bottom edge at (20, 0) tilted by phi; the jaw extends to the side where the
        // edge recedes, so the near corner touches the edge at p itself, with theta = |phi|.
        let r = rectangle();
        for deg in [-60.0f64, -30.0, -15.0, -1.0, 1.0, 15.0, 30.0, 60.0] {
            let phi = deg.to_radians();
            let d = rotate(Vector::new(0.0, 1.0), -phi);
            let side = JawSide::for_approach_angle(phi);
            let g = grasp((20.0, 0.0), d, side);
            let c = first_contact(&r, &Jaw::new(&g, 5.0), 1e-9).expect("touches");
            assert_eq!(
                c.kind,
                ContactKind::CornerOnEdge {
                    edge: 0,
                    corner: JawCorner::Near
                },
                "{deg}"
            );
            assert!((c.point - Point::new(20.0, 0.0)).norm() < 1e-9);
            assert!(c.travel.abs() < 1e-9);
            assert!((c.theta().expect("edge contact") - phi.abs()).abs() < 1e-12);
        }
    }

    #[test]
    fn wrong_side_jaw_touches_with_its_far_corner() {
        // phi = +15 deg but the jaw extends to the left: the far corner hits the edge first.
        let r = rectangle();
        let phi = 15f64.to_radians();
        let d = rotate(Vector::new(0.0, 1.0), -phi);
        let g = grasp((20.0, 0.0), d, JawSide::Left);
        let c = first_contact(&r, &Jaw::new(&g, 5.0), 1e-9).expect("touches");
        assert_eq!(
            c.kind,
            ContactKind::CornerOnEdge {
                edge: 0,
                corner: JawCorner::Far
            }
        );
        assert!(c.travel < 0.0);
        assert!(c.point.y.abs() < 1e-9 && c.point.x < 20.0);
    }

    #[test]
    fn square_push_is_a_line_contact_clipped_by_the_edge_end() {
        let r = rectangle();
        // From p = (3, 0) the left-extending jaw of width 5 overhangs the corner at x = 0.
        let g = grasp((3.0, 0.0), Vector::new(0.0, 1.0), JawSide::Left);
        let c = first_contact(&r, &Jaw::new(&g, 5.0), 1e-9).expect("touches");
        assert_eq!(c.kind, ContactKind::Line { edge: 0 });
        assert_eq!(c.span, (0.0, 3.0));
        assert_eq!(c.theta(), Some(0.0));
    }

    #[test]
    fn protruding_feature_is_hit_first() {
        // A rectangle with a tab sticking down at x in [10, 14]; a jaw at p = (16, 0) extending
        // left with width 8 meets the tab's bottom edge before the main edge.
        let part = pts(&[
            (0.0, 0.0),
            (10.0, 0.0),
            (10.0, -3.0),
            (14.0, -3.0),
            (14.0, 0.0),
            (40.0, 0.0),
            (40.0, 20.0),
            (0.0, 20.0),
        ]);
        let g = grasp((16.0, 0.0), Vector::new(0.0, 1.0), JawSide::Left);
        let c = first_contact(&part, &Jaw::new(&g, 8.0), 1e-9).expect("touches");
        assert_eq!(c.kind, ContactKind::Line { edge: 2 });
        assert!((c.travel + 3.0).abs() < 1e-12);
        assert!((c.span.0 - 2.0).abs() < 1e-12 && (c.span.1 - 6.0).abs() < 1e-12);
    }

    #[test]
    fn face_on_vertex() {
        // A diamond pushed upward from below: its bottom vertex is inside the band.
        let diamond = pts(&[(0.0, -10.0), (10.0, 0.0), (0.0, 10.0), (-10.0, 0.0)]);
        let g = grasp((2.0, -20.0), Vector::new(0.0, 1.0), JawSide::Left);
        let c = first_contact(&diamond, &Jaw::new(&g, 5.0), 1e-9).expect("touches");
        assert_eq!(c.kind, ContactKind::FaceOnVertex { vertex: 0 });
        assert!((c.point - Point::new(0.0, -10.0)).norm() < 1e-12);
        assert!((c.travel - 10.0).abs() < 1e-12);
        assert_eq!(c.theta(), None);
        // Move the band so the vertex sits on its boundary: a corner meets the vertex.
        let g = grasp((0.0, -20.0), Vector::new(0.0, 1.0), JawSide::Left);
        let c = first_contact(&diamond, &Jaw::new(&g, 5.0), 1e-9).expect("touches");
        assert_eq!(
            c.kind,
            ContactKind::CornerOnVertex {
                vertex: 0,
                corner: JawCorner::Near
            }
        );
    }

    #[test]
    fn many_touching_features_take_the_second_pass() {
        // A comb whose 20 teeth end on one line: more touching edges than the single pass keeps.
        let mut comb = vec![Point::new(0.0, 0.0)];
        for k in 0..20 {
            let x = 2.0 * k as f64;
            comb.push(Point::new(x + 1.0, 0.0));
            comb.push(Point::new(x + 1.0, 1.0));
            comb.push(Point::new(x + 2.0, 1.0));
            comb.push(Point::new(x + 2.0, 0.0));
        }
        comb.push(Point::new(41.0, 0.0));
        comb.push(Point::new(41.0, 10.0));
        comb.push(Point::new(0.0, 10.0));
        let g = grasp((0.0, -5.0), Vector::new(0.0, 1.0), JawSide::Right);
        let c = first_contact(&comb, &Jaw::new(&g, 41.0), 1e-9).expect("touches");
        assert_eq!(c.kind, ContactKind::MultiPoint);
        assert_eq!(c.span, (0.0, 41.0));
        assert!((c.travel - 5.0).abs() < 1e-12);
    }

    #[test]
    fn two_separate_points_and_no_contact() {
        // A U-channel pushed on its two arm tips: two collinear edges touch at once.
        let u = pts(&[
            (0.0, 0.0),
            (30.0, 0.0),
            (30.0, 20.0),
            (24.0, 20.0),
            (24.0, 6.0),
            (6.0, 6.0),
            (6.0, 20.0),
            (0.0, 20.0),
        ]);
        let g = grasp((28.0, 30.0), Vector::new(0.0, -1.0), JawSide::Right);
        let c = first_contact(&u, &Jaw::new(&g, 26.0), 1e-9).expect("touches");
        assert_eq!(c.kind, ContactKind::MultiPoint);
        assert!((c.span.0 - 0.0).abs() < 1e-12 && (c.span.1 - 26.0).abs() < 1e-12);
        // A band entirely beside the part.
        let g = grasp((50.0, -10.0), Vector::new(0.0, 1.0), JawSide::Right);
        assert_eq!(first_contact(&u, &Jaw::new(&g, 5.0), 1e-9), None);
    }
}
