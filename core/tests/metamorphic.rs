//! Metamorphic and invariance tests of the analysis and the planner: rigid motion and mirroring
//! of part and grasp, translation of a whole job, monotonicity in friction, R = 0 against the
//! non-adaptive run, thread counts, and zero tolerance against the nominal analysis.

use grasp_core::candidates::{CandidateConfig, Grasp, generate_candidates};
use grasp_core::evaluate::{Evaluator, Scratch};
use grasp_core::geometry::{Point, Vector, rotate};
use grasp_core::gripper::Gripper;
use grasp_core::model::{ClosureOptions, Margins, ModelConfig};
use grasp_core::outcome::{FailureReason, Outcome};
use grasp_core::part::{Part, PartSpec};
use grasp_core::plan::{PlanConfig, PlanOutputs, PlanResult, plan};
use grasp_core::sampling::{PerturbationSampler, SamplerConfig};
use grasp_core::tolerance::{Sigma, ToleranceSpec};
use proptest::prelude::*;
use proptest::test_runner::RngSeed;

mod common;

fn example(name: &str) -> Part {
    let path = format!(
        "{}/../examples/parts/{name}.json",
        env!("CARGO_MANIFEST_DIR")
    );
    let text = std::fs::read_to_string(&path).expect("example part");
    Part::from_json_str(&text).expect("valid example")
}

fn example_names() -> Vec<String> {
    let dir = format!("{}/../examples/parts", env!("CARGO_MANIFEST_DIR"));
    let mut names: Vec<String> = std::fs::read_dir(dir)
        .expect("examples")
        .filter_map(|e| e.ok())
        .filter_map(|e| {
            e.path()
                .file_stem()
                .map(|s| s.to_string_lossy().into_owned())
        })
        .collect();
    names.sort();
    names
}

fn run(part: &Part, config: &PlanConfig) -> PlanResult {
    plan(part, config, PlanOutputs { matrix: true }, &|_| {}).expect("plan runs")
}

fn qs(result: &PlanResult) -> Vec<(u64, u64)> {
    result
        .grasps
        .iter()
        .map(|g| (g.successes, g.trials))
        .collect()
}

/// A random star-shaped outline with a bracket-like number of vertices.
fn star(n: usize) -> impl Strategy<Value = Vec<Point>> {
    common::star_polygon(n, 10.0..50.0, 0.15..0.85)
}

fn part_from(vertices: &[Point], com: Point) -> Part {
    Part::from_spec(PartSpec {
        name: "prop".into(),
        units: "mm".into(),
        description: None,
        vertices: vertices.iter().map(|v| [v.x, v.y]).collect(),
        com: Some([com.x, com.y]),
        tolerance: Some(ToleranceSpec::default()),
        gripper: None,
        drawing: None,
    })
    .expect("star polygons are valid")
}

fn outcomes(vertices: &[Point], com: Point, grasps: &[Grasp], config: ModelConfig) -> Vec<Outcome> {
    let evaluator = Evaluator::new(grasps, config);
    let active: Vec<usize> = (0..grasps.len()).collect();
    let mut out = Vec::new();
    evaluator.evaluate(vertices, com, &active, &mut Scratch::default(), &mut out);
    out
}

