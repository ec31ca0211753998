//! `grasp coordinator`: the Coordinator gRPC service that clients (robots, the CLI, the Python
//! package, programs in other languages) call: submit a plan or a simulation and follow its
//! progress to the result, get a job, stream a plan's success matrix, cancel a job. Jobs run
//! through one shared [`Scheduler`], so concurrent jobs share the workers' slots in turn.
//!
//! Two API versions over one job table: [`v2`] (`grasp.v2.Coordinator`, what the project's
//! clients speak) and [`v1`] (`grasp.v1.Coordinator`, kept for existing clients). Each is a
//! thin adapter: it converts its request into a [`JobSpec`] or a simulation spec, and renders
//! the job's [`JobState`] into its own messages. Nothing about a job depends on the version it
//! was submitted with.
//!
//! ```text
//!   submit ──admit──▶ Queued ──task starts──▶ Running ──scheduler done──▶ Done(Finished)
//!                       │                       │     ──job failed─────▶ Failed(JobFailure)
//!                       └───────────────────────┴─────CancelJob────────▶ Cancelled
//! ```
//!
//! Admission: every job is checked before any work is done. A job whose own memory estimate
//! exceeds [`ServiceLimits::max_job_bytes`], or whose result could not be sent in one message,
//! is refused with INVALID_ARGUMENT; one that does not fit beside the jobs already held
//! ([`ServiceLimits::max_jobs`], [`ServiceLimits::max_total_bytes`], after dropping the oldest
//! finished results) with RESOURCE_EXHAUSTED. Either way the message names the limit.
//!
//! Progress: the job task publishes the latest state on a `watch` channel at every finished
//! shard; each submit stream forwards it at most every [`PROGRESS_INTERVAL`] (a slow client
//! only sees fewer, newer events) and always ends with the final progress and the result or
//! error; GetJob reads the same state at any time.
//!
//! The job store ([`crate::store`]) keeps every job: written at admission with its resolved
//! request (`record.rs`), each finished shard recorded before it counts (the scheduler's
//! journal), the ending written before any client sees it. A submit first looks for the job
//! it should follow: its request id's (here or in the store), else, unless it bypasses the
//! cache, the same job running here or done in the store. GetJob and WatchJob read an ended
//! job from the store when it is not in memory.
//!
//! A server is [`run`]`(listener, config, shutdown)`: testable on `127.0.0.1:0`. It first
//! resumes the store's unfinished jobs. When `shutdown` completes it refuses new jobs
//! (UNAVAILABLE), lets the shards in flight land for the grace, ends the open streams
//! (UNAVAILABLE) and returns; the jobs still running are dropped with the runtime and stay in
//! the store, resumed by the next coordinator on it.

mod admission;
mod record;
mod simulation;
mod stream;
mod v1;
mod v2;

use std::future::Future;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use grasp_core::part::Part;
use grasp_core::plan::{PlanConfig, PlanOutputs, Progress, SuccessMatrix};
use grasp_proto::auth::RequireToken;
use grasp_proto::convert::InvalidMessage;
use grasp_proto::v2 as wire;
use prost::Message;
use tokio::net::TcpListener;
use tokio::sync::{mpsc, watch};
use tokio_stream::wrappers::ReceiverStream;
use tokio_util::sync::CancellationToken;
use tonic::Status;

use crate::metrics::HealthLabels;
use crate::render::whisker::whisker;
use crate::report::{Distributed, result_file};
use crate::scheduler::{
    ClusterConfig, ClusterError, ClusterOutcome, JobShape, Scheduler, ShardJournal, ShardWriter,
    WorkerHealth,
};
use crate::store::{
    JobFilter, JobRecord, JobSummary, NewJob, Store, StoreError, StoredShard, now_ms,
};
pub use record::part_hash;
use record::{Resumable, Stored};

pub(crate) use admission::RequestKey;
use admission::{Job, JobTable, RESULT_BYTES_FIXED, RESULT_BYTES_PER_GRASP, size};
pub use admission::{MAX_REQUEST_ID_BYTES, ServiceLimits};
pub use stream::PROGRESS_INTERVAL;
use stream::{Render, forward};

/// Where a job is, with what it has there: a finished job has its result and no error, a
/// failed one its error and no result, and every state its latest progress.
#[derive(Debug, Clone)]
pub(crate) enum JobState {
    /// Admitted; its task has not started.
    Queued {
        total: u64,
    },
    Running {
        progress: Progress,
    },
    Done {
        result: Arc<Finished>,
        progress: Progress,
    },
    Failed {
        error: JobFailure,
        progress: Progress,
    },
    Cancelled {
        progress: Progress,
    },
}

impl JobState {
    /// The latest progress (a queued job's is none of its total).
    pub(crate) fn progress(&self) -> Progress {
        match self {
            JobState::Queued { total } => Progress {
                evaluated: 0,
                total: *total,
            },
            JobState::Running { progress }
            | JobState::Done { progress, .. }
            | JobState::Failed { progress, .. }
            | JobState::Cancelled { progress } => *progress,
        }
    }

    /// Whether the job has ended: nothing about it changes any more.
    pub(crate) fn is_over(&self) -> bool {
        matches!(
            self,
            JobState::Done { .. } | JobState::Failed { .. } | JobState::Cancelled { .. }
        )
    }

    /// A finished job's result.
    pub(crate) fn result(&self) -> Option<&Arc<Finished>> {
        match self {
            JobState::Done { result, .. } => Some(result),
            _ => None,
        }
    }

