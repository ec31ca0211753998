//! The workers a scheduler sends shards to: where they are (a list or a DNS name), one
//! connection per address, their gRPC health, and a fixed number of call slots per worker
//! shared by every job of the scheduler.
//!
//! The slots are the scheduler's back-pressure: a job's dispatch loop waits for a slot before
//! it takes a shard, and `tokio::sync::Semaphore` hands slots out first come, first served, so
//! concurrent jobs share each worker in turn instead of flooding it and being refused.

use std::collections::BTreeMap;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use grasp_proto::auth::AddToken;
use grasp_proto::v2::worker_client::WorkerClient;
use tokio::sync::Semaphore;
use tokio::task::JoinSet;
use tonic::transport::Channel;
use tonic_health::pb::HealthCheckRequest;
use tonic_health::pb::health_check_response::ServingStatus;
use tonic_health::pb::health_client::HealthClient;

use super::{ClusterConfig, ClusterError};

/// How long connecting to a worker may take.
const CONNECT_TIMEOUT: Duration = Duration::from_secs(5);

/// How long one health check (or one name lookup) may take.
pub const HEALTH_TIMEOUT: Duration = Duration::from_secs(2);

/// Where a job finds its workers.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum WorkerSource {
    /// Fixed addresses, `host:port`.
    List(Vec<String>),
    /// One name that resolves to every worker (a compose service, a Kubernetes headless
    /// service), `name:port`; resolved again while jobs run, so the pool can change.
    Dns(String),
}

/// The workers a name is taken to stand for when the coordinator chooses a shard size (it
/// may resolve to any number, and to another number after a restart).
pub const CHOSEN_DNS_WORKERS: usize = 8;

impl WorkerSource {
    /// How many workers a chosen shard size is cut for: the list's, or
    /// [`CHOSEN_DNS_WORKERS`] for a name. Fixed by the configuration, not by who answers, so
    /// that a job's cuts depend only on its request and the configuration, and a resumed job
    /// asks for the shards it recorded.
    pub fn planned_count(&self) -> usize {
        match self {
            WorkerSource::List(list) => list.len().max(1),
            WorkerSource::Dns(_) => CHOSEN_DNS_WORKERS,
        }
    }

    /// The current worker addresses, sorted; empty when a name resolves to nothing (yet).
    pub async fn resolve_once(&self) -> Result<Vec<String>, ClusterError> {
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

pub type Client = WorkerClient<tonic::service::interceptor::InterceptedService<Channel, AddToken>>;

/// One worker as every job of a scheduler sees it: its channel (the Worker API, which carries
/// the token, and gRPC health, which needs none) and its call slots.
#[derive(Debug)]
pub struct PooledWorker {
    pub address: String,
    pub client: Client,
    health: HealthClient<Channel>,
    pub slots: Arc<Semaphore>,
    /// What the last health check or shard said of it.
    last_health: Mutex<(WorkerHealth, Option<String>)>,
}

/// A worker's health as the coordinator last saw it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum WorkerHealth {
    /// Not checked or called yet.
    Unknown,
    /// Its last health check passed, or it answered its last shard.
    Healthy,
    /// Its last health check failed, or it failed shards until health-checked.
    Unhealthy,
}

impl WorkerHealth {
    pub fn name(self) -> &'static str {
        match self {
            WorkerHealth::Unknown => "unknown",
            WorkerHealth::Healthy => "healthy",
            WorkerHealth::Unhealthy => "unhealthy",
        }
    }
}

/// One worker as an operator sees it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct WorkerStatus {
    pub address: String,
    pub health: WorkerHealth,
    /// Why it is unhealthy.
    pub reason: Option<String>,
    /// Calls in flight to it now, over all jobs, and the most it takes.
    pub busy_slots: usize,
    pub slots: usize,
}

impl PooledWorker {
    fn set_health(&self, health: WorkerHealth, reason: Option<String>) {
        *self
            .last_health
            .lock()
            .unwrap_or_else(|poisoned| poisoned.into_inner()) = (health, reason);
    }

    /// It answered a shard.
    pub fn answered(&self) {
        self.set_health(WorkerHealth::Healthy, None);
    }

    /// It failed shards until it is to be health-checked.
    pub fn failed(&self, reason: &str) {
        self.set_health(WorkerHealth::Unhealthy, Some(reason.to_owned()));
    }

    fn status(&self, slots: usize) -> WorkerStatus {
        let (health, reason) = self
            .last_health
            .lock()
            .unwrap_or_else(|poisoned| poisoned.into_inner())
            .clone();
        WorkerStatus {
            address: self.address.clone(),
            health,
            reason,
            busy_slots: slots.saturating_sub(self.slots.available_permits()),
            slots,
        }
    }

    /// Whether the worker answers its gRPC health check with SERVING, and if not, why (its
    /// health is updated either way).
    pub async fn check_health(&self) -> Result<(), String> {
        let checked = self.ask_health().await;
        match &checked {
            Ok(()) => self.set_health(WorkerHealth::Healthy, None),
            Err(reason) => self.set_health(WorkerHealth::Unhealthy, Some(reason.clone())),
        }
        checked
    }

    async fn ask_health(&self) -> Result<(), String> {
        let mut request = tonic::Request::new(HealthCheckRequest::default());
        request.set_timeout(HEALTH_TIMEOUT);
        let mut health = self.health.clone();
        match tokio::time::timeout(HEALTH_TIMEOUT, health.check(request)).await {
            Err(_) => Err(format!("no health answer within {HEALTH_TIMEOUT:?}")),
            Ok(Err(status)) => Err(describe(&status)),
            Ok(Ok(answer)) => match answer.into_inner().status {
                status if status == ServingStatus::Serving as i32 => Ok(()),
                status => Err(format!("not serving (health status {status})")),
            },
        }
    }
}

