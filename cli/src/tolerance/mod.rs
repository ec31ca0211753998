//! `grasp tolerance`: the largest near-edge, other-vertex (and optionally COM) tolerances that
//! keep one grasp's Q at or above a threshold (Section V-E), with the picture of Fig. 11 and the
//! sweep of Fig. 12; `grasp tolerance optimise` ([`optimise`]): the least-cost tolerance of
//! every vertex for a target Q.

pub mod optimise;

use std::path::{Path, PathBuf};

use clap::{Args, Subcommand};
use grasp_core::part::Part;
use grasp_core::plan::{JobContext, PlanConfig, PlanOutputs, PlanSettings, plan};
use grasp_core::tolerance_bounding::{BoundConfig, BoundKind, ComModel, Group, ToleranceProbe};

use crate::args::{ModelArgs, PartArg};
use crate::{BadFlags, CliError, load_part_with_tolerance};
use grasp_coordinator::files::{check_output_dir, ensure_dir, safe_folder_name, write_files};
use grasp_coordinator::render::tolerance::{sweep_chart, tolerance_figure};
use grasp_coordinator::report::table::{csv_text, fixed};
use grasp_coordinator::report::tolerance::{
    SearchSpan, Sweep, ToleranceFindings, ToleranceRequest, find_bounds, findings_scales,
    tolerance_json,
};

/// The COM during the search.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum ComChoice {
    /// Each perturbation's area centroid (the paper's choice for this study).
    Centroid,
    /// The nominal COM with the part's COM tolerance; also searches a COM bound.
    Gaussian,
}

/// `grasp tolerance PART ...` (the bounds), or `grasp tolerance optimise PART ...`. Parsed by
/// hand: a derived struct with both would build the bounds' arguments (and miss their PART)
/// under the subcommand too.
#[derive(Debug)]
pub enum ToleranceCommand {
    Bound(Box<ToleranceArgs>),
    Action(ToleranceAction),
}

#[derive(Debug, Subcommand)]
pub enum ToleranceAction {
    /// The least-cost tolerance of every vertex keeping one grasp's Q at or above a target,
    /// with each vertex's influence on Q, a check on fresh perturbations, and the picture.
    Optimise(Box<optimise::OptimiseArgs>),
}

impl clap::FromArgMatches for ToleranceCommand {
    fn from_arg_matches(matches: &clap::ArgMatches) -> Result<Self, clap::Error> {
        if matches.subcommand().is_some() {
            ToleranceAction::from_arg_matches(matches).map(ToleranceCommand::Action)
        } else {
            ToleranceArgs::from_arg_matches(matches).map(|a| ToleranceCommand::Bound(Box::new(a)))
        }
    }

    fn update_from_arg_matches(&mut self, matches: &clap::ArgMatches) -> Result<(), clap::Error> {
        *self = Self::from_arg_matches(matches)?;
        Ok(())
    }
}

impl Args for ToleranceCommand {
    fn augment_args(command: clap::Command) -> clap::Command {
        ToleranceAction::augment_subcommands(ToleranceArgs::augment_args(command))
            .args_conflicts_with_subcommands(true)
            .subcommand_negates_reqs(true)
    }

    fn augment_args_for_update(command: clap::Command) -> clap::Command {
        Self::augment_args(command)
    }
}

/// Run `grasp tolerance` or its `optimise`.
pub fn run_command(command: ToleranceCommand) -> Result<(), CliError> {
    match command {
        ToleranceCommand::Bound(args) => run(*args),
        ToleranceCommand::Action(ToleranceAction::Optimise(args)) => optimise::run(*args),
    }
}

#[derive(Debug, Args)]
pub struct ToleranceArgs {
    #[command(flatten)]
    pub part: PartArg,

    #[command(flatten)]
    pub model: ModelArgs,

    /// The grasp to bound, by id (default: the best grasp of a plan with --plan-perturbations).
    #[arg(long, value_name = "ID")]
    pub grasp: Option<usize>,

    /// Q must stay at or above this, in (0, 1].
    #[arg(long, allow_negative_numbers = true, default_value_t = 0.9)]
    pub threshold: f64,

    /// Perturbations per Q estimate.
    #[arg(long, short = 'n', value_name = "N", default_value_t = 500)]
    pub perturbations: u64,

    /// Perturbations of the plan that picks the best grasp (without --grasp).
    #[arg(long, value_name = "N", default_value_t = 100)]
    pub plan_perturbations: u64,

    /// The COM model during the search.
    #[arg(long, value_enum, default_value_t = ComChoice::Centroid)]
    pub com: ComChoice,

    /// Largest multiple of the base tolerance tried.
    #[arg(long, value_name = "SCALE", default_value_t = 64.0)]
    pub max_scale: f64,

    /// The sweep (Fig. 12) runs the scale from 0 to this in --sweep-steps steps (default:
    /// 1.5 times the largest bound found, at least 1).
    #[arg(long, value_name = "SCALE")]
    pub sweep_max: Option<f64>,

    #[arg(long, value_name = "COUNT", default_value_t = 16)]
    pub sweep_steps: usize,

    /// Output folder (default: grasp-out/<part name>-tolerance).
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
}

