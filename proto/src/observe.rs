//! What every server of the system shows its operators: its logs (text or JSON lines), a span
//! per gRPC call named as OpenTelemetry names RPCs, the calls it refused, its memory, and the
//! HTTP endpoint that serves its Prometheus metrics.
//!
//! A shard call carries who asked for it in three metadata entries ([`tag_call`]): the job,
//! the shard's first index and the attempt. The worker's span for the call records them, so
//! one job's lines can be followed from the coordinator into every worker.

use std::future::Future;
use std::sync::Arc;
use std::time::Duration;

use prometheus_client::encoding::EncodeLabelSet;
use prometheus_client::metrics::counter::Counter;
use prometheus_client::metrics::family::Family;
use prometheus_client::metrics::gauge::Gauge;
use prometheus_client::registry::Registry;

/// How log lines are written.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub enum LogFormat {
    /// One human-readable line per event, with its spans' fields.
    #[default]
    Text,
    /// One JSON object per line (timestamp, level, fields, the current span and its parents),
    /// for log collectors.
    Json,
}

impl std::str::FromStr for LogFormat {
    type Err = String;

    fn from_str(text: &str) -> Result<LogFormat, String> {
        match text {
            "text" => Ok(LogFormat::Text),
            "json" => Ok(LogFormat::Json),
            other => Err(format!("unknown log format {other:?}: text or json")),
        }
    }
}

/// Log to standard error with tracing, at `default_filter` (`warn`, `info`, ...) unless
/// `RUST_LOG` says otherwise, in `format`: the one logging set-up of the system's binaries.
pub fn init_logging(default_filter: &str, format: LogFormat) {
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new(default_filter));
    use std::io::IsTerminal;
    let builder = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        // Colours for a person at a terminal, never in a file or a collector.
        .with_ansi(std::io::stderr().is_terminal());
    // A second set-up (a test calling main twice) keeps the first.
    let _ = match format {
        LogFormat::Text => builder.try_init(),
        LogFormat::Json => builder
            .json()
            .with_current_span(true)
            .with_span_list(true)
            .try_init(),
    };
}

/// The metadata entries a shard call carries: the job it is for, its first perturbation
/// index, and which attempt at the shard it is (1 for the first).
pub const JOB_METADATA: &str = "grasp-job";
pub const SHARD_METADATA: &str = "grasp-shard";
pub const ATTEMPT_METADATA: &str = "grasp-attempt";

/// Tag a shard call with its job, shard and attempt (a job id that is not valid metadata is
/// left out: the call goes on untagged).
pub fn tag_call<T>(request: &mut tonic::Request<T>, job: &str, shard: u64, attempt: u32) {
    let metadata = request.metadata_mut();
    if let Ok(value) = job.parse() {
        metadata.insert(JOB_METADATA, value);
    }
    metadata.insert(SHARD_METADATA, shard.into());
    metadata.insert(ATTEMPT_METADATA, attempt.into());
}

/// The span of one gRPC call a server answers, as OpenTelemetry's RPC conventions name it
/// (`otel.name` = `package.Service/Method`, `rpc.system`, `rpc.service`, `rpc.method`), with
/// the job, shard and attempt when the caller tagged the call.
pub fn grpc_span(request: &http::Request<()>) -> tracing::Span {
    let path = request.uri().path().trim_start_matches('/');
    let (service, method) = path.split_once('/').unwrap_or((path, ""));
    let header = |name: &str| {
        request
            .headers()
            .get(name)
            .and_then(|v| v.to_str().ok())
            .map(str::to_owned)
    };
    tracing::info_span!(
        "grpc",
        otel.name = path,
        otel.kind = "server",
        rpc.system = "grpc",
        rpc.service = service,
        rpc.method = method,
        job = header(JOB_METADATA),
        shard = header(SHARD_METADATA),
        attempt = header(ATTEMPT_METADATA),
    )
}

/// `grasp_rejected_total{reason}`'s labels: the gRPC status code a call was refused with, in
/// snake case (`invalid_argument`, `resource_exhausted`, `unauthenticated`, ...).
#[derive(Debug, Clone, Hash, PartialEq, Eq, EncodeLabelSet)]
pub struct RejectedLabels {
    pub reason: &'static str,
}

/// Calls refused with an error before any answer (the trailers-only responses: bad requests,
/// missing tokens, a full service), by status code.
pub type RejectedCalls = Family<RejectedLabels, Counter>;

/// The snake-case name of a gRPC status code.
pub fn code_name(code: tonic::Code) -> &'static str {
    use tonic::Code;
    match code {
        Code::Ok => "ok",
        Code::Cancelled => "cancelled",
        Code::Unknown => "unknown",
        Code::InvalidArgument => "invalid_argument",
        Code::DeadlineExceeded => "deadline_exceeded",
        Code::NotFound => "not_found",
        Code::AlreadyExists => "already_exists",
        Code::PermissionDenied => "permission_denied",
        Code::ResourceExhausted => "resource_exhausted",
        Code::FailedPrecondition => "failed_precondition",
        Code::Aborted => "aborted",
        Code::OutOfRange => "out_of_range",
        Code::Unimplemented => "unimplemented",
        Code::Internal => "internal",
        Code::Unavailable => "unavailable",
        Code::DataLoss => "data_loss",
        Code::Unauthenticated => "unauthenticated",
    }
}

