//! `grasp` for Python: the planner of `grasp-core` through PyO3, in-process, through workers
//! or submitted to a coordinator.
//!
//! Nothing here computes: a part goes through the part file's own parser (`Part::from_json_str`,
//! the same checks and messages as a file); a plan's keywords fill the library's settings
//! structs (`PlanSettings` for the model and the search, `ClusterSettings` for the workers),
//! resolved by their one `resolve` as the command line's flags are (the same defaults, checks
//! and messages); the planner is `grasp_core::plan::plan`, the library's `plan_on_cluster` or
//! its v2 client (`grasp_coordinator::client`), with the GIL released; and the files a result
//! saves are the library's own (`result_file`, `whisker`, `write_plan_outputs`, all or nothing).
//!
//! Architecture Invariant: this crate converts between Python and the Rust types and nothing
//! else, and stands on the libraries only, never on the command line's crate; a number it
//! returns is one the CLI would write for the same part, parameters and seed.

mod arrays;
mod cluster;
mod inputs;
mod inspect;
mod jobs;
mod outcome;
mod run;
mod simulate;
mod tolerance;

use std::path::PathBuf;
use std::time::{Duration, Instant};

use grasp_coordinator::client::{self, Ended, Submission};
use grasp_coordinator::files::{MAX_PART_FILE_BYTES, read_bounded_text};
use grasp_coordinator::render::whisker::whisker;
use grasp_coordinator::report::physics::with_physics;
use grasp_coordinator::report::{Distributed, result_file};
use grasp_coordinator::scheduler::{
    ClusterConfig, ClusterSettings, plan_by_physics_on_cluster, plan_on_cluster,
};
use grasp_core::gripper::GripperSpec;
use grasp_core::part::{Part as CorePart, PartSpec};
use grasp_core::plan::{
    PlanConfig, PlanError, PlanOutputs, PlanResult, PlanSettings, Progress, Reduction,
    ReductionKind, Stop, StrategyKind, SuccessMatrix, plan_until,
};
use grasp_core::tolerance::{Sigma, ToleranceSpec};
use grasp_proto::convert::v2::{parameters_to_wire, part_to_wire, reduction_to_wire};
use grasp_proto::v2;
use grasp_sim::config::SimConfig;
use grasp_sim::plan::{PhysicsJob, PhysicsPlan, physics_race_config, plan_by_physics};
use numpy::ndarray::Array2;
use numpy::{IntoPyArray, PyArray2};
use outcome::PlanOutcome;
use pyo3::conversion::FromPyObjectOwned;
use pyo3::create_exception;
use pyo3::exceptions::{PyOSError, PyTypeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use run::{Interruption, ProgressCallback};

create_exception!(
    grasp,
    InvalidPart,
    PyValueError,
    "The part is not one the planner can work on (the message names the problem)."
);
create_exception!(
    grasp,
    InvalidParameter,
    PyValueError,
    "A planning parameter is out of its range or contradicts another."
);
create_exception!(
    grasp,
    InvalidResult,
    PyValueError,
    "A file or text that is not a plan's result (result.json, matrix.bin)."
);
create_exception!(
    grasp,
    Stopped,
    pyo3::exceptions::PyRuntimeError,
    "A run stopped before its end by its progress callback (it returned False)."
);
create_exception!(
    grasp,
    ClusterError,
    pyo3::exceptions::PyRuntimeError,
    "A run through workers failed (no worker reachable, a shard out of attempts, ...)."
);

fn invalid_part(error: impl std::fmt::Display) -> PyErr {
    InvalidPart::new_err(error.to_string())
}

fn invalid_parameter(error: impl std::fmt::Display) -> PyErr {
    InvalidParameter::new_err(keyword_names(&error.to_string()))
}

/// The library's messages name the command line's flags (`--max-perturbations`); Python's
/// keywords are the same names with underscores (`max_perturbations`).
fn keyword_names(message: &str) -> String {
    let mut out = String::with_capacity(message.len());
    let mut rest = message;
    while let Some(at) = rest.find("--") {
        out.push_str(&rest[..at]);
        let after = &rest[at + 2..];
        let length = after
            .find(|c: char| !(c.is_ascii_lowercase() || c.is_ascii_digit() || c == '-'))
            .unwrap_or(after.len());
        match length {
            0 => out.push_str("--"),
            _ => out.push_str(&after[..length].replace('-', "_")),
        }
        rest = &after[length..];
    }
    out.push_str(rest);
    out
}

/// A part: an extruded polygon, its centre of mass and its tolerance.
///
/// Part(vertices, *, com=None, tolerance=None, name="part", units="mm", description=None)
///
/// vertices : any (n, 2) array-like of numbers (a numpy array, a list of (x, y)), in either
///     order, the polygon closing itself. A vertex that is not finite is refused by its index.
/// com : (x, y), default the area centroid.
/// tolerance : dict, `{"vertex_sigma": s, "com_sigma": s}`, each a fraction of R_max (a number
///     or `{"fraction_of_r_max": f}`) or `{"absolute": length}`; a key left out keeps its
///     default (0.02 and 0.07 R_max).
///
/// Also `Part.from_file(path, ...)` (a part file or a drawing) and `Part.from_json(text)`.
/// Equal parts are the same part file; parts pickle and copy.
#[pyclass(frozen, module = "grasp")]
struct Part {
    inner: CorePart,
}

#[pymethods]
impl Part {
    /// A part from its outline: any (n, 2) array-like of numbers (a numpy array, a list of
    /// (x, y) or of [x, y]; numpy scalars too), in either order, as a part file gives it.
    /// `com` (x, y) defaults to the area centroid; `tolerance` is a dict `{"vertex_sigma":
    /// ..., "com_sigma": ...}`, each a fraction of R_max (a number or `{"fraction_of_r_max":
    /// f}`) or `{"absolute": length}`, a key left out keeping its default (0.02 and 0.07
    /// R_max). `gripper` is the part file's gripper, any fields of a gripper file
    /// (docs/part-format.md, "The gripper"): every call on this part starts from it. Raises
    /// InvalidPart naming the problem (a vertex that is not finite, a self-crossing outline,
    /// ...), InvalidParameter for a bad tolerance or gripper, TypeError for what is not an
    /// outline.
    #[new]
    #[pyo3(signature = (vertices, *, com=None, tolerance=None, gripper=None, name="part".to_owned(), units="mm".to_owned(), description=None))]
    fn new(
        vertices: &Bound<'_, PyAny>,
        com: Option<&Bound<'_, PyAny>>,
        tolerance: Option<&Bound<'_, PyAny>>,
        gripper: Option<&Bound<'_, PyDict>>,
        name: String,
        units: String,
        description: Option<String>,
    ) -> PyResult<Self> {
        let spec = PartSpec {
            name,
            units,
            description,
            vertices: inputs::outline(vertices)?,
            com: com.map(|c| inputs::point(c, "com")).transpose()?,
            tolerance: tolerance
                .map(|t| inputs::tolerance(t, ToleranceSpec::default()))
                .transpose()?,
            gripper: gripper.map(gripper_from_dict).transpose()?,
            drawing: None,
        };
        let inner = CorePart::from_spec(spec).map_err(invalid_part)?;
        Ok(Part { inner })
    }

    /// The part file's gripper as a dict of the fields it names, or None.
    #[getter]
    fn gripper<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        match self.inner.gripper() {
            None => Ok(py.None().into_bound(py)),
            Some(gripper) => {
                let text = serde_json::to_string(gripper).map_err(formatting_failed)?;
                py.import("json")?.call_method1("loads", (text,))
            }
        }
    }

    /// A part from the text of a part file (JSON, docs/part-format.md), as `to_json` gives it.
    #[staticmethod]
    fn from_json(text: &str) -> PyResult<Part> {
        let inner = CorePart::from_json_str(text).map_err(invalid_part)?;
        Ok(Part { inner })
    }

    /// The part file (JSON) of this part: outline, COM, tolerance, drawing; `from_json` and
    /// `grasp plan` read it back as this part.
    fn to_json(&self) -> PyResult<String> {
        serde_json::to_string_pretty(&self.inner.to_spec()).map_err(formatting_failed)
    }

    /// The same part with another tolerance (a dict as `Part` takes, missing keys kept from
    /// this part's).
    fn with_tolerance(&self, tolerance: &Bound<'_, PyAny>) -> PyResult<Part> {
        let spec = inputs::tolerance(tolerance, self.inner.tolerance())?;
        let inner = self
            .inner
            .clone()
            .with_tolerance(spec)
            .map_err(invalid_parameter)?;
        Ok(Part { inner })
    }

    /// The tolerance as the part file states it: `{"vertex_sigma": {"fraction_of_r_max":
    /// 0.02}, "com_sigma": {...}}`.
    #[getter]
    fn tolerance<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let text = serde_json::to_string(&self.inner.tolerance()).map_err(formatting_failed)?;
        py.import("json")?.call_method1("loads", (text,))
    }

    /// The tolerance's standard deviations in part units: (vertex, com).
    #[getter]
    fn sigmas(&self) -> (f64, f64) {
        let sigmas = self.inner.tolerance().resolve(self.inner.r_max());
        (sigmas.vertex, sigmas.com)
    }

    /// Equal parts are the same part file: outline, COM, tolerance, name, units, drawing (how
    /// the outline was given, in which order, does not count).
    fn __eq__(&self, other: &Bound<'_, PyAny>) -> bool {
        other
            .cast::<Part>()
            .is_ok_and(|other| other.get().inner.to_spec() == self.inner.to_spec())
    }

    /// Pickling and copying: the part file, read back by `Part.from_json`.
    fn __reduce__<'py>(&self, py: Python<'py>) -> PyResult<(Bound<'py, PyAny>, (String,))> {
        let rebuild = py.get_type::<Part>().getattr("from_json")?;
        Ok((rebuild, (self.to_json()?,)))
    }

    /// Read a part file (JSON, docs/part-format.md) or import a drawing (.dxf, .svg;
    /// docs/drawings.md) with the import's keywords, as `grasp import` takes them:
    /// `outline` (a handle, block name or SVG id), `layer`, `units` ("mm", "in", "m", for a
    /// drawing that states none), `arc_tolerance` and `join_gap` (lengths in part units), and
    /// `tolerance` in the part file's shape. The import's warnings are Python warnings.
    #[staticmethod]
    #[pyo3(signature = (path, *, outline=None, layer=None, units=None, arc_tolerance=None, join_gap=None, tolerance=None))]
    #[allow(clippy::too_many_arguments)] // Python keywords, each its own import setting.
    fn from_file(
        py: Python<'_>,
        path: PathBuf,
        outline: Option<String>,
        layer: Option<String>,
        units: Option<String>,
        arc_tolerance: Option<f64>,
        join_gap: Option<f64>,
        tolerance: Option<Bound<'_, PyAny>>,
    ) -> PyResult<Self> {
        if !path.is_file() {
            return Err(PyOSError::new_err(format!(
                "cannot read part file {}: no such file",
                path.display()
            )));
        }
        let is_drawing = grasp_cad::Format::of_path(&path).is_some();
        let drawings_only = |name: &str| {
            invalid_parameter(format!(
                "{name} applies to drawings (.dxf, .svg), and {} is a part file",
                path.display()
            ))
        };
        let units = units
            .map(|u| u.parse::<grasp_cad::Units>())
            .transpose()
            // On a part file, any units are out of place, known or not.
            .map_err(|e| match is_drawing {
                true => invalid_parameter(e),
                false => drawings_only("units"),
            })?;
        let settings = grasp_cad::ImportSettings {
            outline,
            layer,
            units,
            arc_tolerance,
            join_gap,
            tolerance: tolerance
                .map(|t| inputs::tolerance(&t, ToleranceSpec::default()))
                .transpose()?,
        };
        if !is_drawing {
            // A part file takes a tolerance too; the rest applies to drawings only.
            let given = settings.given();
            if let Some(name) = given.iter().find(|&&name| name != "tolerance") {
                return Err(drawings_only(name));
            }
            let text = read_bounded_text(&path, MAX_PART_FILE_BYTES).map_err(invalid_part)?;
            let inner = CorePart::from_json_str(&text).map_err(|e| {
                invalid_part(format!("{} is not a valid part: {e}", path.display()))
            })?;
            let inner = match settings.tolerance {
                Some(t) => inner.with_tolerance(t).map_err(invalid_part)?,
                None => inner,
            };
            return Ok(Part { inner });
        }
        let imported = py
            .detach(|| grasp_cad::import_file(&path, &settings))
            .map_err(invalid_part)?;
        let warn = py.import("warnings")?;
        for warning in &imported.warnings {
            warn.call_method1("warn", (format!("{}: {warning}", path.display()),))?;
        }
        Ok(Part {
            inner: imported.into_part(),
        })
    }

    /// The drawing the part was imported from (file, outline, units, flattening, holes), as
    /// the part file records it; None for a part not from a drawing.
    #[getter]
    fn drawing<'py>(&self, py: Python<'py>) -> PyResult<Option<Bound<'py, PyAny>>> {
        let Some(drawing) = self.inner.drawing() else {
            return Ok(None);
        };
        let text = serde_json::to_string(drawing).map_err(invalid_part)?;
        Ok(Some(py.import("json")?.call_method1("loads", (text,))?))
    }

    #[getter]
    fn name(&self) -> &str {
        self.inner.name()
    }

    /// The outline as an (n, 2) float64 array (counter-clockwise, as the planner uses it).
    #[getter]
    fn vertices<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let points = self.inner.vertices();
        let flat: Vec<f64> = points.iter().flat_map(|p| [p.x, p.y]).collect();
        let array = Array2::from_shape_vec((points.len(), 2), flat).map_err(invalid_part)?;
        Ok(array.into_pyarray(py))
    }

    #[getter]
    fn com(&self) -> (f64, f64) {
        let c = self.inner.com();
        (c.x, c.y)
    }

    /// R_max: the largest distance from the area centroid of the nominal outline to a vertex
    /// (the model's length scale; fractional sigmas are fractions of it).
    #[getter]
    fn r_max(&self) -> f64 {
        self.inner.r_max()
    }

    fn __repr__(&self) -> String {
        format!(
            "Part({:?}, {} vertices, R_max {:.4})",
            self.inner.name(),
            self.inner.vertices().len(),
            self.inner.r_max()
        )
    }
}

