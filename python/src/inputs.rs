//! What Python hands the package, read into the library's types with the problem named: an
//! outline from any (n, 2) array-like of numbers (a numpy array, a list of lists or of tuples,
//! numpy scalars), a point, and a tolerance from a dict with defaults for what it leaves out.

use grasp_core::tolerance::{Sigma, ToleranceSpec};
use pyo3::exceptions::PyTypeError;
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyString};

use crate::{invalid_parameter, invalid_part};

/// The largest outline accepted from Python, as from a part file.
const MAX_VERTICES: usize = 100_000;

/// A number: a Python float or int, or a numpy scalar (anything with `__float__`), but not a
/// string or a bool.
pub fn number(value: &Bound<'_, PyAny>, what: &str) -> PyResult<f64> {
    if value.is_instance_of::<PyString>() || value.is_instance_of::<pyo3::types::PyBool>() {
        return Err(PyTypeError::new_err(format!(
            "{what}: expected a number, got {}",
            value.repr()?
        )));
    }
    value.extract::<f64>().map_err(|_| {
        let repr = value.repr().map(|r| r.to_string()).unwrap_or_default();
        PyTypeError::new_err(format!("{what}: expected a number, got {repr}"))
    })
}

/// An (x, y) pair from any sequence of two numbers (a tuple, a list, a row of an array).
pub fn point(value: &Bound<'_, PyAny>, what: &str) -> PyResult<[f64; 2]> {
    let pair = || PyTypeError::new_err(format!("{what}: expected a pair of numbers (x, y)"));
    if value.is_instance_of::<PyString>() {
        return Err(pair());
    }
    let length = value.len().map_err(|_| pair())?;
    if length != 2 {
        return Err(PyTypeError::new_err(format!(
            "{what}: expected a pair of numbers (x, y), got {length} values"
        )));
    }
    Ok([
        number(&value.get_item(0)?, what)?,
        number(&value.get_item(1)?, what)?,
    ])
}

/// An outline: any (n, 2) array-like of numbers. Finiteness and the outline's shape are the
/// part's own checks (they name the vertex).
pub fn outline(value: &Bound<'_, PyAny>) -> PyResult<Vec<[f64; 2]>> {
    let shape = || {
        PyTypeError::new_err(
            "vertices: expected an (n, 2) array-like of numbers (a numpy array, or a list of (x, y))",
        )
    };
    if value.is_instance_of::<PyString>() {
        return Err(shape());
    }
    let length = value.len().map_err(|_| shape())?;
    if length > MAX_VERTICES {
        return Err(invalid_part(format!(
            "vertices: {length} vertices, more than the limit of {MAX_VERTICES}"
        )));
    }
    let mut points = Vec::with_capacity(length);
    for (i, row) in value.try_iter().map_err(|_| shape())?.enumerate() {
        points.push(point(&row?, &format!("vertices[{i}]"))?);
    }
    Ok(points)
}

/// One sigma of a tolerance dict: a number (a fraction of R_max) or the part file's own
/// `{"fraction_of_r_max": f}` / `{"absolute": a}`.
fn sigma(value: &Bound<'_, PyAny>, field: &str) -> PyResult<Sigma> {
    let Ok(dict) = value.cast::<PyDict>() else {
        return Ok(Sigma::FractionOfRMax(number(value, field)?));
    };
    let entries: Vec<(String, Bound<'_, PyAny>)> = dict
        .iter()
        .map(|(k, v)| Ok((k.extract::<String>()?, v)))
        .collect::<PyResult<_>>()
        .map_err(|_: PyErr| invalid_parameter(format!("{field}: keys must be strings")))?;
    match entries.as_slice() {
        [(key, v)] if key == "fraction_of_r_max" => Ok(Sigma::FractionOfRMax(number(
            v,
            &format!("{field}.fraction_of_r_max"),
        )?)),
        [(key, v)] if key == "absolute" => {
            Ok(Sigma::Absolute(number(v, &format!("{field}.absolute"))?))
        }
        _ => Err(invalid_parameter(format!(
            "{field}: expected {{\"fraction_of_r_max\": f}} or {{\"absolute\": a}}, got {}",
            dict.repr()?
        ))),
    }
}

/// A tolerance dict (`{"vertex_sigma": ..., "com_sigma": ...}`, each as [`sigma`] reads it):
/// what it leaves out keeps `base`'s value. Unknown keys are refused by name.
pub fn tolerance(value: &Bound<'_, PyAny>, base: ToleranceSpec) -> PyResult<ToleranceSpec> {
    let dict = value.cast::<PyDict>().map_err(|_| {
        PyTypeError::new_err(
            "tolerance: expected a dict {\"vertex_sigma\": ..., \"com_sigma\": ...}",
        )
    })?;
    let mut spec = base;
    for (key, v) in dict.iter() {
        let key: String = key
            .extract()
            .map_err(|_| invalid_parameter("tolerance: keys must be strings"))?;
        match key.as_str() {
            "vertex_sigma" => spec.vertex_sigma = sigma(&v, "tolerance.vertex_sigma")?,
            "com_sigma" => spec.com_sigma = sigma(&v, "tolerance.com_sigma")?,
            other => {
                return Err(invalid_parameter(format!(
                    "tolerance: unknown key {other:?} (vertex_sigma, com_sigma)"
                )));
            }
        }
    }
    spec.validate()
        .map_err(|e| invalid_parameter(format!("tolerance: {e}")))?;
    Ok(spec)
}

/// A dict with its numbers as plain Python floats and ints (numpy scalars included) and its
/// dicts likewise, so that `json.dumps` takes it.
pub fn plain<'py>(dict: &Bound<'py, PyDict>) -> PyResult<Bound<'py, PyDict>> {
    let py = dict.py();
    let out = PyDict::new(py);
    for (key, value) in dict.iter() {
        let value = if let Ok(inner) = value.cast::<PyDict>() {
            plain(inner)?.into_any()
        } else if value.is_instance_of::<pyo3::types::PyBool>()
            || value.is_instance_of::<PyString>()
            || value.is_none()
        {
            value
        } else if let Ok(integer) = value.extract::<i64>()
            && value.hasattr("__index__")?
        {
            integer.into_pyobject(py)?.into_any()
        } else if let Ok(float) = value.extract::<f64>() {
            float.into_pyobject(py)?.into_any()
        } else {
            value
        };
        out.set_item(key, value)?;
    }
    Ok(out)
}
