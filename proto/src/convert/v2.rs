//! Version 2's conversions. Every parameter may be unset: [`parameters_from_wire`] gathers what
//! was set into a [`PlanSettings`] and `PlanSettings::resolve` applies the defaults, the same
//! one place `grasp plan` uses. What this side sends is always explicit, so a receiver's
//! defaults never change a job.

use grasp_core::bits::BitRows;
use grasp_core::candidates::{Grasp, JawSide};
use grasp_core::gripper::{JawWidth, Length};
use grasp_core::outcome::{ClosureMode, FailureReason, OUTCOME_CODES, OutcomeCounts};
use grasp_core::part::{DEFAULT_UNITS, Part, PartSpec};
use grasp_core::plan::race::Certificate;
use grasp_core::plan::{
    GraspResult, PlanConfig, PlanResult, PlanSettings, Reduction, ReductionKind, SearchReport,
    ShardResult, Strategy, StrategyKind, SuccessMatrix, SuccessRate,
};
use grasp_core::push::{PUSH_CASES, PushCase};
use grasp_core::tolerance::{Sigma, ToleranceSpec};
use grasp_core::tolerance_bounding::Tolerances;
use grasp_sim::batch::{GraspTally, SimulationShard};
use grasp_sim::config::SimConfig;
use grasp_sim::outcome::FailurePhase;

use super::{InvalidMessage, invalid, missing};
use crate::limits::MAX_SHARD_TOLERANCES;
use crate::v2;

fn sigma_to_wire(s: Sigma) -> v2::Sigma {
    v2::Sigma {
        kind: Some(match s {
            Sigma::FractionOfRMax(f) => v2::sigma::Kind::FractionOfRMax(f),
            Sigma::Absolute(a) => v2::sigma::Kind::Absolute(a),
        }),
    }
}

/// A sigma, or `default` when unset.
fn sigma_from_wire(s: Option<&v2::Sigma>, default: Sigma) -> Sigma {
    match s.and_then(|s| s.kind) {
        Some(v2::sigma::Kind::FractionOfRMax(f)) => Sigma::FractionOfRMax(f),
        Some(v2::sigma::Kind::Absolute(a)) => Sigma::Absolute(a),
        None => default,
    }
}

/// The part on the wire: normalised vertices, explicit COM and tolerance.
pub fn part_to_wire(part: &Part) -> v2::Part {
    let spec = part.to_spec();
    let tolerance = part.tolerance();
    v2::Part {
        name: spec.name,
        units: Some(spec.units),
        vertices: spec
            .vertices
            .iter()
            .map(|&[x, y]| v2::Point { x, y })
            .collect(),
        com: spec.com.map(|[x, y]| v2::Point { x, y }),
        tolerance: Some(v2::Tolerance {
            vertex_sigma: Some(sigma_to_wire(tolerance.vertex_sigma)),
            com_sigma: Some(sigma_to_wire(tolerance.com_sigma)),
        }),
        description: spec.description,
    }
}

/// A part from the wire, validated exactly like a part file, with the file's defaults for
/// what is unset (units, COM, tolerance).
pub fn part_from_wire(part: &v2::Part) -> Result<Part, InvalidMessage> {
    let defaults = ToleranceSpec::default();
    let tolerance = part.tolerance.as_ref();
    let spec = PartSpec {
        name: part.name.clone(),
        units: part
            .units
            .clone()
            .unwrap_or_else(|| DEFAULT_UNITS.to_owned()),
        description: part.description.clone(),
        vertices: part.vertices.iter().map(|p| [p.x, p.y]).collect(),
        com: part.com.as_ref().map(|p| [p.x, p.y]),
        tolerance: Some(ToleranceSpec {
            vertex_sigma: sigma_from_wire(
                tolerance.and_then(|t| t.vertex_sigma.as_ref()),
                defaults.vertex_sigma,
            ),
            com_sigma: sigma_from_wire(
                tolerance.and_then(|t| t.com_sigma.as_ref()),
                defaults.com_sigma,
            ),
        }),
        // The wire carries the geometry only: a drawing's record stays with its client, and
        // a part file's gripper travels as the parameters' gripper fields.
        gripper: None,
        drawing: None,
    };
    Part::from_spec(spec).map_err(|e| invalid("part", e))
}

