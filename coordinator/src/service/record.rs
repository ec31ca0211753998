//! What the job store keeps of a job, and how it comes back: the resolved request as one
//! canonical v2 submit message (whichever API version submitted it), the result-cache key, and
//! the ending (the result with its files, or the error).
//!
//! The cache key is a SHA-256 over the canonical request (the part as the job runs it, every
//! effective parameter, the seed, the mode and shard size), the model's and the physics'
//! versions, the result formats' versions and this program's version: the same key means the
//! same result, and a new model version means a new key.

use std::sync::Arc;

use grasp_core::part::Part;
use grasp_core::plan::Progress;
use grasp_proto::convert::v2::{
    job_from_wire, matrix_chunk, parameters_to_wire, part_to_wire, reduction_from_wire,
    reduction_to_wire, sim_config_from_wire, sim_config_to_wire,
};
use grasp_proto::v2 as wire;
use prost::Message;
use sha2::{Digest, Sha256};
use tonic::Status;

use super::simulation::SimulationSubmission;
use super::{
    FailureCode, Finished, FinishedPlan, FinishedSimulation, JobFailure, JobSpec, JobState,
    shard_size,
};
use crate::scheduler::{ClusterConfig, JobShape};
use crate::store::{Ending, JobKind, JobRecord, StoreError, StoredResult, StoredState};

/// What the store keeps of a job besides its progress and ending.
#[derive(Debug, Clone)]
pub(crate) struct Stored {
    pub(crate) kind: JobKind,
    pub(crate) spec: Vec<u8>,
    pub(crate) matrix_in_result: bool,
    pub(crate) cache_key: String,
    pub(crate) part_hash: String,
    pub(crate) part_name: String,
}

impl Stored {
    fn new(kind: JobKind, spec: Vec<u8>, matrix_in_result: bool, part: &Part) -> Stored {
        let mut hasher = Sha256::new();
        for field in [
            b"grasp-job-cache/1".as_slice(),
            kind.name().as_bytes(),
            &grasp_core::MODEL_VERSION.to_le_bytes(),
            &grasp_sim::PHYSICS_VERSION.to_le_bytes(),
            &crate::report::RESULT_FORMAT_VERSION.to_le_bytes(),
            &crate::report::simulation::SIMULATION_VERSION.to_le_bytes(),
            env!("CARGO_PKG_VERSION").as_bytes(),
            &[u8::from(matrix_in_result)],
            &spec,
        ] {
            // Each field with its length: no two different field lists hash alike.
            hasher.update((field.len() as u64).to_le_bytes());
            hasher.update(field);
        }
        Stored {
            kind,
            cache_key: hex(&hasher.finalize()),
            part_hash: part_hash(part),
            part_name: part.name().to_owned(),
            spec,
            matrix_in_result,
        }
    }
}

/// SHA-256 (hex) of a part as jobs run it: what `grasp jobs list --part` filters by.
pub fn part_hash(part: &Part) -> String {
    hex(&Sha256::digest(part_to_wire(part).encode_to_vec()))
}

fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

impl JobSpec {
    /// The plan from a v2 request, with the coordinator's shard size where it gives none.
    pub(crate) fn from_wire(
        request: &wire::SubmitPlanRequest,
        cluster: &ClusterConfig,
    ) -> Result<JobSpec, Status> {
        let (part, config) = job_from_wire(request.part.as_ref(), request.parameters.as_ref())
            .map_err(|e| e.to_status())?;
        let reduction = reduction_from_wire(request.mode, request.first_shards, &config)
            .map_err(|e| e.to_status())?;
        Ok(JobSpec {
            part,
            config,
            shape: JobShape::new(reduction, shard_size(request.shard_size, cluster)?),
            keep_matrix: request.keep_matrix,
            matrix_in_result: false,
        })
    }

