//! A coordinator on a job store, killed and restarted as an operator meets it: `kill -9` at
//! random points of 20 concurrent jobs (sync, backup and a race search), a restart on the
//! same store, and every job followed again by its request id to exactly the in-process
//! result, with no recorded shard computed again; SIGTERM refusing new jobs at once and
//! exiting within its grace; a second coordinator on one store refused; a client that keeps
//! following across a restart (`--reconnect-for`); and the grasp database (`grasp jobs`).

use std::collections::BTreeMap;
use std::hash::{BuildHasher, RandomState};
use std::path::Path;
use std::time::{Duration, Instant};

use grasp_coordinator::store::{Store, StoredState};
use grasp_core::part::Part;
use grasp_core::plan::{PlanOutputs, PlanResult, plan};
use grasp_proto::convert::v2::{job_from_wire, part_to_wire};
use grasp_proto::v2;
use grasp_proto::v2::coordinator_client::CoordinatorClient;
use grasp_tests::{WorkerProcess, example_part, grasp, stderr};
use serde_json::Value;

fn runtime() -> tokio::runtime::Runtime {
    tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
        .expect("runtime")
}

fn load(name: &str) -> Part {
    Part::from_json_str(&std::fs::read_to_string(example_part(name)).expect("read")).expect("valid")
}

/// A random delay in `[low, high)` ms, printed so a failing run can be read.
fn random_delay(low: u64, high: u64) -> Duration {
    let random = RandomState::new().hash_one(Instant::now());
    let ms = low + random % (high - low);
    eprintln!("killing after {ms} ms");
    Duration::from_millis(ms)
}

const SHARD: u64 = 100;

/// The 20 jobs: sync plans, backup plans and race searches, each with its own seed.
fn requests(part: &Part) -> Vec<v2::SubmitPlanRequest> {
    (0..20u64)
        .map(|i| {
            let (mode, parameters) = match i % 4 {
                0 => (
                    v2::Mode::Backup,
                    v2::Parameters {
                        perturbations: Some(16000),
                        ..v2::Parameters::default()
                    },
                ),
                1 => (
                    v2::Mode::Sync,
                    v2::Parameters {
                        strategy: v2::Strategy::Race as i32,
                        epsilon: Some(0.1),
                        batch: Some(500),
                        max_perturbations: Some(16000),
                        ..v2::Parameters::default()
                    },
                ),
                _ => (
                    v2::Mode::Sync,
                    v2::Parameters {
                        schedule: vec![8000, 8000],
                        elimination: Some(0.5),
                        ..v2::Parameters::default()
                    },
                ),
            };
            v2::SubmitPlanRequest {
                part: Some(part_to_wire(part)),
                parameters: Some(v2::Parameters {
                    seed: Some(100 + i),
                    ..parameters
                }),
                mode: mode as i32,
                shard_size: Some(SHARD),
                include_result_json: true,
                request_id: format!("restart-test-{i}"),
                ..v2::SubmitPlanRequest::default()
            }
        })
        .collect()
}

fn in_process(request: &v2::SubmitPlanRequest) -> PlanResult {
    let (part, config) =
        job_from_wire(request.part.as_ref(), request.parameters.as_ref()).expect("valid job");
    plan(&part, &config, PlanOutputs::default(), &|_| {}).expect("plans")
}

async fn client(address: &str) -> CoordinatorClient<tonic::transport::Channel> {
    let channel = tonic::transport::Endpoint::from_shared(format!("http://{address}"))
        .expect("uri")
        .connect_timeout(Duration::from_secs(5))
        .connect()
        .await
        .expect("connects");
    CoordinatorClient::new(channel).max_decoding_message_size(64 << 20)
}

/// Submit (or resubmit) a request and follow it: the job id and the result, or why not.
async fn submit_and_follow(
    address: String,
    request: v2::SubmitPlanRequest,
) -> (Option<String>, Result<v2::PlanResult, String>) {
    let mut client = client(&address).await;
    let mut stream = match client.submit_plan(request).await {
        Ok(stream) => stream.into_inner(),
        Err(status) => return (None, Err(format!("refused: {status:?}"))),
    };
    let mut job_id = None;
    loop {
        match stream.message().await {
            Err(status) => return (job_id, Err(format!("stream broke: {status:?}"))),
            Ok(None) => return (job_id, Err("stream ended".to_owned())),
            Ok(Some(event)) => {
                job_id.get_or_insert(event.job_id.clone());
                match event.event {
                    Some(v2::job_event::Event::Plan(result)) => return (job_id, Ok(result)),
                    Some(v2::job_event::Event::Error(error)) => {
                        return (job_id, Err(format!("failed: {error:?}")));
                    }
                    _ => {}
                }
            }
        }
    }
}

