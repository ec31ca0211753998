//! Compose projects for the container tests: the project's image built once per test process
//! with `deploy/build-image.sh`, one compose project per test under a unique name, always torn
//! down (also when the test fails).
//!
//! Without a Docker engine or `docker-compose` the tests skip with a printed reason, except
//! under CI (`CI=true`), where that is a failure: the tests must not silently stop running.

use std::path::PathBuf;
use std::process::{Command, Output};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Mutex, MutexGuard, OnceLock};
use std::time::{Duration, Instant};

use crate::workspace_root;

/// The tag the tests build and run.
pub const IMAGE: &str = "grasp:e2e";

/// Run a command, capturing its output; `None` if it cannot be started at all.
fn run(program: &str, args: &[&str], env: &[(&str, String)]) -> Option<Output> {
    let mut command = Command::new(program);
    command.args(args).current_dir(workspace_root());
    for (key, value) in env {
        command.env(key, value);
    }
    command.output().ok()
}

fn text(bytes: &[u8]) -> String {
    String::from_utf8_lossy(bytes).trim().to_owned()
}

/// Run a command that must succeed; panics with its output otherwise.
fn must(program: &str, args: &[&str], env: &[(&str, String)]) -> String {
    let output = run(program, args, env).unwrap_or_else(|| panic!("{program} cannot be started"));
    assert!(
        output.status.success(),
        "{program} {} failed: {}{}",
        args.join(" "),
        text(&output.stdout),
        text(&output.stderr)
    );
    text(&output.stdout)
}

/// Why containers cannot run here, if they cannot.
fn engine_missing() -> Option<String> {
    match run("docker", &["info", "--format", "{{.ServerVersion}}"], &[]) {
        None => return Some("the docker command is not installed".to_owned()),
        Some(o) if !o.status.success() => {
            return Some(format!("no Docker engine answers: {}", text(&o.stderr)));
        }
        Some(_) => {}
    }
    match run("docker-compose", &["version", "--short"], &[]) {
        None => Some("docker-compose is not installed".to_owned()),
        Some(o) if !o.status.success() => {
            Some(format!("docker-compose does not run: {}", text(&o.stderr)))
        }
        Some(_) => None,
    }
}

/// Whether the container tests can run. Prints why not and returns `false` to skip, except
/// under `CI=true`, where a missing engine fails the test.
pub fn containers_available() -> bool {
    let Some(reason) = engine_missing() else {
        return true;
    };
    if std::env::var("CI").is_ok_and(|v| v == "true") {
        panic!("container tests cannot run under CI: {reason}");
    }
    eprintln!("skipping container test: {reason}");
    false
}

/// One container test at a time: each starts several containers, and this machine has two
/// cores.
pub fn one_at_a_time() -> MutexGuard<'static, ()> {
    static SERIAL: Mutex<()> = Mutex::new(());
    SERIAL
        .lock()
        .unwrap_or_else(|poisoned| poisoned.into_inner())
}

/// Build the image once per test process, from the binaries the tests run (`crate::binary`:
/// the test build itself, so the container tests add no build of their own; Docker's cache
/// makes a rebuild of an unchanged tree quick).
pub fn build_image() {
    static BUILT: OnceLock<()> = OnceLock::new();
    BUILT.get_or_init(|| {
        let script = workspace_root().join("deploy/build-image.sh");
        let script = script.to_str().expect("utf-8 path");
        let grasp = crate::binary("grasp");
        let binaries = grasp.parent().expect("binaries have a folder");
        let binaries = binaries.to_str().expect("utf-8 path");
        must("bash", &[script, IMAGE, "--binaries", binaries], &[]);
    });
}

/// A binary the image holds (the test build's), for the in-process reference runs.
pub fn image_binary(name: &str) -> PathBuf {
    build_image();
    crate::binary(name)
}

/// A running compose project of `deploy/docker-compose.yml`, torn down when dropped.
pub struct ComposeProject {
    pub name: String,
    /// The host ports the coordinator's API, page and metrics are published on: chosen free
    /// once, so a restarted coordinator container is where its clients left it.
    port: u16,
    page_port: u16,
    metrics_port: u16,
}

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|listener| listener.local_addr())
        .map(|address| address.port())
        .expect("a free loopback port")
}

impl ComposeProject {
    /// Start the coordinator and `workers` workers under a fresh project name, with the
    /// coordinator's port published on a free host port; waits (bounded) until every container
    /// is healthy.
    pub fn up(workers: usize) -> ComposeProject {
        build_image();
        static NEXT: AtomicUsize = AtomicUsize::new(0);
        let project = ComposeProject {
            name: format!(
                "grasp-e2e-{}-{}",
                std::process::id(),
                NEXT.fetch_add(1, Ordering::Relaxed)
            ),
            port: free_port(),
            page_port: free_port(),
            metrics_port: free_port(),
        };
        project.scale(workers);
        project
    }

