//! `result.json`'s `physics` object: a physics plan beside the model's (`grasp plan --judge
//! physics`, docs/result-format.md). Per candidate, P (its simulated success rate on the
//! perturbations the race gave it) with its 95% interval beside Q; the grasp each judge
//! chooses; and every grasp where the model's Q exceeds P's upper bound (a model error,
//! counted, never hidden).

use std::collections::BTreeMap;
use std::time::Duration;

use grasp_core::plan::PlanResult;
use grasp_sim::config::SimConfig;
use grasp_sim::plan::PhysicsPlan;
use serde::{Deserialize, Serialize};

use super::result::{RaceEntry, RoundEntry, RuledOutEntry};

/// The whole `physics` object.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PhysicsEntry {
    /// The physics' g*: the grasp to use (the race's pick on simulated outcomes).
    pub best: PhysicsChoice,
    /// The simulation's constants.
    pub config: SimConfig,
    /// Per candidate, in id order.
    pub grasps: Vec<PhysicsGrasp>,
    /// The model's g* (the file's `best`) under physics.
    pub model_best: Option<PhysicsChoice>,
    /// How many grasps have Q above P's 95% upper bound.
    pub model_errors: usize,
    /// `grasp_sim::PHYSICS_VERSION` of the simulation.
    pub physics_version: u32,
    /// The race on simulated outcomes: its settings and end (`evaluations`: simulations).
    pub race: RaceEntry,
    /// The race's rounds: the rows and grasps each simulated.
    pub rounds: Vec<RoundEntry>,
    /// Wall-clock time of the simulations, nominal part included.
    pub simulation_ms: f64,
    /// Grasp simulations over the perturbations (the nominal part's not counted).
    pub simulations: u64,
}

/// One grasp as both judges see it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PhysicsChoice {
    pub id: usize,
    pub p: f64,
    pub p_interval95: [f64; 2],
    pub q: f64,
    pub q_lower95: f64,
}

/// One candidate's simulated outcomes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PhysicsGrasp {
    /// Simulated failures by phase.
    pub failures: BTreeMap<String, u64>,
    pub id: usize,
    /// Q above P's 95% upper bound: the model claims more than physics shows.
    pub model_error: bool,
    /// Whether it held on the nominal part in physics.
    pub nominal_success: bool,
    pub p: f64,
    pub p_interval95: [f64; 2],
    /// Why it left the physics race, if it did.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ruled_out: Option<RuledOutEntry>,
    pub successes: u64,
    pub trials: u64,
}

impl PhysicsEntry {
    /// The entry of `physics`, run beside the model's `result` with `config`, in `elapsed`.
    pub fn new(
        physics: &PhysicsPlan,
        result: &PlanResult,
        config: &SimConfig,
        elapsed: Duration,
    ) -> PhysicsEntry {
        let choice = |id: usize| {
            let rate = physics.rate(id);
            let (lo, hi) = rate.interval95();
            PhysicsChoice {
                id,
                p: rate.q(),
                p_interval95: [lo, hi],
                q: result.grasps[id].q(),
                q_lower95: result.grasps[id].q_lower95(),
            }
        };
        let grasps: Vec<PhysicsGrasp> = physics
            .tallies
            .iter()
            .enumerate()
            .map(|(id, tally)| {
                let rate = tally.rate();
                let (lo, hi) = rate.interval95();
                PhysicsGrasp {
                    failures: tally.failures_by_phase().collect(),
                    id,
                    model_error: is_model_error(result.grasps[id].q(), hi),
                    nominal_success: physics.nominal_success[id],
                    p: rate.q(),
                    p_interval95: [lo, hi],
                    ruled_out: physics.report.ruled_out[id].map(RuledOutEntry::from),
                    successes: tally.successes,
                    trials: tally.trials,
                }
            })
            .collect();
        PhysicsEntry {
            best: choice(physics.best),
            config: *config,
            model_best: result.best.map(choice),
            model_errors: grasps.iter().filter(|g| g.model_error).count(),
            grasps,
            physics_version: grasp_sim::PHYSICS_VERSION,
            race: RaceEntry::new(&physics.report, physics.simulations),
            rounds: physics
                .rounds
                .iter()
                .map(|round| RoundEntry {
                    active_grasps: round.grasps.len(),
                    first_index: round.first,
                    grasps: Some(round.grasps.clone()),
                    perturbations: round.end - round.first,
                })
                .collect(),
            simulation_ms: elapsed.as_secs_f64() * 1e3,
            simulations: physics.simulations,
        }
    }
}

/// Add `physics` (run beside the model's `result` under `config`, in `elapsed`) to `file`;
/// the whisker diagram of both.
pub fn with_physics(
    file: &mut super::ResultFile,
    part: &grasp_core::part::Part,
    result: &PlanResult,
    physics: &PhysicsPlan,
    config: &SimConfig,
    elapsed: Duration,
) -> String {
    file.physics = Some(PhysicsEntry::new(physics, result, config, elapsed));
    crate::render::whisker::whisker_with_physics(part, result, physics)
}

/// The one test of a model error: Q above the upper end of P's 95% interval.
pub fn is_model_error(q: f64, p_upper95: f64) -> bool {
    q > p_upper95
}
