//! f_beta: force closure by the second jaw (model notes, "Similar configuration sets and
//! f_beta").
//!
//! For pushes that end flat on an edge, closure is computed once per edge of a perturbation, as
//! the set of jaw positions `b` (the jaw covering `[b, b + w]` in edge coordinates) for which
//! the second jaw closes, over the positions the grasps of that set can end in. In the edge
//! frame (edge on `y = 0`, part above, jaw 1 below pushing up) the second jaw comes down over
//! the same band and first touches the highest part point over `[b, b + w]`: the top segment at
//! one of its corners, or a vertex strictly inside. Between events (a corner passing a vertex's
//! x, the jaw passing an end of the edge) that contact moves linearly with `b`, and the
//! two-contact friction-cone test (Nguyen) becomes a handful of linear inequalities in `b`:
//! closure holds on an exactly computed interval per piece.
//!
//! Two-point pushes (and, when enabled, slip closure) are tested per grasp at their single
//! position.

use crate::contact::{ContactKind, Jaw, first_contact};
use crate::geometry::{HalfPlane, Point, Vector, clip_segment, perp_ccw};
use crate::model::ModelConfig;
use crate::outcome::ClosureMode;
use crate::push::{EdgeFrame, TwoPointPush};

/// An interval of jaw positions with force closure, and the mode that gives it at its start.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ClosureSpan {
    pub lo: f64,
    pub hi: f64,
    pub mode: ClosureMode,
}

/// A top-of-part candidate for jaw 2's first contact, linear in `b` on a piece:
/// contact at `(x_rate b + x0, y_rate b + y0)`.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Candidate {
    x_rate: f64,
    x0: f64,
    y_rate: f64,
    y0: f64,
    /// Jaw 2's cone.
    cone: CandidateCone,
    mode: ClosureMode,
    /// The polygon edge jaw 2's corner touches (corner candidates).
    edge: Option<usize>,
}

/// The top of the part under one of jaw 2's corners.
#[derive(Debug, Clone, Copy, PartialEq)]
enum TopAt {
    /// An edge's interior: `(edge, slope, intercept)` in the edge frame.
    Segment(usize, f64, f64),
    /// A vertex exactly under the corner, above every edge interior there (the edges meeting
    /// at it only touch its x at their ends).
    Vertex(f64, f64),
}

/// The friction cone at a candidate contact of jaw 2.
#[derive(Debug, Clone, Copy, PartialEq)]
enum CandidateCone {
    /// A jaw corner on an edge's interior: about that edge's inward normal (edge frame).
    Edge((f64, f64)),
    /// A vertex strictly inside the band: about the jaw normal.
    Face,
    /// A jaw corner exactly on a vertex: the contact normal is undecided, so it closes nothing,
    /// but it is there, and a lower candidate does not touch first.
    Undecided,
}

impl Candidate {
    fn y(&self, b: f64) -> f64 {
        self.y_rate * b + self.y0
    }
}

/// Vertices of one perturbation in one edge's frame, reused across calls.
#[derive(Debug, Default, Clone)]
pub struct EdgeView {
    points: Vec<(f64, f64)>,
    inward: Vec<(f64, f64)>,
    length: f64,
    edge: usize,
}

impl EdgeView {
    /// Load the frame of `edge`.
    pub fn load(&mut self, vertices: &[Point], edge: usize) {
        let frame = EdgeFrame::new(vertices, edge);
        let to_frame = |v: Vector| (v.dot(&frame.along), v.dot(&frame.inward));
        self.points.clear();
        self.points
            .extend(vertices.iter().map(|&p| to_frame(p - frame.origin)));
        let n = vertices.len();
        self.inward.clear();
        self.inward.extend((0..n).map(|i| {
            let d = vertices[(i + 1) % n] - vertices[i];
            to_frame(perp_ccw(d / d.norm()))
        }));
        self.length = frame.length;
        self.edge = edge;
    }

