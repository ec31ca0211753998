//! f_alpha: the conservative-slip push analysis of the first jaw (model notes, "f_alpha").
//!
//! Given the first contact from f_C, decide whether the push is guaranteed to end with the jaw
//! stably on a line of the part, and where:
//! - a *line* contact is already aligned;
//! - a *corner-on-edge* contact is classified by Mason's voting rule in the edge frame into
//!   zero-slip (the contact sticks and the part rotates about it), conservative slip (the contact
//!   may slide toward the COM foot, into the zero-slip band) or failure; a zero-slip rotation
//!   blocked by another part of the boundary ends in a two-point contact;
//! - a *face-on-vertex* contact turns the part toward the COM's side until the adjacent edge on
//!   that side lies on the face, sticking or sliding on the vertex.
//!
//! An aligned push is reported as the edge it ends on and the interval of possible jaw positions
//! along it, `b` being the edge coordinate (from the edge's start vertex, along the edge) of the
//! end of the jaw face with the smaller coordinate, so that the jaw covers `[b, b + w]`.
//!
//! Every boundary between success and failure carries the model's margins; a case within a
//! margin fails.

use crate::contact::{Contact, ContactKind, Jaw, JawCorner};
use crate::geometry::{HalfPlane, Point, Vector, clip_segment, perp_ccw};
use crate::model::ModelConfig;
use crate::outcome::FailureReason;

/// How a successful push went.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum PushCase {
    /// Immediate line contact (contact angle 0).
    Line,
    /// Corner on edge, sticking: aligned at the contact.
    ZeroSlip,
    /// Corner on edge, possibly sliding toward the COM foot before aligning.
    ConservativeSlip,
    /// Zero-slip rotation stopped by a second contact.
    TwoPoint,
    /// Face on vertex, the vertex sticking while the adjacent edge comes down.
    VertexStick,
    /// Face on vertex, the vertex sliding along the face.
    VertexSlide,
}

/// How many push cases there are (the length of every per-case count).
pub const PUSH_CASES: usize = 6;

impl PushCase {
    pub const ALL: [PushCase; PUSH_CASES] = [
        PushCase::Line,
        PushCase::ZeroSlip,
        PushCase::ConservativeSlip,
        PushCase::TwoPoint,
        PushCase::VertexStick,
        PushCase::VertexSlide,
    ];

    pub fn name(self) -> &'static str {
        match self {
            PushCase::Line => "line",
            PushCase::ZeroSlip => "zero_slip",
            PushCase::ConservativeSlip => "conservative_slip",
            PushCase::TwoPoint => "two_point",
            PushCase::VertexStick => "vertex_stick",
            PushCase::VertexSlide => "vertex_slide",
        }
    }
}

/// A push that ends with the jaw flat on edge `edge`, covering `[b, b + w]` in that edge's
/// coordinate for some `b` in `[b_lo, b_hi]`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AlignedPush {
    pub edge: usize,
    pub b_lo: f64,
    pub b_hi: f64,
    pub case: PushCase,
}

/// A zero-slip push whose rotation stopped on a second contact: the jaw rests on the line
/// through `corner` and `other`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TwoPointPush {
    /// The jaw corner's contact on the first edge.
    pub corner: Point,
    /// Inward normal of the friction cone at `corner` (the first edge's).
    pub corner_normal: Vector,
    /// The blocking contact.
    pub other: Point,
    /// Inward normal of the friction cone at `other`.
    pub other_normal: Vector,
    /// The jaw face's inward normal in its final position.
    pub face_normal: Vector,
    /// Unit vector along the face from `corner` toward `other` (the jaw covers `w` that way).
    pub across: Vector,
}

/// The result of f_alpha.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Push {
    Aligned(AlignedPush),
    TwoPoint(TwoPointPush),
    Failed(FailureReason),
}