/// The process's own numbers, read when scraped.
#[derive(Debug, Clone, Default)]
pub struct ProcessMetrics {
    resident: Gauge,
    virtual_size: Gauge,
    threads: Gauge,
}

impl ProcessMetrics {
    /// Register `process_resident_memory_bytes`, `process_virtual_memory_bytes` and
    /// `process_threads` (the names Prometheus' own clients use).
    pub fn register(registry: &mut Registry) -> ProcessMetrics {
        let metrics = ProcessMetrics::default();
        registry.register(
            "process_resident_memory_bytes",
            "Resident memory size in bytes",
            metrics.resident.clone(),
        );
        registry.register(
            "process_virtual_memory_bytes",
            "Virtual memory size in bytes",
            metrics.virtual_size.clone(),
        );
        registry.register(
            "process_threads",
            "Operating system threads of the process",
            metrics.threads.clone(),
        );
        metrics
    }

    /// Read them now (from /proc/self/status; where there is none they stay 0).
    pub fn refresh(&self) {
        let Ok(status) = std::fs::read_to_string("/proc/self/status") else {
            return;
        };
        let field = |name: &str| {
            status
                .lines()
                .find_map(|line| line.strip_prefix(name))
                .and_then(|rest| rest.split_whitespace().next())
                .and_then(|number| number.parse::<i64>().ok())
        };
        if let Some(kib) = field("VmRSS:") {
            self.resident.set(kib.saturating_mul(1024));
        }
        if let Some(kib) = field("VmSize:") {
            self.virtual_size.set(kib.saturating_mul(1024));
        }
        if let Some(threads) = field("Threads:") {
            self.threads.set(threads);
        }
    }
}

/// Encode a registry in the text format Prometheus scrapes (OpenMetrics).
pub fn encode(registry: &Registry) -> String {
    let mut text = String::new();
    // Writing into a String cannot fail.
    let _ = prometheus_client::encoding::text::encode(&mut text, registry);
    text
}

/// The content type of [`encode`]'s text.
pub const METRICS_CONTENT_TYPE: &str = "application/openmetrics-text; version=1.0.0; charset=utf-8";

/// Requests one HTTP server of the system answers at once; more get 503 at once (a flood of
/// page or scrape requests costs the gRPC service beside it a bounded share).
pub const HTTP_CONCURRENT_REQUESTS: usize = 32;

/// The longest one HTTP request may take before it is answered 408.
pub const HTTP_REQUEST_TIMEOUT: Duration = Duration::from_secs(10);

/// Requests one HTTP server of the system answers per second, in bursts of up to as many;
/// more get 503 at once. A job page polls twice a second: a hundred open pages fit.
pub const HTTP_REQUESTS_PER_SECOND: f64 = 200.0;

/// A token bucket: [`HTTP_REQUESTS_PER_SECOND`] tokens a second, as many at most.
#[derive(Debug)]
struct Bucket {
    tokens: f64,
    filled: std::time::Instant,
}

impl Bucket {
    fn take(&mut self) -> bool {
        let now = std::time::Instant::now();
        let refill = now.duration_since(self.filled).as_secs_f64() * HTTP_REQUESTS_PER_SECOND;
        self.tokens = (self.tokens + refill).min(HTTP_REQUESTS_PER_SECOND);
        self.filled = now;
        if self.tokens >= 1.0 {
            self.tokens -= 1.0;
            true
        } else {
            false
        }
    }
}

/// `router` with the bounds every HTTP server of the system keeps: at most
/// [`HTTP_REQUESTS_PER_SECOND`] requests a second and [`HTTP_CONCURRENT_REQUESTS`] at once
/// (the rest answered 503 at once), each within [`HTTP_REQUEST_TIMEOUT`]. A flood of requests
/// thus costs the gRPC service beside it a bounded share of the machine.
pub fn bounded(router: axum::Router) -> axum::Router {
    use axum::error_handling::HandleErrorLayer;
    use axum::http::StatusCode;
    use axum::response::IntoResponse;
    use tower::ServiceBuilder;
    let bucket = Arc::new(std::sync::Mutex::new(Bucket {
        tokens: HTTP_REQUESTS_PER_SECOND,
        filled: std::time::Instant::now(),
    }));
    let rate = axum::middleware::from_fn(
        move |request: axum::extract::Request, next: axum::middleware::Next| {
            let admitted = bucket
                .lock()
                .unwrap_or_else(|poisoned| poisoned.into_inner())
                .take();
            async move {
                if admitted {
                    next.run(request).await
                } else {
                    (
                        StatusCode::SERVICE_UNAVAILABLE,
                        "too many requests: try again shortly\n",
                    )
                        .into_response()
                }
            }
        },
    );
    router.layer(rate).layer(
        ServiceBuilder::new()
            .layer(HandleErrorLayer::new(|error: tower::BoxError| async move {
                if error.is::<tower::timeout::error::Elapsed>() {
                    (StatusCode::REQUEST_TIMEOUT, "the request took too long\n")
                } else {
                    (
                        StatusCode::SERVICE_UNAVAILABLE,
                        "too many requests at once: try again shortly\n",
                    )
                }
            }))
            .load_shed()
            .concurrency_limit(HTTP_CONCURRENT_REQUESTS)
            .timeout(HTTP_REQUEST_TIMEOUT),
    )
}

