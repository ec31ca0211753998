//! Helpers shared by the integration tests of grasp-core.

use grasp_core::geometry::Point;
use proptest::prelude::*;

/// A random star-shaped polygon (always simple), counter-clockwise, with `n` vertices at radii
/// in `radii` and angular jitter in `jitter` (fractions of the angular step).
pub fn star_polygon(
    n: usize,
    radii: std::ops::Range<f64>,
    jitter: std::ops::Range<f64>,
) -> impl Strategy<Value = Vec<Point>> {
    (
        prop::collection::vec(radii, n),
        prop::collection::vec(jitter, n),
    )
        .prop_map(move |(radii, jitter)| {
            (0..n)
                .map(|k| {
                    let a = (k as f64 + jitter[k]) * std::f64::consts::TAU / n as f64;
                    Point::new(radii[k] * a.cos(), radii[k] * a.sin())
                })
                .collect()
        })
}
