//! `grasp bench store`: what the job store costs and saves, end to end on local worker
//! processes. The same job of many shards runs through one scheduler alternately without a
//! journal and with every shard recorded in a store file (WAL) before it counts: the
//! difference is what recording costs. Then the coordinator service on that store answers
//! the same job again from its result cache, timed from submit to result at the client. Last,
//! a store of `--listed` jobs is listed (what `grasp jobs list` and ListJobs do).

use std::sync::Arc;
use std::time::{Duration, Instant};

use anyhow::Context;
use clap::Args;
use grasp_coordinator::client::{Client, Submission};
use grasp_coordinator::scheduler::{
    ClusterConfig, JobShape, Reduction, Scheduler, ShardJournal, ShardWriter, WorkerSource,
};
use grasp_coordinator::service::{ServeConfig, ServiceLimits, run};
use grasp_coordinator::store::{JobFilter, JobKind, NewJob, Store, StoreLocation, now_ms};
use grasp_core::plan::{PlanConfig, PlanOutputs};
use grasp_proto::convert::v2::{parameters_to_wire, part_to_wire};
use grasp_proto::v2;

use crate::args::PartArg;
use crate::bench::cluster::start_local_worker;
use crate::{BadFlags, CliError};

#[derive(Debug, Args)]
pub struct BenchStoreArgs {
    #[command(flatten)]
    pub part: PartArg,

    /// Perturbations of the job.
    #[arg(long, short = 'n', default_value_t = 25_000)]
    pub perturbations: u64,

    /// Perturbations per shard (the default makes 1,000 shards).
    #[arg(long, default_value_t = 25)]
    pub shard_size: u64,

    /// Local worker processes (one thread each).
    #[arg(long, default_value_t = 2)]
    pub workers: usize,

    /// Runs of each kind (the medians are reported).
    #[arg(long, default_value_t = 5)]
    pub repeats: usize,

    /// Jobs in the store that is listed.
    #[arg(long, default_value_t = 10_000)]
    pub listed: usize,
}

fn median(mut values: Vec<f64>) -> f64 {
    values.sort_by(f64::total_cmp);
    values.get(values.len() / 2).copied().unwrap_or(0.0)
}

pub fn run_bench(args: BenchStoreArgs) -> Result<(), CliError> {
    if !(1..=64).contains(&args.workers) {
        return Err(BadFlags::out_of_range("workers", args.workers, "from 1 to 64").into());
    }
    if !(1..=100).contains(&args.repeats) {
        return Err(BadFlags::out_of_range("repeats", args.repeats, "from 1 to 100").into());
    }
    if !(1..=1_000_000).contains(&args.listed) {
        return Err(BadFlags::out_of_range("listed", args.listed, "from 1 to 1000000").into());
    }
    grasp_coordinator::scheduler::check_shard_size_setting(args.shard_size)?;
    let part = crate::load_part(&args.part.part, &args.part.drawing)?;
    let config = PlanConfig {
        schedule: vec![args.perturbations],
        ..PlanConfig::default()
    };
    config.validate()?;
    let dir = tempfile::tempdir().context("cannot make a scratch folder")?;
    crate::runtime()?.block_on(async {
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
        let shards = args.perturbations.div_ceil(args.shard_size);
        recording(&args, &part, &config, &cluster, &dir, shards).await?;
        cache_hits(&args, &part, &config, cluster, &dir).await?;
        listing(&args, &dir)?;
        drop(workers);
        Ok::<(), CliError>(())
    })
}

/// The same job without and with a journal on a store file, alternately.
async fn recording(
    args: &BenchStoreArgs,
    part: &grasp_core::part::Part,
    config: &PlanConfig,
    cluster: &ClusterConfig,
    dir: &tempfile::TempDir,
    shards: u64,
) -> Result<(), CliError> {
    let scheduler = Scheduler::new(cluster.clone());
    let store = Arc::new(Store::open(&StoreLocation::File(
        dir.path().join("recording.sqlite"),
    ))?);
    let writer = ShardWriter::new(store.clone());
    let shape = JobShape::new(Reduction::Sync, Some(args.shard_size));
    let (mut bare, mut recorded) = (Vec::new(), Vec::new());
    // A first run warms the connections and the workers.
    for run in 0..=args.repeats {
        // Alternating which goes first, so neither gains from the other's warm-up.
        let order = if run % 2 == 0 {
            [false, true]
        } else {
            [true, false]
        };
        for journaled in order {
            let journal = journaled.then(|| {
                let id = format!("bench-{run}");
                store.insert_job(&bench_job(&id, config.perturbations()))?;
                Ok::<_, CliError>(Arc::new(ShardJournal::new(writer.clone(), id, Vec::new())))
            });
            let journal = journal.transpose()?;
            let started = Instant::now();
            scheduler
                .plan(
                    part,
                    config,
                    PlanOutputs::default(),
                    shape,
                    &|_| {},
                    journal,
                )
                .await
                .context("the job failed")?;
            let seconds = started.elapsed().as_secs_f64();
            if run > 0 {
                if journaled { &mut recorded } else { &mut bare }.push(seconds);
            }
        }
    }
    let (bare, recorded) = (median(bare), median(recorded));
    println!(
        "recording     {} perturbations in {shards} shards on {} workers: {:.3} s without a journal, {:.3} s with every shard recorded (median of {}): {:+.1}%",
        args.perturbations,
        args.workers,
        bare,
        recorded,
        args.repeats,
        (recorded / bare - 1.0) * 100.0
    );
    Ok(())
}

