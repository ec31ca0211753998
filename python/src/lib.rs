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

mod jobs;

use std::path::PathBuf;
use std::sync::Mutex;
use std::time::{Duration, Instant};

use grasp_coordinator::client::{self, Ended, Submission};
use grasp_coordinator::files::{MAX_PART_FILE_BYTES, check_output_dir, read_bounded_text};
use grasp_coordinator::render::whisker::whisker;
use grasp_coordinator::report::{Distributed, result_file, write_plan_outputs};
use grasp_coordinator::scheduler::{ClusterConfig, ClusterSettings, plan_on_cluster};
use grasp_core::part::Part as CorePart;
use grasp_core::plan::{
    PlanConfig, PlanError, PlanOutputs, PlanResult, PlanSettings, Progress, Reduction,
    ReductionKind, StrategyKind, SuccessMatrix, SuccessRate, plan as run_plan,
};
use grasp_core::tolerance::{Sigma, ToleranceSpec};
use grasp_proto::convert::v2::{parameters_to_wire, part_to_wire, reduction_to_wire};
use grasp_proto::v2;
use numpy::ndarray::Array2;
use numpy::{IntoPyArray, PyArray1, PyArray2};
use pyo3::conversion::FromPyObjectOwned;
use pyo3::create_exception;
use pyo3::exceptions::{PyOSError, PyTypeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::PyDict;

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
    ClusterError,
    pyo3::exceptions::PyRuntimeError,
    "A run through workers failed (no worker reachable, a shard out of attempts, ...)."
);

fn invalid_part(error: impl std::fmt::Display) -> PyErr {
    InvalidPart::new_err(error.to_string())
}

fn invalid_parameter(error: impl std::fmt::Display) -> PyErr {
    InvalidParameter::new_err(error.to_string())
}

/// A tolerance in the part file format's own shape (`{"vertex_sigma": {"fraction_of_r_max":
/// 0.02}, ...}`), read by the file format's own parser.
fn tolerance_spec(py: Python<'_>, tolerance: &Bound<'_, PyAny>) -> PyResult<ToleranceSpec> {
    let text: String = py
        .import("json")?
        .call_method1("dumps", (tolerance,))?
        .extract()?;
    serde_json::from_str(&text).map_err(|e| invalid_part(format!("invalid tolerance: {e}")))
}

/// A part: an extruded polygon, its centre of mass and its tolerance.
#[pyclass(frozen, module = "grasp")]
struct Part {
    inner: CorePart,
}

