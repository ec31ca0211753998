//! Simulation jobs through the workers: the chosen grasps in physics on `[0, N)`, in one
//! synchronous or backup round of the same state machine and dispatch loops as a plan's
//! rounds ([`super::work::SimulationWork`] says how a shard is asked and folded); and
//! physics plans, the race's rounds of simulations one after another.

use std::sync::{Arc, Mutex};

use grasp_core::part::Part;
use grasp_core::plan::{PlanConfig, Progress, Reduction};
use grasp_proto::convert::v2::{parameters_to_wire, part_to_wire, sim_config_to_wire};
use grasp_proto::v2;

use super::dispatch::JobRun;
use super::journal::ShardJournal;
use super::work::{SimulationFold, SimulationWork};
use super::{
    ClusterConfig, ClusterError, JobShape, Reporting, Scheduler, WorkerReport, close_round,
    into_run, lock,
};
use grasp_sim::plan::{PhysicsJob, PhysicsPlan, PhysicsPlanner};

/// A simulation job for [`Scheduler::simulate`].
#[derive(Debug, Clone, Copy)]
pub struct SimulationRequest<'a> {
    pub part: &'a Part,
    /// Candidates, gripper, seed, draws per perturbation and N (`schedule`, one round).
    pub config: &'a PlanConfig,
    /// The candidate count the part and parameters give (the workers check it).
    pub candidate_count: usize,
    /// Candidate ids to simulate, distinct.
    pub grasps: &'a [usize],
    pub sim: &'a grasp_sim::config::SimConfig,
}

/// What a finished simulation job produced.
#[derive(Debug)]
pub struct SimulationOutcome {
    /// One per requested grasp, in order.
    pub tallies: Vec<grasp_sim::batch::GraspTally>,
    pub workers: Vec<WorkerReport>,
}

impl SimulationOutcome {
    /// How many workers computed at least one of its shards.
    pub fn workers_answered(&self) -> u64 {
        self.workers.iter().filter(|w| w.shards > 0).count() as u64
    }
}

/// Run a simulation job through the workers in `cluster`, with a scheduler of its own
/// (`reduction` sync or backup), as [`super::plan_on_cluster`] runs a plan.
pub async fn simulate_on_cluster(
    request: SimulationRequest<'_>,
    cluster: &ClusterConfig,
    reduction: Reduction,
    progress: &(dyn Fn(Progress) + Sync),
) -> Result<SimulationOutcome, ClusterError> {
    let shape = JobShape::new(reduction, cluster.shard_size);
    Scheduler::new(cluster.clone())
        .simulate(request, shape, progress, None)
        .await
}

impl Scheduler {
    /// Run one simulation job: the grasps with candidate ids `grasps` in physics on the
    /// perturbations `[0, config.perturbations())`, in one round (sync or backup; the tallies
    /// are sums, so any cut of the range gives the same result); `progress` is called whenever
    /// a shard finishes.
    pub async fn simulate(
        &self,
        request: SimulationRequest<'_>,
        shape: JobShape,
        progress: &(dyn Fn(Progress) + Sync),
        journal: Option<Arc<ShardJournal>>,
    ) -> Result<SimulationOutcome, ClusterError> {
        let SimulationRequest {
            part,
            config,
            candidate_count,
            grasps,
            sim,
        } = request;
        if matches!(shape.reduction, Reduction::Async { .. }) {
            return Err(ClusterError::Internal(
                "a simulation has no asynchronous reduction".to_owned(),
            ));
        }
        config
            .validate()
            .map_err(|e| ClusterError::Plan(e.into()))?;
        let shape = shape.bounded(grasp_proto::limits::simulation_shard_rows(grasps.len()));
        let work = SimulationWork {
            template: v2::SimulateShardRequest {
                part: Some(part_to_wire(part)),
                parameters: Some(parameters_to_wire(config)),
                candidate_count: candidate_count as u64,
                grasps: grasps.iter().map(|&g| g as u32).collect(),
                config: Some(sim_config_to_wire(sim)),
                first_index: 0,
                end_index: 0,
            },
        };
        let fold =
            SimulationFold::Tallies(vec![grasp_sim::batch::GraspTally::default(); grasps.len()]);
        let job = Arc::new(Mutex::new(JobRun::<SimulationWork>::new(
            fold,
            shape.reduction,
            journal,
        )));
        let total = config.perturbations();
        let mut reporting = Reporting::new(progress, total);
        self.run_job_round(&job, work, (0, total), shape, &mut reporting)
            .await?;
        close_round(&mut lock(&job))?;
        let SimulationFold::Tallies(tallies) = into_run(job)?.fold else {
            return Err(ClusterError::Internal(
                "a simulation job folded into a race".to_owned(),
            ));
        };
        Ok(SimulationOutcome {
            tallies,
            workers: reporting.workers.into_values().collect(),
        })
    }

