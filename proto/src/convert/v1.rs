//! Version 1's conversions, for the v1 services kept for existing clients. v1 has no "unset":
//! every field is required and checked. Shard answers are the same messages as v2's on the
//! wire, so a v1 server answers with [`super::transcode`] of its v2 answer.

use grasp_core::candidates::CandidateConfig;
use grasp_core::gripper::{Gripper, JawWidth, Length};
use grasp_core::model::{ClosureOptions, Margins};
use grasp_core::part::{Part, PartSpec};
use grasp_core::plan::{PlanConfig, Reduction, ReductionKind, Strategy};
use grasp_core::sampling::SamplerConfig;
use grasp_core::tolerance::{Sigma, ToleranceSpec};
use grasp_sim::config::SimConfig;
use grasp_sim::simulate::JawSetup;

use super::{InvalidMessage, invalid, missing};
use crate::v1;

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
        // The wire carries the geometry only: a drawing's record stays with its client.
        gripper: None,
        drawing: None,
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
    Reduction::new(kind, first, config.fixed_rounds()).map_err(|e| invalid("mode", e))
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
        friction: config.gripper.mu,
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
        // v1's gripper is its jaw width and mu here, and its stroke, approach gap and
        // closing force in the simulation's constants (`sim_config_from_wire`).
        gripper: Gripper {
            jaw_width,
            mu: p.friction,
            ..Gripper::default()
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
        // v1 knows only the schedule.
        strategy: Strategy::Schedule,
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

/// The simulation's constants on the wire, with the gripper's numbers v1 keeps among them
/// (R_max units): every field, always.
pub fn sim_config_to_wire(c: &SimConfig, jaws: &JawSetup) -> v1::SimConfig {
    let count = |n: usize| u32::try_from(n).unwrap_or(u32::MAX);
    v1::SimConfig {
        time_step: c.time_step,
        solver_iterations: count(c.solver_iterations),
        support_points: count(c.support_points),
        table_friction: c.table_friction,
        friction_smoothing: c.friction_smoothing,
        approach_gap: jaws.approach_gap,
        settle_travel: c.settle_travel,
        settle_rotation: c.settle_rotation,
        settle_slip: c.settle_slip,
        max_push_travel: jaws.stroke,
        grip_force: jaws.closing_force,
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

/// The simulation's constants from the wire, checked (the error names the field); the
/// gripper's numbers among them (R_max units) go into `gripper`.
pub fn sim_config_from_wire(
    c: &v1::SimConfig,
    gripper: &mut Gripper,
) -> Result<SimConfig, InvalidMessage> {
    gripper.approach_gap = Length::FractionOfRMax(c.approach_gap);
    gripper.stroke = Length::FractionOfRMax(c.max_push_travel);
    gripper.closing_force = c.grip_force;
    gripper.validate().map_err(|e| invalid("config", e))?;
    let config = SimConfig {
        time_step: c.time_step,
        solver_iterations: c.solver_iterations as usize,
        support_points: c.support_points as usize,
        table_friction: c.table_friction,
        friction_smoothing: c.friction_smoothing,
        settle_travel: c.settle_travel,
        settle_rotation: c.settle_rotation,
        settle_slip: c.settle_slip,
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn part_and_parameters_round_trip() {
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
            Err(InvalidMessage::Invalid { field, .. }) if field == "parameters.friction"
        ));
        // In v1 a zero is a value: `friction: 0` is a frictionless gripper (docs/api.md).
        p.friction = 0.0;
        let frictionless = parameters_from_wire(&p).expect("friction 0 is a value");
        assert_eq!(frictionless.gripper.mu, 0.0);
        p.friction = 0.7;
        p.jaw_width = None;
        assert_eq!(
            parameters_from_wire(&p).map(|_| ()),
            Err(missing("parameters.jaw_width"))
        );
    }

    #[test]
    fn simulation_config_survives_the_wire_and_zeros_are_refused() {
        let config = grasp_sim::config::SimConfig {
            time_step: 0.0025,
            support_points: 40,
            ..grasp_sim::config::SimConfig::default()
        };
        // The stroke, approach gap and closing force travel among v1's constants, in R_max.
        let jaws = JawSetup {
            width: 0.5,
            depth: 0.25,
            stroke: 7.0,
            approach_gap: 0.05,
            closing_force: 3.0,
            mu: 0.7,
        };
        let mut gripper = Gripper::default();
        assert_eq!(
            sim_config_from_wire(&sim_config_to_wire(&config, &jaws), &mut gripper),
            Ok(config)
        );
        assert_eq!(
            (gripper.stroke, gripper.approach_gap, gripper.closing_force),
            (
                Length::FractionOfRMax(7.0),
                Length::FractionOfRMax(0.05),
                3.0
            )
        );
        let zeroed = v1::SimConfig {
            max_push_travel: 2.0,
            grip_force: 5.0,
            ..v1::SimConfig::default()
        };
        let error = sim_config_from_wire(&zeroed, &mut gripper)
            .unwrap_err()
            .to_string();
        assert!(
            error.contains("config") && error.contains("sim-time-step"),
            "{error}"
        );
        let no_stroke = v1::SimConfig::default();
        let error = sim_config_from_wire(&no_stroke, &mut gripper)
            .unwrap_err()
            .to_string();
        assert!(error.contains("stroke"), "{error}");
    }
}
