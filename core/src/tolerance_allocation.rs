//! Least-cost tolerance allocation (the paper's future work): for one grasp, a tolerance per
//! vertex that minimises the part's manufacturing cost while the grasp's Q stays at or above
//! a target.
//!
//! Every estimate of Q uses common random numbers ([`ToleranceProbe`]): perturbation `k` is
//! built from the same standard normal draws at any tolerances, only scaled per vertex, so
//! the difference between two tolerance vectors is the effect of the change, not fresh noise.
//!
//! - **Cost.** Each vertex has a cost model from the tolerance-allocation literature
//!   ([`CostModel`]: reciprocal a + b / sigma, reciprocal power a + b / sigma^k, exponential
//!   a + b e^(-c sigma), with sigma in part units) and the range the process can make,
//!   `[min_sigma, max_sigma]`. The part's cost is the sum over its vertices.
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
//!
//! Scaling every cost by the same factor changes no choice (each step compares savings per
//! unit of Q); an unreachable target (neither start reaches it) is reported with the better
//! start's Q, the best reachable this way.
//!
//! ```
//! use grasp_core::part::Part;
//! use grasp_core::plan::{JobContext, PlanConfig};
//! use grasp_core::tolerance_allocation::{AllocationConfig, VertexCosts, allocate};
//! use grasp_core::tolerance_bounding::{ComModel, ToleranceProbe};
//! let part = Part::from_json_str(
//!     r#"{"name":"r","vertices":[[0,0],[40,0],[40,20],[0,20]],
//!        "tolerance":{"vertex_sigma":{"fraction_of_r_max":0.02},"com_sigma":{"absolute":0}}}"#,
//! ).unwrap();
//! let context = JobContext::new(&part, &PlanConfig::default()).unwrap();
//! let probe = ToleranceProbe::new(&part, &context, 0, ComModel::Centroid, 7).unwrap();
//! let costs = VertexCosts::default_for(&part).unwrap();
//! let config = AllocationConfig { target: 0.0, perturbations: 50, check_perturbations: 100, ..AllocationConfig::default() };
//! let allocation = allocate(&probe, &costs, &config, &|_| {}).unwrap();
//! // Any tolerance reaches a target of 0: every vertex ends at its loosest.
//! assert!(allocation.reachable);
//! assert!(allocation.sigmas.iter().zip(&costs.vertices).all(|(s, c)| *s == c.max_sigma));
//! ```

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::part::Part;
use crate::plan::{Progress, SuccessRate};
use crate::tolerance::Sigma;
use crate::tolerance_bounding::{ToleranceProbe, Tolerances};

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
    fn validate(&self, vertex: usize) -> Result<(), InvalidAllocation> {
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
                return Err(InvalidAllocation::Coefficient {
                    vertex,
                    field,
                    value,
                });
            }
        }
        Ok(())
    }
}

/// One vertex's cost model and the tolerances its process can make (part units).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VertexCost {
    pub model: CostModel,
    pub min_sigma: f64,
    pub max_sigma: f64,
}

/// The cost of every vertex of a part, in the part's vertex order.
#[derive(Debug, Clone, PartialEq)]
pub struct VertexCosts {
    pub vertices: Vec<VertexCost>,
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
        };
        costs.validate(part.vertices().len(), r_max)?;
        Ok(costs)
    }

    /// The part's cost at `sigmas`.
    pub fn total(&self, sigmas: &[f64]) -> f64 {
        self.vertices
            .iter()
            .zip(sigmas)
            .map(|(c, &s)| c.model.cost(s))
            .sum()
    }

    /// Every model valid, every range `0 < min_sigma <= max_sigma <= r_max`, one per vertex.
    pub fn validate(&self, vertices: usize, r_max: f64) -> Result<(), InvalidAllocation> {
        if self.vertices.len() != vertices {
            return Err(InvalidAllocation::VertexCount {
                given: self.vertices.len(),
                vertices,
            });
        }
        for (vertex, cost) in self.vertices.iter().enumerate() {
            cost.model.validate(vertex)?;
            let (lo, hi) = (cost.min_sigma, cost.max_sigma);
            if !(lo.is_finite() && hi.is_finite() && lo > 0.0 && lo <= hi && hi <= r_max) {
                return Err(InvalidAllocation::Range {
                    vertex,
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
/// per-vertex exceptions. Sigmas in a cost model are in part units; the ranges are
/// [`Sigma`]s, a fraction of R_max or a length.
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

/// How an allocation is searched.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AllocationConfig {
    /// Q must stay at or above this, in [0, 1].
    pub target: f64,
    /// Hold the target by Q's 95% lower bound instead of by Q.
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
            target: 0.9,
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
        if !(0.0..=1.0).contains(&self.target) {
            return Err(InvalidAllocation::Target(self.target));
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

    /// The number the target is held by: Q, or its 95% lower bound.
    fn measure(&self, q: &SuccessRate) -> f64 {
        if self.by_lower_bound {
            q.q_lower95()
        } else {
            q.q()
        }
    }
}

/// Why an allocation cannot be searched.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum InvalidAllocation {
    #[error("invalid target = {0}: Q in [0, 1]")]
    Target(f64),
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
        "vertex {vertex}: cost coefficient {field} = {value} must be a finite number (and >= 0 but for a)"
    )]
    Coefficient {
        vertex: usize,
        field: &'static str,
        value: f64,
    },
    #[error(
        "vertex {vertex}: the tolerance range [{min_sigma}, {max_sigma}] must have 0 < min_sigma <= max_sigma <= R_max = {r_max}"
    )]
    Range {
        vertex: usize,
        min_sigma: f64,
        max_sigma: f64,
        r_max: f64,
    },
}

