//! Why a copy of a shard failed, and where.

/// Why one copy of a shard did not produce a usable answer.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum ShardFailure {
    /// No answer within the shard deadline.
    Deadline,
    /// The worker answered with a gRPC error.
    Status { code: tonic::Code, message: String },
    /// The answer could not be decoded into a shard result.
    Malformed(String),
    /// The answer decoded but does not fit the shard asked for.
    Mismatch(String),
}

impl ShardFailure {
    /// Busy workers push back; that uses no attempt and says nothing against the worker.
    pub fn is_back_pressure(&self) -> bool {
        matches!(self, ShardFailure::Status { code, .. } if *code == tonic::Code::ResourceExhausted)
    }
}

impl std::fmt::Display for ShardFailure {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            ShardFailure::Deadline => write!(f, "no answer within the shard deadline"),
            ShardFailure::Status { code, message } => write!(f, "{message} ({code:?})"),
            ShardFailure::Malformed(e) => write!(f, "undecodable answer: {e}"),
            ShardFailure::Mismatch(e) => write!(f, "answer does not fit the shard: {e}"),
        }
    }
}

/// A failure and the worker it happened on.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct FailureOn {
    pub worker: String,
    pub failure: ShardFailure,
}

impl std::fmt::Display for FailureOn {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "worker {}: {}", self.worker, self.failure)
    }
}