#[pymethods]
impl Part {
    /// A part from its outline (a sequence of (x, y)), as a part file would give it: `com`
    /// defaults to the area centroid, `tolerance` to the file format's default, in the file
    /// format's shape (`{"vertex_sigma": {"fraction_of_r_max": 0.02}, ...}`).
    #[new]
    #[pyo3(signature = (vertices, *, com=None, tolerance=None, name="part".to_owned(), units="mm".to_owned(), description=None))]
    fn new(
        py: Python<'_>,
        vertices: Vec<(f64, f64)>,
        com: Option<(f64, f64)>,
        tolerance: Option<Bound<'_, PyAny>>,
        name: String,
        units: String,
        description: Option<String>,
    ) -> PyResult<Self> {
        let mut spec = serde_json::Map::new();
        spec.insert("name".into(), name.into());
        spec.insert("units".into(), units.into());
        if let Some(description) = description {
            spec.insert("description".into(), description.into());
        }
        let points = |(x, y): (f64, f64)| serde_json::json!([x, y]);
        spec.insert(
            "vertices".into(),
            vertices.into_iter().map(points).collect(),
        );
        if let Some(com) = com {
            spec.insert("com".into(), points(com));
        }
        if let Some(tolerance) = tolerance {
            let value =
                serde_json::to_value(tolerance_spec(py, &tolerance)?).map_err(invalid_part)?;
            spec.insert("tolerance".into(), value);
        }
        let text = serde_json::Value::Object(spec).to_string();
        let inner = CorePart::from_json_str(&text).map_err(invalid_part)?;
        Ok(Part { inner })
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
            tolerance: tolerance.map(|t| tolerance_spec(py, &t)).transpose()?,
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

    /// R_max: the largest distance from the COM to a vertex (the model's length scale).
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

/// A plan's result: per-grasp Q with its counts, the best grasp, the success matrix if kept,
/// and the CLI's files, whichever way the plan ran.
#[pyclass(frozen, module = "grasp")]
struct PlanOutcome {
    name: String,
    perturbations: u64,
    best: Option<usize>,
    q_star: f64,
    /// Per grasp id: successes over trials.
    rates: Vec<SuccessRate>,
    matrix: Option<SuccessMatrix>,
    result_json: String,
    whisker_svg: String,
}

fn formatting_failed(error: impl std::fmt::Display) -> PyErr {
    pyo3::exceptions::PyRuntimeError::new_err(format!("cannot format the result: {error}"))
}

impl PlanOutcome {
    /// The outcome of a plan run here or through workers: `grasp plan`'s files made from it.
    fn from_result(
        part: &CorePart,
        config: &PlanConfig,
        mut result: PlanResult,
        distributed: Option<&Distributed>,
        (evaluation, total): (Duration, Duration),
    ) -> PyResult<PlanOutcome> {
        let file = result_file(part, config, &result, distributed, evaluation, total);
        let result_json = serde_json::to_string_pretty(&file).map_err(formatting_failed)?;
        Ok(PlanOutcome {
            name: part.name().to_owned(),
            perturbations: config.perturbations(),
            best: result.best,
            q_star: result.q_star,
            rates: result.grasps.iter().map(|g| g.rate()).collect(),
            whisker_svg: whisker(part, &result),
            matrix: result.matrix.take(),
            result_json,
        })
    }

    /// The outcome of a plan a coordinator ran: its typed result and the files it sent.
    fn from_wire(
        part: &CorePart,
        config: &PlanConfig,
        result: v2::PlanResult,
        matrix: Option<SuccessMatrix>,
    ) -> PyResult<PlanOutcome> {
        let (Some(result_json), Some(whisker_svg)) = (result.result_json, result.whisker_svg)
        else {
            return Err(ClusterError::new_err(
                "the coordinator's result came without its files",
            ));
        };
        Ok(PlanOutcome {
            name: part.name().to_owned(),
            perturbations: config.perturbations(),
            best: result.best.map(|b| b.id as usize),
            q_star: result.q_star,
            rates: result
                .grasps
                .iter()
                .map(|g| SuccessRate {
                    successes: g.successes,
                    trials: g.trials,
                })
                .collect(),
            matrix,
            result_json,
            whisker_svg,
        })
    }

    fn per_grasp<'py, T: numpy::Element>(
        &self,
        py: Python<'py>,
        value: impl Fn(&SuccessRate) -> T,
    ) -> Bound<'py, PyArray1<T>> {
        let values: Vec<T> = self.rates.iter().map(value).collect();
        values.into_pyarray(py)
    }
}

#[pymethods]
impl PlanOutcome {
    /// g*: the id of the grasp with the highest Q (lowest id on ties), or None.
    #[getter]
    fn best(&self) -> Option<usize> {
        self.best
    }

    /// Q*: the best grasp's Q.
    #[getter]
    fn q_star(&self) -> f64 {
        self.q_star
    }

