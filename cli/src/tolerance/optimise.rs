//! `grasp tolerance optimise`: the least-cost tolerance of every vertex keeping one grasp's Q
//! at or above a target (`grasp_core::tolerance_allocation`), from a cost file or the
//! documented default, with each vertex's influence on Q, a check on fresh perturbations, a
//! table, `allocation.json`, `allocation.csv` and `allocation.svg`.

use std::path::{Path, PathBuf};
use std::str::FromStr;

use clap::Args;
use grasp_core::part::Part;
use grasp_core::plan::{JobContext, PlanSettings, Progress};
use grasp_core::tolerance_allocation::{AllocationConfig, CostFile, Objective, VertexCosts};
use grasp_core::tolerance_bounding::{ComModel, ToleranceProbe};

use super::{ComChoice, choose_grasp};
use crate::args::{ClusterArgs, ModelArgs, PartArg};
use crate::{CliError, load_part_with_tolerance};
use grasp_coordinator::files::{
    BadInput, check_output_dir, ensure_dir, read_bounded_text, safe_folder_name, write_files,
};
use grasp_coordinator::render::tolerance::{allocation_curve, allocation_figure};
use grasp_coordinator::report::allocation::{
    AllocationFile, AllocationRequest, OnWorkers, Optimised, optimise, optimise_on_workers,
};
use grasp_coordinator::report::table::csv_text;
use grasp_coordinator::scheduler::{Reduction, ToleranceJob};

/// The largest cost file read: a model and a range per vertex.
const MAX_COST_FILE_BYTES: u64 = 1024 * 1024;

/// Which grasp: an id, or the best of a plan.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum GraspChoice {
    Best,
    Id(usize),
}

impl FromStr for GraspChoice {
    type Err = String;

    fn from_str(text: &str) -> Result<GraspChoice, String> {
        match text {
            "best" => Ok(GraspChoice::Best),
            id => id
                .parse()
                .map(GraspChoice::Id)
                .map_err(|_| format!("{id:?} is neither a grasp id (0, 1, ...) nor `best`")),
        }
    }
}

#[derive(Debug, Args)]
pub struct OptimiseArgs {
    #[command(flatten)]
    pub part: PartArg,

    #[command(flatten)]
    pub model: ModelArgs,

    /// Q the grasp must keep, in [0, 1]: the least manufacturing cost that keeps it.
    #[arg(
        long,
        allow_negative_numbers = true,
        value_name = "Q",
        required_unless_present = "failure_cost",
        conflicts_with = "failure_cost"
    )]
    pub target: Option<f64>,

    /// Instead of a target, the cost of one failed grasp (the cost file's currency): the
    /// least manufacturing plus expected failure cost, per part.
    #[arg(long, allow_negative_numbers = true, value_name = "COST")]
    pub failure_cost: Option<f64>,

    /// Parts made, each grasped once: the expected costs' totals with --failure-cost
    /// (default 1).
    #[arg(long, value_name = "PARTS", requires = "failure_cost",
          value_parser = clap::value_parser!(u64).range(1..))]
    pub volume: Option<u64>,

    /// Hold the target (count failures) by Q's 95% lower bound instead of by Q.
    #[arg(long)]
    pub by_bound: bool,

    /// The grasp: an id, or `best` (the best grasp of a plan with --plan-perturbations).
    #[arg(long, value_name = "ID|best", default_value = "best")]
    pub grasp: GraspChoice,

    /// The cost file (docs/tolerance-costs.md). Default: a cost of 1 / sigma (sigma in R_max)
    /// at every vertex, made to anywhere from a tenth to ten times the part's vertex
    /// tolerance.
    #[arg(long, value_name = "FILE")]
    pub cost: Option<PathBuf>,

    /// Perturbations per Q estimate during the search.
    #[arg(long, short = 'n', value_name = "N", default_value_t = 500)]
    pub perturbations: u64,

    /// Perturbations of the validation after the search's, and as many again for the
    /// certificate.
    #[arg(long, value_name = "N", default_value_t = 5000)]
    pub check_perturbations: u64,

    /// Steps of each vertex's tolerance ladder from its tightest to its loosest.
    #[arg(long, value_name = "COUNT", default_value_t = 16)]
    pub rungs: usize,

    /// Perturbations of the plan that picks the best grasp (with --grasp best).
    #[arg(long, value_name = "N", default_value_t = 100)]
    pub plan_perturbations: u64,

    /// The COM model: the part's COM tolerance around its COM (as the planner draws it), or
    /// each perturbation's area centroid.
    #[arg(long, value_enum, default_value_t = ComChoice::Gaussian)]
    pub com: ComChoice,

    #[command(flatten)]
    pub cluster: ClusterArgs,

    /// With --workers: send a speculative copy of a straggling shard to an idle worker.
    #[arg(long)]
    pub backup: bool,

    /// No progress bar.
    #[arg(long, short = 'q')]
    pub quiet: bool,

    /// Output folder (default: grasp-out/<part name>-allocation).
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
}

