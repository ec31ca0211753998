//! The result file (`result.json`, schema in docs/result.schema.json) and the success-matrix
//! file, built from a core [`PlanResult`]. The one place where core results become file formats.

use std::time::Duration;

use grasp_core::gripper::JawWidth;
use grasp_core::outcome::{ClosureMode, FailureReason};
use grasp_core::part::Part;
use grasp_core::plan::{PlanConfig, PlanResult, SearchReport, SuccessMatrix, push_case_names};
use serde_json::{Value, json};

use crate::scheduler::{AsyncReport, WorkerReport};

pub mod allocation;
pub mod physics;
mod result;
pub mod simulation;
pub mod table;
pub mod tolerance;

pub use result::{
    AsyncEntry, BestGrasp, CountsEntry, DistributedEntry, GraspEntry, NominalEntry,
    ParametersEntry, RaceEntry, ResultFile, RoundEntry, RuledOutEntry, RunEntry, ScaleEntry,
    SearchEntry, ThompsonEntry, WorkerEntry,
};

/// What the file's `format` field says.
pub const RESULT_FORMAT_NAME: &str = "grasp-plan-result";

/// Version of the result format; bump on incompatible changes.
pub const RESULT_FORMAT_VERSION: u32 = 1;

/// Magic bytes that open a success-matrix file.
pub const MATRIX_MAGIC: &[u8; 8] = b"GRASPMX1";

/// How a distributed run went, for the `run` object.
pub struct Distributed<'a> {
    pub mode: &'static str,
    pub shard_size: u64,
    pub workers: &'a [WorkerReport],
    pub async_report: Option<&'a AsyncReport>,
}

/// The result file of a plan, ready to serialize.
pub fn result_file(
    part: &Part,
    config: &PlanConfig,
    result: &PlanResult,
    distributed: Option<&Distributed>,
    evaluation: Duration,
    total: Duration,
) -> ResultFile {
    let best = result.best.map(|b| {
        let r = &result.grasps[b];
        BestGrasp {
            id: b,
            q: r.q(),
            q_lower95: r.q_lower95(),
            successes: r.successes,
            trials: r.trials,
        }
    });
    ResultFile {
        best,
        eta: result.eta,
        eta_hat: result.eta_hat,
        format: RESULT_FORMAT_NAME.to_owned(),
        grasps: grasp_entries(result),
        nominal_baseline: NominalEntry {
            among_best: result.nominal.among_best,
            mean_q_relative: result.nominal.mean_q_relative,
            successful: result.nominal.successful,
        },
        parameters: parameters_entry(part, config, result),
        part: sorted(&part.to_spec()),
        physics: None,
        perturbation_counts: CountsEntry {
            redraws: result.perturbations.redraws,
            requested: result.perturbations.requested,
            used: result.perturbations.used,
            valid: result.perturbations.valid,
        },
        push_cases: push_case_names()
            .iter()
            .zip(result.push_cases)
            .map(|(name, count)| ((*name).to_owned(), count))
            .collect(),
        q_star: result.q_star,
        rounds: result
            .rounds
            .iter()
            .map(|r| RoundEntry {
                active_grasps: r.active_grasps,
                first_index: r.first_index,
                grasps: r.grasps.clone(),
                perturbations: r.perturbations,
            })
            .collect(),
        run: run_entry(config, distributed, evaluation, total),
        scale: ScaleEntry {
            d_max: part.d_max(),
            r_max: part.r_max(),
        },
        search: search_entry(config, result),
        version: RESULT_FORMAT_VERSION,
    }
}

/// The strategy and, for a search, how it ended (read through `SearchReport`'s accessors, as
/// the wire's `Search` is).
fn search_entry(config: &PlanConfig, result: &PlanResult) -> SearchEntry {
    let mut entry = SearchEntry {
        strategy: config.strategy_kind().name().to_owned(),
        race: None,
        thompson: None,
    };
    let Some(search) = &result.search else {
        return entry;
    };
    let leader = search.leader();
    let (rounds, perturbations) = search.rounds_perturbations();
    let (batch, max_perturbations) = search.batch_budget();
    match search {
        SearchReport::Race(race) => {
            entry.race = Some(RaceEntry::new(race, result.eta));
        }
        SearchReport::Thompson(thompson) => {
            entry.thompson = Some(ThompsonEntry {
                batch,
                top: thompson.config.top,
                max_perturbations,
                leader,
                rounds,
                perturbations,
                evaluations: result.eta,
            });
        }
    }
    entry
}

