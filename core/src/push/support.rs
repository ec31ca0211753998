//! How far from the COM the table's support must be: a lower bound on the pressure-weighted mean
//! distance `c` of the support from the COM, over every pressure distribution on the part whose
//! centre of pressure is the COM. The sticking test behind a pushed edge (`sticks_for_every_support`)
//! needs it: the smaller `c` can be, the more easily a contact slips.
//!
//! Duality gives the bound without knowing the distribution. For any vector `a` with
//! `|a| < 1`, if `|x - com| - a . (x - com) >= beta` at every point `x` of the part, then taking
//! the expectation under any distribution centred on the COM (so that `E[a . (x - com)] = 0`)
//! gives `c = E|x - com| >= beta`. The left side is convex in `x` with its minimum at the COM, so
//! over a part that does not contain the COM its minimum lies on the boundary, edge by edge,
//! where it has a closed form. Any `a` is a valid bound; we search along the direction away from
//! the nearest material (pressure there must be balanced by pressure on the far side), by a
//! bisection on the slope of the bound, concave in `a`, along it.

use crate::geometry::{Point, Vector, nearest_outside};

/// Bisection steps of the search along the direction away from the nearest material: the
/// bracket shrinks to 2^-6 = 1.6% of its width; every step's value is itself a valid bound, and
/// the best one seen is kept, so fewer steps only cost a little of the bound.
const SEARCH_STEPS: usize = 6;

/// A lower bound on the mean distance from `com` of any support pressure on the polygon
/// `vertices` whose centre of pressure is `com`: 0 if `com` lies in the material.
pub fn support_distance_bound(vertices: &[Point], com: Point) -> f64 {
    let Some((nearest_distance, nearest)) = nearest_outside(vertices, com) else {
        return 0.0;
    };
    let toward = (nearest - com) / nearest_distance;
    // Lifting the bound at the nearest material takes `a = -s toward`. The bound is concave
    // in `s`; its slope has the sign of the minimiser's offset toward the nearest material
    // (raising `s` lifts the values on that side and lowers the others), so a bisection on
    // that sign finds the best `s`. s = 0 gives the distance to the material itself.
    let mut best = nearest_distance;
    let (mut lo, mut hi) = (0.0, 0.999);
    for _ in 0..SEARCH_STEPS {
        let s = 0.5 * (lo + hi);
        let (value, minimiser) = bound_for(vertices, com, toward * -s);
        best = best.max(value);
        if minimiser.dot(&toward) > 0.0 {
            lo = s;
        } else {
            hi = s;
        }
    }
    best
}

/// `min over the boundary of |x - com| - a . (x - com)`, for `|a| < 1`, and where it is (from
/// the COM).
fn bound_for(vertices: &[Point], com: Point, a: Vector) -> (f64, Vector) {
    let n = vertices.len();
    let mut best = (f64::INFINITY, Vector::zeros());
    for i in 0..n {
        let p = vertices[i] - com;
        let d = vertices[(i + 1) % n] - vertices[i];
        let (value, t) = segment_minimum(p, d, a);
        if value < best.0 {
            best = (value, p + d * t);
        }
    }
    best
}

