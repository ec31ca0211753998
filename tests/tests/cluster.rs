//! Jobs through real `grasp-worker` processes on loopback: bit-identical to the in-process run
//! for any worker count and shard size, surviving a killed worker, a stopped one, a lying one,
//! refusing bad tokens, and failing clearly (never hanging) when every worker is gone.

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use grasp_tests::{
    WorkerProcess, example_part, grasp, reproducible_result, stderr, worker_report, worker_reports,
};

fn plan_args<'a>(part: &'a str, out: &'a str, extra: &[&'a str]) -> Vec<&'a str> {
    let mut args = vec!["plan", part, "--out", out, "-q"];
    args.extend_from_slice(extra);
    args
}

fn in_process(part: &Path, dir: &Path, extra: &[&str]) -> serde_json::Value {
    let out = dir.join("local");
    let output = grasp(
        &plan_args(
            part.to_str().expect("utf-8"),
            out.to_str().expect("utf-8"),
            extra,
        ),
        dir,
    );
    assert!(output.status.success(), "{}", stderr(&output));
    reproducible_result(&out)
}

fn through(
    workers: &[&WorkerProcess],
    part: &Path,
    out: &Path,
    extra: &[&str],
) -> std::process::Output {
    let list = workers
        .iter()
        .map(|w| w.address.clone())
        .collect::<Vec<_>>()
        .join(",");
    let mut args = plan_args(
        part.to_str().expect("utf-8"),
        out.to_str().expect("utf-8"),
        extra,
    );
    args.push("--workers");
    args.push(&list);
    grasp(&args, out.parent().expect("parent"))
}

#[test]
fn results_are_bit_identical_for_any_worker_count_and_shard_size() {
    let dir = tempfile::tempdir().expect("tempdir");
    let part = example_part("flange-plate");
    let common = ["-n", "60", "--matrix"];
    let local_matrix = dir.path().join("local.bin");
    let mut local_args: Vec<&str> = common.to_vec();
    local_args.push(local_matrix.to_str().expect("utf-8"));
    let expected = in_process(&part, dir.path(), &local_args);
    let workers: Vec<WorkerProcess> = (0..4)
        .map(|_| WorkerProcess::start(&["--threads", "1"]))
        .collect();
    for (count, shard) in [(1, "60"), (2, "7"), (4, "1"), (4, "13")] {
        let out: PathBuf = dir.path().join(format!("w{count}-s{shard}"));
        let matrix = out.with_extension("bin");
        let pool: Vec<&WorkerProcess> = workers.iter().take(count).collect();
        let output = through(
            &pool,
            &part,
            &out,
            &[
                "-n",
                "60",
                "--shard-size",
                shard,
                "--matrix",
                matrix.to_str().expect("utf-8"),
            ],
        );
        assert!(output.status.success(), "{}", stderr(&output));
        assert_eq!(
            reproducible_result(&out),
            expected,
            "{count} workers, shards of {shard}"
        );
        assert_eq!(
            std::fs::read(&matrix).expect("matrix"),
            std::fs::read(&local_matrix).expect("matrix"),
            "{count} workers, shards of {shard}"
        );
        let shards: u64 = worker_reports(&out)
            .iter()
            .filter_map(|w| w["shards"].as_u64())
            .sum();
        let size: u64 = shard.parse().expect("number");
        assert_eq!(shards, 60u64.div_ceil(size));
    }
    // Adaptive rounds run distributed too.
    let adaptive = ["--schedule", "10,50", "-R", "0.7"];
    let expected = in_process(&part, dir.path(), &adaptive);
    let out = dir.path().join("adaptive");
    let mut args: Vec<&str> = adaptive.to_vec();
    args.extend_from_slice(&["--shard-size", "4"]);
    let output = through(
        &workers.iter().take(3).collect::<Vec<_>>(),
        &part,
        &out,
        &args,
    );
    assert!(output.status.success(), "{}", stderr(&output));
    assert_eq!(reproducible_result(&out), expected);
    // Without a size the coordinator chooses one per round; small rounds get small shards.
    let out = dir.path().join("adaptive-chosen");
    let output = through(
        &workers.iter().take(3).collect::<Vec<_>>(),
        &part,
        &out,
        &adaptive,
    );
    assert!(output.status.success(), "{}", stderr(&output));
    assert_eq!(reproducible_result(&out), expected);
}

