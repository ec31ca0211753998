//! The worker's Prometheus metrics (docs/operations.md): what it computed, how long it took,
//! what it refused, and its memory.

use prometheus_client::encoding::{EncodeLabelSet, EncodeLabelValue};
use prometheus_client::metrics::counter::Counter;
use prometheus_client::metrics::family::Family;
use prometheus_client::metrics::gauge::Gauge;
use prometheus_client::metrics::histogram::{Histogram, exponential_buckets};
use prometheus_client::registry::Registry;

use grasp_proto::observe::{ProcessMetrics, RejectedCalls};

/// `grasp_worker_shards_total{kind, outcome}`.
#[derive(Debug, Clone, Hash, PartialEq, Eq, EncodeLabelSet)]
pub struct ShardLabels {
    pub kind: ShardKind,
    pub outcome: ShardOutcome,
}

#[derive(Debug, Clone, Copy, Hash, PartialEq, Eq, EncodeLabelValue)]
#[allow(non_camel_case_types)]
pub enum ShardKind {
    /// The model's evaluation.
    evaluate,
    /// The physics.
    simulate,
    /// One grasp's Q at several tolerances.
    tolerance,
}

#[derive(Debug, Clone, Copy, Hash, PartialEq, Eq, EncodeLabelValue)]
#[allow(non_camel_case_types)]
pub enum ShardOutcome {
    /// Answered.
    done,
    /// Refused: every slot was taken (RESOURCE_EXHAUSTED).
    busy,
    /// Refused: the request was invalid (INVALID_ARGUMENT).
    invalid,
    /// Stopped: the caller went away or the worker shut down.
    stopped,
}

/// Every metric of one worker.
#[derive(Debug)]
pub struct WorkerMetrics {
    registry: Registry,
    shards: Family<ShardLabels, Counter>,
    shard_duration: Histogram,
    pub(crate) evaluations: Counter,
    pub(crate) simulations: Counter,
    pub(crate) in_flight: Gauge,
    rejected: RejectedCalls,
    process: ProcessMetrics,
}

impl Default for WorkerMetrics {
    fn default() -> Self {
        let mut registry = Registry::default();
        let shards = Family::<ShardLabels, Counter>::default();
        registry.register(
            "grasp_worker_shards",
            "Shard calls by kind and outcome",
            shards.clone(),
        );
        let shard_duration = Histogram::new(exponential_buckets(0.001, 2.0, 17));
        registry.register(
            "grasp_worker_shard_duration_seconds",
            "Time to compute an answered shard",
            shard_duration.clone(),
        );
        let evaluations = Counter::default();
        registry.register(
            "grasp_worker_evaluations",
            "Grasp evaluations (perturbations x active grasps) in answered shards",
            evaluations.clone(),
        );
        let simulations = Counter::default();
        registry.register(
            "grasp_worker_simulations",
            "Grasp simulations (perturbations x grasps) in answered shards",
            simulations.clone(),
        );
        let in_flight = Gauge::default();
        registry.register(
            "grasp_worker_shards_in_flight",
            "Shards being computed now",
            in_flight.clone(),
        );
        let rejected = RejectedCalls::default();
        registry.register(
            "grasp_rejected",
            "Calls refused before any answer (bad requests, no token, a full worker), by status code",
            rejected.clone(),
        );
        let process = ProcessMetrics::register(&mut registry);
        WorkerMetrics {
            registry,
            shards,
            shard_duration,
            evaluations,
            simulations,
            in_flight,
            rejected,
            process,
        }
    }
}

impl WorkerMetrics {
    /// Count one shard call that ended with `answer` after `seconds`.
    pub(crate) fn shard<T>(
        &self,
        kind: ShardKind,
        answer: &Result<T, tonic::Status>,
        seconds: f64,
    ) {
        let outcome = match answer {
            Ok(_) => {
                self.shard_duration.observe(seconds);
                ShardOutcome::done
            }
            Err(status) => match status.code() {
                tonic::Code::ResourceExhausted => ShardOutcome::busy,
                tonic::Code::InvalidArgument => ShardOutcome::invalid,
                _ => ShardOutcome::stopped,
            },
        };
        self.shards
            .get_or_create(&ShardLabels { kind, outcome })
            .inc();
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
