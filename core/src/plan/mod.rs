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

pub mod betting;
pub mod complexity;
mod config;
pub mod halving;
pub mod race;
mod reduction;
mod result;
mod rounds;
pub mod search;
mod settings;
mod shard;
pub mod thompson;

pub use config::{
    MAX_DRAW_ATTEMPTS, MAX_MATRIX_BYTES, PlanConfig, PlanError, PlanOutputs, Progress, Stop,
    Strategy, StrategyKind,
};
pub use reduction::{InvalidReduction, Reduction, ReductionKind};
pub use result::{
    GraspResult, NominalBaseline, PerturbationCounts, PlanResult, Round, SuccessMatrix,
    SuccessRate, wilson_interval_95, wilson_lower_95,
};
pub use rounds::{InvalidRound, MAX_PERTURBATIONS};
pub use search::SearchReport;
pub use settings::{PlanSettings, defaults};
pub use shard::{InvalidShard, JobContext, ShardResult};

use race::Race;
use rounds::TIE_BREAK_STREAM;
use search::Search;
use thompson::Thompson;

use std::collections::BTreeMap;

use rand::SeedableRng;
use rand::seq::SliceRandom;
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

use crate::bits::BitRows;
use crate::evaluate::Scratch;
use crate::outcome::OutcomeCounts;
use crate::params::InvalidParameter;
use crate::part::Part;
use crate::push::PUSH_CASES;
use crate::push::PushCase;

