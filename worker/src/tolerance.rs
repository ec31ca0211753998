//! `EvaluateTolerances`: one grasp's Q at several tolerances on a shard's perturbations (the
//! estimates of `grasp tolerance optimise`). The request is checked whole before any work:
//! the part and parameters, the candidate count, the grasp, the draws per index, every
//! tolerance, the range, and the work it asks for.

use grasp_core::plan::{JobContext, MAX_DRAW_ATTEMPTS};
use grasp_core::tolerance_bounding::{ComModel, ToleranceProbe, Tolerances};
use grasp_proto::convert::v2::{job_from_wire, tolerances_from_wire};
use grasp_proto::limits::{MAX_SHARD_ROWS, MAX_SHARD_TOLERANCE_EVALUATIONS, MAX_TOLERANCE_INDEX};
use grasp_proto::v2;
use tonic::Status;

use crate::invalid_argument;

/// A checked tolerance shard: everything its probe needs, and what to estimate.
pub(crate) struct ToleranceShard {
    context: JobContext,
    part: grasp_core::part::Part,
    grasp: usize,
    com_model: ComModel,
    seed: u64,
    pub(crate) max_attempts: u32,
    pub(crate) tolerances: Vec<Tolerances>,
    pub(crate) first: u64,
    pub(crate) end: u64,
}

impl ToleranceShard {
    /// The request, checked (INVALID_ARGUMENT naming the field).
    pub(crate) fn from_v2(request: &v2::EvaluateTolerancesRequest) -> Result<Self, Status> {
        let (part, config) = job_from_wire(request.part.as_ref(), request.parameters.as_ref())
            .map_err(|e| e.to_status())?;
        let context = JobContext::new(&part, &config).map_err(invalid_argument)?;
        let g = context.candidates.grasps.len();
        if request.candidate_count != g as u64 {
            return Err(invalid_argument(format!(
                "candidate_count is {}, but the part and parameters give {g} candidates",
                request.candidate_count
            )));
        }
        let grasp = request.grasp as usize;
        if grasp >= g {
            return Err(invalid_argument(format!(
                "grasp {grasp}: the part has {g} candidate grasps (0..{g})"
            )));
        }
        if !(1..=MAX_DRAW_ATTEMPTS).contains(&request.max_attempts) {
            return Err(invalid_argument(format!(
                "max_attempts {}: 1 to {MAX_DRAW_ATTEMPTS} draws per index",
                request.max_attempts
            )));
        }
        let tolerances =
            tolerances_from_wire(&request.tolerances, part.vertices().len(), part.r_max())
                .map_err(|e| e.to_status())?;
        let (first, end) = (request.first_index, request.end_index);
        if first >= end {
            return Err(invalid_argument(format!(
                "first_index {first} must be below end_index {end}"
            )));
        }
        if end - first > MAX_SHARD_ROWS || end > MAX_TOLERANCE_INDEX {
            return Err(invalid_argument(format!(
                "end_index {end}: a shard holds at most {MAX_SHARD_ROWS} rows below index {MAX_TOLERANCE_INDEX}"
            )));
        }
        let evaluations = (end - first).saturating_mul(tolerances.len() as u64);
        if evaluations > MAX_SHARD_TOLERANCE_EVALUATIONS {
            return Err(invalid_argument(format!(
                "end_index {end}: {} tolerances on {} perturbations is more than {MAX_SHARD_TOLERANCE_EVALUATIONS} evaluations per shard; use smaller shards",
                tolerances.len(),
                end - first
            )));
        }
        let com_model = if request.com_centroid {
            ComModel::Centroid
        } else {
            // Each tolerance carries the COM's sigma; the model's own is only a base for scales.
            ComModel::Gaussian { sigma: 0.0 }
        };
        Ok(ToleranceShard {
            context,
            part,
            grasp,
            com_model,
            seed: config.seed,
            max_attempts: request.max_attempts,
            tolerances,
            first,
            end,
        })
    }

    /// The probe of the shard's grasp (checked to exist when the request was).
    pub(crate) fn probe(&self) -> Result<ToleranceProbe<'_>, Status> {
        ToleranceProbe::new(
            &self.part,
            &self.context,
            self.grasp,
            self.com_model,
            self.seed,
        )
        .map_err(invalid_argument)
    }
}