/// What a client set, as the settings `PlanSettings::resolve` completes (the thread count is
/// the receiver's own business).
pub fn settings_from_wire(p: &v2::Parameters) -> Result<PlanSettings, InvalidMessage> {
    let strategy = match v2::Strategy::try_from(p.strategy) {
        Ok(v2::Strategy::Unspecified) => None,
        Ok(v2::Strategy::Uniform) => Some(StrategyKind::Uniform),
        Ok(v2::Strategy::Elimination) => Some(StrategyKind::Elimination),
        Ok(v2::Strategy::Race) => Some(StrategyKind::Race),
        Ok(v2::Strategy::Thompson) => Some(StrategyKind::Thompson),
        Err(_) => {
            return Err(invalid(
                "parameters.strategy",
                format!("{} is not a known strategy", p.strategy),
            ));
        }
    };
    let (jaw_width, jaw_width_abs) = match p.jaw {
        Some(v2::parameters::Jaw::JawWidth(f)) => (Some(f), None),
        Some(v2::parameters::Jaw::JawWidthAbs(a)) => (None, Some(a)),
        None => (None, None),
    };
    use v2::parameters::{ApproachGapLength, JawDepthLength, StrokeLength};
    let (jaw_depth, jaw_depth_abs) = match p.jaw_depth_length {
        Some(JawDepthLength::JawDepth(f)) => (Some(f), None),
        Some(JawDepthLength::JawDepthAbs(a)) => (None, Some(a)),
        None => (None, None),
    };
    let (stroke, stroke_abs) = match p.stroke_length {
        Some(StrokeLength::Stroke(f)) => (Some(f), None),
        Some(StrokeLength::StrokeAbs(a)) => (None, Some(a)),
        None => (None, None),
    };
    let (approach_gap, approach_gap_abs) = match p.approach_gap_length {
        Some(ApproachGapLength::ApproachGap(f)) => (Some(f), None),
        Some(ApproachGapLength::ApproachGapAbs(a)) => (None, Some(a)),
        None => (None, None),
    };
    Ok(PlanSettings {
        dc: p.dc,
        rho: p.rho,
        // A count beyond usize (not on 64-bit targets) is refused as too many angles.
        angles: p.angles.map(|n| usize::try_from(n).unwrap_or(usize::MAX)),
        max_angle: p.max_angle,
        angle_list: (!p.angle_list.is_empty()).then(|| p.angle_list.clone()),
        jaw_width,
        jaw_width_abs,
        mu: p.mu,
        jaw_depth,
        jaw_depth_abs,
        stroke,
        stroke_abs,
        approach_gap,
        approach_gap_abs,
        closing_force: p.closing_force,
        length_tolerance: p.length_tolerance,
        length_margin: p.length_margin,
        angle_margin: p.angle_margin,
        slip_closure: p.slip_closure,
        strict_vertex_closure: p.strict_vertex_closure,
        perturbations: p.perturbations,
        schedule: (!p.schedule.is_empty()).then(|| p.schedule.clone()),
        elimination: p.elimination,
        seed: p.seed,
        max_attempts: p.max_attempts,
        threads: None,
        strategy,
        epsilon: p.epsilon,
        delta: p.delta,
        // A count beyond usize (not on 64-bit targets) is refused as out of range.
        top: p.top.map(|n| usize::try_from(n).unwrap_or(usize::MAX)),
        batch: p.batch,
        max_perturbations: p.max_perturbations,
    })
}

/// Parameters from the wire, defaults applied and checked; an error names the field.
pub fn parameters_from_wire(p: &v2::Parameters) -> Result<PlanConfig, InvalidMessage> {
    settings_from_wire(p)?.resolve().map_err(|e| {
        // The wire's names are the command line's, with underscores; the angles a client
        // listed are its angle_list.
        let name = match e.name {
            "angles" if !p.angle_list.is_empty() => "angle_list".to_owned(),
            name => name.replace('-', "_"),
        };
        invalid(format!("parameters.{name}"), e)
    })
}

/// Every parameter of `config`, explicit (those of its strategy: a race has no schedule).
pub fn parameters_to_wire(config: &PlanConfig) -> v2::Parameters {
    let (race, thompson) = match config.strategy {
        Strategy::Race(race) => (Some(race), None),
        Strategy::Thompson(thompson) => (None, Some(thompson)),
        Strategy::Schedule => (None, None),
    };
    let searching = race.is_some() || thompson.is_some();
    v2::Parameters {
        dc: Some(config.candidates.filter_distance),
        rho: Some(config.candidates.density),
        angles: None,
        max_angle: None,
        angle_list: config.candidates.angles_deg.clone(),
        jaw: Some(match config.gripper.jaw_width {
            JawWidth::FractionOfDMax(f) => v2::parameters::Jaw::JawWidth(f),
            JawWidth::Absolute(a) => v2::parameters::Jaw::JawWidthAbs(a),
        }),
        mu: Some(config.gripper.mu),
        jaw_depth_length: Some(match config.gripper.jaw_depth {
            Length::FractionOfRMax(f) => v2::parameters::JawDepthLength::JawDepth(f),
            Length::Absolute(a) => v2::parameters::JawDepthLength::JawDepthAbs(a),
        }),
        stroke_length: Some(match config.gripper.stroke {
            Length::FractionOfRMax(f) => v2::parameters::StrokeLength::Stroke(f),
            Length::Absolute(a) => v2::parameters::StrokeLength::StrokeAbs(a),
        }),
        approach_gap_length: Some(match config.gripper.approach_gap {
            Length::FractionOfRMax(f) => v2::parameters::ApproachGapLength::ApproachGap(f),
            Length::Absolute(a) => v2::parameters::ApproachGapLength::ApproachGapAbs(a),
        }),
        closing_force: Some(config.gripper.closing_force),
        length_tolerance: Some(config.margins.length_tolerance),
        length_margin: Some(config.margins.length_margin),
        angle_margin: Some(config.margins.angle_margin_deg),
        slip_closure: Some(config.closure.slip),
        strict_vertex_closure: Some(config.closure.strict_vertex),
        perturbations: None,
        schedule: config.schedule.clone(),
        elimination: (!searching).then_some(config.elimination),
        seed: Some(config.seed),
        max_attempts: Some(config.sampler.max_attempts),
        strategy: strategy_to_wire(config.strategy_kind()) as i32,
        epsilon: race.map(|r| r.epsilon),
        delta: race.map(|r| r.delta),
        batch: race.map(|r| r.batch).or(thompson.map(|t| t.batch)),
        max_perturbations: race
            .map(|r| r.max_perturbations)
            .or(thompson.map(|t| t.max_perturbations)),
        top: thompson.map(|t| u32::try_from(t.top).unwrap_or(u32::MAX)),
    }
}