    /// Why an ended job has no result: its failure, or its cancellation.
    pub(crate) fn failure(&self) -> Option<JobFailure> {
        match self {
            JobState::Failed { error, .. } => Some(error.clone()),
            JobState::Cancelled { .. } => Some(JobFailure::cancelled()),
            _ => None,
        }
    }

    /// The job's task reports `progress` (a job that has ended stays as it ended).
    fn advance(&mut self, progress: Progress) {
        if !self.is_over() {
            *self = JobState::Running { progress };
        }
    }

    /// The job's task ended with `ended`, unless a cancellation got there first.
    fn end(&mut self, ended: Result<Arc<Finished>, JobFailure>) {
        if self.is_over() {
            return;
        }
        let progress = self.progress();
        *self = match ended {
            Ok(result) => JobState::Done { result, progress },
            Err(error) => JobState::Failed { error, progress },
        };
    }

    /// Cancel the job: `false` if it had already ended.
    fn cancel(&mut self) -> bool {
        if self.is_over() {
            return false;
        }
        *self = JobState::Cancelled {
            progress: self.progress(),
        };
        true
    }
}

/// Why a job did not finish: a code the client can act on, the message, and for failed
/// shards which ones.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct JobFailure {
    pub(crate) code: FailureCode,
    pub(crate) message: String,
    /// Index ranges that did not finish (at most [`LISTED_SHARDS`]) and how many more.
    pub(crate) shards: Vec<(u64, u64)>,
    pub(crate) unlisted_shards: u64,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum FailureCode {
    Cancelled,
    NoWorkers,
    ShardsFailed,
    ResultTooLarge,
    Internal,
    /// The job store could not record the job's work.
    Store,
}

impl JobFailure {
    fn new(code: FailureCode, message: impl Into<String>) -> JobFailure {
        JobFailure {
            code,
            message: message.into(),
            shards: Vec::new(),
            unlisted_shards: 0,
        }
    }

    fn cancelled() -> JobFailure {
        JobFailure::new(FailureCode::Cancelled, "cancelled")
    }

    fn from_cluster(error: &ClusterError) -> JobFailure {
        let code = match error {
            ClusterError::NoWorkers
            | ClusterError::Unresolved { .. }
            | ClusterError::NoHealthyWorker { .. }
            | ClusterError::BadAddress { .. } => FailureCode::NoWorkers,
            ClusterError::ShardsFailed { .. } => FailureCode::ShardsFailed,
            ClusterError::Plan(_) | ClusterError::Internal(_) => FailureCode::Internal,
            ClusterError::Store(_) => FailureCode::Store,
        };
        let mut failure = JobFailure::new(code, error.to_string());
        if let ClusterError::ShardsFailed { missing, .. } = error {
            failure.shards = missing.listed.clone();
            failure.unlisted_shards = missing.unlisted;
        }
        failure
    }
}

/// A finished plan, kept for every version's rendering.
#[derive(Debug)]
pub(crate) struct FinishedPlan {
    /// The typed result, without the text files.
    pub(crate) typed: wire::PlanResult,
    pub(crate) result_json: String,
    pub(crate) whisker_svg: String,
    /// Kept when the job asked for it (v2 `keep_matrix`, v1 `matrix`).
    pub(crate) matrix: Option<SuccessMatrix>,
}

impl FinishedPlan {
    /// The largest message its result can be sent in: the typed result with both files, and
    /// the matrix file when it rides along (v1).
    fn message_bytes(&self, matrix_in_result: bool) -> usize {
        let matrix = match (&self.matrix, matrix_in_result) {
            (Some(matrix), true) => matrix.bits.as_bytes().len() + 24,
            _ => 0,
        };
        self.typed.encoded_len() + self.result_json.len() + self.whisker_svg.len() + matrix + 64
    }
}

/// A finished simulation, kept for every version's rendering.
#[derive(Debug)]
pub(crate) struct FinishedSimulation {
    pub(crate) grasps: Vec<wire::SimulatedGrasp>,
    pub(crate) simulation_json: String,
    /// A single grasp's motion, still and animated.
    pub(crate) motion: Option<(String, String)>,
}

impl FinishedSimulation {
    /// The largest message its result can be sent in: the typed grasps, the file and the
    /// pictures.
    pub(crate) fn message_bytes(&self) -> usize {
        let grasps: usize = self.grasps.iter().map(Message::encoded_len).sum();
        let pictures = self
            .motion
            .as_ref()
            .map_or(0, |(still, animated)| still.len() + animated.len());
        grasps + self.simulation_json.len() + pictures + 64
    }
}

#[derive(Debug)]
pub(crate) enum Finished {
    Plan(Box<FinishedPlan>),
    Simulation(FinishedSimulation),
}

/// One job as the job page shows it: where it is, and (finished) its files.
#[derive(Debug, Clone, serde::Serialize)]
pub(crate) struct JobView {
    pub(crate) id: String,
    /// `queued`, `running`, `done`, `failed` or `cancelled`.
    pub(crate) state: &'static str,
    pub(crate) evaluated: u64,
    pub(crate) total: u64,
    /// Why a failed or cancelled job has no result.
    pub(crate) error: Option<String>,
    /// Which files it has: `result.json`, `whisker.svg`, `matrix`, `simulation.json`.
    pub(crate) files: Vec<&'static str>,
    #[serde(skip)]
    finished: Option<Arc<Finished>>,
}