/// Every candidate with its counts, in id order.
fn grasp_entries(result: &PlanResult) -> Vec<GraspEntry> {
    result
        .candidates
        .grasps
        .iter()
        .zip(&result.grasps)
        .map(|(g, r)| GraspEntry {
            approach: [g.approach.x, g.approach.y],
            contact: [g.contact.x, g.contact.y],
            edge: g.edge,
            eliminated_after_round: r.eliminated_after_round,
            failures: FailureReason::ALL
                .iter()
                .map(|&reason| (reason.name().to_owned(), r.failures_by(reason)))
                .collect(),
            id: g.id,
            jaw_side: g.jaw_side,
            nominal_success: r.nominal_success,
            phi_deg: g.phi.to_degrees(),
            q: r.q(),
            q_lower95: r.q_lower95(),
            ruled_out: result.ruled_out(g.id).map(RuledOutEntry::from),
            successes: r.successes,
            successes_by_mode: ClosureMode::ALL
                .iter()
                .map(|&mode| (mode.name().to_owned(), r.successes_by(mode)))
                .collect(),
            trials: r.trials,
        })
        .collect()
}

/// The parameters as the job used them (sigmas and jaw width resolved against the part).
fn parameters_entry(part: &Part, config: &PlanConfig, result: &PlanResult) -> ParametersEntry {
    let sigmas = part.tolerance().resolve(part.r_max());
    let jaw_width_spec = match config.gripper.jaw_width {
        JawWidth::FractionOfDMax(f) => json!({"fraction_of_d_max": f}),
        JawWidth::Absolute(a) => json!({"absolute": a}),
    };
    ParametersEntry {
        angles_deg: config.candidates.angles_deg.clone(),
        closure: sorted(&config.closure),
        com_sigma: sigmas.com,
        dc: config.candidates.filter_distance,
        elimination: config.elimination,
        gripper: Some(config.gripper),
        jaw_width: result.model.jaw_width,
        jaw_width_spec,
        jaws: Some(config.gripper.resolve(part.d_max(), part.r_max())),
        margins: sorted(&config.margins),
        max_attempts: config.sampler.max_attempts,
        mu: config.gripper.mu,
        perturbations: config.perturbations(),
        rho: config.candidates.density,
        schedule: config.schedule.clone(),
        seed: config.seed,
        vertex_sigma: sigmas.vertex,
    }
}

/// How this run went: not reproducible.
fn run_entry(
    config: &PlanConfig,
    distributed: Option<&Distributed>,
    evaluation: Duration,
    total: Duration,
) -> RunEntry {
    RunEntry {
        distributed: distributed.map(|d| DistributedEntry {
            r#async: d.async_report.map(|a| AsyncEntry {
                runtime_success_correlation: a.runtime_success_correlation,
                used: a.used.iter().map(|&(lo, hi)| [lo, hi]).collect(),
            }),
            mode: d.mode.to_owned(),
            shard_size: d.shard_size,
            workers: d
                .workers
                .iter()
                .map(|w| WorkerEntry {
                    address: w.address.clone(),
                    busy: w.busy,
                    cancelled: w.cancelled,
                    down: w.down,
                    failures: w.failures,
                    gave_up: w.gave_up,
                    shards: w.shards,
                })
                .collect(),
        }),
        evaluation_ms: evaluation.as_secs_f64() * 1e3,
        peak_rss_kib: peak_rss_kib(),
        threads: config.threads,
        total_ms: total.as_secs_f64() * 1e3,
    }
}

/// A configuration echoed into the file as a JSON object with its keys sorted, as every object
/// of the file has them.
fn sorted(value: &impl serde::Serialize) -> Value {
    serde_json::to_value(value).unwrap_or(Value::Null)
}

/// The process's peak resident memory (Linux `VmHWM`), if the platform tells.
fn peak_rss_kib() -> Option<u64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    status
        .lines()
        .find_map(|line| line.strip_prefix("VmHWM:"))
        .and_then(|rest| rest.trim().trim_end_matches("kB").trim().parse().ok())
}

