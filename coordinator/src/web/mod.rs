//! The job page: a coordinator's jobs, their live progress and its workers' health, and for a
//! finished plan its whisker diagram, its best grasp drawn on the part, Q with its bound and
//! its files, served over HTTP beside the gRPC API (`grasp coordinator --http-listen`).
//!
//! The page itself (`index.html`, `app.js`, `style.css`, compiled into the binary) holds no
//! data and needs no token; everything under `/api/` reads the same job table and store as
//! the gRPC API and needs the coordinator's token, as `authorization: Bearer <token>`. The
//! page takes the token from its address's fragment (`/#token=...`), which browsers never
//! send to a server or write in its logs, and polls `/api/overview` every second.
//!
//! ```text
//!   GET /                          the page          GET /api/overview       jobs + workers
//!   GET /app.js, /style.css        its assets        GET /api/jobs/ID        one job's state
//!   GET /api/jobs/ID/result.json   the result file   GET /api/jobs/ID/whisker.svg
//!   GET /api/jobs/ID/matrix        the success matrix (when the job kept it)
//!   GET /api/jobs/ID/simulation.json
//! ```
//!
//! Every request is bounded ([`grasp_proto::observe::bounded`]): a flood of page requests gets
//! 503s, not the gRPC service's share of the machine.

use std::future::Future;
use std::sync::{Arc, Mutex};

use axum::Json;
use axum::extract::{Path, Request, State};
use axum::http::{HeaderValue, StatusCode, header};
use axum::middleware::Next;
use axum::response::{IntoResponse, Response};
use axum::routing::get;
use grasp_proto::auth::RequireToken;
use serde::Serialize;

use crate::service::{CoordinatorService, JobView};
use crate::store::{JobFilter, JobSummary};

const INDEX_HTML: &str = include_str!("index.html");
const APP_JS: &str = include_str!("app.js");
const STYLE_CSS: &str = include_str!("style.css");

/// Jobs the overview lists, newest first.
pub const LISTED_JOBS: usize = 50;

/// The longest job id looked up (ids are `job-` and 32 hex digits).
const MAX_JOB_ID_BYTES: usize = 64;

#[derive(Clone)]
struct Page {
    service: CoordinatorService,
    token: RequireToken,
    /// The last overview made.
    overview: Arc<Mutex<Option<MadeOverview>>>,
}

/// An overview's body, when it was made, and the service's job events then.
struct MadeOverview {
    at: std::time::Instant,
    events: u64,
    body: axum::body::Bytes,
}

/// How long one overview answers every poller.
const OVERVIEW_FRESH: std::time::Duration = std::time::Duration::from_millis(250);

/// Serve the job page on `listener` until `shutdown`.
pub async fn serve(
    listener: tokio::net::TcpListener,
    service: CoordinatorService,
    token: RequireToken,
    shutdown: impl Future<Output = ()> + Send + 'static,
) -> std::io::Result<()> {
    axum::serve(listener, router(service, token))
        .with_graceful_shutdown(shutdown)
        .await
}

/// The page's routes, bounded.
pub fn router(service: CoordinatorService, token: RequireToken) -> axum::Router {
    let page = Page {
        service,
        token,
        overview: Arc::default(),
    };
    let api = axum::Router::new()
        .route("/api/overview", get(overview))
        .route("/api/jobs/{id}", get(job))
        .route("/api/jobs/{id}/{file}", get(job_file))
        .route_layer(axum::middleware::from_fn_with_state(
            page.clone(),
            authorize,
        ))
        .with_state(page);
    let assets = axum::Router::new()
        .route(
            "/",
            get(|| async { asset("text/html; charset=utf-8", INDEX_HTML) }),
        )
        .route(
            "/app.js",
            get(|| async { asset("text/javascript; charset=utf-8", APP_JS) }),
        )
        .route(
            "/style.css",
            get(|| async { asset("text/css; charset=utf-8", STYLE_CSS) }),
        );
    grasp_proto::observe::bounded(
        assets
            .merge(api)
            .fallback(|| async { problem(StatusCode::NOT_FOUND, "no such page".to_owned()) }),
    )
}