    /// What jaw 2's corner at `x` meets first: the highest segment over `x` (not counting
    /// vertical segments and edges that only touch `x` at an end), as `(edge, slope,
    /// intercept)`, unless a vertex within `tol` of `x` lies higher (by `tol`): then that vertex.
    fn top_at(&self, x: f64, tol: f64) -> Option<TopAt> {
        let n = self.points.len();
        let mut best: Option<(f64, usize, f64, f64)> = None;
        let mut vertex: Option<(f64, f64)> = None;
        for i in 0..n {
            let (xa, ya) = self.points[i];
            if (xa - x).abs() <= tol && vertex.is_none_or(|(_, y)| ya > y) {
                vertex = Some((xa, ya));
            }
            let (xb, yb) = self.points[(i + 1) % n];
            if !((xa < x && x < xb) || (xb < x && x < xa)) {
                continue;
            }
            let slope = (yb - ya) / (xb - xa);
            let y = ya + slope * (x - xa);
            if best.is_none_or(|(y_best, ..)| y > y_best) {
                best = Some((y, i, slope, ya - slope * xa));
            }
        }
        match (best, vertex) {
            (segment, Some((xv, yv))) if segment.is_none_or(|(y, ..)| yv > y + tol) => {
                Some(TopAt::Vertex(xv, yv))
            }
            (segment, _) => {
                segment.map(|(_, i, slope, intercept)| TopAt::Segment(i, slope, intercept))
            }
        }
    }

    /// The highest vertex strictly inside `(lo, hi)` in x.
    fn top_vertex(&self, lo: f64, hi: f64) -> Option<(f64, f64)> {
        self.points
            .iter()
            .filter(|&&(x, _)| lo < x && x < hi)
            .copied()
            .max_by(|a, b| a.1.total_cmp(&b.1))
    }
}

/// The slopes `k` for which `x1 - x2 = Y (k, -1)` lies inside both jaw 1's cone (about +y) and
/// a cone of half-angle `alpha` about `normal` at jaw 2, or `None` if the cones share no
/// direction.
fn shared_slopes(normal: (f64, f64), alpha: f64) -> Option<(f64, f64)> {
    use std::f64::consts::{FRAC_PI_2, PI};
    let mut angle = normal.1.atan2(normal.0);
    // Bring the normal's angle next to straight down (-pi/2).
    if angle > FRAC_PI_2 {
        angle -= 2.0 * PI;
    }
    let lo = (angle - alpha).max(-FRAC_PI_2 - alpha);
    let hi = (angle + alpha).min(-FRAC_PI_2 + alpha);
    if lo > hi {
        return None;
    }
    // Direction angle psi in (-pi, 0) to slope k = -cot(psi).
    let slope = |psi: f64| psi.cos() / -psi.sin();
    Some((slope(lo), slope(hi)))
}

/// `b` satisfying `rate b + constant <= -tol`, as an interval.
fn solve(rate: f64, constant: f64, tol: f64) -> (f64, f64) {
    let bound = -tol - constant;
    if rate.abs() < 1e-15 {
        if constant <= -tol {
            (f64::NEG_INFINITY, f64::INFINITY)
        } else {
            (f64::INFINITY, f64::NEG_INFINITY)
        }
    } else if rate > 0.0 {
        (f64::NEG_INFINITY, bound / rate)
    } else {
        (bound / rate, f64::INFINITY)
    }
}

/// The positions `b` at which `candidate` closes with jaw 1 on the edge `[0, length]`.
fn candidate_interval(
    candidate: &Candidate,
    (k_lo, k_hi): (f64, f64),
    width: f64,
    length: f64,
    tol: f64,
) -> (f64, f64) {
    // t_lo(b) = X + Y k_lo and t_hi(b) = X + Y k_hi, linear in b.
    let lo_rate = candidate.x_rate + candidate.y_rate * k_lo;
    let lo_const = candidate.x0 + candidate.y0 * k_lo;
    let hi_rate = candidate.x_rate + candidate.y_rate * k_hi;
    let hi_const = candidate.x0 + candidate.y0 * k_hi;
    // Some jaw-1 contact t in [max(b, 0), min(b + w, L)] must lie in [t_lo, t_hi].
    let conditions = [
        (lo_rate - 1.0, lo_const - width), // t_lo <= b + w
        (lo_rate, lo_const - length),      // t_lo <= L
        (1.0 - hi_rate, -hi_const),        // b <= t_hi
        (-hi_rate, -hi_const),             // 0 <= t_hi
        (-1.0, -width),                    // b > -w: the jaw overlaps the edge
        (1.0, -length),                    // b < L
    ];
    conditions
        .iter()
        .fold((f64::NEG_INFINITY, f64::INFINITY), |(lo, hi), &(r, c)| {
            let (a, b) = solve(r, c, tol);
            (lo.max(a), hi.min(b))
        })
}

