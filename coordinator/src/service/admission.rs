//! Admission: what a job needs (memory, result size) and whether the coordinator can take
//! it now, and the table of jobs that holds it.

use std::collections::HashMap;
use std::time::Instant;

use tokio::sync::watch;
use tonic::Status;

use super::JobState;

pub(super) const KEEP_FINISHED_JOBS: usize = 256;

/// Bytes of `result.json` and of the whisker diagram per candidate grasp, generously (measured:
/// about 820 and 330), plus a fixed part: what the result estimate adds to the matrix.
pub(super) const RESULT_BYTES_PER_GRASP: u64 = 1_600;
pub(super) const RESULT_BYTES_FIXED: u64 = 256 * 1024;

/// What the coordinator admits.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ServiceLimits {
    /// Jobs running at once; more are refused with RESOURCE_EXHAUSTED.
    pub max_jobs: usize,
    /// The memory estimate one job may have (its success matrix, its result, the answers it
    /// may hold while a straggler runs); more is refused with INVALID_ARGUMENT.
    pub max_job_bytes: u64,
    /// The memory estimates of every running job and every kept result together; a job that
    /// does not fit is refused with RESOURCE_EXHAUSTED (after dropping old finished results).
    pub max_total_bytes: u64,
}

impl Default for ServiceLimits {
    fn default() -> Self {
        ServiceLimits {
            max_jobs: 64,
            max_job_bytes: 1 << 30,
            max_total_bytes: 4 << 30,
        }
    }
}

#[derive(Debug)]
pub(super) struct Job {
    pub(super) view: watch::Sender<JobState>,
    pub(super) abort: Option<tokio::task::AbortHandle>,
    pub(super) ended: Option<Instant>,
    /// The admitted memory estimate, held until the job is dropped (a finished job's result
    /// stays in memory for GetJob).
    pub(super) bytes: u64,
    /// The client's request id and the request it came with, for retried submits.
    pub(super) request: Option<RequestKey>,
    /// The result-cache key: a submission of the same job follows this one.
    pub(super) cache_key: String,
}

/// The most bytes a client's request id may have.
pub const MAX_REQUEST_ID_BYTES: usize = 128;

/// A submit's client-chosen id and the request it named (encoded without the id): a retry
/// repeats both, a mistake repeats only the id.
#[derive(Debug, Clone, PartialEq, Eq)]
pub(crate) struct RequestKey {
    pub id: String,
    pub request: Vec<u8>,
}

impl RequestKey {
    /// The key of a request with this id, or none for an empty id; a too long id is refused.
    pub(crate) fn new(id: &str, request: Vec<u8>) -> Result<Option<RequestKey>, tonic::Status> {
        if id.is_empty() {
            return Ok(None);
        }
        if id.len() > MAX_REQUEST_ID_BYTES {
            return Err(tonic::Status::invalid_argument(format!(
                "request_id is {} bytes, more than the limit of {MAX_REQUEST_ID_BYTES}",
                id.len()
            )));
        }
        Ok(Some(RequestKey {
            id: id.to_owned(),
            request,
        }))
    }
}

#[derive(Debug, Default)]
pub(super) struct JobTable {
    pub(super) jobs: HashMap<String, Job>,
    pub(super) held_bytes: u64,
}

impl JobTable {
    /// The kept job a request id started: its id and view; ALREADY_EXISTS when the id came
    /// with another request.
    pub(super) fn retried(
        &self,
        key: &RequestKey,
    ) -> Result<Option<(String, watch::Receiver<JobState>)>, tonic::Status> {
        let Some((job_id, job)) = self
            .jobs
            .iter()
            .find(|(_, job)| job.request.as_ref().is_some_and(|r| r.id == key.id))
        else {
            return Ok(None);
        };
        if job
            .request
            .as_ref()
            .is_some_and(|r| r.request != key.request)
        {
            return Err(tonic::Status::already_exists(format!(
                "request_id {:?} started job {job_id} with another request",
                key.id
            )));
        }
        Ok(Some((job_id.clone(), job.view.subscribe())))
    }

    /// A job with this cache key that runs or has finished (not one that failed): the same
    /// job submitted again follows it.
    pub(super) fn same_job(&self, cache_key: &str) -> Option<(String, watch::Receiver<JobState>)> {
        self.jobs.iter().find_map(|(id, job)| {
            let state = job.view.borrow();
            let usable =
                job.cache_key == cache_key && (!state.is_over() || state.result().is_some());
            drop(state);
            usable.then(|| (id.clone(), job.view.subscribe()))
        })
    }

    pub(super) fn running(&self) -> usize {
        self.jobs.values().filter(|j| j.ended.is_none()).count()
    }

    pub(super) fn remove(&mut self, id: &str) {
        if let Some(job) = self.jobs.remove(id) {
            self.held_bytes -= job.bytes;
        }
    }

    /// Finished jobs, oldest first.
    pub(super) fn finished_oldest_first(&self) -> Vec<String> {
        let mut finished: Vec<(Instant, &String)> = self
            .jobs
            .iter()
            .filter_map(|(id, job)| job.ended.map(|t| (t, id)))
            .collect();
        finished.sort();
        finished.into_iter().map(|(_, id)| id.clone()).collect()
    }

    /// Forget the oldest finished jobs beyond the limit.
    pub(super) fn prune(&mut self) {
        let finished = self.finished_oldest_first();
        let excess = finished.len().saturating_sub(KEEP_FINISHED_JOBS);
        for id in &finished[..excess] {
            self.remove(id);
        }
    }

    /// Admit a job of `bytes` under `limits`, dropping old finished results to make room.
    pub(super) fn admit(&mut self, bytes: u64, limits: &ServiceLimits) -> Result<(), Status> {
        if self.running() >= limits.max_jobs {
            return Err(Status::resource_exhausted(format!(
                "the coordinator already runs its maximum of {} jobs (--max-jobs); try again later",
                limits.max_jobs
            )));
        }
        for id in self.finished_oldest_first() {
            if self.held_bytes + bytes <= limits.max_total_bytes {
                break;
            }
            self.remove(&id);
        }
        if self.held_bytes + bytes > limits.max_total_bytes {
            return Err(Status::resource_exhausted(format!(
                "the job needs about {} and the running jobs hold {} of the coordinator's {} (--max-memory); try again later",
                size(bytes),
                size(self.held_bytes),
                size(limits.max_total_bytes)
            )));
        }
        self.held_bytes += bytes;
        Ok(())
    }
}

/// A size for a message a person reads: whole MiB, or KiB below one MiB (rounded up, so a
/// limit is never shown smaller than what it refused).
pub(super) fn size(bytes: u64) -> String {
    const KIB: u64 = 1024;
    const MIB: u64 = 1024 * KIB;
    if bytes >= MIB {
        format!("{} MiB", bytes.div_ceil(MIB))
    } else {
        format!("{} KiB", bytes.div_ceil(KIB))
    }
}