/// A status with the chain of errors beneath it ("transport error" alone says little).
pub fn describe(status: &tonic::Status) -> String {
    let mut text = status.message().to_owned();
    let mut source = std::error::Error::source(status);
    while let Some(error) = source {
        text.push_str(": ");
        text.push_str(&error.to_string());
        source = error.source();
    }
    text
}

/// The workers of one scheduler, connected on first use and kept for every later job.
#[derive(Debug)]
pub struct WorkerPool {
    config: ClusterConfig,
    workers: Mutex<BTreeMap<String, Arc<PooledWorker>>>,
}

impl WorkerPool {
    pub fn new(config: ClusterConfig) -> WorkerPool {
        WorkerPool {
            config,
            workers: Mutex::new(BTreeMap::new()),
        }
    }

    pub fn config(&self) -> &ClusterConfig {
        &self.config
    }

    /// The worker at `address`, connected (lazily) on first use.
    pub fn worker(&self, address: &str) -> Result<Arc<PooledWorker>, ClusterError> {
        let mut workers = self
            .workers
            .lock()
            .unwrap_or_else(|poisoned| poisoned.into_inner());
        if let Some(worker) = workers.get(address) {
            return Ok(worker.clone());
        }
        let worker = Arc::new(connect(address, &self.config)?);
        workers.insert(address.to_owned(), worker.clone());
        Ok(worker)
    }

    /// Every worker connected so far, by address, with its last health.
    pub fn statuses(&self) -> Vec<WorkerStatus> {
        let slots = self.config.slots_per_worker.max(1);
        self.workers
            .lock()
            .unwrap_or_else(|poisoned| poisoned.into_inner())
            .values()
            .map(|worker| worker.status(slots))
            .collect()
    }

    /// How many workers the pool knows of: the listed ones, or those a name has resolved to.
    pub fn known(&self) -> usize {
        match &self.config.workers {
            WorkerSource::List(list) => list.len(),
            WorkerSource::Dns(_) => self
                .workers
                .lock()
                .unwrap_or_else(|poisoned| poisoned.into_inner())
                .len(),
        }
    }

    /// The workers the source names now.
    pub async fn current(&self) -> Result<Vec<Arc<PooledWorker>>, ClusterError> {
        let addresses = self.config.workers.resolve_once().await?;
        addresses.iter().map(|a| self.worker(a)).collect()
    }

    /// Wait, for up to the patience, until at least one worker is healthy. Returns the healthy
    /// workers and the others (which may still come up while the round runs).
    pub async fn first_healthy(
        &self,
    ) -> Result<(Vec<Arc<PooledWorker>>, Vec<Arc<PooledWorker>>), ClusterError> {
        let started = Instant::now();
        let mut warned = false;
        loop {
            let (healthy, unhealthy, problem) = match self.current().await {
                Err(ClusterError::NoWorkers) => return Err(ClusterError::NoWorkers),
                Err(error @ ClusterError::BadAddress { .. }) => return Err(error),
                Err(error) => (Vec::new(), Vec::new(), error),
                Ok(workers) => {
                    let resolved_none = workers.is_empty();
                    let (healthy, unhealthy, reasons) = health_of(workers).await;
                    let problem = match &self.config.workers {
                        WorkerSource::Dns(name) if resolved_none => ClusterError::Unresolved {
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
                return Ok((healthy, unhealthy));
            }
            if started.elapsed() >= self.config.resolve_patience {
                return Err(problem);
            }
            if !warned {
                tracing::warn!(%problem, "waiting for a healthy worker");
                warned = true;
            }
            tokio::time::sleep(Duration::from_millis(500)).await;
        }
    }
}

/// Health-check `workers` at once: the healthy ones, the others, and why each of those is
/// not (all sorted by address).
async fn health_of(
    workers: Vec<Arc<PooledWorker>>,
) -> (Vec<Arc<PooledWorker>>, Vec<Arc<PooledWorker>>, Vec<String>) {
    let mut checks = JoinSet::new();
    for worker in workers {
        checks.spawn(async move {
            let health = worker.check_health().await;
            (worker, health)
        });
    }
    let (mut healthy, mut unhealthy, mut reasons) = (Vec::new(), Vec::new(), Vec::new());
    while let Some(Ok((worker, health))) = checks.join_next().await {
        match health {
            Ok(()) => healthy.push(worker),
            Err(reason) => {
                reasons.push(format!("{}: {reason}", worker.address));
                unhealthy.push(worker);
            }
        }
    }
    healthy.sort_by(|a, b| a.address.cmp(&b.address));
    unhealthy.sort_by(|a, b| a.address.cmp(&b.address));
    reasons.sort();
    (healthy, unhealthy, reasons)
}

fn connect(address: &str, config: &ClusterConfig) -> Result<PooledWorker, ClusterError> {
    let bad = |reason: String| ClusterError::BadAddress {
        address: address.to_owned(),
        reason,
    };
    let endpoint = grasp_proto::serve::endpoint(address, config.tls.as_ref(), CONNECT_TIMEOUT)
        .map_err(|e| bad(e.reason))?;
    let token = AddToken::new(config.token.as_deref()).map_err(|e| bad(e.to_string()))?;
    let channel = endpoint.connect_lazy();
    Ok(PooledWorker {
        address: address.to_owned(),
        client: WorkerClient::with_interceptor(channel.clone(), token)
            .max_decoding_message_size(config.max_message_bytes)
            .max_encoding_message_size(config.max_message_bytes),
        health: HealthClient::new(channel),
        slots: Arc::new(Semaphore::new(config.slots_per_worker.max(1))),
        last_health: Mutex::new((WorkerHealth::Unknown, None)),
    })
}
