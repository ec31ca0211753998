//! Numerical convergence: halving the time step changes the outcome of at most a few percent
//! of the grasps. Every candidate of every example part, on the nominal part.

use grasp_core::candidates::{CandidateConfig, generate_candidates};
use grasp_core::gripper::Gripper;
use grasp_core::part::Part;
use grasp_core::sampling::SamplerConfig;
use grasp_sim::batch::SimulationJob;
use grasp_sim::config::SimConfig;

fn example_parts() -> Vec<Part> {
    let folder = concat!(env!("CARGO_MANIFEST_DIR"), "/../examples/parts");
    let mut paths: Vec<_> = std::fs::read_dir(folder)
        .expect("the example parts are there")
        .map(|entry| entry.expect("readable").path())
        .filter(|path| path.extension().is_some_and(|x| x == "json"))
        .collect();
    paths.sort();
    paths
        .iter()
        .map(|path| Part::from_json_str(&std::fs::read_to_string(path).unwrap()).unwrap())
        .collect()
}

#[test]
fn halving_the_time_step_changes_few_outcomes_on_the_example_parts() {
    let coarse = SimConfig::default();
    let fine = SimConfig {
        time_step: coarse.time_step / 2.0,
        ..coarse
    };
    let (mut grasps, mut changed, mut successes) = (0, 0, 0);
    for part in example_parts() {
        let candidates = generate_candidates(&part, &CandidateConfig::default())
            .unwrap()
            .grasps;
        let job = |config| {
            SimulationJob::new(
                &part,
                candidates.clone(),
                &Gripper::default(),
                1,
                SamplerConfig::default(),
                config,
            )
            .unwrap()
        };
        let (a, b) = (job(coarse), job(fine));
        for i in 0..candidates.len() {
            let (x, y) = (a.simulate_nominal(i, None), b.simulate_nominal(i, None));
            grasps += 1;
            successes += usize::from(x.is_success());
            changed += usize::from(x.is_success() != y.is_success());
        }
    }
    println!(
        "halving the time step changed {changed} of {grasps} outcomes ({successes} successes)"
    );
    assert!(grasps > 1000, "{grasps}");
    // Some grasps do succeed: the comparison is not between two all-failure runs.
    assert!(successes * 10 > grasps, "{successes} of {grasps}");
    assert!(changed * 100 <= 3 * grasps, "{changed} of {grasps} changed");
}
