//! `grasp-worker --listen ADDR [--threads T]`: run a stateless worker.
//!
//! Prints `listening on ADDR` (the bound address, useful with port 0) on standard output once it
//! accepts connections; stops gracefully on SIGTERM or Ctrl-C.

use std::net::SocketAddr;
use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context;
use clap::Parser;
use grasp_worker::{WorkerConfig, run};

/// Stateless worker: evaluates shards of perturbations for a grasp coordinator.
/// The most shards a worker takes at once (as a coordinator's --worker-slots, its peer).
const MAX_CONCURRENT_SHARDS: usize = 1024;

#[derive(Debug, Parser)]
#[command(name = "grasp-worker", version, about)]
struct Args {
    /// Address to serve the Worker gRPC service on (port 0 picks a free port).
    #[arg(long, default_value = "0.0.0.0:50051")]
    listen: SocketAddr,

    /// Threads evaluating shards (default: all cores).
    #[arg(long, default_value_t = 0)]
    threads: usize,

    /// Shards evaluated at once; more are refused with RESOURCE_EXHAUSTED.
    #[arg(long, default_value_t = 4)]
    max_concurrent_shards: usize,

    /// File holding the bearer token every call must carry (or set GRASP_TOKEN).
    #[arg(long, value_name = "FILE")]
    token_file: Option<PathBuf>,

    /// Serve TLS with this certificate chain (PEM); needs --tls-key.
    #[arg(long, value_name = "FILE", requires = "tls_key")]
    tls_cert: Option<PathBuf>,

    /// The private key (PEM) for --tls-cert.
    #[arg(long, value_name = "FILE", requires = "tls_cert")]
    tls_key: Option<PathBuf>,

    /// Largest gRPC message accepted or sent, in bytes.
    #[arg(long, default_value_t = 64 * 1024 * 1024)]
    max_message_bytes: usize,

    /// Seconds in-flight shards may go on after SIGTERM before they are halted (the process
    /// then ends about a second later).
    #[arg(long, value_name = "SECONDS", default_value_t = 10.0)]
    shutdown_grace: f64,

    /// Serve Prometheus metrics at http://ADDR/metrics (off by default; no token: keep it on
    /// loopback or a network only the scraper reaches).
    #[arg(long, value_name = "ADDR")]
    metrics_listen: Option<SocketAddr>,

    /// How log lines on standard error are written: text, or json (one object per line).
    #[arg(long, value_name = "FORMAT", default_value = "text")]
    log_format: grasp_proto::observe::LogFormat,
}

#[tokio::main]
async fn main() -> ExitCode {
    let args = Args::parse();
    grasp_proto::observe::init_logging("info", args.log_format);
    let result = async {
        grasp_core::params::check_threads(args.threads)?;
        if !(1..=MAX_CONCURRENT_SHARDS).contains(&args.max_concurrent_shards) {
            anyhow::bail!(
                "invalid max-concurrent-shards = {}: from 1 to {MAX_CONCURRENT_SHARDS} shards at once",
                args.max_concurrent_shards
            );
        }
        if !(args.shutdown_grace.is_finite() && (0.0..=3600.0).contains(&args.shutdown_grace)) {
            anyhow::bail!(
                "invalid shutdown-grace = {}: seconds from 0 to 3600",
                args.shutdown_grace
            );
        }
        let config = WorkerConfig {
            threads: args.threads,
            max_concurrent_shards: args.max_concurrent_shards,
            token: grasp_proto::auth::read_token(args.token_file.as_deref())?,
            max_message_bytes: args.max_message_bytes.max(1024),
            tls: args.tls_cert.clone().zip(args.tls_key.clone()),
            shutdown_grace: std::time::Duration::from_secs_f64(args.shutdown_grace),
            metrics: std::sync::Arc::default(),
        };
        // The metrics endpoint stops with the process.
        if let Some(address) = args.metrics_listen {
            let listener = tokio::net::TcpListener::bind(address)
                .await
                .with_context(|| format!("cannot listen on {address} for metrics"))?;
            println!("metrics on http://{}/metrics", listener.local_addr()?);
            let metrics = config.metrics.clone();
            let scrape = std::sync::Arc::new(move || metrics.encode());
            grasp_proto::observe::spawn_metrics(listener, scrape, std::future::pending());
        }
        let listener = tokio::net::TcpListener::bind(args.listen)
            .await
            .with_context(|| format!("cannot listen on {}", args.listen))?;
        let address = listener.local_addr()?;
        println!("listening on {address}");
        tracing::info!(%address, threads = config.threads, "worker serving");
        run(listener, config, grasp_proto::serve::shutdown_signal()).await
    }
    .await;
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::from(2)
        }
    }
}