fn formatting_failed(error: impl std::fmt::Display) -> PyErr {
    pyo3::exceptions::PyRuntimeError::new_err(format!("cannot format the result: {error}"))
}

/// The outcome of a plan run here or through workers: `grasp plan`'s files made from it.
fn outcome_of_result(
    part: &CorePart,
    config: &PlanConfig,
    mut result: PlanResult,
    distributed: Option<&Distributed>,
    (evaluation, total): (Duration, Duration),
    physics: Option<&PhysicsRun>,
) -> PyResult<PlanOutcome> {
    let mut file = result_file(part, config, &result, distributed, evaluation, total);
    let whisker_svg = match physics {
        None => whisker(part, &result),
        Some(run) => with_physics(&mut file, part, &result, &run.plan, &run.sim, run.elapsed),
    };
    let result_json = serde_json::to_string_pretty(&file).map_err(formatting_failed)?;
    PlanOutcome::from_files(result_json, whisker_svg, result.matrix.take())
}

/// A physics plan run beside the model's (judge="physics") and what it ran on.
struct PhysicsRun {
    plan: PhysicsPlan,
    sim: SimConfig,
    elapsed: Duration,
}

/// The outcome of a plan a coordinator ran: the files it sent.
fn outcome_of_wire(result: v2::PlanResult, matrix: Option<SuccessMatrix>) -> PyResult<PlanOutcome> {
    let (Some(result_json), Some(whisker_svg)) = (result.result_json, result.whisker_svg) else {
        return Err(ClusterError::new_err(
            "the coordinator's result came without its files",
        ));
    };
    PlanOutcome::from_files(result_json, whisker_svg, matrix)
}

