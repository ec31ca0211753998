//! Running a job through workers: each round of the planner is split into shards of a fixed
//! size, the shards are handed to workers whose gRPC health says SERVING as they become free
//! (in backup mode, idle workers also run copies of the last running shards; in async mode the
//! round ends with the first K shards), workers that come up while a round runs join it, failed
//! shards (connection lost, deadline, malformed or wrong-sized answer, refusal) are retried on
//! another worker with bounded attempts, and the finished shards are folded in index order by
//! the same [`Planner`] the in-process run uses, so the result is bit-identical whatever the
//! shard size or the number of workers. A synchronous result is never produced with a shard
//! missing: if no worker becomes healthy in time the job fails naming the workers and why; if a
//! shard runs out of attempts, or every worker is gone, it fails naming the shards.

use std::collections::{BTreeMap, BTreeSet, VecDeque};
use std::sync::Arc;
use std::time::{Duration, Instant};

use grasp_core::part::Part;
use grasp_core::plan::{PlanConfig, PlanOutputs, PlanResult, Planner, Progress, ShardResult};
use grasp_proto::auth::AddToken;
use grasp_proto::convert::{parameters_to_wire, part_to_wire, shard_from_wire};
use grasp_proto::v1;
use grasp_proto::v1::worker_client::WorkerClient;
use std::sync::Mutex;

use tokio::sync::{Notify, watch};
use tokio::task::JoinSet;
use tonic::transport::{Channel, Endpoint};
use tonic_health::pb::HealthCheckRequest;
use tonic_health::pb::health_check_response::ServingStatus;
use tonic_health::pb::health_client::HealthClient;

/// How a job runs on workers.
#[derive(Debug, Clone)]
pub struct ClusterConfig {
    /// Where the workers are.
    pub workers: WorkerSource,
    /// Perturbation indices per shard.
    pub shard_size: u64,
    /// A shard not answered within this is abandoned and retried elsewhere.
    pub shard_deadline: Duration,
    /// Attempts per shard before the job fails.
    pub max_attempts: u32,
    /// A worker that fails this many shards in a row is given up on.
    pub max_consecutive_failures: u32,
    pub token: Option<String>,
    pub max_message_bytes: usize,
    /// How long a round waits for its first healthy worker (a name that resolves to nothing
    /// yet, workers not listening or not serving yet).
    pub resolve_patience: Duration,
    /// Talk TLS to the workers, trusting this CA certificate (PEM bytes), checking the name
    /// `tls_domain` (default: the host of each address).
    pub tls_ca: Option<Vec<u8>>,
    pub tls_domain: Option<String>,
}

impl Default for ClusterConfig {
    fn default() -> Self {
        ClusterConfig {
            workers: WorkerSource::List(Vec::new()),
            shard_size: 25,
            shard_deadline: Duration::from_secs(60),
            max_attempts: 4,
            max_consecutive_failures: 3,
            token: None,
            max_message_bytes: 64 * 1024 * 1024,
            resolve_patience: Duration::from_secs(60),
            tls_ca: None,
            tls_domain: None,
        }
    }
}

/// Where a job finds its workers.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum WorkerSource {
    /// Fixed addresses, `host:port`.
    List(Vec<String>),
    /// One name that resolves to every worker (a compose service, a Kubernetes headless
    /// service), `name:port`; resolved again before every round, so the pool can change.
    Dns(String),
}

impl WorkerSource {
    /// The current worker addresses, sorted; empty when a name resolves to nothing (yet).
    async fn resolve_once(&self) -> Result<Vec<String>, ClusterError> {
        match self {
            WorkerSource::List(list) if list.is_empty() => Err(ClusterError::NoWorkers),
            WorkerSource::List(list) => Ok(list.clone()),
            WorkerSource::Dns(name) => {
                let lookup =
                    tokio::time::timeout(HEALTH_TIMEOUT, tokio::net::lookup_host(name.as_str()))
                        .await
                        .map_err(|_| std::io::Error::other("the lookup timed out"))
                        .and_then(|found| found);
                let mut addresses: Vec<String> = lookup
                    .map_err(|e| ClusterError::Unresolved {
                        name: name.clone(),
                        reason: e.to_string(),
                    })?
                    .map(|a| a.to_string())
                    .collect();
                addresses.sort();
                addresses.dedup();
                Ok(addresses)
            }
        }
    }
}

