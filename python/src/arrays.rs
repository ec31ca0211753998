//! Per-grasp numpy arrays from a result's rows: one column, one (rows, 2) table of pairs, and
//! counts as int64, for every result type the package returns.

use numpy::{IntoPyArray, PyArray1, PyArray2, PyArrayMethods};
use pyo3::prelude::*;

/// One value per row, as a 1-D array.
pub fn column<'py, E, T: numpy::Element>(
    py: Python<'py>,
    rows: &[E],
    value: impl Fn(&E) -> T,
) -> Bound<'py, PyArray1<T>> {
    rows.iter().map(value).collect::<Vec<T>>().into_pyarray(py)
}

/// One (x, y) pair per row, as an array of shape (rows, 2).
pub fn pairs<'py, E>(
    py: Python<'py>,
    rows: &[E],
    value: impl Fn(&E) -> [f64; 2],
) -> PyResult<Bound<'py, PyArray2<f64>>> {
    let flat: Vec<f64> = rows.iter().flat_map(value).collect();
    flat.into_pyarray(py).reshape([rows.len(), 2])
}

/// A count as numpy users subtract them: signed (a u64 beyond i64 cannot come from a plan).
pub fn count(n: u64) -> i64 {
    i64::try_from(n).unwrap_or(i64::MAX)
}
