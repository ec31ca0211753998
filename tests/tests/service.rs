//! The service as its operators meet it: concurrent jobs, floods of malformed and
//! unauthenticated requests, workers killed and restarted mid-job, memory limits, cancellation,
//! live progress and shutdown. Real processes on loopback; every loop bounded in count and time.

use std::time::{Duration, Instant};

use grasp_core::part::Part;
use grasp_core::plan::{PlanConfig, PlanOutputs, PlanResult, plan};
use grasp_proto::convert::v2::{MatrixAssembly, parameters_to_wire, part_to_wire};
use grasp_proto::v2;
use grasp_proto::v2::coordinator_client::CoordinatorClient;
use grasp_proto::v2::worker_client::WorkerClient;
use grasp_proto::{convert, v1};
use grasp_tests::{WorkerProcess, example_part, grasp, reproducible_result, stderr};
use tonic::Code;
use tonic::transport::Channel;

fn runtime() -> tokio::runtime::Runtime {
    tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
        .expect("runtime")
}

fn load(name: &str) -> Part {
    Part::from_json_str(&std::fs::read_to_string(example_part(name)).expect("read")).expect("valid")
}

async fn channel(address: &str) -> Channel {
    tonic::transport::Endpoint::from_shared(format!("http://{address}"))
        .expect("uri")
        .connect_timeout(Duration::from_secs(5))
        .connect()
        .await
        .expect("connects")
}

/// A request carrying `token` as its bearer token.
fn with_token<T>(message: T, token: &str) -> tonic::Request<T> {
    let mut request = tonic::Request::new(message);
    request.metadata_mut().insert(
        "authorization",
        format!("Bearer {token}").parse().expect("ascii"),
    );
    request
}

fn job(part: &Part, config: &PlanConfig) -> v2::SubmitPlanRequest {
    v2::SubmitPlanRequest {
        part: Some(part_to_wire(part)),
        parameters: Some(parameters_to_wire(config)),
        mode: v2::Mode::Sync as i32,
        ..v2::SubmitPlanRequest::default()
    }
}

/// A job of `n` perturbations in one round, keeping the success matrix.
fn matrix_job(part: &Part, n: u64) -> v2::SubmitPlanRequest {
    let mut request = job(
        part,
        &PlanConfig {
            schedule: vec![n],
            ..PlanConfig::default()
        },
    );
    request.keep_matrix = true;
    request
}

/// A shard request for every candidate of `part` under `config`.
fn shard_request(
    part: &Part,
    config: &PlanConfig,
    first: u64,
    end: u64,
) -> v2::EvaluateShardRequest {
    let context = grasp_core::plan::JobContext::new(part, config).expect("valid");
    let g = context.candidates.grasps.len();
    v2::EvaluateShardRequest {
        part: Some(part_to_wire(part)),
        parameters: Some(parameters_to_wire(config)),
        candidate_count: g as u64,
        active: (0..g as u32).collect(),
        first_index: first,
        end_index: end,
    }
}

/// A refusal with this code whose message names `needle`.
fn assert_refused(status: &tonic::Status, code: Code, needle: &str) {
    assert_eq!(status.code(), code, "{status:?}");
    assert!(
        status.message().contains(needle),
        "{needle:?} not in {}",
        status.message()
    );
}

/// Follow a job's stream to its end: the progress events seen and the result (or the error).
async fn follow(
    mut stream: tonic::Streaming<v2::JobEvent>,
) -> (Vec<v2::Progress>, Result<v2::PlanResult, v2::JobError>) {
    let mut progress = Vec::new();
    let broken = |message: String| v2::JobError {
        message,
        ..v2::JobError::default()
    };
    loop {
        match stream.message().await {
            Err(status) => return (progress, Err(broken(format!("stream broke: {status:?}")))),
            Ok(None) => {
                return (
                    progress,
                    Err(broken("stream ended without a result".into())),
                );
            }
            Ok(Some(event)) => match event.event {
                Some(v2::job_event::Event::Progress(p)) => progress.push(p),
                Some(v2::job_event::Event::Plan(result)) => return (progress, Ok(result)),
                Some(v2::job_event::Event::Error(error)) => return (progress, Err(error)),
                Some(v2::job_event::Event::Simulation(_)) | None => {}
            },
        }
    }
}

/// The typed result's per-grasp successes and trials, Q* and g*, which must equal the
/// in-process run's.
fn assert_same_numbers(result: &v2::PlanResult, expected: &PlanResult) {
    assert_eq!(result.grasps.len(), expected.grasps.len());
    for (got, want) in result.grasps.iter().zip(&expected.grasps) {
        assert_eq!((got.successes, got.trials), (want.successes, want.trials));
    }
    assert_eq!(result.q_star, expected.q_star);
    assert_eq!(result.best.map(|b| b.id as usize), expected.best);
}

fn in_process(part: &Part, config: &PlanConfig) -> PlanResult {
    plan(part, config, PlanOutputs::default(), &|_| {}).expect("plans")
}