    /// Q per candidate grasp (float64, one per grasp id).
    #[getter]
    fn q<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        self.per_grasp(py, |g| g.q())
    }

    /// The 95% Wilson lower bound of each grasp's Q (float64).
    #[getter]
    fn q_lower95<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        self.per_grasp(py, |g| g.q_lower95())
    }

    /// Successes per grasp (uint64).
    #[getter]
    fn successes<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<u64>> {
        self.per_grasp(py, |g| g.successes)
    }

    /// Perturbations each grasp was evaluated on (uint64; fewer than N after elimination).
    #[getter]
    fn trials<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<u64>> {
        self.per_grasp(py, |g| g.trials)
    }

    /// The success matrix as a bool array (perturbations x grasps); a grasp eliminated before
    /// a row has False there. Raises if the plan ran with `matrix=False`.
    #[getter]
    fn matrix<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<bool>>> {
        let Some(matrix) = &self.matrix else {
            return Err(InvalidParameter::new_err(
                "this plan ran with matrix=False: plan again with matrix=True to keep it",
            ));
        };
        let rows = usize::try_from(matrix.rows()).map_err(invalid_parameter)?;
        let grasps = matrix.grasps();
        let mut cells = Vec::with_capacity(rows * grasps);
        for row in 0..matrix.rows() {
            cells.extend((0..grasps).map(|g| matrix.get(row, g)));
        }
        let array = Array2::from_shape_vec((rows, grasps), cells).map_err(invalid_parameter)?;
        Ok(array.into_pyarray(py))
    }

    /// `result.json` as `grasp plan` writes it.
    fn to_json(&self) -> String {
        self.result_json.clone()
    }

    /// `result.json` as a dict.
    fn to_dict<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        py.import("json")?
            .call_method1("loads", (self.result_json.as_str(),))?
            .cast_into::<PyDict>()
            .map_err(PyErr::from)
    }

    /// Write `result.json` and `whisker.svg` into `folder` (created if missing), all or
    /// nothing, as `grasp plan --out folder` does.
    fn save(&self, folder: PathBuf) -> PyResult<()> {
        check_output_dir(&folder).map_err(|e| PyOSError::new_err(e.to_string()))?;
        write_plan_outputs(
            &folder,
            self.result_json.as_bytes(),
            self.whisker_svg.as_bytes(),
            None,
        )
        .map_err(|e| PyOSError::new_err(format!("{e:#}")))
    }

    /// The whisker diagram, so that a notebook shows the result.
    fn _repr_svg_(&self) -> String {
        self.whisker_svg.clone()
    }

    fn __repr__(&self) -> String {
        match self.best {
            Some(best) => format!(
                "PlanOutcome({:?}: {} grasps, N = {}, best #{best} with Q* = {:.3})",
                self.name,
                self.rates.len(),
                self.perturbations,
                self.q_star
            ),
            None => format!(
                "PlanOutcome({:?}: no grasp, N = {})",
                self.name, self.perturbations
            ),
        }
    }
}

fn plan_error(error: PlanError) -> PyErr {
    match error {
        PlanError::Parameter(e) => invalid_parameter(e),
        other => pyo3::exceptions::PyRuntimeError::new_err(other.to_string()),
    }
}

/// Plan grasps for `part`: in-process; with `workers` (`["host:port", ...]`) or
/// `workers_dns`, through those workers; with `coordinator` (`"http://host:port"`), submitted
/// to a running `grasp coordinator`. `strategy` is `"uniform"`, `"elimination"`, `"race"`
/// (certified search: `epsilon`, `delta`, `batch`, `max_perturbations`; the certificate is
/// in `to_dict()["search"]`) or `"thompson"` (Thompson sampling: `top`, `batch`,
/// `max_perturbations`). `mode` is `"sync"` (the same numbers everywhere),
/// `"async"` (with `first` shards) or `"backup"`. The GIL is released while it runs;
/// `progress(evaluated, total)` is called as perturbations finish. The keywords are `grasp
/// plan`'s flags (python/grasp.pyi lists them); what is not given keeps the CLI's default.
/// `vertex_sigma` and `com_sigma` (fractions of R_max) replace the part's tolerance. The
/// bearer token comes from `token_file` or `GRASP_TOKEN`, as for the CLI.
#[pyfunction]
#[pyo3(signature = (part, *, progress=None, **keywords))]
fn plan(
    py: Python<'_>,
    part: &Part,
    progress: Option<Py<PyAny>>,
    keywords: Option<&Bound<'_, PyDict>>,
) -> PyResult<PlanOutcome> {
    let started = Instant::now();
    let request = PlanRequest::from_keywords(py, keywords)?;
    let config = request.settings.resolve().map_err(invalid_parameter)?;
    let part = request.part(&part.inner)?;
    let reduction = request.reduction(&config)?;
    let cluster = request
        .cluster
        .resolve()
        .map_err(|e| invalid_parameter(format!("{e:#}")))?;
    let callback = ProgressCallback::new(progress);
    let report = |p: Progress| callback.call(p);
    let evaluation_started = Instant::now();
    let outcome = match (&request.coordinator, cluster) {
        (Some(_), Some(_)) => {
            return Err(invalid_parameter(
                "coordinator and workers exclude each other: a coordinator plans on its own workers",
            ));
        }
        (Some(url), None) => {
            let submission = request.submission(&part, &config, reduction);
            let ended = py.detach(|| submit(url, &request, submission, &report))?;
            let Ended::Plan { result, matrix } = ended else {
                return Err(ClusterError::new_err(
                    "the coordinator answered a plan with a simulation",
                ));
            };
            PlanOutcome::from_wire(&part, &config, *result, matrix)?
        }
        (None, Some(cluster)) => {
            let run = ClusterRun {
                cluster: &cluster,
                reduction,
                outputs: request.outputs(),
            };
            let outcome = py.detach(|| run.plan(&part, &config, &report))?;
            let distributed = Distributed {
                mode: reduction.name(),
                shard_size: cluster.shard_size,
                workers: &outcome.workers,
                async_report: outcome.async_report.as_ref(),
            };
            let times = (evaluation_started.elapsed(), started.elapsed());
            PlanOutcome::from_result(&part, &config, outcome.result, Some(&distributed), times)?
        }
        (None, None) => {
            if reduction != Reduction::Sync {
                return Err(invalid_parameter(
                    "mode and first need workers or a coordinator (an in-process run is always complete)",
                ));
            }
            let result = py
                .detach(|| run_plan(&part, &config, request.outputs(), &report))
                .map_err(plan_error)?;
            let times = (evaluation_started.elapsed(), started.elapsed());
            PlanOutcome::from_result(&part, &config, result, None, times)?
        }
    };
    callback.finish()?;
    Ok(outcome)
}

