//! The Python package's own tests (`python/tests`, pytest), run as part of `cargo test` so that
//! the README's one test command covers them.
//!
//! A virtual environment in `target/python-venv` gets maturin, numpy, pytest, hypothesis,
//! pandas and matplotlib from the package index; the package is built from `python/` into it
//! with `maturin develop` (this test's profile and target folder, so the engine's crates are
//! not compiled twice); pytest then runs against the `grasp` and `grasp-worker` binaries the
//! other tests use. Without `python3` the test skips with its reason, except under CI (`CI`
//! set), where that is a failure.

use std::path::Path;
use std::process::Command;

use grasp_tests::{binary, workspace_root};

/// Run `program` with `args`, failing the test with its output if it fails.
fn run(program: &Path, args: &[&str], envs: &[(&str, &std::ffi::OsStr)], what: &str) {
    let output = Command::new(program)
        .args(args)
        .envs(envs.iter().copied())
        .current_dir(workspace_root())
        .output()
        .unwrap_or_else(|e| panic!("{what}: cannot run {}: {e}", program.display()));
    assert!(
        output.status.success(),
        "{what} failed ({}):\n{}\n{}",
        output.status,
        String::from_utf8_lossy(&output.stdout),
        String::from_utf8_lossy(&output.stderr)
    );
}

#[test]
fn the_python_package_passes_its_tests() {
    let python = Path::new("python3");
    // A virtual environment needs the venv and ensurepip modules (Debian ships them apart).
    let usable = Command::new(python)
        .args(["-c", "import venv, ensurepip"])
        .output()
        .is_ok_and(|o| o.status.success());
    if !usable {
        assert!(
            std::env::var_os("CI").is_none(),
            "python3 with venv is not installed, and CI needs the Python package's tests"
        );
        eprintln!("skipped: python3 with the venv module is not installed");
        return;
    }
    let grasp = binary("grasp");
    // target/<profile>/grasp: the target folder and profile the package is built with.
    let profile_dir = grasp.parent().expect("target/<profile>");
    let target_dir = profile_dir.parent().expect("target");
    let venv = target_dir.join("python-venv");
    if !venv.join("bin/python").exists() {
        let path = venv.to_str().expect("UTF-8 target path");
        run(
            python,
            &["-m", "venv", path],
            &[],
            "creating the virtual environment",
        );
    }
    let venv_python = venv.join("bin/python");
    run(
        &venv_python,
        &[
            "-m",
            "pip",
            "install",
            "--quiet",
            "--disable-pip-version-check",
            "maturin>=1.5,<2",
            "numpy",
            "pytest",
            "hypothesis",
            "pandas",
            "matplotlib",
        ],
        &[],
        "installing maturin, numpy, pytest, hypothesis, pandas and matplotlib",
    );
    let mut develop = vec!["develop", "--quiet", "--manifest-path", "python/Cargo.toml"];
    if profile_dir.file_name().is_some_and(|p| p == "release") {
        develop.push("--release");
    }
    run(
        &venv.join("bin/maturin"),
        &develop,
        &[
            ("VIRTUAL_ENV", venv.as_os_str()),
            ("CARGO_TARGET_DIR", target_dir.as_os_str()),
        ],
        "building the package (maturin develop)",
    );
    let worker = binary("grasp-worker");
    run(
        &venv_python,
        &["-m", "pytest", "-q", "python/tests"],
        &[
            ("GRASP_BIN", grasp.as_os_str()),
            ("GRASP_WORKER_BIN", worker.as_os_str()),
        ],
        "pytest",
    );
}