#[test]
fn the_shard_size_is_chosen_from_the_job_when_none_is_given() {
    let dir = tempfile::tempdir().expect("tempdir");
    let part = example_part("flange-plate");
    let job = ["-n", "4000"];
    let expected = in_process(&part, dir.path(), &job);
    let workers: Vec<WorkerProcess> = (0..2)
        .map(|_| WorkerProcess::start(&["--threads", "1"]))
        .collect();
    let out = dir.path().join("chosen");
    let output = through(&workers.iter().collect::<Vec<_>>(), &part, &out, &job);
    assert!(output.status.success(), "{}", stderr(&output));
    assert_eq!(reproducible_result(&out), expected);
    // 160 candidates and a 20-vertex draw: 170 evaluation units a row, so 70,000 units take
    // 412 rows, fewer than the 500 that leave each of 2 workers 4 shards of 4,000 rows.
    let distributed = &read_json(&out)["run"]["distributed"];
    assert_eq!(distributed["shard_size"], 412, "{distributed}");
    let shards: u64 = worker_reports(&out)
        .iter()
        .filter_map(|w| w["shards"].as_u64())
        .sum();
    assert_eq!(shards, 4000u64.div_ceil(412));
    // A small job keeps 4 shards per worker: 100 rows over 2 workers, shards of 12.
    let out = dir.path().join("small");
    let output = through(
        &workers.iter().collect::<Vec<_>>(),
        &part,
        &out,
        &["-n", "100"],
    );
    assert!(output.status.success(), "{}", stderr(&output));
    assert_eq!(read_json(&out)["run"]["distributed"]["shard_size"], 12);
    // An asynchronous run waits for its first K shards: they stay of the default 25 rows.
    let out = dir.path().join("async");
    let output = through(
        &workers.iter().collect::<Vec<_>>(),
        &part,
        &out,
        &["-n", "100", "--mode", "async", "--first", "2"],
    );
    assert!(output.status.success(), "{}", stderr(&output));
    assert_eq!(read_json(&out)["run"]["distributed"]["shard_size"], 25);
}

/// A job on two workers with extra cluster flags; 400 ms in, one of them gets `signal`. The
/// job must still finish with the in-process result. Returns the folder, the result folder,
/// the two workers (signalled first) and how long the job took.
fn job_with_a_signal_mid_run(
    signal: &str,
    flags: &[&str],
) -> (
    tempfile::TempDir,
    PathBuf,
    WorkerProcess,
    WorkerProcess,
    Duration,
) {
    let dir = tempfile::tempdir().expect("tempdir");
    let part = example_part("curved-arm");
    // Some seconds of work on two one-thread workers (the model is optimised in the test
    // profile too): the signal at 400 ms lands mid-job.
    let job = ["-n", "40000", "--shard-size", "200"];
    let expected = in_process(&part, dir.path(), &job);
    let signalled = WorkerProcess::start(&["--threads", "1"]);
    let other = WorkerProcess::start(&["--threads", "1"]);
    let out = dir.path().join(signal);
    let list = format!("{},{}", signalled.address, other.address);
    let mut args = plan_args(
        part.to_str().expect("utf-8"),
        out.to_str().expect("utf-8"),
        &job,
    );
    args.extend_from_slice(&["--workers", &list]);
    args.extend_from_slice(flags);
    let started = Instant::now();
    let child = std::process::Command::new(grasp_tests::binary("grasp"))
        .args(&args)
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("grasp runs");
    std::thread::sleep(Duration::from_millis(400));
    signalled.signal(signal);
    let output = child.wait_with_output().expect("grasp finishes");
    let took = started.elapsed();
    assert!(
        output.status.success(),
        "{}",
        String::from_utf8_lossy(&output.stderr)
    );
    assert_eq!(reproducible_result(&out), expected);
    (dir, out, signalled, other, took)
}

#[test]
fn a_killed_worker_loses_no_work() {
    let (_dir, out, doomed, survivor, _) = job_with_a_signal_mid_run("KILL", &[]);
    assert!(worker_report(&out, &survivor.address)["shards"].as_u64() > Some(0));
    // The kill happened mid-job: the dead worker's calls failed.
    let dead = worker_report(&out, &doomed.address);
    assert!(dead["failures"].as_u64() >= Some(1), "{dead:?}");
}