/// An edge as a frame: origin at its start vertex, `along` its direction, `inward` its inward
/// normal (the polygon is counter-clockwise, so the interior is to the left).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EdgeFrame {
    pub origin: Point,
    pub along: Vector,
    pub inward: Vector,
    pub length: f64,
}

impl EdgeFrame {
    pub fn new(vertices: &[Point], edge: usize) -> EdgeFrame {
        let a = vertices[edge];
        let b = vertices[(edge + 1) % vertices.len()];
        let d = b - a;
        let length = d.norm();
        let along = d / length;
        EdgeFrame {
            origin: a,
            along,
            inward: perp_ccw(along),
            length,
        }
    }

    /// Edge coordinate of a point.
    #[inline]
    pub fn coordinate(&self, p: Point) -> f64 {
        (p - self.origin).dot(&self.along)
    }

    /// Height of a point above the edge line, toward the interior.
    #[inline]
    pub fn height(&self, p: Point) -> f64 {
        (p - self.origin).dot(&self.inward)
    }
}

/// Whether a jaw covering `[b, b + w]` on `frame`'s edge covers the COM foot `com_x` strictly,
/// with the length margin: `max(b, 0) + m < com_x < min(b + w, L) - m`.
#[inline]
fn covers(frame: &EdgeFrame, com_x: f64, b: f64, config: &ModelConfig) -> bool {
    let m = config.length_margin;
    b.max(0.0) + m < com_x && com_x < (b + config.jaw_width).min(frame.length) - m
}

/// The aligned push on `edge` for jaw positions `[b0, b1]` (either order), if it covers the
/// COM for all of them. Coverage is convex in `b`, so both ends decide.
fn aligned(
    vertices: &[Point],
    com: Point,
    edge: usize,
    b0: f64,
    b1: f64,
    case: PushCase,
    config: &ModelConfig,
) -> Push {
    let frame = EdgeFrame::new(vertices, edge);
    if frame.height(com) <= config.length_tolerance {
        return Push::Failed(FailureReason::ComBehindContact);
    }
    let com_x = frame.coordinate(com);
    let (b_lo, b_hi) = (b0.min(b1), b0.max(b1));
    if covers(&frame, com_x, b_lo, config) && covers(&frame, com_x, b_hi, config) {
        Push::Aligned(AlignedPush {
            edge,
            b_lo,
            b_hi,
            case,
        })
    } else {
        Push::Failed(FailureReason::ComNotCovered)
    }
}

/// `b` for a jaw whose face runs from `start` (edge coordinate) for `w` in direction `sign`
/// (+1 along the edge, -1 against it).
#[inline]
fn interval_start(start: f64, sign: f64, width: f64) -> f64 {
    if sign > 0.0 { start } else { start - width }
}

/// f_alpha: analyse the push that follows first contact `contact` of `jaw` with the polygon
/// `vertices` (counter-clockwise) whose COM is `com`.
pub fn analyze_push(
    vertices: &[Point],
    com: Point,
    jaw: &Jaw,
    contact: &Contact,
    config: &ModelConfig,
) -> Push {
    match contact.kind {
        ContactKind::CornerOnVertex { .. } | ContactKind::MultiPoint => {
            Push::Failed(FailureReason::AmbiguousContact)
        }
        ContactKind::Line { edge } => {
            let frame = EdgeFrame::new(vertices, edge);
            let corner = jaw.point_at(0.0, contact.travel);
            let sign = jaw.across.dot(&frame.along).signum();
            let b = interval_start(frame.coordinate(corner), sign, config.jaw_width);
            aligned(vertices, com, edge, b, b, PushCase::Line, config)
        }
        ContactKind::CornerOnEdge { edge, corner } => {
            corner_on_edge(vertices, com, jaw, contact, edge, corner, config)
        }
        ContactKind::FaceOnVertex { vertex } => {
            face_on_vertex(vertices, com, jaw, contact, vertex, config)
        }
    }
}

