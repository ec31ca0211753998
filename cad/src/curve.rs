//! The drawn curves an outline is made of, exact until flattened: straight lines, elliptic (and
//! circular) arcs, Bézier curves and rational B-splines. Every kind is closed under the affine
//! maps that block inserts, entity coordinate systems and SVG transforms apply, so a curve is
//! transformed exactly and flattened once, in part units, to a chord error.
//!
//! ```
//! use grasp_cad::curve::{Budget, Curve};
//! use grasp_core::geometry::{Point, Vector};
//! let quarter = Curve::circular_arc(Point::origin(), 10.0, 0.0, std::f64::consts::FRAC_PI_2);
//! let mut points = Vec::new();
//! quarter.flatten_into(0.01, &mut points, &mut Budget::new(1000)).unwrap();
//! // Every chord stays within 0.01 of the arc: 18 chords for a quarter of a 10-unit circle.
//! assert_eq!(points.len(), 18);
//! assert!((points[0] - Point::new(10.0, 0.0)).norm() < 1e-12);
//! ```

use grasp_core::geometry::{Point, Vector};

/// An affine map of the plane: `p -> m p + t`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Affine {
    /// Row-major 2x2 linear part.
    pub m: [[f64; 2]; 2],
    /// Translation.
    pub t: Vector,
}

impl Affine {
    pub const IDENTITY: Affine = Affine {
        m: [[1.0, 0.0], [0.0, 1.0]],
        t: Vector::new(0.0, 0.0),
    };

    pub fn translation(t: Vector) -> Affine {
        Affine {
            t,
            ..Affine::IDENTITY
        }
    }

    pub fn scaling(x: f64, y: f64) -> Affine {
        Affine {
            m: [[x, 0.0], [0.0, y]],
            t: Vector::zeros(),
        }
    }

    /// Counter-clockwise rotation by `angle` radians.
    pub fn rotation(angle: f64) -> Affine {
        let (s, c) = angle.sin_cos();
        Affine {
            m: [[c, -s], [s, c]],
            t: Vector::zeros(),
        }
    }

    pub fn apply(&self, p: Point) -> Point {
        Point::from(self.apply_vector(p.coords) + self.t)
    }

    pub fn apply_vector(&self, v: Vector) -> Vector {
        Vector::new(
            self.m[0][0] * v.x + self.m[0][1] * v.y,
            self.m[1][0] * v.x + self.m[1][1] * v.y,
        )
    }

    /// `self` after `inner`: the map `p -> self(inner(p))`.
    pub fn then(&self, outer: &Affine) -> Affine {
        let m = |r: usize, c: usize| outer.m[r][0] * self.m[0][c] + outer.m[r][1] * self.m[1][c];
        Affine {
            m: [[m(0, 0), m(0, 1)], [m(1, 0), m(1, 1)]],
            t: outer.apply_vector(self.t) + outer.t,
        }
    }

    pub fn is_finite(&self) -> bool {
        self.m.iter().flatten().all(|v| v.is_finite())
            && self.t.x.is_finite()
            && self.t.y.is_finite()
    }
}

/// A rational B-spline: `degree`, `knots` (`points.len() + degree + 1`, non-decreasing) and one
/// weight per control point. Checked by [`Spline::new`].
#[derive(Debug, Clone, PartialEq)]
pub struct Spline {
    degree: usize,
    knots: Vec<f64>,
    points: Vec<Point>,
    weights: Vec<f64>,
}

/// Why spline data cannot be a curve.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum InvalidSpline {
    #[error("degree {0} is outside 1 to {MAX_SPLINE_DEGREE}")]
    Degree(usize),
    #[error("{points} control points need at least {needed} for degree {degree}")]
    TooFewPoints {
        points: usize,
        needed: usize,
        degree: usize,
    },
    #[error("{knots} knots for {points} control points of degree {degree}: expected {expected}")]
    KnotCount {
        knots: usize,
        points: usize,
        degree: usize,
        expected: usize,
    },
    #[error("the knots are not finite and non-decreasing, or span nothing")]
    Knots,
    #[error("{weights} weights for {points} control points")]
    WeightCount { weights: usize, points: usize },
    #[error("a weight is not a finite positive number")]
    Weights,
    #[error("a control point is not finite")]
    Points,
}

