//! Running jobs through workers.
//!
//! A [`Scheduler`] owns a [`pool::WorkerPool`] (connections and call slots, shared by every
//! job it runs) and drives each job's core [`Planner`] round by round:
//!
//! ```text
//!  Planner::next_round ──► pool.first_healthy ──► RoundState (round/)
//!        ▲                                           │ take / complete / fail
//!        │                          one dispatch loop per worker (dispatch.rs):
//!  Planner::end_round ◄── round over ◄──── slot ─► call ─► fold the finished prefix
//! ```
//!
//! The same rounds run simulation jobs ([`Scheduler::simulate`], `simulation.rs`): what a
//! shard is (how it is asked of a worker, checked and folded) is a [`work::ShardWork`], the
//! model's `PlanWork` or the physics' `SimulationWork`; the state machine (`round/`) and the
//! dispatch loops (`dispatch.rs`) are the same for both.
//!
//! How a scheduler reaches its workers is a [`ClusterConfig`], resolved once from the optional
//! [`ClusterSettings`] (`settings.rs`: the defaults and checks every program shares).
//!
//! - Shards are created lazily and folded in index order as soon as the finished prefix grows
//!   (in any order, up to the first K, for async), so a job's memory is bounded by the shards
//!   in flight, not by N; the result is bit-identical to the in-process run whatever the shard
//!   size or the number of workers.
//! - Busy workers (RESOURCE_EXHAUSTED) are back-pressure: the shard is queued again without
//!   using an attempt. Other failures (connection lost, deadline, refusal, malformed or
//!   wrong-sized answer) use an attempt and retry on another worker.
//! - A worker failing several shards in a row is health-checked with back-off and takes work
//!   again once it serves; workers that appear while a round runs (new DNS answers, listed
//!   workers that were down) join it once healthy.
//! - A synchronous result is never produced with a shard missing: if no worker becomes healthy
//!   in time the job fails naming the workers and why; if a shard runs out of attempts, or no
//!   worker is healthy for the patience, it fails naming the shards.

mod dispatch;
mod journal;
mod pool;
mod round;
mod settings;
mod simulation;
mod tolerance;
mod work;

use std::collections::{BTreeMap, BTreeSet};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use grasp_core::part::Part;
pub use grasp_core::plan::Reduction;
use grasp_core::plan::{PlanConfig, PlanOutputs, PlanResult, Planner, Progress};
use grasp_proto::convert::v2::{parameters_to_wire, part_to_wire};
use grasp_proto::v2;
use tokio::sync::{Notify, watch};
use tokio::task::JoinSet;
use tokio_util::sync::CancellationToken;

use crate::metrics::{CoordinatorMetrics, QueueShare};
use dispatch::{JobRun, RoundShared, dispatch};
pub use journal::{ShardJournal, ShardWriter};
pub use pool::{CHOSEN_DNS_WORKERS, WorkerHealth, WorkerSource, WorkerStatus};
use pool::{PooledWorker, WorkerPool};
pub use round::MissingShards;
use round::{RoundConfig, RoundState};
pub use settings::{
    CHOSEN_SHARD_UNITS, CHOSEN_SHARDS_PER_WORKER, ClusterSettings, DEFAULT_MAX_MESSAGE_BYTES,
    DEFAULT_RESOLVE_TIMEOUT_SECS, DEFAULT_SHARD_DEADLINE_SECS, DEFAULT_WORKER_SLOTS,
    InvalidCluster, check_shard_size_setting, chosen_shard_rows, read_ca,
};
pub use simulation::{
    PhysicsOutcome, SimulationOutcome, SimulationRequest, plan_by_physics_on_cluster,
    simulate_on_cluster,
};
pub use tolerance::{ClusterEstimator, ToleranceJob};
use work::{PlanFold, PlanWork, ShardWork};