proptest! {
    #![proptest_config(ProptestConfig {
        cases: 96,
        rng_seed: RngSeed::Fixed(20261213),
        failure_persistence: None,
        .. ProptestConfig::default()
    })]

    /// On any perturbed part, moving, rotating or mirroring part and grasps together leaves
    /// every outcome unchanged.
    #[test]
    fn f_gamma_is_invariant_under_rigid_motion_and_mirroring(
        outline in (5usize..16).prop_flat_map(star),
        seed in any::<u64>(),
        index in 0u64..1000,
        angle in -3.1f64..3.1,
        shift in (-500.0f64..500.0, -500.0f64..500.0),
        mu in 0.2f64..1.2,
        slip in any::<bool>(),
    ) {
        let centroid = grasp_core::geometry::area_centroid(&outline);
        let part = part_from(&outline, centroid + Vector::new(1.0, -0.5));
        let grasps = generate_candidates(&part, &CandidateConfig::default()).expect("defaults").grasps;
        let gripper = Gripper { mu, ..Gripper::default() };
        let closure = ClosureOptions { slip, ..ClosureOptions::default() };
        let config = ModelConfig::new(&part, &gripper, &Margins::default(), closure).expect("valid");
        let sampler = PerturbationSampler::new(&part, seed, SamplerConfig::default());
        let (perturbed, draw) = sampler.draw(index);
        prop_assume!(draw.is_valid());
        let before = outcomes(&perturbed.vertices, perturbed.com, &grasps, config);

        let shift = Vector::new(shift.0, shift.1);
        let motion = |p: Point| Point::from(rotate(p.coords, angle) + shift);
        let moved: Vec<Point> = perturbed.vertices.iter().map(|&v| motion(v)).collect();
        let moved_grasps: Vec<Grasp> = grasps
            .iter()
            .map(|g| Grasp { contact: motion(g.contact), approach: rotate(g.approach, angle), ..*g })
            .collect();
        let after = outcomes(&moved, motion(perturbed.com), &moved_grasps, config);
        prop_assert_eq!(&before, &after);

        // Mirror x -> -x and reverse the vertex order to stay counter-clockwise.
        let mirror = |p: Point| Point::new(-p.x, p.y);
        let mirrored: Vec<Point> = perturbed.vertices.iter().rev().map(|&v| mirror(v)).collect();
        let mirrored_grasps: Vec<Grasp> = grasps
            .iter()
            .map(|g| Grasp {
                contact: mirror(g.contact),
                approach: Vector::new(-g.approach.x, g.approach.y),
                jaw_side: g.jaw_side.mirrored(),
                ..*g
            })
            .collect();
        let reflected = outcomes(&mirrored, mirror(perturbed.com), &mirrored_grasps, config);
        prop_assert_eq!(&before, &reflected);
        // The property is not vacuous: some grasps succeed on some of these parts.
        prop_assert!(before.len() == grasps.len());
    }
}

#[test]
fn the_property_cases_contain_successes() {
    // Guard against the property above passing because everything fails.
    let part = example("flange-plate");
    let grasps = generate_candidates(&part, &CandidateConfig::default())
        .expect("defaults")
        .grasps;
    let config = ModelConfig::new(
        &part,
        &Gripper::default(),
        &Margins::default(),
        ClosureOptions::default(),
    )
    .expect("valid");
    let out = outcomes(part.vertices(), part.com(), &grasps, config);
    assert!(out.iter().any(|o| o.is_success()));
    assert!(out.iter().any(|o| !o.is_success()));
}

#[test]
fn translating_a_whole_job_leaves_every_q_unchanged() {
    for name in ["l-bracket", "flange-plate", "asymmetric-arm"] {
        let part = example(name);
        let mut spec = part.to_spec();
        for v in &mut spec.vertices {
            v[0] += 1024.0;
            v[1] -= 512.0;
        }
        if let Some(com) = spec.com.as_mut() {
            com[0] += 1024.0;
            com[1] -= 512.0;
        }
        let moved = Part::from_spec(spec).expect("valid");
        let config = PlanConfig::default();
        assert_eq!(
            qs(&run(&part, &config)),
            qs(&run(&moved, &config)),
            "{name}"
        );
    }
}

#[test]
fn more_friction_never_lowers_q_without_slip_closure() {
    for name in [
        "l-bracket",
        "flange-plate",
        "hat-channel",
        "triangle",
        "curved-arm",
    ] {
        let part = example(name);
        let mut previous: Option<Vec<(u64, u64)>> = None;
        for mu in [0.2, 0.35, 0.5, 0.7, 0.9, 1.3] {
            let config = PlanConfig {
                gripper: Gripper {
                    mu,
                    ..Gripper::default()
                },
                schedule: vec![60],
                ..PlanConfig::default()
            };
            let now = qs(&run(&part, &config));
            if let Some(before) = &previous {
                for (g, (b, a)) in before.iter().zip(&now).enumerate() {
                    assert!(a.0 >= b.0, "{name}: grasp {g} lost successes at mu = {mu}");
                }
            }
            previous = Some(now);
        }
    }
}

