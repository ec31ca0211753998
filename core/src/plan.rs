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

use std::collections::BTreeMap;

use rand::SeedableRng;
use rand::seq::SliceRandom;
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

use crate::candidates::{CandidateConfig, CandidateSet, generate_candidates};
use crate::evaluate::{Evaluator, Scratch};
use crate::gripper::GripperConfig;
use crate::model::{ClosureOptions, Margins, ModelConfig};
use crate::outcome::{ClosureMode, FailureReason, OUTCOME_CODES, Outcome};
use crate::params::{InvalidParameter, check_threads};
use crate::part::Part;
use crate::push::PushCase;
use crate::sampling::{PerturbationSampler, PerturbedPart, SamplerConfig};

/// The largest success matrix a job may keep in memory.
pub const MAX_MATRIX_BYTES: u128 = 1 << 30;

/// The most draws one perturbation may take (the first and its redraws): bounds the time one
/// index can cost, whatever the tolerance.
pub const MAX_DRAW_ATTEMPTS: u32 = 256;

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
        if !(1..=MAX_DRAW_ATTEMPTS).contains(&self.sampler.max_attempts) {
            return Err(InvalidParameter::new(
                "max-attempts",
                self.sampler.max_attempts,
                "from 1 to 256 draws per perturbation",
            ));
        }
        check_threads(self.threads)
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

/// Successes of one grasp over a number of trials: an estimate of Q with its lower bound.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct SuccessRate {
    pub successes: u64,
    pub trials: u64,
}

impl SuccessRate {
    /// Q: successes over trials (0 without trials).
    pub fn q(&self) -> f64 {
        if self.trials == 0 {
            0.0
        } else {
            self.successes as f64 / self.trials as f64
        }
    }

    /// One-sided 95% Wilson lower bound on Q.
    pub fn q_lower95(&self) -> f64 {
        wilson_lower_95(self.successes, self.trials)
    }
}

impl GraspResult {
    pub fn rate(&self) -> SuccessRate {
        SuccessRate {
            successes: self.successes,
            trials: self.trials,
        }
    }

    /// Q: successes over trials.
    pub fn q(&self) -> f64 {
        self.rate().q()
    }

    pub fn q_lower95(&self) -> f64 {
        self.rate().q_lower95()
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
    /// Indices whose outcomes were used: all of them, except in an asynchronous run.
    pub used: u64,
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
    #[error("internal error: {0}")]
    Internal(String),
}

/// Chunks of this many perturbations are the unit of in-process parallel work and progress.
const CHUNK: u64 = 32;

/// Everything needed to evaluate any shard of a job: the candidates, the resolved model and
/// the perturbation sampler. Workers build the same context from the same inputs.
#[derive(Debug, Clone)]
pub struct JobContext {
    pub candidates: CandidateSet,
    pub model: ModelConfig,
    pub sampler: PerturbationSampler,
}

impl JobContext {
    pub fn new(part: &Part, config: &PlanConfig) -> Result<JobContext, PlanError> {
        config.validate()?;
        let candidates = generate_candidates(part, &config.candidates)?;
        let model = ModelConfig::new(part, &config.gripper, &config.margins, config.closure)?;
        let sampler = PerturbationSampler::new(part, config.seed, config.sampler);
        Ok(JobContext {
            candidates,
            model,
            sampler,
        })
    }

    /// Evaluate perturbation indices `[first, end)` on the grasps `active` (sorted indices into
    /// the candidate set), on this thread.
    pub fn evaluate_shard(&self, first: u64, end: u64, active: &[usize]) -> ShardResult {
        self.evaluate_shard_unless(first, end, active, || false)
            .unwrap_or_else(|| ShardResult::empty(first, active.len()))
    }

