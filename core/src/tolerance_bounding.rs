//! Tolerance bounding (the paper's Section V-E): for one grasp, the largest tolerance that keeps
//! its Q at or above a threshold, found separately for the vertices of the initially contacted
//! edge ("near-edge"), for all other vertices, and optionally for the COM, by bisection on a
//! scale of the base standard deviation.
//!
//! The search uses common random numbers: perturbation `k` is built from the same standard
//! normal draws at every scale (its own ChaCha8 stream keyed by `(seed, k)`, as in
//! [`crate::sampling`]), only multiplied by a different sigma. Q then moves smoothly with the
//! scale instead of jumping with fresh noise, and the bisection is stable. A draw that is not a
//! valid part is redrawn from the same stream (so the first attempt is shared by every scale);
//! an index with no valid draw fails, as everywhere in the model.
//!
//! The COM is either each perturbation's area centroid (what the paper did in this study) or
//! the nominal COM plus its own scaled Gaussian noise.
//!
//! ```
//! use grasp_core::part::Part;
//! use grasp_core::plan::{JobContext, PlanConfig};
//! use grasp_core::tolerance_bounding::{BoundConfig, ComModel, Group, ToleranceProbe};
//! let part = Part::from_json_str(
//!     r#"{"name":"r","vertices":[[0,0],[40,0],[40,20],[0,20]],
//!        "tolerance":{"vertex_sigma":{"fraction_of_r_max":0.01},"com_sigma":{"absolute":0}}}"#,
//! ).unwrap();
//! let context = JobContext::new(&part, &PlanConfig::default()).unwrap();
//! let probe = ToleranceProbe::new(&part, &context, 0, ComModel::Centroid, 7).unwrap();
//! let config = BoundConfig { threshold: 0.5, perturbations: 200, ..BoundConfig::default() };
//! let bound = probe.bound(Group::NearEdge, &config).unwrap();
//! assert!(bound.quality.q() >= 0.5 || bound.scale == 0.0);
//! ```

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

use crate::evaluate::{Evaluator, Scratch};
use crate::geometry::{Point, Vector, area_centroid};
use crate::part::Part;
use crate::plan::{JobContext, SuccessRate};
use crate::sampling::{PerturbedPart, is_valid_outline};

/// Where each perturbation's COM is.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ComModel {
    /// The perturbed outline's area centroid (the paper's choice in Section V-E).
    Centroid,
    /// The nominal COM plus isotropic Gaussian noise of this base standard deviation (part
    /// units), scaled like the vertex groups.
    Gaussian { sigma: f64 },
}

/// A set of tolerances whose scale is searched.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Group {
    /// The two vertices of the edge the grasp's first jaw contacts nominally.
    NearEdge,
    /// Every other vertex.
    Other,
    /// The COM (only with [`ComModel::Gaussian`]).
    Com,
}

/// Multipliers of the base standard deviations.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Scales {
    pub near_edge: f64,
    pub other: f64,
    pub com: f64,
}

impl Scales {
    /// The base tolerance everywhere.
    pub const BASE: Scales = Scales {
        near_edge: 1.0,
        other: 1.0,
        com: 1.0,
    };

    /// The base tolerance except `group` at `scale`.
    pub fn varying(group: Group, scale: f64) -> Scales {
        let mut scales = Scales::BASE;
        match group {
            Group::NearEdge => scales.near_edge = scale,
            Group::Other => scales.other = scale,
            Group::Com => scales.com = scale,
        }
        scales
    }
}

/// Standard deviations in part units, one per vertex (in the part's order) and the COM's: any
/// tolerance the probe can draw, of which [`Scales`] are the three-group special case.
#[derive(Debug, Clone, PartialEq)]
pub struct Tolerances {
    pub vertex: Vec<f64>,
    /// Used by [`ComModel::Gaussian`]; with [`ComModel::Centroid`] the COM follows the outline.
    pub com: f64,
}

