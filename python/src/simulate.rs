//! `grasp.simulate`: the candidates of `grasp plan` pushed in rigid-body physics (grasp-sim)
//! on the same perturbed parts, as `grasp simulate` does: each grasp's physics success rate
//! with its 95% interval and its failure phases, and the motion pictures of a single grasp;
//! in-process, through workers or as a coordinator's job. Stoppable like a plan.

use std::path::PathBuf;
use std::time::Instant;

use grasp_coordinator::client::{Ended, Submission};
use grasp_coordinator::files::{check_output_dir, write_all_or_nothing};
use grasp_coordinator::render::motion::motion_pictures;
use grasp_coordinator::report::simulation::{SimulationFile, SimulationReport};
use grasp_coordinator::scheduler::{ClusterConfig, SimulationRequest, simulate_on_cluster};
use grasp_core::candidates::generate_candidates;
use grasp_core::part::Part as CorePart;
use grasp_core::plan::{
    MAX_DRAW_ATTEMPTS, MAX_PERTURBATIONS, PlanConfig, PlanSettings, Progress, Reduction,
    ReductionKind, Stop,
};
use grasp_core::sampling::SamplerConfig;
use grasp_proto::convert::v2::{parameters_to_wire, part_to_wire, sim_config_to_wire};
use grasp_proto::v2;
use grasp_sim::batch::{GraspTally, SimulationJob, check_size, merge_tallies};
use grasp_sim::config::SimConfig;
use grasp_sim::outcome::SimOutcome;
use numpy::{PyArray1, PyArray2};
use pyo3::exceptions::PyOSError;
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::arrays::{column, count, pairs};
use crate::run::{Interruption, ProgressCallback};
use crate::{
    ClusterError, Keywords, Part, Remote, anyhow_chain, cluster_settings, invalid_parameter,
    invalid_part, model_settings, on_runtime, reconnect_for, resolve_for, submit, with_sigmas,
};

