//! `grasp study fidelity`: the model against the physics yardstick. On every part: all
//! candidates on the nominal part, and the grasps with the highest Q plus a seeded random
//! sample of the others under the tolerance (each on the first perturbations of the plan's
//! streams). Counted per (grasp, part) pair: both successful; model success / physics failure
//! (a broken lower bound, each listed with its physics phase and the model's push case); model
//! failure / physics success by the model's failure reason (where the model is more
//! conservative than it needs to be); recall; and Spearman's rank correlation of Q against the
//! physics success rate.

use std::collections::BTreeMap;

use clap::Args;
use grasp_core::candidates::Grasp;
use grasp_core::contact::{Jaw, first_contact};
use grasp_core::evaluate::{Evaluator, Scratch};
use grasp_core::geometry::Point;
use grasp_core::model::ModelConfig;
use grasp_core::outcome::Outcome;
use grasp_core::plan::{PlanConfig, PlanSettings, SuccessMatrix};
use grasp_core::push::{Push, analyze_push};
use grasp_core::sampling::PerturbationSampler;
use grasp_core::studies::spearman;
use grasp_sim::batch::SimulationJob;
use grasp_sim::config::SimConfig;
use grasp_sim::outcome::SimOutcome;
use rand::SeedableRng;
use rand::seq::SliceRandom;
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::Serialize;

use super::*;
use crate::args::{GripperArgs, RuleArgs};
use grasp_coordinator::report::table::{csv_text, fixed, fixed_or_empty};

#[derive(Debug, Args)]
pub struct FidelityArgs {
    #[command(flatten)]
    pub common: CommonArgs,

    /// Perturbations for the model's Q.
    #[arg(long, short = 'n', default_value_t = 100)]
    pub perturbations: u64,

    /// Perturbations each selected grasp is simulated on (the plan's first ones).
    #[arg(long, default_value_t = 20)]
    pub sim_perturbations: u64,

    /// Grasps with the highest Q simulated under the tolerance.
    #[arg(long, default_value_t = 5)]
    pub top: usize,

    /// Further grasps drawn at random (from the seed) among the rest.
    #[arg(long, default_value_t = 10)]
    pub sample: usize,

    /// Threads for the physics (0: all cores). Results do not depend on it.
    #[arg(long, value_name = "T", default_value_t = 0)]
    pub threads: usize,

    /// The model's rules (to measure what the margins and the closure modes cost in recall
    /// and save in broken bounds).
    #[command(flatten)]
    pub rules: RuleArgs,

    /// The gripper both judges use (each part file's own, under these flags).
    #[command(flatten)]
    pub gripper: GripperArgs,
}

/// The four ways model and physics can answer one (grasp, part) pair.
#[derive(Debug, Clone, Default, PartialEq)]
struct Agreement {
    both: u64,
    /// Model success, physics failure: the lower bound broken.
    model_only: u64,
    /// Model failure, physics success, by the model's failure reason.
    physics_only: BTreeMap<&'static str, u64>,
    /// The same pairs' physics turns during the push, summed (degrees, absolute), by reason.
    physics_only_turn: BTreeMap<&'static str, f64>,
    neither: u64,
}

impl Agreement {
    fn add(&mut self, model: Outcome, physics: &SimOutcome) {
        match (model, physics.is_success()) {
            (Outcome::Success(_), true) => self.both += 1,
            (Outcome::Success(_), false) => self.model_only += 1,
            (Outcome::Failure(reason), true) => {
                *self.physics_only.entry(reason.name()).or_default() += 1;
                *self.physics_only_turn.entry(reason.name()).or_default() +=
                    physics.push_turn.to_degrees().abs();
            }
            (Outcome::Failure(_), false) => self.neither += 1,
        }
    }

    fn physics_only_total(&self) -> u64 {
        self.physics_only.values().sum()
    }

    fn pairs(&self) -> u64 {
        self.both + self.model_only + self.physics_only_total() + self.neither
    }

