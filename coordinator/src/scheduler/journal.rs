//! A job's shard journal: every finished shard's answer written to the job store before it
//! counts, and the answers a store already holds (from before a restart) handed back instead
//! of asking a worker again.
//!
//! Shards are named by (round, first index): a job's rounds and their cuts depend only on its
//! request and on the answers folded so far, so a resumed job asks for exactly the shards the
//! interrupted one did, and the recorded ones come back in place, bit for bit.

use std::collections::HashMap;
use std::sync::{Arc, Mutex};

use tokio::sync::{mpsc, oneshot};

use crate::store::{Store, StoreError, StoredShard};

/// The most shards one transaction records.
const MOST_PER_TRANSACTION: usize = 1024;

/// Writes finished shards to the store off the runtime's threads, many at a time: a dispatch
/// loop awaits its shard's commit without holding a runtime thread, and shards that finish
/// while a transaction commits share the next one (one commit for many, however many jobs and
/// workers).
#[derive(Debug)]
pub struct ShardWriter {
    sender: mpsc::UnboundedSender<Pending>,
}

#[derive(Debug)]
struct Pending {
    job_id: String,
    shard: StoredShard,
    committed: oneshot::Sender<Result<(), String>>,
}

impl ShardWriter {
    /// A writer on `store`, its task on the current runtime (it ends with the last journal).
    pub fn new(store: Arc<Store>) -> Arc<ShardWriter> {
        let (sender, mut receiver) = mpsc::unbounded_channel::<Pending>();
        tokio::spawn(async move {
            while let Some(first) = receiver.recv().await {
                let mut batch = vec![first];
                while batch.len() < MOST_PER_TRANSACTION
                    && let Ok(more) = receiver.try_recv()
                {
                    batch.push(more);
                }
                let store = store.clone();
                let written = tokio::task::spawn_blocking(move || {
                    let shards: Vec<(&str, &StoredShard)> = batch
                        .iter()
                        .map(|p| (p.job_id.as_str(), &p.shard))
                        .collect();
                    let outcome = store.record_shards(&shards).map_err(|e| e.to_string());
                    (batch, outcome)
                })
                .await;
                match written {
                    Ok((batch, outcome)) => {
                        for pending in batch {
                            let _ = pending.committed.send(outcome.clone());
                        }
                    }
                    // The batch's senders went with the failed task: their waiters see the
                    // write fail.
                    Err(error) => tracing::error!(%error, "the store's writer failed"),
                }
            }
        });
        Arc::new(ShardWriter { sender })
    }

    /// Record one shard; done when its transaction has committed.
    async fn record(&self, job_id: &str, shard: StoredShard) -> Result<(), StoreError> {
        let (committed, done) = oneshot::channel();
        let pending = Pending {
            job_id: job_id.to_owned(),
            shard,
            committed,
        };
        let lost = || StoreError::Write("the store's writer stopped".to_owned());
        self.sender.send(pending).map_err(|_| lost())?;
        done.await.map_err(|_| lost())?.map_err(StoreError::Write)
    }
}

#[derive(Debug)]
pub struct ShardJournal {
    writer: Arc<ShardWriter>,
    job_id: String,
    /// Recorded answers not replayed yet, by (round, first index): each is replayed once.
    recorded: Mutex<HashMap<(u32, u64), StoredShard>>,
}

impl ShardJournal {
    /// The job whose shards it records.
    pub fn job_id(&self) -> &str {
        &self.job_id
    }

    /// The journal of `job_id`, with the answers the store held when the job (re)started.
    pub fn new(
        writer: Arc<ShardWriter>,
        job_id: String,
        recorded: Vec<StoredShard>,
    ) -> ShardJournal {
        ShardJournal {
            writer,
            job_id,
            recorded: Mutex::new(
                recorded
                    .into_iter()
                    .map(|shard| ((shard.round, shard.first), shard))
                    .collect(),
            ),
        }
    }

    /// The recorded answer to shard `[first, end)` of `round`, once.
    pub fn replay(&self, round: u32, first: u64, end: u64) -> Option<Vec<u8>> {
        let mut recorded = self
            .recorded
            .lock()
            .unwrap_or_else(|poisoned| poisoned.into_inner());
        let shard = recorded.remove(&(round, first))?;
        (shard.end == end).then_some(shard.answer)
    }

    /// Record a finished shard; done once it is committed.
    pub async fn record(
        &self,
        round: u32,
        (first, end): (u64, u64),
        answer: Vec<u8>,
    ) -> Result<(), StoreError> {
        let shard = StoredShard {
            round,
            first,
            end,
            answer,
        };
        self.writer.record(&self.job_id, shard).await
    }

    /// Recorded answers still waiting to be replayed.
    pub fn pending(&self) -> usize {
        self.recorded
            .lock()
            .unwrap_or_else(|poisoned| poisoned.into_inner())
            .len()
    }
}