#[test]
fn a_stopped_worker_is_waited_out_and_its_shard_retried() {
    let (_dir, out, straggler, healthy, took) =
        job_with_a_signal_mid_run("STOP", &["--shard-deadline", "1"]);
    // Not hung on the stopped worker (a loose bound: this machine may be busy).
    assert!(took < Duration::from_secs(180), "{took:?}");
    let stopped = worker_report(&out, &straggler.address);
    assert!(stopped["failures"].as_u64() >= Some(1), "{stopped:?}");
    assert!(worker_report(&out, &healthy.address)["shards"].as_u64() > Some(0));
}

#[test]
fn tokens_are_required_when_set() {
    let dir = tempfile::tempdir().expect("tempdir");
    let token_file = dir.path().join("token");
    std::fs::write(&token_file, "s3cret\n").expect("write");
    let wrong_file = dir.path().join("wrong");
    std::fs::write(&wrong_file, "guess").expect("write");
    let worker = WorkerProcess::start(&["--token-file", token_file.to_str().expect("utf-8")]);
    let part = example_part("rectangle");
    let job = ["-n", "20", "--shard-attempts", "2"];
    let out = dir.path().join("none");
    let output = through(&[&worker], &part, &out, &job);
    assert_eq!(output.status.code(), Some(1));
    assert!(
        stderr(&output).contains("a bearer token is required"),
        "{}",
        stderr(&output)
    );
    let mut with_wrong: Vec<&str> = job.to_vec();
    with_wrong.extend_from_slice(&["--token-file", wrong_file.to_str().expect("utf-8")]);
    let output = through(
        &[&worker],
        &part,
        &dir.path().join("wrong-out"),
        &with_wrong,
    );
    assert_eq!(output.status.code(), Some(1));
    assert!(
        stderr(&output).contains("wrong bearer token"),
        "{}",
        stderr(&output)
    );
    let mut with_right: Vec<&str> = job.to_vec();
    with_right.extend_from_slice(&["--token-file", token_file.to_str().expect("utf-8")]);
    let out = dir.path().join("right");
    let output = through(&[&worker], &part, &out, &with_right);
    assert!(output.status.success(), "{}", stderr(&output));
    assert_eq!(
        reproducible_result(&out),
        in_process(&part, dir.path(), &job)
    );
}

#[test]
fn every_worker_gone_fails_clearly_without_hanging() {
    let dir = tempfile::tempdir().expect("tempdir");
    let gone = WorkerProcess::start(&[]);
    let address = gone.address.clone();
    drop(gone);
    let part = example_part("rectangle");
    let out = dir.path().join("gone");
    let started = Instant::now();
    let output = grasp(
        &[
            "plan",
            part.to_str().expect("utf-8"),
            "--out",
            out.to_str().expect("utf-8"),
            "--workers",
            &address,
            "-n",
            "40",
            "--resolve-timeout",
            "2",
        ],
        dir.path(),
    );
    assert_eq!(output.status.code(), Some(1), "{}", stderr(&output));
    let message = stderr(&output);
    assert!(
        message.contains("no worker became healthy within")
            && message.contains(&format!("{address}: ")),
        "{message}"
    );
    assert!(started.elapsed() < Duration::from_secs(30));
    assert!(!out.exists(), "a failed job wrote results");
}

#[test]
fn bad_cluster_flags_are_input_errors() {
    let dir = tempfile::tempdir().expect("tempdir");
    let part = example_part("rectangle");
    for (flags, needle) in [
        (
            vec!["--workers", "", "-n", "5"],
            "--workers needs at least one",
        ),
        (
            vec!["--workers", "127.0.0.1:1", "--shard-size", "0"],
            "invalid shard-size = 0",
        ),
        (
            vec!["--workers", "127.0.0.1:1", "--shard-deadline", "0"],
            "invalid shard-deadline",
        ),
        (
            vec!["--workers", "not a uri ::", "-n", "5"],
            "invalid worker address",
        ),
    ] {
        expect_plan_refused(&part, dir.path(), &flags, needle);
    }
}

