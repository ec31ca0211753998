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
//!
//! A push is followed past its first step: a jaw that lies flat on an edge without covering the
//! COM foot, while an end of that edge rests on the face, tips the part over that end, and the
//! push goes on as a pivot on that vertex onto the next edge ([`PushCase::Pivot`]), at most
//! [`MAX_PIVOTS`] times. The COM may lie on either side of the pushed edge: in front of it (the
//! notes' table) or behind it, as the COM of an L lies behind its inner edges.
//!
//! Every turn's jaw travel is estimated, and a push that needs more than a gripper stroke fails.
//!
//! Code map: `edge.rs` (a jaw corner on an edge), `vertex.rs` (a vertex on the face, first or
//! after a tip), `support.rs` (how spread out the table's support must be, for the sticking
//! test behind an edge), `travel.rs` (the jaw travel of a turn), this file (the result types,
//! and `settle`: where the flat jaw stays).

mod edge;
pub mod support;
mod travel;
mod vertex;

use std::cell::{Cell, OnceCell};

use crate::contact::{Contact, ContactKind, Jaw};
use std::ops::ControlFlow;

use crate::geometry::{HalfPlane, Point, Vector, clip_outline, perp_ccw};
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
    /// A push that came down flat on an edge without covering the COM foot and tipped over
    /// the edge's end onto the next edge, once or more, until it covered it.
    Pivot,
}

/// How many push cases there are (the length of every per-case count).
pub const PUSH_CASES: usize = 7;

/// The most tips over a vertex one push may go through (each onto the next edge) before the
/// model gives up on it. The pushes that need them are those on a chain of short edges (a
/// curved outline); a push that has not settled after this many is not one a gripper stroke
/// completes reliably.
pub const MAX_PIVOTS: u32 = 8;

impl PushCase {
    pub const ALL: [PushCase; PUSH_CASES] = [
        PushCase::Line,
        PushCase::ZeroSlip,
        PushCase::ConservativeSlip,
        PushCase::TwoPoint,
        PushCase::VertexStick,
        PushCase::VertexSlide,
        PushCase::Pivot,
    ];