/// The highest spline degree read (CAD systems write 2 to 5; the DXF format allows more).
pub const MAX_SPLINE_DEGREE: usize = 11;

impl Spline {
    /// A spline from DXF-style data: empty `weights` means all 1 (non-rational).
    pub fn new(
        degree: usize,
        knots: Vec<f64>,
        points: Vec<Point>,
        weights: Vec<f64>,
    ) -> Result<Spline, InvalidSpline> {
        if !(1..=MAX_SPLINE_DEGREE).contains(&degree) {
            return Err(InvalidSpline::Degree(degree));
        }
        if points.len() <= degree {
            return Err(InvalidSpline::TooFewPoints {
                points: points.len(),
                needed: degree + 1,
                degree,
            });
        }
        let expected = points.len() + degree + 1;
        if knots.len() != expected {
            return Err(InvalidSpline::KnotCount {
                knots: knots.len(),
                points: points.len(),
                degree,
                expected,
            });
        }
        let ordered = knots.windows(2).all(|w| w[0] <= w[1]);
        if !ordered || knots.iter().any(|k| !k.is_finite()) || knots[degree] >= knots[points.len()]
        {
            return Err(InvalidSpline::Knots);
        }
        let weights = if weights.is_empty() {
            vec![1.0; points.len()]
        } else {
            weights
        };
        if weights.len() != points.len() {
            return Err(InvalidSpline::WeightCount {
                weights: weights.len(),
                points: points.len(),
            });
        }
        if weights.iter().any(|w| !(w.is_finite() && *w > 0.0)) {
            return Err(InvalidSpline::Weights);
        }
        if points.iter().any(|p| !(p.x.is_finite() && p.y.is_finite())) {
            return Err(InvalidSpline::Points);
        }
        Ok(Spline {
            degree,
            knots,
            points,
            weights,
        })
    }

    fn domain(&self) -> (f64, f64) {
        (self.knots[self.degree], self.knots[self.points.len()])
    }

    /// The point at parameter `t` in the domain, by de Boor's algorithm in homogeneous
    /// coordinates.
    pub fn point(&self, t: f64) -> Point {
        let p = self.degree;
        let n = self.points.len();
        // The span k with knots[k] <= t < knots[k + 1], clamped into the domain.
        let k = (p..n)
            .rev()
            .find(|&k| self.knots[k] <= t && self.knots[k] < self.knots[k + 1])
            .unwrap_or(p);
        let mut d: Vec<[f64; 3]> = (0..=p)
            .map(|j| {
                let q = self.points[j + k - p];
                let w = self.weights[j + k - p];
                [q.x * w, q.y * w, w]
            })
            .collect();
        for r in 1..=p {
            for j in (r..=p).rev() {
                let i = j + k - p;
                let span = self.knots[i + p + 1 - r] - self.knots[i];
                let alpha = if span > 0.0 {
                    (t - self.knots[i]) / span
                } else {
                    0.0
                };
                let previous = d[j - 1];
                for (value, before) in d[j].iter_mut().zip(previous) {
                    *value = (1.0 - alpha) * before + alpha * *value;
                }
            }
        }
        let [x, y, w] = d[p];
        Point::new(x / w, y / w)
    }

    fn transformed(&self, map: &Affine) -> Spline {
        Spline {
            points: self.points.iter().map(|&q| map.apply(q)).collect(),
            ..self.clone()
        }
    }

    fn reversed(&self) -> Spline {
        let (a, b) = (self.knots[0], self.knots[self.knots.len() - 1]);
        Spline {
            degree: self.degree,
            knots: self.knots.iter().rev().map(|k| a + b - k).collect(),
            points: self.points.iter().rev().copied().collect(),
            weights: self.weights.iter().rev().copied().collect(),
        }
    }