    /// Model successes among physics successes.
    fn recall(&self) -> Option<f64> {
        let physics = self.both + self.physics_only_total();
        (physics > 0).then(|| self.both as f64 / physics as f64)
    }

    fn merge(&mut self, other: &Agreement) {
        self.both += other.both;
        self.model_only += other.model_only;
        self.neither += other.neither;
        for (reason, count) in &other.physics_only {
            *self.physics_only.entry(reason).or_default() += count;
        }
        for (reason, turn) in &other.physics_only_turn {
            *self.physics_only_turn.entry(reason).or_default() += turn;
        }
    }
}

/// One row of fidelity.csv.
#[derive(Serialize)]
struct FidelityRow<'a> {
    part: &'a str,
    nominal_grasps: u64,
    nominal_both: u64,
    nominal_model_only: u64,
    nominal_physics_only: u64,
    nominal_neither: u64,
    #[serde(serialize_with = "fixed_or_empty::<3, _>")]
    nominal_recall: Option<f64>,
    toleranced_pairs: u64,
    toleranced_both: u64,
    toleranced_model_only: u64,
    toleranced_physics_only: u64,
    toleranced_neither: u64,
    #[serde(serialize_with = "fixed_or_empty::<3, _>")]
    toleranced_recall: Option<f64>,
    #[serde(serialize_with = "fixed_or_empty::<3, _>")]
    spearman_q_physics: Option<f64>,
}

/// One row of broken-bounds.csv: a pair the model calls successful and the physics does not.
#[derive(Serialize)]
struct BrokenBound<'a> {
    part: &'a str,
    grasp: usize,
    /// `nominal`, or the perturbation index.
    perturbation: String,
    physics_phase: &'static str,
    model_push_case: &'static str,
    model_closure: &'static str,
}

/// One row of conservative.csv: a pair the physics holds and the model does not prove.
#[derive(Serialize)]
struct ConservativeCase<'a> {
    part: &'a str,
    grasp: usize,
    /// `nominal`, or the perturbation index.
    perturbation: String,
    model_reason: &'static str,
    /// How far the part turned during the physics' push, degrees (counter-clockwise).
    #[serde(serialize_with = "fixed::<1, _>")]
    physics_turn_deg: f64,
    /// Jaw 1's travel until the push settled, R_max.
    #[serde(serialize_with = "fixed::<3, _>")]
    physics_push_travel: f64,
}

/// One row of q-against-physics.csv.
#[derive(Serialize)]
struct RateRow<'a> {
    part: &'a str,
    grasp: usize,
    selected_as: &'static str,
    #[serde(serialize_with = "fixed::<4, _>")]
    q: f64,
    #[serde(serialize_with = "fixed::<4, _>")]
    physics_rate: f64,
}

struct PartFindings<'a> {
    row: FidelityRow<'a>,
    nominal: Agreement,
    toleranced: Agreement,
    broken: Vec<BrokenBound<'a>>,
    conservative: Vec<ConservativeCase<'a>>,
    rates: Vec<RateRow<'a>>,
}

pub(super) fn run(args: &FidelityArgs) -> Result<(), CliError> {
    let parts = parts(&args.common)?;
    if args.perturbations == 0 || args.sim_perturbations == 0 || args.top + args.sample == 0 {
        return Err(BadFlags::combination(
            "empty study: -n and --sim-perturbations at least 1, --top + --sample at least 1",
        )
        .into());
    }
    if args.sim_perturbations > args.perturbations {
        return Err(BadFlags::combination(format!(
            "--sim-perturbations {} is more than -n {}: the physics runs on the plan's perturbations",
            args.sim_perturbations, args.perturbations
        ))
        .into());
    }
    grasp_core::params::check_threads(args.threads)?;
    // The rule flags on the defaults, checked once: each part's plan takes their margins and
    // closure modes.
    let rules = args.rules.apply(PlanSettings::default()).resolve()?;
    let out = out_dir(&args.common, "fidelity")?;
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(args.threads)
        .build()
        .map_err(|e| anyhow::anyhow!("cannot start the simulation threads: {e}"))?;
    let runner = Runner::new(&args.common, parts.len() as u64)?;
    let mut findings = Vec::new();
    for part in &parts {
        let mut gripper = PlanSettings::default();
        args.gripper.apply(&mut gripper, part)?;
        let config = PlanConfig {
            margins: rules.margins,
            closure: rules.closure,
            gripper: gripper.resolve()?.gripper,
            ..base_config(args.common.seed, args.perturbations)
        };
        let (result, _) = runner.plan(part, &config, true)?;
        findings.push(pool.install(|| part_findings(part, &config, &result, args))?);
    }
    runner.finish();
    write_findings(&out, &findings, args.sim_perturbations)
}