/// Submit to a coordinator and follow the job to its end with the library's client.
fn submit(
    url: &str,
    request: &PlanRequest,
    submission: Submission,
    report: &(dyn Fn(Progress) + Sync),
) -> PyResult<Ended> {
    let settings = &request.cluster;
    let token = settings.token().map_err(invalid_parameter)?;
    let tls = settings.tls().map_err(invalid_parameter)?;
    let followed = client::submit_and_follow(
        url,
        token.as_deref(),
        tls.as_ref(),
        submission,
        report,
        request.reconnect_for,
    )
    .map_err(|e| ClusterError::new_err(anyhow_chain(&e)))?;
    Ok(followed.ended)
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
    ) -> PyResult<grasp_coordinator::scheduler::ClusterOutcome> {
        let runtime = tokio::runtime::Builder::new_multi_thread()
            .enable_all()
            .build()
            .map_err(|e| ClusterError::new_err(format!("cannot start the async runtime: {e}")))?;
        let planned = plan_on_cluster(
            part,
            config,
            self.outputs,
            self.cluster,
            self.reduction,
            report,
        );
        runtime.block_on(planned).map_err(|e| match e {
            grasp_coordinator::scheduler::ClusterError::Plan(e) => plan_error(e),
            other => ClusterError::new_err(anyhow_chain(&other)),
        })
    }
}

/// `plan`'s keywords, read into the library's settings: the model's and the search's
/// (`PlanSettings`), the workers' (`ClusterSettings`), and how this call runs.
struct PlanRequest {
    settings: PlanSettings,
    cluster: ClusterSettings,
    /// Fractions of R_max replacing the part's tolerance.
    vertex_sigma: Option<f64>,
    com_sigma: Option<f64>,
    matrix: bool,
    mode: Option<String>,
    first: Option<usize>,
    coordinator: Option<String>,
    /// With a coordinator: compute even if its store holds the same job's result.
    no_cache: bool,
    /// With a coordinator: how long to keep trying one that went away mid-job.
    reconnect_for: Duration,
}

impl PlanRequest {
    /// Read every keyword; one that `plan` does not take is a TypeError, as Python's own.
    fn from_keywords(py: Python<'_>, keywords: Option<&Bound<'_, PyDict>>) -> PyResult<Self> {
        let mut kw = Keywords::new(py, keywords)?;
        let request = PlanRequest {
            settings: plan_settings(&mut kw)?,
            cluster: cluster_settings(&mut kw)?,
            vertex_sigma: kw.take("vertex_sigma")?,
            com_sigma: kw.take("com_sigma")?,
            matrix: kw.take("matrix")?.unwrap_or(true),
            mode: kw.take("mode")?,
            first: kw.take("first")?,
            coordinator: kw.take("coordinator")?,
            no_cache: kw.take("no_cache")?.unwrap_or(false),
            reconnect_for: reconnect_for(kw.take("reconnect_for")?)?,
        };
        kw.finish()?;
        Ok(request)
    }

