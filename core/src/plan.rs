//! Grasp planning (Algorithm 2) with the analysis of Algorithm 1: candidates, perturbations in
//! rounds, adaptive elimination between rounds, quality per grasp, the best grasp, and the
//! "ignoring shape uncertainty" baseline.
//!
//! Perturbation `k` is drawn from its own `(seed, k)` stream and evaluated independently, so the
//! per-grasp counts are sums over indices and do not depend on how indices are spread over
//! threads (or, later, over workers). Round `m` evaluates indices
//! `[M_1 + ... + M_{m-1}, M_1 + ... + M_m)` on the grasps still active.
//!
//! Adaptive elimination (Section IV-C, model notes): after every round but the last,
//! `floor(R |G_m|)` grasps are removed, keeping the `|G_m| - floor(R |G_m|)` (at least one) with
//! the most successes so far; ties at the cut are broken at random from the job seed. `R` is the
//! fraction *removed*; `R = 0` is the non-adaptive algorithm.

use rand::SeedableRng;
use rand::seq::SliceRandom;
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

use crate::candidates::{CandidateConfig, CandidateSet, generate_candidates};
use crate::evaluate::{Evaluator, Scratch};
use crate::gripper::GripperConfig;
use crate::model::{ClosureOptions, Margins, ModelConfig};
use crate::outcome::{ClosureMode, FailureReason, OUTCOME_CODES, Outcome};
use crate::params::InvalidParameter;
use crate::part::Part;
use crate::push::PushCase;
use crate::sampling::{Draw, PerturbationSampler, PerturbedPart, SamplerConfig};

/// The most perturbations one job may request.
pub const MAX_PERTURBATIONS: u64 = 100_000_000;

/// Stream numbers from here down are reserved for tie-breaking (one per round); perturbation
/// indices stay far below.
const TIE_BREAK_STREAM: u64 = u64::MAX;

/// z for a one-sided 95% bound.
const Z_95: f64 = 1.644_853_626_951_472_2;

/// Everything a planning job needs besides the part.
#[derive(Debug, Clone, PartialEq)]
pub struct PlanConfig {
    pub candidates: CandidateConfig,
    pub gripper: GripperConfig,
    pub margins: Margins,
    pub closure: ClosureOptions,
    /// Perturbations per round, M = (M_1, ..., M_m); N is their sum.
    pub schedule: Vec<u64>,
    /// Fraction R of the active grasps removed after each round but the last, in [0, 1).
    pub elimination: f64,
    pub seed: u64,
    pub sampler: SamplerConfig,
    /// Worker threads for the in-process run (0: all cores).
    pub threads: usize,
}

impl Default for PlanConfig {
    /// The paper's defaults: N = 100 in one round, no elimination.
    fn default() -> Self {
        PlanConfig {
            candidates: CandidateConfig::default(),
            gripper: GripperConfig::default(),
            margins: Margins::default(),
            closure: ClosureOptions::default(),
            schedule: vec![100],
            elimination: 0.0,
            seed: 1,
            sampler: SamplerConfig::default(),
            threads: 0,
        }
    }
}

impl PlanConfig {
    /// N, the total number of perturbations.
    pub fn perturbations(&self) -> u64 {
        self.schedule.iter().sum()
    }

    pub fn validate(&self) -> Result<(), InvalidParameter> {
        self.candidates.validate()?;
        self.gripper.validate()?;
        self.margins.validate()?;
        if self.schedule.is_empty() || self.schedule.contains(&0) {
            return Err(InvalidParameter::new(
                "schedule",
                format!("{:?}", self.schedule),
                "every round needs at least one perturbation (N >= 1)",
            ));
        }
        let total = self
            .schedule
            .iter()
            .try_fold(0u64, |acc, &m| acc.checked_add(m));
        if total.is_none_or(|t| t > MAX_PERTURBATIONS) {
            return Err(InvalidParameter::new(
                "perturbations",
                format!("{:?}", self.schedule),
                "at most 100,000,000 perturbations",
            ));
        }
        if !(self.elimination.is_finite() && (0.0..1.0).contains(&self.elimination)) {
            return Err(InvalidParameter::new(
                "elimination",
                self.elimination,
                "the elimination fraction R must be in [0, 1)",
            ));
        }
        if self.sampler.max_attempts == 0 {
            return Err(InvalidParameter::new(
                "max-attempts",
                0,
                "at least one draw per perturbation",
            ));
        }
        Ok(())
    }
}

