//! `grasp tolerance optimise` as a user runs it: its files and their invariants, determinism,
//! a cost file scaled, an unreachable target, a failure cost in place of a target, the same
//! allocation through workers (one of them stopped and resumed mid-run), and every bad input
//! refused with exit status 2, naming the problem and writing nothing.

use std::path::{Path, PathBuf};

use grasp_tests::{WorkerProcess, example_part, expect_refused, grasp, stderr, stdout};
use serde_json::Value;

fn read(path: &Path) -> String {
    std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// `grasp tolerance optimise` on `part` at `target` with small settings and `extra` flags;
/// the folder it wrote.
fn optimise(dir: &Path, name: &str, part: &str, target: &str, extra: &[&str]) -> (PathBuf, String) {
    optimise_for(dir, name, part, &["--target", target], extra)
}

/// The same for an `objective` (`--target Q` or `--failure-cost C`).
fn optimise_for(
    dir: &Path,
    name: &str,
    part: &str,
    objective: &[&str],
    extra: &[&str],
) -> (PathBuf, String) {
    let out = dir.join(name);
    let args = small_run(part, objective, &out, extra);
    let output = grasp(&args.iter().map(String::as_str).collect::<Vec<_>>(), dir);
    assert!(output.status.success(), "{args:?}: {}", stderr(&output));
    (out, stdout(&output))
}

/// The arguments of [`optimise_for`]'s run: the small settings, writing to `out`.
fn small_run(part: &str, objective: &[&str], out: &Path, extra: &[&str]) -> Vec<String> {
    sized_run(part, objective, ("200", "1000"), out, extra)
}

/// [`small_run`] with `(perturbations, check perturbations)`.
fn sized_run(
    part: &str,
    objective: &[&str],
    (perturbations, check): (&str, &str),
    out: &Path,
    extra: &[&str],
) -> Vec<String> {
    let part = example_part(part);
    ["tolerance", "optimise", part.to_str().expect("utf-8")]
        .iter()
        .chain(objective)
        .chain(&["-n", perturbations, "--check-perturbations", check])
        .chain(&["--rungs", "8"])
        .chain(&["--out", out.to_str().expect("utf-8")])
        .chain(extra)
        .map(|s| s.to_string())
        .collect()
}

fn json(out: &Path) -> Value {
    serde_json::from_str(&read(&out.join("allocation.json"))).expect("JSON")
}

fn sigmas(file: &Value) -> Vec<f64> {
    file["vertices"]
        .as_array()
        .expect("vertices")
        .iter()
        .map(|v| v["sigma"].as_f64().expect("sigma"))
        .collect()
}

#[test]
fn an_allocation_saves_cost_keeps_the_target_and_is_the_same_every_time() {
    let dir = tempfile::tempdir().expect("tempdir");
    let (out, printed) = optimise(dir.path(), "a", "l-bracket", "0.8", &[]);
    let file = json(&out);
    assert_eq!(file["format"], "grasp-tolerance-allocation");
    assert_eq!(file["reachable"], true);
    let vertices = file["vertices"].as_array().expect("vertices");
    assert_eq!(vertices.len(), 6);
    for v in vertices {
        let (sigma, lo, hi) = (
            v["sigma"].as_f64().unwrap(),
            v["min_sigma"].as_f64().unwrap(),
            v["max_sigma"].as_f64().unwrap(),
        );
        assert!(lo <= sigma && sigma <= hi, "{v}");
    }
    let cost = &file["cost"];
    assert!(cost["found"].as_f64() < cost["base"].as_f64(), "{cost}");
    let q = &file["quality"];
    assert!(q["found"]["q"].as_f64().unwrap() >= 0.8, "{q}");
    assert_eq!(q["certificate"]["trials"], 1000);
    assert_eq!(
        file["certified"],
        q["certificate"]["q"].as_f64().unwrap() >= 0.8
    );
    // The table, the CSV (one row a vertex) and the picture.
    assert!(printed.contains("certificate"), "{printed}");
    let csv = read(&out.join("allocation.csv"));
    assert_eq!(csv.lines().count(), 7, "{csv}");
    assert!(csv.starts_with("vertex,x,y,base_sigma,sigma"), "{csv}");
    assert!(read(&out.join("allocation.svg")).starts_with("<?xml"));
    // The path: cost against Q, in order, the result on it; its curve with the target.
    assert_eq!(file["objective"], "target");
    assert_eq!(file["expected"], Value::Null);
    let path = file["path"].as_array().expect("path");
    let steps: Vec<u64> = path.iter().map(|p| p["steps"].as_u64().unwrap()).collect();
    assert!(steps.windows(2).all(|w| w[0] < w[1]), "{steps:?}");
    assert!(steps.contains(&file["steps"].as_u64().unwrap()));
    let csv = read(&out.join("allocation-path.csv"));
    assert!(csv.starts_with("steps,cost,q_search,q_validation"), "{csv}");
    assert_eq!(csv.lines().count(), path.len() + 1);
    assert!(read(&out.join("allocation-curve.svg")).contains("target 0.8"));
    // Deterministic for a seed, apart from the time it took.
    let (again, _) = optimise(dir.path(), "b", "l-bracket", "0.8", &[]);
    let mut second = json(&again);
    let mut first = file.clone();
    for f in [&mut first, &mut second] {
        f["elapsed_ms"] = Value::Null;
    }
    assert_eq!(first, second);
}

#[test]
fn a_failure_cost_trades_manufacturing_against_expected_failures() {
    let dir = tempfile::tempdir().expect("tempdir");
    let run = |name: &str, cost: &str, extra: &[&str]| {
        let (out, printed) = optimise_for(
            dir.path(),
            name,
            "l-bracket",
            &["--failure-cost", cost],
            extra,
        );
        (json(&out), printed, out)
    };
    // Failures that cost nothing: every vertex at its loosest.
    let (free, _, _) = run("free", "0", &[]);
    let loosest: Vec<f64> = free["vertices"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v["max_sigma"].as_f64().unwrap())
        .collect();
    assert_eq!(sigmas(&free), loosest);
    // A failure costing a third of the tightest part: tighter, fewer failures, and cheaper
    // in expectation than either start.
    let (file, printed, out) = run("priced", "1000", &["--volume", "1000"]);
    assert_eq!(file["objective"], "failure_cost");
    assert_eq!(
        (&file["target"], &file["certified"]),
        (&Value::Null, &Value::Null)
    );
    let expected = &file["expected"];
    assert_eq!(expected["volume"], 1000);
    let total = |at: &str| expected[at]["total"].as_f64().unwrap();
    assert!(
        total("found") < total("base").min(total("tightest")),
        "{expected}"
    );
    let found = &expected["found"];
    let per_part =
        found["manufacturing"].as_f64().unwrap() + 1000.0 * found["failure_rate"].as_f64().unwrap();
    assert!((per_part - total("found")).abs() < 1e-9 * per_part);
    assert!((found["batch_total"].as_f64().unwrap() - 1000.0 * total("found")).abs() < 1e-6);
    let cost = |f: &Value| f["cost"]["found"].as_f64().unwrap();
    assert!(cost(&file) > cost(&free));
    let q = |f: &Value| f["quality"]["certificate"]["q"].as_f64().unwrap();
    assert!(q(&file) > q(&free));
    assert!(printed.contains("expected cost per part"), "{printed}");
    assert!(read(&out.join("allocation-curve.svg")).contains("expected cost (failure 1000)"));
    // The volume scales the totals and changes no tolerance.
    let (one, _, _) = run("one", "1000", &[]);
    assert_eq!(sigmas(&one), sigmas(&file));
}

#[test]
fn scaling_every_cost_leaves_the_tolerances_unchanged() {
    let dir = tempfile::tempdir().expect("tempdir");
    let costs = |b: f64| {
        let path = dir.path().join(format!("cost-{b}.json"));
        let text = format!(
            r#"{{"default": {{"model": {{"reciprocal_power": {{"a": 0, "b": {b}, "k": 1.5}}}},
                "min_sigma": {{"fraction_of_r_max": 0.002}}, "max_sigma": {{"fraction_of_r_max": 0.1}}}},
              "vertices": [{{"vertex": 0, "model": {{"exponential": {{"a": {b}, "b": {b}, "c": 0.5}}}},
                "min_sigma": {{"absolute": 0.1}}, "max_sigma": {{"absolute": 2}}}}]}}"#
        );
        std::fs::write(&path, text).expect("write");
        path
    };
    let (one, four) = (costs(1.0), costs(4.0));
    let run = |name: &str, file: &Path| {
        let (out, _) = optimise(
            dir.path(),
            name,
            "rectangle",
            "0.9",
            &["--cost", file.to_str().expect("utf-8")],
        );
        json(&out)
    };
    let (a, b) = (run("one", &one), run("four", &four));
    assert_eq!(sigmas(&a), sigmas(&b));
    let found = |f: &Value| f["cost"]["found"].as_f64().unwrap();
    assert!((found(&b) - 4.0 * found(&a)).abs() <= 1e-9 * found(&b));
    // The file's own vertex 0 took its exponential model and its range.
    let zero = a["vertices"]
        .as_array()
        .unwrap()
        .iter()
        .find(|v| v["vertex"] == 0)
        .expect("vertex 0");
    assert_eq!(zero["max_sigma"], 2.0);
}

