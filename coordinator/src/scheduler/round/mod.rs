//! One round's shards as a state machine, with no network and no clock of its own: the
//! dispatch loops ask it for work ([`RoundState::take`]) and tell it what happened
//! ([`RoundState::complete`], [`RoundState::fail`], [`RoundState::forget`]).
//!
//! A round covers perturbation indices `[first, end)`, cut into shards of `shard_size`. Shards
//! are created lazily, when a worker takes them, and leave the state as soon as they are
//! folded, so memory grows with the shards in flight, never with N:
//!
//! ```text
//!              take                    complete (first copy)
//!   (fresh) ────────► Running ──────────────────────────────► Done ──prefix folded──► (gone)
//!                      │  ▲  take: a backup copy
//!                      │  └──────┘ (backup mode, nothing else to do)
//!                fail  │  ▲
//!     (last copy,      ▼  │ take (another worker, unless it is the only one)
//!      counted)     Queued ──attempts exhausted──► Failed
//! ```
//!
//! - A busy worker (RESOURCE_EXHAUSTED) is back-pressure, not a failure: the shard goes back to
//!   the front of the queue without using an attempt.
//! - Synchronous and backup rounds fold the longest finished prefix of shards in index order
//!   the moment it grows, and hand out fresh shards only within a window past the first
//!   unfolded one, so a straggler holds back at most a window of finished answers.
//! - Asynchronous rounds fold every shard as it finishes, until the first K have; the round
//!   records which index ranges it used, in the order they finished.
//! - Synchronous rounds copy a straggler (a shard running [`STRAGGLER_FACTOR`] times the
//!   round's median, at least [`STRAGGLER_FLOOR`]) to a worker with nothing else to do, as
//!   backup rounds copy any last running shard: the first answer wins.

use std::collections::{BTreeMap, VecDeque};
use std::time::{Duration, Instant};

use tokio_util::sync::CancellationToken;

use super::Reduction;

mod failure;
mod shard;

pub use failure::{FailureOn, ShardFailure};
pub use shard::{Assignment, Foldable, Ticket};
use shard::{RunningCopy, Shard};

/// A worker's number within one round.
pub type WorkerId = usize;

/// A synchronous round's shard running this many times the round's median shard time (and at
/// least [`STRAGGLER_FLOOR`]) is a straggler: an idle worker runs a copy of it (the answer is
/// exact either way; the first one wins). A stopped or cut-off worker so costs seconds, not
/// its shards' deadlines.
pub const STRAGGLER_FACTOR: u32 = 4;
pub const STRAGGLER_FLOOR: Duration = Duration::from_secs(2);
/// Answered shards the median is taken over.
const STRAGGLER_SAMPLES: usize = 64;

/// What [`RoundState::take`] has for a worker.
#[derive(Debug)]
pub enum Take {
    Work(Assignment),
    /// Nothing now; something may come back (a failed shard, the window moving).
    Wait,
    /// The round is over for everyone.
    Exit,
}

#[derive(Debug, Clone, Copy, Default)]
struct WorkerSlot {
    /// Has answered a shard this round: only such workers get backup copies (one that has not
    /// answered yet may be the straggler itself, still starting up).
    answered: bool,
    live: bool,
}

/// How a round is cut and how far it may run ahead.
#[derive(Debug, Clone, Copy)]
pub struct RoundConfig {
    pub shard_size: u64,
    pub reduction: Reduction,
    /// Attempts per shard (failures that count) before the round fails.
    pub max_attempts: u32,
    /// Shards that may be issued past the first unfolded one (synchronous and backup rounds):
    /// the bound on finished answers held while a straggler runs.
    pub window: usize,
}

/// What [`RoundState::complete`] made of an answer.
#[derive(Debug)]
pub enum Completion<A> {
    /// The first answer for its shard: fold these (possibly none yet, if earlier shards are
    /// still out), in order.
    Accepted(Vec<Foldable<A>>),
    /// Another copy answered first, or the round no longer needs it.
    Late,
}

/// The state of one round.
#[derive(Debug)]
pub struct RoundState<A> {
    first: u64,
    end: u64,
    count: usize,
    config: RoundConfig,
    /// Shards `[fresh, count)` have never been issued.
    fresh: usize,
    /// Issued shards that are not folded yet (or, async, not finished yet).
    shards: BTreeMap<usize, Shard<A>>,
    /// Queued shards, in the order they should be retried.
    queue: VecDeque<usize>,
    /// Synchronous/backup: shards below this are folded.
    folded: usize,
    completed: usize,
    target: usize,
    failed: usize,
    last_failure: Option<FailureOn>,
    abandoned: Option<String>,
    workers: Vec<WorkerSlot>,
    next_copy: u64,
    backups: u64,
    /// How long the round's answered shards took (the latest [`STRAGGLER_SAMPLES`]): what a
    /// straggler is measured against.
    durations: VecDeque<Duration>,
    rows_completed: u64,
    /// Asynchronous: the index ranges used, in the order they finished.
    used: Vec<(u64, u64)>,
}

