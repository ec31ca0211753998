//! The stateless worker: serves `grasp.v2.Worker/EvaluateShard` (the model),
//! `SimulateShard` (the physics, [`simulation`]) and `EvaluateTolerances` (one grasp's Q at
//! several tolerances, [`tolerance`]), plus gRPC health and server reflection.
//! `grasp.v1.Worker` is served beside it for existing callers ([`v1`]): its requests convert
//! to the same [`ShardRequest`] and its answers are the v2 answers re-read as v1 messages.
//!
//! Every request carries the part, the parameters, the candidate count and the active grasps;
//! the worker rebuilds the job context from them (or takes it from its cache of the latest
//! jobs' contexts, [`context`]), evaluates the shard's
//! perturbation indices, drawing each perturbation from its own `(seed, k)` stream, and
//! answers with packed success bitmaps and outcome counts. It keeps no job state.
//!
//! A server is [`run`]`(listener, config, shutdown)`: testable on `127.0.0.1:0`. Shutdown, in
//! three steps so that SIGTERM always ends the process within a known time:
//! 1. when `shutdown` completes, health turns NOT_SERVING and the server stops accepting
//!    calls; in-flight shards go on for up to [`WorkerConfig::shutdown_grace`];
//! 2. then every in-flight shard is halted (it checks before each perturbation, so within
//!    milliseconds) and answers UNAVAILABLE, which coordinators retry elsewhere;
//! 3. a second after that, `run` returns whatever is still open.
//!
//! Every shard also stops within one perturbation when its caller goes away (a backup copy
//! won, the job was cancelled), so no client can keep a slot busy after it left.

use std::future::Future;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use grasp_core::part::Part;
use grasp_core::plan::{JobContext, PlanConfig, ShardResult};
use grasp_proto::auth::RequireToken;
use grasp_proto::convert::v2::{
    job_from_wire, shard_to_wire, simulation_shard_to_wire, tolerance_shard_to_wire,
};
use grasp_proto::v2;
use grasp_proto::v2::worker_server::{Worker, WorkerServer};
use rayon::prelude::*;

mod context;
pub mod metrics;
mod simulation;
mod tolerance;
mod v1;

use metrics::ShardKind;
pub use metrics::WorkerMetrics;

use context::ContextCache;
use simulation::SimulationShard;
use tokio::net::TcpListener;
use tokio::sync::{OwnedSemaphorePermit, Semaphore};
use tolerance::ToleranceShard;
use tonic::{Request, Response, Status};

use grasp_proto::limits::MAX_SHARD_ROWS;

/// Rows per unit of parallel work inside one shard.
const CHUNK: u64 = 32;

/// `[first, end)` cut into the chunks one shard evaluates in parallel, in order.
fn chunks_of(first: u64, end: u64) -> Vec<(u64, u64)> {
    (first..end)
        .step_by(CHUNK as usize)
        .map(|lo| (lo, (lo + CHUNK).min(end)))
        .collect()
}

/// How a worker runs.
#[derive(Debug, Clone)]
pub struct WorkerConfig {
    /// Threads evaluating shards (0: all cores).
    pub threads: usize,
    /// Shards evaluated at once; more get RESOURCE_EXHAUSTED instead of queueing.
    pub max_concurrent_shards: usize,
    /// Bearer token every Worker call must carry (health answers without one).
    pub token: Option<String>,
    /// Largest message accepted or sent, bytes.
    pub max_message_bytes: usize,
    /// Serve TLS with this certificate and key (PEM files).
    pub tls: Option<(std::path::PathBuf, std::path::PathBuf)>,
    /// How long in-flight shards may go on after shutdown begins before they are halted.
    pub shutdown_grace: Duration,
    /// What it counts (served by the program at `--metrics-listen`).
    pub metrics: Arc<WorkerMetrics>,
}

impl Default for WorkerConfig {
    fn default() -> Self {
        WorkerConfig {
            threads: 0,
            max_concurrent_shards: 4,
            token: None,
            max_message_bytes: 64 * 1024 * 1024,
            tls: None,
            shutdown_grace: Duration::from_secs(10),
            metrics: Arc::default(),
        }
    }
}

