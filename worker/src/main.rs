//! `grasp-worker`: the stateless worker of the distributed grasp analysis.
//!
//! The worker evaluates shards of perturbations for a coordinator over gRPC. The service itself
//! is the distributed-execution milestone (see docs/architecture.md); until it lands, this
//! binary accepts its documented flags and says plainly that it cannot serve yet, so that
//! deployment files can already name it.

use std::net::SocketAddr;
use std::process::ExitCode;

use clap::Parser;

/// Stateless worker: evaluates shards of perturbations for a grasp coordinator.
#[derive(Debug, Parser)]
#[command(name = "grasp-worker", version, about)]
struct Args {
    /// Address to serve the Worker gRPC service on.
    #[arg(long, default_value = "0.0.0.0:50051")]
    listen: SocketAddr,

    /// Threads used to evaluate a shard (default: all cores).
    #[arg(long)]
    threads: Option<usize>,
}

fn main() -> ExitCode {
    let args = Args::parse();
    eprintln!(
        "grasp-worker {}: the Worker service is not available in this build yet (asked to listen on {}); run `grasp inspect` in-process instead",
        env!("CARGO_PKG_VERSION"),
        args.listen
    );
    let _ = args.threads;
    ExitCode::from(1)
}