impl<A> RoundState<A> {
    pub fn new(first: u64, end: u64, config: RoundConfig) -> RoundState<A> {
        let shard_size = config.shard_size.max(1);
        let count = (end - first).div_ceil(shard_size) as usize;
        let target = match config.reduction {
            Reduction::Async { shards } => shards.clamp(1, count.max(1)),
            Reduction::Sync | Reduction::Backup => count,
        };
        RoundState {
            first,
            end,
            count,
            config: RoundConfig {
                shard_size,
                window: config.window.max(1),
                max_attempts: config.max_attempts.max(1),
                ..config
            },
            fresh: 0,
            shards: BTreeMap::new(),
            queue: VecDeque::new(),
            folded: 0,
            completed: 0,
            target,
            failed: 0,
            last_failure: None,
            abandoned: None,
            workers: Vec::new(),
            next_copy: 0,
            backups: 0,
            durations: VecDeque::new(),
            rows_completed: 0,
            used: Vec::new(),
        }
    }

    /// A round with nothing to do: the placeholder a job holds between rounds.
    pub fn empty() -> RoundState<A> {
        RoundState::new(
            0,
            0,
            RoundConfig {
                shard_size: 1,
                reduction: Reduction::Sync,
                max_attempts: 1,
                window: 1,
            },
        )
    }

    /// The index range of shard `i`.
    pub fn range(&self, i: usize) -> (u64, u64) {
        let first = self.first + i as u64 * self.config.shard_size;
        (first, (first + self.config.shard_size).min(self.end))
    }

    /// A worker joins the round.
    pub fn join(&mut self) -> WorkerId {
        self.workers.push(WorkerSlot {
            answered: false,
            live: true,
        });
        self.workers.len() - 1
    }

    /// A worker stopped answering (it will be health-checked until it is back).
    pub fn worker_down(&mut self, worker: WorkerId) {
        self.workers[worker].live = false;
    }

    /// A worker that was down is healthy again.
    pub fn worker_up(&mut self, worker: WorkerId) {
        self.workers[worker].live = true;
    }

    pub fn live_workers(&self) -> usize {
        self.workers.iter().filter(|w| w.live).count()
    }

    pub fn finished(&self) -> bool {
        self.completed >= self.target
    }

    /// Finished, or it can no longer finish.
    pub fn over(&self) -> bool {
        self.finished() || self.error().is_some()
    }

    /// Why the round cannot finish, if it cannot.
    pub fn error(&self) -> Option<String> {
        if self.finished() {
            return None;
        }
        if let Some(reason) = &self.abandoned {
            return Some(reason.clone());
        }
        // Sync and backup need every shard; async needs K of them. Name the first shard's
        // failure that made it so.
        (self.count - self.failed < self.target).then(|| {
            self.shards
                .values()
                .find_map(|shard| match shard {
                    Shard::Failed { error } => Some(error),
                    _ => None,
                })
                .or(self.last_failure.as_ref())
                .map_or_else(|| "shards failed".to_owned(), ToString::to_string)
        })
    }

    /// The index ranges the round still lacks, the first [`MissingShards::LISTED`] listed (a
    /// dead pool can leave thousands).
    pub fn missing(&self) -> MissingShards {
        let unfinished = self
            .shards
            .iter()
            .filter(|(_, s)| !matches!(s, Shard::Done { .. }))
            .map(|(&i, _)| i)
            .chain(self.fresh..self.count);
        let listed: Vec<(u64, u64)> = unfinished
            .take(MissingShards::LISTED)
            .map(|i| self.range(i))
            .collect();
        let total = (self.count - self.completed) as u64;
        MissingShards {
            unlisted: total.saturating_sub(listed.len() as u64),
            listed,
        }
    }

    /// Give up on the round: nothing can run it (every worker gone for too long).
    pub fn abandon(&mut self, reason: String) {
        self.abandoned = Some(reason);
        self.cancel_running();
    }

    /// Rows of the round's shards that have finished (for progress).
    pub fn rows_completed(&self) -> u64 {
        self.rows_completed
    }

    /// Shards not handed to any worker yet: never issued, or queued again.
    pub fn waiting(&self) -> u64 {
        (self.count - self.fresh) as u64 + self.queue.len() as u64
    }

    pub fn backups(&self) -> u64 {
        self.backups
    }

    /// Asynchronous rounds: the index ranges used, in the order they finished.
    pub fn used(&self) -> &[(u64, u64)] {
        &self.used
    }

    fn cancel_running(&self) {
        for shard in self.shards.values() {
            if let Shard::Running { copies, .. } = shard {
                for copy in copies {
                    copy.cancel.cancel();
                }
            }
        }
    }