fn plan_error(error: PlanError) -> PyErr {
    match error {
        PlanError::Parameter(e) => invalid_parameter(e),
        other => pyo3::exceptions::PyRuntimeError::new_err(other.to_string()),
    }
}

/// Plan grasps for a toleranced part: per candidate grasp, Q, the share of perturbed parts on
/// which the model proves the push-grasp succeeds (a lower bound on its success probability).
///
/// Runs in-process; through workers (`workers` or `workers_dns`); or as a job of a running
/// `grasp coordinator` (`coordinator`). Every keyword is the command line's `grasp plan` flag
/// of the same name, with its default; each is described below (docs/model.md explains the
/// model's). The GIL is
/// released while it runs. Ctrl-C (KeyboardInterrupt) stops it within a second, and through a
/// coordinator cancels the job; so does a `progress` that returns False (raising
/// grasp.Stopped) or raises (its exception is raised).
///
/// Parameters
/// ----------
/// part : Part
/// perturbations : int, default 100
///     N, the perturbed parts per grasp (1 to 10^9); or `schedule`, N per round.
/// seed : int, default 1
///     The job seed: the same seed, part and parameters give the same numbers everywhere.
/// schedule : list of int
///     Perturbations per round for elimination (sums to N).
/// elimination : float, default 0
///     R, the share of grasps dropped after each round, in [0, 1).
/// strategy : str, default "uniform"
///     "uniform", "elimination", "race" (certified best-grasp search: `epsilon`, `delta`,
///     `batch`, `max_perturbations`; its certificate is `to_dict()["search"]`) or "thompson"
///     (Thompson sampling: `top`, `batch`, `max_perturbations`; no guarantee).
/// epsilon, delta : float
///     A race's indifference zone and error probability (defaults 0.02 and 0.05; epsilon 0
///     asks for the strictly best grasp).
/// batch : int
///     Perturbations per round of a race or Thompson sampling.
/// max_perturbations : int
///     A search's budget of perturbations.
/// top : int
///     Grasps Thompson sampling evaluates per batch.
/// dc : float, default 0.05
///     Candidate filter distance, a fraction of R_max.
/// rho : float
///     Candidate density along the outline (per R_max).
/// angles : int / max_angle : float / angle_list : list of float
///     The approach angles: a count up to `max_angle` degrees, or the list itself.
/// jaw_width, jaw_width_abs : float
///     The jaw width, a fraction of D_max or in part units (one of the two; default 0.25
///     D_max).
/// mu : float
///     Friction coefficient at the jaws (default 0.7).
/// gripper : dict, optional
///     Any fields of a gripper file (docs/part-format.md, "The gripper"), over the part
///     file's own gripper; the gripper keywords override both.
/// stroke, stroke_abs : float
///     Jaw 1's longest push after first touching the part, a fraction of R_max or in part
///     units (default 2 R_max): the model's long_push rule and the simulator's push limit.
/// jaw_depth, jaw_depth_abs, approach_gap, approach_gap_abs : float
///     The jaws' thickness (default 0.25 R_max) and the gap before the push (default 0.02
///     R_max), for the simulator.
/// closing_force : float
///     Jaw 2's force in units of the force that slides the part on the table (default 5),
///     for the simulator.
/// vertex_sigma, com_sigma : float
///     The part's tolerance replaced: standard deviations as fractions of R_max (R_max is
///     measured from the area centroid of the nominal outline).
/// vertex_sigma_abs, com_sigma_abs : float
///     The same in part units (each excludes its fractional twin).
/// length_tolerance, length_margin, angle_margin : float
///     The model's numerical margins (docs/model.md).
/// slip_closure, strict_vertex_closure : bool, default False
///     The model's optional closure rules.
/// max_attempts : int, default 32
///     Draws tried per perturbation before it counts as invalid.
/// threads : int, default 0
///     Threads in-process (0: all cores); results do not depend on it.
/// matrix : bool, default True
///     Keep the success matrix (`PlanOutcome.matrix`).
/// progress : callable(evaluated, total), optional
///     Told as perturbations finish, from any thread. For a search, `total` is the budget
///     until the search ends early, when a last call gives (used, used).
/// mode : str, default "sync"
///     Through workers: "sync" (the same numbers everywhere), "async" (the first `first`
///     shards; the result records which) or "backup" (speculative copies of stragglers).
/// first : int
///     With mode="async": the shards that make the result.
/// workers : list of str
///     Worker addresses "host:port".
/// workers_dns : str
///     A DNS name whose addresses are the workers ("name:port").
/// resolve_timeout, shard_deadline : float
///     Seconds to wait for the name to resolve, and for one shard.
/// shard_size, shard_attempts, worker_slots, max_message_bytes : int
///     How the job is cut and sent (defaults: 25, 3, the worker's, 64 MiB).
/// token_file : path
///     The bearer token's file (else the GRASP_TOKEN variable).
/// tls_ca : path / tls_domain : str
///     TLS to the workers or coordinator.
/// coordinator : str
///     "http://host:port" of a running `grasp coordinator`.
/// no_cache : bool, default False
///     With a coordinator: compute even if its store holds this job's result.
/// reconnect_for : float, default 60
///     With a coordinator: seconds to keep trying one that went away mid-job.
/// judge : str, default "model"
///     "physics" also races the candidates in simulation on the same perturbations
///     (docs/model.md, "Physics in the plan"): the outcome's `p`, `p_interval95`,
///     `physics_best` and `model_error` then stand beside Q. Here or through workers.
/// sim_config : dict / time_step : float
///     With judge="physics": the simulation's constants, as for `simulate`.
///
/// Returns
/// -------
/// PlanOutcome
///
/// Raises
/// ------
/// InvalidParameter
///     A keyword out of its range or contradicting another (the message names it).
/// InvalidPart
///     A part the planner cannot use.
/// ClusterError
///     A run through workers or a coordinator failed.
/// Stopped
///     The progress callback returned False.
/// KeyboardInterrupt
///     Ctrl-C while it ran.
#[pyfunction]
#[pyo3(signature = (part, *, progress=None, **keywords))]
#[pyo3(
    text_signature = "(part, *, perturbations=100, seed=1, schedule=None, elimination=0.0, strategy='uniform', epsilon=None, delta=None, batch=None, max_perturbations=None, top=None, dc=None, rho=None, angles=None, max_angle=None, angle_list=None, jaw_width=None, jaw_width_abs=None, mu=None, gripper=None, stroke=None, stroke_abs=None, jaw_depth=None, jaw_depth_abs=None, approach_gap=None, approach_gap_abs=None, closing_force=None, vertex_sigma=None, com_sigma=None, vertex_sigma_abs=None, com_sigma_abs=None, length_tolerance=None, length_margin=None, angle_margin=None, slip_closure=False, strict_vertex_closure=False, max_attempts=32, threads=0, matrix=True, progress=None, mode='sync', first=None, workers=None, workers_dns=None, resolve_timeout=None, shard_size=None, shard_deadline=None, shard_attempts=None, worker_slots=None, max_message_bytes=None, token_file=None, tls_ca=None, tls_domain=None, coordinator=None, no_cache=False, reconnect_for=60.0, judge='model', sim_config=None, time_step=None)"
)]
fn plan(
    py: Python<'_>,
    part: &Part,
    progress: Option<Py<PyAny>>,
    keywords: Option<&Bound<'_, PyDict>>,
) -> PyResult<PlanOutcome> {
    let started = Instant::now();
    let request = PlanRequest::from_keywords(py, keywords)?;
    let config = resolve_for(request.settings.clone(), &part.inner)?;
    let part = request.part(&part.inner)?;
    let reduction = request.reduction(&config)?;
    // A physics plan that cannot run is refused before the model's plan runs.
    let physics_job = request
        .physics
        .map(|sim| PhysicsJob::new(&part, &config, physics_race_config(&config), sim))
        .transpose()
        .map_err(plan_error)?;
    let cluster = request
        .cluster
        .resolve()
        .map_err(|e| invalid_parameter(format!("{e:#}")))?;
    let interruption = Interruption::new();
    let callback = ProgressCallback::new(progress, &interruption);
    let report = |p: Progress| callback.call(p);
    let stopped = |error: PyErr| interruption.raised("the plan").unwrap_or(error);
    let evaluation_started = Instant::now();
    let outcome = match (&request.coordinator, cluster) {
        (Some(_), Some(_)) => {
            return Err(invalid_parameter(
                "coordinator and workers exclude each other: a coordinator plans on its own workers",
            ));
        }
        (Some(_), None) if physics_job.is_some() => {
            return Err(invalid_parameter(
                "judge=\"physics\" runs here or through workers, not through a coordinator",
            ));
        }
        (Some(url), None) => {
            let submission = request.submission(&part, &config, reduction);
            let ended = interruption
                .run(py, || {
                    submit(
                        url,
                        &request.remote(),
                        submission,
                        &report,
                        interruption.stop(),
                    )
                })
                .map_err(stopped)?;
            let Ended::Plan { result, matrix } = ended else {
                return Err(ClusterError::new_err(
                    "the coordinator answered a plan with a simulation",
                ));
            };
            outcome_of_wire(*result, matrix)?
        }
        (None, Some(cluster)) => {
            if physics_job.is_some() && matches!(reduction, Reduction::Async { .. }) {
                return Err(invalid_parameter(
                    "judge=\"physics\" races on whole rounds: use mode=\"sync\" or \"backup\"",
                ));
            }
            let run = ClusterRun {
                cluster: &cluster,
                reduction,
                outputs: request.outputs(),
            };
            let outcome = interruption
                .run(py, || {
                    run.plan(&part, &config, &report, interruption.stop())
                })
                .map_err(stopped)?;
            let evaluation = evaluation_started.elapsed();
            let physics = physics_job
                .as_ref()
                .map(|job| {
                    let started = Instant::now();
                    interruption
                        .run(py, || run.physics(job, &report, interruption.stop()))
                        .map_err(stopped)
                        .map(|plan| PhysicsRun {
                            plan,
                            sim: *job.sim(),
                            elapsed: started.elapsed(),
                        })
                })
                .transpose()?;
            let distributed = Distributed {
                mode: reduction.name(),
                shard_size: outcome.shard_size,
                workers: &outcome.workers,
                async_report: outcome.async_report.as_ref(),
            };
            let times = (evaluation, started.elapsed());
            outcome_of_result(
                &part,
                &config,
                outcome.result,
                Some(&distributed),
                times,
                physics.as_ref(),
            )?
        }
        (None, None) => {
            if reduction != Reduction::Sync {
                return Err(invalid_parameter(
                    "mode and first need workers or a coordinator (an in-process run is always complete)",
                ));
            }
            let outputs = request.outputs();
            let result = interruption
                .run(py, || {
                    plan_until(&part, &config, outputs, &report, interruption.stop())
                })
                .map_err(|e| stopped(plan_error(e)))?;
            let evaluation = evaluation_started.elapsed();
            let physics = physics_job
                .as_ref()
                .map(|job| {
                    let started = Instant::now();
                    interruption
                        .run(py, || plan_by_physics(job, &report, interruption.stop()))
                        .map_err(|e| stopped(plan_error(e)))
                        .map(|plan| PhysicsRun {
                            plan,
                            sim: *job.sim(),
                            elapsed: started.elapsed(),
                        })
                })
                .transpose()?;
            let times = (evaluation, started.elapsed());
            outcome_of_result(&part, &config, result, None, times, physics.as_ref())?
        }
    };
    // A callback that raised or declined on the last step stops nothing but is still heard.
    if let Some(error) = interruption.raised("the plan") {
        return Err(error);
    }
    callback.complete(py)?;
    Ok(outcome)
}