impl JobView {
    fn of(id: &str, state: &JobState) -> JobView {
        let progress = state.progress();
        let name = match state {
            JobState::Queued { .. } => "queued",
            JobState::Running { .. } => "running",
            JobState::Done { .. } => "done",
            JobState::Failed { .. } => "failed",
            JobState::Cancelled { .. } => "cancelled",
        };
        let finished = state.result().cloned();
        let files = match finished.as_deref() {
            Some(Finished::Plan(plan)) if plan.matrix.is_some() => {
                vec!["result.json", "whisker.svg", "matrix"]
            }
            Some(Finished::Plan(_)) => vec!["result.json", "whisker.svg"],
            Some(Finished::Simulation(_)) => vec!["simulation.json"],
            None => Vec::new(),
        };
        JobView {
            id: id.to_owned(),
            state: name,
            evaluated: progress.evaluated,
            total: progress.total,
            error: state.failure().map(|failure| failure.message),
            files,
            finished,
        }
    }

    fn plan(&self) -> Option<&FinishedPlan> {
        match self.finished.as_deref()? {
            Finished::Plan(plan) => Some(plan),
            Finished::Simulation(_) => None,
        }
    }

    pub(crate) fn result_json(&self) -> Option<&str> {
        Some(&self.plan()?.result_json)
    }

    pub(crate) fn whisker_svg(&self) -> Option<&str> {
        Some(&self.plan()?.whisker_svg)
    }

    /// The success matrix file (as `grasp plan --out` writes it).
    pub(crate) fn matrix_file(&self) -> Option<Vec<u8>> {
        Some(crate::report::matrix_bytes(self.plan()?.matrix.as_ref()?))
    }

    pub(crate) fn simulation_json(&self) -> Option<&str> {
        match self.finished.as_deref()? {
            Finished::Simulation(simulation) => Some(&simulation.simulation_json),
            Finished::Plan(_) => None,
        }
    }
}

/// The Coordinator service, shared by both API versions.
#[derive(Clone)]
pub struct CoordinatorService {
    scheduler: Arc<Scheduler>,
    limits: ServiceLimits,
    jobs: Arc<Mutex<JobTable>>,
    store: Arc<Store>,
    /// Records every job's finished shards.
    writer: Arc<ShardWriter>,
    /// Cancelled when the coordinator begins to shut down: new jobs are refused.
    draining: CancellationToken,
    /// Cancelled when it stops serving: open streams end with UNAVAILABLE.
    stopping: CancellationToken,
}

/// What a submitted plan runs, in core types, whichever version submitted it.
pub(crate) struct JobSpec {
    pub(crate) part: Part,
    pub(crate) config: PlanConfig,
    pub(crate) shape: JobShape,
    /// Keep the success matrix with the result.
    pub(crate) keep_matrix: bool,
    /// The matrix file rides in the result message (v1).
    pub(crate) matrix_in_result: bool,
}

/// Shard size a job asked for (`None`: the coordinator's own), checked.
pub(crate) fn shard_size(
    asked: Option<u64>,
    cluster: &ClusterConfig,
) -> Result<Option<u64>, Status> {
    match asked {
        None | Some(0) => Ok(cluster.shard_size),
        Some(size) => grasp_proto::limits::check_shard_size(size)
            .map(Some)
            .map_err(|e| InvalidMessage::invalid("shard_size", format!("{size}: {e}")).to_status()),
    }
}

/// What a job asks of the table: its memory estimate, its perturbations, the client's
/// request key if it gave one, what the store keeps of it, and whether a stored result of
/// the same job may answer it.
pub(crate) struct Admission {
    pub bytes: u64,
    pub total: u64,
    pub request: Option<RequestKey>,
    pub stored: Stored,
    pub use_cache: bool,
}

/// What the table holds of a job beside its state.
struct Entry {
    bytes: u64,
    request: Option<RequestKey>,
    cache_key: String,
}

/// A job's work: given its state to publish progress on and its shard journal, it ends with
/// the result or the failure.
type JobTask<F> = Box<dyn FnOnce(watch::Sender<JobState>, Arc<ShardJournal>) -> F + Send>;

/// The message a refused or ended call gets while the coordinator shuts down.
const SHUTTING_DOWN: &str = "the coordinator is shutting down: submit again (with the same request_id to follow a job you started) once it is back";

fn store_status(error: StoreError) -> Status {
    Status::unavailable(error.to_string())
}

impl CoordinatorService {
    /// A service on `store` (on the current runtime); call [`CoordinatorService::resume`] to
    /// restart the jobs it holds.
    pub fn new(cluster: ClusterConfig, limits: ServiceLimits, store: Arc<Store>) -> Self {
        CoordinatorService {
            scheduler: Arc::new(Scheduler::new(cluster)),
            limits,
            jobs: Arc::new(Mutex::new(JobTable::default())),
            writer: ShardWriter::new(store.clone()),
            store,
            draining: CancellationToken::new(),
            stopping: CancellationToken::new(),
        }
    }

    pub(crate) fn cluster(&self) -> &ClusterConfig {
        self.scheduler.config()
    }

