//! `grasp coordinator`: the Coordinator gRPC service that clients (robots, the CLI, programs in
//! other languages) call: submit a job and follow its progress to the result, get a job, cancel
//! a job. Jobs run through the configured workers exactly as `grasp plan --workers` does.
//!
//! A server is [`run`]`(listener, config, shutdown)`: testable on `127.0.0.1:0`, stopped
//! gracefully when `shutdown` completes.

use std::collections::HashMap;
use std::future::Future;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Instant;

use grasp_core::plan::{PlanOutputs, Progress};
use grasp_proto::auth::RequireToken;
use grasp_proto::convert::job_from_wire;
use grasp_proto::v1;
use grasp_proto::v1::coordinator_server::{Coordinator, CoordinatorServer};
use tokio::net::TcpListener;
use tokio::sync::mpsc;
use tokio_stream::wrappers::ReceiverStream;
use tonic::{Request, Response, Status};

use crate::cluster::{ClusterConfig, Reduction, plan_on_cluster};
use crate::plan::draw_whisker;
use crate::report::{Distributed, matrix_bytes, result_json};

/// Jobs kept for GetJob after they end.
const KEEP_FINISHED_JOBS: usize = 256;

#[derive(Debug)]
struct Job {
    state: v1::JobState,
    progress: v1::JobProgress,
    result: Option<v1::JobResult>,
    error: String,
    abort: Option<tokio::task::AbortHandle>,
    events: Option<mpsc::Sender<Result<v1::JobEvent, Status>>>,
    ended: Option<Instant>,
}

/// The Coordinator service.
pub struct CoordinatorService {
    cluster: ClusterConfig,
    jobs: Arc<Mutex<HashMap<String, Job>>>,
    next_id: AtomicU64,
}

impl CoordinatorService {
    pub fn new(cluster: ClusterConfig) -> Self {
        CoordinatorService {
            cluster,
            jobs: Arc::new(Mutex::new(HashMap::new())),
            next_id: AtomicU64::new(1),
        }
    }
}

fn lock(jobs: &Mutex<HashMap<String, Job>>) -> std::sync::MutexGuard<'_, HashMap<String, Job>> {
    // A panic while holding the lock cannot leave a job half-updated in a way that matters
    // more than refusing every later call: keep serving.
    jobs.lock().unwrap_or_else(|poisoned| poisoned.into_inner())
}

fn event(job_id: &str, event: v1::job_event::Event) -> v1::JobEvent {
    v1::JobEvent {
        job_id: job_id.to_owned(),
        event: Some(event),
    }
}