/// The physics of candidate grasps on perturbed parts: the same grasps, perturbations and
/// numbers as `grasp simulate` for the same part, parameters and seed, in-process, through
/// workers (`workers`, `workers_dns`) or as a job of a running `grasp coordinator`
/// (`coordinator`). Stoppable like `plan` (a coordinator's job is then cancelled).
///
/// Parameters
/// ----------
/// part : Part
/// grasps : list of int, optional
///     Candidate ids as `plan` numbers them (default: every candidate).
/// perturbations : int, default 20
///     Perturbed parts per grasp: the plan's first N, from the same streams.
/// max_attempts : int, default 32
///     Draws tried per perturbation before it counts as invalid.
/// threads : int, default 0
///     Threads in-process (0: all cores); results do not depend on it.
/// sim_config : dict, optional
///     The simulation's constants (any fields of docs/model.md's table).
/// time_step : float, optional
///     The time step in seconds (overrides sim_config's).
/// progress : callable(evaluated, total), optional
///     Told as perturbations finish; returning False or raising stops the run.
/// seed, dc, rho, angles, max_angle, angle_list, jaw_width, jaw_width_abs, mu, gripper,
/// stroke, stroke_abs, jaw_depth, jaw_depth_abs, approach_gap, approach_gap_abs,
/// closing_force, vertex_sigma, com_sigma, vertex_sigma_abs, com_sigma_abs
///     The candidates, gripper, tolerance and seed, as for `plan`.
/// mode : str, default "sync"
///     Through workers or a coordinator: "sync", or "backup" (speculative copies of
///     straggling shards); the numbers are the same.
/// workers, workers_dns, resolve_timeout, shard_size, shard_deadline, shard_attempts,
/// worker_slots, max_message_bytes, token_file, tls_ca, tls_domain
///     The workers and how the job is cut and sent, as for `plan`.
/// coordinator, no_cache, reconnect_for
///     A running coordinator to submit to, as for `plan`.
///
/// Returns
/// -------
/// SimulationOutcome
///
/// Raises
/// ------
/// InvalidParameter, InvalidPart, ClusterError, Stopped, KeyboardInterrupt
#[pyfunction]
#[pyo3(signature = (part, *, sim_config=None, progress=None, **keywords))]
#[pyo3(
    text_signature = "(part, *, grasps=None, perturbations=20, max_attempts=32, threads=0, sim_config=None, time_step=None, progress=None, seed=1, dc=None, rho=None, angles=None, max_angle=None, angle_list=None, jaw_width=None, jaw_width_abs=None, mu=None, gripper=None, stroke=None, stroke_abs=None, jaw_depth=None, jaw_depth_abs=None, approach_gap=None, approach_gap_abs=None, closing_force=None, vertex_sigma=None, com_sigma=None, vertex_sigma_abs=None, com_sigma_abs=None, mode='sync', workers=None, workers_dns=None, resolve_timeout=None, shard_size=None, shard_deadline=None, shard_attempts=None, worker_slots=None, max_message_bytes=None, token_file=None, tls_ca=None, tls_domain=None, coordinator=None, no_cache=False, reconnect_for=60.0)"
)]
pub fn simulate(
    py: Python<'_>,
    part: &Part,
    sim_config: Option<&Bound<'_, PyDict>>,
    progress: Option<Py<PyAny>>,
    keywords: Option<&Bound<'_, PyDict>>,
) -> PyResult<SimulationOutcome> {
    let started = Instant::now();
    let mut kw = Keywords::new(py, keywords, "simulate")?;
    let grasps: Option<Vec<usize>> = kw.take("grasps")?;
    let perturbations: u64 = kw.take("perturbations")?.unwrap_or(20);
    let max_attempts: u32 = kw.take("max_attempts")?.unwrap_or(32);
    let threads: usize = kw.take("threads")?.unwrap_or(0);
    let time_step: Option<f64> = kw.take("time_step")?;
    let settings = PlanSettings {
        perturbations: Some(perturbations),
        max_attempts: Some(max_attempts),
        threads: Some(threads),
        ..model_settings(&mut kw)?
    };
    let part = with_sigmas(&mut kw, &part.inner)?;
    let cluster_settings = cluster_settings(&mut kw)?;
    let mode: Option<String> = kw.take("mode")?;
    let coordinator: Option<String> = kw.take("coordinator")?;
    let no_cache: bool = kw.take("no_cache")?.unwrap_or(false);
    let reconnect_for = reconnect_for(kw.take("reconnect_for")?)?;
    kw.finish()?;
    if !(1..=MAX_PERTURBATIONS).contains(&perturbations) {
        return Err(invalid_parameter(format!(
            "invalid perturbations = {perturbations}: from 1 to {MAX_PERTURBATIONS}"
        )));
    }
    if !(1..=MAX_DRAW_ATTEMPTS).contains(&max_attempts) {
        return Err(invalid_parameter(format!(
            "invalid max_attempts = {max_attempts}: from 1 to {MAX_DRAW_ATTEMPTS}"
        )));
    }
    let backup = backup_mode(
        mode.as_deref(),
        "a simulation runs \"sync\" or \"backup\" (its tallies are sums over every perturbation)",
    )?;
    let config = resolve_for(settings, &part)?;
    let cluster = cluster_settings
        .resolve()
        .map_err(|e| invalid_parameter(format!("{e:#}")))?;
    let sim = sim_constants(py, sim_config, time_step)?;
    let all = generate_candidates(&part, &config.candidates)
        .map_err(invalid_part)?
        .grasps;
    let chosen = match &grasps {
        None => all.clone(),
        Some(ids) => pick(&all, ids)?,
    };
    check_size(chosen.len(), perturbations).map_err(invalid_parameter)?;
    let job = SimulationJob::new(
        &part,
        chosen,
        &config.gripper,
        config.seed,
        SamplerConfig { max_attempts },
        sim,
    )
    .map_err(invalid_parameter)?;
    let simulation = Simulation {
        part: &part,
        job: &job,
        // The configuration the perturbations come from, as `grasp simulate` sends it.
        source: PlanConfig {
            candidates: config.candidates.clone(),
            gripper: config.gripper,
            schedule: vec![perturbations],
            seed: config.seed,
            sampler: SamplerConfig { max_attempts },
            ..PlanConfig::default()
        },
        candidate_count: all.len(),
        backup,
    };
    let interruption = Interruption::new();
    let callback = ProgressCallback::new(progress, &interruption);
    let report = |p: Progress| callback.call(p);
    let stopped = |error: PyErr| interruption.raised("the simulation").unwrap_or(error);
    let run = match (coordinator, cluster) {
        (Some(_), Some(_)) => {
            return Err(invalid_parameter(
                "coordinator and workers exclude each other: a coordinator simulates on its own workers",
            ));
        }
        (Some(url), None) => {
            let submission = simulation.submission(cluster_settings.shard_size, no_cache);
            let remote = Remote {
                cluster: &cluster_settings,
                reconnect_for,
            };
            let ended = interruption
                .run(py, || {
                    submit(&url, &remote, submission, &report, interruption.stop())
                })
                .map_err(stopped)?;
            Ran::Remote(Box::new(simulation.coordinators_outcome(ended)?))
        }
        (None, cluster) => {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .map_err(|e| invalid_parameter(format!("cannot start {threads} threads: {e}")))?;
            let ran = interruption.run(py, || {
                let nominal: Vec<_> = pool.install(|| {
                    use rayon::prelude::*;
                    (0..job.grasps().len())
                        .into_par_iter()
                        .map(|i| job.simulate_nominal(i, None))
                        .collect()
                });
                if interruption.stop().is_requested() {
                    return Ok(None);
                }
                let tallies = match &cluster {
                    None => pool
                        .install(|| simulated(&job, perturbations, &report, &interruption))
                        .map(|tallies| (tallies, 0)),
                    Some(cluster) => {
                        simulation.on_workers(cluster, &report, interruption.stop())?
                    }
                };
                Ok(tallies.map(|tallies| (nominal, tallies)))
            });
            // A run that ended early raises what stopped it (the check after this match
            // hears a callback that raised on the last step of a finished run).
            let Some((nominal, (tallies, workers))) = ran.map_err(stopped)? else {
                return Err(interruption
                    .raised("the simulation")
                    .unwrap_or_else(|| crate::Stopped::new_err("the simulation stopped")));
            };
            Ran::Here {
                nominal,
                tallies,
                workers,
                threads: pool.current_num_threads(),
            }
        }
    };
    if let Some(error) = interruption.raised("the simulation") {
        return Err(error);
    }
    callback.complete(py)?;
    let (nominal, tallies, workers, threads) = match run {
        Ran::Remote(outcome) => return Ok(*outcome),
        Ran::Here {
            nominal,
            tallies,
            workers,
            threads,
        } => (nominal, tallies, workers, threads),
    };
    let file = SimulationReport {
        part: &part,
        job: &job,
        candidates: &config.candidates,
        seed: config.seed,
        max_attempts,
        perturbations,
        from_plan: None,
        nominal: &nominal,
        tallies: &tallies,
        model: None,
        threads,
        elapsed: started.elapsed(),
        workers,
    }
    .file();
    let json = serde_json::to_string_pretty(&file).map_err(crate::formatting_failed)?;
    let pictures = motion_pictures(&job, &part);
    Ok(SimulationOutcome {
        file,
        json,
        pictures,
    })
}