#[test]
fn twenty_concurrent_jobs_through_two_workers_all_finish_with_the_in_process_result() {
    let workers: Vec<WorkerProcess> = (0..2)
        .map(|_| WorkerProcess::start(&["--threads", "1"]))
        .collect();
    let list = format!("{},{}", workers[0].address, workers[1].address);
    let coordinator = WorkerProcess::coordinator(&["--workers", &list, "--shard-size", "50"]);
    let part = load("l-bracket");
    let configs: Vec<PlanConfig> = (0..20)
        .map(|seed| PlanConfig {
            schedule: vec![1000],
            seed,
            ..PlanConfig::default()
        })
        .collect();
    let expected: Vec<PlanResult> = configs.iter().map(|c| in_process(&part, c)).collect();
    runtime().block_on(async {
        let channel = channel(&coordinator.address).await;
        let mut jobs = tokio::task::JoinSet::new();
        for (i, config) in configs.iter().enumerate() {
            let mut client = CoordinatorClient::new(channel.clone());
            let request = job(&part, config);
            jobs.spawn(async move {
                let stream = client
                    .submit_plan(request)
                    .await
                    .expect("admitted")
                    .into_inner();
                (i, follow(stream).await)
            });
        }
        let deadline = Duration::from_secs(300);
        let mut finished = 0;
        while let Some(joined) = tokio::time::timeout(deadline, jobs.join_next())
            .await
            .expect("every job ends in time")
        {
            let (i, (_, result)) = joined.expect("joins");
            let result = result.unwrap_or_else(|e| panic!("job {i} failed: {e:?}"));
            assert_same_numbers(&result, &expected[i]);
            finished += 1;
        }
        assert_eq!(finished, 20);
    });
}

/// Raw bytes as a gRPC message, to send what no generated client would.
#[derive(Debug, Clone, Copy, Default)]
struct RawCodec;

struct RawEncoder;
struct RawDecoder;

impl tonic::codec::Encoder for RawEncoder {
    type Item = Vec<u8>;
    type Error = tonic::Status;
    fn encode(
        &mut self,
        item: Vec<u8>,
        dst: &mut tonic::codec::EncodeBuf<'_>,
    ) -> Result<(), tonic::Status> {
        use bytes::BufMut;
        dst.put_slice(&item);
        Ok(())
    }
}

impl tonic::codec::Decoder for RawDecoder {
    type Item = Vec<u8>;
    type Error = tonic::Status;
    fn decode(
        &mut self,
        src: &mut tonic::codec::DecodeBuf<'_>,
    ) -> Result<Option<Vec<u8>>, tonic::Status> {
        use bytes::Buf;
        Ok(Some(src.copy_to_bytes(src.remaining()).to_vec()))
    }
}

impl tonic::codec::Codec for RawCodec {
    type Encode = Vec<u8>;
    type Decode = Vec<u8>;
    type Encoder = RawEncoder;
    type Decoder = RawDecoder;
    fn encoder(&mut self) -> RawEncoder {
        RawEncoder
    }
    fn decoder(&mut self) -> RawDecoder {
        RawDecoder
    }
}

/// Send `bytes` as the request of `method` (e.g. `/grasp.v1.Worker/EvaluateShard`).
async fn raw_call(channel: Channel, method: &'static str, bytes: Vec<u8>, token: &str) -> Code {
    let mut grpc = tonic::client::Grpc::new(channel);
    grpc.ready().await.expect("ready");
    let path = tonic::codegen::http::uri::PathAndQuery::from_static(method);
    match grpc.unary(with_token(bytes, token), path, RawCodec).await {
        Ok(_) => Code::Ok,
        Err(status) => status.code(),
    }
}

