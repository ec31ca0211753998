//! Bearer-token authentication for every call between coordinator, workers and clients: the
//! server side checks `authorization: Bearer <token>`, the client side adds it.

use std::sync::Arc;

use tonic::metadata::{Ascii, MetadataValue};
use tonic::{Request, Status};

/// Compare secrets in time independent of where they differ.
fn same_secret(a: &[u8], b: &[u8]) -> bool {
    a.len() == b.len() && a.iter().zip(b).fold(0u8, |acc, (x, y)| acc | (x ^ y)) == 0
}

/// A server interceptor that demands `authorization: Bearer <token>` when a token is set. The
/// scheme is matched case-insensitively and may be followed by more than one space (HTTP
/// authentication schemes are case-insensitive, RFC 7235 section 2.1); the token is compared
/// exactly, in constant time.
#[derive(Clone)]
pub struct RequireToken {
    expected: Option<Arc<Vec<u8>>>,
}

impl RequireToken {
    pub fn new(token: Option<&str>) -> Self {
        RequireToken {
            expected: token.map(|t| Arc::new(t.as_bytes().to_vec())),
        }
    }

    /// Whether an `authorization` header value carries the expected token.
    fn check(expected: &[u8], header: &[u8]) -> Result<(), Status> {
        const SCHEME: &[u8] = b"bearer";
        let scheme_ends = header.iter().position(|&b| b == b' ');
        let (scheme, rest) = match scheme_ends {
            Some(at) => header.split_at(at),
            None => (header, &[][..]),
        };
        if !scheme.eq_ignore_ascii_case(SCHEME) {
            return Err(Status::unauthenticated(
                "the authorization header must use the Bearer scheme (authorization: Bearer <token>)",
            ));
        }
        let token = rest.trim_ascii_start();
        if same_secret(token, expected) {
            Ok(())
        } else {
            Err(Status::unauthenticated("wrong bearer token"))
        }
    }
}

impl RequireToken {
    /// Whether a call with this `authorization` header value (if any) may go on: the one
    /// check of every server, gRPC and HTTP alike.
    pub fn authorize(&self, header: Option<&[u8]>) -> Result<(), Status> {
        let Some(expected) = &self.expected else {
            return Ok(());
        };
        match header {
            Some(value) => Self::check(expected, value),
            None => Err(Status::unauthenticated("a bearer token is required")),
        }
    }

    /// Whether a token is required at all.
    pub fn is_required(&self) -> bool {
        self.expected.is_some()
    }
}

impl tonic::service::Interceptor for RequireToken {
    fn call(&mut self, request: Request<()>) -> Result<Request<()>, Status> {
        let header = request
            .metadata()
            .get("authorization")
            .map(|v| v.as_bytes());
        self.authorize(header).map(|()| request)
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

#[cfg(test)]
mod tests {
    use super::*;
    use tonic::Code;
    use tonic::service::Interceptor;

    fn with_header(value: &str) -> Request<()> {
        let mut request = Request::new(());
        request
            .metadata_mut()
            .insert("authorization", value.parse().expect("header text"));
        request
    }

    fn refusal(interceptor: &mut RequireToken, request: Request<()>) -> Option<(Code, String)> {
        interceptor
            .call(request)
            .err()
            .map(|status| (status.code(), status.message().to_owned()))
    }

    #[test]
    fn the_scheme_is_case_insensitive_and_the_token_exact() {
        let mut require = RequireToken::new(Some("s3cret"));
        for accepted in [
            "Bearer s3cret",
            "bearer s3cret",
            "BEARER s3cret",
            "bEaReR   s3cret",
        ] {
            assert_eq!(
                refusal(&mut require, with_header(accepted)),
                None,
                "{accepted}"
            );
        }
        for (refused, message) in [
            ("Bearer S3CRET", "wrong bearer token"),
            ("Bearer s3cret2", "wrong bearer token"),
            ("Bearer", "wrong bearer token"),
            (
                "Basic s3cret",
                "the authorization header must use the Bearer scheme",
            ),
            (
                "s3cret",
                "the authorization header must use the Bearer scheme",
            ),
            (
                "Bearers3cret",
                "the authorization header must use the Bearer scheme",
            ),
        ] {
            let (code, text) = refusal(&mut require, with_header(refused)).expect(refused);
            assert_eq!(code, Code::Unauthenticated, "{refused}");
            assert!(text.starts_with(message), "{refused}: {text}");
        }
        let (code, text) = refusal(&mut require, Request::new(())).expect("no header");
        assert_eq!(code, Code::Unauthenticated);
        assert_eq!(text, "a bearer token is required");
    }

    #[test]
    fn no_token_set_lets_every_call_through_and_the_client_adds_the_scheme() {
        let mut open = RequireToken::new(None);
        assert_eq!(refusal(&mut open, Request::new(())), None);
        let mut add = AddToken::new(Some("s3cret")).expect("valid token");
        let request = add.call(Request::new(())).expect("added");
        let mut require = RequireToken::new(Some("s3cret"));
        assert_eq!(refusal(&mut require, request), None);
        assert_eq!(AddToken::new(Some("bad\ntoken")).err(), Some(BadToken));
    }
}
