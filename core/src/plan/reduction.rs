//! How the shards of a distributed round are reduced: every shard, folded in index order
//! ([`super::Planner::absorb`]), with or without speculative copies of stragglers, or the first
//! K shards to finish, folded in any order ([`super::Planner::absorb_unordered`]).
//!
//! ```
//! use grasp_core::plan::{Reduction, ReductionKind};
//! let reduction = Reduction::new(ReductionKind::Async, Some(8), Some(1)).expect("valid");
//! assert_eq!(reduction, Reduction::Async { shards: 8 });
//! assert_eq!(reduction.name(), "async");
//! assert!(Reduction::new(ReductionKind::Async, None, Some(1)).is_err());
//! ```

use std::str::FromStr;

/// How a round's shards are reduced.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Reduction {
    /// Wait for every shard.
    Sync,
    /// Use the first `shards` shards to finish; the result records which.
    Async { shards: usize },
    /// Every shard, with speculative copies of the last running ones on idle workers: the
    /// first answer wins, the other copy is cancelled.
    Backup,
}

/// A reduction without its parameter: what a flag or a wire enum names.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ReductionKind {
    Sync,
    Async,
    Backup,
}

/// Why a reduction request is not one.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum InvalidReduction {
    #[error("invalid first = 0: wait for at least one shard")]
    ZeroShards,
    #[error("--mode async needs --first SHARDS (how many shards to wait for)")]
    AsyncWithoutShards,
    #[error("--first goes with --mode async")]
    ShardsWithoutAsync,
    #[error(
        "--mode async takes a single round: it cannot be combined with --schedule or --strategy race or thompson"
    )]
    AsyncOverRounds,
    #[error("unknown mode {0:?}: sync, async or backup")]
    UnknownMode(String),
}

impl Reduction {
    /// The one check of a reduction request, wherever it comes from (flags, the wire): `first`
    /// (shards to wait for) goes with async and only with it, is at least one, and async takes
    /// a job of a single round (`rounds`: the job's fixed number of rounds, `None` when its
    /// strategy decides as it goes, `PlanConfig::fixed_rounds`).
    pub fn new(
        kind: ReductionKind,
        first: Option<usize>,
        rounds: Option<usize>,
    ) -> Result<Reduction, InvalidReduction> {
        match (kind, first) {
            (ReductionKind::Async, Some(0)) => Err(InvalidReduction::ZeroShards),
            (ReductionKind::Async, Some(_)) if rounds != Some(1) => {
                Err(InvalidReduction::AsyncOverRounds)
            }
            (ReductionKind::Async, Some(shards)) => Ok(Reduction::Async { shards }),
            (ReductionKind::Async, None) => Err(InvalidReduction::AsyncWithoutShards),
            (_, Some(_)) => Err(InvalidReduction::ShardsWithoutAsync),
            (ReductionKind::Sync, None) => Ok(Reduction::Sync),
            (ReductionKind::Backup, None) => Ok(Reduction::Backup),
        }
    }

    pub fn kind(self) -> ReductionKind {
        match self {
            Reduction::Sync => ReductionKind::Sync,
            Reduction::Async { .. } => ReductionKind::Async,
            Reduction::Backup => ReductionKind::Backup,
        }
    }

    /// How `result.json` and the flags spell it.
    pub fn name(self) -> &'static str {
        self.kind().name()
    }

    /// Whether every shard is folded in index order (the result then depends only on part,
    /// parameters and seed).
    pub fn is_complete(self) -> bool {
        !matches!(self, Reduction::Async { .. })
    }
}

impl ReductionKind {
    pub fn name(self) -> &'static str {
        match self {
            ReductionKind::Sync => "sync",
            ReductionKind::Async => "async",
            ReductionKind::Backup => "backup",
        }
    }
}

impl FromStr for ReductionKind {
    type Err = InvalidReduction;

    fn from_str(text: &str) -> Result<Self, Self::Err> {
        [
            ReductionKind::Sync,
            ReductionKind::Async,
            ReductionKind::Backup,
        ]
        .into_iter()
        .find(|kind| kind.name() == text)
        .ok_or_else(|| InvalidReduction::UnknownMode(text.to_owned()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_request_is_checked_once() {
        use ReductionKind::*;
        assert_eq!(Reduction::new(Sync, None, Some(3)), Ok(Reduction::Sync));
        assert_eq!(Reduction::new(Backup, None, Some(3)), Ok(Reduction::Backup));
        assert_eq!(
            Reduction::new(Async, Some(4), Some(1)),
            Ok(Reduction::Async { shards: 4 })
        );
        assert_eq!(
            Reduction::new(Async, Some(0), Some(1)),
            Err(InvalidReduction::ZeroShards)
        );
        assert_eq!(
            Reduction::new(Async, Some(4), Some(2)),
            Err(InvalidReduction::AsyncOverRounds)
        );
        // A race decides its rounds as it goes: never async.
        assert_eq!(
            Reduction::new(Async, Some(4), None),
            Err(InvalidReduction::AsyncOverRounds)
        );
        assert_eq!(Reduction::new(Backup, None, None), Ok(Reduction::Backup));
        assert_eq!(
            Reduction::new(Async, None, Some(1)),
            Err(InvalidReduction::AsyncWithoutShards)
        );
        assert_eq!(
            Reduction::new(Backup, Some(2), Some(1)),
            Err(InvalidReduction::ShardsWithoutAsync)
        );
        assert_eq!("backup".parse(), Ok(Backup));
        assert!("later".parse::<ReductionKind>().is_err());
        assert!(Reduction::Sync.is_complete() && !Reduction::Async { shards: 1 }.is_complete());
    }
}