/// How a scheduler reaches its workers and treats their failures.
#[derive(Debug, Clone)]
pub struct ClusterConfig {
    /// Where the workers are.
    pub workers: WorkerSource,
    /// Perturbation indices per shard (a job may ask for its own); `None`: chosen for each
    /// round from its work and the workers ([`chosen_shard_rows`]).
    pub shard_size: Option<u64>,
    /// A shard not answered within this is abandoned and retried elsewhere.
    pub shard_deadline: Duration,
    /// Attempts per shard before the job fails (busy answers do not count).
    pub max_attempts: u32,
    /// A worker that fails this many shards in a row is health-checked until it serves again.
    pub max_consecutive_failures: u32,
    /// Calls in flight to one worker at once, over all jobs; the worker's own
    /// `--max-concurrent-shards` should be at least this.
    pub slots_per_worker: usize,
    pub token: Option<String>,
    pub max_message_bytes: usize,
    /// How long a round waits for its first healthy worker (a name that resolves to nothing
    /// yet, workers not listening or not serving yet), and how long a running round waits
    /// with no healthy worker before it fails.
    pub resolve_patience: Duration,
    /// Talk TLS to the workers.
    pub tls: Option<grasp_proto::serve::ClientTls>,
}

impl Default for ClusterConfig {
    fn default() -> Self {
        ClusterConfig {
            workers: WorkerSource::List(Vec::new()),
            shard_size: None,
            shard_deadline: Duration::from_secs_f64(DEFAULT_SHARD_DEADLINE_SECS),
            max_attempts: grasp_proto::limits::DEFAULT_SHARD_ATTEMPTS,
            max_consecutive_failures: 3,
            slots_per_worker: DEFAULT_WORKER_SLOTS,
            token: None,
            max_message_bytes: DEFAULT_MAX_MESSAGE_BYTES,
            resolve_patience: Duration::from_secs_f64(DEFAULT_RESOLVE_TIMEOUT_SECS),
            tls: None,
        }
    }
}

/// How often a running round looks for workers that were not in it, and checks that some
/// worker is still healthy.
const POOL_REFRESH: Duration = Duration::from_secs(1);

/// Shards a synchronous round may run ahead of its first unfinished one, per worker (at
/// least [`MIN_WINDOW`]), and the bytes of finished answers that may wait for a straggler.
const WINDOW_PER_WORKER: usize = 8;
const MIN_WINDOW: usize = 16;
const WINDOW_BYTES: u64 = 256 * 1024 * 1024;

/// What each worker did in a job.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct WorkerReport {
    pub address: String,
    /// Shards whose answer from this worker was used.
    pub shards: u64,
    pub failures: u64,
    /// Copies abandoned because another copy answered first or the round finished.
    pub cancelled: u64,
    /// Calls the worker refused as busy (RESOURCE_EXHAUSTED), retried without using an attempt.
    pub busy: u64,
    /// Times the worker failed repeatedly and was health-checked until it served again.
    pub down: u64,
    /// The job ended while the worker was down.
    pub gave_up: bool,
}

impl WorkerReport {
    fn add(&mut self, other: &WorkerReport) {
        self.shards += other.shards;
        self.failures += other.failures;
        self.cancelled += other.cancelled;
        self.busy += other.busy;
        self.down += other.down;
        self.gave_up = other.gave_up;
    }
}

