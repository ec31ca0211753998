//! `grasp coordinator`: the Coordinator gRPC service that clients (robots, the CLI, programs in
//! other languages) call: submit a job and follow its progress to the result, get a job, cancel
//! a job. Jobs run through one shared [`Scheduler`], so concurrent jobs share the workers'
//! slots in turn.
//!
//! Admission: every job is checked before any work is done. A job whose own memory estimate
//! exceeds [`ServiceLimits::max_job_bytes`], or whose result could not be sent in one message,
//! is refused with INVALID_ARGUMENT; one that does not fit beside the jobs already held
//! ([`ServiceLimits::max_jobs`], [`ServiceLimits::max_total_bytes`], after dropping the oldest
//! finished results) with RESOURCE_EXHAUSTED. Either way the message names the limit.
//!
//! Progress: the job task publishes the latest state on a `watch` channel at every finished
//! shard; each SubmitJob stream forwards it at most every [`PROGRESS_INTERVAL`] (a slow client
//! only sees fewer, newer events) and always ends with the final progress and the result or
//! error; GetJob reads the same state at any time.
//!
//! A server is [`run`]`(listener, config, shutdown)`: testable on `127.0.0.1:0`. When
//! `shutdown` completes, the server stops accepting calls and waits for the open ones; running
//! jobs are dropped with the runtime (their worker calls are cancelled, so workers stop).

mod admission;
mod simulation;
mod stream;

use std::future::Future;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use grasp_core::part::Part;
use grasp_core::plan::{PlanConfig, PlanOutputs, Progress, SuccessMatrix};
use grasp_proto::auth::RequireToken;
use grasp_proto::convert::{job_from_wire, reduction_from_wire};
use grasp_proto::v1;
use grasp_proto::v1::coordinator_server::{Coordinator, CoordinatorServer};
use prost::Message;
use tokio::net::TcpListener;
use tokio::sync::{mpsc, watch};
use tokio_stream::wrappers::ReceiverStream;
use tonic::{Request, Response, Status};

use crate::render::whisker::whisker;
use crate::report::{Distributed, matrix_bytes, result_file};
use crate::scheduler::{ClusterConfig, ClusterOutcome, JobShape, Scheduler};

pub use admission::ServiceLimits;
/// Finished jobs kept for GetJob (their results count against the memory limit until dropped).
use admission::{
    Job, JobTable, JobView, MAX_SHARD_ROWS, RESULT_BYTES_FIXED, RESULT_BYTES_PER_GRASP, mib,
};
pub use stream::PROGRESS_INTERVAL;
use stream::forward;

/// The Coordinator service.
pub struct CoordinatorService {
    scheduler: Arc<Scheduler>,
    limits: ServiceLimits,
    jobs: Arc<Mutex<JobTable>>,
    next_id: AtomicU64,
}

impl CoordinatorService {
    pub fn new(cluster: ClusterConfig, limits: ServiceLimits) -> Self {
        CoordinatorService {
            scheduler: Arc::new(Scheduler::new(cluster)),
            limits,
            jobs: Arc::new(Mutex::new(JobTable::default())),
            next_id: AtomicU64::new(1),
        }
    }