/// A checked simulation job, ready to run through workers or a coordinator.
struct Simulation<'a> {
    part: &'a CorePart,
    job: &'a SimulationJob,
    /// The plan configuration its perturbations come from: candidates, gripper, seed, draws
    /// and N in one round.
    source: PlanConfig,
    /// The candidate count the part and parameters give (the workers check it).
    candidate_count: usize,
    backup: bool,
}

impl Simulation<'_> {
    /// The v2 request for a coordinator.
    fn submission(&self, shard_size: Option<u64>, no_cache: bool) -> Submission {
        Submission::Simulation(Box::new(v2::SubmitSimulationRequest {
            part: Some(part_to_wire(self.part)),
            parameters: Some(parameters_to_wire(&self.source)),
            grasps: self.job.grasps().iter().map(|g| g.id as u32).collect(),
            config: Some(sim_config_to_wire(self.job.config())),
            backup: self.backup,
            shard_size,
            // One id per call: a resubmission of this call's request follows its job.
            request_id: uuid::Uuid::new_v4().to_string(),
            no_cache,
        }))
    }

    /// The outcome a coordinator sent: its files, checked to be this simulation's.
    fn coordinators_outcome(&self, ended: Ended) -> PyResult<SimulationOutcome> {
        let Ended::Simulation(result) = ended else {
            return Err(ClusterError::new_err(
                "the coordinator answered a simulation with a plan",
            ));
        };
        let outcome = from_files(
            result.simulation_json,
            result.motion_svg,
            result.motion_animated_svg,
        )
        .map_err(|e| ClusterError::new_err(format!("the coordinator's result: {e}")))?;
        if outcome.file.grasps.len() != self.job.grasps().len() {
            return Err(ClusterError::new_err(format!(
                "the coordinator simulated {} grasps, not the {} asked for",
                outcome.file.grasps.len(),
                self.job.grasps().len()
            )));
        }
        Ok(outcome)
    }

    /// Every grasp on the perturbations, sharded over the workers (the tallies of an
    /// in-process run), and how many workers answered; `None` once stopped.
    fn on_workers(
        &self,
        cluster: &ClusterConfig,
        report: &(dyn Fn(Progress) + Sync),
        stop: &Stop,
    ) -> PyResult<Option<(Vec<GraspTally>, u64)>> {
        let ids: Vec<usize> = self.job.grasps().iter().map(|g| g.id).collect();
        let request = SimulationRequest {
            part: self.part,
            config: &self.source,
            candidate_count: self.candidate_count,
            grasps: &ids,
            sim: self.job.config(),
        };
        let reduction = if self.backup {
            Reduction::Backup
        } else {
            Reduction::Sync
        };
        let simulated = simulate_on_cluster(request, cluster, reduction, report);
        let Some(outcome) = on_runtime(simulated, stop)? else {
            return Ok(None);
        };
        let outcome = outcome.map_err(|e| ClusterError::new_err(anyhow_chain(&e)))?;
        let answered = outcome.workers_answered();
        Ok(Some((outcome.tallies, answered)))
    }
}