fn coordinator(workers: &str, store: &Path) -> WorkerProcess {
    let store = store.to_str().expect("utf-8 path");
    WorkerProcess::coordinator(&[
        "--workers",
        workers,
        "--store",
        store,
        "--shard-size",
        &SHARD.to_string(),
    ])
}

/// Shards of a result's rounds at the test's shard size.
fn shards_of(result_json: &Value) -> u64 {
    result_json["rounds"]
        .as_array()
        .expect("rounds")
        .iter()
        .map(|round| {
            round["perturbations"]
                .as_u64()
                .expect("perturbations")
                .div_ceil(SHARD)
        })
        .sum()
}

/// Shards the workers computed for the run that finished the job.
fn computed_of(result_json: &Value) -> u64 {
    result_json["run"]["distributed"]["workers"]
        .as_array()
        .expect("workers")
        .iter()
        .map(|w| w["shards"].as_u64().expect("shards"))
        .sum()
}

#[test]
fn twenty_jobs_survive_kill_9_with_the_uninterrupted_result_and_no_shard_computed_twice() {
    let dir = tempfile::tempdir().expect("tempdir");
    let store_path = dir.path().join("jobs.sqlite");
    let workers: Vec<WorkerProcess> = (0..2)
        .map(|_| WorkerProcess::start(&["--threads", "1"]))
        .collect();
    let list = format!("{},{}", workers[0].address, workers[1].address);
    let part = load("l-bracket");
    let requests = requests(&part);
    let expected: Vec<PlanResult> = requests.iter().map(in_process).collect();
    // Per job: the shards the store held at the last kill that found it unfinished.
    let mut recorded_at_kill: BTreeMap<String, u64> = BTreeMap::new();
    let mut job_ids: BTreeMap<usize, String> = BTreeMap::new();
    let runtime = runtime();
    for kill in 0..2 {
        let mut process = coordinator(&list, &store_path);
        let address = process.address.clone();
        let followers: Vec<_> = requests
            .iter()
            .cloned()
            .map(|request| runtime.spawn(submit_and_follow(address.clone(), request)))
            .collect();
        // Twenty jobs of 16,000 perturbations take two workers a few seconds: a kill within
        // the first 1.5 s finds most of them running.
        std::thread::sleep(random_delay(if kill == 0 { 400 } else { 200 }, 1500));
        process.child.kill().expect("kill -9");
        let _ = process.child.wait();
        // Their streams broke with the kill: what they ended with is not the point here.
        for follower in followers {
            let _broken = runtime.block_on(follower).expect("joins");
        }
        // From the store, not the streams: a job admitted just before the kill is stored
        // though its client never heard its id.
        let store = Store::open_existing(&store_path).expect("the store opens after kill -9");
        for (i, request) in requests.iter().enumerate() {
            let Some(record) = store.by_request_id(&request.request_id).expect("reads") else {
                continue;
            };
            let job_id = record.summary.id.clone();
            if record.summary.state == StoredState::Running {
                let count = store.shard_count(&job_id).expect("counts");
                recorded_at_kill.insert(job_id.clone(), count);
            }
            job_ids.insert(i, job_id);
        }
        eprintln!(
            "after kill {kill}: {} jobs unfinished, {} shards recorded",
            recorded_at_kill.len(),
            recorded_at_kill.values().sum::<u64>()
        );
    }
    assert_eq!(
        job_ids.len(),
        20,
        "every job was admitted before the last kill"
    );
    // The last start: every job, resubmitted by its request id, follows the stored job.
    let process = coordinator(&list, &store_path);
    let address = process.address.clone();
    let followers: Vec<_> = requests
        .iter()
        .cloned()
        .map(|request| runtime.spawn(submit_and_follow(address.clone(), request)))
        .collect();
    let mut resumed = 0;
    for (i, follower) in followers.into_iter().enumerate() {
        let (job_id, result) = runtime
            .block_on(async { tokio::time::timeout(Duration::from_secs(300), follower).await })
            .expect("in time")
            .expect("joins");
        let result = result.unwrap_or_else(|e| panic!("job {i}: {e}"));
        assert_eq!(job_id.as_ref(), job_ids.get(&i), "job {i} is the same job");
        let want = &expected[i];
        for (got, want) in result.grasps.iter().zip(&want.grasps) {
            assert_eq!(
                (got.successes, got.trials),
                (want.successes, want.trials),
                "job {i}"
            );
        }
        assert_eq!(result.grasps.len(), want.grasps.len());
        assert_eq!(result.q_star, want.q_star, "job {i}");
        let json: Value = serde_json::from_str(result.result_json.as_deref().expect("result.json"))
            .expect("JSON");
        let job_id = job_id.expect("named");
        let before = recorded_at_kill.get(&job_id).copied().unwrap_or(0);
        if before > 0 {
            resumed += 1;
        }
        assert_eq!(
            computed_of(&json),
            shards_of(&json) - before,
            "job {i}: the run that finished it computed only the shards not recorded"
        );
    }
    assert!(resumed > 0, "some job was resumed from recorded shards");
}