/// How long one health check (or one name lookup) may take.
const HEALTH_TIMEOUT: Duration = Duration::from_secs(2);

/// How often a running round looks for workers that were not in it: a name that resolves to
/// new addresses, or listed workers that were not serving yet.
const POOL_REFRESH: Duration = Duration::from_secs(1);

/// What each worker did in a job.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct WorkerReport {
    pub address: String,
    /// Shards whose answer from this worker was used.
    pub shards: u64,
    pub failures: u64,
    /// Copies abandoned because another copy answered first or the round finished.
    pub cancelled: u64,
    pub gave_up: bool,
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
    #[error("the job cannot finish: shards {shards} failed ({last_error})")]
    ShardsFailed { shards: String, last_error: String },
}

type Client = WorkerClient<tonic::service::interceptor::InterceptedService<Channel, AddToken>>;

/// One worker's channel (made once per address per job): the Worker API, which carries the
/// token, and gRPC health, which needs none.
#[derive(Clone)]
struct Connection {
    worker: Client,
    health: HealthClient<Channel>,
}

fn connect(address: &str, config: &ClusterConfig) -> Result<Connection, ClusterError> {
    let bad = |reason: String| ClusterError::BadAddress {
        address: address.to_owned(),
        reason,
    };
    let scheme = if config.tls_ca.is_some() {
        "https"
    } else {
        "http"
    };
    let uri = if address.contains("://") {
        address.to_owned()
    } else {
        format!("{scheme}://{address}")
    };
    let mut endpoint = Endpoint::from_shared(uri)
        .map_err(|e| bad(e.to_string()))?
        .connect_timeout(Duration::from_secs(5))
        .tcp_nodelay(true);
    if let Some(ca) = &config.tls_ca {
        let host = address
            .rsplit_once(':')
            .map_or(address, |(host, _)| host)
            .trim_start_matches('[')
            .trim_end_matches(']');
        let domain = config.tls_domain.as_deref().unwrap_or(host);
        endpoint = endpoint
            .tls_config(grasp_proto::serve::client_tls(ca, domain))
            .map_err(|e| bad(e.to_string()))?;
    }
    let token = AddToken::new(config.token.as_deref()).map_err(|e| bad(e.to_string()))?;
    let channel = endpoint.connect_lazy();
    Ok(Connection {
        worker: WorkerClient::with_interceptor(channel.clone(), token)
            .max_decoding_message_size(config.max_message_bytes)
            .max_encoding_message_size(config.max_message_bytes),
        health: HealthClient::new(channel),
    })
}

/// The job's connection to `address`, made on first use.
fn connection_to(
    connections: &mut BTreeMap<String, Connection>,
    address: &str,
    cluster: &ClusterConfig,
) -> Result<Connection, ClusterError> {
    if let Some(connection) = connections.get(address) {
        return Ok(connection.clone());
    }
    let connection = connect(address, cluster)?;
    connections.insert(address.to_owned(), connection.clone());
    Ok(connection)
}

/// Whether the worker answers its gRPC health check with SERVING, and if not, why.
async fn check_health(mut health: HealthClient<Channel>) -> Result<(), String> {
    let mut request = tonic::Request::new(HealthCheckRequest::default());
    request.set_timeout(HEALTH_TIMEOUT);
    match tokio::time::timeout(HEALTH_TIMEOUT, health.check(request)).await {
        Err(_) => Err(format!("no health answer within {HEALTH_TIMEOUT:?}")),
        Ok(Err(status)) => Err(describe(&status)),
        Ok(Ok(answer)) => match answer.into_inner().status {
            status if status == ServingStatus::Serving as i32 => Ok(()),
            status => Err(format!("not serving (health status {status})")),
        },
    }
}

