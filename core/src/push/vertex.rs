//! f_alpha with a vertex on the face: the part pivots on a vertex that rests on the jaw face
//! until the adjacent edge on the COM's side comes down onto the face (model notes,
//! "Face-on-vertex contacts").
//!
//! Two pushes arrive here: a first contact of the face on a vertex, and a push that came to
//! lie flat on an edge without covering the COM foot while an end of that edge rests on the
//! face. There the part tips over that end (the moment of every force the flat contact can
//! carry turns it that way), which is the same pivot on the end vertex; the push follows it
//! onto the next edge, and on from there, a bounded number of times (see `settle`).

use super::{
    EdgeFrame, Push, PushCase, PushedPart, after_turn, boundary_enters, perp_toward, settle,
    sticks_behind, travel,
};
use crate::geometry::{HalfPlane, Vector};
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
    let (vertices, com) = (part.vertices, part.com);
    let n = vertices.len();
    let v = vertices[vertex];
    let up = face.up;
    let tol = config.length_tolerance;
    // The COM's height over the face. Either sign is a push: the voting rule and the
    // coverage of the edge that comes down use only the COM's position along the face; the
    // sliding vertex's path below is checked for a COM in front of the face only.
    let r = (com - v).dot(&up);
    if r.abs() <= tol {
        return Push::Failed(FailureReason::ComBehindContact);
    }
    let m = config.length_margin;
    let xi = (v - com).dot(&face.across);
    if xi.abs() <= m {
        // The rotation sense is undecided within the margin.
        return Push::Failed(FailureReason::RotationAway);
    }
    // Work in the frame where the part turns so that the edge on the +x side comes down: for
    // xi < 0 that is the face's own across direction, for xi > 0 its mirror.
    let side = if xi < 0.0 { 1.0 } else { -1.0 };
    let x_axis = face.across * side;
    let w = config.jaw_width;
    // The face's length ahead of v, toward the side that comes down, over the interval.
    let (ahead_lo, ahead_hi) = if side > 0.0 { (w - at.1, w - at.0) } else { at };
    let previous = (vertex + n - 1) % n;
    let next = (vertex + 1) % n;
    // Angles from the +x axis toward the part, in (-pi, pi]; an edge lying on the face behind
    // v (the edge a tipping push came from) is at pi, whichever way rounding tilts it.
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
        return Push::Failed(FailureReason::BlockedPush);
    }
    let along_edge = (vertices[far_end] - v).normalize();
    let frame = EdgeFrame::new(vertices, edge);
    let sticks = if r > 0.0 {
        xi.abs() <= r * config.friction - m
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
    let reach = if sticks { ahead_hi } else { w };
    // The edge's direction from v, at angle psi from the face (x_axis cos psi + up sin psi).
    let edge_ray = along_edge;
    let wedge = [
        HalfPlane::through(v + up * tol, -up),
        HalfPlane::through(
            v - perp_toward(edge_ray, x_axis) * tol,
            perp_toward(edge_ray, x_axis),
        ),
    ];
    if boundary_enters(vertices, &wedge, Some((v, reach)), &[previous, vertex]) {
        return Push::Failed(FailureReason::BlockedPush);
    }
    // The turn by psi about v (a sliding vertex turns the part as far).
    let turn = || travel::vertex_travel(xi * side, r, psi, config.support_radius);
    // Positions along the edge: the face covers `ahead` in front of v (along the edge away from
    // v) and `w - ahead` behind it.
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
    // Sliding: the final position lies between v staying put and the COM's projection on the
    // face staying put. In the latter, v ends `foot - |xi|` behind its start, where `foot` is
    // the COM foot's distance from v along the edge. Over an interval of starts the positions
    // are the hull of both extremes at both ends (b_for is linear).
    let shift = (com - v).dot(&along_edge) - xi.abs();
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
