//! Running a job through workers: each round of the planner is split into shards of a fixed
//! size, the shards are handed to workers as they become free, failed shards (connection lost,
//! deadline, malformed or wrong-sized answer, refusal) are retried on another worker with
//! bounded attempts, and the finished shards are folded in index order by the same
//! [`Planner`] the in-process run uses, so the result is bit-identical whatever the shard size
//! or the number of workers. A synchronous result is never produced with a shard missing: if a
//! shard runs out of attempts, or every worker is gone, the job fails naming the shards.

use std::collections::VecDeque;
use std::sync::Arc;
use std::time::{Duration, Instant};

use grasp_core::part::Part;
use grasp_core::plan::{PlanConfig, PlanOutputs, PlanResult, Planner, Progress, ShardResult};
use grasp_proto::convert::{parameters_to_wire, part_to_wire, shard_from_wire};
use grasp_proto::v1;
use grasp_proto::v1::worker_client::WorkerClient;
use tokio::sync::Mutex;
use tonic::metadata::MetadataValue;
use tonic::transport::{Channel, Endpoint};

/// How a job runs on workers.
#[derive(Debug, Clone)]
pub struct ClusterConfig {
    /// Worker addresses, `host:port`.
    pub workers: Vec<String>,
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
}

impl Default for ClusterConfig {
    fn default() -> Self {
        ClusterConfig {
            workers: Vec::new(),
            shard_size: 25,
            shard_deadline: Duration::from_secs(60),
            max_attempts: 4,
            max_consecutive_failures: 3,
            token: None,
            max_message_bytes: 64 * 1024 * 1024,
        }
    }
}

/// What each worker did in a job.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct WorkerReport {
    pub address: String,
    pub shards: u64,
    pub failures: u64,
    pub gave_up: bool,
}