    /// Run a physics plan: the certified race of `physics` over every candidate, each
    /// round's contenders simulated through the workers on the round's perturbations (sync or
    /// backup: a race decides on whole rounds in index order, so the result is the in-process
    /// one, [`grasp_sim::plan::plan_by_physics`], bit for bit). `progress` counts
    /// perturbations of the race's budget.
    pub async fn plan_by_physics(
        &self,
        physics: &PhysicsJob,
        shape: JobShape,
        progress: &(dyn Fn(Progress) + Sync),
    ) -> Result<PhysicsOutcome, ClusterError> {
        let (part, config, race, sim) = (
            physics.part(),
            physics.config(),
            physics.race(),
            physics.sim(),
        );
        if matches!(shape.reduction, Reduction::Async { .. }) {
            return Err(ClusterError::Internal(
                "a physics race decides on whole rounds: it has no asynchronous reduction"
                    .to_owned(),
            ));
        }
        // The job checked the parameters, the gripper and the simulation before any shard;
        // the nominal part is simulated here (one simulation a candidate), as `grasp
        // simulate` does with workers.
        let planner = PhysicsPlanner::new(physics.candidates(), race)?;
        let template = v2::SimulateShardRequest {
            part: Some(part_to_wire(part)),
            parameters: Some(parameters_to_wire(config)),
            candidate_count: physics.candidates() as u64,
            grasps: Vec::new(),
            config: Some(sim_config_to_wire(sim)),
            first_index: 0,
            end_index: 0,
        };
        let job = Arc::new(Mutex::new(JobRun::<SimulationWork>::new(
            SimulationFold::Race(Box::new(planner)),
            shape.reduction,
            None,
        )));
        let mut reporting = Reporting::new(progress, race.max_perturbations);
        loop {
            let round = match &lock(&job).fold {
                SimulationFold::Race(planner) => planner.next_round(),
                SimulationFold::Tallies(_) => None,
            };
            let Some(round) = round else {
                break;
            };
            let work = SimulationWork {
                template: v2::SimulateShardRequest {
                    grasps: round.grasps.iter().map(|&g| g as u32).collect(),
                    ..template.clone()
                },
            };
            let round_shape = shape.bounded(grasp_proto::limits::simulation_shard_rows(
                round.grasps.len(),
            ));
            self.run_job_round(
                &job,
                work,
                (round.first, round.end),
                round_shape,
                &mut reporting,
            )
            .await?;
            let mut run = lock(&job);
            close_round(&mut run)?;
            if let SimulationFold::Race(planner) = &mut run.fold {
                planner
                    .end_round()
                    .map_err(|e| ClusterError::Internal(e.to_string()))?;
            }
        }
        let SimulationFold::Race(planner) = into_run(job)?.fold else {
            return Err(ClusterError::Internal(
                "a physics plan folded into tallies".to_owned(),
            ));
        };
        let nominal = physics.nominal();
        let plan = (*planner).finish(nominal).ok_or_else(|| {
            ClusterError::Internal("the physics race ended without a report".to_owned())
        })?;
        Ok(PhysicsOutcome {
            plan,
            workers: reporting.workers.into_values().collect(),
        })
    }
}

/// What a finished physics plan produced.
#[derive(Debug)]
pub struct PhysicsOutcome {
    pub plan: PhysicsPlan,
    pub workers: Vec<WorkerReport>,
}

/// Run a physics plan through the workers in `cluster`, with a scheduler of its own.
pub async fn plan_by_physics_on_cluster(
    physics: &PhysicsJob,
    cluster: &ClusterConfig,
    reduction: Reduction,
    progress: &(dyn Fn(Progress) + Sync),
) -> Result<PhysicsOutcome, ClusterError> {
    let shape = JobShape::new(reduction, cluster.shard_size);
    Scheduler::new(cluster.clone())
        .plan_by_physics(physics, shape, progress)
        .await
}
