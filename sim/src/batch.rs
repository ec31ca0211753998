//! Many simulated grasps: the selected candidates on every perturbation of an index range,
//! drawn from the planner's own streams (the same seed and tolerance give the same perturbed
//! parts as `grasp plan`), tallied per grasp.
//!
//! A tally is a sum of counts, so a range's tallies are the same however the range is cut into
//! shards and however many threads share a shard: [`SimulationJob::simulate_range`] on
//! `[0, n)` equals the merge of any partition of it.
//!
//! ```
//! use grasp_core::candidates::{CandidateConfig, generate_candidates};
//! use grasp_core::gripper::Gripper;
//! use grasp_core::part::Part;
//! use grasp_core::sampling::SamplerConfig;
//! use grasp_sim::batch::{SimulationJob, merge_tallies};
//! use grasp_sim::config::SimConfig;
//! let part = Part::from_json_str(r#"{"name":"r","vertices":[[0,0],[60,0],[60,30],[0,30]]}"#).unwrap();
//! let grasps = generate_candidates(&part, &CandidateConfig::default()).unwrap().grasps;
//! let job = SimulationJob::new(&part, grasps[..2].to_vec(), &Gripper::default(), 7,
//!                              SamplerConfig::default(), SimConfig::default()).unwrap();
//! let whole = job.simulate_range(0, 4, &|| false).unwrap();
//! let mut halves = job.simulate_range(0, 1, &|| false).unwrap();
//! merge_tallies(&mut halves, &job.simulate_range(1, 4, &|| false).unwrap());
//! assert_eq!(whole, halves);
//! ```

use grasp_core::bits::BitRows;
use grasp_core::candidates::Grasp;
use grasp_core::geometry::Point;
use grasp_core::gripper::{Gripper, Jaws};
use grasp_core::params::InvalidParameter;
use grasp_core::part::Part;
use grasp_core::plan::SuccessRate;
use grasp_core::sampling::{PerturbationSampler, PerturbedPart, SamplerConfig};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::config::SimConfig;
use crate::outcome::{FailurePhase, SimOutcome};
use crate::simulate::{GraspSetup, JawSetup, Trace, simulate};

/// One grasp's simulated outcomes over a set of perturbations.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct GraspTally {
    pub trials: u64,
    pub successes: u64,
    /// Failures by phase, indexed like [`FailurePhase::ALL`].
    pub failures: [u64; FailurePhase::ALL.len()],
    /// Engine steps spent.
    pub steps: u64,
}

impl GraspTally {
    pub fn add(&mut self, outcome: &SimOutcome) {
        self.trials += 1;
        self.steps += outcome.steps;
        match outcome.failure {
            None => self.successes += 1,
            Some(phase) => self.failures[phase.index()] += 1,
        }
    }

    pub fn merge(&mut self, other: &GraspTally) {
        self.trials += other.trials;
        self.successes += other.successes;
        self.steps += other.steps;
        for (mine, theirs) in self.failures.iter_mut().zip(&other.failures) {
            *mine += theirs;
        }
    }

    pub fn rate(&self) -> SuccessRate {
        SuccessRate {
            successes: self.successes,
            trials: self.trials,
        }
    }

    /// The failures by phase name, in [`FailurePhase::ALL`] order (for files and the wire).
    pub fn failures_by_phase(&self) -> impl Iterator<Item = (String, u64)> + '_ {
        FailurePhase::ALL
            .iter()
            .map(|phase| (phase.name().to_owned(), self.failures[phase.index()]))
    }
}

/// The outcome of every grasp on a perturbation index that yields no valid part.
const INVALID_PART: SimOutcome = SimOutcome {
    failure: Some(FailurePhase::InvalidPart),
    steps: 0,
    push_travel: 0.0,
    push_turn: 0.0,
};

/// Add `from`'s tallies into `into`'s, grasp by grasp (the same grasps in the same order).
pub fn merge_tallies(into: &mut [GraspTally], from: &[GraspTally]) {
    for (mine, theirs) in into.iter_mut().zip(from) {
        mine.merge(theirs);
    }
}

/// The most simulated grasps (grasps x (perturbations + the nominal part)) one job may ask
/// for: about a day of one core at a few milliseconds each.
pub const MAX_SIMULATIONS: u64 = 20_000_000;