/// One part's model and physics side by side: its candidates, the model that judges them
/// and the simulation that tests them, on the plan's perturbations.
struct PartStudy<'a> {
    part: &'a Part,
    grasps: Vec<Grasp>,
    model: ModelConfig,
    job: SimulationJob,
}

/// The cases one part's comparisons found: pairs the model proves and physics breaks, and
/// pairs physics holds that the model does not prove.
struct Ledger<'a> {
    name: &'a str,
    broken: Vec<BrokenBound<'a>>,
    conservative: Vec<ConservativeCase<'a>>,
}

impl<'a> Ledger<'a> {
    /// Count one (grasp, perturbation) pair in `agreement` and note it if the two disagree.
    fn compare(
        &mut self,
        agreement: &mut Agreement,
        study: &PartStudy<'a>,
        (grasp, perturbation): (usize, String),
        (model, physics): (Outcome, &SimOutcome),
        shape: (&[Point], Point),
    ) {
        agreement.add(model, physics);
        if let (Outcome::Failure(reason), true) = (model, physics.is_success()) {
            self.conservative.push(ConservativeCase {
                part: self.name,
                grasp,
                perturbation: perturbation.clone(),
                model_reason: reason.name(),
                physics_turn_deg: physics.push_turn.to_degrees(),
                physics_push_travel: physics.push_travel,
            });
        }
        if model.is_success() && !physics.is_success() {
            self.broken.push(broken_bound(
                self.name,
                &study.grasps[grasp],
                perturbation,
                physics,
                model,
                shape,
                &study.model,
            ));
        }
    }
}

fn part_findings<'a>(
    part: &'a Part,
    config: &PlanConfig,
    result: &PlanResult,
    args: &FidelityArgs,
) -> Result<PartFindings<'a>, CliError> {
    let grasps = grasp_core::candidates::generate_candidates(part, &config.candidates)?.grasps;
    let study = PartStudy {
        part,
        model: ModelConfig::new(part, &config.gripper, &config.margins, config.closure)?,
        job: SimulationJob::new(
            part,
            grasps.clone(),
            &config.gripper,
            config.seed,
            config.sampler,
            SimConfig::default(),
        )?,
        grasps,
    };
    let matrix = result
        .matrix
        .as_ref()
        .ok_or_else(|| anyhow::anyhow!("the plan kept no success matrix"))?;
    let mut ledger = Ledger {
        name: part.name(),
        broken: Vec::new(),
        conservative: Vec::new(),
    };
    let nominal = nominal_agreement(&study, &mut ledger);
    // Under the tolerance: the top grasps by Q and a seeded sample of the rest.
    let selected = select_grasps(result, args, config.seed);
    let sampler = PerturbationSampler::new(part, config.seed, config.sampler);
    let toleranced = ToleranceRun {
        study: &study,
        sampler: &sampler,
        matrix,
        perturbations: args.sim_perturbations,
    };
    let (toleranced, successes) = toleranced.agreement(&selected, &mut ledger);
    let rates: Vec<RateRow> = selected
        .iter()
        .map(|&(g, selected_as)| RateRow {
            part: ledger.name,
            grasp: g,
            selected_as,
            q: result.grasps[g].rate().q(),
            physics_rate: successes[g] as f64 / args.sim_perturbations as f64,
        })
        .collect();
    Ok(PartFindings {
        row: fidelity_row(ledger.name, &nominal, &toleranced, &rates),
        nominal,
        toleranced,
        broken: ledger.broken,
        conservative: ledger.conservative,
        rates,
    })
}