    /// The part with `vertex_sigma` and `com_sigma` in place of its tolerance.
    fn part(&self, part: &CorePart) -> PyResult<CorePart> {
        let mut tolerance = part.tolerance();
        if let Some(f) = self.vertex_sigma {
            tolerance.vertex_sigma = Sigma::FractionOfRMax(f);
        }
        if let Some(f) = self.com_sigma {
            tolerance.com_sigma = Sigma::FractionOfRMax(f);
        }
        part.clone().with_tolerance(tolerance).map_err(invalid_part)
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
        dc: kw.take("dc")?,
        rho: kw.take("rho")?,
        angles: kw.take("angles")?,
        max_angle: kw.take("max_angle")?,
        angle_list: kw.take("angle_list")?,
        jaw_width: kw.take("jaw_width")?,
        jaw_width_abs: kw.take("jaw_width_abs")?,
        mu: kw.take("mu")?,
        length_tolerance: kw.take("length_tolerance")?,
        length_margin: kw.take("length_margin")?,
        angle_margin: kw.take("angle_margin")?,
        // Python's bools default to off, as the CLI's switches.
        slip_closure: Some(kw.take("slip_closure")?.unwrap_or(false)),
        strict_vertex_closure: Some(kw.take("strict_vertex_closure")?.unwrap_or(false)),
        perturbations: kw.take("perturbations")?,
        schedule: kw.take("schedule")?,
        elimination: kw.take("elimination")?,
        seed: kw.take("seed")?,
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
    })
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
}

impl<'py> Keywords<'py> {
    fn new(py: Python<'py>, given: Option<&Bound<'py, PyDict>>) -> PyResult<Self> {
        let left = match given {
            Some(given) => given.copy()?,
            None => PyDict::new(py),
        };
        Ok(Keywords { left })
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
                let message = format!("{name}: {}", error.value(py));
                Err(PyErr::from_type(error.get_type(py), message))
            }
        }
    }

    /// Every keyword was taken.
    fn finish(self) -> PyResult<()> {
        match self.left.keys().iter().next() {
            Some(name) => Err(PyTypeError::new_err(format!(
                "plan() got an unexpected keyword argument {}",
                name.repr()?
            ))),
            None => Ok(()),
        }
    }
}

/// A Python callable told each progress step, from whichever thread reports it; the first
/// exception it raises is kept and raised when the plan ends (the plan itself goes on).
struct ProgressCallback {
    callable: Option<Py<PyAny>>,
    raised: Mutex<Option<PyErr>>,
}

impl ProgressCallback {
    fn new(callable: Option<Py<PyAny>>) -> ProgressCallback {
        ProgressCallback {
            callable,
            raised: Mutex::new(None),
        }
    }

    fn call(&self, p: Progress) {
        let Some(callable) = &self.callable else {
            return;
        };
        Python::attach(|py| {
            if let Err(error) = callable.call1(py, (p.evaluated, p.total)) {
                let mut raised = self.raised.lock().unwrap_or_else(|e| e.into_inner());
                raised.get_or_insert(error);
            }
        });
    }

    fn finish(self) -> PyResult<()> {
        match self.raised.into_inner().unwrap_or_else(|e| e.into_inner()) {
            Some(error) => Err(error),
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
    m.add_function(wrap_pyfunction!(jobs::jobs, m)?)?;
    m.add_function(wrap_pyfunction!(jobs::job, m)?)?;
    m.add_function(wrap_pyfunction!(jobs::follow, m)?)?;
    m.add("InvalidPart", py.get_type::<InvalidPart>())?;
    m.add("InvalidParameter", py.get_type::<InvalidParameter>())?;
    m.add("ClusterError", py.get_type::<ClusterError>())?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    Ok(())
}