/// Why a request's grasp ids or size cannot make a simulation job.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum InvalidSelection {
    #[error("grasps: at least one grasp to simulate")]
    NoGrasps,
    /// An id that is not a candidate, or one given twice (`position` in the request's list).
    #[error("grasps[{position}] = {id}: grasp ids must be distinct candidates below {candidates}")]
    BadId {
        position: usize,
        id: usize,
        candidates: usize,
    },
    #[error(
        "{grasps} grasps x {perturbations} perturbations is more than {MAX_SIMULATIONS} simulations"
    )]
    TooMany { grasps: usize, perturbations: u64 },
}

/// The candidates with these ids, in order: every id a candidate, none twice, at least one.
pub fn select_grasps(candidates: &[Grasp], ids: &[usize]) -> Result<Vec<Grasp>, InvalidSelection> {
    let mut seen = vec![false; candidates.len()];
    let mut grasps = Vec::with_capacity(ids.len());
    for (position, &id) in ids.iter().enumerate() {
        if id >= candidates.len() || std::mem::replace(&mut seen[id], true) {
            return Err(InvalidSelection::BadId {
                position,
                id,
                candidates: candidates.len(),
            });
        }
        grasps.push(candidates[id]);
    }
    if grasps.is_empty() {
        return Err(InvalidSelection::NoGrasps);
    }
    Ok(grasps)
}

/// Check that `grasps` on `perturbations` plus the nominal part stay within
/// [`MAX_SIMULATIONS`].
pub fn check_size(grasps: usize, perturbations: u64) -> Result<(), InvalidSelection> {
    if (grasps as u64).saturating_mul(perturbations.saturating_add(1)) > MAX_SIMULATIONS {
        return Err(InvalidSelection::TooMany {
            grasps,
            perturbations,
        });
    }
    Ok(())
}

/// A range stopped before its end because the caller cancelled it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[error("the simulation was cancelled")]
pub struct Cancelled;

/// A shard's tallies that cannot be the answer to the shard asked for.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum InvalidTallies {
    #[error("{got} tallies for {expected} grasps")]
    WrongCount { got: usize, expected: usize },
    #[error("grasp {grasp}: {trials} trials for a shard of {rows} perturbations")]
    WrongTrials {
        grasp: usize,
        trials: u64,
        rows: u64,
    },
    #[error("grasp {grasp}: successes and failures do not add up to its trials")]
    Inconsistent { grasp: usize },
    #[error(
        "success bits of {rows} rows x {width} grasps for a shard of {expected_rows} x {expected_width}"
    )]
    WrongBits {
        rows: u64,
        width: usize,
        expected_rows: u64,
        expected_width: usize,
    },
    #[error("grasp {grasp}: its success bits do not count its successes")]
    BitsDisagree { grasp: usize },
}

/// Check a worker's tallies for a shard of `rows` perturbations on `grasps` grasps before they
/// count.
pub fn check_tallies(
    tallies: &[GraspTally],
    grasps: usize,
    rows: u64,
) -> Result<(), InvalidTallies> {
    if tallies.len() != grasps {
        return Err(InvalidTallies::WrongCount {
            got: tallies.len(),
            expected: grasps,
        });
    }
    for (grasp, tally) in tallies.iter().enumerate() {
        if tally.trials != rows {
            return Err(InvalidTallies::WrongTrials {
                grasp,
                trials: tally.trials,
                rows,
            });
        }
        let counted = tally
            .failures
            .iter()
            .try_fold(tally.successes, |sum, &f| sum.checked_add(f));
        if counted != Some(rows) {
            return Err(InvalidTallies::Inconsistent { grasp });
        }
    }
    Ok(())
}

/// The grasps to simulate on one part, and how.
#[derive(Debug, Clone)]
pub struct SimulationJob {
    grasps: Vec<Grasp>,
    nominal: PerturbedPart,
    gripper: Gripper,
    jaws: Jaws,
    r_max: f64,
    sampler: PerturbationSampler,
    config: SimConfig,
}

impl SimulationJob {
    /// Simulate `grasps` (candidates of `part`) with `gripper`, on perturbations drawn with
    /// `seed` and `sampler` from the part's tolerance, under `config`.
    pub fn new(
        part: &Part,
        grasps: Vec<Grasp>,
        gripper: &Gripper,
        seed: u64,
        sampler: SamplerConfig,
        config: SimConfig,
    ) -> Result<SimulationJob, InvalidParameter> {
        gripper.validate()?;
        let jaws = gripper.resolve(part.d_max(), part.r_max());
        config.validate_with(&JawSetup::new(&jaws, part.r_max()))?;
        Ok(SimulationJob {
            grasps,
            nominal: PerturbedPart {
                vertices: part.vertices().to_vec(),
                com: part.com(),
            },
            gripper: *gripper,
            jaws,
            r_max: part.r_max(),
            sampler: PerturbationSampler::new(part, seed, sampler),
            config,
        })
    }