/// Model against physics on the nominal part, every candidate.
fn nominal_agreement<'a>(study: &PartStudy<'a>, ledger: &mut Ledger<'a>) -> Agreement {
    let part = study.part;
    let evaluator = Evaluator::new(&study.grasps, study.model);
    let all: Vec<usize> = (0..study.grasps.len()).collect();
    let mut model_nominal = Vec::new();
    evaluator.evaluate(
        part.vertices(),
        part.com(),
        &all,
        &mut Scratch::default(),
        &mut model_nominal,
    );
    let physics_nominal: Vec<SimOutcome> = all
        .par_iter()
        .map(|&i| study.job.simulate_nominal(i, None))
        .collect();
    let mut nominal = Agreement::default();
    for (i, (model, physics)) in model_nominal.iter().zip(&physics_nominal).enumerate() {
        let shape = (part.vertices(), part.com());
        let pair = (i, "nominal".to_owned());
        ledger.compare(&mut nominal, study, pair, (*model, physics), shape);
    }
    nominal
}

/// The selected grasps on the first perturbations of the plan, in physics and in the model.
struct ToleranceRun<'s, 'a> {
    study: &'s PartStudy<'a>,
    sampler: &'s PerturbationSampler,
    /// The plan's success matrix, which the model's outcomes must agree with.
    matrix: &'s SuccessMatrix,
    perturbations: u64,
}

impl<'a> ToleranceRun<'_, 'a> {
    /// The agreement over every (selected grasp, perturbation) pair, and each grasp's physics
    /// successes.
    fn agreement(
        &self,
        selected: &[(usize, &'static str)],
        ledger: &mut Ledger<'a>,
    ) -> (Agreement, Vec<u64>) {
        let study = self.study;
        let pairs: Vec<(usize, u64)> = selected
            .iter()
            .flat_map(|&(g, _)| (0..self.perturbations).map(move |k| (g, k)))
            .collect();
        let physics: Vec<SimOutcome> = pairs
            .par_iter()
            .map(|&(g, k)| study.job.simulate_perturbation(g, k))
            .collect();
        let evaluator = Evaluator::new(&study.grasps, study.model);
        let mut toleranced = Agreement::default();
        let mut successes = vec![0u64; study.grasps.len()];
        let mut scratch = Scratch::default();
        let mut outcome = Vec::new();
        for (&(g, k), physics) in pairs.iter().zip(&physics) {
            let (perturbed, draw) = self.sampler.draw(k);
            // The matrix says whether the model proved success; evaluate again for the reason.
            outcome.clear();
            let (vertices, com) = (&perturbed.vertices, perturbed.com);
            evaluator.evaluate(vertices, com, &[g], &mut scratch, &mut outcome);
            let model = outcome[0];
            debug_assert_eq!(
                model.is_success() && draw.is_valid(),
                self.matrix.bits.get(k, g)
            );
            successes[g] += u64::from(physics.is_success());
            let pair = (g, k.to_string());
            ledger.compare(
                &mut toleranced,
                study,
                pair,
                (model, physics),
                (vertices, com),
            );
        }
        (toleranced, successes)
    }
}

/// The part's row of the summary table.
fn fidelity_row<'a>(
    name: &'a str,
    nominal: &Agreement,
    toleranced: &Agreement,
    rates: &[RateRow],
) -> FidelityRow<'a> {
    let correlation = spearman(
        &rates
            .iter()
            .map(|r| (r.q, r.physics_rate))
            .collect::<Vec<_>>(),
    );
    FidelityRow {
        part: name,
        nominal_grasps: nominal.pairs(),
        nominal_both: nominal.both,
        nominal_model_only: nominal.model_only,
        nominal_physics_only: nominal.physics_only_total(),
        nominal_neither: nominal.neither,
        nominal_recall: nominal.recall(),
        toleranced_pairs: toleranced.pairs(),
        toleranced_both: toleranced.both,
        toleranced_model_only: toleranced.model_only,
        toleranced_physics_only: toleranced.physics_only_total(),
        toleranced_neither: toleranced.neither,
        toleranced_recall: toleranced.recall(),
        spearman_q_physics: correlation,
    }
}

