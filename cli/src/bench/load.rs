//! `grasp bench load`: the Coordinator service under a steady load of small jobs, as a team's
//! clients would make it. Starts local worker processes and a coordinator (the real service,
//! in this process, on a loopback port), submits `--jobs` jobs over gRPC with `--concurrency`
//! in flight, and reports jobs per second and the job latency percentiles (submit to result).
//! Every job's numbers are checked against the in-process run of the same seed.

use std::path::PathBuf;
use std::sync::Arc;
use std::time::{Duration, Instant};

use anyhow::Context;
use clap::Args;
use grasp_core::part::Part;
use grasp_core::plan::{PlanConfig, PlanOutputs, plan};
use grasp_proto::convert::v2::{parameters_to_wire, part_to_wire};
use grasp_proto::v2;
use grasp_proto::v2::coordinator_client::CoordinatorClient;
use tokio::sync::Semaphore;

use crate::args::PartArg;
use crate::bench::cluster::start_local_worker;
use crate::{BadFlags, CliError};
use grasp_coordinator::files::{check_output_dir, write_all_or_nothing};
use grasp_coordinator::report::table::{csv_text, fixed};
use grasp_coordinator::scheduler::check_shard_size_setting;
use grasp_coordinator::scheduler::{ClusterConfig, WorkerSource};
use grasp_coordinator::service::{ServeConfig, ServiceLimits, run};
use grasp_coordinator::store::{Store, StoreLocation};

#[derive(Debug, Args)]
pub struct BenchLoadArgs {
    #[command(flatten)]
    pub part: PartArg,

    /// Jobs to submit.
    #[arg(long, default_value_t = 200)]
    pub jobs: usize,

    /// Jobs in flight at once.
    #[arg(long, default_value_t = 8)]
    pub concurrency: usize,

    /// Perturbations per job (the paper's default, a small job).
    #[arg(long, short = 'n', default_value_t = 100)]
    pub perturbations: u64,

    /// Local worker processes (one thread each).
    #[arg(long, default_value_t = 2)]
    pub workers: usize,

    /// Perturbations per shard.
    #[arg(long, default_value_t = 25)]
    pub shard_size: u64,

    /// Output folder for latencies.csv.
    #[arg(long, default_value = "grasp-out/bench-load")]
    pub out: PathBuf,
}

/// One row of latencies.csv: a job (by seed) and its submit-to-result time.
#[derive(serde::Serialize)]
struct LatencyRow {
    job: usize,
    #[serde(serialize_with = "fixed::<3, _>")]
    latency_ms: f64,
}

/// What the load run measured.
struct Summary {
    seconds: f64,
    latencies: Vec<f64>,
}

fn percentile(sorted: &[f64], p: f64) -> f64 {
    if sorted.is_empty() {
        return 0.0;
    }
    let rank = ((p / 100.0) * (sorted.len() - 1) as f64).round() as usize;
    sorted[rank.min(sorted.len() - 1)]
}

pub fn run_bench(args: BenchLoadArgs) -> Result<(), CliError> {
    if !(1..=100_000).contains(&args.jobs) {
        return Err(BadFlags::out_of_range("jobs", args.jobs, "from 1 to 100000").into());
    }
    if !(1..=1_000).contains(&args.concurrency) {
        return Err(
            BadFlags::out_of_range("concurrency", args.concurrency, "from 1 to 1000").into(),
        );
    }
    if !(1..=64).contains(&args.workers) {
        return Err(BadFlags::out_of_range("workers", args.workers, "from 1 to 64").into());
    }
    check_shard_size_setting(args.shard_size)?;
    let part = crate::load_part(&args.part.part, &args.part.drawing)?;
    let config = |seed: u64| PlanConfig {
        schedule: vec![args.perturbations],
        seed,
        ..PlanConfig::default()
    };
    config(1).validate()?;
    check_output_dir(&args.out)?;
    let runtime = crate::runtime()?;
    let summary = runtime.block_on(load(&args, &part, &config))?;
    let mut sorted = summary.latencies.clone();
    sorted.sort_by(f64::total_cmp);
    let jobs_per_second = args.jobs as f64 / summary.seconds;
    println!(
        "{} jobs of {} perturbations, {} in flight, {} workers: {:.1} jobs/s; latency p50 {:.1} ms, p99 {:.1} ms, max {:.1} ms; every result identical to in-process",
        args.jobs,
        args.perturbations,
        args.concurrency,
        args.workers,
        jobs_per_second,
        percentile(&sorted, 50.0) * 1e3,
        percentile(&sorted, 99.0) * 1e3,
        sorted.last().copied().unwrap_or(0.0) * 1e3,
    );
    let rows: Vec<LatencyRow> = summary
        .latencies
        .iter()
        .enumerate()
        .map(|(job, latency)| LatencyRow {
            job,
            latency_ms: latency * 1e3,
        })
        .collect();
    let csv = csv_text(&rows)?;
    let path = args.out.join("latencies.csv");
    write_all_or_nothing(&[(&path, csv.as_bytes())])?;
    println!("wrote         {}", path.display());
    Ok(())
}

