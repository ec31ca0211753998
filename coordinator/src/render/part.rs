//! The part figure of `grasp inspect` (the paper's Fig. 1).

use grasp_core::candidates::CandidateSet;
use grasp_core::geometry::Point;
use grasp_core::part::Part;
use grasp_core::sampling::PerturbedPart;

use super::svg::{Style, Svg, draw_over_perturbations, part_bounds};

/// The paper's Fig. 1: perturbations in grey under the nominal part, one-sigma circles on the
/// vertices and the COM, and each candidate's approach line.
pub fn part_figure(
    part: &Part,
    candidates: &CandidateSet,
    perturbations: &[PerturbedPart],
    jaw_width: f64,
) -> String {
    let r = part.r_max();
    let sigmas = part.tolerance().resolve(r);
    let approach_length = 0.35 * r;
    let (min, max) = part_bounds(part.vertices());
    let margin = approach_length + 3.0 * sigmas.vertex.max(sigmas.com) + 0.1 * r;
    let mut svg = Svg::new(min, max, margin);
    let line = 0.004 * r;
    svg.comment(&format!(
        "{}: {} perturbations, {} candidate grasps, jaw width {jaw_width:.4}",
        part.name(),
        perturbations.len(),
        candidates.grasps.len()
    ));
    draw_over_perturbations(&mut svg, part.vertices(), perturbations, line);
    if candidates.filtered.len() < part.vertices().len() {
        let mut filtered: Vec<Point> = candidates
            .filtered
            .iter()
            .map(|&i| part.vertices()[i])
            .collect();
        filtered.push(filtered[0]);
        svg.polyline(&filtered, Style::stroke("#7a4fb0", 1.5 * line));
    }
    for v in part.vertices() {
        svg.circle(*v, sigmas.vertex, Style::stroke("#e07b00", 1.5 * line));
    }
    for g in &candidates.grasps {
        let start = g.contact - g.approach * approach_length;
        svg.line(start, g.contact, Style::stroke("#0a8a5a", 1.2 * line));
        svg.circle(g.contact, 2.0 * line, Style::filled("#0a8a5a"));
    }
    svg.circle(part.com(), sigmas.com, Style::stroke("#c00000", 2.0 * line));
    svg.circle(part.com(), 6.0 * line, Style::filled("#c00000"));
    let label = 0.06 * r;
    svg.text(
        Point::new(min.x - margin + label, max.y + margin - 1.5 * label),
        label,
        "#000000",
        &format!(
            "{}: {} perturbations (grey), 1-sigma circles, {} approach lines",
            part.name(),
            perturbations.len(),
            candidates.grasps.len()
        ),
    );
    svg.finish(900.0)
}
