//! Conversions between the wire types and `grasp-core` types, in one place. Incoming messages
//! are validated here into typed errors naming the offending field, so that a server can
//! answer INVALID_ARGUMENT with a precise message and never panic.

use grasp_core::bits::BitRows;
use grasp_core::candidates::CandidateConfig;
use grasp_core::gripper::{GripperConfig, JawWidth};
use grasp_core::model::{ClosureOptions, Margins};
use grasp_core::outcome::{OUTCOME_CODES, OutcomeCounts};
use grasp_core::part::{Part, PartSpec};
use grasp_core::plan::{PlanConfig, Reduction, ReductionKind, ShardResult};
use grasp_core::push::PUSH_CASES;
use grasp_core::sampling::SamplerConfig;
use grasp_core::tolerance::{Sigma, ToleranceSpec};
use grasp_sim::batch::GraspTally;
use grasp_sim::config::SimConfig;
use grasp_sim::outcome::FailurePhase;

use crate::v1;

/// A message that cannot be turned into core types.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum InvalidMessage {
    #[error("{field} is missing")]
    Missing { field: &'static str },
    #[error("{field} is invalid: {reason}")]
    Invalid { field: &'static str, reason: String },
}

fn missing(field: &'static str) -> InvalidMessage {
    InvalidMessage::Missing { field }
}

fn invalid(field: &'static str, reason: impl ToString) -> InvalidMessage {
    InvalidMessage::Invalid {
        field,
        reason: reason.to_string(),
    }
}

fn sigma_to_wire(s: Sigma) -> v1::Sigma {
    v1::Sigma {
        kind: Some(match s {
            Sigma::FractionOfRMax(f) => v1::sigma::Kind::FractionOfRMax(f),
            Sigma::Absolute(a) => v1::sigma::Kind::Absolute(a),
        }),
    }
}

fn sigma_from_wire(s: Option<&v1::Sigma>, field: &'static str) -> Result<Sigma, InvalidMessage> {
    match s.and_then(|s| s.kind) {
        Some(v1::sigma::Kind::FractionOfRMax(f)) => Ok(Sigma::FractionOfRMax(f)),
        Some(v1::sigma::Kind::Absolute(a)) => Ok(Sigma::Absolute(a)),
        None => Err(missing(field)),
    }
}

/// The part on the wire: normalised vertices, explicit COM and tolerance.
pub fn part_to_wire(part: &Part) -> v1::Part {
    let spec = part.to_spec();
    let tolerance = part.tolerance();
    v1::Part {
        name: spec.name,
        units: spec.units,
        vertices: spec
            .vertices
            .iter()
            .map(|&[x, y]| v1::Point { x, y })
            .collect(),
        com: spec.com.map(|[x, y]| v1::Point { x, y }),
        tolerance: Some(v1::Tolerance {
            vertex_sigma: Some(sigma_to_wire(tolerance.vertex_sigma)),
            com_sigma: Some(sigma_to_wire(tolerance.com_sigma)),
        }),
        description: spec.description,
    }
}

/// A part from the wire, validated exactly like a part file.
pub fn part_from_wire(part: &v1::Part) -> Result<Part, InvalidMessage> {
    let tolerance = part.tolerance.as_ref().ok_or(missing("part.tolerance"))?;
    let spec = PartSpec {
        name: part.name.clone(),
        units: part.units.clone(),
        description: part.description.clone(),
        vertices: part.vertices.iter().map(|p| [p.x, p.y]).collect(),
        com: part.com.as_ref().map(|p| [p.x, p.y]),
        tolerance: Some(ToleranceSpec {
            vertex_sigma: sigma_from_wire(
                tolerance.vertex_sigma.as_ref(),
                "part.tolerance.vertex_sigma",
            )?,
            com_sigma: sigma_from_wire(tolerance.com_sigma.as_ref(), "part.tolerance.com_sigma")?,
        }),
    };
    Part::from_spec(spec).map_err(|e| invalid("part", e))
}

/// A job's reduction on the wire: its mode and, for async, how many shards to wait for
/// (0 meaning none given), checked by the one [`Reduction::new`].
pub fn reduction_from_wire(
    request: &v1::SubmitJobRequest,
    config: &PlanConfig,
) -> Result<Reduction, InvalidMessage> {
    let kind = match v1::Mode::try_from(request.mode) {
        Ok(v1::Mode::Sync) => ReductionKind::Sync,
        Ok(v1::Mode::Async) => ReductionKind::Async,
        Ok(v1::Mode::Backup) => ReductionKind::Backup,
        Err(_) => {
            return Err(invalid(
                "mode",
                format!("{} is not a known mode", request.mode),
            ));
        }
    };
    let first = (request.first_shards > 0).then_some(request.first_shards as usize);
    Reduction::new(kind, first, config.schedule.len()).map_err(|e| invalid("mode", e))
}

/// The wire's mode and `first_shards` for a reduction.
pub fn reduction_to_wire(reduction: Reduction) -> (v1::Mode, u32) {
    match reduction {
        Reduction::Sync => (v1::Mode::Sync, 0),
        Reduction::Async { shards } => (v1::Mode::Async, u32::try_from(shards).unwrap_or(u32::MAX)),
        Reduction::Backup => (v1::Mode::Backup, 0),
    }
}

/// The part and parameters every job request carries (both optional on the wire, both
/// required), as core types.
pub fn job_from_wire(
    part: Option<&v1::Part>,
    parameters: Option<&v1::Parameters>,
) -> Result<(Part, PlanConfig), InvalidMessage> {
    let part = part_from_wire(part.ok_or(missing("part"))?)?;
    let config = parameters_from_wire(parameters.ok_or(missing("parameters"))?)?;
    Ok((part, config))
}

pub fn parameters_to_wire(config: &PlanConfig) -> v1::Parameters {
    v1::Parameters {
        filter_distance: config.candidates.filter_distance,
        density: config.candidates.density,
        angles_deg: config.candidates.angles_deg.clone(),
        jaw_width: Some(v1::JawWidth {
            kind: Some(match config.gripper.jaw_width {
                JawWidth::FractionOfDMax(f) => v1::jaw_width::Kind::FractionOfDMax(f),
                JawWidth::Absolute(a) => v1::jaw_width::Kind::Absolute(a),
            }),
        }),
        friction: config.gripper.friction,
        length_tolerance: config.margins.length_tolerance,
        length_margin: config.margins.length_margin,
        angle_margin_deg: config.margins.angle_margin_deg,
        slip_closure: config.closure.slip,
        strict_vertex_closure: config.closure.strict_vertex,
        max_attempts: config.sampler.max_attempts,
        schedule: config.schedule.clone(),
        elimination: config.elimination,
        seed: config.seed,
    }
}

/// Parameters from the wire, validated (the thread count is the receiver's own business).
pub fn parameters_from_wire(p: &v1::Parameters) -> Result<PlanConfig, InvalidMessage> {
    let jaw_width = match p.jaw_width.as_ref().and_then(|w| w.kind) {
        Some(v1::jaw_width::Kind::FractionOfDMax(f)) => JawWidth::FractionOfDMax(f),
        Some(v1::jaw_width::Kind::Absolute(a)) => JawWidth::Absolute(a),
        None => return Err(missing("parameters.jaw_width")),
    };
    let config = PlanConfig {
        candidates: CandidateConfig {
            filter_distance: p.filter_distance,
            density: p.density,
            angles_deg: p.angles_deg.clone(),
        },
        gripper: GripperConfig {
            jaw_width,
            friction: p.friction,
        },
        margins: Margins {
            length_tolerance: p.length_tolerance,
            length_margin: p.length_margin,
            angle_margin_deg: p.angle_margin_deg,
        },
        closure: ClosureOptions {
            slip: p.slip_closure,
            strict_vertex: p.strict_vertex_closure,
        },
        schedule: p.schedule.clone(),
        elimination: p.elimination,
        seed: p.seed,
        sampler: SamplerConfig {
            max_attempts: p.max_attempts,
        },
        threads: 0,
    };
    config
        .validate()
        .map_err(|e| invalid_parameter_field(e.name, e))?;
    Ok(config)
}

/// The wire field that a core parameter name came from.
fn invalid_parameter_field(name: &str, error: impl ToString) -> InvalidMessage {
    let field = match name {
        "dc" => "parameters.filter_distance",
        "rho" => "parameters.density",
        "angles" => "parameters.angles_deg",
        "jaw-width" | "jaw-width-abs" => "parameters.jaw_width",
        "mu" => "parameters.friction",
        "length-tolerance" => "parameters.length_tolerance",
        "length-margin" => "parameters.length_margin",
        "angle-margin" => "parameters.angle_margin_deg",
        "schedule" | "perturbations" => "parameters.schedule",
        "elimination" => "parameters.elimination",
        "max-attempts" => "parameters.max_attempts",
        _ => "parameters",
    };
    invalid(field, error)
}

/// Valid-row flags as the wire packs them: one row of bits, one per perturbation index.
fn pack_valid(valid: &[bool]) -> Vec<u8> {
    let mut bits = BitRows::zeroed(1, valid.len());
    for (i, _) in valid.iter().enumerate().filter(|(_, v)| **v) {
        bits.set(0, i);
    }
    bits.as_bytes().to_vec()
}

pub fn shard_to_wire(shard: &ShardResult, compute_micros: u64) -> v1::EvaluateShardResponse {
    v1::EvaluateShardResponse {
        first_index: shard.first,
        end_index: shard.end,
        active_count: shard.active_count as u32,
        success_bits: shard.success_bits.as_bytes().to_vec(),
        valid_rows: pack_valid(&shard.valid),
        outcome_counts: shard
            .outcome_counts
            .iter()
            .flat_map(|c| c.codes().iter().copied())
            .collect(),
        push_cases: shard.push_cases.to_vec(),
        redraws: shard.redraws,
        compute_micros,
    }
}

/// A shard answer from the wire. Only the shapes are checked here;
/// [`ShardResult::check`] checks it against the shard it answers.
pub fn shard_from_wire(r: &v1::EvaluateShardResponse) -> Result<ShardResult, InvalidMessage> {
    if r.end_index < r.first_index {
        return Err(invalid("end_index", "before first_index"));
    }
    let rows = usize::try_from(r.end_index - r.first_index)
        .map_err(|_| invalid("end_index", "too many rows"))?;
    let active = r.active_count as usize;
    let valid =
        BitRows::from_bytes(1, rows, r.valid_rows.clone()).map_err(|e| invalid("valid_rows", e))?;
    let success_bits = BitRows::from_bytes(rows as u64, active, r.success_bits.clone())
        .map_err(|e| invalid("success_bits", e))?;
    if r.outcome_counts.len() != active * OUTCOME_CODES {
        return Err(invalid("outcome_counts", "wrong length"));
    }
    let push_cases: [u64; PUSH_CASES] = r
        .push_cases
        .as_slice()
        .try_into()
        .map_err(|_| invalid("push_cases", format!("needs {PUSH_CASES} counts")))?;
    let outcome_counts = r
        .outcome_counts
        .chunks_exact(OUTCOME_CODES)
        .map(|c| {
            let mut counts = [0u64; OUTCOME_CODES];
            counts.copy_from_slice(c);
            OutcomeCounts::from_codes(counts)
        })
        .collect();
    Ok(ShardResult {
        first: r.first_index,
        end: r.end_index,
        active_count: active,
        success_bits,
        valid: (0..rows).map(|i| valid.get(0, i)).collect(),
        outcome_counts,
        push_cases,
        redraws: r.redraws,
    })
}

/// The simulation's constants on the wire: every field, always.
pub fn sim_config_to_wire(c: &SimConfig) -> v1::SimConfig {
    let count = |n: usize| u32::try_from(n).unwrap_or(u32::MAX);
    v1::SimConfig {
        time_step: c.time_step,
        solver_iterations: count(c.solver_iterations),
        support_points: count(c.support_points),
        table_friction: c.table_friction,
        friction_smoothing: c.friction_smoothing,
        approach_gap: c.approach_gap,
        settle_travel: c.settle_travel,
        settle_rotation: c.settle_rotation,
        settle_slip: c.settle_slip,
        max_push_travel: c.max_push_travel,
        grip_force: c.grip_force,
        close_speed: c.close_speed,
        max_squeeze_time: c.max_squeeze_time,
        disturbance: c.disturbance,
        min_disturbance: c.min_disturbance,
        disturbance_arm: c.disturbance_arm,
        disturbance_directions: count(c.disturbance_directions),
        disturbance_time: c.disturbance_time,
        hold_position_tolerance: c.hold_position_tolerance,
        hold_angle_tolerance_deg: c.hold_angle_tolerance_deg,
    }
}

/// The simulation's constants from the wire, checked (the error names the field).
pub fn sim_config_from_wire(c: &v1::SimConfig) -> Result<SimConfig, InvalidMessage> {
    let config = SimConfig {
        time_step: c.time_step,
        solver_iterations: c.solver_iterations as usize,
        support_points: c.support_points as usize,
        table_friction: c.table_friction,
        friction_smoothing: c.friction_smoothing,
        approach_gap: c.approach_gap,
        settle_travel: c.settle_travel,
        settle_rotation: c.settle_rotation,
        settle_slip: c.settle_slip,
        max_push_travel: c.max_push_travel,
        grip_force: c.grip_force,
        close_speed: c.close_speed,
        max_squeeze_time: c.max_squeeze_time,
        disturbance: c.disturbance,
        min_disturbance: c.min_disturbance,
        disturbance_arm: c.disturbance_arm,
        disturbance_directions: c.disturbance_directions as usize,
        disturbance_time: c.disturbance_time,
        hold_position_tolerance: c.hold_position_tolerance,
        hold_angle_tolerance_deg: c.hold_angle_tolerance_deg,
    };
    config.validate().map_err(|e| invalid("config", e))?;
    Ok(config)
}

pub fn tallies_to_wire(
    first: u64,
    end: u64,
    tallies: &[GraspTally],
    compute_micros: u64,
) -> v1::SimulateShardResponse {
    v1::SimulateShardResponse {
        first_index: first,
        end_index: end,
        tallies: tallies
            .iter()
            .map(|t| v1::GraspTally {
                trials: t.trials,
                successes: t.successes,
                failures: t.failures.to_vec(),
                steps: t.steps,
            })
            .collect(),
        compute_micros,
    }
}

/// A simulation shard's answer from the wire. Only the shapes are checked here;
/// [`grasp_sim::batch::check_tallies`] checks it against the shard it answers.
pub fn tallies_from_wire(r: &v1::SimulateShardResponse) -> Result<Vec<GraspTally>, InvalidMessage> {
    r.tallies
        .iter()
        .map(|t| {
            let failures = t.failures.as_slice().try_into().map_err(|_| {
                invalid(
                    "tallies.failures",
                    format!("needs {} counts", FailurePhase::ALL.len()),
                )
            })?;
            Ok(GraspTally {
                trials: t.trials,
                successes: t.successes,
                failures,
                steps: t.steps,
            })
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use grasp_core::plan::JobContext;

    #[test]
    fn part_parameters_and_shards_round_trip() {
        let part = Part::from_json_str(
            r#"{"name":"l","vertices":[[0,0],[80,0],[80,10],[10,10],[10,60],[0,60]],
                "tolerance":{"vertex_sigma":{"absolute":0.4},"com_sigma":{"fraction_of_r_max":0.05}}}"#,
        )
        .expect("valid");
        let back = part_from_wire(&part_to_wire(&part)).expect("round trip");
        assert_eq!(back.vertices(), part.vertices());
        assert_eq!(back.com(), part.com());
        assert_eq!(back.tolerance(), part.tolerance());
        let config = PlanConfig {
            schedule: vec![10, 20],
            elimination: 0.5,
            seed: 9,
            ..PlanConfig::default()
        };
        assert_eq!(
            parameters_from_wire(&parameters_to_wire(&config)).expect("valid"),
            config
        );
        let context = JobContext::new(&part, &config).expect("context");
        let active: Vec<usize> = (0..context.candidates.grasps.len()).step_by(3).collect();
        let shard = context.evaluate_shard(3, 11, &active);
        assert_eq!(
            shard_from_wire(&shard_to_wire(&shard, 5)).expect("valid"),
            shard
        );
    }

    #[test]
    fn bad_messages_name_the_field() {
        let part = v1::Part {
            name: "x".into(),
            units: "mm".into(),
            vertices: vec![v1::Point { x: 0.0, y: 0.0 }],
            com: None,
            tolerance: None,
            description: None,
        };
        assert_eq!(
            part_from_wire(&part).map(|_| ()),
            Err(missing("part.tolerance"))
        );
        let mut p = parameters_to_wire(&PlanConfig::default());
        p.friction = -1.0;
        assert!(matches!(
            parameters_from_wire(&p),
            Err(InvalidMessage::Invalid {
                field: "parameters.friction",
                ..
            })
        ));
        p.friction = 0.7;
        p.jaw_width = None;
        assert_eq!(
            parameters_from_wire(&p).map(|_| ()),
            Err(missing("parameters.jaw_width"))
        );
        let mut response = shard_to_wire(&grasp_core::plan::ShardResult::empty(0, 3), 0);
        response.push_cases.pop();
        assert!(shard_from_wire(&response).is_err());
    }

    #[test]
    fn simulation_config_and_tallies_survive_the_wire() {
        let config = grasp_sim::config::SimConfig {
            time_step: 0.0025,
            support_points: 40,
            ..grasp_sim::config::SimConfig::default()
        };
        assert_eq!(
            sim_config_from_wire(&sim_config_to_wire(&config)),
            Ok(config)
        );
        let zeroed = v1::SimConfig::default();
        let error = sim_config_from_wire(&zeroed).unwrap_err().to_string();
        assert!(
            error.contains("config") && error.contains("sim-time-step"),
            "{error}"
        );
        let tally = grasp_sim::batch::GraspTally {
            trials: 3,
            successes: 1,
            failures: [0, 1, 1, 0, 0, 0, 0],
            steps: 900,
        };
        let wire = tallies_to_wire(4, 7, std::slice::from_ref(&tally), 12);
        assert_eq!(tallies_from_wire(&wire), Ok(vec![tally]));
        let mut short = wire;
        short.tallies[0].failures.pop();
        assert!(tallies_from_wire(&short).is_err());
    }
}