#[test]
fn a_flood_of_malformed_and_unauthenticated_requests_leaves_a_running_job_intact() {
    let dir = tempfile::tempdir().expect("tempdir");
    let token_file = dir.path().join("token");
    std::fs::write(&token_file, "flood-secret").expect("write");
    let token_arg = token_file.to_str().expect("utf-8");
    let worker = WorkerProcess::start(&["--threads", "1", "--token-file", token_arg]);
    let coordinator = WorkerProcess::coordinator(&[
        "--workers",
        &worker.address,
        "--token-file",
        token_arg,
        "--shard-size",
        "20",
    ]);
    let part = load("z-bracket");
    let config = PlanConfig {
        schedule: vec![1500],
        ..PlanConfig::default()
    };
    let expected = in_process(&part, &config);
    runtime().block_on(async {
        let coordinator_channel = channel(&coordinator.address).await;
        let worker_channel = channel(&worker.address).await;
        let mut client = CoordinatorClient::new(coordinator_channel.clone());
        let stream = client
            .submit_plan(with_token(job(&part, &config), "flood-secret"))
            .await
            .expect("admitted")
            .into_inner();
        let running = tokio::spawn(follow(stream));

        // The flood, 100 of each kind, at both servers while the job runs.
        let shard = v2::EvaluateShardRequest {
            part: Some(part_to_wire(&part)),
            parameters: Some(parameters_to_wire(&config)),
            candidate_count: 1,
            active: vec![0],
            first_index: 0,
            end_index: 1,
        };
        let wedging = v2::EvaluateShardRequest {
            parameters: Some(v2::Parameters {
                max_attempts: Some(u32::MAX),
                ..parameters_to_wire(&config)
            }),
            ..shard.clone()
        };
        let mut calls = tokio::task::JoinSet::new();
        for round in 0..100u32 {
            let (c, w) = (coordinator_channel.clone(), worker_channel.clone());
            let (shard, wedging) = (shard.clone(), wedging.clone());
            let part = part.clone();
            let config = config.clone();
            calls.spawn(async move {
                let garbage: Vec<u8> = (0..64u32).map(|i| (i * 37 + round) as u8 | 0x80).collect();
                let mut codes = Vec::new();
                // Garbage at every method that takes a request body, in both versions.
                for (server, method) in [
                    (&w, "/grasp.v2.Worker/EvaluateShard"),
                    (&w, "/grasp.v1.Worker/EvaluateShard"),
                    (&c, "/grasp.v2.Coordinator/SubmitPlan"),
                    (&c, "/grasp.v1.Coordinator/SubmitJob"),
                ] {
                    let code = raw_call(server.clone(), method, garbage.clone(), "flood-secret");
                    codes.push((method, Code::InvalidArgument, code.await));
                }
                let mut worker = WorkerClient::new(w);
                let no_token = worker
                    .evaluate_shard(shard.clone())
                    .await
                    .err()
                    .map(|s| s.code());
                codes.push((
                    "no token",
                    Code::Unauthenticated,
                    no_token.unwrap_or(Code::Ok),
                ));
                let wrong = worker
                    .evaluate_shard(with_token(shard, "guess"))
                    .await
                    .err()
                    .map(|s| s.code());
                codes.push((
                    "wrong token",
                    Code::Unauthenticated,
                    wrong.unwrap_or(Code::Ok),
                ));
                let wedge = worker
                    .evaluate_shard(with_token(wedging, "flood-secret"))
                    .await
                    .err()
                    .map(|s| s.code());
                codes.push((
                    "max_attempts = u32::MAX",
                    Code::InvalidArgument,
                    wedge.unwrap_or(Code::Ok),
                ));
                let mut coordinator = CoordinatorClient::new(c);
                let unauthenticated = coordinator
                    .submit_plan(job(&part, &config))
                    .await
                    .err()
                    .map(|s| s.code());
                codes.push((
                    "job without a token",
                    Code::Unauthenticated,
                    unauthenticated.unwrap_or(Code::Ok),
                ));
                let mut bad = job(&part, &config);
                bad.shard_size = Some(u64::MAX);
                let bad = coordinator
                    .submit_plan(with_token(bad, "flood-secret"))
                    .await
                    .err()
                    .map(|s| s.code());
                codes.push((
                    "shard_size = u64::MAX",
                    Code::InvalidArgument,
                    bad.unwrap_or(Code::Ok),
                ));
                codes
            });
        }
        let mut answered = 0;
        while let Some(codes) = tokio::time::timeout(Duration::from_secs(120), calls.join_next())
            .await
            .expect("the flood is answered in time")
        {
            for (what, want, got) in codes.expect("joins") {
                assert_eq!(got, want, "{what}");
                answered += 1;
            }
        }
        assert_eq!(answered, 900);

        // An oversized request: RESOURCE_EXHAUSTED, as gRPC clients expect.
        let oversized = vec![0u8; 80 * 1024 * 1024];
        let code = raw_call(
            coordinator_channel.clone(),
            "/grasp.v2.Coordinator/SubmitPlan",
            oversized,
            "flood-secret",
        )
        .await;
        assert_eq!(code, Code::ResourceExhausted);

        let (_, result) = tokio::time::timeout(Duration::from_secs(300), running)
            .await
            .expect("the job ends in time")
            .expect("joins");
        assert_same_numbers(&result.expect("the job finished"), &expected);
    });
}

#[test]
fn a_worker_killed_and_restarted_mid_job_takes_work_again() {
    let dir = tempfile::tempdir().expect("tempdir");
    let part = example_part("curved-arm");
    // Seconds of work on two one-thread workers: still running when one is killed (0.8 s),
    // restarted (1.5 s) and the other stopped (3 s).
    let job_flags = ["-n", "60000", "--shard-size", "200"];
    let local = dir.path().join("local");
    let mut args = vec!["plan", part.to_str().expect("utf-8"), "-q", "--out"];
    args.push(local.to_str().expect("utf-8"));
    args.extend_from_slice(&job_flags);
    assert!(grasp(&args, dir.path()).status.success());

    let restarted = WorkerProcess::start(&["--threads", "1"]);
    let address = restarted.address.clone();
    let other = WorkerProcess::start(&["--threads", "1"]);
    let out = dir.path().join("through");
    let list = format!("{address},{}", other.address);
    let mut args = vec!["plan", part.to_str().expect("utf-8"), "--out"];
    args.push(out.to_str().expect("utf-8"));
    args.extend_from_slice(&job_flags);
    args.extend_from_slice(&["--workers", &list]);
    let child = std::process::Command::new(grasp_tests::binary("grasp"))
        .args(&args)
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("grasp runs");
    std::thread::sleep(Duration::from_millis(800));
    drop(restarted); // killed
    std::thread::sleep(Duration::from_millis(700));
    let back = WorkerProcess::start_on(&address, &["--threads", "1"]);
    std::thread::sleep(Duration::from_millis(1500));
    // Now only the restarted worker is left: the job finishes only if it took work again.
    drop(other);
    let output = child.wait_with_output().expect("grasp finishes");
    assert!(
        output.status.success(),
        "{}",
        String::from_utf8_lossy(&output.stderr)
    );
    assert_eq!(reproducible_result(&out), reproducible_result(&local));
    let report = grasp_tests::worker_report(&out, &address);
    assert!(report["down"].as_u64() >= Some(1), "{report:?}");
    assert!(report["shards"].as_u64() > Some(0), "{report:?}");
    drop(back);
}

