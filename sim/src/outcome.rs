//! What one simulated grasp ends in.

use serde::{Deserialize, Serialize};

/// Where a simulated grasp failed, in the order the phases run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FailurePhase {
    /// The perturbation index yielded no valid part, or its outline cannot be simulated.
    InvalidPart,
    /// Jaw 1 passed the part without touching it.
    NoContact,
    /// Jaw 1 pushed for the longest push without the part settling against its face.
    PushUnsettled,
    /// The part left jaw 1 during the push (slid off the face's end, or turned away).
    PushEscaped,
    /// Jaw 2 closed without touching the part.
    JawTwoMissed,
    /// The squeeze did not come to rest (the part squirted out or kept moving).
    SqueezeUnsettled,
    /// Held after the squeeze, but a disturbance moved the part beyond the hold tolerances.
    NotHeld,
}

impl FailurePhase {
    pub const ALL: [FailurePhase; 7] = [
        FailurePhase::InvalidPart,
        FailurePhase::NoContact,
        FailurePhase::PushUnsettled,
        FailurePhase::PushEscaped,
        FailurePhase::JawTwoMissed,
        FailurePhase::SqueezeUnsettled,
        FailurePhase::NotHeld,
    ];

    /// The name used in files.
    pub fn name(self) -> &'static str {
        match self {
            FailurePhase::InvalidPart => "invalid_part",
            FailurePhase::NoContact => "no_contact",
            FailurePhase::PushUnsettled => "push_unsettled",
            FailurePhase::PushEscaped => "push_escaped",
            FailurePhase::JawTwoMissed => "jaw_two_missed",
            FailurePhase::SqueezeUnsettled => "squeeze_unsettled",
            FailurePhase::NotHeld => "not_held",
        }
    }

    pub fn index(self) -> usize {
        self as usize
    }
}

/// One simulated grasp's end.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SimOutcome {
    /// `None`: held under every disturbance.
    pub failure: Option<FailurePhase>,
    /// Engine steps taken (for the cost figures).
    pub steps: u64,
    /// Jaw 1's travel from its start to the end of the push, R_max.
    pub push_travel: f64,
    /// How far the part turned during the push, radians (counter-clockwise in the grasp
    /// frame, in (-pi, pi]).
    pub push_turn: f64,
}

impl SimOutcome {
    pub fn is_success(&self) -> bool {
        self.failure.is_none()
    }
}
