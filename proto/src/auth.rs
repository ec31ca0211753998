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
