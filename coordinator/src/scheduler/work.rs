//! What a job's shards compute: the model's evaluation ([`PlanWork`]), the physics
//! ([`SimulationWork`]) or one grasp's Q at several tolerances ([`ToleranceWork`]). The round state machine and the dispatch loops are the same for both;
//! a work says how one shard is asked of a worker, how its answer is checked before it counts,
//! and how answers fold into the job.

use std::future::Future;

use prost::Message;
use std::time::Duration;

use grasp_core::plan::SuccessRate;
use grasp_core::plan::{Planner, Reduction, ShardResult};
use grasp_proto::convert::v2::{
    shard_from_wire, shard_to_wire, simulation_shard_from_wire, simulation_shard_to_wire,
    tolerance_shard_from_wire, tolerance_shard_to_wire,
};
use grasp_proto::v2;
use grasp_sim::batch::{GraspTally, SimulationShard, merge_tallies};
use grasp_sim::plan::PhysicsPlanner;

use super::pool::{PooledWorker, describe};
use super::round::{Foldable, ShardFailure};
use crate::metrics::CoordinatorMetrics;
use prometheus_client::metrics::counter::Counter;

/// One kind of shard.
pub trait ShardWork: Send + Sync + 'static {
    /// One shard's answer, checked against the shard.
    type Answer: Send + std::fmt::Debug + 'static;
    /// What the answers fold into.
    type Fold: Send + std::fmt::Debug + 'static;

    /// Grasps per answer (for the bytes a round's window may hold).
    fn grasps(&self) -> usize;

    /// What one row of a shard costs a worker, in evaluation units (for a chosen shard size).
    fn row_units(&self) -> u64;

    /// The counter of the work a counted answer did (evaluations or simulations).
    fn counted_in<'m>(&self, metrics: &'m CoordinatorMetrics) -> &'m Counter;

    /// Ask `worker` for the perturbations of `shard`.
    fn call(
        &self,
        worker: &PooledWorker,
        shard: &ShardCall<'_>,
    ) -> impl Future<Output = Result<Self::Answer, ShardFailure>> + Send;

    /// The answer as the job store keeps it (the worker's own message).
    fn encode(&self, answer: &Self::Answer) -> Vec<u8>;

    /// A stored answer to `[first, end)`, checked as a worker's would be.
    fn decode(&self, bytes: &[u8], first: u64, end: u64) -> Result<Self::Answer, ShardFailure>;

    /// Fold one finished shard: in index order in synchronous and backup rounds, as they
    /// finish in asynchronous ones. An error is a bug (answers are checked first).
    fn fold(
        &self,
        into: &mut Self::Fold,
        shard: Foldable<Self::Answer>,
        reduction: Reduction,
    ) -> Result<(), String>;
}

/// The vertices of a request's part (what a row's draw costs).
fn vertex_count(part: Option<&v2::Part>) -> usize {
    part.map_or(0, |part| part.vertices.len())
}

/// A call's outcome as the round counts it: the answer, or why it failed.
async fn answer_within<R>(
    deadline: Duration,
    call: impl Future<Output = Result<tonic::Response<R>, tonic::Status>>,
) -> Result<R, ShardFailure> {
    match tokio::time::timeout(deadline + Duration::from_secs(1), call).await {
        Err(_) => Err(ShardFailure::Deadline),
        Ok(Err(status)) if status.code() == tonic::Code::DeadlineExceeded => {
            Err(ShardFailure::Deadline)
        }
        Ok(Err(status)) => Err(ShardFailure::Status {
            code: status.code(),
            message: describe(&status),
        }),
        Ok(Ok(response)) => Ok(response.into_inner()),
    }
}

/// One call for one shard: its range, how long the worker has, and (for the worker's logs)
/// the job and the attempt.
#[derive(Debug, Clone, Copy)]
pub struct ShardCall<'a> {
    pub first: u64,
    pub end: u64,
    pub deadline: Duration,
    pub job: &'a str,
    pub attempt: u32,
}

impl ShardCall<'_> {
    /// The request carrying `message`, with the deadline and the call's tags.
    fn request<T>(&self, message: T) -> tonic::Request<T> {
        let mut request = tonic::Request::new(message);
        request.set_timeout(self.deadline);
        grasp_proto::observe::tag_call(&mut request, self.job, self.first, self.attempt);
        request
    }
}

/// One round of a planning job: the active grasps on a range of perturbations.
#[derive(Debug, Clone)]
pub struct PlanWork {
    /// Every request of the round, but for its index range.
    pub template: v2::EvaluateShardRequest,
}

/// A planning job's fold: the planner, and (asynchronous rounds) each used shard's runtime
/// and success rate.
#[derive(Debug)]
pub struct PlanFold {
    pub planner: Planner,
    pub samples: Vec<(f64, f64)>,
}

