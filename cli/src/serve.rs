//! `grasp coordinator`: serve the Coordinator API; clients submit jobs that run through the
//! workers (see [`grasp_coordinator::service`]).

use anyhow::Context;

use super::args::ClusterArgs;
use super::{BadFlags, CliError};
use grasp_coordinator::service::{self, Observe, ServeConfig, ServiceLimits};
use grasp_coordinator::store::{Store, StoreLocation};

#[derive(Debug, clap::Args)]
pub struct CoordinatorArgs {
    /// Address to serve the Coordinator gRPC API on (port 0 picks a free port). A
    /// non-loopback address needs a token (--token-file, GRASP_TOKEN) or --insecure-no-auth.
    #[arg(long, default_value = "127.0.0.1:50050")]
    listen: std::net::SocketAddr,

    /// Serve Prometheus metrics at http://ADDR/metrics (off by default; the endpoint has no
    /// token: keep it on loopback or a network only the scraper reaches).
    #[arg(long, value_name = "ADDR")]
    metrics_listen: Option<std::net::SocketAddr>,

    /// Serve the job page at http://ADDR/ (off by default; its data needs the token, given
    /// to the page as http://ADDR/#token=TOKEN).
    #[arg(long, value_name = "ADDR")]
    http_listen: Option<std::net::SocketAddr>,

    /// Serve the API and the page on a non-loopback address without a token: anyone who
    /// reaches them can run and read jobs (or set GRASP_INSECURE_NO_AUTH=true).
    #[arg(long, env = "GRASP_INSECURE_NO_AUTH")]
    insecure_no_auth: bool,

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

    /// The job store: an SQLite file that keeps every job, its finished shards and its result
    /// across restarts (`:memory:` for a throwaway run). Default: grasp/jobs.sqlite under the
    /// user's data directory.
    #[arg(long, value_name = "PATH")]
    store: Option<String>,

    /// Delete ended jobs from the store this many days after they ended (checked hourly);
    /// 0 keeps them until `grasp jobs gc` or `delete`.
    #[arg(long, value_name = "DAYS", default_value_t = 30.0)]
    keep_days: f64,

    /// On SIGTERM, how long to let the shards in flight land (and be recorded) before
    /// exiting; unfinished jobs resume when a coordinator opens the store again.
    #[arg(long, value_name = "SECONDS", default_value_t = service::DEFAULT_SHUTDOWN_GRACE.as_secs_f64())]
    shutdown_grace: f64,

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

/// The store `--store` names (or the default one), opened for this coordinator.
pub fn open_store(store: Option<&str>) -> Result<Store, CliError> {
    let location = match store {
        Some(text) => StoreLocation::parse(text),
        None => StoreLocation::File(StoreLocation::default_file().ok_or_else(|| {
            BadFlags::combination("no user data directory to keep the job store in: give --store PATH (or --store :memory:)")
        })?),
    };
    Ok(Store::open(&location)?)
}

/// A positive number of seconds (or days), checked.
fn seconds(flag: &'static str, value: f64, max: f64) -> Result<std::time::Duration, CliError> {
    if !(value.is_finite() && (0.0..=max).contains(&value)) {
        return Err(BadFlags::out_of_range(flag, value, format!("from 0 to {max}")).into());
    }
    Ok(std::time::Duration::from_secs_f64(value))
}

/// A listener on `address`, or the flag error naming it.
pub async fn bind(address: std::net::SocketAddr) -> Result<tokio::net::TcpListener, CliError> {
    tokio::net::TcpListener::bind(address)
        .await
        .map_err(|source| BadFlags::CannotListen { address, source }.into())
}

/// A listener on `address` when one is asked for, announced on standard output as
/// `WHAT http://ADDRESS PATH` (before the gRPC address, which tests and scripts wait for).
async fn bind_announced(
    address: Option<std::net::SocketAddr>,
    what: &str,
    path: &str,
) -> Result<Option<tokio::net::TcpListener>, CliError> {
    let Some(address) = address else {
        return Ok(None);
    };
    let listener = bind(address).await?;
    let bound = listener
        .local_addr()
        .context("the listener has no address")?;
    println!("{what} http://{bound}{path}");
    Ok(Some(listener))
}

pub fn run(args: CoordinatorArgs) -> Result<(), CliError> {
    let limits = args.limits()?;
    let shutdown_grace = seconds("shutdown-grace", args.shutdown_grace, 3600.0)?;
    let keep = seconds("keep-days", args.keep_days, 36_500.0)?.mul_f64(86_400.0);
    let cluster = args.cluster.config()?.ok_or_else(|| {
        BadFlags::combination(
            "the coordinator needs workers: --workers host:port,... or --workers-dns name:port",
        )
    })?;
    let token_required = cluster.token.is_some();
    for address in std::iter::once(args.listen).chain(args.http_listen) {
        grasp_proto::observe::check_exposure(address, token_required, args.insecure_no_auth)
            .map_err(BadFlags::combination)?;
    }
    let store = std::sync::Arc::new(open_store(args.store.as_deref())?);
    eprintln!("job store: {}", store.location());
    crate::runtime()?.block_on(async {
        let listener = bind(args.listen).await?;
        let address = listener
            .local_addr()
            .context("the listener has no address")?;
        let observe = Observe {
            metrics: bind_announced(args.metrics_listen, "metrics on", "/metrics").await?,
            page: bind_announced(args.http_listen, "job page on", "/").await?,
        };
        println!("listening on {address}");
        tracing::info!(%address, "coordinator serving");
        let tls = args.tls_cert.clone().zip(args.tls_key.clone());
        let config = ServeConfig {
            cluster,
            limits,
            tls,
            store,
            shutdown_grace,
            retention: (!keep.is_zero()).then_some(keep),
            observe,
        };
        service::run(listener, config, grasp_proto::serve::shutdown_signal()).await?;
        Ok(())
    })
}
