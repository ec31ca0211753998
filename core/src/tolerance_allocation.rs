//! Least-cost tolerance allocation (the paper's future work): for one grasp, a tolerance per
//! vertex that minimises the part's manufacturing cost while the grasp's Q stays at or above
//! a target ([`Objective::Target`]), or that minimises manufacturing plus expected failure
//! cost, `C(sigma) + c_F (1 - Q)` per part ([`Objective::FailureCost`], the paper's
//! belief-space objective).
//!
//! Every estimate of Q uses common random numbers ([`ToleranceProbe`]): perturbation `k` is
//! built from the same standard normal draws at any tolerances, only scaled per vertex, so
//! the difference between two tolerance vectors is the effect of the change, not fresh noise.
//!
//! - **Cost.** Each vertex has a cost model from the tolerance-allocation literature
//!   ([`CostModel`]: reciprocal a + b / sigma, reciprocal power a + b / sigma^k, exponential
//!   a + b e^(-c sigma), with sigma in part units) and the range the process can make,
//!   `[min_sigma, max_sigma]`; so may the centre of mass ([`VertexCosts::com`], its
//!   tolerance then chosen like a vertex's). The part's cost is the sum.
//! - **Sensitivity.** [`sensitivity`]: per vertex, how much Q falls when that vertex alone is
//!   loosened from the base tolerance to [`SENSITIVITY_FACTOR`] times it: the vertices that
//!   matter for this grasp, and the ones that can be left loose.
//! - **Allocation.** [`allocate`]: each vertex's sigma moves on a geometric ladder from its
//!   `min_sigma` to its `max_sigma`. The search starts from the cheaper of two points that
//!   reach the target: every vertex at its tightest, or at the part's own tolerance (its
//!   nearest rung). Q is not monotone in a tolerance (a grasp can need the part to deviate
//!   from a nominal shape it fails on), so the tightest is not always the best. Each step
//!   loosens by one rung the vertex whose loosening saves the most cost per unit of Q lost (the marginal-cost rule of Chase and Greenwood's least-cost
//!   allocation, with Q in place of a stack-up function), among the moves that keep Q at or
//!   above the target, until no move is left. A move that loses no Q is taken first, by its
//!   saving: a vertex the grasp does not depend on ends at its loosest.
//! - **Validation and certificate.** Each step passed on the search's own perturbations, so
//!   its last point is optimistic there (the winner's curse). On `check_perturbations` fresh
//!   ones the search's last steps are undone (bisecting the path) until the target holds with
//!   [`CERTIFICATE_Z`] standard errors to spare; the result is then estimated on as many
//!   perturbations again that neither saw, with the 95% lower bound of that estimate: the
//!   certificate, which a result at the validation's Q passes 95% of the time.
//! - **Failure cost.** Without a target there is nothing to keep: from each start the search
//!   loosens by the same marginal-cost rule to every vertex's loosest, a path along the
//!   cost-Q frontier; the expected cost is estimated on the validation perturbations at
//!   [`PATH_SAMPLES`] points spread along each path, then at every point near the best of
//!   them, and the least is the result (its certificate as above). With `1 - Q` counted from
//!   Q's lower bound the expected failure cost is an upper bound.
//! - **The curve.** Each allocation carries points of its path with Q on the validation
//!   perturbations ([`Allocation::path`]): what each level of Q costs.
//!
//! Scaling every cost (and the failure cost) by the same factor changes no choice (each step
//! compares savings per unit of Q); an unreachable target (neither start reaches it) is
//! reported with the better start's Q, the best reachable this way.
//!
//! ```
//! use grasp_core::part::Part;
//! use grasp_core::plan::{JobContext, PlanConfig};
//! use grasp_core::tolerance_allocation::{AllocationConfig, Objective, VertexCosts, allocate};
//! use grasp_core::tolerance_bounding::{ComModel, ToleranceProbe};
//! let part = Part::from_json_str(
//!     r#"{"name":"r","vertices":[[0,0],[40,0],[40,20],[0,20]],
//!        "tolerance":{"vertex_sigma":{"fraction_of_r_max":0.02},"com_sigma":{"absolute":0}}}"#,
//! ).unwrap();
//! let context = JobContext::new(&part, &PlanConfig::default()).unwrap();
//! let probe = ToleranceProbe::new(&part, &context, 0, ComModel::Centroid, 7).unwrap();
//! let costs = VertexCosts::default_for(&part).unwrap();
//! let config = AllocationConfig { objective: Objective::Target(0.0), perturbations: 50, check_perturbations: 100, ..AllocationConfig::default() };
//! let allocation = allocate(&probe, &costs, &config, &|_| {}).unwrap();
//! // Any tolerance reaches a target of 0: every vertex ends at its loosest.
//! assert!(allocation.reachable);
//! assert!(allocation.sigmas.iter().zip(&costs.vertices).all(|(s, c)| *s == c.max_sigma));
//! ```

use serde::{Deserialize, Serialize};

use crate::part::Part;
use crate::plan::{Progress, SuccessRate};
use crate::tolerance::Sigma;
use crate::tolerance_bounding::{ComModel, QualityEstimator, ToleranceProbe, Tolerances};

/// Path points whose Q is estimated on the validation perturbations, for the cost curve and
/// (with a failure cost) the choice of the result.
pub const PATH_SAMPLES: usize = 48;

/// A vertex's sensitivity is the fall of Q when its sigma alone goes from the base tolerance
/// to this many times it.
pub const SENSITIVITY_FACTOR: f64 = 2.0;

/// The validation holds the target with this many standard errors of the certificate to
/// spare (one-sided 95%).
pub const CERTIFICATE_Z: f64 = 1.645;

/// The most perturbations per Q estimate of the search (every step estimates Q once per
/// vertex: this bounds a run's time), and of the validation and the certificate each.
pub const MAX_SEARCH_PERTURBATIONS: u64 = 100_000;
pub const MAX_CHECK_PERTURBATIONS: u64 = 1_000_000;

/// The most rungs of a vertex's ladder (bounds the search: at most vertices x rungs steps).
pub const MAX_RUNGS: usize = 256;

/// The cost of making one vertex to a tolerance sigma (part units), in the user's currency.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", deny_unknown_fields)]
pub enum CostModel {
    /// a + b / sigma.
    Reciprocal { a: f64, b: f64 },
    /// a + b / sigma^k.
    ReciprocalPower { a: f64, b: f64, k: f64 },
    /// a + b e^(-c sigma).
    Exponential { a: f64, b: f64, c: f64 },
}

impl CostModel {
    /// The cost at `sigma` (> 0, part units).
    pub fn cost(&self, sigma: f64) -> f64 {
        match *self {
            CostModel::Reciprocal { a, b } => a + b / sigma,
            CostModel::ReciprocalPower { a, b, k } => a + b / sigma.powf(k),
            CostModel::Exponential { a, b, c } => a + b * (-c * sigma).exp(),
        }
    }

    /// The same model with every cost multiplied by `factor`.
    pub fn scaled(&self, factor: f64) -> CostModel {
        match *self {
            CostModel::Reciprocal { a, b } => CostModel::Reciprocal {
                a: a * factor,
                b: b * factor,
            },
            CostModel::ReciprocalPower { a, b, k } => CostModel::ReciprocalPower {
                a: a * factor,
                b: b * factor,
                k,
            },
            CostModel::Exponential { a, b, c } => CostModel::Exponential {
                a: a * factor,
                b: b * factor,
                c,
            },
        }
    }

    /// Every coefficient finite, `b` and the exponents >= 0: a cost that does not grow as the
    /// tolerance tightens is no cost model.
    fn validate(&self, of: CostOf) -> Result<(), InvalidAllocation> {
        let (a, b, exponent) = match *self {
            CostModel::Reciprocal { a, b } => (a, b, ("b", b)),
            CostModel::ReciprocalPower { a, b, k } => (a, b, ("k", k)),
            CostModel::Exponential { a, b, c } => (a, b, ("c", c)),
        };
        for (field, value, non_negative) in [("a", a, false), ("b", b, true)]
            .into_iter()
            .chain([(exponent.0, exponent.1, true)])
        {
            if !value.is_finite() || (non_negative && value < 0.0) {
                return Err(InvalidAllocation::Coefficient { of, field, value });
            }
        }
        Ok(())
    }
}

/// Whose tolerance a cost is: a vertex's (the part's order, or in errors the part file's), or
/// the centre of mass'.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CostOf {
    Vertex(usize),
    Com,
}

impl std::fmt::Display for CostOf {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            CostOf::Vertex(v) => write!(f, "vertex {v}"),
            CostOf::Com => write!(f, "com"),
        }
    }
}

/// One vertex's (or the COM's) cost model and the tolerances its process can make (part
/// units).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VertexCost {
    pub model: CostModel,
    pub min_sigma: f64,
    pub max_sigma: f64,
}

/// The cost of every vertex of a part, in the part's vertex order, and of its centre of mass
/// when the COM's tolerance is chosen too (`None`: it keeps the part's, at no cost).
#[derive(Debug, Clone, PartialEq)]
pub struct VertexCosts {
    pub vertices: Vec<VertexCost>,
    pub com: Option<VertexCost>,
}

