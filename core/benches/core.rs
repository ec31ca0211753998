//! Benchmarks of the foundation's hot paths on the 20-edge example part `flange-plate`:
//! f_C (first contact) and perturbation sampling. Run with `cargo bench -p grasp-core`.

use std::hint::black_box;

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use grasp_core::LENGTH_TOLERANCE_FRACTION;
use grasp_core::candidates::{CandidateConfig, generate_candidates};
use grasp_core::contact::{ContactBounds, Jaw, first_contact, first_contact_near};
use grasp_core::evaluate::Scratch;
use grasp_core::geometry::largest_displacement;
use grasp_core::gripper::Gripper;
use grasp_core::part::Part;
use grasp_core::plan::{JobContext, PlanConfig};
use grasp_core::sampling::{PerturbationSampler, PerturbedPart, SamplerConfig};

const FLANGE_PLATE: &str = include_str!("../../examples/parts/flange-plate.json");

fn bench(c: &mut Criterion) {
    let part = Part::from_json_str(FLANGE_PLATE).expect("example part is valid");
    assert_eq!(part.vertices().len(), 20);
    let grasps = generate_candidates(&part, &CandidateConfig::default())
        .expect("defaults")
        .grasps;
    let width = Gripper::default().jaw_width.resolve(part.d_max());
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
    // The planner's f_C: from each jaw's bounds on the nominal outline.
    let bounds: Vec<ContactBounds> = jaws
        .iter()
        .map(|jaw| ContactBounds::new(part.vertices(), jaw))
        .collect();
    let displacement = largest_displacement(&perturbed.vertices, part.vertices());
    group.bench_function("first_contact_near/flange-plate-20-edges", |b| {
        b.iter(|| {
            for (jaw, bounds) in jaws.iter().zip(&bounds) {
                black_box(first_contact_near(
                    black_box(&perturbed.vertices),
                    jaw,
                    tolerance,
                    bounds,
                    displacement,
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
        // The planner's evaluator, as every shard of `grasp plan` builds it.
        let context = JobContext::new(&part, &PlanConfig::default()).expect("defaults");
        let grasps = &context.candidates.grasps;
        let evaluator = context.evaluator();
        let perturbations: Vec<PerturbedPart> =
            (0..64).map(|k| context.sampler.draw(k).0).collect();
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

    // What a worker rebuilds for every shard it is sent: the candidates, the model, the
    // sampler's nearby edge pairs and the first-contact bounds.
    let mut group = c.benchmark_group("job_context");
    let part = Part::from_json_str(FLANGE_PLATE).expect("example part is valid");
    group.bench_function("new/flange-plate-20-edges", |b| {
        b.iter(|| black_box(JobContext::new(black_box(&part), &PlanConfig::default())))
    });
    group.finish();
}

/// The race's own work per round (issues 15, 28): absorbing a round and deciding, with every
/// grasp still in (the worst case: nothing ruled out or decided yet), after a history of 100
/// rows (the paper's N) and of 2000. Rounds grow with the rows (`max(20, rows / 4)`: 25 rows
/// after 100, 500 after 2000). Compare with f_gamma above: the round evaluates its rows x K.
fn bench_race(c: &mut Criterion) {
    use grasp_core::bits::BitRows;
    use grasp_core::plan::race::{Race, RaceConfig};
    let mut group = c.benchmark_group("race_round");
    for grasps in [55usize, 160] {
        for history in [100u64, 2000] {
            let config = RaceConfig {
                epsilon: 1e-6,
                delta: 0.05,
                batch: 20,
                max_perturbations: 1_000_000,
            };
            // Outcomes that keep every grasp in: all grasps alike, half the rows successes.
            let round = |(first, end): (u64, u64)| {
                let mut bits = BitRows::zeroed(end - first, grasps);
                for row in 0..end - first {
                    if (first + row).is_multiple_of(2) {
                        for g in 0..grasps {
                            bits.set(row, g);
                        }
                    }
                }
                bits
            };
            let mut race = Race::new(grasps, config).expect("valid");
            while let Some(batch) = race.next_batch().filter(|&(first, _)| first < history) {
                race.absorb(&round(batch)).expect("fits");
            }
            assert_eq!(race.contenders().len(), grasps, "nothing ruled out");
            let next = round(race.next_batch().expect("running"));
            group.throughput(Throughput::Elements(1));
            group.bench_function(format!("{grasps}-grasps-after-{history}-rows"), |b| {
                b.iter_batched(
                    || race.clone(),
                    // The race is returned, so that dropping it is not timed.
                    |mut race| {
                        race.absorb(&next).expect("fits");
                        race
                    },
                    criterion::BatchSize::SmallInput,
                )
            });
        }
    }
    group.finish();
}

/// Thompson sampling's own work per round: absorbing the round's bits and drawing the next
/// round from K Beta posteriors. Its round evaluates only `top x batch` grasps (5 x 20).
fn bench_thompson(c: &mut Criterion) {
    use grasp_core::bits::BitRows;
    use grasp_core::plan::thompson::{Thompson, ThompsonConfig};
    let mut group = c.benchmark_group("thompson_round");
    let config = ThompsonConfig {
        max_perturbations: 1_000_000,
        ..ThompsonConfig::default()
    };
    for grasps in [55usize, 160] {
        let mut search = Thompson::new(grasps, config, 1).expect("valid");
        // A history of 100 rounds, half the rows successes.
        let round = |width: usize| {
            let mut bits = BitRows::zeroed(config.batch, width);
            for row in (0..config.batch).step_by(2) {
                for g in 0..width {
                    bits.set(row, g);
                }
            }
            bits
        };
        for _ in 0..100 {
            let bits = round(search.contenders().len());
            search.absorb(&bits).expect("fits");
        }
        let next = round(search.contenders().len());
        group.throughput(Throughput::Elements(1));
        group.bench_function(format!("{grasps}-grasps"), |b| {
            b.iter_batched(
                || search.clone(),
                |mut search| {
                    search.absorb(&next).expect("fits");
                    search
                },
                criterion::BatchSize::SmallInput,
            )
        });
    }
    group.finish();
}

criterion_group!(benches, bench, bench_evaluation, bench_race, bench_thompson);
criterion_main!(benches);