/// The candidates for jaw 2's first contact at positions around `b` (corners and interior
/// vertex), each linear in `b` until the next event.
fn candidates_at(view: &EdgeView, b: f64, config: &ModelConfig) -> [Option<Candidate>; 3] {
    let w = config.jaw_width;
    let corner = |offset: f64| {
        let (edge, slope, intercept) = match view.top_at(b + offset, config.length_tolerance)? {
            TopAt::Segment(edge, slope, intercept) => (edge, slope, intercept),
            // Jaw 2's corner lands on the vertex.
            TopAt::Vertex(x, y) => {
                return Some(Candidate {
                    x_rate: 0.0,
                    x0: x,
                    y_rate: 0.0,
                    y0: y,
                    cone: CandidateCone::Undecided,
                    mode: ClosureMode::Friction,
                    edge: None,
                });
            }
        };
        Some(Candidate {
            x_rate: 1.0,
            x0: offset,
            y_rate: slope,
            y0: slope * offset + intercept,
            cone: CandidateCone::Edge(view.inward[edge]),
            mode: ClosureMode::Friction,
            edge: Some(edge),
        })
    };
    let vertex = view.top_vertex(b, b + w).map(|(x, y)| Candidate {
        x_rate: 0.0,
        x0: x,
        y_rate: 0.0,
        y0: y,
        cone: CandidateCone::Face,
        mode: ClosureMode::Vertex,
        edge: None,
    });
    [corner(0.0), corner(w), vertex]
}

/// The shared slopes of a candidate's cone with jaw 1's (computed only for touching
/// candidates: it costs trigonometry).
fn candidate_cone(candidate: &Candidate, config: &ModelConfig) -> Option<(f64, f64)> {
    let alpha = config.closure_angle();
    match candidate.cone {
        CandidateCone::Edge(normal) => shared_slopes(normal, alpha),
        CandidateCone::Undecided => None,
        CandidateCone::Face => {
            let t = if config.closure.strict_vertex {
                0.0
            } else {
                alpha.tan()
            };
            Some((-t, t))
        }
    }
}

/// The closure of one edge: the pieces with their modes, and their union.
#[derive(Debug, Default, Clone, PartialEq)]
pub struct ClosureSpans {
    /// Per-piece spans, sorted by start; they may overlap (several touching candidates).
    pieces: Vec<ClosureSpan>,
    /// The union of the pieces, sorted, disjoint.
    merged: Vec<(f64, f64)>,
}

impl ClosureSpans {
    /// The union of the spans.
    pub fn merged(&self) -> &[(f64, f64)] {
        &self.merged
    }

    /// Whether every position in `[b_lo, b_hi]` closes, and how. The mode does not depend on
    /// the order the pieces were found in (so it is the same for a mirrored part): friction if
    /// any friction piece meets the interval, else vertex.
    pub fn query(&self, b_lo: f64, b_hi: f64) -> Option<ClosureMode> {
        let index = self.merged.partition_point(|s| s.0 <= b_lo);
        let (_, hi) = *self.merged.get(index.checked_sub(1)?)?;
        if b_hi > hi {
            return None;
        }
        let friction = self
            .pieces
            .iter()
            .take_while(|p| p.lo <= b_hi)
            .any(|p| p.hi >= b_lo && p.mode == ClosureMode::Friction);
        Some(if friction {
            ClosureMode::Friction
        } else {
            ClosureMode::Vertex
        })
    }
}