/// The Worker service (both versions share one: one pool, one set of slots).
#[derive(Clone)]
pub struct WorkerService {
    pool: Arc<rayon::ThreadPool>,
    permits: Arc<Semaphore>,
    max_message_bytes: usize,
    /// Set when shutdown's grace is over: every in-flight shard stops.
    halted: Arc<AtomicBool>,
    metrics: Arc<WorkerMetrics>,
    /// The job contexts of the latest jobs' shards.
    contexts: Arc<ContextCache>,
}

impl WorkerService {
    /// A worker computing on an existing thread pool (emulated nodes share one).
    pub fn with_pool(pool: Arc<rayon::ThreadPool>, max_concurrent_shards: usize) -> WorkerService {
        WorkerService {
            pool,
            permits: Arc::new(Semaphore::new(max_concurrent_shards.max(1))),
            max_message_bytes: WorkerConfig::default().max_message_bytes,
            halted: Arc::new(AtomicBool::new(false)),
            metrics: Arc::default(),
            contexts: Arc::default(),
        }
    }

    pub fn new(config: &WorkerConfig) -> anyhow::Result<WorkerService> {
        grasp_core::params::check_threads(config.threads)?;
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(config.threads)
            .thread_name(|i| format!("grasp-worker-{i}"))
            .build()?;
        Ok(WorkerService {
            pool: Arc::new(pool),
            permits: Arc::new(Semaphore::new(config.max_concurrent_shards.max(1))),
            max_message_bytes: config.max_message_bytes,
            halted: Arc::new(AtomicBool::new(false)),
            metrics: config.metrics.clone(),
            contexts: Arc::default(),
        })
    }
}

fn invalid_argument(message: impl std::fmt::Display) -> Status {
    Status::invalid_argument(message.to_string())
}

/// A shard's range `[first, end)`: not empty, at most [`MAX_SHARD_ROWS`] rows, within the job's
/// `perturbations`.
fn check_range(first: u64, end: u64, perturbations: u64) -> Result<(), Status> {
    if first >= end {
        return Err(invalid_argument(format!(
            "first_index {first} must be below end_index {end}"
        )));
    }
    if end - first > MAX_SHARD_ROWS || end > perturbations {
        return Err(invalid_argument(format!(
            "end_index {end}: a shard holds at most {MAX_SHARD_ROWS} rows within the job's {perturbations} perturbations"
        )));
    }
    Ok(())
}

/// An EvaluateShard request of either version, in core types.
pub(crate) struct ShardRequest {
    pub(crate) part: Part,
    pub(crate) config: PlanConfig,
    pub(crate) candidate_count: u64,
    pub(crate) active: Vec<u32>,
    pub(crate) first: u64,
    pub(crate) end: u64,
}

impl ShardRequest {
    fn from_v2(request: &v2::EvaluateShardRequest) -> Result<ShardRequest, Status> {
        let (part, config) = job_from_wire(request.part.as_ref(), request.parameters.as_ref())
            .map_err(|e| e.to_status())?;
        Ok(ShardRequest {
            part,
            config,
            candidate_count: request.candidate_count,
            active: request.active.clone(),
            first: request.first_index,
            end: request.end_index,
        })
    }
}

