//! The Coordinator API (v2) end to end: `grasp coordinator` in front of real workers, a job
//! submitted by `grasp plan --coordinator` (its matrix streamed back), and GetJob /
//! CancelJob called directly.

use std::time::Duration;

use grasp_core::part::Part;
use grasp_core::plan::PlanConfig;
use grasp_proto::convert::v2::{parameters_to_wire, part_to_wire, sim_config_to_wire};
use grasp_proto::v2;
use grasp_proto::v2::coordinator_client::CoordinatorClient;
use grasp_tests::{WorkerProcess, example_part, grasp, reproducible_result, stderr, without_run};
use tonic::Code;

#[test]
fn a_job_through_the_coordinator_equals_the_in_process_run() {
    let dir = tempfile::tempdir().expect("tempdir");
    let token = dir.path().join("token");
    std::fs::write(&token, "shared-secret").expect("write");
    let token_arg = token.to_str().expect("utf-8");
    let workers: Vec<WorkerProcess> = (0..2)
        .map(|_| WorkerProcess::start(&["--threads", "1", "--token-file", token_arg]))
        .collect();
    let list = format!("{},{}", workers[0].address, workers[1].address);
    let coordinator = WorkerProcess::coordinator(&["--workers", &list, "--token-file", token_arg]);
    let url = format!("http://{}", coordinator.address);
    let part = example_part("z-bracket");
    let part_arg = part.to_str().expect("utf-8");
    let remote = dir.path().join("remote");
    let remote_matrix = dir.path().join("remote.bin");
    let output = grasp(
        &[
            "plan",
            part_arg,
            "--coordinator",
            &url,
            "--token-file",
            token_arg,
            "-n",
            "60",
            "--shard-size",
            "7",
            "--out",
            remote.to_str().expect("utf-8"),
            "--matrix",
            remote_matrix.to_str().expect("utf-8"),
        ],
        dir.path(),
    );
    assert!(output.status.success(), "{}", stderr(&output));
    let local = dir.path().join("local");
    let local_matrix = dir.path().join("local.bin");
    let output = grasp(
        &[
            "plan",
            part_arg,
            "-n",
            "60",
            "--out",
            local.to_str().expect("utf-8"),
            "--matrix",
            local_matrix.to_str().expect("utf-8"),
            "-q",
        ],
        dir.path(),
    );
    assert!(output.status.success());
    assert_eq!(reproducible_result(&remote), reproducible_result(&local));
    assert!(remote.join("whisker.svg").exists());
    // The matrix came by its own streamed call, bit for bit.
    assert_eq!(
        std::fs::read(&remote_matrix).expect("remote matrix"),
        std::fs::read(&local_matrix).expect("local matrix")
    );

    // Without the token the coordinator refuses the job.
    let output = grasp(
        &["plan", part_arg, "--coordinator", &url, "-n", "10"],
        dir.path(),
    );
    assert_eq!(output.status.code(), Some(1));
    assert!(
        stderr(&output).contains("a bearer token is required"),
        "{}",
        stderr(&output)
    );
}

