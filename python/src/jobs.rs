//! `grasp.jobs()` and `grasp.job()`: the grasp database of a coordinator's job store, read
//! from the store file or asked of a running coordinator (ListJobs, GetJob), as `grasp jobs
//! list` and `show` do.

use std::path::PathBuf;

use grasp_coordinator::client::Client;
use grasp_coordinator::store::{JobFilter, JobSummary, Store, StoredResult, StoredState};
use grasp_proto::v2;
use pyo3::prelude::*;
use pyo3::types::PyDict;

use super::{ClusterError, invalid_parameter};

/// Where the jobs are: a store file, or a coordinator (exactly one) with the token from
/// `token_file` or `GRASP_TOKEN`.
fn source(
    store: Option<PathBuf>,
    coordinator: Option<String>,
    token_file: Option<PathBuf>,
) -> PyResult<Source> {
    match (store, coordinator) {
        (Some(path), None) => Ok(Source::Store(
            Store::open_existing(&path).map_err(invalid_parameter)?,
        )),
        (None, Some(url)) => {
            let settings = grasp_coordinator::scheduler::ClusterSettings {
                token_file,
                ..Default::default()
            };
            let token = settings.token().map_err(invalid_parameter)?;
            Ok(Source::Coordinator { url, token })
        }
        _ => Err(invalid_parameter(
            "give one of store (a job store file) and coordinator (http://host:port)",
        )),
    }
}

enum Source {
    Store(Store),
    Coordinator { url: String, token: Option<String> },
}

fn on_coordinator<T>(
    url: &str,
    token: Option<&str>,
    call: impl AsyncFnOnce(&mut Client) -> Result<T, grasp_coordinator::client::ClientError>,
) -> PyResult<T> {
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
        .map_err(|e| ClusterError::new_err(format!("cannot start the async runtime: {e}")))?;
    runtime
        .block_on(async {
            let mut client = Client::connect(url, token, None).await?;
            call(&mut client).await
        })
        .map_err(|e| ClusterError::new_err(super::anyhow_chain(&e)))
}

fn summary_dict<'py>(py: Python<'py>, job: &JobSummary) -> PyResult<Bound<'py, PyDict>> {
    let dict = PyDict::new(py);
    dict.set_item("job_id", &job.id)?;
    dict.set_item("kind", job.kind.name())?;
    dict.set_item("state", job.state.name())?;
    dict.set_item("part_name", &job.part_name)?;
    dict.set_item("part_hash", &job.part_hash)?;
    dict.set_item("submitted_ms", job.submitted_ms)?;
    dict.set_item("ended_ms", job.ended_ms)?;
    dict.set_item("evaluated", job.evaluated)?;
    dict.set_item("total", job.total)?;
    Ok(dict)
}

/// The stored jobs, newest first, as dicts (`job_id`, `kind`, `state`, `part_name`,
/// `part_hash`, `submitted_ms`, `ended_ms`, `evaluated`, `total`): from a job store file
/// (`store=`) or a running coordinator (`coordinator=`, its ListJobs; the token from
/// `token_file` or `GRASP_TOKEN`). `state` is `"running"`, `"done"`, `"failed"` or `"cancelled"`;
/// `part_hash` a hex prefix; `since_ms` and `until_ms` bound the submission time.
#[pyfunction]
#[pyo3(signature = (*, store=None, coordinator=None, token_file=None, state=None, part_hash=None, since_ms=None, until_ms=None, limit=100))]
#[allow(clippy::too_many_arguments)]
pub fn jobs<'py>(
    py: Python<'py>,
    store: Option<PathBuf>,
    coordinator: Option<String>,
    token_file: Option<PathBuf>,
    state: Option<String>,
    part_hash: Option<String>,
    since_ms: Option<i64>,
    until_ms: Option<i64>,
    limit: usize,
) -> PyResult<Vec<Bound<'py, PyDict>>> {
    let state = state
        .as_deref()
        .map(|s| {
            StoredState::parse(s).ok_or_else(|| {
                invalid_parameter(format!(
                    "invalid state = {s:?}: running, done, failed or cancelled"
                ))
            })
        })
        .transpose()?;
    if let Some(hash) = &part_hash
        && (hash.len() > 64 || !hash.bytes().all(|b| b.is_ascii_hexdigit()))
    {
        return Err(invalid_parameter(format!(
            "invalid part_hash = {hash:?}: a prefix of a part hash, in hex"
        )));
    }
    if !(1..=grasp_coordinator::store::MAX_LISTED_JOBS).contains(&limit) {
        return Err(invalid_parameter(format!(
            "invalid limit = {limit}: from 1 to {}",
            grasp_coordinator::store::MAX_LISTED_JOBS
        )));
    }
    let filter = JobFilter {
        state,
        part_hash: part_hash.filter(|h| !h.is_empty()),
        since_ms,
        until_ms,
        limit: Some(limit),
    };
    match source(store, coordinator, token_file)? {
        Source::Store(store) => {
            let listed = py
                .detach(|| store.list(&filter))
                .map_err(|e| ClusterError::new_err(e.to_string()))?;
            listed.iter().map(|job| summary_dict(py, job)).collect()
        }
        Source::Coordinator { url, token } => {
            let request = v2::ListJobsRequest {
                state: filter
                    .state
                    .map_or(v2::JobState::Unspecified, StoredState::to_wire)
                    as i32,
                part_hash: filter.part_hash.clone().unwrap_or_default(),
                submitted_after_ms: since_ms,
                submitted_before_ms: until_ms,
                limit: limit as u32,
            };
            let listed = py.detach(|| {
                on_coordinator(&url, token.as_deref(), async |c| c.list(request).await)
            })?;
            listed
                .iter()
                .map(|job| {
                    let summary = JobSummary::from_wire(job).ok_or_else(|| {
                        ClusterError::new_err(format!(
                            "the coordinator listed job {} with an unknown kind or state",
                            job.job_id
                        ))
                    })?;
                    summary_dict(py, &summary)
                })
                .collect()
        }
    }
}

