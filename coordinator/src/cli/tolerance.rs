//! `grasp tolerance`: the largest near-edge, other-vertex (and optionally COM) tolerances that
//! keep one grasp's Q at or above a threshold (Section V-E), with the picture of Fig. 11 and the
//! sweep of Fig. 12.

use std::path::{Path, PathBuf};

use clap::Args;
use grasp_core::part::Part;
use grasp_core::plan::{JobContext, PlanConfig, PlanOutputs, SuccessRate, plan};
use grasp_core::tolerance_bounding::{
    Bound, BoundConfig, BoundKind, ComModel, Group, InvalidBound, Scales, ToleranceProbe,
};
use serde_json::json;

use crate::cli::args::{ModelArgs, PartArg};
use crate::cli::io::{ensure_dir, safe_folder_name, write_files};
use crate::cli::{CliError, load_part_with_tolerance};
use crate::render::chart::{Chart, PALETTE, Series};
use crate::render::tolerance::tolerance_figure;

/// The COM during the search.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum ComChoice {
    /// Each perturbation's area centroid (the paper's choice for this study).
    Centroid,
    /// The nominal COM with the part's COM tolerance; also searches a COM bound.
    Gaussian,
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
    let input = |message: String| CliError::Input(anyhow::anyhow!(message));
    let part = load_part_with_tolerance(&args.part, &args.model)?;
    if args.sweep_max.is_some_and(|m| !(m.is_finite() && m > 0.0)) || args.sweep_steps == 0 {
        return Err(input(format!(
            "invalid sweep: --sweep-max {:?} must be > 0 and --sweep-steps {} at least 1",
            args.sweep_max, args.sweep_steps
        )));
    }
    let plan_config = PlanConfig {
        candidates: args.model.candidate_config(),
        gripper: args.model.gripper(),
        schedule: vec![args.plan_perturbations],
        seed: args.model.seed,
        ..PlanConfig::default()
    };
    plan_config
        .validate()
        .map_err(|e| CliError::Input(e.into()))?;
    let context = JobContext::new(&part, &plan_config).map_err(|e| CliError::Input(e.into()))?;
    let config = BoundConfig {
        threshold: args.threshold,
        perturbations: args.perturbations,
        max_scale: args.max_scale,
        ..BoundConfig::default()
    };
    // Check the request before the (possibly long) plan that picks the grasp.
    let bad = |e: InvalidBound| CliError::Input(e.into());
    config.validate().map_err(bad)?;
    if let Some(id) = args.grasp {
        ToleranceProbe::new(&part, &context, id, ComModel::Centroid, 0).map_err(bad)?;
    }
    let grasp = match args.grasp {
        Some(id) => id,
        None => plan(&part, &plan_config, PlanOutputs::default(), &|_| {})
            .map_err(|e| CliError::Runtime(e.into()))?
            .best
            .ok_or_else(|| {
                input("no candidate grasp succeeds on any perturbation: give --grasp".to_owned())
            })?,
    };
    let com_model = match args.com {
        ComChoice::Centroid => ComModel::Centroid,
        ComChoice::Gaussian => ComModel::Gaussian {
            sigma: part.tolerance().resolve(part.r_max()).com,
        },
    };
    let probe =
        ToleranceProbe::new(&part, &context, grasp, com_model, args.model.seed).map_err(bad)?;
    let mut groups = vec![Group::NearEdge, Group::Other];
    if com_model != ComModel::Centroid {
        groups.push(Group::Com);
    }
    let bounds: Vec<Bound> = groups
        .iter()
        .map(|&g| probe.bound(g, &config))
        .collect::<Result<_, _>>()
        .map_err(bad)?;
    let scale_of = |group| {
        bounds
            .iter()
            .find(|b| b.group == group)
            .map_or(1.0, |b| b.scale)
    };
    let found = Scales {
        near_edge: scale_of(Group::NearEdge),
        other: scale_of(Group::Other),
        com: scale_of(Group::Com),
    };
    let combined = probe.quality(found, config.perturbations, config.max_attempts);
    let sweep_max = args.sweep_max.unwrap_or_else(|| {
        1.5 * bounds
            .iter()
            .map(|b| b.scale)
            .fold(1.0, f64::max)
            .min(args.max_scale)
    });
    let sweep_scales: Vec<f64> = (0..=args.sweep_steps)
        .map(|i| sweep_max * i as f64 / args.sweep_steps as f64)
        .collect();
    let near_sweep = probe.sweep(Group::NearEdge, &sweep_scales, &config);
    let other_sweep = probe.sweep(Group::Other, &sweep_scales, &config);

    let out = args.out.clone().unwrap_or_else(|| {
        Path::new("grasp-out").join(format!("{}-tolerance", safe_folder_name(part.name())))
    });
    ensure_dir(&out).map_err(CliError::Runtime)?;
    let report = report_json(
        &part,
        &probe,
        &args,
        &bounds,
        combined,
        &sweep_scales,
        &near_sweep,
        &other_sweep,
    );
    let mut csv = String::from("scale,near_edge_q,near_edge_q_lower95,other_q,other_q_lower95\n");
    for ((s, n), o) in sweep_scales.iter().zip(&near_sweep).zip(&other_sweep) {
        csv.push_str(&format!(
            "{s:.6},{:.6},{:.6},{:.6},{:.6}\n",
            n.q(),
            n.q_lower95(),
            o.q(),
            o.q_lower95()
        ));
    }
    let mut chart = Chart::new(
        format!(
            "{}: Q of grasp #{grasp} against tolerance (Fig. 12)",
            part.name()
        ),
        "tolerance / base tolerance",
        "Q",
    );
    chart.y_range = Some((0.0, 1.0));
    chart.series.push(Series::line(
        "near-edge vertices",
        PALETTE[0],
        sweep_scales
            .iter()
            .zip(&near_sweep)
            .map(|(s, q)| (*s, q.q()))
            .collect(),
    ));
    chart.series.push(
        Series::line(
            "other vertices",
            PALETTE[1],
            sweep_scales
                .iter()
                .zip(&other_sweep)
                .map(|(s, q)| (*s, q.q()))
                .collect(),
        )
        .dashed(),
    );
    chart.series.push(Series::line(
        format!("threshold {}", args.threshold),
        "#777777",
        vec![(0.0, args.threshold), (sweep_max, args.threshold)],
    ));
    let files = [
        (
            "tolerance.json",
            serde_json::to_string_pretty(&report).map_err(|e| CliError::Runtime(e.into()))? + "\n",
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
        ("sweep.csv", csv),
        ("sweep.svg", chart.to_svg()),
    ];
    write_files(&out, &files).map_err(CliError::Runtime)?;
    println!("grasp         #{grasp} (Q must stay >= {})", args.threshold);
    for b in &bounds {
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
        combined.q(),
        combined.q_lower95()
    );
    Ok(())
}

