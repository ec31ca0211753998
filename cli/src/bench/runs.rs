//! What both cluster benchmarks share: a row of `bench.csv`, the job configuration, one job
//! through workers, and the check that a distributed result has the in-process numbers.

use std::time::Instant;

use grasp_coordinator::report::table::{fixed, fixed_or_empty};
use grasp_coordinator::scheduler::{
    AsyncReport, ClusterConfig, Reduction, WorkerSource, plan_on_cluster,
};
use grasp_core::part::Part;
use grasp_core::plan::{PlanConfig, PlanOutputs, PlanResult};

/// One measured run: a row of bench.csv.
#[derive(Debug, Clone, serde::Serialize)]
pub(super) struct Row {
    pub(super) kind: &'static str,
    pub(super) nodes: usize,
    pub(super) mode: &'static str,
    #[serde(serialize_with = "fixed::<6, _>")]
    pub(super) seconds: f64,
    #[serde(serialize_with = "fixed::<4, _>")]
    pub(super) speedup: f64,
    #[serde(serialize_with = "fixed_or_empty::<4, _>")]
    pub(super) overhead_ms_per_shard: Option<f64>,
    /// Emulated runs: speedup of the nodes' computation alone, on average and for the slowest
    /// node (the paper's Figs. 16 and 17, without start-up).
    #[serde(serialize_with = "fixed_or_empty::<3, _>")]
    pub(super) compute_speedup_mean: Option<f64>,
    #[serde(serialize_with = "fixed_or_empty::<3, _>")]
    pub(super) compute_speedup_worst: Option<f64>,
    pub(super) identical: bool,
}

pub(super) fn config(n: u64, seed: u64) -> PlanConfig {
    PlanConfig {
        schedule: vec![n],
        seed,
        threads: 1,
        ..PlanConfig::default()
    }
}

/// Whether a distributed result has the in-process numbers: all of them for sync and backup;
/// for async, per grasp exactly the successes the in-process success matrix (`reference` must
/// carry it) holds on the index ranges the run recorded, and those ranges as trials.
pub(super) fn matches_reference(
    result: &PlanResult,
    async_report: Option<&AsyncReport>,
    reference: &PlanResult,
) -> bool {
    let Some(report) = async_report else {
        return result.grasps == reference.grasps
            && result.best == reference.best
            && result.perturbations == reference.perturbations;
    };
    let Some(matrix) = &reference.matrix else {
        return false;
    };
    let rows: u64 = report.used.iter().map(|&(lo, hi)| hi - lo).sum();
    result.perturbations.used == rows
        && result.grasps.iter().enumerate().all(|(g, r)| {
            let successes = report
                .used
                .iter()
                .flat_map(|&(lo, hi)| lo..hi)
                .filter(|&k| matrix.get(k, g))
                .count() as u64;
            r.trials == rows && r.successes == successes
        })
}

/// One job through the workers at `addresses`: its result, async report and wall time.
pub(super) async fn run_job(
    part: &Part,
    config: &PlanConfig,
    addresses: Vec<String>,
    shard_size: u64,
    reduction: Reduction,
) -> anyhow::Result<(PlanResult, Option<AsyncReport>, f64)> {
    let cluster = ClusterConfig {
        workers: WorkerSource::List(addresses),
        shard_size: Some(shard_size),
        ..ClusterConfig::default()
    };
    let started = Instant::now();
    let outcome = plan_on_cluster(
        part,
        config,
        PlanOutputs::default(),
        &cluster,
        reduction,
        &|_| {},
    )
    .await?;
    Ok((
        outcome.result,
        outcome.async_report,
        started.elapsed().as_secs_f64(),
    ))
}
