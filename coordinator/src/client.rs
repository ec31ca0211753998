//! A typed client of the Coordinator service's v2 API: connect, submit a plan or a simulation,
//! follow its stream to the result (the matrix by its own streamed call), ask for a job's
//! state, cancel it. `grasp plan --coordinator`, `grasp simulate --coordinator` and the Python
//! package all stand on it; it prints nothing and every failure is a [`ClientError`].
//!
//! ```no_run
//! # async fn run(request: grasp_proto::v2::SubmitPlanRequest) -> Result<(), grasp_coordinator::client::ClientError> {
//! use grasp_coordinator::client::{Client, Ended, Submission};
//! let mut client = Client::connect("http://127.0.0.1:50050", None, None).await?;
//! let job = client.submit(Submission::Plan(Box::new(request))).await?;
//! let followed = client.follow(job, &|p| eprintln!("{} of {}", p.evaluated, p.total)).await?;
//! if let Ended::Plan { result, .. } = followed.ended {
//!     println!("Q* = {}", result.q_star);
//! }
//! # Ok(()) }
//! ```

use std::future::Future;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use grasp_core::plan::{Progress, Stop, SuccessMatrix};
use grasp_proto::auth::{AddToken, BadToken};
use grasp_proto::convert::InvalidMessage;
use grasp_proto::convert::v2::MatrixAssembly;
use grasp_proto::serve::{BadAddress, ClientTls};
use grasp_proto::v2;
use grasp_proto::v2::coordinator_client::CoordinatorClient;
use tonic::Status;
use tonic::service::interceptor::InterceptedService;
use tonic::transport::Channel;

/// How long connecting to a coordinator may take.
const CONNECT_TIMEOUT: Duration = Duration::from_secs(10);

/// Largest message the client accepts: a result with its files and a large candidate set.
const MAX_DECODING_BYTES: usize = 256 * 1024 * 1024;

