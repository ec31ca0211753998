//! `grasp.LocalCluster`: worker processes on this machine for `plan(workers=...)`, started and
//! stopped by a context manager. By default each is this package's own worker (the
//! grasp-worker library compiled into the module, run by `python -c`), so a wheel needs no
//! other binary; `binary=` runs a `grasp-worker` executable instead (a path, or a name found on
//! PATH). Workers listen on loopback and require a token the cluster makes and keeps in a file
//! only its user can read.

use std::io::{BufRead, BufReader, Read};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::Mutex;
use std::time::{Duration, Instant};

use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::{ClusterError, invalid_parameter};

/// How long a worker may take to say where it listens.
const START_TIMEOUT: Duration = Duration::from_secs(30);

/// How long a stopping worker may take before it is killed.
const STOP_TIMEOUT: Duration = Duration::from_secs(5);

/// The most workers one local cluster starts.
const MAX_LOCAL_WORKERS: usize = 256;

/// The environment variable the package's own worker takes its token from.
const TOKEN_VARIABLE: &str = "GRASP_LOCAL_WORKER_TOKEN";

/// Worker processes on this machine: `with grasp.LocalCluster(4) as cluster:
/// grasp.plan(part, **cluster.keywords)`.
///
/// Parameters
/// ----------
/// n_workers : int, default 2
///     Worker processes to start (1 to 256).
/// threads : int, default 1
///     Threads per worker (0: all cores).
/// binary : str or path, optional
///     A `grasp-worker` executable to run instead of the package's own worker: a path, or a
///     name looked up on PATH. Raises ClusterError if it is not there.
#[pyclass(module = "grasp")]
pub struct LocalCluster {
    workers: Vec<String>,
    processes: Mutex<Vec<Child>>,
    token_file: PathBuf,
    _token_dir: tempfile::TempDir,
}

#[pymethods]
impl LocalCluster {
    #[new]
    #[pyo3(signature = (n_workers=2, *, threads=1, binary=None))]
    fn new(n_workers: usize, threads: usize, binary: Option<PathBuf>) -> PyResult<Self> {
        if !(1..=MAX_LOCAL_WORKERS).contains(&n_workers) {
            return Err(invalid_parameter(format!(
                "invalid n_workers = {n_workers}: from 1 to {MAX_LOCAL_WORKERS}"
            )));
        }
        grasp_core::params::check_threads(threads).map_err(invalid_parameter)?;
        let program = match &binary {
            Some(binary) => Some(find_binary(binary)?),
            None => None,
        };
        let token = uuid::Uuid::new_v4().simple().to_string();
        let token_dir = tempfile::tempdir()
            .map_err(|e| ClusterError::new_err(format!("cannot make the token's folder: {e}")))?;
        let token_file = token_dir.path().join("token");
        write_private(&token_file, &token)?;
        let python = Python::attach(|py| -> PyResult<PathBuf> {
            py.import("sys")?.getattr("executable")?.extract()
        })?;
        let mut cluster = LocalCluster {
            workers: Vec::with_capacity(n_workers),
            processes: Mutex::new(Vec::with_capacity(n_workers)),
            token_file,
            _token_dir: token_dir,
        };
        for _ in 0..n_workers {
            let mut command = match &program {
                Some(program) => {
                    let mut command = Command::new(program);
                    command
                        .args(["--listen", "127.0.0.1:0", "--threads"])
                        .arg(threads.to_string())
                        .arg("--token-file")
                        .arg(&cluster.token_file);
                    command
                }
                None => {
                    let mut command = Command::new(&python);
                    command
                        .arg("-c")
                        .arg(format!("import grasp; grasp._serve_worker({threads})"))
                        .env(TOKEN_VARIABLE, &token);
                    command
                }
            };
            command
                .stdin(Stdio::piped())
                .stdout(Stdio::piped())
                .stderr(Stdio::piped());
            let started = start(command);
            match started {
                Ok((child, address)) => {
                    cluster.workers.push(address);
                    lock(&cluster.processes).push(child);
                }
                Err(error) => {
                    cluster.stop();
                    return Err(error);
                }
            }
        }
        Ok(cluster)
    }

    /// The workers' addresses ("127.0.0.1:port"), for `plan(workers=...)`.
    #[getter]
    fn workers(&self) -> Vec<String> {
        self.workers.clone()
    }

    /// The token file the workers require, for `plan(token_file=...)`.
    #[getter]
    fn token_file(&self) -> PathBuf {
        self.token_file.clone()
    }

    /// `workers` and `token_file` as `plan`'s keywords: `plan(part, **cluster.keywords)`.
    #[getter]
    fn keywords<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let dict = PyDict::new(py);
        dict.set_item("workers", self.workers.clone())?;
        dict.set_item("token_file", self.token_file.clone())?;
        Ok(dict)
    }

    /// Stop every worker (each is told to stop, and killed after 5 s); a closed cluster
    /// has no workers.
    fn close(&mut self, py: Python<'_>) {
        py.detach(|| self.stop());
        self.workers.clear();
    }

    fn __enter__(slf: Py<Self>) -> Py<Self> {
        slf
    }

    #[pyo3(signature = (*_exc))]
    fn __exit__(&mut self, py: Python<'_>, _exc: &Bound<'_, pyo3::types::PyTuple>) -> bool {
        self.close(py);
        false
    }

    fn __repr__(&self) -> String {
        format!(
            "LocalCluster({} workers: {:?})",
            self.workers.len(),
            self.workers
        )
    }
}

