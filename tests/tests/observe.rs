//! What operators see, as they see it: the metrics endpoints scraped during a real job (the
//! counts add up), JSON logs that follow a job into its workers, the job page's API with and
//! without its token and under bad and flooding requests, and the coordinator refusing to
//! serve a network without a token. Real processes on loopback; every wait bounded.

use std::time::{Duration, Instant};

use grasp_tests::http::{self, host_of, series};
use grasp_tests::{WorkerProcess, binary, example_part, grasp, stderr, stdout};
use serde_json::Value;

const TOKEN: &str = "observe-secret-token";

fn token_file(dir: &std::path::Path) -> String {
    grasp_tests::token_file(dir, TOKEN)
}

fn scrape(process: &WorkerProcess) -> String {
    let url = process.metrics.as_deref().expect("a metrics endpoint");
    let answer = http::get(host_of(url), "/metrics", None);
    assert_eq!(answer.status, 200, "{answer:?}");
    assert!(
        answer
            .header("content-type")
            .is_some_and(|t| t.starts_with("application/openmetrics-text")),
        "{answer:?}"
    );
    answer.body
}

fn value(scrape: &str, name: &str) -> f64 {
    series(scrape, name).unwrap_or(0.0)
}

/// Plan `part` with `n` perturbations through the coordinator, writing into `out`.
fn plan_through(coordinator: &str, token: &str, n: u64, out: &std::path::Path) -> Value {
    let part = example_part("flange-plate");
    let output = grasp(
        &[
            "plan",
            part.to_str().expect("utf-8"),
            "-n",
            &n.to_string(),
            "--coordinator",
            coordinator,
            "--token-file",
            token,
            "--shard-size",
            "50",
            "--no-cache",
            "--quiet",
            "--out",
            out.to_str().expect("utf-8"),
        ],
        out.parent().expect("a parent"),
    );
    assert!(output.status.success(), "{}", stderr(&output));
    serde_json::from_str(&std::fs::read_to_string(out.join("result.json")).expect("result"))
        .expect("JSON")
}

#[test]
fn metrics_add_up_over_a_real_job_on_both_servers() {
    let dir = tempfile::tempdir().expect("tempdir");
    let token = token_file(dir.path());
    let workers = [
        WorkerProcess::start(&["--token-file", &token, "--metrics-listen", "127.0.0.1:0"]),
        WorkerProcess::start(&["--token-file", &token, "--metrics-listen", "127.0.0.1:0"]),
    ];
    let addresses = format!("{},{}", workers[0].address, workers[1].address);
    let coordinator = WorkerProcess::coordinator(&[
        "--workers",
        &addresses,
        "--token-file",
        &token,
        "--metrics-listen",
        "127.0.0.1:0",
    ]);
    let before = scrape(&coordinator);
    assert_eq!(value(&before, "grasp_jobs_running"), 0.0, "{before}");
    assert_eq!(value(&before, "grasp_evaluations_total"), 0.0, "{before}");

    // Scrape while the job runs: counters only ever rise.
    let n = 6000;
    let out = dir.path().join("out");
    let url = coordinator.address.clone();
    let job = std::thread::spawn({
        let token = token.clone();
        let out = out.clone();
        move || plan_through(&url, &token, n, &out)
    });
    let mut seen = Vec::new();
    while !job.is_finished() && seen.len() < 2000 {
        let text = scrape(&coordinator);
        seen.push((
            value(&text, "grasp_evaluations_total"),
            value(&text, "grasp_jobs_running"),
        ));
        std::thread::sleep(Duration::from_millis(50));
    }
    let result = job.join().expect("the job thread");
    assert!(
        seen.windows(2).all(|w| w[0].0 <= w[1].0),
        "evaluations fell: {seen:?}"
    );
    assert!(
        seen.iter().any(|&(_, running)| running == 1.0),
        "no scrape saw the job running: {seen:?}"
    );

    let after = scrape(&coordinator);
    let grasps = result["grasps"].as_array().expect("grasps").len() as f64;
    let eta = result["eta"].as_f64().expect("eta");
    assert_eq!(eta, n as f64 * grasps, "a uniform plan evaluates N x G");
    // Shards done = shards planned; evaluations = N x candidates.
    let shards: f64 = result["rounds"]
        .as_array()
        .expect("rounds")
        .iter()
        .map(|round| (round["perturbations"].as_f64().expect("count") / 50.0).ceil())
        .sum();
    assert_eq!(
        value(&after, "grasp_shards_total{outcome=\"done\"}"),
        shards,
        "{after}"
    );
    assert_eq!(value(&after, "grasp_evaluations_total"), eta, "{after}");
    assert_eq!(
        value(&after, "grasp_shard_duration_seconds_count"),
        shards + value(&after, "grasp_shards_total{outcome=\"late\"}"),
        "{after}"
    );
    assert_eq!(value(&after, "grasp_jobs_total{state=\"admitted\"}"), 1.0);
    assert_eq!(value(&after, "grasp_jobs_total{state=\"done\"}"), 1.0);
    assert_eq!(value(&after, "grasp_jobs_running"), 0.0);
    assert_eq!(value(&after, "grasp_queue_depth"), 0.0);
    assert_eq!(value(&after, "grasp_workers{health=\"healthy\"}"), 2.0);
    assert!(
        value(&after, "grasp_admitted_memory_bytes") > 0.0,
        "{after}"
    );
    assert!(
        value(&after, "process_resident_memory_bytes") > 1e6,
        "{after}"
    );

    // The workers computed every counted shard (and any copy that lost).
    let on_workers: Vec<String> = workers.iter().map(scrape).collect();
    let worker_sum = |name: &str| on_workers.iter().map(|t| value(t, name)).sum::<f64>();
    let late = value(&after, "grasp_shards_total{outcome=\"late\"}");
    assert!(
        worker_sum("grasp_worker_evaluations_total") >= eta,
        "{on_workers:?}"
    );
    assert_eq!(
        worker_sum("grasp_worker_shards_total{kind=\"evaluate\",outcome=\"done\"}"),
        shards + late,
        "{on_workers:?}"
    );
    assert!(
        on_workers
            .iter()
            .all(|t| value(t, "grasp_worker_shards_in_flight") == 0.0)
    );

    // Calls refused before any answer are counted by their code.
    let wrong = dir.path().join("wrong-token");
    std::fs::write(&wrong, "not-the-token").expect("written");
    let unauthenticated = grasp(
        &[
            "jobs",
            "list",
            "--coordinator",
            &coordinator.address,
            "--token-file",
            wrong.to_str().expect("utf-8"),
        ],
        dir.path(),
    );
    assert!(!unauthenticated.status.success());
    let refused = scrape(&coordinator);
    assert!(
        value(&refused, "grasp_rejected_total{reason=\"unauthenticated\"}") >= 1.0,
        "{}\n{refused}",
        stderr(&unauthenticated)
    );
}

