//! How far the jaw travels while a push turns the part into alignment: a push that needs more
//! than a gripper stroke (`ModelConfig::push_travel_limit`) fails as `long_push`.
//!
//! The voting rule decides the sense of a turn whatever the table's pressure; its speed depends
//! on the pressure. The estimate takes Lynch's ellipsoidal limit surface with the spread `c` of
//! a uniform pressure over the nominal part (`ModelConfig::support_radius`): a force `f = (t, 1)`
//! at the contact `p = (xi, -r)` from the COM (contact normal +y) turns the part at
//! `omega = (p x f) / c^2` and moves the contact point at `v = f + omega (r, xi)`; sticking fixes
//! `t` (as in `sticks_for_every_support`), and the travel per radian of turn is `|v| / |omega|`.
//! A push that only just meets the rotation condition has a small moment and turns slowly: this
//! is the rule that stops the model from promising such pushes (model notes, "A push that only
//! just meets the rotation condition"). It can only fail pushes, never prove one.

/// Jaw travel per radian of turn for a sticking contact at `(xi, -r)` from the COM pushed at
/// tangent `t_push` from the contact normal, with support spread `c`; infinite where the push
/// does not turn the part.
fn travel_per_turn(xi: f64, r: f64, t_push: f64, c: f64) -> f64 {
    let c2 = (c * c).max(f64::MIN_POSITIVE);
    let denominator = c2 + r * r - r * xi * t_push;
    if denominator <= 0.0 {
        return f64::INFINITY;
    }
    let t = ((c2 + xi * xi) * t_push - xi * r) / denominator;
    let omega = (xi + r * t) / c2;
    if omega == 0.0 {
        return f64::INFINITY;
    }
    let (vx, vy) = (t + omega * r, 1.0 + omega * xi);
    (vx * vx + vy * vy).sqrt() / omega.abs()
}

/// Simpson's rule over two intervals of `[0, to]`, from the integrand at the start, the middle
/// and the end: the travel per turn is smooth over the turns a push makes (at most the friction
/// angle), and the rule only has to tell pushes that fit a stroke from those that need several.
fn simpson([start, middle, end]: [f64; 3], to: f64) -> f64 {
    to / 6.0 * (start + 4.0 * middle + end)
}

/// Travel of a zero-slip push on a jaw corner, the contact at `xi` along the edge from the COM
/// foot and the COM at height `r`, from contact angle `atan(tan_theta)` down to 0 (the push
/// direction turns relative to the part; `xi` and `r` stay). Integrated in `T = tan(theta)`,
/// `d theta = dT / (1 + T^2)`, which needs no trigonometry.
pub(super) fn corner_travel(xi: f64, r: f64, tan_theta: f64, c: f64) -> f64 {
    let g = |t: f64| travel_per_turn(xi, r, t, c) / (1.0 + t * t);
    simpson([g(0.0), g(0.5 * tan_theta), g(tan_theta)], tan_theta)
}

/// Travel of a pivot on a vertex of the face turning the part by `psi`: the push stays along the
/// face normal while the COM's offset `(xi, r)` from the vertex (in the face frame where the
/// turn is clockwise) turns with the part.
pub(super) fn vertex_travel(xi: f64, r: f64, psi: f64, c: f64) -> f64 {
    // The offset at psi / 2 and psi, turned by one rotation each step (one sin_cos).
    let (s, co) = (psi / 2.0).sin_cos();
    let turn = |(x, y): (f64, f64)| (x * co - y * s, x * s + y * co);
    let middle = turn((xi, r));
    let end = turn(middle);
    let g = |(x, y): (f64, f64)| travel_per_turn(x, y, 0.0, c);
    simpson([g((xi, r)), g(middle), g(end)], psi)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_push_near_the_rotation_condition_needs_a_long_travel() {
        // The rectangle of the known-answer tests: r = 15, theta = 10 degrees, uniform spread
        // about 17: from xi = -6 the turn takes a fraction of the part's size, from just inside
        // the rotation condition (xi = -r tan(theta) - 0.1) it takes more than the stroke of
        // 2 R_max = 67.
        let tan_theta = 10f64.to_radians().tan();
        let quick = corner_travel(-6.0, 15.0, tan_theta, 17.0);
        let slow = corner_travel(-15.0 * tan_theta - 0.1, 15.0, tan_theta, 17.0);
        assert!(quick > 5.0 && quick < 40.0, "{quick}");
        assert!(slow > 5.0 * quick && slow > 67.0, "{slow} against {quick}");
        // No turn, no travel; a wider spread turns slower.
        assert_eq!(corner_travel(-6.0, 15.0, 0.0, 17.0), 0.0);
        assert!(corner_travel(-6.0, 15.0, tan_theta, 30.0) > quick);
    }

    #[test]
    fn a_vertex_pivot_turns_faster_with_a_longer_lever() {
        let near = vertex_travel(-1.0, 15.0, 0.2, 17.0);
        let far = vertex_travel(-8.0, 15.0, 0.2, 17.0);
        assert!(near > far && far > 0.0, "{near} {far}");
    }
}