/// `grasp plan PART FLAGS...` must fail as bad input (status 2) with `needle` in its message.
fn expect_plan_refused(part: &Path, dir: &Path, flags: &[&str], needle: &str) {
    let mut args = vec!["plan", part.to_str().expect("utf-8")];
    args.extend(flags.iter().copied());
    let output = grasp(&args, dir);
    assert_eq!(
        output.status.code(),
        Some(2),
        "{flags:?}: {}",
        stderr(&output)
    );
    assert!(
        stderr(&output).contains(needle),
        "{flags:?}: {}",
        stderr(&output)
    );
}

fn read_json(out: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(out.join("result.json")).expect("read"))
        .expect("JSON")
}

#[test]
fn async_runs_record_their_shards_and_match_a_recomputation() {
    let dir = tempfile::tempdir().expect("tempdir");
    let part = example_part("hat-channel");
    // The full in-process matrix gives every index's outcomes.
    let matrix = dir.path().join("all.bin");
    let expected_all = in_process(
        &part,
        dir.path(),
        &["-n", "80", "--matrix", matrix.to_str().expect("utf-8")],
    );
    let bits = std::fs::read(&matrix).expect("matrix");
    let grasps = u64::from_le_bytes(bits[16..24].try_into().expect("8 bytes")) as usize;
    let row_bytes = grasps.div_ceil(8);
    let success = |k: u64, g: usize| bits[24 + k as usize * row_bytes + g / 8] >> (g % 8) & 1 == 1;

    let workers: Vec<WorkerProcess> = (0..2)
        .map(|_| WorkerProcess::start(&["--threads", "1"]))
        .collect();
    let pool: Vec<&WorkerProcess> = workers.iter().collect();
    // K = all shards equals the synchronous result.
    let out = dir.path().join("all");
    let output = through(
        &pool,
        &part,
        &out,
        &[
            "-n",
            "80",
            "--shard-size",
            "10",
            "--mode",
            "async",
            "--first",
            "8",
        ],
    );
    assert!(output.status.success(), "{}", stderr(&output));
    assert_eq!(reproducible_result(&out), expected_all);

    // K = 3 of 8: the result uses exactly the recorded shards.
    let out = dir.path().join("three");
    let output = through(
        &pool,
        &part,
        &out,
        &[
            "-n",
            "80",
            "--shard-size",
            "10",
            "--mode",
            "async",
            "--first",
            "3",
        ],
    );
    assert!(output.status.success(), "{}", stderr(&output));
    let result = read_json(&out);
    let used: Vec<(u64, u64)> = result["run"]["distributed"]["async"]["used"]
        .as_array()
        .expect("used shards")
        .iter()
        .map(|r| (r[0].as_u64().expect("lo"), r[1].as_u64().expect("hi")))
        .collect();
    assert_eq!(used.len(), 3);
    assert_eq!(result["perturbation_counts"]["used"], 30);
    for (g, entry) in result["grasps"]
        .as_array()
        .expect("grasps")
        .iter()
        .enumerate()
    {
        let recomputed = used
            .iter()
            .flat_map(|&(lo, hi)| lo..hi)
            .filter(|&k| success(k, g))
            .count() as u64;
        assert_eq!(entry["successes"].as_u64(), Some(recomputed), "grasp {g}");
        assert_eq!(entry["trials"], 30);
    }
    assert!(
        result["run"]["distributed"]["async"]
            .get("runtime_success_correlation")
            .is_some()
    );
    let errors: Vec<String> = grasp_tests::schema_validator("result.schema.json")
        .iter_errors(&result)
        .map(|e| format!("{e} at {}", e.instance_path()))
        .collect();
    assert!(errors.is_empty(), "{errors:#?}");
}

#[test]
fn backup_mode_does_not_wait_for_a_straggler() {
    // With a 600 s deadline only a backup copy can finish the stopped worker's shard sooner.
    let (_dir, out, straggler, healthy, took) =
        job_with_a_signal_mid_run("STOP", &["--mode", "backup", "--shard-deadline", "600"]);
    assert!(took < Duration::from_secs(300), "{took:?}");
    assert!(worker_report(&out, &healthy.address)["shards"].as_u64() > Some(0));
    let stopped = worker_report(&out, &straggler.address);
    assert!(stopped["cancelled"].as_u64() >= Some(1), "{stopped:?}");
}

