//! Plane geometry shared by every algorithm: points, exact orientation, polygon area and
//! centroid, and the simple-polygon test used both to validate parts and to accept perturbations.
//!
//! Orientation signs come from [`robust::orient2d`] (Shewchuk's adaptive exact predicate), so the
//! simple-polygon test never misjudges a near-degenerate perturbation because of rounding.
//!
//! ```
//! use grasp_core::geometry::{Point, first_self_intersection, signed_area};
//! let square = [Point::new(0.0, 0.0), Point::new(1.0, 0.0), Point::new(1.0, 1.0), Point::new(0.0, 1.0)];
//! assert_eq!(signed_area(&square), 1.0);
//! assert_eq!(first_self_intersection(&square), None);
//! let bow_tie = [Point::new(0.0, 0.0), Point::new(1.0, 1.0), Point::new(1.0, 0.0), Point::new(0.0, 1.0)];
//! assert_eq!(first_self_intersection(&bow_tie), Some((0, 2)));
//! ```

use std::ops::ControlFlow;

/// A point in the part's plane (part units).
pub type Point = nalgebra::Point2<f64>;
/// A displacement or direction in the part's plane.
pub type Vector = nalgebra::Vector2<f64>;

/// Above this many edges the simple-polygon test sweeps edges sorted by x instead of trying all
/// pairs; below it the all-pairs loop with a bounding-box reject is faster (no sort, no allocation).
const BRUTE_FORCE_EDGE_LIMIT: usize = 64;

/// z-component of the cross product `a x b`.
#[inline]
pub fn cross(a: Vector, b: Vector) -> f64 {
    a.x * b.y - a.y * b.x
}

/// `v` rotated a quarter turn counter-clockwise.
#[inline]
pub fn perp_ccw(v: Vector) -> Vector {
    Vector::new(-v.y, v.x)
}

/// `v` rotated a quarter turn clockwise.
#[inline]
pub fn perp_cw(v: Vector) -> Vector {
    Vector::new(v.y, -v.x)
}

/// `v` rotated by `angle` radians counter-clockwise.
#[inline]
pub fn rotate(v: Vector, angle: f64) -> Vector {
    let (s, c) = angle.sin_cos();
    Vector::new(c * v.x - s * v.y, s * v.x + c * v.y)
}

/// Exact orientation of `c` relative to the directed line `a -> b`: positive when `c` lies to
/// the left (counter-clockwise turn), negative to the right, exactly zero when collinear.
#[inline]
pub fn orient(a: Point, b: Point, c: Point) -> f64 {
    robust::orient2d(
        robust::Coord { x: a.x, y: a.y },
        robust::Coord { x: b.x, y: b.y },
        robust::Coord { x: c.x, y: c.y },
    )
}

/// Twice the signed area would overflow less, but the area itself is what users read; positive
/// for counter-clockwise vertex order.
pub fn signed_area(vertices: &[Point]) -> f64 {
    let n = vertices.len();
    if n < 3 {
        return 0.0;
    }
    // Shoelace about the first vertex keeps the terms small for parts far from the origin.
    let origin = vertices[0];
    let mut twice_area = 0.0;
    for i in 1..n - 1 {
        twice_area += cross(vertices[i] - origin, vertices[i + 1] - origin);
    }
    0.5 * twice_area
}

/// Area centroid of a simple polygon with nonzero area.
pub fn area_centroid(vertices: &[Point]) -> Point {
    let origin = vertices[0];
    let mut twice_area = 0.0;
    let mut weighted = Vector::zeros();
    for i in 1..vertices.len() - 1 {
        let a = vertices[i] - origin;
        let b = vertices[i + 1] - origin;
        let w = cross(a, b);
        twice_area += w;
        weighted += (a + b) * w;
    }
    origin + weighted / (3.0 * twice_area)
}

/// Does `p`, known to be collinear with segment `a b`, lie on that closed segment?
#[inline]
fn collinear_point_on_segment(a: Point, b: Point, p: Point) -> bool {
    p.x >= a.x.min(b.x) && p.x <= a.x.max(b.x) && p.y >= a.y.min(b.y) && p.y <= a.y.max(b.y)
}