fn corner_on_edge(
    vertices: &[Point],
    com: Point,
    jaw: &Jaw,
    contact: &Contact,
    edge: usize,
    corner: JawCorner,
    config: &ModelConfig,
) -> Push {
    let n = vertices.len();
    let frame = EdgeFrame::new(vertices, edge);
    let c = contact.point;
    // The edge frame of the notes: x toward the side the jaw extends to from the touching
    // corner, y into the part.
    let extends = match corner {
        JawCorner::Near => jaw.across,
        JawCorner::Far => -jaw.across,
    };
    let sign = if extends.dot(&frame.along) >= 0.0 {
        1.0
    } else {
        -1.0
    };
    let x_axis = frame.along * sign;
    let r = (com - c).dot(&frame.inward);
    if r <= config.length_tolerance {
        return Push::Failed(FailureReason::ComBehindContact);
    }
    let Some(tan_theta) = contact.tan_theta else {
        return Push::Failed(FailureReason::AmbiguousContact);
    };
    let mu = config.friction;
    let m = config.length_margin;
    let xi = (c - com).dot(&x_axis);
    let contact_x = frame.coordinate(c);
    let w = config.jaw_width;

    if xi >= -r * mu {
        // Inside the inverse friction cone: zero-slip if the push turns the part toward
        // alignment by more than the margin.
        if xi >= -r * tan_theta - m {
            return Push::Failed(FailureReason::RotationAway);
        }
        // The face rotates about c from angle theta down to the edge; the first boundary point
        // in that sector (largest angle below the edge line) stops it.
        return match first_block(
            vertices,
            c,
            x_axis,
            -frame.inward,
            tan_theta,
            w,
            edge,
            config,
        ) {
            None => {
                let b = interval_start(contact_x, sign, w);
                aligned(vertices, com, edge, b, b, PushCase::ZeroSlip, config)
            }
            Some(block) => two_point(vertices, com, c, frame.inward, block, n, config),
        };
    }

    // Outside the inverse friction cone: a conservative slip needs the contact angle inside the
    // friction cone (angle margin) and a zero-slip band to slide into (length margin).
    if tan_theta >= config.slip_tan_limit() || r * tan_theta + m >= r * mu {
        return Push::Failed(FailureReason::UnsafeSlip);
    }
    // The contact may slide toward the COM foot by up to `slide` before it sticks.
    let slide = -r * mu - xi;
    // Any boundary point in the region the face can sweep while sliding and turning is a
    // block the model cannot predict: fail.
    let down = -frame.inward;
    let face_ray = x_axis + down * tan_theta;
    let tol = config.length_tolerance;
    let region = [
        // Strictly below the edge line.
        HalfPlane::through(c + down * tol, -down),
        // On the edge side of the initial face line.
        HalfPlane::through(c, perp_toward(face_ray, x_axis)),
        // Not beyond the furthest reach of the sliding jaw.
        HalfPlane::through(c + x_axis * (slide + w), x_axis),
        // Not behind the initial contact.
        HalfPlane::through(c, -x_axis),
    ];
    if boundary_enters(vertices, &region, None, &[edge]) {
        return Push::Failed(FailureReason::BlockedPush);
    }
    let b0 = interval_start(contact_x, sign, w);
    let b1 = interval_start(contact_x + sign * slide, sign, w);
    aligned(
        vertices,
        com,
        edge,
        b0,
        b1,
        PushCase::ConservativeSlip,
        config,
    )
}

/// The unit normal of the line along `ray` that points away from `toward` (so that the half-plane
/// `(x - origin) . normal <= 0` contains `toward`'s side).
fn perp_toward(ray: Vector, toward: Vector) -> Vector {
    let n = perp_ccw(ray);
    if n.dot(&toward) > 0.0 { -n } else { n }
}

/// A boundary point that stops a rotating face.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Block {
    point: Point,
    /// The edge holding the point, and whether the point is that edge's vertex.
    edge: usize,
    at_vertex: bool,
}