    /// The memory one job needs, and the size of its result message, estimated before any
    /// work: refused with INVALID_ARGUMENT when either exceeds its limit.
    fn estimate(
        &self,
        part: &Part,
        config: &PlanConfig,
        shape: JobShape,
        matrix: bool,
    ) -> Result<u64, Status> {
        let grasps = grasp_core::candidates::generate_candidates(part, &config.candidates)
            .map_err(|e| Status::invalid_argument(e.to_string()))?
            .grasps
            .len() as u64;
        let n = config.perturbations();
        let matrix_file = if matrix {
            n.saturating_mul(grasps.div_ceil(8)) + 24
        } else {
            0
        };
        let result_message = matrix_file + grasps * RESULT_BYTES_PER_GRASP + RESULT_BYTES_FIXED;
        let message_limit = self.scheduler.config().max_message_bytes as u64;
        if result_message > message_limit {
            return Err(Status::invalid_argument(format!(
                "the result would be about {} MiB ({n} perturbations x {grasps} grasps{}), more than the {} MiB message limit (--max-message-bytes): ask for fewer perturbations{}",
                mib(result_message),
                if matrix { " with the matrix" } else { "" },
                mib(message_limit),
                if matrix { " or no matrix" } else { "" },
            )));
        }
        let answer_bytes = shape.shard_size.saturating_mul(grasps.div_ceil(8)) + grasps * 96;
        if answer_bytes > message_limit {
            return Err(Status::invalid_argument(format!(
                "shard_size {}: a shard's answer on {grasps} grasps would exceed the {} MiB message limit; use smaller shards",
                shape.shard_size,
                mib(message_limit)
            )));
        }
        let matrix_in_memory = if matrix {
            u64::try_from(SuccessMatrix::bytes_for(n, grasps as usize)).unwrap_or(u64::MAX)
        } else {
            0
        };
        // The matrix while planning, the result (with its matrix file) as built and as kept,
        // and the finished answers a straggler may hold back.
        let bytes = matrix_in_memory
            .saturating_add(2 * result_message)
            .saturating_add(self.scheduler.held_answer_bytes(shape, grasps as usize));
        if bytes > self.limits.max_job_bytes {
            return Err(Status::invalid_argument(format!(
                "the job needs about {} MiB, more than the {} MiB a job may hold (--max-job-memory): ask for fewer perturbations{}",
                mib(bytes),
                mib(self.limits.max_job_bytes),
                if matrix { " or no matrix" } else { "" },
            )));
        }
        Ok(bytes)
    }
}