/// Forget the oldest finished jobs beyond the limit.
fn prune(jobs: &mut HashMap<String, Job>) {
    let mut finished: Vec<(Instant, String)> = jobs
        .iter()
        .filter_map(|(id, job)| job.ended.map(|t| (t, id.clone())))
        .collect();
    if finished.len() <= KEEP_FINISHED_JOBS {
        return;
    }
    finished.sort();
    for (_, id) in &finished[..finished.len() - KEEP_FINISHED_JOBS] {
        jobs.remove(id);
    }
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
        let reduction = match v1::Mode::try_from(request.mode) {
            Ok(v1::Mode::Sync) => Reduction::Sync,
            Ok(v1::Mode::Backup) => Reduction::Backup,
            Ok(v1::Mode::Async) => {
                if request.first_shards == 0 {
                    return Err(Status::invalid_argument(
                        "first_shards must be at least 1 with MODE_ASYNC",
                    ));
                }
                if config.schedule.len() != 1 {
                    return Err(Status::invalid_argument(
                        "MODE_ASYNC takes a single round: parameters.schedule must have one entry",
                    ));
                }
                Reduction::Async {
                    shards: request.first_shards as usize,
                }
            }
            Err(_) => {
                return Err(Status::invalid_argument(format!(
                    "mode {} is not a known mode",
                    request.mode
                )));
            }
        };
        let mut cluster = self.cluster.clone();
        if request.shard_size > 0 {
            cluster.shard_size = request.shard_size;
        }
        let job_id = format!("job-{}", self.next_id.fetch_add(1, Ordering::Relaxed));
        let total = config.perturbations();
        let (sender, receiver) = mpsc::channel(64);
        let first = event(
            &job_id,
            v1::job_event::Event::Progress(v1::JobProgress {
                evaluated: 0,
                total,
            }),
        );
        sender
            .send(Ok(first))
            .await
            .map_err(|_| Status::cancelled("the client went away"))?;
        let jobs = self.jobs.clone();
        lock(&jobs).insert(
            job_id.clone(),
            Job {
                state: v1::JobState::Running,
                progress: v1::JobProgress {
                    evaluated: 0,
                    total,
                },
                result: None,
                error: String::new(),
                abort: None,
                events: Some(sender.clone()),
                ended: None,
            },
        );
        let task_jobs = jobs.clone();
        let id = job_id.clone();
        let matrix = request.matrix;
        let task = tokio::spawn(async move {
            let started = Instant::now();
            let progress = |p: Progress| {
                let mut jobs = lock(&task_jobs);
                if let Some(job) = jobs.get_mut(&id) {
                    job.progress = v1::JobProgress {
                        evaluated: p.evaluated,
                        total: p.total,
                    };
                    if let Some(events) = &job.events {
                        let _ = events
                            .try_send(Ok(event(&id, v1::job_event::Event::Progress(job.progress))));
                    }
                }
            };
            let outcome = plan_on_cluster(
                &part,
                &config,
                PlanOutputs { matrix },
                &cluster,
                reduction,
                &progress,
            )
            .await;
            let elapsed = started.elapsed();
            let (state, result, error) = match outcome {
                Ok((result, reports, async_report)) => {
                    let distributed = Distributed {
                        mode: match reduction {
                            Reduction::Sync => "sync",
                            Reduction::Async { .. } => "async",
                            Reduction::Backup => "backup",
                        },
                        shard_size: cluster.shard_size,
                        workers: &reports,
                        async_report: async_report.as_ref(),
                    };
                    let json = result_json(
                        &part,
                        &config,
                        &result,
                        Some(&distributed),
                        elapsed,
                        elapsed,
                    );
                    let job_result = v1::JobResult {
                        result_json: serde_json::to_string_pretty(&json).unwrap_or_default(),
                        whisker_svg: draw_whisker(&part, &result),
                        matrix: result.matrix.as_ref().map(matrix_bytes).unwrap_or_default(),
                    };
                    (v1::JobState::Done, Some(job_result), String::new())
                }
                Err(e) => (v1::JobState::Failed, None, e.to_string()),
            };
            let mut jobs = lock(&task_jobs);
            if let Some(job) = jobs.get_mut(&id) {
                job.state = state;
                job.result = result.clone();
                job.error = error.clone();
                job.ended = Some(Instant::now());
                if let Some(events) = job.events.take() {
                    let last = match result {
                        Some(result) => v1::job_event::Event::Result(result),
                        None => v1::job_event::Event::Error(error),
                    };
                    // The stream may be full of progress events: wait for room outside the
                    // lock.
                    let id = id.clone();
                    tokio::spawn(async move {
                        let _ = events.send(Ok(event(&id, last))).await;
                    });
                }
            }
            prune(&mut jobs);
        });
        if let Some(job) = lock(&jobs).get_mut(&job_id) {
            job.abort = Some(task.abort_handle());
        }
        Ok(Response::new(ReceiverStream::new(receiver)))
    }

    async fn get_job(
        &self,
        request: Request<v1::GetJobRequest>,
    ) -> Result<Response<v1::JobStatus>, Status> {
        let id = request.into_inner().job_id;
        let jobs = lock(&self.jobs);
        let job = jobs
            .get(&id)
            .ok_or_else(|| Status::not_found(format!("no job {id:?}")))?;
        Ok(Response::new(v1::JobStatus {
            job_id: id.clone(),
            state: job.state as i32,
            progress: Some(job.progress),
            result: job.result.clone(),
            error: job.error.clone(),
        }))
    }

    async fn cancel_job(
        &self,
        request: Request<v1::CancelJobRequest>,
    ) -> Result<Response<v1::CancelJobResponse>, Status> {
        let id = request.into_inner().job_id;
        let mut jobs = lock(&self.jobs);
        let job = jobs
            .get_mut(&id)
            .ok_or_else(|| Status::not_found(format!("no job {id:?}")))?;
        if job.state != v1::JobState::Running {
            return Ok(Response::new(v1::CancelJobResponse { cancelled: false }));
        }
        if let Some(abort) = job.abort.take() {
            abort.abort();
        }
        job.state = v1::JobState::Cancelled;
        job.error = "cancelled".to_owned();
        job.ended = Some(Instant::now());
        if let Some(events) = job.events.take() {
            let id = id.clone();
            tokio::spawn(async move {
                let _ = events
                    .send(Ok(event(
                        &id,
                        v1::job_event::Event::Error("cancelled".to_owned()),
                    )))
                    .await;
            });
        }
        Ok(Response::new(v1::CancelJobResponse { cancelled: true }))
    }
}

/// Serve the Coordinator API (plus health and reflection) on `listener` until `shutdown`.
pub async fn run(
    listener: TcpListener,
    cluster: ClusterConfig,
    tls: Option<(std::path::PathBuf, std::path::PathBuf)>,
    shutdown: impl Future<Output = ()>,
) -> anyhow::Result<()> {
    let token = cluster.token.clone();
    let max_message = cluster.max_message_bytes;
    let service = CoordinatorServer::new(CoordinatorService::new(cluster))
        .max_decoding_message_size(max_message)
        .max_encoding_message_size(max_message);
    let (health_reporter, health_service) = tonic_health::server::health_reporter();
    health_reporter
        .set_serving::<CoordinatorServer<CoordinatorService>>()
        .await;
    let reflection = grasp_proto::serve::reflection_service()?;
    let mut builder = tonic::transport::Server::builder();
    if let Some((cert, key)) = &tls {
        builder = builder.tls_config(grasp_proto::serve::server_tls(cert, key)?)?;
    }
    builder
        .add_service(health_service)
        .add_service(reflection)
        .add_service(tonic::service::interceptor::InterceptedService::new(
            service,
            RequireToken::new(token.as_deref()),
        ))
        .serve_with_incoming_shutdown(
            tonic::transport::server::TcpIncoming::from(listener).with_nodelay(Some(true)),
            shutdown,
        )
        .await?;
    Ok(())
}
