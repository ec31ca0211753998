//! The emulated cloud of `grasp bench cluster`: real Worker gRPC servers in this process, each
//! computing its real shards on one shared thread pool and adding a cloud node's delays (a
//! start-up before its first answer and a per-shard runtime jitter), fitted to the paper's
//! Section VI-D and Table II and scaled by `--time-scale`.

use std::sync::Arc;
use std::time::{Duration, Instant};

use grasp_core::part::Part;
use grasp_core::plan::{PlanOutputs, plan};
use grasp_proto::v2;
use grasp_proto::v2::worker_server::{Worker, WorkerServer};
use grasp_worker::WorkerService;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Gamma, LogNormal};
use tonic::{Request, Response, Status};

use super::runs::{Row, config, matches_reference, run_job};
use grasp_coordinator::scheduler::Reduction;

/// The emulated cloud delays, in seconds before scaling.
#[derive(Debug, Clone, Copy)]
pub(super) struct DelayModel {
    nodes: usize,
}

impl DelayModel {
    /// Per-node start-up: at least 41.6 s (the paper's smallest overhead), plus a gamma
    /// distributed excess of mean 20 s (Table II: node runtimes exceed the computation by 58 to
    /// 67 s on average) whose standard deviation grows from 5 s at 10 nodes to 10 s at 500,
    /// capped at the 133 s the paper saw at worst.
    fn startup(&self, rng: &mut ChaCha8Rng) -> f64 {
        let mean: f64 = 20.0;
        let sd = 5.0 + 5.0 * self.growth();
        let excess = Gamma::new(mean * mean / (sd * sd), sd * sd / mean)
            .map(|d| d.sample(rng))
            .unwrap_or(mean);
        (41.6 + excess).min(133.0)
    }

    /// 0 at 10 nodes, 1 at 500, logarithmically.
    fn growth(&self) -> f64 {
        (((self.nodes as f64).ln() - 10f64.ln()) / (500f64.ln() - 10f64.ln())).clamp(0.0, 1.0)
    }

    /// Multiplicative per-shard runtime jitter: coefficient of variation from 7.9% at 10
    /// nodes to 20.3% at 500 (Table II).
    fn jitter(&self, rng: &mut ChaCha8Rng) -> f64 {
        let cv = 0.079 + (0.203 - 0.079) * self.growth();
        let sigma = (1.0 + cv * cv).ln().sqrt();
        LogNormal::new(-sigma * sigma / 2.0, sigma)
            .map(|d| d.sample(rng))
            .unwrap_or(1.0)
    }
}

/// A Worker server that computes real shards and adds a node's emulated delays.
struct EmulatedNode {
    inner: WorkerService,
    ready_at: Instant,
    /// Extra time per shard: the emulated runtime of the shard beyond its real compute.
    per_shard: Duration,
}

#[tonic::async_trait]
impl Worker for EmulatedNode {
    async fn evaluate_shard(
        &self,
        request: Request<v2::EvaluateShardRequest>,
    ) -> Result<Response<v2::EvaluateShardResponse>, Status> {
        tokio::time::sleep_until(self.ready_at.into()).await;
        let answer = self.inner.evaluate_shard(request).await;
        tokio::time::sleep(self.per_shard).await;
        answer
    }

    async fn simulate_shard(
        &self,
        request: Request<v2::SimulateShardRequest>,
    ) -> Result<Response<v2::SimulateShardResponse>, Status> {
        tokio::time::sleep_until(self.ready_at.into()).await;
        let answer = self.inner.simulate_shard(request).await;
        tokio::time::sleep(self.per_shard).await;
        answer
    }

    async fn evaluate_tolerances(
        &self,
        request: Request<v2::EvaluateTolerancesRequest>,
    ) -> Result<Response<v2::EvaluateTolerancesResponse>, Status> {
        tokio::time::sleep_until(self.ready_at.into()).await;
        let answer = self.inner.evaluate_tolerances(request).await;
        tokio::time::sleep(self.per_shard).await;
        answer
    }
}

/// The emulated nodes of one run: how they are made.
struct EmulatedCloud {
    model: DelayModel,
    scale: f64,
    /// The per-node emulated runtime of one shard before jitter, seconds before scaling.
    per_shard_nominal: f64,
    pool: Arc<rayon::ThreadPool>,
}

/// One node's server task and the sender that stops it.
type NodeServer = (
    tokio::sync::oneshot::Sender<()>,
    tokio::task::JoinHandle<Result<(), tonic::transport::Error>>,
);

/// Emulated nodes serving on loopback.
struct RunningNodes {
    addresses: Vec<String>,
    servers: Vec<NodeServer>,
    /// Each node's emulated per-shard runtime, seconds before scaling.
    compute_times: Vec<f64>,
}

impl RunningNodes {
    /// Stop every node; their compute times.
    fn stop(self) -> Vec<f64> {
        for (stop, server) in self.servers {
            let _ = stop.send(());
            server.abort();
        }
        self.compute_times
    }
}

