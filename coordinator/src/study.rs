//! `grasp study ...`: the paper's experiments as commands. Each study writes CSV files, SVG
//! plots and a short Markdown summary into its output folder, shows progress on a terminal,
//! runs in-process or through workers (`--workers`, `--workers-dns`), and is deterministic for
//! a seed (apart from the runtime columns).

use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::time::Instant;

use clap::{Args, Subcommand};
use grasp_core::candidates::{CandidateConfig, evenly_spaced_angles};
use grasp_core::part::Part;
use grasp_core::plan::{PlanConfig, PlanOutputs, PlanResult, SuccessMatrix, plan};
use grasp_core::studies::{
    EliminationOutcome, SuccessCounts, best_settles_at, prefix_q_star, simulate_elimination_with,
    stopping_point,
};

use crate::args::ClusterArgs;
use crate::chart::{Chart, PALETTE, Series};
use crate::output::{ensure_dir, write_files};
use crate::scheduler::{ClusterConfig, Reduction, plan_on_cluster};
use crate::svg::{Style, Svg};
use crate::{CliError, load_part};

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
}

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

pub fn run(command: StudyCommand) -> Result<(), CliError> {
    match command {
        StudyCommand::Sensitivity(args) => grid_study(&args, GridStudy::Sensitivity),
        StudyCommand::Nominal(args) => grid_study(&args, GridStudy::Nominal),
        StudyCommand::Convergence(args) => convergence(&args),
        StudyCommand::Adaptive(args) => adaptive(&args),
        StudyCommand::Cloud(args) => cloud(args),
    }
}

fn input(message: String) -> CliError {
    CliError::Input(anyhow::anyhow!(message))
}

