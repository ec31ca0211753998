//! `grasp`: the user-facing command line.
//!
//! Exit status: 0 on success, 2 for bad input (an invalid part, an out-of-range parameter, an
//! unreadable input file, a usage error), 1 when something else fails (for example the output
//! folder cannot be written).

mod args;
mod bench;
mod bench_load;
mod chart;
mod inspect;
mod output;
mod plan;
mod remote;
mod report;
mod scheduler;
mod server;
mod study;
mod svg;
mod tolerance;

use std::path::Path;
use std::process::ExitCode;

use clap::{Parser, Subcommand};
use grasp_core::part::Part;

/// Grasp analysis and planning for toleranced parts with parallel-jaw grippers.
#[derive(Debug, Parser)]
#[command(name = "grasp", version, about, long_about = None)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Validate a part, print its key numbers and draw it with its tolerance and candidates.
    Inspect(Box<inspect::InspectArgs>),
    /// Plan grasps: Q for every candidate over sampled perturbations, the best grasp, and the
    /// whisker diagram.
    Plan(Box<plan::PlanArgs>),
    /// Bound part tolerances for a grasp: the largest near-edge, other-vertex (and COM)
    /// tolerances keeping its Q at or above a threshold, with the sweep of Q against them.
    Tolerance(Box<tolerance::ToleranceArgs>),
    /// The paper's experiments: sensitivity, convergence, nominal, adaptive, cloud.
    #[command(subcommand)]
    Study(Box<study::StudyCommand>),
    /// Serve the Coordinator API: clients submit jobs that run through the workers.
    Coordinator(Box<CoordinatorArgs>),
    /// Benchmarks.
    #[command(subcommand)]
    Bench(BenchCommand),
    /// Ask a worker or coordinator for its gRPC health (exit 0 when SERVING): for container
    /// health checks.
    Health(HealthArgs),
}

#[derive(Debug, clap::Args)]
struct HealthArgs {
    /// The server, `host:port` or a URL.
    address: String,

    /// Seconds to wait for an answer.
    #[arg(long, default_value_t = 3.0)]
    timeout: f64,
}

fn health(args: HealthArgs) -> Result<(), CliError> {
    let url = if args.address.contains("://") {
        args.address.clone()
    } else {
        format!("http://{}", args.address)
    };
    let timeout = std::time::Duration::from_secs_f64(args.timeout.clamp(0.1, 600.0));
    let runtime = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .map_err(|e| CliError::Runtime(e.into()))?;
    runtime.block_on(async {
        let endpoint = tonic::transport::Endpoint::from_shared(url.clone())
            .map_err(|e| CliError::Input(anyhow::anyhow!("invalid address {url:?}: {e}")))?
            .connect_timeout(timeout)
            .timeout(timeout);
        let channel = endpoint
            .connect()
            .await
            .map_err(|e| CliError::Runtime(anyhow::anyhow!("cannot reach {url}: {e}")))?;
        let status = tonic_health::pb::health_client::HealthClient::new(channel)
            .check(tonic_health::pb::HealthCheckRequest::default())
            .await
            .map_err(|s| CliError::Runtime(anyhow::anyhow!("{url}: {}", s.message())))?
            .into_inner()
            .status;
        if status == tonic_health::pb::health_check_response::ServingStatus::Serving as i32 {
            println!("{url}: serving");
            Ok(())
        } else {
            Err(CliError::Runtime(anyhow::anyhow!(
                "{url}: not serving ({status})"
            )))
        }
    })
}

#[derive(Debug, Subcommand)]
enum BenchCommand {
    /// Sync, async and backup reduction on local workers and on emulated cloud nodes.
    Cluster(Box<bench::BenchClusterArgs>),
    /// The coordinator under a load of small jobs: jobs per second and latency percentiles.
    Load(Box<bench_load::BenchLoadArgs>),
}

#[derive(Debug, clap::Args)]
struct CoordinatorArgs {
    /// Address to serve the Coordinator gRPC API on (port 0 picks a free port).
    #[arg(long, default_value = "0.0.0.0:50050")]
    listen: std::net::SocketAddr,

    /// Serve the API over TLS with this certificate chain (PEM); needs --tls-key.
    #[arg(long, value_name = "FILE", requires = "tls_key")]
    tls_cert: Option<std::path::PathBuf>,

    /// The private key (PEM) for --tls-cert.
    #[arg(long, value_name = "FILE", requires = "tls_cert")]
    tls_key: Option<std::path::PathBuf>,

    /// Jobs running at once; more are refused with RESOURCE_EXHAUSTED.
    #[arg(long, value_name = "COUNT", default_value_t = 64)]
    max_jobs: usize,