impl VertexCosts {
    /// The documented default: cost 1 / sigma (sigma in R_max, so the numbers do not depend on
    /// the part's units) at every vertex, made to anywhere from a tenth to ten times the
    /// part's vertex tolerance (at most R_max). A part without a vertex tolerance has no such
    /// range.
    pub fn default_for(part: &Part) -> Result<VertexCosts, InvalidAllocation> {
        let r_max = part.r_max();
        let base = part.tolerance().resolve(r_max).vertex;
        if base <= 0.0 {
            return Err(InvalidAllocation::NoDefaultRange);
        }
        let cost = VertexCost {
            model: CostModel::Reciprocal { a: 0.0, b: r_max },
            min_sigma: base / 10.0,
            max_sigma: (base * 10.0).min(r_max),
        };
        let costs = VertexCosts {
            vertices: vec![cost; part.vertices().len()],
            com: None,
        };
        costs.validate(part.vertices().len(), r_max)?;
        Ok(costs)
    }

    /// Every cost times `factor` (another currency), the ranges unchanged.
    pub fn scaled(&self, factor: f64) -> VertexCosts {
        let scaled = |c: &VertexCost| VertexCost {
            model: c.model.scaled(factor),
            ..*c
        };
        VertexCosts {
            vertices: self.vertices.iter().map(scaled).collect(),
            com: self.com.as_ref().map(scaled),
        }
    }

    /// The part's cost at `tolerances`: every vertex's, and the COM's if it has a cost.
    pub fn total(&self, tolerances: &Tolerances) -> f64 {
        let vertices: f64 = self
            .vertices
            .iter()
            .zip(&tolerances.vertex)
            .map(|(c, &s)| c.model.cost(s))
            .sum();
        vertices + self.com.map_or(0.0, |c| c.model.cost(tolerances.com))
    }

    /// Each vertex's (and the COM's) cost and range, in the search's order: the vertices,
    /// then the COM if it has a cost.
    pub fn groups(&self) -> impl Iterator<Item = (CostOf, &VertexCost)> {
        let vertices = self
            .vertices
            .iter()
            .enumerate()
            .map(|(v, c)| (CostOf::Vertex(v), c));
        vertices.chain(self.com.iter().map(|c| (CostOf::Com, c)))
    }

    /// Every model valid, every range `0 < min_sigma <= max_sigma <= r_max`, one per vertex.
    pub fn validate(&self, vertices: usize, r_max: f64) -> Result<(), InvalidAllocation> {
        if self.vertices.len() != vertices {
            return Err(InvalidAllocation::VertexCount {
                given: self.vertices.len(),
                vertices,
            });
        }
        for (of, cost) in self.groups() {
            cost.model.validate(of)?;
            let (lo, hi) = (cost.min_sigma, cost.max_sigma);
            if !(lo.is_finite() && hi.is_finite() && lo > 0.0 && lo <= hi && hi <= r_max) {
                return Err(InvalidAllocation::Range {
                    of,
                    min_sigma: lo,
                    max_sigma: hi,
                    r_max,
                });
            }
        }
        Ok(())
    }
}

/// The cost file (docs/tolerance-costs.md): a cost model and a range for every vertex, with
/// per-vertex exceptions, and optionally for the centre of mass (its tolerance is then chosen
/// too). Sigmas in a cost model are in part units; the ranges are [`Sigma`]s, a fraction of
/// R_max or a length.
///
/// ```
/// use grasp_core::tolerance_allocation::CostFile;
/// let file: CostFile = serde_json::from_str(r#"{
///   "default": {"model": {"reciprocal": {"a": 1, "b": 0.5}},
///               "min_sigma": {"absolute": 0.01}, "max_sigma": {"fraction_of_r_max": 0.1}},
///   "vertices": [{"vertex": 2, "model": {"exponential": {"a": 0, "b": 10, "c": 20}},
///                 "min_sigma": {"absolute": 0.05}, "max_sigma": {"absolute": 0.5}}]
/// }"#).unwrap();
/// assert_eq!(file.vertices[0].vertex, 2);
/// ```
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CostFile {
    /// Every vertex not listed in `vertices`.
    pub default: CostEntry,
    #[serde(default)]
    pub vertices: Vec<VertexEntry>,
    /// The COM's cost and range (the Gaussian COM model only); without it the COM keeps the
    /// part's tolerance.
    #[serde(default)]
    pub com: Option<CostEntry>,
}

/// A cost model and the tolerances the process can make.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CostEntry {
    pub model: CostModel,
    pub min_sigma: Sigma,
    pub max_sigma: Sigma,
}

/// One vertex's own cost (its index in the part file's vertex order).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VertexEntry {
    pub vertex: usize,
    pub model: CostModel,
    pub min_sigma: Sigma,
    pub max_sigma: Sigma,
}

impl CostEntry {
    fn resolve(&self, r_max: f64) -> VertexCost {
        VertexCost {
            model: self.model,
            min_sigma: self.min_sigma.resolve(r_max),
            max_sigma: self.max_sigma.resolve(r_max),
        }
    }
}

impl CostFile {
    /// The costs of `part`'s vertices (in [`Part::vertices`] order), checked: every listed
    /// vertex is one of the part file's and is listed once, every model and range valid.
    pub fn resolve(&self, part: &Part) -> Result<VertexCosts, InvalidAllocation> {
        let (count, r_max) = (part.vertices().len(), part.r_max());
        let mut costs = VertexCosts {
            vertices: vec![self.default.resolve(r_max); count],
            com: self.com.map(|entry| entry.resolve(r_max)),
        };
        let mut listed = vec![false; count];
        for entry in &self.vertices {
            let vertex = entry.vertex;
            // The file's index; the part may have merged or reordered its vertices.
            let Some(at) = part.source_index().iter().position(|&i| i == vertex) else {
                return Err(InvalidAllocation::NoSuchVertex {
                    vertex,
                    count: part.input_vertex_count(),
                });
            };
            if std::mem::replace(&mut listed[at], true) {
                return Err(InvalidAllocation::ListedTwice { vertex });
            }
            let entry = CostEntry {
                model: entry.model,
                min_sigma: entry.min_sigma,
                max_sigma: entry.max_sigma,
            };
            costs.vertices[at] = entry.resolve(r_max);
        }
        costs
            .validate(count, r_max)
            .map_err(|e| e.in_file_order(part.source_index()))?;
        Ok(costs)
    }
}

/// What an allocation minimises.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Objective {
    /// The part's manufacturing cost, with Q (or its bound) at or above this, in [0, 1].
    Target(f64),
    /// The part's manufacturing cost plus this cost per failed grasp times the failure rate
    /// `1 - Q` (or `1 - ` its bound), per part: the paper's `c_F (1 - Q) + C_Sigma Sigma`. In
    /// the cost file's currency; finite and at least 0.
    FailureCost(f64),
}

/// How an allocation is searched.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AllocationConfig {
    pub objective: Objective,
    /// Hold the target, or count failures, by Q's 95% lower bound instead of by Q.
    pub by_lower_bound: bool,
    /// Perturbations per Q estimate during the search (indices `0..perturbations`).
    pub perturbations: u64,
    /// Perturbations of the validation that undoes the search's optimistic last steps (the
    /// next indices after the search's), and as many again for the certificate.
    pub check_perturbations: u64,
    /// Rungs of each vertex's ladder from its `min_sigma` to its `max_sigma`.
    pub rungs: usize,
    /// Redraws per index before it counts as a failure.
    pub max_attempts: u32,
}

impl Default for AllocationConfig {
    fn default() -> Self {
        AllocationConfig {
            objective: Objective::Target(0.9),
            by_lower_bound: false,
            perturbations: 500,
            check_perturbations: 5000,
            rungs: 16,
            max_attempts: 32,
        }
    }
}

impl AllocationConfig {
    pub fn validate(&self) -> Result<(), InvalidAllocation> {
        match self.objective {
            Objective::Target(target) if !(0.0..=1.0).contains(&target) => {
                return Err(InvalidAllocation::Target(target));
            }
            Objective::FailureCost(cost) if !(cost.is_finite() && cost >= 0.0) => {
                return Err(InvalidAllocation::FailureCost(cost));
            }
            _ => {}
        }
        if self.perturbations == 0 || self.check_perturbations == 0 {
            return Err(InvalidAllocation::NoPerturbations);
        }
        if self.perturbations > MAX_SEARCH_PERTURBATIONS
            || self.check_perturbations > MAX_CHECK_PERTURBATIONS
        {
            return Err(InvalidAllocation::TooManyPerturbations {
                search: self.perturbations,
                check: self.check_perturbations,
            });
        }
        if !(1..=MAX_RUNGS).contains(&self.rungs) {
            return Err(InvalidAllocation::Rungs(self.rungs));
        }
        Ok(())
    }

    /// The number the target is held by, and failures counted from: Q, or its 95% lower
    /// bound.
    pub fn measure(&self, q: &SuccessRate) -> f64 {
        if self.by_lower_bound {
            q.q_lower95()
        } else {
            q.q()
        }
    }

    /// The validation's perturbations: the `check_perturbations` after the search's.
    pub fn validation_range(&self) -> std::ops::Range<u64> {
        let (search, check) = (self.perturbations, self.check_perturbations);
        search..search + check
    }

