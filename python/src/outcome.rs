//! `PlanOutcome`: a plan's result as numpy arrays, made from the files `grasp plan` writes
//! (result.json, whisker.svg, the matrix file) however the plan ran, so that a result loaded
//! from disk, unpickled or copied is the same object as the one a plan returned.

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use grasp_coordinator::files::{MAX_PART_FILE_BYTES, check_output_dir, read_bounded_text};
use grasp_coordinator::report::{
    GraspEntry, ResultFile, matrix_bytes, matrix_from_bytes, write_plan_outputs,
};
use grasp_core::plan::{MAX_MATRIX_BYTES, SuccessMatrix, SuccessRate};
use grasp_core::studies::{
    best_settles_at, prefix_q_star, simulate_elimination_with, stopping_point,
};
use numpy::ndarray::Array2;
use numpy::{IntoPyArray, PyArray1, PyArray2};
use pyo3::exceptions::{PyImportError, PyOSError};
use pyo3::prelude::*;
use pyo3::types::{PyBytes, PyDict};

use crate::arrays::{column, count, pairs};
use crate::{InvalidParameter, InvalidResult};

/// A plan's result: per-grasp Q with its counts, the best grasp, the success matrix if kept,
/// and the CLI's files, whichever way the plan ran.
#[pyclass(frozen, module = "grasp")]
pub struct PlanOutcome {
    file: ResultFile,
    result_json: String,
    /// Empty for a result read from a result.json alone.
    whisker_svg: String,
    matrix: Option<SuccessMatrix>,
    /// The matrix as a read-only numpy array, made on first use.
    matrix_array: OnceLock<Py<PyArray2<bool>>>,
    /// Which of its cells were evaluated, likewise.
    evaluated_array: OnceLock<Py<PyArray2<bool>>>,
}

fn invalid_result(error: impl std::fmt::Display) -> PyErr {
    InvalidResult::new_err(error.to_string())
}

impl PlanOutcome {
    /// The outcome the files describe: `result_json` as `grasp plan` writes it, checked
    /// against the matrix when there is one.
    pub fn from_files(
        result_json: String,
        whisker_svg: String,
        matrix: Option<SuccessMatrix>,
    ) -> PyResult<PlanOutcome> {
        let file: ResultFile = serde_json::from_str(&result_json).map_err(|e| {
            invalid_result(format!(
                "not a plan's result.json (docs/result-format.md): {e}"
            ))
        })?;
        if let Some(matrix) = &matrix
            && matrix.grasps() != file.grasps.len()
        {
            return Err(invalid_result(format!(
                "the matrix has {} grasps and the result {}",
                matrix.grasps(),
                file.grasps.len()
            )));
        }
        Ok(PlanOutcome {
            file,
            result_json,
            whisker_svg,
            matrix,
            matrix_array: OnceLock::new(),
            evaluated_array: OnceLock::new(),
        })
    }

    fn rates(&self) -> impl Iterator<Item = SuccessRate> + '_ {
        self.file.grasps.iter().map(|g| SuccessRate {
            successes: g.successes,
            trials: g.trials,
        })
    }

    fn per_grasp<'py, T: numpy::Element>(
        &self,
        py: Python<'py>,
        value: impl Fn(&GraspEntry) -> T,
    ) -> Bound<'py, PyArray1<T>> {
        column(py, &self.file.grasps, value)
    }

    fn kept_matrix(&self) -> PyResult<&SuccessMatrix> {
        self.matrix.as_ref().ok_or_else(|| {
            InvalidParameter::new_err(
                "this plan ran with matrix=False: plan again with matrix=True to keep it",
            )
        })
    }

    /// The matrix, for a study that reads every cell: a plan that evaluated every grasp on
    /// every perturbation.
    fn complete_matrix(&self, study: &str) -> PyResult<&SuccessMatrix> {
        let matrix = self.kept_matrix()?;
        if self.file.grasps.iter().any(|g| g.trials != matrix.rows()) {
            return Err(InvalidParameter::new_err(format!(
                "{study} reads every grasp on every perturbation: plan with the uniform strategy (no elimination, search or asynchronous mode)"
            )));
        }
        Ok(matrix)
    }

    /// The matrix file's bytes, if the matrix was kept.
    fn matrix_file(&self) -> Option<Vec<u8>> {
        self.matrix.as_ref().map(matrix_bytes)
    }
}

