//! `grasp.tolerance`: the largest near-edge, other-vertex (and with a Gaussian COM, COM)
//! tolerances that keep one grasp's Q at or above a threshold (the paper's Section V-E), by the
//! library's own search (`report::tolerance::find_bounds`), as `grasp tolerance` runs it;
//! `grasp.optimise_tolerances`: the least-cost tolerance of every vertex for a target Q
//! (`report::allocation::optimise`), as `grasp tolerance optimise` runs it.

use grasp_coordinator::report::allocation::{
    AllocationRequest, OnWorkers, optimise, optimise_on_workers,
};
use grasp_coordinator::report::tolerance::{
    SearchSpan, ToleranceRequest, find_bounds, tolerance_json,
};
use grasp_coordinator::scheduler::{Reduction, ToleranceJob};
use grasp_core::part::Part as CorePart;
use grasp_core::plan::{JobContext, PlanConfig, PlanOutputs, PlanSettings, plan_until};
use grasp_core::tolerance_allocation::{
    AllocationConfig, AllocationError, CostFile, Objective, VertexCosts,
};
use grasp_core::tolerance_bounding::{BoundConfig, ComModel, ToleranceProbe};
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::run::Interruption;
use crate::{
    Keywords, Part, cluster_settings, invalid_parameter, model_settings, plan_error, resolve_for,
    with_sigmas,
};

/// The tolerance bounds of one grasp: per vertex group (near its contact edges, the others,
/// and with `com="gaussian"` the COM), the largest multiple of the part's tolerance at which
/// Q stays at or above `threshold`, Q with every group at its bound, and the sweep of Q
/// against each vertex group's scale (Fig. 12).
///
/// Parameters
/// ----------
/// part : Part
/// grasp : int, optional
///     The grasp, by id (default: the best grasp of a plan of `plan_perturbations`).
/// threshold : float, default 0.9
///     Q must stay at or above this, in (0, 1].
/// perturbations : int, default 500
///     Perturbations per Q estimate.
/// plan_perturbations : int, default 100
///     The plan that picks the grasp when none is given.
/// com : str, default "centroid"
///     "centroid" (each perturbation's area centroid, the paper's choice) or "gaussian" (the
///     part's COM tolerance; its bound is searched too).
/// max_scale : float, default 64
///     The largest multiple of the base tolerance tried.
/// sweep_max : float, optional / sweep_steps : int, default 16
///     The sweep's range (default 1.5 times the largest bound, at least 1) and steps.
/// seed, dc, rho, angles, ..., vertex_sigma, com_sigma, vertex_sigma_abs, com_sigma_abs
///     As for `plan`.
///
/// Returns
/// -------
/// dict
///     tolerance.json as `grasp tolerance` writes it.
#[pyfunction]
#[pyo3(signature = (part, **keywords))]
#[pyo3(
    text_signature = "(part, *, grasp=None, threshold=0.9, perturbations=500, plan_perturbations=100, com='centroid', max_scale=64.0, sweep_max=None, sweep_steps=16, seed=1, dc=None, rho=None, angles=None, max_angle=None, angle_list=None, jaw_width=None, jaw_width_abs=None, mu=None, gripper=None, stroke=None, stroke_abs=None, jaw_depth=None, jaw_depth_abs=None, approach_gap=None, approach_gap_abs=None, closing_force=None, vertex_sigma=None, com_sigma=None, vertex_sigma_abs=None, com_sigma_abs=None)"
)]
pub fn tolerance<'py>(
    py: Python<'py>,
    part: &Part,
    keywords: Option<&Bound<'py, PyDict>>,
) -> PyResult<Bound<'py, PyAny>> {
    let mut kw = Keywords::new(py, keywords, "tolerance")?;
    let grasp: Option<usize> = kw.take("grasp")?;
    let defaults = BoundConfig::default();
    let config = BoundConfig {
        threshold: kw.take("threshold")?.unwrap_or(defaults.threshold),
        perturbations: kw.take("perturbations")?.unwrap_or(defaults.perturbations),
        max_scale: kw.take("max_scale")?.unwrap_or(defaults.max_scale),
        ..defaults
    };
    let plan_perturbations: u64 = kw.take("plan_perturbations")?.unwrap_or(100);
    let com: String = kw.take("com")?.unwrap_or_else(|| "centroid".to_owned());
    let span = SearchSpan {
        with_com: false,
        max_scale: config.max_scale,
        sweep_max: kw.take("sweep_max")?,
        sweep_steps: kw.take("sweep_steps")?.unwrap_or(16),
    };
    let settings = PlanSettings {
        perturbations: Some(plan_perturbations),
        ..model_settings(&mut kw)?
    };
    let part = with_sigmas(&mut kw, &part.inner)?;
    kw.finish()?;
    config.validate().map_err(invalid_parameter)?;
    if span.sweep_max.is_some_and(|m| !(m.is_finite() && m > 0.0)) || span.sweep_steps == 0 {
        return Err(invalid_parameter(format!(
            "invalid sweep: sweep_max {:?} must be > 0 and sweep_steps {} at least 1",
            span.sweep_max, span.sweep_steps
        )));
    }
    let (com_model, com_name) = com_model(&com, &part)?;
    let span = SearchSpan {
        with_com: matches!(com_model, ComModel::Gaussian { .. }),
        ..span
    };
    let plan_config = resolve_for(settings, &part)?;
    let context = JobContext::new(&part, &plan_config).map_err(plan_error)?;
    let grasp = choose_grasp(py, &part, &plan_config, grasp)?;
    let probe = ToleranceProbe::new(&part, &context, grasp, com_model, plan_config.seed)
        .map_err(invalid_parameter)?;
    let findings = py
        .detach(|| find_bounds(&probe, &config, span))
        .map_err(invalid_parameter)?;
    let request = ToleranceRequest {
        threshold: config.threshold,
        perturbations: config.perturbations,
        seed: plan_config.seed,
        com_model: com_name,
    };
    let report = tolerance_json(&part, &probe, &request, &findings);
    let text = serde_json::to_string(&report).map_err(crate::formatting_failed)?;
    py.import("json")?.call_method1("loads", (text,))
}