/// The study's parts, loaded (all of them checked before any work starts).
fn parts(common: &CommonArgs) -> Result<Vec<Part>, CliError> {
    let files = match &common.parts {
        Some(list) if list.is_empty() || list.iter().any(|p| p.as_os_str().is_empty()) => {
            return Err(input("--parts needs at least one file".to_owned()));
        }
        Some(list) => list.clone(),
        None => {
            let folder = Path::new("examples/parts");
            let mut found: Vec<PathBuf> = std::fs::read_dir(folder)
                .map_err(|e| {
                    input(format!(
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
    files.iter().map(|f| load_part(f)).collect()
}

fn out_dir(common: &CommonArgs, name: &str) -> Result<PathBuf, CliError> {
    let out = common
        .out
        .clone()
        .unwrap_or_else(|| Path::new("grasp-out").join(format!("study-{name}")));
    ensure_dir(&out).map_err(CliError::Runtime)?;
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
            Some(_) => Some(
                tokio::runtime::Builder::new_multi_thread()
                    .enable_all()
                    .build()
                    .map_err(|e| CliError::Runtime(e.into()))?,
            ),
            None => None,
        };
        let bar = (!common.quiet && std::io::stderr().is_terminal()).then(|| {
            let bar = indicatif::ProgressBar::new(runs);
            if let Ok(style) = indicatif::ProgressStyle::with_template(
                "{elapsed_precise} [{bar:40}] {pos}/{len} runs ({eta} left)",
            ) {
                bar.set_style(style);
            }
            bar
        });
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
        config.validate().map_err(|e| CliError::Input(e.into()))?;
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
                .map(|outcome| outcome.result)
                .map_err(|e| CliError::Runtime(e.into()))?,
            _ => plan(part, config, outputs, &|_| {}).map_err(|e| CliError::Runtime(e.into()))?,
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
    write_files(out, files).map_err(CliError::Runtime)
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum GridStudy {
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

/// The columns every grid study's CSV starts with.
const GRID_COLUMNS: &str = "part,dc,rho,angles,grasps,q_star";

impl GridRun {
    /// The values of [`GRID_COLUMNS`].
    fn fields(&self, parts: &[Part]) -> String {
        format!(
            "{},{},{},{},{},{:.4}",
            parts[self.part].name(),
            self.dc,
            self.rho,
            self.angles,
            self.grasps,
            self.q_star
        )
    }
}

fn grid_study(args: &GridArgs, study: GridStudy) -> Result<(), CliError> {
    let parts = parts(&args.common)?;
    if args.filter_distances.is_empty() || args.rho.is_empty() || args.angles.is_empty() {
        return Err(input(
            "empty grid: --dc, --rho and --angles each need at least one value".to_owned(),
        ));
    }
    let runs =
        (parts.len() * args.filter_distances.len() * args.rho.len() * args.angles.len()) as u64;
    // Every combination is checked before any runs.
    let base = base_config(args.common.seed, args.perturbations);
    for &dc in &args.filter_distances {
        for &rho in &args.rho {
            for &angles in &args.angles {
                with_grid(&base, dc, rho, angles)
                    .validate()
                    .map_err(|e| CliError::Input(e.into()))?;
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
    let mut csv = format!("{GRID_COLUMNS},runtime_ms\n");
    for r in runs {
        csv.push_str(&format!("{},{:.3}\n", r.fields(parts), r.ms));
    }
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
    let mut csv = format!("{GRID_COLUMNS},nominal_successful,among_best,mean_q_relative\n");
    for r in runs {
        csv.push_str(&format!(
            "{},{},{},{:.4}\n",
            r.fields(parts),
            r.nominal_successful,
            r.nominal_among_best,
            r.nominal_mean_q_relative
        ));
    }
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

fn convergence(args: &ConvergenceArgs) -> Result<(), CliError> {
    let parts = parts(&args.common)?;
    if !(args.change > 0.0 && args.change < 1.0) || args.window == 0 {
        return Err(input(format!(
            "invalid stopping rule: --change {} must be in (0, 1) and --window {} at least 1",
            args.change, args.window
        )));
    }
    let out = out_dir(&args.common, "convergence")?;
    let runner = Runner::new(&args.common, parts.len() as u64)?;
    let config = base_config(args.common.seed, args.perturbations);
    let mut csv = String::from("part,n,q_star,best\n");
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
            return Err(CliError::Runtime(anyhow::anyhow!(
                "the run kept no success matrix"
            )));
        };
        let points = prefix_q_star(matrix);
        for point in &points {
            csv.push_str(&format!(
                "{},{},{:.6},{}\n",
                part.name(),
                point.n,
                point.q_star,
                point.best
            ));
        }
        let last = points.last().map_or(0.0, |p| p.q_star);
        let settles = best_settles_at(&points);
        let stop = stopping_point(&points, args.window, args.change);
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
            ("convergence.csv", csv),
            ("summary.md", summary),
            ("convergence.svg", chart.to_svg()),
        ],
    )
}

fn adaptive(args: &AdaptiveArgs) -> Result<(), CliError> {
    let parts = parts(&args.common)?;
    if args.sets == 0 || args.perturbations < 2 || args.elimination.is_empty() {
        return Err(input(
            "empty grid: --sets at least 1, --perturbations at least 2, --elimination at least one R".to_owned(),
        ));
    }
    if let Some(r) = args
        .elimination
        .iter()
        .find(|r| !(r.is_finite() && (0.0..1.0).contains(*r)))
    {
        return Err(input(format!("invalid elimination R = {r}: in [0, 1)")));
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
    let mut csv = String::from("m1,r,eta_hat,expected,worst,expected_min,worst_min\n");
    let mut cells = Vec::new();
    for m1 in 1..n {
        let early: Vec<Vec<u64>> = counts.iter().map(|c| c.prefix(m1)).collect();
        for &r in &args.elimination {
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
            csv.push_str(&format!(
                "{},{},{:.6},{:.6},{:.6},{:.6},{:.6}\n",
                cell.m1,
                cell.r,
                cell.eta_hat,
                cell.expected,
                cell.worst,
                cell.expected_min,
                cell.worst_min
            ));
            cells.push(cell);
        }
    }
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
            ("adaptive.csv", csv),
            ("summary.md", summary),
            ("pareto.svg", pareto.to_svg()),
            ("map.svg", map),
        ],
    )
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
struct AdaptiveCell {
    m1: u64,
    r: f64,
    eta_hat: f64,
    expected: f64,
    worst: f64,
    expected_min: f64,
    worst_min: f64,
}

fn cloud(args: CloudArgs) -> Result<(), CliError> {
    if args.nodes.is_empty() || args.nodes.contains(&0) {
        return Err(input(
            "empty grid: --nodes needs node counts of at least 1".to_owned(),
        ));
    }
    let part = args
        .part
        .unwrap_or_else(|| PathBuf::from("examples/parts/l-bracket.json"));
    crate::bench::run(crate::bench::BenchClusterArgs {
        part: crate::args::PartArg { part },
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