/// Validate a request into the job context (`contexts`' own if it holds the job's) and the
/// shard it names.
fn prepare(
    request: &ShardRequest,
    contexts: &ContextCache,
    max_message_bytes: usize,
) -> Result<(Arc<JobContext>, Vec<usize>), Status> {
    let context = contexts.context(request).map_err(invalid_argument)?;
    let g = context.candidates.grasps.len();
    if request.candidate_count != g as u64 {
        return Err(invalid_argument(format!(
            "candidate_count is {}, but the part and parameters give {g} candidates",
            request.candidate_count
        )));
    }
    let mut active = Vec::with_capacity(request.active.len());
    for (i, &a) in request.active.iter().enumerate() {
        let a = a as usize;
        if a >= g || active.last().is_some_and(|&last| a <= last) {
            return Err(invalid_argument(format!(
                "active[{i}] = {a}: active grasps must be strictly increasing indices below {g}"
            )));
        }
        active.push(a);
    }
    let (first, end) = (request.first, request.end);
    check_range(first, end, request.config.perturbations())?;
    // The answer carries a bitmap row per index and a count per outcome code per grasp:
    // refuse what could not be sent back instead of computing it.
    let answer_bytes = (end - first) as u128 * active.len().div_ceil(8) as u128
        + active.len() as u128 * grasp_core::outcome::OUTCOME_CODES as u128 * 8;
    if answer_bytes > max_message_bytes as u128 {
        return Err(invalid_argument(format!(
            "end_index {end}: the answer to [{first}, {end}) on {} grasps would exceed the {max_message_bytes}-byte message limit; use smaller shards",
            active.len()
        )));
    }
    Ok((context, active))
}

impl WorkerService {
    /// Evaluate one shard of either version: the v2 answer. The request comes still
    /// unchecked (`Err` if it did not convert) so that a busy worker answers
    /// RESOURCE_EXHAUSTED before anything else, whatever the request: callers retry it.
    async fn evaluate(
        &self,
        request: Result<ShardRequest, Status>,
    ) -> Result<v2::EvaluateShardResponse, Status> {
        self.counted(ShardKind::evaluate, self.evaluate_counted(request))
            .await
    }

    async fn evaluate_counted(
        &self,
        request: Result<ShardRequest, Status>,
    ) -> Result<v2::EvaluateShardResponse, Status> {
        let permit = self.permit()?;
        let request = request?;
        let (context, active) = prepare(&request, &self.contexts, self.max_message_bytes)?;
        let (first, end) = (request.first, request.end);
        let started = Instant::now();
        let shard = self
            .run_until_abandoned(permit, move |stop| {
                let chunks = chunks_of(first, end);
                let parts: Vec<Option<ShardResult>> = chunks
                    .par_iter()
                    .map(|&(lo, hi)| context.evaluate_shard_unless(lo, hi, &active, stop))
                    .collect();
                let mut whole = ShardResult::empty(first, active.len());
                for part in &parts {
                    whole.extend(part.as_ref()?);
                }
                Some(whole)
            })
            .await?;
        let micros = started.elapsed().as_micros() as u64;
        tracing::debug!(first, end, micros, "evaluated shard");
        self.metrics
            .evaluations
            .inc_by((end - first) * shard.active_count as u64);
        Ok(shard_to_wire(&shard, micros))
    }

    /// Simulate one shard of either version: the v2 answer (the request unchecked, as for
    /// `evaluate`).
    async fn simulate(
        &self,
        request: Result<SimulationShard, Status>,
    ) -> Result<v2::SimulateShardResponse, Status> {
        self.counted(ShardKind::simulate, self.simulate_counted(request))
            .await
    }

    /// A shard call's answer, counted in the metrics with how long it took.
    async fn counted<T>(
        &self,
        kind: ShardKind,
        call: impl Future<Output = Result<T, Status>>,
    ) -> Result<T, Status> {
        let started = Instant::now();
        let answer = call.await;
        self.metrics
            .shard(kind, &answer, started.elapsed().as_secs_f64());
        answer
    }

    async fn simulate_counted(
        &self,
        request: Result<SimulationShard, Status>,
    ) -> Result<v2::SimulateShardResponse, Status> {
        let permit = self.permit()?;
        let request = request?;
        let (first, end) = (request.first, request.end);
        let job = simulation::prepare(request)?;
        let started = Instant::now();
        let shard = self
            .run_until_abandoned(permit, move |stop| {
                job.simulate_shard(first, end, &stop).ok()
            })
            .await?;
        let micros = started.elapsed().as_micros() as u64;
        tracing::debug!(first, end, micros, "simulated shard");
        self.metrics
            .simulations
            .inc_by((end - first) * shard.tallies.len() as u64);
        Ok(simulation_shard_to_wire(&shard, micros))
    }
}