impl CoordinatorService {
    /// Admit a job of `bytes` with `total` perturbations into the table, start `task` with
    /// the job's view, and stream its events to the caller.
    fn start<F: Future<Output = ()> + Send + 'static>(
        &self,
        bytes: u64,
        total: u64,
        task: impl FnOnce(watch::Sender<JobView>) -> F,
    ) -> Result<Response<ReceiverStream<Result<v1::JobEvent, Status>>>, Status> {
        let job_id = format!("job-{}", self.next_id.fetch_add(1, Ordering::Relaxed));
        let (view, view_receiver) = watch::channel(JobView {
            state: v1::JobState::Running,
            progress: v1::JobProgress {
                evaluated: 0,
                total,
            },
            result: None,
            error: String::new(),
        });
        {
            let mut jobs = lock(&self.jobs);
            jobs.admit(bytes, &self.limits)?;
            jobs.jobs.insert(
                job_id.clone(),
                Job {
                    view: view.clone(),
                    abort: None,
                    ended: None,
                    bytes,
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
        tokio::spawn(forward(job_id, view_receiver, sender));
        Ok(Response::new(ReceiverStream::new(receiver)))
    }
}

fn lock(jobs: &Mutex<JobTable>) -> std::sync::MutexGuard<'_, JobTable> {
    // A panic while holding the lock cannot leave a job half-updated in a way that matters
    // more than refusing every later call: keep serving.
    jobs.lock().unwrap_or_else(|poisoned| poisoned.into_inner())
}

#[tonic::async_trait]
impl Coordinator for CoordinatorService {
    type SubmitJobStream = ReceiverStream<Result<v1::JobEvent, Status>>;

    async fn submit_job(
        &self,
        request: Request<v1::SubmitJobRequest>,
    ) -> Result<Response<Self::SubmitJobStream>, Status> {
        let request = request.into_inner();
        let (part, config) = job_from_wire(request.part.as_ref(), request.parameters.as_ref())
            .map_err(|e| Status::invalid_argument(e.to_string()))?;
        let reduction = reduction_from_wire(&request, &config)
            .map_err(|e| Status::invalid_argument(e.to_string()))?;
        let shard_size = match request.shard_size {
            0 => self.scheduler.config().shard_size,
            size if size > MAX_SHARD_ROWS => {
                return Err(Status::invalid_argument(format!(
                    "shard_size {size}: at most {MAX_SHARD_ROWS} perturbations per shard"
                )));
            }
            size => size,
        };
        let shape = JobShape {
            reduction,
            shard_size,
        };
        let matrix = request.matrix;
        let bytes = self.estimate(&part, &config, shape, matrix)?;
        let total = config.perturbations();
        let scheduler = self.scheduler.clone();
        self.start(bytes, total, move |view| {
            run_job(
                scheduler,
                JobSpec {
                    part,
                    config,
                    shape,
                    matrix,
                },
                view,
            )
        })
    }

    type SubmitSimulationStream = ReceiverStream<Result<v1::JobEvent, Status>>;

    async fn submit_simulation(
        &self,
        request: Request<v1::SubmitSimulationRequest>,
    ) -> Result<Response<Self::SubmitSimulationStream>, Status> {
        let spec = simulation::admit(&request.into_inner(), self.scheduler.config())?;
        let total = spec.perturbations();
        let scheduler = self.scheduler.clone();
        self.start(spec.bytes, total, move |view| {
            simulation::run(scheduler, spec, view)
        })
    }

    async fn get_job(
        &self,
        request: Request<v1::GetJobRequest>,
    ) -> Result<Response<v1::JobStatus>, Status> {
        let id = request.into_inner().job_id;
        let view = {
            let jobs = lock(&self.jobs);
            let job = jobs
                .jobs
                .get(&id)
                .ok_or_else(|| Status::not_found(format!("no job {id:?}")))?;
            job.view.borrow().clone()
        };
        Ok(Response::new(v1::JobStatus {
            job_id: id,
            state: view.state as i32,
            progress: Some(view.progress),
            result: view.result.map(|r| (*r).clone()),
            error: view.error,
        }))
    }

    async fn cancel_job(
        &self,
        request: Request<v1::CancelJobRequest>,
    ) -> Result<Response<v1::CancelJobResponse>, Status> {
        let id = request.into_inner().job_id;
        let mut jobs = lock(&self.jobs);
        let job = jobs
            .jobs
            .get_mut(&id)
            .ok_or_else(|| Status::not_found(format!("no job {id:?}")))?;
        if job.view.borrow().state != v1::JobState::Running {
            return Ok(Response::new(v1::CancelJobResponse { cancelled: false }));
        }
        // Dropping the job's task drops its dispatch loops and their calls: the workers see
        // the calls go and stop those shards.
        if let Some(abort) = job.abort.take() {
            abort.abort();
        }
        job.ended = Some(Instant::now());
        job.view.send_modify(|v| {
            v.state = v1::JobState::Cancelled;
            v.error = "cancelled".to_owned();
        });
        Ok(Response::new(v1::CancelJobResponse { cancelled: true }))
    }
}

/// What a submitted job runs.
struct JobSpec {
    part: Part,
    config: PlanConfig,
    shape: JobShape,
    matrix: bool,
}

/// Run one job through the scheduler, publishing its progress and then its end on `view`.
async fn run_job(scheduler: Arc<Scheduler>, job: JobSpec, view: watch::Sender<JobView>) {
    let JobSpec {
        part,
        config,
        shape,
        matrix,
    } = job;
    let started = Instant::now();
    let max_message = scheduler.config().max_message_bytes;
    let progress = progress_to(&view);
    let outcome = scheduler
        .plan(&part, &config, PlanOutputs { matrix }, shape, &progress)
        .await;
    let ended = match outcome {
        Ok(outcome) => job_result(&part, &config, shape, &outcome, started.elapsed())
            .and_then(|result| fits(&result, max_message).map(|()| Arc::new(result))),
        Err(e) => Err(e.to_string()),
    };
    publish_end(&view, ended);
}

/// A progress callback that publishes on the job's view.
fn progress_to(view: &watch::Sender<JobView>) -> impl Fn(Progress) + Sync + '_ {
    move |p: Progress| {
        view.send_modify(|v| {
            v.progress = v1::JobProgress {
                evaluated: p.evaluated,
                total: p.total,
            };
        });
    }
}