pub fn run(args: OptimiseArgs) -> Result<(), CliError> {
    let part = load_part_with_tolerance(&args.part, &args.model)?;
    // clap's `requires` is not checked when a conflicting argument is given
    // (clap-rs/clap#4520): `--target Q --volume N` reaches here.
    if args.volume.is_some() && args.failure_cost.is_none() {
        return Err(BadInput(anyhow::anyhow!(
            "--volume counts the parts of --failure-cost's expected costs: give --failure-cost, not --target"
        ))
        .into());
    }
    // clap asks for one of the two; a missing target would be refused as NaN.
    let objective = match args.failure_cost {
        Some(cost) => Objective::FailureCost(cost),
        None => Objective::Target(args.target.unwrap_or(f64::NAN)),
    };
    let config = AllocationConfig {
        objective,
        by_lower_bound: args.by_bound,
        perturbations: args.perturbations,
        check_perturbations: args.check_perturbations,
        rungs: args.rungs,
        ..AllocationConfig::default()
    };
    // Everything the user gave is checked before the plan that picks the grasp.
    config.validate()?;
    let cluster = args.cluster.config()?;
    if args.backup && cluster.is_none() {
        return Err(BadInput(anyhow::anyhow!(
            "--backup copies straggling shards between workers: give --workers or --workers-dns"
        ))
        .into());
    }
    let costs = match &args.cost {
        Some(path) => read_cost_file(path, &part)?,
        None => VertexCosts::default_for(&part)?,
    };
    let out = args.out.clone().unwrap_or_else(|| {
        Path::new("grasp-out").join(format!("{}-allocation", safe_folder_name(part.name())))
    });
    check_output_dir(&out)?;
    let plan_config = PlanSettings {
        perturbations: Some(args.plan_perturbations),
        ..args.model.settings_for(&part)?
    }
    .resolve()?;
    let context = JobContext::new(&part, &plan_config)?;
    let id = match args.grasp {
        GraspChoice::Best => None,
        GraspChoice::Id(id) => Some(id),
    };
    let grasp = choose_grasp(id, &part, &context, &plan_config)?;
    let com_model = match args.com {
        ComChoice::Centroid => ComModel::Centroid,
        ComChoice::Gaussian => ComModel::Gaussian {
            sigma: part.tolerance().resolve(part.r_max()).com,
        },
    };
    let probe = ToleranceProbe::new(&part, &context, grasp, com_model, plan_config.seed)?;
    // The length is the search's own bound on its steps, given with every step.
    let bar = crate::progress_bar(args.quiet, 0, "loosening steps (at most)");
    let report = |p: Progress| {
        if let Some(bar) = &bar {
            bar.set_length(p.total);
            bar.set_position(p.evaluated);
        }
    };
    let request = AllocationRequest {
        seed: args.model.seed,
        com_model: match args.com {
            ComChoice::Centroid => "centroid",
            ComChoice::Gaussian => "gaussian",
        },
        cost_file: args.cost.as_ref().map(|p| p.display().to_string()),
        volume: args.volume.unwrap_or(1),
    };
    let Optimised { file, found } = match cluster {
        None => optimise(&part, &probe, &probe, &costs, &config, request, &report)?,
        Some(cluster) => {
            // Every estimate on the workers: the same allocation (counts of the same
            // perturbations' outcomes), with each round's shards spread over them.
            let runtime = crate::runtime()?;
            let job = ToleranceJob {
                part: &part,
                config: &plan_config,
                candidate_count: context.candidates.grasps.len(),
                grasp,
                com_centroid: matches!(args.com, ComChoice::Centroid),
            };
            let workers = OnWorkers {
                job,
                cluster: &cluster,
                reduction: if args.backup {
                    Reduction::Backup
                } else {
                    Reduction::Sync
                },
                runtime: runtime.handle().clone(),
            };
            optimise_on_workers(&part, &probe, workers, &costs, &config, request, &report)?
        }
    };
    if let Some(bar) = bar {
        bar.finish_and_clear();
    }
    let influence: Vec<f64> = file.vertices.iter().map(|v| v.influence).collect();
    ensure_dir(&out)?;
    let files = [
        (
            "allocation.json",
            serde_json::to_string_pretty(&file)? + "\n",
        ),
        ("allocation.csv", csv_text(&file.vertices)?),
        ("allocation-path.csv", csv_text(&file.path)?),
        ("allocation-curve.svg", allocation_curve(&file)),
        (
            "allocation.svg",
            allocation_figure(
                &part,
                &probe,
                &context.candidates.grasps[grasp],
                &found,
                &influence,
                context.model.jaw_width,
            ),
        ),
    ];
    write_files(&out, &files)?;
    print_allocation(&file);
    Ok(())
}