    /// The distinct knot values bounding the spans of the domain.
    fn breaks(&self) -> Vec<f64> {
        let (a, b) = self.domain();
        let mut breaks: Vec<f64> = self.knots[self.degree..=self.points.len()].to_vec();
        breaks.dedup();
        breaks.retain(|&k| (a..=b).contains(&k));
        breaks
    }
}

/// One drawn curve.
#[derive(Debug, Clone, PartialEq)]
pub enum Curve {
    Line {
        from: Point,
        to: Point,
    },
    /// `center + u cos(t) + v sin(t)` for `t` from `start` to `start + sweep` (negative: the
    /// other way round). A circular arc has `u`, `v` orthogonal and equally long.
    Conic {
        center: Point,
        u: Vector,
        v: Vector,
        start: f64,
        sweep: f64,
    },
    /// A quadratic (3 points) or cubic (4 points) Bézier curve.
    Bezier(Vec<Point>),
    Spline(Box<Spline>),
}

/// The most points one import may flatten to, so that no drawing (a tiny arc tolerance, a
/// spline with millions of spans) can make memory or time unbounded.
pub const MAX_FLATTENED_POINTS: usize = 4_000_000;

/// A count of points left to flatten into.
#[derive(Debug)]
pub struct Budget {
    left: usize,
}

/// The flattening budget ran out.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct BudgetExhausted;

impl Budget {
    pub fn new(points: usize) -> Budget {
        Budget { left: points }
    }

    fn take(&mut self, points: usize) -> Result<(), BudgetExhausted> {
        self.left = self.left.checked_sub(points).ok_or(BudgetExhausted)?;
        Ok(())
    }
}

/// Subdivision depth limit for Bézier and spline flattening: at most 2^16 chords per piece.
const MAX_DEPTH: u32 = 16;

impl Curve {
    /// A circular arc of `radius` about `center` from angle `start` through `sweep` (radians,
    /// positive counter-clockwise).
    pub fn circular_arc(center: Point, radius: f64, start: f64, sweep: f64) -> Curve {
        Curve::Conic {
            center,
            u: Vector::new(radius, 0.0),
            v: Vector::new(0.0, radius),
            start,
            sweep,
        }
    }

    /// The straight segment or arc from `from` to `to` with a DXF bulge: the tangent of a
    /// quarter of the included angle, positive counter-clockwise.
    pub fn bulge(from: Point, to: Point, bulge: f64) -> Curve {
        let chord = to - from;
        if bulge == 0.0 || !bulge.is_finite() || chord.norm() == 0.0 {
            return Curve::Line { from, to };
        }
        let normal = Vector::new(-chord.y, chord.x);
        let center = from + chord / 2.0 + normal * ((1.0 - bulge * bulge) / (4.0 * bulge));
        let radius = (from - center).norm();
        let start = (from.y - center.y).atan2(from.x - center.x);
        Curve::circular_arc(center, radius, start, 4.0 * bulge.atan())
    }

    pub fn start(&self) -> Point {
        match self {
            Curve::Line { from, .. } => *from,
            Curve::Conic { .. } => self.conic_point(0.0),
            Curve::Bezier(points) => points[0],
            Curve::Spline(s) => s.point(s.domain().0),
        }
    }

    pub fn end(&self) -> Point {
        match self {
            Curve::Line { to, .. } => *to,
            Curve::Conic { .. } => self.conic_point(1.0),
            Curve::Bezier(points) => points[points.len() - 1],
            Curve::Spline(s) => s.point(s.domain().1),
        }
    }

    /// The point halfway along the parameter: with the ends, it tells two drawn curves apart.
    pub fn middle(&self) -> Point {
        match self {
            Curve::Line { from, to } => Point::from((from.coords + to.coords) / 2.0),
            Curve::Conic { .. } => self.conic_point(0.5),
            Curve::Bezier(points) => bezier_point(points, 0.5),
            Curve::Spline(s) => {
                let (a, b) = s.domain();
                s.point((a + b) / 2.0)
            }
        }
    }

