//! A stored job in the v2 messages: its ending read back as it was written (what `grasp jobs
//! show|export` and a restarted coordinator's GetJob give), and its listing line as ListJobs
//! sends it.

use grasp_core::plan::SuccessMatrix;
use grasp_proto::convert::v2::MatrixAssembly;
use grasp_proto::v2 as wire;
use prost::Message;

use super::{JobKind, JobRecord, JobSummary, StoreError, StoredState};

/// A finished job's result, with every file it carries.
#[derive(Debug, Clone)]
pub enum StoredResult {
    /// A plan: the typed result with `result_json` and `whisker_svg` set, and the matrix when
    /// the job kept it.
    Plan {
        result: Box<wire::PlanResult>,
        matrix: Option<SuccessMatrix>,
    },
    Simulation(Box<wire::SimulationResult>),
}

impl JobRecord {
    fn damaged(&self, what: &str, error: impl std::fmt::Display) -> StoreError {
        StoreError::Read(format!(
            "job {}: its stored {what} is damaged: {error}",
            self.summary.id
        ))
    }

    /// The result of a finished job (`None` unless it is done).
    pub fn stored_result(&self) -> Result<Option<StoredResult>, StoreError> {
        if self.summary.state != StoredState::Done {
            return Ok(None);
        }
        let bytes = self.result.as_deref().unwrap_or_default();
        Ok(Some(match self.summary.kind {
            JobKind::Plan => {
                let result =
                    wire::PlanResult::decode(bytes).map_err(|e| self.damaged("result", e))?;
                let matrix = match &self.matrix {
                    None => None,
                    Some(bytes) => {
                        let chunk = wire::MatrixChunk::decode(bytes.as_slice())
                            .map_err(|e| self.damaged("matrix", e))?;
                        let mut assembly = MatrixAssembly::default();
                        assembly
                            .push(chunk)
                            .map_err(|e| self.damaged("matrix", e))?;
                        Some(assembly.finish().map_err(|e| self.damaged("matrix", e))?)
                    }
                };
                StoredResult::Plan {
                    result: Box::new(result),
                    matrix,
                }
            }
            JobKind::Simulation => StoredResult::Simulation(Box::new(
                wire::SimulationResult::decode(bytes).map_err(|e| self.damaged("result", e))?,
            )),
        }))
    }

    /// Why a failed or cancelled job has no result (`None` for any other).
    pub fn stored_error(&self) -> Result<Option<wire::JobError>, StoreError> {
        match self.summary.state {
            StoredState::Failed | StoredState::Cancelled => {
                let bytes = self.error.as_deref().unwrap_or_default();
                wire::JobError::decode(bytes)
                    .map(Some)
                    .map_err(|e| self.damaged("error", e))
            }
            StoredState::Running | StoredState::Done => Ok(None),
        }
    }
}

impl StoredState {
    /// The v2 API's name of the state.
    pub fn to_wire(self) -> wire::JobState {
        match self {
            StoredState::Running => wire::JobState::Running,
            StoredState::Done => wire::JobState::Done,
            StoredState::Failed => wire::JobState::Failed,
            StoredState::Cancelled => wire::JobState::Cancelled,
        }
    }

    /// The state a v2 `JobState` names (queued is running, for the store); `None` for one it
    /// does not.
    pub fn from_wire(state: i32) -> Option<StoredState> {
        match wire::JobState::try_from(state).ok()? {
            wire::JobState::Queued | wire::JobState::Running => Some(StoredState::Running),
            wire::JobState::Done => Some(StoredState::Done),
            wire::JobState::Failed => Some(StoredState::Failed),
            wire::JobState::Cancelled => Some(StoredState::Cancelled),
            wire::JobState::Unspecified => None,
        }
    }
}

impl JobSummary {
    /// The listing's line as ListJobs sends it.
    pub fn to_wire(&self) -> wire::JobSummary {
        wire::JobSummary {
            job_id: self.id.clone(),
            kind: self.kind.name().to_owned(),
            state: self.state.to_wire() as i32,
            part_name: self.part_name.clone(),
            part_hash: self.part_hash.clone(),
            submitted_ms: self.submitted_ms,
            ended_ms: self.ended_ms,
            progress: Some(wire::Progress {
                evaluated: self.evaluated,
                total: self.total,
            }),
        }
    }

    /// A line ListJobs sent; `None` with a kind or state this version does not know.
    pub fn from_wire(job: &wire::JobSummary) -> Option<JobSummary> {
        let progress = job.progress.unwrap_or_default();
        Some(JobSummary {
            id: job.job_id.clone(),
            kind: JobKind::parse(&job.kind)?,
            state: StoredState::from_wire(job.state)?,
            part_name: job.part_name.clone(),
            part_hash: job.part_hash.clone(),
            submitted_ms: job.submitted_ms,
            ended_ms: job.ended_ms,
            evaluated: progress.evaluated,
            total: progress.total,
        })
    }
}