fn strategy_to_wire(kind: StrategyKind) -> v2::Strategy {
    match kind {
        StrategyKind::Uniform => v2::Strategy::Uniform,
        StrategyKind::Elimination => v2::Strategy::Elimination,
        StrategyKind::Race => v2::Strategy::Race,
        StrategyKind::Thompson => v2::Strategy::Thompson,
    }
}

/// The part (required) and parameters (unset: every default) of a job request.
pub fn job_from_wire(
    part: Option<&v2::Part>,
    parameters: Option<&v2::Parameters>,
) -> Result<(Part, PlanConfig), InvalidMessage> {
    let part = part_from_wire(part.ok_or(missing("part"))?)?;
    let config = parameters_from_wire(parameters.unwrap_or(&v2::Parameters::default()))?;
    Ok((part, config))
}

/// A job's reduction from its mode (unset: sync) and, for async, the shards to wait for,
/// checked by the one [`Reduction::new`].
pub fn reduction_from_wire(
    mode: i32,
    first_shards: Option<u32>,
    config: &PlanConfig,
) -> Result<Reduction, InvalidMessage> {
    let kind = match v2::Mode::try_from(mode) {
        Ok(v2::Mode::Unspecified | v2::Mode::Sync) => ReductionKind::Sync,
        Ok(v2::Mode::Async) => ReductionKind::Async,
        Ok(v2::Mode::Backup) => ReductionKind::Backup,
        Err(_) => return Err(invalid("mode", format!("{mode} is not a known mode"))),
    };
    let first = first_shards.map(|n| n as usize);
    Reduction::new(kind, first, config.fixed_rounds()).map_err(|e| invalid("mode", e))
}

/// The wire's mode and `first_shards` for a reduction.
pub fn reduction_to_wire(reduction: Reduction) -> (v2::Mode, Option<u32>) {
    match reduction {
        Reduction::Sync => (v2::Mode::Sync, None),
        Reduction::Async { shards } => (
            v2::Mode::Async,
            Some(u32::try_from(shards).unwrap_or(u32::MAX)),
        ),
        Reduction::Backup => (v2::Mode::Backup, None),
    }
}

/// Valid-row flags as the wire packs them: one row of bits, one per perturbation index.
fn pack_valid(valid: &[bool]) -> Vec<u8> {
    let mut bits = BitRows::zeroed(1, valid.len());
    for (i, _) in valid.iter().enumerate().filter(|(_, v)| **v) {
        bits.set(0, i);
    }
    bits.as_bytes().to_vec()
}

