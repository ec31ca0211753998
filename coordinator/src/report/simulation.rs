//! `simulation.json` as types (docs/result-format.md, "simulation.json"): what `grasp simulate`
//! writes. Fields are declared in alphabetical order, as in `result.json`.

use std::collections::BTreeMap;
use std::time::Duration;

use grasp_core::candidates::{CandidateConfig, Grasp, JawSide};
use grasp_core::gripper::{Gripper, Jaws};
use grasp_core::part::Part;
use grasp_sim::batch::{GraspTally, SimulationJob};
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
    /// The gripper as given; absent from files written before it had more than a jaw width
    /// and mu.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub gripper: Option<Gripper>,
    pub jaw_width: f64,
    /// The gripper's numbers for this part, in part units.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub jaws: Option<Jaws>,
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
            failures: tally.failures_by_phase().collect(),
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

/// Everything `simulation.json` says, gathered by whoever ran the job (the CLI, in-process or
/// through workers, or the Coordinator service).
#[derive(Debug, Clone, Copy)]
pub struct SimulationReport<'a> {
    pub part: &'a Part,
    pub job: &'a SimulationJob,
    pub candidates: &'a CandidateConfig,
    pub seed: u64,
    pub max_attempts: u32,
    pub perturbations: u64,
    pub from_plan: Option<&'a str>,
    /// Per grasp of the job, in its order: the nominal outcome and the tally.
    pub nominal: &'a [SimOutcome],
    pub tallies: &'a [GraspTally],
    pub model: Option<&'a [ModelAnswer]>,
    pub threads: usize,
    pub elapsed: Duration,
    /// Workers that answered shards (0 in-process).
    pub workers: u64,
}

impl SimulationReport<'_> {
    pub fn file(&self) -> SimulationFile {
        let simulations = (self.job.grasps().len() as u64).saturating_mul(self.perturbations + 1);
        let steps = self.tallies.iter().map(|t| t.steps).sum::<u64>()
            + self.nominal.iter().map(|o| o.steps).sum::<u64>();
        let sigmas = self.part.tolerance().resolve(self.part.r_max());
        let elapsed_ms = self.elapsed.as_secs_f64() * 1e3;
        SimulationFile {
            config: *self.job.config(),
            format: SIMULATION_FORMAT.to_owned(),
            grasps: self
                .job
                .grasps()
                .iter()
                .enumerate()
                .map(|(i, grasp)| {
                    let model = self.model.map(|answers| answers[i]);
                    SimulatedGrasp::new(grasp, &self.nominal[i], &self.tallies[i], model)
                })
                .collect(),
            parameters: SimulationParameters {
                angles_deg: self.candidates.angles_deg.clone(),
                com_sigma: sigmas.com,
                dc: self.candidates.filter_distance,
                from_plan: self.from_plan.map(str::to_owned),
                gripper: Some(*self.job.gripper()),
                jaw_width: self.job.jaws().width,
                jaws: Some(*self.job.jaws()),
                max_attempts: self.max_attempts,
                mu: self.job.gripper().mu,
                perturbations: self.perturbations,
                rho: self.candidates.density,
                seed: self.seed,
                vertex_sigma: sigmas.vertex,
            },
            part: self.part.name().to_owned(),
            run: SimulationRun {
                ms_per_simulation: elapsed_ms * self.threads as f64 / simulations.max(1) as f64,
                simulations,
                steps,
                threads: self.threads,
                total_ms: elapsed_ms,
                workers: self.workers,
            },
            version: SIMULATION_VERSION,
        }
    }
}
