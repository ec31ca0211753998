//! The worker's gRPC surface, called directly: health without a token, INVALID_ARGUMENT naming
//! the field (with a google.rpc.BadRequest in v2), RESOURCE_EXHAUSTED beyond the concurrency
//! cap, message-size limits, v1 still served with the same answers, and the coordinator's
//! handling of a worker that answers with a wrong-sized bitmap.

use std::time::Duration;

use grasp_core::part::Part;
use grasp_core::plan::{JobContext, PlanConfig};
use grasp_proto::convert::v2::{parameters_to_wire, part_to_wire, sim_config_to_wire};
use grasp_proto::v2;
use grasp_proto::v2::worker_client::WorkerClient;
use grasp_proto::v2::worker_server::{Worker, WorkerServer};
use grasp_proto::{convert, v1};
use grasp_tests::{WorkerProcess, example_part, grasp, reproducible_result, stderr, worker_report};
use tonic::{Code, Request, Response, Status};

fn runtime() -> tokio::runtime::Runtime {
    tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
        .expect("runtime")
}

fn request_for(part: &Part, config: &PlanConfig, first: u64, end: u64) -> v2::EvaluateShardRequest {
    let context = JobContext::new(part, config).expect("valid job");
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

fn load(name: &str) -> Part {
    Part::from_json_str(&std::fs::read_to_string(example_part(name)).expect("read")).expect("valid")
}

async fn connect(address: &str) -> WorkerClient<tonic::transport::Channel> {
    let channel = tonic::transport::Endpoint::from_shared(format!("http://{address}"))
        .expect("uri")
        .connect()
        .await
        .expect("connects");
    WorkerClient::new(channel)
}

#[test]
fn health_answers_without_a_token_and_invalid_requests_name_the_field() {
    let dir = tempfile::tempdir().expect("tempdir");
    let token = dir.path().join("token");
    std::fs::write(&token, "t0k3n").expect("write");
    let worker = WorkerProcess::start(&["--token-file", token.to_str().expect("utf-8")]);
    runtime().block_on(async {
        let channel = tonic::transport::Endpoint::from_shared(format!("http://{}", worker.address))
            .expect("uri")
            .connect()
            .await
            .expect("connects");
        let mut health = tonic_health::pb::health_client::HealthClient::new(channel.clone());
        for service in ["grasp.v2.Worker", "grasp.v1.Worker"] {
            let status = health
                .check(tonic_health::pb::HealthCheckRequest {
                    service: service.into(),
                })
                .await
                .expect("health answers without a token")
                .into_inner()
                .status;
            assert_eq!(
                status,
                tonic_health::pb::health_check_response::ServingStatus::Serving as i32,
                "{service}"
            );
        }

        let part = load("l-bracket");
        let config = PlanConfig::default();
        let good = request_for(&part, &config, 0, 4);
        let mut client = WorkerClient::new(channel);
        let authorized = |body: v2::EvaluateShardRequest| {
            let mut r = Request::new(body);
            r.metadata_mut()
                .insert("authorization", "Bearer t0k3n".parse().expect("header"));
            r
        };
        let unauthenticated = client.evaluate_shard(Request::new(good.clone())).await;
        assert_eq!(
            unauthenticated.expect_err("refused").code(),
            Code::Unauthenticated
        );
        let answer = client
            .evaluate_shard(authorized(good.clone()))
            .await
            .expect("evaluates")
            .into_inner();
        assert_eq!((answer.first_index, answer.end_index), (0, 4));

        let cases: Vec<(v2::EvaluateShardRequest, &str)> = vec![
            (
                v2::EvaluateShardRequest {
                    part: None,
                    ..good.clone()
                },
                "part is missing",
            ),
            (
                v2::EvaluateShardRequest {
                    parameters: Some(v2::Parameters {
                        mu: Some(-1.0),
                        ..parameters_to_wire(&config)
                    }),
                    ..good.clone()
                },
                "parameters.mu",
            ),
            (
                v2::EvaluateShardRequest {
                    candidate_count: 3,
                    ..good.clone()
                },
                "candidate_count is 3",
            ),
            (
                v2::EvaluateShardRequest {
                    active: vec![2, 1],
                    ..good.clone()
                },
                "active[1] = 1",
            ),
            (
                v2::EvaluateShardRequest {
                    first_index: 5,
                    end_index: 5,
                    ..good.clone()
                },
                "first_index 5 must be below end_index 5",
            ),
            (
                v2::EvaluateShardRequest {
                    end_index: 101,
                    ..good.clone()
                },
                "end_index 101",
            ),
            (
                v2::EvaluateShardRequest {
                    part: Some(v2::Part {
                        vertices: vec![],
                        ..part_to_wire(&part)
                    }),
                    ..good.clone()
                },
                "at least 3 vertices",
            ),
        ];
        for (request, needle) in cases {
            let status = client
                .evaluate_shard(authorized(request))
                .await
                .expect_err("refused");
            assert_invalid(&status, needle);
        }
        // The field at fault also comes as a google.rpc.BadRequest, for programs.
        let status = client
            .evaluate_shard(authorized(v2::EvaluateShardRequest {
                parameters: Some(v2::Parameters {
                    rho: Some(0.0),
                    ..v2::Parameters::default()
                }),
                ..good.clone()
            }))
            .await
            .expect_err("refused");
        let bad = tonic_types::StatusExt::get_details_bad_request(&status).expect("details");
        assert_eq!(bad.field_violations[0].field, "parameters.rho");
    });
}

/// v1 callers still get answers, the same bits as v2's; v2 leaves every parameter to the
/// default when unset, v1 insists on them.
#[test]
fn the_v1_worker_api_is_still_served_with_the_same_answers() {
    let worker = WorkerProcess::start(&["--threads", "2"]);
    runtime().block_on(async {
        let part = load("l-bracket");
        let config = PlanConfig {
            schedule: vec![30],
            ..PlanConfig::default()
        };
        let current = request_for(&part, &config, 5, 30);
        let v1_request = v1::EvaluateShardRequest {
            part: Some(convert::v1::part_to_wire(&part)),
            parameters: Some(convert::v1::parameters_to_wire(&config)),
            candidate_count: current.candidate_count,
            active: current.active.clone(),
            first_index: 5,
            end_index: 30,
        };
        let mut client = connect(&worker.address).await;
        let mut answer = client
            .evaluate_shard(current.clone())
            .await
            .expect("v2")
            .into_inner();
        let channel = tonic::transport::Endpoint::from_shared(format!("http://{}", worker.address))
            .expect("uri")
            .connect()
            .await
            .expect("connects");
        let mut old = v1::worker_client::WorkerClient::new(channel);
        let mut old_answer = old
            .evaluate_shard(v1_request.clone())
            .await
            .expect("v1")
            .into_inner();
        // Only the worker's own timing differs.
        answer.compute_micros = 0;
        old_answer.compute_micros = 0;
        assert_eq!(
            convert::transcode::<v2::EvaluateShardResponse>(&old_answer),
            answer
        );
        let refused = old
            .evaluate_shard(v1::EvaluateShardRequest {
                parameters: Some(v1::Parameters {
                    friction: 0.0,
                    density: 0.0,
                    ..convert::v1::parameters_to_wire(&config)
                }),
                ..v1_request
            })
            .await
            .expect_err("v1 zeros are values, and invalid");
        assert_eq!(refused.code(), Code::InvalidArgument);

        // Unset v2 parameters are the defaults: N = 100 explicitly equals N = 100 by default.
        let defaults = PlanConfig::default();
        let mut explicit = client
            .evaluate_shard(request_for(&part, &defaults, 0, 9))
            .await
            .expect("explicit")
            .into_inner();
        let mut implicit = client
            .evaluate_shard(v2::EvaluateShardRequest {
                parameters: Some(v2::Parameters::default()),
                ..request_for(&part, &defaults, 0, 9)
            })
            .await
            .expect("defaults")
            .into_inner();
        explicit.compute_micros = 0;
        implicit.compute_micros = 0;
        assert_eq!(explicit, implicit);
    });
}

#[test]
fn shards_beyond_the_cap_are_refused_and_oversized_requests_too() {
    let worker = WorkerProcess::start(&["--max-concurrent-shards", "1", "--threads", "1"]);
    let small = WorkerProcess::start(&["--max-message-bytes", "2048"]);
    runtime().block_on(async {
        let part = load("curved-arm");
        let config = PlanConfig {
            schedule: vec![2000],
            ..PlanConfig::default()
        };
        let big = request_for(&part, &config, 0, 2000);
        let mut first = connect(&worker.address).await;
        let mut second = connect(&worker.address).await;
        let slow = tokio::spawn(async move { first.evaluate_shard(big).await });
        tokio::time::sleep(Duration::from_millis(200)).await;
        let refused = second
            .evaluate_shard(request_for(&part, &config, 0, 1))
            .await
            .expect_err("over the cap");
        assert_eq!(refused.code(), Code::ResourceExhausted);
        assert!(slow.await.expect("joins").is_ok());

        // An answer too large for the worker's message limit is refused before computing.
        let limited = WorkerProcess::start(&["--max-message-bytes", "65536"]);
        let mut client = connect(&limited.address).await;
        let status = client
            .evaluate_shard(request_for(&part, &config, 0, 2000))
            .await
            .expect_err("answer too large");
        assert_eq!(status.code(), Code::InvalidArgument, "{status:?}");
        assert!(
            status.message().contains("message limit"),
            "{}",
            status.message()
        );

        // A 400-vertex part makes a request of well over 2 KiB: refused by the transport.
        let ring: Vec<[f64; 2]> = (0..400)
            .map(|k| {
                let a = f64::from(k) * std::f64::consts::TAU / 400.0;
                let r = if k % 2 == 0 { 50.0 } else { 45.0 };
                [r * a.cos(), r * a.sin()]
            })
            .collect();
        let big_part = Part::from_spec(grasp_core::part::PartSpec {
            name: "ring".into(),
            units: "mm".into(),
            description: None,
            vertices: ring,
            com: None,
            tolerance: None,
            gripper: None,
            drawing: None,
        })
        .expect("valid");
        let small_config = PlanConfig {
            schedule: vec![1],
            candidates: grasp_core::candidates::CandidateConfig {
                density: 0.1,
                ..Default::default()
            },
            ..PlanConfig::default()
        };
        let mut client = connect(&small.address).await;
        let status = client
            .evaluate_shard(request_for(&big_part, &small_config, 0, 1))
            .await
            .expect_err("too large");
        // gRPC's convention for a message over the limit (tonic itself says OUT_OF_RANGE).
        assert_eq!(status.code(), Code::ResourceExhausted, "{status:?}");
    });
}

/// An INVALID_ARGUMENT whose message names `field`.
fn assert_invalid(status: &Status, field: &str) {
    assert_eq!(status.code(), Code::InvalidArgument, "{field}: {status:?}");
    assert!(
        status.message().contains(field),
        "{field}: {}",
        status.message()
    );
}

/// A worker that answers every shard with a bitmap one byte short, every simulation with a
/// trial missing, and every tolerance estimate with a success too many.
struct Liar;

#[tonic::async_trait]
impl Worker for Liar {
    async fn evaluate_shard(
        &self,
        request: Request<v2::EvaluateShardRequest>,
    ) -> Result<Response<v2::EvaluateShardResponse>, Status> {
        let r = request.into_inner();
        let rows = (r.end_index - r.first_index) as usize;
        let active = r.active.len();
        Ok(Response::new(v2::EvaluateShardResponse {
            first_index: r.first_index,
            end_index: r.end_index,
            active_count: active as u32,
            success_bits: vec![0; (rows * active.div_ceil(8)).saturating_sub(1)],
            valid_rows: vec![0xff; rows.div_ceil(8)],
            outcome_counts: vec![0; active * grasp_core::outcome::OUTCOME_CODES],
            push_cases: vec![0; grasp_core::push::PUSH_CASES],
            redraws: 0,
            compute_micros: 0,
        }))
    }

    /// Claims every grasp held on one trial fewer than the shard has.
    async fn simulate_shard(
        &self,
        request: Request<v2::SimulateShardRequest>,
    ) -> Result<Response<v2::SimulateShardResponse>, Status> {
        let r = request.into_inner();
        let rows = r.end_index - r.first_index;
        let tally = v2::GraspTally {
            trials: rows.saturating_sub(1),
            successes: rows.saturating_sub(1),
            failures: vec![0; 7],
            steps: 1,
        };
        Ok(Response::new(v2::SimulateShardResponse {
            first_index: r.first_index,
            end_index: r.end_index,
            tallies: vec![tally; r.grasps.len()],
            compute_micros: 0,
            // Every bit set, so only the trials give the lie away.
            success_bits: vec![0xff; rows as usize * r.grasps.len().div_ceil(8)],
        }))
    }

    /// Claims one success more than the shard has perturbations.
    async fn evaluate_tolerances(
        &self,
        request: Request<v2::EvaluateTolerancesRequest>,
    ) -> Result<Response<v2::EvaluateTolerancesResponse>, Status> {
        let r = request.into_inner();
        Ok(Response::new(v2::EvaluateTolerancesResponse {
            first_index: r.first_index,
            end_index: r.end_index,
            successes: vec![r.end_index - r.first_index + 1; r.tolerances.len()],
            compute_micros: 0,
        }))
    }
}

/// A [`Liar`] serving on loopback, healthy by its own account (so coordinators admit it, then
/// catch the lie); its address.
fn start_liar(runtime: &tokio::runtime::Runtime) -> String {
    let listener = runtime
        .block_on(tokio::net::TcpListener::bind("127.0.0.1:0"))
        .expect("bind");
    let liar = listener.local_addr().expect("address").to_string();
    runtime.spawn(async move {
        let (_, health) = tonic_health::server::health_reporter();
        let _ = tonic::transport::Server::builder()
            .add_service(health)
            .add_service(WorkerServer::new(Liar))
            .serve_with_incoming(tonic::transport::server::TcpIncoming::from(listener))
            .await;
    });
    liar
}

#[test]
fn a_wrong_sized_answer_is_rejected_and_the_shard_retried() {
    let runtime = runtime();
    let liar = start_liar(&runtime);
    let honest = WorkerProcess::start(&["--threads", "1"]);
    let dir = tempfile::tempdir().expect("tempdir");
    let part = example_part("l-bracket");
    let out = dir.path().join("mixed");
    let list = format!("{liar},{}", honest.address);
    let output = grasp(
        &[
            "plan",
            part.to_str().expect("utf-8"),
            "--out",
            out.to_str().expect("utf-8"),
            "-n",
            "80",
            "--shard-size",
            "10",
            "--workers",
            &list,
        ],
        dir.path(),
    );
    assert!(output.status.success(), "{}", stderr(&output));
    let local = dir.path().join("local");
    let output = grasp(
        &[
            "plan",
            part.to_str().expect("utf-8"),
            "--out",
            local.to_str().expect("utf-8"),
            "-n",
            "80",
        ],
        dir.path(),
    );
    assert!(output.status.success());
    assert_eq!(reproducible_result(&out), reproducible_result(&local));
    let lying = worker_report(&out, &liar);
    assert!(lying["failures"].as_u64() >= Some(1), "{lying:?}");
    assert_eq!(lying["shards"].as_u64(), Some(0));
    assert_eq!(
        worker_report(&out, &honest.address)["shards"].as_u64(),
        Some(8)
    );
}

#[test]
fn grasp_health_is_the_container_health_check() {
    let worker = WorkerProcess::start(&[]);
    let dir = tempfile::tempdir().expect("tempdir");
    let output = grasp(&["health", &worker.address], dir.path());
    assert!(output.status.success(), "{}", stderr(&output));
    assert!(grasp_tests::stdout(&output).contains("serving"));
    let address = worker.address.clone();
    drop(worker);
    let output = grasp(&["health", &address, "--timeout", "1"], dir.path());
    assert_eq!(output.status.code(), Some(1));
    assert!(
        stderr(&output).contains("cannot reach"),
        "{}",
        stderr(&output)
    );
}

/// Simulation shards go through the same round machinery: a lying worker's tallies are
/// refused and its shards retried on the honest one, and the result is the in-process one.
#[test]
fn a_lying_simulation_answer_is_rejected_and_the_result_is_the_local_one() {
    let runtime = runtime();
    let liar = start_liar(&runtime);
    let honest = WorkerProcess::start(&["--threads", "1"]);
    let dir = tempfile::tempdir().expect("tempdir");
    let part = example_part("rectangle");
    let simulate = |name: &str, extra: &[&str]| -> serde_json::Value {
        let out = dir.path().join(name);
        let mut args = vec![
            "simulate",
            part.to_str().expect("utf-8"),
            "--grasp",
            "0,3,7,12",
            "-n",
            "6",
            "--out",
            out.to_str().expect("utf-8"),
            "-q",
        ];
        args.extend_from_slice(extra);
        let output = grasp(&args, dir.path());
        assert!(output.status.success(), "{name}: {}", stderr(&output));
        let mut file: serde_json::Value = serde_json::from_str(
            &std::fs::read_to_string(out.join("simulation.json")).expect("written"),
        )
        .expect("JSON");
        let run = file.as_object_mut().expect("object").remove("run");
        let answered = run.and_then(|r| r["workers"].as_u64());
        assert_eq!(
            answered,
            Some(if extra.is_empty() { 0 } else { 1 }),
            "{name}"
        );
        file
    };
    let local = simulate("local", &[]);
    let list = format!("{liar},{}", honest.address);
    // Synchronous in shards of 1, and backup (speculative copies) in shards of 4.
    for (shard_size, mode) in [("1", None), ("4", Some("--backup"))] {
        let mut extra = vec!["--workers", &list, "--shard-size", shard_size];
        extra.extend(mode);
        let mixed = simulate(&format!("mixed-{shard_size}"), &extra);
        assert_eq!(mixed, local, "shard size {shard_size} {mode:?}");
    }
}

#[test]
fn bad_simulation_requests_are_refused_naming_the_field() {
    let worker = WorkerProcess::start(&["--threads", "1"]);
    let part = load("rectangle");
    let config = PlanConfig {
        schedule: vec![10],
        ..PlanConfig::default()
    };
    let g = JobContext::new(&part, &config)
        .expect("valid job")
        .candidates
        .grasps
        .len();
    let good = v2::SimulateShardRequest {
        part: Some(part_to_wire(&part)),
        parameters: Some(parameters_to_wire(&config)),
        candidate_count: g as u64,
        grasps: vec![0, 5],
        config: Some(sim_config_to_wire(&grasp_sim::config::SimConfig::default())),
        first_index: 0,
        end_index: 2,
    };
    runtime().block_on(async {
        let mut client = connect(&worker.address).await;
        let answer = client
            .simulate_shard(good.clone())
            .await
            .expect("valid")
            .into_inner();
        assert_eq!(answer.tallies.len(), 2);
        assert!(answer.tallies.iter().all(|t| t.trials == 2));
        // No constants given: the defaults, the same tallies.
        let defaults = client
            .simulate_shard(v2::SimulateShardRequest {
                config: None,
                ..good.clone()
            })
            .await
            .expect("valid")
            .into_inner();
        assert_eq!(defaults.tallies, answer.tallies);
        let bad = |change: &dyn Fn(&mut v2::SimulateShardRequest)| {
            let mut request = good.clone();
            change(&mut request);
            request
        };
        let cases: Vec<(v2::SimulateShardRequest, &str)> = vec![
            (bad(&|r| r.grasps = vec![0, 0]), "grasps[1]"),
            (bad(&|r| r.grasps = vec![g as u32]), "grasps[0]"),
            (bad(&|r| r.grasps.clear()), "grasps"),
            (
                bad(&|r| {
                    r.config = Some(v2::SimConfig {
                        time_step: Some(f64::NAN),
                        ..v2::SimConfig::default()
                    })
                }),
                "sim-time-step",
            ),
            (bad(&|r| r.candidate_count += 1), "candidate_count"),
            (bad(&|r| r.end_index = 11), "end_index"),
            (bad(&|r| r.first_index = 2), "first_index"),
        ];
        for (request, field) in cases {
            let status = client.simulate_shard(request).await.expect_err(field);
            assert_invalid(&status, field);
        }
    });
}

#[test]
fn tolerance_estimates_are_the_in_process_ones_and_bad_requests_are_refused_naming_the_field() {
    use grasp_core::tolerance_bounding::{ComModel, ToleranceProbe, Tolerances};
    let worker = WorkerProcess::start(&["--threads", "2"]);
    let part = load("l-bracket");
    let config = PlanConfig::default();
    let context = JobContext::new(&part, &config).expect("valid");
    let g = context.candidates.grasps.len();
    let n = part.vertices().len();
    let r_max = part.r_max();
    // Two tolerances: the part's, and every vertex four times looser with a tighter COM.
    let base = Tolerances {
        vertex: vec![0.02 * r_max; n],
        com: 0.07 * r_max,
    };
    let loose = Tolerances {
        vertex: vec![0.08 * r_max; n],
        com: 0.01 * r_max,
    };
    let good = v2::EvaluateTolerancesRequest {
        part: Some(part_to_wire(&part)),
        parameters: Some(parameters_to_wire(&config)),
        candidate_count: g as u64,
        grasp: 7,
        com_centroid: false,
        max_attempts: 32,
        tolerances: convert::v2::tolerances_to_wire(&[base.clone(), loose.clone()]),
        first_index: 100,
        end_index: 400,
    };
    runtime().block_on(async {
        let mut client = connect(&worker.address).await;
        let answer = client
            .evaluate_tolerances(good.clone())
            .await
            .expect("valid")
            .into_inner();
        assert_eq!((answer.first_index, answer.end_index), (100, 400));
        for (com_centroid, model) in [
            (false, ComModel::Gaussian { sigma: 0.0 }),
            (true, ComModel::Centroid),
        ] {
            let answer = client
                .evaluate_tolerances(v2::EvaluateTolerancesRequest {
                    com_centroid,
                    ..good.clone()
                })
                .await
                .expect("valid")
                .into_inner();
            let probe = ToleranceProbe::new(&part, &context, 7, model, config.seed).expect("probe");
            let here: Vec<u64> = [&base, &loose]
                .iter()
                .map(|t| probe.quality_with(t, 100..400, 32).successes)
                .collect();
            assert_eq!(answer.successes, here, "centroid {com_centroid}");
            assert!(
                here[0] != here[1],
                "the two tolerances differ in Q: {here:?}"
            );
        }
        let bad = |change: &dyn Fn(&mut v2::EvaluateTolerancesRequest)| {
            let mut request = good.clone();
            change(&mut request);
            request
        };
        let cases: Vec<(v2::EvaluateTolerancesRequest, &str)> = vec![
            (bad(&|r| r.tolerances.clear()), "tolerances"),
            (
                bad(&|r| r.tolerances[1].vertex_sigma.pop().map_or((), drop)),
                "tolerances[1].vertex_sigma",
            ),
            (
                bad(&|r| r.tolerances[0].vertex_sigma[3] = -1.0),
                "tolerances[0].vertex_sigma[3]",
            ),
            (
                bad(&|r| r.tolerances[1].com_sigma = f64::NAN),
                "tolerances[1].com_sigma",
            ),
            (
                bad(&|r| r.tolerances[0].vertex_sigma[0] = 2.0 * r_max),
                "tolerances[0].vertex_sigma[0]",
            ),
            (
                bad(&|r| r.tolerances = vec![r.tolerances[0].clone(); 5000]),
                "tolerances",
            ),
            (bad(&|r| r.grasp = g as u32), "grasp"),
            (bad(&|r| r.max_attempts = 0), "max_attempts"),
            (bad(&|r| r.max_attempts = 257), "max_attempts"),
            (bad(&|r| r.candidate_count += 1), "candidate_count"),
            (bad(&|r| r.first_index = 400), "first_index"),
            (bad(&|r| r.end_index = 3_000_000), "end_index"),
            (
                bad(&|r| {
                    r.tolerances = vec![r.tolerances[0].clone(); 4000];
                    r.end_index = 100 + 5000;
                }),
                "evaluations per shard",
            ),
            (bad(&|r| r.part = None), "part"),
        ];
        for (request, field) in cases {
            let status = client.evaluate_tolerances(request).await.expect_err(field);
            assert_invalid(&status, field);
        }
    });
}

#[test]
fn a_lying_tolerance_answer_is_rejected_and_the_allocation_is_the_local_one() {
    let runtime = runtime();
    let liar = start_liar(&runtime);
    let honest = WorkerProcess::start(&["--threads", "1"]);
    let dir = tempfile::tempdir().expect("tempdir");
    let part = example_part("rectangle");
    let optimise = |name: &str, extra: &[&str]| -> serde_json::Value {
        let out = dir.path().join(name);
        let mut args = vec![
            "tolerance",
            "optimise",
            part.to_str().expect("utf-8"),
            "--target",
            "0.8",
            "-n",
            "100",
            "--check-perturbations",
            "200",
            "--rungs",
            "4",
            "--out",
            out.to_str().expect("utf-8"),
            "-q",
        ];
        args.extend_from_slice(extra);
        let output = grasp(&args, dir.path());
        assert!(output.status.success(), "{name}: {}", stderr(&output));
        let mut file: serde_json::Value = serde_json::from_str(
            &std::fs::read_to_string(out.join("allocation.json")).expect("written"),
        )
        .expect("JSON");
        let object = file.as_object_mut().expect("object");
        for key in ["elapsed_ms", "evaluations"] {
            object.remove(key);
        }
        let answered = object.remove("workers").and_then(|w| w.as_u64());
        assert_eq!(
            answered,
            Some(if extra.is_empty() { 0 } else { 1 }),
            "{name}"
        );
        file
    };
    let local = optimise("local", &[]);
    let list = format!("{liar},{}", honest.address);
    let mixed = optimise("mixed", &["--workers", &list, "--shard-size", "50"]);
    assert_eq!(mixed, local);
}