#[test]
fn a_com_cost_chooses_the_com_tolerance_and_counts_its_cost() {
    let dir = tempfile::tempdir().expect("tempdir");
    let path = dir.path().join("com-cost.json");
    std::fs::write(
        &path,
        r#"{"default": {"model": {"reciprocal": {"a": 0, "b": 1}},
                        "min_sigma": {"fraction_of_r_max": 0.002}, "max_sigma": {"fraction_of_r_max": 0.2}},
            "com": {"model": {"reciprocal": {"a": 0.5, "b": 2}},
                    "min_sigma": {"fraction_of_r_max": 0.007}, "max_sigma": {"fraction_of_r_max": 0.7}}}"#,
    )
    .expect("write");
    let cost = ["--cost", path.to_str().expect("utf-8")];
    let (out, printed) = optimise(dir.path(), "with-com", "l-bracket", "0.8", &cost);
    let file = json(&out);
    assert_eq!(file["version"], 3);
    let com = &file["com"];
    let value = |v: &Value, key: &str| v[key].as_f64().unwrap_or_else(|| panic!("{key}: {v}"));
    let (lo, hi, sigma) = (
        value(com, "min_sigma"),
        value(com, "max_sigma"),
        value(com, "sigma"),
    );
    assert!(lo <= sigma && sigma <= hi, "{com}");
    assert_eq!(value(&file, "com_sigma"), sigma);
    // The cost model's own arithmetic, and the COM's cost in the part's.
    assert!(
        (value(com, "cost") - (0.5 + 2.0 / sigma)).abs() < 1e-9,
        "{com}"
    );
    let vertices: f64 = file["vertices"]
        .as_array()
        .expect("vertices")
        .iter()
        .map(|v| value(v, "cost"))
        .sum();
    let found = value(&file["cost"], "found");
    assert!(
        (found - vertices - value(com, "cost")).abs() < 1e-9 * found,
        "{found}"
    );
    assert!(printed.contains("COM"), "{printed}");
    // A target of 0: every tolerance at its loosest, the COM's too.
    let (free, _) = optimise(dir.path(), "free", "l-bracket", "0", &cost);
    let free = json(&free);
    assert_eq!(
        value(&free["com"], "sigma"),
        value(&free["com"], "max_sigma")
    );
    // Without a COM entry there is no COM row, and the COM keeps the part's tolerance.
    let (plain, _) = optimise(dir.path(), "plain", "l-bracket", "0.8", &[]);
    let plain = json(&plain);
    assert_eq!(plain["com"], Value::Null);
    assert_eq!(value(&plain, "com_sigma"), value(com, "base_sigma"));
}