    /// [`JobContext::evaluate_shard`], asking `abandoned` before every draw: `None` as soon as
    /// it says yes (the caller went away, the worker is stopping), so an abandoned shard stops
    /// within one draw and one evaluation.
    pub fn evaluate_shard_unless(
        &self,
        first: u64,
        end: u64,
        active: &[usize],
        abandoned: impl Fn() -> bool,
    ) -> Option<ShardResult> {
        let evaluator = Evaluator::new(&self.candidates.grasps, self.model);
        let mut scratch = Scratch::default();
        let mut perturbed = PerturbedPart::default();
        let mut outcomes = Vec::new();
        let mut shard = ShardResult::empty(first, active.len());
        let row_bytes = active.len().div_ceil(8);
        let invalid = Outcome::Failure(FailureReason::InvalidPerturbation).code();
        for k in first..end {
            let draw = self
                .sampler
                .draw_into_unless(k, &mut perturbed, &abandoned)?;
            shard.redraws += u64::from(draw.redraws());
            shard.valid.push(draw.is_valid());
            let row_start = shard.success_bits.len();
            shard.success_bits.resize(row_start + row_bytes, 0);
            if !draw.is_valid() {
                for counts in &mut shard.outcome_counts {
                    counts[usize::from(invalid)] += 1;
                }
                continue;
            }
            evaluator.evaluate(
                &perturbed.vertices,
                perturbed.com,
                active,
                &mut scratch,
                &mut outcomes,
            );
            for (j, outcome) in outcomes.iter().enumerate() {
                shard.outcome_counts[j][usize::from(outcome.code())] += 1;
                if outcome.is_success() {
                    shard.success_bits[row_start + j / 8] |= 1 << (j % 8);
                }
            }
            for (total, &c) in shard.push_cases.iter_mut().zip(&scratch.push_cases) {
                *total += u64::from(c);
            }
        }
        shard.end = end;
        Some(shard)
    }
}

/// The outcomes of one shard: perturbation indices `[first, end)` on `active_count` grasps.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ShardResult {
    pub first: u64,
    pub end: u64,
    pub active_count: usize,
    /// Row-major success bits: row `k - first`, `ceil(active_count / 8)` bytes, bit `j % 8` of
    /// byte `j / 8` for the j-th active grasp.
    pub success_bits: Vec<u8>,
    /// Whether each row's index yielded a valid perturbation.
    pub valid: Vec<bool>,
    /// Per active grasp, outcome counts by [`Outcome::code`].
    pub outcome_counts: Vec<[u64; OUTCOME_CODES]>,
    pub push_cases: [u64; 6],
    pub redraws: u64,
}

/// Why a shard result does not fit the shard it answers.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum InvalidShard {
    #[error("shard covers [{got_first}, {got_end}), expected [{first}, {end})")]
    WrongRange {
        first: u64,
        end: u64,
        got_first: u64,
        got_end: u64,
    },
    #[error("shard has {got} active grasps, expected {expected}")]
    WrongGraspCount { expected: usize, got: usize },
    #[error("shard's {field} has {got} entries, expected {expected}")]
    WrongSize {
        field: &'static str,
        expected: usize,
        got: usize,
    },
    #[error("shard's counts for active grasp {grasp} do not add up to its rows")]
    InconsistentCounts { grasp: usize },
}

impl ShardResult {
    /// An empty result starting at `first`.
    pub fn empty(first: u64, active_count: usize) -> ShardResult {
        ShardResult {
            first,
            end: first,
            active_count,
            success_bits: Vec::new(),
            valid: Vec::new(),
            outcome_counts: vec![[0; OUTCOME_CODES]; active_count],
            push_cases: [0; 6],
            redraws: 0,
        }
    }

    pub fn rows(&self) -> u64 {
        self.end - self.first
    }

    /// Append the next shard (`other.first == self.end`, same grasps).
    pub fn extend(&mut self, other: &ShardResult) {
        debug_assert_eq!(other.first, self.end);
        self.end = other.end;
        self.success_bits.extend_from_slice(&other.success_bits);
        self.valid.extend_from_slice(&other.valid);
        for (mine, theirs) in self.outcome_counts.iter_mut().zip(&other.outcome_counts) {
            for (a, b) in mine.iter_mut().zip(theirs) {
                *a += b;
            }
        }
        for (a, b) in self.push_cases.iter_mut().zip(&other.push_cases) {
            *a += b;
        }
        self.redraws += other.redraws;
    }