/// The face lies along `x_axis` from `apex` after rotating about `apex` from the angle whose
/// tangent is `max_slope` (toward `y_axis`, below 90 degrees) down to 0; return the boundary
/// point it meets first (the largest angle in the swept sector of radius `radius`), ignoring
/// edge `skip` and points within the tolerance of the final line. Angles are compared as
/// slopes `y / x` (x > 0 in the sector), which is monotone and needs no trigonometry.
#[allow(clippy::too_many_arguments)]
fn first_block(
    vertices: &[Point],
    apex: Point,
    x_axis: Vector,
    y_axis: Vector,
    max_slope: f64,
    radius: f64,
    skip: usize,
    config: &ModelConfig,
) -> Option<Block> {
    let n = vertices.len();
    let tol = config.length_tolerance;
    // Points strictly on the y side of the final line; the initial face line is not a bound
    // here, because f_C guarantees no boundary point lies beyond it within the band.
    let region = [
        HalfPlane::through(apex + y_axis * tol, -y_axis),
        HalfPlane::through(apex, -x_axis),
    ];
    let mut best: Option<(f64, Block)> = None;
    for i in 0..n {
        if i == skip {
            continue;
        }
        let a = vertices[i];
        let b = vertices[(i + 1) % n];
        let Some((t0, t1)) = clip_segment(a, b, &region, Some((apex, radius))) else {
            continue;
        };
        for t in [t0, t1] {
            let p = a + (b - a) * t;
            let r = p - apex;
            let (x, y) = (r.dot(&x_axis), r.dot(&y_axis));
            if x <= 0.0 || y > x * max_slope * (1.0 + 1e-9) + tol {
                // Behind the corner, or numerically on the initial face line: f_C reported
                // one contact there, keep it.
                continue;
            }
            let slope = y / x;
            if best.is_none_or(|(s_best, _)| slope > s_best) {
                let at_vertex = t == 0.0 || t == 1.0;
                best = Some((
                    slope,
                    Block {
                        point: p,
                        edge: i,
                        at_vertex,
                    },
                ));
            }
        }
    }
    best.map(|(_, block)| block)
}

/// Does any edge (other than `skip`) enter the convex region?
fn boundary_enters(
    vertices: &[Point],
    region: &[HalfPlane],
    disk: Option<(Point, f64)>,
    skip: &[usize],
) -> bool {
    let n = vertices.len();
    (0..n).any(|i| {
        !skip.contains(&i)
            && clip_segment(vertices[i], vertices[(i + 1) % n], region, disk).is_some()
    })
}

/// The zero-slip rotation about `corner` stopped on `block`: a success if the COM projects
/// strictly between the two contacts on the face (with the margin).
fn two_point(
    vertices: &[Point],
    com: Point,
    corner: Point,
    corner_normal: Vector,
    block: Block,
    n: usize,
    config: &ModelConfig,
) -> Push {
    let span = block.point - corner;
    let length = span.norm();
    if length <= config.length_tolerance {
        return Push::Failed(FailureReason::AmbiguousContact);
    }
    let across = span / length;
    let face_normal = {
        let p = perp_ccw(across);
        if p.dot(&corner_normal) >= 0.0 { p } else { -p }
    };
    if (com - corner).dot(&face_normal) <= config.length_tolerance {
        return Push::Failed(FailureReason::ComBehindContact);
    }
    let foot = (com - corner).dot(&across);
    let m = config.length_margin;
    if !(foot > m && foot < length - m) {
        return Push::Failed(FailureReason::ComNotCovered);
    }
    let other_normal = if block.at_vertex {
        face_normal
    } else {
        // The jaw's far corner rests on this edge's interior.
        EdgeFrame::new(vertices, block.edge % n).inward
    };
    Push::TwoPoint(TwoPointPush {
        corner,
        corner_normal,
        other: block.point,
        other_normal,
        face_normal,
        across,
    })
}

