//! `allocation.json` and `allocation.csv` of `grasp tolerance optimise`: the least-cost
//! tolerance of every vertex for one grasp, beside the part's own, with each vertex's cost
//! and influence on Q, and Q with its check (docs/result-format.md, "Tolerance allocation").

use std::time::Instant;

use grasp_core::part::Part;
use grasp_core::plan::{Progress, SuccessRate};
use grasp_core::tolerance_allocation::{
    Allocation, AllocationConfig, AllocationError, CostModel, Objective, SENSITIVITY_FACTOR,
    Sensitivity, Start, VertexCosts, allocate_with, sensitivity_with,
};
use grasp_core::tolerance_bounding::{QualityEstimator, Scales, ToleranceProbe, Tolerances};
use serde::Serialize;

use crate::scheduler::{ClusterConfig, ClusterError, ClusterEstimator, Reduction, ToleranceJob};

/// What `grasp tolerance optimise` found: the file, and the tolerances for its picture.
pub struct Optimised {
    pub file: AllocationFile,
    /// The tolerances found, with the COM's as searched.
    pub found: Tolerances,
}

/// `grasp tolerance optimise`'s run, for the CLI and Python alike: each vertex's sensitivity
/// at the part's tolerance, the allocation, and its file, every Q estimated by `estimator`
/// (the probe itself, in this process, or the workers: the same file but for `evaluations`
/// and `elapsed_ms`). `progress` counts loosening steps.
pub fn optimise<E: QualityEstimator>(
    part: &Part,
    probe: &ToleranceProbe,
    estimator: &E,
    costs: &VertexCosts,
    config: &AllocationConfig,
    request: AllocationRequest,
    progress: &(dyn Fn(Progress) + Sync),
) -> Result<Optimised, AllocationError<E::Error>> {
    let started = Instant::now();
    let base = probe.tolerances_at(Scales::BASE);
    let influences = sensitivity_with(estimator, &base, config.perturbations, config.max_attempts)
        .map_err(AllocationError::Estimate)?;
    let allocation = allocate_with(probe, estimator, costs, config, progress)?;
    // With a COM cost, the COM's influence as each vertex's: Q with it alone loosened.
    let com_loosened = match costs.com {
        None => None,
        Some(_) => {
            let loosened = Tolerances {
                com: base.com * SENSITIVITY_FACTOR,
                ..base.clone()
            };
            let q = estimator
                .qualities(&[loosened], 0..config.perturbations, config.max_attempts)
                .map_err(AllocationError::Estimate)?;
            Some(q[0])
        }
    };
    // With a failure cost, the part's and the tightest tolerances' expected costs on the
    // certificate's perturbations, beside the result's.
    let starts_on_certificate = match config.objective {
        Objective::Target(_) => None,
        Objective::FailureCost(_) => {
            let tightest = Tolerances {
                vertex: costs.vertices.iter().map(|c| c.min_sigma).collect(),
                com: costs.com.map_or(base.com, |c| c.min_sigma),
            };
            let q = estimator
                .qualities(
                    &[base.clone(), tightest],
                    config.certificate_range(),
                    config.max_attempts,
                )
                .map_err(AllocationError::Estimate)?;
            Some((q[0], q[1]))
        }
    };
    let file = AllocationReport {
        part,
        probe,
        costs,
        config,
        allocation: &allocation,
        sensitivity: &influences,
        com_loosened,
        starts_on_certificate,
        request,
        elapsed_ms: started.elapsed().as_secs_f64() * 1e3,
    }
    .file();
    Ok(Optimised {
        found: Tolerances {
            vertex: allocation.sigmas,
            com: allocation.com_sigma,
        },
        file,
    })
}

/// Where [`optimise_on_workers`] makes its estimates: the grasp's job on the workers of
/// `cluster` (`reduction` sync or backup), each round run on `runtime`.
pub struct OnWorkers<'a> {
    pub job: ToleranceJob<'a>,
    pub cluster: &'a ClusterConfig,
    pub reduction: Reduction,
    pub runtime: tokio::runtime::Handle,
}

