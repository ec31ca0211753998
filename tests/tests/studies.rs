//! `grasp tolerance` and `grasp study ...` as a user runs them, on reduced grids: their files,
//! their numbers' invariants, determinism (also through a worker), and their bad-input errors.

use std::path::Path;

use grasp_tests::{WorkerProcess, example_part, grasp, stderr, stdout};

fn part(name: &str) -> String {
    example_part(name).to_string_lossy().into_owned()
}

fn read(path: &Path) -> String {
    std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// CSV rows as fields, header dropped.
fn rows(text: &str) -> Vec<Vec<String>> {
    text.lines()
        .skip(1)
        .map(|l| l.split(',').map(str::to_owned).collect())
        .collect()
}

#[test]
fn tolerance_bounds_bracket_the_threshold_and_near_edge_matters_more_on_a_thin_bar() {
    let dir = tempfile::tempdir().expect("tempdir");
    let bound = |name: &str| {
        let out = dir.path().join(name);
        let output = grasp(
            &[
                "tolerance",
                &part("thin-bar"),
                "--threshold",
                "0.8",
                "-n",
                "200",
                "--rho",
                "4",
                "--out",
                out.to_str().expect("utf-8"),
            ],
            dir.path(),
        );
        assert!(output.status.success(), "{}", stderr(&output));
        out
    };
    let out = bound("tol");
    let report: serde_json::Value =
        serde_json::from_str(&read(&out.join("tolerance.json"))).expect("JSON");
    let bounds = report["bounds"].as_array().expect("bounds");
    assert_eq!(bounds.len(), 2, "centroid COM: near-edge and other only");
    for bound in bounds {
        let q = bound["quality"]["q"].as_f64().expect("q");
        match bound["kind"].as_str() {
            Some("crossing") => {
                assert!(q >= 0.8, "{bound}");
                let failing = bound["failing_quality"]["q"].as_f64().expect("failing q");
                assert!(failing < 0.8, "{bound}");
                assert!(bound["failing_scale"].as_f64() > bound["scale"].as_f64());
            }
            Some("at_max_scale") => assert!(q >= 0.8),
            other => panic!("unexpected bound kind {other:?}: {bound}"),
        }
    }
    assert_eq!(
        report["near_edge_vertices"].as_array().map(Vec::len),
        Some(2)
    );
    // The sweep: Q at scale 0 of either group is the same (both then have the other group at
    // its base), and the CSV has both columns for every scale.
    let sweep = rows(&read(&out.join("sweep.csv")));
    assert_eq!(sweep.len(), 17);
    assert_eq!(sweep[0][0].parse::<f64>().ok(), Some(0.0));
    for name in ["tolerance.svg", "sweep.svg"] {
        assert!(read(&out.join(name)).starts_with("<?xml"), "{name}");
    }
    // Deterministic for a seed.
    let again = bound("again");
    assert_eq!(
        read(&out.join("tolerance.json")),
        read(&again.join("tolerance.json"))
    );
}

#[test]
fn tolerance_refuses_bad_requests_with_status_2() {
    let dir = tempfile::tempdir().expect("tempdir");
    for (flags, needle) in [
        (vec!["--threshold", "0"], "invalid threshold"),
        (vec!["--threshold", "1.5"], "invalid threshold"),
        (vec!["--grasp", "100000"], "grasp 100000 does not exist"),
        (vec!["-n", "0"], "perturbations"),
        (vec!["--sweep-steps", "0"], "invalid sweep"),
    ] {
        let out = dir.path().join("never");
        let mut args = vec!["tolerance", "--out", out.to_str().expect("utf-8")];
        let rectangle = part("rectangle");
        args.push(&rectangle);
        args.extend_from_slice(&flags);
        let output = grasp(&args, dir.path());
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
        assert!(!out.exists(), "{flags:?} wrote results");
    }
}

#[test]
fn the_sensitivity_study_runs_a_small_grid_deterministically_in_process_and_on_a_worker() {
    let dir = tempfile::tempdir().expect("tempdir");
    let parts = format!("{},{}", part("l-bracket"), part("rectangle"));
    let run = |name: &str, extra: &[&str]| {
        let out = dir.path().join(name);
        let mut args = vec![
            "study",
            "sensitivity",
            "--parts",
            &parts,
            "--dc",
            "0,0.06",
            "--rho",
            "1.5,3",
            "--angles",
            "5",
            "-n",
            "30",
            "--out",
            out.to_str().expect("utf-8"),
        ];
        args.extend_from_slice(extra);
        let output = grasp(&args, dir.path());
        assert!(output.status.success(), "{}", stderr(&output));
        out
    };
    let local = run("local", &[]);
    let worker = WorkerProcess::start(&[]);
    let remote = run("remote", &["--workers", &worker.address]);
    let without_runtime = |out: &Path| -> Vec<Vec<String>> {
        rows(&read(&out.join("sensitivity.csv")))
            .into_iter()
            .map(|mut r| {
                r.pop();
                r
            })
            .collect()
    };
    let table = without_runtime(&local);
    assert_eq!(table.len(), 2 * 2 * 2);
    assert_eq!(table, without_runtime(&remote));
    for row in &table {
        let q: f64 = row[5].parse().expect("q_star");
        assert!((0.0..=1.0).contains(&q), "{row:?}");
    }
    // More contact points on the same filtered part never means fewer grasps.
    let grasps = |dc: &str, rho: &str| -> usize {
        table
            .iter()
            .find(|r| r[0] == "l-bracket" && r[1] == dc && r[2] == rho)
            .map(|r| r[4].parse().expect("grasps"))
            .expect("row")
    };
    assert!(grasps("0", "3") >= grasps("0", "1.5"));
    assert!(read(&local.join("table1.md")).contains("| l-bracket |"));
}

#[test]
fn the_convergence_nominal_and_adaptive_studies_run_small() {
    let dir = tempfile::tempdir().expect("tempdir");
    let parts = format!("{},{}", part("l-bracket"), part("t-bracket"));
    let out = dir.path().join("convergence");
    let output = grasp(
        &[
            "study",
            "convergence",
            "--parts",
            &parts,
            "-n",
            "60",
            "--window",
            "10",
            "--out",
            out.to_str().expect("utf-8"),
        ],
        dir.path(),
    );
    assert!(output.status.success(), "{}", stderr(&output));
    let prefixes = rows(&read(&out.join("convergence.csv")));
    assert_eq!(prefixes.len(), 2 * 60);
    // Q* after n perturbations is a count over n.
    for row in &prefixes {
        let n: f64 = row[1].parse().expect("n");
        let q: f64 = row[2].parse().expect("q");
        assert!(((q * n).round() - q * n).abs() < 1e-3, "{row:?}");
    }
    assert!(read(&out.join("summary.md")).contains("| t-bracket |"));

    let out = dir.path().join("nominal");
    let output = grasp(
        &[
            "study",
            "nominal",
            "--parts",
            &parts,
            "--dc",
            "0",
            "--rho",
            "1.5,3",
            "--angles",
            "5",
            "-n",
            "40",
            "--out",
            out.to_str().expect("utf-8"),
        ],
        dir.path(),
    );
    assert!(output.status.success(), "{}", stderr(&output));
    assert!(stdout(&output).contains("nominal successes among the best"));
    for row in rows(&read(&out.join("nominal.csv"))) {
        let successful: usize = row[6].parse().expect("successful");
        let among_best: usize = row[7].parse().expect("among best");
        assert!(among_best <= successful, "{row:?}");
    }

    let out = dir.path().join("adaptive");
    let output = grasp(
        &[
            "study",
            "adaptive",
            "--parts",
            &parts,
            "--sets",
            "2",
            "-n",
            "20",
            "--elimination",
            "0,0.5,0.9",
            "--out",
            out.to_str().expect("utf-8"),
        ],
        dir.path(),
    );
    assert!(output.status.success(), "{}", stderr(&output));
    let cells = rows(&read(&out.join("adaptive.csv")));
    assert_eq!(cells.len(), 19 * 3);
    for cell in &cells {
        let value = |i: usize| -> f64 { cell[i].parse().expect("number") };
        // The worst case is no better than the expectation; R = 0 loses nothing.
        assert!(value(4) <= value(3) + 1e-12, "{cell:?}");
        assert!(value(2) > 0.0 && value(2) <= 1.0 + 1e-12, "{cell:?}");
        if cell[1] == "0" {
            assert_eq!((value(2), value(3), value(4)), (1.0, 1.0, 1.0), "{cell:?}");
        }
    }
    // More elimination at the same M_1 never costs more evaluations.
    let eta = |m1: &str, r: &str| -> f64 {
        cells
            .iter()
            .find(|c| c[0] == m1 && c[1] == r)
            .map(|c| c[2].parse().expect("eta"))
            .expect("cell")
    };
    assert!(eta("5", "0.9") <= eta("5", "0.5"));
    for name in ["pareto.svg", "map.svg", "summary.md"] {
        assert!(out.join(name).exists(), "{name}");
    }
}

#[test]
fn the_cloud_study_runs_small() {
    let dir = tempfile::tempdir().expect("tempdir");
    let out = dir.path().join("cloud");
    let output = grasp(
        &[
            "study",
            "cloud",
            "--part",
            &part("rectangle"),
            "--nodes",
            "4,8",
            "--time-scale",
            "0.0005",
            "--out",
            out.to_str().expect("utf-8"),
        ],
        dir.path(),
    );
    assert!(output.status.success(), "{}", stderr(&output));
    let table = rows(&read(&out.join("bench.csv")));
    assert_eq!(table.len(), 2 * 3);
    assert!(
        table
            .iter()
            .all(|r| r[0] == "emulated" && r.last().map(String::as_str) == Some("true"))
    );
}

#[test]
fn the_fidelity_study_counts_every_pair_once_and_is_deterministic() {
    let dir = tempfile::tempdir().expect("tempdir");
    let parts = format!("{},{}", part("rectangle"), part("l-bracket"));
    let run = |name: &str, threads: &str| {
        let out = dir.path().join(name);
        let output = grasp(
            &[
                "study",
                "fidelity",
                "--parts",
                &parts,
                "-n",
                "8",
                "--sim-perturbations",
                "3",
                "--top",
                "2",
                "--sample",
                "2",
                "--threads",
                threads,
                "--out",
                out.to_str().expect("utf-8"),
                "-q",
            ],
            dir.path(),
        );
        assert!(output.status.success(), "{}", stderr(&output));
        assert!(stdout(&output).contains("Spearman"), "{}", stdout(&output));
        out
    };
    let (one, two) = (run("one", "1"), run("two", "2"));
    for file in [
        "fidelity.csv",
        "broken-bounds.csv",
        "conservative.csv",
        "q-against-physics.csv",
        "fidelity.md",
    ] {
        assert_eq!(read(&one.join(file)), read(&two.join(file)), "{file}");
    }
    let table = rows(&read(&one.join("fidelity.csv")));
    assert_eq!(table.len(), 2);
    // rectangle: 30 candidates on the nominal part; 4 grasps x 3 perturbations toleranced.
    let number = |r: &[String], i: usize| r[i].parse::<u64>().expect("count");
    let rectangle = &table[0];
    assert_eq!(rectangle[0], "rectangle");
    assert_eq!(number(rectangle, 1), 30);
    assert_eq!((2..=5).map(|i| number(rectangle, i)).sum::<u64>(), 30);
    assert_eq!(number(rectangle, 7), 12);
    assert_eq!((8..=11).map(|i| number(rectangle, i)).sum::<u64>(), 12);
    // Every pair the physics holds and the model does not is listed in conservative.csv.
    let conservative = rows(&read(&one.join("conservative.csv"))).len() as u64;
    let physics_only: u64 = table.iter().map(|r| number(r, 4) + number(r, 10)).sum();
    assert_eq!(conservative, physics_only);
    // Every broken bound listed is counted as model-only.
    let broken = rows(&read(&one.join("broken-bounds.csv"))).len() as u64;
    let model_only: u64 = table.iter().map(|r| number(r, 3) + number(r, 9)).sum();
    assert_eq!(broken, model_only);
    // The summary states the nominal broken share and the grasps clearly below their Q, out
    // of the grasps in q-against-physics.csv.
    let nominal_broken: u64 = table.iter().map(|r| number(r, 3)).sum();
    let nominal_proved: u64 = table.iter().map(|r| number(r, 2) + number(r, 3)).sum();
    let toleranced_broken: u64 = table.iter().map(|r| number(r, 9)).sum();
    let toleranced_proved: u64 = table.iter().map(|r| number(r, 8) + number(r, 9)).sum();
    let summary = read(&one.join("fidelity.md"));
    let share = format!(
        "Model successes that physics fails: nominal {nominal_broken} of {nominal_proved} ("
    );
    assert!(summary.contains(&share), "{summary}");
    let share = format!("toleranced pairs {toleranced_broken} of {toleranced_proved} (");
    assert!(summary.contains(&share), "{summary}");
    let rated = rows(&read(&one.join("q-against-physics.csv"))).len();
    assert!(
        summary.contains(" below Q: ") && summary.contains(&format!(" of {rated}.")),
        "{summary}"
    );
}

/// The margins are what keep the thin bar's nominal bound: without them the model proves
/// pushes at the friction cone's exact edge that the physics does not settle (docs/results.md).
#[test]
fn the_fidelity_study_applies_the_margins_it_is_given() {
    let dir = tempfile::tempdir().expect("tempdir");
    let thin_bar = part("thin-bar");
    let nominal = |name: &str, margins: &[&str]| {
        let out = dir.path().join(name);
        let mut args = vec![
            "study",
            "fidelity",
            "--parts",
            &thin_bar,
            "-n",
            "2",
            "--sim-perturbations",
            "1",
            "--top",
            "1",
            "--sample",
            "0",
            "--out",
            out.to_str().expect("utf-8"),
            "-q",
        ];
        args.extend_from_slice(margins);
        let output = grasp(&args, dir.path());
        assert!(output.status.success(), "{}", stderr(&output));
        let table = rows(&read(&out.join("fidelity.csv")));
        let count = |i: usize| table[0][i].parse::<u64>().expect("count");
        (count(2), count(3))
    };
    let (both, broken) = nominal("default", &[]);
    assert_eq!(broken, 0, "the default margins keep the nominal bound");
    let (both_bare, broken_bare) =
        nominal("bare", &["--length-margin", "0", "--angle-margin", "0"]);
    assert!(
        both_bare > both,
        "no margins prove more: {both_bare} vs {both}"
    );
    assert!(broken_bare > 0, "and break the bound");
}

/// The bandit study on two small parts: a row per strategy, setting, part and seed, each pick
/// judged against the cached reference, the summary's verdicts, and a second run that reuses
/// the cache and writes the same files.
#[test]
fn the_bandit_study_judges_every_pick_against_a_cached_reference() {
    let dir = tempfile::tempdir().expect("tempdir");
    let out = dir.path().join("bandits");
    let parts = format!("{},{}", part("rectangle"), part("l-bracket"));
    let run = || {
        let output = grasp(
            &[
                "study",
                "bandits",
                "--parts",
                &parts,
                "--seeds",
                "2",
                "--reference",
                "400",
                "--uniform",
                "20,100",
                "--max-perturbations",
                "2000",
                "--budgets",
                "0.5,1",
                "--out",
                out.to_str().expect("utf-8"),
                "-q",
            ],
            dir.path(),
        );
        assert!(output.status.success(), "{}", stderr(&output));
        (
            read(&out.join("bandits.csv")),
            read(&out.join("summary.md")),
            read(&out.join("reference.json")),
        )
    };
    let (csv, summary, cache) = run();
    let table = rows(&csv);
    // 2 parts x 2 seeds x (2 uniform N + elimination + race + 2 budgets x 2 baselines).
    assert_eq!(table.len(), 2 * 2 * 8, "{csv}");
    for row in &table {
        let (q, best, wrong) = (&row[7], &row[8], &row[9]);
        let (q, best): (f64, f64) = (q.parse().expect("q"), best.parse().expect("best"));
        assert_eq!(wrong == "true", q < best - 0.02, "{row:?}");
        assert!(q <= best);
        if row[2] == "race" {
            assert!(row[10] == "true" || row[10] == "false", "{row:?}");
            // What a certified race proved; nothing for one that spent its budget.
            let proved = ["best", "within-epsilon"].contains(&row[11].as_str());
            assert_eq!(proved, row[10] == "true", "{row:?}");
        }
        // A fixed budget is spent, never exceeded (halving's floors spend a little less).
        if row[2] == "thompson" || row[2] == "halving" {
            let grasps = if row[0] == "rectangle" { 30.0 } else { 55.0 };
            let budget: f64 = row[3].trim_end_matches('x').parse().expect("budget");
            let evaluations: f64 = row[4].parse().expect("evaluations");
            let allowed = budget * grasps * 100.0;
            assert!(evaluations <= allowed + 5.0 * 20.0, "{row:?}");
            assert!(evaluations >= 0.9 * allowed, "{row:?}");
        }
    }
    for needle in [
        "| race |",
        "| elimination |",
        "| uniform N=100 |",
        "| thompson 1x |",
        "| halving 0.5x |",
        "stopped certified",
        "At the budget nearest the race's median cost",
        "| part | grasps | race wrong | certified | certified best |",
        "| rectangle | 30 |",
        "| l-bracket | 55 |",
        "Over all parts: wrong in",
    ] {
        assert!(summary.contains(needle), "{needle} missing:\n{summary}");
    }
    assert!(out.join("bandits.svg").exists());
    assert!(cache.contains("\"reference\": 400"), "{cache}");
    // Again: the reference comes from the cache, and every file is the same.
    assert_eq!(run(), (csv, summary, cache));
}

#[test]
fn studies_refuse_bad_input_with_status_2() {
    let dir = tempfile::tempdir().expect("tempdir");
    let rectangle = part("rectangle");
    for args in [
        vec!["study", "nonsense"],
        vec![
            "study",
            "sensitivity",
            "--parts",
            &rectangle,
            "--angles",
            "0",
        ],
        vec!["study", "sensitivity", "--parts", &rectangle, "--rho", "-1"],
        vec!["study", "sensitivity", "--parts", "no-such-part.json"],
        vec!["study", "adaptive", "--parts", &rectangle, "--sets", "0"],
        vec![
            "study",
            "adaptive",
            "--parts",
            &rectangle,
            "--elimination",
            "1.5",
        ],
        vec![
            "study",
            "convergence",
            "--parts",
            &rectangle,
            "--change",
            "0",
        ],
        vec!["study", "cloud", "--nodes", "0"],
        vec![
            "study",
            "bandits",
            "--parts",
            &rectangle,
            "--epsilon",
            "-0.1",
        ],
        vec!["study", "bandits", "--parts", &rectangle, "--seeds", "0"],
        vec![
            "study",
            "bandits",
            "--parts",
            &rectangle,
            "--uniform",
            "0,10",
        ],
        vec![
            "study",
            "bandits",
            "--parts",
            &rectangle,
            "--elimination",
            "1",
        ],
        vec!["study", "bandits", "--parts", &rectangle, "--budgets", "0"],
        vec!["study", "bandits", "--parts", &rectangle, "--top", "0"],
        vec![
            "study",
            "fidelity",
            "--parts",
            &rectangle,
            "-n",
            "5",
            "--sim-perturbations",
            "6",
        ],
        vec![
            "study", "fidelity", "--parts", &rectangle, "--top", "0", "--sample", "0",
        ],
        vec![
            "study",
            "fidelity",
            "--parts",
            &rectangle,
            "--length-margin",
            "-0.1",
        ],
    ] {
        let output = grasp(&args, dir.path());
        assert_eq!(
            output.status.code(),
            Some(2),
            "{args:?}: {}",
            stderr(&output)
        );
        assert!(!stderr(&output).trim().is_empty(), "{args:?}: no message");
    }
    assert!(
        !dir.path().join("grasp-out").exists(),
        "a refused study wrote results"
    );
}
