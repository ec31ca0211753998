//! `grasp.v1.Coordinator`, kept for existing clients (README, "API versions"): the same jobs
//! as v2, submitted with v1's required fields and rendered as v1's messages (result.json and
//! the SVG as strings, the matrix file inline, errors as text).

use grasp_core::plan::Progress;
use grasp_proto::convert::v1::{job_from_wire, reduction_from_wire, sim_config_from_wire};
use grasp_proto::v1 as wire;
use grasp_proto::v1::coordinator_server::{Coordinator, CoordinatorServer};
use tokio_stream::wrappers::ReceiverStream;
use tonic::{Request, Response, Status};

use super::simulation::SimulationSubmission;
use super::stream::Render;
use super::{CoordinatorService, Finished, JobSpec, JobState, shard_size};
use crate::report::matrix_bytes;
use crate::scheduler::JobShape;

/// The v1 service over the shared job table.
pub(super) struct V1Coordinator(CoordinatorService);

pub(super) type Server = CoordinatorServer<V1Coordinator>;

pub(super) fn server(service: CoordinatorService, max_message_bytes: usize) -> Server {
    CoordinatorServer::new(V1Coordinator(service))
        .max_decoding_message_size(max_message_bytes)
        .max_encoding_message_size(max_message_bytes)
}

fn invalid(message: impl std::fmt::Display) -> Status {
    Status::invalid_argument(message.to_string())
}

struct V1;

impl Render for V1 {
    type Event = wire::JobEvent;

    fn progress(&self, job_id: &str, progress: Progress) -> wire::JobEvent {
        event(
            job_id,
            wire::job_event::Event::Progress(progress_to_wire(progress)),
        )
    }

    fn end(&self, job_id: &str, view: &JobState) -> wire::JobEvent {
        let last = match result_to_wire(view) {
            Some(result) => wire::job_event::Event::Result(result),
            None => wire::job_event::Event::Error(error_text(view)),
        };
        event(job_id, last)
    }
}

fn event(job_id: &str, event: wire::job_event::Event) -> wire::JobEvent {
    wire::JobEvent {
        job_id: job_id.to_owned(),
        event: Some(event),
    }
}

fn progress_to_wire(p: Progress) -> wire::JobProgress {
    wire::JobProgress {
        evaluated: p.evaluated,
        total: p.total,
    }
}

fn error_text(view: &JobState) -> String {
    view.failure().map(|f| f.message).unwrap_or_default()
}

fn result_to_wire(view: &JobState) -> Option<wire::JobResult> {
    Some(match view.result()?.as_ref() {
        Finished::Plan(plan) => wire::JobResult {
            result_json: plan.result_json.clone(),
            whisker_svg: plan.whisker_svg.clone(),
            matrix: plan.matrix.as_ref().map(matrix_bytes).unwrap_or_default(),
            ..wire::JobResult::default()
        },
        Finished::Simulation(simulation) => {
            let (motion_svg, motion_animated_svg) = simulation.motion.clone().unwrap_or_default();
            wire::JobResult {
                result_json: simulation.simulation_json.clone(),
                motion_svg,
                motion_animated_svg,
                ..wire::JobResult::default()
            }
        }
    })
}

type EventStream = ReceiverStream<Result<wire::JobEvent, Status>>;

#[tonic::async_trait]
impl Coordinator for V1Coordinator {
    type SubmitJobStream = EventStream;

    async fn submit_job(
        &self,
        request: Request<wire::SubmitJobRequest>,
    ) -> Result<Response<EventStream>, Status> {
        let request = request.into_inner();
        let (part, config) =
            job_from_wire(request.part.as_ref(), request.parameters.as_ref()).map_err(invalid)?;
        let reduction = reduction_from_wire(&request, &config).map_err(invalid)?;
        let spec = JobSpec {
            part,
            config,
            shape: JobShape::new(
                reduction,
                shard_size(Some(request.shard_size), self.0.cluster())?,
            ),
            keep_matrix: request.matrix,
            matrix_in_result: request.matrix,
        };
        // v1 has no request ids.
        self.0.submit_plan(spec, V1, None, true).map(Response::new)
    }

    type SubmitSimulationStream = EventStream;

    async fn submit_simulation(
        &self,
        request: Request<wire::SubmitSimulationRequest>,
    ) -> Result<Response<EventStream>, Status> {
        let request = request.into_inner();
        let (part, mut config) =
            job_from_wire(request.part.as_ref(), request.parameters.as_ref()).map_err(invalid)?;
        let sim = sim_config_from_wire(
            request.config.as_ref().ok_or_else(|| {
                invalid("config: missing: the simulation's constants are required")
            })?,
            &mut config.gripper,
        )
        .map_err(invalid)?;
        let submission = SimulationSubmission {
            part,
            config,
            sim,
            grasps: request.grasps.iter().map(|&id| id as usize).collect(),
            backup: request.backup,
            shard_size: shard_size(Some(request.shard_size), self.0.cluster())?,
        };
        // v1 has no request ids.
        self.0
            .submit_simulation(submission, V1, None, true)
            .map(Response::new)
    }

    async fn get_job(
        &self,
        request: Request<wire::GetJobRequest>,
    ) -> Result<Response<wire::JobStatus>, Status> {
        let id = request.into_inner().job_id;
        let view = self.0.view(&id)?;
        Ok(Response::new(wire::JobStatus {
            job_id: id,
            // v1 has no queued state: a queued job is running there.
            state: match view {
                JobState::Queued { .. } | JobState::Running { .. } => wire::JobState::Running,
                JobState::Done { .. } => wire::JobState::Done,
                JobState::Failed { .. } => wire::JobState::Failed,
                JobState::Cancelled { .. } => wire::JobState::Cancelled,
            } as i32,
            progress: Some(progress_to_wire(view.progress())),
            result: result_to_wire(&view),
            error: error_text(&view),
        }))
    }

    async fn cancel_job(
        &self,
        request: Request<wire::CancelJobRequest>,
    ) -> Result<Response<wire::CancelJobResponse>, Status> {
        let cancelled = self.0.cancel(&request.into_inner().job_id)?;
        Ok(Response::new(wire::CancelJobResponse { cancelled }))
    }
}
