//! Sections V-B and V-C: the sensitivity and nominal studies over the grid d_C x rho x |Phi|.

use std::path::Path;

use clap::Args;
use grasp_core::part::Part;

use crate::CliError;
use grasp_coordinator::render::chart::{Chart, PALETTE, Series};

use serde::Serialize;

use super::*;
use grasp_coordinator::report::table::{csv_text, fixed, plain};

#[derive(Debug, Args)]
pub struct GridArgs {
    #[command(flatten)]
    pub common: CommonArgs,

    /// Filtering distances d_C (fractions of R_max).
    #[arg(long = "dc", value_delimiter = ',', default_value = "0,0.03,0.06,0.09")]
    pub filter_distances: Vec<f64>,

    /// Sample densities rho.
    #[arg(long, value_delimiter = ',', default_value = "1.5,3,5,7.5,10,15,20")]
    pub rho: Vec<f64>,

    /// Approach-angle counts |Phi| (evenly spaced over +-15 degrees).
    #[arg(long, value_delimiter = ',', default_value = "5,9,15")]
    pub angles: Vec<usize>,

    /// Perturbations per run.
    #[arg(long, short = 'n', default_value_t = 100)]
    pub perturbations: u64,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum GridStudy {
    Sensitivity,
    Nominal,
}

/// One run of the grid.
struct GridRun {
    part: usize,
    dc: f64,
    rho: f64,
    angles: usize,
    grasps: usize,
    q_star: f64,
    ms: f64,
    nominal_successful: usize,
    nominal_among_best: usize,
    nominal_mean_q_relative: f64,
}

/// The columns a grid point has in both sensitivity.csv and nominal.csv, first in each row
/// (a row is this and the file's own columns: the csv crate writes a tuple of structs as one
/// row, headers included).
#[derive(Serialize)]
struct GridColumns<'a> {
    part: &'a str,
    #[serde(serialize_with = "plain")]
    dc: f64,
    #[serde(serialize_with = "plain")]
    rho: f64,
    angles: usize,
    grasps: usize,
    #[serde(serialize_with = "fixed::<4, _>")]
    q_star: f64,
}

/// sensitivity.csv's own column.
#[derive(Serialize)]
struct SensitivityColumns {
    #[serde(serialize_with = "fixed::<3, _>")]
    runtime_ms: f64,
}

/// nominal.csv's own columns: how the nominally successful grasps fared.
#[derive(Serialize)]
struct NominalColumns {
    nominal_successful: usize,
    among_best: usize,
    #[serde(serialize_with = "fixed::<4, _>")]
    mean_q_relative: f64,
}

impl GridRun {
    fn columns<'a>(&self, parts: &'a [Part]) -> GridColumns<'a> {
        GridColumns {
            part: parts[self.part].name(),
            dc: self.dc,
            rho: self.rho,
            angles: self.angles,
            grasps: self.grasps,
            q_star: self.q_star,
        }
    }
}

pub(super) fn run(args: &GridArgs, study: GridStudy) -> Result<(), CliError> {
    let parts = parts(&args.common)?;
    if args.filter_distances.is_empty() || args.rho.is_empty() || args.angles.is_empty() {
        return Err(BadFlags::combination(
            "empty grid: --dc, --rho and --angles each need at least one value",
        )
        .into());
    }
    let runs =
        (parts.len() * args.filter_distances.len() * args.rho.len() * args.angles.len()) as u64;
    // Every combination is checked before any runs.
    let base = base_config(args.common.seed, args.perturbations);
    for &dc in &args.filter_distances {
        for &rho in &args.rho {
            for &angles in &args.angles {
                with_grid(&base, dc, rho, angles).validate()?;
            }
        }
    }
    let out = out_dir(
        &args.common,
        if study == GridStudy::Sensitivity {
            "sensitivity"
        } else {
            "nominal"
        },
    )?;
    let runner = Runner::new(&args.common, runs)?;
    let mut results = Vec::new();
    for (p, part) in parts.iter().enumerate() {
        for &dc in &args.filter_distances {
            for &rho in &args.rho {
                for &angles in &args.angles {
                    let (result, ms) =
                        runner.plan(part, &with_grid(&base, dc, rho, angles), false)?;
                    results.push(GridRun {
                        part: p,
                        dc,
                        rho,
                        angles,
                        grasps: result.grasps.len(),
                        q_star: result.q_star,
                        ms,
                        nominal_successful: result.nominal.successful,
                        nominal_among_best: result.nominal.among_best,
                        nominal_mean_q_relative: result.nominal.mean_q_relative,
                    });
                }
            }
        }
    }
    runner.finish();
    match study {
        GridStudy::Sensitivity => write_sensitivity(&out, &parts, &results),
        GridStudy::Nominal => write_nominal(&out, &parts, &results),
    }
}