/// How a bound is searched.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BoundConfig {
    /// Q must stay at or above this, in (0, 1].
    pub threshold: f64,
    /// Perturbations per Q estimate.
    pub perturbations: u64,
    /// Largest scale tried; a group that keeps Q up to here is reported as unbounded.
    pub max_scale: f64,
    /// Stop when the bracket is narrower than this fraction of its upper end.
    pub relative_precision: f64,
    /// Redraws per index before it counts as a failure.
    pub max_attempts: u32,
}

impl Default for BoundConfig {
    fn default() -> Self {
        BoundConfig {
            threshold: 0.9,
            perturbations: 500,
            max_scale: 64.0,
            relative_precision: 1e-3,
            max_attempts: 32,
        }
    }
}

/// Why a bound ended where it did.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum BoundKind {
    /// Q crosses the threshold between `scale` and `failing_scale`.
    Crossing,
    /// Q is below the threshold even with this group exact: the other tolerances alone fail.
    BelowAtZero,
    /// Q stays at or above the threshold up to the largest scale tried.
    AtMaxScale,
}

/// The largest scale of one group found to keep Q at or above the threshold.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Bound {
    pub group: Group,
    pub kind: BoundKind,
    /// Multiplier of the base sigma.
    pub scale: f64,
    /// The tolerance found: `scale` times the base sigma, in part units.
    pub sigma: f64,
    /// Q at `scale`.
    pub quality: SuccessRate,
    /// The smallest scale seen to fail, and its Q (for a crossing).
    pub failing: Option<(f64, SuccessRate)>,
    /// Q estimates spent.
    pub evaluations: u32,
}

/// Why a bound cannot be searched.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum InvalidBound {
    #[error("grasp {id} does not exist: the part has {count} candidate grasps (0..{count})")]
    NoSuchGrasp { id: usize, count: usize },
    #[error("invalid threshold = {0}: Q in (0, 1]")]
    Threshold(f64),
    #[error("invalid perturbations = 0: at least one")]
    NoPerturbations,
    #[error("invalid max-scale = {0}: a number > 0")]
    MaxScale(f64),
    #[error("the base {what} tolerance is zero: a scale of it is zero too")]
    ZeroBase { what: &'static str },
    #[error(
        "the COM group needs a Gaussian COM model; with the centroid model the COM follows the vertices"
    )]
    ComIsCentroid,
}

/// Where Q estimates at given tolerances are computed: in this process (a
/// [`ToleranceProbe`], over its threads) or elsewhere (the coordinator's workers). Searches
/// ask for estimates in batches on one range of perturbations, so that an estimator can
/// compute a batch at once; every estimate is a count of the same per-perturbation outcomes
/// (common random numbers), so wherever it is computed, and however its range is cut, it is
/// the same.
pub trait QualityEstimator: Sync {
    /// Why an estimate could not be made (the in-process estimator cannot fail).
    type Error: std::error::Error + Send + Sync + 'static;

    /// Q at each of `tolerances` over perturbations `indices`, in order.
    fn qualities(
        &self,
        tolerances: &[Tolerances],
        indices: std::ops::Range<u64>,
        max_attempts: u32,
    ) -> Result<Vec<SuccessRate>, Self::Error>;

    /// Estimates worth asking for at once where fewer might do (a search that stops at the
    /// first good move): enough to keep every thread busy.
    fn batch(&self) -> usize;
}

/// In this process: the estimates of a batch in parallel on the current thread pool.
impl QualityEstimator for ToleranceProbe<'_> {
    type Error = std::convert::Infallible;

    fn qualities(
        &self,
        tolerances: &[Tolerances],
        indices: std::ops::Range<u64>,
        max_attempts: u32,
    ) -> Result<Vec<SuccessRate>, Self::Error> {
        use rayon::prelude::*;
        Ok(tolerances
            .par_iter()
            .map(|t| self.quality_with(t, indices.clone(), max_attempts))
            .collect())
    }

    fn batch(&self) -> usize {
        rayon::current_num_threads().max(1) * 2
    }
}

/// What estimating Q on one thread reuses from one perturbation to the next.
#[derive(Default)]
struct ProbeBuffers {
    scratch: Scratch,
    perturbed: PerturbedPart,
    outcomes: Vec<crate::outcome::Outcome>,
}

