//! `grasp plan`: run the planner in-process and write `result.json`, `whisker.svg` and,
//! optionally, the success matrix.

mod physics;
pub mod remote;

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::Context;
use clap::Args;
use grasp_core::params::InvalidParameter;
use grasp_core::part::Part;
use grasp_core::plan::{
    InvalidReduction, PlanConfig, PlanOutputs, PlanResult, PlanSettings, Progress, Reduction,
    ReductionKind, StrategyKind, plan,
};
use grasp_core::sampling::SamplerConfig;

use crate::args::ClusterArgs;
use crate::args::{ModelArgs, PartArg, RuleArgs, SimArgs};
use crate::{BadFlags, CliError, load_part_with_tolerance};
use grasp_coordinator::files::{check_output_dir, check_output_file, safe_folder_name};
use grasp_coordinator::render::whisker::whisker;
use grasp_coordinator::report::physics::with_physics;
use grasp_coordinator::report::{
    Distributed, SearchEntry, matrix_bytes, result_file, write_plan_outputs,
};
use grasp_coordinator::scheduler::{AsyncReport, ClusterConfig, WorkerReport, plan_on_cluster};
use grasp_sim::config::SimConfig;
use grasp_sim::plan::{PhysicsJob, physics_race_config};

#[derive(Debug, Args)]
pub struct PlanArgs {
    #[command(flatten)]
    pub part: PartArg,

    #[command(flatten)]
    pub model: ModelArgs,

    /// Number of perturbations N, in one round (default 100, `grasp_core::plan::defaults`;
    /// with --schedule, N is the schedule's sum and -n, if given, must equal it).
    #[arg(long, short = 'n', value_name = "N")]
    pub perturbations: Option<u64>,

    /// Adaptive schedule M_1,M_2,...: perturbations per round (their sum replaces N).
    #[arg(long, value_name = "M1,M2,...", value_delimiter = ',')]
    pub schedule: Option<Vec<u64>>,

    /// Fraction R of the active grasps removed after each round but the last, in [0, 1)
    /// (default 0; above 0 it means --strategy elimination).
    #[arg(
        long = "elimination",
        short = 'R',
        allow_negative_numbers = true,
        value_name = "R"
    )]
    pub elimination: Option<f64>,

    #[command(flatten)]
    pub search: SearchArgs,

    /// Worker threads (0: all cores). Results do not depend on it.
    #[arg(long, value_name = "T", default_value_t = 0)]
    pub threads: usize,

    #[command(flatten)]
    pub rules: RuleArgs,

    /// Draws tried per perturbation index before it counts as invalid.
    #[arg(long, value_name = "COUNT", default_value_t = SamplerConfig::default().max_attempts)]
    pub max_attempts: u32,

    /// Output folder (default: grasp-out/<part name>/).
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,

    /// Also write the success matrix (perturbations x grasps, bit-packed; docs/result-format.md).
    #[arg(long, value_name = "FILE")]
    pub matrix: Option<PathBuf>,

    /// Print nothing but errors.
    #[arg(long, short = 'q')]
    pub quiet: bool,

    #[command(flatten)]
    pub cluster: ClusterArgs,

    #[command(flatten)]
    pub remote: crate::args::RemoteArgs,

    /// How shards are reduced with --workers: sync (all), async (the first --first shards to
    /// finish), backup (all, with speculative copies of stragglers).
    #[arg(long, default_value = "sync", value_parser = parse_mode)]
    pub mode: ReductionKind,

    /// With --mode async: how many shards to wait for.
    #[arg(long, value_name = "SHARDS")]
    pub first: Option<usize>,

    /// Who picks the grasp: model (Q, the model's lower bound, on every perturbation; the
    /// default) or physics (also each candidate's simulated success rate P on the same
    /// perturbations, the best found by the certified race on simulated outcomes, with Q
    /// beside it: docs/model.md, "Physics in the plan").
    #[arg(long, value_enum, default_value_t = Judge::Model)]
    pub judge: Judge,

    /// With --judge physics: the simulation's constants.
    #[command(flatten)]
    pub sim: SimArgs,
}

