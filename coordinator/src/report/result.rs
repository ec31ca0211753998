//! `result.json` as types (docs/result-format.md, schema docs/result.schema.json): written by
//! `grasp plan` and the Coordinator service, read back by `grasp plan --coordinator`. Fields
//! are declared in alphabetical order, the order the file has always had; the echoed
//! configurations (`part`, `margins`, `closure`, `jaw_width_spec`) are JSON objects with sorted
//! keys.

use std::collections::BTreeMap;

use grasp_core::candidates::JawSide;
use grasp_core::gripper::{Gripper, Jaws};
use grasp_core::plan::race::{Certificate, RaceReport, RuledOut};
use serde::{Deserialize, Serialize};
use serde_json::Value;

/// The whole file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ResultFile {
    pub best: Option<BestGrasp>,
    pub eta: u64,
    pub eta_hat: f64,
    pub format: String,
    pub grasps: Vec<GraspEntry>,
    pub nominal_baseline: NominalEntry,
    pub parameters: ParametersEntry,
    pub part: Value,
    pub perturbation_counts: CountsEntry,
    /// A physics plan beside the model's (`grasp plan --judge physics`); absent otherwise.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub physics: Option<super::physics::PhysicsEntry>,
    pub push_cases: BTreeMap<String, u64>,
    pub q_star: f64,
    pub rounds: Vec<RoundEntry>,
    pub run: RunEntry,
    pub scale: ScaleEntry,
    /// How the plan spent its perturbations (absent in files written before strategies: read
    /// as uniform).
    #[serde(default)]
    pub search: SearchEntry,
    pub version: u32,
}