    /// The conic's point at fraction `f` of its sweep.
    fn conic_point(&self, f: f64) -> Point {
        match self {
            Curve::Conic {
                center,
                u,
                v,
                start,
                sweep,
            } => {
                let (s, c) = (start + f * sweep).sin_cos();
                center + u * c + v * s
            }
            _ => unreachable!("conic_point is called on conics"),
        }
    }

    /// The points that bound the curve (its ends and control points; a conic's box corners).
    pub fn hull(&self) -> Vec<Point> {
        match self {
            Curve::Line { from, to } => vec![*from, *to],
            Curve::Conic { center, u, v, .. } => {
                let reach = Vector::new(u.x.hypot(v.x), u.y.hypot(v.y));
                vec![center - reach, center + reach]
            }
            Curve::Bezier(points) => points.clone(),
            Curve::Spline(s) => s.points.clone(),
        }
    }

    /// Whether every point of the curve lies within `gap` of its start: a zero-length piece.
    pub fn is_degenerate(&self, gap: f64) -> bool {
        let start = self.start();
        match self {
            Curve::Conic { u, v, sweep, .. } => u.norm().max(v.norm()) * sweep.abs() <= gap,
            _ => self.hull().iter().all(|p| (p - start).norm() <= gap),
        }
    }

    pub fn is_finite(&self) -> bool {
        let finite = |p: &Point| p.x.is_finite() && p.y.is_finite();
        match self {
            Curve::Conic {
                center,
                u,
                v,
                start,
                sweep,
            } => {
                finite(center)
                    && finite(&Point::from(*u))
                    && finite(&Point::from(*v))
                    && start.is_finite()
                    && sweep.is_finite()
            }
            _ => self.hull().iter().all(finite),
        }
    }

    pub fn transformed(&self, map: &Affine) -> Curve {
        match self {
            Curve::Line { from, to } => Curve::Line {
                from: map.apply(*from),
                to: map.apply(*to),
            },
            Curve::Conic {
                center,
                u,
                v,
                start,
                sweep,
            } => Curve::Conic {
                center: map.apply(*center),
                u: map.apply_vector(*u),
                v: map.apply_vector(*v),
                start: *start,
                sweep: *sweep,
            },
            Curve::Bezier(points) => Curve::Bezier(points.iter().map(|&p| map.apply(p)).collect()),
            Curve::Spline(s) => Curve::Spline(Box::new(s.transformed(map))),
        }
    }

    /// The same curve run from its end to its start.
    pub fn reversed(&self) -> Curve {
        match self {
            Curve::Line { from, to } => Curve::Line {
                from: *to,
                to: *from,
            },
            Curve::Conic {
                center,
                u,
                v,
                start,
                sweep,
            } => Curve::Conic {
                center: *center,
                u: *u,
                v: *v,
                start: start + sweep,
                sweep: -sweep,
            },
            Curve::Bezier(points) => Curve::Bezier(points.iter().rev().copied().collect()),
            Curve::Spline(s) => Curve::Spline(Box::new(s.reversed())),
        }
    }