#[test]
fn the_coordinator_refuses_what_does_not_fit_and_keeps_serving_the_rest() {
    let worker = WorkerProcess::start(&["--threads", "1"]);
    // A job may hold 40 MiB, all jobs together 48 MiB, and three run at once.
    let coordinator = WorkerProcess::coordinator(&[
        "--workers",
        &worker.address,
        "--max-job-memory",
        "40",
        "--max-memory",
        "48",
        "--max-jobs",
        "3",
    ]);
    let part = load("l-bracket");
    runtime().block_on(async {
        let mut client = CoordinatorClient::new(channel(&coordinator.address).await);
        // A matrix of 10^7 rows (about 76 MiB) cannot be held by one job.
        let refused = client
            .submit_plan(matrix_job(&part, 10_000_000))
            .await
            .expect_err("too big");
        assert_refused(&refused, Code::InvalidArgument, "--max-job-memory");

        // The request that once aborted the coordinator (10^8 perturbations in shards of one)
        // is admitted (no shard state is made up front) and cancelled.
        let mut huge = job(
            &part,
            &PlanConfig {
                schedule: vec![100_000_000],
                ..PlanConfig::default()
            },
        );
        huge.shard_size = Some(1);
        let mut huge_stream = client
            .submit_plan(huge)
            .await
            .expect("admitted")
            .into_inner();
        let huge_id = huge_stream
            .message()
            .await
            .expect("stream")
            .expect("first event")
            .job_id;

        // Two jobs of about 28 MiB each (a matrix of 3.5 x 10^6 rows, held while planning and
        // then kept for StreamMatrix): the first fits, the second does not fit beside it.
        let matrix_job = matrix_job(&part, 3_500_000);
        let first = client
            .submit_plan(matrix_job.clone())
            .await
            .expect("fits")
            .into_inner();
        let first_id = {
            let mut first = first;
            first
                .message()
                .await
                .expect("stream")
                .expect("event")
                .job_id
        };
        // (The same job again would follow the running one: bypass the cache.)
        let crowded = client
            .submit_plan(v2::SubmitPlanRequest {
                no_cache: true,
                ..matrix_job
            })
            .await
            .expect_err("does not fit");
        assert_refused(&crowded, Code::ResourceExhausted, "--max-memory");

        // The third running job is admitted; a fourth is one too many.
        let small_config = PlanConfig {
            schedule: vec![200],
            ..PlanConfig::default()
        };
        let third = client
            .submit_plan(job(&part, &small_config))
            .await
            .expect("third")
            .into_inner();
        let fourth = client
            .submit_plan(v2::SubmitPlanRequest {
                no_cache: true,
                ..job(&part, &small_config)
            })
            .await
            .expect_err("fourth");
        assert_refused(&fourth, Code::ResourceExhausted, "--max-jobs");
        // The small job is not starved by the huge one beside it.
        let (_, result) = tokio::time::timeout(Duration::from_secs(120), follow(third))
            .await
            .expect("the small job ends in time");
        assert_same_numbers(
            &result.expect("finished"),
            &in_process(&part, &small_config),
        );

        for id in [huge_id, first_id] {
            let cancelled = client
                .cancel_job(v2::CancelJobRequest { job_id: id })
                .await
                .expect("cancel")
                .into_inner();
            assert!(cancelled.cancelled);
        }
        // With those gone, the coordinator takes new work again.
        let again = client
            .submit_plan(v2::SubmitPlanRequest {
                no_cache: true,
                ..job(&part, &small_config)
            })
            .await
            .expect("room again");
        let (_, result) = follow(again.into_inner()).await;
        assert!(result.is_ok(), "{result:?}");
    });
    // And it held little memory for the huge job: no shard state per perturbation.
    let status = std::fs::read_to_string(format!("/proc/{}/status", coordinator.child.id()))
        .expect("the coordinator still runs");
    let peak_kib: u64 = status
        .lines()
        .find_map(|l| l.strip_prefix("VmHWM:"))
        .and_then(|v| v.trim().trim_end_matches("kB").trim().parse().ok())
        .expect("VmHWM");
    assert!(peak_kib < 400 * 1024, "peak {peak_kib} KiB");
}