/// Closure spans on one edge over the merged query ranges `queries` (sorted, disjoint, closed;
/// a range may be a single point), into `spans`.
pub fn closure_spans(
    view: &EdgeView,
    queries: &[(f64, f64)],
    config: &ModelConfig,
    events: &mut Vec<f64>,
    spans: &mut ClosureSpans,
) {
    let out = &mut spans.pieces;
    out.clear();
    spans.merged.clear();
    if config.closure_angle() <= 0.0 {
        return;
    }
    let w = config.jaw_width;
    let length = view.length;
    for &(q_lo, q_hi) in queries {
        events.clear();
        events.push(q_lo);
        events.push(q_hi);
        let mut add = |x: f64| {
            if q_lo < x && x < q_hi {
                events.push(x);
            }
        };
        for &(x, _) in &view.points {
            add(x);
            add(x - w);
        }
        add(0.0);
        add(length - w);
        events.sort_by(f64::total_cmp);
        events.dedup();
        let pieces = events.len().max(2) - 1;
        for k in 0..pieces {
            let (p0, p1) = (events[k], events[(k + 1).min(events.len() - 1)]);
            piece_spans(view, (p0, p1), config, out);
        }
    }
    out.sort_by(|a, b| a.lo.total_cmp(&b.lo).then(a.hi.total_cmp(&b.hi)));
    for piece in out.iter() {
        match spans.merged.last_mut() {
            Some(last) if piece.lo <= last.1 => last.1 = last.1.max(piece.hi),
            _ => spans.merged.push((piece.lo, piece.hi)),
        }
    }
}

/// The closure spans of one piece `[p0, p1]` of jaw positions, between two events, into `out`.
fn piece_spans(
    view: &EdgeView,
    (p0, p1): (f64, f64),
    config: &ModelConfig,
    out: &mut Vec<ClosureSpan>,
) {
    let (w, length, tol) = (config.jaw_width, view.length, config.length_tolerance);
    let mid = 0.5 * (p0 + p1);
    let candidates = candidates_at(view, mid, config);
    // Split the piece where the highest candidate changes.
    let mut cuts = [p0, p1, p1, p1, p1];
    let mut count = 2;
    for i in 0..3 {
        for j in i + 1..3 {
            if let (Some(a), Some(c)) = (&candidates[i], &candidates[j]) {
                let rate = a.y_rate - c.y_rate;
                if rate.abs() > 1e-15 {
                    let b = (c.y0 - a.y0) / rate;
                    if p0 < b && b < p1 {
                        cuts[count] = b;
                        count += 1;
                    }
                }
            }
        }
    }
    let cuts = &mut cuts[..count];
    cuts.sort_by(f64::total_cmp);
    for window in cuts.windows(2) {
        let (s0, s1) = (window[0], window[1]);
        let sm = 0.5 * (s0 + s1);
        let top = |b: f64| {
            candidates
                .iter()
                .flatten()
                .map(|c| c.y(b))
                .fold(f64::NEG_INFINITY, f64::max)
        };
        let tops = [top(s0), top(sm), top(s1)];
        for candidate in candidates.iter().flatten() {
            // Every candidate within the tolerance of the highest over the whole sub-piece
            // touches; closure with any of them is closure (the two-contact test takes any pair
            // of touching contacts). On a sub-piece the highest candidate does not change, so
            // the ends and the middle decide.
            let touching = [s0, sm, s1]
                .iter()
                .zip(tops)
                .all(|(&b, t)| candidate.y(b) >= t - tol);
            if !touching || candidate.y(s0).min(candidate.y(s1)) <= tol {
                continue;
            }
            let Some(cone) = candidate_cone(candidate, config) else {
                continue;
            };
            let (lo, hi) = candidate_interval(candidate, cone, w, length, tol);
            let (lo, hi) = (lo.max(s0), hi.min(s1));
            if lo <= hi {
                out.push(ClosureSpan {
                    lo,
                    hi,
                    mode: candidate.mode,
                });
            }
        }
    }
}

/// Two-contact test between jaw-1 contact `x1` (cone about `n1`) and jaw-2 contact `x2` (cone
/// about `n2`), both cones of half-angle `alpha`.
fn cones_see_each_other(x1: Point, n1: Vector, x2: Point, n2: Vector, alpha: f64) -> bool {
    let d = x2 - x1;
    let len = d.norm();
    if len == 0.0 {
        return false;
    }
    let cos_alpha = alpha.cos();
    d.dot(&n1) / len >= cos_alpha && (-d).dot(&n2) / len >= cos_alpha
}

