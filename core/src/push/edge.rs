//! f_alpha for a jaw corner on an edge (model notes, "f_alpha: the push, for a corner-on-edge
//! contact"): Mason's voting rule in the edge frame decides between zero-slip, conservative
//! slip and failure; a zero-slip rotation stopped by another part of the boundary ends in a
//! two-point contact.

use super::{
    EdgeFrame, MAX_PIVOTS, Push, PushCase, PushedPart, TwoPointPush, after_turn, boundary_enters,
    interval_start, perp_toward, settle, sticks_behind, travel,
};
use crate::contact::{Contact, Jaw, JawCorner};
use std::ops::ControlFlow;

use crate::geometry::{HalfPlane, Point, Vector, clip_outline, perp_ccw};
use crate::model::ModelConfig;
use crate::outcome::FailureReason;

/// The push from a jaw corner touching edge `edge`'s interior at `contact`.
pub(super) fn corner_on_edge(
    part: &PushedPart,
    jaw: &Jaw,
    contact: &Contact,
    edge: usize,
    corner: JawCorner,
    config: &ModelConfig,
) -> Push {
    let com = part.com;
    let frame = part.frame(edge);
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
    // The COM's height over the edge line: positive in front of the contact (the notes'
    // table), negative behind it (an L's COM behind its pushed inner edge). Both are pushes.
    let r = (com - c).dot(&frame.inward);
    if r.abs() <= config.length_tolerance {
        return Push::Failed(FailureReason::ComBehindContact);
    }
    let Some(tan_theta) = contact.tan_theta else {
        return Push::Failed(FailureReason::AmbiguousContact);
    };
    let push = CornerPush {
        edge,
        c,
        contact_x: frame.coordinate(c),
        frame,
        sign,
        x_axis,
        r,
        xi: (c - com).dot(&x_axis),
        tan_theta,
    };
    let (mu, r, xi) = (config.mu, push.r, push.xi);
    // Zero-slip: the push turns the part toward alignment by more than the margin (its moment
    // about the COM is xi cos(theta) + r sin(theta), negative toward alignment, for either sign
    // of r; where the cone edges agree they decide the same way) and the contact sticks. In
    // front of the edge it sticks inside the inverse friction cone, xi >= -r mu (the notes'
    // table; no margin there, the slip beyond is a success too). Behind it, a slip would run
    // away from the COM foot (the friction that would stop it points the other way), so the
    // contact must stick for every pressure distribution the table can have, with the angle
    // margin.
    if r < 0.0 || xi >= -r * mu {
        push.zero_slip(part, config)
    } else {
        push.conservative_slip(part, config)
    }
}

/// A jaw corner on edge `edge` at `c`, in the notes' edge frame: `x_axis` along the edge toward
/// the side the jaw extends to (`sign` against the edge's own direction), the COM at height `r`
/// over the edge line and `xi` along it from the contact, `tan_theta` the contact angle's
/// tangent.
struct CornerPush {
    edge: usize,
    c: Point,
    /// The contact's coordinate along the edge.
    contact_x: f64,
    frame: EdgeFrame,
    sign: f64,
    x_axis: Vector,
    r: f64,
    xi: f64,
    tan_theta: f64,
}

impl CornerPush {
    /// Inside the inverse friction cone (or behind the edge): the contact sticks and the part
    /// turns toward alignment, unless it turns away or a slip behind the edge is unsafe.
    fn zero_slip(&self, part: &PushedPart, config: &ModelConfig) -> Push {
        let (xi, r, tan_theta) = (self.xi, self.r, self.tan_theta);
        let w = config.jaw_width;
        if xi >= -r * tan_theta - config.length_margin {
            return Push::Failed(FailureReason::RotationAway);
        }
        if r < 0.0 && !sticks_behind(part, (xi, r), tan_theta, config) {
            return Push::Failed(FailureReason::UnsafeSlip);
        }
        let turn = || travel::corner_travel(xi, r, tan_theta, config.support_radius);
        // The face rotates about c from angle theta down to the edge; the first boundary point
        // in that sector (largest angle below the edge line) stops it.
        let sector = Sector {
            apex: self.c,
            x_axis: self.x_axis,
            y_axis: -self.frame.inward,
            max_slope: tan_theta,
            radius: w,
        };
        match first_block(part.vertices, &sector, self.edge, config) {
            None => {
                let b = interval_start(self.contact_x, self.sign, w);
                let settled = settle(
                    part,
                    self.edge,
                    (b, b),
                    PushCase::ZeroSlip,
                    MAX_PIVOTS,
                    config,
                );
                after_turn(settled, turn)
            }
            Some(block) => {
                let n = part.vertices.len();
                let two_point = two_point(part, self.c, self.frame.inward, block, n, config);
                after_turn(two_point, turn)
            }
        }
    }