    pub fn grasps(&self) -> &[Grasp] {
        &self.grasps
    }

    pub fn config(&self) -> &SimConfig {
        &self.config
    }

    /// The gripper as given, and its numbers for this part (part units).
    pub fn gripper(&self) -> &Gripper {
        &self.gripper
    }

    pub fn jaws(&self) -> &Jaws {
        &self.jaws
    }

    /// The simulation's view of grasp `grasp`.
    pub fn setup(&self, grasp: &Grasp) -> GraspSetup {
        GraspSetup::new(
            grasp.contact,
            grasp.approach,
            grasp.jaw_direction(),
            &self.jaws,
            self.r_max,
        )
    }

    /// Grasp `i` of the job on the nominal part, recording its motion into `trace` if given.
    pub fn simulate_nominal(&self, i: usize, trace: Option<&mut Trace>) -> SimOutcome {
        self.simulate_on(i, &self.nominal.vertices, self.nominal.com, trace)
    }

    /// Grasp `i` of the job on perturbation `index` (an invalid draw fails as
    /// [`FailurePhase::InvalidPart`]).
    pub fn simulate_perturbation(&self, i: usize, index: u64) -> SimOutcome {
        let mut part = PerturbedPart::default();
        if self.sampler.draw_into(index, &mut part).is_valid() {
            self.simulate_on(i, &part.vertices, part.com, None)
        } else {
            INVALID_PART
        }
    }

    fn simulate_on(
        &self,
        i: usize,
        vertices: &[Point],
        com: Point,
        trace: Option<&mut Trace>,
    ) -> SimOutcome {
        simulate(
            &self.setup(&self.grasps[i]),
            vertices,
            com,
            &self.config,
            trace,
        )
    }

    /// Every grasp on every perturbation in `[first, end)`, on the current rayon pool, tallied
    /// per grasp in the job's order. `cancelled` is asked before each perturbation.
    pub fn simulate_range(
        &self,
        first: u64,
        end: u64,
        cancelled: &(dyn Fn() -> bool + Sync),
    ) -> Result<Vec<GraspTally>, Cancelled> {
        self.simulate_shard(first, end, cancelled)
            .map(|shard| shard.tallies)
    }

    /// [`SimulationJob::simulate_range`] with every outcome's success bit: row `k - first`,
    /// column `i` for the job's grasp `i` (what a race decides on). The rows are computed in
    /// parallel and laid out in index order, so the answer does not depend on the threads.
    pub fn simulate_shard(
        &self,
        first: u64,
        end: u64,
        cancelled: &(dyn Fn() -> bool + Sync),
    ) -> Result<SimulationShard, Cancelled> {
        let rows: Vec<Vec<SimOutcome>> = (first..end.max(first))
            .into_par_iter()
            .map_init(PerturbedPart::default, |part, index| {
                if cancelled() {
                    return Err(Cancelled);
                }
                let valid = self.sampler.draw_into(index, part).is_valid();
                Ok((0..self.grasps.len())
                    .map(|i| {
                        if valid {
                            self.simulate_on(i, &part.vertices, part.com, None)
                        } else {
                            INVALID_PART
                        }
                    })
                    .collect())
            })
            .collect::<Result<_, Cancelled>>()?;
        let mut shard = SimulationShard::empty(first, self.grasps.len());
        for outcomes in &rows {
            shard.push_row(outcomes);
        }
        Ok(shard)
    }
}

/// One shard's simulated outcomes: per grasp its tally, and per (perturbation, grasp) whether
/// it held (the rows in index order, the columns in the job's grasp order).
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct SimulationShard {
    /// The first perturbation index: the rows are `[first, first + rows)`.
    pub first: u64,
    pub tallies: Vec<GraspTally>,
    pub success_bits: BitRows,
}

impl SimulationShard {
    /// No rows yet, from index `first`, for `grasps` grasps.
    pub fn empty(first: u64, grasps: usize) -> SimulationShard {
        SimulationShard {
            first,
            tallies: vec![GraspTally::default(); grasps],
            success_bits: BitRows::new(grasps),
        }
    }

    /// Append one perturbation's outcomes, one per grasp.
    pub fn push_row(&mut self, outcomes: &[SimOutcome]) {
        let row = self.success_bits.push_row();
        for (i, (tally, outcome)) in self.tallies.iter_mut().zip(outcomes).enumerate() {
            tally.add(outcome);
            if outcome.failure.is_none() {
                self.success_bits.set(row, i);
            }
        }
    }

