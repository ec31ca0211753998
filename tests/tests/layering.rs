//! The crates' layering, read from `cargo metadata` (docs/architecture.md, "Crates by role"):
//! programs stand on libraries and never on each other's internals, the computation knows
//! nothing of networking, and no dependency graph has a cycle.

use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;
use std::process::Command;

use grasp_tests::workspace_root;
use serde_json::Value;

/// A package's dependencies by kind, from `resolve.nodes`: `normal` (what it is built with)
/// and `all` (normal, build and dev).
#[derive(Default)]
struct Deps {
    normal: BTreeSet<String>,
    all: BTreeSet<String>,
}

/// One workspace's resolved graph, by package name, and its members' names.
struct Graph {
    deps: BTreeMap<String, Deps>,
    members: BTreeSet<String>,
}

fn metadata(manifest: &Path) -> Graph {
    let cargo = std::env::var_os("CARGO").unwrap_or_else(|| "cargo".into());
    let output = Command::new(cargo)
        .args([
            "metadata",
            "--format-version",
            "1",
            "--locked",
            "--manifest-path",
        ])
        .arg(manifest)
        .output()
        .expect("cargo metadata runs");
    assert!(
        output.status.success(),
        "cargo metadata failed: {}",
        String::from_utf8_lossy(&output.stderr)
    );
    let value: Value = serde_json::from_slice(&output.stdout).expect("cargo metadata is JSON");
    let names: BTreeMap<&str, &str> = value["packages"]
        .as_array()
        .expect("packages")
        .iter()
        .map(|p| (p["id"].as_str().unwrap(), p["name"].as_str().unwrap()))
        .collect();
    let members = value["workspace_members"]
        .as_array()
        .expect("workspace_members")
        .iter()
        .map(|id| names[id.as_str().unwrap()].to_owned())
        .collect();
    let mut deps: BTreeMap<String, Deps> = BTreeMap::new();
    for node in value["resolve"]["nodes"].as_array().expect("resolve.nodes") {
        let entry = deps
            .entry(names[node["id"].as_str().unwrap()].to_owned())
            .or_default();
        for dep in node["deps"].as_array().expect("deps") {
            let name = names[dep["pkg"].as_str().unwrap()].to_owned();
            let kinds = dep["dep_kinds"].as_array().expect("dep_kinds");
            if kinds.iter().any(|k| k["kind"].is_null()) {
                entry.normal.insert(name.clone());
            }
            entry.all.insert(name);
        }
    }
    Graph { deps, members }
}

impl Graph {
    /// Every package `root` is built with, through normal dependencies.
    fn closure(&self, root: &str) -> BTreeSet<String> {
        let mut seen = BTreeSet::new();
        let mut todo = vec![root.to_owned()];
        while let Some(name) = todo.pop() {
            for dep in &self.deps[&name].normal {
                if seen.insert(dep.clone()) {
                    todo.push(dep.clone());
                }
            }
        }
        seen
    }

    /// A cycle among the members through dependencies of any kind, if there is one.
    fn member_cycle(&self) -> Option<Vec<String>> {
        fn visit(
            graph: &Graph,
            name: &str,
            path: &mut Vec<String>,
            done: &mut BTreeSet<String>,
        ) -> Option<Vec<String>> {
            if let Some(at) = path.iter().position(|p| p == name) {
                let mut cycle = path[at..].to_vec();
                cycle.push(name.to_owned());
                return Some(cycle);
            }
            if !done.insert(name.to_owned()) {
                return None;
            }
            path.push(name.to_owned());
            for dep in graph.deps[name]
                .all
                .iter()
                .filter(|d| graph.members.contains(*d))
            {
                if let Some(cycle) = visit(graph, dep, path, done) {
                    return Some(cycle);
                }
            }
            path.pop();
            None
        }
        let mut done = BTreeSet::new();
        self.members
            .iter()
            .find_map(|m| visit(self, m, &mut Vec::new(), &mut done))
    }
}

/// The workspace's graph (the Python package is a member).
fn graph() -> Graph {
    metadata(&workspace_root().join("Cargo.toml"))
}