    /// Outside the inverse friction cone, in front of the edge: a conservative slip. It needs
    /// the contact angle inside the friction cone (angle margin) and a zero-slip band to slide
    /// into (length margin).
    fn conservative_slip(&self, part: &PushedPart, config: &ModelConfig) -> Push {
        let (xi, r, tan_theta) = (self.xi, self.r, self.tan_theta);
        let (mu, m, w) = (config.mu, config.length_margin, config.jaw_width);
        let (c, x_axis, edge) = (self.c, self.x_axis, self.edge);
        if tan_theta >= config.slip_tan_limit() || r * tan_theta + m >= r * mu {
            return Push::Failed(FailureReason::UnsafeSlip);
        }
        // The contact may slide toward the COM foot by up to `slide` before it sticks.
        let slide = -r * mu - xi;
        // Any boundary point in the region the face can sweep while sliding and turning is a
        // block the model cannot predict: fail.
        let down = -self.frame.inward;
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
        if boundary_enters(part.vertices, &region, None, &[edge]) {
            return Push::Failed(FailureReason::BlockedPush);
        }
        let b0 = interval_start(self.contact_x, self.sign, w);
        let b1 = interval_start(self.contact_x + self.sign * slide, self.sign, w);
        // The contact sticks somewhere between where it touched and the band's edge; the turn
        // from either end bounds the travel.
        let spread = config.support_radius;
        let turn = || {
            travel::corner_travel(xi, r, tan_theta, spread).max(travel::corner_travel(
                -r * mu,
                r,
                tan_theta,
                spread,
            ))
        };
        let settled = settle(
            part,
            edge,
            (b0, b1),
            PushCase::ConservativeSlip,
            MAX_PIVOTS,
            config,
        );
        after_turn(settled, turn)
    }
}

/// The sector a face sweeps rotating about `apex`: from the angle whose tangent is
/// `max_slope` (toward `y_axis`, below 90 degrees) down to `x_axis`, within `radius`.
struct Sector {
    apex: Point,
    x_axis: Vector,
    y_axis: Vector,
    max_slope: f64,
    radius: f64,
}

/// A boundary point that stops a rotating face.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Block {
    point: Point,
    /// The edge holding the point, and whether the point is that edge's vertex.
    edge: usize,
    at_vertex: bool,
}

/// The face lies along the sector's `x_axis` from its apex after rotating through `sector`;
/// return the boundary point it meets first (the largest angle in the swept sector), ignoring
/// edge `skip` and points within the tolerance of the final line. Angles are compared as
/// slopes `y / x` (x > 0 in the sector), which is monotone and needs no trigonometry.
fn first_block(
    vertices: &[Point],
    sector: &Sector,
    skip: usize,
    config: &ModelConfig,
) -> Option<Block> {
    let Sector {
        apex,
        x_axis,
        y_axis,
        max_slope,
        radius,
    } = *sector;
    let n = vertices.len();
    let tol = config.length_tolerance;
    // Points strictly on the y side of the final line; the initial face line is not a bound
    // here, because f_C guarantees no boundary point lies beyond it within the band.
    let region = [
        HalfPlane::through(apex + y_axis * tol, -y_axis),
        HalfPlane::through(apex, -x_axis),
    ];
    let mut best: Option<(f64, Block)> = None;
    let _ = clip_outline(vertices, &region, Some((apex, radius)), |i, (t0, t1)| {
        if i == skip {
            return ControlFlow::Continue(());
        }
        let a = vertices[i];
        let b = vertices[(i + 1) % n];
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
        ControlFlow::Continue(())
    });
    best.map(|(_, block)| block)
}

/// The zero-slip rotation about `corner` stopped on `block`: a success if the COM projects
/// strictly between the two contacts on the face (with the margin).
fn two_point(
    part: &PushedPart,
    corner: Point,
    corner_normal: Vector,
    block: Block,
    n: usize,
    config: &ModelConfig,
) -> Push {
    let (vertices, com) = (part.vertices, part.com);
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
        first: corner,
        first_normal: corner_normal,
        other: block.point,
        other_normal,
        face_normal,
        across,
        jaw_start: corner,
        travel: 0.0,
    })
}