    /// Memory one job may need (its success matrix, result and in-flight answers), in MiB;
    /// a larger job is refused with INVALID_ARGUMENT before any work is done.
    #[arg(long, value_name = "MIB", default_value_t = 1024)]
    max_job_memory: u64,

    /// Memory all running jobs and kept results may need together, in MiB; a job that does
    /// not fit (after dropping the oldest finished results) is refused with RESOURCE_EXHAUSTED.
    #[arg(long, value_name = "MIB", default_value_t = 4096)]
    max_memory: u64,

    #[command(flatten)]
    cluster: args::ClusterArgs,
}

impl CoordinatorArgs {
    fn limits(&self) -> Result<server::ServiceLimits, CliError> {
        const MIB: u64 = 1024 * 1024;
        if self.max_jobs == 0 || self.max_job_memory == 0 || self.max_memory == 0 {
            return Err(CliError::Input(anyhow::anyhow!(
                "--max-jobs, --max-job-memory and --max-memory must be at least 1"
            )));
        }
        if self.max_job_memory > self.max_memory {
            return Err(CliError::Input(anyhow::anyhow!(
                "--max-job-memory {} is more than --max-memory {}",
                self.max_job_memory,
                self.max_memory
            )));
        }
        Ok(server::ServiceLimits {
            max_jobs: self.max_jobs,
            max_job_bytes: self.max_job_memory.saturating_mul(MIB),
            max_total_bytes: self.max_memory.saturating_mul(MIB),
        })
    }
}

fn serve_coordinator(args: CoordinatorArgs) -> Result<(), CliError> {
    let limits = args.limits()?;
    let cluster = args.cluster.config()?.ok_or_else(|| {
        CliError::Input(anyhow::anyhow!(
            "the coordinator needs workers: --workers host:port,... or --workers-dns name:port"
        ))
    })?;
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
        .map_err(|e| CliError::Runtime(e.into()))?;
    runtime.block_on(async {
        let listener = tokio::net::TcpListener::bind(args.listen)
            .await
            .map_err(|e| {
                CliError::Input(anyhow::anyhow!("cannot listen on {}: {e}", args.listen))
            })?;
        let address = listener
            .local_addr()
            .map_err(|e| CliError::Runtime(e.into()))?;
        println!("listening on {address}");
        tracing::info!(%address, "coordinator serving");
        let tls = args.tls_cert.clone().zip(args.tls_key.clone());
        server::run(
            listener,
            cluster,
            limits,
            tls,
            grasp_proto::serve::shutdown_signal(),
        )
        .await
        .map_err(CliError::Runtime)
    })
}

/// An error and the exit status it deserves.
#[derive(Debug)]
pub enum CliError {
    /// The user's input is wrong: exit status 2.
    Input(anyhow::Error),
    /// Something else failed: exit status 1.
    Runtime(anyhow::Error),
}

/// Read and validate a part file; every failure is the user's input.
pub fn load_part(path: &Path) -> Result<Part, CliError> {
    let text =
        output::read_bounded_text(path, output::MAX_PART_FILE_BYTES).map_err(CliError::Input)?;
    Part::from_json_str(&text).map_err(|e| {
        CliError::Input(
            anyhow::Error::new(e).context(format!("{} is not a valid part", path.display())),
        )
    })
}

/// Read a part file and apply the tolerance flags on top of the file's tolerance.
pub fn load_part_with_tolerance(
    part: &args::PartArg,
    model: &args::ModelArgs,
) -> Result<Part, CliError> {
    let loaded = load_part(&part.part)?;
    let tolerance = model.tolerance(loaded.tolerance());
    loaded
        .with_tolerance(tolerance)
        .map_err(|e| CliError::Input(e.into()))
}

fn main() -> ExitCode {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("warn")),
        )
        .with_writer(std::io::stderr)
        .init();
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Inspect(args) => inspect::run(*args),
        Command::Plan(args) => plan::run(*args),
        Command::Tolerance(args) => tolerance::run(*args),
        Command::Study(command) => study::run(*command),
        Command::Coordinator(args) => serve_coordinator(*args),
        Command::Bench(BenchCommand::Cluster(args)) => bench::run(*args),
        Command::Bench(BenchCommand::Load(args)) => bench_load::run_bench(*args),
        Command::Health(args) => health(args),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(CliError::Input(e)) => {
            eprintln!("error: {e:#}");
            ExitCode::from(2)
        }
        Err(CliError::Runtime(e)) => {
            eprintln!("error: {e:#}");
            ExitCode::from(1)
        }
    }
}