    /// The certificate's perturbations: as many again after the validation's.
    pub fn certificate_range(&self) -> std::ops::Range<u64> {
        let (search, check) = (self.perturbations, self.check_perturbations);
        search + check..search + 2 * check
    }

    /// The target, when the objective has one.
    pub fn target(&self) -> Option<f64> {
        match self.objective {
            Objective::Target(target) => Some(target),
            Objective::FailureCost(_) => None,
        }
    }

    /// The expected cost per part of a part whose manufacturing costs `manufacturing` and whose
    /// grasp succeeds at `q`: with a failure cost, `manufacturing + c_F (1 - Q)` (by
    /// [`AllocationConfig::measure`]); with a target, the manufacturing cost alone.
    pub fn expected_cost(&self, manufacturing: f64, q: &SuccessRate) -> f64 {
        match self.objective {
            Objective::Target(_) => manufacturing,
            Objective::FailureCost(per_failure) => {
                manufacturing + per_failure * (1.0 - self.measure(q))
            }
        }
    }
}

/// Why an allocation cannot be searched.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum InvalidAllocation {
    #[error("invalid target = {0}: Q in [0, 1]")]
    Target(f64),
    #[error("invalid failure cost = {0}: a finite cost per failed grasp, at least 0")]
    FailureCost(f64),
    #[error("invalid perturbations = 0: the search and the check need at least one each")]
    NoPerturbations,
    #[error(
        "invalid perturbations = {search} / check-perturbations = {check}: at most {MAX_SEARCH_PERTURBATIONS} per estimate of the search and {MAX_CHECK_PERTURBATIONS} for the validation and again the certificate"
    )]
    TooManyPerturbations { search: u64, check: u64 },
    #[error("invalid rungs = {0}: from 1 to {MAX_RUNGS}")]
    Rungs(usize),
    #[error(
        "the part's vertex tolerance is zero, and the default costs range from a tenth to ten times it: give costs with each vertex's range (docs/tolerance-costs.md), or a vertex tolerance"
    )]
    NoDefaultRange,
    #[error("the costs name {given} vertices but the part has {vertices}")]
    VertexCount { given: usize, vertices: usize },
    #[error(
        "vertices: vertex {vertex} is not a vertex of the part (its file has {count}, 0..{count}; merged collinear or repeated vertices have none)"
    )]
    NoSuchVertex { vertex: usize, count: usize },
    #[error("vertices: vertex {vertex} is listed twice")]
    ListedTwice { vertex: usize },
    #[error(
        "com: the costs choose the COM's tolerance, but with the centroid COM model (--com centroid) the COM follows the vertices: use the Gaussian model or give the COM no cost"
    )]
    ComIsCentroid,
    #[error(
        "{of}: cost coefficient {field} = {value} must be a finite number (and >= 0 but for a)"
    )]
    Coefficient {
        of: CostOf,
        field: &'static str,
        value: f64,
    },
    #[error(
        "{of}: the tolerance range [{min_sigma}, {max_sigma}] must have 0 < min_sigma <= max_sigma <= R_max = {r_max}"
    )]
    Range {
        of: CostOf,
        min_sigma: f64,
        max_sigma: f64,
        r_max: f64,
    },
}

impl InvalidAllocation {
    /// The same error naming the part file's vertex index for the part's `vertex`-th.
    fn in_file_order(self, source_index: &[usize]) -> InvalidAllocation {
        let file = |of: CostOf| match of {
            CostOf::Vertex(v) => CostOf::Vertex(source_index.get(v).copied().unwrap_or(v)),
            CostOf::Com => CostOf::Com,
        };
        match self {
            InvalidAllocation::Coefficient { of, field, value } => InvalidAllocation::Coefficient {
                of: file(of),
                field,
                value,
            },
            InvalidAllocation::Range {
                of,
                min_sigma,
                max_sigma,
                r_max,
            } => InvalidAllocation::Range {
                of: file(of),
                min_sigma,
                max_sigma,
                r_max,
            },
            other => other,
        }
    }
}

/// One vertex's influence on the grasp's Q.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sensitivity {
    pub vertex: usize,
    /// Q with every vertex at its base tolerance.
    pub base: SuccessRate,
    /// Q with this vertex alone at [`SENSITIVITY_FACTOR`] times its base.
    pub loosened: SuccessRate,
}

impl Sensitivity {
    /// How much Q falls (negative: rises) when this vertex alone is loosened.
    pub fn influence(&self) -> f64 {
        self.base.q() - self.loosened.q()
    }
}

/// Per vertex, Q with that vertex alone loosened from `base` to [`SENSITIVITY_FACTOR`]
/// times it, over perturbations `0..perturbations` (common random numbers), in this process.
pub fn sensitivity(
    probe: &ToleranceProbe<'_>,
    base: &Tolerances,
    perturbations: u64,
    max_attempts: u32,
) -> Vec<Sensitivity> {
    let Ok(found) = sensitivity_with(probe, base, perturbations, max_attempts);
    found
}

/// [`sensitivity`] with its estimates made by `estimator` (one batch).
pub fn sensitivity_with<E: QualityEstimator>(
    estimator: &E,
    base: &Tolerances,
    perturbations: u64,
    max_attempts: u32,
) -> Result<Vec<Sensitivity>, E::Error> {
    let mut asked = vec![base.clone()];
    asked.extend((0..base.vertex.len()).map(|vertex| {
        let mut loosened = base.clone();
        loosened.vertex[vertex] *= SENSITIVITY_FACTOR;
        loosened
    }));
    let q = estimator.qualities(&asked, 0..perturbations, max_attempts)?;
    Ok((0..base.vertex.len())
        .map(|vertex| Sensitivity {
            vertex,
            base: q[0],
            loosened: q[vertex + 1],
        })
        .collect())
}

/// The tolerances found, their cost and their Q.
#[derive(Debug, Clone, PartialEq)]
pub struct Allocation {
    /// Per vertex, part units.
    pub sigmas: Vec<f64>,
    /// The COM's, part units: chosen if the costs give it one, else the part's.
    pub com_sigma: f64,
    /// The part's cost at `sigmas` and `com_sigma`.
    pub cost: f64,
    /// Q at `sigmas` over the search's perturbations.
    pub quality: SuccessRate,
    /// The two starting points: every vertex at its tightest, and at the part's tolerance.
    pub tightest: Start,
    pub base: Start,
    /// Whether the target is reached at all (by Q or its bound, at either start); if not,
    /// `sigmas` are the better start's and `quality` its Q, the best reachable.
    pub reachable: bool,
    /// Q at `sigmas` on the validation perturbations (the `check_perturbations` after the
    /// search's), on which the search's last steps were undone until it held the target.
    pub validation: SuccessRate,
    /// Q at `sigmas` on the certificate's perturbations (the next `check_perturbations`),
    /// which neither the search nor the back-off saw.
    pub certificate: SuccessRate,
    /// Loosening steps kept from the start, and (with a target) the search's last steps
    /// undone on the validation set.
    pub steps: usize,
    pub backed_off: usize,
    /// The search started from the part's tolerance rather than from the tightest.
    pub from_base: bool,
    /// Points of the chosen start's loosening path, with Q on the validation perturbations:
    /// cost against Q (at most about [`PATH_SAMPLES`] of them, in path order, the result's
    /// among them).
    pub path: Vec<PathPoint>,
    /// Q estimates spent.
    pub evaluations: u64,
}

/// One point of a loosening path.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PathPoint {
    /// Loosening steps from the path's start.
    pub steps: usize,
    pub cost: f64,
    /// Q on the search's perturbations and on the validation's.
    pub search: SuccessRate,
    pub validation: SuccessRate,
}

/// A starting point of the search: its tolerances' cost and Q.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Start {
    pub cost: f64,
    pub quality: SuccessRate,
}

impl Allocation {
    /// Whether the certificate holds the target too (by Q or its bound, as the search did);
    /// `None` for an objective without a target.
    pub fn certified(&self, config: &AllocationConfig) -> Option<bool> {
        let target = config.target()?;
        Some(self.reachable && config.measure(&self.certificate) >= target)
    }
}

/// The least-cost tolerances of `probe`'s grasp under `costs`: keeping Q at or above a
/// target, or with the least manufacturing plus expected failure cost (`config.objective`;
/// module documentation: the method). The COM keeps the probe's model, and its tolerance
/// unless `costs.com` gives it a cost (then it is chosen like a vertex's; the centroid model
/// refuses it).
/// `progress` counts loosening steps out of the most there can be. In this process.
pub fn allocate(
    probe: &ToleranceProbe<'_>,
    costs: &VertexCosts,
    config: &AllocationConfig,
    progress: &(dyn Fn(Progress) + Sync),
) -> Result<Allocation, InvalidAllocation> {
    allocate_with(probe, probe, costs, config, progress).map_err(|e| match e {
        AllocationError::Invalid(invalid) => invalid,
        AllocationError::Estimate(never) => match never {},
    })
}

