//! The coordinator's Prometheus metrics: one registry per scheduler, counted where things
//! happen (the dispatch loops, the job table) and read, for gauges that describe a state
//! (workers, memory, running jobs), when scraped. docs/operations.md says what each one means
//! and what to alert on.

// The job and worker series are counted by the service; a build without it (the Python
// package's) registers them and never moves them.
#![cfg_attr(not(feature = "service"), allow(dead_code))]

use prometheus_client::encoding::EncodeLabelSet;
use prometheus_client::metrics::counter::Counter;
use prometheus_client::metrics::family::Family;
use prometheus_client::metrics::gauge::Gauge;
use prometheus_client::metrics::histogram::{Histogram, exponential_buckets};
use prometheus_client::registry::Registry;

use grasp_proto::observe::{ProcessMetrics, RejectedCalls};

/// `grasp_jobs_total{state}`: `admitted`, `resumed` (restarted from the store), `followed` (a
/// submission answered by a job already running or stored), and how jobs ended: `done`,
/// `failed`, `cancelled`.
#[derive(Debug, Clone, Hash, PartialEq, Eq, EncodeLabelSet)]
pub struct JobLabels {
    pub state: &'static str,
}

/// Every `state` of `grasp_jobs_total`.
const JOB_STATES: [&str; 6] = [
    "admitted",
    "resumed",
    "followed",
    "done",
    "failed",
    "cancelled",
];

/// `grasp_shards_total{outcome}`: what became of each shard copy sent to a worker.
#[derive(Debug, Clone, Hash, PartialEq, Eq, EncodeLabelSet)]
pub struct ShardLabels {
    pub outcome: ShardOutcome,
}

#[derive(
    Debug, Clone, Copy, Hash, PartialEq, Eq, prometheus_client::encoding::EncodeLabelValue,
)]
#[allow(non_camel_case_types)]
pub enum ShardOutcome {
    /// Answered, and the answer counted.
    done,
    /// Answered after another copy had won (a backup or straggler copy that lost).
    late,
    /// The worker answered with an error or not within the deadline.
    failed,
    /// The worker was full (RESOURCE_EXHAUSTED): sent again shortly, no attempt used.
    busy,
    /// Called off here: another copy won, the job was cancelled or the round ended.
    cancelled,
    /// Taken from the job store instead of a worker (a resumed job).
    replayed,
}

/// `grasp_workers{health}`.
#[derive(Debug, Clone, Hash, PartialEq, Eq, EncodeLabelSet)]
pub struct HealthLabels {
    pub health: &'static str,
}

/// Every metric of one coordinator (or one scheduler of a program).
#[derive(Debug)]
pub struct CoordinatorMetrics {
    registry: Registry,
    pub(crate) jobs: Family<JobLabels, Counter>,
    pub(crate) running_jobs: Gauge,
    pub(crate) shards: Family<ShardLabels, Counter>,
    pub(crate) shard_duration: Histogram,
    pub(crate) retries: Counter,
    pub(crate) backup_copies: Counter,
    pub(crate) workers: Family<HealthLabels, Gauge>,
    pub(crate) queue_depth: Gauge,
    pub(crate) evaluations: Counter,
    pub(crate) simulations: Counter,
    pub(crate) admitted_memory: Gauge,
    pub(crate) rejected: RejectedCalls,
    process: ProcessMetrics,
}

impl Default for CoordinatorMetrics {
    fn default() -> Self {
        let mut registry = Registry::default();
        let jobs = Family::<JobLabels, Counter>::default();
        registry.register(
            "grasp_jobs",
            "Jobs by what happened to them: admitted, resumed, followed, done, failed, cancelled",
            jobs.clone(),
        );
        let running_jobs = Gauge::default();
        registry.register(
            "grasp_jobs_running",
            "Jobs admitted and not ended (queued or running)",
            running_jobs.clone(),
        );
        let shards = Family::<ShardLabels, Counter>::default();
        registry.register(
            "grasp_shards",
            "Shard copies sent to workers (or replayed from the store), by outcome",
            shards.clone(),
        );
        // 1 ms to about 65 s: a loopback shard of a small job to a long physics shard.
        let shard_duration = Histogram::new(exponential_buckets(0.001, 2.0, 17));
        registry.register(
            "grasp_shard_duration_seconds",
            "Time from sending a shard to its answer, for answered shards",
            shard_duration.clone(),
        );
        let retries = Counter::default();
        registry.register(
            "grasp_retries",
            "Shards sent again after a failed attempt",
            retries.clone(),
        );
        let backup_copies = Counter::default();
        registry.register(
            "grasp_backup_copies",
            "Second copies of running shards (backup rounds, stragglers of synchronous rounds)",
            backup_copies.clone(),
        );
        let workers = Family::<HealthLabels, Gauge>::default();
        registry.register(
            "grasp_workers",
            "Workers known to the coordinator, by their last health: healthy, unhealthy, unknown",
            workers.clone(),
        );
        let queue_depth = Gauge::default();
        registry.register(
            "grasp_queue_depth",
            "Shards of running rounds waiting for a worker",
            queue_depth.clone(),
        );
        let evaluations = Counter::default();
        registry.register(
            "grasp_evaluations",
            "Grasp evaluations (perturbations x active grasps) in shards answered by workers and counted",
            evaluations.clone(),
        );
        let simulations = Counter::default();
        registry.register(
            "grasp_simulations",
            "Grasp simulations (perturbations x grasps) in shards answered by workers and counted",
            simulations.clone(),
        );
        let admitted_memory = Gauge::default();
        registry.register(
            "grasp_admitted_memory_bytes",
            "Memory the admitted jobs and kept results may need, as admission estimates it",
            admitted_memory.clone(),
        );
        let rejected = RejectedCalls::default();
        registry.register(
            "grasp_rejected",
            "Calls refused before any answer (bad requests, no token, a full service), by status code",
            rejected.clone(),
        );
        let process = ProcessMetrics::register(&mut registry);
        // Every series an alert may name exists from the start, at 0.
        for state in JOB_STATES {
            let _ = jobs.get_or_create(&JobLabels { state });
        }
        for outcome in [
            ShardOutcome::done,
            ShardOutcome::late,
            ShardOutcome::failed,
            ShardOutcome::busy,
            ShardOutcome::cancelled,
            ShardOutcome::replayed,
        ] {
            let _ = shards.get_or_create(&ShardLabels { outcome });
        }
        CoordinatorMetrics {
            registry,
            jobs,
            running_jobs,
            shards,
            shard_duration,
            retries,
            backup_copies,
            workers,
            queue_depth,
            evaluations,
            simulations,
            admitted_memory,
            rejected,
            process,
        }
    }
}