    /// Append the next shard's rows (the same grasps, `next.first` where this one ends).
    pub fn extend(&mut self, next: &SimulationShard) {
        debug_assert_eq!(next.first, self.end());
        merge_tallies(&mut self.tallies, &next.tallies);
        self.success_bits.extend(&next.success_bits);
    }

    pub fn rows(&self) -> u64 {
        self.success_bits.rows()
    }

    /// One past the last index.
    pub fn end(&self) -> u64 {
        self.first + self.rows()
    }

    /// Check a worker's answer for a shard of `rows` perturbations on `grasps` grasps before
    /// it counts: the tallies add up, and the bits are as many and agree with them.
    pub fn check(&self, grasps: usize, rows: u64) -> Result<(), InvalidTallies> {
        check_tallies(&self.tallies, grasps, rows)?;
        if (self.success_bits.rows(), self.success_bits.width()) != (rows, grasps) {
            return Err(InvalidTallies::WrongBits {
                rows: self.success_bits.rows(),
                width: self.success_bits.width(),
                expected_rows: rows,
                expected_width: grasps,
            });
        }
        for (grasp, tally) in self.tallies.iter().enumerate() {
            if self.success_bits.count_in_column(grasp) != tally.successes {
                return Err(InvalidTallies::BitsDisagree { grasp });
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use grasp_core::candidates::{CandidateConfig, generate_candidates};

    fn job(seed: u64) -> SimulationJob {
        let part = Part::from_json_str(
            r#"{"name":"l","vertices":[[0,0],[60,0],[60,12],[12,12],[12,40],[0,40]]}"#,
        )
        .unwrap();
        let grasps = generate_candidates(&part, &CandidateConfig::default())
            .unwrap()
            .grasps;
        SimulationJob::new(
            &part,
            grasps.into_iter().step_by(7).collect(),
            &Gripper::default(),
            seed,
            SamplerConfig::default(),
            SimConfig::default(),
        )
        .unwrap()
    }

    #[test]
    fn tallies_do_not_depend_on_the_thread_count() {
        let job = job(3);
        let on = |threads: usize| {
            rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap()
                .install(|| job.simulate_range(0, 6, &|| false).unwrap())
        };
        let one = on(1);
        assert_eq!(one, on(3));
        let bits = |threads: usize| {
            rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap()
                .install(|| job.simulate_shard(0, 6, &|| false).unwrap())
        };
        let shard = bits(1);
        assert_eq!(shard, bits(3));
        assert_eq!(shard.tallies, one, "the bits come with the same tallies");
        assert_eq!(shard.check(one.len(), 6), Ok(()));
        let successes: u64 = one.iter().map(|t| t.successes).sum();
        let set: u64 = (0..one.len())
            .map(|i| shard.success_bits.count_in_column(i))
            .sum();
        assert_eq!(set, successes);
        assert_eq!(
            one.iter().map(|t| t.trials).sum::<u64>(),
            6 * one.len() as u64
        );
    }

    #[test]
    fn tallies_are_checked_against_their_shard() {
        let job = job(2);
        let tallies = job.simulate_range(0, 2, &|| false).unwrap();
        let grasps = job.grasps().len();
        assert_eq!(check_tallies(&tallies, grasps, 2), Ok(()));
        assert!(matches!(
            check_tallies(&tallies, grasps + 1, 2),
            Err(InvalidTallies::WrongCount { .. })
        ));
        assert!(matches!(
            check_tallies(&tallies, grasps, 3),
            Err(InvalidTallies::WrongTrials { .. })
        ));
        let mut lying = tallies.clone();
        lying[0].successes += 1;
        lying[0].trials += 0;
        assert_eq!(
            check_tallies(&lying, grasps, 2),
            Err(InvalidTallies::Inconsistent { grasp: 0 })
        );
    }

    #[test]
    fn a_cancelled_range_stops() {
        assert_eq!(job(1).simulate_range(0, 100, &|| true), Err(Cancelled));
    }

    #[test]
    fn the_seed_picks_the_perturbations() {
        // Same seed, same answer on every run; the steps taken show the parts differ by seed.
        let steps = |seed| -> Vec<u64> {
            job(seed)
                .simulate_range(0, 4, &|| false)
                .unwrap()
                .iter()
                .map(|t| t.steps)
                .collect()
        };
        assert_eq!(steps(5), steps(5));
        assert_ne!(steps(5), steps(6));
    }
}