    /// `docker-compose` on this project.
    fn run_compose(&self, args: &[&str]) -> Option<Output> {
        let file = workspace_root().join("deploy/docker-compose.yml");
        let mut all = vec!["-p", &self.name, "-f", file.to_str().expect("utf-8 path")];
        all.extend_from_slice(args);
        let env = [
            ("GRASP_IMAGE", IMAGE.to_owned()),
            ("GRASP_COORDINATOR_PORT", self.port.to_string()),
            ("GRASP_PAGE_PORT", self.page_port.to_string()),
            ("GRASP_METRICS_PORT", self.metrics_port.to_string()),
        ];
        run("docker-compose", &all, &env)
    }

    /// `docker-compose` on this project, which must succeed; returns its standard output.
    fn compose(&self, args: &[&str]) -> String {
        let output = self
            .run_compose(args)
            .expect("docker-compose can be started");
        assert!(
            output.status.success(),
            "docker-compose {} failed: {}",
            args.join(" "),
            text(&output.stderr)
        );
        text(&output.stdout)
    }

    /// Run `workers` workers (starting or stopping replicas) and wait until all are healthy.
    pub fn scale(&self, workers: usize) {
        let count = workers.to_string();
        self.compose(&[
            "up",
            "-d",
            "--no-recreate",
            "--scale",
            &format!("worker={count}"),
        ]);
        self.wait_healthy(Duration::from_secs(90));
    }

    /// Every container of the project with `docker inspect` fields.
    fn containers(&self, service: &str) -> Vec<String> {
        let label = format!("label=com.docker.compose.project={}", self.name);
        let service = format!("label=com.docker.compose.service={service}");
        let ids = must(
            "docker",
            &["ps", "-q", "--filter", &label, "--filter", &service],
            &[],
        );
        let mut ids: Vec<String> = ids.lines().map(str::to_owned).collect();
        ids.sort();
        ids
    }

    fn inspect(&self, container: &str, format: &str) -> String {
        must("docker", &["inspect", "--format", format, container], &[])
    }

    fn wait_healthy(&self, timeout: Duration) {
        let started = Instant::now();
        loop {
            let containers: Vec<String> = ["coordinator", "worker"]
                .iter()
                .flat_map(|s| self.containers(s))
                .collect();
            let states: Vec<String> = containers
                .iter()
                .map(|c| self.inspect(c, "{{.State.Health.Status}}"))
                .collect();
            if !states.is_empty() && states.iter().all(|s| s == "healthy") {
                return;
            }
            assert!(
                started.elapsed() < timeout,
                "containers not healthy after {timeout:?}: {states:?}\n{}",
                self.logs()
            );
            std::thread::sleep(Duration::from_millis(500));
        }
    }

    /// Kill the coordinator container and start it again (`docker restart -t 0`: no grace),
    /// waiting (bounded) until it is healthy.
    pub fn restart_coordinator(&self) {
        for container in self.containers("coordinator") {
            must("docker", &["restart", "-t", "0", &container], &[]);
        }
        self.wait_healthy(Duration::from_secs(90));
    }

    /// The worker containers' ids, sorted.
    pub fn workers(&self) -> Vec<String> {
        self.containers("worker")
    }

    /// The address (`ip:50051`) a worker container has on the project network, as the
    /// coordinator's reports name it.
    pub fn worker_address(&self, container: &str) -> String {
        let ip = self.inspect(
            container,
            "{{range .NetworkSettings.Networks}}{{.IPAddress}}{{end}}",
        );
        format!("{ip}:50051")
    }

    /// The coordinator's URL from the host.
    pub fn coordinator_url(&self) -> String {
        format!("http://127.0.0.1:{}", self.port)
    }

    /// The coordinator's job page and metrics endpoint from the host (`127.0.0.1:PORT`).
    pub fn page_host(&self) -> String {
        format!("127.0.0.1:{}", self.page_port)
    }

    pub fn metrics_host(&self) -> String {
        format!("127.0.0.1:{}", self.metrics_port)
    }

    /// The project's network, as compose named it: the one the workers are attached to.
    pub fn network(&self) -> String {
        let worker = self.workers().into_iter().next().expect("a worker runs");
        self.inspect(
            &worker,
            "{{range $name, $_ := .NetworkSettings.Networks}}{{$name}}{{end}}",
        )
    }

    /// The last lines of every container's log, for failure messages.
    pub fn logs(&self) -> String {
        self.run_compose(&["logs", "--no-color", "--tail", "40"])
            .map(|o| format!("{}{}", text(&o.stdout), text(&o.stderr)))
            .unwrap_or_default()
    }
}

impl Drop for ComposeProject {
    fn drop(&mut self) {
        let _ = self.run_compose(&["down", "--volumes", "--remove-orphans", "--timeout", "2"]);
    }
}