impl InvalidAllocation {
    /// The same error naming the part file's vertex index for the part's `vertex`-th.
    fn in_file_order(self, source_index: &[usize]) -> InvalidAllocation {
        let file = |vertex: usize| source_index.get(vertex).copied().unwrap_or(vertex);
        match self {
            InvalidAllocation::Coefficient {
                vertex,
                field,
                value,
            } => InvalidAllocation::Coefficient {
                vertex: file(vertex),
                field,
                value,
            },
            InvalidAllocation::Range {
                vertex,
                min_sigma,
                max_sigma,
                r_max,
            } => InvalidAllocation::Range {
                vertex: file(vertex),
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
/// times it, over perturbations `0..perturbations` (common random numbers).
pub fn sensitivity(
    probe: &ToleranceProbe<'_>,
    base: &Tolerances,
    perturbations: u64,
    max_attempts: u32,
) -> Vec<Sensitivity> {
    let q_base = probe.quality_with(base, 0..perturbations, max_attempts);
    (0..base.vertex.len())
        .into_par_iter()
        .map(|vertex| {
            let mut loosened = base.clone();
            loosened.vertex[vertex] *= SENSITIVITY_FACTOR;
            Sensitivity {
                vertex,
                base: q_base,
                loosened: probe.quality_with(&loosened, 0..perturbations, max_attempts),
            }
        })
        .collect()
}

/// The tolerances found, their cost and their Q.
#[derive(Debug, Clone, PartialEq)]
pub struct Allocation {
    /// Per vertex, part units.
    pub sigmas: Vec<f64>,
    /// The part's cost at `sigmas`.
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
    /// Loosening steps kept, and the search's last steps undone on the validation set.
    pub steps: usize,
    pub backed_off: usize,
    /// Q estimates spent.
    pub evaluations: u64,
}

/// A starting point of the search: its tolerances' cost and Q.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Start {
    pub cost: f64,
    pub quality: SuccessRate,
}

impl Allocation {
    /// Whether the certificate holds the target too (by Q or its bound, as the search did).
    pub fn certified(&self, config: &AllocationConfig) -> bool {
        self.reachable && config.measure(&self.certificate) >= config.target
    }
}

/// The least-cost tolerances of `probe`'s grasp under `costs` keeping Q at or above
/// `config.target` (module documentation: the method). The COM keeps the probe's model and
/// tolerance. `progress` counts loosening steps out of the most there can be (every vertex's
/// rungs).
pub fn allocate(
    probe: &ToleranceProbe<'_>,
    costs: &VertexCosts,
    config: &AllocationConfig,
    progress: &(dyn Fn(Progress) + Sync),
) -> Result<Allocation, InvalidAllocation> {
    config.validate()?;
    costs.validate(probe.vertex_count(), probe.r_max())?;
    let base_tolerances = probe.tolerances_at(crate::tolerance_bounding::Scales::BASE);
    let com = base_tolerances.com;
    let ladders: Vec<Vec<f64>> = costs
        .vertices
        .iter()
        .map(|c| ladder(c.min_sigma, c.max_sigma, config.rungs))
        .collect();
    let sigmas_at =
        |rungs: &[usize]| -> Vec<f64> { rungs.iter().zip(&ladders).map(|(&r, l)| l[r]).collect() };
    // Q at `rungs` over the perturbations `range`; the search's are the first ones.
    let at = |rungs: &[usize], range: std::ops::Range<u64>| {
        let tolerances = Tolerances {
            vertex: sigmas_at(rungs),
            com,
        };
        probe.quality_with(&tolerances, range, config.max_attempts)
    };
    let q_of = |rungs: &[usize]| at(rungs, 0..config.perturbations);
    let tightest_rungs = vec![0; ladders.len()];
    let base_rungs: Vec<usize> = base_tolerances
        .vertex
        .iter()
        .zip(&ladders)
        .map(|(&sigma, ladder)| nearest_rung(ladder, sigma))
        .collect();
    let start_of = |rungs: &[usize]| Start {
        cost: costs.total(&sigmas_at(rungs)),
        quality: q_of(rungs),
    };
    let (tightest, base) = (start_of(&tightest_rungs), start_of(&base_rungs));
    let mut evaluations = 2;
    let reaches = |start: &Start| config.measure(&start.quality) >= config.target;
    let reachable = reaches(&tightest) || reaches(&base);
    // The cheaper start that reaches the target; if neither does, the one with the higher Q.
    let from_base = if reachable {
        reaches(&base) && (!reaches(&tightest) || base.cost <= tightest.cost)
    } else {
        config.measure(&base.quality) > config.measure(&tightest.quality)
    };
    let (mut rungs, mut quality) = if from_base {
        (base_rungs, base.quality)
    } else {
        (tightest_rungs, tightest.quality)
    };
    let mut path = vec![rungs.clone()];
    let mut path_quality = vec![quality];
    let most_steps: u64 = ladders.iter().map(|l| l.len() as u64 - 1).sum();
    // An unreachable target takes no step: the better start is the answer.
    while reachable && path.len() as u64 <= most_steps {
        // Every vertex not yet at its loosest, loosened by one rung: its saving and its Q.
        let moves: Vec<(usize, f64, SuccessRate)> = (0..rungs.len())
            .into_par_iter()
            .filter(|&v| rungs[v] + 1 < ladders[v].len())
            .map(|v| {
                let mut next = rungs.clone();
                next[v] += 1;
                let cost = &costs.vertices[v].model;
                let saving = cost.cost(ladders[v][rungs[v]]) - cost.cost(ladders[v][next[v]]);
                (v, saving, q_of(&next))
            })
            .collect();
        evaluations += moves.len() as u64;
        let best = moves
            .iter()
            .filter(|(_, _, q)| config.measure(q) >= config.target)
            .max_by(|a, b| compare_moves(a, b, &quality));
        let Some(&(vertex, _, q)) = best else {
            break;
        };
        rungs[vertex] += 1;
        quality = q;
        path.push(rungs.clone());
        path_quality.push(q);
        progress(Progress {
            evaluated: path.len() as u64 - 1,
            total: most_steps,
        });
    }
    // Back off along the path on the validation perturbations: the search chose each step for
    // passing on its own perturbations, so its last point is optimistic there (the winner's
    // curse). Q falls along the path nearly monotonically: bisect for the last point that holds
    // the target on the validation set.
    let (search_end, check) = (config.perturbations, config.check_perturbations);
    let validation_range = search_end..search_end + check;
    let certificate_range = search_end + check..search_end + 2 * check;
    // A margin of CERTIFICATE_Z standard errors of the certificate's estimate: a result whose
    // Q is the validation's passes its certificate 95% of the time, not half of it.
    let t = config.target;
    let margin = CERTIFICATE_Z * (t * (1.0 - t) / check as f64).sqrt();
    let holds = |q: &SuccessRate| config.measure(q) >= t + margin;
    let last = path.len() - 1;
    let mut chosen = last;
    let mut validation = at(&path[last], validation_range.clone());
    evaluations += 1;
    if reachable && !holds(&validation) {
        // path[lo] holds (or is the start), path[hi] does not.
        let (mut lo, mut hi) = (0, last);
        let mut at_lo = at(&path[0], validation_range.clone());
        evaluations += 1;
        while hi - lo > 1 {
            let mid = (lo + hi) / 2;
            let q = at(&path[mid], validation_range.clone());
            evaluations += 1;
            if holds(&q) {
                (lo, at_lo) = (mid, q);
            } else {
                hi = mid;
            }
        }
        (chosen, validation) = (lo, at_lo);
    }
    let rungs = &path[chosen];
    let certificate = at(rungs, certificate_range);
    let sigmas = sigmas_at(rungs);
    Ok(Allocation {
        cost: costs.total(&sigmas),
        sigmas,
        quality: path_quality[chosen],
        tightest,
        base,
        reachable,
        validation,
        certificate,
        steps: chosen,
        backed_off: last - chosen,
        evaluations: evaluations + 1,
    })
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
            target,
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
            Err(InvalidAllocation::Range { vertex: 3, .. })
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
        assert!(allocation.quality.q() >= config.target);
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
            assert!(
                q.q() < config.target,
                "vertex {v} could be looser: {allocation:?}"
            );
        }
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
            target: 0.8,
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
        let scaled = VertexCosts {
            vertices: costs
                .vertices
                .iter()
                .map(|c| VertexCost {
                    model: c.model.scaled(8.0),
                    ..*c
                })
                .collect(),
        };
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
        assert!(!allocation.certified(&unreachable));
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
            target,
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
                vertex: 2,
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
                vertex: 1,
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
            InvalidAllocation::Range { vertex: 0, .. }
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
            InvalidAllocation::Range { vertex: 3, .. }
        ));
        assert_eq!(
            VertexCosts::default_for(&self::part("[[0,0],[4,0],[4,2],[0,2]]", 0.0)),
            Err(InvalidAllocation::NoDefaultRange)
        );
        let short = VertexCosts {
            vertices: good.vertices[..3].to_vec(),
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
                target: 1.5,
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