/// v1 sends the matrix file inside the result message: a result that could not be sent is
/// refused before any work.
#[test]
fn v1_results_too_large_to_send_are_refused_before_any_work() {
    let worker = WorkerProcess::start(&["--threads", "1"]);
    let coordinator = WorkerProcess::coordinator(&["--workers", &worker.address]);
    let part = load("curved-arm");
    runtime().block_on(async {
        let mut client =
            v1::coordinator_client::CoordinatorClient::new(channel(&coordinator.address).await);
        let refused = client
            .submit_job(v1::SubmitJobRequest {
                part: Some(convert::v1::part_to_wire(&part)),
                parameters: Some(convert::v1::parameters_to_wire(&PlanConfig {
                    schedule: vec![5_000_000],
                    ..PlanConfig::default()
                })),
                mode: v1::Mode::Sync as i32,
                first_shards: 0,
                shard_size: 0,
                matrix: true,
            })
            .await
            .expect_err("too large");
        assert_refused(&refused, Code::InvalidArgument, "message limit");
    });
}

/// v2 streams the matrix on its own, in chunks of 1/32 of a message at most, equal to the
/// in-process one; v1 clients see the same job.
#[test]
fn the_matrix_streams_in_chunks_and_v1_sees_the_same_job() {
    let worker = WorkerProcess::start(&["--threads", "2"]);
    // Messages of 1 MiB: matrix chunks of 32 KiB.
    let coordinator = WorkerProcess::coordinator(&[
        "--workers",
        &worker.address,
        "--max-message-bytes",
        "1048576",
        "--shard-size",
        "500",
    ]);
    let part = load("flange-plate");
    let config = PlanConfig {
        schedule: vec![2_000],
        ..PlanConfig::default()
    };
    let expected = plan(&part, &config, PlanOutputs { matrix: true }, &|_| {}).expect("plans");
    let matrix = expected.matrix.as_ref().expect("kept");
    runtime().block_on(async {
        let channel = channel(&coordinator.address).await;
        let mut client = CoordinatorClient::new(channel.clone());
        let mut request = job(&part, &config);
        request.keep_matrix = true;
        let mut stream = client
            .submit_plan(request)
            .await
            .expect("admitted")
            .into_inner();
        let job_id = stream
            .message()
            .await
            .expect("stream")
            .expect("first event")
            .job_id;
        let (_, result) = follow(stream).await;
        let result = result.expect("finished");
        assert_same_numbers(&result, &expected);
        assert!(result.matrix_kept);
        assert!(result.result_json.is_none() && result.whisker_svg.is_none());
        let mut chunks = client
            .stream_matrix(v2::StreamMatrixRequest {
                job_id: job_id.clone(),
            })
            .await
            .expect("kept")
            .into_inner();
        let mut assembly = MatrixAssembly::default();
        let mut count = 0;
        while let Some(chunk) = chunks.message().await.expect("chunk") {
            assert!(chunk.bits.len() <= 32 * 1024, "{}", chunk.bits.len());
            assembly.push(chunk).expect("in order");
            count += 1;
        }
        let bytes = matrix.bits.as_bytes().len();
        // Whole rows of 20 bytes (160 grasps) per chunk.
        assert_eq!(count, bytes.div_ceil(32 * 1024 / 20 * 20), "{bytes} bytes");
        assert!(count >= 2, "{count} chunks of {bytes} bytes");
        assert_eq!(&assembly.finish().expect("whole"), matrix);
        // GetJob carries the files; v1's GetJob sees the same job, with result.json.
        let got = client
            .get_job(v2::GetJobRequest {
                job_id: job_id.clone(),
            })
            .await
            .expect("known")
            .into_inner();
        assert_eq!(got.state, v2::JobState::Done as i32);
        let Some(v2::job::Result::Plan(plan)) = got.result else {
            panic!("a plan result");
        };
        let json: serde_json::Value =
            serde_json::from_str(plan.result_json.as_deref().expect("result.json")).expect("JSON");
        assert_eq!(json["q_star"].as_f64(), Some(expected.q_star));
        let mut old = v1::coordinator_client::CoordinatorClient::new(channel);
        let status = old
            .get_job(v1::GetJobRequest { job_id })
            .await
            .expect("the same table")
            .into_inner();
        assert_eq!(status.state, v1::JobState::Done as i32);
        let old_json: serde_json::Value =
            serde_json::from_str(&status.result.expect("result").result_json).expect("JSON");
        assert_eq!(old_json, json);
    });
}

#[test]
fn progress_is_live_and_the_stream_ends_with_the_final_state() {
    let worker = WorkerProcess::start(&["--threads", "1"]);
    let coordinator =
        WorkerProcess::coordinator(&["--workers", &worker.address, "--shard-size", "10"]);
    let part = load("curved-arm");
    let config = PlanConfig {
        schedule: vec![1500],
        ..PlanConfig::default()
    };
    runtime().block_on(async {
        let mut client = CoordinatorClient::new(channel(&coordinator.address).await);
        let mut stream = client
            .submit_plan(job(&part, &config))
            .await
            .expect("admitted")
            .into_inner();
        let job_id = stream
            .message()
            .await
            .expect("stream")
            .expect("first")
            .job_id;
        let started = Instant::now();
        let mut seen_running = 0;
        while started.elapsed() < Duration::from_secs(60) {
            let status = client
                .get_job(v2::GetJobRequest {
                    job_id: job_id.clone(),
                })
                .await
                .expect("known")
                .into_inner();
            if status.state != v2::JobState::Running as i32 {
                break;
            }
            let evaluated = status.progress.expect("progress").evaluated;
            if evaluated > 0 && evaluated < 1500 {
                seen_running += 1;
                if seen_running >= 2 {
                    break;
                }
            }
            tokio::time::sleep(Duration::from_millis(100)).await;
        }
        assert!(
            seen_running >= 2,
            "GetJob showed no progress while the job ran"
        );
        let (progress, result) = follow(stream).await;
        result.expect("finished");
        assert!(progress.len() >= 2, "{progress:?}");
        assert!(
            progress
                .windows(2)
                .all(|w| w[0].evaluated <= w[1].evaluated)
        );
        let last = progress.last().expect("progress");
        assert_eq!((last.evaluated, last.total), (1500, 1500));
    });
}