/// [`allocate`] with every estimate of Q made by `estimator` (the probe's own, or workers'):
/// the same allocation wherever the estimates are made; only `evaluations` depends on the
/// estimator's batch.
pub fn allocate_with<E: QualityEstimator>(
    probe: &ToleranceProbe<'_>,
    estimator: &E,
    costs: &VertexCosts,
    config: &AllocationConfig,
    progress: &(dyn Fn(Progress) + Sync),
) -> Result<Allocation, AllocationError<E::Error>> {
    config.validate()?;
    costs.validate(probe.vertex_count(), probe.r_max())?;
    if costs.com.is_some() && probe.com_model() == ComModel::Centroid {
        return Err(InvalidAllocation::ComIsCentroid.into());
    }
    let search = Search::new(probe, estimator, costs, config);
    match config.objective {
        Objective::Target(target) => search.to_target(target, progress),
        Objective::FailureCost(_) => search.by_expected_cost(progress),
    }
    .map_err(AllocationError::Estimate)
}

/// Why an allocation did not finish: bad input, or an estimate that could not be made.
#[derive(Debug, thiserror::Error)]
pub enum AllocationError<E: std::error::Error + 'static> {
    #[error(transparent)]
    Invalid(#[from] InvalidAllocation),
    #[error("a Q estimate failed: {0}")]
    Estimate(E),
}

/// A loosening move: the vertex, the cost it saves, and Q after it (search perturbations).
type Move = (usize, f64, SuccessRate);

/// A path of rung vectors from a start, each one rung looser at one vertex, with Q on the
/// search's perturbations.
struct Path {
    rungs: Vec<Vec<usize>>,
    quality: Vec<SuccessRate>,
}

/// One allocation's ladders, starts and Q estimates.
struct Search<'a, E: QualityEstimator> {
    estimator: &'a E,
    costs: &'a VertexCosts,
    config: &'a AllocationConfig,
    /// Each group's cost and ladder: every vertex, then the COM if its tolerance is chosen
    /// (a rung vector has one rung per group).
    groups: Vec<VertexCost>,
    ladders: Vec<Vec<f64>>,
    /// The COM's sigma when it is not chosen: the part's.
    com: f64,
    /// The two starts: every group at its tightest, and the part's own tolerance, each group
    /// at its nearest rung.
    tightest_rungs: Vec<usize>,
    base_rungs: Vec<usize>,
    evaluations: std::sync::atomic::AtomicU64,
}

impl<'a, E: QualityEstimator> Search<'a, E> {
    fn new(
        probe: &ToleranceProbe<'_>,
        estimator: &'a E,
        costs: &'a VertexCosts,
        config: &'a AllocationConfig,
    ) -> Self {
        let base = probe.tolerances_at(crate::tolerance_bounding::Scales::BASE);
        let groups: Vec<VertexCost> = costs.groups().map(|(_, c)| *c).collect();
        let ladders: Vec<Vec<f64>> = groups
            .iter()
            .map(|c| ladder(c.min_sigma, c.max_sigma, config.rungs))
            .collect();
        let base_sigmas = base.vertex.iter().copied().chain([base.com]);
        let base_rungs = base_sigmas
            .zip(&ladders)
            .map(|(sigma, ladder)| nearest_rung(ladder, sigma))
            .collect();
        Search {
            estimator,
            costs,
            config,
            tightest_rungs: vec![0; groups.len()],
            groups,
            ladders,
            com: base.com,
            base_rungs,
            evaluations: 0.into(),
        }
    }

    /// The tolerances at `rungs`: each vertex's rung, and the COM's if it is chosen.
    fn tolerances_at(&self, rungs: &[usize]) -> Tolerances {
        let n = self.costs.vertices.len();
        let sigma = |g: usize| self.ladders[g][rungs[g]];
        Tolerances {
            vertex: (0..n).map(sigma).collect(),
            com: if rungs.len() > n { sigma(n) } else { self.com },
        }
    }

    fn cost_at(&self, rungs: &[usize]) -> f64 {
        self.costs.total(&self.tolerances_at(rungs))
    }