#[test]
fn a_worker_not_up_yet_is_waited_for() {
    let dir = tempfile::tempdir().expect("tempdir");
    let part = example_part("l-bracket");
    let job = ["-n", "100", "--shard-size", "20"];
    let expected = in_process(&part, dir.path(), &job);
    // Reserve a port, free it, and start the worker there only after the job was submitted.
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .expect("a free port")
        .port();
    let address = format!("127.0.0.1:{port}");
    let out = dir.path().join("late");
    let mut args = plan_args(
        part.to_str().expect("utf-8"),
        out.to_str().expect("utf-8"),
        &job,
    );
    args.extend_from_slice(&["--workers", &address, "--resolve-timeout", "60"]);
    let child = std::process::Command::new(grasp_tests::binary("grasp"))
        .args(&args)
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("grasp runs");
    std::thread::sleep(Duration::from_millis(1500));
    let _late = grasp_tests::WorkerProcess::start_on(&address, &[]);
    let output = child.wait_with_output().expect("grasp finishes");
    assert!(output.status.success(), "{}", stderr(&output));
    assert_eq!(reproducible_result(&out), expected);
    assert_eq!(worker_report(&out, &address)["shards"].as_u64(), Some(5));
}

#[test]
fn a_worker_that_comes_up_mid_round_joins_it() {
    let dir = tempfile::tempdir().expect("tempdir");
    let part = example_part("curved-arm");
    // One round of some seconds on one one-thread worker, shards of 150: the late worker comes
    // up while most of it is still to do.
    let job = ["-n", "30000", "--shard-size", "150"];
    let expected = in_process(&part, dir.path(), &job);
    let early = WorkerProcess::start(&["--threads", "1"]);
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .expect("a free port")
        .port();
    let late_address = format!("127.0.0.1:{port}");
    let out = dir.path().join("joined");
    let list = format!("{},{late_address}", early.address);
    let mut args = plan_args(
        part.to_str().expect("utf-8"),
        out.to_str().expect("utf-8"),
        &job,
    );
    args.extend_from_slice(&["--workers", &list]);
    let child = std::process::Command::new(grasp_tests::binary("grasp"))
        .args(&args)
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("grasp runs");
    std::thread::sleep(Duration::from_millis(800));
    let _late = WorkerProcess::start_on(&late_address, &["--threads", "1"]);
    let output = child.wait_with_output().expect("grasp finishes");
    assert!(output.status.success(), "{}", stderr(&output));
    assert_eq!(reproducible_result(&out), expected);
    let late = worker_report(&out, &late_address);
    assert!(late["shards"].as_u64() > Some(0), "{late:?}");
    assert_eq!(late["failures"].as_u64(), Some(0), "{late:?}");
}

#[test]
fn mode_flags_are_checked() {
    let dir = tempfile::tempdir().expect("tempdir");
    let part = example_part("rectangle");
    for (flags, needle) in [
        (vec!["--mode", "async"], "--mode and --first need --workers"),
        (
            vec!["--workers", "127.0.0.1:1", "--mode", "async"],
            "--mode async needs --first",
        ),
        (
            vec!["--workers", "127.0.0.1:1", "--first", "2"],
            "--first goes with --mode async",
        ),
        (
            vec![
                "--workers",
                "127.0.0.1:1",
                "--mode",
                "async",
                "--first",
                "2",
                "--schedule",
                "5,5",
            ],
            "cannot be combined with --schedule",
        ),
        (
            vec![
                "--workers",
                "127.0.0.1:1",
                "--mode",
                "async",
                "--first",
                "0",
            ],
            "invalid first = 0",
        ),
        (
            vec!["--workers", "127.0.0.1:1", "--mode", "later"],
            "invalid value 'later'",
        ),
    ] {
        expect_plan_refused(&part, dir.path(), &flags, needle);
    }
}