/// [`optimise`] with every estimate on the workers: the same file but for `evaluations`,
/// `elapsed_ms` and `workers` (those whose estimates were used). Called from outside
/// `runtime` (each batch blocks on it).
pub fn optimise_on_workers(
    part: &Part,
    probe: &ToleranceProbe,
    workers: OnWorkers<'_>,
    costs: &VertexCosts,
    config: &AllocationConfig,
    request: AllocationRequest,
    progress: &(dyn Fn(Progress) + Sync),
) -> Result<Optimised, AllocationError<ClusterError>> {
    let estimator = ClusterEstimator::new(
        workers.job,
        workers.cluster,
        workers.reduction,
        workers.runtime,
    );
    let optimised = optimise(part, probe, &estimator, costs, config, request, progress)?;
    let answered = estimator.workers().iter().filter(|w| w.shards > 0).count();
    Ok(Optimised {
        file: AllocationFile {
            workers: answered as u64,
            ..optimised.file
        },
        ..optimised
    })
}

/// The format's name and version in `allocation.json`.
pub const FORMAT: &str = "grasp-tolerance-allocation";
pub const VERSION: u32 = 3;

/// What was asked, beside the allocation's own settings.
#[derive(Debug, Clone, Serialize)]
pub struct AllocationRequest {
    pub seed: u64,
    /// `centroid` or `gaussian`.
    pub com_model: &'static str,
    /// The cost file read, or `None` for the documented default.
    pub cost_file: Option<String>,
    /// Parts made, for the expected costs' totals with a failure cost (at least 1).
    #[serde(skip)]
    pub volume: u64,
}

/// `allocation.json`.
#[derive(Debug, Clone, Serialize)]
pub struct AllocationFile {
    pub format: &'static str,
    pub version: u32,
    pub part: String,
    pub units: String,
    pub grasp: usize,
    /// `target` (the least cost keeping Q at or above `target`) or `failure_cost` (the least
    /// manufacturing plus expected failure cost, `failure_cost` per failed grasp).
    pub objective: &'static str,
    pub target: Option<f64>,
    pub failure_cost: Option<f64>,
    /// The target holds (failures are counted) by Q's 95% lower bound rather than by Q.
    pub by_lower_bound: bool,
    pub perturbations: u64,
    pub check_perturbations: u64,
    pub rungs: usize,
    #[serde(flatten)]
    pub request: AllocationRequest,
    /// The COM's standard deviation found (part units): the part's, unless the costs give the
    /// COM a cost and `com` says what was chosen.
    pub com_sigma: f64,
    pub vertices: Vec<VertexRow>,
    /// With a COM cost in the cost file: the COM's row, as a vertex's.
    pub com: Option<ComRow>,
    pub cost: Costs,
    pub quality: Qualities,
    /// With a failure cost: each point's expected cost on the certificate's perturbations.
    pub expected: Option<ExpectedCosts>,
    /// The target is reached at either start (always, with a failure cost); if not, the
    /// tolerances are the better start's.
    pub reachable: bool,
    /// The certificate, on perturbations neither the search nor the back-off saw, holds the
    /// target too (`None` with a failure cost: there is no target).
    pub certified: Option<bool>,
    /// The start the search loosened from: `tightest` or `base` (the part's tolerance).
    pub start: &'static str,
    /// Points of that start's loosening path: what each level of Q costs.
    pub path: Vec<PathRow>,
    /// Loosening steps kept, and the search's last steps undone on the validation set.
    pub steps: usize,
    pub backed_off: usize,
    pub evaluations: u64,
    pub elapsed_ms: f64,
    /// Workers whose estimates were used (0: every estimate in this process).
    pub workers: u64,
}

/// One vertex: where it is, its tolerances, its cost and its influence.
#[derive(Debug, Clone, Serialize)]
pub struct VertexRow {
    /// Its index in the part file.
    pub vertex: usize,
    pub x: f64,
    pub y: f64,
    /// The part's own tolerance, the one found, and the range the process can make (part
    /// units).
    pub base_sigma: f64,
    pub sigma: f64,
    pub min_sigma: f64,
    pub max_sigma: f64,
    #[serde(skip)]
    pub model: CostModel,
    pub base_cost: f64,
    pub cost: f64,
    /// How much Q falls when this vertex alone goes to twice its base tolerance.
    pub influence: f64,
}