    /// Q at each of `points` (rung vectors) over the perturbations `range`: one batch of
    /// the estimator's.
    fn at_each<'r>(
        &self,
        points: impl IntoIterator<Item = &'r [usize]>,
        range: std::ops::Range<u64>,
    ) -> Result<Vec<SuccessRate>, E::Error> {
        let tolerances: Vec<Tolerances> = points
            .into_iter()
            .map(|rungs| self.tolerances_at(rungs))
            .collect();
        self.evaluations.fetch_add(
            tolerances.len() as u64,
            std::sync::atomic::Ordering::Relaxed,
        );
        self.estimator
            .qualities(&tolerances, range, self.config.max_attempts)
    }

    /// Q at `rungs` over the perturbations `range`.
    fn at(&self, rungs: &[usize], range: std::ops::Range<u64>) -> Result<SuccessRate, E::Error> {
        Ok(self.at_each([rungs], range)?[0])
    }

    /// The two starts' costs and Q on the search's perturbations: the tightest, and the
    /// part's own tolerance.
    fn starts(&self) -> Result<(Start, Start), E::Error> {
        let (tightest, base) = (&self.tightest_rungs[..], &self.base_rungs[..]);
        let q = self.at_each([tightest, base], 0..self.config.perturbations)?;
        let start = |rungs: &[usize], quality| Start {
            cost: self.cost_at(rungs),
            quality,
        };
        Ok((start(tightest, q[0]), start(base, q[1])))
    }

    /// Loosening steps from `rungs` to every vertex at its loosest.
    fn steps_left(&self, rungs: &[usize]) -> u64 {
        rungs
            .iter()
            .zip(&self.ladders)
            .map(|(&r, l)| (l.len() - 1 - r) as u64)
            .sum()
    }

    /// Loosen from `start` (Q `quality`) one rung at a time: each step the best move (by
    /// [`compare_moves`]) among those whose Q `keeps`, until none is left. `progress` is told
    /// each step, after `done` steps of earlier paths out of `total`.
    fn walk(
        &self,
        start: &[usize],
        quality: SuccessRate,
        keeps: impl Fn(&SuccessRate) -> bool,
        (done, total): (u64, u64),
        progress: &(dyn Fn(Progress) + Sync),
    ) -> Result<Path, E::Error> {
        let mut rungs = start.to_vec();
        let mut path = Path {
            rungs: vec![rungs.clone()],
            quality: vec![quality],
        };
        loop {
            let now = path.quality[path.quality.len() - 1];
            let Some((vertex, q)) = self.best_move(&rungs, &now, &keeps)? else {
                return Ok(path);
            };
            rungs[vertex] += 1;
            path.rungs.push(rungs.clone());
            path.quality.push(q);
            progress(Progress {
                evaluated: (done + path.rungs.len() as u64 - 1).min(total),
                total,
            });
        }
    }

    /// The best move from `rungs` (Q `now`) among those whose Q `keeps`, by
    /// [`compare_moves`], and its Q. A move that loses no Q beats every move that loses some,
    /// and among those the larger saving wins: so the moves are estimated in order of their
    /// saving, a batch at a time, and the first that loses nothing is the answer
    /// without estimating the rest; only when every move loses Q are all compared. The same
    /// move as estimating every one (the saving does not depend on Q), for fewer estimates
    /// where most vertices do not matter to the grasp.
    fn best_move(
        &self,
        rungs: &[usize],
        now: &SuccessRate,
        keeps: &impl Fn(&SuccessRate) -> bool,
    ) -> Result<Option<(usize, SuccessRate)>, E::Error> {
        // Every vertex not yet at its loosest, with what loosening it by one rung saves.
        let mut candidates: Vec<(usize, f64)> = (0..rungs.len())
            .filter(|&v| rungs[v] + 1 < self.ladders[v].len())
            .map(|v| {
                let (cost, ladder) = (&self.groups[v].model, &self.ladders[v]);
                (
                    v,
                    cost.cost(ladder[rungs[v]]) - cost.cost(ladder[rungs[v] + 1]),
                )
            })
            .collect();
        // compare_moves' order among moves that lose nothing: the larger saving, then the
        // lower vertex.
        candidates.sort_by(|a, b| b.1.total_cmp(&a.1).then(a.0.cmp(&b.0)));
        let mut moves: Vec<Move> = Vec::with_capacity(candidates.len());
        for chunk in candidates.chunks(self.estimator.batch().max(1)) {
            let next: Vec<Vec<usize>> = chunk
                .iter()
                .map(|&(v, _)| {
                    let mut next = rungs.to_vec();
                    next[v] += 1;
                    next
                })
                .collect();
            let q = self.at_each(next.iter().map(Vec::as_slice), 0..self.config.perturbations)?;
            let estimated: Vec<Move> = chunk
                .iter()
                .zip(q)
                .map(|(&(v, saving), q)| (v, saving, q))
                .collect();
            let free = estimated
                .iter()
                .find(|(_, _, q)| q.successes >= now.successes && keeps(q));
            if let Some(&(v, _, q)) = free {
                return Ok(Some((v, q)));
            }
            moves.extend(estimated);
        }
        Ok(moves
            .iter()
            .filter(|(_, _, q)| keeps(q))
            .max_by(|a, b| compare_moves(a, b, now))
            .map(|&(v, _, q)| (v, q)))
    }

    /// Q on the validation perturbations at `indices` of `path` (one batch), by index.
    fn validate_at(
        &self,
        path: &Path,
        indices: impl IntoIterator<Item = usize>,
    ) -> Result<Validated, E::Error> {
        let wanted: Vec<usize> = indices.into_iter().collect();
        let q = self.at_each(
            wanted.iter().map(|&i| path.rungs[i].as_slice()),
            self.config.validation_range(),
        )?;
        Ok(wanted.into_iter().zip(q).collect())
    }

    /// The cost curve: `validated` points of `path`.
    fn curve(&self, path: &Path, validated: &Validated) -> Vec<PathPoint> {
        validated
            .iter()
            .map(|(&i, &validation)| PathPoint {
                steps: i,
                cost: self.cost_at(&path.rungs[i]),
                search: path.quality[i],
                validation,
            })
            .collect()
    }

    /// The least cost keeping Q at or above `target`: the cheaper start that reaches it,
    /// loosened while the target holds on the search's perturbations, then backed off along
    /// the path until it holds on the validation's.
    fn to_target(
        &self,
        target: f64,
        progress: &(dyn Fn(Progress) + Sync),
    ) -> Result<Allocation, E::Error> {
        let config = self.config;
        let (tightest, base) = self.starts()?;
        let reaches = |start: &Start| config.measure(&start.quality) >= target;
        let reachable = reaches(&tightest) || reaches(&base);
        // The cheaper start that reaches the target; if neither does, the one with the higher Q.
        let from_base = if reachable {
            reaches(&base) && (!reaches(&tightest) || base.cost <= tightest.cost)
        } else {
            config.measure(&base.quality) > config.measure(&tightest.quality)
        };
        let (start, start_quality) = if from_base {
            (&self.base_rungs, base.quality)
        } else {
            (&self.tightest_rungs, tightest.quality)
        };
        let most_steps = self.steps_left(start);
        let path = if reachable {
            self.walk(
                start,
                start_quality,
                |q| config.measure(q) >= target,
                (0, most_steps),
                progress,
            )?
        } else {
            // An unreachable target takes no step: the better start is the answer.
            Path {
                rungs: vec![start.clone()],
                quality: vec![start_quality],
            }
        };
        // Back off along the path on the validation perturbations: the search chose each step
        // for passing on its own perturbations, so its last point is optimistic there (the
        // winner's curse). Q falls along the path nearly monotonically: bisect for the last
        // point that holds the target on the validation set. A margin of CERTIFICATE_Z
        // standard errors of the certificate's estimate: a result whose Q is the validation's
        // passes its certificate 95% of the time, not half of it.
        let check = config.check_perturbations;
        let margin = CERTIFICATE_Z * (target * (1.0 - target) / check as f64).sqrt();
        let holds = |q: &SuccessRate| config.measure(q) >= target + margin;
        let last = path.rungs.len() - 1;
        // The curve's points first (in parallel); the bisection reads them where it can, the
        // same estimates (common random numbers) as it would make.
        let mut validated = self.validate_at(&path, spread(path.rungs.len(), PATH_SAMPLES))?;
        let mut validation_at = |i: usize| -> Result<SuccessRate, E::Error> {
            if let Some(&q) = validated.get(&i) {
                return Ok(q);
            }
            let q = self.at(&path.rungs[i], self.config.validation_range())?;
            validated.insert(i, q);
            Ok(q)
        };
        let mut chosen = last;
        if reachable && !holds(&validation_at(last)?) {
            // path[lo] holds (or is the start), path[hi] does not.
            let (mut lo, mut hi) = (0, last);
            while hi - lo > 1 {
                let mid = (lo + hi) / 2;
                if holds(&validation_at(mid)?) {
                    lo = mid;
                } else {
                    hi = mid;
                }
            }
            chosen = lo;
        }
        let validation = validation_at(chosen)?;
        let curve = self.curve(&path, &validated);
        self.finish(
            &path,
            Choice {
                chosen,
                validation,
                starts: (tightest, base),
                from_base,
                reachable,
                backed_off: last - chosen,
                curve,
            },
        )
    }

    /// The least manufacturing plus expected failure cost: from each start, loosen by the
    /// marginal-cost rule (the most saving per unit of Q lost) to every vertex's loosest,
    /// then take the path point with the least expected cost on the validation
    /// perturbations (on spread points, then every point near the best of them).
    fn by_expected_cost(
        &self,
        progress: &(dyn Fn(Progress) + Sync),
    ) -> Result<Allocation, E::Error> {
        let (tightest, base) = self.starts()?;
        let total = self.steps_left(&self.tightest_rungs) + self.steps_left(&self.base_rungs);
        let from_tightest = self.walk(
            &self.tightest_rungs,
            tightest.quality,
            |_| true,
            (0, total),
            progress,
        )?;
        let done = from_tightest.rungs.len() as u64 - 1;
        let from_base = self.walk(
            &self.base_rungs,
            base.quality,
            |_| true,
            (done, total),
            progress,
        )?;
        let expected = |path: &Path, i: usize, q: &SuccessRate| {
            self.config.expected_cost(self.cost_at(&path.rungs[i]), q)
        };
        // Per path, its best point on the validation perturbations and the points validated.
        let best_of = |path: &Path| -> Result<_, E::Error> {
            let len = path.rungs.len();
            let mut validated = self.validate_at(path, spread(len, PATH_SAMPLES))?;
            let least = |validated: &Validated| {
                validated
                    .iter()
                    .map(|(&i, q)| (expected(path, i, q), i))
                    .min_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)))
                    .map_or(0, |(_, i)| i)
            };
            let stride = len.div_ceil(PATH_SAMPLES);
            let around = least(&validated);
            let near: Vec<usize> = (around.saturating_sub(stride)..(around + stride + 1).min(len))
                .filter(|i| !validated.contains_key(i))
                .collect();
            validated.extend(self.validate_at(path, near)?);
            let chosen = least(&validated);
            Ok((
                chosen,
                expected(path, chosen, &validated[&chosen]),
                validated,
            ))
        };
        let (a, b) = (best_of(&from_tightest)?, best_of(&from_base)?);
        // The tightest's path wins ties (it holds Q at least as well at its start).
        let (path, (chosen, _, validated), from_base) = if b.1 < a.1 {
            (&from_base, b, true)
        } else {
            (&from_tightest, a, false)
        };
        self.finish(
            path,
            Choice {
                chosen,
                validation: validated[&chosen],
                starts: (tightest, base),
                from_base,
                reachable: true,
                backed_off: 0,
                curve: self.curve(path, &validated),
            },
        )
    }

    /// The allocation at `path`'s point `choice.chosen`, with its certificate.
    fn finish(&self, path: &Path, choice: Choice) -> Result<Allocation, E::Error> {
        let Choice {
            chosen,
            validation,
            starts: (tightest, base),
            from_base,
            reachable,
            backed_off,
            curve,
        } = choice;
        let rungs = &path.rungs[chosen];
        let certificate = self.at(rungs, self.config.certificate_range())?;
        let found = self.tolerances_at(rungs);
        Ok(Allocation {
            cost: self.costs.total(&found),
            sigmas: found.vertex,
            com_sigma: found.com,
            quality: path.quality[chosen],
            tightest,
            base,
            reachable,
            validation,
            certificate,
            steps: chosen,
            backed_off,
            from_base,
            path: curve,
            evaluations: self.evaluations.load(std::sync::atomic::Ordering::Relaxed),
        })
    }
}

/// Q on the validation perturbations at some points of a path, by index.
type Validated = std::collections::BTreeMap<usize, SuccessRate>;

/// Which point of a path a search chose, and what it knows there.
struct Choice {
    chosen: usize,
    validation: SuccessRate,
    starts: (Start, Start),
    from_base: bool,
    reachable: bool,
    backed_off: usize,
    curve: Vec<PathPoint>,
}

/// About `count` indices of `0..len` spread evenly, with its first and last.
fn spread(len: usize, count: usize) -> Vec<usize> {
    if len <= count {
        return (0..len).collect();
    }
    let mut indices: Vec<usize> = (0..count)
        .map(|k| k * (len - 1) / (count - 1).max(1))
        .collect();
    indices.dedup();
    indices
}

/// Which of two moves is better from Q `now`: one that loses no Q before one that does; among
/// those that lose none, the larger saving; among the others, the larger saving per unit of Q
/// lost; ties to the lower vertex (so the order of the vertices decides nothing else).
fn compare_moves(
    a: &(usize, f64, SuccessRate),
    b: &(usize, f64, SuccessRate),
    now: &SuccessRate,
) -> std::cmp::Ordering {
    let loss = |q: &SuccessRate| now.successes.saturating_sub(q.successes);
    let (loss_a, loss_b) = (loss(&a.2), loss(&b.2));
    let by_value = match (loss_a, loss_b) {
        (0, 0) => a.1.total_cmp(&b.1),
        (0, _) => std::cmp::Ordering::Greater,
        (_, 0) => std::cmp::Ordering::Less,
        // a.1 / loss_a against b.1 / loss_b, without dividing.
        (la, lb) => (a.1 * lb as f64).total_cmp(&(b.1 * la as f64)),
    };
    by_value.then_with(|| b.0.cmp(&a.0))
}

/// The rung of `ladder` nearest to `sigma`, by ratio.
fn nearest_rung(ladder: &[f64], sigma: f64) -> usize {
    let distance = |s: f64| (s / sigma).ln().abs();
    (0..ladder.len())
        .min_by(|&a, &b| distance(ladder[a]).total_cmp(&distance(ladder[b])))
        .unwrap_or(0)
}

