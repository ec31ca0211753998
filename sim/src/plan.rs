//! The best grasp by physics: the certified race ([`grasp_core::plan::race`]) deciding on
//! simulated outcomes instead of the model's, on the plan's own perturbations (common random
//! numbers: perturbation `k` is the same perturbed part for both judges).
//!
//! [`PhysicsPlanner`] is a state machine over the race's rounds, like the model's
//! `Planner`: [`PhysicsPlanner::next_round`] says which grasps to simulate on which indices,
//! [`PhysicsPlanner::absorb`] takes the round's shards in index order (from this process or
//! from workers), [`PhysicsPlanner::end_round`] lets the race decide,
//! [`PhysicsPlanner::finish`] says what it found. [`PhysicsJob`] prepares and checks a plan
//! once; [`plan_by_physics`] drives it in-process.
//!
//! ```
//! use grasp_core::part::Part;
//! use grasp_core::plan::{PlanConfig, Progress, Stop};
//! use grasp_core::plan::race::RaceConfig;
//! use grasp_sim::config::SimConfig;
//! use grasp_sim::plan::{PhysicsJob, plan_by_physics};
//! let part = Part::from_json_str(r#"{"name":"r","vertices":[[0,0],[60,0],[60,30],[0,30]]}"#).unwrap();
//! let config = PlanConfig { schedule: vec![4], threads: 1, ..PlanConfig::default() };
//! let race = RaceConfig { batch: 2, max_perturbations: 4, ..RaceConfig::default() };
//! let job = PhysicsJob::new(&part, &config, race, SimConfig::default()).unwrap();
//! let physics = plan_by_physics(&job, &|_: Progress| {}, &Stop::default()).unwrap();
//! assert_eq!(physics.tallies.len(), physics.nominal_success.len());
//! assert!(physics.best < physics.tallies.len());
//! ```

use grasp_core::candidates::{Grasp, generate_candidates};
use grasp_core::params::InvalidParameter;
use grasp_core::part::Part;
use grasp_core::plan::race::{Race, RaceConfig, RaceReport};
use grasp_core::plan::{InvalidRound, PlanConfig, PlanError, Progress, Stop, SuccessRate};

use crate::batch::{
    GraspTally, InvalidTallies, SimulationJob, SimulationShard, check_size, select_grasps,
};
use crate::config::SimConfig;

/// One round of the physics race: the candidates `grasps` (ids, in order) on `[first, end)`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct PhysicsRound {
    pub round: usize,
    pub first: u64,
    pub end: u64,
    pub grasps: Vec<usize>,
}