/// Submit to a coordinator and follow the job to its end with the library's client; a stop
/// cancels the job.
fn submit(
    url: &str,
    remote: &Remote,
    submission: Submission,
    report: &(dyn Fn(Progress) + Sync),
    stop: &Stop,
) -> PyResult<Ended> {
    let token = remote.cluster.token().map_err(invalid_parameter)?;
    let tls = remote.cluster.tls().map_err(invalid_parameter)?;
    let following = client::Following {
        url,
        token: token.as_deref(),
        tls: tls.as_ref(),
        reconnect_for: remote.reconnect_for,
        stop,
    };
    let followed = client::submit_and_follow(following, submission, report)
        .map_err(|e| ClusterError::new_err(anyhow_chain(&e)))?;
    Ok(followed.ended)
}

/// How a call reaches a coordinator: the cluster keywords' token and TLS, and how long to
/// keep following a job whose coordinator went away.
struct Remote<'a> {
    cluster: &'a ClusterSettings,
    reconnect_for: Duration,
}

/// Run `work` (a run through workers) to its end on a runtime of its own; `None` when `stop`
/// came first, which drops the run and so cancels its shard calls.
fn on_runtime<T>(work: impl std::future::Future<Output = T>, stop: &Stop) -> PyResult<Option<T>> {
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
        .map_err(|e| ClusterError::new_err(format!("cannot start the async runtime: {e}")))?;
    Ok(runtime.block_on(async {
        tokio::select! {
            done = work => Some(done),
            () = client::requested(stop) => None,
        }
    }))
}