async fn load(
    args: &BenchLoadArgs,
    part: &Part,
    config: &(dyn Fn(u64) -> PlanConfig + Sync),
) -> anyhow::Result<Summary> {
    let mut workers = Vec::new();
    let mut addresses = Vec::new();
    for _ in 0..args.workers {
        let (child, address) = start_local_worker().await?;
        workers.push(child);
        addresses.push(address);
    }
    let cluster = ClusterConfig {
        workers: WorkerSource::List(addresses),
        shard_size: Some(args.shard_size),
        ..ClusterConfig::default()
    };
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0")
        .await
        .context("cannot listen on loopback")?;
    let address = listener.local_addr()?;
    let (stop, stopped) = tokio::sync::oneshot::channel::<()>();
    let serve = ServeConfig {
        cluster,
        limits: ServiceLimits::default(),
        tls: None,
        store: Arc::new(Store::open(&StoreLocation::Memory)?),
        shutdown_grace: Duration::ZERO,
        retention: None,
        observe: Default::default(),
    };
    let server = tokio::spawn(run(listener, serve, async {
        let _ = stopped.await;
    }));
    let channel = tonic::transport::Endpoint::from_shared(format!("http://{address}"))?
        .connect()
        .await
        .context("cannot reach the coordinator")?;
    let expected: Vec<u64> = (0..args.jobs as u64)
        .map(|seed| {
            plan(part, &config(seed), PlanOutputs::default(), &|_| {})
                .map(|r| r.grasps.iter().map(|g| g.successes).sum())
        })
        .collect::<Result<_, _>>()?;
    let gate = Arc::new(Semaphore::new(args.concurrency));
    let started = Instant::now();
    let mut jobs = tokio::task::JoinSet::new();
    for seed in 0..args.jobs as u64 {
        let permit = gate.clone().acquire_owned().await?;
        let mut client = CoordinatorClient::new(channel.clone());
        let request = v2::SubmitPlanRequest {
            part: Some(part_to_wire(part)),
            parameters: Some(parameters_to_wire(&config(seed))),
            mode: v2::Mode::Sync as i32,
            ..v2::SubmitPlanRequest::default()
        };
        jobs.spawn(async move {
            let _permit = permit;
            let submitted = Instant::now();
            let result = job_successes(&mut client, request).await;
            (seed, result, submitted.elapsed().as_secs_f64())
        });
    }
    let mut latencies = vec![0.0; args.jobs];
    while let Some(joined) = jobs.join_next().await {
        let (seed, successes, latency) = joined?;
        let successes = successes.with_context(|| format!("job with seed {seed}"))?;
        anyhow::ensure!(
            successes == expected[seed as usize],
            "job with seed {seed}: {successes} successes, in-process {}",
            expected[seed as usize]
        );
        latencies[seed as usize] = latency;
    }
    let seconds = started.elapsed().as_secs_f64();
    let _ = stop.send(());
    let _ = tokio::time::timeout(Duration::from_secs(5), server).await;
    drop(workers);
    Ok(Summary { seconds, latencies })
}

/// Submit one job and follow it to its result: the total of its per-grasp successes.
async fn job_successes(
    client: &mut CoordinatorClient<tonic::transport::Channel>,
    request: v2::SubmitPlanRequest,
) -> anyhow::Result<u64> {
    let mut stream = client.submit_plan(request).await?.into_inner();
    while let Some(event) = stream.message().await? {
        match event.event {
            Some(v2::job_event::Event::Plan(result)) => {
                return Ok(result.grasps.iter().map(|g| g.successes).sum());
            }
            Some(v2::job_event::Event::Error(error)) => {
                anyhow::bail!("failed: {}", error.message)
            }
            _ => {}
        }
    }
    anyhow::bail!("the stream ended without a result")
}