    /// The memory one job needs, and the size of its result message, estimated before any
    /// work: refused with INVALID_ARGUMENT when either exceeds its limit.
    fn estimate(&self, spec: &JobSpec) -> Result<u64, Status> {
        let JobSpec {
            part,
            config,
            shape,
            keep_matrix,
            matrix_in_result,
        } = spec;
        let grasps = grasp_core::candidates::generate_candidates(part, &config.candidates)
            .map_err(|e| Status::invalid_argument(e.to_string()))?
            .grasps
            .len() as u64;
        let n = config.perturbations();
        let matrix_file = if *matrix_in_result {
            n.saturating_mul(grasps.div_ceil(8)) + 24
        } else {
            0
        };
        let result_message = matrix_file + grasps * RESULT_BYTES_PER_GRASP + RESULT_BYTES_FIXED;
        let message_limit = self.cluster().max_message_bytes as u64;
        if result_message > message_limit {
            return Err(Status::invalid_argument(format!(
                "the result would be about {} ({n} perturbations x {grasps} grasps{}), more than the {} message limit (--max-message-bytes): ask for fewer perturbations{}",
                size(result_message),
                if *matrix_in_result {
                    " with the matrix"
                } else {
                    ""
                },
                size(message_limit),
                if *matrix_in_result {
                    " or no matrix"
                } else {
                    ""
                },
            )));
        }
        // The shards the scheduler will cut (bounded work each; the first round has every
        // grasp).
        let shape = shape.bounded(grasp_proto::limits::plan_shard_rows(
            grasps as usize,
            config.sampler.max_attempts,
            part.vertices().len(),
        ));
        // A chosen size grows with the round's rows: the whole job's bounds every round's.
        let row_units = grasp_proto::limits::plan_row_units(grasps as usize, part.vertices().len());
        let shard_size = shape.rows_per_shard(n, row_units, self.cluster().workers.planned_count());
        let answer_bytes = shard_size.saturating_mul(grasps.div_ceil(8)) + grasps * 96;
        if answer_bytes > message_limit {
            return Err(Status::invalid_argument(format!(
                "shard_size {shard_size}: a shard's answer on {grasps} grasps would exceed the {} message limit; use smaller shards",
                size(message_limit)
            )));
        }
        let matrix_in_memory = if *keep_matrix {
            u64::try_from(SuccessMatrix::bytes_for(n, grasps as usize)).unwrap_or(u64::MAX)
        } else {
            0
        };
        // The matrix while planning and as kept, the result (with its matrix file) as built
        // and as kept, and the finished answers a straggler may hold back.
        let bytes = matrix_in_memory
            .saturating_add(2 * result_message)
            .saturating_add(
                self.scheduler
                    .held_answer_bytes(shape, grasps as usize, shard_size),
            );
        if bytes > self.limits.max_job_bytes {
            return Err(Status::invalid_argument(format!(
                "the job needs about {}, more than the {} a job may hold (--max-job-memory): ask for fewer perturbations{}",
                size(bytes),
                size(self.limits.max_job_bytes),
                if *keep_matrix { " or no matrix" } else { "" },
            )));
        }
        Ok(bytes)
    }

    /// Admit a plan and start it; its events go out rendered by `R`.
    pub(crate) fn submit_plan<R: Render>(
        &self,
        spec: JobSpec,
        render: R,
        request: Option<RequestKey>,
        use_cache: bool,
    ) -> Result<ReceiverStream<Result<R::Event, Status>>, Status> {
        let admission = Admission {
            bytes: self.estimate(&spec)?,
            total: spec.config.perturbations(),
            request,
            stored: spec.stored(),
            use_cache,
        };
        self.start(render, admission, self.plan_task(spec))
    }

