//! The job contexts a worker built lately, so that the shards of one job after the first skip
//! the rebuild (the candidates, the model, the sampler's nearby edge pairs, the first-contact
//! bounds: tens of microseconds, a large share of a small shard's cost on loopback).
//!
//! A context is keyed by the part and parameters as the request gives them, encoded: equal
//! bytes, the same job, so a hit is the context the request would build and a collision is
//! impossible. The worker stays stateless in meaning: a miss (a new job, an evicted one, a
//! restarted worker) builds the context from the request as before.

use std::collections::VecDeque;
use std::sync::{Arc, Mutex};

use grasp_core::plan::{JobContext, PlanError};
use grasp_proto::convert::v2::{parameters_to_wire, part_to_wire};
use prost::Message;

use crate::ShardRequest;

/// Contexts kept: a few jobs sharing the worker at once. Each holds at most 32 MiB of
/// contact bounds (`grasp_core::evaluate::MAX_CONTACT_BOUND_EDGES`) beside its candidates.
pub(crate) const CACHED_CONTEXTS: usize = 4;

/// The most recently used contexts, newest last.
#[derive(Debug, Default)]
pub(crate) struct ContextCache {
    entries: Mutex<VecDeque<(Vec<u8>, Arc<JobContext>)>>,
}

impl ContextCache {
    /// The context of `request`'s job: the cached one, or built (and kept) now.
    pub(crate) fn context(&self, request: &ShardRequest) -> Result<Arc<JobContext>, PlanError> {
        let key = key_of(request);
        if let Some(context) = self.find(&key) {
            return Ok(context);
        }
        // Built outside the lock: another shard's lookup need not wait for it. Two shards of
        // a new job arriving at once may both build it; the second insert replaces the first.
        let context = Arc::new(JobContext::new(&request.part, &request.config)?);
        let mut entries = self.lock();
        entries.retain(|(k, _)| *k != key);
        if entries.len() >= CACHED_CONTEXTS {
            entries.pop_front();
        }
        entries.push_back((key, context.clone()));
        Ok(context)
    }

    fn find(&self, key: &[u8]) -> Option<Arc<JobContext>> {
        let mut entries = self.lock();
        let at = entries.iter().position(|(k, _)| k == key)?;
        let entry = entries.remove(at)?;
        let context = entry.1.clone();
        entries.push_back(entry);
        Some(context)
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, VecDeque<(Vec<u8>, Arc<JobContext>)>> {
        self.entries
            .lock()
            .unwrap_or_else(|poisoned| poisoned.into_inner())
    }

    /// How many contexts are kept now.
    #[cfg(test)]
    fn len(&self) -> usize {
        self.lock().len()
    }
}

/// Everything the context is built from, as the wire encodes it.
fn key_of(request: &ShardRequest) -> Vec<u8> {
    let part = part_to_wire(&request.part).encode_to_vec();
    // The part's length first, so that no part and parameters run into each other.
    let mut key = (part.len() as u64).to_le_bytes().to_vec();
    key.extend(part);
    key.extend(parameters_to_wire(&request.config).encode_to_vec());
    key
}

#[cfg(test)]
mod tests {
    use super::*;
    use grasp_core::part::Part;
    use grasp_core::plan::PlanConfig;

    fn request(seed: u64, width: f64) -> ShardRequest {
        let part = Part::from_json_str(&format!(
            r#"{{"name":"r","vertices":[[0,0],[{width},0],[{width},30],[0,30]]}}"#
        ))
        .expect("valid part");
        ShardRequest {
            part,
            config: PlanConfig {
                seed,
                ..PlanConfig::default()
            },
            candidate_count: 0,
            active: Vec::new(),
            first: 0,
            end: 1,
        }
    }

    #[test]
    fn a_job_is_built_once_and_every_other_job_gets_its_own_context() {
        let cache = ContextCache::default();
        let first = cache.context(&request(1, 60.0)).expect("valid job");
        let again = cache.context(&request(1, 60.0)).expect("valid job");
        assert!(
            Arc::ptr_eq(&first, &again),
            "a second shard reuses the context"
        );
        // Another seed or another part is another job: its own context, as built fresh.
        let seeded = cache.context(&request(2, 60.0)).expect("valid job");
        assert!(!Arc::ptr_eq(&first, &seeded));
        let fresh =
            JobContext::new(&request(2, 60.0).part, &request(2, 60.0).config).expect("valid job");
        assert_eq!(seeded.sampler.draw(7), fresh.sampler.draw(7));
        let wider = cache.context(&request(1, 61.0)).expect("valid job");
        assert_ne!(
            wider.candidates.grasps[0].contact,
            first.candidates.grasps[0].contact
        );
        assert_eq!(cache.len(), 3);
        // Beyond its capacity the least recently used goes; a miss is rebuilt, equal.
        for width in [62.0, 63.0] {
            cache.context(&request(1, width)).expect("valid job");
        }
        assert_eq!(cache.len(), CACHED_CONTEXTS);
        let rebuilt = cache.context(&request(1, 60.0)).expect("valid job");
        assert!(!Arc::ptr_eq(&rebuilt, &first), "the oldest was evicted");
        assert_eq!(rebuilt.candidates, first.candidates);
        // A job that does not build is an error and is not kept.
        let mut bad = request(1, 60.0);
        bad.config.elimination = 2.0;
        assert!(cache.context(&bad).is_err());
        assert_eq!(cache.len(), CACHED_CONTEXTS);
    }
}