    /// Check that this answers the shard `[first, end)` on `active_count` grasps and is
    /// internally consistent: a result from elsewhere (a worker) must pass before it counts.
    pub fn check(&self, first: u64, end: u64, active_count: usize) -> Result<(), InvalidShard> {
        if self.first != first || self.end != end {
            return Err(InvalidShard::WrongRange {
                first,
                end,
                got_first: self.first,
                got_end: self.end,
            });
        }
        if self.active_count != active_count {
            return Err(InvalidShard::WrongGraspCount {
                expected: active_count,
                got: self.active_count,
            });
        }
        let rows = (end - first) as usize;
        let row_bytes = active_count.div_ceil(8);
        let sizes = [
            ("success_bits", rows * row_bytes, self.success_bits.len()),
            ("valid", rows, self.valid.len()),
            ("outcome_counts", active_count, self.outcome_counts.len()),
        ];
        for (field, expected, got) in sizes {
            if expected != got {
                return Err(InvalidShard::WrongSize {
                    field,
                    expected,
                    got,
                });
            }
        }
        for (j, counts) in self.outcome_counts.iter().enumerate() {
            let successes_in_bits = (0..rows)
                .filter(|&r| self.success_bits[r * row_bytes + j / 8] >> (j % 8) & 1 == 1)
                .count() as u64;
            let total: u64 = counts.iter().sum();
            let successes: u64 = counts[..3].iter().sum();
            if total != rows as u64 || successes != successes_in_bits {
                return Err(InvalidShard::InconsistentCounts { grasp: j });
            }
        }
        Ok(())
    }
}

/// The work of one round: indices `[first, end)` on the grasps `active`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RoundWork {
    pub round: usize,
    pub first: u64,
    pub end: u64,
    pub active: Vec<usize>,
}

/// A planning job as a state machine over rounds: [`Planner::next_round`] says what to
/// evaluate, [`Planner::absorb`] takes the shards of that round (split any way, in index
/// order), [`Planner::end_round`] eliminates, [`Planner::finish`] produces the result. The
/// in-process run and the distributed coordinator both drive it, so they fold identically.
#[derive(Debug, Clone)]
pub struct Planner {
    context: JobContext,
    config: PlanConfig,
    grasps: Vec<GraspResult>,
    counts: PerturbationCounts,
    push_cases: [u64; 6],
    matrix: Option<SuccessMatrix>,
    active: Vec<usize>,
    rounds: Vec<Round>,
    round: usize,
    next_index: u64,
    /// Ranges of the current round absorbed out of order (asynchronous runs), by first index:
    /// an overlap check is a look-up, not a scan (a round may have hundreds of thousands).
    unordered: BTreeMap<u64, u64>,
    eta: u64,
}

impl Planner {
    pub fn new(
        part: &Part,
        config: &PlanConfig,
        outputs: PlanOutputs,
    ) -> Result<Planner, PlanError> {
        let context = JobContext::new(part, config)?;
        let g = context.candidates.grasps.len();
        let n = config.perturbations();
        if outputs.matrix {
            let bytes = (n as u128) * (SuccessMatrix::words_per_row(g) as u128) * 8;
            if bytes > MAX_MATRIX_BYTES {
                return Err(PlanError::Parameter(InvalidParameter::new(
                    "matrix",
                    format!("{n} perturbations x {g} grasps"),
                    "the success matrix would exceed 1 GiB: ask for fewer perturbations or grasps",
                )));
            }
        }
        let matrix = outputs.matrix.then(|| SuccessMatrix {
            rows: n,
            grasps: g,
            words: vec![0; n as usize * SuccessMatrix::words_per_row(g)],
        });
        Ok(Planner {
            context,
            config: config.clone(),
            grasps: vec![
                GraspResult {
                    successes: 0,
                    trials: 0,
                    outcomes: [0; OUTCOME_CODES],
                    eliminated_after_round: None,
                    nominal_success: false,
                };
                g
            ],
            counts: PerturbationCounts {
                requested: n,
                ..PerturbationCounts::default()
            },
            push_cases: [0; 6],
            matrix,
            active: (0..g).collect(),
            rounds: Vec::with_capacity(config.schedule.len()),
            round: 0,
            next_index: 0,
            unordered: BTreeMap::new(),
            eta: 0,
        })
    }

    pub fn context(&self) -> &JobContext {
        &self.context
    }

    pub fn config(&self) -> &PlanConfig {
        &self.config
    }

    /// The current round's work, or `None` when every round is done.
    pub fn next_round(&self) -> Option<RoundWork> {
        let m = *self.config.schedule.get(self.round)?;
        let first: u64 = self.config.schedule[..self.round].iter().sum();
        Some(RoundWork {
            round: self.round,
            first,
            end: first + m,
            active: self.active.clone(),
        })
    }