/// Chunks of this many perturbations are the unit of in-process parallel work and progress.
const CHUNK: u64 = 32;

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
    push_cases: [u64; PUSH_CASES],
    matrix: Option<SuccessMatrix>,
    active: Vec<usize>,
    rounds: Vec<Round>,
    round: usize,
    next_index: u64,
    /// Ranges of the current round absorbed out of order (asynchronous runs), by first index:
    /// an overlap check is a look-up, not a scan (a round may have hundreds of thousands).
    unordered: BTreeMap<u64, u64>,
    eta: u64,
    /// With a race or Thompson sampling: the search, which decides the rounds, and the
    /// current round's success bits (rows x the round's grasps) it decides on.
    search: Option<(Search, BitRows)>,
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
            let bytes = SuccessMatrix::bytes_for(n, g);
            if bytes > MAX_MATRIX_BYTES {
                return Err(PlanError::Parameter(InvalidParameter::new(
                    "matrix",
                    format!("{n} perturbations x {g} grasps"),
                    "the success matrix would exceed 1 GiB: ask for fewer perturbations or grasps",
                )));
            }
        }
        let matrix = outputs.matrix.then(|| SuccessMatrix::zeroed(n, g));
        let search = match config.strategy {
            Strategy::Schedule => None,
            Strategy::Race(race) => Some(Search::Race(Race::new(g, race)?)),
            Strategy::Thompson(thompson) => {
                Some(Search::Thompson(Thompson::new(g, thompson, config.seed)?))
            }
        }
        .map(|search| {
            let width = search.contenders().len();
            (search, BitRows::new(width))
        });
        Ok(Planner {
            context,
            config: config.clone(),
            grasps: vec![
                GraspResult {
                    successes: 0,
                    trials: 0,
                    outcomes: OutcomeCounts::default(),
                    eliminated_after_round: None,
                    nominal_success: false,
                };
                g
            ],
            counts: PerturbationCounts {
                requested: n,
                ..PerturbationCounts::default()
            },
            push_cases: [0; PUSH_CASES],
            matrix,
            active: (0..g).collect(),
            rounds: Vec::with_capacity(config.schedule.len()),
            round: 0,
            next_index: 0,
            unordered: BTreeMap::new(),
            eta: 0,
            search,
        })
    }

    pub fn context(&self) -> &JobContext {
        &self.context
    }

    pub fn config(&self) -> &PlanConfig {
        &self.config
    }

    /// The current round's work, or `None` when every round is done (a search: when it
    /// ended).
    pub fn next_round(&self) -> Option<RoundWork> {
        if let Some((search, _)) = &self.search {
            let (first, end) = search.next_batch()?;
            return Some(RoundWork {
                round: self.round,
                first,
                end,
                active: search.contenders().to_vec(),
            });
        }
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
        if self.search.is_some() {
            return Err(InvalidShard::UnorderedSearch);
        }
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
                grasps: self.search.is_some().then(|| work.active.clone()),
            });
        }
        let rows = shard.rows();
        self.eta += work.active.len() as u64 * rows;
        self.counts.used += rows;
        self.counts.redraws += shard.redraws;
        self.counts.valid += shard.valid.iter().filter(|&&v| v).count() as u64;
        for (total, c) in self.push_cases.iter_mut().zip(&shard.push_cases) {
            *total += c;
        }
        if let Some((_, round_bits)) = self.search.as_mut() {
            round_bits.extend(&shard.success_bits);
        }
        for (j, &gi) in work.active.iter().enumerate() {
            let result = &mut self.grasps[gi];
            result.trials += rows;
            result.outcomes.add(&shard.outcome_counts[j]);
            result.successes += shard.outcome_counts[j].successes();
            if let Some(matrix) = self.matrix.as_mut() {
                for r in 0..rows {
                    if shard.success_bits.get(r, j) {
                        matrix.bits.set(shard.first + r, gi);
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
    /// round only once it is complete; an asynchronous one closes it with what it absorbed. A
    /// search decides on the round's bits: it refuses a round that is not whole (asynchronous
    /// runs never search).
    pub fn end_round(&mut self) -> Result<(), PlanError> {
        let round_index = self.round;
        self.round += 1;
        self.unordered.clear();
        if let Some((search, round_bits)) = self.search.as_mut() {
            let bits = std::mem::take(round_bits);
            search.absorb(&bits).map_err(|e| {
                PlanError::Internal(format!("search round {}: {e}", round_index + 1))
            })?;
            // A race's contenders only shrink; Thompson's change every round. `active` holds
            // the grasps not ruled out, the round's grasps come from the search.
            let grasps = &mut self.grasps;
            self.active.retain(|&gi| match search.ruled_out(gi) {
                Some(out) => {
                    grasps[gi].eliminated_after_round = Some(out.round);
                    false
                }
                None => true,
            });
            *round_bits = BitRows::new(search.contenders().len());
            return Ok(());
        }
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
        Ok(())
    }

    /// The result, once every round is done: g*, Q*, the nominal baseline.
    pub fn finish(mut self, part: &Part) -> PlanResult {
        let g = self.grasps.len();
        let n = self.config.perturbations();
        let all: Vec<usize> = (0..g).collect();
        let mut nominal_outcomes = Vec::new();
        self.context.evaluator().evaluate(
            part.vertices(),
            part.com(),
            &all,
            &mut Scratch::default(),
            &mut nominal_outcomes,
        );
        for (result, outcome) in self.grasps.iter_mut().zip(&nominal_outcomes) {
            result.nominal_success = outcome.is_success();
        }
        let search = self.search.as_ref().and_then(|(search, _)| search.report());
        // A search returns its own pick (Thompson's is the highest posterior mean, not the
        // highest Q of a grasp tried a few times); otherwise the surviving grasp with the
        // highest Q.
        let best = search.as_ref().map(|report| report.leader()).or_else(|| {
            self.grasps
                .iter()
                .enumerate()
                .filter(|(_, r)| r.eliminated_after_round.is_none())
                .max_by(|(ia, a), (ib, b)| a.q().total_cmp(&b.q()).then(ib.cmp(ia)))
                .map(|(i, _)| i)
        });
        let q_star = best.map_or(0.0, |i| self.grasps[i].q());
        let nominal = nominal_baseline(&self.grasps, q_star);
        PlanResult {
            search,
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
    plan_until(part, config, outputs, progress, &Stop::default())
}

/// [`plan`], ending with [`PlanError::Stopped`] as soon as `stop` is requested (every thread
/// asks before each perturbation it draws). A run never stopped is [`plan`]'s, bit for bit.
pub fn plan_until(
    part: &Part,
    config: &PlanConfig,
    outputs: PlanOutputs,
    progress: &(dyn Fn(Progress) + Sync),
    stop: &Stop,
) -> Result<PlanResult, PlanError> {
    let mut planner = Planner::new(part, config, outputs)?;
    let pool = config.thread_pool()?;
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
            let evaluate = |&(lo, hi): &(u64, u64)| {
                context.evaluate_shard_unless(lo, hi, &work.active, || stop.is_requested())
            };
            // One chunk (a search's round of a few dozen rows) runs on this thread: handing
            // it to the pool and waking a worker cost more than the search's own bookkeeping.
            let shards: Option<Vec<ShardResult>> = match chunks.as_slice() {
                [chunk] => evaluate(chunk).map(|shard| vec![shard]),
                _ => pool.install(|| chunks.par_iter().map(evaluate).collect()),
            };
            let Some(shards) = shards.filter(|_| !stop.is_requested()) else {
                return Err(PlanError::Stopped {
                    evaluated,
                    total: n,
                });
            };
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
        planner.end_round()?;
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
pub fn push_case_names() -> [&'static str; PUSH_CASES] {
    PushCase::ALL.map(PushCase::name)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::candidates::CandidateConfig;
    use crate::sampling::SamplerConfig;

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
            planner.end_round().expect("a whole round");
            assert_eq!(planner.next_round(), None);
            let result = planner.finish(&part);
            assert_eq!(result, whole, "split {split}");
        }
    }

    fn race_config() -> PlanConfig {
        PlanConfig {
            schedule: Vec::new(),
            strategy: Strategy::Race(race::RaceConfig {
                epsilon: 0.05,
                delta: 0.05,
                batch: 20,
                max_perturbations: 2_000,
            }),
            ..PlanConfig::default()
        }
    }

    #[test]
    fn a_race_decides_its_rounds_and_folds_the_same_for_any_split_and_thread_count() {
        let part = part();
        let config = race_config();
        let whole = plan_on_any_thread_count(&part, &config);
        let Some(search::SearchReport::Race(search)) = whole.search.as_ref() else {
            panic!("a race reports: {:?}", whole.search);
        };
        let (leader, rounds, perturbations) = search.end.leader_rounds_perturbations();
        assert_eq!(Some(leader), whole.best);
        assert_eq!(whole.perturbations.used, perturbations);
        assert_eq!(whole.rounds.len(), rounds);
        assert_eq!(whole.perturbations.requested, 2_000);
        // Every grasp's trials are the rows of the rounds that evaluated it (each round
        // records its grasps); one ruled out is in no round after it left, and carries the
        // round and the bound that said so.
        for (g, result) in whole.grasps.iter().enumerate() {
            let rounds_in: Vec<usize> = (0..whole.rounds.len())
                .filter(|&r| {
                    whole.rounds[r]
                        .grasps
                        .as_ref()
                        .is_some_and(|ids| ids.contains(&g))
                })
                .collect();
            let rows: u64 = rounds_in
                .iter()
                .map(|&r| whole.rounds[r].perturbations)
                .sum();
            assert_eq!(result.trials, rows, "grasp {g}");
            assert!(
                rounds_in.contains(&0),
                "the first round evaluates every grasp"
            );
            if let Some(out) = search.ruled_out[g] {
                assert_eq!(result.eliminated_after_round, Some(out.round));
                assert!(rounds_in.iter().all(|&r| r < out.round), "grasp {g}");
                assert!(out.margin_lower_bound > 0.0);
            }
        }
        assert!(
            whole.eta < perturbations * whole.grasps.len() as u64 / 2,
            "evaluating only where the race decides saved evaluations"
        );
        // Split into shards of 7 rows, as a coordinator might: the same result.
        assert_eq!(plan_in_shards(&part, &config, 7), whole);
    }

    /// The plan with its matrix, checked to be the same on one thread as on all.
    fn plan_on_any_thread_count(part: &Part, config: &PlanConfig) -> PlanResult {
        let whole = plan(part, config, PlanOutputs { matrix: true }, &|_| {}).expect("plan");
        let one_thread = PlanConfig {
            threads: 1,
            ..config.clone()
        };
        assert_eq!(
            plan(part, &one_thread, PlanOutputs { matrix: true }, &|_| {}).expect("plan"),
            whole
        );
        whole
    }

    /// Drive a planner as a coordinator does, shards of `split` rows.
    fn plan_in_shards(part: &Part, config: &PlanConfig, split: u64) -> PlanResult {
        let mut planner =
            Planner::new(part, config, PlanOutputs { matrix: true }).expect("planner");
        while let Some(work) = planner.next_round() {
            let mut k = work.first;
            while k < work.end {
                let hi = (k + split).min(work.end);
                let shard = planner.context().evaluate_shard(k, hi, &work.active);
                planner.absorb(&shard).expect("fits");
                k = hi;
            }
            planner.end_round().expect("a whole round");
        }
        planner.finish(part)
    }

    #[test]
    fn thompson_sampling_spends_its_budget_the_same_for_any_split_and_thread_count() {
        let part = part();
        let thompson = thompson::ThompsonConfig {
            batch: 10,
            top: 4,
            max_perturbations: 300,
        };
        let config = PlanConfig {
            schedule: Vec::new(),
            strategy: Strategy::Thompson(thompson),
            ..PlanConfig::default()
        };
        let whole = plan_on_any_thread_count(&part, &config);
        for split in [3, 10] {
            assert_eq!(
                plan_in_shards(&part, &config, split),
                whole,
                "split {split}"
            );
        }
        let Some(search::SearchReport::Thompson(report)) = whole.search.as_ref() else {
            panic!("thompson reports: {:?}", whole.search);
        };
        assert_eq!((report.end.rounds, report.end.perturbations), (30, 300));
        assert_eq!(whole.best, Some(report.end.leader));
        assert_eq!(whole.eta, 4 * 300, "top grasps on every perturbation");
        let trials: u64 = whole.grasps.iter().map(|g| g.trials).sum();
        assert_eq!(trials, whole.eta);
        assert!(
            whole
                .grasps
                .iter()
                .all(|g| g.eliminated_after_round.is_none())
        );
        // The pick is the highest posterior mean, and another seed samples other grasps.
        let mean = |g: &GraspResult| (1.0 + g.successes as f64) / (2.0 + g.trials as f64);
        let best_mean = whole.grasps.iter().map(mean).fold(0.0, f64::max);
        assert_eq!(mean(&whole.grasps[report.end.leader]), best_mean);
        let other = plan(
            &part,
            &PlanConfig {
                seed: 2,
                ..config.clone()
            },
            PlanOutputs::default(),
            &|_| {},
        )
        .expect("plan");
        let trials_of = |r: &PlanResult| r.grasps.iter().map(|g| g.trials).collect::<Vec<_>>();
        assert_ne!(trials_of(&other), trials_of(&whole));
    }

    #[test]
    fn a_race_refuses_a_round_that_is_not_whole() {
        let part = part();
        let mut planner =
            Planner::new(&part, &race_config(), PlanOutputs::default()).expect("planner");
        let work = planner.next_round().expect("a round");
        let shard = planner.context().evaluate_shard(0, 5, &work.active);
        assert_eq!(
            planner.absorb_unordered(&shard),
            Err(InvalidShard::UnorderedSearch)
        );
        planner.absorb(&shard).expect("fits");
        assert!(matches!(planner.end_round(), Err(PlanError::Internal(_))));
    }

    #[test]
    fn a_stopped_plan_ends_with_stopped_and_an_unstopped_one_is_unchanged() {
        let part = part();
        let config = PlanConfig {
            schedule: vec![40_000],
            threads: 2,
            ..PlanConfig::default()
        };
        let outputs = PlanOutputs { matrix: true };
        let stop = Stop::default();
        let whole = plan(&part, &config, outputs, &|_| {}).expect("plan");
        let unstopped = plan_until(&part, &config, outputs, &|_| {}, &stop).expect("plan");
        assert_eq!(unstopped, whole);
        // Asked from the first progress report: the run ends there, with no result.
        let stopped = plan_until(&part, &config, outputs, &|_| stop.request(), &stop);
        match stopped {
            Err(PlanError::Stopped { evaluated, total }) => {
                assert_eq!(total, 40_000);
                assert!(0 < evaluated && evaluated < total, "{evaluated}");
            }
            other => panic!("not stopped: {other:?}"),
        }
        // Asked before it starts: not one batch is counted.
        let stopped = plan_until(&part, &config, outputs, &|_| {}, &stop);
        assert_eq!(
            stopped,
            Err(PlanError::Stopped {
                evaluated: 0,
                total: 40_000
            })
        );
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
        short.success_bits = crate::bits::BitRows::new(short.success_bits.width());
        assert!(matches!(
            planner.absorb(&short),
            Err(InvalidShard::WrongSize {
                field: "success_bits",
                ..
            })
        ));
        // Counts that disagree with the bits.
        let mut lying = good.clone();
        // One more success than the bits show.
        let mut codes = *lying.outcome_counts[0].codes();
        codes[0] += 1;
        lying.outcome_counts[0] = OutcomeCounts::from_codes(codes);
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
        // The textbook example: 8 of 10 gives (0.490, 0.943).
        let (lo, hi) = wilson_interval_95(8, 10);
        assert!(
            (lo - 0.4902).abs() < 1e-4 && (hi - 0.9433).abs() < 1e-4,
            "{lo} {hi}"
        );
        assert_eq!(wilson_interval_95(0, 0), (0.0, 1.0));
        assert_eq!(wilson_interval_95(0, 50).0, 0.0);
        assert_eq!(wilson_interval_95(50, 50).1, 1.0);
        assert_eq!(wilson_lower_95(0, 100), 0.0);
        let all = wilson_lower_95(100, 100);
        assert!(all > 0.97 && all < 0.975, "{all}");
        let half = wilson_lower_95(50, 100);
        assert!((half - 0.4183).abs() < 1e-3, "{half}");
        assert!(wilson_lower_95(5, 10) < wilson_lower_95(50, 100));
    }
}
