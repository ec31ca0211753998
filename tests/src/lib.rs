//! Helpers for end-to-end tests that run the project's binaries as a user does.
//!
//! A package cannot see another package's `CARGO_BIN_EXE_*`, so the binaries are built here
//! explicitly, once per test process, with the same cargo, profile, target folder and
//! package selection as the tests themselves (one build of the engine serves both).

pub mod browser;
pub mod compose;
pub mod http;

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::sync::OnceLock;

/// The workspace root.
pub fn workspace_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("tests/ sits in the workspace root")
        .to_path_buf()
}

/// A bundled example part file.
pub fn example_part(name: &str) -> PathBuf {
    workspace_root()
        .join("examples/parts")
        .join(format!("{name}.json"))
}

/// Every bundled example part file, sorted.
pub fn example_parts() -> Vec<PathBuf> {
    let mut parts: Vec<PathBuf> = std::fs::read_dir(workspace_root().join("examples/parts"))
        .expect("examples/parts exists")
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "json"))
        .collect();
    parts.sort();
    parts
}

/// The folder holding this test executable's profile outputs (`target/<profile>`).
fn profile_dir() -> PathBuf {
    let exe = std::env::current_exe().expect("test executable path");
    // target/<profile>/deps/<test binary>
    exe.parent()
        .and_then(Path::parent)
        .expect("test binaries live in target/<profile>/deps")
        .to_path_buf()
}

/// Path of a workspace binary, built on first use.
pub fn binary(name: &str) -> PathBuf {
    static BUILT: OnceLock<()> = OnceLock::new();
    let profile_dir = profile_dir();
    BUILT.get_or_init(|| {
        let target_dir = profile_dir.parent().expect("target/<profile> has a parent");
        let cargo = std::env::var_os("CARGO").unwrap_or_else(|| "cargo".into());
        let mut command = Command::new(cargo);
        // What `cargo test` sets for this test crate is not the build's: a build script that
        // watches one (ring's watches CARGO_MANIFEST_DIR) would otherwise rebuild its crate,
        // and everything above it, here and again at the next `cargo test`.
        for (key, _) in std::env::vars_os() {
            let key = key.to_string_lossy();
            if key == "CARGO_MANIFEST_DIR"
                || key == "CARGO_MANIFEST_PATH"
                || key == "CARGO_CRATE_NAME"
                || key == "CARGO_PRIMARY_PACKAGE"
                || key == "CARGO_TARGET_TMPDIR"
                || key.starts_with("CARGO_PKG_")
            {
                command.env_remove(&*key);
            }
        }
        command
            .current_dir(workspace_root())
            // The workspace's binaries with its tests selected, as `cargo test --workspace`
            // selects them: the same features for every dependency, so the binaries link
            // against what the test run already built instead of building the engine again.
            .args(["build", "--quiet", "--workspace", "--bins", "--tests"])
            .arg("--target-dir")
            .arg(target_dir);
        if profile_dir.file_name().is_some_and(|p| p == "release") {
            command.arg("--release");
        }
        let status = command.status().expect("cargo runs");
        assert!(status.success(), "building the binaries failed");
    });
    let path = profile_dir.join(format!("{name}{}", std::env::consts::EXE_SUFFIX));
    assert!(path.exists(), "{} was not built", path.display());
    path
}

/// A file `dir/token` holding `token`, for `--token-file`: its path.
pub fn token_file(dir: &Path, token: &str) -> String {
    let path = dir.join("token");
    std::fs::write(&path, token).expect("token written");
    path.to_str().expect("utf-8 path").to_owned()
}

/// Run `grasp` with arguments in a working folder.
pub fn grasp(args: &[&str], cwd: &Path) -> Output {
    Command::new(binary("grasp"))
        .args(args)
        .current_dir(cwd)
        .output()
        .expect("grasp runs")
}

/// Standard error as text.
pub fn stderr(output: &Output) -> String {
    String::from_utf8_lossy(&output.stderr).into_owned()
}

/// Standard output as text.
pub fn stdout(output: &Output) -> String {
    String::from_utf8_lossy(&output.stdout).into_owned()
}

/// Serves the project's own schemas (`https://grasp.invalid/schemas/NAME` is `docs/NAME`) and
/// nothing else, so validation never touches the network.
struct DocsRetriever;