/// Why a distributed job failed.
#[derive(Debug, thiserror::Error)]
pub enum ClusterError {
    #[error(transparent)]
    Plan(#[from] grasp_core::plan::PlanError),
    #[error("no workers given")]
    NoWorkers,
    #[error("worker name {name} does not resolve: {reason}")]
    Unresolved { name: String, reason: String },
    #[error("no worker became healthy within {waited:?}: {details}")]
    NoHealthyWorker { waited: Duration, details: String },
    #[error("invalid worker address {address:?}: {reason}")]
    BadAddress { address: String, reason: String },
    #[error("the job cannot finish: shards {missing} failed ({last_error})")]
    ShardsFailed {
        missing: MissingShards,
        last_error: String,
    },
    #[error("internal error: {0}")]
    Internal(String),
    /// The job store could not record a finished shard.
    #[error("{0}")]
    Store(String),
}

/// What happened in an asynchronous round.
#[derive(Debug, Clone, PartialEq)]
pub struct AsyncReport {
    /// The index ranges used, in the order they finished.
    pub used: Vec<(u64, u64)>,
    /// Pearson correlation between a used shard's runtime and its success rate (the paper's
    /// worry that early finishers bias Q); `None` with fewer than 3 shards or no variation.
    pub runtime_success_correlation: Option<f64>,
}

/// How one job is spread: its reduction and its shard size.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct JobShape {
    pub reduction: Reduction,
    /// Rows per shard; `None`: chosen for each round ([`chosen_shard_rows`]).
    pub shard_size: Option<u64>,
    /// The most rows a chosen shard holds (see [`JobShape::bounded`]).
    most_rows: u64,
}

impl JobShape {
    /// A job's shape: its reduction and the shard size it asks for, if any. An asynchronous
    /// reduction waits for its first K shards, so its shards are always of a known size (the
    /// default where none is asked for); the others' results do not depend on the cut, and
    /// theirs is chosen for each round from its work when none is asked for.
    pub fn new(reduction: Reduction, shard_size: Option<u64>) -> JobShape {
        let shard_size = match reduction {
            Reduction::Async { .. } => {
                Some(shard_size.unwrap_or(grasp_proto::limits::DEFAULT_SHARD_SIZE))
            }
            _ => shard_size,
        };
        JobShape {
            reduction,
            shard_size,
            most_rows: u64::MAX,
        }
    }

    /// The shape with shards of at most `most_rows` rows: a larger asked size is cut into
    /// equal parts, and an asynchronous round waits for as many times more shards, so it uses
    /// about the perturbations it asked for. (Sync and backup results do not depend on the
    /// cut; an asynchronous one records what it used.) A chosen size is chosen below it.
    pub fn bounded(self, most_rows: u64) -> JobShape {
        let most_rows = most_rows.max(1);
        let Some(size) = self.shard_size else {
            return JobShape {
                most_rows: self.most_rows.min(most_rows),
                ..self
            };
        };
        let split = size.div_ceil(most_rows).max(1);
        JobShape {
            shard_size: Some(size.div_ceil(split).max(1)),
            reduction: match self.reduction {
                Reduction::Async { shards } => Reduction::Async {
                    shards: shards.saturating_mul(usize::try_from(split).unwrap_or(usize::MAX)),
                },
                other => other,
            },
            most_rows: self.most_rows.min(most_rows),
        }
    }

    /// Rows per shard in a round of `rows` rows, each costing `row_units` evaluation units,
    /// over `workers` workers: the asked size, or the chosen one.
    pub fn rows_per_shard(&self, rows: u64, row_units: u64, workers: usize) -> u64 {
        self.shard_size
            .unwrap_or_else(|| chosen_shard_rows(rows, row_units, workers).min(self.most_rows))
            .max(1)
    }
}

/// What a finished distributed job produced.
#[derive(Debug)]
pub struct ClusterOutcome {
    pub result: PlanResult,
    pub workers: Vec<WorkerReport>,
    pub async_report: Option<AsyncReport>,
    /// The most rows per shard of its rounds (asked for, or chosen).
    pub shard_size: u64,
}

/// Runs jobs through a pool of workers; jobs run at the same time share the workers' slots.
#[derive(Debug)]
pub struct Scheduler {
    pool: WorkerPool,
    draining: Drain,
    metrics: Arc<CoordinatorMetrics>,
}

/// A scheduler being drained: no shard is handed out any more, the ones in flight finish.
#[derive(Debug, Clone, Default)]
pub(crate) struct Drain {
    /// Cancelled once draining begins.
    pub(crate) begun: CancellationToken,
    /// Shards in flight on workers, over all jobs.
    pub(crate) in_flight: Arc<std::sync::atomic::AtomicUsize>,
    /// Notified whenever a shard in flight ends.
    pub(crate) landed: Arc<Notify>,
}

