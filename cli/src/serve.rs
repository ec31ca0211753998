//! `grasp coordinator`: serve the Coordinator API; clients submit jobs that run through the
//! workers (see [`grasp_coordinator::service`]).

use anyhow::Context;

use super::args::ClusterArgs;
use super::{BadFlags, CliError};
use grasp_coordinator::service::{self, ServiceLimits};

#[derive(Debug, clap::Args)]
pub struct CoordinatorArgs {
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
    cluster: ClusterArgs,
}

impl CoordinatorArgs {
    fn limits(&self) -> Result<ServiceLimits, CliError> {
        const MIB: u64 = 1024 * 1024;
        if self.max_jobs == 0 || self.max_job_memory == 0 || self.max_memory == 0 {
            return Err(BadFlags::combination(
                "--max-jobs, --max-job-memory and --max-memory must be at least 1",
            )
            .into());
        }
        if self.max_job_memory > self.max_memory {
            return Err(BadFlags::combination(format!(
                "--max-job-memory {} is more than --max-memory {}",
                self.max_job_memory, self.max_memory
            ))
            .into());
        }
        Ok(ServiceLimits {
            max_jobs: self.max_jobs,
            max_job_bytes: self.max_job_memory.saturating_mul(MIB),
            max_total_bytes: self.max_memory.saturating_mul(MIB),
        })
    }
}

pub fn run(args: CoordinatorArgs) -> Result<(), CliError> {
    let limits = args.limits()?;
    let cluster = args.cluster.config()?.ok_or_else(|| {
        BadFlags::combination(
            "the coordinator needs workers: --workers host:port,... or --workers-dns name:port",
        )
    })?;
    crate::runtime()?.block_on(async {
        let listener = tokio::net::TcpListener::bind(args.listen)
            .await
            .map_err(|source| BadFlags::CannotListen {
                address: args.listen,
                source,
            })?;
        let address = listener
            .local_addr()
            .context("the listener has no address")?;
        println!("listening on {address}");
        tracing::info!(%address, "coordinator serving");
        let tls = args.tls_cert.clone().zip(args.tls_key.clone());
        service::run(
            listener,
            cluster,
            limits,
            tls,
            grasp_proto::serve::shutdown_signal(),
        )
        .await?;
        Ok(())
    })
}