/// Who picks a plan's grasp.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Judge {
    /// The model's Q, a lower bound on the success rate.
    Model,
    /// Physics' P, a simulated success rate, with Q beside it.
    Physics,
}

fn parse_mode(text: &str) -> Result<ReductionKind, InvalidReduction> {
    text.parse()
}

/// How a plan spends its perturbations (docs/model.md, "Certified search").
#[derive(Debug, Args)]
pub struct SearchArgs {
    /// uniform (every grasp on every perturbation; the default), elimination (the paper's
    /// schedule and -R; the default when -R is above 0), race (batched rounds until the best
    /// grasp is certified within --epsilon with probability 1 - --delta), or thompson
    /// (Thompson sampling: --top grasps a round drawn from their posteriors, a fixed budget,
    /// no guarantee).
    #[arg(long, value_name = "STRATEGY", value_parser = parse_strategy)]
    pub strategy: Option<StrategyKind>,

    /// Race: how far below the best the grasp returned may be (default 0.02), in [0, 1); 0
    /// asks for the strictly best grasp.
    #[arg(long, allow_negative_numbers = true, value_name = "EPSILON")]
    pub epsilon: Option<f64>,

    /// Race: the probability that the certificate is wrong (default 0.05), in (0, 1).
    #[arg(long, allow_negative_numbers = true, value_name = "DELTA")]
    pub delta: Option<f64>,

    /// Race, thompson: perturbations per round (default 20).
    #[arg(long, value_name = "N")]
    pub batch: Option<u64>,

    /// Race, thompson: the budget in perturbations; a race reports it when it stops there
    /// uncertified (default 10000), Thompson sampling always spends it (default 2000).
    #[arg(long, value_name = "N")]
    pub max_perturbations: Option<u64>,

    /// Thompson: grasps evaluated per round, those with the highest posterior samples
    /// (default 5).
    #[arg(long, value_name = "K")]
    pub top: Option<usize>,
}

fn parse_strategy(text: &str) -> Result<StrategyKind, InvalidParameter> {
    text.parse()
}

impl PlanArgs {
    /// The settings these flags give for `part`, for `PlanSettings::resolve`.
    pub fn settings_for(&self, part: &Part) -> Result<PlanSettings, CliError> {
        let model = self.model.settings_for(part)?;
        Ok(PlanSettings {
            perturbations: self.perturbations,
            schedule: self.schedule.clone(),
            elimination: self.elimination,
            strategy: self.search.strategy,
            epsilon: self.search.epsilon,
            delta: self.search.delta,
            batch: self.search.batch,
            max_perturbations: self.search.max_perturbations,
            top: self.search.top,
            max_attempts: Some(self.max_attempts),
            threads: Some(self.threads),
            ..self.rules.apply(model)
        })
    }

    /// The configuration these flags give for `part`, checked.
    pub fn config_for(&self, part: &Part) -> Result<PlanConfig, CliError> {
        Ok(self.settings_for(part)?.resolve()?)
    }
}

