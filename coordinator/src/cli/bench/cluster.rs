//! `grasp bench cluster`: synchronous, asynchronous and backup reduction compared, on real
//! local worker processes and on emulated cloud nodes.
//!
//! Emulated nodes are real Worker gRPC servers in this process, each computing its real shards
//! (on one shared thread pool) and adding the cloud's delays: a node start-up overhead before
//! its first answer and a per-shard runtime jitter. The delay model is fitted to the paper's
//! Section VI-D and Table II: start-up at least 41.6 s and up to about 133 s, with a spread that
//! grows with the node count (per-node runtime spread 7.9% of the mean at 10 nodes, 20.3% at
//! 500). Every delay is multiplied by `--time-scale` (default 1/100, so 41.6 s becomes 416 ms)
//! so that hundreds of nodes fit on two cores while the emulated delays still dominate the real
//! overheads of running them all in one process. Every run's result is checked bit-identical to
//! the in-process run (async runs against a recomputation of the shards they used).

use std::path::PathBuf;
use std::time::{Duration, Instant};

use anyhow::Context;
use clap::Args;
use grasp_core::part::Part;
use grasp_core::plan::{PlanConfig, PlanOutputs, PlanResult, plan};

use crate::cli::args::{PartArg, check_shard_size};
use crate::cli::io::{check_output_dir, write_all_or_nothing};
use crate::cli::{BadFlags, CliError};
use crate::render::bench::{SpeedupRun, speedup_chart};
use crate::report::table::{csv_text, fixed, fixed_or_empty};
use crate::scheduler::{AsyncReport, ClusterConfig, Reduction, WorkerSource, plan_on_cluster};

#[derive(Debug, Args)]
pub struct BenchClusterArgs {
    #[command(flatten)]
    pub part: PartArg,

    /// Perturbations per job (the paper's Table II: 500, divided evenly over the nodes).
    #[arg(long, short = 'n', default_value_t = 500)]
    pub perturbations: u64,

    /// Local worker-process counts to run (each with one thread); 0 skips the local runs.
    #[arg(long, value_delimiter = ',', default_value = "1,2")]
    pub local_workers: Vec<usize>,

    /// Run the worker-count comparison on these running workers (`host:port,...`, e.g. worker
    /// containers) instead of starting local processes: each `--local-workers` count takes
    /// the first that many. Rows are marked `remote`.
    #[arg(long, value_name = "HOST:PORT,...", value_delimiter = ',')]
    pub workers: Option<Vec<String>>,

    /// Perturbations per shard in the local (and remote) runs.
    #[arg(long, value_name = "ROWS", default_value_t = 25)]
    pub shard_size: u64,

    /// Perturbations for the local runs (large enough that one worker takes seconds).
    #[arg(long, default_value_t = 100_000)]
    pub local_perturbations: u64,

    /// Emulated node counts; 0 skips the emulation.
    #[arg(long, value_delimiter = ',', default_value = "10,25,50,100,250,500")]
    pub emulate_nodes: Vec<usize>,

    /// Factor applied to every emulated delay.
    #[arg(long, default_value_t = 0.01)]
    pub time_scale: f64,

    /// Seed of the jobs and of the delay model.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,

    /// Output folder for bench.csv and speedup.svg.
    #[arg(long, default_value = "grasp-out/bench-cluster")]
    pub out: PathBuf,
}

/// One measured run: a row of bench.csv.
#[derive(Debug, Clone, serde::Serialize)]
pub(super) struct Row {
    pub(super) kind: &'static str,
    pub(super) nodes: usize,
    pub(super) mode: &'static str,
    #[serde(serialize_with = "fixed::<6, _>")]
    pub(super) seconds: f64,
    #[serde(serialize_with = "fixed::<4, _>")]
    pub(super) speedup: f64,
    #[serde(serialize_with = "fixed_or_empty::<4, _>")]
    pub(super) overhead_ms_per_shard: Option<f64>,
    /// Emulated runs: speedup of the nodes' computation alone, on average and for the slowest
    /// node (the paper's Figs. 16 and 17, without start-up).
    #[serde(serialize_with = "fixed_or_empty::<3, _>")]
    pub(super) compute_speedup_mean: Option<f64>,
    #[serde(serialize_with = "fixed_or_empty::<3, _>")]
    pub(super) compute_speedup_worst: Option<f64>,
    pub(super) identical: bool,
}

