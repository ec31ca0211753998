//! f_alpha with a vertex on the face: the part pivots on a vertex that rests on the jaw face
//! until the adjacent edge on the COM's side comes down onto the face (model notes,
//! "Face-on-vertex contacts").
//!
//! Two pushes arrive here: a first contact of the face on a vertex, and a push that came to
//! lie flat on an edge without covering the COM foot while an end of that edge rests on the
//! face. There the part tips over that end (the moment of every force the flat contact can
//! carry turns it that way), which is the same pivot on the end vertex; the push follows it
//! onto the next edge, and on from there, a bounded number of times (see `settle`).
//!
//! A turn that meets another vertex of the part before the edge comes down (a dip, a notch)
//! ends with the face on both: a two-point push over the convex hull's bridge
//! (`first_vertex_met`, `bridge`).

use super::{
    Push, PushCase, PushedPart, TwoPointPush, after_turn, boundary_enters, perp_toward, settle,
    sticks_behind, travel,
};
use std::ops::ControlFlow;

use crate::geometry::{HalfPlane, Point, Vector, clip_outline, perp_ccw};
use crate::model::ModelConfig;
use crate::outcome::FailureReason;

/// A jaw face in the world frame: `up` is its inward normal (into the part), `across` runs from
/// its start (face coordinate 0) to its end (face coordinate `w`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct Face {
    pub up: Vector,
    pub across: Vector,
}

/// The part, whose vertex `vertex` rests on `face` at a face coordinate in `at` (an interval
/// when the push before left the jaw's position uncertain), pivots on it: it
/// turns toward the COM's side (Mason's voting rule: the cone edges agree on that sense when the
/// COM foot lies outside the inverse friction cone, and the normal push decides it otherwise),
/// so the adjacent edge on that side comes down. The vertex sticks inside the inverse friction
/// cone (with the margin) and slides along the face outside it; `pivots_left` bounds how often
/// the push may tip over a further vertex after this one.
pub(super) fn pivot_on_vertex(
    part: &PushedPart,
    face: Face,
    vertex: usize,
    at: (f64, f64),
    pivots_left: u32,
    config: &ModelConfig,
) -> Push {
    let pivot = match Pivot::new(part, face, vertex, at, config) {
        Ok(pivot) => pivot,
        Err(reason) => return Push::Failed(reason),
    };
    let (v, r, xi) = (pivot.v, pivot.r, pivot.xi);
    let sticks = if r > 0.0 {
        xi.abs() <= r * config.mu - config.length_margin
    } else {
        // Behind the face, the slide rule below does not bound the vertex's path: it must
        // stick, for every pressure distribution the table can have (push along the normal).
        if !sticks_behind(part, (xi, r), 0.0, config) {
            return Push::Failed(FailureReason::UnsafeSlip);
        }
        true
    };
    // The face sweeps the wedge between itself and the edge about v, out to its length ahead
    // of v (a sliding vertex can reach the whole width).
    let reach = if sticks {
        pivot.ahead.1
    } else {
        config.jaw_width
    };
    let tol = config.length_tolerance;
    // The edge's direction from v, at angle psi from the face (x_axis cos psi + up sin psi).
    let edge_ray = pivot.along_edge;
    let (x_axis, up) = (pivot.x_axis, pivot.up);
    let beyond_edge = perp_toward(edge_ray, x_axis);
    let edge_side = HalfPlane::through(v - beyond_edge * tol, beyond_edge);
    let wedge = [HalfPlane::through(v + up * tol, -up), edge_side];
    let skip = [pivot.previous, vertex];
    // The side of the edge's line is the same for every grasp that pivots on this vertex onto
    // this edge: where no vertex lies on it (the edge is on the outline's hull), no edge can
    // enter the wedge, and the part says so from the first such pivot on.
    let side = WedgeSide {
        vertex,
        onto_next: pivot.edge == vertex,
        flipped: beyond_edge != perp_ccw(edge_ray),
    };
    if !part.all_outside(side.key(), &edge_side)
        && boundary_enters(part.vertices, &wedge, Some((v, reach)), &skip)
    {
        // Something stops the turn before the edge comes down. A vertex that sticks at one
        // known place on the face turns the part onto the first vertex the face meets; a
        // sliding vertex or an uncertain place leaves the stop unknown.
        if !sticks || at.0 != at.1 {
            return Push::Failed(FailureReason::BlockedPush);
        }
        let vertices = part.vertices;
        let Some(landing) = first_vertex_met(vertices, v, x_axis, up, &wedge, (reach, tol), vertex)
        else {
            return Push::Failed(FailureReason::BlockedPush);
        };
        let turn = || {
            let xi = xi * pivot.side;
            travel::vertex_travel(xi, r, landing.angle, config.support_radius)
        };
        let ahead_lo = pivot.ahead.0;
        return after_turn(
            bridge(part, v, landing, ahead_lo, (x_axis, up), config),
            turn,
        );
    }
    pivot.onto_edge(part, sticks, pivots_left, config)
}

