//! Section V-F: one elimination step simulated exactly for every M_1 and R.

use clap::Args;
use grasp_core::plan::{PlanConfig, SuccessMatrix};
use grasp_core::studies::{EliminationOutcome, SuccessCounts, simulate_elimination_with};

use crate::CliError;
use grasp_coordinator::render::chart::{Chart, PALETTE, Series};
use grasp_coordinator::render::svg::{Style, Svg};

use serde::Serialize;

use super::*;
use grasp_coordinator::report::table::{csv_text, fixed, plain};

#[derive(Debug, Args)]
pub struct AdaptiveArgs {
    #[command(flatten)]
    pub common: CommonArgs,

    /// Perturbation sets (seeds seed, seed+1, ...) per part.
    #[arg(long, default_value_t = 20)]
    pub sets: u64,

    /// Perturbations N per set.
    #[arg(long, short = 'n', default_value_t = 70)]
    pub perturbations: u64,

    /// Elimination fractions R to simulate.
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "0,0.5,0.75,0.85,0.875,0.9,0.925,0.95,0.96,0.97,0.98,0.985,0.99,0.995,0.9985"
    )]
    pub elimination: Vec<f64>,

    /// The worst case must keep at least this share of Q* (the paper's 92.6%).
    #[arg(long, default_value_t = 0.926)]
    pub worst_at_least: f64,
}

pub(super) fn run(args: &AdaptiveArgs) -> Result<(), CliError> {
    let parts = parts(&args.common)?;
    if args.sets == 0 || args.perturbations < 2 || args.elimination.is_empty() {
        return Err(BadFlags::combination(
            "empty grid: --sets at least 1, --perturbations at least 2, --elimination at least one R",
        )
        .into());
    }
    if let Some(r) = args
        .elimination
        .iter()
        .find(|r| !(r.is_finite() && (0.0..1.0).contains(*r)))
    {
        return Err(BadFlags::out_of_range("elimination R", r, "in [0, 1)").into());
    }
    let out = out_dir(&args.common, "adaptive")?;
    let runner = Runner::new(&args.common, parts.len() as u64 * args.sets)?;
    // The paper's setting: d_C = 0.06, rho = 6, |Phi| = 5.
    let base = with_grid(
        &base_config(args.common.seed, args.perturbations),
        0.06,
        6.0,
        5,
    );
    let mut matrices: Vec<SuccessMatrix> = Vec::new();
    for part in &parts {
        for set in 0..args.sets {
            let config = PlanConfig {
                seed: args.common.seed.wrapping_add(set),
                ..base.clone()
            };
            let (result, _) = runner.plan(part, &config, true)?;
            matrices.extend(result.matrix);
        }
    }
    runner.finish();
    let n = args.perturbations;
    let counts: Vec<SuccessCounts> = matrices.iter().map(SuccessCounts::new).collect();
    let cells = simulate_cells(&counts, n, &args.elimination);
    let pareto = pareto_chart(&cells);
    let cheapest = cells
        .iter()
        .filter(|c| c.worst >= args.worst_at_least)
        .min_by(|a, b| a.eta_hat.total_cmp(&b.eta_hat));
    let summary = match cheapest {
        Some(c) => format!(
            "The cheapest (M_1, R) whose mean worst-case normalised Q* is at least {:.1}%: M_1 = {}, R = {} with eta_hat = {:.4}, that is {:.1}% fewer grasp evaluations (expected {:.3}, worst {:.3}). The paper: 91.5% fewer at 92.6%.\n",
            100.0 * args.worst_at_least,
            c.m1,
            c.r,
            c.eta_hat,
            100.0 * (1.0 - c.eta_hat),
            c.expected,
            c.worst
        ),
        None => format!(
            "No simulated (M_1, R) keeps the mean worst case at {:.1}%.\n",
            100.0 * args.worst_at_least
        ),
    };
    print!("{summary}");
    let map = parameter_map(&cells, args.perturbations.min(11));
    write_all(
        &out,
        &[
            ("adaptive.csv", csv_text(&cells)?),
            ("summary.md", summary),
            ("pareto.svg", pareto),
            ("map.svg", map),
        ],
    )
}

/// Every (M_1, R) cell: one elimination step simulated exactly on every part and set.
fn simulate_cells(counts: &[SuccessCounts], n: u64, eliminations: &[f64]) -> Vec<AdaptiveCell> {
    let mut cells = Vec::new();
    for m1 in 1..n {
        let early: Vec<Vec<u64>> = counts.iter().map(|c| c.prefix(m1)).collect();
        for &r in eliminations {
            let outcomes: Vec<_> = counts
                .iter()
                .zip(&early)
                .map(|(c, early)| {
                    let grasps = c.total.len();
                    let removed = (r * grasps as f64).floor() as usize;
                    simulate_elimination_with(early, &c.total, n, m1, (grasps - removed).max(1))
                })
                .collect();
            let count = outcomes.len() as f64;
            let mean =
                |f: fn(&EliminationOutcome) -> f64| outcomes.iter().map(f).sum::<f64>() / count;
            let min =
                |f: fn(&EliminationOutcome) -> f64| outcomes.iter().map(f).fold(1.0, f64::min);
            let cell = AdaptiveCell {
                m1,
                r,
                eta_hat: mean(|o| o.eta_hat),
                expected: mean(|o| o.expected),
                worst: mean(|o| o.worst),
                expected_min: min(|o| o.expected),
                worst_min: min(|o| o.worst),
            };
            cells.push(cell);
        }
    }
    cells
}