/// The success matrix as bytes: `GRASPMX1`, rows (u64 LE), grasps (u64 LE), then per row
/// `ceil(grasps / 8)` bytes, bit `g % 8` of byte `g / 8` set when grasp `g` succeeded: the
/// matrix's own layout ([`grasp_core::bits::BitRows`]), copied.
pub fn matrix_bytes(matrix: &SuccessMatrix) -> Vec<u8> {
    let bits = matrix.bits.as_bytes();
    let mut out = Vec::with_capacity(24 + bits.len());
    out.extend_from_slice(MATRIX_MAGIC);
    out.extend_from_slice(&matrix.rows().to_le_bytes());
    out.extend_from_slice(&(matrix.grasps() as u64).to_le_bytes());
    out.extend_from_slice(bits);
    out
}

/// Why bytes are not a success matrix file.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum BadMatrixFile {
    #[error("not a success matrix file (it does not start with GRASPMX1)")]
    Magic,
    #[error(
        "a success matrix of {rows} rows of {grasps} grasps needs {expected} bytes, not {found}"
    )]
    Length {
        rows: u64,
        grasps: u64,
        expected: u128,
        found: usize,
    },
}

/// A success matrix from the bytes [`matrix_bytes`] writes, checked whole (header, then
/// exactly the rows it announces, no more than [`grasp_core::plan::MAX_MATRIX_BYTES`]).
pub fn matrix_from_bytes(bytes: &[u8]) -> Result<SuccessMatrix, BadMatrixFile> {
    let (magic, rest) = bytes.split_at_checked(8).ok_or(BadMatrixFile::Magic)?;
    if magic != MATRIX_MAGIC {
        return Err(BadMatrixFile::Magic);
    }
    let header = |at: usize| -> u64 {
        rest.get(at..at + 8)
            .and_then(|b| b.try_into().ok())
            .map_or(u64::MAX, u64::from_le_bytes)
    };
    let (rows, grasps) = (header(0), header(8));
    let body = rest.get(16..).unwrap_or_default();
    let row_bytes = (grasps as u128).div_ceil(8);
    let expected = row_bytes * rows as u128;
    let too_long = |found| BadMatrixFile::Length {
        rows,
        grasps,
        expected,
        found,
    };
    if rest.len() < 16
        || expected != body.len() as u128
        || expected > grasp_core::plan::MAX_MATRIX_BYTES
    {
        return Err(too_long(body.len()));
    }
    let bits = grasp_core::bits::BitRows::from_bytes(rows, grasps as usize, body.to_vec())
        .map_err(|_| too_long(body.len()))?;
    Ok(SuccessMatrix { bits })
}

/// Write `result.json`, `whisker.svg` and the matrix file, if any, into `out_dir`, all or
/// nothing: what `grasp plan --out` and the Python package's `save` write.
pub fn write_plan_outputs(
    out_dir: &std::path::Path,
    result_json: &[u8],
    whisker: &[u8],
    matrix: Option<(&std::path::Path, &[u8])>,
) -> Result<(), crate::files::WriteFailed> {
    let result_path = out_dir.join("result.json");
    let whisker_path = out_dir.join("whisker.svg");
    let mut files: Vec<(&std::path::Path, &[u8])> =
        vec![(&result_path, result_json), (&whisker_path, whisker)];
    files.extend(matrix);
    crate::files::write_all_or_nothing(&files)
}

#[cfg(test)]
mod tests {
    use super::*;
    use grasp_core::plan::{PlanOutputs, plan};

    #[test]
    fn a_matrix_file_reads_back_and_a_broken_one_is_named() {
        let mut matrix = SuccessMatrix::zeroed(3, 11);
        matrix.bits.set(2, 10);
        matrix.bits.set(0, 3);
        let bytes = matrix_bytes(&matrix);
        assert_eq!(matrix_from_bytes(&bytes), Ok(matrix));
        assert_eq!(matrix_from_bytes(b"GRASPMX"), Err(BadMatrixFile::Magic));
        assert_eq!(matrix_from_bytes(b"NOTAMTRX"), Err(BadMatrixFile::Magic));
        let short = &bytes[..bytes.len() - 1];
        assert!(matches!(
            matrix_from_bytes(short),
            Err(BadMatrixFile::Length {
                rows: 3,
                grasps: 11,
                expected: 6,
                found: 5
            })
        ));
        // A header announcing more than memory allows is refused before anything is made.
        let mut huge = MATRIX_MAGIC.to_vec();
        huge.extend_from_slice(&u64::MAX.to_le_bytes());
        huge.extend_from_slice(&u64::MAX.to_le_bytes());
        assert!(matches!(
            matrix_from_bytes(&huge),
            Err(BadMatrixFile::Length { .. })
        ));
        assert!(matches!(
            matrix_from_bytes(&huge[..12]),
            Err(BadMatrixFile::Length { .. })
        ));
    }