/// The `top` grasps by Q (ties by id), then `sample` drawn at random from the rest.
fn select_grasps(
    result: &PlanResult,
    args: &FidelityArgs,
    seed: u64,
) -> Vec<(usize, &'static str)> {
    let mut by_q: Vec<usize> = (0..result.grasps.len()).collect();
    by_q.sort_by(|&a, &b| {
        result.grasps[b]
            .rate()
            .q()
            .total_cmp(&result.grasps[a].rate().q())
            .then(a.cmp(&b))
    });
    let top = args.top.min(by_q.len());
    let mut rest = by_q.split_off(top);
    rest.shuffle(&mut ChaCha8Rng::seed_from_u64(seed));
    rest.truncate(args.sample);
    rest.sort_unstable();
    by_q.iter()
        .map(|&g| (g, "top"))
        .chain(rest.iter().map(|&g| (g, "sample")))
        .collect()
}

fn broken_bound<'a>(
    part: &'a str,
    grasp: &Grasp,
    perturbation: String,
    physics: &SimOutcome,
    model: Outcome,
    (vertices, com): (&[Point], Point),
    config: &ModelConfig,
) -> BrokenBound<'a> {
    let jaw = Jaw::new(grasp, config.jaw_width);
    let push_case =
        first_contact(vertices, &jaw, config.length_tolerance).map_or("no_contact", |contact| {
            match analyze_push(vertices, com, &jaw, &contact, config) {
                Push::Aligned(aligned) => aligned.case.name(),
                Push::TwoPoint(_) => "two_point",
                Push::Failed(reason) => reason.name(),
            }
        });
    BrokenBound {
        part,
        grasp: grasp.id,
        perturbation,
        physics_phase: physics.failure.map_or("held", |p| p.name()),
        model_push_case: push_case,
        model_closure: match model {
            Outcome::Success(mode) => mode.name(),
            Outcome::Failure(reason) => reason.name(),
        },
    }
}

/// How many grasps' physics success rates lie more than two standard errors below their Q, the
/// standard error being that of a rate Q measured over `trials` simulations: the test of
/// the lower bound under tolerance.
fn rates_clearly_below_q(rates: &[(f64, f64)], trials: u64) -> usize {
    rates
        .iter()
        .filter(|&&(q, physics)| {
            let standard_error = (q * (1.0 - q) / trials.max(1) as f64).sqrt();
            physics < q - 2.0 * standard_error
        })
        .count()
}

fn write_findings(out: &Path, findings: &[PartFindings], trials: u64) -> Result<(), CliError> {
    let rows: Vec<&FidelityRow> = findings.iter().map(|f| &f.row).collect();
    let broken: Vec<&BrokenBound> = findings.iter().flat_map(|f| &f.broken).collect();
    let rates: Vec<&RateRow> = findings.iter().flat_map(|f| &f.rates).collect();
    let conservative: Vec<&ConservativeCase> =
        findings.iter().flat_map(|f| &f.conservative).collect();
    let (mut nominal, mut toleranced) = (Agreement::default(), Agreement::default());
    for f in findings {
        nominal.merge(&f.nominal);
        toleranced.merge(&f.toleranced);
    }
    let all_rates: Vec<(f64, f64)> = rates.iter().map(|r| (r.q, r.physics_rate)).collect();
    let mut summary = summary_markdown(findings, &nominal, &toleranced, spearman(&all_rates));
    // Violations as a share of model successes (the bound for a model-rule change:
    // at most 2%), at nominal and under tolerance.
    let violations = |a: &Agreement| {
        let model_successes = a.both + a.model_only;
        format!(
            "{} of {} ({:.1}%)",
            a.model_only,
            model_successes,
            100.0 * a.model_only as f64 / model_successes.max(1) as f64
        )
    };
    summary.push_str(&format!(
        "\nModel successes that physics fails: nominal {}, toleranced pairs {}. Grasps whose physics rate lies more than two standard errors (of a rate Q over {trials} trials) below Q: {} of {}.\n",
        violations(&nominal),
        violations(&toleranced),
        rates_clearly_below_q(&all_rates, trials),
        all_rates.len(),
    ));
    let choice = best_grasp_choice(&rates);
    summary.push_str(&format!(
        "Among each part's simulated grasps, the grasp with the highest Q is not the one with the highest physics rate P on {} of {} parts; following Q gives up P by {:.3} on average over all parts and {:.3} at most{}.\n",
        choice.differ,
        choice.parts,
        choice.mean_loss,
        choice.worst_loss,
        choice.worst_part.map_or(String::new(), |part| format!(" ({part})")),
    ));
    print!("{summary}");
    write_all(
        out,
        &[
            ("fidelity.csv", csv_text(&rows)?),
            ("broken-bounds.csv", csv_text(&broken)?),
            ("conservative.csv", csv_text(&conservative)?),
            ("q-against-physics.csv", csv_text(&rates)?),
            ("fidelity.md", summary),
        ],
    )
}