pub fn run(args: PlanArgs) -> Result<(), CliError> {
    let started = Instant::now();
    let part = load_part_with_tolerance(&args.part, &args.model)?;
    let config = args.config_for(&part)?;
    let out_dir = args
        .out
        .clone()
        .unwrap_or_else(|| Path::new("grasp-out").join(safe_folder_name(part.name())));
    // Every output must be writable before any work is done.
    check_output_dir(&out_dir)?;
    if let Some(path) = &args.matrix {
        check_output_file(path)?;
    }
    let cluster = args.cluster.config()?;
    if cluster.is_none()
        && args.remote.coordinator.is_none()
        && (args.mode != ReductionKind::Sync || args.first.is_some())
    {
        return Err(BadFlags::combination(
            "--mode and --first need --workers (an in-process run is always complete)",
        )
        .into());
    }
    // A physics plan that cannot run (its gripper or simulation, its size) is refused before
    // the model's plan runs.
    let physics_job = physics_settings(&args)?
        .map(|sim| PhysicsJob::new(&part, &config, physics_race_config(&config), sim))
        .transpose()?;
    if let Some(url) = &args.remote.coordinator {
        return remote::plan_remotely(url, &args, &part, &config, &out_dir);
    }
    let evaluation_start = Instant::now();
    let (result, workers) = evaluate(&args, &part, &config, cluster.clone())?;
    let evaluation = evaluation_start.elapsed();
    let physics = match &physics_job {
        Some(job) => Some(physics::judge(&args, job, cluster)?),
        None => None,
    };
    let distributed = workers
        .as_ref()
        .map(|(reports, async_report, shard_size)| Distributed {
            mode: args.mode.name(),
            shard_size: *shard_size,
            workers: reports,
            async_report: async_report.as_ref(),
        });
    let mut file = result_file(
        &part,
        &config,
        &result,
        distributed.as_ref(),
        evaluation,
        started.elapsed(),
    );
    let picture = match &physics {
        None => whisker(&part, &result),
        Some(judged) => with_physics(
            &mut file,
            &part,
            &result,
            &judged.plan,
            &judged.sim,
            judged.elapsed,
        ),
    };
    let text = serde_json::to_string_pretty(&file).context("cannot format the result")?;
    let matrix = result.matrix.as_ref().map(matrix_bytes);
    write_plan_outputs(
        &out_dir,
        text.as_bytes(),
        picture.as_bytes(),
        args.matrix.as_deref().zip(matrix.as_deref()),
    )?;
    if !args.quiet {
        print_summary(&part, &result, &file.search, evaluation, &out_dir);
        if let Some(entry) = &file.physics {
            physics::print_summary(entry, result.grasps.len());
        }
    }
    Ok(())
}

/// The simulation's constants with `--judge physics` (checked before any work), `None` with
/// the model alone; flags that only a physics judge reads are refused without it.
fn physics_settings(args: &PlanArgs) -> Result<Option<SimConfig>, CliError> {
    match args.judge {
        Judge::Model if args.sim.given() => Err(BadFlags::combination(
            "--sim-config and --time-step go with --judge physics",
        )
        .into()),
        Judge::Model => Ok(None),
        Judge::Physics if args.remote.coordinator.is_some() => Err(BadFlags::combination(
            "--judge physics runs in this process or on --workers, not through --coordinator",
        )
        .into()),
        Judge::Physics if args.mode == ReductionKind::Async => Err(BadFlags::combination(
            "--judge physics races on whole rounds: use --mode sync or backup",
        )
        .into()),
        Judge::Physics => Ok(Some(args.sim.config()?)),
    }
}

/// What a run through workers adds to its result: each worker's report and, for async, the
/// ranges used.
/// Through workers: each worker's report, the asynchronous report, the most rows per shard.
type RunReports = Option<(Vec<WorkerReport>, Option<AsyncReport>, u64)>;

/// Evaluate the plan in-process, or through the workers when there are any, with a progress
/// bar on a terminal for long runs.
fn evaluate(
    args: &PlanArgs,
    part: &Part,
    config: &PlanConfig,
    cluster: Option<ClusterConfig>,
) -> Result<(PlanResult, RunReports), CliError> {
    let bar = progress_bar(args, part, config);
    let report = |p: Progress| {
        if let Some(bar) = &bar {
            bar.set_position(p.evaluated);
        }
    };
    let outputs = PlanOutputs {
        matrix: args.matrix.is_some(),
    };
    let evaluated = match cluster {
        None => (plan(part, config, outputs, &report)?, None),
        Some(cluster) => {
            let reduction = reduction(args, config)?;
            let outcome = crate::runtime()?.block_on(plan_on_cluster(
                part, config, outputs, &cluster, reduction, &report,
            ))?;
            (
                outcome.result,
                Some((outcome.workers, outcome.async_report, outcome.shard_size)),
            )
        }
    };
    if let Some(bar) = bar {
        bar.finish_and_clear();
    }
    Ok(evaluated)
}