    /// The plan as the store keeps it: everything that makes its result, resolved.
    pub(crate) fn stored(&self) -> Stored {
        let (mode, first_shards) = reduction_to_wire(self.shape.reduction);
        let request = wire::SubmitPlanRequest {
            part: Some(part_to_wire(&self.part)),
            parameters: Some(parameters_to_wire(&self.config)),
            mode: mode as i32,
            first_shards,
            shard_size: self.shape.shard_size,
            keep_matrix: self.keep_matrix,
            ..wire::SubmitPlanRequest::default()
        };
        Stored::new(
            JobKind::Plan,
            request.encode_to_vec(),
            self.matrix_in_result,
            &self.part,
        )
    }
}

impl SimulationSubmission {
    /// The simulation from a v2 request, with the coordinator's shard size where it gives none.
    pub(crate) fn from_wire(
        request: &wire::SubmitSimulationRequest,
        cluster: &ClusterConfig,
    ) -> Result<SimulationSubmission, Status> {
        let (part, config) = job_from_wire(request.part.as_ref(), request.parameters.as_ref())
            .map_err(|e| e.to_status())?;
        Ok(SimulationSubmission {
            part,
            config,
            sim: sim_config_from_wire(request.config.as_ref()).map_err(|e| e.to_status())?,
            grasps: request.grasps.iter().map(|&id| id as usize).collect(),
            backup: request.backup,
            shard_size: shard_size(request.shard_size, cluster)?,
        })
    }

    /// The simulation as the store keeps it.
    pub(crate) fn stored(&self) -> Stored {
        let request = wire::SubmitSimulationRequest {
            part: Some(part_to_wire(&self.part)),
            parameters: Some(parameters_to_wire(&self.config)),
            grasps: self.grasps.iter().map(|&g| g as u32).collect(),
            config: Some(sim_config_to_wire(&self.sim)),
            backup: self.backup,
            shard_size: self.shard_size,
            ..wire::SubmitSimulationRequest::default()
        };
        Stored::new(
            JobKind::Simulation,
            request.encode_to_vec(),
            false,
            &self.part,
        )
    }
}

/// A stored job's request, back in core types.
pub(crate) enum Resumable {
    Plan(JobSpec),
    Simulation(SimulationSubmission),
}

impl Resumable {
    pub(crate) fn from_record(
        record: &JobRecord,
        cluster: &ClusterConfig,
    ) -> Result<Resumable, String> {
        let damaged = |e: &dyn std::fmt::Display| format!("its stored request is damaged: {e}");
        match record.summary.kind {
            JobKind::Plan => {
                let request = wire::SubmitPlanRequest::decode(record.spec.as_slice())
                    .map_err(|e| damaged(&e))?;
                let mut spec =
                    JobSpec::from_wire(&request, cluster).map_err(|e| damaged(&e.message()))?;
                spec.matrix_in_result = record.matrix_in_result;
                Ok(Resumable::Plan(spec))
            }
            JobKind::Simulation => {
                let request = wire::SubmitSimulationRequest::decode(record.spec.as_slice())
                    .map_err(|e| damaged(&e))?;
                SimulationSubmission::from_wire(&request, cluster)
                    .map(Resumable::Simulation)
                    .map_err(|e| damaged(&e.message()))
            }
        }
    }
}

/// How a job ended, as the store keeps it.
pub(crate) fn ending(ended: &Result<Arc<Finished>, JobFailure>) -> Ending {
    match ended {
        Err(failure) if failure.code == FailureCode::Cancelled => Ending::Cancelled {
            error: failure_to_wire(failure).encode_to_vec(),
        },
        Err(failure) => Ending::Failed {
            error: failure_to_wire(failure).encode_to_vec(),
        },
        Ok(finished) => match finished.as_ref() {
            Finished::Plan(plan) => Ending::Done {
                result: wire::PlanResult {
                    result_json: Some(plan.result_json.clone()),
                    whisker_svg: Some(plan.whisker_svg.clone()),
                    ..plan.typed.clone()
                }
                .encode_to_vec(),
                matrix: plan.matrix.as_ref().and_then(|matrix| {
                    let whole = matrix.bits.as_bytes().len().max(1);
                    matrix_chunk(matrix, whole, 0).map(|chunk| chunk.encode_to_vec())
                }),
            },
            Finished::Simulation(simulation) => {
                let (motion_svg, motion_animated_svg) = simulation.motion.clone().unzip();
                Ending::Done {
                    result: wire::SimulationResult {
                        grasps: simulation.grasps.clone(),
                        simulation_json: simulation.simulation_json.clone(),
                        motion_svg,
                        motion_animated_svg,
                    }
                    .encode_to_vec(),
                    matrix: None,
                }
            }
        },
    }
}

