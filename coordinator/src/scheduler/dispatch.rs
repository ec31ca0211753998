//! One worker's share of one round: wait for a slot on the worker, take a shard from the round
//! state, call the worker, tell the state what happened, fold what became foldable. A worker
//! that fails several shards in a row is health-checked with back-off until it serves again,
//! then takes work again in the same round.

use std::sync::{Arc, Mutex, MutexGuard};
use std::time::{Duration, Instant};

use tokio::sync::{Notify, OwnedSemaphorePermit, watch};
use tokio_util::sync::CancellationToken;

use super::WorkerReport;
use super::pool::PooledWorker;
use super::round::{Assignment, Completion, Foldable, RoundState, ShardFailure, Take, WorkerId};
use super::work::ShardWork;
use grasp_core::plan::Reduction;

/// A job's state across its rounds: what its answers fold into, and the round being run.
#[derive(Debug)]
pub struct JobRun<W: ShardWork> {
    pub fold: W::Fold,
    pub round: RoundState<W::Answer>,
    pub reduction: Reduction,
    /// Rows of earlier rounds (for progress).
    pub rows_before: u64,
    /// A finished shard the job refused (a bug, never a worker's fault: answers are checked
    /// before they count).
    pub fold_error: Option<String>,
}

impl<W: ShardWork> JobRun<W> {
    pub fn new(fold: W::Fold, reduction: Reduction) -> JobRun<W> {
        JobRun {
            fold,
            // Replaced by each round the job runs.
            round: RoundState::empty(),
            reduction,
            rows_before: 0,
            fold_error: None,
        }
    }

    fn fold(&mut self, work: &W, ready: Vec<Foldable<W::Answer>>) {
        for shard in ready {
            if let Err(error) = work.fold(&mut self.fold, shard, self.reduction) {
                self.round
                    .abandon(format!("internal error folding a shard: {error}"));
                self.fold_error.get_or_insert(error);
            }
        }
    }
}

/// What every dispatch loop of one round shares.
pub struct RoundShared<W: ShardWork> {
    /// How a shard is asked of a worker and folded.
    pub work: W,
    pub job: Arc<Mutex<JobRun<W>>>,
    pub shard_deadline: Duration,
    pub max_consecutive_failures: u32,
    /// Wakes waiting loops when work may have appeared (a shard requeued, the window moved).
    pub changed: Notify,
    /// Cancelled once the round is over: loops waiting for a slot or for health stop.
    pub ended: CancellationToken,
    /// Rows finished so far in the job, for progress.
    pub progress: watch::Sender<u64>,
}

impl<W: ShardWork> RoundShared<W> {
    pub fn lock(&self) -> MutexGuard<'_, JobRun<W>> {
        // A panic while holding the lock leaves the state consistent between statements; the
        // round then fails cleanly if work is missing.
        self.job
            .lock()
            .unwrap_or_else(|poisoned| poisoned.into_inner())
    }

    /// After a transition: wake waiting loops, publish progress, end the round if it is over.
    fn changed_state(&self, job: &JobRun<W>) {
        self.progress
            .send_replace(job.rows_before + job.round.rows_completed());
        if job.round.over() {
            self.ended.cancel();
        }
        self.changed.notify_waiters();
    }

    /// Wait until `worker` is healthy, checking with back-off; `false` if the round ended first.
    async fn until_healthy(&self, worker: &PooledWorker) -> bool {
        let mut pause = Duration::from_millis(100);
        loop {
            if self.ended.is_cancelled() {
                return false;
            }
            if worker.check_health().await.is_ok() {
                return !self.ended.is_cancelled();
            }
            tokio::select! {
                _ = tokio::time::sleep(pause) => {}
                _ = self.ended.cancelled() => return false,
            }
            pause = (pause * 2).min(Duration::from_secs(2));
        }
    }
}

/// Pause after a busy answer before asking the same worker again.
const BUSY_PAUSE: Duration = Duration::from_millis(25);