    /// Append the curve's points from its start up to, not including, its end, so that the
    /// chords between them and the end stay within `tolerance` of the curve.
    pub fn flatten_into(
        &self,
        tolerance: f64,
        out: &mut Vec<Point>,
        budget: &mut Budget,
    ) -> Result<(), BudgetExhausted> {
        match self {
            Curve::Line { from, .. } => {
                budget.take(1)?;
                out.push(*from);
            }
            Curve::Conic { u, v, sweep, .. } => {
                // The curvature radius of an ellipse never exceeds its larger semi-axis, so a
                // circle of that radius bounds the chord error (exactly, for a circular arc).
                let radius = u.norm().max(v.norm());
                let cos_half = (1.0 - tolerance / radius).clamp(-1.0, 1.0);
                let step = (2.0 * cos_half.acos()).min(std::f64::consts::FRAC_PI_2);
                let chords = (sweep.abs() / step).ceil().max(1.0);
                if chords > budget.left as f64 {
                    return Err(BudgetExhausted);
                }
                let chords = chords as usize;
                budget.take(chords)?;
                out.extend((0..chords).map(|i| self.conic_point(i as f64 / chords as f64)));
            }
            Curve::Bezier(points) => flatten_bezier(points, tolerance, 0, out, budget)?,
            Curve::Spline(s) => {
                let breaks = s.breaks();
                for span in breaks.windows(2) {
                    let (a, b) = (span[0], span[1]);
                    let ends = (s.point(a), s.point(b));
                    flatten_span(s, (a, b), ends, tolerance, 0, out, budget)?;
                }
            }
        }
        Ok(())
    }
}

fn bezier_point(points: &[Point], t: f64) -> Point {
    let mut level: Vec<Point> = points.to_vec();
    while level.len() > 1 {
        level = level.windows(2).map(|w| w[0] + (w[1] - w[0]) * t).collect();
    }
    level[0]
}

/// Distance from `p` to the segment `a b`.
fn distance_to_chord(p: Point, a: Point, b: Point) -> f64 {
    let ab = b - a;
    let len2 = ab.norm_squared();
    if len2 == 0.0 {
        return (p - a).norm();
    }
    let t = ((p - a).dot(&ab) / len2).clamp(0.0, 1.0);
    (p - (a + ab * t)).norm()
}

/// De Casteljau subdivision until the control polygon lies within `tolerance` of the chord
/// (the curve lies in the hull of its control points, so the chord is then close enough).
fn flatten_bezier(
    points: &[Point],
    tolerance: f64,
    depth: u32,
    out: &mut Vec<Point>,
    budget: &mut Budget,
) -> Result<(), BudgetExhausted> {
    let (first, last) = (points[0], points[points.len() - 1]);
    let flat = points[1..points.len() - 1]
        .iter()
        .all(|&p| distance_to_chord(p, first, last) <= tolerance);
    if flat || depth >= MAX_DEPTH {
        budget.take(1)?;
        out.push(first);
        return Ok(());
    }
    // Split at t = 1/2: the left half's control points are the first of each level, the
    // right half's the last.
    let mut left = Vec::with_capacity(points.len());
    let mut right = Vec::with_capacity(points.len());
    let mut level: Vec<Point> = points.to_vec();
    while !level.is_empty() {
        left.push(level[0]);
        right.push(level[level.len() - 1]);
        level = level
            .windows(2)
            .map(|w| Point::from((w[0].coords + w[1].coords) / 2.0))
            .collect();
    }
    right.reverse();
    flatten_bezier(&left, tolerance, depth + 1, out, budget)?;
    flatten_bezier(&right, tolerance, depth + 1, out, budget)
}