/// One grasp of a job and the tolerance model around it, ready to estimate Q at any scales.
#[derive(Debug)]
pub struct ToleranceProbe<'a> {
    /// The job's model over its candidates, built once for every Q estimate.
    evaluator: Evaluator<'a>,
    grasp: usize,
    nominal: Vec<Point>,
    com: Point,
    r_max: f64,
    /// Per vertex: whether it belongs to the near-edge group.
    near_edge: Vec<bool>,
    vertex_sigma: f64,
    com_model: ComModel,
    key: [u8; 32],
}

impl<'a> ToleranceProbe<'a> {
    /// Probe grasp `grasp` of `context`'s candidates on `part`, with the part's vertex
    /// tolerance as the base, draws keyed by `seed`.
    pub fn new(
        part: &Part,
        context: &'a JobContext,
        grasp: usize,
        com_model: ComModel,
        seed: u64,
    ) -> Result<ToleranceProbe<'a>, InvalidBound> {
        let count = context.candidates.grasps.len();
        let edge = context
            .candidates
            .grasps
            .get(grasp)
            .ok_or(InvalidBound::NoSuchGrasp { id: grasp, count })?
            .edge;
        let nominal = part.vertices().to_vec();
        let n = nominal.len();
        let mut near_edge = vec![false; n];
        near_edge[edge % n] = true;
        near_edge[(edge + 1) % n] = true;
        Ok(ToleranceProbe {
            evaluator: context.evaluator(),
            grasp,
            nominal,
            com: part.com(),
            r_max: part.r_max(),
            near_edge,
            vertex_sigma: context.sampler.sigmas().vertex,
            com_model,
            key: ChaCha8Rng::seed_from_u64(seed).get_seed(),
        })
    }

    /// The grasp probed.
    pub fn grasp(&self) -> usize {
        self.grasp
    }

    /// Per vertex (normalised order): whether it is near-edge.
    pub fn near_edge(&self) -> &[bool] {
        &self.near_edge
    }

    /// The base standard deviation of `group`, in part units.
    pub fn base_sigma(&self, group: Group) -> f64 {
        match (group, self.com_model) {
            (Group::Com, ComModel::Gaussian { sigma }) => sigma,
            (Group::Com, ComModel::Centroid) => 0.0,
            _ => self.vertex_sigma,
        }
    }

    /// How each perturbation's COM is drawn.
    pub fn com_model(&self) -> ComModel {
        self.com_model
    }

    /// The part's vertex count.
    pub fn vertex_count(&self) -> usize {
        self.nominal.len()
    }

    /// The nominal part's R_max.
    pub fn r_max(&self) -> f64 {
        self.r_max
    }

    /// The nominal outline (the part's vertices, in its order).
    pub fn nominal(&self) -> &[Point] {
        &self.nominal
    }

    /// The tolerances `scales` stand for: each group's base sigma times its scale.
    pub fn tolerances_at(&self, scales: Scales) -> Tolerances {
        let near = self.vertex_sigma * scales.near_edge;
        let other = self.vertex_sigma * scales.other;
        Tolerances {
            vertex: self
                .near_edge
                .iter()
                .map(|&is_near| if is_near { near } else { other })
                .collect(),
            com: self.base_sigma(Group::Com) * scales.com,
        }
    }

    /// Draw perturbation `index` at `scales` into `out`; `false` if no attempt was valid.
    pub fn draw_into(
        &self,
        index: u64,
        scales: Scales,
        max_attempts: u32,
        out: &mut PerturbedPart,
    ) -> bool {
        self.draw_with(index, &self.tolerances_at(scales), max_attempts, out)
    }

    /// Draw perturbation `index` with `tolerances` into `out`: the same standard normal draws
    /// at any tolerances, only scaled; `false` if no attempt was valid.
    pub fn draw_with(
        &self,
        index: u64,
        tolerances: &Tolerances,
        max_attempts: u32,
        out: &mut PerturbedPart,
    ) -> bool {
        let mut rng = ChaCha8Rng::from_seed(self.key);
        rng.set_stream(index);
        out.vertices.clear();
        out.vertices.extend_from_slice(&self.nominal);
        for _ in 0..max_attempts.max(1) {
            for ((v, nominal), &sigma) in out
                .vertices
                .iter_mut()
                .zip(&self.nominal)
                .zip(&tolerances.vertex)
            {
                *v = nominal + standard_normal(&mut rng) * sigma;
            }
            // Drawn at every scale and in both COM models, so the vertex draws of later
            // attempts stay common too.
            let com_noise = standard_normal(&mut rng);
            if is_valid_outline(&out.vertices) {
                out.com = match self.com_model {
                    ComModel::Centroid => area_centroid(&out.vertices),
                    ComModel::Gaussian { .. } => self.com + com_noise * tolerances.com,
                };
                return true;
            }
        }
        false
    }

    /// Q of the grasp over perturbations `0..perturbations` at `scales`.
    pub fn quality(&self, scales: Scales, perturbations: u64, max_attempts: u32) -> SuccessRate {
        self.quality_with(&self.tolerances_at(scales), 0..perturbations, max_attempts)
    }

    /// Q of the grasp over the perturbations `indices` with `tolerances`.
    pub fn quality_with(
        &self,
        tolerances: &Tolerances,
        indices: std::ops::Range<u64>,
        max_attempts: u32,
    ) -> SuccessRate {
        let mut buffers = ProbeBuffers::default();
        let trials = indices.end.saturating_sub(indices.start);
        let successes = indices
            .filter(|&k| self.succeeds(k, tolerances, max_attempts, &mut buffers))
            .count() as u64;
        SuccessRate { successes, trials }
    }

    /// Q of the grasp at each of `tolerances` over the perturbations `indices`, asking
    /// `abandoned` before each index: `None` as soon as it says yes (a worker's caller went
    /// away). The counts are those of [`Self::quality_with`] at each.
    pub fn qualities_unless(
        &self,
        tolerances: &[Tolerances],
        indices: std::ops::Range<u64>,
        max_attempts: u32,
        abandoned: impl Fn() -> bool,
    ) -> Option<Vec<SuccessRate>> {
        let mut buffers = ProbeBuffers::default();
        let trials = indices.end.saturating_sub(indices.start);
        let mut successes = vec![0; tolerances.len()];
        for k in indices {
            if abandoned() {
                return None;
            }
            for (count, t) in successes.iter_mut().zip(tolerances) {
                if self.succeeds(k, t, max_attempts, &mut buffers) {
                    *count += 1;
                }
            }
        }
        Some(
            successes
                .into_iter()
                .map(|successes| SuccessRate { successes, trials })
                .collect(),
        )
    }

    /// Whether the grasp succeeds on perturbation `k` drawn with `tolerances` (an index with
    /// no valid draw fails).
    fn succeeds(
        &self,
        k: u64,
        tolerances: &Tolerances,
        max_attempts: u32,
        buffers: &mut ProbeBuffers,
    ) -> bool {
        if !self.draw_with(k, tolerances, max_attempts, &mut buffers.perturbed) {
            return false;
        }
        self.evaluator.evaluate(
            &buffers.perturbed.vertices,
            buffers.perturbed.com,
            &[self.grasp],
            &mut buffers.scratch,
            &mut buffers.outcomes,
        );
        buffers.outcomes[0].is_success()
    }

    /// The largest scale of `group` (the others at their base) keeping Q at or above the
    /// threshold: doubling from 1 until Q falls below, then bisection. With common random
    /// numbers Q is nearly monotone in the scale; where it is not, this finds a crossing.
    pub fn bound(&self, group: Group, config: &BoundConfig) -> Result<Bound, InvalidBound> {
        config.validate()?;
        if group == Group::Com && self.com_model == ComModel::Centroid {
            return Err(InvalidBound::ComIsCentroid);
        }
        if self.base_sigma(group) <= 0.0 {
            return Err(InvalidBound::ZeroBase {
                what: if group == Group::Com { "COM" } else { "vertex" },
            });
        }
        let mut evaluations = 0;
        let mut q_at = |scale: f64| {
            evaluations += 1;
            self.quality(
                Scales::varying(group, scale),
                config.perturbations,
                config.max_attempts,
            )
        };
        let passes = |q: &SuccessRate| q.q() >= config.threshold;
        let at_zero = q_at(0.0);
        let bound = |kind, scale: f64, quality, failing, evaluations| Bound {
            group,
            kind,
            scale,
            sigma: scale * self.base_sigma(group),
            quality,
            failing,
            evaluations,
        };
        if !passes(&at_zero) {
            return Ok(bound(
                BoundKind::BelowAtZero,
                0.0,
                at_zero,
                None,
                evaluations,
            ));
        }
        let (mut lo, mut q_lo) = (0.0, at_zero);
        let mut hi = 1.0f64.min(config.max_scale);
        let mut q_hi;
        loop {
            q_hi = q_at(hi);
            if !passes(&q_hi) {
                break;
            }
            (lo, q_lo) = (hi, q_hi);
            if hi >= config.max_scale {
                return Ok(bound(BoundKind::AtMaxScale, lo, q_lo, None, evaluations));
            }
            hi = (hi * 2.0).min(config.max_scale);
        }
        while hi - lo > config.relative_precision * hi {
            let mid = 0.5 * (lo + hi);
            let q_mid = q_at(mid);
            if passes(&q_mid) {
                (lo, q_lo) = (mid, q_mid);
            } else {
                (hi, q_hi) = (mid, q_mid);
            }
        }
        Ok(bound(
            BoundKind::Crossing,
            lo,
            q_lo,
            Some((hi, q_hi)),
            evaluations,
        ))
    }

    /// Q with `group` at each of `scales` (the others at their base): the paper's Fig. 12.
    pub fn sweep(&self, group: Group, scales: &[f64], config: &BoundConfig) -> Vec<SuccessRate> {
        scales
            .iter()
            .map(|&s| {
                self.quality(
                    Scales::varying(group, s),
                    config.perturbations,
                    config.max_attempts,
                )
            })
            .collect()
    }
}