/// An error with its sources, `: `-separated, as the command line prints it.
fn anyhow_chain(error: &dyn std::error::Error) -> String {
    let mut text = error.to_string();
    let mut source = error.source();
    while let Some(cause) = source {
        text.push_str(": ");
        text.push_str(&cause.to_string());
        source = cause.source();
    }
    text
}

/// A plan through workers, on a runtime of its own.
struct ClusterRun<'a> {
    cluster: &'a ClusterConfig,
    reduction: Reduction,
    outputs: PlanOutputs,
}

impl ClusterRun<'_> {
    fn plan(
        &self,
        part: &CorePart,
        config: &PlanConfig,
        report: &(dyn Fn(Progress) + Sync),
        stop: &Stop,
    ) -> PyResult<grasp_coordinator::scheduler::ClusterOutcome> {
        let planned = plan_on_cluster(
            part,
            config,
            self.outputs,
            self.cluster,
            self.reduction,
            report,
        );
        let Some(planned) = on_runtime(planned, stop)? else {
            return Err(Stopped::new_err("the plan stopped"));
        };
        planned.map_err(cluster_error)
    }

    /// The physics race of judge="physics" through the workers.
    fn physics(
        &self,
        job: &PhysicsJob,
        report: &(dyn Fn(Progress) + Sync),
        stop: &Stop,
    ) -> PyResult<PhysicsPlan> {
        let planned = plan_by_physics_on_cluster(job, self.cluster, self.reduction, report);
        let Some(planned) = on_runtime(planned, stop)? else {
            return Err(Stopped::new_err("the plan stopped"));
        };
        planned.map(|outcome| outcome.plan).map_err(cluster_error)
    }
}