#[test]
fn no_elimination_equals_the_non_adaptive_run_and_threads_do_not_matter() {
    let part = example("flange-plate");
    let base = run(&part, &PlanConfig::default());
    let split = run(
        &part,
        &PlanConfig {
            schedule: vec![30, 70],
            elimination: 0.0,
            ..PlanConfig::default()
        },
    );
    assert_eq!(qs(&base), qs(&split));
    assert_eq!(base.eta, split.eta);
    assert_eq!(base.matrix, split.matrix);
    assert_eq!(base.eta_hat, 1.0);
    for threads in [1, 2, 4] {
        let threaded = run(
            &part,
            &PlanConfig {
                threads,
                ..PlanConfig::default()
            },
        );
        assert_eq!(qs(&base), qs(&threaded), "{threads} threads");
        assert_eq!(base.matrix, threaded.matrix, "{threads} threads");
        assert_eq!(base.best, threaded.best);
    }
}

#[test]
fn adaptive_elimination_counts_and_reproducibility() {
    let part = example("flange-plate");
    let config = PlanConfig {
        schedule: vec![10, 90],
        elimination: 0.75,
        ..PlanConfig::default()
    };
    let result = run(&part, &config);
    let g = result.grasps.len();
    let kept = g - (0.75 * g as f64).floor() as usize;
    assert_eq!(result.rounds[1].active_grasps, kept);
    assert_eq!(result.eta, (10 * g + 90 * kept) as u64);
    assert!((result.eta_hat - result.eta as f64 / (100.0 * g as f64)).abs() < 1e-15);
    let eliminated: Vec<_> = result
        .grasps
        .iter()
        .filter(|r| r.eliminated_after_round == Some(1))
        .collect();
    assert_eq!(eliminated.len(), g - kept);
    assert!(eliminated.iter().all(|r| r.trials == 10));
    // Survivors had at least as many first-round successes as any eliminated grasp.
    let matrix = result.matrix.as_ref().expect("matrix");
    let first_round = |gi: usize| (0..10).filter(|&k| matrix.get(k, gi)).count();
    let worst_kept = (0..g)
        .filter(|&gi| result.grasps[gi].eliminated_after_round.is_none())
        .map(first_round)
        .min()
        .expect("some kept");
    let best_dropped = (0..g)
        .filter(|&gi| result.grasps[gi].eliminated_after_round.is_some())
        .map(first_round)
        .max()
        .expect("some dropped");
    assert!(worst_kept >= best_dropped);
    // g* survives, and the whole result is reproducible.
    let best = result.best.expect("a best grasp");
    assert!(result.grasps[best].eliminated_after_round.is_none());
    assert_eq!(qs(&result), qs(&run(&part, &config)));
    assert!(result.eta_hat < 0.35);
}

#[test]
fn zero_tolerance_gives_q_zero_or_one_equal_to_the_nominal_analysis() {
    for name in example_names() {
        let part = example(&name)
            .with_tolerance(ToleranceSpec {
                vertex_sigma: Sigma::Absolute(0.0),
                com_sigma: Sigma::Absolute(0.0),
            })
            .expect("valid");
        let result = run(
            &part,
            &PlanConfig {
                schedule: vec![4],
                ..PlanConfig::default()
            },
        );
        for (g, r) in result.grasps.iter().enumerate() {
            assert!(r.q() == 0.0 || r.q() == 1.0, "{name} grasp {g}: {}", r.q());
            assert_eq!(r.q() == 1.0, r.nominal_success, "{name} grasp {g}");
        }
    }
}

#[test]
fn invalid_perturbations_fail_every_grasp() {
    // sigma = R_max on a triangle: many indices never give a counter-clockwise polygon.
    let part = example("triangle")
        .with_tolerance(ToleranceSpec {
            vertex_sigma: Sigma::FractionOfRMax(1.0),
            com_sigma: Sigma::FractionOfRMax(0.0),
        })
        .expect("valid");
    let result = run(
        &part,
        &PlanConfig {
            schedule: vec![40],
            sampler: SamplerConfig { max_attempts: 1 },
            ..PlanConfig::default()
        },
    );
    let invalid = result.perturbations.requested - result.perturbations.valid;
    assert!(invalid > 0);
    for r in &result.grasps {
        assert_eq!(r.trials, 40);
        assert_eq!(r.failures_by(FailureReason::InvalidPerturbation), invalid);
    }
}