/// Which side of which adjacent edge's line bounds a pivot's wedge: the half-plane is a
/// function of these alone (and of the model's length tolerance), so the part can remember
/// whether it holds any vertex.
struct WedgeSide {
    vertex: usize,
    /// The edge coming down runs to the next vertex (else to the previous one).
    onto_next: bool,
    /// The half-plane's normal is the edge ray's clockwise perpendicular.
    flipped: bool,
}

impl WedgeSide {
    fn key(&self) -> usize {
        self.vertex * 4 + usize::from(self.onto_next) * 2 + usize::from(self.flipped)
    }
}

/// A vertex `v` resting on the face, about to pivot: in the frame where the edge on the +x
/// side comes down (`x_axis`, the face's across direction times `side`), with the COM at
/// height `r` over the face and `xi` along it from `v`, the face's length `ahead` of `v` toward
/// that side (an interval), and the adjacent edge `edge` that comes down, running from `v`
/// along `along_edge` at angle `psi` from the face.
struct Pivot {
    v: Point,
    up: Vector,
    r: f64,
    xi: f64,
    side: f64,
    x_axis: Vector,
    ahead: (f64, f64),
    previous: usize,
    edge: usize,
    psi: f64,
    along_edge: Vector,
}

impl Pivot {
    fn new(
        part: &PushedPart,
        face: Face,
        vertex: usize,
        at: (f64, f64),
        config: &ModelConfig,
    ) -> Result<Pivot, FailureReason> {
        let (vertices, com) = (part.vertices, part.com);
        let n = vertices.len();
        let v = vertices[vertex];
        let up = face.up;
        // The COM's height over the face. Either sign is a push: the voting rule and the
        // coverage of the edge that comes down use only the COM's position along the face;
        // the sliding vertex's path below is checked for a COM in front of the face only.
        let r = (com - v).dot(&up);
        if r.abs() <= config.length_tolerance {
            return Err(FailureReason::ComBehindContact);
        }
        let xi = (v - com).dot(&face.across);
        if xi.abs() <= config.length_margin {
            // The rotation sense is undecided within the margin.
            return Err(FailureReason::RotationAway);
        }
        // Work in the frame where the part turns so that the edge on the +x side comes down:
        // for xi < 0 that is the face's own across direction, for xi > 0 its mirror.
        let side = if xi < 0.0 { 1.0 } else { -1.0 };
        let x_axis = face.across * side;
        let w = config.jaw_width;
        // The face's length ahead of v, toward the side that comes down, over the interval.
        let ahead = if side > 0.0 { (w - at.1, w - at.0) } else { at };
        let previous = (vertex + n - 1) % n;
        let next = (vertex + 1) % n;
        // Angles from the +x axis toward the part, in (-pi, pi]; an edge lying on the face
        // behind v (the edge a tipping push came from) is at pi, whichever way rounding tilts
        // it.
        let angle_of = |other: usize| {
            let d = vertices[other] - v;
            let angle = d.dot(&up).atan2(d.dot(&x_axis));
            if angle <= -std::f64::consts::PI + 1e-9 {
                std::f64::consts::PI
            } else {
                angle
            }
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
            return Err(FailureReason::BlockedPush);
        }
        Ok(Pivot {
            v,
            up,
            r,
            xi,
            side,
            x_axis,
            ahead,
            previous,
            edge,
            psi,
            along_edge: (vertices[far_end] - v).normalize(),
        })
    }

    /// The turn by psi about v brings the edge down onto the face (a sliding vertex turns the
    /// part as far): where the face then lies along the edge, sticking or sliding.
    fn onto_edge(
        &self,
        part: &PushedPart,
        sticks: bool,
        pivots_left: u32,
        config: &ModelConfig,
    ) -> Push {
        let (v, r, xi, along_edge, edge) = (self.v, self.r, self.xi, self.along_edge, self.edge);
        let (ahead_lo, ahead_hi) = self.ahead;
        let w = config.jaw_width;
        let turn = || travel::vertex_travel(xi * self.side, r, self.psi, config.support_radius);
        // Positions along the edge: the face covers `ahead` in front of v (along the edge away
        // from v) and `w - ahead` behind it.
        let frame = part.frame(edge);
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
            let settled = settle(
                part,
                edge,
                (b_for(ahead_lo), b_for(ahead_hi)),
                PushCase::VertexStick,
                pivots_left,
                config,
            );
            return after_turn(settled, turn);
        }
        // Sliding: the final position lies between v staying put and the COM's projection on
        // the face staying put. In the latter, v ends `foot - |xi|` behind its start, where
        // `foot` is the COM foot's distance from v along the edge. Over an interval of starts
        // the positions are the hull of both extremes at both ends (b_for is linear).
        let shift = (part.com - v).dot(&along_edge) - xi.abs();
        let (moved_lo, moved_hi) = (ahead_lo + shift, ahead_hi + shift);
        if moved_lo < 0.0 || moved_hi > w {
            return Push::Failed(FailureReason::UnsafeSlip);
        }
        let ends = [ahead_lo, ahead_hi, moved_lo, moved_hi].map(b_for);
        let lowest = ends.iter().copied().fold(f64::INFINITY, f64::min);
        let highest = ends.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        let settled = settle(
            part,
            edge,
            (lowest, highest),
            PushCase::VertexSlide,
            pivots_left,
            config,
        );
        after_turn(settled, turn)
    }
}