    /// Fold one shard of the current round. Shards must arrive in index order and cover the
    /// round exactly; a shard that does not fit is refused and changes nothing.
    pub fn absorb(&mut self, shard: &ShardResult) -> Result<(), InvalidShard> {
        let Some(work) = self.next_round() else {
            return Err(InvalidShard::WrongRange {
                first: self.next_index,
                end: self.next_index,
                got_first: shard.first,
                got_end: shard.end,
            });
        };
        let start = self.next_index.max(work.first);
        if shard.first != start || shard.end > work.end || shard.end <= shard.first {
            return Err(InvalidShard::WrongRange {
                first: start,
                end: work.end,
                got_first: shard.first,
                got_end: shard.end,
            });
        }
        shard.check(shard.first, shard.end, work.active.len())?;
        self.fold(&work, shard);
        self.next_index = shard.end;
        Ok(())
    }

    /// Fold a shard of the current round that need not follow the previous one (an
    /// asynchronous run folds whichever shards finished first); it must not overlap any shard
    /// already folded. Every count is a sum, so the order does not change the result.
    pub fn absorb_unordered(&mut self, shard: &ShardResult) -> Result<(), InvalidShard> {
        let Some(work) = self.next_round() else {
            return Err(InvalidShard::WrongRange {
                first: 0,
                end: 0,
                got_first: shard.first,
                got_end: shard.end,
            });
        };
        // Ranges are disjoint, so only the last one starting before `shard.end` can overlap.
        let overlaps = self
            .unordered
            .range(..shard.end)
            .next_back()
            .is_some_and(|(_, &hi)| shard.first < hi);
        if shard.first < work.first || shard.end > work.end || shard.end <= shard.first || overlaps
        {
            return Err(InvalidShard::WrongRange {
                first: work.first,
                end: work.end,
                got_first: shard.first,
                got_end: shard.end,
            });
        }
        shard.check(shard.first, shard.end, work.active.len())?;
        self.fold(&work, shard);
        self.unordered.insert(shard.first, shard.end);
        Ok(())
    }

    fn fold(&mut self, work: &RoundWork, shard: &ShardResult) {
        if self.rounds.len() == self.round {
            self.rounds.push(Round {
                first_index: work.first,
                perturbations: work.end - work.first,
                active_grasps: work.active.len(),
            });
        }
        let rows = shard.rows();
        self.eta += work.active.len() as u64 * rows;
        self.counts.used += rows;
        let words = SuccessMatrix::words_per_row(self.grasps.len());
        let row_bytes = work.active.len().div_ceil(8);
        self.counts.redraws += shard.redraws;
        self.counts.valid += shard.valid.iter().filter(|&&v| v).count() as u64;
        for (total, c) in self.push_cases.iter_mut().zip(&shard.push_cases) {
            *total += c;
        }
        for (j, &gi) in work.active.iter().enumerate() {
            let result = &mut self.grasps[gi];
            result.trials += rows;
            for (total, c) in result.outcomes.iter_mut().zip(&shard.outcome_counts[j]) {
                *total += c;
            }
            result.successes += shard.outcome_counts[j][..3].iter().sum::<u64>();
            if let Some(matrix) = self.matrix.as_mut() {
                for r in 0..rows as usize {
                    if shard.success_bits[r * row_bytes + j / 8] >> (j % 8) & 1 == 1 {
                        let k = shard.first as usize + r;
                        matrix.words[k * words + gi / 64] |= 1 << (gi % 64);
                    }
                }
            }
        }
    }

    /// Whether every index of the current round has been absorbed.
    pub fn round_complete(&self) -> bool {
        self.next_round()
            .is_some_and(|work| self.next_index == work.end)
    }

    /// Close the current round and eliminate before the next one. A synchronous run closes a
    /// round only once it is complete; an asynchronous one closes it with what it absorbed.
    pub fn end_round(&mut self) {
        let round_index = self.round;
        self.round += 1;
        self.unordered.clear();
        if self.round < self.config.schedule.len() {
            let kept = eliminate(&self.active, &self.grasps, &self.config, round_index);
            let mut still_active = vec![false; self.grasps.len()];
            for &gi in &kept {
                still_active[gi] = true;
            }
            for &gi in &self.active {
                if !still_active[gi] {
                    self.grasps[gi].eliminated_after_round = Some(round_index + 1);
                }
            }
            self.active = kept;
        }
    }