impl CoordinatorMetrics {
    pub(crate) fn job(&self, state: &'static str) {
        self.jobs.get_or_create(&JobLabels { state }).inc();
    }

    /// Every job event counted so far (admissions, resumptions, follows, endings): it
    /// changes whenever the list of jobs or a job's state does.
    pub(crate) fn job_events(&self) -> u64 {
        JOB_STATES
            .iter()
            .map(|&state| self.jobs.get_or_create(&JobLabels { state }).get())
            .sum()
    }

    pub(crate) fn shard(&self, outcome: ShardOutcome) {
        self.shards.get_or_create(&ShardLabels { outcome }).inc();
    }

    /// The calls the gRPC server refused, counted by its status layer.
    pub fn rejected(&self) -> RejectedCalls {
        self.rejected.clone()
    }

    /// The text a scrape gets (the process's own numbers read now).
    pub fn encode(&self) -> String {
        self.process.refresh();
        grasp_proto::observe::encode(&self.registry)
    }
}

/// A round's share of [`CoordinatorMetrics::queue_depth`]: set as the round's waiting shards
/// change, taken back out when the round is dropped.
#[derive(Debug)]
pub(crate) struct QueueShare {
    gauge: Gauge,
    mine: std::sync::atomic::AtomicI64,
}

impl QueueShare {
    pub(crate) fn new(gauge: Gauge) -> QueueShare {
        QueueShare {
            gauge,
            mine: std::sync::atomic::AtomicI64::new(0),
        }
    }

    pub(crate) fn set(&self, waiting: u64) {
        let waiting = i64::try_from(waiting).unwrap_or(i64::MAX);
        let before = self
            .mine
            .swap(waiting, std::sync::atomic::Ordering::Relaxed);
        self.gauge.inc_by(waiting - before);
    }
}

impl Drop for QueueShare {
    fn drop(&mut self) {
        self.set(0);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn value(text: &str, series: &str) -> Option<f64> {
        text.lines()
            .find_map(|line| line.strip_prefix(series)?.strip_prefix(' '))
            .and_then(|v| v.parse().ok())
    }

    #[test]
    fn names_follow_the_prometheus_conventions() {
        let metrics = CoordinatorMetrics::default();
        metrics.job("admitted");
        metrics.shard(ShardOutcome::done);
        metrics.shard_duration.observe(0.02);
        metrics.retries.inc();
        metrics.evaluations.inc_by(250);
        let text = metrics.encode();
        assert_eq!(
            value(&text, "grasp_jobs_total{state=\"admitted\"}"),
            Some(1.0)
        );
        assert_eq!(
            value(&text, "grasp_shards_total{outcome=\"done\"}"),
            Some(1.0)
        );
        assert_eq!(value(&text, "grasp_retries_total"), Some(1.0));
        assert_eq!(value(&text, "grasp_evaluations_total"), Some(250.0));
        assert_eq!(
            value(&text, "grasp_shard_duration_seconds_count"),
            Some(1.0)
        );
        assert!(
            text.contains("# TYPE grasp_shard_duration_seconds histogram"),
            "{text}"
        );
        assert!(text.contains("# TYPE grasp_queue_depth gauge"), "{text}");
        assert!(text.contains("process_resident_memory_bytes"), "{text}");
    }

    #[test]
    fn queue_shares_add_up_and_leave_nothing_behind() {
        let gauge = Gauge::default();
        let first = QueueShare::new(gauge.clone());
        let second = QueueShare::new(gauge.clone());
        first.set(10);
        second.set(4);
        assert_eq!(gauge.get(), 14);
        first.set(3);
        assert_eq!(gauge.get(), 7);
        drop(first);
        assert_eq!(gauge.get(), 4);
        drop(second);
        assert_eq!(gauge.get(), 0);
    }
}