/// The COM's tolerance when the costs choose it: the part's, the one found, the range, the
/// costs and its influence (how much Q falls when the COM alone goes to twice its base).
#[derive(Debug, Clone, Copy, Serialize)]
pub struct ComRow {
    pub base_sigma: f64,
    pub sigma: f64,
    pub min_sigma: f64,
    pub max_sigma: f64,
    pub base_cost: f64,
    pub cost: f64,
    pub influence: f64,
}

/// The part's cost at its own tolerances, at every vertex's tightest, and as found.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct Costs {
    pub base: f64,
    pub tightest: f64,
    pub found: f64,
}

/// The expected cost per part at the part's tolerance, at the tightest and as found, on the
/// certificate's perturbations, and over `volume` parts.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct ExpectedCosts {
    pub failure_cost: f64,
    pub volume: u64,
    pub base: Expected,
    pub tightest: Expected,
    pub found: Expected,
}

/// One point's expected cost (the cost file's currency).
#[derive(Debug, Clone, Copy, Serialize)]
pub struct Expected {
    /// Per part: its manufacturing cost, its failure rate `1 - Q` (or `1 -` Q's bound), that
    /// times the failure cost, and the sum.
    pub manufacturing: f64,
    pub failure_rate: f64,
    pub failure: f64,
    pub total: f64,
    /// Over the volume: the expected failed grasps and the total cost.
    pub batch_failures: f64,
    pub batch_total: f64,
}

/// One point of the search's path (also `allocation-path.csv`).
#[derive(Debug, Clone, Copy, Serialize)]
pub struct PathRow {
    /// Loosening steps from the start.
    pub steps: usize,
    pub cost: f64,
    /// Q on the search's perturbations, and on the validation's with its bound.
    pub q_search: f64,
    pub q_validation: f64,
    pub q_validation_lower95: f64,
    /// The expected cost per part on the validation's perturbations (with a failure cost).
    pub expected: Option<f64>,
}

/// Q (with its 95% lower bound) at each point the search knows.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct Qualities {
    pub base: Quality,
    pub tightest: Quality,
    /// On the search's perturbations.
    pub found: Quality,
    /// On the validation's (the `check_perturbations` after the search's).
    pub validation: Quality,
    /// On the certificate's (as many again, seen by neither).
    pub certificate: Quality,
}

#[derive(Debug, Clone, Copy, Serialize)]
pub struct Quality {
    pub successes: u64,
    pub trials: u64,
    pub q: f64,
    pub q_lower95: f64,
}

impl From<SuccessRate> for Quality {
    fn from(rate: SuccessRate) -> Quality {
        Quality {
            successes: rate.successes,
            trials: rate.trials,
            q: rate.q(),
            q_lower95: rate.q_lower95(),
        }
    }
}

/// Everything `allocation.json` says, from the search's parts.
pub struct AllocationReport<'a> {
    pub part: &'a Part,
    pub probe: &'a ToleranceProbe<'a>,
    pub costs: &'a VertexCosts,
    pub config: &'a AllocationConfig,
    pub allocation: &'a Allocation,
    /// Per vertex; each one's `base` is Q at the part's tolerance on the search's
    /// perturbations.
    pub sensitivity: &'a [Sensitivity],
    /// With a COM cost: Q with the COM alone at twice its base tolerance (search's
    /// perturbations).
    pub com_loosened: Option<SuccessRate>,
    /// With a failure cost: Q of the part's tolerance and of the tightest on the
    /// certificate's perturbations.
    pub starts_on_certificate: Option<(SuccessRate, SuccessRate)>,
    pub request: AllocationRequest,
    pub elapsed_ms: f64,
}