    /// The task of a plan.
    fn plan_task(
        &self,
        spec: JobSpec,
    ) -> JobTask<impl Future<Output = Result<Arc<Finished>, JobFailure>> + Send + 'static> {
        let scheduler = self.scheduler.clone();
        Box::new(move |view, journal| run_job(scheduler, spec, view, journal))
    }

    /// Admit a job into the table and the store, start its task, and stream its events,
    /// rendered by `R`, to the caller. A retried request (its id and request those of a known
    /// job) follows that job instead; so does a job whose result the store holds, or that
    /// runs now, unless the request bypasses the cache.
    pub(crate) fn start<
        R: Render,
        F: Future<Output = Result<Arc<Finished>, JobFailure>> + Send + 'static,
    >(
        &self,
        render: R,
        admission: Admission,
        task: JobTask<F>,
    ) -> Result<ReceiverStream<Result<R::Event, Status>>, Status> {
        if self.draining.is_cancelled() {
            return Err(Status::unavailable(SHUTTING_DOWN));
        }
        let Admission {
            bytes,
            total,
            request,
            stored,
            use_cache,
        } = admission;
        let mut jobs = lock(&self.jobs);
        // Looked up and inserted under one lock: two copies of a request racing each other
        // start one job.
        let cache_key = use_cache.then_some(stored.cache_key.as_str());
        if let Some((existing, view)) = self.existing(&mut jobs, request.as_ref(), cache_key)? {
            drop(jobs);
            self.scheduler.metrics().job("followed");
            return Ok(self.follow(render, existing, view));
        }
        jobs.admit(bytes, &self.limits)?;
        // Random (UUID v4), not a counter: an id a client kept from before a restart must not
        // name another client's job.
        let job_id = format!("job-{}", uuid::Uuid::new_v4().simple());
        let new = NewJob {
            id: job_id.clone(),
            kind: stored.kind,
            spec: stored.spec,
            matrix_in_result: stored.matrix_in_result,
            cache_key: stored.cache_key.clone(),
            part_hash: stored.part_hash,
            part_name: stored.part_name,
            request: request.clone().map(|key| (key.id, key.request)),
            total,
            submitted_ms: now_ms(),
        };
        if let Err(error) = self.store.insert_job(&new) {
            jobs.held_bytes -= bytes;
            return Err(store_status(error));
        }
        let entry = Entry {
            bytes,
            request,
            cache_key: stored.cache_key,
        };
        let view = self.launch(&mut jobs, job_id.clone(), entry, total, Vec::new(), task);
        drop(jobs);
        self.scheduler.metrics().job("admitted");
        tracing::info!(job = %job_id, perturbations = total, "job admitted");
        Ok(self.follow(render, job_id, view))
    }

    /// The job a submission should follow instead of starting one: the one its request id
    /// started (here or in the store), else (with a cache key) the same job running here or
    /// finished in the store.
    fn existing(
        &self,
        jobs: &mut JobTable,
        request: Option<&RequestKey>,
        cache_key: Option<&str>,
    ) -> Result<Option<(String, watch::Receiver<JobState>)>, Status> {
        if let Some(key) = request {
            if let Some(found) = jobs.retried(key)? {
                return Ok(Some(found));
            }
            if let Some(record) = self.store.by_request_id(&key.id).map_err(store_status)? {
                if record.request.as_ref().map(|(_, r)| r) != Some(&key.request) {
                    return Err(Status::already_exists(format!(
                        "request_id {:?} started job {} with another request",
                        key.id, record.summary.id
                    )));
                }
                return self.load(jobs, record).map(Some);
            }
        }
        let Some(cache_key) = cache_key else {
            return Ok(None);
        };
        if let Some(found) = jobs.same_job(cache_key) {
            return Ok(Some(found));
        }
        match self.store.cached(cache_key).map_err(store_status)? {
            Some(record) => self.load(jobs, record).map(Some),
            None => Ok(None),
        }
    }

    /// An ended job from the store into the table (kept like any finished job).
    fn load(
        &self,
        jobs: &mut JobTable,
        record: JobRecord,
    ) -> Result<(String, watch::Receiver<JobState>), Status> {
        let id = record.summary.id.clone();
        if let Some(job) = jobs.jobs.get(&id) {
            return Ok((id, job.view.subscribe()));
        }
        let state = record::ended_state(&record)
            .map_err(|e| Status::internal(e.to_string()))?
            .ok_or_else(|| {
                Status::internal(format!(
                    "job {id} is stored as running but does not run here"
                ))
            })?;
        let bytes = [&record.result, &record.matrix, &record.error]
            .iter()
            .map(|blob| blob.as_ref().map_or(0, |b| b.len() as u64))
            .sum::<u64>();
        let (view, receiver) = watch::channel(state);
        jobs.held_bytes += bytes;
        jobs.jobs.insert(
            id.clone(),
            Job {
                view,
                abort: None,
                ended: Some(Instant::now()),
                bytes,
                request: record
                    .request
                    .map(|(id, request)| RequestKey { id, request }),
                cache_key: record.cache_key,
            },
        );
        jobs.prune();
        Ok((id, receiver))
    }

    /// Put a job in the table and start its task with a journal holding `recorded`; its end
    /// is written to the store before anyone sees it.
    fn launch<F: Future<Output = Result<Arc<Finished>, JobFailure>> + Send + 'static>(
        &self,
        jobs: &mut JobTable,
        job_id: String,
        entry: Entry,
        total: u64,
        recorded: Vec<StoredShard>,
        task: JobTask<F>,
    ) -> watch::Receiver<JobState> {
        let (view, receiver) = watch::channel(JobState::Queued { total });
        let journal = Arc::new(ShardJournal::new(
            self.writer.clone(),
            job_id.clone(),
            recorded,
        ));
        let work = task(view.clone(), journal);
        let store = self.store.clone();
        let metrics = self.scheduler.metrics().clone();
        let (id, job_view) = (job_id.clone(), view.clone());
        let handle = tokio::spawn(async move {
            let ended = work.await;
            let evaluated = job_view.borrow().progress().evaluated;
            let ended = conclude(&store, &id, ended, evaluated);
            let state = match &ended {
                Ok(_) => "done",
                Err(failure) if failure.code == FailureCode::Cancelled => "cancelled",
                Err(_) => "failed",
            };
            metrics.job(state);
            tracing::info!(job = %id, state, evaluated, "job ended");
            publish_end(&job_view, ended);
        });
        let abort = handle.abort_handle();
        // Record the end in the table once the task is over, however it ended.
        let table = self.jobs.clone();
        let id = job_id.clone();
        tokio::spawn(async move {
            let _ = handle.await;
            let mut jobs = lock(&table);
            if let Some(job) = jobs.jobs.get_mut(&id) {
                job.ended.get_or_insert_with(Instant::now);
                job.abort = None;
            }
            jobs.prune();
        });
        jobs.jobs.insert(
            job_id,
            Job {
                view,
                abort: Some(abort),
                ended: None,
                bytes: entry.bytes,
                request: entry.request,
                cache_key: entry.cache_key,
            },
        );
        receiver
    }

    /// Stream a job's events to one caller.
    pub(crate) fn follow<R: Render>(
        &self,
        render: R,
        job_id: String,
        view: watch::Receiver<JobState>,
    ) -> ReceiverStream<Result<R::Event, Status>> {
        let (sender, receiver) = mpsc::channel(4);
        let stopping = self.stopping.clone();
        tokio::spawn(async move {
            tokio::select! {
                () = forward(render, job_id, view, sender.clone()) => {}
                () = stopping.cancelled() => {
                    let _ = sender.send(Err(Status::unavailable(SHUTTING_DOWN))).await;
                }
            }
        });
        ReceiverStream::new(receiver)
    }

    /// Start again every job the store holds unfinished (a coordinator killed or stopped
    /// while they ran), each with the shards it had recorded; how many. A job whose stored
    /// request no longer passes its checks is failed in the store, saying why.
    pub fn resume(&self) -> Result<usize, StoreError> {
        let mut resumed = 0;
        for record in self.store.unfinished()? {
            let id = record.summary.id.clone();
            let recorded = self.store.shards(&id)?;
            let started = match Resumable::from_record(&record, self.cluster()) {
                Ok(job) => self.resume_one(&record, job, recorded),
                Err(reason) => Err(reason),
            };
            match started {
                Ok(()) => {
                    resumed += 1;
                    self.scheduler.metrics().job("resumed");
                }
                Err(reason) => {
                    tracing::warn!(job = %id, %reason, "cannot resume a stored job");
                    let failure = JobFailure::new(
                        FailureCode::Internal,
                        format!("cannot resume the job after a restart: {reason}"),
                    );
                    self.store.finish(&id, &record::ending(&Err(failure)), 0)?;
                }
            }
        }
        if resumed > 0 {
            tracing::info!(jobs = resumed, "resumed the store's unfinished jobs");
        }
        Ok(resumed)
    }

    fn resume_one(
        &self,
        record: &JobRecord,
        job: Resumable,
        recorded: Vec<StoredShard>,
    ) -> Result<(), String> {
        let id = record.summary.id.clone();
        let entry = |bytes| Entry {
            bytes,
            request: record
                .request
                .clone()
                .map(|(id, request)| RequestKey { id, request }),
            cache_key: record.cache_key.clone(),
        };
        let total = record.summary.total;
        let mut jobs = lock(&self.jobs);
        match job {
            Resumable::Plan(spec) => {
                // Admitted once already: it runs again whatever the table holds now.
                let bytes = self.estimate(&spec).map_err(|e| e.message().to_owned())?;
                jobs.held_bytes += bytes;
                self.launch(
                    &mut jobs,
                    id,
                    entry(bytes),
                    total,
                    recorded,
                    self.plan_task(spec),
                );
            }
            Resumable::Simulation(submission) => {
                let spec = simulation::admit(submission).map_err(|e| e.message().to_owned())?;
                let bytes = spec.bytes();
                jobs.held_bytes += bytes;
                let task = self.simulation_task(spec);
                self.launch(&mut jobs, id, entry(bytes), total, recorded, task);
            }
        }
        Ok(())
    }

    /// The job's state now (from the store for one that ended before this coordinator
    /// started), or NOT_FOUND.
    pub(crate) fn view(&self, job_id: &str) -> Result<JobState, Status> {
        Ok(self.subscribe(job_id)?.borrow().clone())
    }

    /// The job's state as it changes (from the store for one that ended before this
    /// coordinator started), or NOT_FOUND.
    pub(crate) fn subscribe(&self, job_id: &str) -> Result<watch::Receiver<JobState>, Status> {
        let mut jobs = lock(&self.jobs);
        if let Some(job) = jobs.jobs.get(job_id) {
            return Ok(job.view.subscribe());
        }
        let record = self
            .store
            .job(job_id)
            .map_err(store_status)?
            .ok_or_else(|| Status::not_found(format!("no job {job_id:?}")))?;
        Ok(self.load(&mut jobs, record)?.1)
    }

    /// A job as the job page shows it, or NOT_FOUND.
    pub(crate) fn job_view(&self, job_id: &str) -> Result<JobView, Status> {
        Ok(JobView::of(job_id, &self.view(job_id)?))
    }

    /// A number that changes whenever a job is admitted, resumed, followed or ends.
    pub(crate) fn job_events(&self) -> u64 {
        self.scheduler.metrics().job_events()
    }

    /// The workers and their last health.
    pub fn workers(&self) -> Vec<crate::scheduler::WorkerStatus> {
        self.scheduler.workers()
    }

    /// The metrics text a scrape gets: the counters as they stand, and the gauges of the job
    /// table and the workers read now.
    pub fn metrics_text(&self) -> String {
        let metrics = self.scheduler.metrics();
        {
            let jobs = lock(&self.jobs);
            let running = jobs
                .jobs
                .values()
                .filter(|job| !job.view.borrow().is_over());
            metrics.running_jobs.set(running.count() as i64);
            metrics
                .admitted_memory
                .set(i64::try_from(jobs.held_bytes).unwrap_or(i64::MAX));
        }
        let workers = self.workers();
        for health in [
            WorkerHealth::Healthy,
            WorkerHealth::Unhealthy,
            WorkerHealth::Unknown,
        ] {
            let count = workers.iter().filter(|w| w.health == health).count();
            metrics
                .workers
                .get_or_create(&HealthLabels {
                    health: health.name(),
                })
                .set(count as i64);
        }
        metrics.encode()
    }

    /// The stored jobs `filter` selects, newest first, with the live progress of those
    /// running here.
    pub(crate) fn list(&self, filter: &JobFilter) -> Result<Vec<JobSummary>, Status> {
        let mut summaries = self.store.list(filter).map_err(store_status)?;
        let jobs = lock(&self.jobs);
        for summary in &mut summaries {
            if let Some(job) = jobs.jobs.get(&summary.id) {
                let live = job.view.borrow().progress().evaluated;
                summary.evaluated = summary.evaluated.max(live);
            }
        }
        Ok(summaries)
    }

    /// Cancel a running job: false if it had already ended, NOT_FOUND if unknown.
    pub(crate) fn cancel(&self, job_id: &str) -> Result<bool, Status> {
        let mut jobs = lock(&self.jobs);
        let Some(job) = jobs.jobs.get_mut(job_id) else {
            drop(jobs);
            // An ended job in the store: nothing to cancel.
            return match self.store.job(job_id).map_err(store_status)? {
                Some(_) => Ok(false),
                None => Err(Status::not_found(format!("no job {job_id:?}"))),
            };
        };
        if job.view.borrow().is_over() {
            return Ok(false);
        }
        // Dropping the job's task drops its dispatch loops and their calls: the workers see
        // the calls go and stop those shards.
        if let Some(abort) = job.abort.take() {
            abort.abort();
        }
        job.ended = Some(Instant::now());
        let cancelled = job.view.send_if_modified(JobState::cancel);
        let evaluated = job.view.borrow().progress().evaluated;
        drop(jobs);
        if cancelled {
            self.scheduler.metrics().job("cancelled");
            let ending = record::ending(&Err(JobFailure::cancelled()));
            if let Err(error) = self.store.finish(job_id, &ending, evaluated) {
                tracing::error!(job = job_id, %error, "cannot record a cancellation");
            }
        }
        Ok(cancelled)
    }

    /// Shut down: refuse new jobs at once, let the shards in flight land (up to `grace`),
    /// then end every open stream. Unfinished jobs stay in the store, resumed by the next
    /// coordinator on it.
    pub async fn shut_down(&self, grace: Duration) {
        self.draining.cancel();
        let landed = self.scheduler.drain(grace).await;
        tracing::info!(landed, "drained: every shard in flight recorded");
        self.stopping.cancel();
    }
}