/// Read-only: a cached array handed out twice must not be changed through either.
fn read_only(array: &Bound<'_, PyAny>) -> PyResult<()> {
    let kwargs = PyDict::new(array.py());
    kwargs.set_item("write", false)?;
    array.call_method("setflags", (), Some(&kwargs))?;
    Ok(())
}

#[pymethods]
impl PlanOutcome {
    /// A result from the text of a result.json (as `to_json` gives and `grasp plan` writes);
    /// without its whisker diagram, which the file does not hold. Raises InvalidResult.
    #[staticmethod]
    fn from_json(text: &str) -> PyResult<PlanOutcome> {
        PlanOutcome::from_files(text.to_owned(), String::new(), None)
    }

    /// A result saved by `save` or written by `grasp plan --out`: `path` is the folder (its
    /// result.json, and whisker.svg and matrix.bin when there) or a result.json file. Raises
    /// OSError if it cannot be read, InvalidResult if it is not a plan's result.
    #[staticmethod]
    pub fn load(path: PathBuf) -> PyResult<PlanOutcome> {
        let (folder, result_path) = if path.is_dir() {
            (path.clone(), path.join("result.json"))
        } else {
            let folder = path.parent().map_or_else(PathBuf::new, Path::to_path_buf);
            (folder, path.clone())
        };
        let read = |p: &Path| {
            read_bounded_text(p, MAX_PART_FILE_BYTES)
                .map_err(|e| PyOSError::new_err(format!("{e:#}")))
        };
        let result_json = read(&result_path)?;
        let whisker_path = folder.join("whisker.svg");
        let whisker_svg = match whisker_path.is_file() {
            true => read(&whisker_path)?,
            false => String::new(),
        };
        let matrix_path = folder.join("matrix.bin");
        let matrix = match matrix_path.metadata() {
            Ok(meta) if meta.len() as u128 > MAX_MATRIX_BYTES + 24 => {
                return Err(invalid_result(format!(
                    "{} is larger than a success matrix may be",
                    matrix_path.display()
                )));
            }
            Ok(_) => {
                let bytes = std::fs::read(&matrix_path).map_err(|e| {
                    PyOSError::new_err(format!("cannot read {}: {e}", matrix_path.display()))
                })?;
                Some(
                    matrix_from_bytes(&bytes)
                        .map_err(|e| invalid_result(format!("{}: {e}", matrix_path.display())))?,
                )
            }
            Err(_) => None,
        };
        PlanOutcome::from_files(result_json, whisker_svg, matrix).map_err(|e| {
            Python::attach(|py| {
                invalid_result(format!("{}: {}", result_path.display(), e.value(py)))
            })
        })
    }

    /// g*: the id of the grasp with the highest Q (lowest id on ties), or None.
    #[getter]
    fn best(&self) -> Option<usize> {
        self.file.best.map(|b| b.id)
    }

    /// Q*: the best grasp's Q.
    #[getter]
    fn q_star(&self) -> f64 {
        self.file.q_star
    }

    /// The search that spent the perturbations: "uniform", "elimination", "race" or
    /// "thompson".
    #[getter]
    fn strategy(&self) -> &str {
        &self.file.search.strategy
    }

    /// With judge="physics": the physics' g*, the grasp the race on simulated outcomes
    /// picked (None for a model-only plan).
    #[getter]
    fn physics_best(&self) -> Option<usize> {
        self.file.physics.as_ref().map(|p| p.best.id)
    }

