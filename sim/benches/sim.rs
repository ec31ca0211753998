//! The cost of one simulated grasp: every candidate of three example parts on the nominal part
//! and on one perturbation, one thread. Run with `cargo bench -p grasp-sim`; the figure per
//! grasp is the time divided by the grasps (criterion's throughput line). docs/perf.md records
//! it.

use std::hint::black_box;

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use grasp_core::candidates::{CandidateConfig, generate_candidates};
use grasp_core::gripper::Gripper;
use grasp_core::part::Part;
use grasp_core::sampling::SamplerConfig;
use grasp_sim::batch::SimulationJob;
use grasp_sim::config::SimConfig;

const PARTS: [(&str, &str); 3] = [
    (
        "l-bracket",
        include_str!("../../examples/parts/l-bracket.json"),
    ),
    (
        "u-channel",
        include_str!("../../examples/parts/u-channel.json"),
    ),
    (
        "flange-plate",
        include_str!("../../examples/parts/flange-plate.json"),
    ),
];

fn bench(c: &mut Criterion) {
    let mut group = c.benchmark_group("simulate");
    group.sample_size(10);
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .expect("one thread");
    for (name, text) in PARTS {
        let part = Part::from_json_str(text).expect("example part is valid");
        let grasps = generate_candidates(&part, &CandidateConfig::default())
            .expect("defaults")
            .grasps;
        let job = SimulationJob::new(
            &part,
            grasps,
            &Gripper::default(),
            1,
            SamplerConfig::default(),
            SimConfig::default(),
        )
        .expect("defaults");
        let count = job.grasps().len();
        group.throughput(Throughput::Elements(count as u64));
        group.bench_function(format!("nominal/{name}-{count}-grasps"), |b| {
            b.iter(|| {
                for i in 0..count {
                    black_box(job.simulate_nominal(i, None));
                }
            })
        });
        group.bench_function(format!("perturbed/{name}-{count}-grasps"), |b| {
            b.iter(|| pool.install(|| black_box(job.simulate_range(0, 1, &|| false))))
        });
    }
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