/// A cost file, checked against the part: the error names the file and the field.
fn read_cost_file(path: &Path, part: &Part) -> Result<VertexCosts, CliError> {
    let text = read_bounded_text(path, MAX_COST_FILE_BYTES)?;
    let file: CostFile = serde_json::from_str(&text).map_err(|e| {
        BadInput(anyhow::anyhow!(
            "{} is not a cost file (docs/tolerance-costs.md): {e}",
            path.display()
        ))
    })?;
    file.resolve(part)
        .map_err(|e| BadInput(anyhow::anyhow!("{}: {e}", path.display())).into())
}

fn print_allocation(file: &AllocationFile) {
    let by = if file.by_lower_bound {
        "Q's 95% lower bound"
    } else {
        "Q"
    };
    let objective = match (file.target, file.failure_cost) {
        (Some(target), _) => format!("{by} must stay >= {target}"),
        (None, Some(cost)) => format!("least cost plus {cost} a failed grasp by {by}"),
        (None, None) => String::new(),
    };
    println!(
        "grasp         #{} ({objective}), {} perturbations a step",
        file.grasp, file.perturbations
    );
    println!(
        "{:>6} {:>10} {:>10} {:>11} {:>11} {:>7} {:>10} {:>10}",
        "vertex", "x", "y", "part sigma", "new sigma", "x part", "influence", "cost"
    );
    for v in &file.vertices {
        println!(
            "{:>6} {:>10.3} {:>10.3} {:>11.4} {:>11.4} {:>7.2} {:>10.3} {:>10.3}",
            v.vertex,
            v.x,
            v.y,
            v.base_sigma,
            v.sigma,
            v.sigma / v.base_sigma,
            v.influence,
            v.cost
        );
    }
    if let Some(com) = &file.com {
        println!(
            "{:>6} {:>10} {:>10} {:>11.4} {:>11.4} {:>7.2} {:>10.3} {:>10.3}",
            "COM",
            "",
            "",
            com.base_sigma,
            com.sigma,
            com.sigma / com.base_sigma,
            com.influence,
            com.cost
        );
    }
    let (cost, q) = (&file.cost, &file.quality);
    println!(
        "cost          {:.3} at the part's tolerance -> {:.3} (all tightest {:.3})",
        cost.base, cost.found, cost.tightest
    );
    println!(
        "Q             {:.3} at the part's tolerance -> {:.3} on the search's perturbations",
        q.base.q, q.found.q
    );
    if file.backed_off > 0 {
        println!(
            "validation    Q {:.3} on {} fresh perturbations, after undoing the search's last {} of {} steps",
            q.validation.q,
            q.validation.trials,
            file.backed_off,
            file.steps + file.backed_off
        );
    }
    println!(
        "certificate   Q {:.3} (95% lower bound {:.3}) on {} more{}",
        q.certificate.q,
        q.certificate.q_lower95,
        q.certificate.trials,
        match (file.reachable, file.certified) {
            (_, None) => String::new(),
            (false, _) => format!(
                ": target unreachable: the best Q found is {:.3} (tightest {:.3})",
                q.found.q, q.tightest.q
            ),
            (true, Some(true)) => ": certified".to_owned(),
            (true, Some(false)) => format!(": NOT certified: below the target by {by}"),
        }
    );
    if let Some(expected) = &file.expected {
        println!(
            "expected cost per part (manufacturing + failures, on the certificate's perturbations):"
        );
        for (name, e) in [
            ("part's", &expected.base),
            ("tightest", &expected.tightest),
            ("found", &expected.found),
        ] {
            println!(
                "  {name:<9} {:>10.3} = {:.3} + {:.4} x {} ({:.1} failures in {} parts, {:.1} in all)",
                e.total,
                e.manufacturing,
                e.failure_rate,
                expected.failure_cost,
                e.batch_failures,
                expected.volume,
                e.batch_total
            );
        }
    }
}
