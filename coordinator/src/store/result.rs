//! A stored job's ending, read back into the v2 messages it was written as: what `grasp jobs
//! show|export` and a restarted coordinator's GetJob give.

use grasp_core::plan::SuccessMatrix;
use grasp_proto::convert::v2::MatrixAssembly;
use grasp_proto::v2 as wire;
use prost::Message;

use super::{JobKind, JobRecord, StoreError, StoredState};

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