#[test]
fn json_logs_follow_a_job_from_the_coordinator_into_its_worker() {
    let dir = tempfile::tempdir().expect("tempdir");
    let log = dir.path().join("worker.log");
    let mut worker = std::process::Command::new(binary("grasp-worker"))
        .args(["--listen", "127.0.0.1:0", "--log-format", "json"])
        .env("RUST_LOG", "info,grasp_worker=debug")
        .stdout(std::process::Stdio::piped())
        .stderr(std::fs::File::create(&log).expect("log file"))
        .spawn()
        .expect("worker starts");
    let address = {
        use std::io::BufRead;
        let stdout = worker.stdout.take().expect("stdout");
        let mut line = String::new();
        std::io::BufReader::new(stdout)
            .read_line(&mut line)
            .expect("a line");
        line.trim()
            .strip_prefix("listening on ")
            .expect("the address")
            .to_owned()
    };
    let coordinator = WorkerProcess::coordinator(&["--workers", &address, "--log-format", "json"]);
    let out = dir.path().join("out");
    let part = example_part("l-bracket");
    let output = grasp(
        &[
            "plan",
            part.to_str().expect("utf-8"),
            "-n",
            "400",
            "--shard-size",
            "100",
            "--coordinator",
            &coordinator.address,
            "--out",
            out.to_str().expect("utf-8"),
        ],
        dir.path(),
    );
    assert!(output.status.success(), "{}", stderr(&output));
    let job = stdout(&output)
        .lines()
        .find_map(|line| {
            line.strip_prefix("job")?
                .split_whitespace()
                .next()
                .map(str::to_owned)
        })
        .expect("the job id line");
    let _ = worker.kill();
    let _ = worker.wait();

    let text = std::fs::read_to_string(&log).expect("the worker's log");
    let lines: Vec<Value> = text
        .lines()
        .map(|line| serde_json::from_str(line).unwrap_or_else(|e| panic!("{line:?}: {e}")))
        .collect();
    let shards: Vec<&Value> = lines
        .iter()
        .filter(|line| line["fields"]["message"] == "evaluated shard")
        .collect();
    let result: Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("result.json")).expect("result"))
            .expect("JSON");
    let expected: Vec<String> = result["rounds"]
        .as_array()
        .expect("rounds")
        .iter()
        .flat_map(|round| {
            let first = round["first_index"].as_u64().expect("first");
            let end = first + round["perturbations"].as_u64().expect("count");
            (first..end).step_by(100).map(|k| k.to_string())
        })
        .collect();
    assert_eq!(shards.len(), expected.len(), "{text}");
    let mut firsts: Vec<&str> = shards
        .iter()
        .map(|line| {
            let span = &line["span"];
            assert_eq!(span["name"], "grpc", "{line}");
            assert_eq!(span["otel.name"], "grasp.v2.Worker/EvaluateShard", "{line}");
            assert_eq!(span["rpc.system"], "grpc", "{line}");
            assert_eq!(span["rpc.method"], "EvaluateShard", "{line}");
            assert_eq!(span["job"].as_str(), Some(job.as_str()), "{line}");
            assert_eq!(span["attempt"], "1", "{line}");
            span["shard"].as_str().expect("the shard")
        })
        .collect();
    firsts.sort_by_key(|first| first.parse::<u64>().expect("an index"));
    let mut expected: Vec<&str> = expected.iter().map(String::as_str).collect();
    expected.sort_by_key(|first| first.parse::<u64>().expect("an index"));
    assert_eq!(firsts, expected);
}