fn write_sensitivity(out: &Path, parts: &[Part], runs: &[GridRun]) -> Result<(), CliError> {
    let rows: Vec<_> = runs
        .iter()
        .map(|r| (r.columns(parts), SensitivityColumns { runtime_ms: r.ms }))
        .collect();
    let csv = csv_text(&rows)?;
    // Table I: per part, the runs no other run beats on both Q* and runtime.
    let mut table = String::from(
        "| part | Q* (%) | runtime (ms) | grasps | d_C | rho | angles |\n|---|---|---|---|---|---|---|\n",
    );
    let mut chart = Chart::new(
        "Q* against runtime per part (Section V-C)",
        "runtime (ms)",
        "Q*",
    );
    for (p, part) in parts.iter().enumerate() {
        let mine: Vec<&GridRun> = runs.iter().filter(|r| r.part == p).collect();
        let mut front: Vec<&&GridRun> = mine
            .iter()
            .filter(|a| {
                !mine.iter().any(|b| {
                    (b.q_star > a.q_star && b.ms <= a.ms) || (b.q_star >= a.q_star && b.ms < a.ms)
                })
            })
            .collect();
        front.sort_by(|a, b| a.ms.total_cmp(&b.ms));
        for r in &front {
            table.push_str(&format!(
                "| {} | {:.1} | {:.1} | {} | {} | {} | {} |\n",
                part.name(),
                100.0 * r.q_star,
                r.ms,
                r.grasps,
                r.dc,
                r.rho,
                r.angles
            ));
        }
        chart.series.push(Series::line(
            part.name(),
            PALETTE[p % PALETTE.len()],
            front.iter().map(|r| (r.ms, r.q_star)).collect(),
        ));
    }
    chart.y_range = Some((0.0, 1.0));
    write_all(
        out,
        &[
            ("sensitivity.csv", csv),
            ("table1.md", table),
            ("sensitivity.svg", chart.to_svg()),
        ],
    )
}

fn write_nominal(out: &Path, parts: &[Part], runs: &[GridRun]) -> Result<(), CliError> {
    let rows: Vec<_> = runs
        .iter()
        .map(|r| {
            let nominal = NominalColumns {
                nominal_successful: r.nominal_successful,
                among_best: r.nominal_among_best,
                mean_q_relative: r.nominal_mean_q_relative,
            };
            (r.columns(parts), nominal)
        })
        .collect();
    let csv = csv_text(&rows)?;
    let with_successes: Vec<&GridRun> = runs.iter().filter(|r| r.nominal_successful > 0).collect();
    // The paper's two numbers, as averages over runs.
    let share = with_successes
        .iter()
        .map(|r| r.nominal_among_best as f64 / r.nominal_successful as f64)
        .sum::<f64>()
        / with_successes.len().max(1) as f64;
    let relative = with_successes
        .iter()
        .map(|r| r.nominal_mean_q_relative)
        .sum::<f64>()
        / with_successes.len().max(1) as f64;
    let summary = format!(
        "| runs | runs with nominal successes | share of nominal successes among the best | their mean Q / Q* |\n|---|---|---|---|\n| {} | {} | {:.1}% | {:.1}% |\n\nThe paper (84 runs): 4% and 58%.\n",
        runs.len(),
        with_successes.len(),
        100.0 * share,
        100.0 * relative
    );
    let mut chart = Chart::new(
        "Nominally successful grasps under uncertainty (Section V-B)",
        "run",
        "mean Q / Q*",
    );
    chart.y_range = Some((0.0, 1.0));
    chart.series.push(Series::dots(
        "mean Q of nominal successes / Q*",
        PALETTE[0],
        with_successes
            .iter()
            .enumerate()
            .map(|(i, r)| (i as f64, r.nominal_mean_q_relative))
            .collect(),
    ));
    chart.series.push(Series::dots(
        "share among the best",
        PALETTE[1],
        with_successes
            .iter()
            .enumerate()
            .map(|(i, r)| {
                (
                    i as f64,
                    r.nominal_among_best as f64 / r.nominal_successful as f64,
                )
            })
            .collect(),
    ));
    println!(
        "nominal successes among the best {:.1}%, their mean Q / Q* {:.1}%",
        100.0 * share,
        100.0 * relative
    );
    write_all(
        out,
        &[
            ("nominal.csv", csv),
            ("summary.md", summary),
            ("nominal.svg", chart.to_svg()),
        ],
    )
}
