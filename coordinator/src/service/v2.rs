//! `grasp.v2.Coordinator`: requests into job specs, job views into v2 messages. Unset fields
//! take the defaults of `grasp plan` (`grasp_proto::convert::v2`); refusals carry a
//! google.rpc.BadRequest naming the field; failures end with a typed `JobError`.

use std::pin::Pin;

use grasp_core::plan::Progress;
use grasp_proto::convert::v2::{matrix_chunk, matrix_chunk_count};
use grasp_proto::v2 as wire;
use grasp_proto::v2::coordinator_server::{Coordinator, CoordinatorServer};
use prost::Message;
use tokio_stream::Stream;
use tokio_stream::wrappers::ReceiverStream;
use tonic::{Request, Response, Status};

use super::record::failure_to_wire;
use super::simulation::SimulationSubmission;
use super::stream::Render;
use super::{CoordinatorService, FailureCode, Finished, JobFailure, JobSpec, JobState, RequestKey};
use crate::store::{JobFilter, JobSummary, StoredState};

pub(super) type Server = CoordinatorServer<CoordinatorService>;

pub(super) fn server(service: CoordinatorService, max_message_bytes: usize) -> Server {
    CoordinatorServer::new(service)
        .max_decoding_message_size(max_message_bytes)
        .max_encoding_message_size(max_message_bytes)
}

/// Bytes of matrix rows per StreamMatrix message.
const MATRIX_CHUNK_BYTES: usize = 1 << 20;

/// Which text files a plan's result carries.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Files {
    result_json: bool,
    whisker_svg: bool,
}

impl Files {
    /// A simulation has no plan files to carry.
    const NONE: Files = Files {
        result_json: false,
        whisker_svg: false,
    };
    /// GetJob is the way back to a result after a lost stream: it carries both.
    const ALL: Files = Files {
        result_json: true,
        whisker_svg: true,
    };
}

/// v2's events, with the files the request asked for in a plan's result.
struct V2 {
    files: Files,
}

impl Render for V2 {
    type Event = wire::JobEvent;

    fn progress(&self, job_id: &str, progress: Progress) -> wire::JobEvent {
        event(
            job_id,
            wire::job_event::Event::Progress(progress_to_wire(progress)),
        )
    }