pub fn run(args: ToleranceArgs) -> Result<(), CliError> {
    let part = load_part_with_tolerance(&args.part, &args.model)?;
    if args.sweep_max.is_some_and(|m| !(m.is_finite() && m > 0.0)) || args.sweep_steps == 0 {
        return Err(BadFlags::combination(format!(
            "invalid sweep: --sweep-max {:?} must be > 0 and --sweep-steps {} at least 1",
            args.sweep_max, args.sweep_steps
        ))
        .into());
    }
    let plan_config = PlanSettings {
        perturbations: Some(args.plan_perturbations),
        ..args.model.settings_for(&part)?
    }
    .resolve()?;
    let context = JobContext::new(&part, &plan_config)?;
    let config = BoundConfig {
        threshold: args.threshold,
        perturbations: args.perturbations,
        max_scale: args.max_scale,
        ..BoundConfig::default()
    };
    // Check the request and the output folder before the (possibly long) plan that picks the
    // grasp.
    config.validate()?;
    let out = args.out.clone().unwrap_or_else(|| {
        Path::new("grasp-out").join(format!("{}-tolerance", safe_folder_name(part.name())))
    });
    check_output_dir(&out)?;
    let grasp = choose_grasp(args.grasp, &part, &context, &plan_config)?;
    let com_model = match args.com {
        ComChoice::Centroid => ComModel::Centroid,
        ComChoice::Gaussian => ComModel::Gaussian {
            sigma: part.tolerance().resolve(part.r_max()).com,
        },
    };
    let probe = ToleranceProbe::new(&part, &context, grasp, com_model, args.model.seed)?;
    let span = SearchSpan {
        with_com: args.com == ComChoice::Gaussian,
        max_scale: args.max_scale,
        sweep_max: args.sweep_max,
        sweep_steps: args.sweep_steps,
    };
    let findings = find_bounds(&probe, &config, span)?;
    ensure_dir(&out)?;
    let report = tolerance_json(&part, &probe, &request_of(&args), &findings);
    let found = findings_scales(&findings.bounds);
    let title = format!(
        "{}: Q of grasp #{grasp} against tolerance (Fig. 12)",
        part.name()
    );
    let files = [
        (
            "tolerance.json",
            serde_json::to_string_pretty(&report)? + "\n",
        ),
        (
            "tolerance.svg",
            tolerance_figure(
                &part,
                &probe,
                &context.candidates.grasps[grasp],
                found,
                context.model.jaw_width,
            ),
        ),
        ("sweep.csv", sweep_table(&findings.sweep)?),
        (
            "sweep.svg",
            sweep_chart(&title, &findings.sweep, args.threshold),
        ),
    ];
    write_files(&out, &files)?;
    print_bounds(&part, grasp, args.threshold, &findings);
    Ok(())
}

/// What `tolerance.json` records of the request.
fn request_of(args: &ToleranceArgs) -> ToleranceRequest {
    ToleranceRequest {
        threshold: args.threshold,
        perturbations: args.perturbations,
        seed: args.model.seed,
        com_model: match args.com {
            ComChoice::Centroid => "centroid",
            ComChoice::Gaussian => "gaussian",
        },
    }
}

/// The grasp asked for (checked), or the best of a plan under `plan_config`.
fn choose_grasp(
    grasp: Option<usize>,
    part: &Part,
    context: &JobContext,
    plan_config: &PlanConfig,
) -> Result<usize, CliError> {
    if let Some(id) = grasp {
        ToleranceProbe::new(part, context, id, ComModel::Centroid, 0)?;
        return Ok(id);
    }
    plan(part, plan_config, PlanOutputs::default(), &|_| {})?
        .best
        .ok_or_else(|| {
            BadFlags::combination("no candidate grasp succeeds on any perturbation: give --grasp")
                .into()
        })
}

fn sweep_table(sweep: &Sweep) -> Result<String, CliError> {
    let rows: Vec<SweepRow> = sweep
        .scales
        .iter()
        .zip(&sweep.near)
        .zip(&sweep.other)
        .map(|((&scale, near), other)| SweepRow {
            scale,
            near_edge_q: near.q(),
            near_edge_q_lower95: near.q_lower95(),
            other_q: other.q(),
            other_q_lower95: other.q_lower95(),
        })
        .collect();
    Ok(csv_text(&rows)?)
}

fn print_bounds(part: &Part, grasp: usize, threshold: f64, findings: &ToleranceFindings) {
    println!("grasp         #{grasp} (Q must stay >= {threshold})");
    for b in &findings.bounds {
        println!(
            "{:<13} {:.3} x base = sigma {:.4} {} (Q {:.3}, 95% lower bound {:.3}){}",
            group_name(b.group),
            b.scale,
            b.sigma,
            part.units(),
            b.quality.q(),
            b.quality.q_lower95(),
            match b.kind {
                BoundKind::Crossing => "",
                BoundKind::BelowAtZero => ": below the threshold even with this group exact",
                BoundKind::AtMaxScale => ": still above at the largest scale tried",
            }
        );
    }
    println!(
        "all at bounds Q {:.3} (95% lower bound {:.3})",
        findings.combined.q(),
        findings.combined.q_lower95()
    );
}

fn group_name(group: Group) -> &'static str {
    match group {
        Group::NearEdge => "near-edge",
        Group::Other => "other",
        Group::Com => "COM",
    }
}

/// One row of sweep.csv: Q of the grasp with one group's tolerance scaled.
#[derive(serde::Serialize)]
struct SweepRow {
    #[serde(serialize_with = "fixed::<6, _>")]
    scale: f64,
    #[serde(serialize_with = "fixed::<6, _>")]
    near_edge_q: f64,
    #[serde(serialize_with = "fixed::<6, _>")]
    near_edge_q_lower95: f64,
    #[serde(serialize_with = "fixed::<6, _>")]
    other_q: f64,
    #[serde(serialize_with = "fixed::<6, _>")]
    other_q_lower95: f64,
}