/// Where the face lands when a stop cuts a pivot short: the farthest point on the face's line
/// at the smallest angle the turn meets anything.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Landing {
    point: Point,
    /// Whether `point` is a vertex of the part (otherwise the jaw's end met an edge).
    at_vertex: bool,
    /// The turn to get there, radians from the face's start.
    angle: f64,
}

/// The first boundary point the face meets while the part turns about `v` (the face line
/// rotating from `x_axis` toward `up`) inside `wedge`, out to `reach` from `v`; points the
/// turn meets at the same angle (within `tol` of the line) are one landing at
/// the farthest of them. The angle along a segment seen from `v` is monotone, so each edge's
/// clipped ends are its candidates.
fn first_vertex_met(
    vertices: &[Point],
    v: Point,
    x_axis: Vector,
    up: Vector,
    wedge: &[HalfPlane; 2],
    (reach, tol): (f64, f64),
    vertex: usize,
) -> Option<Landing> {
    let n = vertices.len();
    let previous = (vertex + n - 1) % n;
    let angle_of = |point: Point| {
        let d = point - v;
        d.dot(&up).atan2(d.dot(&x_axis))
    };
    // Vertices on the face's own line count too (a stop at angle 0: the face already rests
    // on them, e.g. across a notch after a tip), which the strict wedge leaves out.
    let mut candidates: Vec<Landing> = vertices
        .iter()
        .filter(|&&u| {
            let d = u - v;
            d.dot(&up) >= -tol && wedge[1].contains(u) && d.norm() <= reach && d.norm() > tol
        })
        .map(|&u| Landing {
            point: u,
            at_vertex: true,
            angle: angle_of(u).max(0.0),
        })
        .collect();
    let _ = clip_outline(vertices, wedge, Some((v, reach)), |i, (t0, t1)| {
        if i != previous && i != vertex {
            let (a, b) = (vertices[i], vertices[(i + 1) % n]);
            for t in [t0, t1] {
                let point = a + (b - a) * t;
                candidates.push(Landing {
                    point,
                    at_vertex: t == 0.0 || t == 1.0,
                    angle: angle_of(point),
                });
            }
        }
        ControlFlow::Continue(())
    });
    let first = candidates
        .iter()
        .copied()
        .min_by(|p, q| p.angle.total_cmp(&q.angle))?;
    let along = Vector::new(first.angle.cos(), first.angle.sin());
    let dir = x_axis * along.x + up * along.y;
    let normal = up * along.x - x_axis * along.y;
    candidates
        .into_iter()
        .filter(|p| (p.point - v).dot(&normal).abs() <= tol)
        .max_by(|p, q| (p.point - v).dot(&dir).total_cmp(&(q.point - v).dot(&dir)))
}

/// The face resting on `v` and on the landing point: a two-point push if the landing is a
/// vertex inside the jaw (by the margin) and the COM foot lies strictly between the two (by
/// the margin), the same coverage test as a flat edge with the bridge as the edge. `ahead` is
/// the face's length beyond `v` toward the landing.
fn bridge(
    part: &PushedPart,
    v: Point,
    landing: Landing,
    ahead: f64,
    (x_axis, up): (Vector, Vector),
    config: &ModelConfig,
) -> Push {
    let m = config.length_margin;
    let span = landing.point - v;
    let length = span.norm();
    if !landing.at_vertex || length > ahead - m {
        // The jaw's end, or a vertex too close to it to be sure the face holds it.
        return Push::Failed(FailureReason::BlockedPush);
    }
    let across = span / length;
    let foot = (part.com - v).dot(&across);
    if !(foot > m && foot < length - m) {
        return Push::Failed(FailureReason::ComNotCovered);
    }
    // The face turned with the part: its normal is `up` turned as `x_axis` turned to `across`.
    let face_normal = up * across.dot(&x_axis) - x_axis * across.dot(&up);
    Push::TwoPoint(TwoPointPush {
        first: v,
        first_normal: face_normal,
        other: landing.point,
        other_normal: face_normal,
        face_normal,
        across,
        jaw_start: v - across * (config.jaw_width - ahead),
        travel: 0.0,
    })
}