pub fn shard_to_wire(shard: &ShardResult, compute_micros: u64) -> v2::EvaluateShardResponse {
    v2::EvaluateShardResponse {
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
pub fn shard_from_wire(r: &v2::EvaluateShardResponse) -> Result<ShardResult, InvalidMessage> {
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

/// The simulation's constants on the wire: every field, explicit.
pub fn sim_config_to_wire(c: &SimConfig) -> v2::SimConfig {
    let count = |n: usize| Some(u32::try_from(n).unwrap_or(u32::MAX));
    v2::SimConfig {
        time_step: Some(c.time_step),
        solver_iterations: count(c.solver_iterations),
        support_points: count(c.support_points),
        table_friction: Some(c.table_friction),
        friction_smoothing: Some(c.friction_smoothing),
        approach_gap: None,
        settle_travel: Some(c.settle_travel),
        settle_rotation: Some(c.settle_rotation),
        settle_slip: Some(c.settle_slip),
        max_push_travel: None,
        grip_force: None,
        close_speed: Some(c.close_speed),
        max_squeeze_time: Some(c.max_squeeze_time),
        disturbance: Some(c.disturbance),
        min_disturbance: Some(c.min_disturbance),
        disturbance_arm: Some(c.disturbance_arm),
        disturbance_directions: count(c.disturbance_directions),
        disturbance_time: Some(c.disturbance_time),
        hold_position_tolerance: Some(c.hold_position_tolerance),
        hold_angle_tolerance_deg: Some(c.hold_angle_tolerance_deg),
    }
}

/// The simulation's constants from the wire (unset: every default; an unset field: its
/// default), checked; the error names the field.
pub fn sim_config_from_wire(c: Option<&v2::SimConfig>) -> Result<SimConfig, InvalidMessage> {
    let d = SimConfig::default();
    let Some(c) = c else {
        return Ok(d);
    };
    // The gripper's numbers left the simulation's constants: a client still sending them
    // would otherwise see them ignored.
    for (set, field, replacement) in [
        (
            c.approach_gap.is_some(),
            "config.approach_gap",
            "parameters.approach_gap",
        ),
        (
            c.max_push_travel.is_some(),
            "config.max_push_travel",
            "parameters.stroke",
        ),
        (
            c.grip_force.is_some(),
            "config.grip_force",
            "parameters.closing_force",
        ),
    ] {
        if set {
            return Err(invalid(
                field,
                format!("the gripper's numbers are parameters now: set {replacement}"),
            ));
        }
    }
    let count = |n: Option<u32>, default: usize| n.map_or(default, |n| n as usize);
    let config = SimConfig {
        time_step: c.time_step.unwrap_or(d.time_step),
        solver_iterations: count(c.solver_iterations, d.solver_iterations),
        support_points: count(c.support_points, d.support_points),
        table_friction: c.table_friction.unwrap_or(d.table_friction),
        friction_smoothing: c.friction_smoothing.unwrap_or(d.friction_smoothing),
        settle_travel: c.settle_travel.unwrap_or(d.settle_travel),
        settle_rotation: c.settle_rotation.unwrap_or(d.settle_rotation),
        settle_slip: c.settle_slip.unwrap_or(d.settle_slip),
        close_speed: c.close_speed.unwrap_or(d.close_speed),
        max_squeeze_time: c.max_squeeze_time.unwrap_or(d.max_squeeze_time),
        disturbance: c.disturbance.unwrap_or(d.disturbance),
        min_disturbance: c.min_disturbance.unwrap_or(d.min_disturbance),
        disturbance_arm: c.disturbance_arm.unwrap_or(d.disturbance_arm),
        disturbance_directions: count(c.disturbance_directions, d.disturbance_directions),
        disturbance_time: c.disturbance_time.unwrap_or(d.disturbance_time),
        hold_position_tolerance: c
            .hold_position_tolerance
            .unwrap_or(d.hold_position_tolerance),
        hold_angle_tolerance_deg: c
            .hold_angle_tolerance_deg
            .unwrap_or(d.hold_angle_tolerance_deg),
    };
    config.validate().map_err(|e| invalid("config", e))?;
    Ok(config)
}

/// A simulation shard's answer on the wire.
pub fn simulation_shard_to_wire(
    shard: &SimulationShard,
    compute_micros: u64,
) -> v2::SimulateShardResponse {
    v2::SimulateShardResponse {
        first_index: shard.first,
        end_index: shard.end(),
        tallies: shard
            .tallies
            .iter()
            .map(|t| v2::GraspTally {
                trials: t.trials,
                successes: t.successes,
                failures: t.failures.to_vec(),
                steps: t.steps,
            })
            .collect(),
        compute_micros,
        success_bits: shard.success_bits.as_bytes().to_vec(),
    }
}

/// A simulation shard's answer from the wire, its bits as many rows as the message's range
/// and one column per tally. Only the shapes are checked here;
/// [`SimulationShard::check`] checks it against the shard it answers.
pub fn simulation_shard_from_wire(
    r: &v2::SimulateShardResponse,
) -> Result<SimulationShard, InvalidMessage> {
    let tallies = r
        .tallies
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
        .collect::<Result<Vec<_>, InvalidMessage>>()?;
    let rows = r
        .end_index
        .checked_sub(r.first_index)
        .ok_or_else(|| invalid("end_index", "the range ends before it begins"))?;
    let success_bits = BitRows::from_bytes(rows, tallies.len(), r.success_bits.clone())
        .map_err(|e| invalid("success_bits", e))?;
    Ok(SimulationShard {
        first: r.first_index,
        tallies,
        success_bits,
    })
}

/// Tolerances on the wire (vertices in the part's normalised order, absolute sigmas).
pub fn tolerances_to_wire(tolerances: &[Tolerances]) -> Vec<v2::ToleranceSet> {
    tolerances
        .iter()
        .map(|t| v2::ToleranceSet {
            vertex_sigma: t.vertex.clone(),
            com_sigma: t.com,
        })
        .collect()
}

/// Tolerances from the wire for a part of `vertices` vertices and radius `r_max`: at least
/// one and at most [`MAX_SHARD_TOLERANCES`], each with a sigma per vertex, every sigma
/// finite, at least 0 and at most R_max.
pub fn tolerances_from_wire(
    sets: &[v2::ToleranceSet],
    vertices: usize,
    r_max: f64,
) -> Result<Vec<Tolerances>, InvalidMessage> {
    if sets.is_empty() || sets.len() > MAX_SHARD_TOLERANCES {
        return Err(invalid(
            "tolerances",
            format!(
                "{} given: at least 1, at most {MAX_SHARD_TOLERANCES}",
                sets.len()
            ),
        ));
    }
    let in_range = |sigma: f64| sigma.is_finite() && (0.0..=r_max).contains(&sigma);
    sets.iter()
        .enumerate()
        .map(|(i, set)| {
            if set.vertex_sigma.len() != vertices {
                return Err(invalid(
                    format!("tolerances[{i}].vertex_sigma"),
                    format!(
                        "{} sigmas for a part of {vertices} vertices",
                        set.vertex_sigma.len()
                    ),
                ));
            }
            if let Some(v) = set.vertex_sigma.iter().position(|&s| !in_range(s)) {
                return Err(invalid(
                    format!("tolerances[{i}].vertex_sigma[{v}]"),
                    format!(
                        "{} is not a sigma in [0, R_max = {r_max}]",
                        set.vertex_sigma[v]
                    ),
                ));
            }
            if !in_range(set.com_sigma) {
                return Err(invalid(
                    format!("tolerances[{i}].com_sigma"),
                    format!("{} is not a sigma in [0, R_max = {r_max}]", set.com_sigma),
                ));
            }
            Ok(Tolerances {
                vertex: set.vertex_sigma.clone(),
                com: set.com_sigma,
            })
        })
        .collect()
}

/// A tolerance shard's answer on the wire: the successes at each tolerance.
pub fn tolerance_shard_to_wire(
    (first, end): (u64, u64),
    qualities: &[SuccessRate],
    compute_micros: u64,
) -> v2::EvaluateTolerancesResponse {
    v2::EvaluateTolerancesResponse {
        first_index: first,
        end_index: end,
        successes: qualities.iter().map(|q| q.successes).collect(),
        compute_micros,
    }
}

/// A tolerance shard's answer to `[first, end)` at `tolerances` tolerances, checked: its
/// range, one count per tolerance, none above the range's rows.
pub fn tolerance_shard_from_wire(
    r: &v2::EvaluateTolerancesResponse,
    (first, end): (u64, u64),
    tolerances: usize,
) -> Result<Vec<SuccessRate>, InvalidMessage> {
    if (r.first_index, r.end_index) != (first, end) {
        return Err(invalid(
            "end_index",
            format!(
                "answered [{}, {}) for [{first}, {end})",
                r.first_index, r.end_index
            ),
        ));
    }
    let trials = end.saturating_sub(first);
    if r.successes.len() != tolerances || r.successes.iter().any(|&s| s > trials) {
        return Err(invalid(
            "successes",
            format!(
                "needs {tolerances} counts of at most {trials}, got {:?}",
                r.successes
            ),
        ));
    }
    Ok(r.successes
        .iter()
        .map(|&successes| SuccessRate { successes, trials })
        .collect())
}

/// Simulated grasps, typed: each candidate id with its tally over the job's perturbations and
/// whether it held on the nominal part.
pub fn simulated_grasps_to_wire(
    ids: &[usize],
    tallies: &[GraspTally],
    nominal_success: &[bool],
) -> Vec<v2::SimulatedGrasp> {
    ids.iter()
        .zip(tallies)
        .zip(nominal_success)
        .map(|((&id, t), &nominal_success)| v2::SimulatedGrasp {
            id: id as u32,
            trials: t.trials,
            successes: t.successes,
            failures: t.failures_by_phase().collect(),
            nominal_success,
        })
        .collect()
}

/// One candidate with its counts on the wire.
fn grasp_to_wire(result: &PlanResult, g: &Grasp, r: &GraspResult) -> v2::Grasp {
    v2::Grasp {
        id: g.id as u32,
        contact: Some(v2::Point {
            x: g.contact.x,
            y: g.contact.y,
        }),
        approach: Some(v2::Point {
            x: g.approach.x,
            y: g.approach.y,
        }),
        phi_deg: g.phi.to_degrees(),
        jaw_side: match g.jaw_side {
            JawSide::Left => v2::JawSide::Left,
            JawSide::Right => v2::JawSide::Right,
        } as i32,
        edge: g.edge as u32,
        q: r.q(),
        q_lower95: r.q_lower95(),
        successes: r.successes,
        trials: r.trials,
        eliminated_after_round: r.eliminated_after_round.map(|n| n as u32),
        nominal_success: r.nominal_success,
        successes_by_mode: ClosureMode::ALL
            .iter()
            .map(|&mode| (mode.name().to_owned(), r.successes_by(mode)))
            .collect(),
        failures: FailureReason::ALL
            .iter()
            .map(|&reason| (reason.name().to_owned(), r.failures_by(reason)))
            .collect(),
        ruled_out_by: result.ruled_out(g.id).map(|out| out.by as u32),
        ruled_out_margin: result.ruled_out(g.id).map(|out| out.margin_lower_bound),
    }
}

/// A finished plan's numbers, typed (result.json's, without the part and the run): `used`
/// lists an asynchronous run's index ranges; the text files are the caller's to add.
pub fn plan_result_to_wire(
    result: &PlanResult,
    used: &[(u64, u64)],
    matrix_kept: bool,
) -> v2::PlanResult {
    let grasps = result
        .candidates
        .grasps
        .iter()
        .zip(&result.grasps)
        .map(|(g, r)| grasp_to_wire(result, g, r))
        .collect();
    v2::PlanResult {
        best: result.best.map(|b| {
            let r = &result.grasps[b];
            v2::BestGrasp {
                id: b as u32,
                q: r.q(),
                q_lower95: r.q_lower95(),
                successes: r.successes,
                trials: r.trials,
            }
        }),
        q_star: result.q_star,
        grasps,
        perturbation_counts: Some(v2::PerturbationCounts {
            requested: result.perturbations.requested,
            used: result.perturbations.used,
            valid: result.perturbations.valid,
            redraws: result.perturbations.redraws,
        }),
        eta: result.eta,
        eta_hat: result.eta_hat,
        push_cases: PushCase::ALL
            .iter()
            .zip(result.push_cases)
            .map(|(case, n)| (case.name().to_owned(), n))
            .collect(),
        used: used
            .iter()
            .map(|&(first_index, end_index)| v2::IndexRange {
                first_index,
                end_index,
            })
            .collect(),
        matrix_kept,
        result_json: None,
        whisker_svg: None,
        search: result.search.as_ref().map(search_to_wire),
    }
}

fn search_to_wire(search: &SearchReport) -> v2::Search {
    let (rounds, perturbations) = search.rounds_perturbations();
    let (batch, max_perturbations) = search.batch_budget();
    let (epsilon, delta, top) = match search {
        SearchReport::Race(race) => (race.config.epsilon, race.config.delta, 0),
        SearchReport::Thompson(thompson) => (
            0.0,
            0.0,
            u32::try_from(thompson.config.top).unwrap_or(u32::MAX),
        ),
    };
    v2::Search {
        strategy: strategy_to_wire(search.kind()) as i32,
        certified: search.certified(),
        leader: search.leader() as u32,
        rounds: rounds as u32,
        perturbations,
        epsilon,
        delta,
        batch,
        max_perturbations,
        top,
        strictly_best: matches!(
            search,
            SearchReport::Race(race) if race.end.certificate() == Some(Certificate::Best)
        ),
    }
}

/// The success matrix in chunks of whole rows of about `chunk_bytes` (at least one row each).
pub fn matrix_chunks(
    matrix: &SuccessMatrix,
    chunk_bytes: usize,
) -> impl Iterator<Item = v2::MatrixChunk> + '_ {
    (0..matrix_chunk_count(matrix, chunk_bytes))
        .filter_map(move |index| matrix_chunk(matrix, chunk_bytes, index))
}

/// Rows per chunk of about `chunk_bytes`: at least one.
fn rows_per_chunk(matrix: &SuccessMatrix, chunk_bytes: usize) -> u64 {
    (chunk_bytes / BitRows::row_bytes(matrix.grasps()).max(1)).max(1) as u64
}

/// How many chunks [`matrix_chunks`] cuts.
pub fn matrix_chunk_count(matrix: &SuccessMatrix, chunk_bytes: usize) -> u64 {
    matrix.rows().div_ceil(rows_per_chunk(matrix, chunk_bytes))
}

/// Chunk `index` of [`matrix_chunks`], cut on its own (a server streams them one by one).
pub fn matrix_chunk(
    matrix: &SuccessMatrix,
    chunk_bytes: usize,
    index: u64,
) -> Option<v2::MatrixChunk> {
    let rows = matrix.rows();
    let per_chunk = rows_per_chunk(matrix, chunk_bytes);
    let first_row = index.checked_mul(per_chunk).filter(|&first| first < rows)?;
    let end_row = first_row.saturating_add(per_chunk).min(rows);
    let row_bytes = BitRows::row_bytes(matrix.grasps());
    let (lo, hi) = (first_row as usize * row_bytes, end_row as usize * row_bytes);
    Some(v2::MatrixChunk {
        rows,
        grasps: matrix.grasps() as u64,
        first_row,
        bits: matrix.bits.as_bytes().get(lo..hi)?.to_vec(),
    })
}

/// Collects a matrix from its chunks, checking that they agree on the shape and follow each
/// other: a matrix that is short, overlong or out of order is refused.
#[derive(Debug, Default)]
pub struct MatrixAssembly {
    shape: Option<(u64, usize)>,
    next_row: u64,
    bytes: Vec<u8>,
}

impl MatrixAssembly {
    pub fn push(&mut self, chunk: v2::MatrixChunk) -> Result<(), InvalidMessage> {
        let grasps =
            usize::try_from(chunk.grasps).map_err(|_| invalid("grasps", "too many grasps"))?;
        let shape = *self.shape.get_or_insert((chunk.rows, grasps));
        if shape != (chunk.rows, grasps) {
            return Err(invalid("rows", "the chunks disagree on the matrix's shape"));
        }
        if chunk.first_row != self.next_row {
            return Err(invalid(
                "first_row",
                format!("{} where row {} was due", chunk.first_row, self.next_row),
            ));
        }
        let row_bytes = BitRows::row_bytes(grasps);
        if row_bytes == 0 || !chunk.bits.len().is_multiple_of(row_bytes) {
            return Err(invalid("bits", "not whole rows"));
        }
        let rows = (chunk.bits.len() / row_bytes) as u64;
        if self.next_row + rows > shape.0 {
            return Err(invalid("bits", "more rows than the matrix has"));
        }
        self.next_row += rows;
        self.bytes.extend_from_slice(&chunk.bits);
        Ok(())
    }

    pub fn finish(self) -> Result<SuccessMatrix, InvalidMessage> {
        let (rows, grasps) = self.shape.ok_or(missing("matrix"))?;
        let bits = BitRows::from_bytes(rows, grasps, self.bytes).map_err(|e| invalid("bits", e))?;
        Ok(SuccessMatrix { bits })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use grasp_core::plan::{JobContext, plan};

    fn l_bracket() -> Part {
        Part::from_json_str(
            r#"{"name":"l","vertices":[[0,0],[80,0],[80,10],[10,10],[10,60],[0,60]],
                "tolerance":{"vertex_sigma":{"absolute":0.4},"com_sigma":{"fraction_of_r_max":0.05}}}"#,
        )
        .expect("valid")
    }

    #[test]
    fn part_parameters_and_shards_round_trip() {
        let part = l_bracket();
        let back = part_from_wire(&part_to_wire(&part)).expect("round trip");
        assert_eq!(back.vertices(), part.vertices());
        assert_eq!(back.com(), part.com());
        assert_eq!(back.tolerance(), part.tolerance());
        let config = PlanConfig {
            schedule: vec![10, 20],
            elimination: 0.5,
            seed: 9,
            // Every gripper number travels, relative or absolute.
            gripper: grasp_core::gripper::Gripper {
                jaw_width: JawWidth::Absolute(12.0),
                stroke: Length::Absolute(140.0),
                jaw_depth: Length::FractionOfRMax(0.3),
                approach_gap: Length::Absolute(0.5),
                closing_force: 2.5,
                mu: 0.4,
            },
            ..PlanConfig::default()
        };
        assert_eq!(
            parameters_from_wire(&parameters_to_wire(&config)).expect("valid"),
            config
        );
        // Each search's own settings, and none of the others'.
        for strategy in [
            Strategy::Race(grasp_core::plan::race::RaceConfig {
                epsilon: 0.1,
                ..Default::default()
            }),
            Strategy::Thompson(grasp_core::plan::thompson::ThompsonConfig {
                top: 3,
                ..Default::default()
            }),
        ] {
            let searching = PlanConfig {
                schedule: Vec::new(),
                strategy,
                ..PlanConfig::default()
            };
            let wire = parameters_to_wire(&searching);
            assert_eq!(wire.elimination, None);
            assert_eq!(
                wire.top.is_some(),
                matches!(strategy, Strategy::Thompson(_))
            );
            assert_eq!(
                wire.epsilon.is_some(),
                matches!(strategy, Strategy::Race(_))
            );
            assert_eq!(parameters_from_wire(&wire).expect("valid"), searching);
        }
        let context = JobContext::new(&part, &config).expect("context");
        let active: Vec<usize> = (0..context.candidates.grasps.len()).step_by(3).collect();
        let shard = context.evaluate_shard(3, 11, &active);
        assert_eq!(
            shard_from_wire(&shard_to_wire(&shard, 5)).expect("valid"),
            shard
        );
    }

    #[test]
    fn unset_means_the_default() {
        assert_eq!(
            parameters_from_wire(&v2::Parameters::default()),
            Ok(PlanConfig::default())
        );
        let (part, config) = job_from_wire(
            Some(&v2::Part {
                name: "square".into(),
                vertices: [(0.0, 0.0), (10.0, 0.0), (10.0, 10.0), (0.0, 10.0)]
                    .iter()
                    .map(|&(x, y)| v2::Point { x, y })
                    .collect(),
                ..v2::Part::default()
            }),
            None,
        )
        .expect("a part alone is a job");
        assert_eq!(config, PlanConfig::default());
        assert_eq!(part.tolerance(), ToleranceSpec::default());
        assert_eq!(part.to_spec().units, DEFAULT_UNITS);
        let only_n = v2::Parameters {
            perturbations: Some(7),
            mu: Some(0.3),
            ..v2::Parameters::default()
        };
        let config = parameters_from_wire(&only_n).expect("valid");
        assert_eq!((config.perturbations(), config.gripper.mu), (7, 0.3));
        assert_eq!(
            sim_config_from_wire(Some(&v2::SimConfig::default())),
            Ok(SimConfig::default())
        );
    }

    #[test]
    fn bad_parameters_name_their_wire_field() {
        let field = |p: v2::Parameters| {
            parameters_from_wire(&p)
                .expect_err("refused")
                .field()
                .to_owned()
        };
        let cases = [
            (
                v2::Parameters {
                    mu: Some(-1.0),
                    ..Default::default()
                },
                "parameters.mu",
            ),
            (
                v2::Parameters {
                    jaw: Some(v2::parameters::Jaw::JawWidthAbs(-2.0)),
                    ..Default::default()
                },
                "parameters.jaw_width_abs",
            ),
            (
                v2::Parameters {
                    angle_list: vec![95.0],
                    ..Default::default()
                },
                "parameters.angle_list",
            ),
            (
                v2::Parameters {
                    angle_list: vec![5.0],
                    angles: Some(3),
                    ..Default::default()
                },
                "parameters.angle_list",
            ),
            (
                v2::Parameters {
                    perturbations: Some(5),
                    schedule: vec![2, 2],
                    ..Default::default()
                },
                "parameters.perturbations",
            ),
            (
                v2::Parameters {
                    angle_margin: Some(90.0),
                    ..Default::default()
                },
                "parameters.angle_margin",
            ),
            (
                v2::Parameters {
                    strategy: v2::Strategy::Thompson as i32,
                    top: Some(0),
                    ..Default::default()
                },
                "parameters.top",
            ),
            (
                v2::Parameters {
                    strategy: v2::Strategy::Race as i32,
                    top: Some(2),
                    ..Default::default()
                },
                "parameters.top",
            ),
        ];
        for (parameters, expected) in cases {
            assert_eq!(field(parameters), expected);
        }
        let zero_step = v2::SimConfig {
            time_step: Some(0.0),
            ..Default::default()
        };
        assert!(sim_config_from_wire(Some(&zero_step)).is_err());
        // The gripper's numbers left the simulation's constants: sent there, they are refused
        // naming the parameter that took their place, not ignored.
        let old_stroke = v2::SimConfig {
            max_push_travel: Some(7.0),
            ..Default::default()
        };
        let error = sim_config_from_wire(Some(&old_stroke)).expect_err("refused");
        assert!(
            error.to_string().contains("config.max_push_travel")
                && error.to_string().contains("parameters.stroke"),
            "{error}"
        );
        let zero_stroke = v2::Parameters {
            stroke_length: Some(v2::parameters::StrokeLength::Stroke(0.0)),
            ..Default::default()
        };
        assert!(matches!(
            parameters_from_wire(&zero_stroke),
            Err(InvalidMessage::Invalid { field, .. }) if field == "parameters.stroke"
        ));
        assert!(matches!(
            reduction_from_wire(v2::Mode::Async as i32, None, &PlanConfig::default()),
            Err(InvalidMessage::Invalid { field, .. }) if field == "mode"
        ));
        assert!(reduction_from_wire(17, None, &PlanConfig::default()).is_err());
        assert_eq!(
            reduction_from_wire(v2::Mode::Unspecified as i32, None, &PlanConfig::default()),
            Ok(Reduction::Sync)
        );
    }

    #[test]
    fn the_typed_result_carries_the_plans_numbers() {
        let part = l_bracket();
        let config = PlanConfig {
            schedule: vec![40],
            ..PlanConfig::default()
        };
        let result = plan(
            &part,
            &config,
            grasp_core::plan::PlanOutputs { matrix: true },
            &|_| {},
        )
        .expect("plan");
        let wire = plan_result_to_wire(&result, &[], true);
        assert_eq!(wire.grasps.len(), result.grasps.len());
        assert_eq!(wire.best.map(|b| b.id as usize), result.best);
        assert_eq!(wire.q_star, result.q_star);
        for (g, r) in wire.grasps.iter().zip(&result.grasps) {
            assert_eq!((g.successes, g.trials, g.q), (r.successes, r.trials, r.q()));
            let failed: u64 = g.failures.values().sum();
            let succeeded: u64 = g.successes_by_mode.values().sum();
            assert_eq!(failed + succeeded, g.trials, "grasp {}", g.id);
            assert_ne!(g.jaw_side, v2::JawSide::Unspecified as i32);
        }
        let matrix = result.matrix.as_ref().expect("kept");
        for chunk_bytes in [1, 7, 100, 1 << 20] {
            let mut assembly = MatrixAssembly::default();
            for chunk in matrix_chunks(matrix, chunk_bytes) {
                assembly.push(chunk).expect("in order");
            }
            assert_eq!(&assembly.finish().expect("whole"), matrix, "{chunk_bytes}");
        }
        let mut chunks = matrix_chunks(matrix, 100);
        let first = chunks.next().expect("a chunk");
        let mut short = MatrixAssembly::default();
        short.push(first.clone()).expect("first");
        assert!(short.finish().is_err(), "a short matrix is refused");
        let mut repeated = MatrixAssembly::default();
        repeated.push(first.clone()).expect("first");
        assert!(repeated.push(first).is_err(), "a repeated chunk is refused");
    }
}