impl Scheduler {
    pub fn new(config: ClusterConfig) -> Scheduler {
        Scheduler {
            pool: WorkerPool::new(config),
            draining: Drain::default(),
            metrics: Arc::default(),
        }
    }

    /// What the scheduler counts (its jobs' shards, retries, evaluations, ...).
    pub fn metrics(&self) -> &Arc<CoordinatorMetrics> {
        &self.metrics
    }

    /// The workers the scheduler knows and their last health (those it has not called yet
    /// are not listed).
    pub fn workers(&self) -> Vec<WorkerStatus> {
        self.pool.statuses()
    }

    /// Check every worker the source names now, updating their health (for the metrics and
    /// the job page when no job is running to notice).
    pub async fn check_workers(&self) {
        let Ok(workers) = self.pool.current().await else {
            return;
        };
        let mut checks = JoinSet::new();
        for worker in workers {
            checks.spawn(async move { worker.check_health().await });
        }
        while checks.join_next().await.is_some() {}
    }

    /// Stop handing out shards, and wait (up to `grace`) until every shard in flight has
    /// answered and been recorded: the jobs stay where they are, to be resumed by the next
    /// coordinator on the same store. Whether every shard landed in time.
    pub async fn drain(&self, grace: Duration) -> bool {
        use std::sync::atomic::Ordering;
        let drain = &self.draining;
        drain.begun.cancel();
        let deadline = tokio::time::Instant::now() + grace;
        loop {
            let landed = drain.landed.notified();
            if drain.in_flight.load(Ordering::SeqCst) == 0 {
                return true;
            }
            if tokio::time::timeout_at(deadline, landed).await.is_err() {
                return false;
            }
        }
    }

    pub fn config(&self) -> &ClusterConfig {
        self.pool.config()
    }

    /// Run one planning job; `progress` is called whenever a shard finishes.
    pub async fn plan(
        &self,
        part: &Part,
        config: &PlanConfig,
        outputs: PlanOutputs,
        shape: JobShape,
        progress: &(dyn Fn(Progress) + Sync),
        journal: Option<Arc<ShardJournal>>,
    ) -> Result<ClusterOutcome, ClusterError> {
        let planner = Planner::new(part, config, outputs)?;
        // Every shard request of the job, but for its active grasps and index range.
        let template = v2::EvaluateShardRequest {
            part: Some(part_to_wire(part)),
            parameters: Some(parameters_to_wire(config)),
            candidate_count: planner.context().candidates.grasps.len() as u64,
            active: Vec::new(),
            first_index: 0,
            end_index: 0,
        };
        let fold = PlanFold {
            planner,
            samples: Vec::new(),
        };
        let job = Arc::new(Mutex::new(JobRun::<PlanWork>::new(
            fold,
            shape.reduction,
            journal,
        )));
        let mut reporting = Reporting::new(progress, config.perturbations());
        let mut async_report = None;
        loop {
            let Some(work) = lock(&job).fold.planner.next_round() else {
                break;
            };
            let work_of_round = PlanWork {
                template: v2::EvaluateShardRequest {
                    active: work.active.iter().map(|&a| a as u32).collect(),
                    ..template.clone()
                },
            };
            let range = (work.first, work.end);
            // Bounded shards: no job holds a worker slot for long, so jobs take turns.
            let most_rows = grasp_proto::limits::plan_shard_rows(
                work.active.len(),
                config.sampler.max_attempts,
                part.vertices().len(),
            );
            let round_shape = shape.bounded(most_rows);
            self.run_job_round(&job, work_of_round, range, round_shape, &mut reporting)
                .await?;
            let mut run = lock(&job);
            let used = close_round(&mut run)?;
            run.fold.planner.end_round()?;
            if let Reduction::Async { .. } = shape.reduction {
                async_report = Some(AsyncReport {
                    used,
                    runtime_success_correlation: pearson(&run.fold.samples),
                });
            }
        }
        let run = into_run(job)?;
        if run.replayed > 0 {
            tracing::info!(shards = run.replayed, "resumed shards from the job store");
        }
        Ok(ClusterOutcome {
            result: run.fold.planner.finish(part),
            workers: reporting.workers.into_values().collect(),
            async_report,
            shard_size: reporting.largest_shard,
        })
    }