fn group_name(group: Group) -> &'static str {
    match group {
        Group::NearEdge => "near-edge",
        Group::Other => "other",
        Group::Com => "COM",
    }
}

fn quality_json(q: SuccessRate) -> serde_json::Value {
    json!({"successes": q.successes, "trials": q.trials, "q": q.q(), "q_lower95": q.q_lower95()})
}

#[allow(clippy::too_many_arguments)]
fn report_json(
    part: &Part,
    probe: &ToleranceProbe,
    args: &ToleranceArgs,
    bounds: &[Bound],
    combined: SuccessRate,
    scales: &[f64],
    near: &[SuccessRate],
    other: &[SuccessRate],
) -> serde_json::Value {
    let r_max = part.r_max();
    // Vertex indices as in the file.
    let near_edge_vertices: Vec<usize> = probe
        .near_edge()
        .iter()
        .enumerate()
        .filter(|(_, near)| **near)
        .map(|(i, _)| part.source_index()[i])
        .collect();
    json!({
        "part": part.name(),
        "units": part.units(),
        "grasp": probe.grasp(),
        "threshold": args.threshold,
        "perturbations": args.perturbations,
        "seed": args.model.seed,
        "com_model": match args.com { ComChoice::Centroid => "centroid", ComChoice::Gaussian => "gaussian" },
        "near_edge_vertices": near_edge_vertices,
        "base_sigma": {
            "vertex": probe.base_sigma(Group::NearEdge),
            "com": probe.base_sigma(Group::Com),
        },
        "bounds": bounds.iter().map(|b| json!({
            "group": b.group,
            "kind": b.kind,
            "scale": b.scale,
            "sigma": b.sigma,
            "sigma_fraction_of_r_max": b.sigma / r_max,
            "quality": quality_json(b.quality),
            "failing_scale": b.failing.map(|(s, _)| s),
            "failing_quality": b.failing.map(|(_, q)| quality_json(q)),
            "evaluations": b.evaluations,
        })).collect::<Vec<_>>(),
        "all_at_bounds": quality_json(combined),
        "sweep": scales.iter().zip(near).zip(other).map(|((s, n), o)| json!({
            "scale": s, "near_edge": quality_json(*n), "other": quality_json(*o),
        })).collect::<Vec<_>>(),
    })
}
