//! The tolerance figures: `grasp tolerance`'s (the paper's Fig. 11 and 12) and `grasp
//! tolerance optimise`'s (each vertex's least-cost tolerance, coloured by its influence).

use grasp_core::candidates::Grasp;
use grasp_core::geometry::Point;
use grasp_core::part::Part;
use grasp_core::sampling::PerturbedPart;
use grasp_core::tolerance_bounding::{Group, Scales, ToleranceProbe, Tolerances};

use grasp_core::plan::SuccessRate;

use super::chart::{Chart, PALETTE, Series};
use super::svg::{Style, Svg, draw_over_perturbations, part_bounds};
use crate::report::allocation::AllocationFile;
use crate::report::tolerance::Sweep;

/// The paper's Fig. 11: the part, 100 perturbations at the found tolerances, two-sigma circles
/// (red near-edge, blue other vertices, and the COM's when it has its own), and the grasp.
pub fn tolerance_figure(
    part: &Part,
    probe: &ToleranceProbe,
    grasp: &Grasp,
    found: Scales,
    jaw_width: f64,
) -> String {
    let r = part.r_max();
    let base = probe.base_sigma(Group::NearEdge);
    let near_sigma = found.near_edge * base;
    let other_sigma = found.other * base;
    let (mut svg, Canvas { line, caption }) =
        part_under_perturbations(part, probe, &probe.tolerances_at(found));
    for (v, near) in part.vertices().iter().zip(probe.near_edge()) {
        let (sigma, colour) = if *near {
            (near_sigma, "#d62728")
        } else {
            (other_sigma, "#1f77b4")
        };
        svg.circle(*v, 2.0 * sigma, Style::stroke(colour, 1.5 * line));
    }
    let com_sigma = found.com * probe.base_sigma(Group::Com);
    if com_sigma > 0.0 {
        svg.circle(
            part.com(),
            2.0 * com_sigma,
            Style::stroke("#c00000", 1.5 * line),
        );
    }
    svg.circle(part.com(), 5.0 * line, Style::filled("#c00000"));
    draw_grasp(&mut svg, grasp, jaw_width, r, line);
    svg.text(
        caption,
        0.06 * r,
        "#000000",
        &format!(
            "{}: 2-sigma circles at the found tolerances (red near-edge {:.3}, blue other {:.3}), jaw width {:.3}",
            part.name(),
            near_sigma,
            other_sigma,
            jaw_width
        ),
    );
    svg.finish(900.0)
}

/// A tolerance picture's line width and where its caption goes.
struct Canvas {
    line: f64,
    caption: Point,
}

/// The part under 100 of its perturbations at `tolerances`, in a frame with room for the
/// vertices' two-sigma circles.
fn part_under_perturbations(
    part: &Part,
    probe: &ToleranceProbe,
    tolerances: &Tolerances,
) -> (Svg, Canvas) {
    let r = part.r_max();
    let widest = tolerances.vertex.iter().copied().fold(0.0, f64::max);
    let (min, max) = part_bounds(part.vertices());
    let margin = 0.5 * r + 2.0 * widest.min(r);
    let mut svg = Svg::new(min, max, margin);
    let line = 0.004 * r;
    let perturbations: Vec<PerturbedPart> = (0..100)
        .filter_map(|k| {
            let mut perturbed = PerturbedPart::default();
            probe
                .draw_with(k, tolerances, 32, &mut perturbed)
                .then_some(perturbed)
        })
        .collect();
    draw_over_perturbations(&mut svg, part.vertices(), &perturbations, line);
    let caption = Point::new(min.x - margin + 0.05 * r, max.y + margin - 0.1 * r);
    (svg, Canvas { line, caption })
}

/// The grasp: its approach line into the contact point, and jaw 1 there.
fn draw_grasp(svg: &mut Svg, grasp: &Grasp, jaw_width: f64, r: f64, line: f64) {
    let start = grasp.contact - grasp.approach * (0.35 * r);
    svg.line(start, grasp.contact, Style::stroke("#000000", 3.0 * line));
    let jaw_end = grasp.contact + grasp.jaw_direction() * jaw_width;
    let back = grasp.approach * (-0.04 * r);
    svg.polygon(
        &[grasp.contact, jaw_end, jaw_end + back, grasp.contact + back],
        Style::stroke("#222222", line).with_fill("#f2b134"),
    );
}