/// Serve `GET /metrics` on `listener` until `shutdown`, in a task of its own (a failure is
/// logged): `scrape` renders the text each time.
pub fn spawn_metrics(
    listener: tokio::net::TcpListener,
    scrape: Arc<dyn Fn() -> String + Send + Sync>,
    shutdown: impl Future<Output = ()> + Send + 'static,
) -> tokio::task::JoinHandle<()> {
    use axum::http::header::CONTENT_TYPE;
    let router = axum::Router::new().route(
        "/metrics",
        axum::routing::get(move || {
            let scrape = scrape.clone();
            async move { ([(CONTENT_TYPE, METRICS_CONTENT_TYPE)], scrape()) }
        }),
    );
    tokio::spawn(async move {
        let served = axum::serve(listener, bounded(router))
            .with_graceful_shutdown(shutdown)
            .await;
        if let Err(error) = served {
            tracing::error!(%error, "the metrics endpoint stopped");
        }
    })
}

/// Whether a server may listen on `address` as configured: a non-loopback address needs a
/// token unless the operator said `--insecure-no-auth` (the one check of every listener that
/// serves jobs).
pub fn check_exposure(
    address: std::net::SocketAddr,
    token_required: bool,
    insecure_no_auth: bool,
) -> Result<(), String> {
    if address.ip().is_loopback() || token_required || insecure_no_auth {
        return Ok(());
    }
    Err(format!(
        "refusing to serve on {address} without a token: anyone who reaches it could run and read jobs. Give a token (--token-file or GRASP_TOKEN), listen on a loopback address (127.0.0.1), or pass --insecure-no-auth on a network you trust"
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn log_formats_parse_and_others_are_named() {
        assert_eq!("text".parse(), Ok(LogFormat::Text));
        assert_eq!("json".parse(), Ok(LogFormat::Json));
        let error = "yaml".parse::<LogFormat>().unwrap_err();
        assert!(
            error.contains("yaml") && error.contains("text or json"),
            "{error}"
        );
    }

    #[test]
    fn spans_carry_the_rpc_names_and_the_call_tags() {
        let mut request = tonic::Request::new(());
        tag_call(&mut request, "job-1", 250, 2);
        let metadata = request.metadata();
        assert_eq!(metadata.get(JOB_METADATA).unwrap(), "job-1");
        assert_eq!(metadata.get(SHARD_METADATA).unwrap(), "250");
        assert_eq!(metadata.get(ATTEMPT_METADATA).unwrap(), "2");
        // A job id that is not valid metadata is left out, the call still tagged otherwise.
        let mut request = tonic::Request::new(());
        tag_call(&mut request, "bad\nid", 0, 1);
        assert!(request.metadata().get(JOB_METADATA).is_none());
        assert_eq!(request.metadata().get(ATTEMPT_METADATA).unwrap(), "1");
    }

    #[test]
    fn exposure_needs_a_token_or_loopback_or_an_explicit_opt_out() {
        let loopback: std::net::SocketAddr = "127.0.0.1:50050".parse().unwrap();
        let v6_loopback: std::net::SocketAddr = "[::1]:50050".parse().unwrap();
        let any: std::net::SocketAddr = "0.0.0.0:50050".parse().unwrap();
        assert!(check_exposure(loopback, false, false).is_ok());
        assert!(check_exposure(v6_loopback, false, false).is_ok());
        assert!(check_exposure(any, true, false).is_ok());
        assert!(check_exposure(any, false, true).is_ok());
        let refused = check_exposure(any, false, false).unwrap_err();
        assert!(
            refused.contains("0.0.0.0:50050") && refused.contains("--insecure-no-auth"),
            "{refused}"
        );
    }

    #[test]
    fn process_memory_is_read_and_encoded() {
        let mut registry = Registry::default();
        let process = ProcessMetrics::register(&mut registry);
        process.refresh();
        let text = encode(&registry);
        let resident = text
            .lines()
            .find_map(|l| l.strip_prefix("process_resident_memory_bytes "))
            .and_then(|v| v.parse::<i64>().ok())
            .expect("the resident memory line");
        if cfg!(target_os = "linux") {
            assert!(resident > 1024 * 1024, "{text}");
        }
        assert!(text.ends_with("# EOF\n"), "{text}");
    }
}