/// Run `worker`'s share of the round until the round is over. `joined` is the worker's id if
/// it was healthy when the round began; otherwise it joins once its health check passes (and
/// reports nothing if the round ends first).
pub async fn dispatch<W: ShardWork>(
    round: Arc<RoundShared<W>>,
    worker: Arc<PooledWorker>,
    joined: Option<WorkerId>,
) -> WorkerReport {
    let report = WorkerReport {
        address: worker.address.clone(),
        ..WorkerReport::default()
    };
    let id = match joined {
        Some(id) => id,
        None => {
            if !round.until_healthy(&worker).await {
                return report;
            }
            tracing::info!(address = %worker.address, "worker joined the round");
            round.lock().round.join()
        }
    };
    let mut loop_state = Dispatcher {
        round,
        worker,
        id,
        report,
        consecutive_failures: 0,
    };
    while let Some((permit, work)) = loop_state.next_work().await {
        let started = Instant::now();
        let answer = tokio::select! {
            answer = loop_state.round.work.call(
                &loop_state.worker,
                work.first,
                work.end,
                loop_state.round.shard_deadline,
            ) => Some(answer),
            _ = work.cancel.cancelled() => None,
        };
        drop(permit);
        match loop_state.record(&work, answer, started.elapsed()) {
            Next::Go => {}
            Next::Pause(pause) => {
                tokio::select! {
                    _ = tokio::time::sleep(pause) => {}
                    _ = loop_state.round.ended.cancelled() => {}
                }
            }
            Next::Down => {
                if !loop_state.recover().await {
                    break;
                }
            }
        }
    }
    loop_state.report
}

/// What a dispatch loop does after recording an answer.
enum Next {
    Go,
    Pause(Duration),
    /// The worker failed too often in a row: health-check it until it serves again.
    Down,
}

/// One worker's loop state within a round.
struct Dispatcher<W: ShardWork> {
    round: Arc<RoundShared<W>>,
    worker: Arc<PooledWorker>,
    id: WorkerId,
    report: WorkerReport,
    consecutive_failures: u32,
}

impl<W: ShardWork> Dispatcher<W> {
    /// A slot on the worker (shared first come, first served with every other job) and a shard
    /// to send with it; `None` when the round is over.
    async fn next_work(&self) -> Option<(OwnedSemaphorePermit, Assignment)> {
        let round = &self.round;
        loop {
            let permit = tokio::select! {
                permit = self.worker.slots.clone().acquire_owned() => permit.ok()?,
                _ = round.ended.cancelled() => return None,
            };
            let (take, changed) = {
                let mut job = round.lock();
                // Registered before deciding, so a change between the decision and the wait
                // is not missed.
                let changed = round.changed.notified();
                (job.round.take(self.id, Instant::now()), changed)
            };
            match take {
                Take::Exit => return None,
                Take::Work(work) => return Some((permit, work)),
                Take::Wait => {
                    drop(permit);
                    tokio::select! {
                        _ = changed => {}
                        _ = round.ended.cancelled() => return None,
                        // A safety net in case a wake-up is ever missed.
                        _ = tokio::time::sleep(Duration::from_millis(200)) => {}
                    }
                }
            }
        }
    }

    /// Tell the round what became of `work` (`None`: cancelled here) and fold what that made
    /// foldable.
    fn record(
        &mut self,
        work: &Assignment,
        answer: Option<Result<W::Answer, ShardFailure>>,
        elapsed: Duration,
    ) -> Next {
        let round = self.round.clone();
        let mut job = round.lock();
        let report = &mut self.report;
        let next = match answer {
            None => {
                job.round.forget(work.ticket);
                report.cancelled += 1;
                Next::Go
            }
            Some(Ok(result)) => {
                self.consecutive_failures = 0;
                match job.round.complete(work.ticket, result, elapsed) {
                    Completion::Accepted(ready) => {
                        report.shards += 1;
                        job.fold(&round.work, ready);
                    }
                    Completion::Late => report.cancelled += 1,
                }
                Next::Go
            }
            Some(Err(failure)) if failure.is_back_pressure() => {
                job.round.fail(work.ticket, &self.worker.address, failure);
                report.busy += 1;
                Next::Pause(BUSY_PAUSE)
            }
            Some(Err(failure)) => {
                tracing::warn!(address = %self.worker.address, %failure, first = work.first, "shard failed; retrying elsewhere");
                job.round.fail(work.ticket, &self.worker.address, failure);
                report.failures += 1;
                self.consecutive_failures += 1;
                if self.consecutive_failures >= round.max_consecutive_failures {
                    job.round.worker_down(self.id);
                    Next::Down
                } else {
                    Next::Pause(Duration::from_millis(
                        50 * u64::from(self.consecutive_failures),
                    ))
                }
            }
        };
        round.changed_state(&job);
        next
    }

    /// Health-check a failing worker until it serves again; `false` if the round ended first.
    async fn recover(&mut self) -> bool {
        let address = &self.worker.address;
        self.report.down += 1;
        tracing::warn!(%address, "worker failing: waiting until it is healthy again");
        if !self.round.until_healthy(&self.worker).await {
            self.report.gave_up = true;
            return false;
        }
        tracing::info!(%address, "worker healthy again: back in the round");
        self.round.lock().round.worker_up(self.id);
        self.consecutive_failures = 0;
        true
    }
}