/// A worker and a coordinator with a token and the job page: the token file, both
/// processes and the page's host.
fn with_page(dir: &std::path::Path) -> (String, WorkerProcess, WorkerProcess, String) {
    let token = token_file(dir);
    let worker = WorkerProcess::start(&["--token-file", &token]);
    let coordinator = WorkerProcess::coordinator(&[
        "--workers",
        &worker.address,
        "--token-file",
        &token,
        "--http-listen",
        "127.0.0.1:0",
    ]);
    let page = host_of(coordinator.page.as_deref().expect("a page")).to_owned();
    (token, worker, coordinator, page)
}

#[test]
fn the_page_api_needs_its_token_and_answers_bad_requests_plainly() {
    let dir = tempfile::tempdir().expect("tempdir");
    let (token, _worker, coordinator, page) = with_page(dir.path());

    // The page and its assets hold no data: no token needed.
    for (path, kind) in [
        ("/", "text/html"),
        ("/app.js", "text/javascript"),
        ("/style.css", "text/css"),
    ] {
        let answer = http::get(&page, path, None);
        assert_eq!(answer.status, 200, "{path}: {answer:?}");
        assert!(
            answer
                .header("content-type")
                .unwrap_or_default()
                .starts_with(kind)
        );
    }
    // Its data does.
    let refused = http::get(&page, "/api/overview", None);
    assert_eq!(refused.status, 401, "{refused:?}");
    assert_eq!(refused.header("www-authenticate"), Some("Bearer"));
    assert!(
        refused.body.contains("bearer token is required"),
        "{refused:?}"
    );
    let wrong = http::get(&page, "/api/overview", Some("not-the-token"));
    assert_eq!(wrong.status, 401);
    assert!(wrong.body.contains("wrong bearer token"), "{wrong:?}");
    let overview = http::get(&page, "/api/overview", Some(TOKEN));
    assert_eq!(overview.status, 200, "{overview:?}");
    let overview: Value = serde_json::from_str(&overview.body).expect("JSON");
    assert_eq!(overview["jobs"], serde_json::json!([]));

    // A finished job's numbers and files, and unknown jobs and pages.
    let result = plan_through(&coordinator.address, &token, 500, &dir.path().join("out"));
    let listed: Value =
        serde_json::from_str(&http::get(&page, "/api/overview", Some(TOKEN)).body).expect("JSON");
    let id = listed["jobs"][0]["id"].as_str().expect("a job").to_owned();
    assert_eq!(listed["jobs"][0]["state"], "done");
    assert_eq!(listed["workers"][0]["health"], "healthy");
    let job: Value =
        serde_json::from_str(&http::get(&page, &format!("/api/jobs/{id}"), Some(TOKEN)).body)
            .expect("JSON");
    assert_eq!(job["state"], "done");
    assert_eq!(job["evaluated"], 500);
    assert_eq!(
        job["files"],
        serde_json::json!(["result.json", "whisker.svg"])
    );
    let file = http::get(&page, &format!("/api/jobs/{id}/result.json"), Some(TOKEN));
    assert_eq!(file.status, 200);
    assert_eq!(
        serde_json::from_str::<Value>(&file.body).expect("JSON"),
        result,
        "the page's result.json is the job's"
    );
    assert!(
        file.header("content-disposition")
            .unwrap_or_default()
            .contains("attachment")
    );
    let whisker = http::get(&page, &format!("/api/jobs/{id}/whisker.svg"), Some(TOKEN));
    assert!(
        whisker.body.starts_with("<svg") || whisker.body.contains("<svg"),
        "{whisker:?}"
    );
    let no_matrix = http::get(&page, &format!("/api/jobs/{id}/matrix"), Some(TOKEN));
    assert_eq!(no_matrix.status, 404);
    assert!(no_matrix.body.contains("success matrix"), "{no_matrix:?}");
    for path in [
        "/api/jobs/job-00000000000000000000000000000000".to_owned(),
        format!("/api/jobs/{}", "x".repeat(5000)),
        "/nothing-here".to_owned(),
    ] {
        let answer = http::get(&page, &path, Some(TOKEN));
        assert_eq!(answer.status, 404, "{path}: {answer:?}");
        assert!(answer.body.contains("\"error\""), "{path}: {answer:?}");
    }
    let not_text = http::get(&page, "/api/jobs/%00%ff", Some(TOKEN));
    assert_eq!(not_text.status, 400, "{not_text:?}");
    assert!(not_text.body.contains("UTF-8"), "{not_text:?}");

    // Malformed HTTP is refused, and the page goes on serving.
    for garbage in [
        &b"GARBAGE\r\n\r\n"[..],
        b"GET / HTTP/9.9\r\n\r\n",
        b"GET / HTTP/1.1\r\nHost: x\r\nContent-Length: -4\r\n\r\n",
        &[0u8, 1, 2, 255, 254, b'\r', b'\n', b'\r', b'\n'],
    ] {
        let answer = http::raw(&page, garbage);
        assert!(
            answer.status == 400 || answer.status == 0 || answer.status == 505,
            "{garbage:?}: {answer:?}"
        );
    }
    assert_eq!(http::get(&page, "/api/overview", Some(TOKEN)).status, 200);
}

