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
use grasp_core::plan::{PlanOutputs, plan};

use crate::args::PartArg;
use crate::{BadFlags, CliError};
use grasp_coordinator::files::{check_output_dir, write_all_or_nothing};
use grasp_coordinator::render::bench::{SpeedupRun, speedup_chart};
use grasp_coordinator::report::table::csv_text;
use grasp_coordinator::scheduler::{Reduction, check_shard_size_setting};

use super::emulated::{EmulatedBench, emulated_runs};
use super::runs::{Row, config, matches_reference, run_job};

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

pub fn run(mut args: BenchClusterArgs) -> Result<(), CliError> {
    check_args(&mut args)?;
    let part = crate::load_part(&args.part.part, &args.part.drawing)?;
    check_output_dir(&args.out)?;
    let runtime = crate::runtime()?;
    let mut rows = Vec::new();
    if !args.local_workers.is_empty() {
        rows.extend(runtime.block_on(local_runs(&args, &part))?);
    }
    if !args.emulate_nodes.is_empty() {
        let emulated = EmulatedBench {
            perturbations: args.perturbations,
            seed: args.seed,
            emulate_nodes: &args.emulate_nodes,
            time_scale: args.time_scale,
        };
        rows.extend(runtime.block_on(emulated_runs(&emulated, &part))?);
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
    check_shard_size_setting(args.shard_size)?;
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