/// What can go wrong talking to a coordinator.
#[derive(Debug, thiserror::Error)]
pub enum ClientError {
    /// The address is not one a client can connect to (the caller's input).
    #[error(transparent)]
    BadAddress(#[from] BadAddress),
    /// The token cannot travel in a header (the caller's input).
    #[error(transparent)]
    BadToken(#[from] BadToken),
    #[error("cannot reach the coordinator at {url}")]
    Unreachable {
        url: String,
        source: tonic::transport::Error,
    },
    /// The coordinator answered a call with an error status.
    #[error("{what}: {}", status.message())]
    Status { what: String, status: Status },
    /// The job ended without a result.
    #[error("job {job_id} failed: {}", error.message)]
    JobFailed { job_id: String, error: v2::JobError },
    /// The stream ended before the job did.
    #[error("the coordinator closed job {job_id} without a result")]
    NoResult { job_id: String },
    /// An answer that is not what the call asks for.
    #[error("job {job_id}: the coordinator answered with {what}")]
    Unexpected { job_id: String, what: &'static str },
    #[error("job {job_id}: the matrix came back broken: {source}")]
    BrokenMatrix {
        job_id: String,
        source: InvalidMessage,
    },
    #[error("cannot start the async runtime")]
    Runtime(#[source] std::io::Error),
    /// The caller stopped following ([`Stop`]); the job, if it had been named, was cancelled
    /// when `cancelled` says so (it may have ended first, or the coordinator been away).
    #[error("{}", stopped_message(job_id.as_deref(), *cancelled))]
    Stopped {
        job_id: Option<String>,
        cancelled: bool,
    },
}

fn stopped_message(job_id: Option<&str>, cancelled: bool) -> String {
    match (job_id, cancelled) {
        (Some(id), true) => format!("stopped: job {id} was cancelled"),
        (Some(id), false) => format!(
            "stopped: job {id} could not be cancelled (it had ended, or the coordinator was away)"
        ),
        (None, _) => "stopped before the coordinator named the job".to_owned(),
    }
}

impl ClientError {
    /// Whether the coordinator went away (unreachable, a stream that broke, a coordinator
    /// shutting down): the same call may succeed once it is back.
    pub fn is_lost(&self) -> bool {
        match self {
            ClientError::Unreachable { .. } | ClientError::NoResult { .. } => true,
            ClientError::Status { status, .. } => matches!(
                status.code(),
                tonic::Code::Unavailable | tonic::Code::Unknown | tonic::Code::Cancelled
            ),
            _ => false,
        }
    }

    /// Whether the caller's own input is wrong (an address or a token that cannot be used),
    /// rather than a server that cannot be reached or refused.
    pub fn is_input(&self) -> bool {
        matches!(self, ClientError::BadAddress(_) | ClientError::BadToken(_))
    }

    fn status(what: impl Into<String>) -> impl FnOnce(Status) -> ClientError {
        let what = what.into();
        move |status| ClientError::Status { what, status }
    }
}

/// A job for a coordinator.
#[derive(Debug, Clone)]
pub enum Submission {
    Plan(Box<v2::SubmitPlanRequest>),
    Simulation(Box<v2::SubmitSimulationRequest>),
}

/// A submitted job: its id (to [`Client::get`] or [`Client::cancel`] it) and its event
/// stream, to [`Client::follow`].
pub struct Job {
    id: String,
    /// The event that named the job, not yet followed.
    first: Option<v2::JobEvent>,
    events: tonic::Streaming<v2::JobEvent>,
}

impl Job {
    /// The coordinator's id of the job.
    pub fn id(&self) -> &str {
        &self.id
    }
}

/// How a followed job ended.
pub enum Ended {
    /// A plan's result, and its matrix when the request kept it.
    Plan {
        result: Box<v2::PlanResult>,
        matrix: Option<SuccessMatrix>,
    },
    Simulation(Box<v2::SimulationResult>),
}

/// A job followed to its end.
pub struct Followed {
    pub job_id: String,
    pub ended: Ended,
}

/// A connection to one coordinator.
pub struct Client {
    inner: CoordinatorClient<InterceptedService<Channel, AddToken>>,
}

impl Client {
    /// Connect to the coordinator at `url` (`http://host:port`, `https://` with `tls`), every
    /// call carrying `token` as its bearer token.
    pub async fn connect(
        url: &str,
        token: Option<&str>,
        tls: Option<&ClientTls>,
    ) -> Result<Client, ClientError> {
        let endpoint = grasp_proto::serve::endpoint(url, tls, CONNECT_TIMEOUT)?;
        let token = AddToken::new(token)?;
        let channel = endpoint
            .connect()
            .await
            .map_err(|source| ClientError::Unreachable {
                url: url.to_owned(),
                source,
            })?;
        let inner = CoordinatorClient::with_interceptor(channel, token)
            .max_decoding_message_size(MAX_DECODING_BYTES);
        Ok(Client { inner })
    }

    /// Submit a job; the coordinator admits or refuses it before any work, and names it in
    /// its first event.
    pub async fn submit(&mut self, submission: Submission) -> Result<Job, ClientError> {
        let submitted = match submission {
            Submission::Plan(request) => self.inner.submit_plan(*request).await,
            Submission::Simulation(request) => self.inner.submit_simulation(*request).await,
        };
        let mut events = submitted
            .map_err(ClientError::status("the coordinator refused the job"))?
            .into_inner();
        let first = events
            .message()
            .await
            .map_err(ClientError::status("lost the job stream"))?
            .ok_or_else(|| ClientError::NoResult {
                job_id: String::new(),
            })?;
        Ok(Job {
            id: first.job_id.clone(),
            first: Some(first),
            events,
        })
    }

    /// Follow a job by its id from its state now (WatchJob): a job submitted by another
    /// client, or one whose stream was lost.
    pub async fn watch(&mut self, job_id: &str) -> Result<Job, ClientError> {
        let request = v2::GetJobRequest {
            job_id: job_id.to_owned(),
        };
        let events = self
            .inner
            .watch_job(request)
            .await
            .map_err(ClientError::status(format!("cannot follow job {job_id}")))?
            .into_inner();
        Ok(Job {
            id: job_id.to_owned(),
            first: None,
            events,
        })
    }

    /// The stored jobs a request selects, newest first.
    pub async fn list(
        &mut self,
        request: v2::ListJobsRequest,
    ) -> Result<Vec<v2::JobSummary>, ClientError> {
        let answer = self.inner.list_jobs(request).await;
        Ok(answer
            .map_err(ClientError::status("cannot list the jobs"))?
            .into_inner()
            .jobs)
    }

    /// Follow a submitted (or watched) job to its end, telling `on_progress` each step; a plan
    /// that kept its matrix has it streamed back too.
    pub async fn follow(
        &mut self,
        mut job: Job,
        on_progress: &(dyn Fn(Progress) + Sync),
    ) -> Result<Followed, ClientError> {
        let job_id = std::mem::take(&mut job.id);
        loop {
            let message = match job.first.take() {
                Some(first) => first,
                None => match job.events.message().await {
                    Ok(Some(message)) => message,
                    Ok(None) => return Err(ClientError::NoResult { job_id }),
                    Err(status) => return Err(ClientError::status("lost the job stream")(status)),
                },
            };
            let ended = match message.event {
                Some(v2::job_event::Event::Progress(p)) => {
                    on_progress(Progress {
                        evaluated: p.evaluated,
                        total: p.total,
                    });
                    continue;
                }
                Some(v2::job_event::Event::Plan(result)) => {
                    let matrix = match result.matrix_kept {
                        true => Some(self.matrix(&job_id).await?),
                        false => None,
                    };
                    Ended::Plan {
                        result: Box::new(result),
                        matrix,
                    }
                }
                Some(v2::job_event::Event::Simulation(result)) => {
                    Ended::Simulation(Box::new(result))
                }
                Some(v2::job_event::Event::Error(error)) => {
                    return Err(ClientError::JobFailed { job_id, error });
                }
                None => continue,
            };
            return Ok(Followed { job_id, ended });
        }
    }

    /// A job's state now.
    pub async fn get(&mut self, job_id: &str) -> Result<v2::Job, ClientError> {
        let request = v2::GetJobRequest {
            job_id: job_id.to_owned(),
        };
        let answer = self.inner.get_job(request).await;
        Ok(answer
            .map_err(ClientError::status(format!("cannot read job {job_id}")))?
            .into_inner())
    }

    /// Cancel a job: `false` when it had already ended.
    pub async fn cancel(&mut self, job_id: &str) -> Result<bool, ClientError> {
        let request = v2::CancelJobRequest {
            job_id: job_id.to_owned(),
        };
        let answer = self.inner.cancel_job(request).await;
        Ok(answer
            .map_err(ClientError::status(format!("cannot cancel job {job_id}")))?
            .into_inner()
            .cancelled)
    }

    /// A finished plan's success matrix, by StreamMatrix, checked whole.
    pub async fn matrix(&mut self, job_id: &str) -> Result<SuccessMatrix, ClientError> {
        let lost = || ClientError::status(format!("cannot read job {job_id}'s matrix"));
        let request = v2::StreamMatrixRequest {
            job_id: job_id.to_owned(),
        };
        let mut chunks = self
            .inner
            .stream_matrix(request)
            .await
            .map_err(lost())?
            .into_inner();
        let broken = |source| ClientError::BrokenMatrix {
            job_id: job_id.to_owned(),
            source,
        };
        let mut assembly = MatrixAssembly::default();
        while let Some(chunk) = chunks.message().await.map_err(lost())? {
            assembly.push(chunk).map_err(broken)?;
        }
        assembly.finish().map_err(broken)
    }
}

/// How long a client keeps trying to reach a coordinator that went away, by default.
pub const DEFAULT_RECONNECT_FOR: Duration = Duration::from_secs(60);

/// The pause between two attempts to reach a coordinator that went away: growing to 2 s.
const RECONNECT_PAUSE: Duration = Duration::from_millis(250);

/// A coordinator to follow a job on from a program that is not async: where it is, how to
/// reach it, how long to keep trying it after it went away, and what stops the following.
#[derive(Clone, Copy)]
pub struct Following<'a> {
    pub url: &'a str,
    pub token: Option<&'a str>,
    pub tls: Option<&'a ClientTls>,
    /// How long to keep trying a coordinator that went away (from when it went).
    pub reconnect_for: Duration,
    /// When requested, the job is cancelled and the call ends with [`ClientError::Stopped`].
    pub stop: &'a Stop,
}

/// Connect, submit and follow to the end on a runtime of its own: for programs that are not
/// async (the command line, the Python package). A coordinator that goes away (restarted,
/// say) is tried again for up to `reconnect_for` from when it went: the same submission goes
/// again, and its request id (give one) makes it follow the same job, resumed from the
/// coordinator's store, to the same result.
pub fn submit_and_follow(
    following: Following<'_>,
    submission: Submission,
    on_progress: &(dyn Fn(Progress) + Sync),
) -> Result<Followed, ClientError> {
    let Following {
        url, token, tls, ..
    } = following;
    reconnecting(following, |named| {
        let submission = submission.clone();
        async move {
            let mut client = Client::connect(url, token, tls).await?;
            let job = client.submit(submission).await?;
            name(&named, job.id());
            client.follow(job, on_progress).await
        }
    })
}

/// Follow a job by its id to its end on a runtime of its own (`grasp jobs follow`), trying a
/// coordinator that went away again for up to `reconnect_for`.
pub fn watch_and_follow(
    following: Following<'_>,
    job_id: &str,
    on_progress: &(dyn Fn(Progress) + Sync),
) -> Result<Followed, ClientError> {
    let Following {
        url, token, tls, ..
    } = following;
    reconnecting(following, |named| async move {
        let mut client = Client::connect(url, token, tls).await?;
        let job = client.watch(job_id).await?;
        name(&named, job_id);
        client.follow(job, on_progress).await
    })
}

/// The job an attempt reached, once the coordinator named it.
type Named = Arc<Mutex<Option<String>>>;

fn name(named: &Named, job_id: &str) {
    *named.lock().unwrap_or_else(|e| e.into_inner()) = Some(job_id.to_owned());
}

/// How often a stop request is looked at while waiting.
const STOP_POLL: Duration = Duration::from_millis(20);

/// Resolves once `stop` is requested (looked at every 20 ms).
pub async fn requested(stop: &Stop) {
    while !stop.is_requested() {
        tokio::time::sleep(STOP_POLL).await;
    }
}

/// Run `attempt` on a runtime of its own until it ends other than with a lost coordinator,
/// or the coordinator has been lost for `reconnect_for` (counted from when it went; an
/// attempt that reached it, naming its job, starts the count again), or the stop is
/// requested (the named job is then cancelled). One never reached fails at once.
fn reconnecting<F: Future<Output = Result<Followed, ClientError>>>(
    following: Following<'_>,
    attempt: impl Fn(Named) -> F,
) -> Result<Followed, ClientError> {
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
        .map_err(ClientError::Runtime)?;
    runtime.block_on(async {
        let mut lost_since: Option<tokio::time::Instant> = None;
        let mut pause = RECONNECT_PAUSE;
        let mut job_id: Option<String> = None;
        loop {
            let named: Named = Arc::default();
            let ended = tokio::select! {
                ended = attempt(named.clone()) => ended,
                () = requested(following.stop) => {
                    let id = named.lock().unwrap_or_else(|e| e.into_inner()).take().or(job_id);
                    return Err(cancel_stopped(following, id).await);
                }
            };
            if let Some(id) = named.lock().unwrap_or_else(|e| e.into_inner()).take() {
                // It was back: a later outage has its own time.
                job_id = Some(id);
                lost_since = None;
                pause = RECONNECT_PAUSE;
            }
            match ended {
                // A coordinator never reached did not go away: it is not there (a wrong
                // address, say), and waiting would only hide it.
                Err(error) if error.is_lost() && job_id.is_some() => {
                    let since = *lost_since.get_or_insert_with(tokio::time::Instant::now);
                    if since.elapsed() >= following.reconnect_for {
                        return Err(error);
                    }
                    tokio::select! {
                        () = tokio::time::sleep(pause) => {}
                        () = requested(following.stop) => {
                            return Err(cancel_stopped(following, job_id).await);
                        }
                    }
                    pause = (pause * 2).min(Duration::from_secs(2));
                }
                ended => return ended,
            }
        }
    })
}

/// How long cancelling a stopped job may take.
const CANCEL_TIMEOUT: Duration = Duration::from_secs(10);

/// Cancel the job a stopped caller followed, if it was named (bounded by [`CANCEL_TIMEOUT`]).
async fn cancel_stopped(following: Following<'_>, job_id: Option<String>) -> ClientError {
    let Some(id) = job_id else {
        return ClientError::Stopped {
            job_id: None,
            cancelled: false,
        };
    };
    let cancel = async {
        let mut client = Client::connect(following.url, following.token, following.tls).await?;
        client.cancel(&id).await
    };
    let cancelled = matches!(
        tokio::time::timeout(CANCEL_TIMEOUT, cancel).await,
        Ok(Ok(true))
    );
    ClientError::Stopped {
        job_id: Some(id),
        cancelled,
    }
}
