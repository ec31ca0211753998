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
//! A server is [`run`]`(listener, config, shutdown)`: testable on `127.0.0.1:0`. When
//! `shutdown` completes, the server stops accepting calls and waits for the open ones; running
//! jobs are dropped with the runtime (their worker calls are cancelled, so workers stop).

mod admission;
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
use tonic::Status;

use crate::render::whisker::whisker;
use crate::report::{Distributed, result_file};
use crate::scheduler::{ClusterConfig, ClusterError, ClusterOutcome, JobShape, Scheduler};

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

/// The Coordinator service, shared by both API versions.
#[derive(Clone)]
pub struct CoordinatorService {
    scheduler: Arc<Scheduler>,
    limits: ServiceLimits,
    jobs: Arc<Mutex<JobTable>>,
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
pub(crate) fn shard_size(asked: Option<u64>, cluster: &ClusterConfig) -> Result<u64, Status> {
    match asked {
        None | Some(0) => Ok(cluster.shard_size),
        Some(size) => grasp_proto::limits::check_shard_size(size)
            .map_err(|e| InvalidMessage::invalid("shard_size", format!("{size}: {e}")).to_status()),
    }
}

/// What a job asks of the table: its memory estimate, its perturbations, and the client's
/// request key if it gave one.
pub(crate) struct Admission {
    pub bytes: u64,
    pub total: u64,
    pub request: Option<RequestKey>,
}

impl CoordinatorService {
    pub fn new(cluster: ClusterConfig, limits: ServiceLimits) -> Self {
        CoordinatorService {
            scheduler: Arc::new(Scheduler::new(cluster)),
            limits,
            jobs: Arc::new(Mutex::new(JobTable::default())),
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
        let answer_bytes = shape.shard_size.saturating_mul(grasps.div_ceil(8)) + grasps * 96;
        if answer_bytes > message_limit {
            return Err(Status::invalid_argument(format!(
                "shard_size {}: a shard's answer on {grasps} grasps would exceed the {} message limit; use smaller shards",
                shape.shard_size,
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
            .saturating_add(self.scheduler.held_answer_bytes(*shape, grasps as usize));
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
    ) -> Result<ReceiverStream<Result<R::Event, Status>>, Status> {
        let bytes = self.estimate(&spec)?;
        let total = spec.config.perturbations();
        let scheduler = self.scheduler.clone();
        let admission = Admission {
            bytes,
            total,
            request,
        };
        self.start(render, admission, move |view| {
            run_job(scheduler, spec, view)
        })
    }

    /// Admit a job into the table, start `task` with the job's view, and stream its events,
    /// rendered by `R`, to the caller. A retried request (its id and request those of a kept
    /// job) follows that job instead.
    pub(crate) fn start<R: Render, F: Future<Output = ()> + Send + 'static>(
        &self,
        render: R,
        admission: Admission,
        task: impl FnOnce(watch::Sender<JobState>) -> F,
    ) -> Result<ReceiverStream<Result<R::Event, Status>>, Status> {
        let Admission {
            bytes,
            total,
            request,
        } = admission;
        // Random (UUID v4), not a counter: an id a client kept from before a restart must not
        // name another client's job.
        let job_id = format!("job-{}", uuid::Uuid::new_v4().simple());
        let (view, view_receiver) = watch::channel(JobState::Queued { total });
        {
            let mut jobs = lock(&self.jobs);
            // Looked up and inserted under one lock: two copies of a request racing each
            // other start one job.
            if let Some(key) = &request
                && let Some((existing, followed)) = jobs.retried(key)?
            {
                let (sender, receiver) = mpsc::channel(4);
                tokio::spawn(forward(render, existing, followed, sender));
                return Ok(ReceiverStream::new(receiver));
            }
            jobs.admit(bytes, &self.limits)?;
            jobs.jobs.insert(
                job_id.clone(),
                Job {
                    view: view.clone(),
                    abort: None,
                    ended: None,
                    bytes,
                    request,
                },
            );
        }
        let task = tokio::spawn(task(view));
        let (sender, receiver) = mpsc::channel(4);
        {
            let mut jobs = lock(&self.jobs);
            if let Some(job) = jobs.jobs.get_mut(&job_id) {
                job.abort = Some(task.abort_handle());
            }
        }
        // Record the end in the table once the task is over, however it ended.
        let jobs = self.jobs.clone();
        let id = job_id.clone();
        tokio::spawn(async move {
            let _ = task.await;
            let mut jobs = lock(&jobs);
            if let Some(job) = jobs.jobs.get_mut(&id) {
                job.ended.get_or_insert_with(Instant::now);
                job.abort = None;
            }
            jobs.prune();
        });
        tokio::spawn(forward(render, job_id, view_receiver, sender));
        Ok(ReceiverStream::new(receiver))
    }

    /// The job's state now, or NOT_FOUND.
    pub(crate) fn view(&self, job_id: &str) -> Result<JobState, Status> {
        let jobs = lock(&self.jobs);
        let job = jobs
            .jobs
            .get(job_id)
            .ok_or_else(|| Status::not_found(format!("no job {job_id:?}")))?;
        Ok(job.view.borrow().clone())
    }

    /// Cancel a running job: false if it had already ended, NOT_FOUND if unknown.
    pub(crate) fn cancel(&self, job_id: &str) -> Result<bool, Status> {
        let mut jobs = lock(&self.jobs);
        let job = jobs
            .jobs
            .get_mut(job_id)
            .ok_or_else(|| Status::not_found(format!("no job {job_id:?}")))?;
        if job.view.borrow().is_over() {
            return Ok(false);
        }
        // Dropping the job's task drops its dispatch loops and their calls: the workers see
        // the calls go and stop those shards.
        if let Some(abort) = job.abort.take() {
            abort.abort();
        }
        job.ended = Some(Instant::now());
        Ok(job.view.send_if_modified(JobState::cancel))
    }
}

fn lock(jobs: &Mutex<JobTable>) -> std::sync::MutexGuard<'_, JobTable> {
    // A panic while holding the lock cannot leave a job half-updated in a way that matters
    // more than refusing every later call: keep serving.
    jobs.lock().unwrap_or_else(|poisoned| poisoned.into_inner())
}

/// Run one job through the scheduler, publishing its progress and then its end on `view`.
async fn run_job(scheduler: Arc<Scheduler>, job: JobSpec, view: watch::Sender<JobState>) {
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
        )
        .await;
    let ended = match outcome {
        Ok(outcome) => finished_plan(&job, outcome, started.elapsed())
            .and_then(|plan| {
                fits(plan.message_bytes(job.matrix_in_result), max_message).map(|()| plan)
            })
            .map(|plan| Arc::new(Finished::Plan(Box::new(plan)))),
        Err(e) => Err(JobFailure::from_cluster(&e)),
    };
    publish_end(&view, ended);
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
        shard_size: job.shape.shard_size,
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

/// Serve the Coordinator API, both versions (plus health and reflection), on `listener` until
/// `shutdown`.
pub async fn run(
    listener: TcpListener,
    cluster: ClusterConfig,
    limits: ServiceLimits,
    tls: Option<(std::path::PathBuf, std::path::PathBuf)>,
    shutdown: impl Future<Output = ()>,
) -> anyhow::Result<()> {
    let token = RequireToken::new(cluster.token.as_deref());
    let max_message = cluster.max_message_bytes;
    let service = CoordinatorService::new(cluster, limits);
    let current = v2::server(service.clone(), max_message);
    let legacy = v1::server(service, max_message);
    let (health_reporter, health_service) = tonic_health::server::health_reporter();
    health_reporter.set_serving::<v2::Server>().await;
    health_reporter.set_serving::<v1::Server>().await;
    let (reflection_v1, reflection_v1alpha) =
        grasp_proto::serve::reflection_services(&["grasp.v2.Coordinator", "grasp.v1.Coordinator"])?;
    use tonic::service::interceptor::InterceptedService;
    grasp_proto::serve::server(tls.as_ref())?
        .add_service(health_service)
        .add_service(reflection_v1)
        .add_service(reflection_v1alpha)
        .add_service(InterceptedService::new(current, token.clone()))
        .add_service(InterceptedService::new(legacy, token))
        .serve_with_incoming_shutdown(grasp_proto::serve::incoming(listener), shutdown)
        .await?;
    Ok(())
}