/// The grasp given, or the best of a plan under `plan_config` (stoppable like any plan).
fn choose_grasp(
    py: Python<'_>,
    part: &CorePart,
    plan_config: &PlanConfig,
    grasp: Option<usize>,
) -> PyResult<usize> {
    if let Some(id) = grasp {
        return Ok(id);
    }
    let interruption = Interruption::new();
    let planned = interruption.run(py, || {
        plan_until(
            part,
            plan_config,
            PlanOutputs::default(),
            &|_| {},
            interruption.stop(),
        )
    });
    if let Some(error) = interruption.raised("the plan") {
        return Err(error);
    }
    planned.map_err(plan_error)?.best.ok_or_else(|| {
        invalid_parameter("no candidate grasp succeeds on any perturbation: give grasp=ID")
    })
}

/// The COM model of a `com` keyword, and its name in the outputs.
fn com_model(com: &str, part: &CorePart) -> PyResult<(ComModel, &'static str)> {
    match com {
        "centroid" => Ok((ComModel::Centroid, "centroid")),
        "gaussian" => Ok((
            ComModel::Gaussian {
                sigma: part.tolerance().resolve(part.r_max()).com,
            },
            "gaussian",
        )),
        other => Err(invalid_parameter(format!(
            "invalid com = {other:?}: \"centroid\" or \"gaussian\""
        ))),
    }
}