/// How a simulation ran: its outcome made by a coordinator, or its numbers made here (on
/// this machine's threads or through workers).
enum Ran {
    Remote(Box<SimulationOutcome>),
    Here {
        nominal: Vec<SimOutcome>,
        tallies: Vec<GraspTally>,
        workers: u64,
        threads: usize,
    },
}

/// `mode`: a simulation runs "sync" or "backup" (its tallies are sums: nothing to gain from
/// reading only the first shards); true for backup.
/// `why_not_async` says why a run of this kind has no asynchronous mode.
pub(crate) fn backup_mode(mode: Option<&str>, why_not_async: &str) -> PyResult<bool> {
    match mode
        .map(str::parse::<ReductionKind>)
        .transpose()
        .map_err(invalid_parameter)?
    {
        None | Some(ReductionKind::Sync) => Ok(false),
        Some(ReductionKind::Backup) => Ok(true),
        Some(ReductionKind::Async) => Err(invalid_parameter(format!(
            "invalid mode = \"async\": {why_not_async}"
        ))),
    }
}

/// Every grasp on the perturbations in chunks of two per thread (for progress and stopping;
/// tallies add up the same however the range is cut); `None` once stopped.
fn simulated(
    job: &SimulationJob,
    perturbations: u64,
    report: &(dyn Fn(Progress) + Sync),
    interruption: &Interruption,
) -> Option<Vec<GraspTally>> {
    let chunk = (2 * rayon::current_num_threads()) as u64;
    let mut tallies = vec![GraspTally::default(); job.grasps().len()];
    let mut first = 0;
    while first < perturbations {
        let end = (first + chunk).min(perturbations);
        let stop = interruption.stop();
        let part = job
            .simulate_range(first, end, &|| stop.is_requested())
            .ok()?;
        merge_tallies(&mut tallies, &part);
        report(Progress {
            evaluated: end,
            total: perturbations,
        });
        if stop.is_requested() {
            return None;
        }
        first = end;
    }
    Some(tallies)
}