/// Closure for a two-point push: jaw 2 comes down over the band of the jaw resting on the two
/// contacts, and must close with one of them.
pub fn two_point_closure(
    vertices: &[Point],
    push: &TwoPointPush,
    config: &ModelConfig,
) -> Option<ClosureMode> {
    let alpha = config.closure_angle();
    if alpha <= 0.0 {
        return None;
    }
    let jaw2 = Jaw {
        origin: push.jaw_start,
        approach: -push.face_normal,
        across: push.across,
        width: config.jaw_width,
    };
    let contact = first_contact(vertices, &jaw2, config.length_tolerance)?;
    let n = vertices.len();
    let jaw1 = [
        (push.first, push.first_normal),
        (push.other, push.other_normal),
    ];
    let closes = |x2: Point, n2: Vector, alpha2: f64| {
        jaw1.iter().any(|&(x1, n1)| {
            if alpha2 < alpha {
                // Strict vertex closure: the vertex opposite a contact, within the tolerance.
                let offset = (x2 - x1).dot(&push.across);
                offset.abs() <= config.length_tolerance
                    && cones_see_each_other(x1, n1, x2, n2, alpha)
            } else {
                cones_see_each_other(x1, n1, x2, n2, alpha)
            }
        })
    };
    match contact.kind {
        ContactKind::CornerOnEdge { edge, .. } => {
            let normal = EdgeFrame::new(vertices, edge % n).inward;
            closes(contact.point, normal, alpha).then_some(ClosureMode::Friction)
        }
        ContactKind::Line { edge } => {
            // Any point of the touching segment may serve: test its two ends and the feet of
            // the jaw-1 contacts (the cone conditions are convex along the segment).
            let normal = EdgeFrame::new(vertices, edge % n).inward;
            let a = jaw2.point_at(contact.span.0, contact.travel);
            let b = jaw2.point_at(contact.span.1, contact.travel);
            let mut points = vec![a, b];
            for &(x1, _) in &jaw1 {
                let t = ((x1 - a).dot(&(b - a)) / (b - a).norm_squared()).clamp(0.0, 1.0);
                points.push(a + (b - a) * t);
            }
            points
                .into_iter()
                .any(|x2| closes(x2, normal, alpha))
                .then_some(ClosureMode::Friction)
        }
        ContactKind::FaceOnVertex { .. } => {
            let alpha2 = if config.closure.strict_vertex {
                0.0
            } else {
                alpha
            };
            closes(contact.point, jaw2.approach, alpha2).then_some(ClosureMode::Vertex)
        }
        ContactKind::MultiPoint | ContactKind::CornerOnVertex { .. } => None,
    }
}

/// Slip closure at one jaw position `b` on the view's edge (model notes, conservative form):
/// jaw 2's single corner on a far edge `f`, outside friction, slides down `f` to its lower end
/// with nothing else touching jaw 2 on the way; jaw 1 slides with it and still covers the COM
/// foot; and the corner then closes with friction on the next edge.
pub fn slip_closure_at(
    view: &EdgeView,
    vertices: &[Point],
    com: Point,
    b: f64,
    config: &ModelConfig,
) -> bool {
    let alpha = config.closure_angle();
    let w = config.jaw_width;
    if alpha <= 0.0 {
        return false;
    }
    let Some(slide) = Slide::at(view, b, config) else {
        return false;
    };
    // Jaw 1 after sliding still covers the COM foot.
    let frame = EdgeFrame::new(vertices, view.edge);
    let com_x = frame.coordinate(com);
    let b_after = slide.b_after;
    let m = config.length_margin;
    if !(b_after.max(0.0) + m < com_x && com_x < (b_after + w).min(view.length) - m) {
        return false;
    }
    if !slide.sweeps_clear(view, vertices, &frame, config) {
        return false;
    }
    // Friction closure of the corner at the lower end with the next edge.
    let tol = config.length_tolerance;
    let low = slide.low;
    let Some((k_lo, k_hi)) = shared_slopes(view.inward[slide.next_edge], alpha) else {
        return false;
    };
    let t_lo = low.0 + low.1 * k_lo;
    let t_hi = low.0 + low.1 * k_hi;
    let s_lo = b_after.max(0.0);
    let s_hi = (b_after + w).min(view.length);
    t_lo.max(s_lo) + tol <= t_hi.min(s_hi)
}