/// The least-cost tolerance of every vertex keeping one grasp's Q (or, with `by_bound`, its
/// 95% lower bound) at or above `target`, or, with `failure_cost` instead, the least
/// manufacturing plus expected failure cost: each vertex's influence on Q, the search, its
/// validation and its certificate (docs/tolerance-costs.md).
///
/// Parameters
/// ----------
/// part : Part
/// target : float, optional
///     Q the grasp must keep, in [0, 1]; give it or `failure_cost`.
/// failure_cost : float, optional
///     The cost of one failed grasp (the cost file's currency), at least 0.
/// volume : int, default 1
///     Parts made, each grasped once: the expected costs' totals (with `failure_cost`).
/// grasp : int, optional
///     The grasp, by id (default: the best grasp of a plan of `plan_perturbations`).
/// by_bound : bool, default False
///     Hold the target by Q's 95% lower bound.
/// cost : dict, optional
///     The cost file's contents (docs/tolerance-costs.md); default 1 / sigma (sigma in R_max)
///     at every vertex, from a tenth to ten times the part's vertex tolerance.
/// perturbations : int, default 500 / check_perturbations : int, default 5000
///     Per Q estimate of the search; of the validation and again of the certificate.
/// rungs : int, default 16
///     Steps of each vertex's tolerance ladder.
/// plan_perturbations : int, default 100
/// com : str, default "gaussian"
///     "gaussian" (the part's COM tolerance, as the planner draws it) or "centroid".
/// seed, dc, rho, angles, ..., vertex_sigma, com_sigma, vertex_sigma_abs, com_sigma_abs
///     As for `plan`.
/// workers, workers_dns, shard_size, shard_deadline, ..., tls_ca, tls_domain
///     As for `plan`: every Q estimate on the workers, the same allocation.
/// mode : str, default "sync"
///     Through workers: "sync", or "backup" (speculative copies of stragglers).
///
/// Returns
/// -------
/// dict
///     allocation.json as `grasp tolerance optimise` writes it.
#[pyfunction]
#[pyo3(signature = (part, target=None, **keywords))]
#[pyo3(
    text_signature = "(part, target=None, *, failure_cost=None, volume=1, grasp=None, by_bound=False, cost=None, perturbations=500, check_perturbations=5000, rungs=16, plan_perturbations=100, com='gaussian', seed=1, dc=None, rho=None, angles=None, max_angle=None, angle_list=None, jaw_width=None, jaw_width_abs=None, mu=None, gripper=None, stroke=None, stroke_abs=None, jaw_depth=None, jaw_depth_abs=None, approach_gap=None, approach_gap_abs=None, closing_force=None, vertex_sigma=None, com_sigma=None, vertex_sigma_abs=None, com_sigma_abs=None, workers=None, workers_dns=None, resolve_timeout=None, shard_size=None, shard_deadline=None, shard_attempts=None, worker_slots=None, max_message_bytes=None, token_file=None, tls_ca=None, tls_domain=None, mode='sync')"
)]
pub fn optimise_tolerances<'py>(
    py: Python<'py>,
    part: &Part,
    target: Option<f64>,
    keywords: Option<&Bound<'py, PyDict>>,
) -> PyResult<Bound<'py, PyAny>> {
    let mut kw = Keywords::new(py, keywords, "optimise_tolerances")?;
    let grasp: Option<usize> = kw.take("grasp")?;
    let failure_cost: Option<f64> = kw.take("failure_cost")?;
    let volume: Option<u64> = kw.take("volume")?;
    let objective = match (target, failure_cost) {
        (Some(target), None) => Objective::Target(target),
        (None, Some(cost)) => Objective::FailureCost(cost),
        _ => {
            return Err(invalid_parameter(
                "give a target or a failure_cost, not both nor neither",
            ));
        }
    };
    let volume = match (volume, failure_cost) {
        (Some(0), _) => return Err(invalid_parameter("invalid volume = 0: at least one part")),
        (Some(_), None) => return Err(invalid_parameter("volume needs a failure_cost")),
        (volume, _) => volume.unwrap_or(1),
    };
    let defaults = AllocationConfig::default();
    let config = AllocationConfig {
        objective,
        by_lower_bound: kw.take("by_bound")?.unwrap_or(false),
        perturbations: kw.take("perturbations")?.unwrap_or(defaults.perturbations),
        check_perturbations: kw
            .take("check_perturbations")?
            .unwrap_or(defaults.check_perturbations),
        rungs: kw.take("rungs")?.unwrap_or(defaults.rungs),
        ..defaults
    };
    let cost: Option<Bound<'py, PyAny>> = kw.take("cost")?;
    let plan_perturbations: u64 = kw.take("plan_perturbations")?.unwrap_or(100);
    let com: String = kw.take("com")?.unwrap_or_else(|| "gaussian".to_owned());
    let settings = PlanSettings {
        perturbations: Some(plan_perturbations),
        ..model_settings(&mut kw)?
    };
    let part = with_sigmas(&mut kw, &part.inner)?;
    let cluster = cluster_settings(&mut kw)?;
    let mode: Option<String> = kw.take("mode")?;
    kw.finish()?;
    config.validate().map_err(invalid_parameter)?;
    let reduction = if crate::simulate::backup_mode(
        mode.as_deref(),
        "an allocation runs \"sync\" or \"backup\" (its estimates are counts over every perturbation)",
    )? {
        Reduction::Backup
    } else {
        Reduction::Sync
    };
    let cluster = cluster
        .resolve()
        .map_err(|e| invalid_parameter(format!("{e:#}")))?;
    if reduction == Reduction::Backup && cluster.is_none() {
        return Err(invalid_parameter(
            "mode=\"backup\" copies straggling shards between workers: give workers or workers_dns",
        ));
    }
    let costs = match cost {
        Some(cost) => {
            let text: String = py
                .import("json")?
                .call_method1("dumps", (cost,))?
                .extract()?;
            let file: CostFile = serde_json::from_str(&text)
                .map_err(|e| invalid_parameter(format!("invalid cost: {e}")))?;
            file.resolve(&part).map_err(invalid_parameter)?
        }
        None => VertexCosts::default_for(&part).map_err(invalid_parameter)?,
    };
    let (com_model, com_name) = com_model(&com, &part)?;
    let plan_config = resolve_for(settings, &part)?;
    let context = JobContext::new(&part, &plan_config).map_err(plan_error)?;
    let grasp = choose_grasp(py, &part, &plan_config, grasp)?;
    let probe = ToleranceProbe::new(&part, &context, grasp, com_model, plan_config.seed)
        .map_err(invalid_parameter)?;
    let request = AllocationRequest {
        seed: plan_config.seed,
        com_model: com_name,
        cost_file: None,
        volume,
    };
    let file = match cluster {
        None => {
            py.detach(|| optimise(&part, &probe, &probe, &costs, &config, request, &|_| {}))
                .map_err(invalid_parameter)?
                .file
        }
        Some(cluster) => {
            let runtime = tokio::runtime::Builder::new_multi_thread()
                .enable_all()
                .build()
                .map_err(|e| {
                    crate::ClusterError::new_err(format!("cannot start the async runtime: {e}"))
                })?;
            let job = ToleranceJob {
                part: &part,
                config: &plan_config,
                candidate_count: context.candidates.grasps.len(),
                grasp,
                com_centroid: com_model == ComModel::Centroid,
            };
            let workers = OnWorkers {
                job,
                cluster: &cluster,
                reduction,
                runtime: runtime.handle().clone(),
            };
            py.detach(|| {
                optimise_on_workers(&part, &probe, workers, &costs, &config, request, &|_| {})
            })
            .map_err(|e| match e {
                AllocationError::Invalid(invalid) => invalid_parameter(invalid),
                AllocationError::Estimate(error) => crate::cluster_error(error),
            })?
            .file
        }
    };
    let text = serde_json::to_string(&file).map_err(crate::formatting_failed)?;
    py.import("json")?.call_method1("loads", (text,))
}