    /// With judge="physics": P per candidate grasp (float64, one per grasp id), its
    /// simulated success rate on the perturbations the race gave it (NaN where it simulated
    /// none); None for a model-only plan.
    #[getter]
    fn p<'py>(&self, py: Python<'py>) -> Option<Bound<'py, PyArray1<f64>>> {
        let physics = self.file.physics.as_ref()?;
        let rates: Vec<f64> = physics
            .grasps
            .iter()
            .map(|g| if g.trials == 0 { f64::NAN } else { g.p })
            .collect();
        Some(rates.into_pyarray(py))
    }

    /// With judge="physics": P's Wilson 95% interval per candidate (float64, grasps x 2);
    /// None for a model-only plan.
    #[getter]
    fn p_interval95<'py>(&self, py: Python<'py>) -> PyResult<Option<Bound<'py, PyArray2<f64>>>> {
        let Some(physics) = self.file.physics.as_ref() else {
            return Ok(None);
        };
        let flat: Vec<f64> = physics.grasps.iter().flat_map(|g| g.p_interval95).collect();
        let array =
            Array2::from_shape_vec((physics.grasps.len(), 2), flat).map_err(invalid_result)?;
        Ok(Some(array.into_pyarray(py)))
    }

    /// With judge="physics": per candidate whether Q lies above P's 95% upper bound (a model
    /// error, bool); None for a model-only plan.
    #[getter]
    fn model_error<'py>(&self, py: Python<'py>) -> Option<Bound<'py, PyArray1<bool>>> {
        let physics = self.file.physics.as_ref()?;
        let flags: Vec<bool> = physics.grasps.iter().map(|g| g.model_error).collect();
        Some(flags.into_pyarray(py))
    }

    /// Q per candidate grasp (float64, one per grasp id): successes / trials.
    #[getter]
    fn q<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        let values: Vec<f64> = self.rates().map(|r| r.q()).collect();
        values.into_pyarray(py)
    }

    /// The 95% Wilson lower bound of each grasp's Q (float64).
    #[getter]
    fn q_lower95<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        let values: Vec<f64> = self.rates().map(|r| r.q_lower95()).collect();
        values.into_pyarray(py)
    }

    /// Successes per grasp (int64).
    #[getter]
    fn successes<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<i64>> {
        self.per_grasp(py, |g| count(g.successes))
    }

    /// Perturbations each grasp was evaluated on (int64; fewer than N after elimination or in
    /// a search).
    #[getter]
    fn trials<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<i64>> {
        self.per_grasp(py, |g| count(g.trials))
    }

    /// Each grasp's contact point on the nominal part, shape (grasps, 2).
    #[getter]
    fn contact<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        pairs(py, &self.file.grasps, |g| g.contact)
    }

    /// Each grasp's approach direction (a unit vector), shape (grasps, 2).
    #[getter]
    fn approach<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        pairs(py, &self.file.grasps, |g| g.approach)
    }

    /// Each grasp's approach angle to its edge's normal, in degrees (float64).
    #[getter]
    fn phi_deg<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        self.per_grasp(py, |g| g.phi_deg)
    }

    /// The edge of the nominal outline each grasp's contact lies on (int64).
    #[getter]
    fn edge<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<i64>> {
        self.per_grasp(py, |g| g.edge as i64)
    }

    /// Whether each grasp succeeds on the nominal part (bool).
    #[getter]
    fn nominal_success<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<bool>> {
        self.per_grasp(py, |g| g.nominal_success)
    }

    /// The success matrix as a read-only bool array (perturbations x grasps), the same array
    /// on every access. A cell a search never evaluated is False: `evaluated` says which.
    /// Raises InvalidParameter if the plan ran with `matrix=False`.
    #[getter]
    fn matrix<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<bool>>> {
        if let Some(array) = self.matrix_array.get() {
            return Ok(array.bind(py).clone());
        }
        let matrix = self.kept_matrix()?;
        let rows = usize::try_from(matrix.rows()).map_err(|e| invalid_result(e.to_string()))?;
        let grasps = matrix.grasps();
        // Unpacked by numpy from the matrix's own bytes (bit g % 8 of byte g / 8 of a row).
        let row_bytes = grasps.div_ceil(8);
        let packed = Array2::from_shape_vec((rows, row_bytes), matrix.bits.as_bytes().to_vec())
            .map_err(|e| invalid_result(e.to_string()))?
            .into_pyarray(py);
        let numpy = py.import("numpy")?;
        let kwargs = PyDict::new(py);
        kwargs.set_item("axis", 1)?;
        kwargs.set_item("count", grasps)?;
        kwargs.set_item("bitorder", "little")?;
        let unpacked = numpy.call_method("unpackbits", (packed,), Some(&kwargs))?;
        let array = unpacked
            .call_method1("astype", (numpy.getattr("bool_")?,))?
            .cast_into::<PyArray2<bool>>()?;
        read_only(array.as_any())?;
        let _ = self.matrix_array.set(array.clone().unbind());
        Ok(array)
    }

    /// Which cells of `matrix` were evaluated, a read-only bool array of the same shape, the
    /// same array on every access: each round's rows on the grasps it evaluated (after
    /// elimination or a race, those still in; after Thompson sampling, the ones it picked; after
    /// an asynchronous run, only the shards it used). So `matrix.sum(0) / evaluated.sum(0)` is
    /// `q` and `evaluated.sum(0)` is `trials`. Raises InvalidResult for a Thompson result.json
    /// written before rounds recorded their grasps.
    #[getter]
    fn evaluated<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<bool>>> {
        if let Some(array) = self.evaluated_array.get() {
            return Ok(array.bind(py).clone());
        }
        let matrix = self.kept_matrix()?;
        let rows = usize::try_from(matrix.rows()).map_err(|e| invalid_result(e.to_string()))?;
        let cells = self.file.evaluated_cells(matrix.rows()).ok_or_else(|| {
            invalid_result(
                "this result.json predates the rounds' grasps, so which cells Thompson sampling evaluated is not recorded: use trials for the counts",
            )
        })?;
        let array = Array2::from_shape_vec((rows, self.file.grasps.len()), cells)
            .map_err(|e| invalid_result(e.to_string()))?
            .into_pyarray(py);
        read_only(array.as_any())?;
        let _ = self.evaluated_array.set(array.clone().unbind());
        Ok(array)
    }

    /// The convergence study (Section V-D, Fig. 10, `grasp study convergence`) on this plan:
    /// Q* and the best grasp after every prefix of its perturbations, as a dict of arrays
    /// (`n`, `q_star`, `best`; `pandas.DataFrame` takes it) with `settles_at`, the prefix
    /// after which the best grasp never changes, and `stops_at`, where the paper's stopping
    /// rule stops (Q* varying by less than `change` over `window` prefixes, not before
    /// `min_perturbations`; None if it never does). Needs the matrix of a plan that evaluated
    /// every grasp on every perturbation (uniform): InvalidParameter otherwise.
    #[pyo3(signature = (*, window=20, change=0.05, min_perturbations=100))]
    fn convergence<'py>(
        &self,
        py: Python<'py>,
        window: i64,
        change: f64,
        min_perturbations: i64,
    ) -> PyResult<Bound<'py, PyDict>> {
        if !(change > 0.0 && change < 1.0) {
            return Err(InvalidParameter::new_err(format!(
                "invalid change = {change}: in (0, 1)"
            )));
        }
        // Signed, so that a negative count is named here rather than overflowing.
        let window = usize::try_from(window)
            .ok()
            .filter(|&w| w > 0)
            .ok_or_else(|| {
                InvalidParameter::new_err(format!("invalid window = {window}: at least 1 prefix"))
            })?;
        let min_perturbations = u64::try_from(min_perturbations).map_err(|_| {
            InvalidParameter::new_err(format!(
                "invalid min_perturbations = {min_perturbations}: at least 0"
            ))
        })?;
        let matrix = self.complete_matrix("convergence")?;
        let points = prefix_q_star(matrix);
        let columns = PyDict::new(py);
        let n: Vec<i64> = points.iter().map(|p| count(p.n)).collect();
        let q_star: Vec<f64> = points.iter().map(|p| p.q_star).collect();
        let best: Vec<i64> = points.iter().map(|p| p.best as i64).collect();
        columns.set_item("n", n.into_pyarray(py))?;
        columns.set_item("q_star", q_star.into_pyarray(py))?;
        columns.set_item("best", best.into_pyarray(py))?;
        columns.set_item("settles_at", best_settles_at(&points))?;
        columns.set_item(
            "stops_at",
            stopping_point(&points, window, change, min_perturbations),
        )?;
        Ok(columns)
    }

    /// The adaptive study (Section V-F, Figs. 14 and 15, `grasp study adaptive`) on this plan:
    /// one elimination step simulated exactly on its matrix, dropping the share `elimination`
    /// (R) of the grasps with the fewest successes after `m1` perturbations. A dict:
    /// `expected` and `worst` (over the random tie-break) Q* of the adaptive run relative to
    /// this plan's, and `eta_hat`, its grasp evaluations relative to this plan's. Needs the
    /// matrix of a uniform plan, as `convergence`.
    fn elimination<'py>(
        &self,
        py: Python<'py>,
        m1: i64,
        elimination: f64,
    ) -> PyResult<Bound<'py, PyDict>> {
        let matrix = self.complete_matrix("elimination")?;
        let Some(m1) = u64::try_from(m1)
            .ok()
            .filter(|m1| (1..matrix.rows()).contains(m1))
        else {
            return Err(InvalidParameter::new_err(format!(
                "invalid m1 = {m1}: from 1 to {} (fewer than the plan's perturbations)",
                matrix.rows().saturating_sub(1)
            )));
        };
        if !(elimination.is_finite() && (0.0..1.0).contains(&elimination)) {
            return Err(InvalidParameter::new_err(format!(
                "invalid elimination = {elimination}: in [0, 1)"
            )));
        }
        let grasps = matrix.grasps();
        let mut early = vec![0u64; grasps];
        for row in 0..m1 {
            for (g, count) in early.iter_mut().enumerate() {
                *count += u64::from(matrix.get(row, g));
            }
        }
        let total: Vec<u64> = self.file.grasps.iter().map(|g| g.successes).collect();
        // R of the grasps removed, rounded down, as the command line's study does.
        let removed = (elimination * grasps as f64).floor() as usize;
        let keep = grasps.saturating_sub(removed).max(1);
        let outcome = simulate_elimination_with(&early, &total, matrix.rows(), m1, keep);
        let result = PyDict::new(py);
        result.set_item("expected", outcome.expected)?;
        result.set_item("worst", outcome.worst)?;
        result.set_item("eta_hat", outcome.eta_hat)?;
        Ok(result)
    }

    /// The grasps as a pandas DataFrame, one row per grasp id (pandas is optional: ImportError
    /// naming it when it is not installed).
    fn to_pandas<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let pandas = py.import("pandas").map_err(|_| {
            PyImportError::new_err(
                "to_pandas needs pandas, which is not installed: pip install pandas",
            )
        })?;
        let columns = PyDict::new(py);
        let ids: Vec<i64> = self.file.grasps.iter().map(|g| g.id as i64).collect();
        columns.set_item("q", self.q(py))?;
        columns.set_item("q_lower95", self.q_lower95(py))?;
        columns.set_item("successes", self.successes(py))?;
        columns.set_item("trials", self.trials(py))?;
        columns.set_item("nominal_success", self.nominal_success(py))?;
        let column = |value: fn(&GraspEntry) -> f64| self.per_grasp(py, value);
        columns.set_item("contact_x", column(|g| g.contact[0]))?;
        columns.set_item("contact_y", column(|g| g.contact[1]))?;
        columns.set_item("approach_x", column(|g| g.approach[0]))?;
        columns.set_item("approach_y", column(|g| g.approach[1]))?;
        columns.set_item("phi_deg", self.phi_deg(py))?;
        columns.set_item("edge", self.edge(py))?;
        let kwargs = PyDict::new(py);
        kwargs.set_item(
            "index",
            pandas.call_method1("Index", (ids, "int64", false, "grasp"))?,
        )?;
        pandas.call_method("DataFrame", (columns,), Some(&kwargs))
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

    /// Write `result.json`, `whisker.svg` and, when the plan kept it, `matrix.bin` into
    /// `folder` (created if missing), all or nothing, as `grasp plan --out folder --matrix
    /// folder/matrix.bin` does; `load` reads them back.
    fn save(&self, folder: PathBuf) -> PyResult<()> {
        check_output_dir(&folder).map_err(|e| PyOSError::new_err(e.to_string()))?;
        let matrix_path = folder.join("matrix.bin");
        let matrix = self.matrix_file();
        write_plan_outputs(
            &folder,
            self.result_json.as_bytes(),
            self.whisker_svg.as_bytes(),
            matrix
                .as_deref()
                .map(|bytes| (matrix_path.as_path(), bytes)),
        )
        .map_err(|e| PyOSError::new_err(format!("{e:#}")))
    }

    /// Pickling and copying: the files, rebuilt by `grasp._outcome_from_files`.
    fn __reduce__<'py>(&self, py: Python<'py>) -> PyResult<(Bound<'py, PyAny>, Bound<'py, PyAny>)> {
        let rebuild = py.import("grasp")?.getattr("_outcome_from_files")?;
        let matrix = self.matrix_file().map(|bytes| PyBytes::new(py, &bytes));
        let args = (self.result_json.as_str(), self.whisker_svg.as_str(), matrix)
            .into_pyobject(py)?
            .into_any();
        Ok((rebuild, args))
    }

    /// The whisker diagram, so that a notebook shows the result (None for a result read from a
    /// result.json alone).
    fn _repr_svg_(&self) -> Option<String> {
        (!self.whisker_svg.is_empty()).then(|| self.whisker_svg.clone())
    }

    fn __repr__(&self) -> String {
        let name = self
            .file
            .part
            .get("name")
            .and_then(|n| n.as_str())
            .unwrap_or("part");
        let n = self.file.parameters.perturbations;
        match self.file.best {
            Some(best) => format!(
                "PlanOutcome({name:?}: {} grasps, N = {n}, best #{} with Q* = {:.3})",
                self.file.grasps.len(),
                best.id,
                self.file.q_star
            ),
            None => format!("PlanOutcome({name:?}: no grasp, N = {n})"),
        }
    }
}

/// Unpickling: a PlanOutcome from its files (result.json text, whisker SVG, matrix bytes).
#[pyfunction]
#[pyo3(signature = (result_json, whisker_svg, matrix=None))]
pub fn _outcome_from_files(
    result_json: String,
    whisker_svg: String,
    matrix: Option<Vec<u8>>,
) -> PyResult<PlanOutcome> {
    let matrix = matrix
        .map(|bytes| matrix_from_bytes(&bytes).map_err(invalid_result))
        .transpose()?;
    PlanOutcome::from_files(result_json, whisker_svg, matrix)
}

/// A saved result: `PlanOutcome.load(path)`.
#[pyfunction]
pub fn load(path: PathBuf) -> PyResult<PlanOutcome> {
    PlanOutcome::load(path)
}