/// A free loopback address (bound and let go): a coordinator restarted on it is where its
/// clients left it.
fn free_address() -> String {
    let listener = std::net::TcpListener::bind("127.0.0.1:0").expect("binds");
    listener.local_addr().expect("address").to_string()
}

fn coordinator_on(address: &str, workers: &str, store: &Path, extra: &[&str]) -> WorkerProcess {
    let mut arguments = vec![
        "coordinator",
        "--listen",
        address,
        "--workers",
        workers,
        "--store",
        store.to_str().expect("utf-8 path"),
    ];
    arguments.extend_from_slice(extra);
    WorkerProcess::spawn_with_env("grasp", &arguments, &[])
}

fn sigterm(process: &WorkerProcess) {
    let status = std::process::Command::new("kill")
        .args(["-TERM", &process.child.id().to_string()])
        .status()
        .expect("kill runs");
    assert!(status.success());
}

/// Wait (bounded) for a process to exit; how long it took.
fn exits_within(process: &mut WorkerProcess, limit: Duration) -> Duration {
    let started = Instant::now();
    loop {
        if process.child.try_wait().expect("waits").is_some() {
            return started.elapsed();
        }
        assert!(started.elapsed() < limit, "still running after {limit:?}");
        std::thread::sleep(Duration::from_millis(20));
    }
}