/// Fig. 14: normalised Q* against evaluations, the Pareto fronts over every cell.
fn pareto_chart(cells: &[AdaptiveCell]) -> String {
    // Pareto fronts (Fig. 14): for each eta_hat, the best quality no cheaper cell beats.
    let front = |quality: fn(&AdaptiveCell) -> f64| {
        let mut sorted: Vec<&AdaptiveCell> = cells.iter().collect();
        sorted.sort_by(|a, b| a.eta_hat.total_cmp(&b.eta_hat));
        let mut best = f64::NEG_INFINITY;
        let mut points = Vec::new();
        for c in sorted {
            if quality(c) > best {
                best = quality(c);
                points.push((100.0 * c.eta_hat, best));
            }
        }
        points
    };
    let mut pareto = Chart::new(
        "Normalised Q* against grasp evaluations, Pareto fronts over M_1 and R (Fig. 14)",
        "evaluations (% of non-adaptive)",
        "normalised Q*",
    );
    pareto.series.push(Series::line(
        "expected, mean over parts and sets",
        PALETTE[3],
        front(|c| c.expected),
    ));
    pareto
        .series
        .push(Series::line("worst case, mean", "#000000", front(|c| c.worst)).dashed());
    pareto.to_svg()
}

/// Fig. 15: mean worst-case normalised Q* for M_1 in 1..m1_end and R >= 0.85, as coloured
/// cells (white 0.5 or less, dark blue 1) labelled with eta_hat.
fn parameter_map(cells: &[AdaptiveCell], m1_end: u64) -> String {
    use grasp_core::geometry::Point;
    let mut rs: Vec<f64> = cells.iter().map(|c| c.r).filter(|r| *r >= 0.85).collect();
    rs.sort_by(f64::total_cmp);
    rs.dedup();
    let (cw, ch) = (10.0, 6.0);
    let width = cw * (m1_end - 1) as f64;
    let height = ch * rs.len() as f64;
    let mut svg = Svg::new(
        Point::new(-12.0, -8.0),
        Point::new(width, height + 6.0),
        2.0,
    );
    for c in cells.iter().filter(|c| c.m1 < m1_end && c.r >= 0.85) {
        let Some(row) = rs.iter().position(|r| *r == c.r) else {
            continue;
        };
        let x = cw * (c.m1 - 1) as f64;
        let y = ch * row as f64;
        let level = ((c.worst - 0.5) / 0.5).clamp(0.0, 1.0);
        let shade = (255.0 * (1.0 - level)) as u8;
        let colour = format!("#{shade:02x}{shade:02x}ff");
        let square = [
            Point::new(x, y),
            Point::new(x + cw, y),
            Point::new(x + cw, y + ch),
            Point::new(x, y + ch),
        ];
        svg.polygon(&square, Style::stroke("#ffffff", 0.1).with_fill(&colour));
        svg.text(
            Point::new(x + 1.0, y + 2.0),
            1.8,
            "#000",
            &format!("{:.3}", c.worst),
        );
    }
    for (i, r) in rs.iter().enumerate() {
        svg.text(
            Point::new(-11.0, ch * i as f64 + 2.0),
            2.0,
            "#000",
            &format!("R={r}"),
        );
    }
    for m1 in 1..m1_end {
        svg.text(
            Point::new(cw * (m1 - 1) as f64 + 3.0, -3.0),
            2.0,
            "#000",
            &format!("M1={m1}"),
        );
    }
    svg.text(
        Point::new(0.0, height + 3.0),
        2.4,
        "#000",
        "mean worst-case normalised Q* (Fig. 15): darker is better",
    );
    svg.finish(900.0)
}

/// One (M_1, R) of the adaptive study, averaged over every part and perturbation set.
#[derive(Serialize)]
struct AdaptiveCell {
    m1: u64,
    #[serde(serialize_with = "plain")]
    r: f64,
    #[serde(serialize_with = "fixed::<6, _>")]
    eta_hat: f64,
    #[serde(serialize_with = "fixed::<6, _>")]
    expected: f64,
    #[serde(serialize_with = "fixed::<6, _>")]
    worst: f64,
    #[serde(serialize_with = "fixed::<6, _>")]
    expected_min: f64,
    #[serde(serialize_with = "fixed::<6, _>")]
    worst_min: f64,
}
