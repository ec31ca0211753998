//! `grasp`: the user-facing command line, the only crate of the workspace that names clap.
//!
//! Exit status: 0 on success, 2 for bad input (an invalid part, an out-of-range parameter, an
//! unreadable input file, an output that cannot be written, a usage error), 1 when something
//! else fails (a worker pool that cannot finish the job, a full disk).

pub mod args;
pub mod bench;
mod error;
pub mod health;
pub mod import;
pub mod inspect;
pub mod jobs;
pub mod plan;
pub mod serve;
pub mod simulate;
pub mod study;
pub mod tolerance;

use std::io::IsTerminal;
use std::path::Path;
use std::process::ExitCode;

use clap::{Parser, Subcommand};
use grasp_coordinator::files;
use grasp_core::part::Part;

pub use error::{BadFlags, CliError, ServerError};

/// Grasp analysis and planning for toleranced parts with parallel-jaw grippers.
#[derive(Debug, Parser)]
#[command(name = "grasp", version, about, long_about = None)]
struct Cli {
    /// How log lines on standard error are written: text, or json (one object per line,
    /// with the job, shard and worker of the spans they happened in).
    #[arg(long, global = true, value_name = "FORMAT", default_value = "text")]
    log_format: grasp_proto::observe::LogFormat,

    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Import a drawing (DXF, SVG) into a part file: its outer boundary, flattened; holes
    /// reported and left out.
    Import(Box<import::ImportArgs>),
    /// Validate a part, print its key numbers and draw it with its tolerance and candidates.
    Inspect(Box<inspect::InspectArgs>),
    /// Plan grasps: Q for every candidate over sampled perturbations, the best grasp, and the
    /// whisker diagram.
    Plan(Box<plan::PlanArgs>),
    /// Bound part tolerances for a grasp: the largest near-edge, other-vertex (and COM)
    /// tolerances keeping its Q at or above a threshold, with the sweep of Q against them;
    /// `tolerance optimise`: the least-cost tolerance of every vertex for a target Q.
    Tolerance(Box<tolerance::ToleranceCommand>),
    /// Simulate grasps in rigid-body physics on the same perturbed parts as `plan`: the
    /// physics success rate with its 95% interval and failure phases, beside the model's Q.
    Simulate(Box<simulate::SimulateArgs>),
    /// The paper's experiments: sensitivity, convergence, nominal, adaptive, cloud.
    #[command(subcommand)]
    Study(Box<study::StudyCommand>),
    /// Serve the Coordinator API: clients submit jobs that run through the workers.
    Coordinator(Box<serve::CoordinatorArgs>),
    /// The grasp database: list, show, export, delete and collect the jobs of a
    /// coordinator's store, or follow one on a coordinator.
    #[command(subcommand)]
    Jobs(Box<jobs::JobsCommand>),
    /// Benchmarks.
    #[command(subcommand)]
    Bench(BenchCommand),
    /// Ask a worker or coordinator for its gRPC health (exit 0 when SERVING): for container
    /// health checks.
    Health(health::HealthArgs),
}

#[derive(Debug, Subcommand)]
enum BenchCommand {
    /// Sync, async and backup reduction on local workers and on emulated cloud nodes.
    Cluster(Box<bench::cluster::BenchClusterArgs>),
    /// The coordinator under a load of small jobs: jobs per second and latency percentiles.
    Load(Box<bench::load::BenchLoadArgs>),
    /// The job store: what recording every shard costs, a cache hit's time, a large store's
    /// listing.
    Store(Box<bench::store::BenchStoreArgs>),
}

/// One multi-threaded tokio runtime for a command that talks gRPC.
pub fn runtime() -> Result<tokio::runtime::Runtime, CliError> {
    tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
        .map_err(|e| {
            anyhow::Error::new(e)
                .context("cannot start the async runtime")
                .into()
        })
}

/// A progress bar over `total` `unit`s (perturbations, runs), shown only to a person watching:
/// `None` when `quiet` or standard error is not a terminal.
pub fn progress_bar(quiet: bool, total: u64, unit: &str) -> Option<indicatif::ProgressBar> {
    if quiet || !std::io::stderr().is_terminal() {
        return None;
    }
    let bar = indicatif::ProgressBar::new(total);
    if let Ok(style) = indicatif::ProgressStyle::with_template(&format!(
        "{{elapsed_precise}} [{{bar:40}}] {{pos}}/{{len}} {unit} ({{eta}} left)"
    )) {
        bar.set_style(style);
    }
    Some(bar)
}

/// Read and validate a part file, or import a drawing (by its extension, .dxf or .svg) with
/// its warnings on standard error; every failure is the user's input.
pub fn load_part(path: &Path, drawing: &args::DrawingArgs) -> Result<Part, CliError> {
    if grasp_cad::Format::of_path(path).is_some() {
        let imported = import_drawing(path, drawing)?;
        return Ok(imported.into_part());
    }
    if let Some(flag) = drawing.given().first() {
        return Err(BadFlags::combination(format!(
            "{flag} applies to drawings (.dxf, .svg), and {} is a part file",
            path.display()
        ))
        .into());
    }
    let text = files::read_bounded_text(path, files::MAX_PART_FILE_BYTES)?;
    Part::from_json_str(&text).map_err(|e| {
        files::BadInput(
            anyhow::Error::new(e).context(format!("{} is not a valid part", path.display())),
        )
        .into()
    })
}

/// Import a drawing, printing what the import noticed to standard error.
pub fn import_drawing(
    path: &Path,
    drawing: &args::DrawingArgs,
) -> Result<grasp_cad::Import, CliError> {
    let imported = grasp_cad::import_file(path, &drawing.settings())
        .map_err(|e| files::BadInput(anyhow::Error::new(e)))?;
    for warning in &imported.warnings {
        eprintln!("warning: {}: {warning}", path.display());
    }
    Ok(imported)
}

/// Read a part file or drawing and apply the tolerance flags on top of its tolerance.
pub fn load_part_with_tolerance(
    part: &args::PartArg,
    model: &args::ModelArgs,
) -> Result<Part, CliError> {
    let loaded = load_part(&part.part, &part.drawing)?;
    let tolerance = model.tolerance(loaded.tolerance());
    Ok(loaded.with_tolerance(tolerance)?)
}

/// Run the command line: parse, dispatch, report the error with its exit status.
pub fn main() -> ExitCode {
    let cli = Cli::parse();
    // The coordinator says what it serves; every other command only what goes wrong.
    let level = match cli.command {
        Command::Coordinator(_) => "info",
        _ => "warn",
    };
    grasp_proto::observe::init_logging(level, cli.log_format);
    let result = match cli.command {
        Command::Import(args) => import::run(*args),
        Command::Jobs(command) => jobs::run(*command),
        Command::Inspect(args) => inspect::run(*args),
        Command::Plan(args) => plan::run(*args),
        Command::Tolerance(command) => tolerance::run_command(*command),
        Command::Simulate(args) => simulate::run(*args),
        Command::Study(command) => study::run(*command),
        Command::Coordinator(args) => serve::run(*args),
        Command::Bench(BenchCommand::Cluster(args)) => bench::cluster::run(*args),
        Command::Bench(BenchCommand::Load(args)) => bench::load::run_bench(*args),
        Command::Bench(BenchCommand::Store(args)) => bench::store::run_bench(*args),
        Command::Health(args) => health::run(args),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(error) => {
            eprintln!("error: {error}");
            ExitCode::from(error.exit_status())
        }
    }
}