/// Write how a job ended to the store; an ending the store cannot keep is a store failure
/// (written if it can be, else left running there, to be run again by the next coordinator).
fn conclude(
    store: &Store,
    job_id: &str,
    ended: Result<Arc<Finished>, JobFailure>,
    evaluated: u64,
) -> Result<Arc<Finished>, JobFailure> {
    let Err(error) = store.finish(job_id, &record::ending(&ended), evaluated) else {
        return ended;
    };
    tracing::error!(job = job_id, %error, "cannot record a job's end");
    let failed = Err(JobFailure::new(FailureCode::Store, error.to_string()));
    if let Err(error) = store.finish(job_id, &record::ending(&failed), evaluated) {
        tracing::error!(job = job_id, %error, "cannot record a job's failure either");
    }
    failed
}

fn lock(jobs: &Mutex<JobTable>) -> std::sync::MutexGuard<'_, JobTable> {
    // A panic while holding the lock cannot leave a job half-updated in a way that matters
    // more than refusing every later call: keep serving.
    jobs.lock().unwrap_or_else(|poisoned| poisoned.into_inner())
}

/// Run one job through the scheduler, publishing its progress on `view`; its end is the
/// caller's to publish.
async fn run_job(
    scheduler: Arc<Scheduler>,
    job: JobSpec,
    view: watch::Sender<JobState>,
    journal: Arc<ShardJournal>,
) -> Result<Arc<Finished>, JobFailure> {
    let started = Instant::now();
    let max_message = scheduler.config().max_message_bytes;
    let progress = progress_to(&view);
    let outcome = scheduler
        .plan(
            &job.part,
            &job.config,
            PlanOutputs {
                matrix: job.keep_matrix,
            },
            job.shape,
            &progress,
            Some(journal),
        )
        .await;
    match outcome {
        Ok(outcome) => finished_plan(&job, outcome, started.elapsed())
            .and_then(|plan| {
                fits(plan.message_bytes(job.matrix_in_result), max_message).map(|()| plan)
            })
            .map(|plan| Arc::new(Finished::Plan(Box::new(plan)))),
        Err(e) => Err(JobFailure::from_cluster(&e)),
    }
}