fn face_on_vertex(
    vertices: &[Point],
    com: Point,
    jaw: &Jaw,
    contact: &Contact,
    vertex: usize,
    config: &ModelConfig,
) -> Push {
    let n = vertices.len();
    let v = contact.point;
    let up = jaw.approach;
    let r = (com - v).dot(&up);
    if r <= config.length_tolerance {
        return Push::Failed(FailureReason::ComBehindContact);
    }
    let m = config.length_margin;
    let xi = (v - com).dot(&jaw.across);
    if xi.abs() <= m {
        // The rotation sense is undecided within the margin.
        return Push::Failed(FailureReason::RotationAway);
    }
    // Work in the frame where the part turns so that the edge on the +x side comes down: for
    // xi < 0 that is the jaw's own across direction, for xi > 0 its mirror.
    let side = if xi < 0.0 { 1.0 } else { -1.0 };
    let x_axis = jaw.across * side;
    let ahead = if side > 0.0 {
        config.jaw_width - contact.span.0
    } else {
        contact.span.0
    };
    let previous = (vertex + n - 1) % n;
    let next = (vertex + 1) % n;
    let angle_of = |other: usize| {
        let d = vertices[other] - v;
        d.dot(&up).atan2(d.dot(&x_axis))
    };
    let (edge, far_end, psi) = {
        let (a_prev, a_next) = (angle_of(previous), angle_of(next));
        if a_prev <= a_next {
            (previous, previous, a_prev)
        } else {
            (vertex, next, a_next)
        }
    };
    if psi <= 1e-9 || psi >= std::f64::consts::PI - 1e-9 {
        // The adjacent edge does not rise from the face on this side: nothing comes down.
        return Push::Failed(FailureReason::BlockedPush);
    }
    let along_edge = (vertices[far_end] - v).normalize();
    let frame = EdgeFrame::new(vertices, edge);
    if frame.height(com) <= config.length_tolerance {
        return Push::Failed(FailureReason::ComBehindContact);
    }
    let sticks = xi.abs() <= r * config.friction - m;
    // The face sweeps the wedge between itself and the edge about v, out to its length ahead
    // of v (a sliding vertex can reach the whole width).
    let reach = if sticks { ahead } else { config.jaw_width };
    let tol = config.length_tolerance;
    let (s, c) = psi.sin_cos();
    let edge_ray = x_axis * c + up * s;
    let wedge = [
        HalfPlane::through(v + up * tol, -up),
        HalfPlane::through(
            v - perp_toward(edge_ray, x_axis) * tol,
            perp_toward(edge_ray, x_axis),
        ),
    ];
    let skip = [previous, vertex];
    if psi < std::f64::consts::PI && boundary_enters(vertices, &wedge, Some((v, reach)), &skip) {
        return Push::Failed(FailureReason::BlockedPush);
    }
    // Positions along the edge: the face covers `ahead` in front of v (along the edge away from
    // v) and `w - ahead` behind it.
    let w = config.jaw_width;
    let v_x = frame.coordinate(v);
    let toward = along_edge.dot(&frame.along).signum();
    let b_for = |ahead: f64| {
        if toward > 0.0 {
            v_x - (w - ahead)
        } else {
            v_x - ahead
        }
    };
    if sticks {
        let b = b_for(ahead);
        return aligned(vertices, com, edge, b, b, PushCase::VertexStick, config);
    }
    // Sliding: the final position lies between v staying put and the COM's projection on the
    // face staying put. In the latter, v ends `foot - |xi|` behind its start, where `foot` is
    // the COM foot's distance from v along the edge.
    let foot = (com - v).dot(&along_edge);
    let moved_ahead = ahead + (foot - xi.abs());
    if !(0.0..=w).contains(&moved_ahead) {
        return Push::Failed(FailureReason::UnsafeSlip);
    }
    aligned(
        vertices,
        com,
        edge,
        b_for(ahead),
        b_for(moved_ahead),
        PushCase::VertexSlide,
        config,
    )
}
