//! Conversions between the wire types and `grasp-core` types, in one place. Incoming messages
//! are validated here into typed errors naming the offending field, so that a server can
//! answer INVALID_ARGUMENT with a precise message (and, in v2, a google.rpc.BadRequest naming
//! the field) and never panic.
//!
//! [`v2`] is what the project's own clients and servers speak; [`v1`] is kept for existing
//! clients: its requests convert to core types here, and its shard answers, which are the same
//! messages on the wire as v2's, are [`transcode`]d from v2's.

pub mod v1;
pub mod v2;

use prost::Message;

/// A message that cannot be turned into core types.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum InvalidMessage {
    #[error("{field} is missing")]
    Missing { field: &'static str },
    #[error("{field} is invalid: {reason}")]
    Invalid { field: String, reason: String },
}

impl InvalidMessage {
    /// `field` (a path from the request) is invalid for `reason`.
    pub fn invalid(field: impl Into<String>, reason: impl ToString) -> InvalidMessage {
        invalid(field, reason)
    }

    /// The field at fault, as a path from the request (`parameters.mu`).
    pub fn field(&self) -> &str {
        match self {
            InvalidMessage::Missing { field } => field,
            InvalidMessage::Invalid { field, .. } => field,
        }
    }

    /// INVALID_ARGUMENT with this message and a google.rpc.BadRequest detail naming the
    /// field, for clients that read structured errors.
    pub fn to_status(&self) -> tonic::Status {
        use tonic_types::{ErrorDetails, StatusExt};
        tonic::Status::with_error_details(
            tonic::Code::InvalidArgument,
            self.to_string(),
            ErrorDetails::with_bad_request_violation(self.field(), self.to_string()),
        )
    }
}

fn missing(field: &'static str) -> InvalidMessage {
    InvalidMessage::Missing { field }
}

fn invalid(field: impl Into<String>, reason: impl ToString) -> InvalidMessage {
    InvalidMessage::Invalid {
        field: field.into(),
        reason: reason.to_string(),
    }
}

/// A message re-read as another message type with the same field numbers and types: how a v1
/// server answers with a v2 answer (the two versions' shard answers are one message on the
/// wire; a test below holds them to it).
pub fn transcode<To: Message + Default>(from: &impl Message) -> To {
    // Decoding what prost itself just encoded, into a type with the same fields, cannot fail;
    // if a version ever drifted, the default (an empty answer) is refused by the receiver's
    // shape checks rather than trusted.
    To::decode(from.encode_to_vec().as_slice()).unwrap_or_default()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{v1 as w1, v2 as w2};

    #[test]
    fn v1_and_v2_shard_answers_are_one_message_on_the_wire() {
        let evaluated = w2::EvaluateShardResponse {
            first_index: 3,
            end_index: 11,
            active_count: 9,
            success_bits: vec![1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15, 16],
            valid_rows: vec![0xfe],
            outcome_counts: (0..117).collect(),
            push_cases: vec![1, 2, 3, 4, 5, 6, 7],
            redraws: 4,
            compute_micros: 99,
        };
        let old: w1::EvaluateShardResponse = transcode(&evaluated);
        assert_eq!(old.outcome_counts, evaluated.outcome_counts);
        assert_eq!(old.success_bits, evaluated.success_bits);
        assert_eq!(
            transcode::<w2::EvaluateShardResponse>(&old),
            evaluated,
            "every field survives the trip"
        );
        let simulated = w2::SimulateShardResponse {
            first_index: 4,
            end_index: 7,
            tallies: vec![w2::GraspTally {
                trials: 3,
                successes: 1,
                failures: vec![0, 1, 1, 0, 0, 0, 0],
                steps: 900,
            }],
            compute_micros: 12,
            success_bits: vec![0b1, 0, 0],
        };
        let old: w1::SimulateShardResponse = transcode(&simulated);
        assert_eq!(transcode::<w2::SimulateShardResponse>(&old), simulated);
        assert_eq!(old.tallies[0].failures, simulated.tallies[0].failures);
        assert_eq!(old.success_bits, simulated.success_bits);
    }

    #[test]
    fn an_invalid_field_becomes_a_bad_request_naming_it() {
        use tonic_types::StatusExt;
        let status = invalid("parameters.mu", "must be >= 0").to_status();
        assert_eq!(status.code(), tonic::Code::InvalidArgument);
        assert_eq!(status.message(), "parameters.mu is invalid: must be >= 0");
        let bad = status
            .get_details_bad_request()
            .expect("a BadRequest detail");
        assert_eq!(bad.field_violations.len(), 1);
        assert_eq!(bad.field_violations[0].field, "parameters.mu");
    }
}