/// A status with the chain of errors beneath it ("transport error" alone says little).
fn describe(status: &tonic::Status) -> String {
    let mut text = status.message().to_owned();
    let mut source = std::error::Error::source(status);
    while let Some(error) = source {
        text.push_str(": ");
        text.push_str(&error.to_string());
        source = error.source();
    }
    text
}

/// Wait, for up to the patience, until at least one worker is healthy. Returns the healthy
/// addresses and the others (which may still come up while the round runs).
async fn first_healthy(
    cluster: &ClusterConfig,
    connections: &mut BTreeMap<String, Connection>,
) -> Result<(Vec<String>, Vec<String>), ClusterError> {
    let started = Instant::now();
    let mut warned = false;
    loop {
        let (mut healthy, mut unhealthy, problem) = match cluster.workers.resolve_once().await {
            Err(ClusterError::NoWorkers) => return Err(ClusterError::NoWorkers),
            Err(error) => (Vec::new(), Vec::new(), error),
            Ok(addresses) => {
                let mut checks = JoinSet::new();
                for address in &addresses {
                    let connection = connection_to(connections, address, cluster)?;
                    let address = address.clone();
                    checks.spawn(async move { (address, check_health(connection.health).await) });
                }
                let (mut healthy, mut unhealthy, mut reasons) =
                    (Vec::new(), Vec::new(), Vec::new());
                while let Some(Ok((address, health))) = checks.join_next().await {
                    match health {
                        Ok(()) => healthy.push(address),
                        Err(reason) => {
                            reasons.push(format!("{address}: {reason}"));
                            unhealthy.push(address);
                        }
                    }
                }
                reasons.sort();
                let problem = match &cluster.workers {
                    WorkerSource::Dns(name) if addresses.is_empty() => ClusterError::Unresolved {
                        name: name.clone(),
                        reason: "no addresses".to_owned(),
                    },
                    _ => ClusterError::NoHealthyWorker {
                        waited: started.elapsed(),
                        details: reasons.join("; "),
                    },
                };
                (healthy, unhealthy, problem)
            }
        };
        if !healthy.is_empty() {
            healthy.sort();
            unhealthy.sort();
            return Ok((healthy, unhealthy));
        }
        if started.elapsed() >= cluster.resolve_patience {
            return Err(problem);
        }
        if !warned {
            tracing::warn!(%problem, "waiting for a healthy worker");
            warned = true;
        }
        tokio::time::sleep(Duration::from_millis(500)).await;
    }
}

/// How a round's shards are reduced.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Reduction {
    /// Wait for every shard.
    Sync,
    /// Use the first `shards` shards to finish; the result records which.
    Async { shards: usize },
    /// Every shard, with speculative copies of the last running ones on idle workers: the
    /// first answer wins, the other copy is cancelled.
    Backup,
}

/// One shard of a round.
#[derive(Debug)]
struct ShardState {
    first: u64,
    end: u64,
    attempts: u32,
    last_failed_on: Option<usize>,
    /// Workers running a copy now, and since when.
    running: Vec<(usize, Instant)>,
    done: bool,
    result: Option<ShardResult>,
    /// Time the winning copy took, as measured here.
    elapsed: Duration,
    cancel: watch::Sender<bool>,
}

/// Shared state of one round's dispatch.
#[derive(Debug)]
struct RoundState {
    shards: Vec<ShardState>,
    queue: VecDeque<usize>,
    completed: Vec<usize>,
    target: usize,
    failed: Vec<(usize, String)>,
    live_workers: usize,
    backups: u64,
    /// Workers that have answered a shard this round: only they get backup copies (a worker
    /// that has not answered yet may be the straggler itself, still starting up).
    answered: Vec<bool>,
    /// Wakes idle dispatch loops when work may have appeared (a shard requeued, a shard done,
    /// the round finished), instead of having hundreds of loops poll.
    changed: Arc<Notify>,
}