    /// Run one round of `job` over `range` with `work`: the pool as it is now (a name may
    /// resolve to more or fewer workers than last round, a worker that was down may be back),
    /// one dispatch loop per worker.
    async fn run_job_round<W: ShardWork>(
        &self,
        job: &Arc<Mutex<JobRun<W>>>,
        work: W,
        (first, end): (u64, u64),
        shape: JobShape,
        reporting: &mut Reporting<'_>,
    ) -> Result<(), ClusterError> {
        let (healthy, waiting) = self.pool.first_healthy().await?;
        let workers = healthy.len() + waiting.len();
        let grasps = work.grasps();
        let planned = self.config().workers.planned_count();
        let shard_size = shape.rows_per_shard(end - first, work.row_units(), planned);
        reporting.largest_shard = reporting.largest_shard.max(shard_size);
        {
            let mut run = lock(job);
            let config = self.round_config(shape, workers, grasps, shard_size);
            run.round = RoundState::new(first, end, config);
            run.round_number += 1;
        }
        let round = Arc::new(self.round_shared(job, work, &reporting.sender));
        self.run_round(&round, healthy, waiting, reporting).await;
        Ok(())
    }

    /// What every dispatch loop of one round shares.
    fn round_shared<W: ShardWork>(
        &self,
        job: &Arc<Mutex<JobRun<W>>>,
        work: W,
        progress: &watch::Sender<u64>,
    ) -> RoundShared<W> {
        RoundShared {
            work,
            job: job.clone(),
            shard_deadline: self.config().shard_deadline,
            max_consecutive_failures: self.config().max_consecutive_failures.max(1),
            changed: Notify::new(),
            ended: CancellationToken::new(),
            progress: progress.clone(),
            draining: self.draining.clone(),
            metrics: self.metrics.clone(),
            queue: QueueShare::new(self.metrics.queue_depth.clone()),
            job_id: lock(job)
                .journal
                .as_ref()
                .map_or_else(|| Arc::from("local"), |journal| Arc::from(journal.job_id())),
        }
    }

    /// The most bytes of finished answers one round of a job may hold while it waits for a
    /// straggler (its window of shards of `shard_size` rows), with the workers known now.
    pub fn held_answer_bytes(&self, shape: JobShape, grasps: usize, shard_size: u64) -> u64 {
        let config = self.round_config(shape, self.pool.known(), grasps, shard_size);
        config.window as u64 * config.shard_size * grasps.div_ceil(8) as u64
    }

    fn round_config(
        &self,
        shape: JobShape,
        workers: usize,
        active: usize,
        shard_size: u64,
    ) -> RoundConfig {
        let shard_size = shard_size.max(1);
        let answer_bytes = (shard_size * active.div_ceil(8) as u64).max(1);
        let by_bytes = (WINDOW_BYTES / answer_bytes) as usize;
        let window = (WINDOW_PER_WORKER * workers)
            .max(MIN_WINDOW)
            .min(by_bytes)
            .max(workers + 1);
        RoundConfig {
            shard_size,
            reduction: shape.reduction,
            max_attempts: self.config().max_attempts,
            window,
        }
    }