fn asset(content_type: &'static str, body: &'static str) -> Response {
    (
        [
            (header::CONTENT_TYPE, content_type),
            // The page runs only its own script and loads only its own data.
            (
                header::CONTENT_SECURITY_POLICY,
                "default-src 'self'; img-src 'self' blob: data:; connect-src 'self' blob:; object-src 'none'; frame-ancestors 'none'",
            ),
            (header::X_CONTENT_TYPE_OPTIONS, "nosniff"),
        ],
        body,
    )
        .into_response()
}

/// An error answer: its status and a JSON body naming the problem.
fn problem(status: StatusCode, message: String) -> Response {
    #[derive(Serialize)]
    struct Problem {
        error: String,
    }
    (status, Json(Problem { error: message })).into_response()
}

async fn authorize(State(page): State<Page>, request: Request, next: Next) -> Response {
    let header = request
        .headers()
        .get(header::AUTHORIZATION)
        .map(HeaderValue::as_bytes);
    match page.token.authorize(header) {
        Ok(()) => next.run(request).await,
        Err(status) => {
            let mut response = problem(StatusCode::UNAUTHORIZED, status.message().to_owned());
            response
                .headers_mut()
                .insert(header::WWW_AUTHENTICATE, HeaderValue::from_static("Bearer"));
            response
        }
    }
}

/// A gRPC status as the page's HTTP status.
fn from_status(status: tonic::Status) -> Response {
    let code = match status.code() {
        tonic::Code::NotFound => StatusCode::NOT_FOUND,
        tonic::Code::Unavailable => StatusCode::SERVICE_UNAVAILABLE,
        tonic::Code::InvalidArgument => StatusCode::BAD_REQUEST,
        _ => StatusCode::INTERNAL_SERVER_ERROR,
    };
    problem(code, status.message().to_owned())
}

#[derive(Serialize)]
struct JobRow {
    id: String,
    kind: &'static str,
    state: &'static str,
    part: String,
    submitted_ms: i64,
    ended_ms: Option<i64>,
    evaluated: u64,
    total: u64,
}

impl From<JobSummary> for JobRow {
    fn from(summary: JobSummary) -> JobRow {
        JobRow {
            id: summary.id,
            kind: summary.kind.name(),
            state: summary.state.name(),
            part: summary.part_name,
            submitted_ms: summary.submitted_ms,
            ended_ms: summary.ended_ms,
            evaluated: summary.evaluated,
            total: summary.total,
        }
    }
}

#[derive(Serialize)]
struct WorkerRow {
    address: String,
    health: &'static str,
    reason: Option<String>,
    busy_slots: usize,
    slots: usize,
}

#[derive(Serialize)]
struct Overview {
    version: &'static str,
    jobs: Vec<JobRow>,
    workers: Vec<WorkerRow>,
}

async fn overview(State(page): State<Page>) -> Response {
    // One answer serves every poller for a moment: a hundred open pages (or a flood) cost
    // the store one listing per OVERVIEW_FRESH, not one per request.
    // A job admitted or ended since makes it stale at once: a client that has just
    // submitted a job, or seen it end, finds it so in the next overview.
    let events = page.service.job_events();
    let cached = page
        .overview
        .lock()
        .unwrap_or_else(|poisoned| poisoned.into_inner())
        .as_ref()
        .filter(|made| made.events == events && made.at.elapsed() < OVERVIEW_FRESH)
        .map(|made| made.body.clone());
    let body = match cached {
        Some(body) => body,
        None => match fresh_overview(&page).await {
            Ok(body) => {
                *page
                    .overview
                    .lock()
                    .unwrap_or_else(|poisoned| poisoned.into_inner()) = Some(MadeOverview {
                    at: std::time::Instant::now(),
                    events,
                    body: body.clone(),
                });
                body
            }
            Err(response) => return response,
        },
    };
    ([(header::CONTENT_TYPE, "application/json")], body).into_response()
}