    /// Work for `worker`: a queued shard it did not just fail (any queued shard if it is the
    /// only live worker), else a fresh shard within the window, else (backup mode, once it has
    /// answered) a second copy of the longest-running shard.
    pub fn take(&mut self, worker: WorkerId, now: Instant) -> Take {
        if self.over() {
            return Take::Exit;
        }
        let only_worker = self.live_workers() <= 1;
        let queued = self.queue.iter().position(|i| match self.shards.get(i) {
            Some(Shard::Queued { last_failed_on, .. }) => {
                *last_failed_on != Some(worker) || only_worker
            }
            _ => false,
        });
        if let Some(position) = queued
            && let Some(index) = self.queue.remove(position)
        {
            let attempts = match self.shards.get(&index) {
                Some(Shard::Queued { attempts, .. }) => *attempts,
                _ => 0,
            };
            return Take::Work(self.start(index, worker, attempts, now));
        }
        let window_open = match self.config.reduction {
            Reduction::Async { .. } => true,
            Reduction::Sync | Reduction::Backup => self.fresh < self.folded + self.config.window,
        };
        if self.fresh < self.count && window_open {
            let index = self.fresh;
            self.fresh += 1;
            return Take::Work(self.start(index, worker, 0, now));
        }
        if self.queue.is_empty() && self.workers[worker].answered {
            let candidate = match self.config.reduction {
                Reduction::Backup => self.backup_candidate(worker, None),
                Reduction::Sync => self.backup_candidate(worker, Some((self.straggling(), now))),
                Reduction::Async { .. } => None,
            };
            if let Some(index) = candidate {
                self.backups += 1;
                let mut copy = self.add_copy(index, worker, now);
                copy.backup = true;
                return Take::Work(copy);
            }
        }
        Take::Wait
    }

    /// How long a shard of this round runs before it counts as a straggler.
    fn straggling(&self) -> Duration {
        let mut sorted: Vec<Duration> = self.durations.iter().copied().collect();
        sorted.sort();
        let median = sorted.get(sorted.len() / 2).copied().unwrap_or_default();
        (median * STRAGGLER_FACTOR).max(STRAGGLER_FLOOR)
    }

    /// The shard running longest with a single copy, on another worker (with `straggling`,
    /// only one running longer than that at `now`).
    fn backup_candidate(
        &self,
        worker: WorkerId,
        straggling: Option<(Duration, Instant)>,
    ) -> Option<usize> {
        self.shards
            .iter()
            .filter_map(|(&i, shard)| match shard {
                Shard::Running { copies, .. }
                    if copies.len() == 1 && copies[0].worker != worker =>
                {
                    Some((copies[0].started, i))
                }
                _ => None,
            })
            .min()
            .filter(|(started, _)| {
                straggling
                    .is_none_or(|(limit, now)| now.saturating_duration_since(*started) > limit)
            })
            .map(|(_, i)| i)
    }

    fn start(&mut self, index: usize, worker: WorkerId, attempts: u32, now: Instant) -> Assignment {
        self.shards.insert(
            index,
            Shard::Running {
                attempts,
                copies: Vec::new(),
            },
        );
        self.add_copy(index, worker, now)
    }

    fn add_copy(&mut self, index: usize, worker: WorkerId, now: Instant) -> Assignment {
        let copy = self.next_copy;
        self.next_copy += 1;
        let cancel = CancellationToken::new();
        let mut attempt = 1;
        if let Some(Shard::Running { copies, attempts }) = self.shards.get_mut(&index) {
            attempt = *attempts + 1;
            copies.push(RunningCopy {
                copy,
                worker,
                started: now,
                cancel: cancel.clone(),
            });
        }
        let (first, end) = self.range(index);
        Assignment {
            ticket: Ticket {
                shard: index,
                worker,
                copy,
            },
            first,
            end,
            attempt,
            backup: false,
            cancel,
        }
    }

    /// Take `ticket`'s copy off its shard; `Some(attempts)` if it was running and no other copy
    /// of it runs now.
    fn remove_copy(&mut self, ticket: Ticket) -> Option<Option<u32>> {
        let Some(Shard::Running { attempts, copies }) = self.shards.get_mut(&ticket.shard) else {
            return None;
        };
        let position = copies.iter().position(|c| c.copy == ticket.copy)?;
        copies.remove(position);
        Some(copies.is_empty().then_some(*attempts))
    }

