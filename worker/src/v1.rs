//! `grasp.v1.Worker`, kept for existing callers: its requests convert to the same
//! [`ShardRequest`] / [`SimulationShard`] as v2's and run on the same pool and slots; the
//! answers are v2's, [`transcode`]d (one message on the wire in both versions).

use grasp_proto::convert::transcode;
use grasp_proto::convert::v1::{job_from_wire, sim_config_from_wire};
use grasp_proto::v1;
use grasp_proto::v1::worker_server::{Worker, WorkerServer};
use tonic::{Request, Response, Status};

use crate::simulation::SimulationShard;
use crate::{ShardRequest, WorkerService, invalid_argument};

/// The v1 service over the shared worker.
pub(crate) struct V1Worker(WorkerService);

pub(crate) type Server = WorkerServer<V1Worker>;

pub(crate) fn server(service: WorkerService, max_message_bytes: usize) -> Server {
    WorkerServer::new(V1Worker(service))
        .max_decoding_message_size(max_message_bytes)
        .max_encoding_message_size(max_message_bytes)
}

fn shard_request(request: &v1::EvaluateShardRequest) -> Result<ShardRequest, Status> {
    let (part, config) = job_from_wire(request.part.as_ref(), request.parameters.as_ref())
        .map_err(invalid_argument)?;
    Ok(ShardRequest {
        part,
        config,
        candidate_count: request.candidate_count,
        active: request.active.clone(),
        first: request.first_index,
        end: request.end_index,
    })
}

fn simulation_shard(request: &v1::SimulateShardRequest) -> Result<SimulationShard, Status> {
    let (part, mut config) = job_from_wire(request.part.as_ref(), request.parameters.as_ref())
        .map_err(invalid_argument)?;
    // v1 has no "unset" for numbers: the constants are required.
    let sim = sim_config_from_wire(
        request.config.as_ref().ok_or_else(|| {
            invalid_argument("config: missing: the simulation's constants are required")
        })?,
        &mut config.gripper,
    )
    .map_err(invalid_argument)?;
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

#[tonic::async_trait]
impl Worker for V1Worker {
    async fn evaluate_shard(
        &self,
        request: Request<v1::EvaluateShardRequest>,
    ) -> Result<Response<v1::EvaluateShardResponse>, Status> {
        let answer = self.0.evaluate(shard_request(request.get_ref())).await?;
        Ok(Response::new(transcode(&answer)))
    }

    async fn simulate_shard(
        &self,
        request: Request<v1::SimulateShardRequest>,
    ) -> Result<Response<v1::SimulateShardResponse>, Status> {
        let answer = self.0.simulate(simulation_shard(request.get_ref())).await?;
        Ok(Response::new(transcode(&answer)))
    }
}