#[test]
fn workers_can_be_found_by_name() {
    let dir = tempfile::tempdir().expect("tempdir");
    let part = example_part("t-bracket");
    let job = ["-n", "50", "--shard-size", "10"];
    let expected = in_process(&part, dir.path(), &job);
    let worker = WorkerProcess::start(&["--threads", "1"]);
    let port = worker.address.rsplit(':').next().expect("port").to_owned();
    let name = format!("localhost:{port}");
    let out = dir.path().join("dns");
    let mut args = plan_args(
        part.to_str().expect("utf-8"),
        out.to_str().expect("utf-8"),
        &job,
    );
    args.extend_from_slice(&["--workers-dns", &name]);
    let output = grasp(&args, dir.path());
    assert!(output.status.success(), "{}", stderr(&output));
    assert_eq!(reproducible_result(&out), expected);
    let used: u64 = worker_reports(&out)
        .iter()
        .filter_map(|w| w["shards"].as_u64())
        .sum();
    assert_eq!(used, 5);

    // A name that never resolves fails clearly once the patience runs out.
    let started = Instant::now();
    let output = grasp(
        &[
            "plan",
            part.to_str().expect("utf-8"),
            "--workers-dns",
            "no-such-worker.invalid:50051",
            "--resolve-timeout",
            "1",
        ],
        dir.path(),
    );
    assert_eq!(output.status.code(), Some(2), "{}", stderr(&output));
    assert!(
        stderr(&output).contains("does not resolve"),
        "{}",
        stderr(&output)
    );
    assert!(started.elapsed() < Duration::from_secs(30));
}

#[test]
fn a_worker_stopped_with_sigterm_finishes_cleanly_and_its_share_moves_on() {
    let (_dir, out, mut leaving, staying, _) = job_with_a_signal_mid_run("TERM", &[]);
    // Its connections closed with the job: the worker has stopped, and cleanly.
    let status = leaving.child.wait().expect("the worker exits");
    assert!(status.success(), "graceful exit, got {status:?}");
    assert!(worker_report(&out, &staying.address)["shards"].as_u64() > Some(0));
}

#[test]
fn the_cluster_benchmark_runs_small_and_checks_its_results() {
    let dir = tempfile::tempdir().expect("tempdir");
    let part = example_part("rectangle");
    let out = dir.path().join("bench");
    let output = grasp(
        &[
            "bench",
            "cluster",
            part.to_str().expect("utf-8"),
            "-n",
            "40",
            "--local-workers",
            "1,2",
            "--local-perturbations",
            "200",
            "--emulate-nodes",
            "4,8",
            "--time-scale",
            "0.0005",
            "--out",
            out.to_str().expect("utf-8"),
        ],
        dir.path(),
    );
    assert!(output.status.success(), "{}", stderr(&output));
    let csv = std::fs::read_to_string(out.join("bench.csv")).expect("bench.csv");
    let rows: Vec<&str> = csv.lines().skip(1).collect();
    // 2 local counts and 2 node counts, three modes each.
    assert_eq!(rows.len(), 12, "{csv}");
    assert!(rows.iter().all(|r| r.ends_with(",true")), "{csv}");
    let svg = std::fs::read_to_string(out.join("speedup.svg")).expect("speedup.svg");
    assert!(svg.contains("emulated backup"));
    let refused = grasp(
        &[
            "bench",
            "cluster",
            part.to_str().expect("utf-8"),
            "--time-scale",
            "0",
        ],
        dir.path(),
    );
    assert_eq!(refused.status.code(), Some(2));
}

#[test]
fn the_cluster_benchmark_runs_on_given_workers() {
    let dir = tempfile::tempdir().expect("tempdir");
    let part = example_part("rectangle");
    let workers = [WorkerProcess::start(&[]), WorkerProcess::start(&[])];
    let list = format!("{},{}", workers[0].address, workers[1].address);
    let out = dir.path().join("bench");
    let bench = |counts: &str| {
        grasp(
            &[
                "bench",
                "cluster",
                part.to_str().expect("utf-8"),
                "--workers",
                &list,
                "--local-workers",
                counts,
                "--local-perturbations",
                "200",
                "--shard-size",
                "30",
                "--emulate-nodes",
                "0",
                "--out",
                out.to_str().expect("utf-8"),
            ],
            dir.path(),
        )
    };
    let output = bench("1,2");
    assert!(output.status.success(), "{}", stderr(&output));
    let csv = std::fs::read_to_string(out.join("bench.csv")).expect("bench.csv");
    let rows: Vec<&str> = csv.lines().skip(1).collect();
    assert_eq!(rows.len(), 6, "{csv}");
    assert!(
        rows.iter()
            .all(|r| r.starts_with("remote,") && r.ends_with(",true")),
        "{csv}"
    );
    // More workers asked for than given: an input error, and nothing written over.
    let refused = bench("1,3");
    assert_eq!(refused.status.code(), Some(2), "{}", stderr(&refused));
    assert!(stderr(&refused).contains("--workers lists 2 workers"));
}