impl ResultFile {
    /// Which cells of the success matrix the plan evaluated, row-major (`rows` perturbations x
    /// the grasps): round `r`'s rows on its grasps (those a search recorded, else the grasps
    /// not eliminated before it: schedules, and races written before races recorded theirs),
    /// and of those rows, after an asynchronous run, only the ranges it used. `None` for a
    /// Thompson file that predates the round's grasps.
    pub fn evaluated_cells(&self, rows: u64) -> Option<Vec<bool>> {
        let grasps = self.grasps.len();
        let used = self
            .run
            .distributed
            .as_ref()
            .and_then(|d| d.r#async.as_ref())
            .map(|a| a.used.as_slice());
        let mut cells = vec![false; usize::try_from(rows).ok()?.checked_mul(grasps)?];
        for (i, round) in self.rounds.iter().enumerate() {
            let number = i + 1;
            let in_round: Vec<usize> = match &round.grasps {
                Some(ids) => ids.clone(),
                None if self.search.strategy == "thompson" => return None,
                None => self
                    .grasps
                    .iter()
                    .filter(|g| g.eliminated_after_round.is_none_or(|after| after >= number))
                    .map(|g| g.id)
                    .collect(),
            };
            let first = round.first_index.min(rows);
            let end = round
                .first_index
                .saturating_add(round.perturbations)
                .min(rows);
            let ranges: Vec<(u64, u64)> = match used {
                None => vec![(first, end)],
                Some(used) => used
                    .iter()
                    .map(|&[lo, hi]| (lo.max(first), hi.min(end)))
                    .filter(|(lo, hi)| lo < hi)
                    .collect(),
            };
            for (lo, hi) in ranges {
                for row in lo..hi {
                    let base = row as usize * grasps;
                    for &g in in_round.iter().filter(|&&g| g < grasps) {
                        cells[base + g] = true;
                    }
                }
            }
        }
        Some(cells)
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SearchEntry {
    /// uniform, elimination, race or thompson.
    pub strategy: String,
    /// A race's settings and end.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub race: Option<RaceEntry>,
    /// Thompson sampling's settings and end.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub thompson: Option<ThompsonEntry>,
}

impl SearchEntry {
    /// One line on how a search ended, for the command line's summary (`None` for a schedule).
    pub fn summary(&self) -> Option<String> {
        if let Some(race) = &self.race {
            let proved = match (race.certified, race.certificate) {
                (false, _) => "budget spent, not certified".to_owned(),
                (true, Some(Certificate::Best)) => format!("certified best (delta {})", race.delta),
                (true, _) => format!(
                    "certified within epsilon {} of the best (delta {})",
                    race.epsilon, race.delta
                ),
            };
            return Some(format!(
                "race {proved}: grasp #{} after {} rounds, {} perturbations, {} evaluations",
                race.leader, race.rounds, race.perturbations, race.evaluations
            ));
        }
        self.thompson.as_ref().map(|thompson| {
            format!(
                "thompson budget spent (no guarantee): grasp #{} after {} rounds, {} perturbations, {} evaluations",
                thompson.leader, thompson.rounds, thompson.perturbations, thompson.evaluations
            )
        })
    }
}

impl Default for SearchEntry {
    fn default() -> Self {
        SearchEntry {
            strategy: "uniform".to_owned(),
            race: None,
            thompson: None,
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RaceEntry {
    pub epsilon: f64,
    pub delta: f64,
    pub batch: u64,
    pub max_perturbations: u64,
    /// true: the leader is within epsilon of the best with probability 1 - delta; false: the
    /// budget ran out first (no guarantee).
    pub certified: bool,
    /// A certified race: `best` (every other grasp ruled out) or `within-epsilon`. Absent
    /// when uncertified and in files written before it existed.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub certificate: Option<Certificate>,
    pub leader: usize,
    pub rounds: usize,
    pub perturbations: u64,
    /// Grasp evaluations the race performed (eta).
    pub evaluations: u64,
}

impl RaceEntry {
    /// What a finished race did, with the `evaluations` it performed.
    pub fn new(report: &RaceReport, evaluations: u64) -> RaceEntry {
        let (leader, rounds, perturbations) = report.end.leader_rounds_perturbations();
        RaceEntry {
            epsilon: report.config.epsilon,
            delta: report.config.delta,
            batch: report.config.batch,
            max_perturbations: report.config.max_perturbations,
            certified: report.end.certified(),
            certificate: report.end.certificate(),
            leader,
            rounds,
            perturbations,
            evaluations,
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ThompsonEntry {
    pub batch: u64,
    pub top: usize,
    pub max_perturbations: u64,
    /// The grasp with the highest posterior mean: g* (no guarantee).
    pub leader: usize,
    pub rounds: usize,
    pub perturbations: u64,
    /// Grasp evaluations it performed (eta).
    pub evaluations: u64,
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RuledOutEntry {
    /// The round (from 1) after which it left the race.
    pub round: usize,
    /// The leader that round.
    pub by: usize,
    /// The lower confidence bound on how much better the leader is.
    pub margin_lower_bound: f64,
}

impl From<RuledOut> for RuledOutEntry {
    fn from(out: RuledOut) -> RuledOutEntry {
        RuledOutEntry {
            round: out.round,
            by: out.by,
            margin_lower_bound: out.margin_lower_bound,
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BestGrasp {
    pub id: usize,
    pub q: f64,
    pub q_lower95: f64,
    pub successes: u64,
    pub trials: u64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GraspEntry {
    pub approach: [f64; 2],
    pub contact: [f64; 2],
    pub edge: usize,
    pub eliminated_after_round: Option<usize>,
    pub failures: BTreeMap<String, u64>,
    pub id: usize,
    pub jaw_side: JawSide,
    pub nominal_success: bool,
    pub phi_deg: f64,
    pub q: f64,
    pub q_lower95: f64,
    /// A race: why it left (null otherwise, and for files written before strategies).
    #[serde(default)]
    pub ruled_out: Option<RuledOutEntry>,
    pub successes: u64,
    pub successes_by_mode: BTreeMap<String, u64>,
    pub trials: u64,
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NominalEntry {
    pub among_best: usize,
    pub mean_q_relative: f64,
    pub successful: usize,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ParametersEntry {
    pub angles_deg: Vec<f64>,
    pub closure: Value,
    pub com_sigma: f64,
    pub dc: f64,
    pub elimination: f64,
    /// The gripper as given (relative or absolute lengths); absent from files written before
    /// the gripper had more than a jaw width and mu.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub gripper: Option<Gripper>,
    pub jaw_width: f64,
    pub jaw_width_spec: Value,
    /// The gripper's numbers for this part, in part units.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub jaws: Option<Jaws>,
    pub margins: Value,
    pub max_attempts: u32,
    pub mu: f64,
    pub perturbations: u64,
    pub rho: f64,
    pub schedule: Vec<u64>,
    pub seed: u64,
    pub vertex_sigma: f64,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CountsEntry {
    pub redraws: u64,
    pub requested: u64,
    pub used: u64,
    pub valid: u64,
}

#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RoundEntry {
    pub active_grasps: usize,
    pub first_index: u64,
    /// Thompson sampling: the grasps this round evaluated (it picks them afresh each round).
    /// Absent otherwise: round `r` evaluates every grasp not eliminated before it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub grasps: Option<Vec<usize>>,
    pub perturbations: u64,
}

/// What is not reproducible: how this run went.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RunEntry {
    pub distributed: Option<DistributedEntry>,
    pub evaluation_ms: f64,
    pub peak_rss_kib: Option<u64>,
    pub threads: usize,
    pub total_ms: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DistributedEntry {
    pub r#async: Option<AsyncEntry>,
    pub mode: String,
    pub shard_size: u64,
    pub workers: Vec<WorkerEntry>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AsyncEntry {
    pub runtime_success_correlation: Option<f64>,
    pub used: Vec<[u64; 2]>,
}

#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WorkerEntry {
    pub address: String,
    pub busy: u64,
    pub cancelled: u64,
    pub down: u64,
    pub failures: u64,
    pub gave_up: bool,
    pub shards: u64,
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ScaleEntry {
    pub d_max: f64,
    pub r_max: f64,
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The summary line says how a race ended and what it proved, from the file alone.
    #[test]
    fn a_search_summary_says_what_the_race_proved() {
        let race = |certified, certificate| SearchEntry {
            strategy: "race".to_owned(),
            race: Some(RaceEntry {
                epsilon: 0.02,
                delta: 0.05,
                batch: 20,
                max_perturbations: 10_000,
                certified,
                certificate,
                leader: 7,
                rounds: 12,
                perturbations: 472,
                evaluations: 2_567,
            }),
            thompson: None,
        };
        let line = |entry: SearchEntry| entry.summary().expect("a race has one");
        assert_eq!(
            line(race(true, Some(Certificate::WithinEpsilon))),
            "race certified within epsilon 0.02 of the best (delta 0.05): grasp #7 after 12 rounds, 472 perturbations, 2567 evaluations"
        );
        assert!(line(race(true, Some(Certificate::Best))).starts_with("race certified best"));
        assert!(line(race(false, None)).starts_with("race budget spent, not certified"));
        assert_eq!(SearchEntry::default().summary(), None);
    }
}