impl ShardWork for PlanWork {
    type Answer = ShardResult;
    type Fold = PlanFold;

    fn grasps(&self) -> usize {
        self.template.active.len()
    }

    fn row_units(&self) -> u64 {
        let vertices = vertex_count(self.template.part.as_ref());
        grasp_proto::limits::plan_row_units(self.template.active.len(), vertices)
    }

    fn counted_in<'m>(&self, metrics: &'m CoordinatorMetrics) -> &'m Counter {
        &metrics.evaluations
    }

    async fn call(
        &self,
        worker: &PooledWorker,
        shard: &ShardCall<'_>,
    ) -> Result<ShardResult, ShardFailure> {
        let request = v2::EvaluateShardRequest {
            first_index: shard.first,
            end_index: shard.end,
            ..self.template.clone()
        };
        let mut client = worker.client.clone();
        let response = answer_within(
            shard.deadline,
            client.evaluate_shard(shard.request(request)),
        )
        .await?;
        self.checked(&response, shard.first, shard.end)
    }

    fn encode(&self, answer: &ShardResult) -> Vec<u8> {
        shard_to_wire(answer, 0).encode_to_vec()
    }

    fn decode(&self, bytes: &[u8], first: u64, end: u64) -> Result<ShardResult, ShardFailure> {
        let response = v2::EvaluateShardResponse::decode(bytes)
            .map_err(|e| ShardFailure::Malformed(e.to_string()))?;
        self.checked(&response, first, end)
    }

    fn fold(
        &self,
        into: &mut PlanFold,
        Foldable { result, elapsed }: Foldable<ShardResult>,
        reduction: Reduction,
    ) -> Result<(), String> {
        let folded = match reduction {
            Reduction::Async { .. } => {
                into.samples
                    .push((elapsed.as_secs_f64(), success_rate(&result)));
                into.planner.absorb_unordered(&result)
            }
            Reduction::Sync | Reduction::Backup => into.planner.absorb(&result),
        };
        folded.map_err(|error| format!("[{}, {}): {error}", result.first, result.end))
    }
}

impl PlanWork {
    /// A worker's (or the store's) answer to `[first, end)`, checked before it counts.
    fn checked(
        &self,
        response: &v2::EvaluateShardResponse,
        first: u64,
        end: u64,
    ) -> Result<ShardResult, ShardFailure> {
        let shard =
            shard_from_wire(response).map_err(|e| ShardFailure::Malformed(e.to_string()))?;
        shard
            .check(first, end, self.template.active.len())
            .map_err(|e| ShardFailure::Mismatch(e.to_string()))?;
        Ok(shard)
    }
}

fn success_rate(result: &ShardResult) -> f64 {
    let cells = (result.rows() as usize * result.active_count).max(1);
    let successes: u64 = result.outcome_counts.iter().map(|c| c.successes()).sum();
    successes as f64 / cells as f64
}

/// A simulation job's round: the chosen grasps in physics on every perturbation of one
/// range.
#[derive(Debug, Clone)]
pub struct SimulationWork {
    /// Every request of the round, but for its index range.
    pub template: v2::SimulateShardRequest,
}

/// What simulation shards fold into.
#[derive(Debug)]
pub enum SimulationFold {
    /// A simulation job: one tally per grasp, sums, so the fold order cannot change them.
    Tallies(Vec<GraspTally>),
    /// A physics plan: the race takes each round's shards in index order.
    Race(Box<PhysicsPlanner>),
}

impl ShardWork for SimulationWork {
    type Answer = SimulationShard;
    type Fold = SimulationFold;

    fn grasps(&self) -> usize {
        self.template.grasps.len()
    }

    fn row_units(&self) -> u64 {
        (self.template.grasps.len() as u64).saturating_mul(grasp_proto::limits::SIMULATION_UNITS)
    }