impl EmulatedCloud {
    /// Start `nodes` nodes whose start-up counts from `start`.
    async fn start(
        &self,
        nodes: usize,
        start: Instant,
        rng: &mut ChaCha8Rng,
    ) -> anyhow::Result<RunningNodes> {
        let mut running = RunningNodes {
            addresses: Vec::with_capacity(nodes),
            servers: Vec::with_capacity(nodes),
            compute_times: Vec::with_capacity(nodes),
        };
        for _ in 0..nodes {
            let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await?;
            running.addresses.push(listener.local_addr()?.to_string());
            let ready_at = start + Duration::from_secs_f64(self.model.startup(rng) * self.scale);
            let compute = self.per_shard_nominal * self.model.jitter(rng);
            running.compute_times.push(compute);
            let node = EmulatedNode {
                inner: WorkerService::with_pool(self.pool.clone(), usize::MAX >> 4),
                ready_at,
                per_shard: Duration::from_secs_f64(compute * self.scale),
            };
            let (stop, stopped) = tokio::sync::oneshot::channel::<()>();
            // Up at once (health SERVING); the start-up delay is in the first answer.
            let (_, health) = tonic_health::server::health_reporter();
            let server = tokio::spawn(
                tonic::transport::Server::builder()
                    .add_service(health)
                    .add_service(WorkerServer::new(node))
                    .serve_with_incoming_shutdown(grasp_proto::serve::incoming(listener), async {
                        let _ = stopped.await;
                    }),
            );
            running.servers.push((stop, server));
        }
        Ok(running)
    }
}

/// What the emulated runs take of `grasp bench cluster`'s flags.
pub(super) struct EmulatedBench<'a> {
    /// Perturbations per job.
    pub(super) perturbations: u64,
    /// Seed of the jobs and of the delay model.
    pub(super) seed: u64,
    /// Emulated node counts.
    pub(super) emulate_nodes: &'a [usize],
    /// Factor applied to every emulated delay.
    pub(super) time_scale: f64,
}

pub(super) async fn emulated_runs(
    args: &EmulatedBench<'_>,
    part: &Part,
) -> anyhow::Result<Vec<Row>> {
    let n = args.perturbations;
    let config = config(n, args.seed);
    let reference = plan(part, &config, PlanOutputs { matrix: true }, &|_| {})?;
    // The paper's baseline: one node doing all the work, with its start-up.
    let started = Instant::now();
    let _ = plan(part, &config, PlanOutputs::default(), &|_| {})?;
    let compute_all = started.elapsed().as_secs_f64();
    let mut rows = Vec::new();
    // One thread pool computes for every emulated node.
    let pool = Arc::new(rayon::ThreadPoolBuilder::new().build()?);
    for &nodes in args.emulate_nodes {
        let model = DelayModel { nodes };
        let shard_size = n.div_ceil(nodes as u64).max(1);
        let shards = n.div_ceil(shard_size) as usize;
        let scale = args.time_scale;
        // The per-node emulated runtime of one shard: the paper's MATLAB speed, scaled.
        let serial_seconds = 72.6 * 10.0; // Table II, configuration 1: 10 nodes took 72.6 s each
        let per_shard_nominal = serial_seconds / shards as f64;
        // Speedup against one node doing all the emulated work after its start-up.
        let one_node = (41.6 + serial_seconds) * scale + compute_all;
        for (mode, reduction) in [
            ("sync", Reduction::Sync),
            (
                "async",
                Reduction::Async {
                    shards: shards.div_ceil(5),
                },
            ),
            ("backup", Reduction::Backup),
        ] {
            let mut rng = ChaCha8Rng::seed_from_u64(args.seed ^ nodes as u64);
            let start = Instant::now();
            let cloud = EmulatedCloud {
                model,
                scale,
                per_shard_nominal,
                pool: pool.clone(),
            };
            let running = cloud.start(nodes, start, &mut rng).await?;
            let (result, async_report, _) = run_job(
                part,
                &config,
                running.addresses.clone(),
                shard_size,
                reduction,
            )
            .await?;
            // Measured from before the nodes were created: their start-up counts.
            let seconds = start.elapsed().as_secs_f64();
            let compute_times = running.stop();
            let same = matches_reference(&result, async_report.as_ref(), &reference);
            let mean = compute_times.iter().sum::<f64>() / compute_times.len() as f64;
            let worst = compute_times.iter().copied().fold(0.0, f64::max);
            rows.push(Row {
                kind: "emulated",
                nodes,
                mode,
                seconds,
                speedup: one_node / seconds,
                overhead_ms_per_shard: None,
                compute_speedup_mean: Some(serial_seconds / mean),
                compute_speedup_worst: Some(serial_seconds / worst),
                identical: same,
            });
        }
    }
    Ok(rows)
}