/// A one-sided 95% lower confidence bound on a proportion (Wilson score).
pub fn wilson_lower_95(successes: u64, trials: u64) -> f64 {
    if trials == 0 {
        return 0.0;
    }
    let n = trials as f64;
    let p = successes as f64 / n;
    let z2 = Z_95 * Z_95;
    let centre = p + z2 / (2.0 * n);
    let spread = Z_95 * (p * (1.0 - p) / n + z2 / (4.0 * n * n)).sqrt();
    ((centre - spread) / (1.0 + z2 / n)).max(0.0)
}

/// Per-grasp results.
#[derive(Debug, Clone, PartialEq)]
pub struct GraspResult {
    pub successes: u64,
    /// Perturbations this grasp was evaluated on.
    pub trials: u64,
    /// Outcome counts by [`Outcome::code`].
    pub outcomes: [u64; OUTCOME_CODES],
    /// The round after which it was eliminated (1-based), if it was.
    pub eliminated_after_round: Option<usize>,
    /// Whether the grasp succeeds on the nominal part.
    pub nominal_success: bool,
}

impl GraspResult {
    /// Q: successes over trials.
    pub fn q(&self) -> f64 {
        if self.trials == 0 {
            0.0
        } else {
            self.successes as f64 / self.trials as f64
        }
    }

    pub fn q_lower95(&self) -> f64 {
        wilson_lower_95(self.successes, self.trials)
    }

    pub fn successes_by(&self, mode: ClosureMode) -> u64 {
        self.outcomes[usize::from(Outcome::Success(mode).code())]
    }

    pub fn failures_by(&self, reason: FailureReason) -> u64 {
        self.outcomes[usize::from(Outcome::Failure(reason).code())]
    }
}

/// Counts over the perturbation indices.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct PerturbationCounts {
    pub requested: u64,
    pub valid: u64,
    pub redraws: u64,
}

/// One round of the schedule.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Round {
    pub first_index: u64,
    pub perturbations: u64,
    pub active_grasps: usize,
}

/// The ignore-uncertainty baseline (Section V-B).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NominalBaseline {
    /// Grasps that succeed on the nominal part.
    pub successful: usize,
    /// Of those, how many are among the best grasps (Q = Q*, surviving elimination).
    pub among_best: usize,
    /// Their mean Q under uncertainty divided by Q* (0 when none or Q* = 0).
    pub mean_q_relative: f64,
}

/// The success matrix: one row per perturbation index, one bit per grasp (1 = success).
/// Grasps not evaluated on a row (eliminated earlier) have 0 there.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SuccessMatrix {
    pub rows: u64,
    pub grasps: usize,
    /// Row-major, each row `ceil(grasps / 64)` words, bit `g % 64` of word `g / 64`.
    pub words: Vec<u64>,
}

impl SuccessMatrix {
    pub fn words_per_row(grasps: usize) -> usize {
        grasps.div_ceil(64)
    }

    pub fn get(&self, row: u64, grasp: usize) -> bool {
        let w = Self::words_per_row(self.grasps);
        let word = self.words[row as usize * w + grasp / 64];
        word >> (grasp % 64) & 1 == 1
    }
}

/// The result of a planning job.
#[derive(Debug, Clone, PartialEq)]
pub struct PlanResult {
    pub candidates: CandidateSet,
    pub model: ModelConfig,
    pub grasps: Vec<GraspResult>,
    pub perturbations: PerturbationCounts,
    pub rounds: Vec<Round>,
    /// Grasp evaluations performed, sum of |G_m| M_m.
    pub eta: u64,
    /// eta / (N |G_1|).
    pub eta_hat: f64,
    /// g*: the surviving grasp with the highest Q (lowest id on ties).
    pub best: Option<usize>,
    pub q_star: f64,
    pub push_cases: [u64; 6],
    pub nominal: NominalBaseline,
    pub matrix: Option<SuccessMatrix>,
}

/// Progress of a running job, reported after each chunk of perturbations.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Progress {
    pub evaluated: u64,
    pub total: u64,
}

/// What to keep besides the counts.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct PlanOutputs {
    pub matrix: bool,
}

/// Why a plan cannot run.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PlanError {
    #[error(transparent)]
    Parameter(#[from] InvalidParameter),
    #[error("cannot start {threads} worker threads: {message}")]
    Threads { threads: usize, message: String },
}