/// The simulation's constants: defaults, then the dict's fields, then `time_step`; checked.
pub(crate) fn sim_constants(
    py: Python<'_>,
    given: Option<&Bound<'_, PyDict>>,
    time_step: Option<f64>,
) -> PyResult<SimConfig> {
    let mut config = match given {
        None => SimConfig::default(),
        Some(dict) => {
            let text: String = py
                .import("json")?
                .call_method1("dumps", (crate::inputs::plain(dict)?,))?
                .extract()?;
            serde_json::from_str(&text)
                .map_err(|e| invalid_parameter(format!("invalid sim_config: {e}")))?
        }
    };
    if let Some(step) = time_step {
        config.time_step = step;
    }
    // The constants' messages name the command line's flags (`sim-time-step`): here the
    // keyword `time_step` and the dict's fields.
    config.validate().map_err(|e| {
        let message = e.to_string().replace("sim-time-step", "time_step");
        invalid_parameter(message.replace("sim-", "sim_config."))
    })?;
    Ok(config)
}

/// The candidates with these ids, each once, in the order given.
fn pick(
    all: &[grasp_core::candidates::Grasp],
    ids: &[usize],
) -> PyResult<Vec<grasp_core::candidates::Grasp>> {
    let mut picked: Vec<grasp_core::candidates::Grasp> = Vec::with_capacity(ids.len());
    for &id in ids {
        let grasp = all.get(id).ok_or_else(|| {
            invalid_parameter(format!(
                "invalid grasps: {id} is not a candidate id (0 to {})",
                all.len().saturating_sub(1)
            ))
        })?;
        if !picked.iter().any(|g| g.id == id) {
            picked.push(*grasp);
        }
    }
    if picked.is_empty() {
        return Err(invalid_parameter(
            "invalid grasps: an empty list (give None for every candidate)",
        ));
    }
    Ok(picked)
}

/// A simulation's result: per simulated grasp its physics success rate, 95% interval and
/// nominal outcome; simulation.json as `grasp simulate` writes it.
#[pyclass(frozen, module = "grasp")]
pub struct SimulationOutcome {
    file: SimulationFile,
    json: String,
    /// motion.svg and motion-animated.svg, for a single grasp.
    pictures: Option<(String, String)>,
}

impl SimulationOutcome {
    fn per_grasp<'py, T: numpy::Element>(
        &self,
        py: Python<'py>,
        value: impl Fn(&grasp_coordinator::report::simulation::SimulatedGrasp) -> T,
    ) -> Bound<'py, PyArray1<T>> {
        column(py, &self.file.grasps, value)
    }
}

#[pymethods]
impl SimulationOutcome {
    /// A result from the text of a simulation.json. Raises InvalidResult.
    #[staticmethod]
    fn from_json(text: &str) -> PyResult<SimulationOutcome> {
        from_files(text.to_owned(), None, None)
    }

