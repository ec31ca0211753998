//! Pieces every server of the system shares.

use crate::observe::{RejectedCalls, RejectedLabels};

/// Completes on SIGTERM (how containers are stopped) or Ctrl-C.
pub async fn shutdown_signal() {
    #[cfg(unix)]
    {
        use tokio::signal::unix::{SignalKind, signal};
        match signal(SignalKind::terminate()) {
            Ok(mut term) => {
                tokio::select! {
                    _ = term.recv() => {}
                    _ = tokio::signal::ctrl_c() => {}
                }
            }
            Err(_) => {
                let _ = tokio::signal::ctrl_c().await;
            }
        }
    }
    #[cfg(not(unix))]
    {
        let _ = tokio::signal::ctrl_c().await;
    }
}

/// Server reflection (for grpcurl and the like), in both versions tools ask for (v1, and
/// v1alpha, which most still use), listing `services` (the ones this server serves, e.g.
/// `grasp.v1.Worker`) and gRPC health.
#[allow(clippy::type_complexity)]
pub fn reflection_services(
    services: &[&str],
) -> Result<
    (
        tonic_reflection::server::v1::ServerReflectionServer<
            impl tonic_reflection::server::v1::ServerReflection,
        >,
        tonic_reflection::server::v1alpha::ServerReflectionServer<
            impl tonic_reflection::server::v1alpha::ServerReflection,
        >,
    ),
    tonic_reflection::server::Error,
> {
    let builder = || {
        let mut builder = tonic_reflection::server::Builder::configure()
            .register_encoded_file_descriptor_set(crate::FILE_DESCRIPTOR_SET)
            .register_encoded_file_descriptor_set(tonic_health::pb::FILE_DESCRIPTOR_SET)
            .with_service_name("grpc.health.v1.Health");
        for service in services {
            builder = builder.with_service_name(*service);
        }
        builder
    };
    Ok((builder().build_v1()?, builder().build_v1alpha()?))
}

type HttpResponse = http::Response<tonic::body::Body>;

/// A server layer that answers two request errors tonic reports unconventionally with the
/// codes gRPC clients expect: an undecodable request (tonic: INTERNAL) gets INVALID_ARGUMENT,
/// and a request over the message limit (tonic: OUT_OF_RANGE) gets RESOURCE_EXHAUSTED. Both
/// happen before a handler runs, so tonic answers them in the response headers
/// ("trailers-only"), which is all this rewrites; the handlers' own statuses pass unchanged.
/// Every call refused that way (those two, a missing token, a full service, ...) is counted
/// in `rejected` by its final code.
#[derive(Debug, Clone, Default)]
pub struct StatusConventionsLayer {
    rejected: RejectedCalls,
}

impl StatusConventionsLayer {
    pub fn new(rejected: RejectedCalls) -> StatusConventionsLayer {
        StatusConventionsLayer { rejected }
    }
}

impl<S> tower::Layer<S> for StatusConventionsLayer {
    type Service = StatusConventions<S>;

    fn layer(&self, inner: S) -> Self::Service {
        StatusConventions {
            inner,
            rejected: self.rejected.clone(),
        }
    }
}

/// The service [`StatusConventionsLayer`] wraps around a server's.
#[derive(Debug, Clone)]
pub struct StatusConventions<S> {
    inner: S,
    rejected: RejectedCalls,
}

impl<S, B> tower::Service<http::Request<B>> for StatusConventions<S>
where
    S: tower::Service<http::Request<B>, Response = HttpResponse>,
    S::Future: Send + 'static,
{
    type Response = HttpResponse;
    type Error = S::Error;
    type Future =
        std::pin::Pin<Box<dyn std::future::Future<Output = Result<HttpResponse, S::Error>> + Send>>;

    fn poll_ready(
        &mut self,
        cx: &mut std::task::Context<'_>,
    ) -> std::task::Poll<Result<(), Self::Error>> {
        self.inner.poll_ready(cx)
    }

    fn call(&mut self, request: http::Request<B>) -> Self::Future {
        let answer = self.inner.call(request);
        let rejected = self.rejected.clone();
        Box::pin(async move {
            let response = answer.await?;
            Ok(conventional_status(response, &rejected))
        })
    }
}