    /// An in-process plan of an L-bracket and its result file.
    fn planned(config: &PlanConfig, outputs: PlanOutputs) -> (PlanResult, ResultFile) {
        let part = Part::from_json_str(
            r#"{"name":"l","vertices":[[0,0],[80,0],[80,10],[10,10],[10,60],[0,60]]}"#,
        )
        .expect("valid");
        let result = plan(&part, config, outputs, &|_| {}).expect("plans");
        let file = result_file(&part, config, &result, None, Duration::ZERO, Duration::ZERO);
        (result, file)
    }

    #[test]
    fn the_result_file_reads_back_as_written() {
        let config = PlanConfig {
            schedule: vec![20],
            ..PlanConfig::default()
        };
        let (result, file) = planned(&config, PlanOutputs::default());
        let text = serde_json::to_string_pretty(&file).expect("serialises");
        let back: ResultFile = serde_json::from_str(&text).expect("reads back");
        assert_eq!(back.grasps.len(), result.grasps.len());
        assert_eq!(back.best.map(|b| b.id), result.best);
        assert_eq!(back.perturbation_counts, file.perturbation_counts);
        assert!((back.q_star - result.q_star).abs() < 1e-12);
        // Every object of the file has its keys in alphabetical order, as a JSON value (a
        // sorted map) prints them: the order the file has always had.
        let value = serde_json::to_value(&file).expect("a value");
        let sorted_text = serde_json::to_string_pretty(&value).expect("text");
        assert!(
            sorted_text == text,
            "result.json fields are not in alphabetical order"
        );
    }

    /// The cells a plan evaluated, counted per grasp, are its trials, and its successes lie
    /// inside them, whatever the strategy: uniform, elimination, race and Thompson sampling.
    #[test]
    fn the_evaluated_cells_are_each_grasps_trials_for_every_strategy() {
        use grasp_core::plan::Strategy;
        use grasp_core::plan::race::RaceConfig;
        use grasp_core::plan::thompson::ThompsonConfig;
        let strategies = [
            (vec![60], Strategy::Schedule, 0.0),
            (vec![20, 20, 20], Strategy::Schedule, 0.5),
            (
                vec![],
                Strategy::Race(RaceConfig {
                    batch: 10,
                    max_perturbations: 200,
                    ..RaceConfig::default()
                }),
                0.0,
            ),
            (
                vec![],
                Strategy::Thompson(ThompsonConfig {
                    batch: 10,
                    top: 3,
                    max_perturbations: 100,
                }),
                0.0,
            ),
        ];
        for (schedule, strategy, elimination) in strategies {
            let config = PlanConfig {
                schedule,
                strategy,
                elimination,
                ..PlanConfig::default()
            };
            let (result, file) = planned(&config, PlanOutputs { matrix: true });
            let matrix = result.matrix.as_ref().expect("kept");
            let g = file.grasps.len();
            let cells = file.evaluated_cells(matrix.rows()).expect("recorded");
            let uniform = matches!(config.strategy, Strategy::Schedule) && elimination == 0.0;
            let partly = file.grasps.iter().any(|g| g.trials < matrix.rows());
            assert_eq!(partly, !uniform, "some grasps left early: {config:?}");
            for grasp in &file.grasps {
                let column = (0..matrix.rows() as usize).map(|k| cells[k * g + grasp.id]);
                assert_eq!(
                    column.filter(|&c| c).count() as u64,
                    grasp.trials,
                    "{config:?}"
                );
                let outside = (0..matrix.rows())
                    .filter(|&k| matrix.bits.get(k, grasp.id) && !cells[k as usize * g + grasp.id])
                    .count();
                assert_eq!(
                    outside, 0,
                    "a success outside the evaluated cells: {config:?}"
                );
            }
            if matches!(config.strategy, Strategy::Thompson(_)) {
                let mut older = file.clone();
                for round in &mut older.rounds {
                    round.grasps = None;
                }
                assert_eq!(older.evaluated_cells(matrix.rows()), None);
            }
        }
    }
}
