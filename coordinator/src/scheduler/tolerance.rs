//! The Q estimates of `grasp tolerance optimise` through the workers: each batch of estimates
//! (one grasp at several tolerances on one range of perturbations) is one synchronous round of
//! the same state machine and dispatch loops as a plan's rounds ([`ToleranceWork`] says how a
//! shard is asked and folded). The counts are sums of the same per-perturbation outcomes, so
//! any cut of the range over any workers gives the in-process estimate, and the allocation
//! built on them is the in-process one ([`ClusterEstimator`]).

use std::collections::BTreeMap;
use std::sync::{Arc, Mutex};

use grasp_core::part::Part;
use grasp_core::plan::{PlanConfig, Reduction, SuccessRate};
use grasp_core::tolerance_bounding::{QualityEstimator, Tolerances};
use grasp_proto::convert::v2::{parameters_to_wire, part_to_wire, tolerances_to_wire};
use grasp_proto::v2;

use super::dispatch::JobRun;
use super::work::ToleranceWork;
use super::{
    ClusterConfig, ClusterError, JobShape, Reporting, Scheduler, WorkerReport, close_round,
    into_run, lock,
};

/// The grasp whose Q a [`ClusterEstimator`] estimates, and its model.
#[derive(Debug, Clone, Copy)]
pub struct ToleranceJob<'a> {
    pub part: &'a Part,
    /// Candidates, gripper, model rules and seed (the seed keys every perturbation's draws).
    pub config: &'a PlanConfig,
    /// The candidate count the part and parameters give (the workers check it).
    pub candidate_count: usize,
    pub grasp: usize,
    /// Each perturbation's COM is its area centroid (else the part's COM drawn with each
    /// tolerance's COM sigma).
    pub com_centroid: bool,
}

impl Scheduler {
    /// Q of `job`'s grasp at each of `tolerances` on the perturbations `range` (not empty), in
    /// one synchronous or backup round, with each worker's share.
    pub async fn estimate_tolerances(
        &self,
        template: &v2::EvaluateTolerancesRequest,
        tolerances: &[Tolerances],
        (first, end): (u64, u64),
        shape: JobShape,
    ) -> Result<(Vec<SuccessRate>, Vec<WorkerReport>), ClusterError> {
        if matches!(shape.reduction, Reduction::Async { .. }) {
            return Err(ClusterError::Internal(
                "a tolerance estimate has no asynchronous reduction".to_owned(),
            ));
        }
        let vertices = template.part.as_ref().map_or(0, |part| part.vertices.len());
        let shape = shape.bounded(grasp_proto::limits::tolerance_shard_rows(
            tolerances.len(),
            template.max_attempts,
            vertices,
        ));
        let work = ToleranceWork {
            template: v2::EvaluateTolerancesRequest {
                tolerances: tolerances_to_wire(tolerances),
                ..template.clone()
            },
        };
        let job = Arc::new(Mutex::new(JobRun::<ToleranceWork>::new(
            vec![0; tolerances.len()],
            shape.reduction,
            None,
        )));
        let mut reporting = Reporting::new(&|_| {}, end - first);
        self.run_job_round(&job, work, (first, end), shape, &mut reporting)
            .await?;
        close_round(&mut lock(&job))?;
        let trials = end - first;
        let qualities = into_run(job)?
            .fold
            .into_iter()
            .map(|successes| SuccessRate { successes, trials })
            .collect();
        Ok((qualities, reporting.workers.into_values().collect()))
    }
}

/// A [`QualityEstimator`] whose every batch is a round on the workers of its own scheduler,
/// run on `runtime` (so it must be called from outside the runtime, as a search is).
pub struct ClusterEstimator {
    scheduler: Scheduler,
    runtime: tokio::runtime::Handle,
    /// Every request but for its tolerances and range.
    template: v2::EvaluateTolerancesRequest,
    shape: JobShape,
    /// Each worker's share over every round so far.
    workers: Mutex<BTreeMap<String, WorkerReport>>,
}

impl ClusterEstimator {
    /// Estimates of `job`'s grasp on the workers of `cluster` (`reduction` sync or backup),
    /// each index drawn up to `max_attempts` times.
    pub fn new(
        job: ToleranceJob<'_>,
        cluster: &ClusterConfig,
        reduction: Reduction,
        runtime: tokio::runtime::Handle,
    ) -> ClusterEstimator {
        ClusterEstimator {
            scheduler: Scheduler::new(cluster.clone()),
            runtime,
            template: v2::EvaluateTolerancesRequest {
                part: Some(part_to_wire(job.part)),
                parameters: Some(parameters_to_wire(job.config)),
                candidate_count: job.candidate_count as u64,
                grasp: job.grasp as u32,
                com_centroid: job.com_centroid,
                max_attempts: 0,
                tolerances: Vec::new(),
                first_index: 0,
                end_index: 0,
            },
            shape: JobShape::new(reduction, cluster.shard_size),
            workers: Mutex::default(),
        }
    }

    /// What each worker did over every estimate so far.
    pub fn workers(&self) -> Vec<WorkerReport> {
        self.workers
            .lock()
            .unwrap_or_else(|poisoned| poisoned.into_inner())
            .values()
            .cloned()
            .collect()
    }
}

/// The estimates asked for at once by a search that could stop at the first good move: a
/// round's fixed cost (a health check and a call per shard) is paid per batch, so a larger
/// batch than in-process pays.
const CLUSTER_BATCH: usize = 8;

impl QualityEstimator for ClusterEstimator {
    type Error = ClusterError;

    fn qualities(
        &self,
        tolerances: &[Tolerances],
        indices: std::ops::Range<u64>,
        max_attempts: u32,
    ) -> Result<Vec<SuccessRate>, ClusterError> {
        if indices.is_empty() || tolerances.is_empty() {
            return Ok(vec![SuccessRate::default(); tolerances.len()]);
        }
        let template = v2::EvaluateTolerancesRequest {
            max_attempts,
            ..self.template.clone()
        };
        let (qualities, workers) = self.runtime.block_on(self.scheduler.estimate_tolerances(
            &template,
            tolerances,
            (indices.start, indices.end),
            self.shape,
        ))?;
        let mut known = self
            .workers
            .lock()
            .unwrap_or_else(|poisoned| poisoned.into_inner());
        for report in workers {
            known
                .entry(report.address.clone())
                .or_insert_with(|| WorkerReport {
                    address: report.address.clone(),
                    ..WorkerReport::default()
                })
                .add(&report);
        }
        Ok(qualities)
    }

    fn batch(&self) -> usize {
        CLUSTER_BATCH
    }
}
