//! The paper's whisker diagram of a plan.

use grasp_core::candidates::Grasp;
use grasp_core::contact::{Jaw, first_contact};
use grasp_core::geometry::{Point, Vector};
use grasp_core::part::Part;
use grasp_core::plan::PlanResult;
use grasp_sim::plan::PhysicsPlan;

use super::svg::{Style, Svg, part_bounds};

/// The colour of physics in every picture of a plan.
const PHYSICS_COLOUR: &str = "#1f5fbf";

/// The paper's whisker diagram: each candidate a segment from its contact point back along its
/// approach line, length proportional to Q; eliminated grasps in red; the best grasp labelled,
/// with both jaws drawn.
pub fn whisker(part: &Part, result: &PlanResult) -> String {
    whisker_with(part, result, None)
}

/// [`whisker`] with physics beside the model: each candidate's P a thin blue segment beside
/// its Q, and the physics' g* labelled too.
pub fn whisker_with_physics(part: &Part, result: &PlanResult, physics: &PhysicsPlan) -> String {
    whisker_with(part, result, Some(physics))
}

fn whisker_with(part: &Part, result: &PlanResult, physics: Option<&PhysicsPlan>) -> String {
    let r = part.r_max();
    let longest = 0.6 * r;
    let (min, max) = part_bounds(part.vertices());
    let mut svg = Svg::new(min, max, longest + 0.15 * r);
    let line = 0.004 * r;
    svg.comment(&format!(
        "{}: whisker diagram, {} grasps, Q* = {:.3}",
        part.name(),
        result.grasps.len(),
        result.q_star
    ));
    svg.polygon(
        part.vertices(),
        Style::stroke("#1f3b73", 2.5 * line).with_fill("#dbe8ff"),
    );
    svg.circle(part.com(), 5.0 * line, Style::filled("#c00000"));
    for (g, outcome) in result.candidates.grasps.iter().zip(&result.grasps) {
        let colour = if outcome.eliminated_after_round.is_some() {
            "#d62728"
        } else {
            "#2a9d5c"
        };
        let tip = g.contact - g.approach * (longest * outcome.q());
        svg.line(g.contact, tip, Style::stroke(colour, 1.6 * line));
        svg.circle(g.contact, 1.8 * line, Style::filled(colour));
        if let Some(p) = physics.and_then(|physics| physics.simulated_rate(g.id)) {
            // Beside the Q whisker, a few line widths along the jaw, so both stay readable.
            let beside = g.jaw_direction() * (3.0 * line);
            let from = g.contact + beside;
            svg.line(
                from,
                from - g.approach * (longest * p),
                Style::stroke(PHYSICS_COLOUR, 1.2 * line),
            );
        }
    }
    if let Some(physics) = physics {
        let g = &result.candidates.grasps[physics.best];
        let p = physics.simulated_rate(physics.best).unwrap_or(0.0);
        let from = g.contact + g.jaw_direction() * (3.0 * line);
        let tip = from - g.approach * (longest * p);
        svg.line(from, tip, Style::stroke(PHYSICS_COLOUR, 3.0 * line));
        let label = 0.07 * r;
        svg.text(
            tip - g.approach * (label * 0.5) + Vector::new(0.0, label / 2.0),
            label,
            PHYSICS_COLOUR,
            &format!("physics g* #{}: P = {p:.2}", physics.best),
        );
    }
    if let Some(best) = result.best {
        let g = &result.candidates.grasps[best];
        draw_jaws(&mut svg, part, result, g, line);
        let tip = g.contact - g.approach * (longest * result.grasps[best].q());
        svg.line(g.contact, tip, Style::stroke("#000000", 3.0 * line));
        let label = 0.07 * r;
        // Beyond the tip, away from the part; along the approach line when Q = 0 leaves no
        // whisker to point along.
        let outward = if tip == g.contact {
            -g.approach
        } else {
            (tip - g.contact).normalize()
        };
        svg.text(
            tip + outward * label * 0.5 + Vector::new(0.0, -label / 2.0),
            label,
            "#000000",
            &format!("g* #{best}: Q = {:.2}", result.grasps[best].q()),
        );
    }
    let label = 0.06 * r;
    svg.text(
        Point::new(min.x - longest, max.y + longest),
        label,
        "#000000",
        &match physics {
            None => format!(
                "{}: {} grasps, whisker length = Q (green kept, red eliminated)",
                part.name(),
                result.grasps.len()
            ),
            Some(_) => format!(
                "{}: {} grasps, whisker length = Q (green kept, red eliminated), P in blue",
                part.name(),
                result.grasps.len()
            ),
        },
    );
    svg.finish(900.0)
}

/// Both jaws of the best grasp `g`: jaw 1 where it first touches the nominal part, jaw 2 where
/// it would close.
fn draw_jaws(svg: &mut Svg, part: &Part, result: &PlanResult, g: &Grasp, line: f64) {
    let r = part.r_max();
    let w = result.model.jaw_width;
    let jaw = Jaw::new(g, w);
    let tau = g.jaw_direction();
    let travel1 = first_contact(part.vertices(), &jaw, result.model.length_tolerance)
        .map_or(0.0, |c| c.travel);
    let opposite = Jaw {
        approach: -jaw.approach,
        ..jaw
    };
    let travel2 = first_contact(part.vertices(), &opposite, result.model.length_tolerance)
        .map_or(2.0 * r, |c| -c.travel);
    let thickness = 0.04 * r;
    for (travel, outward) in [(travel1, -1.0), (travel2, 1.0)] {
        let a = jaw.point_at(0.0, travel);
        let b = a + tau * w;
        let back = g.approach * (outward * thickness);
        svg.polygon(
            &[a, b, b + back, a + back],
            Style::stroke("#222222", line).with_fill("#f2b134"),
        );
    }
}
