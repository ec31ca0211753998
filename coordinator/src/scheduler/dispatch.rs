//! One worker's share of one round: wait for a slot on the worker, take a shard from the round
//! state, call the worker, tell the state what happened, fold what became foldable. A worker
//! that fails several shards in a row is health-checked with back-off until it serves again,
//! then takes work again in the same round.

use std::sync::{Arc, Mutex, MutexGuard};
use std::time::{Duration, Instant};

use tokio::sync::{Notify, OwnedSemaphorePermit, watch};
use tokio::task::JoinSet;
use tokio_util::sync::CancellationToken;

use tracing::Instrument;

use super::WorkerReport;
use super::journal::ShardJournal;
use super::pool::PooledWorker;
use super::round::{
    Assignment, Completion, Foldable, RoundState, STRAGGLER_FLOOR, ShardFailure, Take, WorkerId,
};
use super::work::ShardCall;
use super::work::ShardWork;
use crate::metrics::{CoordinatorMetrics, QueueShare, ShardOutcome};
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
    /// Where finished shards are recorded before they count, and recorded ones come from.
    pub journal: Option<Arc<ShardJournal>>,
    /// The round being run, from 0 (the journal's name for it).
    pub round_number: u32,
    /// Shards taken from the journal instead of a worker.
    pub replayed: u64,
    /// A shard the store could not record: the job cannot go on without it.
    pub store_error: Option<String>,
}

