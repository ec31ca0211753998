//! The strategies that decide their rounds as they go, behind one face for the [`super::Planner`]:
//! the certified race ([`super::race`]) and Thompson sampling ([`super::thompson`]). Each
//! round is a batch of perturbation indices on a set of grasps; the search reads the round's
//! success bits and says what comes next, or that it has ended.
//!
//! ```text
//!   next_batch() --> (first, end) on contenders() --> evaluate (in-process or on workers)
//!        ^                                                  |
//!        +------------ absorb(round's success bits) <-------+
//!                          | ended
//!                          v
//!                      report(): leader, rounds, why each grasp left
//! ```

use crate::bits::BitRows;

use super::config::StrategyKind;
use super::race::{Race, RaceReport, RuledOut};
pub use super::rounds::InvalidRound;
use super::thompson::{Thompson, ThompsonReport};

/// A search in progress.
#[derive(Debug, Clone)]
pub(super) enum Search {
    Race(Race),
    Thompson(Thompson),
}

impl Search {
    pub(super) fn next_batch(&self) -> Option<(u64, u64)> {
        match self {
            Search::Race(race) => race.next_batch(),
            Search::Thompson(search) => search.next_batch(),
        }
    }

    /// The grasps of the next round, in id order.
    pub(super) fn contenders(&self) -> &[usize] {
        match self {
            Search::Race(race) => race.contenders(),
            Search::Thompson(search) => search.contenders(),
        }
    }

    pub(super) fn absorb(&mut self, outcomes: &BitRows) -> Result<(), InvalidRound> {
        match self {
            Search::Race(race) => race.absorb(outcomes),
            Search::Thompson(search) => search.absorb(outcomes),
        }
    }

    /// Why `grasp` left the search, if it did (only a race rules grasps out).
    pub(super) fn ruled_out(&self, grasp: usize) -> Option<RuledOut> {
        match self {
            Search::Race(race) => race.ruled_out(grasp),
            Search::Thompson(_) => None,
        }
    }

    pub(super) fn report(&self) -> Option<SearchReport> {
        match self {
            Search::Race(race) => race.report().map(SearchReport::Race),
            Search::Thompson(search) => search.report().map(SearchReport::Thompson),
        }
    }
}

/// What a finished search did (result.json's `search`).
#[derive(Debug, Clone, PartialEq)]
pub enum SearchReport {
    Race(RaceReport),
    Thompson(ThompsonReport),
}

impl SearchReport {
    /// The grasp the search returns: g*.
    pub fn leader(&self) -> usize {
        match self {
            SearchReport::Race(report) => report.end.leader_rounds_perturbations().0,
            SearchReport::Thompson(report) => report.end.leader,
        }
    }

    /// The strategy that made it.
    pub fn kind(&self) -> StrategyKind {
        match self {
            SearchReport::Race(_) => StrategyKind::Race,
            SearchReport::Thompson(_) => StrategyKind::Thompson,
        }
    }

    /// Rounds run and perturbations evaluated, however it ended.
    pub fn rounds_perturbations(&self) -> (usize, u64) {
        match self {
            SearchReport::Race(report) => {
                let (_, rounds, perturbations) = report.end.leader_rounds_perturbations();
                (rounds, perturbations)
            }
            SearchReport::Thompson(report) => (report.end.rounds, report.end.perturbations),
        }
    }

    /// Perturbations per round and the budget.
    pub fn batch_budget(&self) -> (u64, u64) {
        match self {
            SearchReport::Race(report) => (report.config.batch, report.config.max_perturbations),
            SearchReport::Thompson(report) => {
                (report.config.batch, report.config.max_perturbations)
            }
        }
    }

    /// Whether it stopped on a certificate (only a race can).
    pub fn certified(&self) -> bool {
        match self {
            SearchReport::Race(report) => report.end.certified(),
            SearchReport::Thompson(_) => false,
        }
    }

    /// Why grasp `id` left the search, if it did.
    pub fn ruled_out(&self, id: usize) -> Option<RuledOut> {
        match self {
            SearchReport::Race(report) => report.ruled_out.get(id).copied().flatten(),
            SearchReport::Thompson(_) => None,
        }
    }
}
