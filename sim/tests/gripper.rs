//! One gripper for every judge: the stroke sets both the model's long-push rule and the
//! simulator's push limit, and the simulator's jaws are the gripper's (docs/model.md, "The
//! gripper").

use grasp_core::candidates::{CandidateConfig, generate_candidates};
use grasp_core::gripper::{Gripper, Length};
use grasp_core::outcome::{FailureReason, Outcome};
use grasp_core::part::Part;
use grasp_core::plan::{PlanConfig, PlanOutputs, PlanResult, plan};
use grasp_core::sampling::SamplerConfig;
use grasp_sim::batch::SimulationJob;
use grasp_sim::config::SimConfig;
use grasp_sim::outcome::FailurePhase;
use grasp_sim::simulate::Trace;

fn example(name: &str) -> Part {
    let path = format!(
        "{}/../examples/parts/{name}.json",
        env!("CARGO_MANIFEST_DIR")
    );
    Part::from_json_str(&std::fs::read_to_string(path).expect("an example part"))
        .expect("a valid part")
}

fn with_stroke(stroke: Length) -> Gripper {
    Gripper {
        stroke,
        ..Gripper::default()
    }
}

fn planned(part: &Part, gripper: Gripper) -> PlanResult {
    let config = PlanConfig {
        gripper,
        schedule: vec![40],
        ..PlanConfig::default()
    };
    plan(part, &config, PlanOutputs { matrix: true }, &|_| {}).expect("plans")
}

fn long_pushes(result: &PlanResult) -> u64 {
    let code = usize::from(Outcome::Failure(FailureReason::LongPush).code());
    result.grasps.iter().map(|g| g.outcomes.codes()[code]).sum()
}

/// Every (perturbation, grasp) that succeeds under `smaller` succeeds under `larger`.
fn successes_within(smaller: &PlanResult, larger: &PlanResult) -> bool {
    let (a, b) = (
        smaller.matrix.as_ref().expect("kept"),
        larger.matrix.as_ref().expect("kept"),
    );
    (0..a.rows()).all(|row| (0..a.grasps()).all(|g| !a.get(row, g) || b.get(row, g)))
}

#[test]
fn the_stroke_is_the_models_push_travel_limit() {
    for name in ["l-bracket", "curved-arm"] {
        let part = example(name);
        let short = planned(&part, with_stroke(Length::FractionOfRMax(0.3)));
        let default = planned(&part, Gripper::default());
        let long = planned(&part, with_stroke(Length::FractionOfRMax(100.0)));
        // A push fails as long_push exactly when it needs more travel than the stroke: a
        // shorter stroke fails more pushes, and never saves a grasp a longer one loses.
        let counts = (
            long_pushes(&short),
            long_pushes(&default),
            long_pushes(&long),
        );
        assert!(
            counts.0 > counts.1 && counts.1 >= counts.2,
            "{name}: {counts:?}"
        );
        assert!(successes_within(&short, &default), "{name}");
        assert!(successes_within(&default, &long), "{name}");
        let total = |r: &PlanResult| r.grasps.iter().map(|g| g.successes).sum::<u64>();
        assert!(total(&short) < total(&long), "{name}");
        // The default stroke is 2 R_max, given as a fraction or as a length.
        let absolute = planned(&part, with_stroke(Length::Absolute(2.0 * part.r_max())));
        assert_eq!(
            absolute.matrix.as_ref().map(|m| m.bits.as_bytes().to_vec()),
            default.matrix.as_ref().map(|m| m.bits.as_bytes().to_vec()),
            "{name}"
        );
    }
}

#[test]
fn the_stroke_is_the_simulators_push_limit_and_the_jaws_are_the_grippers() {
    let part = example("rectangle");
    let grasps = generate_candidates(&part, &CandidateConfig::default())
        .expect("candidates")
        .grasps;
    let job = |gripper: Gripper| {
        SimulationJob::new(
            &part,
            grasps.clone(),
            &gripper,
            1,
            SamplerConfig::default(),
            SimConfig::default(),
        )
        .expect("a valid simulation")
    };
    let default = job(Gripper::default());
    let held = (0..grasps.len())
        .filter(|&i| default.simulate_nominal(i, None).is_success())
        .count();
    assert!(held > 0, "the rectangle has grasps that hold");
    // A stroke shorter than the travel over which a push must be steady to settle: no push
    // can settle, whatever the grasp.
    let short = job(with_stroke(Length::FractionOfRMax(0.05)));
    for i in 0..grasps.len() {
        let failure = short.simulate_nominal(i, None).failure;
        assert!(
            matches!(
                failure,
                Some(FailurePhase::PushUnsettled | FailurePhase::NoContact)
            ),
            "grasp {i}: {failure:?}"
        );
    }
    // The jaws' depth and the approach gap are the gripper's: a trace draws the jaws as
    // deep as the gripper says, and a wider gap is more travel before first contact.
    let held_grasp = (0..grasps.len())
        .find(|&i| default.simulate_nominal(i, None).is_success())
        .expect("one holds");
    let deep = job(Gripper {
        jaw_depth: Length::FractionOfRMax(0.5),
        approach_gap: Length::FractionOfRMax(0.2),
        ..Gripper::default()
    });
    let mut trace = Trace::default();
    let outcome = deep.simulate_nominal(held_grasp, Some(&mut trace));
    assert_eq!(trace.jaw_depth, 0.5);
    let before = default.simulate_nominal(held_grasp, None);
    assert!(
        outcome.steps > before.steps,
        "a wider gap takes more steps: {} against {}",
        outcome.steps,
        before.steps
    );
    // And a stroke the simulator cannot take is refused by name.
    let error = SimulationJob::new(
        &part,
        grasps.clone(),
        &with_stroke(Length::Absolute(500.0 * part.r_max())),
        1,
        SamplerConfig::default(),
        SimConfig::default(),
    )
    .expect_err("refused");
    assert_eq!(error.name, "stroke");
}