fn sibling_binary(name: &str) -> anyhow::Result<PathBuf> {
    let exe = std::env::current_exe().context("cannot find this program")?;
    let path = exe
        .parent()
        .map(|dir| dir.join(format!("{name}{}", std::env::consts::EXE_SUFFIX)))
        .context("this program has no folder")?;
    anyhow::ensure!(
        path.exists(),
        "{} not found next to grasp (build it with cargo build --release)",
        path.display()
    );
    Ok(path)
}

/// Whether a distributed result has the in-process numbers: all of them for sync and backup;
/// for async, per grasp exactly the successes the in-process success matrix (`reference` must
/// carry it) holds on the index ranges the run recorded, and those ranges as trials.
pub(super) fn matches_reference(
    result: &PlanResult,
    async_report: Option<&AsyncReport>,
    reference: &PlanResult,
) -> bool {
    let Some(report) = async_report else {
        return result.grasps == reference.grasps
            && result.best == reference.best
            && result.perturbations == reference.perturbations;
    };
    let Some(matrix) = &reference.matrix else {
        return false;
    };
    let rows: u64 = report.used.iter().map(|&(lo, hi)| hi - lo).sum();
    result.perturbations.used == rows
        && result.grasps.iter().enumerate().all(|(g, r)| {
            let successes = report
                .used
                .iter()
                .flat_map(|&(lo, hi)| lo..hi)
                .filter(|&k| matrix.get(k, g))
                .count() as u64;
            r.trials == rows && r.successes == successes
        })
}

/// One job through the workers at `addresses`: its result, async report and wall time.
pub(super) async fn run_job(
    part: &Part,
    config: &PlanConfig,
    addresses: Vec<String>,
    shard_size: u64,
    reduction: Reduction,
) -> anyhow::Result<(PlanResult, Option<AsyncReport>, f64)> {
    let cluster = ClusterConfig {
        workers: WorkerSource::List(addresses),
        shard_size,
        ..ClusterConfig::default()
    };
    let started = Instant::now();
    let outcome = plan_on_cluster(
        part,
        config,
        PlanOutputs::default(),
        &cluster,
        reduction,
        &|_| {},
    )
    .await?;
    Ok((
        outcome.result,
        outcome.async_report,
        started.elapsed().as_secs_f64(),
    ))
}

pub fn run(mut args: BenchClusterArgs) -> Result<(), CliError> {
    check_args(&mut args)?;
    let part = crate::cli::load_part(&args.part.part)?;
    check_output_dir(&args.out)?;
    let runtime = crate::cli::runtime()?;
    let mut rows = Vec::new();
    if !args.local_workers.is_empty() {
        rows.extend(runtime.block_on(local_runs(&args, &part))?);
    }
    if !args.emulate_nodes.is_empty() {
        rows.extend(runtime.block_on(super::emulated::emulated_runs(&args, &part))?);
    }
    for r in &rows {
        println!(
            "{:<9} {:>4} nodes  {:<7} {:>9.3} s  speedup {:>7.2}{}  {}",
            r.kind,
            r.nodes,
            r.mode,
            r.seconds,
            r.speedup,
            r.overhead_ms_per_shard
                .map_or(String::new(), |o| format!("  overhead {o:.3} ms/shard")),
            if r.identical {
                "identical"
            } else {
                "DIFFERENT"
            }
        );
    }
    let csv_path = args.out.join("bench.csv");
    let plot_path = args.out.join("speedup.svg");
    let csv = csv_text(&rows)?;
    write_all_or_nothing(&[
        (&csv_path, csv.as_bytes()),
        (&plot_path, speedup_plot(&rows).as_bytes()),
    ])?;
    println!("wrote {} and {}", csv_path.display(), plot_path.display());
    if rows.iter().any(|r| !r.identical) {
        return Err(
            anyhow::anyhow!("a distributed result differed from the in-process one").into(),
        );
    }
    Ok(())
}

