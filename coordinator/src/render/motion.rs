//! The motion of one simulated grasp, in the grasp frame (approach direction up, jaw side to
//! the right, part units): a still of its start and end, and an animation of the push and the
//! squeeze.

use grasp_core::geometry::{Point, Vector, rotate};
use grasp_core::part::Part;
use grasp_sim::batch::SimulationJob;
use grasp_sim::outcome::FailurePhase;
use grasp_sim::simulate::{Phase, Trace, TraceFrame};

use super::svg::{Style, Svg, part_bounds};

/// Frames an animation keeps at most (evenly spaced over the motion).
const MAX_ANIMATION_FRAMES: usize = 150;

/// For a job of a single grasp: its motion on the nominal part, still and animated (`None`
/// for more grasps, or a grasp that failed before any step).
pub fn motion_pictures(job: &SimulationJob, part: &Part) -> Option<(String, String)> {
    let [grasp] = job.grasps() else {
        return None;
    };
    let mut trace = Trace::default();
    let outcome = job.simulate_nominal(0, Some(&mut trace));
    let title = format!(
        "{}: grasp {} on the nominal part: {}",
        part.name(),
        grasp.id,
        outcome.failure.map_or("held", FailurePhase::name)
    );
    let scale = MotionScale {
        r_max: part.r_max(),
    };
    motion_figure(&trace, scale, &title).zip(motion_animation(&trace, scale, &title))
}

/// What the drawings need besides the trace.
#[derive(Debug, Clone, Copy)]
pub struct MotionScale {
    /// Part units per grasp-frame unit (R_max).
    pub r_max: f64,
}

/// The still: the part at the start (dashed) and at the end, jaw 1 at both, jaw 2 at the end,
/// and the COM's path. `None` for an empty trace (a grasp that failed before any step).
pub fn motion_figure(trace: &Trace, scale: MotionScale, title: &str) -> Option<String> {
    let (first, last) = (trace.frames.first()?, trace.frames.last()?);
    let mut svg = canvas(trace, scale);
    let line = 0.006 * scale.r_max;
    svg.comment(title);
    svg.polygon(
        &outline_at(trace, first, scale),
        Style::stroke("#888", line).with_dash("1.5,1"),
    );
    svg.polygon(
        &jaw(trace, first.jaw1_face, -1.0, scale),
        Style::filled("#bbb").with_opacity(0.5),
    );
    svg.polygon(
        &outline_at(trace, last, scale),
        Style::stroke("#1f77b4", line).with_fill("#d6e6f4"),
    );
    svg.polygon(
        &jaw(trace, last.jaw1_face, -1.0, scale),
        Style::filled("#444"),
    );
    if let Some(face) = last.jaw2_face {
        svg.polygon(&jaw(trace, face, 1.0, scale), Style::filled("#444"));
    }
    let path: Vec<Point> = trace.frames.iter().map(|f| at(f.com, scale)).collect();
    svg.polyline(&path, Style::stroke("#d62728", line));
    svg.circle(at(first.com, scale), 2.0 * line, Style::filled("#d62728"));
    svg.circle(at(last.com, scale), 3.0 * line, Style::filled("#d62728"));
    let (min, max) = bounds(trace, scale);
    let size = 0.05 * scale.r_max;
    svg.text(Point::new(min.x, max.y + 1.5 * size), size, "#000", title);
    Some(svg.finish(900.0))
}

/// The animation: part and jaws moving through the push and the squeeze, looping. `None` for
/// an empty trace.
pub fn motion_animation(trace: &Trace, scale: MotionScale, title: &str) -> Option<String> {
    let moving: Vec<&TraceFrame> = trace
        .frames
        .iter()
        .filter(|f| f.phase != Phase::Hold)
        .collect();
    let stride = moving.len().div_ceil(MAX_ANIMATION_FRAMES).max(1);
    let kept: Vec<&TraceFrame> = moving.iter().copied().step_by(stride).collect();
    let first = kept.first()?;
    let seconds = (2.0 * moving.last()?.time).clamp(3.0, 10.0);
    let mut svg = canvas(trace, scale);
    svg.comment(title);
    let line = 0.006 * scale.r_max;
    let every = vec![true; kept.len()];
    let part: Vec<Vec<Point>> = kept.iter().map(|f| outline_at(trace, f, scale)).collect();
    svg.animated_polygon(
        &part,
        &every,
        seconds,
        Style::stroke("#1f77b4", line).with_fill("#d6e6f4"),
    );
    let jaw1: Vec<Vec<Point>> = kept
        .iter()
        .map(|f| jaw(trace, f.jaw1_face, -1.0, scale))
        .collect();
    svg.animated_polygon(&jaw1, &every, seconds, Style::filled("#444"));
    let jaw2_start = kept
        .iter()
        .find_map(|f| f.jaw2_face)
        .unwrap_or(first.jaw1_face);
    let jaw2: Vec<Vec<Point>> = kept
        .iter()
        .map(|f| jaw(trace, f.jaw2_face.unwrap_or(jaw2_start), 1.0, scale))
        .collect();
    let shown: Vec<bool> = kept.iter().map(|f| f.jaw2_face.is_some()).collect();
    svg.animated_polygon(&jaw2, &shown, seconds, Style::filled("#444"));
    let (min, max) = bounds(trace, scale);
    let size = 0.05 * scale.r_max;
    svg.text(Point::new(min.x, max.y + 1.5 * size), size, "#000", title);
    Some(svg.finish(900.0))
}

