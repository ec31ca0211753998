//! `grasp-core`: the computation behind grasp analysis and planning of toleranced parts.
//!
//! Everything here is pure computation on plain data: no networking, no wire format, no global
//! state. The distributed system and the command line convert to and from these types at their
//! edges.
//!
//! Map of the crate (one algorithm per module):
//! - [`geometry`]: points, exact orientation, area, the simple-polygon test.
//! - [`part`]: the part file format, validation and normalisation, scale (R_max, D_max).
//! - [`tolerance`]: the tolerance model (sigmas absolute or relative to R_max).
//! - [`sampling`]: perturbation `k` drawn from its own `(seed, k)` stream.
//! - [`simplify`]: the polygon extension of Ramer-Douglas-Peucker (S_C).
//! - [`candidates`]: nominal contact points, approach angles, the candidate set G_1.
//! - [`contact`]: f_C, the first contact of the jaw with a (perturbed) part.
//! - [`push`]: f_alpha, the conservative-slip push analysis, followed over tips onto further edges.
//! - [`closure`]: f_beta, second-jaw closure as intervals per edge, two-point and slip closure.
//! - [`evaluate`]: f_gamma over a part, with similar configuration sets.
//! - [`model`]: friction, jaw width, margins and closure options resolved for a part.
//! - [`outcome`]: success modes and failure reasons.
//! - [`plan`]: Algorithm 2 in-process: rounds, adaptive elimination, Q, g*, the nominal baseline.
//! - [`gripper`]: jaw width and friction.
//! - [`tolerance_bounding`]: the largest tolerance per vertex group keeping a grasp's Q
//!   (Section V-E), on common random numbers.
//! - [`tolerance_allocation`]: least-cost tolerances per vertex for a grasp's Q (the paper's
//!   future work).
//! - [`params`]: typed parameter errors.

pub mod bits;
pub mod candidates;
pub mod closure;
pub mod contact;
pub mod evaluate;
pub mod geometry;
pub mod gripper;
pub mod model;
pub mod outcome;
pub mod params;
pub mod part;
pub mod plan;
pub mod push;
pub mod sampling;
pub mod simplify;
pub mod studies;
pub mod tolerance;
pub mod tolerance_allocation;
pub mod tolerance_bounding;

/// The numerical length tolerance of the model, as a fraction of R_max (model notes: "about
/// 1e-9 R_max"): points closer than this are the same point, travels closer than this are equal.
pub const LENGTH_TOLERANCE_FRACTION: f64 = 1e-9;

/// The version of the model's rules (sampling, candidates, push, closure, outcomes): bump it
/// with any change that can change an outcome, so stored results of the old rules (the
/// coordinator's result cache) are not taken for new ones.
pub const MODEL_VERSION: u32 = 1;

/// Outlines shared by the unit tests of several modules.
#[cfg(test)]
pub(crate) mod test_outlines {
    use crate::geometry::Point;

    /// An L: arms 80 x 10 and 10 x 60, counter-clockwise; its centroid (26.5, 16.5) lies
    /// outside the material (the example `l-bracket`).
    pub fn l_bracket() -> Vec<Point> {
        [
            (0.0, 0.0),
            (80.0, 0.0),
            (80.0, 10.0),
            (10.0, 10.0),
            (10.0, 60.0),
            (0.0, 60.0),
        ]
        .map(|(x, y)| Point::new(x, y))
        .to_vec()
    }
}