    /// Run the dispatch loops of one round until every one has ended: refresh the pool every
    /// second (new workers join), publish progress as shards finish, and give the round up
    /// when no worker has been healthy for the patience.
    async fn run_round<W: ShardWork>(
        &self,
        round: &Arc<RoundShared<W>>,
        healthy: Vec<Arc<PooledWorker>>,
        waiting: Vec<Arc<PooledWorker>>,
        reporting: &mut Reporting<'_>,
    ) {
        let mut tasks = JoinSet::new();
        let mut in_round = BTreeSet::new();
        for worker in healthy {
            let id = round.lock().round.join();
            in_round.insert(worker.address.clone());
            tasks.spawn(dispatch(round.clone(), worker, Some(id)));
        }
        for worker in waiting {
            in_round.insert(worker.address.clone());
            tasks.spawn(dispatch(round.clone(), worker, None));
        }
        let mut refresh =
            tokio::time::interval_at(tokio::time::Instant::now() + POOL_REFRESH, POOL_REFRESH);
        let mut none_healthy_since: Option<Instant> = None;
        loop {
            tokio::select! {
                joined = tasks.join_next() => match joined {
                    None => break,
                    Some(Ok(report)) => {
                        if report.shards + report.failures + report.cancelled + report.busy > 0
                            || report.gave_up
                        {
                            reporting
                                .workers
                                .entry(report.address.clone())
                                .or_insert_with(|| WorkerReport {
                                    address: report.address.clone(),
                                    ..WorkerReport::default()
                                })
                                .add(&report);
                        }
                    }
                    Some(Err(error)) => tracing::error!(%error, "a dispatch loop failed"),
                },
                Ok(()) = reporting.sink.receiver.changed() => reporting.sink.publish(),
                _ = refresh.tick() => {
                    if round.ended.is_cancelled() {
                        continue;
                    }
                    let live = round.lock().round.live_workers();
                    if live > 0 {
                        none_healthy_since = None;
                    } else {
                        let since = *none_healthy_since.get_or_insert_with(Instant::now);
                        let patience = self.config().resolve_patience;
                        if since.elapsed() >= patience {
                            let mut run = round.lock();
                            run.round.abandon(format!(
                                "every worker is gone: none was healthy for {patience:?}"
                            ));
                            round.ended.cancel();
                            round.changed.notify_waiters();
                            continue;
                        }
                    }
                    // Workers that appeared since the round began join it once healthy.
                    let Ok(current) = self.pool.current().await else {
                        continue;
                    };
                    for worker in current {
                        if in_round.insert(worker.address.clone()) {
                            tasks.spawn(dispatch(round.clone(), worker, None));
                        }
                    }
                }
            }
        }
        // The last shard's progress, if the loop ended before it was read.
        reporting.sink.publish();
    }
}

/// What a job reports while it runs: progress (published by the dispatch loops through
/// `sender`, handed to the caller from the job's own task by `sink`) and each worker's share.
struct Reporting<'a> {
    sender: watch::Sender<u64>,
    sink: ProgressSink<'a>,
    workers: BTreeMap<String, WorkerReport>,
    /// The most rows per shard of the job's rounds so far.
    largest_shard: u64,
}

impl<'a> Reporting<'a> {
    fn new(report: &'a (dyn Fn(Progress) + Sync), total: u64) -> Reporting<'a> {
        let (sender, receiver) = watch::channel(0u64);
        Reporting {
            sender,
            sink: ProgressSink {
                receiver,
                report,
                total,
            },
            workers: BTreeMap::new(),
            largest_shard: 0,
        }
    }
}

/// Where a job's progress goes: the rows finished so far, published by the dispatch loops,
/// handed to the caller's callback from the job's own task.
struct ProgressSink<'a> {
    receiver: watch::Receiver<u64>,
    report: &'a (dyn Fn(Progress) + Sync),
    total: u64,
}

impl ProgressSink<'_> {
    fn publish(&mut self) {
        let evaluated = *self.receiver.borrow_and_update();
        (self.report)(Progress {
            evaluated,
            total: self.total,
        });
    }
}