/// A point of the grasp frame in drawing units.
fn at(v: Vector, scale: MotionScale) -> Point {
    Point::new(v.x * scale.r_max, v.y * scale.r_max)
}

fn outline_at(trace: &Trace, frame: &TraceFrame, scale: MotionScale) -> Vec<Point> {
    trace
        .outline
        .iter()
        .map(|&v| at(frame.com + rotate(v, frame.angle), scale))
        .collect()
}

/// A jaw of the trace's gripper spanning the band, its face at `face`, its body beyond it on
/// `side` (+1 above, -1 below).
fn jaw(trace: &Trace, face: f64, side: f64, scale: MotionScale) -> Vec<Point> {
    let (w, depth) = (trace.jaw_width, side * trace.jaw_depth);
    [
        (0.0, face),
        (w, face),
        (w, face + depth),
        (0.0, face + depth),
    ]
    .iter()
    .map(|&(x, y)| at(Vector::new(x, y), scale))
    .collect()
}

/// Everything the motion reaches: every outline and both jaws.
fn bounds(trace: &Trace, scale: MotionScale) -> (Point, Point) {
    let mut points: Vec<Point> = trace
        .frames
        .iter()
        .flat_map(|f| outline_at(trace, f, scale))
        .collect();
    for f in [trace.frames.first(), trace.frames.last()]
        .into_iter()
        .flatten()
    {
        points.extend(jaw(trace, f.jaw1_face, -1.0, scale));
        if let Some(face) = f.jaw2_face {
            points.extend(jaw(trace, face, 1.0, scale));
        }
    }
    part_bounds(&points)
}

fn canvas(trace: &Trace, scale: MotionScale) -> Svg {
    let (min, max) = bounds(trace, scale);
    Svg::new(min, max, 0.12 * scale.r_max)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn trace() -> Trace {
        let frame = |time: f64, phase, y: f64, jaw2: Option<f64>| TraceFrame {
            time,
            phase,
            com: Vector::new(0.5, 0.5 + y),
            angle: 0.1 * y,
            jaw1_face: y,
            jaw2_face: jaw2,
        };
        Trace {
            outline: vec![
                Vector::new(-0.5, -0.5),
                Vector::new(0.5, -0.5),
                Vector::new(0.5, 0.5),
                Vector::new(-0.5, 0.5),
            ],
            jaw_width: 0.5,
            jaw_depth: 0.25,
            frames: vec![
                frame(0.0, Phase::Push, 0.0, None),
                frame(0.1, Phase::Push, 0.1, None),
                frame(0.2, Phase::Squeeze, 0.1, Some(1.2)),
                frame(0.3, Phase::Hold, 0.1, Some(1.1)),
            ],
        }
    }

    const SCALE: MotionScale = MotionScale { r_max: 10.0 };

    #[test]
    fn the_still_shows_both_outlines_both_jaws_and_the_com_path() {
        let svg = motion_figure(&trace(), SCALE, "grasp 3").unwrap();
        assert_eq!(svg.matches("<polygon").count(), 5);
        assert_eq!(svg.matches("<polyline").count(), 1);
        assert!(svg.contains("grasp 3"));
    }

    #[test]
    fn the_animation_moves_the_part_and_shows_jaw_two_only_once_it_closes() {
        let svg = motion_animation(&trace(), SCALE, "grasp 3").unwrap();
        assert_eq!(svg.matches("<animate attributeName=\"points\"").count(), 3);
        // Jaw 2 is hidden in the two push frames, shown in the squeeze frame (hold left out).
        assert!(svg.contains(r#"values="0;0;1""#), "{svg}");
    }

    #[test]
    fn an_empty_trace_draws_nothing() {
        assert!(motion_figure(&Trace::default(), SCALE, "").is_none());
        assert!(motion_animation(&Trace::default(), SCALE, "").is_none());
    }
}
