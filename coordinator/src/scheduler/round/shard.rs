//! The pieces of a round's state: a shard's state, its running copies, and the tickets and
//! assignments the dispatch loops hold.

use std::time::{Duration, Instant};

use tokio_util::sync::CancellationToken;

use super::{FailureOn, WorkerId};

/// One copy of one shard handed to one worker: what [`RoundState::complete`],
/// [`RoundState::fail`] and [`RoundState::forget`] are told about.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Ticket {
    pub shard: usize,
    pub worker: WorkerId,
    pub(super) copy: u64,
}

/// Work handed to a worker.
#[derive(Debug, Clone)]
pub struct Assignment {
    pub ticket: Ticket,
    pub first: u64,
    pub end: u64,
    /// Which attempt at the shard this is, from 1 (failed attempts before it, plus one).
    pub attempt: u32,
    /// A second copy of a shard still running elsewhere (a backup or a straggler's copy).
    pub backup: bool,
    /// Cancelled when another copy wins or the round ends without this one.
    pub cancel: CancellationToken,
}

/// One copy of a running shard: who runs it, since when, and how to call it off.
#[derive(Debug)]
pub(super) struct RunningCopy {
    pub(super) copy: u64,
    pub(super) worker: WorkerId,
    pub(super) started: Instant,
    pub(super) cancel: CancellationToken,
}

/// One issued shard's state (the diagram in the module doc); a shard never issued has none,
/// and a folded one has left the map.
#[derive(Debug)]
pub(super) enum Shard<A> {
    Queued {
        attempts: u32,
        last_failed_on: Option<WorkerId>,
    },
    Running {
        attempts: u32,
        copies: Vec<RunningCopy>,
    },
    /// Finished, waiting for the shards before it (synchronous and backup rounds).
    Done {
        result: A,
    },
    Failed {
        error: FailureOn,
    },
}

/// A shard that finished and can be folded now, in the order given.
#[derive(Debug)]
pub struct Foldable<A> {
    pub result: A,
    /// How long its winning copy took (for the asynchronous runtime/success correlation).
    pub elapsed: Duration,
}