/// How the model's choice of grasp compares with the physics' over each part's simulated
/// grasps.
#[derive(Debug, Clone, PartialEq, Default)]
struct BestGraspChoice<'a> {
    parts: usize,
    /// Parts whose highest-Q grasp has a lower physics rate than their highest-P grasp.
    differ: usize,
    /// P(highest-P grasp) - P(highest-Q grasp), averaged over the parts, and its largest.
    mean_loss: f64,
    worst_loss: f64,
    worst_part: Option<&'a str>,
}

/// Per part (rows in part order): the highest-Q grasp (the first on ties) against the
/// highest-P grasp. The top grasps by Q are always simulated, so the highest-Q grasp is the
/// plan's g*; the highest-P grasp is the best physics found among those simulated.
fn best_grasp_choice<'a>(rates: &[&RateRow<'a>]) -> BestGraspChoice<'a> {
    let mut choice = BestGraspChoice::default();
    let mut total_loss = 0.0;
    for part_rows in rates.chunk_by(|a, b| a.part == b.part) {
        let first_max = |key: fn(&RateRow) -> f64| {
            part_rows
                .iter()
                .fold(None::<&RateRow>, |best, row| match best {
                    Some(best) if key(best) >= key(row) => Some(best),
                    _ => Some(row),
                })
        };
        let (Some(by_q), Some(by_p)) = (first_max(|r| r.q), first_max(|r| r.physics_rate)) else {
            continue;
        };
        let loss = by_p.physics_rate - by_q.physics_rate;
        choice.parts += 1;
        total_loss += loss;
        if loss > 0.0 {
            choice.differ += 1;
        }
        if loss > choice.worst_loss {
            (choice.worst_loss, choice.worst_part) = (loss, Some(by_q.part));
        }
    }
    choice.mean_loss = total_loss / choice.parts.max(1) as f64;
    choice
}

