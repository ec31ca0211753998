//! `grasp` for Python: the planner of `grasp-core`, in-process, through PyO3.
//!
//! Nothing here computes: a part goes through the part file's own parser (`Part::from_json_str`,
//! the same checks and messages as a file), a plan's parameters start from
//! `PlanConfig::default()` (the CLI's defaults) under the CLI's names (`dc`, `rho`, `mu`, ...),
//! the planner is `grasp_core::plan::plan` with the GIL released, and the files a result saves
//! are `grasp plan`'s own (`result_file`, `whisker`, written all or nothing).
//!
//! Architecture Invariant: this crate converts between Python and the Rust types and nothing
//! else; a number it returns is one the CLI would write for the same part, parameters and seed.

use std::path::PathBuf;
use std::time::{Duration, Instant};

use grasp_coordinator::cli::args::ClusterArgs;
use grasp_coordinator::cli::io::{MAX_PART_FILE_BYTES, check_output_dir, read_bounded_text};
use grasp_coordinator::cli::plan::write_plan_outputs;
use grasp_coordinator::render::whisker::whisker;
use grasp_coordinator::report::{Distributed, result_file};
use grasp_coordinator::scheduler::{ClusterConfig, WorkerReport, plan_on_cluster};
use grasp_core::candidates::evenly_spaced_angles;
use grasp_core::gripper::JawWidth;
use grasp_core::part::Part as CorePart;
use grasp_core::plan::{
    PlanConfig, PlanError, PlanOutputs, PlanResult, Reduction, ReductionKind, plan as run_plan,
};
use grasp_core::tolerance::Sigma;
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
/// and the CLI's files.
#[pyclass(frozen, module = "grasp")]
struct PlanOutcome {
    part: CorePart,
    config: PlanConfig,
    result: PlanResult,
    /// The run through workers, if it was one: shard size and each worker's report.
    cluster: Option<(u64, Vec<WorkerReport>)>,
    evaluation: Duration,
    total: Duration,
}

impl PlanOutcome {
    fn result_json(&self) -> PyResult<String> {
        let distributed = self
            .cluster
            .as_ref()
            .map(|(shard_size, workers)| Distributed {
                mode: ReductionKind::Sync.name(),
                shard_size: *shard_size,
                workers,
                async_report: None,
            });
        let file = result_file(
            &self.part,
            &self.config,
            &self.result,
            distributed.as_ref(),
            self.evaluation,
            self.total,
        );
        serde_json::to_string_pretty(&file)
            .map_err(|e| pyo3::exceptions::PyRuntimeError::new_err(e.to_string()))
    }

    fn per_grasp<'py, T: numpy::Element>(
        &self,
        py: Python<'py>,
        value: impl Fn(&grasp_core::plan::GraspResult) -> T,
    ) -> Bound<'py, PyArray1<T>> {
        let values: Vec<T> = self.result.grasps.iter().map(value).collect();
        values.into_pyarray(py)
    }
}

#[pymethods]
impl PlanOutcome {
    /// g*: the id of the grasp with the highest Q (lowest id on ties), or None.
    #[getter]
    fn best(&self) -> Option<usize> {
        self.result.best
    }