/// Bisect a spline span until the curve at its quarter points lies within `tolerance` of the
/// chord (three probes, so that an S-shaped piece whose middle crosses the chord is split too).
fn flatten_span(
    spline: &Spline,
    (a, b): (f64, f64),
    (pa, pb): (Point, Point),
    tolerance: f64,
    depth: u32,
    out: &mut Vec<Point>,
    budget: &mut Budget,
) -> Result<(), BudgetExhausted> {
    let probe = |f: f64| spline.point(a + (b - a) * f);
    let middle = probe(0.5);
    // A span of a curve of degree 2 or more is split at least twice, whatever its probes say.
    let forced = spline.degree > 1 && depth < 2;
    let flat = !forced
        && [probe(0.25), middle, probe(0.75)]
            .iter()
            .all(|&p| distance_to_chord(p, pa, pb) <= tolerance);
    if flat || depth >= MAX_DEPTH {
        budget.take(1)?;
        out.push(pa);
        return Ok(());
    }
    let m = (a + b) / 2.0;
    flatten_span(
        spline,
        (a, m),
        (pa, middle),
        tolerance,
        depth + 1,
        out,
        budget,
    )?;
    flatten_span(
        spline,
        (m, b),
        (middle, pb),
        tolerance,
        depth + 1,
        out,
        budget,
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::{FRAC_PI_2, PI};

    fn flatten(curve: &Curve, tolerance: f64) -> Vec<Point> {
        let mut points = Vec::new();
        curve
            .flatten_into(tolerance, &mut points, &mut Budget::new(1_000_000))
            .expect("within budget");
        points.push(curve.end());
        points
    }

    /// The largest distance from a flattened curve's chords to points densely sampled on it.
    fn chord_error(points: &[Point], sample: impl Fn(f64) -> Point) -> f64 {
        (0..=2000)
            .map(|i| {
                let p = sample(i as f64 / 2000.0);
                points
                    .windows(2)
                    .map(|w| distance_to_chord(p, w[0], w[1]))
                    .fold(f64::INFINITY, f64::min)
            })
            .fold(0.0, f64::max)
    }

    #[test]
    fn a_bulge_of_one_is_a_half_circle_counter_clockwise() {
        let arc = Curve::bulge(Point::new(0.0, 0.0), Point::new(2.0, 0.0), 1.0);
        assert!((arc.start() - Point::new(0.0, 0.0)).norm() < 1e-12);
        assert!((arc.end() - Point::new(2.0, 0.0)).norm() < 1e-12);
        // Counter-clockwise from (0,0) to (2,0) about (1,0) passes below.
        assert!((arc.middle() - Point::new(1.0, -1.0)).norm() < 1e-12);
        let clockwise = Curve::bulge(Point::new(0.0, 0.0), Point::new(2.0, 0.0), -1.0);
        assert!((clockwise.middle() - Point::new(1.0, 1.0)).norm() < 1e-12);
    }

    #[test]
    fn a_small_bulge_is_a_shallow_arc_with_the_right_sagitta() {
        // bulge = tan(theta / 4); the sagitta is bulge * chord / 2.
        let arc = Curve::bulge(Point::new(0.0, 0.0), Point::new(10.0, 0.0), 0.1);
        assert!((arc.middle() - Point::new(5.0, -0.5)).norm() < 1e-12);
    }

    #[test]
    fn arcs_flatten_within_the_chord_error_and_no_finer_than_needed() {
        for &(radius, sweep, tolerance) in &[
            (10.0, FRAC_PI_2, 0.01),
            (1.0, 2.0 * PI, 1e-4),
            (50.0, -PI, 0.2),
        ] {
            let arc = Curve::circular_arc(Point::new(3.0, -2.0), radius, 0.3, sweep);
            let points = flatten(&arc, tolerance);
            let error = chord_error(&points, |f| {
                let t = 0.3 + f * sweep;
                Point::new(3.0 + radius * t.cos(), -2.0 + radius * t.sin())
            });
            assert!(
                error <= tolerance * (1.0 + 1e-9),
                "error {error} > {tolerance}"
            );
            // One chord fewer would break the tolerance.
            let step = sweep.abs() / (points.len() - 2) as f64;
            assert!(radius * (1.0 - (step / 2.0).cos()) > tolerance);
        }
    }

    #[test]
    fn a_reversed_curve_runs_the_other_way_through_the_same_points() {
        let knots = vec![0.0, 0.0, 0.0, 1.0, 2.0, 2.0, 2.0];
        let points = vec![
            Point::new(0.0, 0.0),
            Point::new(1.0, 2.0),
            Point::new(3.0, 2.0),
            Point::new(4.0, 0.0),
        ];
        let spline = Spline::new(2, knots, points, vec![1.0, 2.0, 1.0, 1.0]).expect("valid");
        let curves = [
            Curve::circular_arc(Point::origin(), 2.0, 1.0, -2.5),
            Curve::Bezier(vec![
                Point::new(0.0, 0.0),
                Point::new(1.0, 3.0),
                Point::new(2.0, -1.0),
                Point::new(4.0, 0.5),
            ]),
            Curve::Spline(Box::new(spline)),
        ];
        for curve in curves {
            let back = curve.reversed();
            assert!((back.start() - curve.end()).norm() < 1e-12);
            assert!((back.end() - curve.start()).norm() < 1e-12);
            assert!((back.middle() - curve.middle()).norm() < 1e-9);
        }
    }

    #[test]
    fn a_clamped_spline_of_degree_two_is_its_bezier_curve() {
        let control = vec![
            Point::new(0.0, 0.0),
            Point::new(2.0, 4.0),
            Point::new(4.0, 0.0),
        ];
        let spline = Spline::new(
            2,
            vec![0.0, 0.0, 0.0, 1.0, 1.0, 1.0],
            control.clone(),
            vec![],
        )
        .expect("valid");
        for i in 0..=10 {
            let t = i as f64 / 10.0;
            assert!((spline.point(t) - bezier_point(&control, t)).norm() < 1e-12);
        }
    }

    #[test]
    fn a_rational_quadratic_spline_draws_an_exact_circle_quarter() {
        let w = std::f64::consts::FRAC_1_SQRT_2;
        let spline = Spline::new(
            2,
            vec![0.0, 0.0, 0.0, 1.0, 1.0, 1.0],
            vec![
                Point::new(5.0, 0.0),
                Point::new(5.0, 5.0),
                Point::new(0.0, 5.0),
            ],
            vec![1.0, w, 1.0],
        )
        .expect("valid");
        for i in 0..=10 {
            let p = spline.point(i as f64 / 10.0);
            assert!((p.coords.norm() - 5.0).abs() < 1e-12);
        }
        let curve = Curve::Spline(Box::new(spline));
        let points = flatten(&curve, 0.001);
        for w in points.windows(2) {
            let mid = Point::from((w[0].coords + w[1].coords) / 2.0);
            assert!(5.0 - mid.coords.norm() <= 0.001 + 1e-9);
        }
    }

    #[test]
    fn invalid_spline_data_is_named() {
        let p = vec![Point::origin(), Point::new(1.0, 0.0), Point::new(1.0, 1.0)];
        assert_eq!(
            Spline::new(2, vec![0.0; 5], p.clone(), vec![]),
            Err(InvalidSpline::KnotCount {
                knots: 5,
                points: 3,
                degree: 2,
                expected: 6
            })
        );
        assert_eq!(
            Spline::new(2, vec![0.0, 0.0, 0.0, 0.0, 0.0, 0.0], p.clone(), vec![]),
            Err(InvalidSpline::Knots)
        );
        assert_eq!(
            Spline::new(
                2,
                vec![0.0, 0.0, 0.0, 1.0, 1.0, 1.0],
                p.clone(),
                vec![1.0, -1.0, 1.0]
            ),
            Err(InvalidSpline::Weights)
        );
        assert_eq!(
            Spline::new(0, vec![], p, vec![]),
            Err(InvalidSpline::Degree(0))
        );
    }

    #[test]
    fn the_budget_bounds_a_ruinously_fine_tolerance() {
        let circle = Curve::circular_arc(Point::origin(), 1.0, 0.0, 2.0 * PI);
        let mut points = Vec::new();
        assert_eq!(
            circle.flatten_into(1e-300, &mut points, &mut Budget::new(1000)),
            Err(BudgetExhausted)
        );
        assert!(points.is_empty());
    }

    #[test]
    fn affine_maps_compose_in_order() {
        let rotate = Affine::rotation(FRAC_PI_2);
        let shift = Affine::translation(Vector::new(1.0, 0.0));
        // Rotate first, then shift.
        let map = rotate.then(&shift);
        assert!((map.apply(Point::new(1.0, 0.0)) - Point::new(1.0, 1.0)).norm() < 1e-12);
    }
}