    /// The result, once every round is done: g*, Q*, the nominal baseline.
    pub fn finish(mut self, part: &Part) -> PlanResult {
        let g = self.grasps.len();
        let n = self.config.perturbations();
        let all: Vec<usize> = (0..g).collect();
        let mut nominal_outcomes = Vec::new();
        Evaluator::new(&self.context.candidates.grasps, self.context.model).evaluate(
            part.vertices(),
            part.com(),
            &all,
            &mut Scratch::default(),
            &mut nominal_outcomes,
        );
        for (result, outcome) in self.grasps.iter_mut().zip(&nominal_outcomes) {
            result.nominal_success = outcome.is_success();
        }
        let best = self
            .grasps
            .iter()
            .enumerate()
            .filter(|(_, r)| r.eliminated_after_round.is_none())
            .max_by(|(ia, a), (ib, b)| a.q().total_cmp(&b.q()).then(ib.cmp(ia)))
            .map(|(i, _)| i);
        let q_star = best.map_or(0.0, |i| self.grasps[i].q());
        let nominal = nominal_baseline(&self.grasps, q_star);
        PlanResult {
            eta_hat: if n == 0 || g == 0 {
                0.0
            } else {
                self.eta as f64 / (n as f64 * g as f64)
            },
            candidates: self.context.candidates,
            model: self.context.model,
            grasps: self.grasps,
            perturbations: self.counts,
            rounds: self.rounds,
            eta: self.eta,
            best,
            q_star,
            push_cases: self.push_cases,
            nominal,
            matrix: self.matrix,
        }
    }
}