    /// Q*: the best grasp's Q.
    #[getter]
    fn q_star(&self) -> f64 {
        self.result.q_star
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
        let Some(matrix) = &self.result.matrix else {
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
    fn to_json(&self) -> PyResult<String> {
        self.result_json()
    }

    /// `result.json` as a dict.
    fn to_dict<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let text = self.result_json()?;
        py.import("json")?
            .call_method1("loads", (text,))?
            .cast_into::<PyDict>()
            .map_err(PyErr::from)
    }

    /// Write `result.json` and `whisker.svg` into `folder` (created if missing), all or
    /// nothing, as `grasp plan --out folder` does.
    fn save(&self, folder: PathBuf) -> PyResult<()> {
        check_output_dir(&folder).map_err(|e| PyOSError::new_err(e.to_string()))?;
        let text = self.result_json()?;
        let svg = whisker(&self.part, &self.result);
        write_plan_outputs(&folder, text.as_bytes(), svg.as_bytes(), None)
            .map_err(|e| PyOSError::new_err(format!("{e:#}")))
    }

    /// The whisker diagram, so that a notebook shows the result.
    fn _repr_svg_(&self) -> String {
        whisker(&self.part, &self.result)
    }

    fn __repr__(&self) -> String {
        match self.result.best {
            Some(best) => format!(
                "PlanOutcome({:?}: {} grasps, N = {}, best #{best} with Q* = {:.3})",
                self.part.name(),
                self.result.grasps.len(),
                self.config.perturbations(),
                self.result.q_star
            ),
            None => format!(
                "PlanOutcome({:?}: no grasp, N = {})",
                self.part.name(),
                self.config.perturbations()
            ),
        }
    }
}

/// The CLI's parameters, by the CLI's names; `None` keeps `PlanConfig::default()`'s value.
#[derive(Debug, Default)]
struct PlanParameters {
    perturbations: Option<u64>,
    schedule: Option<Vec<u64>>,
    elimination: Option<f64>,
    seed: Option<u64>,
    dc: Option<f64>,
    rho: Option<f64>,
    angles: Option<usize>,
    max_angle: Option<f64>,
    angle_list: Option<Vec<f64>>,
    jaw_width: Option<f64>,
    jaw_width_abs: Option<f64>,
    mu: Option<f64>,
    length_margin: Option<f64>,
    angle_margin: Option<f64>,
    slip_closure: bool,
    strict_vertex_closure: bool,
    threads: usize,
}

impl PlanParameters {
    fn config(self) -> PyResult<PlanConfig> {
        let mut config = PlanConfig::default();
        config.schedule = match (self.schedule, self.perturbations) {
            (Some(schedule), Some(n))
                if schedule.iter().try_fold(0u64, |s, &m| s.checked_add(m)) != Some(n) =>
            {
                return Err(invalid_parameter(format!(
                    "perturbations = {n} disagrees with schedule = {schedule:?}, whose sum is N"
                )));
            }
            (Some(schedule), _) => schedule,
            (None, Some(n)) => vec![n],
            (None, None) => config.schedule,
        };
        if let Some(r) = self.elimination {
            config.elimination = r;
        }
        if let Some(seed) = self.seed {
            config.seed = seed;
        }
        let candidates = &mut config.candidates;
        if let Some(dc) = self.dc {
            candidates.filter_distance = dc;
        }
        if let Some(rho) = self.rho {
            candidates.density = rho;
        }
        match (self.angle_list, self.angles, self.max_angle) {
            (Some(_), Some(_), _) | (Some(_), _, Some(_)) => {
                return Err(invalid_parameter(
                    "angle_list gives the angles itself: use it without angles and max_angle",
                ));
            }
            (Some(list), None, None) => candidates.angles_deg = list,
            (None, None, None) => {}
            (None, count, largest) => {
                // The default grid's count and extent, where only one of them is given.
                let default = &candidates.angles_deg;
                let count = count.unwrap_or(default.len());
                let largest =
                    largest.unwrap_or_else(|| default.iter().fold(0.0f64, |m, a| m.max(a.abs())));
                candidates.angles_deg = evenly_spaced_angles(count, largest);
            }
        }
        match (self.jaw_width, self.jaw_width_abs) {
            (Some(_), Some(_)) => {
                return Err(invalid_parameter(
                    "jaw_width (a fraction of D_max) and jaw_width_abs (part units) exclude each other",
                ));
            }
            (Some(f), None) => config.gripper.jaw_width = JawWidth::FractionOfDMax(f),
            (None, Some(a)) => config.gripper.jaw_width = JawWidth::Absolute(a),
            (None, None) => {}
        }
        if let Some(mu) = self.mu {
            config.gripper.friction = mu;
        }
        if let Some(m) = self.length_margin {
            config.margins.length_margin = m;
        }
        if let Some(m) = self.angle_margin {
            config.margins.angle_margin_deg = m;
        }
        config.closure.slip = self.slip_closure;
        config.closure.strict_vertex = self.strict_vertex_closure;
        config.threads = self.threads;
        Ok(config)
    }
}

fn plan_error(error: PlanError) -> PyErr {
    match error {
        PlanError::Parameter(e) => invalid_parameter(e),
        other => pyo3::exceptions::PyRuntimeError::new_err(other.to_string()),
    }
}

/// Plan grasps for `part`, in-process or, with `workers` (`["host:port", ...]`) or
/// `workers_dns`, through those workers in sync mode (the same numbers); the GIL is released
/// while it runs. The keywords are `grasp plan`'s flags; what is not given keeps the CLI's
/// default. `vertex_sigma` and `com_sigma` (fractions of R_max) replace the part's tolerance.
/// The bearer token comes from `token_file` or `GRASP_TOKEN`, as for the CLI.
#[pyfunction]
#[pyo3(signature = (
    part, *, perturbations=None, seed=None, schedule=None, elimination=None, dc=None,
    rho=None, angles=None, max_angle=None, angle_list=None, jaw_width=None, jaw_width_abs=None,
    mu=None, vertex_sigma=None, com_sigma=None, length_margin=None, angle_margin=None,
    slip_closure=false, strict_vertex_closure=false, threads=0, matrix=true, workers=None,
    workers_dns=None, resolve_timeout=None, shard_size=None, shard_deadline=None,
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
    length_margin: Option<f64>,
    angle_margin: Option<f64>,
    slip_closure: bool,
    strict_vertex_closure: bool,
    threads: usize,
    matrix: bool,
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
    let config = PlanParameters {
        perturbations,
        schedule,
        elimination,
        seed,
        dc,
        rho,
        angles,
        max_angle,
        angle_list,
        jaw_width,
        jaw_width_abs,
        mu,
        length_margin,
        angle_margin,
        slip_closure,
        strict_vertex_closure,
        threads,
    }
    .config()?;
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
    let outputs = PlanOutputs { matrix };
    let cluster = ClusterKeywords {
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
    }
    .config()?;
    let evaluation_started = Instant::now();
    let (result, cluster) = match cluster {
        None => {
            let result = py
                .detach(|| run_plan(&part, &config, outputs, &|_| {}))
                .map_err(plan_error)?;
            (result, None)
        }
        Some(cluster) => {
            let reduction = Reduction::new(ReductionKind::Sync, None, config.schedule.len())
                .map_err(invalid_parameter)?;
            let outcome = py.detach(|| {
                let runtime = grasp_coordinator::cli::runtime()
                    .map_err(|e| ClusterError::new_err(format!("{e:#}")))?;
                runtime
                    .block_on(plan_on_cluster(
                        &part,
                        &config,
                        outputs,
                        &cluster,
                        reduction,
                        &|_| {},
                    ))
                    .map_err(|e| match e {
                        grasp_coordinator::scheduler::ClusterError::Plan(e) => plan_error(e),
                        other => ClusterError::new_err(format!("{other:#}")),
                    })
            })?;
            (outcome.result, Some((cluster.shard_size, outcome.workers)))
        }
    };
    let evaluation = evaluation_started.elapsed();
    Ok(PlanOutcome {
        part,
        config,
        result,
        cluster,
        evaluation,
        total: started.elapsed(),
    })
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
    /// The cluster configuration, or `None` without workers (in-process).
    fn config(self) -> PyResult<Option<ClusterConfig>> {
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
        parsed
            .cluster
            .config()
            .map_err(|e| invalid_parameter(format!("{e:#}")))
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
