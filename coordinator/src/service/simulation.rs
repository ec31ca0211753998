//! `SubmitSimulation`: a simulation job (the chosen grasps in physics, on the nominal part and
//! on perturbations `[0, N)`) through the shared scheduler, ending with `simulation.json` (and
//! the motion pictures of a single grasp), exactly as `grasp simulate --workers` writes them.
//! Checked whole before any work, like a planning job.

use std::future::Future;
use std::sync::Arc;
use std::time::Instant;

use grasp_core::candidates::{CandidateConfig, generate_candidates};
use grasp_core::part::Part;
use grasp_core::plan::{PlanConfig, Reduction};
use grasp_proto::convert::v2::simulated_grasps_to_wire;
use grasp_sim::batch::{SimulationJob, check_size, select_grasps};
use grasp_sim::config::SimConfig;
use tokio::sync::watch;
use tokio_stream::wrappers::ReceiverStream;
use tonic::Status;

use super::stream::Render;
use super::{
    Admission, CoordinatorService, FailureCode, Finished, FinishedSimulation, JobFailure, JobState,
    JobTask, RequestKey, fits, progress_to,
};
use crate::render::motion::motion_pictures;
use crate::report::simulation::SimulationReport;
use crate::scheduler::{JobShape, Scheduler, ShardJournal, SimulationRequest};

/// Bytes a simulation job may hold per grasp (its tally and its entry in the file), and for
/// the motion pictures of a single grasp.
const BYTES_PER_GRASP: u64 = 2048;
const PICTURE_BYTES: u64 = 4 << 20;

/// A simulation job as submitted, in core types, whichever version submitted it.
pub(crate) struct SimulationSubmission {
    pub(crate) part: Part,
    pub(crate) config: PlanConfig,
    pub(crate) sim: SimConfig,
    /// Candidate ids to simulate.
    pub(crate) grasps: Vec<usize>,
    pub(crate) backup: bool,
    /// Rows per shard; `None`: chosen for the round.
    pub(crate) shard_size: Option<u64>,
}

/// A simulation job, admitted.
pub(super) struct SimulationSpec {
    part: Part,
    config: PlanConfig,
    job: SimulationJob,
    candidate_count: usize,
    ids: Vec<usize>,
    shape: JobShape,
    /// The memory it may hold.
    bytes: u64,
}

fn invalid(message: impl std::fmt::Display) -> Status {
    Status::invalid_argument(message.to_string())
}

impl CoordinatorService {
    /// Check a simulation whole, admit it and start it; its events go out rendered by `R`.
    pub(crate) fn submit_simulation<R: Render>(
        &self,
        submission: SimulationSubmission,
        render: R,
        request: Option<RequestKey>,
        use_cache: bool,
    ) -> Result<ReceiverStream<Result<R::Event, Status>>, Status> {
        let stored = submission.stored();
        let spec = admit(submission)?;
        let admission = Admission {
            bytes: spec.bytes,
            total: spec.config.perturbations(),
            request,
            stored,
            use_cache,
        };
        self.start(render, admission, self.simulation_task(spec))
    }

    /// The task of a simulation.
    pub(super) fn simulation_task(
        &self,
        spec: SimulationSpec,
    ) -> JobTask<impl Future<Output = Result<Arc<Finished>, JobFailure>> + Send + 'static> {
        let scheduler = self.scheduler.clone();
        Box::new(move |view, journal| run(scheduler, spec, view, journal))
    }
}

impl SimulationSpec {
    /// The memory it may hold.
    pub(super) fn bytes(&self) -> u64 {
        self.bytes
    }
}

/// Check a submission whole into the job it names.
pub(super) fn admit(submission: SimulationSubmission) -> Result<SimulationSpec, Status> {
    let SimulationSubmission {
        part,
        config,
        sim,
        grasps: ids,
        backup,
        shard_size,
    } = submission;
    if config.schedule.len() != 1 {
        return Err(invalid(
            "parameters.schedule: a simulation runs in one round: give N as perturbations",
        ));
    }
    let candidates = generate_candidates(&part, &config.candidates)
        .map_err(invalid)?
        .grasps;
    let grasps = select_grasps(&candidates, &ids).map_err(invalid)?;
    check_size(ids.len(), config.perturbations()).map_err(invalid)?;
    let job = SimulationJob::new(
        &part,
        grasps,
        &config.gripper,
        config.seed,
        config.sampler,
        sim,
    )
    .map_err(invalid)?;
    let reduction = if backup {
        Reduction::Backup
    } else {
        Reduction::Sync
    };
    Ok(SimulationSpec {
        bytes: ids.len() as u64 * BYTES_PER_GRASP + PICTURE_BYTES,
        part,
        config,
        job,
        candidate_count: candidates.len(),
        ids,
        shape: JobShape::new(reduction, shard_size),
    })
}

/// Run one simulation job: the nominal part here, the perturbations through the scheduler;
/// publish progress on `view`, and end with the result or the failure.
async fn run(
    scheduler: Arc<Scheduler>,
    spec: SimulationSpec,
    view: watch::Sender<JobState>,
    journal: Arc<ShardJournal>,
) -> Result<Arc<Finished>, JobFailure> {
    let started = Instant::now();
    let max_message = scheduler.config().max_message_bytes;
    let spec = Arc::new(spec);
    let local = spec.clone();
    // The nominal part and the pictures are a few grasps' worth of work: on a blocking thread.
    let nominal = tokio::task::spawn_blocking(move || {
        let nominal: Vec<_> = (0..local.job.grasps().len())
            .map(|i| local.job.simulate_nominal(i, None))
            .collect();
        (nominal, motion_pictures(&local.job, &local.part))
    });
    let progress = progress_to(&view);
    let request = SimulationRequest {
        part: &spec.part,
        config: &spec.config,
        candidate_count: spec.candidate_count,
        grasps: &spec.ids,
        sim: spec.job.config(),
    };
    let outcome = scheduler
        .simulate(request, spec.shape, &progress, Some(journal))
        .await;
    match (outcome, nominal.await) {
        (Err(e), _) => Err(JobFailure::from_cluster(&e)),
        (_, Err(e)) => Err(JobFailure::new(
            FailureCode::Internal,
            format!("the nominal simulation failed: {e}"),
        )),
        (Ok(outcome), Ok((nominal, pictures))) => {
            let candidates: &CandidateConfig = &spec.config.candidates;
            let answered = outcome.workers_answered();
            let file = SimulationReport {
                part: &spec.part,
                job: &spec.job,
                candidates,
                seed: spec.config.seed,
                max_attempts: spec.config.sampler.max_attempts,
                perturbations: spec.config.perturbations(),
                from_plan: None,
                nominal: &nominal,
                tallies: &outcome.tallies,
                model: None,
                threads: 1,
                elapsed: started.elapsed(),
                workers: answered,
            }
            .file();
            let nominal_success: Vec<bool> = nominal.iter().map(|n| n.failure.is_none()).collect();
            serde_json::to_string_pretty(&file)
                .map_err(|e| {
                    JobFailure::new(
                        FailureCode::Internal,
                        format!("cannot format the simulation: {e}"),
                    )
                })
                .map(|simulation_json| FinishedSimulation {
                    grasps: simulated_grasps_to_wire(&spec.ids, &outcome.tallies, &nominal_success),
                    simulation_json,
                    motion: pictures,
                })
                .and_then(|finished| {
                    fits(finished.message_bytes(), max_message)
                        .map(|()| Arc::new(Finished::Simulation(finished)))
                })
        }
    }
}