/// Jaw 2's single corner sliding down the far edge `f` it touches, in the view's edge frame:
/// from `from` to `low`, the lower end of `f`, where `next_edge` begins; jaw 1 moves with it from
/// `b` to `b_after`.
struct Slide {
    f: usize,
    from: (f64, f64),
    low: (f64, f64),
    next_edge: usize,
    /// Where jaw 2's face extends from the corner along the edge: `+w` or `-w`.
    face: f64,
    b: f64,
    b_after: f64,
}

impl Slide {
    /// The slide at jaw position `b`, if jaw 2 touches with a single corner, clearly highest,
    /// on a far edge whose lower end is above the view's edge.
    fn at(view: &EdgeView, b: f64, config: &ModelConfig) -> Option<Slide> {
        let w = config.jaw_width;
        let tol = config.length_tolerance;
        let candidates = candidates_at(view, b, config);
        let heights: Vec<(usize, f64)> = candidates
            .iter()
            .enumerate()
            .filter_map(|(i, c)| c.map(|c| (i, c.y(b))))
            .collect();
        let &(top_index, top) = heights.iter().max_by(|a, b| a.1.total_cmp(&b.1))?;
        // A single corner, clearly highest.
        if top_index == 2
            || heights
                .iter()
                .any(|&(i, y)| i != top_index && y >= top - tol)
        {
            return None;
        }
        let corner = candidates[top_index]?;
        let f = corner.edge?;
        let from = (corner.x_rate * b + corner.x0, top);
        let n = view.points.len();
        // The lower end of f, and the next edge there.
        let (start, end) = (view.points[f], view.points[(f + 1) % n]);
        let (low, next_edge) = if start.1 <= end.1 {
            (start, (f + n - 1) % n)
        } else {
            (end, (f + 1) % n)
        };
        if low.1 <= tol {
            return None;
        }
        Some(Slide {
            f,
            from,
            low,
            next_edge,
            // The face extends from the corner into the band.
            face: if top_index == 0 { w } else { -w },
            b,
            b_after: b + (low.0 - from.0),
        })
    }