/// `grasp tolerance optimise`'s picture: the part, 100 perturbations at the tolerances found,
/// each vertex's two-sigma circle to scale at its new tolerance, coloured by its influence on
/// Q (red: Q falls most when it loosens; grey: no influence; blue: Q rises), the COM and the
/// grasp.
pub fn allocation_figure(
    part: &Part,
    probe: &ToleranceProbe,
    grasp: &Grasp,
    found: &Tolerances,
    influence: &[f64],
    jaw_width: f64,
) -> String {
    let r = part.r_max();
    let (mut svg, Canvas { line, caption }) = part_under_perturbations(part, probe, found);
    let strongest = influence.iter().map(|x| x.abs()).fold(0.0, f64::max);
    for ((v, &sigma), &effect) in part.vertices().iter().zip(&found.vertex).zip(influence) {
        let colour = influence_colour(effect, strongest);
        svg.circle(*v, 2.0 * sigma, Style::stroke(&colour, 1.5 * line));
        svg.circle(*v, 2.5 * line, Style::filled(&colour));
    }
    // The COM's own two-sigma circle where it has a tolerance (not with the centroid model).
    if found.com > 0.0 && probe.com_model() != grasp_core::tolerance_bounding::ComModel::Centroid {
        svg.circle(
            part.com(),
            2.0 * found.com,
            Style::stroke("#c00000", 1.5 * line),
        );
    }
    svg.circle(part.com(), 5.0 * line, Style::filled("#c00000"));
    draw_grasp(&mut svg, grasp, jaw_width, r, line);
    svg.text(
        caption,
        0.06 * r,
        "#000000",
        &format!(
            "{}: 2-sigma circles at the least-cost tolerances for grasp #{} (dark red: the COM's); red: Q falls as the vertex loosens, grey: no effect, blue: Q rises",
            part.name(),
            probe.grasp(),
        ),
    );
    svg.finish(900.0)
}

/// `grasp tolerance optimise`'s curve: the manufacturing cost against Q (on the validation's
/// perturbations) along the search's loosening path, with the result marked; with a target,
/// the target; with a failure cost, the expected cost per part beside the manufacturing cost.
pub fn allocation_curve(file: &AllocationFile) -> String {
    let by = if file.by_lower_bound {
        "Q's 95% lower bound"
    } else {
        "Q"
    };
    let mut chart = Chart::new(
        format!("{}, grasp #{}: cost against {by}", file.part, file.grasp),
        format!("{by} on {} fresh perturbations", file.check_perturbations),
        "cost per part",
    );
    // The costs span decades from the tightest to the loosest.
    chart.y_log = true;
    let q = |row: &crate::report::allocation::PathRow| {
        if file.by_lower_bound {
            row.q_validation_lower95
        } else {
            row.q_validation
        }
    };
    chart.series.push(
        Series::line(
            format!("manufacturing cost, loosening from the {}", file.start),
            PALETTE[0],
            file.path.iter().map(|row| (q(row), row.cost)).collect(),
        )
        .with_marks(),
    );
    let expected: Vec<(f64, f64)> = file
        .path
        .iter()
        .filter_map(|row| Some((q(row), row.expected?)))
        .collect();
    if !expected.is_empty() {
        chart.series.push(
            Series::line(
                format!(
                    "expected cost (failure {})",
                    file.failure_cost.unwrap_or_default()
                ),
                PALETTE[4],
                expected,
            )
            .dashed(),
        );
    }
    let result = file.path.iter().find(|row| row.steps == file.steps);
    if let Some(row) = result {
        let cost = row.expected.unwrap_or(row.cost);
        chart
            .series
            .push(Series::dots("result", PALETTE[1], vec![(q(row), cost)]));
    }
    if let Some(target) = file.target {
        let costs = file.path.iter().map(|row| row.cost);
        let (lo, hi) = costs.fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), c| {
            (lo.min(c), hi.max(c))
        });
        if lo.is_finite() {
            chart.series.push(
                Series::line(
                    format!("target {target}"),
                    "#777777",
                    vec![(target, lo), (target, hi)],
                )
                .with_dash(super::chart::Dash::Dotted),
            );
        }
    }
    chart.to_svg()
}

/// Red for the strongest fall of Q, grey for none, blue for a rise, in between linearly.
fn influence_colour(effect: f64, strongest: f64) -> String {
    let t = if strongest > 0.0 {
        (effect / strongest).clamp(-1.0, 1.0)
    } else {
        0.0
    };
    let grey = (150.0, 150.0, 150.0);
    let towards = if t >= 0.0 {
        (214.0, 39.0, 40.0)
    } else {
        (31.0, 119.0, 180.0)
    };
    let mix = |a: f64, b: f64| (a + (b - a) * t.abs()).round() as u8;
    format!(
        "#{:02x}{:02x}{:02x}",
        mix(grey.0, towards.0),
        mix(grey.1, towards.1),
        mix(grey.2, towards.2)
    )
}

/// Fig. 12: Q against each vertex group's tolerance (as a multiple of the base), with the
/// threshold.
pub fn sweep_chart(title: &str, sweep: &Sweep, threshold: f64) -> String {
    let mut chart = Chart::new(title, "tolerance / base tolerance", "Q");
    chart.y_range = Some((0.0, 1.0));
    let curve = |qs: &[SuccessRate]| -> Vec<(f64, f64)> {
        sweep
            .scales
            .iter()
            .zip(qs)
            .map(|(s, q)| (*s, q.q()))
            .collect()
    };
    chart.series.push(Series::line(
        "near-edge vertices",
        PALETTE[0],
        curve(&sweep.near),
    ));
    chart
        .series
        .push(Series::line("other vertices", PALETTE[1], curve(&sweep.other)).dashed());
    let end = sweep.scales.last().copied().unwrap_or(1.0);
    chart.series.push(Series::line(
        format!("threshold {threshold}"),
        "#777777",
        vec![(0.0, threshold), (end, threshold)],
    ));
    chart.to_svg()
}