impl jsonschema::Retrieve for DocsRetriever {
    fn retrieve(
        &self,
        uri: &jsonschema::Uri<String>,
    ) -> Result<serde_json::Value, Box<dyn std::error::Error + Send + Sync>> {
        let name = uri
            .as_str()
            .strip_prefix("https://grasp.invalid/schemas/")
            .ok_or_else(|| format!("not a project schema: {}", uri.as_str()))?;
        let text = std::fs::read_to_string(workspace_root().join("docs").join(name))?;
        Ok(serde_json::from_str(&text)?)
    }
}

/// A validator for one of the schemas in `docs/`.
pub fn schema_validator(name: &str) -> jsonschema::Validator {
    let text = std::fs::read_to_string(workspace_root().join("docs").join(name))
        .unwrap_or_else(|e| panic!("docs/{name}: {e}"));
    let schema: serde_json::Value = serde_json::from_str(&text).expect("schema is JSON");
    jsonschema::options()
        .with_retriever(DocsRetriever)
        .build(&schema)
        .unwrap_or_else(|e| panic!("docs/{name} does not compile: {e}"))
}

/// A server process (`grasp-worker`, `grasp coordinator`) on a free loopback port, killed
/// when dropped.
pub struct WorkerProcess {
    pub child: std::process::Child,
    pub address: String,
    /// The metrics endpoint (`http://ADDR/metrics`), when asked for with --metrics-listen.
    pub metrics: Option<String>,
    /// The job page (`http://ADDR/`), when asked for with --http-listen.
    pub page: Option<String>,
}

impl WorkerProcess {
    /// Start a worker with extra arguments and wait (bounded) until it listens.
    pub fn start(extra: &[&str]) -> WorkerProcess {
        WorkerProcess::serve("grasp-worker", &[], extra)
    }

    /// Start a worker on a given loopback address (`127.0.0.1:PORT`).
    pub fn start_on(address: &str, extra: &[&str]) -> WorkerProcess {
        let mut arguments = vec!["--listen", address];
        arguments.extend_from_slice(extra);
        WorkerProcess::spawn("grasp-worker", &arguments)
    }

    /// Start `grasp coordinator` with extra arguments (a throwaway store in memory unless
    /// they name one: tests running at once must not share the user's default store).
    pub fn coordinator(extra: &[&str]) -> WorkerProcess {
        let mut arguments = extra.to_vec();
        if !extra.contains(&"--store") {
            arguments.extend_from_slice(&["--store", ":memory:"]);
        }
        WorkerProcess::serve("grasp", &["coordinator"], &arguments)
    }

    /// Start a server binary on a free loopback port and wait (bounded) until it listens.
    fn serve(name: &str, leading: &[&str], extra: &[&str]) -> WorkerProcess {
        let mut arguments = leading.to_vec();
        arguments.extend_from_slice(&["--listen", "127.0.0.1:0"]);
        arguments.extend_from_slice(extra);
        WorkerProcess::spawn(name, &arguments)
    }

    /// Start a server binary with these arguments and wait (bounded) until it listens.
    fn spawn(name: &str, arguments: &[&str]) -> WorkerProcess {
        WorkerProcess::spawn_with_env(name, arguments, &[])
    }

    /// Start a server binary (`grasp` or `grasp-worker`) with these arguments and extra
    /// environment variables, and wait (bounded) until it listens.
    pub fn spawn_with_env(
        name: &str,
        arguments: &[&str],
        env: &[(String, String)],
    ) -> WorkerProcess {
        use std::io::BufRead;
        let mut child = Command::new(binary(name))
            .args(arguments)
            .envs(env.iter().map(|(k, v)| (k.as_str(), v.as_str())))
            .stdout(std::process::Stdio::piped())
            .stderr(std::process::Stdio::piped())
            .spawn()
            .unwrap_or_else(|e| panic!("{name} does not start: {e}"));
        let stdout = child.stdout.take().expect("piped stdout");
        let stderr = child.stderr.take().expect("piped stderr");
        let (sender, receiver) = std::sync::mpsc::channel();
        std::thread::spawn(move || {
            let mut lines = std::io::BufReader::new(stdout).lines();
            // The lines up to the gRPC address: the HTTP endpoints' come first.
            for line in lines.by_ref().map_while(Result::ok) {
                let last = line.starts_with("listening on ");
                let _ = sender.send(line);
                if last {
                    break;
                }
            }
            // Keep draining so the server never blocks on a full pipe.
            for _ in lines {}
        });
        // The first lines of standard error, to say why a server did not come up; the rest
        // is drained.
        let errors = std::sync::Arc::new(std::sync::Mutex::new(String::new()));
        let collected = errors.clone();
        std::thread::spawn(move || {
            for line in std::io::BufReader::new(stderr)
                .lines()
                .map_while(Result::ok)
            {
                let mut text = collected.lock().unwrap_or_else(|p| p.into_inner());
                if text.len() < 4096 {
                    text.push_str(&line);
                    text.push('\n');
                }
            }
        });
        let deadline = std::time::Instant::now() + std::time::Duration::from_secs(20);
        let (mut metrics, mut page) = (None, None);
        let address = loop {
            let left = deadline.saturating_duration_since(std::time::Instant::now());
            let Ok(line) = receiver.recv_timeout(left) else {
                // Stop it (if it still runs) and let its last words arrive.
                let _ = child.kill();
                let _ = child.wait();
                std::thread::sleep(std::time::Duration::from_millis(100));
                let text = errors.lock().unwrap_or_else(|p| p.into_inner());
                panic!("{name} {arguments:?} did not report its address: {text}")
            };
            if let Some(address) = line.strip_prefix("listening on ") {
                break address.to_owned();
            } else if let Some(url) = line.strip_prefix("metrics on ") {
                metrics = Some(url.to_owned());
            } else if let Some(url) = line.strip_prefix("job page on ") {
                page = Some(url.to_owned());
            } else {
                panic!("unexpected {name} output {line:?}");
            }
        };
        WorkerProcess {
            child,
            address,
            metrics,
            page,
        }
    }

