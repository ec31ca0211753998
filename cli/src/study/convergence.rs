//! Section V-D: Q* against the number of perturbations, where g* settles, and the stopping
//! rule.

use clap::Args;
use grasp_core::studies::{best_settles_at, prefix_q_star, stopping_point};

use crate::CliError;
use grasp_coordinator::render::chart::{Chart, PALETTE, Series};

use serde::Serialize;

use super::*;
use grasp_coordinator::report::table::{csv_text, fixed};

#[derive(Debug, Args)]
pub struct ConvergenceArgs {
    #[command(flatten)]
    pub common: CommonArgs,

    /// Perturbations of the one run read at every prefix.
    #[arg(long, short = 'n', default_value_t = 500)]
    pub perturbations: u64,

    /// Moving window of the stopping rule, in perturbations.
    #[arg(long, default_value_t = 20)]
    pub window: usize,

    /// The stopping rule stops once Q* varies by less than this (relative) over the window.
    #[arg(long, default_value_t = 0.05)]
    pub change: f64,

    /// The stopping rule never stops before this many perturbations: unfenced (0) it stops
    /// at 20 with gaps up to 13.9% (docs/results.md). It has no guarantee even so; `grasp
    /// plan --strategy race` stops with one.
    #[arg(long, value_name = "N", default_value_t = 100)]
    pub min_perturbations: u64,
}

pub(super) fn run(args: &ConvergenceArgs) -> Result<(), CliError> {
    let parts = parts(&args.common)?;
    if !(args.change > 0.0 && args.change < 1.0) || args.window == 0 {
        return Err(BadFlags::combination(format!(
            "invalid stopping rule: --change {} must be in (0, 1) and --window {} at least 1",
            args.change, args.window
        ))
        .into());
    }
    let out = out_dir(&args.common, "convergence")?;
    let runner = Runner::new(&args.common, parts.len() as u64)?;
    let config = base_config(args.common.seed, args.perturbations);
    let mut rows = Vec::new();
    let mut summary = String::from(
        "| part | Q* at N | g* settles at | rule stops at | Q* there | gap to Q* at N | gap at 100 |\n|---|---|---|---|---|---|---|\n",
    );
    let mut chart = Chart::new(
        "Q* against perturbations evaluated (Fig. 10)",
        "perturbations",
        "Q*",
    );
    chart.y_range = Some((0.0, 1.0));
    let mut settle_marks = Vec::new();
    for (p, part) in parts.iter().enumerate() {
        let (result, _) = runner.plan(part, &config, true)?;
        let Some(matrix) = &result.matrix else {
            return Err(anyhow::anyhow!("the run kept no success matrix").into());
        };
        let points = prefix_q_star(matrix);
        rows.extend(points.iter().map(|point| ConvergenceRow {
            part: part.name().to_owned(),
            n: point.n,
            q_star: point.q_star,
            best: point.best,
        }));
        let last = points.last().map_or(0.0, |p| p.q_star);
        let settles = best_settles_at(&points);
        let stop = stopping_point(&points, args.window, args.change, args.min_perturbations);
        let at_stop = stop.map(|n| points[n as usize - 1].q_star);
        let gap = |q: f64| format!("{:.1}%", 100.0 * (q - last).abs() / last.max(1e-12));
        summary.push_str(&format!(
            "| {} | {:.3} | {} | {} | {} | {} | {} |\n",
            part.name(),
            last,
            settles.map_or("-".to_owned(), |n| n.to_string()),
            stop.map_or("never".to_owned(), |n| n.to_string()),
            at_stop.map_or("-".to_owned(), |q| format!("{q:.3}")),
            at_stop.map_or("-".to_owned(), gap),
            points.get(99).map_or("-".to_owned(), |p| gap(p.q_star)),
        ));
        chart.series.push(Series::line(
            part.name(),
            PALETTE[p % PALETTE.len()],
            points.iter().map(|x| (x.n as f64, x.q_star)).collect(),
        ));
        if let Some(n) = settles {
            settle_marks.push((n as f64, points[n as usize - 1].q_star));
        }
    }
    runner.finish();
    chart
        .series
        .push(Series::dots("g* settles", "#000000", settle_marks));
    write_all(
        &out,
        &[
            ("convergence.csv", csv_text(&rows)?),
            ("summary.md", summary),
            ("convergence.svg", chart.to_svg()),
        ],
    )
}

/// One row of convergence.csv: Q* and g* after the first `n` perturbations.
#[derive(Serialize)]
struct ConvergenceRow {
    part: String,
    n: u64,
    #[serde(serialize_with = "fixed::<6, _>")]
    q_star: f64,
    best: usize,
}