    /// A valid answer for `ticket` (the caller has checked it against the shard's range).
    pub fn complete(&mut self, ticket: Ticket, result: A, elapsed: Duration) -> Completion<A> {
        if self.finished() || self.abandoned.is_some() {
            return Completion::Late;
        }
        let Some(Shard::Running { copies, .. }) = self.shards.get(&ticket.shard) else {
            return Completion::Late;
        };
        if !copies.iter().any(|c| c.copy == ticket.copy) {
            return Completion::Late;
        }
        // The first answer wins; cancel the other copies.
        for copy in copies {
            if copy.copy != ticket.copy {
                copy.cancel.cancel();
            }
        }
        self.workers[ticket.worker].answered = true;
        self.completed += 1;
        if self.durations.len() == STRAGGLER_SAMPLES {
            self.durations.pop_front();
        }
        self.durations.push_back(elapsed);
        let (first, end) = self.range(ticket.shard);
        self.rows_completed += end - first;
        let foldable = match self.config.reduction {
            Reduction::Async { .. } => {
                self.shards.remove(&ticket.shard);
                self.used.push((first, end));
                if self.finished() {
                    self.cancel_running();
                }
                vec![Foldable { result, elapsed }]
            }
            Reduction::Sync | Reduction::Backup => {
                self.shards.insert(ticket.shard, Shard::Done { result });
                self.fold_prefix()
            }
        };
        Completion::Accepted(foldable)
    }

    /// The finished shards that now continue the folded prefix, removed from the state.
    fn fold_prefix(&mut self) -> Vec<Foldable<A>> {
        let mut ready = Vec::new();
        while let Some(Shard::Done { .. }) = self.shards.get(&self.folded) {
            if let Some(Shard::Done { result }) = self.shards.remove(&self.folded) {
                ready.push(Foldable {
                    result,
                    elapsed: Duration::ZERO,
                });
            }
            self.folded += 1;
        }
        ready
    }

    /// `ticket`'s copy failed on the worker named `worker_name`. Once no copy of the shard
    /// runs, it is queued again: at the front, using no attempt, for back-pressure; at the back,
    /// using an attempt, otherwise; failed for good when its attempts are used up.
    pub fn fail(&mut self, ticket: Ticket, worker_name: &str, failure: ShardFailure) {
        let Some(last_copy) = self.remove_copy(ticket) else {
            return;
        };
        let Some(attempts) = last_copy else {
            // Another copy still runs; it decides.
            return;
        };
        if failure.is_back_pressure() {
            self.requeue_first(ticket.shard, attempts);
            return;
        }
        let attempts = attempts + 1;
        let error = FailureOn {
            worker: worker_name.to_owned(),
            failure,
        };
        self.last_failure = Some(error.clone());
        if attempts >= self.config.max_attempts {
            self.failed += 1;
            self.shards.insert(ticket.shard, Shard::Failed { error });
            if self.over() {
                self.cancel_running();
            }
        } else {
            self.shards.insert(
                ticket.shard,
                Shard::Queued {
                    attempts,
                    last_failed_on: Some(ticket.worker),
                },
            );
            self.queue.push_back(ticket.shard);
        }
    }

    /// `ticket`'s copy was cancelled here (another copy won, or the round ended): no attempt
    /// is used; a shard left with no copy and no answer is queued again.
    pub fn forget(&mut self, ticket: Ticket) {
        if let Some(Some(attempts)) = self.remove_copy(ticket) {
            self.requeue_first(ticket.shard, attempts);
        }
    }

    /// Queue `shard` again at the front, for anyone, with the attempts it has used.
    fn requeue_first(&mut self, shard: usize, attempts: u32) {
        self.shards.insert(
            shard,
            Shard::Queued {
                attempts,
                last_failed_on: None,
            },
        );
        self.queue.push_front(shard);
    }

    /// The shard's failure for good, if it failed for good (tests and messages).
    #[cfg(test)]
    fn failure_of(&self, shard: usize) -> Option<&FailureOn> {
        match self.shards.get(&shard) {
            Some(Shard::Failed { error }) => Some(error),
            _ => None,
        }
    }

    /// Shards held in the state now (issued, not yet folded).
    #[cfg(test)]
    fn held(&self) -> usize {
        self.shards.len()
    }
}

#[cfg(test)]
mod tests;

/// The shards a failed round lacks: the first few index ranges and how many more.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct MissingShards {
    pub listed: Vec<(u64, u64)>,
    pub unlisted: u64,
}

impl MissingShards {
    /// Ranges listed (for a client to retry or inspect); the rest are counted.
    pub const LISTED: usize = 100;
}

impl std::fmt::Display for MissingShards {
    /// The first few named, for a message a person reads.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        const NAMED: usize = 6;
        let named: Vec<String> = self
            .listed
            .iter()
            .take(NAMED)
            .map(|(first, end)| format!("[{first}, {end})"))
            .collect();
        write!(f, "{}", named.join(", "))?;
        let more = self.unlisted + (self.listed.len() - named.len()) as u64;
        if more > 0 {
            write!(f, " and {more} more")?;
        }
        Ok(())
    }
}