/// Why a shard cannot be taken into the physics race.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum InvalidPhysicsShard {
    #[error("the physics race has ended")]
    Ended,
    #[error("shard [{got_first}, {got_first} + {got_rows}) does not continue [{first}, {end})")]
    OutOfOrder {
        first: u64,
        end: u64,
        got_first: u64,
        got_rows: u64,
    },
    #[error(transparent)]
    Tallies(#[from] InvalidTallies),
    #[error(transparent)]
    Round(#[from] InvalidRound),
}

/// A physics race in progress over every candidate of a part.
#[derive(Debug, Clone)]
pub struct PhysicsPlanner {
    race: Race,
    /// Per candidate, its simulated outcomes so far.
    tallies: Vec<GraspTally>,
    /// The rounds closed so far.
    rounds: Vec<PhysicsRound>,
    /// The current round's rows absorbed so far.
    current: Option<SimulationShard>,
}

impl PhysicsPlanner {
    /// A race over `candidates` grasps under `race`.
    pub fn new(candidates: usize, race: RaceConfig) -> Result<PhysicsPlanner, PlanError> {
        Ok(PhysicsPlanner {
            race: Race::new(candidates, race)?,
            tallies: vec![GraspTally::default(); candidates],
            rounds: Vec::new(),
            current: None,
        })
    }

    /// The current round, or `None` once the race has ended.
    pub fn next_round(&self) -> Option<PhysicsRound> {
        let (first, end) = self.race.next_batch()?;
        Some(PhysicsRound {
            round: self.rounds.len(),
            first,
            end,
            grasps: self.race.contenders().to_vec(),
        })
    }

    /// Take the next shard of the current round: it starts where the last one ended and holds
    /// the round's grasps in order (checked, so a worker's answer cannot corrupt the race).
    pub fn absorb(&mut self, shard: &SimulationShard) -> Result<(), InvalidPhysicsShard> {
        let round = self.next_round().ok_or(InvalidPhysicsShard::Ended)?;
        let done = self.current.as_ref().map_or(0, SimulationShard::rows);
        let (first, rows) = (shard.first, shard.rows());
        if first != round.first + done || rows == 0 || first + rows > round.end {
            return Err(InvalidPhysicsShard::OutOfOrder {
                first: round.first + done,
                end: round.end,
                got_first: first,
                got_rows: rows,
            });
        }
        shard.check(round.grasps.len(), rows)?;
        match &mut self.current {
            Some(current) => current.extend(shard),
            None => self.current = Some(shard.clone()),
        }
        Ok(())
    }

    /// Whether the current round has all its rows.
    pub fn round_complete(&self) -> bool {
        self.next_round().is_some_and(|round| {
            self.current.as_ref().map_or(0, SimulationShard::rows) == round.end - round.first
        })
    }

    /// Close the current round (it must be whole): the race rules grasps out on its bits.
    pub fn end_round(&mut self) -> Result<(), InvalidPhysicsShard> {
        let round = self.next_round().ok_or(InvalidPhysicsShard::Ended)?;
        let shard = self
            .current
            .take()
            .unwrap_or_else(|| SimulationShard::empty(round.first, round.grasps.len()));
        self.race.absorb(&shard.success_bits)?;
        for (&id, tally) in round.grasps.iter().zip(&shard.tallies) {
            self.tallies[id].merge(tally);
        }
        self.rounds.push(round);
        Ok(())
    }

    /// What the race found, once it has ended (`None` before).
    pub fn finish(self, nominal_success: Vec<bool>) -> Option<PhysicsPlan> {
        let report = self.race.report()?;
        Some(PhysicsPlan {
            best: report.end.leader_rounds_perturbations().0,
            simulations: self.tallies.iter().map(|t| t.trials).sum(),
            tallies: self.tallies,
            nominal_success,
            rounds: self.rounds,
            report,
        })
    }
}

/// What a physics race found: per candidate its simulated outcomes (on the rows the race gave
/// it) and whether it held on the nominal part, the grasp it returns and why it stopped.
#[derive(Debug, Clone, PartialEq)]
pub struct PhysicsPlan {
    pub tallies: Vec<GraspTally>,
    pub nominal_success: Vec<bool>,
    /// The physics' g*.
    pub best: usize,
    /// The race's rounds: which grasps it simulated on which rows.
    pub rounds: Vec<PhysicsRound>,
    pub report: RaceReport,
    /// Grasp simulations over the perturbations (the nominal part's not counted).
    pub simulations: u64,
}

impl PhysicsPlan {
    /// Candidate `id`'s simulated success rate P.
    pub fn rate(&self, id: usize) -> SuccessRate {
        self.tallies[id].rate()
    }

    /// Candidate `id`'s P as a number, `None` if the race never simulated it.
    pub fn simulated_rate(&self, id: usize) -> Option<f64> {
        let rate = self.rate(id);
        (rate.trials > 0).then(|| rate.q())
    }
}

/// The race a physics plan runs for `config`: its own race settings when the plan races,
/// else the default race within the plan's N perturbations.
pub fn physics_race_config(config: &PlanConfig) -> RaceConfig {
    match config.strategy {
        grasp_core::plan::Strategy::Race(race) => race,
        _ => {
            let n = config.perturbations();
            let default = RaceConfig::default();
            RaceConfig {
                batch: default.batch.min(n).max(2),
                max_perturbations: n,
                ..default
            }
        }
    }
}

/// A physics plan, prepared and checked before any round: the plan's part and settings, its
/// race and simulation, the candidates, and the job of all of them (the nominal part's
/// outcomes). Built once, by whoever refuses a plan that cannot run, and run from there.
#[derive(Debug, Clone)]
pub struct PhysicsJob {
    part: Part,
    config: PlanConfig,
    race: RaceConfig,
    sim: SimConfig,
    candidates: Vec<Grasp>,
    everyone: SimulationJob,
}

impl PhysicsJob {
    /// The job for `part` under `config` (its candidates, gripper, seed and draws) and `sim`,
    /// within `race`'s budget.
    pub fn new(
        part: &Part,
        config: &PlanConfig,
        race: RaceConfig,
        sim: SimConfig,
    ) -> Result<PhysicsJob, PlanError> {
        config.validate()?;
        let candidates = generate_candidates(part, &config.candidates)?.grasps;
        let everyone = SimulationJob::new(
            part,
            candidates.clone(),
            &config.gripper,
            config.seed,
            config.sampler,
            sim,
        )?;
        if check_size(candidates.len(), race.max_perturbations).is_err() {
            return Err(PlanError::Parameter(InvalidParameter::new(
                "perturbations",
                race.max_perturbations,
                "at most 20,000,000 simulations (candidates x perturbations) in a physics plan: ask for fewer perturbations or candidates",
            )));
        }
        Ok(PhysicsJob {
            part: part.clone(),
            config: config.clone(),
            race,
            sim,
            candidates,
            everyone,
        })
    }

    /// The plan's part.
    pub fn part(&self) -> &Part {
        &self.part
    }

    /// The plan's settings: candidates, gripper, seed, draws and threads.
    pub fn config(&self) -> &PlanConfig {
        &self.config
    }

    /// The race over the candidates.
    pub fn race(&self) -> RaceConfig {
        self.race
    }

    /// The simulation's constants.
    pub fn sim(&self) -> &SimConfig {
        &self.sim
    }

    /// How many candidates the race runs over.
    pub fn candidates(&self) -> usize {
        self.candidates.len()
    }

    /// The simulation of one round: its grasps, in its order.
    pub fn round(&self, round: &PhysicsRound) -> Result<SimulationJob, PlanError> {
        let grasps = select_grasps(&self.candidates, &round.grasps)
            .map_err(|e| PlanError::Internal(e.to_string()))?;
        Ok(SimulationJob::new(
            &self.part,
            grasps,
            &self.config.gripper,
            self.config.seed,
            self.config.sampler,
            self.sim,
        )?)
    }

    /// Whether each candidate holds on the nominal part, on the current rayon pool.
    pub fn nominal(&self) -> Vec<bool> {
        use rayon::prelude::*;
        (0..self.candidates.len())
            .into_par_iter()
            .map(|i| self.everyone.simulate_nominal(i, None).failure.is_none())
            .collect()
    }
}

/// The physics race of `job` in this process, on its plan's threads. `progress` counts
/// perturbations of the budget; `stop` ends it with [`PlanError::Stopped`].
pub fn plan_by_physics(
    job: &PhysicsJob,
    progress: &(dyn Fn(Progress) + Sync),
    stop: &Stop,
) -> Result<PhysicsPlan, PlanError> {
    let race = job.race;
    let pool = job.config.thread_pool()?;
    let mut planner = PhysicsPlanner::new(job.candidates(), race)?;
    let internal = |e: InvalidPhysicsShard| PlanError::Internal(e.to_string());
    while let Some(round) = planner.next_round() {
        let simulation = job.round(&round)?;
        let stopped = || PlanError::Stopped {
            evaluated: round.first,
            total: race.max_perturbations,
        };
        let shard = pool
            .install(|| simulation.simulate_shard(round.first, round.end, &|| stop.is_requested()))
            .map_err(|_| stopped())?;
        if stop.is_requested() {
            return Err(stopped());
        }
        planner.absorb(&shard).map_err(internal)?;
        planner.end_round().map_err(internal)?;
        progress(Progress {
            evaluated: round.end,
            total: race.max_perturbations,
        });
    }
    let nominal = pool.install(|| job.nominal());
    planner
        .finish(nominal)
        .ok_or_else(|| PlanError::Internal("the physics race ended without a report".to_owned()))
}

#[cfg(test)]
mod tests {
    use super::*;
    use grasp_core::candidates::CandidateConfig;

    fn part() -> Part {
        Part::from_json_str(
            r#"{"name":"l","vertices":[[0,0],[60,0],[60,12],[12,12],[12,40],[0,40]]}"#,
        )
        .unwrap()
    }

    fn config(threads: usize) -> PlanConfig {
        PlanConfig {
            candidates: CandidateConfig {
                density: 0.2,
                ..CandidateConfig::default()
            },
            schedule: vec![12],
            threads,
            ..PlanConfig::default()
        }
    }

    fn race() -> RaceConfig {
        RaceConfig {
            batch: 4,
            max_perturbations: 12,
            ..RaceConfig::default()
        }
    }

    #[test]
    fn a_physics_plan_does_not_depend_on_the_thread_count() {
        let run = |threads| {
            let job = PhysicsJob::new(&part(), &config(threads), race(), SimConfig::default());
            plan_by_physics(&job.unwrap(), &|_| {}, &Stop::default()).unwrap()
        };
        let one = run(1);
        assert_eq!(one, run(2));
        // Every candidate raced in the first round; the budget bounds every grasp's trials.
        assert!(one.tallies.iter().all(|t| (4..=12).contains(&t.trials)));
        assert_eq!(
            one.simulations,
            one.tallies.iter().map(|t| t.trials).sum::<u64>()
        );
    }

    #[test]
    fn the_race_sees_the_same_outcomes_as_a_plain_simulation() {
        let part = part();
        let config = config(1);
        let job = PhysicsJob::new(&part, &config, race(), SimConfig::default()).unwrap();
        let physics = plan_by_physics(&job, &|_| {}, &Stop::default()).unwrap();
        // Every candidate on every row of the budget, then each grasp's tally rebuilt from
        // the rows of the rounds the race gave it: the race's own tallies.
        let candidates = generate_candidates(&part, &config.candidates)
            .unwrap()
            .grasps;
        let whole = SimulationJob::new(
            &part,
            candidates.clone(),
            &config.gripper,
            config.seed,
            config.sampler,
            SimConfig::default(),
        )
        .unwrap()
        .simulate_shard(0, race().max_perturbations, &|| false)
        .unwrap();
        let mut rebuilt = vec![(0, 0); candidates.len()];
        for round in &physics.rounds {
            for &id in &round.grasps {
                for row in round.first..round.end {
                    rebuilt[id].0 += u64::from(whole.success_bits.get(row, id));
                    rebuilt[id].1 += 1;
                }
            }
        }
        for (id, tally) in physics.tallies.iter().enumerate() {
            assert_eq!(rebuilt[id], (tally.successes, tally.trials), "grasp {id}");
        }
        assert!(physics.rounds.len() >= 2, "{:?}", physics.rounds);
        assert_eq!(physics.rounds[0].grasps.len(), candidates.len());
        // The nominal outcomes are the plain simulation's too.
        assert_eq!(physics.nominal_success.len(), candidates.len());
    }

    #[test]
    fn shards_out_of_order_or_misshapen_are_refused() {
        let mut planner = PhysicsPlanner::new(3, race()).unwrap();
        let round = planner.next_round().unwrap();
        assert_eq!((round.first, round.end, round.grasps.len()), (0, 4, 3));
        let shard = |first: u64, rows: usize, grasps: usize| {
            let mut shard = SimulationShard::empty(first, grasps);
            let held = crate::outcome::SimOutcome {
                failure: None,
                steps: 1,
                push_travel: 0.0,
                push_turn: 0.0,
            };
            for _ in 0..rows {
                shard.push_row(&vec![held; grasps]);
            }
            shard
        };
        assert!(matches!(
            planner.absorb(&shard(1, 2, 3)),
            Err(InvalidPhysicsShard::OutOfOrder { .. })
        ));
        assert!(matches!(
            planner.absorb(&shard(0, 5, 3)),
            Err(InvalidPhysicsShard::OutOfOrder { .. })
        ));
        assert!(matches!(
            planner.absorb(&shard(0, 2, 2)),
            Err(InvalidPhysicsShard::Tallies(_))
        ));
        let mut lying = shard(0, 2, 3);
        lying.tallies[1].successes -= 1;
        lying.tallies[1].failures[0] += 1;
        assert_eq!(
            planner.absorb(&lying),
            Err(InvalidPhysicsShard::Tallies(InvalidTallies::BitsDisagree {
                grasp: 1
            }))
        );
        planner.absorb(&shard(0, 2, 3)).unwrap();
        assert!(!planner.round_complete());
        planner.absorb(&shard(2, 2, 3)).unwrap();
        assert!(planner.round_complete());
        planner.end_round().unwrap();
        assert_eq!(planner.next_round().map(|r| r.first), Some(4));
    }

    #[test]
    fn a_stopped_physics_plan_says_so() {
        let stop = Stop::default();
        stop.request();
        let job = PhysicsJob::new(&part(), &config(1), race(), SimConfig::default()).unwrap();
        let stopped = plan_by_physics(&job, &|_| {}, &stop);
        assert!(matches!(stopped, Err(PlanError::Stopped { .. })));
    }
}