/// The libraries, bottom up, and the programs built on them.
const LIBRARIES: [&str; 5] = [
    "grasp-core",
    "grasp-cad",
    "grasp-sim",
    "grasp-proto",
    "grasp-coordinator",
];
const PROGRAMS: [&str; 3] = ["grasp-cli", "grasp-worker", "grasp-python"];

/// Crates that speak the network: none of them may be under the computation.
const NETWORKED: [&str; 7] = [
    "tokio",
    "tonic",
    "prost",
    "hyper",
    "h2",
    "tower",
    "grasp-proto",
];

#[test]
fn every_library_and_program_is_a_member() {
    let graph = graph();
    for name in LIBRARIES.iter().chain(&PROGRAMS).chain(&["grasp-tests"]) {
        assert!(graph.members.contains(*name), "{name} is not a member");
    }
}

#[test]
fn no_library_and_no_other_program_stands_on_the_command_line() {
    let graph = graph();
    let others = LIBRARIES
        .iter()
        .chain(&PROGRAMS)
        .filter(|&&n| n != "grasp-cli");
    for name in others {
        let closure = graph.closure(name);
        assert!(
            !closure.contains("grasp-cli"),
            "{name} depends on the command line's crate"
        );
    }
    // What the wheel builds: the package's own dependencies with its own features (the
    // service and the worker's flag parser left out), as `cargo build -p grasp-python` has them.
    let built = python_build();
    assert!(
        !built.contains("clap"),
        "the Python package builds clap: {built:?}"
    );
    let python = graph.closure("grasp-python");
    assert!(
        python.contains("grasp-coordinator"),
        "Python stands on the library"
    );
}

/// The packages `cargo build -p grasp-python` compiles (normal dependencies, its features).
fn python_build() -> BTreeSet<String> {
    let cargo = std::env::var_os("CARGO").unwrap_or_else(|| "cargo".into());
    let output = Command::new(cargo)
        .args([
            "tree",
            "--locked",
            "-p",
            "grasp-python",
            "-e",
            "normal",
            "--prefix",
            "none",
        ])
        .args(["--format", "{p}", "--manifest-path"])
        .arg(workspace_root().join("Cargo.toml"))
        .output()
        .expect("cargo tree runs");
    assert!(
        output.status.success(),
        "cargo tree failed: {}",
        String::from_utf8_lossy(&output.stderr)
    );
    String::from_utf8_lossy(&output.stdout)
        .lines()
        .filter_map(|line| line.split_whitespace().next())
        .map(str::to_owned)
        .collect()
}

#[test]
fn the_library_is_no_program_and_names_no_flag_parser() {
    let closure = graph().closure("grasp-coordinator");
    for program in PROGRAMS.iter().chain(&["clap", "indicatif"]) {
        assert!(
            !closure.contains(*program),
            "grasp-coordinator depends on {program}"
        );
    }
}

#[test]
fn the_computation_knows_nothing_of_the_network() {
    let graph = graph();
    for name in ["grasp-core", "grasp-cad", "grasp-sim"] {
        let closure = graph.closure(name);
        let networked: Vec<&str> = NETWORKED
            .into_iter()
            .filter(|n| closure.contains(*n))
            .collect();
        assert!(networked.is_empty(), "{name} depends on {networked:?}");
    }
}

#[test]
fn the_crates_graph_has_no_cycle() {
    assert_eq!(graph().member_cycle(), None, "a cycle among the crates");
}

#[test]
fn the_cycle_check_finds_a_cycle() {
    let mut graph = Graph {
        deps: BTreeMap::new(),
        members: ["a", "b", "c"].map(str::to_owned).into(),
    };
    for (from, to) in [("a", "b"), ("b", "c"), ("c", "a")] {
        graph
            .deps
            .entry(from.to_owned())
            .or_default()
            .all
            .insert(to.to_owned());
    }
    assert_eq!(
        graph.member_cycle(),
        Some(["a", "b", "c", "a"].map(str::to_owned).to_vec())
    );
    graph.deps.get_mut("c").unwrap().all.clear();
    assert_eq!(graph.member_cycle(), None);
}