    pub fn name(self) -> &'static str {
        match self {
            PushCase::Line => "line",
            PushCase::ZeroSlip => "zero_slip",
            PushCase::ConservativeSlip => "conservative_slip",
            PushCase::TwoPoint => "two_point",
            PushCase::VertexStick => "vertex_stick",
            PushCase::VertexSlide => "vertex_slide",
            PushCase::Pivot => "pivot",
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
    /// The jaw travel the push's turns take, estimated (`travel.rs`); a push over
    /// `ModelConfig::push_travel_limit` fails as `long_push`.
    pub travel: f64,
}

/// `push` after a turn whose jaw travel is `travel()`, worked out only for a push that succeeds:
/// most pushes fail first, and the estimate is not free.
pub(super) fn after_turn(push: Push, travel: impl FnOnce() -> f64) -> Push {
    match push {
        Push::Aligned(aligned) => Push::Aligned(AlignedPush {
            travel: aligned.travel + travel(),
            ..aligned
        }),
        Push::TwoPoint(two_point) => Push::TwoPoint(TwoPointPush {
            travel: two_point.travel + travel(),
            ..two_point
        }),
        failed => failed,
    }
}

/// A push whose rotation stopped on a second contact: the jaw rests on the line through
/// `first` and `other`. Two turns end so: a jaw corner turning about its contact on an edge
/// (zero-slip), and a vertex sticking on the face while the part pivots on it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TwoPointPush {
    /// The contact the rotation turned about: a jaw corner on an edge, or a vertex on the face.
    pub first: Point,
    /// Inward normal of the friction cone at `first` (the edge's for a corner, the face's for
    /// a vertex).
    pub first_normal: Vector,
    /// The blocking contact.
    pub other: Point,
    /// Inward normal of the friction cone at `other`.
    pub other_normal: Vector,
    /// The jaw face's inward normal in its final position.
    pub face_normal: Vector,
    /// Unit vector along the face from `first` toward `other`.
    pub across: Vector,
    /// Where the jaw face starts: it covers `w` along `across` from here.
    pub jaw_start: Point,
    /// The jaw travel of the turn that ended on the two contacts, estimated (`travel.rs`).
    pub travel: f64,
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

/// Where a jaw lying flat on `edge` at positions `b` in `positions` (either order) ends. It stays
/// if it covers the COM foot for all of them (coverage is convex in `b`, so both ends decide),
/// whichever side of the edge the COM lies on: a flat push's forces are all along the face
/// normal, so only the COM's position along the face decides their moment.
///
/// Otherwise, if the COM foot lies beyond an end of the edge that rests on the face (inside it
/// by the margin) at every position, the part tips over that end: every force the flat contact
/// can carry turns it that way, about the end vertex, so the push goes on as a pivot on it, at
/// most `pivots_left` more times. A COM foot beyond the jaw's own end fails.
pub(super) fn settle(
    part: &PushedPart,
    edge: usize,
    positions: (f64, f64),
    case: PushCase,
    pivots_left: u32,
    config: &ModelConfig,
) -> Push {
    let (vertices, com) = (part.vertices, part.com);
    let frame = part.frame(edge);
    let com_x = frame.coordinate(com);
    let (b_lo, b_hi) = (positions.0.min(positions.1), positions.0.max(positions.1));
    if covers(&frame, com_x, b_lo, config) && covers(&frame, com_x, b_hi, config) {
        return Push::Aligned(AlignedPush {
            edge,
            b_lo,
            b_hi,
            case,
            travel: 0.0,
        });
    }
    let not_covered = Push::Failed(FailureReason::ComNotCovered);
    if pivots_left == 0 {
        return not_covered;
    }
    // The end vertex must rest on the face, inside it by the margin, for every position.
    let (m, w) = (config.length_margin, config.jaw_width);
    let n = vertices.len();
    let on_face = |at_lo: f64, at_hi: f64| at_lo >= m && at_hi <= w - m;
    let length = frame.length;
    let (vertex, at) = if com_x > length && on_face(length - b_hi, length - b_lo) {
        ((edge + 1) % n, (length - b_hi, length - b_lo))
    } else if com_x < 0.0 && on_face(-b_hi, -b_lo) {
        (edge, (-b_hi, -b_lo))
    } else {
        return not_covered;
    };
    let face = vertex::Face {
        up: frame.inward,
        across: frame.along,
    };
    match vertex::pivot_on_vertex(part, face, vertex, at, pivots_left - 1, config) {
        Push::Aligned(push) => Push::Aligned(AlignedPush {
            case: PushCase::Pivot,
            ..push
        }),
        failed => failed,
    }
}

/// `b` for a jaw whose face runs from `start` (edge coordinate) for `w` in direction `sign`
/// (+1 along the edge, -1 against it).
#[inline]
pub(super) fn interval_start(start: f64, sign: f64, width: f64) -> f64 {
    if sign > 0.0 { start } else { start - width }
}

/// A (perturbed) part as the push analysis reads it: its outline (counter-clockwise), its COM,
/// and what the analysis works out about the part once for all grasps: the bound on the
/// table support's spread (`support.rs`), computed the first time a push needs it.
#[derive(Debug, Clone)]
pub struct PushedPart<'a> {
    pub vertices: &'a [Point],
    pub com: Point,
    support_bound: OnceCell<f64>,
    /// Per pivot wedge side (`vertex::WedgeSide::key`): 0 not asked yet, 1 no vertex on
    /// the half-plane's side, 2 some.
    outside: OnceCell<Vec<Cell<u8>>>,
    /// Every edge's frame, worked out the first time a push needs one.
    frames: OnceCell<Vec<EdgeFrame>>,
}

impl<'a> PushedPart<'a> {
    pub fn new(vertices: &'a [Point], com: Point) -> Self {
        PushedPart {
            vertices,
            com,
            support_bound: OnceCell::new(),
            outside: OnceCell::new(),
            frames: OnceCell::new(),
        }
    }

    /// `EdgeFrame::new(self.vertices, edge)`, computed once per edge for all grasps.
    fn frame(&self, edge: usize) -> EdgeFrame {
        let frames = self.frames.get_or_init(|| {
            (0..self.vertices.len())
                .map(|e| EdgeFrame::new(self.vertices, e))
                .collect()
        });
        frames
            .get(edge)
            .copied()
            .unwrap_or_else(|| EdgeFrame::new(self.vertices, edge))
    }