fn bench_job(id: &str, total: u64) -> NewJob {
    NewJob {
        id: id.to_owned(),
        kind: JobKind::Plan,
        spec: Vec::new(),
        matrix_in_result: false,
        cache_key: id.to_owned(),
        part_hash: String::new(),
        part_name: "bench".to_owned(),
        request: None,
        total,
        submitted_ms: now_ms(),
    }
}

/// The service on a store file: the job once, then again from the cache, timed at the client.
async fn cache_hits(
    args: &BenchStoreArgs,
    part: &grasp_core::part::Part,
    config: &PlanConfig,
    cluster: ClusterConfig,
    dir: &tempfile::TempDir,
) -> Result<(), CliError> {
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0")
        .await
        .context("cannot listen on loopback")?;
    let url = format!("http://{}", listener.local_addr().context("no address")?);
    let serve = ServeConfig {
        cluster,
        limits: ServiceLimits::default(),
        tls: None,
        store: Arc::new(Store::open(&StoreLocation::File(
            dir.path().join("service.sqlite"),
        ))?),
        shutdown_grace: Duration::ZERO,
        retention: None,
        observe: Default::default(),
    };
    let (stop, stopped) = tokio::sync::oneshot::channel::<()>();
    let server = tokio::spawn(run(listener, serve, async {
        let _ = stopped.await;
    }));
    let request = v2::SubmitPlanRequest {
        part: Some(part_to_wire(part)),
        parameters: Some(parameters_to_wire(config)),
        include_result_json: true,
        include_whisker_svg: true,
        ..v2::SubmitPlanRequest::default()
    };
    let mut client = Client::connect(&url, None, None).await?;
    let started = Instant::now();
    let job = client
        .submit(Submission::Plan(Box::new(request.clone())))
        .await?;
    let first = client.follow(job, &|_| {}).await?;
    let computed = started.elapsed().as_secs_f64();
    let mut hits = Vec::new();
    for _ in 0..args.repeats.max(3) * 4 {
        let started = Instant::now();
        let job = client
            .submit(Submission::Plan(Box::new(request.clone())))
            .await?;
        let again = client.follow(job, &|_| {}).await?;
        hits.push(started.elapsed().as_secs_f64());
        if again.job_id != first.job_id {
            return Err(
                anyhow::anyhow!("the repeat was computed again, not taken from the cache").into(),
            );
        }
    }
    let most = hits.iter().copied().fold(0.0, f64::max);
    println!(
        "cache hit     the same job again: {:.1} ms median, {:.1} ms at most over {} repeats (computed: {:.3} s)",
        median(hits.clone()) * 1e3,
        most * 1e3,
        hits.len(),
        computed
    );
    let _ = stop.send(());
    let _ = server.await;
    Ok(())
}

/// A store of `--listed` ended jobs, listed as `grasp jobs list` does (its default 100 newest)
/// and whole.
fn listing(args: &BenchStoreArgs, dir: &tempfile::TempDir) -> Result<(), CliError> {
    let store = Store::open(&StoreLocation::File(dir.path().join("listed.sqlite")))?;
    for i in 0..args.listed {
        store.insert_job(&bench_job(&format!("job-{i:08}"), 100))?;
        let ending = grasp_coordinator::store::Ending::Done {
            result: vec![0; 2048],
            matrix: None,
        };
        store.finish(&format!("job-{i:08}"), &ending, 100)?;
    }
    let time = |filter: &JobFilter| -> Result<(f64, usize), CliError> {
        let started = Instant::now();
        let listed = store.list(filter)?;
        Ok((started.elapsed().as_secs_f64() * 1e3, listed.len()))
    };
    let (newest, shown) = time(&JobFilter {
        limit: Some(100),
        ..JobFilter::default()
    })?;
    let (all, every) = time(&JobFilter::default())?;
    println!(
        "listing       a store of {} jobs: the newest {shown} in {newest:.1} ms, all {every} in {all:.1} ms",
        args.listed
    );
    Ok(())
}