/// The flags, checked (and the zero counts dropped) before any work.
fn check_args(args: &mut BenchClusterArgs) -> Result<(), CliError> {
    args.local_workers.retain(|&n| n > 0);
    args.emulate_nodes.retain(|&n| n > 0);
    check_shard_size(args.shard_size)?;
    if let Some(workers) = &args.workers {
        let most = args.local_workers.iter().copied().max().unwrap_or(0);
        if workers.iter().any(|w| w.trim().is_empty()) || workers.len() < most {
            return Err(BadFlags::combination(format!(
                "--workers lists {} workers; --local-workers needs {most}",
                workers.len()
            ))
            .into());
        }
    }
    if !(args.time_scale.is_finite() && args.time_scale > 0.0 && args.time_scale <= 1.0) {
        return Err(
            BadFlags::out_of_range("time-scale", args.time_scale, "a factor in (0, 1]").into(),
        );
    }
    Ok(())
}

pub(super) fn config(n: u64, seed: u64) -> PlanConfig {
    PlanConfig {
        schedule: vec![n],
        seed,
        threads: 1,
        ..PlanConfig::default()
    }
}

async fn local_runs(args: &BenchClusterArgs, part: &Part) -> anyhow::Result<Vec<Row>> {
    let n = args.local_perturbations;
    let config = config(n, args.seed);
    let shard_size = args.shard_size;
    let shards = n.div_ceil(shard_size) as f64;
    let started = Instant::now();
    let reference = plan(part, &config, PlanOutputs { matrix: true }, &|_| {})?;
    let in_process = started.elapsed().as_secs_f64();
    let most = args.local_workers.iter().copied().max().unwrap_or(0);
    let mut children = Vec::new();
    let mut addresses = args.workers.clone().unwrap_or_default();
    let kind = if args.workers.is_some() {
        "remote"
    } else {
        "local"
    };
    for _ in addresses.len()..most {
        let (child, address) = start_local_worker().await?;
        addresses.push(address);
        children.push(child);
    }
    let mut rows = Vec::new();
    let mut one_worker: [f64; 3] = [0.0; 3];
    for &count in &args.local_workers {
        for (m, (mode, reduction)) in [
            ("sync", Reduction::Sync),
            (
                "async",
                Reduction::Async {
                    shards: (shards * 0.8) as usize,
                },
            ),
            ("backup", Reduction::Backup),
        ]
        .into_iter()
        .enumerate()
        {
            let (result, async_report, seconds) = run_job(
                part,
                &config,
                addresses[..count].to_vec(),
                shard_size,
                reduction,
            )
            .await?;
            if count == 1 {
                one_worker[m] = seconds;
            }
            let same = matches_reference(&result, async_report.as_ref(), &reference);
            rows.push(Row {
                kind,
                nodes: count,
                mode,
                seconds,
                speedup: if one_worker[m] > 0.0 {
                    one_worker[m] / seconds
                } else {
                    1.0
                },
                compute_speedup_mean: None,
                compute_speedup_worst: None,
                overhead_ms_per_shard: (count == 1 && m == 0)
                    .then(|| (seconds - in_process) / shards * 1e3),
                identical: same,
            });
        }
    }
    drop(children);
    Ok(rows)
}

/// A `grasp-worker` process with one thread on a free loopback port (killed when dropped), and
/// its address.
pub async fn start_local_worker() -> anyhow::Result<(tokio::process::Child, String)> {
    let mut child = tokio::process::Command::new(sibling_binary("grasp-worker")?)
        .args(["--listen", "127.0.0.1:0", "--threads", "1"])
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::null())
        .kill_on_drop(true)
        .spawn()
        .context("cannot start grasp-worker")?;
    let stdout = child.stdout.take().context("no worker stdout")?;
    let mut lines = tokio::io::AsyncBufReadExt::lines(tokio::io::BufReader::new(stdout));
    let line = tokio::time::timeout(Duration::from_secs(20), lines.next_line())
        .await
        .context("the worker did not start")??
        .context("the worker said nothing")?;
    let address = line
        .strip_prefix("listening on ")
        .context("unexpected worker output")?
        .to_owned();
    Ok((child, address))
}

/// Speedup against nodes, one line per (kind, mode).
fn speedup_plot(rows: &[Row]) -> String {
    let runs: Vec<SpeedupRun> = rows
        .iter()
        .map(|r| SpeedupRun {
            kind: r.kind,
            mode: r.mode,
            nodes: r.nodes,
            speedup: r.speedup,
        })
        .collect();
    speedup_chart(&runs)
}