/// The minimum over `t in [0, 1]` of `phi(t) = |p + t d| - a . (p + t d)`, convex in `t`: at an
/// end or where `phi' = 0`, i.e. `(q + t D)^2 = k^2 |p + t d|^2` with `q = p . d`, `D = |d|^2`,
/// `k = a . d`, which is the quadratic `D t^2 + 2 q t + (q^2 - k^2 |p|^2) / (D - k^2) = 0`.
/// Evaluating `phi` at a root that is not the minimiser only adds a value above the minimum; a
/// discriminant that is negative yet the roots are real is rounding.
fn segment_minimum(p: Vector, d: Vector, a: Vector) -> (f64, f64) {
    let phi = |t: f64| {
        let x = p + d * t;
        (x.norm() - a.dot(&x), t)
    };
    let lower = |x: (f64, f64), y: (f64, f64)| if y.0 < x.0 { y } else { x };
    let mut best = lower(phi(0.0), phi(1.0));
    let (q, big_d, k) = (p.dot(&d), d.norm_squared(), a.dot(&d));
    let excess = big_d - k * k;
    if big_d > 0.0 && excess > 0.0 {
        let constant = (q * q - k * k * p.norm_squared()) / excess;
        // A double root (a stationary point at the foot of a perpendicular, k = 0) comes out
        // slightly negative in rounding: clamp it, since evaluating phi at one more point of
        // the segment can only bring the value closer to the true minimum.
        let root = (q * q - big_d * constant).max(0.0).sqrt();
        for t in [(-q + root) / big_d, (-q - root) / big_d] {
            if (0.0..=1.0).contains(&t) {
                best = lower(best, phi(t));
            }
        }
    }
    best
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::cross;
    use crate::test_outlines::l_bracket;
    use proptest::prelude::*;

    #[test]
    fn inside_the_material_the_bound_is_zero_and_outside_it_beats_the_distance() {
        let l = l_bracket();
        assert_eq!(support_distance_bound(&l, Point::new(5.0, 5.0)), 0.0);
        // The COM of the L, 6.5 from the nearest material: pressure near that edge must be
        // balanced by pressure at least 16.5 away on the other arm.
        let com = Point::new(26.5, 16.5);
        let bound = support_distance_bound(&l, com);
        assert!(bound > 6.5 + 1.0, "{bound}");
        // Two atoms that balance: (26.5, 10) at 6.5 and (10, 16.5) at 16.5 do not centre on
        // the COM; (26.5 + 16.5 t...) any centred distribution is above the bound. One such:
        // (36.5, 10) and (10, 26.5) and (10, 10) weighted to centre on (26.5, 16.5).
        let atoms = [
            Point::new(36.5, 10.0),
            Point::new(10.0, 26.5),
            Point::new(43.0, 10.0),
        ];
        let mean = atoms_mean_distance(&atoms, com).expect("the triangle holds the COM");
        assert!(bound <= mean + 1e-9, "{bound} > {mean}");
    }

    /// The mean distance from `com` of the distribution on three atoms centred on `com` (its
    /// barycentric weights), if `com` lies in their triangle.
    fn atoms_mean_distance(atoms: &[Point; 3], com: Point) -> Option<f64> {
        let [a, b, c] = *atoms;
        let area = cross(b - a, c - a);
        if area.abs() < 1e-12 {
            return None;
        }
        let wa = cross(b - com, c - com) / area;
        let wb = cross(c - com, a - com) / area;
        let wc = 1.0 - wa - wb;
        (wa >= 0.0 && wb >= 0.0 && wc >= 0.0)
            .then(|| wa * (a - com).norm() + wb * (b - com).norm() + wc * (c - com).norm())
    }

    proptest! {
        /// Sound: every three-atom distribution on the material centred on the COM (the
        /// extreme points of all centred distributions) has a mean distance at least the bound.
        #[test]
        fn no_centred_support_on_the_material_is_closer_than_the_bound(
            com in (12.0f64..70.0, 12.0f64..55.0),
            picks in proptest::collection::vec((0.0f64..1.0, 0.0f64..1.0, any::<bool>()), 3..40),
        ) {
            let l = l_bracket();
            let com = Point::new(com.0, com.1);
            let bound = support_distance_bound(&l, com);
            // Points of the material: either arm, uniformly.
            let points: Vec<Point> = picks
                .iter()
                .map(|&(u, v, arm)| if arm {
                    Point::new(80.0 * u, 10.0 * v)
                } else {
                    Point::new(10.0 * u, 10.0 + 50.0 * v)
                })
                .collect();
            for i in 0..points.len() {
                for j in i + 1..points.len() {
                    for k in j + 1..points.len() {
                        if let Some(mean) = atoms_mean_distance(&[points[i], points[j], points[k]], com) {
                            prop_assert!(bound <= mean + 1e-9, "bound {bound} > mean {mean}");
                        }
                    }
                }
            }
            prop_assert!(bound >= nearest_outside(&l, com).map_or(0.0, |n| n.0) - 1e-12);
        }
    }
}