#[test]
fn an_unreachable_target_is_reported_with_the_best_reachable_q() {
    let dir = tempfile::tempdir().expect("tempdir");
    // The thin bar's best grasp is far from Q = 1 by its 95% lower bound on 200 perturbations.
    let (out, printed) = optimise(dir.path(), "u", "thin-bar", "1", &["--by-bound"]);
    let file = json(&out);
    assert_eq!(file["reachable"], false);
    assert_eq!(file["certified"], false);
    assert!(
        printed.contains("target unreachable: the best Q found is"),
        "{printed}"
    );
}

/// allocation.json without what depends on where and how fast it ran.
fn reproducible(out: &Path) -> Value {
    let mut file = json(out);
    for key in ["elapsed_ms", "evaluations", "workers"] {
        file.as_object_mut().expect("object").remove(key);
    }
    file
}

#[test]
fn through_workers_the_allocation_is_the_in_process_one() {
    let dir = tempfile::tempdir().expect("tempdir");
    let workers = [
        WorkerProcess::start(&["--threads", "1"]),
        WorkerProcess::start(&["--threads", "1"]),
    ];
    let list = format!("{},{}", workers[0].address, workers[1].address);
    for (name, objective) in [
        ("target", ["--target", "0.8"]),
        ("failure", ["--failure-cost", "30"]),
    ] {
        let (local, _) = optimise_for(
            dir.path(),
            &format!("{name}-local"),
            "l-bracket",
            &objective,
            &["-q"],
        );
        // Shards of 64 rows: each estimate of the search cut in four, over both workers.
        let (remote, printed) = optimise_for(
            dir.path(),
            &format!("{name}-remote"),
            "l-bracket",
            &objective,
            &["-q", "--workers", &list, "--shard-size", "64"],
        );
        assert_eq!(reproducible(&remote), reproducible(&local), "{name}");
        assert_eq!(json(&remote)["workers"], 2, "{name}");
        assert_eq!(json(&local)["workers"], 0, "{name}");
        assert!(printed.contains("certificate"), "{printed}");
        for file in ["allocation.csv", "allocation-path.csv"] {
            assert_eq!(
                read(&remote.join(file)),
                read(&local.join(file)),
                "{name} {file}"
            );
        }
    }
}

