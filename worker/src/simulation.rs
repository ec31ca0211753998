//! `SimulateShard`: the chosen grasps in physics on a shard's perturbations. The request is
//! checked whole before any work: the part and parameters, the candidate count, the grasp ids,
//! the simulation's constants, the range, and the work it asks for.

use grasp_core::candidates::generate_candidates;
use grasp_core::part::Part;
use grasp_core::plan::PlanConfig;
use grasp_proto::convert::v2::{job_from_wire, sim_config_from_wire};
use grasp_proto::v2;
use grasp_sim::batch::{SimulationJob, select_grasps};
use grasp_sim::config::SimConfig;
use tonic::Status;

use crate::{check_range, invalid_argument};

use grasp_proto::limits::MAX_SHARD_SIMULATIONS;

/// A SimulateShard request of either version, in core types.
pub(crate) struct SimulationShard {
    pub(crate) part: Part,
    pub(crate) config: PlanConfig,
    pub(crate) sim: SimConfig,
    pub(crate) candidate_count: u64,
    pub(crate) grasps: Vec<u32>,
    pub(crate) first: u64,
    pub(crate) end: u64,
}

impl SimulationShard {
    /// A v2 request: unset constants take `grasp simulate`'s defaults.
    pub(crate) fn from_v2(request: &v2::SimulateShardRequest) -> Result<SimulationShard, Status> {
        let (part, config) = job_from_wire(request.part.as_ref(), request.parameters.as_ref())
            .map_err(|e| e.to_status())?;
        let sim = sim_config_from_wire(request.config.as_ref()).map_err(|e| e.to_status())?;
        Ok(SimulationShard {
            part,
            config,
            sim,
            candidate_count: request.candidate_count,
            grasps: request.grasps.clone(),
            first: request.first_index,
            end: request.end_index,
        })
    }
}

/// Validate a request into the simulation job it names.
pub(crate) fn prepare(request: SimulationShard) -> Result<SimulationJob, Status> {
    let SimulationShard {
        part,
        config,
        sim: sim_config,
        ..
    } = &request;
    let candidates = generate_candidates(part, &config.candidates)
        .map_err(invalid_argument)?
        .grasps;
    let g = candidates.len();
    if request.candidate_count != g as u64 {
        return Err(invalid_argument(format!(
            "candidate_count is {}, but the part and parameters give {g} candidates",
            request.candidate_count
        )));
    }
    let ids: Vec<usize> = request.grasps.iter().map(|&id| id as usize).collect();
    let grasps = select_grasps(&candidates, &ids).map_err(invalid_argument)?;
    let (first, end) = (request.first, request.end);
    check_range(first, end, config.perturbations())?;
    let simulations = (end - first).saturating_mul(grasps.len() as u64);
    if simulations > MAX_SHARD_SIMULATIONS {
        return Err(invalid_argument(format!(
            "end_index {end}: {} grasps on {} perturbations is more than {MAX_SHARD_SIMULATIONS} simulations per shard; use smaller shards",
            grasps.len(),
            end - first
        )));
    }
    SimulationJob::new(
        part,
        grasps,
        &config.gripper,
        config.seed,
        config.sampler,
        *sim_config,
    )
    .map_err(invalid_argument)
}