/// An ended job's state from its record; `None` for one still running.
pub(crate) fn ended_state(record: &JobRecord) -> Result<Option<JobState>, StoreError> {
    let summary = &record.summary;
    let progress = Progress {
        evaluated: summary.evaluated,
        total: summary.total,
    };
    let failure = || -> Result<JobFailure, StoreError> {
        Ok(failure_from_wire(
            &record.stored_error()?.unwrap_or_default(),
        ))
    };
    Ok(Some(match summary.state {
        StoredState::Running => return Ok(None),
        StoredState::Cancelled => JobState::Cancelled { progress },
        StoredState::Failed => JobState::Failed {
            error: failure()?,
            progress,
        },
        StoredState::Done => {
            let finished = match record.stored_result()? {
                Some(StoredResult::Plan { mut result, matrix }) => {
                    Finished::Plan(Box::new(FinishedPlan {
                        result_json: result.result_json.take().unwrap_or_default(),
                        whisker_svg: result.whisker_svg.take().unwrap_or_default(),
                        typed: *result,
                        matrix,
                    }))
                }
                Some(StoredResult::Simulation(result)) => {
                    Finished::Simulation(FinishedSimulation {
                        grasps: result.grasps,
                        simulation_json: result.simulation_json,
                        motion: result.motion_svg.zip(result.motion_animated_svg),
                    })
                }
                None => {
                    return Err(StoreError::Read(format!(
                        "job {} is done without a result",
                        summary.id
                    )));
                }
            };
            JobState::Done {
                result: Arc::new(finished),
                progress,
            }
        }
    }))
}

/// The wire's error for a job's failure.
pub(crate) fn failure_to_wire(failure: &JobFailure) -> wire::JobError {
    wire::JobError {
        code: match failure.code {
            FailureCode::Cancelled => wire::ErrorCode::Cancelled,
            FailureCode::NoWorkers => wire::ErrorCode::NoWorkers,
            FailureCode::ShardsFailed => wire::ErrorCode::ShardsFailed,
            FailureCode::ResultTooLarge => wire::ErrorCode::ResultTooLarge,
            FailureCode::Internal => wire::ErrorCode::Internal,
            FailureCode::Store => wire::ErrorCode::Store,
        } as i32,
        message: failure.message.clone(),
        shards: failure
            .shards
            .iter()
            .map(|&(first_index, end_index)| wire::IndexRange {
                first_index,
                end_index,
            })
            .collect(),
        unlisted_shards: failure.unlisted_shards,
    }
}

fn failure_from_wire(error: &wire::JobError) -> JobFailure {
    let code = match wire::ErrorCode::try_from(error.code) {
        Ok(wire::ErrorCode::Cancelled) => FailureCode::Cancelled,
        Ok(wire::ErrorCode::NoWorkers) => FailureCode::NoWorkers,
        Ok(wire::ErrorCode::ShardsFailed) => FailureCode::ShardsFailed,
        Ok(wire::ErrorCode::ResultTooLarge) => FailureCode::ResultTooLarge,
        Ok(wire::ErrorCode::Store) => FailureCode::Store,
        Ok(wire::ErrorCode::Internal | wire::ErrorCode::Unspecified) | Err(_) => {
            FailureCode::Internal
        }
    };
    JobFailure {
        code,
        message: error.message.clone(),
        shards: error
            .shards
            .iter()
            .map(|r| (r.first_index, r.end_index))
            .collect(),
        unlisted_shards: error.unlisted_shards,
    }
}