/// A progress callback that publishes on the job's state; the job runs from its first call.
fn progress_to(view: &watch::Sender<JobState>) -> impl Fn(Progress) + Sync + '_ {
    let total = view.borrow().progress().total;
    view.send_modify(|state| {
        state.advance(Progress {
            evaluated: 0,
            total,
        })
    });
    move |p: Progress| view.send_modify(|state| state.advance(p))
}

/// Publish how a job ended, unless a cancellation got there first (it stands).
fn publish_end(view: &watch::Sender<JobState>, ended: Result<Arc<Finished>, JobFailure>) {
    view.send_modify(|state| state.end(ended));
}

/// The finished plan of a job: its typed result and its files.
fn finished_plan(
    job: &JobSpec,
    outcome: ClusterOutcome,
    elapsed: Duration,
) -> Result<FinishedPlan, JobFailure> {
    let distributed = Distributed {
        mode: job.shape.reduction.name(),
        shard_size: outcome.shard_size,
        workers: &outcome.workers,
        async_report: outcome.async_report.as_ref(),
    };
    let json = result_file(
        &job.part,
        &job.config,
        &outcome.result,
        Some(&distributed),
        elapsed,
        elapsed,
    );
    let result_json = serde_json::to_string_pretty(&json).map_err(|e| {
        JobFailure::new(
            FailureCode::Internal,
            format!("cannot format the result: {e}"),
        )
    })?;
    let used = outcome
        .async_report
        .as_ref()
        .map(|report| report.used.as_slice())
        .unwrap_or_default();
    let mut result = outcome.result;
    let matrix = result.matrix.take();
    Ok(FinishedPlan {
        typed: grasp_proto::convert::v2::plan_result_to_wire(&result, used, matrix.is_some()),
        whisker_svg: whisker(&job.part, &result),
        result_json,
        matrix,
    })
}

/// Check a finished result against the message limit: the estimate made at admission is
/// generous, but a result that still does not fit gets a clear error, not a broken stream.
fn fits(bytes: usize, max_message_bytes: usize) -> Result<(), JobFailure> {
    if bytes > max_message_bytes {
        return Err(JobFailure::new(
            FailureCode::ResultTooLarge,
            format!(
                "the result is {}, more than the {} message limit",
                size(bytes as u64),
                size(max_message_bytes as u64)
            ),
        ));
    }
    Ok(())
}