impl LocalCluster {
    fn stop(&self) {
        let mut processes = lock(&self.processes);
        for child in processes.iter_mut() {
            // The package's worker stops when its standard input closes; a grasp-worker
            // binary is killed.
            drop(child.stdin.take());
        }
        let deadline = Instant::now() + STOP_TIMEOUT;
        for child in processes.iter_mut() {
            while Instant::now() < deadline && matches!(child.try_wait(), Ok(None)) {
                std::thread::sleep(Duration::from_millis(20));
            }
            let _ = child.kill();
            let _ = child.wait();
        }
        processes.clear();
    }
}

impl Drop for LocalCluster {
    fn drop(&mut self) {
        self.stop();
    }
}

fn lock(processes: &Mutex<Vec<Child>>) -> std::sync::MutexGuard<'_, Vec<Child>> {
    processes.lock().unwrap_or_else(|e| e.into_inner())
}

/// A binary by path, or by name on PATH.
fn find_binary(binary: &Path) -> PyResult<PathBuf> {
    let missing = || {
        ClusterError::new_err(format!(
            "no grasp-worker executable at {}: give its path, or install it (cargo install --path worker) on PATH",
            binary.display()
        ))
    };
    if binary.components().count() > 1 {
        return binary
            .is_file()
            .then(|| binary.to_path_buf())
            .ok_or_else(missing);
    }
    let path = std::env::var_os("PATH").ok_or_else(missing)?;
    std::env::split_paths(&path)
        .map(|dir| dir.join(binary))
        .find(|candidate| candidate.is_file())
        .ok_or_else(missing)
}

/// Write `token` to a file only its owner can read.
fn write_private(path: &Path, token: &str) -> PyResult<()> {
    use std::io::Write;
    use std::os::unix::fs::OpenOptionsExt;
    let failed =
        |e: std::io::Error| ClusterError::new_err(format!("cannot write {}: {e}", path.display()));
    let mut file = std::fs::OpenOptions::new()
        .write(true)
        .create_new(true)
        .mode(0o600)
        .open(path)
        .map_err(failed)?;
    file.write_all(token.as_bytes()).map_err(failed)
}

/// Start a worker and read the address it announces ("listening on ADDR", bounded by
/// [`START_TIMEOUT`]); on failure it is killed and its standard error quoted.
fn start(mut command: Command) -> PyResult<(Child, String)> {
    let mut child = command
        .spawn()
        .map_err(|e| ClusterError::new_err(format!("cannot start a worker: {e}")))?;
    let stdout = child.stdout.take();
    let (sender, receiver) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        let Some(stdout) = stdout else { return };
        let mut lines = BufReader::new(stdout).lines();
        let announced = lines.next().and_then(Result::ok);
        let _ = sender.send(announced);
        // Keep reading, so that a worker writing more never blocks on a full pipe.
        for _ in lines {}
    });
    let address = receiver
        .recv_timeout(START_TIMEOUT)
        .ok()
        .flatten()
        .and_then(|line| line.strip_prefix("listening on ").map(str::to_owned));
    match address {
        Some(address) => {
            // Drain standard error too: nothing reads it later.
            if let Some(mut stderr) = child.stderr.take() {
                std::thread::spawn(move || {
                    let _ = std::io::copy(&mut stderr, &mut std::io::sink());
                });
            }
            Ok((child, address))
        }
        None => {
            let _ = child.kill();
            let _ = child.wait();
            let mut said = String::new();
            if let Some(stderr) = child.stderr.take() {
                let _ = stderr.take(4096).read_to_string(&mut said);
            }
            Err(ClusterError::new_err(format!(
                "a worker did not start within {} s: {}",
                START_TIMEOUT.as_secs(),
                said.trim()
            )))
        }
    }
}

/// The package's own worker, for `LocalCluster`: serve on a free loopback port (announced as
/// "listening on ADDR" on standard output) with `threads` threads and the token from the
/// environment, until standard input closes (the cluster closed, or its Python is gone).
#[pyfunction]
pub fn _serve_worker(py: Python<'_>, threads: usize) -> PyResult<()> {
    let token = std::env::var(TOKEN_VARIABLE).ok();
    let failed =
        |e: &dyn std::fmt::Display| ClusterError::new_err(format!("the worker failed: {e}"));
    py.detach(|| {
        let runtime = tokio::runtime::Builder::new_multi_thread()
            .enable_all()
            .build()
            .map_err(|e| failed(&e))?;
        runtime.block_on(async {
            let listener = tokio::net::TcpListener::bind("127.0.0.1:0")
                .await
                .map_err(|e| failed(&e))?;
            let address = listener.local_addr().map_err(|e| failed(&e))?;
            {
                use std::io::Write;
                let mut out = std::io::stdout();
                writeln!(out, "listening on {address}").map_err(|e| failed(&e))?;
                out.flush().map_err(|e| failed(&e))?;
            }
            let config = grasp_worker::WorkerConfig {
                threads,
                token,
                shutdown_grace: Duration::from_secs(1),
                ..grasp_worker::WorkerConfig::default()
            };
            let (closed, stdin_closed) = tokio::sync::oneshot::channel::<()>();
            std::thread::spawn(move || {
                let _ = std::io::copy(&mut std::io::stdin(), &mut std::io::sink());
                let _ = closed.send(());
            });
            grasp_worker::run(listener, config, async {
                let _ = stdin_closed.await;
            })
            .await
            .map_err(|e| failed(&format!("{e:#}")))
        })
    })
}
