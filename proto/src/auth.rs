//! Bearer-token authentication for every call between coordinator, workers and clients: the
//! server side checks `authorization: Bearer <token>`, the client side adds it.

use std::sync::Arc;

use tonic::metadata::{Ascii, MetadataValue};
use tonic::{Request, Status};

/// Compare secrets in time independent of where they differ.
fn same_secret(a: &[u8], b: &[u8]) -> bool {
    a.len() == b.len() && a.iter().zip(b).fold(0u8, |acc, (x, y)| acc | (x ^ y)) == 0
}

/// A server interceptor that demands `authorization: Bearer <token>` when a token is set.
#[derive(Clone)]
pub struct RequireToken {
    expected: Option<Arc<Vec<u8>>>,
}

impl RequireToken {
    pub fn new(token: Option<&str>) -> Self {
        RequireToken {
            expected: token.map(|t| Arc::new(format!("Bearer {t}").into_bytes())),
        }
    }
}

impl tonic::service::Interceptor for RequireToken {
    fn call(&mut self, request: Request<()>) -> Result<Request<()>, Status> {
        let Some(expected) = &self.expected else {
            return Ok(request);
        };
        match request.metadata().get("authorization") {
            Some(value) if same_secret(value.as_bytes(), expected) => Ok(request),
            Some(_) => Err(Status::unauthenticated("wrong bearer token")),
            None => Err(Status::unauthenticated("a bearer token is required")),
        }
    }
}

/// The environment variable every program reads its token from when no file is given.
pub const TOKEN_VARIABLE: &str = "GRASP_TOKEN";

/// Why a token could not be read.
#[derive(Debug, thiserror::Error)]
pub enum TokenError {
    #[error("cannot read token file {path}: {source}")]
    Unreadable {
        path: std::path::PathBuf,
        source: std::io::Error,
    },
    #[error("token file {path} is empty")]
    Empty { path: std::path::PathBuf },
}

/// The shared bearer token, for servers and clients alike: the trimmed contents of `file`
/// (which must not be empty), else `GRASP_TOKEN` if set and not blank, else none.
pub fn read_token(file: Option<&std::path::Path>) -> Result<Option<String>, TokenError> {
    if let Some(path) = file {
        let text = std::fs::read_to_string(path).map_err(|source| TokenError::Unreadable {
            path: path.to_owned(),
            source,
        })?;
        let token = text.trim();
        if token.is_empty() {
            return Err(TokenError::Empty {
                path: path.to_owned(),
            });
        }
        return Ok(Some(token.to_owned()));
    }
    Ok(std::env::var(TOKEN_VARIABLE)
        .ok()
        .map(|t| t.trim().to_owned())
        .filter(|t| !t.is_empty()))
}

/// A client interceptor that adds the bearer token to every call.
#[derive(Clone)]
pub struct AddToken {
    header: Option<MetadataValue<Ascii>>,
}

/// A token that cannot travel in a header.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("the token is not valid header text")]
pub struct BadToken;

impl AddToken {
    pub fn new(token: Option<&str>) -> Result<Self, BadToken> {
        let header = token
            .map(|t| format!("Bearer {t}").parse().map_err(|_| BadToken))
            .transpose()?;
        Ok(AddToken { header })
    }
}

impl tonic::service::Interceptor for AddToken {
    fn call(&mut self, mut request: Request<()>) -> Result<Request<()>, Status> {
        if let Some(header) = &self.header {
            request
                .metadata_mut()
                .insert("authorization", header.clone());
        }
        Ok(request)
    }
}
