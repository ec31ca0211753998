//! `grasp study ...`: the paper's experiments, and the model against physics, as commands.
//! Each study writes CSV files, SVG plots or a short Markdown summary into its output folder,
//! shows progress on a terminal, runs its plans in-process or through workers (`--workers`,
//! `--workers-dns`), and is deterministic for a seed (apart from the runtime columns).

use std::path::{Path, PathBuf};
use std::time::Instant;

use clap::{Args, Subcommand};
use grasp_core::candidates::{CandidateConfig, evenly_spaced_angles};
use grasp_core::part::Part;
use grasp_core::plan::{PlanConfig, PlanOutputs, PlanResult, plan};

use crate::args::ClusterArgs;
use crate::{BadFlags, CliError, load_part};
use grasp_coordinator::files::{check_output_dir, ensure_dir, write_files};
use grasp_coordinator::scheduler::{ClusterConfig, Reduction, plan_on_cluster};

mod adaptive;
mod bandits;
mod cloud;
mod convergence;
mod fidelity;
mod grid;

pub use adaptive::AdaptiveArgs;
pub use bandits::BanditsArgs;
pub use cloud::CloudArgs;
pub use convergence::ConvergenceArgs;
pub use fidelity::FidelityArgs;
pub use grid::GridArgs;
use grid::GridStudy;

#[derive(Debug, Subcommand)]
pub enum StudyCommand {
    /// Section V-C: Q*, runtime and grasp count over the grid d_C x rho x |Phi| per part, with a
    /// Table I-style summary.
    Sensitivity(GridArgs),
    /// Section V-D: Q* against the number of perturbations (one run, read at every prefix),
    /// where g* settles, and the suggested stopping rule evaluated (Fig. 10).
    Convergence(ConvergenceArgs),
    /// Section V-B: how nominally successful grasps fare under uncertainty, over the grid.
    Nominal(GridArgs),
    /// Section V-F: one elimination step simulated exactly for every M_1 and R (Figs. 14, 15).
    Adaptive(AdaptiveArgs),
    /// Section VI: sync / async / backup on emulated cloud nodes (Figs. 16-18, Table II).
    Cloud(CloudArgs),
    /// The model against rigid-body physics: agreement, broken lower bounds, where the model
    /// is too conservative, recall, and the rank correlation of Q with the physics.
    Fidelity(FidelityArgs),
    /// Best-grasp search: uniform, the paper's elimination and the certified race against a
    /// reference run, on every part and many seeds: evaluations used and wrong picks.
    Bandits(BanditsArgs),
}

/// What every study takes.
#[derive(Debug, Args)]
pub struct CommonArgs {
    /// Part files (default: every part in examples/parts).
    #[arg(long, value_name = "FILE,...", value_delimiter = ',')]
    pub parts: Option<Vec<PathBuf>>,

    /// Output folder (default: grasp-out/study-NAME).
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,

    #[arg(long, default_value_t = 1)]
    pub seed: u64,

    /// No progress bar.
    #[arg(long, short = 'q')]
    pub quiet: bool,

    #[command(flatten)]
    pub cluster: ClusterArgs,
}

pub fn run(command: StudyCommand) -> Result<(), CliError> {
    match command {
        StudyCommand::Sensitivity(args) => grid::run(&args, GridStudy::Sensitivity),
        StudyCommand::Nominal(args) => grid::run(&args, GridStudy::Nominal),
        StudyCommand::Convergence(args) => convergence::run(&args),
        StudyCommand::Adaptive(args) => adaptive::run(&args),
        StudyCommand::Cloud(args) => cloud::run(args),
        StudyCommand::Fidelity(args) => fidelity::run(&args),
        StudyCommand::Bandits(args) => bandits::run(&args),
    }
}

/// The study's parts, loaded (all of them checked before any work starts).
fn parts(common: &CommonArgs) -> Result<Vec<Part>, CliError> {
    let files = match &common.parts {
        Some(list) if list.is_empty() || list.iter().any(|p| p.as_os_str().is_empty()) => {
            return Err(BadFlags::Empty {
                flag: "--parts",
                needs: "at least one file",
            }
            .into());
        }
        Some(list) => list.clone(),
        None => {
            let folder = Path::new("examples/parts");
            let mut found: Vec<PathBuf> = std::fs::read_dir(folder)
                .map_err(|e| {
                    BadFlags::combination(format!(
                        "no --parts given and {} cannot be read: {e}",
                        folder.display()
                    ))
                })?
                .filter_map(|e| e.ok().map(|e| e.path()))
                .filter(|p| p.extension().is_some_and(|x| x == "json"))
                .collect();
            found.sort();
            found
        }
    };
    files
        .iter()
        .map(|f| load_part(f, &crate::args::DrawingArgs::default()))
        .collect()
}

fn out_dir(common: &CommonArgs, name: &str) -> Result<PathBuf, CliError> {
    let out = common
        .out
        .clone()
        .unwrap_or_else(|| Path::new("grasp-out").join(format!("study-{name}")));
    // A folder that cannot be written is the user's to fix, and is found before any work.
    check_output_dir(&out)?;
    ensure_dir(&out)?;
    Ok(out)
}

/// Runs plans in-process or through the workers given.
struct Runner {
    cluster: Option<ClusterConfig>,
    runtime: Option<tokio::runtime::Runtime>,
    bar: Option<indicatif::ProgressBar>,
}

impl Runner {
    fn new(common: &CommonArgs, runs: u64) -> Result<Runner, CliError> {
        let cluster = common.cluster.config()?;
        let runtime = match cluster {
            Some(_) => Some(crate::runtime()?),
            None => None,
        };
        let bar = crate::progress_bar(common.quiet, runs, "runs");
        Ok(Runner {
            cluster,
            runtime,
            bar,
        })
    }

    /// One plan and its evaluation time in milliseconds.
    fn plan(
        &self,
        part: &Part,
        config: &PlanConfig,
        matrix: bool,
    ) -> Result<(PlanResult, f64), CliError> {
        config.validate()?;
        let outputs = PlanOutputs { matrix };
        let started = Instant::now();
        let result = match (&self.cluster, &self.runtime) {
            (Some(cluster), Some(runtime)) => runtime
                .block_on(plan_on_cluster(
                    part,
                    config,
                    outputs,
                    cluster,
                    Reduction::Sync,
                    &|_| {},
                ))
                .map(|outcome| outcome.result)?,
            _ => plan(part, config, outputs, &|_| {})?,
        };
        let ms = started.elapsed().as_secs_f64() * 1e3;
        if let Some(bar) = &self.bar {
            bar.inc(1);
        }
        Ok((result, ms))
    }

    fn finish(&self) {
        if let Some(bar) = &self.bar {
            bar.finish_and_clear();
        }
    }
}

fn base_config(seed: u64, n: u64) -> PlanConfig {
    PlanConfig {
        schedule: vec![n],
        seed,
        ..PlanConfig::default()
    }
}

fn with_grid(config: &PlanConfig, dc: f64, rho: f64, angles: usize) -> PlanConfig {
    PlanConfig {
        candidates: CandidateConfig {
            filter_distance: dc,
            density: rho,
            angles_deg: evenly_spaced_angles(angles, 15.0),
        },
        ..config.clone()
    }
}

fn write_all(out: &Path, files: &[(&str, String)]) -> Result<(), CliError> {
    Ok(write_files(out, files)?)
}