/// One perturbation's outcomes for the active grasps.
#[derive(Debug, Clone)]
struct Row {
    draw: Draw,
    codes: Vec<u8>,
    push_cases: [u32; 6],
}

/// Chunks of this many perturbations are the unit of parallel work and progress.
const CHUNK: u64 = 32;

/// Run a planning job in-process.
pub fn plan(
    part: &Part,
    config: &PlanConfig,
    outputs: PlanOutputs,
    progress: &(dyn Fn(Progress) + Sync),
) -> Result<PlanResult, PlanError> {
    config.validate()?;
    let candidates = generate_candidates(part, &config.candidates)?;
    let model = ModelConfig::new(part, &config.gripper, &config.margins, config.closure)?;
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(config.threads)
        .build()
        .map_err(|e| PlanError::Threads {
            threads: config.threads,
            message: e.to_string(),
        })?;
    let evaluator = Evaluator::new(&candidates.grasps, model);
    let sampler = PerturbationSampler::new(part, config.seed, config.sampler);
    let g = candidates.grasps.len();
    let n = config.perturbations();
    let mut grasps = vec![
        GraspResult {
            successes: 0,
            trials: 0,
            outcomes: [0; OUTCOME_CODES],
            eliminated_after_round: None,
            nominal_success: false,
        };
        g
    ];
    let mut counts = PerturbationCounts {
        requested: n,
        ..PerturbationCounts::default()
    };
    let mut push_cases = [0u64; 6];
    let words = SuccessMatrix::words_per_row(g);
    let mut matrix = outputs.matrix.then(|| SuccessMatrix {
        rows: n,
        grasps: g,
        words: vec![0; n as usize * words],
    });
    let mut active: Vec<usize> = (0..g).collect();
    let mut rounds = Vec::with_capacity(config.schedule.len());
    let mut eta = 0u64;
    let mut first = 0u64;
    let mut evaluated = 0u64;
    for (round_index, &m) in config.schedule.iter().enumerate() {
        rounds.push(Round {
            first_index: first,
            perturbations: m,
            active_grasps: active.len(),
        });
        eta += active.len() as u64 * m;
        let mut chunk_start = first;
        let end = first + m;
        while chunk_start < end {
            // A batch of chunks evaluated in parallel, then folded in index order.
            let batch_end = (chunk_start + CHUNK * 64).min(end);
            let chunks: Vec<(u64, u64)> = (chunk_start..batch_end)
                .step_by(CHUNK as usize)
                .map(|lo| (lo, (lo + CHUNK).min(batch_end)))
                .collect();
            let rows: Vec<Vec<Row>> = pool.install(|| {
                chunks
                    .par_iter()
                    .map_init(
                        || (Scratch::default(), PerturbedPart::default(), Vec::new()),
                        |(scratch, perturbed, outcomes), &(lo, hi)| {
                            (lo..hi)
                                .map(|k| {
                                    evaluate_row(
                                        &evaluator, &sampler, k, &active, scratch, perturbed,
                                        outcomes,
                                    )
                                })
                                .collect()
                        },
                    )
                    .collect()
            });
            for (k, row) in (chunk_start..batch_end).zip(rows.iter().flatten()) {
                counts.redraws += u64::from(row.draw.redraws());
                if row.draw.is_valid() {
                    counts.valid += 1;
                }
                for (case, &c) in push_cases.iter_mut().zip(&row.push_cases) {
                    *case += u64::from(c);
                }
                for (&gi, &code) in active.iter().zip(&row.codes) {
                    let result = &mut grasps[gi];
                    result.trials += 1;
                    result.outcomes[usize::from(code)] += 1;
                    if code < 3 {
                        result.successes += 1;
                        if let Some(matrix) = matrix.as_mut() {
                            matrix.words[k as usize * words + gi / 64] |= 1 << (gi % 64);
                        }
                    }
                }
            }
            evaluated += batch_end - chunk_start;
            progress(Progress {
                evaluated,
                total: n,
            });
            chunk_start = batch_end;
        }
        first = end;
        if round_index + 1 < config.schedule.len() {
            let kept = eliminate(&active, &grasps, config, round_index);
            let mut still_active = vec![false; g];
            for &gi in &kept {
                still_active[gi] = true;
            }
            for &gi in &active {
                if !still_active[gi] {
                    grasps[gi].eliminated_after_round = Some(round_index + 1);
                }
            }
            active = kept;
        }
    }

    // The nominal part: the ignore-uncertainty baseline.
    let all: Vec<usize> = (0..g).collect();
    let mut nominal_outcomes = Vec::new();
    evaluator.evaluate(
        part.vertices(),
        part.com(),
        &all,
        &mut Scratch::default(),
        &mut nominal_outcomes,
    );
    for (result, outcome) in grasps.iter_mut().zip(&nominal_outcomes) {
        result.nominal_success = outcome.is_success();
    }

    let best = grasps
        .iter()
        .enumerate()
        .filter(|(_, r)| r.eliminated_after_round.is_none())
        .max_by(|(ia, a), (ib, b)| a.q().total_cmp(&b.q()).then(ib.cmp(ia)))
        .map(|(i, _)| i);
    let q_star = best.map_or(0.0, |i| grasps[i].q());
    let nominal = nominal_baseline(&grasps, q_star);
    Ok(PlanResult {
        eta_hat: if n == 0 || g == 0 {
            0.0
        } else {
            eta as f64 / (n as f64 * g as f64)
        },
        candidates,
        model,
        grasps,
        perturbations: counts,
        rounds,
        eta,
        best,
        q_star,
        push_cases,
        nominal,
        matrix,
    })
}

