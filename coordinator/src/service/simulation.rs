//! `SubmitSimulation`: a simulation job (the chosen grasps in physics, on the nominal part and
//! on perturbations `[0, N)`) through the shared scheduler, ending with `simulation.json` (and
//! the motion pictures of a single grasp), exactly as `grasp simulate --workers` writes them.
//! Checked whole before any work, like a planning job.

use std::sync::Arc;
use std::time::Instant;

use grasp_core::candidates::{CandidateConfig, generate_candidates};
use grasp_core::part::Part;
use grasp_core::plan::{PlanConfig, Reduction};
use grasp_proto::convert::{job_from_wire, sim_config_from_wire};
use grasp_proto::v1;
use grasp_sim::batch::{SimulationJob, check_size, select_grasps};
use tokio::sync::watch;
use tonic::Status;

use super::admission::{JobView, MAX_SHARD_ROWS};
use super::{fits, progress_to, publish_end};
use crate::render::motion::motion_pictures;
use crate::report::simulation::SimulationReport;
use crate::scheduler::{ClusterConfig, JobShape, Scheduler, SimulationRequest};

/// Bytes a simulation job may hold per grasp (its tally and its entry in the file), and for
/// the motion pictures of a single grasp.
const BYTES_PER_GRASP: u64 = 2048;
const PICTURE_BYTES: u64 = 4 << 20;

/// A simulation job, admitted.
pub(super) struct SimulationSpec {
    part: Part,
    config: PlanConfig,
    job: SimulationJob,
    candidate_count: usize,
    ids: Vec<usize>,
    shape: JobShape,
    /// The memory it may hold.
    pub(super) bytes: u64,
}

impl SimulationSpec {
    pub(super) fn perturbations(&self) -> u64 {
        self.config.perturbations()
    }
}

fn invalid(message: impl std::fmt::Display) -> Status {
    Status::invalid_argument(message.to_string())
}

/// Check a request whole into the job it names.
pub(super) fn admit(
    request: &v1::SubmitSimulationRequest,
    cluster: &ClusterConfig,
) -> Result<SimulationSpec, Status> {
    let (part, config) =
        job_from_wire(request.part.as_ref(), request.parameters.as_ref()).map_err(invalid)?;
    if config.schedule.len() != 1 {
        return Err(invalid(
            "parameters.schedule: a simulation runs in one round: give N as a one-round schedule",
        ));
    }
    let sim = sim_config_from_wire(
        request
            .config
            .as_ref()
            .ok_or_else(|| invalid("config: missing: the simulation's constants are required"))?,
    )
    .map_err(invalid)?;
    let candidates = generate_candidates(&part, &config.candidates)
        .map_err(invalid)?
        .grasps;
    let ids: Vec<usize> = request.grasps.iter().map(|&id| id as usize).collect();
    let grasps = select_grasps(&candidates, &ids).map_err(invalid)?;
    check_size(ids.len(), config.perturbations()).map_err(invalid)?;
    let shard_size = match request.shard_size {
        0 => cluster.shard_size,
        size if size > MAX_SHARD_ROWS => {
            return Err(invalid(format!(
                "shard_size {size}: at most {MAX_SHARD_ROWS} perturbations per shard"
            )));
        }
        size => size,
    };
    let job = SimulationJob::new(
        &part,
        grasps,
        &config.gripper,
        config.seed,
        config.sampler,
        sim,
    )
    .map_err(invalid)?;
    let reduction = if request.backup {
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
        shape: JobShape {
            reduction,
            shard_size,
        },
    })
}

/// Run one simulation job: the nominal part here, the perturbations through the scheduler;
/// publish progress and then the end on `view`.
pub(super) async fn run(
    scheduler: Arc<Scheduler>,
    spec: SimulationSpec,
    view: watch::Sender<JobView>,
) {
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
    let outcome = scheduler.simulate(request, spec.shape, &progress).await;
    let ended = match (outcome, nominal.await) {
        (Err(e), _) => Err(e.to_string()),
        (_, Err(e)) => Err(format!("the nominal simulation failed: {e}")),
        (Ok(outcome), Ok((nominal, pictures))) => {
            let candidates: &CandidateConfig = &spec.config.candidates;
            let answered = outcome.workers.iter().filter(|w| w.shards > 0).count() as u64;
            let file = SimulationReport {
                part: &spec.part,
                job: &spec.job,
                candidates,
                gripper: &spec.config.gripper,
                seed: spec.config.seed,
                max_attempts: spec.config.sampler.max_attempts,
                perturbations: spec.perturbations(),
                from_plan: None,
                nominal: &nominal,
                tallies: &outcome.tallies,
                model: None,
                threads: 1,
                elapsed: started.elapsed(),
                workers: answered,
            }
            .file();
            serde_json::to_string_pretty(&file)
                .map_err(|e| format!("cannot format the simulation: {e}"))
                .map(|json| {
                    let (motion_svg, motion_animated_svg) = pictures.unwrap_or_default();
                    v1::JobResult {
                        result_json: json,
                        motion_svg,
                        motion_animated_svg,
                        ..v1::JobResult::default()
                    }
                })
                .and_then(|result| fits(&result, max_message).map(|()| Arc::new(result)))
        }
    };
    publish_end(&view, ended);
}
