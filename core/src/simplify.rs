//! The polygon extension of Ramer-Douglas-Peucker filtering (Algorithm 2, step 1): the filtered
//! shape S_C whose edges decide where nominal contact points go.
//!
//! For each edge of the polygon, the edge is removed, the remaining boundary (an open polyline
//! from the edge's end round to its start) is smoothed by RDP with distance `d`, and the two
//! vertices are reconnected. Of all these candidates, the one with the fewest edges wins; ties go
//! to the lowest opening edge, so the result is deterministic. Candidates that are not simple
//! polygons (RDP can create crossings) are skipped; the unfiltered polygon is always a fallback.
//! The RDP step itself is [`geo::Simplify::simplify_idx`].
//!
//! Filtering only removes vertices (never adds edges), and every removed vertex lies within `d`
//! of the edge that replaced it.
//!
//! ```
//! use grasp_core::geometry::Point;
//! use grasp_core::simplify::filter_outline;
//! // A square with a shallow bump on its bottom edge.
//! let outline = [Point::new(0.0, 0.0), Point::new(5.0, 0.2), Point::new(10.0, 0.0),
//!                Point::new(10.0, 10.0), Point::new(0.0, 10.0)];
//! assert_eq!(filter_outline(&outline, 0.5), vec![0, 2, 3, 4]);
//! assert_eq!(filter_outline(&outline, 0.0), vec![0, 1, 2, 3, 4]);
//! ```

use geo::Simplify;

use crate::geometry::{Point, first_self_intersection, signed_area};

/// At most this many opening edges are tried; on larger outlines they are spread evenly. Each
/// try is an RDP pass (n log n typical), so this bounds filtering to well under a second at the
/// vertex cap.
pub const MAX_OPENINGS: usize = 256;

/// Indices (into `vertices`, counter-clockwise, ascending from the lowest kept index) of the
/// filtered polygon's vertices. `distance <= 0` keeps every vertex.
pub fn filter_outline(vertices: &[Point], distance: f64) -> Vec<usize> {
    let n = vertices.len();
    let all: Vec<usize> = (0..n).collect();
    if distance <= 0.0 || !distance.is_finite() || n <= 3 {
        return all;
    }
    let openings = n.min(MAX_OPENINGS);
    let mut best = all;
    for j in 0..openings {
        let opening = j * n / openings;
        // Polyline from the end of edge `opening` round to its start: v[o+1], ..., v[o].
        let chain: Vec<usize> = (1..=n).map(|k| (opening + k) % n).collect();
        let line: geo::LineString<f64> = chain
            .iter()
            .map(|&i| geo::Coord {
                x: vertices[i].x,
                y: vertices[i].y,
            })
            .collect();
        let kept_positions = line.simplify_idx(distance);
        if kept_positions.len() < 3 || kept_positions.len() >= best.len() {
            continue;
        }
        let mut kept: Vec<usize> = kept_positions.iter().map(|&k| chain[k]).collect();
        kept.sort_unstable();
        let polygon: Vec<Point> = kept.iter().map(|&i| vertices[i]).collect();
        if signed_area(&polygon) > 0.0 && first_self_intersection(&polygon).is_none() {
            best = kept;
        }
    }
    best
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::closest_on_segment;

    fn pts(coords: &[(f64, f64)]) -> Vec<Point> {
        coords.iter().map(|&(x, y)| Point::new(x, y)).collect()
    }

    #[test]
    fn serrated_edge_becomes_straight() {
        // A 100 x 40 block whose top edge carries a 1 mm saw-tooth.
        let mut outline = pts(&[(0.0, 0.0), (100.0, 0.0), (100.0, 40.0)]);
        for k in 1..10 {
            let x = 100.0 - 10.0 * k as f64;
            let y = if k % 2 == 1 { 41.0 } else { 40.0 };
            outline.push(Point::new(x, y));
        }
        outline.push(Point::new(0.0, 40.0));
        let kept = filter_outline(&outline, 1.5);
        assert_eq!(kept, vec![0, 1, 2, outline.len() - 1]);
        // A distance below the tooth height keeps the teeth.
        assert_eq!(filter_outline(&outline, 0.5).len(), outline.len());
    }

    #[test]
    fn large_features_survive() {
        // An L-bracket: no vertex is within 2 of the others' edges.
        let l = pts(&[
            (0.0, 0.0),
            (80.0, 0.0),
            (80.0, 12.0),
            (12.0, 12.0),
            (12.0, 60.0),
            (0.0, 60.0),
        ]);
        assert_eq!(filter_outline(&l, 2.0), (0..6).collect::<Vec<_>>());
    }

    #[test]
    fn removed_vertices_stay_within_distance() {
        let outline: Vec<Point> = (0..60)
            .map(|k| {
                let a = k as f64 * std::f64::consts::TAU / 60.0;
                let r = 20.0 + if k % 3 == 0 { 0.8 } else { 0.0 };
                Point::new(r * a.cos(), r * a.sin())
            })
            .collect();
        let d = 1.0;
        let kept = filter_outline(&outline, d);
        assert!(kept.len() < outline.len());
        let filtered: Vec<Point> = kept.iter().map(|&i| outline[i]).collect();
        for v in &outline {
            let dist = (0..filtered.len())
                .map(|i| closest_on_segment(*v, filtered[i], filtered[(i + 1) % filtered.len()]).0)
                .fold(f64::INFINITY, f64::min);
            assert!(dist <= d + 1e-9, "{dist}");
        }
    }
}