/// Why a distributed job failed.
#[derive(Debug, thiserror::Error)]
pub enum ClusterError {
    #[error(transparent)]
    Plan(#[from] grasp_core::plan::PlanError),
    #[error("no workers given")]
    NoWorkers,
    #[error("invalid worker address {address:?}: {reason}")]
    BadAddress { address: String, reason: String },
    #[error("the job cannot finish: shards {shards} failed ({last_error})")]
    ShardsFailed { shards: String, last_error: String },
}

/// One shard waiting for, or being, evaluated.
#[derive(Debug, Clone)]
struct Pending {
    index: usize,
    first: u64,
    end: u64,
    attempts: u32,
    last_worker: Option<usize>,
}

/// Shared state of one round's dispatch.
struct Round {
    queue: VecDeque<Pending>,
    results: Vec<Option<ShardResult>>,
    in_flight: usize,
    failed: Vec<(Pending, String)>,
    live_workers: usize,
}

type Client = WorkerClient<tonic::service::interceptor::InterceptedService<Channel, AddToken>>;

/// Adds the bearer token to every call.
#[derive(Clone)]
pub struct AddToken {
    header: Option<MetadataValue<tonic::metadata::Ascii>>,
}

impl tonic::service::Interceptor for AddToken {
    fn call(
        &mut self,
        mut request: tonic::Request<()>,
    ) -> Result<tonic::Request<()>, tonic::Status> {
        if let Some(header) = &self.header {
            request
                .metadata_mut()
                .insert("authorization", header.clone());
        }
        Ok(request)
    }
}

fn client(address: &str, config: &ClusterConfig) -> Result<Client, ClusterError> {
    let bad = |reason: String| ClusterError::BadAddress {
        address: address.to_owned(),
        reason,
    };
    let uri = if address.contains("://") {
        address.to_owned()
    } else {
        format!("http://{address}")
    };
    let endpoint = Endpoint::from_shared(uri)
        .map_err(|e| bad(e.to_string()))?
        .connect_timeout(Duration::from_secs(5))
        .tcp_nodelay(true);
    let header = match &config.token {
        Some(token) => Some(
            format!("Bearer {token}")
                .parse()
                .map_err(|_| bad("the token is not valid header text".to_owned()))?,
        ),
        None => None,
    };
    Ok(
        WorkerClient::with_interceptor(endpoint.connect_lazy(), AddToken { header })
            .max_decoding_message_size(config.max_message_bytes)
            .max_encoding_message_size(config.max_message_bytes),
    )
}

/// Run a planning job through the workers in `cluster`.
pub async fn plan_on_cluster(
    part: &Part,
    config: &PlanConfig,
    outputs: PlanOutputs,
    cluster: &ClusterConfig,
    progress: &(dyn Fn(Progress) + Sync),
) -> Result<(PlanResult, Vec<WorkerReport>), ClusterError> {
    if cluster.workers.is_empty() {
        return Err(ClusterError::NoWorkers);
    }
    let clients: Vec<Client> = cluster
        .workers
        .iter()
        .map(|a| client(a, cluster))
        .collect::<Result<_, _>>()?;
    let mut reports: Vec<WorkerReport> = cluster
        .workers
        .iter()
        .map(|a| WorkerReport {
            address: a.clone(),
            ..WorkerReport::default()
        })
        .collect();
    let mut planner = Planner::new(part, config, outputs)?;
    let wire_part = part_to_wire(part);
    let wire_parameters = parameters_to_wire(config);
    let candidate_count = planner.context().candidates.grasps.len() as u64;
    let total = config.perturbations();
    let mut evaluated = 0u64;
    while let Some(work) = planner.next_round() {
        let shard_size = cluster.shard_size.max(1);
        let pending: VecDeque<Pending> = (work.first..work.end)
            .step_by(shard_size as usize)
            .enumerate()
            .map(|(index, first)| Pending {
                index,
                first,
                end: (first + shard_size).min(work.end),
                attempts: 0,
                last_worker: None,
            })
            .collect();
        let shards = pending.len();
        let state = Arc::new(Mutex::new(Round {
            queue: pending,
            results: vec![None; shards],
            in_flight: 0,
            failed: Vec::new(),
            live_workers: clients.len(),
        }));
        let request = v1::EvaluateShardRequest {
            part: Some(wire_part.clone()),
            parameters: Some(wire_parameters.clone()),
            candidate_count,
            active: work.active.iter().map(|&a| a as u32).collect(),
            first_index: 0,
            end_index: 0,
        };
        let mut tasks = Vec::with_capacity(clients.len());
        for (w, client) in clients.iter().enumerate() {
            tasks.push(tokio::spawn(worker_loop(
                w,
                client.clone(),
                request.clone(),
                work.active.len(),
                state.clone(),
                cluster.clone(),
            )));
        }
        let mut round_reports = Vec::with_capacity(tasks.len());
        for task in tasks {
            round_reports.push(task.await.unwrap_or_default());
        }
        for (report, round) in reports.iter_mut().zip(round_reports) {
            report.shards += round.shards;
            report.failures += round.failures;
            report.gave_up |= round.gave_up;
        }
        let mut state = state.lock().await;
        if !state.failed.is_empty() || state.results.iter().any(Option::is_none) {
            let mut missing: Vec<String> = state
                .results
                .iter()
                .enumerate()
                .filter(|(_, r)| r.is_none())
                .map(|(i, _)| {
                    let first = work.first + i as u64 * shard_size;
                    format!("[{first}, {})", (first + shard_size).min(work.end))
                })
                .collect();
            missing.dedup();
            let last_error = state
                .failed
                .last()
                .map(|(_, e)| e.clone())
                .unwrap_or_else(|| "every worker is gone".to_owned());
            return Err(ClusterError::ShardsFailed {
                shards: missing.join(", "),
                last_error,
            });
        }
        for result in state.results.iter_mut() {
            let shard = result.take().unwrap_or_else(|| ShardResult::empty(0, 0));
            planner
                .absorb(&shard)
                .map_err(|e| ClusterError::ShardsFailed {
                    shards: format!("[{}, {})", shard.first, shard.end),
                    last_error: e.to_string(),
                })?;
            evaluated += shard.rows();
            progress(Progress { evaluated, total });
        }
        planner.end_round();
    }
    Ok((planner.finish(part), reports))
}

/// One worker's share of a round: take shards until none are left, retrying failures
/// elsewhere.
async fn worker_loop(
    worker: usize,
    mut client: Client,
    template: v1::EvaluateShardRequest,
    active_count: usize,
    state: Arc<Mutex<Round>>,
    cluster: ClusterConfig,
) -> WorkerReport {
    let mut report = WorkerReport::default();
    let mut consecutive_failures = 0u32;
    loop {
        let next = {
            let mut s = state.lock().await;
            // Prefer a shard this worker has not just failed; another worker may be free for it.
            let position = s
                .queue
                .iter()
                .position(|p| p.last_worker != Some(worker))
                .or_else(|| {
                    (s.live_workers <= 1)
                        .then_some(0)
                        .filter(|_| !s.queue.is_empty())
                });
            match position.and_then(|i| s.queue.remove(i)) {
                Some(p) => {
                    s.in_flight += 1;
                    Some(p)
                }
                None if s.queue.is_empty() && s.in_flight == 0 => return report,
                None => None,
            }
        };
        let Some(mut pending) = next else {
            // Shards are in flight elsewhere (they may come back): wait a little.
            tokio::time::sleep(Duration::from_millis(10)).await;
            continue;
        };
        let mut request = tonic::Request::new(v1::EvaluateShardRequest {
            first_index: pending.first,
            end_index: pending.end,
            ..template.clone()
        });
        request.set_timeout(cluster.shard_deadline);
        let started = Instant::now();
        let answer = tokio::time::timeout(
            cluster.shard_deadline + Duration::from_secs(1),
            client.evaluate_shard(request),
        )
        .await;
        let outcome: Result<ShardResult, String> = match answer {
            Err(_) => Err(format!(
                "worker {} did not answer within {:?}",
                cluster.workers[worker], cluster.shard_deadline
            )),
            Ok(Err(status)) => Err(format!(
                "worker {}: {} ({:?})",
                cluster.workers[worker],
                status.message(),
                status.code()
            )),
            Ok(Ok(response)) => shard_from_wire(response.get_ref())
                .map_err(|e| e.to_string())
                .and_then(|shard| {
                    shard
                        .check(pending.first, pending.end, active_count)
                        .map(|()| shard)
                        .map_err(|e| e.to_string())
                })
                .map_err(|e| format!("worker {} answered badly: {e}", cluster.workers[worker])),
        };
        let mut s = state.lock().await;
        s.in_flight -= 1;
        match outcome {
            Ok(shard) => {
                tracing::debug!(
                    worker = %cluster.workers[worker],
                    first = pending.first,
                    millis = started.elapsed().as_millis() as u64,
                    "shard done"
                );
                report.shards += 1;
                consecutive_failures = 0;
                s.results[pending.index] = Some(shard);
            }
            Err(error) => {
                tracing::warn!(%error, first = pending.first, "shard failed; retrying elsewhere");
                report.failures += 1;
                consecutive_failures += 1;
                pending.attempts += 1;
                pending.last_worker = Some(worker);
                if pending.attempts >= cluster.max_attempts {
                    s.failed.push((pending, error.clone()));
                } else {
                    s.queue.push_back(pending);
                }
                if consecutive_failures >= cluster.max_consecutive_failures {
                    report.gave_up = true;
                    s.live_workers -= 1;
                    if s.live_workers == 0 {
                        // Nobody is left to take the queue: it fails with this error.
                        let leftovers: Vec<Pending> = s.queue.drain(..).collect();
                        for p in leftovers {
                            s.failed.push((p, error.clone()));
                        }
                    }
                    return report;
                }
                drop(s);
                // Back off before this worker tries again.
                tokio::time::sleep(Duration::from_millis(50 * u64::from(consecutive_failures)))
                    .await;
            }
        }
    }
}
