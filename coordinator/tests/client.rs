//! The library's v2 client against a real Coordinator service and worker, both served in this
//! process on `127.0.0.1:0` (the mini-redis way): submit and follow to the in-process result,
//! the matrix streamed back, a job's state and its cancellation, and each kind of failure.

use std::sync::{Arc, Mutex};
use std::time::Duration;

use grasp_coordinator::client::{
    Client, ClientError, Ended, Following, Submission, submit_and_follow,
};
use grasp_coordinator::scheduler::{ClusterConfig, WorkerSource};
use grasp_coordinator::service::{ServeConfig, ServiceLimits};
use grasp_coordinator::store::{Store, StoreLocation};
use grasp_core::part::Part;
use grasp_core::plan::{PlanConfig, PlanOutputs, Stop, plan};
use grasp_proto::convert::v2::{parameters_to_wire, part_to_wire};
use grasp_proto::v2;
use grasp_worker::WorkerConfig;
use tokio::sync::oneshot;

fn part() -> Part {
    Part::from_json_str(r#"{"name":"l","vertices":[[0,0],[80,0],[80,10],[10,10],[10,60],[0,60]]}"#)
        .expect("valid")
}

/// A worker and a coordinator over it on free loopback ports; both stop when the returned
/// senders are dropped.
async fn coordinator() -> (String, [oneshot::Sender<()>; 2]) {
    let store = Arc::new(Store::open(&StoreLocation::Memory).expect("a store in memory"));
    coordinator_on(store).await
}

/// The same on a given store.
async fn coordinator_on(store: Arc<Store>) -> (String, [oneshot::Sender<()>; 2]) {
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0")
        .await
        .expect("binds");
    let worker = listener.local_addr().expect("address").to_string();
    let (stop_worker, worker_stopped) = oneshot::channel::<()>();
    let config = WorkerConfig {
        threads: 1,
        ..WorkerConfig::default()
    };
    tokio::spawn(grasp_worker::run(listener, config, async {
        let _ = worker_stopped.await;
    }));
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0")
        .await
        .expect("binds");
    let url = format!("http://{}", listener.local_addr().expect("address"));
    let (stop_service, service_stopped) = oneshot::channel::<()>();
    let cluster = ClusterConfig {
        workers: WorkerSource::List(vec![worker]),
        resolve_patience: Duration::from_secs(10),
        ..ClusterConfig::default()
    };
    let config = ServeConfig {
        cluster,
        limits: ServiceLimits::default(),
        tls: None,
        store,
        shutdown_grace: Duration::ZERO,
        retention: None,
        observe: Default::default(),
    };
    tokio::spawn(grasp_coordinator::service::run(listener, config, async {
        let _ = service_stopped.await;
    }));
    (url, [stop_worker, stop_service])
}

fn plan_request(config: &PlanConfig, keep_matrix: bool) -> v2::SubmitPlanRequest {
    v2::SubmitPlanRequest {
        part: Some(part_to_wire(&part())),
        parameters: Some(parameters_to_wire(config)),
        keep_matrix,
        ..v2::SubmitPlanRequest::default()
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_followed_plan_is_the_in_process_plan_with_its_matrix() {
    let (url, _stop) = coordinator().await;
    let config = PlanConfig {
        schedule: vec![60],
        seed: 4,
        ..PlanConfig::default()
    };
    let expected = plan(&part(), &config, PlanOutputs { matrix: true }, &|_| {}).expect("plans");
    let mut client = Client::connect(&url, None, None).await.expect("connects");
    let job = client
        .submit(Submission::Plan(Box::new(plan_request(&config, true))))
        .await
        .expect("admitted");
    let seen = Mutex::new(Vec::new());
    let followed = client
        .follow(job, &|p| seen.lock().unwrap().push(p.evaluated))
        .await
        .expect("finishes");
    let Ended::Plan { result, matrix } = followed.ended else {
        panic!("a plan ends with a plan");
    };
    assert_eq!(result.best.map(|b| b.id as usize), expected.best);
    assert_eq!(result.q_star, expected.q_star);
    let successes: Vec<u64> = result.grasps.iter().map(|g| g.successes).collect();
    let want: Vec<u64> = expected.grasps.iter().map(|g| g.successes).collect();
    assert_eq!(successes, want);
    assert_eq!(matrix, expected.matrix, "the matrix came back whole");
    let seen = seen.into_inner().unwrap();
    assert!(seen.windows(2).all(|w| w[0] <= w[1]), "{seen:?}");
    // GetJob of the finished job: done, with its result and no error.
    let state = client.get(&followed.job_id).await.expect("known job");
    assert_eq!(state.state, v2::JobState::Done as i32);
    assert!(state.result.is_some() && state.error.is_none());
    assert!(!client.cancel(&followed.job_id).await.expect("known job"));
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_stopped_follower_cancels_its_job() {
    let (url, _stop) = coordinator().await;
    // Long enough to be running when the follower stops.
    let config = PlanConfig {
        schedule: vec![2_000_000],
        ..PlanConfig::default()
    };
    let request = plan_request(&config, false);
    let address = url.clone();
    let stopped = tokio::task::spawn_blocking(move || {
        let stop = Stop::default();
        let following = Following {
            url: &address,
            token: None,
            tls: None,
            reconnect_for: Duration::ZERO,
            stop: &stop,
        };
        // Stopped at the first progress event: the job is named and under way.
        submit_and_follow(following, Submission::Plan(Box::new(request)), &|_| {
            stop.request()
        })
    });
    let ended = stopped.await.expect("joins");
    let Err(ClientError::Stopped {
        job_id: Some(id),
        cancelled: true,
    }) = ended
    else {
        panic!("a stopped follower cancels its job: {:?}", ended.err());
    };
    let mut client = Client::connect(&url, None, None).await.expect("connects");
    let state = client.get(&id).await.expect("known job");
    assert_eq!(state.state, v2::JobState::Cancelled as i32, "{state:?}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_cancelled_job_ends_cancelled_and_says_so() {
    let (url, _stop) = coordinator().await;
    // Long enough to be running when it is cancelled.
    let config = PlanConfig {
        schedule: vec![2_000_000],
        ..PlanConfig::default()
    };
    let mut client = Client::connect(&url, None, None).await.expect("connects");
    let job = client
        .submit(Submission::Plan(Box::new(plan_request(&config, false))))
        .await
        .expect("admitted");
    let id = job.id().to_owned();
    assert!(id.starts_with("job-"), "{id}");
    let (id_sender, id_receiver) = oneshot::channel();
    let id_sender = Mutex::new(Some(id_sender));
    let mut follower = Client::connect(&url, None, None).await.expect("connects");
    let followed = tokio::spawn(async move {
        follower
            .follow(job, &|_| {
                // The first progress event: the job is under way.
                if let Some(sender) = id_sender.lock().unwrap().take() {
                    let _ = sender.send(());
                }
            })
            .await
    });
    id_receiver.await.expect("a first progress event");
    let state = client.get(&id).await.expect("known job");
    assert!(
        [v2::JobState::Queued as i32, v2::JobState::Running as i32].contains(&state.state),
        "{state:?}"
    );
    assert!(client.cancel(&id).await.expect("cancels"));
    let ended = followed.await.expect("joins");
    let Err(ClientError::JobFailed { job_id, error }) = ended else {
        panic!("a cancelled job fails");
    };
    assert_eq!(job_id, id);
    assert_eq!(error.code, v2::ErrorCode::Cancelled as i32);
    let state = client.get(&id).await.expect("known job");
    assert_eq!(state.state, v2::JobState::Cancelled as i32);
    assert!(state.result.is_none() && state.error.is_some());
    let unknown = client.get("job-99").await;
    assert!(
        matches!(&unknown, Err(ClientError::Status { status, .. }) if status.code() == tonic::Code::NotFound),
        "{:?}",
        unknown.err()
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn each_failure_has_its_kind() {
    let (url, _stop) = coordinator().await;
    // An address that cannot be used is the caller's input.
    let bad = Client::connect("not a url at all", None, None).await;
    assert!(matches!(&bad, Err(e) if e.is_input()), "{:?}", bad.err());
    // A token that cannot travel in a header too.
    let bad = Client::connect(&url, Some("line\nbreak"), None).await;
    assert!(
        matches!(&bad, Err(ClientError::BadToken(_))),
        "{:?}",
        bad.err()
    );
    // Nobody listening is not.
    let closed = Client::connect("http://127.0.0.1:1", None, None).await;
    assert!(
        matches!(&closed, Err(e @ ClientError::Unreachable { .. }) if !e.is_input()),
        "{:?}",
        closed.err()
    );
    // A refused job is the service's answer, named.
    let mut client = Client::connect(&url, None, None).await.expect("connects");
    let mut request = plan_request(&PlanConfig::default(), false);
    request.part = None;
    let refused = client.submit(Submission::Plan(Box::new(request))).await;
    let Err(ClientError::Status { what, status }) = refused else {
        panic!("a plan without a part is refused");
    };
    assert_eq!(status.code(), tonic::Code::InvalidArgument);
    assert!(what.contains("refused"), "{what}");
    // The blocking helper works outside a runtime, on a thread of its own.
    let blocking = tokio::task::spawn_blocking(move || {
        let config = PlanConfig {
            schedule: vec![10],
            ..PlanConfig::default()
        };
        let request = plan_request(&config, false);
        let following = Following {
            url: &url,
            token: None,
            tls: None,
            reconnect_for: Duration::ZERO,
            stop: &Stop::default(),
        };
        submit_and_follow(following, Submission::Plan(Box::new(request)), &|_| {})
    });
    let followed = blocking.await.expect("joins").expect("finishes");
    assert!(matches!(followed.ended, Ended::Plan { matrix: None, .. }));
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_retried_submit_with_its_request_id_follows_the_same_job() {
    let (url, _stop) = coordinator().await;
    let config = PlanConfig {
        schedule: vec![80],
        seed: 9,
        ..PlanConfig::default()
    };
    let request = v2::SubmitPlanRequest {
        request_id: "run-7f3a".to_owned(),
        ..plan_request(&config, false)
    };
    let mut client = Client::connect(&url, None, None).await.expect("connects");
    let first = client
        .submit(Submission::Plan(Box::new(request.clone())))
        .await
        .expect("admitted");
    // The retry (the same request, the same id) while the job runs, and after it ended.
    let again = client
        .submit(Submission::Plan(Box::new(request.clone())))
        .await
        .expect("admitted");
    assert_eq!(again.id(), first.id());
    let first_ended = client.follow(first, &|_| {}).await.expect("finishes");
    let again_ended = client.follow(again, &|_| {}).await.expect("finishes");
    let late = client
        .submit(Submission::Plan(Box::new(request.clone())))
        .await
        .expect("admitted");
    assert_eq!(late.id(), first_ended.job_id);
    let late_ended = client.follow(late, &|_| {}).await.expect("finishes");
    let q = |followed: &grasp_coordinator::client::Followed| match &followed.ended {
        Ended::Plan { result, .. } => result
            .grasps
            .iter()
            .map(|g| g.successes)
            .collect::<Vec<u64>>(),
        _ => panic!("a plan"),
    };
    assert_eq!(q(&first_ended), q(&again_ended));
    assert_eq!(q(&first_ended), q(&late_ended));

    // The same id with another request is a mistake, named.
    let other = v2::SubmitPlanRequest {
        request_id: "run-7f3a".to_owned(),
        ..plan_request(
            &PlanConfig {
                seed: 10,
                ..config.clone()
            },
            false,
        )
    };
    let refused = client.submit(Submission::Plan(Box::new(other))).await;
    assert!(
        matches!(&refused, Err(ClientError::Status { status, .. }) if status.code() == tonic::Code::AlreadyExists && status.message().contains("run-7f3a")),
        "{:?}",
        refused.err()
    );
    // Without an id, the same job is answered from the store's result cache...
    let cached = client
        .submit(Submission::Plan(Box::new(plan_request(&config, false))))
        .await
        .expect("admitted");
    assert_eq!(cached.id(), first_ended.job_id);
    let cached_ended = client.follow(cached, &|_| {}).await.expect("finishes");
    assert_eq!(q(&first_ended), q(&cached_ended));
    // ... unless the request bypasses it: then it is another job, with the same answer.
    let uncached = v2::SubmitPlanRequest {
        no_cache: true,
        ..plan_request(&config, false)
    };
    let computed = client
        .submit(Submission::Plan(Box::new(uncached)))
        .await
        .expect("admitted");
    assert_ne!(computed.id(), first_ended.job_id);
    let computed_ended = client.follow(computed, &|_| {}).await.expect("finishes");
    assert_eq!(q(&first_ended), q(&computed_ended));
    // Another seed is another job.
    let reseeded = plan_request(
        &PlanConfig {
            seed: 11,
            ..config.clone()
        },
        false,
    );
    let other_job = client
        .submit(Submission::Plan(Box::new(reseeded)))
        .await
        .expect("admitted");
    assert_ne!(other_job.id(), first_ended.job_id);
    // An id too long to keep.
    let long = v2::SubmitPlanRequest {
        request_id: "x".repeat(grasp_coordinator::service::MAX_REQUEST_ID_BYTES + 1),
        ..plan_request(&config, false)
    };
    let refused = client.submit(Submission::Plan(Box::new(long))).await;
    assert!(
        matches!(&refused, Err(ClientError::Status { status, .. }) if status.code() == tonic::Code::InvalidArgument),
        "{:?}",
        refused.err()
    );
}

/// A store that cannot take a write (a full disk; SQLite's page limit stands in for one): the
/// job fails with ERROR_CODE_STORE naming it, and nothing of the failed writes is recorded.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_full_store_fails_the_job_with_a_store_error() {
    let store = Arc::new(Store::open(&StoreLocation::Memory).expect("a store in memory"));
    // Room for a job's record, not for its shards' answers.
    store.limit_size(64 * 1024).expect("limits");
    let (url, _stop) = coordinator_on(store.clone()).await;
    let mut client = Client::connect(&url, None, None).await.expect("connects");
    let config = PlanConfig {
        schedule: vec![40_000],
        ..PlanConfig::default()
    };
    let request = v2::SubmitPlanRequest {
        shard_size: Some(2_000),
        ..plan_request(&config, false)
    };
    let job = client
        .submit(Submission::Plan(Box::new(request)))
        .await
        .expect("admitted: its record fits");
    let failed = client.follow(job, &|_| {}).await;
    let Err(ClientError::JobFailed { job_id, error }) = failed else {
        panic!("the job must fail, got {:?}", failed.map(|f| f.job_id));
    };
    assert_eq!(error.code, v2::ErrorCode::Store as i32, "{error:?}");
    assert!(error.message.contains("full"), "{}", error.message);
    let record = store
        .job(&job_id)
        .expect("reads")
        .expect("the job is stored");
    assert_eq!(
        record.summary.state,
        grasp_coordinator::store::StoredState::Failed
    );
    assert!(record.result.is_none());
}