    /// Whether every vertex lies strictly outside `plane` (`HalfPlane::side` above 0), which
    /// then no edge enters; asked once per `key`, which must name `plane` (the same key, the
    /// same half-plane, for this part and model).
    fn all_outside(&self, key: usize, plane: &HalfPlane) -> bool {
        let slots = self
            .outside
            .get_or_init(|| vec![Cell::new(0); 4 * self.vertices.len()]);
        let slot = slots.get(key);
        match slot.map(Cell::get) {
            Some(1) => true,
            Some(2) => false,
            _ => {
                let outside = self.vertices.iter().all(|&p| plane.side(p) > 0.0);
                if let Some(slot) = slot {
                    slot.set(if outside { 1 } else { 2 });
                }
                outside
            }
        }
    }

    /// `support::support_distance_bound` of this part, computed once.
    fn support_bound(&self) -> f64 {
        *self
            .support_bound
            .get_or_init(|| support::support_distance_bound(self.vertices, self.com))
    }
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
    analyze_push_on(&PushedPart::new(vertices, com), jaw, contact, config)
}

/// [`analyze_push`] on a part shared by many grasps, so that what the analysis works out about
/// the part is worked out once.
pub fn analyze_push_on(
    part: &PushedPart,
    jaw: &Jaw,
    contact: &Contact,
    config: &ModelConfig,
) -> Push {
    let push = first_push(part, jaw, contact, config);
    let travel = match push {
        Push::Aligned(aligned) => aligned.travel,
        Push::TwoPoint(two_point) => two_point.travel,
        Push::Failed(_) => 0.0,
    };
    if travel > config.push_travel_limit {
        Push::Failed(FailureReason::LongPush)
    } else {
        push
    }
}

/// The push from its first contact, before the travel check.
fn first_push(part: &PushedPart, jaw: &Jaw, contact: &Contact, config: &ModelConfig) -> Push {
    match contact.kind {
        ContactKind::CornerOnVertex { .. } | ContactKind::MultiPoint => {
            Push::Failed(FailureReason::AmbiguousContact)
        }
        ContactKind::Line { edge } => {
            let frame = part.frame(edge);
            let corner = jaw.point_at(0.0, contact.travel);
            let sign = jaw.across.dot(&frame.along).signum();
            let b = interval_start(frame.coordinate(corner), sign, config.jaw_width);
            settle(part, edge, (b, b), PushCase::Line, MAX_PIVOTS, config)
        }
        ContactKind::CornerOnEdge { edge, corner } => {
            edge::corner_on_edge(part, jaw, contact, edge, corner, config)
        }
        ContactKind::FaceOnVertex { vertex } => {
            let face = vertex::Face {
                up: jaw.approach,
                across: jaw.across,
            };
            vertex::pivot_on_vertex(
                part,
                face,
                vertex,
                (contact.span.0, contact.span.0),
                MAX_PIVOTS,
                config,
            )
        }
    }
}

/// The unit normal of the line along `ray` that points away from `toward` (so that the half-plane
/// `(x - origin) . normal <= 0` contains `toward`'s side).
pub(super) fn perp_toward(ray: Vector, toward: Vector) -> Vector {
    let n = perp_ccw(ray);
    if n.dot(&toward) > 0.0 { -n } else { n }
}

/// Does any edge (other than `skip`) enter the convex region?
pub(super) fn boundary_enters<const K: usize>(
    vertices: &[Point],
    region: &[HalfPlane; K],
    disk: Option<(Point, f64)>,
    skip: &[usize],
) -> bool {
    clip_outline(vertices, region, disk, |i, _| {
        if skip.contains(&i) {
            ControlFlow::Continue(())
        } else {
            ControlFlow::Break(())
        }
    })
    .is_break()
}

/// Whether a contact with the COM behind it sticks for every support (see
/// [`sticks_for_every_support`]): first with no bound on the support's spread (the notes'
/// band, which is cheap), and only if that fails with the bound the part's shape gives
/// (`support::support_distance_bound`, a scan of the outline). Sticking is monotone in the
/// bound, so the first test passing settles it.
pub(super) fn sticks_behind(
    part: &PushedPart,
    (xi, r): (f64, f64),
    tan_theta: f64,
    config: &ModelConfig,
) -> bool {
    let limit = config.slip_tan_limit();
    sticks_for_every_support(xi, r, tan_theta, 0.0, limit)
        || sticks_for_every_support(xi, r, tan_theta, part.support_bound(), limit)
}