/// Do the closed segments `a b` and `c d` share any point? Exact.
pub fn segments_intersect(a: Point, b: Point, c: Point, d: Point) -> bool {
    let o1 = orient(c, d, a);
    let o2 = orient(c, d, b);
    let o3 = orient(a, b, c);
    let o4 = orient(a, b, d);
    if o1 * o2 < 0.0 && o3 * o4 < 0.0 {
        return true;
    }
    (o1 == 0.0 && collinear_point_on_segment(c, d, a))
        || (o2 == 0.0 && collinear_point_on_segment(c, d, b))
        || (o3 == 0.0 && collinear_point_on_segment(a, b, c))
        || (o4 == 0.0 && collinear_point_on_segment(a, b, d))
}

/// Edges `i -> i+1` and `i+1 -> i+2` share their middle vertex; they intersect elsewhere only
/// if the boundary folds straight back on itself (a zero-width spike).
#[inline]
fn adjacent_edges_fold_back(a: Point, b: Point, c: Point) -> bool {
    orient(a, b, c) == 0.0 && (b - a).dot(&(c - b)) < 0.0
}

/// An edge's axis-aligned bounding box.
#[derive(Debug, Clone, Copy, Default)]
struct EdgeBox {
    x_min: f64,
    x_max: f64,
    y_min: f64,
    y_max: f64,
}

impl EdgeBox {
    #[inline]
    fn of(a: Point, b: Point) -> EdgeBox {
        EdgeBox {
            x_min: a.x.min(b.x),
            x_max: a.x.max(b.x),
            y_min: a.y.min(b.y),
            y_max: a.y.max(b.y),
        }
    }

    /// [`boxes_overlap`] of the two edges (closed boxes). Without short-circuits: on an
    /// outline most pairs are apart, each for its own one of the four reasons, which a branch
    /// per test would mispredict.
    #[inline]
    fn overlaps(&self, other: &EdgeBox) -> bool {
        (self.x_max >= other.x_min)
            & (other.x_max >= self.x_min)
            & (self.y_max >= other.y_min)
            & (other.y_max >= self.y_min)
    }
}

#[inline]
fn boxes_overlap(a: Point, b: Point, c: Point, d: Point) -> bool {
    a.x.max(b.x) >= c.x.min(d.x)
        && c.x.max(d.x) >= a.x.min(b.x)
        && a.y.max(b.y) >= c.y.min(d.y)
        && c.y.max(d.y) >= a.y.min(b.y)
}

/// The first pair of edges `(i, j)`, `i < j`, that touch where a simple polygon's edges must not
/// (any contact between non-adjacent edges, or a fold-back between adjacent ones), or `None` if
/// the closed polyline `vertices[0] -> ... -> vertices[n-1] -> vertices[0]` is simple.
///
/// Edge `i` runs from vertex `i` to vertex `i + 1` (mod n). Repeated consecutive vertices are the
/// caller's to reject first: a zero-length edge is reported as touching its neighbours' neighbours
/// only by accident.
pub fn first_self_intersection(vertices: &[Point]) -> Option<(usize, usize)> {
    let n = vertices.len();
    if n < 3 {
        return None;
    }
    let edge = |i: usize| (vertices[i], vertices[(i + 1) % n]);
    for i in 0..n {
        let (a, b) = edge(i);
        let c = vertices[(i + 2) % n];
        if adjacent_edges_fold_back(a, b, c) {
            let j = (i + 1) % n;
            return Some((i.min(j), i.max(j)));
        }
    }
    if n <= BRUTE_FORCE_EDGE_LIMIT {
        // The same test as `boxes_overlap` then `segments_intersect` for each pair in order,
        // each edge's box computed once (on the stack) instead of twice per pair: the box test
        // is most of the work on an outline whose edges are apart.
        let mut boxes = [EdgeBox::default(); BRUTE_FORCE_EDGE_LIMIT];
        for (i, slot) in boxes.iter_mut().enumerate().take(n) {
            let (a, b) = edge(i);
            *slot = EdgeBox::of(a, b);
        }
        for i in 0..n {
            let (a, b) = edge(i);
            // Skip j = i + 1 (adjacent), and for i = 0 skip the last edge (adjacent through v0).
            let last = if i == 0 { n - 1 } else { n };
            for j in i + 2..last {
                if boxes[i].overlaps(&boxes[j]) {
                    let (c, d) = edge(j);
                    if segments_intersect(a, b, c, d) {
                        return Some((i, j));
                    }
                }
            }
        }
        return None;
    }
    sweep_self_intersection(vertices)
}