/// What slip closure added to the plan (it is only tried where friction and vertex closure
/// failed, so its successes are exactly what it adds).
fn print_slip_closure(result: &PlanResult) {
    // Slip closure is only tried where friction and vertex closure failed, so its
    // successes are exactly what it adds.
    let added: u64 = result
        .grasps
        .iter()
        .map(|g| g.successes_by(grasp_core::outcome::ClosureMode::Slip))
        .sum();
    let grasps_changed = result
        .grasps
        .iter()
        .filter(|g| g.successes_by(grasp_core::outcome::ClosureMode::Slip) > 0)
        .count();
    println!(
        "slip closure  added {added} successes over {grasps_changed} grasps (Q up by at most {:.3})",
        result
            .grasps
            .iter()
            .map(
                |g| g.successes_by(grasp_core::outcome::ClosureMode::Slip) as f64
                    / g.trials.max(1) as f64
            )
            .fold(0.0, f64::max)
    );
}

pub fn reduction(args: &PlanArgs, config: &PlanConfig) -> Result<Reduction, CliError> {
    Ok(Reduction::new(
        args.mode,
        args.first,
        config.fixed_rounds(),
    )?)
}

fn progress_bar(
    args: &PlanArgs,
    part: &Part,
    config: &PlanConfig,
) -> Option<indicatif::ProgressBar> {
    // Only worth drawing for long runs, and only for a person watching.
    let rough_evaluations = config.perturbations().saturating_mul(
        (config.candidates.angles_deg.len() as f64
            * config.candidates.density
            * part.vertices().len() as f64) as u64,
    );
    let short = rough_evaluations < 20_000_000;
    crate::progress_bar(args.quiet || short, config.perturbations(), "perturbations")
}

fn print_summary(
    part: &Part,
    result: &PlanResult,
    search: &SearchEntry,
    evaluation: std::time::Duration,
    out: &Path,
) {
    let evaluations = result.eta;
    println!(
        "part          {} ({} vertices, {} candidate grasps)",
        part.name(),
        part.vertices().len(),
        result.grasps.len()
    );
    match result.best {
        Some(best) => {
            let g = &result.candidates.grasps[best];
            let r = &result.grasps[best];
            println!(
                "best grasp    #{best}: contact ({:.3}, {:.3}) on edge {}, phi {:+.1} deg, jaw {:?}",
                g.contact.x,
                g.contact.y,
                g.edge,
                g.phi.to_degrees(),
                g.jaw_side
            );
            println!(
                "Q*            {:.3} ({} of {}), 95% lower bound {:.3}",
                r.q(),
                r.successes,
                r.trials,
                r.q_lower95()
            );
        }
        None => println!("best grasp    none"),
    }
    println!(
        "perturbations {} requested, {} valid, {} redraws",
        result.perturbations.requested, result.perturbations.valid, result.perturbations.redraws
    );
    println!(
        "evaluations   {evaluations} grasp evaluations, eta_hat {:.3}",
        result.eta_hat
    );
    println!(
        "nominal       {} grasps succeed on the nominal part; {} of them among the best; mean Q {:.0}% of Q*",
        result.nominal.successful,
        result.nominal.among_best,
        100.0 * result.nominal.mean_q_relative
    );
    if let Some(line) = search.summary() {
        println!("search        {line}");
    }
    if result.model.closure.slip {
        print_slip_closure(result);
    }
    let seconds = evaluation.as_secs_f64();
    println!(
        "time          {:.1} ms ({:.2} M evaluations/s)",
        seconds * 1e3,
        if seconds > 0.0 {
            evaluations as f64 / seconds / 1e6
        } else {
            0.0
        }
    );
    println!(
        "wrote         {} and {}",
        out.join("result.json").display(),
        out.join("whisker.svg").display()
    );
}