#[test]
fn jobs_can_be_followed_fetched_and_cancelled() {
    let worker = WorkerProcess::start(&["--threads", "1"]);
    let coordinator =
        WorkerProcess::coordinator(&["--workers", &worker.address, "--shard-size", "5"]);
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
        .expect("runtime");
    runtime.block_on(async {
        let channel =
            tonic::transport::Endpoint::from_shared(format!("http://{}", coordinator.address))
                .expect("uri")
                .connect()
                .await
                .expect("connects");
        let mut client = CoordinatorClient::new(channel);
        let part = Part::from_json_str(
            &std::fs::read_to_string(example_part("curved-arm")).expect("read"),
        )
        .expect("valid");
        let long = PlanConfig {
            schedule: vec![20_000],
            ..PlanConfig::default()
        };
        let request = v2::SubmitPlanRequest {
            part: Some(part_to_wire(&part)),
            parameters: Some(parameters_to_wire(&long)),
            ..v2::SubmitPlanRequest::default()
        };
        let mut stream = client
            .submit_plan(request.clone())
            .await
            .expect("accepted")
            .into_inner();
        let first = stream
            .message()
            .await
            .expect("stream")
            .expect("first event");
        let job_id = first.job_id.clone();
        assert!(matches!(
            first.event,
            Some(v2::job_event::Event::Progress(_))
        ));
        tokio::time::sleep(Duration::from_millis(300)).await;
        let status = client
            .get_job(v2::GetJobRequest {
                job_id: job_id.clone(),
            })
            .await
            .expect("known job")
            .into_inner();
        assert_eq!(status.state, v2::JobState::Running as i32);
        let cancelled = client
            .cancel_job(v2::CancelJobRequest {
                job_id: job_id.clone(),
            })
            .await
            .expect("cancel")
            .into_inner();
        assert!(cancelled.cancelled);
        // The stream ends with the cancellation.
        let mut last = None;
        while let Some(message) = stream.message().await.expect("stream") {
            last = message.event;
        }
        let Some(v2::job_event::Event::Error(error)) = last else {
            panic!("the stream ends with an error, not {last:?}");
        };
        assert_eq!(error.code, v2::ErrorCode::Cancelled as i32, "{error:?}");
        let status = client
            .get_job(v2::GetJobRequest {
                job_id: job_id.clone(),
            })
            .await
            .expect("known job")
            .into_inner();
        assert_eq!(status.state, v2::JobState::Cancelled as i32);
        assert_eq!(
            status.error.map(|e| e.code),
            Some(v2::ErrorCode::Cancelled as i32)
        );
        // The matrix comes only with a finished plan that kept it.
        let no_matrix = client
            .stream_matrix(v2::StreamMatrixRequest {
                job_id: job_id.clone(),
            })
            .await
            .expect_err("cancelled");
        assert_eq!(no_matrix.code(), Code::FailedPrecondition);
        let again = client
            .cancel_job(v2::CancelJobRequest { job_id })
            .await
            .expect("cancel")
            .into_inner();
        assert!(!again.cancelled);

        // Unknown jobs and bad requests get the right status codes.
        let missing = client
            .get_job(v2::GetJobRequest {
                job_id: "job-999".into(),
            })
            .await
            .expect_err("unknown");
        assert_eq!(missing.code(), Code::NotFound);
        let bad = v2::SubmitPlanRequest {
            parameters: Some(v2::Parameters {
                mu: Some(-2.0),
                ..parameters_to_wire(&long)
            }),
            ..request.clone()
        };
        let refused = client.submit_plan(bad).await.expect_err("invalid");
        assert_eq!(refused.code(), Code::InvalidArgument);
        assert!(
            refused.message().contains("parameters.mu"),
            "{}",
            refused.message()
        );
        let bad_async = v2::SubmitPlanRequest {
            mode: v2::Mode::Async as i32,
            ..request
        };
        let refused = client.submit_plan(bad_async).await.expect_err("invalid");
        assert_eq!(refused.code(), Code::InvalidArgument);
        assert!(refused.message().contains("mode"), "{}", refused.message());
    });
}

#[test]
fn a_coordinator_needs_workers() {
    let dir = tempfile::tempdir().expect("tempdir");
    let output = grasp(&["coordinator", "--listen", "127.0.0.1:0"], dir.path());
    assert_eq!(output.status.code(), Some(2));
    assert!(stderr(&output).contains("the coordinator needs workers"));
}

/// `grasp simulate --coordinator`: the same simulation.json as in-process (with the plan's
/// model answers added on the client), the pictures of a single grasp, and a refused request
/// named by the coordinator.
#[test]
fn a_simulation_through_the_coordinator_equals_the_in_process_run() {
    let dir = tempfile::tempdir().expect("tempdir");
    let worker = WorkerProcess::start(&["--threads", "1"]);
    let coordinator = WorkerProcess::coordinator(&["--workers", &worker.address]);
    let url = format!("http://{}", coordinator.address);
    let part = example_part("l-bracket");
    let part_arg = part.to_str().expect("utf-8");
    let plan_out = dir.path().join("plan");
    let output = grasp(
        &[
            "plan",
            part_arg,
            "-n",
            "12",
            "--out",
            plan_out.to_str().unwrap(),
            "-q",
        ],
        dir.path(),
    );
    assert!(output.status.success(), "{}", stderr(&output));
    let plan_file = plan_out.join("result.json");
    let simulate = |name: &str, extra: &[&str]| -> serde_json::Value {
        let out = dir.path().join(name);
        let mut args = vec![
            "simulate",
            part_arg,
            "--from-plan",
            plan_file.to_str().unwrap(),
            "--grasp",
            "3,7",
            "-n",
            "5",
            "--out",
            out.to_str().unwrap(),
            "-q",
        ];
        args.extend_from_slice(extra);
        let output = grasp(&args, dir.path());
        assert!(output.status.success(), "{name}: {}", stderr(&output));
        without_run(
            serde_json::from_str(&std::fs::read_to_string(out.join("simulation.json")).unwrap())
                .unwrap(),
        )
    };
    let remote = simulate("remote", &["--coordinator", &url, "--shard-size", "2"]);
    let local = simulate("local", &[]);
    assert_eq!(remote, local);
    assert!(
        remote["grasps"][0]["model"]["q"].is_number(),
        "the model's Q is kept"
    );
    // One grasp: the coordinator draws its motion.
    let one = dir.path().join("one");
    let output = grasp(
        &[
            "simulate",
            part_arg,
            "--grasp",
            "7",
            "-n",
            "2",
            "--coordinator",
            &url,
            "--out",
            one.to_str().unwrap(),
            "-q",
        ],
        dir.path(),
    );
    assert!(output.status.success(), "{}", stderr(&output));
    assert!(one.join("motion-animated.svg").exists());
    // A request the coordinator refuses: its reason reaches the user, nothing is written.
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
        .expect("runtime");
    runtime.block_on(async {
        let channel = tonic::transport::Endpoint::from_shared(url.clone())
            .expect("uri")
            .connect()
            .await
            .expect("connects");
        let mut client = CoordinatorClient::new(channel);
        let part = Part::from_json_str(&std::fs::read_to_string(&part).unwrap()).unwrap();
        let request = v2::SubmitSimulationRequest {
            part: Some(part_to_wire(&part)),
            parameters: Some(parameters_to_wire(&PlanConfig {
                schedule: vec![2, 2],
                ..PlanConfig::default()
            })),
            grasps: vec![0],
            config: Some(sim_config_to_wire(&grasp_sim::config::SimConfig::default())),
            ..v2::SubmitSimulationRequest::default()
        };
        let status = client
            .submit_simulation(request)
            .await
            .expect_err("two rounds");
        assert_eq!(status.code(), Code::InvalidArgument, "{status:?}");
        assert!(
            status.message().contains("schedule"),
            "{}",
            status.message()
        );
    });
}

