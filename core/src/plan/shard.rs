//! One shard of a job: the context every worker rebuilds from (part, parameters), the
//! evaluation of a range of perturbation indices, and the checked result it answers with.

use super::config::{PlanConfig, PlanError};
use crate::bits::BitRows;
use crate::candidates::{CandidateSet, generate_candidates};
use crate::evaluate::{Evaluator, NominalContacts, Scratch};
use crate::model::ModelConfig;
use crate::outcome::{FailureReason, Outcome, OutcomeCounts};
use crate::part::Part;
use crate::push::PUSH_CASES;
use crate::sampling::{PerturbationSampler, PerturbedPart};

/// Everything needed to evaluate any shard of a job: the candidates, the resolved model and
/// the perturbation sampler. Workers build the same context from the same inputs.
#[derive(Debug, Clone)]
pub struct JobContext {
    pub candidates: CandidateSet,
    pub model: ModelConfig,
    pub sampler: PerturbationSampler,
    /// The candidates' first-contact bounds on the nominal part, for every shard's evaluator.
    pub nominal_contacts: NominalContacts,
}

impl JobContext {
    pub fn new(part: &Part, config: &PlanConfig) -> Result<JobContext, PlanError> {
        config.validate()?;
        let candidates = generate_candidates(part, &config.candidates)?;
        let model = ModelConfig::new(part, &config.gripper, &config.margins, config.closure)?;
        let sampler = PerturbationSampler::new(part, config.seed, config.sampler);
        let nominal_contacts =
            NominalContacts::new(part.vertices(), &candidates.grasps, model.jaw_width);
        Ok(JobContext {
            candidates,
            model,
            sampler,
            nominal_contacts,
        })
    }

    /// The evaluator of this job's candidates, with their nominal first-contact bounds.
    pub fn evaluator(&self) -> Evaluator<'_> {
        Evaluator::new(&self.candidates.grasps, self.model).near(&self.nominal_contacts)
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
        let evaluator = self.evaluator();
        let mut scratch = Scratch::default();
        let mut perturbed = PerturbedPart::default();
        let mut outcomes = Vec::new();
        let mut shard = ShardResult::empty(first, active.len());
        let invalid = Outcome::Failure(FailureReason::InvalidPerturbation);
        for k in first..end {
            let draw = self
                .sampler
                .draw_into_unless(k, &mut perturbed, &abandoned)?;
            shard.redraws += u64::from(draw.redraws());
            shard.valid.push(draw.is_valid());
            let row = shard.success_bits.push_row();
            if !draw.is_valid() {
                for counts in &mut shard.outcome_counts {
                    counts.record(invalid);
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
            for (j, &outcome) in outcomes.iter().enumerate() {
                shard.outcome_counts[j].record(outcome);
                if outcome.is_success() {
                    shard.success_bits.set(row, j);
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
    /// Success bits: row `k - first`, column `j` for the j-th active grasp.
    pub success_bits: BitRows,
    /// Whether each row's index yielded a valid perturbation.
    pub valid: Vec<bool>,
    /// Per active grasp, outcome counts by [`Outcome::code`].
    pub outcome_counts: Vec<OutcomeCounts>,
    pub push_cases: [u64; PUSH_CASES],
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
    #[error(
        "a search (race, thompson) decides on whole rounds in index order: it takes no unordered shards"
    )]
    UnorderedSearch,
}

impl ShardResult {
    /// An empty result starting at `first`.
    pub fn empty(first: u64, active_count: usize) -> ShardResult {
        ShardResult {
            first,
            end: first,
            active_count,
            success_bits: BitRows::new(active_count),
            valid: Vec::new(),
            outcome_counts: vec![OutcomeCounts::default(); active_count],
            push_cases: [0; PUSH_CASES],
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
        self.success_bits.extend(&other.success_bits);
        self.valid.extend_from_slice(&other.valid);
        for (mine, theirs) in self.outcome_counts.iter_mut().zip(&other.outcome_counts) {
            mine.add(theirs);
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
        let sizes = [
            ("success_bits", rows, self.success_bits.rows() as usize),
            (
                "success_bits width",
                active_count,
                self.success_bits.width(),
            ),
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
            let successes_in_bits = self.success_bits.count_in_column(j);
            if counts.total() != rows as u64 || counts.successes() != successes_in_bits {
                return Err(InvalidShard::InconsistentCounts { grasp: j });
            }
        }
        Ok(())
    }
}