/// The non-adjacent edge pairs of a simple nominal outline, nearest first, for testing displaced
/// copies of it: a vertex moved by at most `D` moves every point of its edges by at most `D`
/// (each is a mean of its ends), so two edges more than `2 D` apart on the nominal outline
/// cannot touch on the copy, and only the pairs nearer than that need the exact test.
/// [`NearbyEdges::crosses_itself`] is [`has_self_intersection`], to the last answer, at a
/// fraction of its cost for the small tolerances of real parts.
#[derive(Debug, Clone, PartialEq)]
pub struct NearbyEdges {
    nominal: Vec<Point>,
    /// `(distance apart on the nominal outline, i, j)`, `i < j` non-adjacent, nearest first.
    pairs: Vec<(f64, u16, u16)>,
    /// `(displacement below which the outline cannot fold back at vertex m, m)`, smallest
    /// first (see [`fold_free_displacement`]).
    folds: Vec<(f64, u16)>,
    /// A length beyond the rounding of any distance computed here.
    slack: f64,
}

impl NearbyEdges {
    /// The pairs of `nominal`, or `None` for an outline beyond the all-pairs limit (there the
    /// sweep of [`has_self_intersection`] is the faster test) or of fewer than 4 vertices.
    pub fn new(nominal: &[Point]) -> Option<NearbyEdges> {
        let n = nominal.len();
        if !(4..=BRUTE_FORCE_EDGE_LIMIT).contains(&n) {
            return None;
        }
        let edge = |i: usize| (nominal[i], nominal[(i + 1) % n]);
        let mut pairs = Vec::with_capacity(n * (n - 3) / 2);
        for i in 0..n {
            let last = if i == 0 { n - 1 } else { n };
            for j in i + 2..last {
                let ((a, b), (c, d)) = (edge(i), edge(j));
                let apart = if segments_intersect(a, b, c, d) {
                    0.0
                } else {
                    [
                        closest_on_segment(a, c, d).0,
                        closest_on_segment(b, c, d).0,
                        closest_on_segment(c, a, b).0,
                        closest_on_segment(d, a, b).0,
                    ]
                    .into_iter()
                    .fold(f64::INFINITY, f64::min)
                };
                // n <= 64 fits in u16.
                pairs.push((apart, i as u16, j as u16));
            }
        }
        pairs.sort_by(|p, q| p.0.total_cmp(&q.0).then((p.1, p.2).cmp(&(q.1, q.2))));
        let mut folds: Vec<(f64, u16)> = (0..n)
            .map(|m| {
                let (a, b, c) = (nominal[(m + n - 1) % n], nominal[m], nominal[(m + 1) % n]);
                (fold_free_displacement(a, b, c), m as u16)
            })
            .collect();
        folds.sort_by(|p, q| p.0.total_cmp(&q.0).then(p.1.cmp(&q.1)));
        let reach = nominal
            .iter()
            .map(|v| v.x.abs() + v.y.abs())
            .fold(0.0, f64::max);
        Some(NearbyEdges {
            nominal: nominal.to_vec(),
            pairs,
            folds,
            slack: 1e-9 * (1.0 + reach),
        })
    }

    /// Whether `vertices`, vertex for vertex a displaced copy of the nominal outline, is not
    /// simple: [`has_self_intersection`]'s answer, testing only the pairs its displacement
    /// lets touch (every pair, if the copy has another vertex count).
    pub fn crosses_itself(&self, vertices: &[Point]) -> bool {
        let n = vertices.len();
        if n != self.nominal.len() {
            return has_self_intersection(vertices);
        }
        let edge = |i: usize| (vertices[i], vertices[(i + 1) % n]);
        let displacement = largest_displacement(vertices, &self.nominal);
        let folds = self
            .folds
            .iter()
            .take_while(|&&(free_below, _)| free_below <= displacement)
            .any(|&(_, m)| {
                let m = usize::from(m);
                let (a, b, c) = (
                    vertices[(m + n - 1) % n],
                    vertices[m],
                    vertices[(m + 1) % n],
                );
                adjacent_edges_fold_back(a, b, c)
            });
        if folds {
            return true;
        }
        let reach = 2.0 * displacement * (1.0 + 1e-9) + self.slack;
        self.pairs
            .iter()
            .take_while(|&&(apart, _, _)| apart <= reach)
            .any(|&(_, i, j)| {
                let ((a, b), (c, d)) = (edge(usize::from(i)), edge(usize::from(j)));
                boxes_overlap(a, b, c, d) && segments_intersect(a, b, c, d)
            })
    }
}

