//! `grasp` for Python: the planner of `grasp-core` through PyO3, in-process, through workers
//! or submitted to a coordinator.
//!
//! Nothing here computes: a part goes through the part file's own parser (`Part::from_json_str`,
//! the same checks and messages as a file), a plan's keywords are the CLI's flags resolved by
//! the CLI's own `PlanSettings::resolve` (the same defaults, checks and messages), the cluster
//! keywords are parsed by the CLI's own parser, the planner is `grasp_core::plan::plan`,
//! `plan_on_cluster` or the coordinator client of `grasp plan --coordinator`
//! (`submit_and_report`), with the GIL released, and the files a result saves are `grasp
//! plan`'s own (`result_file`, `whisker`, written all or nothing).
//!
//! Architecture Invariant: this crate converts between Python and the Rust types and nothing
//! else; a number it returns is one the CLI would write for the same part, parameters and seed.

use std::path::PathBuf;
use std::sync::Mutex;
use std::time::{Duration, Instant};

use grasp_coordinator::cli::args::ClusterArgs;
use grasp_coordinator::cli::io::{MAX_PART_FILE_BYTES, check_output_dir, read_bounded_text};
use grasp_coordinator::cli::plan::remote::{Ended, Submission, submit_and_report};
use grasp_coordinator::cli::plan::write_plan_outputs;
use grasp_coordinator::render::whisker::whisker;
use grasp_coordinator::report::{Distributed, result_file};
use grasp_coordinator::scheduler::plan_on_cluster;
use grasp_core::part::Part as CorePart;
use grasp_core::plan::{
    PlanConfig, PlanError, PlanOutputs, PlanResult, PlanSettings, Progress, Reduction,
    ReductionKind, StrategyKind, SuccessMatrix, SuccessRate, plan as run_plan,
};
use grasp_core::tolerance::Sigma;
use grasp_proto::convert::v2::{parameters_to_wire, part_to_wire, reduction_to_wire};
use grasp_proto::v2;
use numpy::ndarray::Array2;
use numpy::{IntoPyArray, PyArray1, PyArray2};
use pyo3::create_exception;
use pyo3::exceptions::{PyOSError, PyValueError};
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
            // The tolerance in the file format's own shape, checked by its own parser.
            let text: String = py
                .import("json")?
                .call_method1("dumps", (tolerance,))?
                .extract()?;
            let value: serde_json::Value = serde_json::from_str(&text).map_err(invalid_part)?;
            spec.insert("tolerance".into(), value);
        }
        let text = serde_json::Value::Object(spec).to_string();
        let inner = CorePart::from_json_str(&text).map_err(invalid_part)?;
        Ok(Part { inner })
    }

    /// Read a part file (JSON, docs/part-format.md).
    #[staticmethod]
    fn from_file(path: PathBuf) -> PyResult<Self> {
        if !path.is_file() {
            return Err(PyOSError::new_err(format!(
                "cannot read part file {}: no such file",
                path.display()
            )));
        }
        let text = read_bounded_text(&path, MAX_PART_FILE_BYTES).map_err(invalid_part)?;
        let inner = CorePart::from_json_str(&text)
            .map_err(|e| invalid_part(format!("{} is not a valid part: {e}", path.display())))?;
        Ok(Part { inner })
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
        evaluation: Duration,
        total: Duration,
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
/// plan`'s flags; what is not given keeps the CLI's default. `vertex_sigma` and `com_sigma`
/// (fractions of R_max) replace the part's tolerance. The bearer token comes from
/// `token_file` or `GRASP_TOKEN`, as for the CLI.
#[pyfunction]
#[pyo3(signature = (
    part, *, perturbations=None, seed=None, schedule=None, elimination=None, dc=None,
    rho=None, angles=None, max_angle=None, angle_list=None, jaw_width=None, jaw_width_abs=None,
    mu=None, vertex_sigma=None, com_sigma=None, length_tolerance=None, length_margin=None,
    angle_margin=None, slip_closure=false, strict_vertex_closure=false, max_attempts=None,
    strategy=None, epsilon=None, delta=None, batch=None, max_perturbations=None, top=None,
    threads=0, matrix=true, mode=None, first=None, progress=None, coordinator=None,
    workers=None, workers_dns=None, resolve_timeout=None, shard_size=None, shard_deadline=None,
    shard_attempts=None, worker_slots=None, max_message_bytes=None, token_file=None,
    tls_ca=None, tls_domain=None
))]
#[allow(clippy::too_many_arguments)]
fn plan(
    py: Python<'_>,
    part: &Part,
    perturbations: Option<u64>,
    seed: Option<u64>,
    schedule: Option<Vec<u64>>,
    elimination: Option<f64>,
    dc: Option<f64>,
    rho: Option<f64>,
    angles: Option<usize>,
    max_angle: Option<f64>,
    angle_list: Option<Vec<f64>>,
    jaw_width: Option<f64>,
    jaw_width_abs: Option<f64>,
    mu: Option<f64>,
    vertex_sigma: Option<f64>,
    com_sigma: Option<f64>,
    length_tolerance: Option<f64>,
    length_margin: Option<f64>,
    angle_margin: Option<f64>,
    slip_closure: bool,
    strict_vertex_closure: bool,
    max_attempts: Option<u32>,
    strategy: Option<String>,
    epsilon: Option<f64>,
    delta: Option<f64>,
    batch: Option<u64>,
    max_perturbations: Option<u64>,
    top: Option<usize>,
    threads: usize,
    matrix: bool,
    mode: Option<String>,
    first: Option<usize>,
    progress: Option<Py<PyAny>>,
    coordinator: Option<String>,
    workers: Option<Vec<String>>,
    workers_dns: Option<String>,
    resolve_timeout: Option<f64>,
    shard_size: Option<u64>,
    shard_deadline: Option<f64>,
    shard_attempts: Option<u32>,
    worker_slots: Option<usize>,
    max_message_bytes: Option<usize>,
    token_file: Option<PathBuf>,
    tls_ca: Option<PathBuf>,
    tls_domain: Option<String>,
) -> PyResult<PlanOutcome> {
    let started = Instant::now();
    let config = PlanSettings {
        dc,
        rho,
        angles,
        max_angle,
        angle_list,
        jaw_width,
        jaw_width_abs,
        mu,
        length_tolerance,
        length_margin,
        angle_margin,
        slip_closure: Some(slip_closure),
        strict_vertex_closure: Some(strict_vertex_closure),
        perturbations,
        schedule,
        elimination,
        seed,
        max_attempts,
        threads: Some(threads),
        strategy: strategy
            .as_deref()
            .map(str::parse::<StrategyKind>)
            .transpose()
            .map_err(invalid_parameter)?,
        epsilon,
        delta,
        batch,
        max_perturbations,
        top,
    }
    .resolve()
    .map_err(invalid_parameter)?;
    let mut tolerance = part.inner.tolerance();
    if let Some(f) = vertex_sigma {
        tolerance.vertex_sigma = Sigma::FractionOfRMax(f);
    }
    if let Some(f) = com_sigma {
        tolerance.com_sigma = Sigma::FractionOfRMax(f);
    }
    let part = part
        .inner
        .clone()
        .with_tolerance(tolerance)
        .map_err(invalid_part)?;
    let kind: ReductionKind = mode
        .as_deref()
        .unwrap_or(ReductionKind::Sync.name())
        .parse()
        .map_err(invalid_parameter)?;
    let reduction =
        Reduction::new(kind, first, config.fixed_rounds()).map_err(invalid_parameter)?;
    let keywords = ClusterKeywords {
        workers,
        workers_dns,
        resolve_timeout,
        shard_size,
        shard_deadline,
        shard_attempts,
        worker_slots,
        max_message_bytes,
        token_file,
        tls_ca,
        tls_domain,
    };
    let asked_shard_size = keywords.shard_size;
    let cluster_args = keywords.args()?;
    let cluster = cluster_args
        .config()
        .map_err(|e| invalid_parameter(format!("{e:#}")))?;
    let callback = ProgressCallback::new(progress);
    let report = |p: Progress| callback.call(p);
    let outputs = PlanOutputs { matrix };
    let evaluation_started = Instant::now();
    let outcome = match (coordinator, cluster) {
        (Some(_), Some(_)) => {
            return Err(invalid_parameter(
                "coordinator and workers exclude each other: a coordinator plans on its own workers",
            ));
        }
        (Some(url), None) => {
            let (mode, first_shards) = reduction_to_wire(reduction);
            let request = v2::SubmitPlanRequest {
                part: Some(part_to_wire(&part)),
                parameters: Some(parameters_to_wire(&config)),
                mode: mode as i32,
                first_shards,
                shard_size: asked_shard_size,
                keep_matrix: matrix,
                include_result_json: true,
                include_whisker_svg: true,
            };
            let followed = py.detach(|| {
                submit_and_report(
                    &url,
                    &cluster_args,
                    Submission::Plan(Box::new(request)),
                    &report,
                )
                .map_err(|e| ClusterError::new_err(format!("{e:#}")))
            })?;
            let Ended::Plan { result, matrix } = followed.ended else {
                return Err(ClusterError::new_err(
                    "the coordinator answered a plan with a simulation",
                ));
            };
            PlanOutcome::from_wire(&part, &config, *result, matrix)?
        }
        (None, Some(cluster)) => {
            let outcome = py.detach(|| {
                let runtime = grasp_coordinator::cli::runtime()
                    .map_err(|e| ClusterError::new_err(format!("{e:#}")))?;
                runtime
                    .block_on(plan_on_cluster(
                        &part, &config, outputs, &cluster, reduction, &report,
                    ))
                    .map_err(|e| match e {
                        grasp_coordinator::scheduler::ClusterError::Plan(e) => plan_error(e),
                        other => ClusterError::new_err(format!("{other:#}")),
                    })
            })?;
            let distributed = Distributed {
                mode: reduction.name(),
                shard_size: cluster.shard_size,
                workers: &outcome.workers,
                async_report: outcome.async_report.as_ref(),
            };
            PlanOutcome::from_result(
                &part,
                &config,
                outcome.result,
                Some(&distributed),
                evaluation_started.elapsed(),
                started.elapsed(),
            )?
        }
        (None, None) => {
            if reduction != Reduction::Sync {
                return Err(invalid_parameter(
                    "mode and first need workers or a coordinator (an in-process run is always complete)",
                ));
            }
            let result = py
                .detach(|| run_plan(&part, &config, outputs, &report))
                .map_err(plan_error)?;
            PlanOutcome::from_result(
                &part,
                &config,
                result,
                None,
                evaluation_started.elapsed(),
                started.elapsed(),
            )?
        }
    };
    callback.finish()?;
    Ok(outcome)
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

/// How a plan reaches its workers, under `grasp plan`'s cluster flags' names (`workers`,
/// `workers_dns`, `shard_size`, `token_file`, ...).
#[derive(Debug, Default)]
struct ClusterKeywords {
    workers: Option<Vec<String>>,
    workers_dns: Option<String>,
    resolve_timeout: Option<f64>,
    shard_size: Option<u64>,
    shard_deadline: Option<f64>,
    shard_attempts: Option<u32>,
    worker_slots: Option<usize>,
    max_message_bytes: Option<usize>,
    token_file: Option<PathBuf>,
    tls_ca: Option<PathBuf>,
    tls_domain: Option<String>,
}

/// The CLI's cluster flags, parsed by the CLI's own parser: the same defaults, checks and
/// messages as `grasp plan --workers`.
#[derive(clap::Parser)]
#[command(no_binary_name = true, name = "grasp.plan")]
struct ClusterFlags {
    #[command(flatten)]
    cluster: ClusterArgs,
}

impl ClusterKeywords {
    /// The cluster flags these keywords give, parsed and checked by the CLI's parser.
    fn args(self) -> PyResult<ClusterArgs> {
        let mut flags: Vec<String> = Vec::new();
        let mut flag = |name: &str, value: Option<String>| {
            if let Some(value) = value {
                // One `--flag=value` word: a negative number is then a value, not a flag.
                flags.push(format!("--{name}={value}"));
            }
        };
        let path = |p: Option<PathBuf>| p.map(|p| p.to_string_lossy().into_owned());
        flag("workers", self.workers.map(|w| w.join(",")));
        flag("workers-dns", self.workers_dns);
        flag(
            "resolve-timeout",
            self.resolve_timeout.map(|v| v.to_string()),
        );
        flag("shard-size", self.shard_size.map(|v| v.to_string()));
        flag("shard-deadline", self.shard_deadline.map(|v| v.to_string()));
        flag("shard-attempts", self.shard_attempts.map(|v| v.to_string()));
        flag("worker-slots", self.worker_slots.map(|v| v.to_string()));
        flag(
            "max-message-bytes",
            self.max_message_bytes.map(|v| v.to_string()),
        );
        flag("token-file", path(self.token_file));
        flag("tls-ca", path(self.tls_ca));
        flag("tls-domain", self.tls_domain);
        let parsed = <ClusterFlags as clap::Parser>::try_parse_from(flags)
            .map_err(|e| invalid_parameter(e.to_string().trim_end()))?;
        Ok(parsed.cluster)
    }
}

/// The grasp planner for toleranced parts (the Rust engine of the `grasp` command line).
#[pymodule]
fn grasp(m: &Bound<'_, PyModule>) -> PyResult<()> {
    let py = m.py();
    m.add_class::<Part>()?;
    m.add_class::<PlanOutcome>()?;
    m.add_function(wrap_pyfunction!(plan, m)?)?;
    m.add("InvalidPart", py.get_type::<InvalidPart>())?;
    m.add("InvalidParameter", py.get_type::<InvalidParameter>())?;
    m.add("ClusterError", py.get_type::<ClusterError>())?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    Ok(())
}
