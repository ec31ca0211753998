//! Benchmarks of the foundation's hot paths on the 20-edge example part `flange-plate`:
//! f_C (first contact) and perturbation sampling. Run with `cargo bench -p grasp-core`.

use std::hint::black_box;

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use grasp_core::LENGTH_TOLERANCE_FRACTION;
use grasp_core::candidates::{CandidateConfig, generate_candidates};
use grasp_core::contact::{Jaw, first_contact};
use grasp_core::evaluate::{Evaluator, Scratch};
use grasp_core::gripper::GripperConfig;
use grasp_core::model::{ClosureOptions, Margins, ModelConfig};
use grasp_core::part::Part;
use grasp_core::sampling::{PerturbationSampler, PerturbedPart, SamplerConfig};

const FLANGE_PLATE: &str = include_str!("../../examples/parts/flange-plate.json");

fn bench(c: &mut Criterion) {
    let part = Part::from_json_str(FLANGE_PLATE).expect("example part is valid");
    assert_eq!(part.vertices().len(), 20);
    let grasps = generate_candidates(&part, &CandidateConfig::default())
        .expect("defaults")
        .grasps;
    let width = GripperConfig::default().jaw_width.resolve(part.d_max());
    let tolerance = LENGTH_TOLERANCE_FRACTION * part.r_max();
    let sampler = PerturbationSampler::new(&part, 1, SamplerConfig::default());
    let (perturbed, _) = sampler.draw(0);
    let jaws: Vec<Jaw> = grasps.iter().map(|g| Jaw::new(g, width)).collect();

    let mut group = c.benchmark_group("f_C");
    group.throughput(Throughput::Elements(jaws.len() as u64));
    group.bench_function("first_contact/flange-plate-20-edges", |b| {
        b.iter(|| {
            for jaw in &jaws {
                black_box(first_contact(
                    black_box(&perturbed.vertices),
                    jaw,
                    tolerance,
                ));
            }
        })
    });
    group.finish();

    let mut group = c.benchmark_group("sampling");
    group.throughput(Throughput::Elements(1));
    let mut buffer = PerturbedPart::default();
    let mut index = 0u64;
    group.bench_function("draw_into/flange-plate-20-vertices", |b| {
        b.iter(|| {
            index += 1;
            black_box(sampler.draw_into(black_box(index), &mut buffer));
        })
    });
    group.finish();
}

/// f_gamma on every candidate of a perturbed example part, one core: the analysis' throughput
/// in grasp evaluations per second.
fn bench_evaluation(c: &mut Criterion) {
    let mut group = c.benchmark_group("f_gamma");
    for (name, text) in [
        ("flange-plate", FLANGE_PLATE),
        (
            "l-bracket",
            include_str!("../../examples/parts/l-bracket.json"),
        ),
        (
            "curved-arm",
            include_str!("../../examples/parts/curved-arm.json"),
        ),
    ] {
        let part = Part::from_json_str(text).expect("example part is valid");
        let grasps = generate_candidates(&part, &CandidateConfig::default())
            .expect("defaults")
            .grasps;
        let config = ModelConfig::new(
            &part,
            &GripperConfig::default(),
            &Margins::default(),
            ClosureOptions::default(),
        )
        .expect("defaults");
        let evaluator = Evaluator::new(&grasps, config);
        let sampler = PerturbationSampler::new(&part, 1, SamplerConfig::default());
        let perturbations: Vec<PerturbedPart> = (0..64).map(|k| sampler.draw(k).0).collect();
        let active: Vec<usize> = (0..grasps.len()).collect();
        let mut scratch = Scratch::default();
        let mut outcomes = Vec::new();
        group.throughput(Throughput::Elements(
            (grasps.len() * perturbations.len()) as u64,
        ));
        group.bench_function(format!("{name}-{}-edges", part.vertices().len()), |b| {
            b.iter(|| {
                for p in &perturbations {
                    evaluator.evaluate(&p.vertices, p.com, &active, &mut scratch, &mut outcomes);
                    black_box(&outcomes);
                }
            })
        });
    }
    group.finish();
}

criterion_group!(benches, bench, bench_evaluation);
criterion_main!(benches);
