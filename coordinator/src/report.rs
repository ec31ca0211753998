//! The result file (`result.json`, schema in docs/result.schema.json) and the success-matrix
//! file, built from a core [`PlanResult`]. The one place where core results become file formats.

use std::time::Duration;

use grasp_core::gripper::JawWidth;
use grasp_core::outcome::{ClosureMode, FailureReason};
use grasp_core::part::Part;
use grasp_core::plan::{PlanConfig, PlanResult, SuccessMatrix, push_case_names};
use serde_json::{Map, Value, json};

use crate::scheduler::{AsyncReport, WorkerReport};

/// Version of the result format; bump on incompatible changes.
pub const RESULT_FORMAT_VERSION: u32 = 1;

/// Magic bytes that open a success-matrix file.
pub const MATRIX_MAGIC: &[u8; 8] = b"GRASPMX1";

/// How a distributed run went, for the `run` object.
pub struct Distributed<'a> {
    pub mode: &'static str,
    pub shard_size: u64,
    pub workers: &'a [WorkerReport],
    pub async_report: Option<&'a AsyncReport>,
}

pub fn result_json(
    part: &Part,
    config: &PlanConfig,
    result: &PlanResult,
    distributed: Option<&Distributed>,
    evaluation: Duration,
    total: Duration,
) -> Value {
    let sigmas = part.tolerance().resolve(part.r_max());
    let grasps: Vec<Value> = result
        .candidates
        .grasps
        .iter()
        .zip(&result.grasps)
        .map(|(g, r)| {
            let failures: Map<String, Value> = FailureReason::ALL
                .iter()
                .map(|&reason| (reason.name().to_owned(), json!(r.failures_by(reason))))
                .collect();
            let modes: Map<String, Value> = ClosureMode::ALL
                .iter()
                .map(|&mode| (mode.name().to_owned(), json!(r.successes_by(mode))))
                .collect();
            json!({
                "id": g.id,
                "contact": [g.contact.x, g.contact.y],
                "approach": [g.approach.x, g.approach.y],
                "phi_deg": g.phi.to_degrees(),
                "jaw_side": g.jaw_side,
                "edge": g.edge,
                "q": r.q(),
                "q_lower95": r.q_lower95(),
                "successes": r.successes,
                "trials": r.trials,
                "eliminated_after_round": r.eliminated_after_round,
                "successes_by_mode": modes,
                "failures": failures,
                "nominal_success": r.nominal_success,
            })
        })
        .collect();
    let best = result.best.map(|b| {
        let r = &result.grasps[b];
        json!({"id": b, "q": r.q(), "q_lower95": r.q_lower95(), "successes": r.successes, "trials": r.trials})
    });
    let push_cases: Map<String, Value> = push_case_names()
        .iter()
        .zip(result.push_cases)
        .map(|(name, count)| ((*name).to_owned(), json!(count)))
        .collect();
    let jaw_width_spec = match config.gripper.jaw_width {
        JawWidth::FractionOfDMax(f) => json!({"fraction_of_d_max": f}),
        JawWidth::Absolute(a) => json!({"absolute": a}),
    };
    json!({
        "format": "grasp-plan-result",
        "version": RESULT_FORMAT_VERSION,
        "part": part.to_spec(),
        "scale": {"r_max": part.r_max(), "d_max": part.d_max()},
        "parameters": {
            "seed": config.seed,
            "perturbations": config.perturbations(),
            "schedule": config.schedule,
            "elimination": config.elimination,
            "dc": config.candidates.filter_distance,
            "rho": config.candidates.density,
            "angles_deg": config.candidates.angles_deg,
            "jaw_width": result.model.jaw_width,
            "jaw_width_spec": jaw_width_spec,
            "mu": config.gripper.friction,
            "vertex_sigma": sigmas.vertex,
            "com_sigma": sigmas.com,
            "margins": config.margins,
            "closure": config.closure,
            "max_attempts": config.sampler.max_attempts,
        },
        "perturbation_counts": {
            "requested": result.perturbations.requested,
            "used": result.perturbations.used,
            "valid": result.perturbations.valid,
            "redraws": result.perturbations.redraws,
        },
        "rounds": result.rounds.iter().map(|r| json!({
            "first_index": r.first_index,
            "perturbations": r.perturbations,
            "active_grasps": r.active_grasps,
        })).collect::<Vec<_>>(),
        "grasps": grasps,
        "best": best,
        "q_star": result.q_star,
        "eta": result.eta,
        "eta_hat": result.eta_hat,
        "push_cases": push_cases,
        "nominal_baseline": {
            "successful": result.nominal.successful,
            "among_best": result.nominal.among_best,
            "mean_q_relative": result.nominal.mean_q_relative,
        },
        "run": {
            "threads": config.threads,
            "evaluation_ms": evaluation.as_secs_f64() * 1e3,
            "total_ms": total.as_secs_f64() * 1e3,
            "peak_rss_kib": peak_rss_kib(),
            "distributed": distributed.map(|d| json!({
                "mode": d.mode,
                "shard_size": d.shard_size,
                "workers": d.workers.iter().map(|w| json!({
                    "address": w.address,
                    "shards": w.shards,
                    "failures": w.failures,
                    "cancelled": w.cancelled,
                    "busy": w.busy,
                    "down": w.down,
                    "gave_up": w.gave_up,
                })).collect::<Vec<_>>(),
                "async": d.async_report.map(|a| json!({
                    "used": a.used.iter().map(|&(lo, hi)| [lo, hi]).collect::<Vec<_>>(),
                    "runtime_success_correlation": a.runtime_success_correlation,
                })),
            })),
        },
    })
}

/// The process's peak resident memory (Linux `VmHWM`), if the platform tells.
fn peak_rss_kib() -> Option<u64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    status
        .lines()
        .find_map(|line| line.strip_prefix("VmHWM:"))
        .and_then(|rest| rest.trim().trim_end_matches("kB").trim().parse().ok())
}

/// The success matrix as bytes: `GRASPMX1`, rows (u64 LE), grasps (u64 LE), then per row
/// `ceil(grasps / 8)` bytes, bit `g % 8` of byte `g / 8` set when grasp `g` succeeded.
pub fn matrix_bytes(matrix: &SuccessMatrix) -> Vec<u8> {
    let row_bytes = matrix.grasps.div_ceil(8);
    let mut out = Vec::with_capacity(24 + row_bytes * matrix.rows as usize);
    out.extend_from_slice(MATRIX_MAGIC);
    out.extend_from_slice(&matrix.rows.to_le_bytes());
    out.extend_from_slice(&(matrix.grasps as u64).to_le_bytes());
    for row in 0..matrix.rows {
        let mut bytes = vec![0u8; row_bytes];
        for g in 0..matrix.grasps {
            if matrix.get(row, g) {
                bytes[g / 8] |= 1 << (g % 8);
            }
        }
        out.extend_from_slice(&bytes);
    }
    out
}