/// v2 applies `grasp plan`'s defaults to whatever a client leaves out: a request with nothing
/// but the part's outline is the default plan, and a refusal names its field as a
/// google.rpc.BadRequest.
#[test]
fn a_part_alone_is_a_plan_with_the_command_lines_defaults() {
    let worker = WorkerProcess::start(&["--threads", "2"]);
    let coordinator = WorkerProcess::coordinator(&["--workers", &worker.address]);
    let dir = tempfile::tempdir().expect("tempdir");
    let local = dir.path().join("local");
    let square = example_part("rectangle");
    let output = grasp(
        &[
            "plan",
            square.to_str().expect("utf-8"),
            "--out",
            local.to_str().expect("utf-8"),
            "-q",
        ],
        dir.path(),
    );
    assert!(output.status.success(), "{}", stderr(&output));
    let expected = reproducible_result(&local);
    let part =
        Part::from_json_str(&std::fs::read_to_string(&square).expect("read")).expect("valid");
    let spec = part.to_spec();
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
        .expect("runtime");
    runtime.block_on(async {
        let channel =
            tonic::transport::Endpoint::from_shared(format!("http://{}", coordinator.address))
                .expect("uri")
                .connect()
                .await
                .expect("connects");
        let mut client = CoordinatorClient::new(channel);
        // What the file says and nothing more (no units, COM or tolerance); no parameters at
        // all, no mode, no shard size.
        let bare = v2::SubmitPlanRequest {
            part: Some(v2::Part {
                name: spec.name.clone(),
                description: spec.description.clone(),
                vertices: spec
                    .vertices
                    .iter()
                    .map(|&[x, y]| v2::Point { x, y })
                    .collect(),
                ..v2::Part::default()
            }),
            include_result_json: true,
            ..v2::SubmitPlanRequest::default()
        };
        let mut stream = client
            .submit_plan(bare.clone())
            .await
            .expect("admitted")
            .into_inner();
        let mut plan = None;
        while let Some(event) = stream.message().await.expect("stream") {
            if let Some(v2::job_event::Event::Plan(result)) = event.event {
                plan = Some(result);
            }
        }
        let plan = plan.expect("a result");
        let json: serde_json::Value =
            serde_json::from_str(plan.result_json.as_deref().expect("asked for")).expect("JSON");
        assert_eq!(without_run(json), expected);
        assert_eq!(
            plan.perturbation_counts.expect("counts").requested,
            100,
            "N defaults to 100"
        );
        let refused = client
            .submit_plan(v2::SubmitPlanRequest {
                parameters: Some(v2::Parameters {
                    angles: Some(3),
                    angle_list: vec![1.0],
                    ..v2::Parameters::default()
                }),
                ..bare
            })
            .await
            .expect_err("an explicit list with a count");
        assert_eq!(refused.code(), Code::InvalidArgument);
        let bad = tonic_types::StatusExt::get_details_bad_request(&refused).expect("details");
        assert_eq!(bad.field_violations[0].field, "parameters.angle_list");
    });
}
