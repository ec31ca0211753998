//! The command line's one error type: what went wrong and the exit status it deserves. The
//! `From` impls say once which errors are the user's input (exit 2) and which are not (exit
//! 1), so `?` picks the status. An error without a type of its own (an `anyhow::Error` from a
//! bench harness, say) is not the user's input: everything the user can get wrong has a type
//! here or in the crate that checks it ([`BadFlags`], [`BadInput`], `InvalidPart`, ...).

use grasp_core::params::InvalidParameter;
use grasp_core::part::InvalidPart;
use grasp_core::plan::{InvalidReduction, PlanError};

use grasp_core::tolerance_allocation::{AllocationError, InvalidAllocation};
use grasp_core::tolerance_bounding::InvalidBound;

use grasp_coordinator::files::{BadInput, WriteFailed};
use grasp_coordinator::scheduler::ClusterError;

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
}

/// Flags the command cannot run with, found before any work: exit status 2. One message
/// shape per kind, so every command words the same mistake the same way.
#[derive(Debug, thiserror::Error)]
pub enum BadFlags {
    /// One flag's value is outside what it accepts.
    #[error("invalid {flag} = {value}: {accepts}")]
    OutOfRange {
        /// The flag's name without dashes, as in `shard-size`.
        flag: &'static str,
        value: String,
        /// What it accepts, as in `from 1 to 100 attempts`.
        accepts: String,
    },
    /// A list flag given with nothing usable in it.
    #[error("{flag} needs {needs}")]
    Empty {
        flag: &'static str,
        needs: &'static str,
    },
    /// Flags that do not go together, or a grid with nothing in it; the message names them.
    #[error("{0}")]
    Combination(String),
    /// The address given to listen on cannot be bound.
    #[error("cannot listen on {address}")]
    CannotListen {
        address: std::net::SocketAddr,
        source: std::io::Error,
    },
}

impl BadFlags {
    /// `flag`'s `value` is outside what it `accepts`.
    pub fn out_of_range(
        flag: &'static str,
        value: impl std::fmt::Display,
        accepts: impl Into<String>,
    ) -> BadFlags {
        BadFlags::OutOfRange {
            flag,
            value: value.to_string(),
            accepts: accepts.into(),
        }
    }

    /// Flags that do not go together: the message names them.
    pub fn combination(message: impl Into<String>) -> BadFlags {
        BadFlags::Combination(message.into())
    }
}

/// A server the command talks to cannot be reached or does not do its part: exit status 1
/// (the address was well formed; whether a server answers there is not the user's input).
#[derive(Debug, thiserror::Error)]
pub enum ServerError {
    #[error("cannot reach {url}")]
    Unreachable {
        url: String,
        source: tonic::transport::Error,
    },
    /// The server answered the call with an error status.
    #[error("{what}: {}", status.message())]
    Status { what: String, status: tonic::Status },
    /// A health check answered, but not SERVING.
    #[error("{url}: not serving ({status})")]
    NotServing { url: String, status: i32 },
}

impl std::fmt::Display for CliError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            CliError::Input(e) | CliError::Runtime(e) => write!(f, "{e:#}"),
        }
    }
}

impl From<BadFlags> for CliError {
    fn from(error: BadFlags) -> Self {
        CliError::Input(error.into())
    }
}

/// A coordinator that cannot be reached or refuses is not the user's input; an address or a
/// token that cannot be used is.
impl From<grasp_coordinator::client::ClientError> for CliError {
    fn from(error: grasp_coordinator::client::ClientError) -> Self {
        match error.is_input() {
            true => CliError::Input(error.into()),
            false => CliError::Runtime(error.into()),
        }
    }
}

/// A store the user named that cannot be used (foreign, newer, locked, missing, a job that is
/// not there) is their input; a write that fails on a full disk is not.
impl From<grasp_coordinator::store::StoreError> for CliError {
    fn from(error: grasp_coordinator::store::StoreError) -> Self {
        use grasp_coordinator::store::StoreError;
        match error {
            StoreError::Write(_) | StoreError::Read(_) => CliError::Runtime(error.into()),
            _ => CliError::Input(error.into()),
        }
    }
}

impl From<ServerError> for CliError {
    fn from(error: ServerError) -> Self {
        CliError::Runtime(error.into())
    }
}

/// An error without a type of its own is not the user's input (see the module doc).
impl From<anyhow::Error> for CliError {
    fn from(error: anyhow::Error) -> Self {
        CliError::Runtime(error)
    }
}

/// A cancelled simulation: only a caller that cancels it sees this, never the user's input.
impl From<grasp_sim::batch::Cancelled> for CliError {
    fn from(error: grasp_sim::batch::Cancelled) -> Self {
        CliError::Runtime(error.into())
    }
}

impl From<grasp_sim::batch::InvalidSelection> for CliError {
    fn from(error: grasp_sim::batch::InvalidSelection) -> Self {
        CliError::Input(error.into())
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

impl From<grasp_coordinator::scheduler::InvalidCluster> for CliError {
    fn from(error: grasp_coordinator::scheduler::InvalidCluster) -> Self {
        CliError::Input(error.into())
    }
}

impl From<InvalidBound> for CliError {
    fn from(error: InvalidBound) -> Self {
        CliError::Input(error.into())
    }
}

impl From<InvalidAllocation> for CliError {
    fn from(error: InvalidAllocation) -> Self {
        CliError::Input(error.into())
    }
}

/// Bad input is the user's; an estimate that failed is whatever its own error says (a
/// cluster's, or none in this process).
impl<E> From<AllocationError<E>> for CliError
where
    E: std::error::Error + Send + Sync + 'static,
    CliError: From<E>,
{
    fn from(error: AllocationError<E>) -> Self {
        match error {
            AllocationError::Invalid(invalid) => invalid.into(),
            AllocationError::Estimate(e) => e.into(),
        }
    }
}

impl From<std::convert::Infallible> for CliError {
    fn from(never: std::convert::Infallible) -> Self {
        match never {}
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

/// Formatting JSON can only fail on a bug, and JSON the project reads from a file goes
/// through [`BadInput`]: not the user's input.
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