/// After a round's loops have ended: the error that ended it, if one did; else the index ranges
/// it used (the caller closes the round in its fold: elimination for a plan's next round).
fn close_round<W: ShardWork>(run: &mut JobRun<W>) -> Result<Vec<(u64, u64)>, ClusterError> {
    if let Some(error) = run.store_error.take() {
        return Err(ClusterError::Store(error));
    }
    if let Some(error) = run.fold_error.take() {
        return Err(ClusterError::Internal(error));
    }
    if let Some(last_error) = run.round.error() {
        return Err(ClusterError::ShardsFailed {
            missing: run.round.missing(),
            last_error,
        });
    }
    if !run.round.finished() {
        return Err(ClusterError::Internal(
            "a round ended with work missing".to_owned(),
        ));
    }
    tracing::debug!(backups = run.round.backups(), "round done");
    run.rows_before += run.round.rows_completed();
    Ok(run.round.used().to_vec())
}

/// The job's state once every dispatch loop has let go of it.
fn into_run<W: ShardWork>(job: Arc<Mutex<JobRun<W>>>) -> Result<JobRun<W>, ClusterError> {
    Ok(Arc::into_inner(job)
        .ok_or_else(|| ClusterError::Internal("a dispatch loop outlived its job".to_owned()))?
        .into_inner()
        .unwrap_or_else(|poisoned| poisoned.into_inner()))
}

/// Run a planning job through the workers in `cluster`, with a scheduler of its own.
pub async fn plan_on_cluster(
    part: &Part,
    config: &PlanConfig,
    outputs: PlanOutputs,
    cluster: &ClusterConfig,
    reduction: Reduction,
    progress: &(dyn Fn(Progress) + Sync),
) -> Result<ClusterOutcome, ClusterError> {
    let shape = JobShape::new(reduction, cluster.shard_size);
    Scheduler::new(cluster.clone())
        .plan(part, config, outputs, shape, progress, None)
        .await
}

fn lock<W: ShardWork>(job: &Mutex<JobRun<W>>) -> std::sync::MutexGuard<'_, JobRun<W>> {
    job.lock().unwrap_or_else(|poisoned| poisoned.into_inner())
}

/// Pearson correlation of `(x, y)` samples.
fn pearson(samples: &[(f64, f64)]) -> Option<f64> {
    if samples.len() < 3 {
        return None;
    }
    let n = samples.len() as f64;
    let (mx, my) = samples
        .iter()
        .fold((0.0, 0.0), |(a, b), &(x, y)| (a + x / n, b + y / n));
    let (mut sxy, mut sxx, mut syy) = (0.0, 0.0, 0.0);
    for &(x, y) in samples {
        sxy += (x - mx) * (y - my);
        sxx += (x - mx) * (x - mx);
        syy += (y - my) * (y - my);
    }
    (sxx > 0.0 && syy > 0.0).then(|| sxy / (sxx * syy).sqrt())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_job_shape_chooses_its_size_unless_asked_or_async() {
        let sync = JobShape::new(Reduction::Sync, None);
        assert_eq!(sync.shard_size, None);
        assert_eq!(sync.rows_per_shard(40_000, 170, 4), 412);
        // The work bound caps a chosen size too.
        assert_eq!(sync.bounded(100).rows_per_shard(40_000, 170, 4), 100);
        assert_eq!(
            sync.bounded(100)
                .bounded(1_000)
                .rows_per_shard(40_000, 170, 4),
            100
        );
        // An asked size stands, cut into equal parts by the bound.
        let asked = JobShape::new(Reduction::Backup, Some(30));
        assert_eq!(asked.rows_per_shard(40_000, 170, 4), 30);
        assert_eq!(asked.bounded(20).rows_per_shard(40_000, 170, 4), 15);
        // Async waits for its first K shards: of the default size where none is asked for.
        let first = JobShape::new(Reduction::Async { shards: 3 }, None);
        assert_eq!(
            first.shard_size,
            Some(grasp_proto::limits::DEFAULT_SHARD_SIZE)
        );
        let split = first.bounded(10);
        assert_eq!(split.shard_size, Some(9));
        assert_eq!(split.reduction, Reduction::Async { shards: 9 });
    }
}
