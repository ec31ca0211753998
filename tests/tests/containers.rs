//! The system as operators run it: one coordinator and N workers in containers
//! (`deploy/docker-compose.yml` on the image `deploy/build-image.sh` builds), a job submitted
//! from the host through the published coordinator port. Results must be bit-identical to the
//! in-process run, also when a worker container is killed or cut off from the network mid-job
//! or the coordinator container is restarted, and a scaled-up deployment must use its new
//! workers.
//!
//! Skipped with a printed reason where no Docker engine answers, except under `CI=true`.

use std::collections::BTreeSet;
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use grasp_tests::compose::{ComposeProject, containers_available, image_binary, one_at_a_time};
use grasp_tests::{example_part, reproducible_result, worker_reports};

/// `grasp plan` in-process (the build the image holds) for the reference result.
fn in_process(part: &str, out: &Path, job: &[&str]) -> serde_json::Value {
    let output = Command::new(image_binary("grasp"))
        .args(["plan", &example_part(part).to_string_lossy(), "-q", "--out"])
        .arg(out)
        .args(job)
        .output()
        .expect("grasp runs");
    assert!(
        output.status.success(),
        "{}",
        String::from_utf8_lossy(&output.stderr)
    );
    reproducible_result(out)
}

/// Submit a job to the deployment's coordinator from the host.
fn submit(project: &ComposeProject, part: &str, out: &Path, job: &[&str]) -> Child {
    Command::new(image_binary("grasp"))
        .args(["plan", &example_part(part).to_string_lossy(), "-q", "--out"])
        .arg(out)
        .args(job)
        .args(["--coordinator", &project.coordinator_url()])
        .stderr(Stdio::piped())
        .spawn()
        .expect("grasp runs")
}

/// Wait for a submitted job, at most `limit`; panics (with the deployment's logs) if it fails
/// or takes longer.
fn finish(project: &ComposeProject, mut job: Child, limit: Duration) {
    let started = Instant::now();
    loop {
        if job.try_wait().expect("wait works").is_some() {
            break;
        }
        if started.elapsed() > limit {
            let _ = job.kill();
            panic!("the job took over {limit:?}\n{}", project.logs());
        }
        std::thread::sleep(Duration::from_millis(100));
    }
    let output = job.wait_with_output().expect("grasp finishes");
    assert!(
        output.status.success(),
        "{}\n{}",
        String::from_utf8_lossy(&output.stderr),
        project.logs()
    );
}

/// Addresses of the workers whose answers a job used.
fn workers_used(out: &Path) -> BTreeSet<String> {
    worker_reports(out)
        .iter()
        .filter(|w| w["shards"].as_u64() > Some(0))
        .filter_map(|w| w["address"].as_str().map(str::to_owned))
        .collect()
}

fn report_of(out: &Path, address: &str) -> serde_json::Value {
    worker_reports(out)
        .into_iter()
        .find(|w| w["address"] == address)
        .unwrap_or_else(|| panic!("no report for {address}: {:?}", worker_reports(out)))
}

/// A job of a few seconds on four single-threaded workers sharing two cores.
const LONG_JOB: [&str; 4] = ["-n", "80000", "--shard-size", "200"];

/// Start a long job and do `disrupt` to one worker container once it is well under way;
/// returns the job's result folder and the disrupted worker's address.
fn long_job_with(
    dir: &Path,
    project: &ComposeProject,
    extra: &[&str],
    disrupt: impl FnOnce(&str),
) -> (std::path::PathBuf, String) {
    let out = dir.join("distributed");
    let mut job: Vec<&str> = LONG_JOB.to_vec();
    job.extend_from_slice(extra);
    let mut child = submit(project, "curved-arm", &out, &job);
    std::thread::sleep(Duration::from_millis(1500));
    assert!(
        child.try_wait().expect("wait works").is_none(),
        "the job ended before the disruption; make it longer"
    );
    let victim = project.workers()[0].clone();
    let address = project.worker_address(&victim);
    disrupt(&victim);
    finish(project, child, Duration::from_secs(120));
    (out, address)
}

/// What a container test starts with: its turn, a folder and a deployment of `workers`
/// workers; `None` (after saying why) where containers cannot run.
fn deployment(
    workers: usize,
) -> Option<(
    std::sync::MutexGuard<'static, ()>,
    tempfile::TempDir,
    ComposeProject,
)> {
    if !containers_available() {
        return None;
    }
    let turn = one_at_a_time();
    let dir = tempfile::tempdir().expect("tempdir");
    Some((turn, dir, ComposeProject::up(workers)))
}