    fn counted_in<'m>(&self, metrics: &'m CoordinatorMetrics) -> &'m Counter {
        &metrics.simulations
    }

    async fn call(
        &self,
        worker: &PooledWorker,
        shard: &ShardCall<'_>,
    ) -> Result<SimulationShard, ShardFailure> {
        let request = v2::SimulateShardRequest {
            first_index: shard.first,
            end_index: shard.end,
            ..self.template.clone()
        };
        let mut client = worker.client.clone();
        let response = answer_within(
            shard.deadline,
            client.simulate_shard(shard.request(request)),
        )
        .await?;
        self.checked(&response, shard.first, shard.end)
    }

    fn encode(&self, answer: &SimulationShard) -> Vec<u8> {
        simulation_shard_to_wire(answer, 0).encode_to_vec()
    }

    fn decode(&self, bytes: &[u8], first: u64, end: u64) -> Result<SimulationShard, ShardFailure> {
        let mut response = v2::SimulateShardResponse::decode(bytes)
            .map_err(|e| ShardFailure::Malformed(e.to_string()))?;
        // The store keys the range itself: the key's range is the answer's.
        (response.first_index, response.end_index) = (first, end);
        self.checked(&response, first, end)
    }

    fn fold(
        &self,
        into: &mut SimulationFold,
        Foldable { result, .. }: Foldable<SimulationShard>,
        _reduction: Reduction,
    ) -> Result<(), String> {
        match into {
            SimulationFold::Tallies(tallies) => {
                if result.tallies.len() != tallies.len() {
                    return Err(format!(
                        "{} tallies for {} grasps",
                        result.tallies.len(),
                        tallies.len()
                    ));
                }
                merge_tallies(tallies, &result.tallies);
                Ok(())
            }
            SimulationFold::Race(planner) => planner.absorb(&result).map_err(|e| e.to_string()),
        }
    }
}

impl SimulationWork {
    /// A worker's answer to `[first, end)`, checked before it counts.
    fn checked(
        &self,
        response: &v2::SimulateShardResponse,
        first: u64,
        end: u64,
    ) -> Result<SimulationShard, ShardFailure> {
        if (response.first_index, response.end_index) != (first, end) {
            return Err(ShardFailure::Mismatch(format!(
                "answered [{}, {}) for [{first}, {end})",
                response.first_index, response.end_index
            )));
        }
        let shard = simulation_shard_from_wire(response)
            .map_err(|e| ShardFailure::Malformed(e.to_string()))?;
        shard
            .check(self.template.grasps.len(), end - first)
            .map_err(|e| ShardFailure::Mismatch(e.to_string()))?;
        Ok(shard)
    }
}

/// One batch of tolerance estimates: one grasp at several tolerances on every perturbation of
/// one range.
#[derive(Debug, Clone)]
pub struct ToleranceWork {
    /// Every request of the round, but for its index range.
    pub template: v2::EvaluateTolerancesRequest,
}

impl ShardWork for ToleranceWork {
    type Answer = Vec<SuccessRate>;
    /// Successes per tolerance: sums, so the fold order cannot change them.
    type Fold = Vec<u64>;

    /// One column per tolerance.
    fn grasps(&self) -> usize {
        self.template.tolerances.len()
    }

    fn row_units(&self) -> u64 {
        let vertices = vertex_count(self.template.part.as_ref());
        grasp_proto::limits::tolerance_row_units(self.template.tolerances.len(), vertices)
    }

    fn counted_in<'m>(&self, metrics: &'m CoordinatorMetrics) -> &'m Counter {
        &metrics.evaluations
    }

    async fn call(
        &self,
        worker: &PooledWorker,
        shard: &ShardCall<'_>,
    ) -> Result<Vec<SuccessRate>, ShardFailure> {
        let request = v2::EvaluateTolerancesRequest {
            first_index: shard.first,
            end_index: shard.end,
            ..self.template.clone()
        };
        let mut client = worker.client.clone();
        let response = answer_within(
            shard.deadline,
            client.evaluate_tolerances(shard.request(request)),
        )
        .await?;
        self.checked(&response, shard.first, shard.end)
    }

    fn encode(&self, answer: &Vec<SuccessRate>) -> Vec<u8> {
        // The store keys the range itself.
        tolerance_shard_to_wire((0, 0), answer, 0).encode_to_vec()
    }

    fn decode(&self, bytes: &[u8], first: u64, end: u64) -> Result<Vec<SuccessRate>, ShardFailure> {
        let mut response = v2::EvaluateTolerancesResponse::decode(bytes)
            .map_err(|e| ShardFailure::Malformed(e.to_string()))?;
        (response.first_index, response.end_index) = (first, end);
        self.checked(&response, first, end)
    }

    fn fold(
        &self,
        into: &mut Vec<u64>,
        Foldable { result, .. }: Foldable<Vec<SuccessRate>>,
        _reduction: Reduction,
    ) -> Result<(), String> {
        if result.len() != into.len() {
            return Err(format!(
                "{} estimates for {} tolerances",
                result.len(),
                into.len()
            ));
        }
        for (sum, q) in into.iter_mut().zip(&result) {
            *sum += q.successes;
        }
        Ok(())
    }
}

impl ToleranceWork {
    /// A worker's (or the store's) answer to `[first, end)`, checked before it counts.
    fn checked(
        &self,
        response: &v2::EvaluateTolerancesResponse,
        first: u64,
        end: u64,
    ) -> Result<Vec<SuccessRate>, ShardFailure> {
        tolerance_shard_from_wire(response, (first, end), self.template.tolerances.len())
            .map_err(|e| ShardFailure::Mismatch(e.to_string()))
    }
}