impl WorkerService {
    /// Estimate one grasp's Q at a shard's tolerances: the request is checked only once a
    /// slot is held (a busy worker answers RESOURCE_EXHAUSTED first, as for `evaluate`).
    async fn tolerances_counted(
        &self,
        request: &v2::EvaluateTolerancesRequest,
    ) -> Result<v2::EvaluateTolerancesResponse, Status> {
        let permit = self.permit()?;
        let shard = ToleranceShard::from_v2(request)?;
        let (first, end) = (shard.first, shard.end);
        let started = Instant::now();
        let qualities = self
            .run_until_abandoned(permit, move |stop| {
                let probe = match shard.probe() {
                    Ok(probe) => probe,
                    Err(status) => return Some(Err(status)),
                };
                let chunks = chunks_of(first, end);
                let parts: Vec<Option<Vec<grasp_core::plan::SuccessRate>>> = chunks
                    .par_iter()
                    .map(|&(lo, hi)| {
                        probe.qualities_unless(&shard.tolerances, lo..hi, shard.max_attempts, stop)
                    })
                    .collect();
                let mut whole = vec![0; shard.tolerances.len()];
                for part in parts {
                    for (sum, q) in whole.iter_mut().zip(part?) {
                        *sum += q.successes;
                    }
                }
                let trials = end - first;
                Some(Ok(whole
                    .into_iter()
                    .map(|successes| grasp_core::plan::SuccessRate { successes, trials })
                    .collect::<Vec<_>>()))
            })
            .await??;
        let micros = started.elapsed().as_micros() as u64;
        tracing::debug!(first, end, micros, "estimated tolerances");
        self.metrics
            .evaluations
            .inc_by((end - first) * qualities.len() as u64);
        Ok(tolerance_shard_to_wire((first, end), &qualities, micros))
    }
}

#[tonic::async_trait]
impl Worker for WorkerService {
    async fn evaluate_shard(
        &self,
        request: Request<v2::EvaluateShardRequest>,
    ) -> Result<Response<v2::EvaluateShardResponse>, Status> {
        let request = ShardRequest::from_v2(request.get_ref());
        self.evaluate(request).await.map(Response::new)
    }

    async fn simulate_shard(
        &self,
        request: Request<v2::SimulateShardRequest>,
    ) -> Result<Response<v2::SimulateShardResponse>, Status> {
        let request = SimulationShard::from_v2(request.get_ref());
        self.simulate(request).await.map(Response::new)
    }

    async fn evaluate_tolerances(
        &self,
        request: Request<v2::EvaluateTolerancesRequest>,
    ) -> Result<Response<v2::EvaluateTolerancesResponse>, Status> {
        self.counted(
            ShardKind::tolerance,
            self.tolerances_counted(request.get_ref()),
        )
        .await
        .map(Response::new)
    }
}

impl WorkerService {
    /// A slot for one shard, or RESOURCE_EXHAUSTED (back-pressure: the caller retries).
    fn permit(&self) -> Result<OwnedSemaphorePermit, Status> {
        self.permits.clone().try_acquire_owned().map_err(|_| {
            Status::resource_exhausted("the worker is already evaluating its maximum of shards")
        })
    }