#[test]
fn a_worker_stopped_mid_run_delays_the_allocation_but_does_not_change_it() {
    let dir = tempfile::tempdir().expect("tempdir");
    let objective = ["--target", "0.8"];
    // Ten times the small run's perturbations: long enough on a fast machine that the worker
    // is stopped mid-run (the first check below says so if not).
    let sizes = ("2000", "10000");
    let local = dir.path().join("local");
    let args = sized_run("l-bracket", &objective, sizes, &local, &["-q"]);
    let output = grasp(
        &args.iter().map(String::as_str).collect::<Vec<_>>(),
        dir.path(),
    );
    assert!(output.status.success(), "{args:?}: {}", stderr(&output));
    let steady = WorkerProcess::start(&["--threads", "1"]);
    let paused = WorkerProcess::start(&["--threads", "1"]);
    let list = format!("{},{}", steady.address, paused.address);
    let out = dir.path().join("remote");
    let extra = [
        "-q",
        "--workers",
        &list,
        "--shard-size",
        "64",
        "--shard-deadline",
        "2",
    ];
    let child = std::process::Command::new(grasp_tests::binary("grasp"))
        .args(sized_run("l-bracket", &objective, sizes, &out, &extra))
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("grasp runs");
    // Stopped for three shard deadlines: its shards are retried on the other worker.
    std::thread::sleep(std::time::Duration::from_millis(300));
    paused.signal("STOP");
    let mut child = child;
    assert!(
        child.try_wait().expect("wait works").is_none(),
        "the run ended before the worker was stopped; make it longer"
    );
    std::thread::sleep(std::time::Duration::from_secs(6));
    paused.signal("CONT");
    let output = child.wait_with_output().expect("grasp finishes");
    assert!(output.status.success(), "{}", stderr(&output));
    assert_eq!(reproducible(&out), reproducible(&local));
}