/// A part on which every draw is invalid: 400 vertices about 1.6 apart under a vertex sigma of
/// 2, so every perturbation takes all its redraws.
fn hopeless_part() -> Part {
    let n = 400;
    let vertices: Vec<[f64; 2]> = (0..n)
        .map(|k| {
            let a = f64::from(k) * std::f64::consts::TAU / f64::from(n);
            [100.0 * a.cos(), 100.0 * a.sin()]
        })
        .collect();
    Part::from_spec(grasp_core::part::PartSpec {
        name: "hopeless".into(),
        units: "mm".into(),
        description: None,
        vertices,
        com: None,
        tolerance: None,
        gripper: None,
        drawing: None,
    })
    .expect("valid")
}

#[test]
fn cancelled_and_abandoned_shards_free_the_worker_quickly() {
    let worker = WorkerProcess::start(&["--threads", "1", "--max-concurrent-shards", "1"]);
    let coordinator = WorkerProcess::coordinator(&[
        "--workers",
        &worker.address,
        "--worker-slots",
        "1",
        "--shard-size",
        "1000",
    ]);
    let part = hopeless_part();
    let config = PlanConfig {
        schedule: vec![100_000],
        sampler: grasp_core::sampling::SamplerConfig { max_attempts: 256 },
        ..PlanConfig::default()
    };
    let probe_config = PlanConfig {
        schedule: vec![1],
        ..PlanConfig::default()
    };
    let square = load("rectangle");
    let probe = shard_request(&square, &probe_config, 0, 1);
    runtime().block_on(async {
        let mut worker_client = WorkerClient::new(channel(&worker.address).await);
        // Until the worker is free again: how long that took.
        let free_within = |mut client: WorkerClient<Channel>| {
            let probe = probe.clone();
            async move {
                let started = Instant::now();
                loop {
                    match client.evaluate_shard(probe.clone()).await {
                        Ok(_) => return started.elapsed(),
                        Err(s) if s.code() == Code::ResourceExhausted => {}
                        Err(s) => panic!("probe failed: {s:?}"),
                    }
                    assert!(started.elapsed() < Duration::from_secs(30), "never freed");
                    tokio::time::sleep(Duration::from_millis(10)).await;
                }
            }
        };

        // A job cancelled through the coordinator.
        let mut client = CoordinatorClient::new(channel(&coordinator.address).await);
        let mut stream = client
            .submit_plan(job(&part, &config))
            .await
            .expect("admitted")
            .into_inner();
        let job_id = stream
            .message()
            .await
            .expect("stream")
            .expect("first")
            .job_id;
        // Until the job holds the worker: how soon the coordinator's first shard reaches it
        // depends on the machine's load (a fixed wait was once too short under CI's load), and
        // once there the shard holds the worker for minutes.
        let started = Instant::now();
        loop {
            match worker_client.evaluate_shard(probe.clone()).await {
                Err(s) if s.code() == Code::ResourceExhausted => break,
                Err(s) => panic!("probe failed: {s:?}"),
                Ok(_) => {}
            }
            assert!(
                started.elapsed() < Duration::from_secs(30),
                "the job never held the worker"
            );
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
        client
            .cancel_job(v2::CancelJobRequest { job_id })
            .await
            .expect("cancel");
        let took = free_within(worker_client.clone()).await;
        assert!(took < Duration::from_secs(2), "freed after {took:?}");

        // A shard whose caller goes away (dropped call), straight at the worker.
        let shard = shard_request(&part, &config, 0, 1000);
        let mut abandoning = worker_client.clone();
        let _ = tokio::time::timeout(Duration::from_millis(700), abandoning.evaluate_shard(shard))
            .await;
        let took = free_within(worker_client).await;
        assert!(took < Duration::from_secs(2), "freed after {took:?}");
    });
}

#[test]
fn sigterm_ends_a_busy_worker_within_its_grace() {
    let worker = WorkerProcess::start(&["--threads", "1", "--shutdown-grace", "1"]);
    let part = hopeless_part();
    let config = PlanConfig {
        schedule: vec![100_000],
        sampler: grasp_core::sampling::SamplerConfig { max_attempts: 256 },
        ..PlanConfig::default()
    };
    let shard = shard_request(&part, &config, 0, 100_000);
    let mut worker = worker;
    runtime().block_on(async {
        let mut client = WorkerClient::new(channel(&worker.address).await);
        let call = tokio::spawn(async move { client.evaluate_shard(shard).await });
        tokio::time::sleep(Duration::from_millis(800)).await;
        worker.signal("TERM");
        let started = Instant::now();
        let answer = tokio::time::timeout(Duration::from_secs(20), call)
            .await
            .expect("answered")
            .expect("joins");
        let status = answer.expect_err("halted");
        assert!(
            matches!(
                status.code(),
                Code::Unavailable | Code::Cancelled | Code::Unknown
            ),
            "{status:?}"
        );
        loop {
            if let Some(exit) = worker.child.try_wait().expect("wait") {
                assert!(exit.success(), "{exit:?}");
                break;
            }
            assert!(
                started.elapsed() < Duration::from_secs(10),
                "still running after SIGTERM"
            );
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
    });
}

#[test]
fn server_reflection_lists_what_each_server_serves_in_both_versions() {
    use tonic_reflection::pb::v1alpha::ServerReflectionRequest;
    use tonic_reflection::pb::v1alpha::server_reflection_client::ServerReflectionClient;
    use tonic_reflection::pb::v1alpha::server_reflection_request::MessageRequest;
    use tonic_reflection::pb::v1alpha::server_reflection_response::MessageResponse;
    let worker = WorkerProcess::start(&[]);
    let coordinator = WorkerProcess::coordinator(&["--workers", &worker.address]);
    runtime().block_on(async {
        for (address, serves, not) in [
            (
                &worker.address,
                ["grasp.v2.Worker", "grasp.v1.Worker"],
                "grasp.v2.Coordinator",
            ),
            (
                &coordinator.address,
                ["grasp.v2.Coordinator", "grasp.v1.Coordinator"],
                "grasp.v2.Worker",
            ),
        ] {
            let mut client = ServerReflectionClient::new(channel(address).await);
            let request = ServerReflectionRequest {
                host: String::new(),
                message_request: Some(MessageRequest::ListServices(String::new())),
            };
            let mut answers = client
                .server_reflection_info(tokio_stream::iter([request]))
                .await
                .expect("v1alpha is served")
                .into_inner();
            let answer = answers.message().await.expect("answer").expect("one");
            let Some(MessageResponse::ListServicesResponse(list)) = answer.message_response else {
                panic!("unexpected answer {answer:?}");
            };
            let names: Vec<String> = list.service.into_iter().map(|s| s.name).collect();
            for serves in serves {
                assert!(names.iter().any(|n| n == serves), "{names:?}");
            }
            assert!(!names.iter().any(|n| n == not), "{names:?}");
            assert!(
                names.iter().any(|n| n == "grpc.health.v1.Health"),
                "{names:?}"
            );
        }
    });
}

#[test]
fn unbounded_threads_bad_shutdown_grace_and_no_worker_slots_are_refused() {
    let dir = tempfile::tempdir().expect("tempdir");
    let output = std::process::Command::new(grasp_tests::binary("grasp-worker"))
        .args(["--listen", "127.0.0.1:0", "--threads", "100000"])
        .output()
        .expect("runs");
    assert_eq!(output.status.code(), Some(2));
    assert!(
        stderr(&output).contains("invalid threads = 100000"),
        "{}",
        stderr(&output)
    );
    let output = grasp(
        &[
            "plan",
            example_part("rectangle").to_str().expect("utf-8"),
            "--threads",
            "10000",
        ],
        dir.path(),
    );
    assert_eq!(output.status.code(), Some(2));
    assert!(
        stderr(&output).contains("invalid threads = 10000"),
        "{}",
        stderr(&output)
    );
    let output = std::process::Command::new(grasp_tests::binary("grasp-worker"))
        .args(["--listen", "127.0.0.1:0", "--shutdown-grace", "-1"])
        .output()
        .expect("runs");
    assert_eq!(output.status.code(), Some(2));
    // No slots is refused as the coordinator's --worker-slots 0 is, not served as one.
    let output = std::process::Command::new(grasp_tests::binary("grasp-worker"))
        .args(["--listen", "127.0.0.1:0", "--max-concurrent-shards", "0"])
        .output()
        .expect("runs");
    assert_eq!(output.status.code(), Some(2));
    assert!(
        stderr(&output).contains("invalid max-concurrent-shards = 0: from 1 to 1024"),
        "{}",
        stderr(&output)
    );
}

/// Fair sharing: two jobs that would each hold the worker for minutes (shard_size 10^7 on a
/// long plan; every draw rejected, 256 times, on a 400-vertex part) do not hold it against a
/// small job: shards are cut to a bounded amount of work, so the small job's shards go between
/// theirs, and it finishes within seconds instead of after them.
#[test]
fn a_small_job_finishes_within_seconds_beside_two_huge_ones() {
    let worker = WorkerProcess::start(&["--threads", "1"]);
    let coordinator = WorkerProcess::coordinator(&["--workers", &worker.address]);
    let part = load("l-bracket");
    let small = job(
        &part,
        &PlanConfig {
            schedule: vec![200],
            ..PlanConfig::default()
        },
    );
    let expected = in_process(
        &part,
        &PlanConfig {
            schedule: vec![200],
            ..PlanConfig::default()
        },
    );
    runtime().block_on(async {
        let channel = channel(&coordinator.address).await;
        let mut client = CoordinatorClient::new(channel.clone());
        // Alone: the small job's own time on this machine.
        let started = Instant::now();
        let stream = client.submit_plan(small.clone()).await.expect("admitted");
        let (_, alone) = follow(stream.into_inner()).await;
        assert_same_numbers(&alone.expect("finishes"), &expected);
        let idle = started.elapsed();
        let mut huge = job(
            &part,
            &PlanConfig {
                schedule: vec![5_000_000],
                ..PlanConfig::default()
            },
        );
        huge.shard_size = Some(10_000_000);
        let hopeless = v2::SubmitPlanRequest {
            shard_size: Some(1_000),
            ..job(
                &hopeless_part(),
                &PlanConfig {
                    schedule: vec![5_000],
                    sampler: grasp_core::sampling::SamplerConfig { max_attempts: 256 },
                    ..PlanConfig::default()
                },
            )
        };
        let mut ids = Vec::new();
        let mut streams = Vec::new();
        for request in [huge, hopeless] {
            let mut stream = client
                .submit_plan(request)
                .await
                .expect("admitted")
                .into_inner();
            let first = stream.message().await.expect("streams").expect("an event");
            ids.push(first.job_id);
            streams.push(stream);
        }
        // Both are at work on the worker.
        tokio::time::sleep(Duration::from_secs(2)).await;
        let started = Instant::now();
        let reseeded = v2::SubmitPlanRequest {
            no_cache: true,
            ..small.clone()
        };
        let stream = client.submit_plan(reseeded).await.expect("admitted");
        let (_, beside) =
            tokio::time::timeout(Duration::from_secs(60), follow(stream.into_inner()))
                .await
                .expect("the small job is not starved");
        assert_same_numbers(&beside.expect("finishes"), &expected);
        let took = started.elapsed();
        eprintln!("small job alone {idle:?}, beside two huge ones {took:?}");
        // Each huge job holds the worker for at most one bounded shard at a time (about a
        // quarter second of a core), so each of the small job's 8 shards waits for at most one
        // of each; unbounded, it waited for the hopeless job's 24 s shards and the huge job's
        // whole 2.5 minutes.
        assert!(took < Duration::from_secs(20), "{took:?}");
        for id in ids {
            let cancelled = client
                .cancel_job(v2::CancelJobRequest { job_id: id })
                .await
                .expect("cancels")
                .into_inner();
            assert!(cancelled.cancelled);
        }
    });
}

/// A worker stopped mid-job (SIGSTOP: its connections stay open, its calls hang) costs a
/// synchronous job seconds, not three 60 s shard deadlines: its shard is a straggler against
/// the job's own median and runs again on the other worker; its failed health check keeps it
/// out until it answers again. The result is the in-process one.
#[test]
fn a_stopped_worker_costs_a_synchronous_job_seconds_not_its_deadlines() {
    let dir = tempfile::tempdir().expect("tempdir");
    let part = example_part("curved-arm");
    let job_flags = ["-n", "60000", "--shard-size", "200"];
    let local = dir.path().join("local");
    let mut args = vec!["plan", part.to_str().expect("utf-8"), "-q", "--out"];
    args.push(local.to_str().expect("utf-8"));
    args.extend_from_slice(&job_flags);
    assert!(grasp(&args, dir.path()).status.success());
    let stopped = WorkerProcess::start(&["--threads", "1"]);
    let other = WorkerProcess::start(&["--threads", "1"]);
    let out = dir.path().join("through");
    let list = format!("{},{}", stopped.address, other.address);
    let mut args = vec!["plan", part.to_str().expect("utf-8"), "--out"];
    args.push(out.to_str().expect("utf-8"));
    args.extend_from_slice(&job_flags);
    args.extend_from_slice(&["--workers", &list]);
    let started = Instant::now();
    let child = std::process::Command::new(grasp_tests::binary("grasp"))
        .args(&args)
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("grasp runs");
    std::thread::sleep(Duration::from_millis(800));
    let signal = |name: &str| {
        let status = std::process::Command::new("kill")
            .args([name, &stopped.child.id().to_string()])
            .status()
            .expect("kill runs");
        assert!(status.success());
    };
    signal("-STOP");
    let output = child.wait_with_output().expect("grasp finishes");
    let took = started.elapsed();
    signal("-CONT");
    eprintln!("the job with a worker stopped took {took:?}");
    assert!(
        output.status.success(),
        "{}",
        String::from_utf8_lossy(&output.stderr)
    );
    assert_eq!(reproducible_result(&out), reproducible_result(&local));
    // Seconds of work and a straggler's two, against 185 s (three 60 s shard deadlines)
    // before. The bound is two deadlines, not the usual ~20 s, so that a machine busy with
    // other work (a CI run beside builds took 72 s here) cannot fail it, while waiting for
    // the deadlines still does.
    assert!(took < Duration::from_secs(120), "{took:?}");
    let report = grasp_tests::worker_report(&out, &stopped.address);
    assert!(report["cancelled"].as_u64() >= Some(1), "{report:?}");
}