#[test]
fn a_flood_of_page_requests_is_bounded_and_jobs_go_on() {
    let dir = tempfile::tempdir().expect("tempdir");
    let (token, _worker, coordinator, page) = with_page(dir.path());
    let quiet = plan_through(
        &coordinator.address,
        &token,
        1500,
        &dir.path().join("quiet"),
    );

    // 64 clients, 40 requests each, while a job runs: every answer is the page or a 503.
    let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let flood: Vec<_> = (0..64)
        .map(|_| {
            let page = page.clone();
            let stop = stop.clone();
            std::thread::spawn(move || {
                let mut statuses = Vec::new();
                for _ in 0..40 {
                    if stop.load(std::sync::atomic::Ordering::Relaxed) {
                        break;
                    }
                    statuses.push(http::get(&page, "/api/overview", Some(TOKEN)).status);
                }
                statuses
            })
        })
        .collect();
    let started = Instant::now();
    let flooded = plan_through(
        &coordinator.address,
        &token,
        1500,
        &dir.path().join("flooded"),
    );
    let during = started.elapsed();
    stop.store(true, std::sync::atomic::Ordering::Relaxed);
    let statuses: Vec<u16> = flood
        .into_iter()
        .flat_map(|t| t.join().expect("a flood thread"))
        .collect();
    assert!(
        statuses.iter().all(|&s| s == 200 || s == 503),
        "{statuses:?}"
    );
    assert!(statuses.contains(&200));
    // The same job, flooded or not, gives the same answer.
    let reproducible = |mut result: Value| {
        result.as_object_mut().expect("object").remove("run");
        result
    };
    assert_eq!(reproducible(quiet), reproducible(flooded));
    eprintln!(
        "flood: {} page requests ({} shed) beside a job that took {during:?}",
        statuses.len(),
        statuses.iter().filter(|&&s| s == 503).count()
    );
    assert_eq!(http::get(&page, "/api/overview", Some(TOKEN)).status, 200);
}

#[test]
fn the_coordinator_serves_a_network_only_with_a_token_or_an_explicit_opt_out() {
    let dir = tempfile::tempdir().expect("tempdir");
    for flags in [
        &["--listen", "0.0.0.0:0"][..],
        &["--listen", "127.0.0.1:0", "--http-listen", "0.0.0.0:0"],
    ] {
        let output = std::process::Command::new(binary("grasp"))
            .arg("coordinator")
            .args(flags)
            .args(["--workers", "127.0.0.1:1", "--store", ":memory:"])
            .env_remove("GRASP_TOKEN")
            .current_dir(dir.path())
            .output()
            .expect("runs");
        assert_eq!(
            output.status.code(),
            Some(2),
            "{flags:?}: {}",
            stderr(&output)
        );
        let message = stderr(&output);
        assert!(
            message.contains("0.0.0.0:0") && message.contains("--insecure-no-auth"),
            "{message}"
        );
    }
    // With a token, or told to, it serves.
    let token = token_file(dir.path());
    for allowed in [
        &["--token-file", token.as_str()][..],
        &["--insecure-no-auth"],
    ] {
        let mut arguments = vec![
            "coordinator",
            "--listen",
            "0.0.0.0:0",
            "--workers",
            "127.0.0.1:1",
            "--store",
            ":memory:",
        ];
        arguments.extend_from_slice(allowed);
        let serving = WorkerProcess::spawn_with_env("grasp", &arguments, &[]);
        assert!(
            serving.address.starts_with("0.0.0.0:"),
            "{allowed:?}: {}",
            serving.address
        );
    }
}