#[test]
fn bad_requests_and_cost_files_are_refused_naming_the_problem() {
    let dir = tempfile::tempdir().expect("tempdir");
    let rectangle = example_part("rectangle");
    let rectangle = rectangle.to_str().expect("utf-8");
    let out = dir.path().join("never");
    let out = out.to_str().expect("utf-8");
    let cost = |name: &str, text: &str| {
        let path = dir.path().join(name);
        std::fs::write(&path, text).expect("write");
        path.to_string_lossy().into_owned()
    };
    let entry = r#""model": {"reciprocal": {"a": 0, "b": 1}}, "min_sigma": {"absolute": 0.1}, "max_sigma": {"absolute": 1}"#;
    let cases: Vec<(Vec<String>, &str)> = vec![
        (vec![], "--target"),
        (
            vec!["--target".into(), "0.5".into(), "--backup".into()],
            "--backup copies straggling shards between workers",
        ),
        (
            vec![
                "--target".into(),
                "0.5".into(),
                "--workers".into(),
                "127.0.0.1:1".into(),
                "--shard-size".into(),
                "0".into(),
            ],
            "shard",
        ),
        (
            vec![
                "--target".into(),
                "0.5".into(),
                "--failure-cost".into(),
                "3".into(),
            ],
            "cannot be used with",
        ),
        (
            vec!["--failure-cost".into(), "-1".into()],
            "invalid failure cost = -1",
        ),
        (
            vec!["--failure-cost".into(), "NaN".into()],
            "invalid failure cost = NaN",
        ),
        (
            vec![
                "--failure-cost".into(),
                "3".into(),
                "--volume".into(),
                "0".into(),
            ],
            "--volume",
        ),
        (
            vec![
                "--target".into(),
                "0.5".into(),
                "--volume".into(),
                "10".into(),
            ],
            "--failure-cost",
        ),
        (vec!["--target".into(), "1.5".into()], "invalid target"),
        (vec!["--target".into(), "NaN".into()], "invalid target"),
        (
            vec![
                "--target".into(),
                "0.5".into(),
                "--grasp".into(),
                "first".into(),
            ],
            "neither a grasp id",
        ),
        (
            vec![
                "--target".into(),
                "0.5".into(),
                "--grasp".into(),
                "100000".into(),
            ],
            "grasp 100000 does not exist",
        ),
        (
            vec![
                "--target".into(),
                "0.5".into(),
                "--rungs".into(),
                "0".into(),
            ],
            "invalid rungs",
        ),
        (
            vec![
                "--target".into(),
                "0.5".into(),
                "--check-perturbations".into(),
                "18446744073709551615".into(),
            ],
            "at most 100000 per estimate",
        ),
        (
            vec![
                "--target".into(),
                "0.5".into(),
                "--vertex-sigma".into(),
                "0".into(),
            ],
            "vertex tolerance is zero",
        ),
        (
            vec!["--target".into(), "0.5".into(), "-n".into(), "0".into()],
            "perturbations",
        ),
        (
            vec![
                "--target".into(),
                "0.5".into(),
                "--cost".into(),
                "/nonexistent/cost.json".into(),
            ],
            "/nonexistent/cost.json",
        ),
        (
            vec![
                "--target".into(),
                "0.5".into(),
                "--cost".into(),
                cost(
                    "unknown.json",
                    &format!(r#"{{"default": {{{entry}}}, "volume": 3}}"#),
                ),
            ],
            "volume",
        ),
        (
            vec![
                "--target".into(),
                "0.5".into(),
                "--cost".into(),
                cost(
                    "missing.json",
                    r#"{"default": {"model": {"reciprocal": {"a": 0, "b": 1}}, "min_sigma": {"absolute": 0.1}}}"#,
                ),
            ],
            "max_sigma",
        ),
        (
            vec![
                "--target".into(),
                "0.5".into(),
                "--cost".into(),
                cost(
                    "negative.json",
                    r#"{"default": {"model": {"reciprocal": {"a": 0, "b": -1}}, "min_sigma": {"absolute": 0.1}, "max_sigma": {"absolute": 1}}}"#,
                ),
            ],
            "cost coefficient b = -1",
        ),
        (
            vec![
                "--target".into(),
                "0.5".into(),
                "--cost".into(),
                cost(
                    "range.json",
                    r#"{"default": {"model": {"reciprocal": {"a": 0, "b": 1}}, "min_sigma": {"absolute": 2}, "max_sigma": {"absolute": 1}}}"#,
                ),
            ],
            "tolerance range",
        ),
        (
            vec![
                "--target".into(),
                "0.5".into(),
                "--cost".into(),
                cost(
                    "vertex.json",
                    &format!(
                        r#"{{"default": {{{entry}}}, "vertices": [{{"vertex": 9, {entry}}}]}}"#
                    ),
                ),
            ],
            "vertex 9 is not a vertex of the part",
        ),
        (
            vec![
                "--target".into(),
                "0.5".into(),
                "--cost".into(),
                cost(
                    "com-range.json",
                    &format!(
                        r#"{{"default": {{{entry}}}, "com": {{"model": {{"reciprocal": {{"a": 0, "b": 1}}}}, "min_sigma": {{"absolute": 0}}, "max_sigma": {{"absolute": 1}}}}}}"#
                    ),
                ),
            ],
            "com: the tolerance range [0, 1]",
        ),
        (
            vec![
                "--target".into(),
                "0.5".into(),
                "--com".into(),
                "centroid".into(),
                "--cost".into(),
                cost(
                    "com-centroid.json",
                    &format!(r#"{{"default": {{{entry}}}, "com": {{{entry}}}}}"#),
                ),
            ],
            "com: the costs choose the COM's tolerance",
        ),
    ];
    for (flags, needle) in cases {
        let mut args = vec!["tolerance", "optimise", rectangle, "--out", out];
        args.extend(flags.iter().map(String::as_str));
        expect_refused(&args, dir.path(), needle);
        assert!(!Path::new(out).exists(), "{flags:?} wrote results");
    }
}