#[test]
fn sigterm_refuses_new_jobs_at_once_exits_within_its_grace_and_the_job_resumes() {
    let dir = tempfile::tempdir().expect("tempdir");
    let store = dir.path().join("jobs.sqlite");
    let worker = WorkerProcess::start(&["--threads", "1"]);
    let address = free_address();
    let extra = ["--shard-size", "500", "--shutdown-grace", "3"];
    let mut process = coordinator_on(&address, &worker.address, &store, &extra);
    let part = load("l-bracket");
    // About 10 s of work on one worker thread: far longer than the grace.
    let long = v2::SubmitPlanRequest {
        part: Some(part_to_wire(&part)),
        parameters: Some(v2::Parameters {
            perturbations: Some(400_000),
            ..v2::Parameters::default()
        }),
        request_id: "long-job".to_owned(),
        ..v2::SubmitPlanRequest::default()
    };
    let runtime = runtime();
    let (job_id, broken) = runtime.block_on(async {
        let mut client = client(&address).await;
        let mut stream = client
            .submit_plan(long.clone())
            .await
            .expect("admitted")
            .into_inner();
        // Running: some progress has come.
        let job_id = loop {
            let event = stream.message().await.expect("streams").expect("an event");
            if let Some(v2::job_event::Event::Progress(p)) = event.event
                && p.evaluated > 0
            {
                break event.job_id;
            }
        };
        sigterm(&process);
        // A new job is refused at once, not left to its deadline.
        let asked = Instant::now();
        let mut other = long.clone();
        other.request_id = "another-job".to_owned();
        loop {
            match client.submit_plan(other.clone()).await {
                Err(status) if status.code() == tonic::Code::Unavailable => break,
                Err(status) => panic!("refused otherwise: {status:?}"),
                // The signal may not have arrived yet.
                Ok(_) => assert!(asked.elapsed() < Duration::from_secs(2), "never refused"),
            }
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
        assert!(
            asked.elapsed() < Duration::from_secs(2),
            "{:?}",
            asked.elapsed()
        );
        // The open stream ends (UNAVAILABLE), it does not hang.
        let broken = loop {
            match stream.message().await {
                Err(status) => break Some(status.code()),
                Ok(None) => break None,
                Ok(Some(_)) => {}
            }
        };
        (job_id, broken)
    });
    assert_eq!(broken, Some(tonic::Code::Unavailable));
    let took = exits_within(&mut process, Duration::from_secs(15));
    assert!(took < Duration::from_secs(8), "exited after {took:?}");
    // The job waits in the store, and a coordinator on it finishes it.
    let stored = Store::open_existing(&store).expect("opens");
    let record = stored.job(&job_id).expect("reads").expect("stored");
    assert_eq!(record.summary.state, StoredState::Running);
    assert!(stored.shard_count(&job_id).expect("counts") > 0);
    drop(stored);
    let _restarted = coordinator_on(&address, &worker.address, &store, &extra);
    let (followed, result) = runtime.block_on(submit_and_follow(address.clone(), long.clone()));
    assert_eq!(followed.as_deref(), Some(job_id.as_str()));
    let result = result.expect("finishes");
    let want = in_process(&long);
    assert_eq!(result.q_star, want.q_star);
    for (got, want) in result.grasps.iter().zip(&want.grasps) {
        assert_eq!((got.successes, got.trials), (want.successes, want.trials));
    }
}

#[test]
fn a_store_in_use_foreign_or_newer_is_refused_with_exit_status_2() {
    let dir = tempfile::tempdir().expect("tempdir");
    let store = dir.path().join("jobs.sqlite");
    let worker = WorkerProcess::start(&["--threads", "1"]);
    let _first = coordinator_on(&free_address(), &worker.address, &store, &[]);
    let second = grasp(
        &[
            "coordinator",
            "--listen",
            "127.0.0.1:0",
            "--workers",
            &worker.address,
            "--store",
            store.to_str().expect("utf-8"),
        ],
        dir.path(),
    );
    assert_eq!(second.status.code(), Some(2), "{}", stderr(&second));
    assert!(stderr(&second).contains("in use by another coordinator"));
    let notes = dir.path().join("notes.txt");
    std::fs::write(&notes, "meeting notes, not a database\n".repeat(100)).expect("writes");
    let foreign = grasp(
        &[
            "coordinator",
            "--workers",
            &worker.address,
            "--store",
            notes.to_str().expect("utf-8"),
        ],
        dir.path(),
    );
    assert_eq!(foreign.status.code(), Some(2), "{}", stderr(&foreign));
    assert!(stderr(&foreign).contains("is not a grasp job store"));
    assert!(
        std::fs::read_to_string(&notes)
            .expect("reads")
            .starts_with("meeting notes")
    );
    let listed = grasp(
        &["jobs", "list", "--store", notes.to_str().expect("utf-8")],
        dir.path(),
    );
    assert_eq!(listed.status.code(), Some(2), "{}", stderr(&listed));
    let missing = grasp(&["jobs", "list", "--store", "no-such.sqlite"], dir.path());
    assert_eq!(missing.status.code(), Some(2));
    assert!(
        stderr(&missing).contains("no job store at"),
        "{}",
        stderr(&missing)
    );
}

/// `grasp plan --coordinator`: the coordinator killed mid-job and restarted on its store and
/// address; the client keeps trying (`--reconnect-for`) and writes the result as if nothing
/// had happened. Then the grasp database: list, show, export (the same result.json), the
/// cache (a repeat answers at once from the store; --no-cache computes), delete and gc.
#[test]
fn a_client_follows_its_job_across_a_restart_and_the_store_answers_for_it_after() {
    let dir = tempfile::tempdir().expect("tempdir");
    let store = dir.path().join("jobs.sqlite");
    let store_arg = store.to_str().expect("utf-8").to_owned();
    let worker = WorkerProcess::start(&["--threads", "1"]);
    let address = free_address();
    let extra = ["--shard-size", "500"];
    let mut process = coordinator_on(&address, &worker.address, &store, &extra);
    let part = example_part("l-bracket");
    let part = part.to_str().expect("utf-8");
    let url = format!("http://{address}");
    let remote_out = dir.path().join("remote");
    let mut client = std::process::Command::new(grasp_tests::binary("grasp"))
        .args(["plan", part, "-n", "200000", "--coordinator", &url])
        .args([
            "--reconnect-for",
            "60",
            "--out",
            remote_out.to_str().expect("utf-8"),
        ])
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("grasp plan starts");
    // Killed once the job has recorded some shards.
    let started = Instant::now();
    loop {
        let recorded = Store::open_existing(&store)
            .ok()
            .and_then(|s| {
                let jobs = s.list(&Default::default()).ok()?;
                let id = jobs.first()?.id.clone();
                s.shard_count(&id).ok()
            })
            .unwrap_or(0);
        if recorded > 2 {
            break;
        }
        assert!(
            started.elapsed() < Duration::from_secs(60),
            "no shard recorded"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    process.child.kill().expect("kill -9");
    let _ = process.child.wait();
    std::thread::sleep(Duration::from_millis(500));
    let _restarted = coordinator_on(&address, &worker.address, &store, &extra);
    let status = client.wait().expect("grasp plan ends");
    assert!(
        status.success(),
        "grasp plan --coordinator across a restart: {status:?}"
    );
    let here = dir.path().join("here");
    let planned = grasp(
        &[
            "plan",
            part,
            "-n",
            "200000",
            "--out",
            here.to_str().expect("utf-8"),
        ],
        dir.path(),
    );
    assert!(planned.status.success(), "{}", stderr(&planned));
    let reproducible = grasp_tests::reproducible_result;
    assert_eq!(reproducible(&remote_out), reproducible(&here));

    // The grasp database, from the store and from the coordinator.
    let listed = grasp(
        &["jobs", "list", "--store", &store_arg, "--json"],
        dir.path(),
    );
    assert!(listed.status.success(), "{}", stderr(&listed));
    let jobs: Value = serde_json::from_slice(&listed.stdout).expect("JSON");
    let job = &jobs.as_array().expect("a list")[0];
    assert_eq!(job["state"], "done");
    assert_eq!(job["evaluated"], 200000);
    let job_id = job["job_id"].as_str().expect("an id").to_owned();
    let from_api = grasp(
        &["jobs", "list", "--coordinator", &url, "--json"],
        dir.path(),
    );
    assert!(from_api.status.success(), "{}", stderr(&from_api));
    let api_jobs: Value = serde_json::from_slice(&from_api.stdout).expect("JSON");
    assert_eq!(api_jobs, jobs, "the v2 ListJobs gives the store's list");
    let shown = grasp(
        &["jobs", "show", &job_id, "--store", &store_arg],
        dir.path(),
    );
    assert!(
        grasp_tests::stdout(&shown).contains("best grasp"),
        "{}",
        stderr(&shown)
    );
    for (source, flag, value) in [
        ("store", "--store", store_arg.as_str()),
        ("api", "--coordinator", url.as_str()),
    ] {
        let out = dir.path().join(format!("export-{source}"));
        std::fs::create_dir_all(&out).expect("mkdir");
        let exported = grasp(
            &[
                "jobs",
                "export",
                &job_id,
                flag,
                value,
                "--out",
                out.to_str().expect("utf-8"),
            ],
            dir.path(),
        );
        assert!(exported.status.success(), "{}", stderr(&exported));
        assert_eq!(
            std::fs::read(out.join("result.json")).expect("exported"),
            std::fs::read(remote_out.join("result.json")).expect("written"),
            "export from the {source} writes the result.json the client wrote"
        );
    }
    // The same job again answers from the store at once; --no-cache computes it again.
    let again = dir.path().join("again");
    let cached = grasp(
        &[
            "plan",
            part,
            "-n",
            "200000",
            "--coordinator",
            &url,
            "--out",
            again.to_str().expect("utf-8"),
        ],
        dir.path(),
    );
    assert!(cached.status.success(), "{}", stderr(&cached));
    assert!(
        grasp_tests::stdout(&cached).contains(&job_id),
        "the stored job answers"
    );
    let fresh = grasp(
        &[
            "plan",
            part,
            "-n",
            "200000",
            "--coordinator",
            &url,
            "--no-cache",
        ]
        .into_iter()
        .chain(["--out", again.to_str().expect("utf-8")])
        .collect::<Vec<_>>(),
        dir.path(),
    );
    assert!(fresh.status.success(), "{}", stderr(&fresh));
    assert!(!grasp_tests::stdout(&fresh).contains(&job_id), "a new job");
    assert_eq!(reproducible(&again), reproducible(&here));
    // Unknown jobs, and deleting.
    let unknown = grasp(
        &["jobs", "show", "job-nope", "--store", &store_arg],
        dir.path(),
    );
    assert_eq!(unknown.status.code(), Some(2));
    assert!(
        stderr(&unknown).contains("no job \"job-nope\""),
        "{}",
        stderr(&unknown)
    );
    let deleted = grasp(
        &["jobs", "delete", &job_id, "--store", &store_arg],
        dir.path(),
    );
    assert!(deleted.status.success(), "{}", stderr(&deleted));
    let gone = grasp(
        &["jobs", "show", &job_id, "--store", &store_arg],
        dir.path(),
    );
    assert_eq!(gone.status.code(), Some(2));
    let collected = grasp(
        &["jobs", "gc", "--older-than", "0", "--store", &store_arg],
        dir.path(),
    );
    assert!(
        grasp_tests::stdout(&collected).contains("deleted 1 jobs"),
        "{}",
        grasp_tests::stdout(&collected)
    );
}