/// Run a planning job in-process, on `config.threads` threads.
pub fn plan(
    part: &Part,
    config: &PlanConfig,
    outputs: PlanOutputs,
    progress: &(dyn Fn(Progress) + Sync),
) -> Result<PlanResult, PlanError> {
    let mut planner = Planner::new(part, config, outputs)?;
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(config.threads)
        .build()
        .map_err(|e| PlanError::Threads {
            threads: config.threads,
            message: e.to_string(),
        })?;
    let n = config.perturbations();
    let mut evaluated = 0;
    while let Some(work) = planner.next_round() {
        let mut start = work.first;
        while start < work.end {
            // A batch of chunks in parallel, folded in index order.
            let batch_end = (start + CHUNK * 64).min(work.end);
            let chunks: Vec<(u64, u64)> = (start..batch_end)
                .step_by(CHUNK as usize)
                .map(|lo| (lo, (lo + CHUNK).min(batch_end)))
                .collect();
            let context = planner.context();
            let shards: Vec<ShardResult> = pool.install(|| {
                chunks
                    .par_iter()
                    .map(|&(lo, hi)| context.evaluate_shard(lo, hi, &work.active))
                    .collect()
            });
            for shard in &shards {
                planner
                    .absorb(shard)
                    .map_err(|e| PlanError::Internal(e.to_string()))?;
            }
            evaluated += batch_end - start;
            progress(Progress {
                evaluated,
                total: n,
            });
            start = batch_end;
        }
        planner.end_round();
    }
    Ok(planner.finish(part))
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

    fn part() -> Part {
        Part::from_json_str(
            r#"{"name":"l","vertices":[[0,0],[80,0],[80,10],[10,10],[10,60],[0,60]]}"#,
        )
        .expect("valid")
    }

    #[test]
    fn shards_split_any_way_fold_to_the_same_result() {
        let part = part();
        let config = PlanConfig {
            schedule: vec![40],
            ..PlanConfig::default()
        };
        let whole = plan(&part, &config, PlanOutputs { matrix: true }, &|_| {}).expect("plan");
        for split in [1u64, 3, 7, 40] {
            let mut planner =
                Planner::new(&part, &config, PlanOutputs { matrix: true }).expect("planner");
            let work = planner.next_round().expect("one round");
            let mut k = work.first;
            while k < work.end {
                let hi = (k + split).min(work.end);
                let shard = planner.context().evaluate_shard(k, hi, &work.active);
                planner.absorb(&shard).expect("fits");
                k = hi;
            }
            assert!(planner.round_complete());
            planner.end_round();
            assert_eq!(planner.next_round(), None);
            let result = planner.finish(&part);
            assert_eq!(result, whole, "split {split}");
        }
    }

    #[test]
    fn an_abandoned_shard_stops_at_once_and_an_unabandoned_one_is_unchanged() {
        let part = part();
        let config = PlanConfig {
            schedule: vec![50],
            ..PlanConfig::default()
        };
        let context = JobContext::new(&part, &config).expect("context");
        let active: Vec<usize> = (0..context.candidates.grasps.len()).collect();
        let whole = context.evaluate_shard(0, 50, &active);
        assert_eq!(
            context.evaluate_shard_unless(0, 50, &active, || false),
            Some(whole)
        );
        // Asked before every draw: stopping after the 10th question evaluates no more.
        let asked = std::cell::Cell::new(0u32);
        let stopped = context.evaluate_shard_unless(0, 50, &active, || {
            asked.set(asked.get() + 1);
            asked.get() > 10
        });
        assert_eq!(stopped, None);
        assert_eq!(asked.get(), 11);
    }

    #[test]
    fn draws_and_threads_are_bounded() {
        let too_patient = PlanConfig {
            sampler: SamplerConfig {
                max_attempts: u32::MAX,
            },
            ..PlanConfig::default()
        };
        let error = too_patient.validate().expect_err("refused");
        assert_eq!(error.name, "max-attempts");
        let crowded = PlanConfig {
            threads: crate::params::max_threads() + 1,
            ..PlanConfig::default()
        };
        assert_eq!(crowded.validate().expect_err("refused").name, "threads");
        let most = PlanConfig {
            threads: crate::params::max_threads(),
            sampler: SamplerConfig {
                max_attempts: MAX_DRAW_ATTEMPTS,
            },
            ..PlanConfig::default()
        };
        assert_eq!(most.validate(), Ok(()));
    }

    #[test]
    fn unordered_shards_may_not_overlap() {
        let part = part();
        let config = PlanConfig {
            schedule: vec![30],
            ..PlanConfig::default()
        };
        let mut planner = Planner::new(&part, &config, PlanOutputs::default()).expect("planner");
        let work = planner.next_round().expect("round");
        let shard = |lo, hi| planner.context().evaluate_shard(lo, hi, &work.active);
        let (a, b, c, overlapping) = (shard(20, 30), shard(0, 10), shard(10, 20), shard(5, 15));
        planner.absorb_unordered(&a).expect("fits");
        planner.absorb_unordered(&b).expect("fits");
        assert!(planner.absorb_unordered(&overlapping).is_err());
        assert!(planner.absorb_unordered(&a).is_err());
        planner.absorb_unordered(&c).expect("fits");
    }

    #[test]
    fn shards_that_do_not_fit_are_refused() {
        let part = part();
        let config = PlanConfig {
            schedule: vec![10],
            ..PlanConfig::default()
        };
        let mut planner = Planner::new(&part, &config, PlanOutputs::default()).expect("planner");
        let work = planner.next_round().expect("round");
        let good = planner.context().evaluate_shard(0, 5, &work.active);
        // Out of order.
        let later = planner.context().evaluate_shard(5, 10, &work.active);
        assert!(matches!(
            planner.absorb(&later),
            Err(InvalidShard::WrongRange { .. })
        ));
        // A bitmap one byte short.
        let mut short = good.clone();
        short.success_bits.pop();
        assert!(matches!(
            planner.absorb(&short),
            Err(InvalidShard::WrongSize {
                field: "success_bits",
                ..
            })
        ));
        // Counts that disagree with the bits.
        let mut lying = good.clone();
        lying.outcome_counts[0][0] += 1;
        lying.outcome_counts[0][3] -= lying.outcome_counts[0][3].min(1);
        assert!(planner.absorb(&lying).is_err());
        // The good one still fits: refusals changed nothing.
        planner.absorb(&good).expect("fits");
        planner.absorb(&later).expect("fits");
        assert!(planner.round_complete());
    }

    #[test]
    fn an_oversized_success_matrix_is_refused_before_allocation() {
        let config = PlanConfig {
            schedule: vec![MAX_PERTURBATIONS],
            candidates: CandidateConfig {
                density: 100.0,
                ..CandidateConfig::default()
            },
            ..PlanConfig::default()
        };
        match Planner::new(&part(), &config, PlanOutputs { matrix: true }) {
            Err(PlanError::Parameter(e)) => assert_eq!(e.name, "matrix"),
            other => panic!("expected a refusal, got {:?}", other.map(|_| ())),
        }
    }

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