    /// The simulated grasps' candidate ids (int64), in the order asked.
    #[getter]
    fn ids<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<i64>> {
        self.per_grasp(py, |g| g.id as i64)
    }

    /// Each grasp's physics success rate over the perturbations (float64).
    #[getter]
    fn rate<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        self.per_grasp(py, |g| g.rate)
    }

    /// Each rate's 95% Wilson interval, shape (grasps, 2).
    #[getter]
    fn interval95<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        pairs(py, &self.file.grasps, |g| g.interval95)
    }

    /// Successes per grasp (int64).
    #[getter]
    fn successes<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<i64>> {
        self.per_grasp(py, |g| count(g.successes))
    }

    /// Perturbations each grasp was simulated on (int64).
    #[getter]
    fn trials<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<i64>> {
        self.per_grasp(py, |g| count(g.trials))
    }

    /// Whether each grasp holds the nominal part in physics (bool).
    #[getter]
    fn nominal_held<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<bool>> {
        self.per_grasp(py, |g| g.nominal_failure.is_none())
    }

    /// simulation.json as `grasp simulate` writes it.
    fn to_json(&self) -> String {
        self.json.clone()
    }

    /// simulation.json as a dict.
    fn to_dict<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        py.import("json")?
            .call_method1("loads", (self.json.as_str(),))
    }

    /// Write simulation.json (and, for a single grasp, motion.svg and motion-animated.svg)
    /// into `folder`, all or nothing, as `grasp simulate --out folder` does.
    fn save(&self, folder: PathBuf) -> PyResult<()> {
        check_output_dir(&folder).map_err(|e| PyOSError::new_err(e.to_string()))?;
        let json_path = folder.join("simulation.json");
        let still_path = folder.join("motion.svg");
        let animation_path = folder.join("motion-animated.svg");
        let mut files: Vec<(&std::path::Path, &[u8])> = vec![(&json_path, self.json.as_bytes())];
        if let Some((still, animation)) = &self.pictures {
            files.push((&still_path, still.as_bytes()));
            files.push((&animation_path, animation.as_bytes()));
        }
        write_all_or_nothing(&files).map_err(|e| PyOSError::new_err(format!("{e:#}")))
    }

    /// Pickling and copying: the files, rebuilt by `grasp._simulation_from_files`.
    fn __reduce__<'py>(&self, py: Python<'py>) -> PyResult<(Bound<'py, PyAny>, Bound<'py, PyAny>)> {
        let rebuild = py.import("grasp")?.getattr("_simulation_from_files")?;
        let (still, animation) = self.pictures.clone().unzip();
        let args = (self.json.as_str(), still, animation)
            .into_pyobject(py)?
            .into_any();
        Ok((rebuild, args))
    }

    /// The motion of a single simulated grasp (shown by Jupyter); None for several.
    fn _repr_svg_(&self) -> Option<String> {
        self.pictures.as_ref().map(|(still, _)| still.clone())
    }

    fn __repr__(&self) -> String {
        format!(
            "SimulationOutcome({:?}: {} grasps x {} perturbations)",
            self.file.part,
            self.file.grasps.len(),
            self.file.parameters.perturbations
        )
    }
}

fn from_files(
    json: String,
    still: Option<String>,
    animation: Option<String>,
) -> PyResult<SimulationOutcome> {
    let file: SimulationFile = serde_json::from_str(&json).map_err(|e| {
        crate::InvalidResult::new_err(format!(
            "not a simulation.json (docs/result-format.md): {e}"
        ))
    })?;
    Ok(SimulationOutcome {
        file,
        json,
        pictures: still.zip(animation),
    })
}

/// Unpickling: a SimulationOutcome from its files.
#[pyfunction]
#[pyo3(signature = (json, still=None, animation=None))]
pub fn _simulation_from_files(
    json: String,
    still: Option<String>,
    animation: Option<String>,
) -> PyResult<SimulationOutcome> {
    from_files(json, still, animation)
}