fn summary_markdown(
    findings: &[PartFindings],
    nominal: &Agreement,
    toleranced: &Agreement,
    correlation: Option<f64>,
) -> String {
    let number = |x: Option<f64>| x.map_or("-".to_owned(), |x| format!("{x:.2}"));
    let mut text = String::from(
        "| part | nominal: both | model only (broken) | physics only | neither | recall | toleranced pairs: both | model only (broken) | physics only | neither | recall | Spearman(Q, physics) |\n|---|---|---|---|---|---|---|---|---|---|---|---|\n",
    );
    for f in findings {
        let r = &f.row;
        text.push_str(&format!(
            "| {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} |\n",
            r.part,
            r.nominal_both,
            r.nominal_model_only,
            r.nominal_physics_only,
            r.nominal_neither,
            number(r.nominal_recall),
            r.toleranced_both,
            r.toleranced_model_only,
            r.toleranced_physics_only,
            r.toleranced_neither,
            number(r.toleranced_recall),
            number(r.spearman_q_physics),
        ));
    }
    text.push_str(&format!(
        "| **all** | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} |\n\n",
        nominal.both,
        nominal.model_only,
        nominal.physics_only_total(),
        nominal.neither,
        number(nominal.recall()),
        toleranced.both,
        toleranced.model_only,
        toleranced.physics_only_total(),
        toleranced.neither,
        number(toleranced.recall()),
        number(correlation),
    ));
    let mut reasons = nominal.clone();
    reasons.merge(toleranced);
    text.push_str("Model failure / physics success, by the model's failure reason (nominal and toleranced pairs), with the mean turn of the part during the physics' push:\n\n| model failure reason | pairs | mean physics turn (deg) |\n|---|---|---|\n");
    let mut by_count: Vec<(&&str, &u64)> = reasons.physics_only.iter().collect();
    by_count.sort_by(|a, b| b.1.cmp(a.1).then(a.0.cmp(b.0)));
    for (reason, count) in by_count {
        let turn = reasons
            .physics_only_turn
            .get(reason)
            .copied()
            .unwrap_or(0.0);
        text.push_str(&format!(
            "| {reason} | {count} | {:.1} |\n",
            turn / (*count).max(1) as f64
        ));
    }
    text
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_rate_counts_as_below_q_only_beyond_two_standard_errors() {
        // Q = 0.5 over 20 trials: one standard error is 0.112, two reach down to 0.276.
        let rates = [(0.5, 0.3), (0.5, 0.25), (1.0, 0.95), (0.0, 0.0), (0.8, 0.9)];
        // 0.25 < 0.276 and, at Q = 1 (no spread), 0.95 < 1.
        assert_eq!(rates_clearly_below_q(&rates, 20), 2);
        assert_eq!(rates_clearly_below_q(&[], 20), 0);
    }

    #[test]
    fn agreement_counts_every_combination_and_recall_is_model_among_physics() {
        let held = SimOutcome {
            failure: None,
            steps: 1,
            push_travel: 0.0,
            push_turn: 0.0,
        };
        let dropped = SimOutcome {
            failure: Some(grasp_sim::outcome::FailurePhase::NotHeld),
            ..held
        };
        let yes = Outcome::Success(grasp_core::outcome::ClosureMode::Friction);
        let no = Outcome::Failure(grasp_core::outcome::FailureReason::RotationAway);
        let mut a = Agreement::default();
        a.add(yes, &held);
        a.add(yes, &dropped);
        a.add(no, &held);
        a.add(no, &held);
        a.add(no, &dropped);
        assert_eq!(
            (a.both, a.model_only, a.physics_only_total(), a.neither),
            (1, 1, 2, 1)
        );
        assert_eq!(a.pairs(), 5);
        assert_eq!(a.recall(), Some(1.0 / 3.0));
        assert_eq!(a.physics_only.get("rotation_away"), Some(&2));
    }

    #[test]
    fn the_models_choice_is_compared_with_the_physics_best_part_by_part() {
        let row = |part, grasp, q, physics_rate| RateRow {
            part,
            grasp,
            selected_as: "top",
            q,
            physics_rate,
        };
        let rows = [
            // a: Q picks grasp 0 (P 0.5), physics' best is grasp 1 (P 0.9): 0.4 lost.
            row("a", 0, 0.8, 0.5),
            row("a", 1, 0.7, 0.9),
            // b: the two agree.
            row("b", 0, 0.9, 0.95),
            row("b", 1, 0.2, 0.3),
            // c: a tie in Q keeps the first; its P is the best too.
            row("c", 3, 0.6, 0.7),
            row("c", 4, 0.6, 0.2),
        ];
        let refs: Vec<&RateRow> = rows.iter().collect();
        let choice = best_grasp_choice(&refs);
        assert_eq!((choice.parts, choice.differ), (3, 1));
        assert!((choice.mean_loss - 0.4 / 3.0).abs() < 1e-12);
        assert!((choice.worst_loss - 0.4).abs() < 1e-12);
        assert_eq!(choice.worst_part, Some("a"));
    }
}
