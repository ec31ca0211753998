//! The model's outcomes, pinned: a large random sample of (part, perturbation, grasp) outcomes
//! over every example part and three model configurations, compared with the sample recorded
//! in `tests/golden/outcomes.txt`. A change that only makes the evaluation faster (pruning,
//! batching, reordering) must leave every outcome (success and its closure mode, or failure and
//! its reason) exactly as it was; one that changes the model on purpose regenerates the file:
//!
//! ```text
//! GRASP_REGENERATE_OUTCOMES=1 cargo test -p grasp-core --test outcome_sample
//! ```
//!
//! and says so in its commit, with the model version bumped.
//!
//! Each line is `part config index successes digest`: the perturbation index's outcomes on every
//! candidate, as their codes in candidate order, summarised by the number of successes and a
//! 64-bit FNV-1a digest of the codes, so a difference names the part, the configuration and the
//! perturbation.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use grasp_core::evaluate::{Evaluator, Scratch};
use grasp_core::gripper::{Gripper, JawWidth};
use grasp_core::model::ClosureOptions;
use grasp_core::outcome::{FailureReason, Outcome};
use grasp_core::part::Part;
use grasp_core::plan::{JobContext, PlanConfig};
use grasp_core::sampling::PerturbedPart;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Uniform};

/// Perturbation indices sampled per part and configuration, drawn from `[0, INDEX_RANGE)`.
const INDICES_PER_PART: usize = 60;
const INDEX_RANGE: u64 = 2_000_000;

fn golden_path() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/golden/outcomes.txt")
}

fn example_parts() -> Vec<(String, Part)> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../examples/parts");
    let mut files: Vec<PathBuf> = std::fs::read_dir(&dir)
        .expect("examples/parts")
        .map(|entry| entry.expect("directory entry").path())
        .filter(|path| path.extension().is_some_and(|e| e == "json"))
        .collect();
    files.sort();
    files
        .into_iter()
        .map(|path| {
            let name = path
                .file_stem()
                .expect("file name")
                .to_string_lossy()
                .into_owned();
            let text = std::fs::read_to_string(&path).expect("readable part");
            (
                name,
                Part::from_json_str(&text).expect("valid example part"),
            )
        })
        .collect()
}

/// The configurations sampled: the defaults, slip closure with a wide low-friction jaw, and the
/// strict vertex closure with a narrow jaw and a short stroke, so that every push case and
/// closure mode is reached on some part.
fn configurations() -> Vec<(&'static str, PlanConfig)> {
    let defaults = PlanConfig::default();
    let wide = PlanConfig {
        gripper: Gripper {
            jaw_width: JawWidth::FractionOfDMax(0.4),
            mu: 0.3,
            ..Gripper::default()
        },
        closure: ClosureOptions {
            slip: true,
            strict_vertex: false,
        },
        seed: 17,
        ..PlanConfig::default()
    };
    let narrow = PlanConfig {
        gripper: Gripper {
            jaw_width: JawWidth::FractionOfDMax(0.12),
            mu: 1.0,
            stroke: grasp_core::gripper::Length::FractionOfRMax(0.5),
            ..Gripper::default()
        },
        closure: ClosureOptions {
            slip: false,
            strict_vertex: true,
        },
        seed: 29,
        ..PlanConfig::default()
    };
    vec![
        ("default", defaults),
        ("wide-slip", wide),
        ("narrow-strict", narrow),
    ]
}

/// One sampled line's summary.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Summary {
    successes: usize,
    digest: u64,
}

fn fnv1a(bytes: impl IntoIterator<Item = u8>) -> u64 {
    bytes.into_iter().fold(0xcbf2_9ce4_8422_2325, |hash, byte| {
        (hash ^ u64::from(byte)).wrapping_mul(0x0000_0100_0000_01b3)
    })
}