impl AllocationReport<'_> {
    /// The file.
    pub fn file(&self) -> AllocationFile {
        let base = self.probe.tolerances_at(Scales::BASE);
        let allocation = self.allocation;
        let vertices = (0..self.costs.vertices.len())
            .map(|i| {
                let cost = &self.costs.vertices[i];
                let at = self.part.vertices()[i];
                VertexRow {
                    vertex: self.part.source_index()[i],
                    x: at.x,
                    y: at.y,
                    base_sigma: base.vertex[i],
                    sigma: allocation.sigmas[i],
                    min_sigma: cost.min_sigma,
                    max_sigma: cost.max_sigma,
                    model: cost.model,
                    base_cost: cost.model.cost(base.vertex[i]),
                    cost: cost.model.cost(allocation.sigmas[i]),
                    influence: self.sensitivity.get(i).map_or(0.0, Sensitivity::influence),
                }
            })
            .collect();
        let start = |s: &Start| Quality::from(s.quality);
        let config = self.config;
        let (objective, target, failure_cost) = match config.objective {
            Objective::Target(target) => ("target", Some(target), None),
            Objective::FailureCost(cost) => ("failure_cost", None, Some(cost)),
        };
        let volume = self.request.volume.max(1);
        let expected = |manufacturing: f64, q: &SuccessRate| {
            let total = config.expected_cost(manufacturing, q);
            let failure_rate = 1.0 - config.measure(q);
            Expected {
                manufacturing,
                failure_rate,
                failure: total - manufacturing,
                total,
                batch_failures: failure_rate * volume as f64,
                batch_total: total * volume as f64,
            }
        };
        let expected = failure_cost.zip(self.starts_on_certificate).map(
            |(failure_cost, (base_q, tightest_q))| ExpectedCosts {
                failure_cost,
                volume,
                base: expected(self.costs.total(&base), &base_q),
                tightest: expected(allocation.tightest.cost, &tightest_q),
                found: expected(allocation.cost, &allocation.certificate),
            },
        );
        let path = allocation
            .path
            .iter()
            .map(|point| PathRow {
                steps: point.steps,
                cost: point.cost,
                q_search: point.search.q(),
                q_validation: point.validation.q(),
                q_validation_lower95: point.validation.q_lower95(),
                expected: failure_cost.map(|_| config.expected_cost(point.cost, &point.validation)),
            })
            .collect();
        AllocationFile {
            format: FORMAT,
            version: VERSION,
            part: self.part.name().to_owned(),
            units: self.part.units().to_owned(),
            grasp: self.probe.grasp(),
            objective,
            target,
            failure_cost,
            by_lower_bound: self.config.by_lower_bound,
            perturbations: self.config.perturbations,
            check_perturbations: self.config.check_perturbations,
            rungs: self.config.rungs,
            request: self.request.clone(),
            com_sigma: allocation.com_sigma,
            com: self.costs.com.map(|cost| ComRow {
                base_sigma: base.com,
                sigma: allocation.com_sigma,
                min_sigma: cost.min_sigma,
                max_sigma: cost.max_sigma,
                base_cost: cost.model.cost(base.com),
                cost: cost.model.cost(allocation.com_sigma),
                influence: self.com_loosened.map_or(0.0, |loosened| {
                    let base_q = self.sensitivity.first().map_or(loosened, |s| s.base);
                    base_q.q() - loosened.q()
                }),
            }),
            vertices,
            cost: Costs {
                base: self.costs.total(&base),
                tightest: allocation.tightest.cost,
                found: allocation.cost,
            },
            quality: Qualities {
                base: Quality::from(
                    self.sensitivity
                        .first()
                        .map_or(allocation.base.quality, |s| s.base),
                ),
                tightest: start(&allocation.tightest),
                found: allocation.quality.into(),
                validation: allocation.validation.into(),
                certificate: allocation.certificate.into(),
            },
            expected,
            reachable: allocation.reachable,
            certified: allocation.certified(self.config),
            start: if allocation.from_base {
                "base"
            } else {
                "tightest"
            },
            path,
            steps: allocation.steps,
            backed_off: allocation.backed_off,
            evaluations: allocation.evaluations,
            elapsed_ms: self.elapsed_ms,
            workers: 0,
        }
    }
}
