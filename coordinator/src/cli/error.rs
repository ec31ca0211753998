//! The command line's one error type: what went wrong and the exit status it deserves. The
//! `From` impls say once which errors are the user's input (exit 2) and which are not (exit
//! 1), so `?` picks the status.

use grasp_core::params::InvalidParameter;
use grasp_core::part::InvalidPart;
use grasp_core::plan::{InvalidReduction, PlanError};

use grasp_core::tolerance_bounding::InvalidBound;

use super::io::{BadInput, WriteFailed};
use crate::scheduler::ClusterError;

/// An error and the exit status it deserves.
#[derive(Debug)]
pub enum CliError {
    /// The user's input is wrong: exit status 2.
    Input(anyhow::Error),
    /// Something else failed: exit status 1.
    Runtime(anyhow::Error),
}

impl CliError {
    pub fn exit_status(&self) -> u8 {
        match self {
            CliError::Input(_) => 2,
            CliError::Runtime(_) => 1,
        }
    }

    /// Bad input with this message.
    pub fn input(message: impl std::fmt::Display) -> CliError {
        CliError::Input(anyhow::anyhow!("{message}"))
    }
}

impl std::fmt::Display for CliError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            CliError::Input(e) | CliError::Runtime(e) => write!(f, "{e:#}"),
        }
    }
}

impl From<InvalidParameter> for CliError {
    fn from(error: InvalidParameter) -> Self {
        CliError::Input(error.into())
    }
}

impl From<InvalidPart> for CliError {
    fn from(error: InvalidPart) -> Self {
        CliError::Input(error.into())
    }
}

impl From<InvalidReduction> for CliError {
    fn from(error: InvalidReduction) -> Self {
        CliError::Input(error.into())
    }
}

impl From<PlanError> for CliError {
    fn from(error: PlanError) -> Self {
        match error {
            PlanError::Parameter(p) => p.into(),
            other => CliError::Runtime(other.into()),
        }
    }
}

impl From<ClusterError> for CliError {
    fn from(error: ClusterError) -> Self {
        match error {
            ClusterError::Plan(plan) => plan.into(),
            ClusterError::BadAddress { .. }
            | ClusterError::NoWorkers
            | ClusterError::Unresolved { .. } => CliError::Input(error.into()),
            other => CliError::Runtime(other.into()),
        }
    }
}

impl From<InvalidBound> for CliError {
    fn from(error: InvalidBound) -> Self {
        CliError::Input(error.into())
    }
}

impl From<BadInput> for CliError {
    fn from(error: BadInput) -> Self {
        CliError::Input(error.0)
    }
}

impl From<WriteFailed> for CliError {
    fn from(error: WriteFailed) -> Self {
        CliError::Runtime(error.0)
    }
}

/// Formatting a table or a JSON file can only fail on a bug: not the user's input.
impl From<csv::Error> for CliError {
    fn from(error: csv::Error) -> Self {
        CliError::Runtime(error.into())
    }
}

impl From<serde_json::Error> for CliError {
    fn from(error: serde_json::Error) -> Self {
        CliError::Runtime(error.into())
    }
}

impl From<grasp_proto::auth::TokenError> for CliError {
    fn from(error: grasp_proto::auth::TokenError) -> Self {
        CliError::Input(error.into())
    }
}

impl From<grasp_proto::serve::BadAddress> for CliError {
    fn from(error: grasp_proto::serve::BadAddress) -> Self {
        CliError::Input(error.into())
    }
}

impl From<grasp_proto::auth::BadToken> for CliError {
    fn from(error: grasp_proto::auth::BadToken) -> Self {
        CliError::Input(error.into())
    }
}