/// Every sampled line, keyed by (part, configuration, index).
fn sample() -> BTreeMap<(String, String, u64), Summary> {
    let mut lines = BTreeMap::new();
    for (part_name, part) in example_parts() {
        for (config_name, config) in configurations() {
            let context = JobContext::new(&part, &config).expect("valid job");
            let grasps = &context.candidates.grasps;
            // The job's evaluator (first contacts from the nominal bounds) and the plain one
            // (every edge visited) must agree on every outcome.
            let fast = context.evaluator();
            let plain = Evaluator::new(grasps, context.model);
            let active: Vec<usize> = (0..grasps.len()).collect();
            let mut plain_outcomes = Vec::new();
            let mut scratch = Scratch::default();
            let mut perturbed = PerturbedPart::default();
            let mut outcomes = Vec::new();
            // The indices of a line depend on its part and configuration only.
            let mut rng =
                ChaCha8Rng::seed_from_u64(fnv1a(format!("{part_name}/{config_name}").bytes()));
            let indices = Uniform::new(0, INDEX_RANGE).expect("a range");
            for _ in 0..INDICES_PER_PART {
                let index = indices.sample(&mut rng);
                let draw = context.sampler.draw_into(index, &mut perturbed);
                if draw.is_valid() {
                    fast.evaluate(
                        &perturbed.vertices,
                        perturbed.com,
                        &active,
                        &mut scratch,
                        &mut outcomes,
                    );
                    plain.evaluate(
                        &perturbed.vertices,
                        perturbed.com,
                        &active,
                        &mut scratch,
                        &mut plain_outcomes,
                    );
                    assert_eq!(
                        outcomes, plain_outcomes,
                        "{part_name} {config_name} perturbation {index}: the job's evaluator \
                         and the plain one disagree"
                    );
                } else {
                    outcomes.clear();
                    outcomes.resize(
                        active.len(),
                        Outcome::Failure(FailureReason::InvalidPerturbation),
                    );
                }
                let summary = Summary {
                    successes: outcomes.iter().filter(|o| o.is_success()).count(),
                    digest: fnv1a(outcomes.iter().map(|o| o.code())),
                };
                lines.insert((part_name.clone(), config_name.to_string(), index), summary);
            }
        }
    }
    lines
}

fn render(lines: &BTreeMap<(String, String, u64), Summary>) -> String {
    let mut text =
        String::from("# part config index successes digest: see core/tests/outcome_sample.rs\n");
    for ((part, config, index), summary) in lines {
        text.push_str(&format!(
            "{part} {config} {index} {} {:016x}\n",
            summary.successes, summary.digest
        ));
    }
    text
}

fn parse(text: &str) -> BTreeMap<(String, String, u64), Summary> {
    text.lines()
        .filter(|line| !line.starts_with('#') && !line.trim().is_empty())
        .map(|line| {
            let fields: Vec<&str> = line.split_whitespace().collect();
            let [part, config, index, successes, digest] = fields[..] else {
                panic!("golden line {line:?} has not five fields");
            };
            let summary = Summary {
                successes: successes.parse().expect("successes"),
                digest: u64::from_str_radix(digest, 16).expect("digest"),
            };
            let index = index.parse().expect("index");
            ((part.to_string(), config.to_string(), index), summary)
        })
        .collect()
}

#[test]
fn every_sampled_outcome_is_the_recorded_one() {
    let lines = sample();
    if std::env::var_os("GRASP_REGENERATE_OUTCOMES").is_some() {
        std::fs::write(golden_path(), render(&lines)).expect("write the golden sample");
        return;
    }
    let recorded = parse(
        &std::fs::read_to_string(golden_path())
            .expect("tests/golden/outcomes.txt (regenerate: see this file's header)"),
    );
    assert_eq!(
        recorded.keys().collect::<Vec<_>>(),
        lines.keys().collect::<Vec<_>>(),
        "the sampled (part, config, index) lines differ from the recorded ones: an example \
         part was added or removed; regenerate the sample"
    );
    let changed: Vec<String> = lines
        .iter()
        .filter(|(key, summary)| recorded[*key] != **summary)
        .map(|((part, config, index), summary)| {
            let before = recorded[&(part.clone(), config.clone(), *index)];
            format!(
                "{part} {config} perturbation {index}: {} successes, recorded {}",
                summary.successes, before.successes
            )
        })
        .collect();
    assert!(
        changed.is_empty(),
        "{} of {} sampled perturbations changed outcome:\n{}",
        changed.len(),
        lines.len(),
        changed.join("\n")
    );
    // The sample is large (every example part, every configuration) and holds successes.
    assert!(
        lines.len() >= 3000,
        "only {} sampled perturbations",
        lines.len()
    );
    assert!(lines.values().filter(|s| s.successes > 0).count() > lines.len() / 4);
}