/// Whether a contact with the COM behind it sticks while the part turns from contact angle
/// `tan_theta` down to 0, whatever the table's pressure distribution, given only that its
/// pressure-weighted mean distance from the COM is at least `c_min` (`support.rs` bounds it
/// for every distribution on the part centred on its COM). `xi` is the contact's position from
/// the COM foot along the edge, `r` the COM's (signed) height over it, `limit` the tangent of the
/// friction angle less the angle margin.
///
/// Ellipsoidal limit surface (Lynch's approximation; `c` the mean distance above): a force
/// `(t, 1)` in the edge frame at the contact `p = (xi, -r)` from the COM moves the contact point
/// with velocity `(t, 1) + (p x f / c^2) (r, xi)`. Setting it parallel to the push
/// `(tan_theta, 1)` gives the sticking force's tangent
/// `t = ((c^2 + xi^2) T - xi r) / ((c^2 + r^2) - r xi T)`, `T = tan_theta`: Moebius in `c^2`
/// and in `T`, so monotone in each, and its extremes over `c^2 >= c_min^2`, `0 <= T <= tan_theta`
/// lie at the corners (`t -> T` as `c -> inf`), provided the denominator stays positive (it
/// grows with `c^2`). With `c_min = 0` the corners give `|xi| <= |r| mu`, the notes' inverse
/// friction cone.
pub(super) fn sticks_for_every_support(
    xi: f64,
    r: f64,
    tan_theta: f64,
    c_min: f64,
    limit: f64,
) -> bool {
    let c2 = c_min * c_min;
    let sticks_at = |t_push: f64| {
        let denominator = c2 + r * r - r * xi * t_push;
        denominator > 0.0 && ((c2 + xi * xi) * t_push - xi * r).abs() <= limit * denominator
    };
    tan_theta <= limit && sticks_at(tan_theta) && sticks_at(0.0)
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// The sticking force's tangent for one support distance `c` and push tangent `t_push`,
    /// straight from the ellipsoidal limit surface; `None` where no pushing force sticks.
    fn sticking_tangent(xi: f64, r: f64, t_push: f64, c: f64) -> Option<f64> {
        let denominator = c * c + r * r - r * xi * t_push;
        (denominator > 0.0).then(|| ((c * c + xi * xi) * t_push - xi * r) / denominator)
    }

    #[test]
    fn with_no_support_distance_the_band_is_the_inverse_friction_cone() {
        let limit = 0.7;
        for r in [-6.5, -1.0, 2.0] {
            for xi in [-5.0, -4.5, -1.3, 0.2, 1.3, 4.6] {
                assert_eq!(
                    sticks_for_every_support(xi, r, 0.0, 0.0, limit),
                    xi.abs() <= r.abs() * limit,
                    "xi {xi}, r {r}"
                );
            }
        }
        // A push angle beyond the limit never sticks for every support.
        assert!(!sticks_for_every_support(-0.1, -6.5, 0.8, 10.0, limit));
    }

    proptest! {
        /// Sound: where it says "sticks", every support distance from `c_min` on and every push
        /// angle the turn passes through needs a sticking force inside the limit; and a larger
        /// `c_min` (fewer possible supports) never turns a "sticks" into a slip.
        #[test]
        fn sticking_for_every_support_is_sound_and_monotone(
            xi in -20.0f64..20.0,
            r in -10.0f64..-0.1,
            t_push in 0.0f64..1.0,
            c_min in 0.0f64..15.0,
            extra in 0.0f64..10.0,
        ) {
            let limit = 0.687;
            if sticks_for_every_support(xi, r, t_push, c_min, limit) {
                for i in 0..=20 {
                    let t = t_push * i as f64 / 20.0;
                    for j in 0..=40 {
                        let c = c_min + (j as f64).powi(2) * 0.5;
                        let tangent = sticking_tangent(xi, r, t, c);
                        prop_assert!(tangent.is_some_and(|s| s.abs() <= limit + 1e-9),
                            "t {t}, c {c}: {tangent:?}");
                    }
                }
                prop_assert!(sticks_for_every_support(xi, r, t_push, c_min + extra, limit));
            }
        }
    }
}