/// Publish how a job ended, unless a cancellation got there first.
fn publish_end(view: &watch::Sender<JobView>, ended: Result<Arc<v1::JobResult>, String>) {
    view.send_modify(|v| {
        // A cancellation that raced the end stands.
        if v.state != v1::JobState::Running {
            return;
        }
        match ended {
            Ok(result) => {
                v.state = v1::JobState::Done;
                v.result = Some(result);
            }
            Err(error) => {
                v.state = v1::JobState::Failed;
                v.error = error;
            }
        }
    });
}

/// The result message of a finished job, or why it cannot be sent.
fn job_result(
    part: &Part,
    config: &PlanConfig,
    shape: JobShape,
    outcome: &ClusterOutcome,
    elapsed: Duration,
) -> Result<v1::JobResult, String> {
    let distributed = Distributed {
        mode: shape.reduction.name(),
        shard_size: shape.shard_size,
        workers: &outcome.workers,
        async_report: outcome.async_report.as_ref(),
    };
    let json = result_file(
        part,
        config,
        &outcome.result,
        Some(&distributed),
        elapsed,
        elapsed,
    );
    let result = v1::JobResult {
        result_json: serde_json::to_string_pretty(&json)
            .map_err(|e| format!("cannot format the result: {e}"))?,
        whisker_svg: whisker(part, &outcome.result),
        matrix: outcome
            .result
            .matrix
            .as_ref()
            .map(matrix_bytes)
            .unwrap_or_default(),
        ..v1::JobResult::default()
    };
    Ok(result)
}

/// Check a finished result against the message limit: the estimate made at admission is
/// generous, but a result that still does not fit gets a clear error, not a broken stream.
fn fits(result: &v1::JobResult, max_message_bytes: usize) -> Result<(), String> {
    let size = result.encoded_len();
    if size > max_message_bytes {
        return Err(format!(
            "the result is {} MiB, more than the {} MiB message limit",
            mib(size as u64),
            mib(max_message_bytes as u64)
        ));
    }
    Ok(())
}

/// Serve the Coordinator API (plus health and reflection) on `listener` until `shutdown`.
pub async fn run(
    listener: TcpListener,
    cluster: ClusterConfig,
    limits: ServiceLimits,
    tls: Option<(std::path::PathBuf, std::path::PathBuf)>,
    shutdown: impl Future<Output = ()>,
) -> anyhow::Result<()> {
    let token = cluster.token.clone();
    let max_message = cluster.max_message_bytes;
    let service = CoordinatorServer::new(CoordinatorService::new(cluster, limits))
        .max_decoding_message_size(max_message)
        .max_encoding_message_size(max_message);
    let (health_reporter, health_service) = tonic_health::server::health_reporter();
    health_reporter
        .set_serving::<CoordinatorServer<CoordinatorService>>()
        .await;
    let (reflection_v1, reflection_v1alpha) =
        grasp_proto::serve::reflection_services(&["grasp.v1.Coordinator"])?;
    grasp_proto::serve::server(tls.as_ref())?
        .add_service(health_service)
        .add_service(reflection_v1)
        .add_service(reflection_v1alpha)
        .add_service(tonic::service::interceptor::InterceptedService::new(
            service,
            RequireToken::new(token.as_deref()),
        ))
        .serve_with_incoming_shutdown(grasp_proto::serve::incoming(listener), shutdown)
        .await?;
    Ok(())
}