    /// Send a signal (`"KILL"`, `"STOP"`, `"CONT"`, `"TERM"`) to the worker.
    pub fn signal(&self, name: &str) {
        let status = Command::new("kill")
            .arg(format!("-{name}"))
            .arg(self.child.id().to_string())
            .status()
            .expect("kill runs");
        assert!(status.success(), "kill -{name} failed");
    }
}

impl Drop for WorkerProcess {
    fn drop(&mut self) {
        let _ = Command::new("kill")
            .arg("-CONT")
            .arg(self.child.id().to_string())
            .stderr(std::process::Stdio::null())
            .status();
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// `result.json` of a `grasp plan` run, without its `run` object (the reproducible part).
pub fn reproducible_result(out: &Path) -> serde_json::Value {
    let text = std::fs::read_to_string(out.join("result.json")).expect("result.json");
    without_run(serde_json::from_str(&text).expect("JSON"))
}

/// A result or simulation file without its `run` entry (the part that is not reproducible).
pub fn without_run(mut value: serde_json::Value) -> serde_json::Value {
    value.as_object_mut().expect("object").remove("run");
    value
}

/// The `run.workers` reports of a `grasp plan` run.
pub fn worker_reports(out: &Path) -> Vec<serde_json::Value> {
    let text = std::fs::read_to_string(out.join("result.json")).expect("result.json");
    let value: serde_json::Value = serde_json::from_str(&text).expect("JSON");
    value["run"]["distributed"]["workers"]
        .as_array()
        .cloned()
        .unwrap_or_default()
}

/// The `run.distributed.workers` report of the worker at `address`.
pub fn worker_report(out: &Path, address: &str) -> serde_json::Value {
    worker_reports(out)
        .into_iter()
        .find(|w| w["address"] == address)
        .unwrap_or_else(|| panic!("no report for worker {address}"))
}

/// `grasp plan` on the rectangle with `args` must be refused with exit status 2, a message
/// holding `needle`, no panic, and nothing written.
/// Run `grasp args` in `cwd` and check it is refused as bad input: exit status 2, `needle` in
/// the message, no panic.
pub fn expect_refused(args: &[&str], cwd: &Path, needle: &str) {
    let output = grasp(args, cwd);
    let message = stderr(&output);
    assert_eq!(output.status.code(), Some(2), "{args:?}: {message}");
    assert!(message.contains(needle), "{needle:?} not in {message}");
    assert!(!message.contains("panicked"), "{args:?}: {message}");
}

pub fn expect_plan_refused(args: &[&str], needle: &str) {
    let dir = tempfile::tempdir().expect("tempdir");
    let part = example_part("rectangle");
    let out = dir.path().join("out");
    let mut full = vec![
        "plan",
        part.to_str().expect("utf-8"),
        "--out",
        out.to_str().expect("utf-8"),
    ];
    full.extend_from_slice(args);
    let output = grasp(&full, dir.path());
    let message = stderr(&output);
    assert_eq!(output.status.code(), Some(2), "{args:?}: {message}");
    assert!(message.contains(needle), "{needle:?} not in {message}");
    assert!(!message.contains("panicked"));
    assert!(!out.exists(), "{args:?} wrote output");
}