impl<W: ShardWork> JobRun<W> {
    pub fn new(
        fold: W::Fold,
        reduction: Reduction,
        journal: Option<Arc<ShardJournal>>,
    ) -> JobRun<W> {
        JobRun {
            fold,
            // Replaced by each round the job runs.
            round: RoundState::empty(),
            reduction,
            rows_before: 0,
            fold_error: None,
            journal,
            round_number: 0,
            replayed: 0,
            store_error: None,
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
    /// The scheduler's drain: once begun, no more shards are taken.
    pub draining: super::Drain,
    pub metrics: Arc<CoordinatorMetrics>,
    /// The round's waiting shards in the queue depth.
    pub queue: QueueShare,
    /// The job's id, for the workers' logs and the shards' spans.
    pub job_id: Arc<str>,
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
        self.queue.set(job.round.waiting());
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
    // Answers being recorded; each counts itself once committed.
    let mut recording: JoinSet<Counted> = JoinSet::new();
    while let Some((permit, work)) = loop_state.next_work().await {
        let metrics = &loop_state.round.metrics;
        if work.backup {
            metrics.backup_copies.inc();
        } else if work.attempt > 1 {
            metrics.retries.inc();
        }
        let span = tracing::info_span!(
            "shard",
            job = %loop_state.round.job_id,
            shard = work.first,
            end = work.end,
            worker = %loop_state.worker.address,
            attempt = work.attempt,
            backup = work.backup,
        );
        let started = Instant::now();
        let journal = loop_state.journal();
        let replayed = journal
            .as_ref()
            .and_then(|(journal, round)| journal.replay(*round, work.first, work.end))
            .and_then(|bytes| {
                loop_state
                    .round
                    .work
                    .decode(&bytes, work.first, work.end)
                    .ok()
            });
        // Counted until the answer is recorded: a drain waits for it.
        let in_flight = InFlight::new(&loop_state.round.draining);
        let answer = match replayed {
            Some(answer) => Some(Ok(Source::Journal(answer))),
            None => {
                let call = ShardCall {
                    first: work.first,
                    end: work.end,
                    deadline: loop_state.round.shard_deadline,
                    job: &loop_state.round.job_id,
                    attempt: work.attempt,
                };
                tokio::select! {
                    answer = loop_state.round.work.call(&loop_state.worker, &call).instrument(span.clone()) => {
                        Some(answer.map(Source::Worker))
                    }
                    _ = work.cancel.cancelled() => None,
                }
            }
        };
        drop(permit);
        let answer = match (answer, journal) {
            // Recorded before it counts, without holding up the next call: the answer counts
            // (and folds) once its transaction has committed; one the store cannot keep never
            // counts, and the job fails.
            (Some(Ok(Source::Worker(answer))), Some((journal, round_number))) => {
                loop_state.consecutive_failures = 0;
                loop_state.worker.answered();
                let bytes = loop_state.round.work.encode(&answer);
                let shared = loop_state.round.clone();
                let elapsed = started.elapsed();
                recording.spawn(async move {
                    let _in_flight = in_flight;
                    match journal
                        .record(round_number, (work.first, work.end), bytes)
                        .await
                    {
                        Ok(()) => count(&shared, &work, answer, elapsed, true),
                        Err(error) => {
                            store_failed(&shared, error.to_string());
                            Counted::default()
                        }
                    }
                });
                while let Some(counted) = recording.try_join_next() {
                    loop_state.add(counted);
                }
                continue;
            }
            (answer, _) => answer,
        };
        let next = span.in_scope(|| loop_state.record(&work, answer, started.elapsed()));
        drop(in_flight);
        match next {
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
            Next::Probe => {
                if let Err(reason) = loop_state.worker.check_health().await {
                    tracing::warn!(address = %loop_state.worker.address, %reason, "a straggling worker does not answer its health check");
                    loop_state.round.lock().round.worker_down(loop_state.id);
                    if !loop_state.recover().await {
                        break;
                    }
                }
            }
        }
    }
    while let Some(counted) = recording.join_next().await {
        loop_state.add(counted);
    }
    loop_state.report
}

/// What counting one answer made of it, for the worker's report.
#[derive(Debug, Default, Clone, Copy)]
struct Counted {
    shards: u64,
    cancelled: u64,
}

/// Count an answer in the round: the first copy's is folded (with whatever it made
/// foldable), a later one is late; then wake the round.
fn count<W: ShardWork>(
    round: &RoundShared<W>,
    work: &Assignment,
    result: W::Answer,
    elapsed: Duration,
    from_worker: bool,
) -> Counted {
    let metrics = &round.metrics;
    if from_worker {
        metrics.shard_duration.observe(elapsed.as_secs_f64());
    }
    let mut job = round.lock();
    let counted = match job.round.complete(work.ticket, result, elapsed) {
        Completion::Accepted(ready) => {
            job.fold(&round.work, ready);
            if from_worker {
                metrics.shard(ShardOutcome::done);
                let cells = (work.end - work.first) * round.work.grasps() as u64;
                round.work.counted_in(metrics).inc_by(cells);
                Counted {
                    shards: 1,
                    cancelled: 0,
                }
            } else {
                metrics.shard(ShardOutcome::replayed);
                job.replayed += 1;
                Counted::default()
            }
        }
        Completion::Late => {
            metrics.shard(ShardOutcome::late);
            Counted {
                shards: 0,
                cancelled: 1,
            }
        }
    };
    round.changed_state(&job);
    counted
}

/// The store could not record a shard: the round ends, and the job fails saying why.
fn store_failed<W: ShardWork>(round: &RoundShared<W>, error: String) {
    tracing::error!(%error, "the job store cannot record a shard: the job fails");
    let mut job = round.lock();
    job.round.abandon(error.clone());
    job.store_error.get_or_insert(error);
    round.changed_state(&job);
}

/// A shard on a worker, counted while it is out (the drain waits for none to be).
struct InFlight(super::Drain);

impl InFlight {
    fn new(drain: &super::Drain) -> InFlight {
        drain
            .in_flight
            .fetch_add(1, std::sync::atomic::Ordering::SeqCst);
        InFlight(drain.clone())
    }
}

impl Drop for InFlight {
    fn drop(&mut self) {
        self.0
            .in_flight
            .fetch_sub(1, std::sync::atomic::Ordering::SeqCst);
        self.0.landed.notify_waiters();
    }
}

/// Where a shard's answer came from.
enum Source<A> {
    Worker(A),
    /// The job store, recorded before a restart.
    Journal(A),
}

/// What a dispatch loop does after recording an answer.
enum Next {
    Go,
    Pause(Duration),
    /// The worker failed too often in a row: health-check it until it serves again.
    Down,
    /// Check the worker's health once; if it fails, as `Down`.
    Probe,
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
            if round.draining.begun.is_cancelled() {
                // Draining: take nothing more; the job waits here, as it is, until the
                // coordinator exits (and the next one resumes it from the store).
                round.ended.cancelled().await;
                return None;
            }
            let permit = tokio::select! {
                permit = self.worker.slots.clone().acquire_owned() => permit.ok()?,
                _ = round.ended.cancelled() => return None,
                _ = round.draining.begun.cancelled() => continue,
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

    /// The job's journal and the round's number in it, if the job has one.
    fn journal(&self) -> Option<(Arc<ShardJournal>, u32)> {
        let job = self.round.lock();
        job.journal
            .clone()
            .map(|journal| (journal, job.round_number))
    }

    fn add(&mut self, counted: Result<Counted, tokio::task::JoinError>) {
        match counted {
            Ok(counted) => {
                self.report.shards += counted.shards;
                self.report.cancelled += counted.cancelled;
            }
            Err(error) => tracing::error!(%error, "recording a shard failed"),
        }
    }

    /// Tell the round what became of `work` (`None`: cancelled here) and fold what that made
    /// foldable.
    fn record(
        &mut self,
        work: &Assignment,
        answer: Option<Result<Source<W::Answer>, ShardFailure>>,
        elapsed: Duration,
    ) -> Next {
        let round = self.round.clone();
        let mut job = round.lock();
        let report = &mut self.report;
        let next = match answer {
            None => {
                round.metrics.shard(ShardOutcome::cancelled);
                job.round.forget(work.ticket);
                report.cancelled += 1;
                // A copy given up after a long time may have lost to a straggler's copy: is
                // this worker still there?
                if elapsed >= STRAGGLER_FLOOR {
                    Next::Probe
                } else {
                    Next::Go
                }
            }
            Some(Ok(source)) => {
                self.consecutive_failures = 0;
                self.worker.answered();
                let (result, from_worker) = match source {
                    Source::Worker(result) => (result, true),
                    Source::Journal(result) => (result, false),
                };
                drop(job);
                let counted = count(&round, work, result, elapsed, from_worker);
                self.report.shards += counted.shards;
                self.report.cancelled += counted.cancelled;
                return Next::Go;
            }
            Some(Err(failure)) if failure.is_back_pressure() => {
                round.metrics.shard(ShardOutcome::busy);
                job.round.fail(work.ticket, &self.worker.address, failure);
                report.busy += 1;
                Next::Pause(BUSY_PAUSE)
            }
            Some(Err(failure)) => {
                tracing::warn!(address = %self.worker.address, %failure, first = work.first, "shard failed; retrying elsewhere");
                round.metrics.shard(ShardOutcome::failed);
                if self.consecutive_failures + 1 >= round.max_consecutive_failures {
                    self.worker.failed(&failure.to_string());
                }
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
