//! Section VI: sync, async and backup on emulated cloud nodes.

use std::path::PathBuf;

use clap::Args;

use crate::CliError;

use super::*;

#[derive(Debug, Args)]
pub struct CloudArgs {
    /// The part (default: examples/parts/l-bracket.json).
    #[arg(long, value_name = "FILE")]
    pub part: Option<PathBuf>,

    /// Emulated node counts.
    #[arg(long, value_delimiter = ',', default_value = "10,25,50,100,250,500")]
    pub nodes: Vec<usize>,

    /// Factor applied to every emulated delay.
    #[arg(long, default_value_t = 0.01)]
    pub time_scale: f64,

    #[arg(long, value_name = "DIR", default_value = "grasp-out/study-cloud")]
    pub out: PathBuf,

    #[arg(long, default_value_t = 1)]
    pub seed: u64,
}

pub(super) fn run(args: CloudArgs) -> Result<(), CliError> {
    if args.nodes.is_empty() || args.nodes.contains(&0) {
        return Err(
            BadFlags::combination("empty grid: --nodes needs node counts of at least 1").into(),
        );
    }
    let part = args
        .part
        .unwrap_or_else(|| PathBuf::from("examples/parts/l-bracket.json"));
    crate::bench::cluster::run(crate::bench::cluster::BenchClusterArgs {
        part: crate::args::PartArg::file(part),
        perturbations: 500,
        local_workers: Vec::new(),
        workers: None,
        shard_size: 25,
        local_perturbations: 0,
        emulate_nodes: args.nodes,
        time_scale: args.time_scale,
        seed: args.seed,
        out: args.out,
    })
}