/// How far the farthest vertex of `vertices` lies from its counterpart in `nominal` (vertex for
/// vertex): the bound every shortcut for outlines near a nominal one is taken from.
pub fn largest_displacement(vertices: &[Point], nominal: &[Point]) -> f64 {
    vertices
        .iter()
        .zip(nominal)
        .map(|(v, nominal)| (v - nominal).norm())
        .fold(0.0, f64::max)
}

/// A displacement of every vertex below which the nominal corner `a b c` cannot fold back
/// (edge `b c` turning straight back along `a b`): a segment of length `L` whose ends move by
/// at most `D < L / 2` turns by at most `asin(2 D / L) <= pi D / L`, and folding back needs the
/// two edges to turn by `pi - theta` between them, `theta` the nominal turn at `b`. Kept a
/// millionth below that bound, and at most a quarter of the shorter edge.
fn fold_free_displacement(a: Point, b: Point, c: Point) -> f64 {
    let (first, second) = (b - a, c - b);
    let (l1, l2) = (first.norm(), second.norm());
    if l1 == 0.0 || l2 == 0.0 {
        return 0.0;
    }
    let turn = cross(first, second).abs().atan2(first.dot(&second));
    let bound = (std::f64::consts::PI - turn) / (std::f64::consts::PI * (1.0 / l1 + 1.0 / l2));
    (bound * (1.0 - 1e-6)).min(l1.min(l2) / 4.0).max(0.0)
}

/// Sort-and-sweep over x-extents: near-linear on real outlines, where few edges overlap in x.
/// Returns the lexicographically first intersecting pair, like the brute-force loop.
fn sweep_self_intersection(vertices: &[Point]) -> Option<(usize, usize)> {
    let mut best: Option<(usize, usize)> = None;
    let _visited_all = sweep_intersecting_pairs(vertices, |pair| {
        best = Some(best.map_or(pair, |current| current.min(pair)));
        ControlFlow::Continue(())
    });
    best
}

/// Whether the closed polygon `vertices` is *not* simple: the same test as
/// [`first_self_intersection`], but it stops at the first crossing it meets. A badly perturbed
/// outline crosses itself almost everywhere, so this answers in near-linear time where naming
/// the first pair would visit every crossing.
pub fn has_self_intersection(vertices: &[Point]) -> bool {
    let n = vertices.len();
    if n <= BRUTE_FORCE_EDGE_LIMIT {
        return first_self_intersection(vertices).is_some();
    }
    let folds = (0..n).any(|i| {
        adjacent_edges_fold_back(vertices[i], vertices[(i + 1) % n], vertices[(i + 2) % n])
    });
    folds || sweep_intersecting_pairs(vertices, |_| ControlFlow::Break(())).is_break()
}

/// Visit every pair `(lo, hi)` of non-adjacent edges that intersect, in sweep order, until the
/// visitor breaks.
fn sweep_intersecting_pairs(
    vertices: &[Point],
    mut visit: impl FnMut((usize, usize)) -> ControlFlow<()>,
) -> ControlFlow<()> {
    let n = vertices.len();
    let edge = |i: usize| (vertices[i], vertices[(i + 1) % n]);
    let mut order: Vec<usize> = (0..n).collect();
    let x_min = |i: usize| {
        let (a, b) = edge(i);
        a.x.min(b.x)
    };
    order.sort_by(|&i, &j| x_min(i).total_cmp(&x_min(j)));
    for (rank, &i) in order.iter().enumerate() {
        let (a, b) = edge(i);
        let x_max = a.x.max(b.x);
        for &j in &order[rank + 1..] {
            if x_min(j) > x_max {
                break;
            }
            let (lo, hi) = (i.min(j), i.max(j));
            let adjacent = hi == lo + 1 || (lo == 0 && hi == n - 1);
            if adjacent {
                continue;
            }
            let (c, d) = edge(j);
            if boxes_overlap(a, b, c, d) && segments_intersect(a, b, c, d) {
                visit((lo, hi))?;
            }
        }
    }
    ControlFlow::Continue(())
}