impl BoundConfig {
    pub fn validate(&self) -> Result<(), InvalidBound> {
        if !(self.threshold > 0.0 && self.threshold <= 1.0) {
            return Err(InvalidBound::Threshold(self.threshold));
        }
        if self.perturbations == 0 {
            return Err(InvalidBound::NoPerturbations);
        }
        if !(self.max_scale.is_finite() && self.max_scale > 0.0) {
            return Err(InvalidBound::MaxScale(self.max_scale));
        }
        Ok(())
    }
}

#[inline]
fn standard_normal(rng: &mut ChaCha8Rng) -> Vector {
    let x: f64 = StandardNormal.sample(rng);
    let y: f64 = StandardNormal.sample(rng);
    Vector::new(x, y)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::plan::PlanConfig;

    fn rectangle(vertex_sigma: f64) -> Part {
        Part::from_json_str(&format!(
            r#"{{"name":"r","vertices":[[0,0],[40,0],[40,20],[0,20]],"tolerance":{{"vertex_sigma":{{"fraction_of_r_max":{vertex_sigma}}},"com_sigma":{{"absolute":0}}}}}}"#
        ))
        .expect("valid")
    }

    /// The best grasp of a plain plan on the part.
    fn best(part: &Part, context: &JobContext) -> usize {
        let result = crate::plan::plan(
            part,
            &PlanConfig::default(),
            crate::plan::PlanOutputs::default(),
            &|_| {},
        )
        .expect("plans");
        assert_eq!(
            result.candidates.grasps.len(),
            context.candidates.grasps.len()
        );
        result.best.expect("a best grasp")
    }

    #[test]
    fn draws_are_common_across_scales() {
        let part = rectangle(0.01);
        let context = JobContext::new(&part, &PlanConfig::default()).expect("context");
        let probe = ToleranceProbe::new(&part, &context, 0, ComModel::Centroid, 3).expect("probe");
        let (mut a, mut b) = (PerturbedPart::default(), PerturbedPart::default());
        assert!(probe.draw_into(5, Scales::varying(Group::Other, 1.0), 32, &mut a));
        assert!(probe.draw_into(5, Scales::varying(Group::Other, 2.0), 32, &mut b));
        for (i, ((pa, pb), nominal)) in a
            .vertices
            .iter()
            .zip(&b.vertices)
            .zip(part.vertices())
            .enumerate()
        {
            let (da, db) = (pa - nominal, pb - nominal);
            if probe.near_edge()[i] {
                assert!(
                    (da - db).norm() < 1e-12,
                    "near-edge vertex {i} moved with the other scale"
                );
            } else {
                assert!(
                    (da * 2.0 - db).norm() < 1e-12,
                    "vertex {i}: not the same draw, scaled"
                );
            }
        }
        // Scale zero for everything is the nominal part, with the centroid as COM.
        let exact = Scales {
            near_edge: 0.0,
            other: 0.0,
            com: 0.0,
        };
        assert!(probe.draw_into(5, exact, 32, &mut a));
        assert_eq!(a.vertices, part.vertices());
        assert!((a.com - part.centroid()).norm() < 1e-9);
    }

    #[test]
    fn a_bound_brackets_the_threshold_and_q_falls_with_the_near_edge_scale() {
        let part = rectangle(0.01);
        let context = JobContext::new(&part, &PlanConfig::default()).expect("context");
        let grasp = best(&part, &context);
        let probe =
            ToleranceProbe::new(&part, &context, grasp, ComModel::Centroid, 1).expect("probe");
        let config = BoundConfig {
            threshold: 0.8,
            perturbations: 300,
            ..BoundConfig::default()
        };
        let bound = probe.bound(Group::NearEdge, &config).expect("bound");
        match bound.kind {
            BoundKind::Crossing => {
                assert!(bound.quality.q() >= 0.8);
                let (failing, q) = bound.failing.expect("a failing scale");
                assert!(failing > bound.scale && q.q() < 0.8);
                assert!(failing - bound.scale <= 1e-3 * failing + 1e-12);
            }
            other => panic!("expected a crossing on a rectangle, got {other:?}"),
        }
        assert!((bound.sigma - bound.scale * probe.base_sigma(Group::NearEdge)).abs() < 1e-12);
        // Much larger near-edge tolerance: Q does not go up.
        let q = probe.sweep(
            Group::NearEdge,
            &[0.0, bound.scale, 8.0 * bound.scale.max(1.0)],
            &config,
        );
        assert!(q[0].q() >= q[1].q() && q[1].q() >= q[2].q(), "{q:?}");
    }

    #[test]
    fn bad_requests_are_refused() {
        let part = rectangle(0.01);
        let context = JobContext::new(&part, &PlanConfig::default()).expect("context");
        let count = context.candidates.grasps.len();
        assert_eq!(
            ToleranceProbe::new(&part, &context, count, ComModel::Centroid, 1).err(),
            Some(InvalidBound::NoSuchGrasp { id: count, count })
        );
        let probe = ToleranceProbe::new(&part, &context, 0, ComModel::Centroid, 1).expect("probe");
        for threshold in [0.0, -0.5, 1.5, f64::NAN] {
            let config = BoundConfig {
                threshold,
                ..BoundConfig::default()
            };
            assert!(matches!(
                probe.bound(Group::Other, &config),
                Err(InvalidBound::Threshold(_))
            ));
        }
        assert_eq!(
            probe.bound(Group::Com, &BoundConfig::default()).err(),
            Some(InvalidBound::ComIsCentroid)
        );
        let exact = rectangle(0.0);
        let context = JobContext::new(&exact, &PlanConfig::default()).expect("context");
        let probe = ToleranceProbe::new(&exact, &context, 0, ComModel::Centroid, 1).expect("probe");
        assert!(matches!(
            probe.bound(Group::NearEdge, &BoundConfig::default()),
            Err(InvalidBound::ZeroBase { .. })
        ));
    }
}
