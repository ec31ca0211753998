//! `simulation.json` as types (docs/result-format.md, "simulation.json"): what `grasp simulate`
//! writes. Fields are declared in alphabetical order, as in `result.json`.

use std::collections::BTreeMap;

use grasp_core::candidates::{Grasp, JawSide};
use grasp_sim::batch::GraspTally;
use grasp_sim::config::SimConfig;
use grasp_sim::outcome::{FailurePhase, SimOutcome};
use serde::{Deserialize, Serialize};

/// The file's `format` field.
pub const SIMULATION_FORMAT: &str = "grasp-simulation";
/// The file's `version` field.
pub const SIMULATION_VERSION: u32 = 1;

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SimulationFile {
    /// The simulation's constants (docs/model.md, "The physics yardstick").
    pub config: SimConfig,
    pub format: String,
    pub grasps: Vec<SimulatedGrasp>,
    pub parameters: SimulationParameters,
    /// The part's name.
    pub part: String,
    pub run: SimulationRun,
    pub version: u32,
}

/// The model's answer for the same grasp, from the plan given with `--from-plan`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ModelAnswer {
    pub nominal_success: bool,
    pub q: f64,
    pub q_lower95: f64,
}

/// One grasp's physics: on the nominal part and over the perturbations.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SimulatedGrasp {
    pub approach: [f64; 2],
    pub contact: [f64; 2],
    /// Failures over the perturbations by phase (every phase listed).
    pub failures: BTreeMap<String, u64>,
    pub id: usize,
    /// Two-sided 95% Wilson interval on `rate`.
    pub interval95: [f64; 2],
    pub jaw_side: JawSide,
    /// With `--from-plan`: the model's Q and nominal answer.
    pub model: Option<ModelAnswer>,
    /// On the nominal part: the phase it failed in, or null when held.
    pub nominal_failure: Option<FailurePhase>,
    pub phi_deg: f64,
    /// The physics success rate: successes / trials.
    pub rate: f64,
    pub successes: u64,
    pub trials: u64,
}

/// What the run simulated: the candidates' and perturbations' parameters.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SimulationParameters {
    pub angles_deg: Vec<f64>,
    pub com_sigma: f64,
    pub dc: f64,
    /// The plan the grasps and parameters came from, if any.
    pub from_plan: Option<String>,
    pub jaw_width: f64,
    pub max_attempts: u32,
    pub mu: f64,
    pub perturbations: u64,
    pub rho: f64,
    pub seed: u64,
    pub vertex_sigma: f64,
}

/// How the run went: not reproducible.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SimulationRun {
    /// Mean wall time per simulated grasp over all threads, milliseconds.
    pub ms_per_simulation: f64,
    pub simulations: u64,
    pub steps: u64,
    pub threads: usize,
    pub total_ms: f64,
    /// Workers that answered shards (0: every perturbation simulated here).
    pub workers: u64,
}

impl SimulatedGrasp {
    /// The entry of `grasp`, simulated on the nominal part (`nominal`) and over perturbations
    /// (`tally`).
    pub fn new(
        grasp: &Grasp,
        nominal: &SimOutcome,
        tally: &GraspTally,
        model: Option<ModelAnswer>,
    ) -> SimulatedGrasp {
        let rate = tally.rate();
        let (lo, hi) = rate.interval95();
        SimulatedGrasp {
            approach: [grasp.approach.x, grasp.approach.y],
            contact: [grasp.contact.x, grasp.contact.y],
            failures: FailurePhase::ALL
                .iter()
                .map(|phase| (phase.name().to_owned(), tally.failures[phase.index()]))
                .collect(),
            id: grasp.id,
            interval95: [lo, hi],
            jaw_side: grasp.jaw_side,
            model,
            nominal_failure: nominal.failure,
            phi_deg: grasp.phi.to_degrees(),
            rate: rate.q(),
            successes: tally.successes,
            trials: tally.trials,
        }
    }
}
