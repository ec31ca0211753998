//! Helpers for end-to-end tests that run the project's binaries as a user does.
//!
//! A package cannot see another package's `CARGO_BIN_EXE_*`, so the binaries are built here
//! explicitly, once per test process, with the same cargo, profile and target folder as the
//! tests themselves.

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
        command
            .current_dir(workspace_root())
            .args([
                "build",
                "--quiet",
                "--bins",
                "-p",
                "grasp-coordinator",
                "-p",
                "grasp-worker",
            ])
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