    /// Run `work` on the pool, holding `permit`; `work` is given the stop check it must ask
    /// before each perturbation and returns `None` if it stopped. If the caller goes away (a
    /// backup copy won, the job was cancelled), this future is dropped: the guard raises the
    /// stop flag and the work ends within a perturbation (CANCELLED); after shutdown's grace
    /// it ends the same way (UNAVAILABLE, retried elsewhere).
    async fn run_until_abandoned<T: Send + 'static>(
        &self,
        permit: OwnedSemaphorePermit,
        work: impl FnOnce(&(dyn Fn() -> bool + Sync)) -> Option<T> + Send + 'static,
    ) -> Result<T, Status> {
        let pool = self.pool.clone();
        let abandoned = Arc::new(AtomicBool::new(false));
        let _guard = AbandonOnDrop(abandoned.clone());
        let halted = self.halted.clone();
        let in_flight = self.metrics.in_flight.clone();
        in_flight.inc();
        tokio::task::spawn_blocking(move || {
            let _permit = permit;
            let _counted = DecOnDrop(in_flight);
            let stop = move || abandoned.load(Ordering::Relaxed) || halted.load(Ordering::Relaxed);
            pool.install(|| work(&stop))
        })
        .await
        .map_err(|e| Status::internal(format!("shard evaluation failed: {e}")))?
        .ok_or_else(|| {
            if self.halted.load(Ordering::Relaxed) {
                Status::unavailable("the worker is shutting down")
            } else {
                Status::cancelled("the shard was abandoned")
            }
        })
    }
}

/// Takes its shard out of the in-flight gauge when dropped.
struct DecOnDrop(prometheus_client::metrics::gauge::Gauge);

impl Drop for DecOnDrop {
    fn drop(&mut self) {
        self.0.dec();
    }
}

/// Sets its flag when dropped.
struct AbandonOnDrop(Arc<AtomicBool>);

impl Drop for AbandonOnDrop {
    fn drop(&mut self) {
        self.0.store(true, Ordering::Relaxed);
    }
}

/// Serve the worker on `listener` until `shutdown` completes, then stop as the module doc
/// says: within `config.shutdown_grace` plus about a second.
pub async fn run(
    listener: TcpListener,
    config: WorkerConfig,
    shutdown: impl Future<Output = ()>,
) -> anyhow::Result<()> {
    let service = WorkerService::new(&config)?;
    let halted = service.halted.clone();
    let (health_reporter, health_service) = tonic_health::server::health_reporter();
    health_reporter
        .set_serving::<WorkerServer<WorkerService>>()
        .await;
    health_reporter.set_serving::<v1::Server>().await;
    let (reflection_v1, reflection_v1alpha) =
        grasp_proto::serve::reflection_services(&["grasp.v2.Worker", "grasp.v1.Worker"])?;
    let token = RequireToken::new(config.token.as_deref());
    let legacy = v1::server(service.clone(), config.max_message_bytes);
    let legacy = tonic::service::interceptor::InterceptedService::new(legacy, token.clone());
    let worker = WorkerServer::new(service)
        .max_decoding_message_size(config.max_message_bytes)
        .max_encoding_message_size(config.max_message_bytes);
    let worker = tonic::service::interceptor::InterceptedService::new(worker, token);
    let mut builder = grasp_proto::serve::server(config.tls.as_ref(), config.metrics.rejected())?;
    // Step 1 ends the accept loop; steps 2 and 3 run on timers started by it.
    let (began, mut stopping) = tokio::sync::watch::channel(false);
    let grace = config.shutdown_grace;
    let first_step = async move {
        shutdown.await;
        tracing::info!(
            ?grace,
            "shutting down: in-flight shards have the grace to finish"
        );
        health_reporter
            .set_not_serving::<WorkerServer<WorkerService>>()
            .await;
        health_reporter.set_not_serving::<v1::Server>().await;
        let _ = began.send(true);
        tokio::spawn(async move {
            tokio::time::sleep(grace).await;
            tracing::warn!("shutdown grace over: halting in-flight shards");
            halted.store(true, Ordering::Relaxed);
        });
    };
    let serve = builder
        .add_service(health_service)
        .add_service(reflection_v1)
        .add_service(reflection_v1alpha)
        .add_service(worker)
        .add_service(legacy)
        .serve_with_incoming_shutdown(grasp_proto::serve::incoming(listener), first_step);
    let last_step = async move {
        let _ = stopping.wait_for(|&began| began).await;
        tokio::time::sleep(grace + Duration::from_secs(1)).await;
    };
    tokio::select! {
        served = serve => served?,
        () = last_step => tracing::warn!("calls still open after the grace: stopping anyway"),
    }
    Ok(())
}
