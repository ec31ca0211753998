//! `grasp.inspect`: what `grasp inspect` shows of a part, as numbers and arrays: its key
//! lengths, its candidate grasps and perturbed samples of it, drawn from the plan's own
//! streams (sample k is the plan's perturbation k for the same seed).

use grasp_core::candidates::generate_candidates;
use grasp_core::plan::PlanSettings;
use grasp_core::sampling::{PerturbationSampler, PerturbedPart, SamplerConfig};
use numpy::ndarray::{Array2, Array3};
use numpy::{IntoPyArray, PyArray1};
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::arrays::{column, pairs};
use crate::{
    Keywords, Part, invalid_parameter, invalid_part, model_settings, resolve_for, with_sigmas,
};

/// The most perturbed samples one call draws.
const MAX_SAMPLES: u64 = 100_000;

/// A part as the planner sees it: its lengths, candidate grasps and perturbed samples.
///
/// Parameters
/// ----------
/// part : Part
/// samples : int, default 100
///     Perturbed parts to draw (0 to 100000): the plan's perturbations 0 to samples - 1.
/// max_attempts : int, default 32
///     Draws tried per sample before it counts as invalid.
/// seed, dc, rho, angles, max_angle, angle_list, jaw_width, jaw_width_abs, mu, gripper,
/// stroke, stroke_abs, jaw_depth, jaw_depth_abs, approach_gap, approach_gap_abs,
/// closing_force, vertex_sigma, com_sigma, vertex_sigma_abs, com_sigma_abs
///     As for `plan`.
///
/// Returns
/// -------
/// dict
///     `area`, `r_max` (from the nominal area centroid), `d_max` (the largest vertex-to-vertex
///     distance), `centroid`, `com`, `sigmas` (vertex, com in part units), `jaw_width` (part
///     units), `filtered_vertices` (the vertex indices kept by the candidate filter),
///     `candidates` (a dict of arrays per grasp id: `contact` and `approach` (G, 2), `phi_deg`,
///     `edge`), and `samples` (K, n, 2), `sample_com` (K, 2), `valid` (K,): the perturbed
///     outlines, their centres of mass, and whether each draw gave a valid polygon (an invalid
///     one's cells are NaN).
#[pyfunction]
#[pyo3(signature = (part, **keywords))]
#[pyo3(
    text_signature = "(part, *, samples=100, max_attempts=32, seed=1, dc=None, rho=None, angles=None, max_angle=None, angle_list=None, jaw_width=None, jaw_width_abs=None, mu=None, gripper=None, stroke=None, stroke_abs=None, jaw_depth=None, jaw_depth_abs=None, approach_gap=None, approach_gap_abs=None, closing_force=None, vertex_sigma=None, com_sigma=None, vertex_sigma_abs=None, com_sigma_abs=None)"
)]
pub fn inspect<'py>(
    py: Python<'py>,
    part: &Part,
    keywords: Option<&Bound<'py, PyDict>>,
) -> PyResult<Bound<'py, PyDict>> {
    let mut kw = Keywords::new(py, keywords, "inspect")?;
    let samples: Option<u64> = kw.take("samples")?;
    let max_attempts: Option<u32> = kw.take("max_attempts")?;
    let settings = PlanSettings {
        max_attempts,
        ..model_settings(&mut kw)?
    };
    let part = with_sigmas(&mut kw, &part.inner)?;
    kw.finish()?;
    let samples = samples.unwrap_or(100);
    if samples > MAX_SAMPLES {
        return Err(invalid_parameter(format!(
            "invalid samples = {samples}: from 0 to {MAX_SAMPLES}"
        )));
    }
    let config = resolve_for(settings, &part)?;
    let candidates = generate_candidates(&part, &config.candidates).map_err(invalid_part)?;
    let n = part.vertices().len();
    let sampler = PerturbationSampler::new(
        &part,
        config.seed,
        SamplerConfig {
            max_attempts: config.sampler.max_attempts,
        },
    );
    let (outlines, centres, valid) = py.detach(|| {
        let mut outlines = Vec::with_capacity(samples as usize * n * 2);
        let mut centres = Vec::with_capacity(samples as usize * 2);
        let mut valid = Vec::with_capacity(samples as usize);
        let mut perturbed = PerturbedPart::default();
        for k in 0..samples {
            let draw = sampler.draw_into(k, &mut perturbed);
            valid.push(draw.is_valid());
            if draw.is_valid() && perturbed.vertices.len() == n {
                outlines.extend(perturbed.vertices.iter().flat_map(|p| [p.x, p.y]));
                centres.extend([perturbed.com.x, perturbed.com.y]);
            } else {
                outlines.extend(std::iter::repeat_n(f64::NAN, n * 2));
                centres.extend([f64::NAN, f64::NAN]);
            }
        }
        (outlines, centres, valid)
    });
    let shape_error = |e: numpy::ndarray::ShapeError| invalid_part(e.to_string());
    let out = PyDict::new(py);
    let point = |p: grasp_core::geometry::Point| (p.x, p.y);
    out.set_item("name", part.name())?;
    out.set_item("area", part.area())?;
    out.set_item("r_max", part.r_max())?;
    out.set_item("d_max", part.d_max())?;
    out.set_item("centroid", point(part.centroid()))?;
    out.set_item("com", point(part.com()))?;
    let sigmas = part.tolerance().resolve(part.r_max());
    out.set_item("sigmas", (sigmas.vertex, sigmas.com))?;
    out.set_item("jaw_width", config.gripper.jaw_width.resolve(part.d_max()))?;
    out.set_item(
        "filtered_vertices",
        candidates.filtered.clone().into_pyarray(py),
    )?;
    let grasps = &candidates.grasps;
    let table = PyDict::new(py);
    table.set_item(
        "contact",
        pairs(py, grasps, |g| [g.contact.x, g.contact.y])?,
    )?;
    table.set_item(
        "approach",
        pairs(py, grasps, |g| [g.approach.x, g.approach.y])?,
    )?;
    table.set_item("phi_deg", column(py, grasps, |g| g.phi.to_degrees()))?;
    table.set_item("edge", column(py, grasps, |g| g.edge as i64))?;
    out.set_item("candidates", table)?;
    let k = samples as usize;
    out.set_item(
        "samples",
        Array3::from_shape_vec((k, n, 2), outlines)
            .map_err(shape_error)?
            .into_pyarray(py),
    )?;
    out.set_item(
        "sample_com",
        Array2::from_shape_vec((k, 2), centres)
            .map_err(shape_error)?
            .into_pyarray(py),
    )?;
    out.set_item("valid", PyArray1::from_vec(py, valid))?;
    Ok(out)
}