impl RoundState {
    fn finished(&self) -> bool {
        self.completed.len() >= self.target
    }

    /// Finished, or nothing left that anyone could do: nothing queued and nothing running
    /// (the remaining shards, if any, have failed for good).
    fn over(&self) -> bool {
        self.finished()
            || (self.queue.is_empty() && self.shards.iter().all(|s| s.running.is_empty()))
    }

    /// A worker joins the round; returns its index in the round.
    fn join(&mut self) -> usize {
        self.answered.push(false);
        self.live_workers += 1;
        self.answered.len() - 1
    }

    fn cancel_all(&self) {
        for shard in &self.shards {
            if !shard.running.is_empty() {
                let _ = shard.cancel.send(true);
            }
        }
    }

    /// Pick work for `worker`: a queued shard (not one it just failed, unless it is the only
    /// worker left), or in backup mode a copy of the longest-running shard once nothing is
    /// queued.
    fn pick(&mut self, worker: usize, reduction: Reduction) -> Option<usize> {
        let position = self
            .queue
            .iter()
            .position(|&i| self.shards[i].last_failed_on != Some(worker))
            .or_else(|| (self.live_workers <= 1 && !self.queue.is_empty()).then_some(0));
        if let Some(index) = position.and_then(|p| self.queue.remove(p)) {
            return Some(index);
        }
        if reduction == Reduction::Backup && self.queue.is_empty() && self.answered[worker] {
            let candidate = self
                .shards
                .iter()
                .enumerate()
                .filter(|(_, s)| {
                    !s.done && s.running.len() == 1 && s.running.iter().all(|&(w, _)| w != worker)
                })
                .min_by_key(|(_, s)| s.running[0].1)
                .map(|(i, _)| i);
            if candidate.is_some() {
                self.backups += 1;
            }
            return candidate;
        }
        None
    }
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

/// Run a planning job through the workers in `cluster`.
pub async fn plan_on_cluster(
    part: &Part,
    config: &PlanConfig,
    outputs: PlanOutputs,
    cluster: &ClusterConfig,
    reduction: Reduction,
    progress: &(dyn Fn(Progress) + Sync),
) -> Result<(PlanResult, Vec<WorkerReport>, Option<AsyncReport>), ClusterError> {
    let mut connections: BTreeMap<String, Connection> = BTreeMap::new();
    let mut reports: BTreeMap<String, WorkerReport> = BTreeMap::new();
    let mut planner = Planner::new(part, config, outputs)?;
    let wire_part = part_to_wire(part);
    let wire_parameters = parameters_to_wire(config);
    let candidate_count = planner.context().candidates.grasps.len() as u64;
    let total = config.perturbations();
    let mut evaluated = 0u64;
    let mut async_report = None;
    while let Some(work) = planner.next_round() {
        // The pool as it is now: a name may resolve to more or fewer workers than last round,
        // and a worker that was down may be back.
        let (healthy, waiting) = first_healthy(cluster, &mut connections).await?;
        let shard_size = cluster.shard_size.max(1);
        let shards: Vec<ShardState> = (work.first..work.end)
            .step_by(shard_size as usize)
            .map(|first| ShardState {
                first,
                end: (first + shard_size).min(work.end),
                attempts: 0,
                last_failed_on: None,
                running: Vec::new(),
                done: false,
                result: None,
                elapsed: Duration::ZERO,
                cancel: watch::channel(false).0,
            })
            .collect();
        let count = shards.len();
        let target = match reduction {
            Reduction::Async { shards } => shards.clamp(1, count),
            Reduction::Sync | Reduction::Backup => count,
        };
        let state = Arc::new(Mutex::new(RoundState {
            shards,
            queue: (0..count).collect(),
            completed: Vec::with_capacity(count),
            target,
            failed: Vec::new(),
            live_workers: 0,
            backups: 0,
            answered: Vec::new(),
            changed: Arc::new(Notify::new()),
        }));
        let round = Arc::new(Round {
            state: state.clone(),
            template: v1::EvaluateShardRequest {
                part: Some(wire_part.clone()),
                parameters: Some(wire_parameters.clone()),
                candidate_count,
                active: work.active.iter().map(|&a| a as u32).collect(),
                first_index: 0,
                end_index: 0,
            },
            active_count: work.active.len(),
            cluster: cluster.clone(),
            reduction,
        });
        let mut tasks = JoinSet::new();
        let mut in_round = BTreeSet::new();
        for address in healthy {
            let index = lock(&state).join();
            let connection = connections[&address].clone();
            tasks.spawn(worker_loop(
                round.clone(),
                address.clone(),
                connection,
                Some(index),
            ));
            in_round.insert(address);
        }
        for address in waiting {
            let connection = connections[&address].clone();
            tasks.spawn(worker_loop(
                round.clone(),
                address.clone(),
                connection,
                None,
            ));
            in_round.insert(address);
        }
        let mut refresh =
            tokio::time::interval_at(tokio::time::Instant::now() + POOL_REFRESH, POOL_REFRESH);
        loop {
            tokio::select! {
                joined = tasks.join_next() => match joined {
                    None => break,
                    Some(Ok((address, Some(round_report)))) => {
                        let report = reports.entry(address.clone()).or_insert_with(|| WorkerReport {
                            address,
                            ..WorkerReport::default()
                        });
                        report.shards += round_report.shards;
                        report.failures += round_report.failures;
                        report.cancelled += round_report.cancelled;
                        report.gave_up |= round_report.gave_up;
                    }
                    // A worker that never became healthy this round did nothing to report.
                    Some(Ok((_, None))) => {}
                    Some(Err(error)) => tracing::error!(%error, "a dispatch loop failed"),
                },
                _ = refresh.tick() => {
                    if lock(&state).over() {
                        continue;
                    }
                    // Workers that appeared since the round began join it once healthy.
                    let Ok(addresses) = cluster.workers.resolve_once().await else {
                        continue;
                    };
                    for address in addresses {
                        if in_round.contains(&address) {
                            continue;
                        }
                        let Ok(connection) = connection_to(&mut connections, &address, cluster) else {
                            continue;
                        };
                        tasks.spawn(worker_loop(round.clone(), address.clone(), connection, None));
                        in_round.insert(address);
                    }
                }
            }
        }
        let mut state = lock(&state);
        if !state.finished() {
            let missing: Vec<String> = state
                .shards
                .iter()
                .filter(|s| !s.done)
                .map(|s| format!("[{}, {})", s.first, s.end))
                .collect();
            let last_error = state
                .failed
                .last()
                .map(|(_, e)| e.clone())
                .unwrap_or_else(|| "every worker is gone".to_owned());
            // Name the first few; a dead pool can leave thousands.
            const NAMED: usize = 6;
            let mut shards = missing[..missing.len().min(NAMED)].join(", ");
            if missing.len() > NAMED {
                shards.push_str(&format!(" and {} more", missing.len() - NAMED));
            }
            return Err(ClusterError::ShardsFailed { shards, last_error });
        }
        let used: Vec<usize> = state.completed[..state.target].to_vec();
        if let Reduction::Async { .. } = reduction {
            let mut samples = Vec::with_capacity(used.len());
            for &i in &used {
                let shard = &state.shards[i];
                let Some(result) = &shard.result else {
                    continue;
                };
                let cells = (result.rows() as usize * result.active_count).max(1);
                let successes: u64 = result
                    .outcome_counts
                    .iter()
                    .map(|c| c[..3].iter().sum::<u64>())
                    .sum();
                samples.push((shard.elapsed.as_secs_f64(), successes as f64 / cells as f64));
            }
            async_report = Some(AsyncReport {
                used: used
                    .iter()
                    .map(|&i| (state.shards[i].first, state.shards[i].end))
                    .collect(),
                runtime_success_correlation: pearson(&samples),
            });
        }
        let mut order = used;
        order.sort_unstable();
        for i in order {
            let Some(shard) = state.shards[i].result.take() else {
                continue;
            };
            let folded = match reduction {
                Reduction::Async { .. } => planner.absorb_unordered(&shard),
                Reduction::Sync | Reduction::Backup => planner.absorb(&shard),
            };
            folded.map_err(|e| ClusterError::ShardsFailed {
                shards: format!("[{}, {})", shard.first, shard.end),
                last_error: e.to_string(),
            })?;
            evaluated += shard.rows();
            progress(Progress { evaluated, total });
        }
        tracing::debug!(backups = state.backups, "round done");
        planner.end_round();
    }
    Ok((
        planner.finish(part),
        reports.into_values().collect(),
        async_report,
    ))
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

/// The round state, even if a dispatch loop panicked while holding it (the state stays
/// consistent between statements, and the round fails cleanly if work is missing).
fn lock(state: &Mutex<RoundState>) -> std::sync::MutexGuard<'_, RoundState> {
    state
        .lock()
        .unwrap_or_else(|poisoned| poisoned.into_inner())
}

/// What every dispatch loop of a round shares.
struct Round {
    state: Arc<Mutex<RoundState>>,
    /// The request without its index range.
    template: v1::EvaluateShardRequest,
    active_count: usize,
    cluster: ClusterConfig,
    reduction: Reduction,
}

/// One worker's share of a round: take shards until the round is finished, retrying failures
/// elsewhere. A worker not yet known to be healthy (`joined` is `None`) first waits until its
/// health check passes, and returns no report if the round ends before that.
async fn worker_loop(
    round: Arc<Round>,
    address: String,
    connection: Connection,
    joined: Option<usize>,
) -> (String, Option<WorkerReport>) {
    let worker = match joined {
        Some(index) => index,
        None => loop {
            if lock(&round.state).over() {
                return (address, None);
            }
            if check_health(connection.health.clone()).await.is_ok() {
                let mut s = lock(&round.state);
                if s.over() {
                    return (address, None);
                }
                tracing::info!(%address, "worker joined the round");
                break s.join();
            }
            tokio::time::sleep(POOL_REFRESH).await;
        },
    };
    let report = dispatch(&round, &address, connection.worker, worker).await;
    (address, Some(report))
}

/// Hand shards to one worker of the round until there is nothing left for it.
async fn dispatch(round: &Round, name: &str, mut client: Client, worker: usize) -> WorkerReport {
    let Round {
        state,
        template,
        active_count,
        cluster,
        reduction,
    } = round;
    let (active_count, reduction) = (*active_count, *reduction);
    let mut report = WorkerReport::default();
    let mut consecutive_failures = 0u32;
    loop {
        let (picked, changed) = {
            let mut s = lock(state);
            let changed = s.changed.clone();
            // Register for a wake-up before deciding, so a change between the decision and
            // the wait is not missed.
            let waiter = changed.clone().notified_owned();
            if s.finished() {
                s.cancel_all();
                changed.notify_waiters();
                return report;
            }
            let picked = match s.pick(worker, reduction) {
                Some(index) => {
                    let shard = &mut s.shards[index];
                    shard.running.push((worker, Instant::now()));
                    Some((index, shard.first, shard.end, shard.cancel.subscribe()))
                }
                None => {
                    let idle = s.queue.is_empty() && s.shards.iter().all(|x| x.running.is_empty());
                    if idle {
                        // Nothing queued, nothing running, round not finished: the remaining
                        // shards have failed for good.
                        changed.notify_waiters();
                        return report;
                    }
                    None
                }
            };
            (picked, waiter)
        };
        let Some((index, first, end, mut cancelled)) = picked else {
            // Work is in flight elsewhere and may come back: wait for a change (with a
            // safety net in case one is ever missed).
            tokio::select! {
                _ = changed => {}
                _ = tokio::time::sleep(Duration::from_millis(200)) => {}
            }
            continue;
        };
        let mut request = tonic::Request::new(v1::EvaluateShardRequest {
            first_index: first,
            end_index: end,
            ..template.clone()
        });
        request.set_timeout(cluster.shard_deadline);
        let started = Instant::now();
        let call = tokio::time::timeout(
            cluster.shard_deadline + Duration::from_secs(1),
            client.evaluate_shard(request),
        );
        let answer = tokio::select! {
            answer = call => Some(answer),
            _ = cancelled.changed() => None,
        };
        let back_off = {
            let mut s = lock(state);
            s.shards[index].running.retain(|&(w, _)| w != worker);
            let Some(answer) = answer else {
                // Another copy won, or the round finished without this shard.
                report.cancelled += 1;
                continue;
            };
            let outcome: Result<ShardResult, String> = match answer {
                Err(_) => Err(format!(
                    "worker {name} did not answer within {:?}",
                    cluster.shard_deadline
                )),
                Ok(Err(status)) => Err(format!(
                    "worker {name}: {} ({:?})",
                    status.message(),
                    status.code()
                )),
                Ok(Ok(response)) => shard_from_wire(response.get_ref())
                    .map_err(|e| e.to_string())
                    .and_then(|shard| {
                        shard
                            .check(first, end, active_count)
                            .map(|()| shard)
                            .map_err(|e| e.to_string())
                    })
                    .map_err(|e| format!("worker {name} answered badly: {e}")),
            };
            match outcome {
                Ok(shard) => {
                    consecutive_failures = 0;
                    let state_of = &mut s.shards[index];
                    if state_of.done {
                        continue;
                    }
                    report.shards += 1;
                    s.answered[worker] = true;
                    let state_of = &mut s.shards[index];
                    state_of.done = true;
                    state_of.result = Some(shard);
                    state_of.elapsed = started.elapsed();
                    if !state_of.running.is_empty() {
                        // The first answer wins; cancel the other copy.
                        let _ = state_of.cancel.send(true);
                    }
                    s.completed.push(index);
                    // A completion gives no one else work; it only matters to idle loops when it
                    // ends the round (or leaves nothing running), so they can exit. Waking every
                    // loop on every completion made hundreds of nodes fight over this lock.
                    if s.finished()
                        || (s.queue.is_empty() && s.shards.iter().all(|x| x.running.is_empty()))
                    {
                        s.changed.notify_waiters();
                    }
                    None
                }
                Err(error) => {
                    tracing::warn!(%error, first, "shard failed; retrying elsewhere");
                    report.failures += 1;
                    consecutive_failures += 1;
                    let max_attempts = cluster.max_attempts;
                    let shard = &mut s.shards[index];
                    if !shard.done && shard.running.is_empty() {
                        shard.attempts += 1;
                        shard.last_failed_on = Some(worker);
                        if shard.attempts >= max_attempts {
                            s.failed.push((index, error.clone()));
                        } else {
                            s.queue.push_back(index);
                        }
                    }
                    s.changed.notify_waiters();
                    if consecutive_failures >= cluster.max_consecutive_failures {
                        report.gave_up = true;
                        s.live_workers -= 1;
                        if s.live_workers == 0 {
                            // Nobody is left to take the queue: it fails with this error.
                            let leftovers: Vec<usize> = s.queue.drain(..).collect();
                            for i in leftovers {
                                s.failed.push((i, error.clone()));
                            }
                        }
                        return report;
                    }
                    // Back off before this worker tries again (outside the lock).
                    Some(Duration::from_millis(50 * u64::from(consecutive_failures)))
                }
            }
        };
        if let Some(pause) = back_off {
            tokio::time::sleep(pause).await;
        }
    }
}