/// A run through workers that failed: a bad parameter as such, anything else a ClusterError.
fn cluster_error(error: grasp_coordinator::scheduler::ClusterError) -> PyErr {
    match error {
        grasp_coordinator::scheduler::ClusterError::Plan(e) => plan_error(e),
        other => ClusterError::new_err(anyhow_chain(&other)),
    }
}

/// The `judge` keyword and the simulation's: the constants with judge="physics", `None` with
/// the model alone (which takes no simulation keyword).
fn physics_judge(py: Python<'_>, kw: &mut Keywords<'_>) -> PyResult<Option<SimConfig>> {
    let judge: Option<String> = kw.take("judge")?;
    let sim_config: Option<Py<PyDict>> = kw.take("sim_config")?;
    let time_step: Option<f64> = kw.take("time_step")?;
    match judge.as_deref().unwrap_or("model") {
        "model" if sim_config.is_some() || time_step.is_some() => Err(invalid_parameter(
            "sim_config and time_step go with judge=\"physics\"",
        )),
        "model" => Ok(None),
        "physics" => {
            let dict = sim_config.as_ref().map(|d| d.bind(py));
            simulate::sim_constants(py, dict, time_step).map(Some)
        }
        other => Err(invalid_parameter(format!(
            "invalid judge: {other:?} is not one of \"model\", \"physics\""
        ))),
    }
}

/// `plan`'s keywords, read into the library's settings: the model's and the search's
/// (`PlanSettings`), the workers' (`ClusterSettings`), and how this call runs.
struct PlanRequest {
    settings: PlanSettings,
    cluster: ClusterSettings,
    /// Sigmas replacing the part's tolerance (a fraction of R_max or a length).
    vertex_sigma: Option<Sigma>,
    com_sigma: Option<Sigma>,
    matrix: bool,
    mode: Option<String>,
    first: Option<usize>,
    coordinator: Option<String>,
    /// With a coordinator: compute even if its store holds the same job's result.
    no_cache: bool,
    /// With a coordinator: how long to keep trying one that went away mid-job.
    reconnect_for: Duration,
    /// With judge="physics": the simulation's constants.
    physics: Option<SimConfig>,
}

impl PlanRequest {
    /// Read every keyword; one that `plan` does not take is a TypeError, as Python's own.
    fn from_keywords(py: Python<'_>, keywords: Option<&Bound<'_, PyDict>>) -> PyResult<Self> {
        let mut kw = Keywords::new(py, keywords, "plan")?;
        let request = PlanRequest {
            settings: plan_settings(&mut kw)?,
            cluster: cluster_settings(&mut kw)?,
            vertex_sigma: sigma_keywords(&mut kw, "vertex_sigma")?,
            com_sigma: sigma_keywords(&mut kw, "com_sigma")?,
            matrix: kw.take("matrix")?.unwrap_or(true),
            mode: kw.take("mode")?,
            first: kw.take("first")?,
            coordinator: kw.take("coordinator")?,
            no_cache: kw.take("no_cache")?.unwrap_or(false),
            reconnect_for: reconnect_for(kw.take("reconnect_for")?)?,
            physics: physics_judge(py, &mut kw)?,
        };
        kw.finish()?;
        Ok(request)
    }

    fn remote(&self) -> Remote<'_> {
        Remote {
            cluster: &self.cluster,
            reconnect_for: self.reconnect_for,
        }
    }

    /// The part with the sigma keywords in place of its tolerance.
    fn part(&self, part: &CorePart) -> PyResult<CorePart> {
        apply_sigmas(part, self.vertex_sigma, self.com_sigma)
    }

    fn reduction(&self, config: &PlanConfig) -> PyResult<Reduction> {
        let kind: ReductionKind = self
            .mode
            .as_deref()
            .unwrap_or(ReductionKind::Sync.name())
            .parse()
            .map_err(invalid_parameter)?;
        Reduction::new(kind, self.first, config.fixed_rounds()).map_err(invalid_parameter)
    }

    fn outputs(&self) -> PlanOutputs {
        PlanOutputs {
            matrix: self.matrix,
        }
    }

    /// The v2 request for a coordinator: the resolved parameters, the files asked back.
    fn submission(&self, part: &CorePart, config: &PlanConfig, reduction: Reduction) -> Submission {
        let (mode, first_shards) = reduction_to_wire(reduction);
        Submission::Plan(Box::new(v2::SubmitPlanRequest {
            part: Some(part_to_wire(part)),
            parameters: Some(parameters_to_wire(config)),
            mode: mode as i32,
            first_shards,
            shard_size: self.cluster.shard_size,
            keep_matrix: self.matrix,
            include_result_json: true,
            include_whisker_svg: true,
            // One id per call: a resubmission of this call's request follows its job.
            request_id: uuid::Uuid::new_v4().to_string(),
            no_cache: self.no_cache,
        }))
    }
}