/// One job as a dict: `job_id`, `state`, and `result_json` (a plan's result.json or a
/// simulation's simulation.json text, when done) and `error` (why not, when failed or
/// cancelled); from a store file the summary's fields too.
#[pyfunction]
#[pyo3(signature = (job_id, *, store=None, coordinator=None, token_file=None))]
pub fn job<'py>(
    py: Python<'py>,
    job_id: String,
    store: Option<PathBuf>,
    coordinator: Option<String>,
    token_file: Option<PathBuf>,
) -> PyResult<Bound<'py, PyDict>> {
    let (dict, result, error) = match source(store, coordinator, token_file)? {
        Source::Store(store) => {
            let record = py
                .detach(|| store.job(&job_id))
                .map_err(|e| ClusterError::new_err(e.to_string()))?
                .ok_or_else(|| invalid_parameter(format!("no job {job_id:?} in the store")))?;
            let stored =
                |e: grasp_coordinator::store::StoreError| ClusterError::new_err(e.to_string());
            let result = record.stored_result().map_err(stored)?;
            let error = record.stored_error().map_err(stored)?.map(|e| e.message);
            (summary_dict(py, &record.summary)?, result, error)
        }
        Source::Coordinator { url, token } => {
            let id = job_id.clone();
            let answer =
                py.detach(|| on_coordinator(&url, token.as_deref(), async |c| c.get(&id).await))?;
            let dict = PyDict::new(py);
            dict.set_item("job_id", &answer.job_id)?;
            let state = StoredState::from_wire(answer.state).map_or("unknown", StoredState::name);
            dict.set_item("state", state)?;
            let result = match answer.result {
                Some(v2::job::Result::Plan(plan)) => Some(StoredResult::Plan {
                    result: Box::new(plan),
                    matrix: None,
                }),
                Some(v2::job::Result::Simulation(s)) => Some(StoredResult::Simulation(Box::new(s))),
                None => None,
            };
            (dict, result, answer.error.map(|e| e.message))
        }
    };
    let text = match result {
        Some(StoredResult::Plan { result, .. }) => result.result_json,
        Some(StoredResult::Simulation(result)) => Some(result.simulation_json),
        None => None,
    };
    dict.set_item("result_json", text)?;
    dict.set_item("error", error)?;
    Ok(dict)
}

/// Follow a job on a coordinator by its id to its end (WatchJob; the job another call
/// submitted, or one whose connection was lost), trying a coordinator that goes away again
/// for `reconnect_for` seconds (default 60); returns the dict `job` gives. `progress(evaluated,
/// total)` is called as it runs. The GIL is released while it waits.
#[pyfunction]
#[pyo3(signature = (job_id, *, coordinator, token_file=None, reconnect_for=None, progress=None))]
pub fn follow<'py>(
    py: Python<'py>,
    job_id: String,
    coordinator: String,
    token_file: Option<PathBuf>,
    reconnect_for: Option<f64>,
    progress: Option<Py<PyAny>>,
) -> PyResult<Bound<'py, PyDict>> {
    let reconnect_for = super::reconnect_for(reconnect_for)?;
    let Source::Coordinator { url, token } = source(None, Some(coordinator), token_file)? else {
        return Err(invalid_parameter("follow needs a coordinator"));
    };
    let interruption = crate::run::Interruption::new();
    let callback = crate::run::ProgressCallback::new(progress, &interruption);
    let report = |p: grasp_core::plan::Progress| callback.call(p);
    let following = grasp_coordinator::client::Following {
        url: &url,
        token: token.as_deref(),
        tls: None,
        reconnect_for,
        stop: interruption.stop(),
    };
    let followed = interruption.run(py, || {
        grasp_coordinator::client::watch_and_follow(following, &job_id, &report)
    });
    // Stopping a follower cancels the job it follows, as for a plan.
    if let Some(error) = interruption.raised("following the job") {
        return Err(error);
    }
    if followed.is_ok() {
        callback.complete(py)?;
    }
    let dict = PyDict::new(py);
    dict.set_item("job_id", &job_id)?;
    match followed {
        Ok(followed) => {
            let text = match followed.ended {
                grasp_coordinator::client::Ended::Plan { result, .. } => result.result_json,
                grasp_coordinator::client::Ended::Simulation(result) => {
                    Some(result.simulation_json)
                }
            };
            dict.set_item("state", "done")?;
            dict.set_item("result_json", text)?;
            dict.set_item("error", None::<String>)?;
        }
        Err(grasp_coordinator::client::ClientError::JobFailed { error, .. }) => {
            let cancelled = error.code == v2::ErrorCode::Cancelled as i32;
            dict.set_item("state", if cancelled { "cancelled" } else { "failed" })?;
            dict.set_item("result_json", None::<String>)?;
            dict.set_item("error", error.message)?;
        }
        Err(other) => return Err(ClusterError::new_err(super::anyhow_chain(&other))),
    }
    Ok(dict)
}