/// `rungs + 1` sigmas from `lo` to `hi` in a geometric progression (one if `lo == hi`).
fn ladder(lo: f64, hi: f64, rungs: usize) -> Vec<f64> {
    if lo >= hi {
        return vec![lo];
    }
    let ratio = (hi / lo).powf(1.0 / rungs as f64);
    let mut ladder: Vec<f64> = (0..rungs).map(|i| lo * ratio.powi(i as i32)).collect();
    ladder.push(hi);
    ladder
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::plan::{JobContext, PlanConfig};
    use crate::tolerance_bounding::{ComModel, Scales};

    fn part(vertices: &str, sigma: f64) -> Part {
        Part::from_json_str(&format!(
            r#"{{"name":"p","vertices":{vertices},"tolerance":{{"vertex_sigma":{{"fraction_of_r_max":{sigma}}},"com_sigma":{{"absolute":0}}}}}}"#
        ))
        .expect("valid")
    }

    fn rectangle() -> Part {
        part("[[0,0],[40,0],[40,20],[0,20]]", 0.02)
    }

    /// The best grasp of a plain plan of the part.
    fn best(part: &Part) -> usize {
        crate::plan::plan(
            part,
            &PlanConfig::default(),
            crate::plan::PlanOutputs::default(),
            &|_| {},
        )
        .expect("plans")
        .best
        .expect("a best grasp")
    }

    fn config(target: f64) -> AllocationConfig {
        AllocationConfig {
            objective: Objective::Target(target),
            perturbations: 200,
            check_perturbations: 400,
            rungs: 8,
            ..AllocationConfig::default()
        }
    }

    #[test]
    fn a_cost_file_names_vertices_in_the_files_order() {
        // Clockwise in the file: the part reverses it, the file's vertex 1 is another index.
        let part = part("[[0,0],[0,20],[40,20],[40,0]]", 0.02);
        let entry = r#"{"model": {"reciprocal": {"a": 0, "b": 1}}, "min_sigma": {"absolute": 0.1}, "max_sigma": {"absolute": 1}}"#;
        let file = |vertices: &str| -> CostFile {
            serde_json::from_str(&format!(
                r#"{{"default": {entry}, "vertices": {vertices}}}"#
            ))
            .expect("parses")
        };
        let one = file(
            r#"[{"vertex": 1, "model": {"exponential": {"a": 0, "b": 1, "c": 2}}, "min_sigma": {"absolute": 0.2}, "max_sigma": {"absolute": 0.5}}]"#,
        );
        let costs = one.resolve(&part).expect("valid");
        let at = part.source_index().iter().position(|&i| i == 1).unwrap();
        assert_eq!(costs.vertices[at].min_sigma, 0.2);
        assert_eq!(
            costs.vertices.iter().filter(|c| c.min_sigma == 0.1).count(),
            3
        );
        assert_eq!(
            file(r#"[{"vertex": 4, "model": {"reciprocal": {"a": 0, "b": 1}}, "min_sigma": {"absolute": 0.2}, "max_sigma": {"absolute": 0.5}}]"#).resolve(&part),
            Err(InvalidAllocation::NoSuchVertex { vertex: 4, count: 4 })
        );
        let twice = r#"{"vertex": 2, "model": {"reciprocal": {"a": 0, "b": 1}}, "min_sigma": {"absolute": 0.2}, "max_sigma": {"absolute": 0.5}}"#;
        assert_eq!(
            file(&format!("[{twice}, {twice}]")).resolve(&part),
            Err(InvalidAllocation::ListedTwice { vertex: 2 })
        );
        let bad = file(
            r#"[{"vertex": 3, "model": {"reciprocal": {"a": 0, "b": 1}}, "min_sigma": {"absolute": 0.5}, "max_sigma": {"absolute": 0.2}}]"#,
        );
        assert!(matches!(
            bad.resolve(&part),
            Err(InvalidAllocation::Range {
                of: CostOf::Vertex(3),
                ..
            })
        ));
        // Unknown and missing fields are named by the parser.
        let unknown =
            serde_json::from_str::<CostFile>(&format!(r#"{{"default": {entry}, "volume": 3}}"#));
        assert!(unknown.unwrap_err().to_string().contains("volume"));
        let missing = serde_json::from_str::<CostFile>(
            r#"{"default": {"model": {"reciprocal": {"a": 0, "b": 1}}, "min_sigma": {"absolute": 0.1}}}"#,
        );
        assert!(missing.unwrap_err().to_string().contains("max_sigma"));
    }

    #[test]
    fn cost_models_are_what_their_formulas_say() {
        let r = CostModel::Reciprocal { a: 1.0, b: 2.0 };
        assert_eq!(r.cost(0.5), 5.0);
        let p = CostModel::ReciprocalPower {
            a: 0.0,
            b: 1.0,
            k: 2.0,
        };
        assert_eq!(p.cost(0.5), 4.0);
        let e = CostModel::Exponential {
            a: 1.0,
            b: 1.0,
            c: 0.0,
        };
        assert_eq!(e.cost(3.0), 2.0);
        assert_eq!(r.scaled(3.0).cost(0.5), 15.0);
    }

    #[test]
    fn the_ladder_runs_from_the_tightest_to_the_loosest() {
        let l = ladder(0.1, 10.0, 4);
        assert_eq!(l.len(), 5);
        assert_eq!((l[0], l[4]), (0.1, 10.0));
        assert!((l[2] - 1.0).abs() < 1e-12);
        assert!(l.windows(2).all(|w| w[0] < w[1]));
        assert_eq!(ladder(0.5, 0.5, 4), vec![0.5]);
    }

    #[test]
    fn sensitivity_names_the_vertices_of_the_grasped_edge() {
        let part = rectangle();
        let context = JobContext::new(&part, &PlanConfig::default()).expect("context");
        let grasp = best(&part);
        let probe = ToleranceProbe::new(&part, &context, grasp, ComModel::Centroid, 1).unwrap();
        let base = probe.tolerances_at(Scales {
            near_edge: 4.0,
            other: 4.0,
            com: 1.0,
        });
        let found = sensitivity(&probe, &base, 300, 32);
        assert_eq!(found.len(), 4);
        // With CRN, loosening one vertex is measured against the same draws: a vertex's
        // influence is never noise from a fresh sample, and the loosened Q is a real estimate.
        let most = found
            .iter()
            .max_by(|a, b| a.influence().total_cmp(&b.influence()))
            .unwrap();
        assert!(most.influence() > 0.0, "{found:?}");
        assert!(probe.near_edge()[most.vertex], "{found:?}");
    }

    #[test]
    fn every_vertex_left_below_its_loosest_is_one_the_target_needs() {
        // The stopping rule: loosening any vertex still below its loosest by one rung takes Q
        // below the target; the allocation saves cost and keeps the target.
        let part = part("[[0,0],[100,0],[100,10],[0,10]]", 0.01);
        let context = JobContext::new(&part, &PlanConfig::default()).expect("context");
        let probe =
            ToleranceProbe::new(&part, &context, best(&part), ComModel::Centroid, 1).unwrap();
        let costs = VertexCosts::default_for(&part).unwrap();
        let config = config(probe.quality(Scales::BASE, 200, 32).q().min(0.95));
        let allocation = allocate(&probe, &costs, &config, &|_| {}).expect("allocates");
        assert!(allocation.reachable);
        let target = config.target().expect("a target");
        assert!(allocation.quality.q() >= target);
        assert!(allocation.cost <= allocation.tightest.cost.min(allocation.base.cost));
        // The rule holds where the search stopped; a back-off ends earlier on its path.
        assert_eq!(allocation.backed_off, 0, "{allocation:?}");
        for (v, cost) in costs.vertices.iter().enumerate() {
            let rungs = ladder(cost.min_sigma, cost.max_sigma, config.rungs);
            let at = rungs
                .iter()
                .position(|&s| s == allocation.sigmas[v])
                .expect("a rung");
            if at + 1 == rungs.len() {
                continue;
            }
            let mut looser = allocation.sigmas.clone();
            looser[v] = rungs[at + 1];
            let q = probe.quality_with(
                &Tolerances {
                    vertex: looser,
                    com: 0.0,
                },
                0..config.perturbations,
                32,
            );
            assert!(q.q() < target, "vertex {v} could be looser: {allocation:?}");
        }
    }

    #[test]
    fn a_grasp_on_two_edges_leaves_every_other_vertex_at_its_loosest() {
        // A bar with a tab on top (8 vertices): its best grasp squeezes the bar's bottom edge
        // (vertices 0, 1) against the tab's top (4, 5). The body's top corners and the tab's
        // base (2, 3, 6, 7) touch neither jaw: the allocation leaves each at its loosest.
        let part = Part::from_json_str(
            r#"{"name":"tab","vertices":[[0,0],[100,0],[100,20],[60,20],[55,60],[45,60],[40,20],[0,20]]}"#,
        )
        .expect("valid");
        let context = JobContext::new(&part, &PlanConfig::default()).expect("context");
        let grasp = best(&part);
        let com = ComModel::Gaussian {
            sigma: part.tolerance().resolve(part.r_max()).com,
        };
        let probe = ToleranceProbe::new(&part, &context, grasp, com, 1).unwrap();
        assert_eq!(
            context.candidates.grasps[grasp].edge, 0,
            "the bottom edge first"
        );
        let costs = VertexCosts::default_for(&part).unwrap();
        let allocation = allocate(&probe, &costs, &config(0.8), &|_| {}).expect("allocates");
        assert!(allocation.certificate.q() >= 0.75, "{allocation:?}");
        let tight: Vec<usize> = (0..8)
            .filter(|&v| allocation.sigmas[v] < costs.vertices[v].max_sigma)
            .collect();
        assert!(
            !tight.is_empty(),
            "the grasp depends on some vertex: {allocation:?}"
        );
        assert!(
            tight.iter().all(|v| [0, 1, 4, 5].contains(v)),
            "grasp {grasp}: {tight:?} kept tighter than their loosest"
        );
    }

    #[test]
    fn the_search_backs_off_until_fresh_perturbations_hold_the_target() {
        // The l-bracket's best grasp at a target of 0.8: the search's last steps pass on its
        // 500 perturbations by luck (Q 0.822 there, below 0.8 on the next 5,000), so they are
        // undone until the validation set holds the target with its margin; the certificate
        // is a third set.
        let part = Part::from_json_str(include_str!("../../examples/parts/l-bracket.json"))
            .expect("example part");
        let context = JobContext::new(&part, &PlanConfig::default()).expect("context");
        let sigma = part.tolerance().resolve(part.r_max()).com;
        let com = ComModel::Gaussian { sigma };
        let probe = ToleranceProbe::new(&part, &context, best(&part), com, 1).unwrap();
        let costs = VertexCosts::default_for(&part).unwrap();
        let config = AllocationConfig {
            objective: Objective::Target(0.8),
            ..AllocationConfig::default()
        };
        let allocation = allocate(&probe, &costs, &config, &|_| {}).unwrap();
        assert!(allocation.reachable);
        assert!(allocation.backed_off > 0, "{allocation:?}");
        let margin = CERTIFICATE_Z * (0.8f64 * 0.2 / 5000.0).sqrt();
        assert!(allocation.validation.q() >= 0.8 + margin, "{allocation:?}");
        assert_eq!(allocation.validation.trials, 5000);
        assert_eq!(allocation.certificate.trials, 5000);
        assert_ne!(allocation.validation, allocation.certificate);
        assert!(allocation.cost < allocation.base.cost);
    }

    #[test]
    fn scaling_every_cost_leaves_the_allocation_unchanged() {
        let part = rectangle();
        let context = JobContext::new(&part, &PlanConfig::default()).expect("context");
        let probe =
            ToleranceProbe::new(&part, &context, best(&part), ComModel::Centroid, 2).unwrap();
        let costs = VertexCosts::default_for(&part).unwrap();
        let scaled = costs.scaled(8.0);
        let a = allocate(&probe, &costs, &config(0.8), &|_| {}).unwrap();
        let b = allocate(&probe, &scaled, &config(0.8), &|_| {}).unwrap();
        assert_eq!(a.sigmas, b.sigmas);
        assert_eq!(
            (a.quality, a.certificate, a.steps),
            (b.quality, b.certificate, b.steps)
        );
        assert!((b.cost - 8.0 * a.cost).abs() <= 1e-9 * b.cost);
    }

    #[test]
    fn an_unreachable_target_is_reported_with_the_best_reachable_q() {
        let part = rectangle();
        let context = JobContext::new(&part, &PlanConfig::default()).expect("context");
        let probe = ToleranceProbe::new(&part, &context, 0, ComModel::Centroid, 1).unwrap();
        let costs = VertexCosts::default_for(&part).unwrap();
        let q_at =
            |vertex: Vec<f64>| probe.quality_with(&Tolerances { vertex, com: 0.0 }, 0..200, 32);
        let tightest = q_at(costs.vertices.iter().map(|c| c.min_sigma).collect());
        let base = q_at(probe.tolerances_at(Scales::BASE).vertex);
        let mut unreachable = config(1.0);
        unreachable.by_lower_bound = true; // a 95% bound of 1 needs infinitely many trials
        let allocation = allocate(&probe, &costs, &unreachable, &|_| {}).unwrap();
        assert!(!allocation.reachable);
        assert_eq!(allocation.certified(&unreachable), Some(false));
        assert_eq!(
            (allocation.tightest.quality, allocation.base.quality),
            (tightest, base)
        );
        assert_eq!(
            allocation.quality.successes,
            tightest.successes.max(base.successes)
        );
        assert_eq!(allocation.steps, 0);
    }

    #[test]
    fn a_grasp_that_needs_a_deviation_starts_from_the_parts_tolerance() {
        // The curved arm's best grasp holds on few parts near the nominal shape (its Q at a
        // tenth of the tolerance is below its Q at the part's own): the search starts from the
        // part's tolerance and reaches a target the tightest tolerances cannot.
        let part = Part::from_json_str(include_str!("../../examples/parts/curved-arm.json"))
            .expect("example part");
        let context = JobContext::new(&part, &PlanConfig::default()).expect("context");
        let probe =
            ToleranceProbe::new(&part, &context, best(&part), ComModel::Centroid, 1).unwrap();
        let costs = VertexCosts::default_for(&part).unwrap();
        // Few rungs and perturbations: 36 vertices, every step tries each.
        let config = |target| AllocationConfig {
            objective: Objective::Target(target),
            perturbations: 100,
            check_perturbations: 100,
            rungs: 2,
            ..AllocationConfig::default()
        };
        let probing = allocate(&probe, &costs, &config(1.0), &|_| {}).unwrap();
        let (tightest, base) = (probing.tightest.quality, probing.base.quality);
        assert!(tightest.q() < base.q(), "{tightest:?} {base:?}");
        let allocation = allocate(&probe, &costs, &config(base.q()), &|_| {}).unwrap();
        assert!(allocation.reachable);
        assert!(allocation.quality.q() >= base.q());
        assert!(allocation.cost <= allocation.base.cost);
    }

    /// `test` on the l-bracket's best grasp (its Q falls as its tolerances loosen) with the
    /// default costs.
    fn on_the_l_bracket(test: impl FnOnce(&ToleranceProbe<'_>, &VertexCosts)) {
        let part = Part::from_json_str(include_str!("../../examples/parts/l-bracket.json"))
            .expect("example part");
        let context = JobContext::new(&part, &PlanConfig::default()).expect("context");
        let probe =
            ToleranceProbe::new(&part, &context, best(&part), ComModel::Centroid, 3).unwrap();
        test(&probe, &VertexCosts::default_for(&part).unwrap());
    }

    fn by_failure_cost(
        probe: &ToleranceProbe<'_>,
        costs: &VertexCosts,
        per_failure: f64,
    ) -> (AllocationConfig, Allocation) {
        let config = AllocationConfig {
            objective: Objective::FailureCost(per_failure),
            ..config(0.0)
        };
        (config, allocate(probe, costs, &config, &|_| {}).unwrap())
    }

    #[test]
    fn a_com_cost_puts_the_com_on_the_ladder_too() {
        let part = Part::from_json_str(include_str!("../../examples/parts/l-bracket.json"))
            .expect("example part");
        let context = JobContext::new(&part, &PlanConfig::default()).expect("context");
        let base_com = part.tolerance().resolve(part.r_max()).com;
        let gaussian = ComModel::Gaussian { sigma: base_com };
        let probe = ToleranceProbe::new(&part, &context, best(&part), gaussian, 3).unwrap();
        let com = VertexCost {
            model: CostModel::Reciprocal {
                a: 0.0,
                b: part.r_max(),
            },
            min_sigma: base_com / 10.0,
            max_sigma: (base_com * 10.0).min(part.r_max()),
        };
        let costs = VertexCosts {
            com: Some(com),
            ..VertexCosts::default_for(&part).unwrap()
        };
        // A target of 0: every tolerance at its loosest, the COM's too, its cost counted.
        let free = allocate(&probe, &costs, &config(0.0), &|_| {}).unwrap();
        assert_eq!(free.com_sigma, com.max_sigma);
        let found = Tolerances {
            vertex: free.sigmas.clone(),
            com: free.com_sigma,
        };
        assert!((free.cost - costs.total(&found)).abs() <= 1e-12 * free.cost);
        assert!(
            costs.total(&found)
                > VertexCosts {
                    com: None,
                    ..costs.clone()
                }
                .total(&found)
        );
        // This grasp depends on the COM (loosening it alone to twice the part's loses Q):
        // at a target of 0.8 it stays at most the part's while vertices are loosened.
        let held = allocate(&probe, &costs, &config(0.8), &|_| {}).unwrap();
        let loosened = probe.quality_with(
            &Tolerances {
                com: 2.0 * base_com,
                ..probe.tolerances_at(Scales::BASE)
            },
            0..200,
            32,
        );
        assert!(loosened.q() < held.base.quality.q() - 0.05, "{loosened:?}");
        assert!(
            held.com_sigma <= base_com * (1.0 + 1e-9),
            "{}",
            held.com_sigma
        );
        assert!(
            held.sigmas
                .iter()
                .any(|&s| s > 2.0 * probe.base_sigma(crate::tolerance_bounding::Group::Other))
        );
        // Without a COM cost the COM keeps the part's tolerance.
        let plain = VertexCosts {
            com: None,
            ..costs.clone()
        };
        assert_eq!(
            allocate(&probe, &plain, &config(0.8), &|_| {})
                .unwrap()
                .com_sigma,
            base_com
        );
        // Scaling every cost, the COM's too, changes no tolerance.
        let scaled = allocate(&probe, &costs.scaled(8.0), &config(0.8), &|_| {}).unwrap();
        assert_eq!(
            (&scaled.sigmas, scaled.com_sigma),
            (&held.sigmas, held.com_sigma)
        );
        // With the centroid model the COM follows the vertices: nothing to choose.
        let centroid =
            ToleranceProbe::new(&part, &context, best(&part), ComModel::Centroid, 3).unwrap();
        assert_eq!(
            allocate(&centroid, &costs, &config(0.8), &|_| {}).unwrap_err(),
            InvalidAllocation::ComIsCentroid
        );
        // A cost file's COM entry is checked and named.
        let file: CostFile = serde_json::from_str(
            r#"{"default": {"model": {"reciprocal": {"a": 0, "b": 1}},
                            "min_sigma": {"absolute": 0.1}, "max_sigma": {"absolute": 1}},
                "com": {"model": {"reciprocal": {"a": 0, "b": 1}},
                        "min_sigma": {"absolute": 2}, "max_sigma": {"absolute": 1}}}"#,
        )
        .unwrap();
        let error = file.resolve(&part).unwrap_err();
        assert!(matches!(
            error,
            InvalidAllocation::Range {
                of: CostOf::Com,
                ..
            }
        ));
        assert!(
            error.to_string().starts_with("com: the tolerance range"),
            "{error}"
        );
    }

    #[test]
    fn the_best_move_is_the_one_estimating_every_move_finds() {
        // best_move stops at the first move (by saving) that loses no Q; estimating every
        // move and taking compare_moves' best must agree, at many points, with and without
        // a target to keep.
        on_the_l_bracket(|probe, costs| {
            let config = config(0.0);
            let search = Search::new(probe, probe, costs, &config);
            let q_of = |rungs: &[usize]| search.at(rungs, 0..config.perturbations).unwrap();
            for k in 0..40usize {
                // Points all over the ladders, some with every vertex free to move.
                let rungs: Vec<usize> = (search.ladders.iter().enumerate())
                    .map(|(v, l)| (k * 7 + v * v * 3 + k * v) % l.len())
                    .collect();
                let now = q_of(&rungs);
                let floor = now.q() - 0.05;
                let keeps = |q: &SuccessRate| q.q() >= floor;
                let every: Vec<Move> = (0..rungs.len())
                    .filter(|&v| rungs[v] + 1 < search.ladders[v].len())
                    .map(|v| {
                        let mut next = rungs.clone();
                        next[v] += 1;
                        let (cost, l) = (&costs.vertices[v].model, &search.ladders[v]);
                        (
                            v,
                            cost.cost(l[rungs[v]]) - cost.cost(l[rungs[v] + 1]),
                            q_of(&next),
                        )
                    })
                    .collect();
                let brute = every
                    .iter()
                    .filter(|(_, _, q)| keeps(q))
                    .max_by(|a, b| compare_moves(a, b, &now))
                    .map(|&(v, _, q)| (v, q));
                assert_eq!(
                    search.best_move(&rungs, &now, &keeps),
                    Ok(brute),
                    "{rungs:?}"
                );
            }
        });
    }

    #[test]
    fn a_free_failure_leaves_every_vertex_at_its_loosest() {
        on_the_l_bracket(|probe, costs| {
            let (config, allocation) = by_failure_cost(probe, costs, 0.0);
            assert!(allocation.reachable);
            assert_eq!(allocation.certified(&config), None);
            let loosest: Vec<f64> = costs.vertices.iter().map(|c| c.max_sigma).collect();
            assert_eq!(allocation.sigmas, loosest);
        });
    }

    #[test]
    fn the_failure_cost_trades_manufacturing_against_failures() {
        on_the_l_bracket(|probe, costs| {
            let (_, free) = by_failure_cost(probe, costs, 0.0);
            // A failure costing as much as the tightest part: the result's expected cost on
            // the validation perturbations is below both starts'.
            let (config, priced) = by_failure_cost(probe, costs, free.tightest.cost);
            let expected_at = |vertex: Vec<f64>| {
                let tolerances = Tolerances { vertex, com: 0.0 };
                let cost = costs.total(&tolerances);
                let q = probe.quality_with(&tolerances, 200..600, 32);
                config.expected_cost(cost, &q)
            };
            let found = config.expected_cost(priced.cost, &priced.validation);
            let tightest = expected_at(costs.vertices.iter().map(|c| c.min_sigma).collect());
            let base = expected_at(probe.tolerances_at(Scales::BASE).vertex);
            assert!(found <= tightest.min(base), "{found} {tightest} {base}");
            assert!(
                priced.cost > free.cost,
                "failures cost: some vertex is tighter"
            );
            assert!(priced.validation.q() > free.validation.q());
            // The curve: spread points of the chosen path, in order, the result among them.
            assert!(priced.path.windows(2).all(|w| w[0].steps < w[1].steps));
            assert!(priced.path.iter().any(|p| p.steps == priced.steps));
            assert!(priced.path.len() <= 3 * PATH_SAMPLES);
            // A failure dearer than any saving: the most Q among the validated points.
            let (_, dear) = by_failure_cost(probe, costs, 1e9);
            let most = dear.path.iter().map(|p| p.validation.successes).max();
            assert_eq!(Some(dear.validation.successes), most);
        });
    }

    #[test]
    fn scaling_every_cost_and_the_failure_cost_leaves_the_tolerances_unchanged() {
        on_the_l_bracket(|probe, costs| {
            let scaled = costs.scaled(8.0);
            let (_, a) = by_failure_cost(probe, costs, 50.0);
            let (_, b) = by_failure_cost(probe, &scaled, 400.0);
            assert_eq!(a.sigmas, b.sigmas);
            assert_eq!((a.certificate, a.steps), (b.certificate, b.steps));
        });
    }

    #[test]
    fn bad_costs_and_settings_are_refused_naming_the_field() {
        let part = rectangle();
        let context = JobContext::new(&part, &PlanConfig::default()).expect("context");
        let probe = ToleranceProbe::new(&part, &context, 0, ComModel::Centroid, 1).unwrap();
        let good = VertexCosts::default_for(&part).unwrap();
        let with = |vertex: usize, cost: VertexCost| {
            let mut costs = good.clone();
            costs.vertices[vertex] = cost;
            allocate(&probe, &costs, &config(0.5), &|_| {}).unwrap_err()
        };
        let base = good.vertices[0];
        assert!(matches!(
            with(
                2,
                VertexCost {
                    model: CostModel::Reciprocal { a: 0.0, b: -1.0 },
                    ..base
                }
            ),
            InvalidAllocation::Coefficient {
                of: CostOf::Vertex(2),
                field: "b",
                ..
            }
        ));
        assert!(matches!(
            with(
                1,
                VertexCost {
                    model: CostModel::Exponential {
                        a: f64::NAN,
                        b: 1.0,
                        c: 1.0
                    },
                    ..base
                }
            ),
            InvalidAllocation::Coefficient {
                of: CostOf::Vertex(1),
                field: "a",
                ..
            }
        ));
        assert!(matches!(
            with(
                0,
                VertexCost {
                    min_sigma: 0.0,
                    ..base
                }
            ),
            InvalidAllocation::Range {
                of: CostOf::Vertex(0),
                ..
            }
        ));
        assert!(matches!(
            with(
                3,
                VertexCost {
                    min_sigma: 2.0,
                    max_sigma: 1.0,
                    ..base
                }
            ),
            InvalidAllocation::Range {
                of: CostOf::Vertex(3),
                ..
            }
        ));
        assert_eq!(
            VertexCosts::default_for(&self::part("[[0,0],[4,0],[4,2],[0,2]]", 0.0)),
            Err(InvalidAllocation::NoDefaultRange)
        );
        let short = VertexCosts {
            vertices: good.vertices[..3].to_vec(),
            com: None,
        };
        assert_eq!(
            allocate(&probe, &short, &config(0.5), &|_| {}).unwrap_err(),
            InvalidAllocation::VertexCount {
                given: 3,
                vertices: 4
            }
        );
        for bad in [
            AllocationConfig {
                objective: Objective::Target(1.5),
                ..config(0.5)
            },
            AllocationConfig {
                objective: Objective::FailureCost(-1.0),
                ..config(0.5)
            },
            AllocationConfig {
                objective: Objective::FailureCost(f64::NAN),
                ..config(0.5)
            },
            AllocationConfig {
                objective: Objective::FailureCost(f64::INFINITY),
                ..config(0.5)
            },
            AllocationConfig {
                perturbations: 0,
                ..config(0.5)
            },
            AllocationConfig {
                rungs: 0,
                ..config(0.5)
            },
            AllocationConfig {
                perturbations: u64::MAX,
                ..config(0.5)
            },
            AllocationConfig {
                check_perturbations: u64::MAX,
                ..config(0.5)
            },
        ] {
            assert!(allocate(&probe, &good, &bad, &|_| {}).is_err(), "{bad:?}");
        }
    }
}