/// A sigma from its keyword (a fraction of R_max) or its `_abs` twin (part units), not both.
fn sigma_keywords(kw: &mut Keywords<'_>, name: &str) -> PyResult<Option<Sigma>> {
    let fraction: Option<f64> = kw.take(name)?;
    let absolute: Option<f64> = kw.take(&format!("{name}_abs"))?;
    match (fraction, absolute) {
        (Some(_), Some(_)) => Err(invalid_parameter(format!(
            "{name} and {name}_abs exclude each other: give the sigma as a fraction of R_max or in part units"
        ))),
        (Some(f), None) => Ok(Some(Sigma::FractionOfRMax(f))),
        (None, Some(a)) => Ok(Some(Sigma::Absolute(a))),
        (None, None) => Ok(None),
    }
}

/// The tolerance's message under the keywords' names: `vertex_sigma_abs` for a length.
fn sigma_keyword_message(
    error: grasp_core::tolerance::InvalidTolerance,
    tolerance: &ToleranceSpec,
) -> String {
    use grasp_core::tolerance::InvalidTolerance;
    let (InvalidTolerance::AbsoluteTooLarge { field, .. }
    | InvalidTolerance::NotANonNegativeNumber { field, .. }
    | InvalidTolerance::FractionTooLarge { field, .. }) = error;
    let sigma = match field {
        "vertex_sigma" => tolerance.vertex_sigma,
        _ => tolerance.com_sigma,
    };
    match sigma {
        Sigma::Absolute(_) => error
            .to_string()
            .replacen(field, &format!("{field}_abs"), 1),
        Sigma::FractionOfRMax(_) => error.to_string(),
    }
}

/// `reconnect_for` in seconds (default a minute), checked.
fn reconnect_for(seconds: Option<f64>) -> PyResult<Duration> {
    match seconds {
        None => Ok(client::DEFAULT_RECONNECT_FOR),
        Some(s) if s.is_finite() && (0.0..=86_400.0).contains(&s) => Ok(Duration::from_secs_f64(s)),
        Some(s) => Err(invalid_parameter(format!(
            "invalid reconnect_for = {s}: from 0 to 86400 seconds"
        ))),
    }
}

/// The model's and the search's keywords, under `grasp plan`'s flag names.
fn plan_settings(kw: &mut Keywords<'_>) -> PyResult<PlanSettings> {
    let strategy: Option<String> = kw.take("strategy")?;
    Ok(PlanSettings {
        perturbations: kw.take("perturbations")?,
        schedule: kw.take("schedule")?,
        elimination: kw.take("elimination")?,
        max_attempts: kw.take("max_attempts")?,
        threads: Some(kw.take("threads")?.unwrap_or(0)),
        strategy: strategy
            .as_deref()
            .map(str::parse::<StrategyKind>)
            .transpose()
            .map_err(invalid_parameter)?,
        epsilon: kw.take("epsilon")?,
        delta: kw.take("delta")?,
        batch: kw.take("batch")?,
        max_perturbations: kw.take("max_perturbations")?,
        top: kw.take("top")?,
        length_tolerance: kw.take("length_tolerance")?,
        length_margin: kw.take("length_margin")?,
        angle_margin: kw.take("angle_margin")?,
        // Python's bools default to off, as the CLI's switches.
        slip_closure: Some(kw.take("slip_closure")?.unwrap_or(false)),
        strict_vertex_closure: Some(kw.take("strict_vertex_closure")?.unwrap_or(false)),
        ..model_settings(kw)?
    })
}

/// The candidates', gripper's and seed's keywords, shared by every call that makes the
/// candidates (`plan`, `simulate`, `inspect`, `tolerance`) under the command line's flag
/// names; the rest of the settings left unset (the model's margins and closure rules are
/// `plan`'s alone, as on the command line).
fn model_settings(kw: &mut Keywords<'_>) -> PyResult<PlanSettings> {
    let mut settings = PlanSettings {
        dc: kw.take("dc")?,
        rho: kw.take("rho")?,
        angles: kw.take("angles")?,
        max_angle: kw.take("max_angle")?,
        angle_list: kw.take("angle_list")?,
        jaw_width: kw.take("jaw_width")?,
        jaw_width_abs: kw.take("jaw_width_abs")?,
        mu: kw.take("mu")?,
        jaw_depth: kw.take("jaw_depth")?,
        jaw_depth_abs: kw.take("jaw_depth_abs")?,
        stroke: kw.take("stroke")?,
        stroke_abs: kw.take("stroke_abs")?,
        approach_gap: kw.take("approach_gap")?,
        approach_gap_abs: kw.take("approach_gap_abs")?,
        closing_force: kw.take("closing_force")?,
        seed: kw.take("seed")?,
        ..PlanSettings::default()
    };
    if let Some(gripper) = kw.take::<Bound<'_, PyDict>>("gripper")? {
        settings.fill_gripper_from(&gripper_from_dict(&gripper)?);
    }
    Ok(settings)
}

/// A gripper dict (the fields of a gripper file, docs/part-format.md), checked.
fn gripper_from_dict(dict: &Bound<'_, PyDict>) -> PyResult<GripperSpec> {
    let text: String = dict
        .py()
        .import("json")?
        .call_method1("dumps", (inputs::plain(dict)?,))?
        .extract()?;
    GripperSpec::from_json_str(&text)
        .map_err(|e| invalid_parameter(format!("invalid gripper: {e}")))
}

/// The settings completed with the part file's gripper (keywords and the `gripper` dict keep
/// precedence), resolved.
fn resolve_for(mut settings: PlanSettings, part: &CorePart) -> PyResult<PlanConfig> {
    if let Some(gripper) = part.gripper() {
        settings.fill_gripper_from(gripper);
    }
    settings.resolve().map_err(invalid_parameter)
}