/// Distance from `p` to the closed segment `a b`, and the parameter `t in [0, 1]` of the closest
/// point `a + t (b - a)`.
pub fn closest_on_segment(p: Point, a: Point, b: Point) -> (f64, f64) {
    let ab = b - a;
    let len2 = ab.norm_squared();
    let t = if len2 > 0.0 {
        ((p - a).dot(&ab) / len2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    ((a + ab * t - p).norm(), t)
}

/// The point of a simple polygon's boundary nearest to `p`, with its distance, if `p` lies
/// outside the region the polygon encloses (`None` inside or on the boundary). Inside is
/// decided by the crossing number, in the same pass over the edges.
pub fn nearest_outside(vertices: &[Point], p: Point) -> Option<(f64, Point)> {
    let n = vertices.len();
    let mut inside = false;
    let mut nearest: Option<(f64, Point)> = None;
    for i in 0..n {
        let (a, b) = (vertices[i], vertices[(i + 1) % n]);
        let (distance, t) = closest_on_segment(p, a, b);
        if nearest.is_none_or(|(best, _)| distance < best) {
            nearest = Some((distance, a + (b - a) * t));
        }
        if (a.y > p.y) != (b.y > p.y) && p.x < a.x + (p.y - a.y) / (b.y - a.y) * (b.x - a.x) {
            inside = !inside;
        }
    }
    nearest.filter(|&(distance, _)| !inside && distance > 0.0)
}

/// A closed half-plane `{x : normal . x <= offset}`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HalfPlane {
    pub normal: Vector,
    pub offset: f64,
}

impl HalfPlane {
    /// The half-plane of points `x` with `(x - through) . normal <= 0`.
    pub fn through(through: Point, normal: Vector) -> HalfPlane {
        HalfPlane {
            normal,
            offset: normal.dot(&through.coords),
        }
    }

    /// Whether `point` lies in the half-plane (its boundary included).
    pub fn contains(&self, point: Point) -> bool {
        self.normal.dot(&point.coords) <= self.offset
    }

    /// `point`'s signed offset from the boundary, scaled by the normal's length: at most 0
    /// inside.
    #[inline]
    pub fn side(&self, point: Point) -> f64 {
        self.normal.dot(&point.coords) - self.offset
    }
}

/// The parameter range `[t0, t1]` of segment `a + t (b - a)`, `t in [0, 1]`, that lies inside
/// every half-plane and, if given, inside the closed disk `(centre, radius)`; `None` if empty.
pub fn clip_segment(
    a: Point,
    b: Point,
    half_planes: &[HalfPlane],
    disk: Option<(Point, f64)>,
) -> Option<(f64, f64)> {
    clip_between(
        a,
        b,
        half_planes.iter().map(|h| (h.side(a), h.side(b))),
        disk,
    )
}

/// [`clip_segment`] of every edge of the closed outline `vertices` (edge `i` from vertex `i` to
/// the next), in edge order, to the last bit, handing each non-empty range to `each` until it
/// breaks. Each vertex's side of each half-plane is worked out once, not once per edge it ends:
/// the scans of the push analysis clip whole outlines, and half their arithmetic was that.
pub fn clip_outline<const K: usize>(
    vertices: &[Point],
    half_planes: &[HalfPlane; K],
    disk: Option<(Point, f64)>,
    mut each: impl FnMut(usize, (f64, f64)) -> ControlFlow<()>,
) -> ControlFlow<()> {
    let Some(&first) = vertices.first() else {
        return ControlFlow::Continue(());
    };
    let sides_of = |p: Point| half_planes.map(|h| h.side(p));
    let first_sides = sides_of(first);
    let mut a = (first, first_sides);
    for i in 0..vertices.len() {
        let b = match vertices.get(i + 1) {
            Some(&next) => (next, sides_of(next)),
            None => (first, first_sides),
        };
        let sides = a.1.into_iter().zip(b.1);
        if let Some(range) = clip_between(a.0, b.0, sides, disk) {
            each(i, range)?;
        }
        a = b;
    }
    ControlFlow::Continue(())
}

/// The clipping of [`clip_segment`] from each half-plane's `(side of a, side of b)`.
#[inline]
fn clip_between(
    a: Point,
    b: Point,
    sides: impl Iterator<Item = (f64, f64)>,
    disk: Option<(Point, f64)>,
) -> Option<(f64, f64)> {
    let (mut t0, mut t1) = (0.0f64, 1.0f64);
    for (start, end) in sides {
        // Most edges lie wholly on one side of a plane: no division needed.
        if start > 0.0 && end > 0.0 {
            return None;
        }
        if start <= 0.0 && end <= 0.0 {
            continue;
        }
        let t = start / (start - end);
        if start > 0.0 {
            t0 = t0.max(t);
        } else {
            t1 = t1.min(t);
        }
        if t0 > t1 {
            return None;
        }
    }
    if let Some((centre, radius)) = disk {
        // |a - centre + t ab|^2 <= radius^2
        let ab = b - a;
        let r0 = a - centre;
        let qa = ab.norm_squared();
        let qb = 2.0 * r0.dot(&ab);
        let qc = r0.norm_squared() - radius * radius;
        if qa == 0.0 {
            if qc > 0.0 {
                return None;
            }
        } else {
            let disc = qb * qb - 4.0 * qa * qc;
            if disc < 0.0 {
                return None;
            }
            let root = disc.sqrt();
            t0 = t0.max((-qb - root) / (2.0 * qa));
            t1 = t1.min((-qb + root) / (2.0 * qa));
        }
    }
    (t0 <= t1).then_some((t0, t1))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pts(coords: &[(f64, f64)]) -> Vec<Point> {
        coords.iter().map(|&(x, y)| Point::new(x, y)).collect()
    }

    #[test]
    fn area_and_centroid_of_rectangle() {
        let r = pts(&[(0.0, 0.0), (4.0, 0.0), (4.0, 2.0), (0.0, 2.0)]);
        assert_eq!(signed_area(&r), 8.0);
        let c = area_centroid(&r);
        assert!((c - Point::new(2.0, 1.0)).norm() < 1e-12);
        let mut cw = r.clone();
        cw.reverse();
        assert_eq!(signed_area(&cw), -8.0);
    }

    #[test]
    fn centroid_of_l_shape_lies_outside_the_thin_arms() {
        let l = pts(&[
            (0.0, 0.0),
            (10.0, 0.0),
            (10.0, 1.0),
            (1.0, 1.0),
            (1.0, 10.0),
            (0.0, 10.0),
        ]);
        let c = area_centroid(&l);
        // Two 10x1 arms overlapping in a unit square: area 19, centroid (x = y) by symmetry.
        assert!((signed_area(&l) - 19.0).abs() < 1e-12);
        assert!((c.x - c.y).abs() < 1e-12);
        let expected = (10.0 * 5.0 + 9.0 * 0.5) / 19.0;
        assert!((c.x - expected).abs() < 1e-12);
    }

    #[test]
    fn detects_crossing_touching_and_fold_back() {
        let bow_tie = pts(&[(0.0, 0.0), (1.0, 1.0), (1.0, 0.0), (0.0, 1.0)]);
        assert_eq!(first_self_intersection(&bow_tie), Some((0, 2)));
        // A vertex touching a non-adjacent edge.
        let touching = pts(&[(0.0, 0.0), (4.0, 0.0), (4.0, 4.0), (2.0, 0.0), (0.0, 4.0)]);
        assert!(first_self_intersection(&touching).is_some());
        // A zero-width spike: edges 1 and 2 overlap.
        let spike = pts(&[(0.0, 0.0), (2.0, 0.0), (3.0, 0.0), (2.5, 0.0), (2.0, 2.0)]);
        assert_eq!(first_self_intersection(&spike), Some((1, 2)));
        let triangle = pts(&[(0.0, 0.0), (1.0, 0.0), (0.0, 1.0)]);
        assert_eq!(first_self_intersection(&triangle), None);
    }

    #[test]
    fn nearby_edges_find_folds_and_skip_only_corners_that_cannot_fold() {
        let nominal = pts(&[
            (0.0, 0.0),
            (2.0, 0.0),
            (3.0, 1.0),
            (2.5, 2.0),
            (2.0, 4.0),
            (0.0, 4.0),
        ]);
        let nearby = NearbyEdges::new(&nominal).expect("six vertices");
        assert!(!nearby.crosses_itself(&nominal));
        // Vertex 3 moved onto the line of edge 1, behind vertex 2: the outline folds back
        // at vertex 2 (a zero-width spike), which only the fold test sees.
        let mut folded = nominal.clone();
        folded[3] = Point::new(2.5, 0.5);
        assert!(adjacent_edges_fold_back(folded[1], folded[2], folded[3]));
        assert!(nearby.crosses_itself(&folded));
        assert_eq!(
            nearby.crosses_itself(&folded),
            has_self_intersection(&folded)
        );
        // The safe displacement at a right-angle corner of two edges of length 2 and 4:
        // (pi - pi/2) / (pi (1/2 + 1/4)) = 2/3, kept below a quarter of the shorter edge.
        let corner = fold_free_displacement(
            Point::new(0.0, 0.0),
            Point::new(2.0, 0.0),
            Point::new(2.0, 4.0),
        );
        assert!((corner - 0.5).abs() < 1e-9, "{corner}");
        // A sharp corner (a turn of 135 degrees) of two edges of 20: (pi / 4) / (pi / 10).
        let turned = Vector::new(-1.0, 1.0).normalize() * 20.0;
        let sharp = fold_free_displacement(
            Point::new(0.0, 0.0),
            Point::new(20.0, 0.0),
            Point::new(20.0, 0.0) + turned,
        );
        assert!((sharp - 2.5 * (1.0 - 1e-6)).abs() < 1e-9, "{sharp}");
        // A nominal spike folds at any displacement: it is always tested.
        let back = fold_free_displacement(
            Point::new(0.0, 0.0),
            Point::new(2.0, 0.0),
            Point::new(1.0, 0.0),
        );
        assert_eq!(back, 0.0);
    }

    #[test]
    fn sweep_agrees_with_brute_force() {
        // A star with many spikes, valid, then with one vertex pulled across.
        let n = 200;
        let mut star: Vec<Point> = (0..n)
            .map(|k| {
                let a = k as f64 * std::f64::consts::TAU / n as f64;
                let r = if k % 2 == 0 { 10.0 } else { 6.0 };
                Point::new(r * a.cos(), r * a.sin())
            })
            .collect();
        assert_eq!(first_self_intersection(&star), None);
        star[50] = Point::new(-9.0, 0.5);
        let swept = sweep_self_intersection(&star);
        assert!(swept.is_some());
        // Brute force over the same edges gives the same first pair.
        let mut brute = None;
        'outer: for i in 0..n {
            for j in i + 2..n {
                if i == 0 && j == n - 1 {
                    continue;
                }
                let (a, b) = (star[i], star[(i + 1) % n]);
                let (c, d) = (star[j], star[(j + 1) % n]);
                if segments_intersect(a, b, c, d) {
                    brute = Some((i, j));
                    break 'outer;
                }
            }
        }
        assert_eq!(swept, brute);
    }

    #[test]
    fn the_brute_force_with_boxes_once_is_the_pairwise_test() {
        // Random outlines of 3 to 64 vertices on a coarse integer grid (so edges touch, share
        // lines and repeat points often): the first pair is the one the pairwise definition
        // (both boxes, then the segments) names.
        let mut rng_state = 11u64;
        let mut next = |m: u64| {
            rng_state = rng_state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (rng_state >> 33) % m
        };
        let pairwise = |v: &[Point]| {
            let n = v.len();
            for i in 0..n {
                let (a, b, c) = (v[i], v[(i + 1) % n], v[(i + 2) % n]);
                if adjacent_edges_fold_back(a, b, c) {
                    let j = (i + 1) % n;
                    return Some((i.min(j), i.max(j)));
                }
            }
            for i in 0..n {
                let last = if i == 0 { n - 1 } else { n };
                for j in i + 2..last {
                    let (a, b) = (v[i], v[(i + 1) % n]);
                    let (c, d) = (v[j], v[(j + 1) % n]);
                    if boxes_overlap(a, b, c, d) && segments_intersect(a, b, c, d) {
                        return Some((i, j));
                    }
                }
            }
            None
        };
        let mut simple = 0;
        for round in 0..4000 {
            let n = 3 + next(62) as usize;
            let grid = if round % 2 == 0 { 4 } else { 1000 };
            let outline: Vec<Point> = (0..n)
                .map(|_| Point::new(next(grid) as f64, next(grid) as f64))
                .collect();
            let expected = pairwise(&outline);
            simple += usize::from(expected.is_none());
            assert_eq!(first_self_intersection(&outline), expected, "{outline:?}");
        }
        // And on outlines that are simple (convex rings with jitter): no pair.
        for n in 3..=64usize {
            let ring: Vec<Point> = (0..n)
                .map(|k| {
                    let a = k as f64 * std::f64::consts::TAU / n as f64;
                    Point::new(100.0 * a.cos(), 100.0 * a.sin())
                })
                .collect();
            assert_eq!(first_self_intersection(&ring), pairwise(&ring));
            assert_eq!(first_self_intersection(&ring), None);
        }
        assert!(simple > 0, "the random outlines include simple ones");
    }

    #[test]
    fn the_early_exit_test_agrees_with_naming_the_first_pair() {
        // Jagged rings of every size around the brute-force limit, valid and with a spike
        // pulled across; then random zigzags (almost all crossing themselves).
        let mut rng_state = 7u64;
        let mut next = || {
            rng_state = rng_state.wrapping_mul(6364136223846793005).wrapping_add(1);
            (rng_state >> 11) as f64 / (1u64 << 53) as f64
        };
        for n in [5usize, 40, 64, 65, 200, 1000] {
            let mut ring: Vec<Point> = (0..n)
                .map(|k| {
                    let a = k as f64 * std::f64::consts::TAU / n as f64;
                    let r = if k % 2 == 0 { 10.0 } else { 9.0 };
                    Point::new(r * a.cos(), r * a.sin())
                })
                .collect();
            assert!(!has_self_intersection(&ring));
            ring[n / 2] = Point::new(12.0, 0.3);
            assert_eq!(
                has_self_intersection(&ring),
                first_self_intersection(&ring).is_some()
            );
            let zigzag: Vec<Point> = (0..n)
                .map(|_| Point::new(next() * 10.0, next() * 10.0))
                .collect();
            assert_eq!(
                has_self_intersection(&zigzag),
                first_self_intersection(&zigzag).is_some()
            );
        }
    }

    #[test]
    fn clipping_to_half_planes_and_disk() {
        let a = Point::new(-2.0, 0.5);
        let b = Point::new(2.0, 0.5);
        // Inside y >= 0 (i.e. -y <= 0) and the unit disk.
        let upper = HalfPlane::through(Point::origin(), Vector::new(0.0, -1.0));
        let (t0, t1) = clip_segment(a, b, &[upper], Some((Point::origin(), 1.0))).expect("hits");
        let half_chord = (1.0f64 - 0.25).sqrt();
        assert!((a.x + 4.0 * t0 + half_chord).abs() < 1e-12);
        assert!((a.x + 4.0 * t1 - half_chord).abs() < 1e-12);
        let right = HalfPlane::through(Point::new(1.5, 0.0), Vector::new(1.0, 0.0));
        let left = HalfPlane::through(Point::new(1.0, 0.0), Vector::new(-1.0, 0.0));
        let (t0, t1) = clip_segment(a, b, &[right, left], None).expect("hits");
        assert!((t0 - 0.75).abs() < 1e-12 && (t1 - 0.875).abs() < 1e-12);
        let below = HalfPlane::through(Point::origin(), Vector::new(0.0, 1.0));
        assert_eq!(clip_segment(a, b, &[below], None), None);
        assert_eq!(
            clip_segment(a, b, &[], Some((Point::new(0.0, 5.0), 1.0))),
            None
        );
    }

    #[test]
    fn nearest_outside_is_none_inside_and_the_edge_distance_outside() {
        let l = pts(&[
            (0.0, 0.0),
            (4.0, 0.0),
            (4.0, 1.0),
            (1.0, 1.0),
            (1.0, 4.0),
            (0.0, 4.0),
        ]);
        assert_eq!(nearest_outside(&l, Point::new(0.5, 0.5)), None);
        assert_eq!(nearest_outside(&l, Point::new(0.5, 3.0)), None);
        let distance = |x: f64, y: f64| nearest_outside(&l, Point::new(x, y)).map(|n| n.0);
        // The L's notch: nearest are the inner edges.
        assert!((distance(2.0, 3.0).expect("outside") - 1.0).abs() < 1e-12);
        assert!((distance(2.0, 2.0).expect("outside") - 1.0).abs() < 1e-12);
        assert!((distance(-3.0, 0.0).expect("outside") - 3.0).abs() < 1e-12);
        let (_, point) = nearest_outside(&l, Point::new(2.0, 3.0)).expect("outside");
        assert!((point - Point::new(1.0, 3.0)).norm() < 1e-12, "{point}");
    }

    #[test]
    fn closest_point_parameter() {
        let (d, t) = closest_on_segment(
            Point::new(1.0, 1.0),
            Point::new(0.0, 0.0),
            Point::new(2.0, 0.0),
        );
        assert_eq!((d, t), (1.0, 0.5));
        let (d, t) = closest_on_segment(
            Point::new(-1.0, 0.0),
            Point::new(0.0, 0.0),
            Point::new(2.0, 0.0),
        );
        assert_eq!((d, t), (1.0, 0.0));
    }
}