fn conventional_status(mut response: HttpResponse, rejected: &RejectedCalls) -> HttpResponse {
    let headers = response.headers_mut();
    let Some(code) = headers
        .get("grpc-status")
        .and_then(|v| v.to_str().ok())
        .and_then(|v| v.parse::<i32>().ok())
        .map(tonic::Code::from_i32)
    else {
        return response;
    };
    // grpc-message is percent-encoded.
    let message = headers
        .get("grpc-message")
        .and_then(|v| v.to_str().ok())
        .map(|m| m.replace("%20", " "))
        .unwrap_or_default();
    let code = match code {
        tonic::Code::Internal if message.contains("failed to decode Protobuf message") => {
            tonic::Code::InvalidArgument
        }
        tonic::Code::OutOfRange if message.contains("message length too large") => {
            tonic::Code::ResourceExhausted
        }
        code => code,
    };
    headers.insert("grpc-status", http::HeaderValue::from(code as i32));
    if code != tonic::Code::Ok {
        rejected
            .get_or_create(&RejectedLabels {
                reason: crate::observe::code_name(code),
            })
            .inc();
    }
    response
}

/// Server TLS from PEM files (certificate chain and private key).
fn server_tls(
    cert: &std::path::Path,
    key: &std::path::Path,
) -> Result<tonic::transport::ServerTlsConfig, std::io::Error> {
    let cert = std::fs::read(cert)?;
    let key = std::fs::read(key)?;
    Ok(tonic::transport::ServerTlsConfig::new()
        .identity(tonic::transport::Identity::from_pem(cert, key)))
}

/// What a client trusts when it talks TLS: a PEM CA certificate, and the name the server's
/// certificate must carry (default: the host of the address).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ClientTls {
    pub ca_pem: Vec<u8>,
    pub domain: Option<String>,
}

/// Why an address cannot be turned into an endpoint.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("invalid address {address:?}: {reason}")]
pub struct BadAddress {
    pub address: String,
    pub reason: String,
}

/// The one way every client of the system reaches a server: `address` is `host:port` (http,
/// or https with `tls`) or a URL; connections time out after `connect_timeout` and send small
/// messages without delay. The channel is made lazily by the caller (`connect` or
/// `connect_lazy`).
pub fn endpoint(
    address: &str,
    tls: Option<&ClientTls>,
    connect_timeout: std::time::Duration,
) -> Result<tonic::transport::Endpoint, BadAddress> {
    let bad = |reason: String| BadAddress {
        address: address.to_owned(),
        reason,
    };
    let uri = if address.contains("://") {
        address.to_owned()
    } else if tls.is_some() {
        format!("https://{address}")
    } else {
        format!("http://{address}")
    };
    let mut endpoint = tonic::transport::Endpoint::from_shared(uri)
        .map_err(|e| bad(e.to_string()))?
        .connect_timeout(connect_timeout)
        .tcp_nodelay(true);
    if let Some(tls) = tls {
        let host = endpoint.uri().host().unwrap_or("localhost").to_owned();
        let host = host.trim_start_matches('[').trim_end_matches(']');
        let domain = tls.domain.as_deref().unwrap_or(host);
        let config = tonic::transport::ClientTlsConfig::new()
            .ca_certificate(tonic::transport::Certificate::from_pem(&tls.ca_pem))
            .domain_name(domain);
        endpoint = endpoint
            .tls_config(config)
            .map_err(|e| bad(e.to_string()))?;
    }
    Ok(endpoint)
}

/// The one server set-up of the system: TLS when given (certificate chain and key, PEM
/// files), a span per call ([`crate::observe::grpc_span`]) and the status conventions layer,
/// counting refused calls in `rejected`. Add the services, then serve on [`incoming`].
pub fn server(
    tls: Option<&(std::path::PathBuf, std::path::PathBuf)>,
    rejected: RejectedCalls,
) -> Result<
    tonic::transport::Server<
        tower::layer::util::Stack<StatusConventionsLayer, tower::layer::util::Identity>,
    >,
    ServerError,
> {
    let mut builder = tonic::transport::Server::builder().trace_fn(crate::observe::grpc_span);
    if let Some((cert, key)) = tls {
        builder = builder.tls_config(server_tls(cert, key)?)?;
    }
    Ok(builder.layer(StatusConventionsLayer::new(rejected)))
}

/// Why a server cannot be set up.
#[derive(Debug, thiserror::Error)]
pub enum ServerError {
    #[error("cannot read the TLS certificate or key: {0}")]
    TlsFiles(#[from] std::io::Error),
    #[error("invalid TLS configuration: {0}")]
    Tls(#[from] tonic::transport::Error),
}

/// Accepted connections on `listener`, without Nagle's algorithm: small request-answer
/// exchanges would otherwise wait tens of milliseconds for delayed acks.
pub fn incoming(listener: tokio::net::TcpListener) -> tonic::transport::server::TcpIncoming {
    tonic::transport::server::TcpIncoming::from(listener).with_nodelay(Some(true))
}