    /// Whether nothing else enters the parallelogram jaw 2's face sweeps, nor the strip jaw 1
    /// slides through below the edge.
    fn sweeps_clear(
        &self,
        view: &EdgeView,
        vertices: &[Point],
        frame: &EdgeFrame,
        config: &ModelConfig,
    ) -> bool {
        let (w, tol) = (config.jaw_width, config.length_tolerance);
        let (from, low, face) = (self.from, self.low, self.face);
        let to_world = |(x, y): (f64, f64)| frame.origin + frame.along * x + frame.inward * y;
        let p = [
            to_world(from),
            to_world((from.0 + face, from.1)),
            to_world((low.0 + face, low.1)),
            to_world(low),
        ];
        let centre = Point::from((p[0].coords + p[1].coords + p[2].coords + p[3].coords) / 4.0);
        let sides: Vec<HalfPlane> = (0..4)
            .map(|i| {
                let (a, c) = (p[i], p[(i + 1) % 4]);
                let mut normal = perp_ccw(c - a);
                let len = normal.norm();
                if len == 0.0 {
                    return HalfPlane::through(a, Vector::zeros());
                }
                normal /= len;
                if (centre - a).dot(&normal) > 0.0 {
                    normal = -normal;
                }
                HalfPlane::through(a - normal * tol, normal)
            })
            .collect();
        let strip_lo = self.b.min(self.b_after);
        let strip_hi = self.b.max(self.b_after) + w;
        let strip = [
            HalfPlane::through(to_world((0.0, -tol)), frame.inward),
            HalfPlane::through(to_world((strip_lo, 0.0)), -frame.along),
            HalfPlane::through(to_world((strip_hi, 0.0)), frame.along),
        ];
        let n = view.points.len();
        (0..n).all(|i| {
            let (a, c) = (vertices[i], vertices[(i + 1) % n]);
            (i == self.f || clip_segment(a, c, &sides, None).is_none())
                && (i == view.edge || clip_segment(a, c, &strip, None).is_none())
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::{ClosureOptions, ModelConfig};

    fn config(width: f64, mu: f64) -> ModelConfig {
        ModelConfig {
            mu,
            jaw_width: width,
            length_tolerance: 1e-9,
            length_margin: 0.1,
            angle_margin: 0.5f64.to_radians(),
            closure: ClosureOptions::default(),
            support_radius: 10.0,
            push_travel_limit: f64::INFINITY,
        }
    }

    fn view(vertices: &[Point], edge: usize) -> EdgeView {
        let mut v = EdgeView::default();
        v.load(vertices, edge);
        v
    }

    fn pts(c: &[(f64, f64)]) -> Vec<Point> {
        c.iter().map(|&(x, y)| Point::new(x, y)).collect()
    }

    fn spans(view: &EdgeView, queries: &[(f64, f64)], config: &ModelConfig) -> ClosureSpans {
        let mut out = ClosureSpans::default();
        closure_spans(view, queries, config, &mut Vec::new(), &mut out);
        out
    }

    #[test]
    fn rectangle_closes_with_friction_everywhere_on_the_long_edge() {
        let r = pts(&[(0.0, 0.0), (60.0, 0.0), (60.0, 30.0), (0.0, 30.0)]);
        let v = view(&r, 0);
        let s = spans(&v, &[(-10.0, 50.0)], &config(20.0, 0.5));
        assert_eq!(s.merged().len(), 1, "{s:?}");
        assert!(s.merged()[0].0 <= -10.0 && s.merged()[0].1 >= 50.0);
        assert_eq!(s.query(0.0, 40.0), Some(ClosureMode::Friction));
        // A jaw entirely off the edge has no jaw-1 contact.
        let s = spans(&v, &[(61.0, 62.0)], &config(20.0, 0.5));
        assert!(s.merged().is_empty(), "{s:?}");
    }

    #[test]
    fn steep_far_edge_fails_friction_but_a_vertex_closes() {
        // A trapezoid whose top is a roof peak at x = 30: the peak vertex is opposite the jaw
        // when the window contains it; elsewhere a corner on a 45 degree roof edge fails
        // friction with mu = 0.3.
        let roof = pts(&[
            (0.0, 0.0),
            (60.0, 0.0),
            (60.0, 10.0),
            (30.0, 40.0),
            (0.0, 10.0),
        ]);
        let v = view(&roof, 0);
        let c = config(20.0, 0.3);
        let s = spans(&v, &[(-15.0, 55.0)], &c);
        // Windows containing the peak: b in (10, 30).
        assert_eq!(s.query(12.0, 28.0), Some(ClosureMode::Vertex));
        assert_eq!(s.query(0.0, 0.0), None);
        assert_eq!(s.query(35.0, 35.0), None);
        // The strict form: the vertex must be over jaw 1's contact, which it is here.
        let strict = ModelConfig {
            closure: ClosureOptions {
                strict_vertex: true,
                ..ClosureOptions::default()
            },
            ..c
        };
        let s = spans(&v, &[(12.0, 28.0)], &strict);
        assert_eq!(s.query(12.0, 28.0), Some(ClosureMode::Vertex));
    }

    #[test]
    fn shared_slopes_of_opposed_cones() {
        // A flat top (normal straight down): the shared cone is jaw 1's, +-tan(alpha).
        let (lo, hi) = shared_slopes((0.0, -1.0), 0.3).expect("overlap");
        assert!((lo + 0.3f64.tan()).abs() < 1e-12 && (hi - 0.3f64.tan()).abs() < 1e-12);
        // A top edge tilted by more than 2 alpha: no shared direction.
        let tilt = 0.7f64;
        assert_eq!(shared_slopes((tilt.sin(), -tilt.cos()), 0.3), None);
        // Facing up: never.
        assert_eq!(shared_slopes((0.0, 1.0), 0.3), None);
    }
}