    fn end(&self, job_id: &str, view: &JobState) -> wire::JobEvent {
        let last = match result_to_wire(view, self.files) {
            Some(wire::job::Result::Plan(plan)) => wire::job_event::Event::Plan(plan),
            Some(wire::job::Result::Simulation(s)) => wire::job_event::Event::Simulation(s),
            None => wire::job_event::Event::Error(job_error(view.failure().as_ref())),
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

fn progress_to_wire(p: Progress) -> wire::Progress {
    wire::Progress {
        evaluated: p.evaluated,
        total: p.total,
    }
}

/// A finished job's result, with the plan files `files` asks for.
fn result_to_wire(view: &JobState, files: Files) -> Option<wire::job::Result> {
    Some(match view.result()?.as_ref() {
        Finished::Plan(plan) => wire::job::Result::Plan(wire::PlanResult {
            result_json: files.result_json.then(|| plan.result_json.clone()),
            whisker_svg: files.whisker_svg.then(|| plan.whisker_svg.clone()),
            ..plan.typed.clone()
        }),
        Finished::Simulation(simulation) => {
            let (motion_svg, motion_animated_svg) = simulation.motion.clone().unzip();
            wire::job::Result::Simulation(wire::SimulationResult {
                grasps: simulation.grasps.clone(),
                simulation_json: simulation.simulation_json.clone(),
                motion_svg,
                motion_animated_svg,
            })
        }
    })
}

/// The wire's error for an ended job without a result.
fn job_error(failure: Option<&JobFailure>) -> wire::JobError {
    match failure {
        Some(failure) => failure_to_wire(failure),
        None => failure_to_wire(&JobFailure::new(
            FailureCode::Internal,
            "the job ended without a result",
        )),
    }
}

fn state_to_wire(state: &JobState) -> wire::JobState {
    match state {
        JobState::Queued { .. } => wire::JobState::Queued,
        JobState::Running { .. } => wire::JobState::Running,
        JobState::Done { .. } => wire::JobState::Done,
        JobState::Failed { .. } => wire::JobState::Failed,
        JobState::Cancelled { .. } => wire::JobState::Cancelled,
    }
}

type EventStream = ReceiverStream<Result<wire::JobEvent, Status>>;
type ChunkStream = Pin<Box<dyn Stream<Item = Result<wire::MatrixChunk, Status>> + Send>>;

#[tonic::async_trait]
impl Coordinator for CoordinatorService {
    type SubmitPlanStream = EventStream;

    async fn submit_plan(
        &self,
        request: Request<wire::SubmitPlanRequest>,
    ) -> Result<Response<EventStream>, Status> {
        let request = request.into_inner();
        let key = RequestKey::new(
            &request.request_id,
            wire::SubmitPlanRequest {
                request_id: String::new(),
                ..request.clone()
            }
            .encode_to_vec(),
        )?;
        let spec = JobSpec::from_wire(&request, self.cluster())?;
        let render = V2 {
            files: Files {
                result_json: request.include_result_json,
                whisker_svg: request.include_whisker_svg,
            },
        };
        self.submit_plan(spec, render, key, !request.no_cache)
            .map(Response::new)
    }

    type SubmitSimulationStream = EventStream;

    async fn submit_simulation(
        &self,
        request: Request<wire::SubmitSimulationRequest>,
    ) -> Result<Response<EventStream>, Status> {
        let request = request.into_inner();
        let key = RequestKey::new(
            &request.request_id,
            wire::SubmitSimulationRequest {
                request_id: String::new(),
                ..request.clone()
            }
            .encode_to_vec(),
        )?;
        let submission = SimulationSubmission::from_wire(&request, self.cluster())?;
        self.submit_simulation(
            submission,
            V2 { files: Files::NONE },
            key,
            !request.no_cache,
        )
        .map(Response::new)
    }

    async fn get_job(
        &self,
        request: Request<wire::GetJobRequest>,
    ) -> Result<Response<wire::Job>, Status> {
        let id = request.into_inner().job_id;
        let view = self.view(&id)?;
        Ok(Response::new(wire::Job {
            job_id: id,
            state: state_to_wire(&view) as i32,
            progress: Some(progress_to_wire(view.progress())),
            result: result_to_wire(&view, Files::ALL),
            error: view.failure().map(|f| job_error(Some(&f))),
        }))
    }

    type WatchJobStream = EventStream;

    async fn watch_job(
        &self,
        request: Request<wire::GetJobRequest>,
    ) -> Result<Response<EventStream>, Status> {
        let id = request.into_inner().job_id;
        let view = self.subscribe(&id)?;
        Ok(Response::new(self.follow(
            V2 { files: Files::ALL },
            id,
            view,
        )))
    }

    type StreamMatrixStream = ChunkStream;

    async fn stream_matrix(
        &self,
        request: Request<wire::StreamMatrixRequest>,
    ) -> Result<Response<ChunkStream>, Status> {
        let id = request.into_inner().job_id;
        let view = self.view(&id)?;
        let Some(finished) = view.result().cloned() else {
            return Err(Status::failed_precondition(format!(
                "job {id:?} has no result (yet): the matrix comes with a finished plan"
            )));
        };
        let Finished::Plan(plan) = finished.as_ref() else {
            return Err(Status::failed_precondition(format!(
                "job {id:?} is a simulation: it has no success matrix"
            )));
        };
        if plan.matrix.is_none() {
            return Err(Status::failed_precondition(format!(
                "job {id:?} was submitted without keep_matrix"
            )));
        }
        // Well inside a message whatever the limit (a chunk is only framing away from one).
        let chunk_bytes = MATRIX_CHUNK_BYTES.min(self.cluster().max_message_bytes / 32);
        let chunks = chunks_of(finished, chunk_bytes);
        Ok(Response::new(Box::pin(tokio_stream::iter(chunks))))
    }

    async fn cancel_job(
        &self,
        request: Request<wire::CancelJobRequest>,
    ) -> Result<Response<wire::CancelJobResponse>, Status> {
        let cancelled = self.cancel(&request.into_inner().job_id)?;
        Ok(Response::new(wire::CancelJobResponse { cancelled }))
    }

    async fn list_jobs(
        &self,
        request: Request<wire::ListJobsRequest>,
    ) -> Result<Response<wire::ListJobsResponse>, Status> {
        let filter = filter_from_wire(&request.into_inner())?;
        let jobs = self
            .list(&filter)?
            .iter()
            .map(JobSummary::to_wire)
            .collect();
        Ok(Response::new(wire::ListJobsResponse { jobs }))
    }
}

/// A listing's filter; a state the store cannot hold (queued) is refused.
fn filter_from_wire(request: &wire::ListJobsRequest) -> Result<JobFilter, Status> {
    let bad = |field: &str, message: String| {
        grasp_proto::convert::InvalidMessage::invalid(field, message).to_status()
    };
    let state = match request.state {
        0 => None,
        state => match StoredState::from_wire(state) {
            Some(stored) if state != wire::JobState::Queued as i32 => Some(stored),
            _ => {
                return Err(bad(
                    "state",
                    format!(
                        "{state}: list by RUNNING (which includes queued), DONE, FAILED or CANCELLED"
                    ),
                ));
            }
        },
    };
    if !request.part_hash.bytes().all(|b| b.is_ascii_hexdigit()) || request.part_hash.len() > 64 {
        return Err(bad(
            "part_hash",
            "a prefix of a part's SHA-256, in hex".to_owned(),
        ));
    }
    Ok(JobFilter {
        state,
        part_hash: (!request.part_hash.is_empty()).then(|| request.part_hash.clone()),
        since_ms: request.submitted_after_ms,
        until_ms: request.submitted_before_ms,
        limit: (request.limit > 0).then_some(request.limit as usize),
    })
}

/// The matrix chunks of a finished plan, cut one at a time from the shared result (the
/// stream holds the result, not a copy of the matrix).
fn chunks_of(
    finished: std::sync::Arc<Finished>,
    chunk_bytes: usize,
) -> impl Iterator<Item = Result<wire::MatrixChunk, Status>> + Send {
    let count = match finished.as_ref() {
        Finished::Plan(plan) => plan
            .matrix
            .as_ref()
            .map_or(0, |matrix| matrix_chunk_count(matrix, chunk_bytes)),
        Finished::Simulation(_) => 0,
    };
    (0..count).filter_map(move |index| {
        let Finished::Plan(plan) = finished.as_ref() else {
            return None;
        };
        matrix_chunk(plan.matrix.as_ref()?, chunk_bytes, index).map(Ok)
    })
}
