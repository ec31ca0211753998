//! What every kind of round shares, below the strategies that use it (so that none of them
//! depends on another): the job's perturbation limit, the random streams reserved above the
//! perturbation indices, and the searches' one shape check, budget check and next-batch rule.

use crate::bits::BitRows;
use crate::params::{InvalidParameter, check_range};

/// The most perturbations one job may request.
pub const MAX_PERTURBATIONS: u64 = 100_000_000;

/// Stream numbers from here down are reserved for tie-breaking (one per round); perturbation
/// indices stay far below.
pub(super) const TIE_BREAK_STREAM: u64 = u64::MAX;

/// Thompson sampling's round `r` draws its posterior samples from stream
/// `THOMPSON_STREAM - r`: below every tie-break stream, far above every perturbation index.
pub(super) const THOMPSON_STREAM: u64 = u64::MAX - (1 << 32);

/// A round's outcomes that do not fit the round.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum InvalidRound {
    #[error("the search has ended")]
    Ended,
    #[error("{got} rows for a round of {expected}")]
    Rows { expected: u64, got: u64 },
    #[error("{got} columns for {expected} grasps")]
    Width { expected: usize, got: usize },
}

impl InvalidRound {
    /// The one shape check: `rows` perturbations by `width` grasps.
    pub(super) fn check(outcomes: &BitRows, rows: u64, width: usize) -> Result<(), InvalidRound> {
        if outcomes.rows() != rows {
            return Err(InvalidRound::Rows {
                expected: rows,
                got: outcomes.rows(),
            });
        }
        if outcomes.width() != width {
            return Err(InvalidRound::Width {
                expected: width,
                got: outcomes.width(),
            });
        }
        Ok(())
    }
}

/// The next round's indices `[rows, end)`: `batch` more, the budget's last ones at the end.
pub(super) fn next_batch_after(rows: u64, batch: u64, max_perturbations: u64) -> (u64, u64) {
    (rows, (rows + batch).min(max_perturbations))
}

/// The one check of a search's budget: at least one round of `batch`, at most the job limit.
pub(super) fn validate_budget(batch: u64, max_perturbations: u64) -> Result<(), InvalidParameter> {
    if max_perturbations < batch {
        return Err(InvalidParameter::new(
            "max-perturbations",
            max_perturbations,
            "the budget must hold at least one round (--batch perturbations)",
        ));
    }
    check_range(
        "max-perturbations",
        max_perturbations as f64,
        1.0,
        MAX_PERTURBATIONS as f64,
        "at most 100,000,000 perturbations",
    )
}