/// The part with the sigma keywords (`vertex_sigma`, `com_sigma` and their `_abs` twins) in
/// place of its tolerance.
fn with_sigmas(kw: &mut Keywords<'_>, part: &CorePart) -> PyResult<CorePart> {
    let vertex = sigma_keywords(kw, "vertex_sigma")?;
    let com = sigma_keywords(kw, "com_sigma")?;
    apply_sigmas(part, vertex, com)
}

/// `part` with these sigmas in place of its own, checked against the part (a bad one names
/// its keyword).
fn apply_sigmas(part: &CorePart, vertex: Option<Sigma>, com: Option<Sigma>) -> PyResult<CorePart> {
    let mut tolerance = part.tolerance();
    if let Some(sigma) = vertex {
        tolerance.vertex_sigma = sigma;
    }
    if let Some(sigma) = com {
        tolerance.com_sigma = sigma;
    }
    tolerance
        .validate_for(part.r_max())
        .map_err(|e| invalid_parameter(sigma_keyword_message(e, &tolerance)))?;
    part.clone().with_tolerance(tolerance).map_err(invalid_part)
}

/// The workers' keywords, under `grasp plan`'s cluster flags' names.
fn cluster_settings(kw: &mut Keywords<'_>) -> PyResult<ClusterSettings> {
    Ok(ClusterSettings {
        workers: kw.take("workers")?,
        workers_dns: kw.take("workers_dns")?,
        resolve_timeout: kw.take("resolve_timeout")?,
        shard_size: kw.take("shard_size")?,
        shard_deadline: kw.take("shard_deadline")?,
        shard_attempts: kw.take("shard_attempts")?,
        worker_slots: kw.take("worker_slots")?,
        max_message_bytes: kw.take("max_message_bytes")?,
        token_file: kw.take("token_file")?,
        tls_ca: kw.take("tls_ca")?,
        tls_domain: kw.take("tls_domain")?,
    })
}

/// A call's keywords, taken one by one by name: a value of the wrong type is raised with the
/// keyword named, and a keyword nobody took is a TypeError, as for any Python function.
struct Keywords<'py> {
    left: Bound<'py, PyDict>,
    /// The function taking them, for Python's own message on an unknown keyword.
    function: &'static str,
}

impl<'py> Keywords<'py> {
    fn new(
        py: Python<'py>,
        given: Option<&Bound<'py, PyDict>>,
        function: &'static str,
    ) -> PyResult<Self> {
        let left = match given {
            Some(given) => given.copy()?,
            None => PyDict::new(py),
        };
        Ok(Keywords { left, function })
    }

    /// The keyword `name`, if given and not None.
    fn take<T: FromPyObjectOwned<'py>>(&mut self, name: &str) -> PyResult<Option<T>> {
        let Some(value) = self.left.get_item(name)? else {
            return Ok(None);
        };
        self.left.del_item(name)?;
        if value.is_none() {
            return Ok(None);
        }
        match value.extract::<T>() {
            Ok(value) => Ok(Some(value)),
            Err(error) => {
                let error: PyErr = error.into();
                let py = self.left.py();
                let shown = value.repr().map(|r| r.to_string()).unwrap_or_default();
                // A number out of the type's range (-1 for a count) is a bad value; anything
                // else a wrong type.
                if error.is_instance_of::<pyo3::exceptions::PyOverflowError>(py)
                    || error.is_instance_of::<pyo3::exceptions::PyValueError>(py)
                {
                    return Err(invalid_parameter(format!(
                        "invalid {name} = {shown}: {}",
                        error.value(py)
                    )));
                }
                let message = format!("{name}: {} (got {shown})", error.value(py));
                Err(PyErr::from_type(error.get_type(py), message))
            }
        }
    }

    /// Every keyword was taken.
    fn finish(self) -> PyResult<()> {
        match self.left.keys().iter().next() {
            Some(name) => Err(PyTypeError::new_err(format!(
                "{}() got an unexpected keyword argument {}",
                self.function,
                name.repr()?
            ))),
            None => Ok(()),
        }
    }
}

/// The grasp planner for toleranced parts (the Rust engine of the `grasp` command line).
#[pymodule]
fn grasp(m: &Bound<'_, PyModule>) -> PyResult<()> {
    let py = m.py();
    m.add_class::<Part>()?;
    m.add_class::<PlanOutcome>()?;
    m.add_function(wrap_pyfunction!(plan, m)?)?;
    m.add_function(wrap_pyfunction!(outcome::load, m)?)?;
    m.add_function(wrap_pyfunction!(inspect::inspect, m)?)?;
    m.add_function(wrap_pyfunction!(tolerance::tolerance, m)?)?;
    m.add_function(wrap_pyfunction!(tolerance::optimise_tolerances, m)?)?;
    m.add_class::<cluster::LocalCluster>()?;
    m.add_function(wrap_pyfunction!(cluster::_serve_worker, m)?)?;
    m.add_class::<simulate::SimulationOutcome>()?;
    m.add_function(wrap_pyfunction!(simulate::simulate, m)?)?;
    m.add_function(wrap_pyfunction!(simulate::_simulation_from_files, m)?)?;
    m.add_function(wrap_pyfunction!(outcome::_outcome_from_files, m)?)?;
    m.add_function(wrap_pyfunction!(jobs::jobs, m)?)?;
    m.add_function(wrap_pyfunction!(jobs::job, m)?)?;
    m.add_function(wrap_pyfunction!(jobs::follow, m)?)?;
    m.add("InvalidPart", py.get_type::<InvalidPart>())?;
    m.add("InvalidParameter", py.get_type::<InvalidParameter>())?;
    m.add("ClusterError", py.get_type::<ClusterError>())?;
    m.add("InvalidResult", py.get_type::<InvalidResult>())?;
    m.add("Stopped", py.get_type::<Stopped>())?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    Ok(())
}