async fn fresh_overview(page: &Page) -> Result<axum::body::Bytes, Response> {
    let filter = JobFilter {
        limit: Some(LISTED_JOBS),
        ..JobFilter::default()
    };
    let service = page.service.clone();
    // The store is SQLite: read it off the runtime's threads.
    let listed = tokio::task::spawn_blocking(move || service.list(&filter)).await;
    let jobs = match listed {
        Ok(Ok(jobs)) => jobs,
        Ok(Err(status)) => return Err(from_status(status)),
        Err(error) => {
            return Err(problem(
                StatusCode::INTERNAL_SERVER_ERROR,
                error.to_string(),
            ));
        }
    };
    let workers = page
        .service
        .workers()
        .into_iter()
        .map(|worker| WorkerRow {
            address: worker.address,
            health: worker.health.name(),
            reason: worker.reason,
            busy_slots: worker.busy_slots,
            slots: worker.slots,
        })
        .collect();
    let overview = Overview {
        version: env!("CARGO_PKG_VERSION"),
        jobs: jobs.into_iter().map(JobRow::from).collect(),
        workers,
    };
    serde_json::to_vec(&overview)
        .map(axum::body::Bytes::from)
        .map_err(|error| problem(StatusCode::INTERNAL_SERVER_ERROR, error.to_string()))
}

/// The job `id` names, or the answer saying why there is none.
async fn find(page: &Page, id: String) -> Result<JobView, Response> {
    if id.len() > MAX_JOB_ID_BYTES {
        return Err(problem(StatusCode::NOT_FOUND, "no such job".to_owned()));
    }
    let service = page.service.clone();
    match tokio::task::spawn_blocking(move || service.job_view(&id)).await {
        Ok(Ok(view)) => Ok(view),
        Ok(Err(status)) => Err(from_status(status)),
        Err(error) => Err(problem(
            StatusCode::INTERNAL_SERVER_ERROR,
            error.to_string(),
        )),
    }
}

async fn job(State(page): State<Page>, Path(id): Path<String>) -> Response {
    match find(&page, id).await {
        Ok(view) => Json(view).into_response(),
        Err(response) => response,
    }
}

/// One of a finished job's files (`result.json`, `whisker.svg`, `matrix`,
/// `simulation.json`), for download.
async fn job_file(State(page): State<Page>, Path((id, name)): Path<(String, String)>) -> Response {
    let view = match find(&page, id.clone()).await {
        Ok(view) => view,
        Err(response) => return response,
    };
    let (content_type, download, body, missing) = match name.as_str() {
        "result.json" => (
            "application/json",
            "result.json",
            view.result_json().map(|text| text.as_bytes().to_vec()),
            "result (yet)",
        ),
        "whisker.svg" => (
            "image/svg+xml",
            "whisker.svg",
            view.whisker_svg().map(|text| text.as_bytes().to_vec()),
            "whisker diagram (yet)",
        ),
        "matrix" => (
            "application/octet-stream",
            "matrix.bin",
            view.matrix_file(),
            "success matrix (it is kept when a plan asks for it)",
        ),
        "simulation.json" => (
            "application/json",
            "simulation.json",
            view.simulation_json().map(|text| text.as_bytes().to_vec()),
            "simulation result (yet)",
        ),
        _ => return problem(StatusCode::NOT_FOUND, format!("jobs have no file {name:?}")),
    };
    let Some(body) = body else {
        return problem(StatusCode::NOT_FOUND, format!("job {id} has no {missing}"));
    };
    let mut response = ([(header::CONTENT_TYPE, content_type)], body).into_response();
    if let Ok(value) = HeaderValue::from_str(&format!("attachment; filename=\"{id}-{download}\"")) {
        response
            .headers_mut()
            .insert(header::CONTENT_DISPOSITION, value);
    }
    response
}