/// How a coordinator serves: its workers, its limits, its TLS identity, its job store, and how
/// long a shutdown waits for the shards in flight.
pub struct ServeConfig {
    pub cluster: ClusterConfig,
    pub limits: ServiceLimits,
    /// Certificate chain and key (PEM files).
    pub tls: Option<(std::path::PathBuf, std::path::PathBuf)>,
    pub store: Arc<Store>,
    pub shutdown_grace: Duration,
    /// Ended jobs are deleted from the store this long after they ended (checked hourly).
    pub retention: Option<Duration>,
    /// What operators see beside the API.
    pub observe: Observe,
}

/// The HTTP listeners a coordinator serves beside its gRPC API (none by default).
#[derive(Debug, Default)]
pub struct Observe {
    /// Prometheus metrics at `/metrics`.
    pub metrics: Option<TcpListener>,
    /// The job page ([`crate::web`]).
    pub page: Option<TcpListener>,
}

/// How often the workers' health is checked for the metrics and the page while no job calls
/// them.
const WORKER_HEALTH_SWEEP: Duration = Duration::from_secs(5);

/// How often the store is swept of jobs past their retention.
const RETENTION_SWEEP: Duration = Duration::from_secs(3600);

/// Delete the store's ended jobs older than `retention`, now and every hour.
async fn sweep(store: Arc<Store>, retention: Duration) {
    let mut every = tokio::time::interval(RETENTION_SWEEP);
    loop {
        every.tick().await;
        let before =
            now_ms().saturating_sub(i64::try_from(retention.as_millis()).unwrap_or(i64::MAX));
        match store.gc(before) {
            Ok(0) => {}
            Ok(deleted) => tracing::info!(deleted, "deleted jobs past their retention"),
            Err(error) => tracing::warn!(%error, "cannot delete jobs past their retention"),
        }
    }
}

/// How long a shutdown waits by default for shards in flight to land (inside Kubernetes'
/// default 30 s between SIGTERM and SIGKILL).
pub const DEFAULT_SHUTDOWN_GRACE: Duration = Duration::from_secs(20);

/// Serve the Coordinator API, both versions (plus health and reflection), on `listener` until
/// `shutdown`: first resume the store's unfinished jobs; at `shutdown`, refuse new jobs, let
/// the shards in flight land (up to the grace), end the open streams and return.
pub async fn run(
    listener: TcpListener,
    config: ServeConfig,
    shutdown: impl Future<Output = ()>,
) -> anyhow::Result<()> {
    let ServeConfig {
        cluster,
        limits,
        tls,
        store,
        shutdown_grace,
        retention,
        observe,
    } = config;
    let sweeper = retention.map(|retention| tokio::spawn(sweep(store.clone(), retention)));
    let token = RequireToken::new(cluster.token.as_deref());
    let max_message = cluster.max_message_bytes;
    let service = CoordinatorService::new(cluster, limits, store);
    service.resume()?;
    let observers = service.observe(observe, token.clone());
    let current = v2::server(service.clone(), max_message);
    let legacy = v1::server(service.clone(), max_message);
    let (health_reporter, health_service) = tonic_health::server::health_reporter();
    health_reporter.set_serving::<v2::Server>().await;
    health_reporter.set_serving::<v1::Server>().await;
    let (reflection_v1, reflection_v1alpha) =
        grasp_proto::serve::reflection_services(&["grasp.v2.Coordinator", "grasp.v1.Coordinator"])?;
    use tonic::service::interceptor::InterceptedService;
    let stopped = service.stopping.clone();
    let server = grasp_proto::serve::server(tls.as_ref(), service.scheduler.metrics().rejected())?
        .add_service(health_service)
        .add_service(reflection_v1)
        .add_service(reflection_v1alpha)
        .add_service(InterceptedService::new(current, token.clone()))
        .add_service(InterceptedService::new(legacy, token))
        .serve_with_incoming_shutdown(
            grasp_proto::serve::incoming(listener),
            stopped.cancelled_owned(),
        );
    let drain = async {
        shutdown.await;
        tracing::info!(grace = ?shutdown_grace, "shutting down: refusing new jobs, letting shards in flight land");
        health_reporter.set_not_serving::<v2::Server>().await;
        health_reporter.set_not_serving::<v1::Server>().await;
        service.shut_down(shutdown_grace).await;
    };
    tokio::pin!(server);
    tokio::select! {
        // The server failed before any shutdown.
        served = &mut server => return Ok(served?),
        () = drain => {}
    }
    server.await?;
    if let Some(sweeper) = sweeper {
        sweeper.abort();
    }
    for observer in observers {
        observer.abort();
    }
    Ok(())
}

impl CoordinatorService {
    /// Start the metrics endpoint and the job page on their listeners (each stops with the
    /// service), and, with either, a sweep of the workers' health; the tasks started.
    fn observe(&self, observe: Observe, token: RequireToken) -> Vec<tokio::task::JoinHandle<()>> {
        let mut tasks = Vec::new();
        if let Some(listener) = observe.metrics {
            let service = self.clone();
            let scrape = Arc::new(move || service.metrics_text());
            let stopping = self.stopping.clone().cancelled_owned();
            tasks.push(grasp_proto::observe::spawn_metrics(
                listener, scrape, stopping,
            ));
        }
        if let Some(listener) = observe.page {
            let stopping = self.stopping.clone().cancelled_owned();
            let page = crate::web::serve(listener, self.clone(), token, stopping);
            tasks.push(tokio::spawn(async move {
                if let Err(error) = page.await {
                    tracing::error!(%error, "the job page stopped");
                }
            }));
        }
        if !tasks.is_empty() {
            let scheduler = self.scheduler.clone();
            tasks.push(tokio::spawn(async move {
                let mut every = tokio::time::interval(WORKER_HEALTH_SWEEP);
                loop {
                    every.tick().await;
                    scheduler.check_workers().await;
                }
            }));
        }
        tasks
    }
}