#[allow(clippy::too_many_arguments)]
fn evaluate_row(
    evaluator: &Evaluator,
    sampler: &PerturbationSampler,
    k: u64,
    active: &[usize],
    scratch: &mut Scratch,
    perturbed: &mut PerturbedPart,
    outcomes: &mut Vec<Outcome>,
) -> Row {
    let draw = sampler.draw_into(k, perturbed);
    if !draw.is_valid() {
        let code = Outcome::Failure(FailureReason::InvalidPerturbation).code();
        return Row {
            draw,
            codes: vec![code; active.len()],
            push_cases: [0; 6],
        };
    }
    evaluator.evaluate(
        &perturbed.vertices,
        perturbed.com,
        active,
        scratch,
        outcomes,
    );
    Row {
        draw,
        codes: outcomes.iter().map(|o| o.code()).collect(),
        push_cases: scratch.push_cases,
    }
}

/// Keep the `|G_m| - floor(R |G_m|)` (at least one) active grasps with the most successes, ties
/// at the cut broken by a shuffle from the job seed (stream reserved for this round).
fn eliminate(
    active: &[usize],
    grasps: &[GraspResult],
    config: &PlanConfig,
    round_index: usize,
) -> Vec<usize> {
    let removed = (config.elimination * active.len() as f64).floor() as usize;
    let keep = (active.len() - removed).max(1);
    let mut order = active.to_vec();
    let mut rng = ChaCha8Rng::seed_from_u64(config.seed);
    rng.set_stream(TIE_BREAK_STREAM - round_index as u64);
    order.shuffle(&mut rng);
    // Stable: equal counts keep their shuffled order.
    order.sort_by(|&a, &b| grasps[b].successes.cmp(&grasps[a].successes));
    order.truncate(keep);
    order.sort_unstable();
    order
}

fn nominal_baseline(grasps: &[GraspResult], q_star: f64) -> NominalBaseline {
    let nominal: Vec<&GraspResult> = grasps.iter().filter(|r| r.nominal_success).collect();
    let among_best = nominal
        .iter()
        .filter(|r| r.eliminated_after_round.is_none() && r.q() == q_star && q_star > 0.0)
        .count();
    let mean_q_relative = if nominal.is_empty() || q_star == 0.0 {
        0.0
    } else {
        nominal.iter().map(|r| r.q()).sum::<f64>() / nominal.len() as f64 / q_star
    };
    NominalBaseline {
        successful: nominal.len(),
        among_best,
        mean_q_relative,
    }
}

/// Push-case counts by name, in [`PushCase::ALL`] order.
pub fn push_case_names() -> [&'static str; 6] {
    PushCase::ALL.map(PushCase::name)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wilson_bounds() {
        assert_eq!(wilson_lower_95(0, 100), 0.0);
        let all = wilson_lower_95(100, 100);
        assert!(all > 0.97 && all < 0.975, "{all}");
        let half = wilson_lower_95(50, 100);
        assert!((half - 0.4183).abs() < 1e-3, "{half}");
        assert!(wilson_lower_95(5, 10) < wilson_lower_95(50, 100));
    }
}
