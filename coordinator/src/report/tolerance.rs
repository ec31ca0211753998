//! `tolerance.json` of `grasp tolerance` (the paper's Section V-E bounds, Fig. 12's sweep).

use grasp_core::part::Part;
use grasp_core::plan::SuccessRate;
use grasp_core::tolerance_bounding::{
    Bound, BoundConfig, Group, InvalidBound, Scales, ToleranceProbe,
};
use serde_json::json;

/// How far a tolerance search looks: whether it bounds the COM's tolerance too (a Gaussian
/// COM), and the sweep of Fig. 12.
#[derive(Debug, Clone, Copy)]
pub struct SearchSpan {
    /// Bound the COM group as well as the vertex groups.
    pub with_com: bool,
    /// The largest scale tried (the bound config's).
    pub max_scale: f64,
    /// The sweep runs from 0 to this (default 1.5 times the largest bound found, at least 1,
    /// at most `max_scale`) ...
    pub sweep_max: Option<f64>,
    /// ... in this many steps.
    pub sweep_steps: usize,
}

/// The bound of every group, Q with all at their bounds, and the sweep of Q against either
/// vertex group's tolerance: `grasp tolerance`'s search, for the CLI and Python alike.
pub fn find_bounds(
    probe: &ToleranceProbe,
    config: &BoundConfig,
    span: SearchSpan,
) -> Result<ToleranceFindings, InvalidBound> {
    let mut groups = vec![Group::NearEdge, Group::Other];
    if span.with_com {
        groups.push(Group::Com);
    }
    let bounds: Vec<Bound> = groups
        .iter()
        .map(|&g| probe.bound(g, config))
        .collect::<Result<_, _>>()?;
    let combined = probe.quality(
        findings_scales(&bounds),
        config.perturbations,
        config.max_attempts,
    );
    let sweep_max = span.sweep_max.unwrap_or_else(|| {
        1.5 * bounds
            .iter()
            .map(|b| b.scale)
            .fold(1.0, f64::max)
            .min(span.max_scale)
    });
    let scales: Vec<f64> = (0..=span.sweep_steps)
        .map(|i| sweep_max * i as f64 / span.sweep_steps as f64)
        .collect();
    let sweep = Sweep {
        near: probe.sweep(Group::NearEdge, &scales, config),
        other: probe.sweep(Group::Other, &scales, config),
        scales,
    };
    Ok(ToleranceFindings {
        bounds,
        combined,
        sweep,
    })
}

/// The scale each group was bounded at (1 for a group not searched).
pub fn findings_scales(bounds: &[Bound]) -> Scales {
    let scale_of = |group| {
        bounds
            .iter()
            .find(|b| b.group == group)
            .map_or(1.0, |b| b.scale)
    };
    Scales {
        near_edge: scale_of(Group::NearEdge),
        other: scale_of(Group::Other),
        com: scale_of(Group::Com),
    }
}

/// What was asked.
pub struct ToleranceRequest {
    pub threshold: f64,
    pub perturbations: u64,
    pub seed: u64,
    /// `centroid` or `gaussian`.
    pub com_model: &'static str,
}

/// Q of the grasp at every sweep scale, for each vertex group.
pub struct Sweep {
    pub scales: Vec<f64>,
    pub near: Vec<SuccessRate>,
    pub other: Vec<SuccessRate>,
}

/// What the search found.
pub struct ToleranceFindings {
    pub bounds: Vec<Bound>,
    /// Q with every group at its bound at once.
    pub combined: SuccessRate,
    pub sweep: Sweep,
}

fn quality_json(q: SuccessRate) -> serde_json::Value {
    json!({"successes": q.successes, "trials": q.trials, "q": q.q(), "q_lower95": q.q_lower95()})
}

/// `tolerance.json`: the request, the bounds found, Q with every group at its bound, and the
/// sweep.
pub fn tolerance_json(
    part: &Part,
    probe: &ToleranceProbe,
    request: &ToleranceRequest,
    found: &ToleranceFindings,
) -> serde_json::Value {
    let ToleranceFindings {
        bounds,
        combined,
        sweep,
    } = found;
    let (scales, near, other) = (&sweep.scales, &sweep.near, &sweep.other);
    let r_max = part.r_max();
    // Vertex indices as in the file.
    let near_edge_vertices: Vec<usize> = probe
        .near_edge()
        .iter()
        .enumerate()
        .filter(|(_, near)| **near)
        .map(|(i, _)| part.source_index()[i])
        .collect();
    json!({
        "part": part.name(),
        "units": part.units(),
        "grasp": probe.grasp(),
        "threshold": request.threshold,
        "perturbations": request.perturbations,
        "seed": request.seed,
        "com_model": request.com_model,
        "near_edge_vertices": near_edge_vertices,
        "base_sigma": {
            "vertex": probe.base_sigma(Group::NearEdge),
            "com": probe.base_sigma(Group::Com),
        },
        "bounds": bounds.iter().map(|b| json!({
            "group": b.group,
            "kind": b.kind,
            "scale": b.scale,
            "sigma": b.sigma,
            "sigma_fraction_of_r_max": b.sigma / r_max,
            "quality": quality_json(b.quality),
            "failing_scale": b.failing.map(|(s, _)| s),
            "failing_quality": b.failing.map(|(_, q)| quality_json(q)),
            "evaluations": b.evaluations,
        })).collect::<Vec<_>>(),
        "all_at_bounds": quality_json(*combined),
        "sweep": scales.iter().zip(near).zip(other).map(|((s, n), o)| json!({
            "scale": s, "near_edge": quality_json(*n), "other": quality_json(*o),
        })).collect::<Vec<_>>(),
    })
}
