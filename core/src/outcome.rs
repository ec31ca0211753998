//! What one (grasp, perturbation) evaluation produced: a success by closure mode, or the reason
//! it failed. Every failure has a reason, so conservative choices stay visible in the results.

use serde::{Deserialize, Serialize};

/// How the second jaw closed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ClosureMode {
    /// Jaw 2 touched an edge; the two-contact friction-cone test holds.
    Friction,
    /// Jaw 2's face touched a convex vertex; the two-contact test holds with the vertex's cone
    /// about the jaw normal.
    Vertex,
    /// Jaw 2's corner slid along a far edge into friction closure with the next edge.
    Slip,
}

/// Why a grasp failed on a perturbation.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FailureReason {
    /// The perturbation index yielded no valid polygon within its redraws.
    InvalidPerturbation,
    /// The first jaw's band missed the part.
    NoContact,
    /// A jaw corner met a vertex, or several separate features touched at once: the contact
    /// normal is undecided.
    AmbiguousContact,
    /// The COM is not on the part side of the contact (r <= 0).
    ComBehindContact,
    /// The push rotates the part away from alignment, or the rotation sense is within the
    /// margin of undecided.
    RotationAway,
    /// The contact slips without a guaranteed path into a zero-slip push (contact angle at or
    /// beyond the friction limit, within the margins).
    UnsafeSlip,
    /// Another part of the boundary lies in the path of the rotating or sliding jaw.
    BlockedPush,
    /// The aligned jaw does not cover the COM's foot (with the margin).
    ComNotCovered,
    /// No closure mode proves force closure.
    NoClosure,
    /// The push aligns, but only after more travel than a gripper stroke gives it
    /// (`ModelConfig::push_travel_limit`): a slow, marginal rotation.
    LongPush,
}

impl FailureReason {
    pub const ALL: [FailureReason; 10] = [
        FailureReason::InvalidPerturbation,
        FailureReason::NoContact,
        FailureReason::AmbiguousContact,
        FailureReason::ComBehindContact,
        FailureReason::RotationAway,
        FailureReason::UnsafeSlip,
        FailureReason::BlockedPush,
        FailureReason::ComNotCovered,
        FailureReason::NoClosure,
        FailureReason::LongPush,
    ];

    /// The snake_case name used in result files.
    pub fn name(self) -> &'static str {
        match self {
            FailureReason::InvalidPerturbation => "invalid_perturbation",
            FailureReason::NoContact => "no_contact",
            FailureReason::AmbiguousContact => "ambiguous_contact",
            FailureReason::ComBehindContact => "com_behind_contact",
            FailureReason::RotationAway => "rotation_away",
            FailureReason::UnsafeSlip => "unsafe_slip",
            FailureReason::BlockedPush => "blocked_push",
            FailureReason::ComNotCovered => "com_not_covered",
            FailureReason::NoClosure => "no_closure",
            FailureReason::LongPush => "long_push",
        }
    }
}

impl ClosureMode {
    pub const ALL: [ClosureMode; 3] = [
        ClosureMode::Friction,
        ClosureMode::Vertex,
        ClosureMode::Slip,
    ];

    pub fn name(self) -> &'static str {
        match self {
            ClosureMode::Friction => "friction",
            ClosureMode::Vertex => "vertex",
            ClosureMode::Slip => "slip",
        }
    }
}

/// The result of f_gamma for one (grasp, perturbation) pair.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Outcome {
    Success(ClosureMode),
    Failure(FailureReason),
}

/// Number of distinct outcome codes.
pub const OUTCOME_CODES: usize = 13;

impl Outcome {
    pub fn is_success(self) -> bool {
        matches!(self, Outcome::Success(_))
    }

    /// A compact code in `0..OUTCOME_CODES` (0..3 successes by mode, 3.. failures), for
    /// histograms and the wire.
    pub fn code(self) -> u8 {
        match self {
            Outcome::Success(ClosureMode::Friction) => 0,
            Outcome::Success(ClosureMode::Vertex) => 1,
            Outcome::Success(ClosureMode::Slip) => 2,
            Outcome::Failure(reason) => {
                3 + FailureReason::ALL
                    .iter()
                    .position(|&r| r == reason)
                    .unwrap_or(0) as u8
            }
        }
    }

    pub fn from_code(code: u8) -> Option<Outcome> {
        match code {
            0 => Some(Outcome::Success(ClosureMode::Friction)),
            1 => Some(Outcome::Success(ClosureMode::Vertex)),
            2 => Some(Outcome::Success(ClosureMode::Slip)),
            c => FailureReason::ALL
                .get(usize::from(c).checked_sub(3)?)
                .map(|&r| Outcome::Failure(r)),
        }
    }
}

/// How often each outcome occurred, indexed by [`Outcome::code`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct OutcomeCounts([u64; OUTCOME_CODES]);

impl OutcomeCounts {
    /// Counts by code (as the wire carries them).
    pub fn from_codes(counts: [u64; OUTCOME_CODES]) -> OutcomeCounts {
        OutcomeCounts(counts)
    }

    /// Counts by code.
    pub fn codes(&self) -> &[u64; OUTCOME_CODES] {
        &self.0
    }

    pub fn record(&mut self, outcome: Outcome) {
        self.0[usize::from(outcome.code())] += 1;
    }

    /// `n` more of one outcome.
    pub fn record_many(&mut self, outcome: Outcome, n: u64) {
        self.0[usize::from(outcome.code())] += n;
    }

    pub fn add(&mut self, other: &OutcomeCounts) {
        for (mine, theirs) in self.0.iter_mut().zip(&other.0) {
            *mine += theirs;
        }
    }

    pub fn of(&self, outcome: Outcome) -> u64 {
        self.0[usize::from(outcome.code())]
    }

    /// Successes, by any closure mode.
    pub fn successes(&self) -> u64 {
        ClosureMode::ALL
            .iter()
            .map(|&mode| self.of(Outcome::Success(mode)))
            .sum()
    }

    /// Every evaluation counted.
    pub fn total(&self) -> u64 {
        self.0.iter().sum()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn codes_round_trip() {
        for code in 0..OUTCOME_CODES as u8 {
            let outcome = Outcome::from_code(code).expect("valid code");
            assert_eq!(outcome.code(), code);
        }
        assert_eq!(Outcome::from_code(OUTCOME_CODES as u8), None);
    }

    #[test]
    fn counts_know_their_successes() {
        let mut counts = OutcomeCounts::default();
        counts.record(Outcome::Success(ClosureMode::Slip));
        counts.record(Outcome::Success(ClosureMode::Friction));
        counts.record_many(Outcome::Failure(FailureReason::NoClosure), 3);
        assert_eq!((counts.successes(), counts.total()), (2, 5));
        let mut twice = counts;
        twice.add(&counts);
        assert_eq!(twice.of(Outcome::Failure(FailureReason::NoClosure)), 6);
    }
}