#[test]
fn four_worker_containers_give_the_in_process_result() {
    let Some((_turn, dir, project)) = deployment(4) else {
        return;
    };
    let job = ["-n", "20000", "--shard-size", "100", "--dc", "0.03"];
    let expected = in_process("l-bracket", &dir.path().join("local"), &job);
    let out = dir.path().join("distributed");
    finish(
        &project,
        submit(&project, "l-bracket", &out, &job),
        Duration::from_secs(120),
    );
    assert_eq!(reproducible_result(&out), expected);
    let addresses: BTreeSet<String> = project
        .workers()
        .iter()
        .map(|c| project.worker_address(c))
        .collect();
    assert_eq!(workers_used(&out), addresses);
    // What operators see, published on the host's loopback: the metrics count the job, and
    // the page lists it beside its four healthy workers.
    let metrics = grasp_tests::http::get(&project.metrics_host(), "/metrics", None);
    assert_eq!(metrics.status, 200, "{metrics:?}");
    let result: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("result.json")).expect("result"))
            .expect("JSON");
    assert_eq!(
        grasp_tests::http::series(&metrics.body, "grasp_evaluations_total"),
        result["eta"].as_f64(),
        "{}",
        metrics.body
    );
    let overview = grasp_tests::http::get(&project.page_host(), "/api/overview", None);
    assert_eq!(overview.status, 200, "{overview:?}");
    let overview: serde_json::Value = serde_json::from_str(&overview.body).expect("JSON");
    assert_eq!(overview["jobs"][0]["state"], "done", "{overview}");
    let healthy = overview["workers"]
        .as_array()
        .expect("workers")
        .iter()
        .filter(|w| w["health"] == "healthy")
        .count();
    assert_eq!(healthy, 4, "{overview}");
}

#[test]
fn a_worker_container_killed_mid_job_loses_no_work() {
    let Some((_turn, dir, project)) = deployment(4) else {
        return;
    };
    let expected = in_process("curved-arm", &dir.path().join("local"), &LONG_JOB);
    let (out, killed) = long_job_with(dir.path(), &project, &[], |container| {
        Command::new("docker")
            .args(["kill", container])
            .output()
            .expect("docker kill runs");
    });
    assert_eq!(reproducible_result(&out), expected);
    let report = report_of(&out, &killed);
    assert!(report["failures"].as_u64() >= Some(1), "{report:?}");
}

#[test]
fn a_worker_cut_off_from_the_network_mid_job_is_backed_up() {
    let Some((_turn, dir, project)) = deployment(4) else {
        return;
    };
    let expected = in_process("curved-arm", &dir.path().join("local"), &LONG_JOB);
    let network = project.network();
    // Its calls hang rather than fail (no one answers for the address any more): only a copy
    // on another worker, or the 60 s shard deadline, can finish its shard.
    let (out, cut_off) = long_job_with(dir.path(), &project, &["--mode", "backup"], |c| {
        let output = Command::new("docker")
            .args(["network", "disconnect", "--force", &network, c])
            .output()
            .expect("docker network disconnect runs");
        assert!(
            output.status.success(),
            "{}",
            String::from_utf8_lossy(&output.stderr)
        );
    });
    // The job's own time, from its result: had it waited for the cut-off shard's deadline
    // (60 s, the default), it would have taken longer than that.
    let result: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(out.join("result.json")).expect("result.json"),
    )
    .expect("JSON");
    let total_ms = result["run"]["total_ms"].as_f64().expect("run.total_ms");
    assert!(
        total_ms < 60_000.0,
        "the job waited for the shard deadline: {total_ms} ms"
    );
    assert_eq!(reproducible_result(&out), expected);
    let report = report_of(&out, &cut_off);
    assert!(
        report["cancelled"].as_u64() >= Some(1) || report["failures"].as_u64() >= Some(1),
        "{report:?}"
    );
}

/// The coordinator container killed and started again mid-job: its store is on a volume, the
/// job resumes from its recorded shards, and the client (following with `--reconnect-for`)
/// writes the identical result.
#[test]
fn a_coordinator_container_restarted_mid_job_gives_the_identical_result() {
    let Some((_turn, dir, project)) = deployment(2) else {
        return;
    };
    let expected = in_process("curved-arm", &dir.path().join("local"), &LONG_JOB);
    let out = dir.path().join("distributed");
    let job = submit(&project, "curved-arm", &out, &LONG_JOB);
    std::thread::sleep(Duration::from_millis(1500));
    project.restart_coordinator();
    finish(&project, job, Duration::from_secs(180));
    assert_eq!(reproducible_result(&out), expected);
}

#[test]
fn scaling_from_two_to_four_workers_puts_all_four_to_work() {
    let Some((_turn, dir, project)) = deployment(2) else {
        return;
    };
    let job = ["-n", "20000", "--shard-size", "100"];
    let expected = in_process("l-bracket", &dir.path().join("local"), &job);
    let first = dir.path().join("first");
    finish(
        &project,
        submit(&project, "l-bracket", &first, &job),
        Duration::from_secs(120),
    );
    assert_eq!(workers_used(&first).len(), 2);
    project.scale(4);
    let second = dir.path().join("second");
    // The same job again: computed again (not answered from the store) to see who works.
    let again = ["-n", "20000", "--shard-size", "100", "--no-cache"];
    finish(
        &project,
        submit(&project, "l-bracket", &second, &again),
        Duration::from_secs(120),
    );
    let addresses: BTreeSet<String> = project
        .workers()
        .iter()
        .map(|c| project.worker_address(c))
        .collect();
    assert_eq!(addresses.len(), 4);
    assert_eq!(workers_used(&second), addresses);
    assert_eq!(reproducible_result(&first), expected);
    assert_eq!(reproducible_result(&second), expected);
}
