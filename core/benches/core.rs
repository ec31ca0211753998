//! Benchmarks of the foundation's hot paths on the 20-edge example part `flange-plate`:
//! f_C (first contact) and perturbation sampling. Run with `cargo bench -p grasp-core`.

use std::hint::black_box;

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use grasp_core::LENGTH_TOLERANCE_FRACTION;
use grasp_core::candidates::{CandidateConfig, generate_candidates};
use grasp_core::contact::{Jaw, first_contact};
use grasp_core::gripper::GripperConfig;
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

criterion_group!(benches, bench);
criterion_main!(benches);
