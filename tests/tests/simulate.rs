//! `grasp simulate` end to end: the file and pictures it writes, the model beside the physics
//! with `--from-plan`, the same answer on any thread count, and every bad-input path (exit 2,
//! nothing written).

use std::fs;
use std::path::Path;

use grasp_tests::{example_part, grasp, schema_validator, stderr, stdout, without_run};
use serde_json::Value;

fn simulate(part: &Path, out: &Path, extra: &[&str]) -> Value {
    let mut args = vec![
        "simulate",
        part.to_str().expect("utf-8"),
        "--out",
        out.to_str().expect("utf-8"),
    ];
    args.extend_from_slice(extra);
    let output = grasp(&args, out.parent().expect("parent"));
    assert!(output.status.success(), "{}", stderr(&output));
    let text = fs::read_to_string(out.join("simulation.json")).expect("simulation.json written");
    serde_json::from_str(&text).expect("simulation.json is JSON")
}

#[test]
fn every_grasp_gets_a_rate_an_interval_and_its_failure_phases() {
    let dir = tempfile::tempdir().expect("tempdir");
    let out = dir.path().join("all");
    let file = simulate(&example_part("rectangle"), &out, &["--all", "-n", "4"]);
    assert_eq!(file["format"], "grasp-simulation");
    let errors: Vec<String> = schema_validator("simulation.schema.json")
        .iter_errors(&file)
        .map(|e| format!("{} at {}", e, e.instance_path()))
        .collect();
    assert!(errors.is_empty(), "{errors:#?}");
    let grasps = file["grasps"].as_array().expect("grasps");
    assert_eq!(grasps.len(), 30);
    for g in grasps {
        let (successes, trials) = (
            g["successes"].as_u64().unwrap(),
            g["trials"].as_u64().unwrap(),
        );
        assert_eq!(trials, 4);
        let failed: u64 = g["failures"]
            .as_object()
            .unwrap()
            .values()
            .map(|v| v.as_u64().unwrap())
            .sum();
        assert_eq!(successes + failed, trials, "{g}");
        let (lo, hi) = (
            g["interval95"][0].as_f64().unwrap(),
            g["interval95"][1].as_f64().unwrap(),
        );
        let rate = g["rate"].as_f64().unwrap();
        assert!(lo <= rate && rate <= hi, "{g}");
        assert!(g["model"].is_null());
    }
    // A rectangle has grasps that hold, and grasps that do not.
    assert!(grasps.iter().any(|g| g["nominal_failure"].is_null()));
    assert!(grasps.iter().any(|g| !g["nominal_failure"].is_null()));
    // Many grasps: no motion pictures.
    assert!(!out.join("motion.svg").exists());
}

#[test]
fn one_grasp_draws_its_motion_still_and_animated() {
    let dir = tempfile::tempdir().expect("tempdir");
    let out = dir.path().join("one");
    let file = simulate(
        &example_part("l-bracket"),
        &out,
        &["--grasp", "7", "-n", "2"],
    );
    assert_eq!(file["grasps"].as_array().unwrap().len(), 1);
    let still = fs::read_to_string(out.join("motion.svg")).expect("motion.svg");
    assert!(still.contains("<polyline"), "the COM path is drawn");
    let animated = fs::read_to_string(out.join("motion-animated.svg")).expect("animated");
    assert!(animated.contains(r#"<animate attributeName="points""#));
}

#[test]
fn the_answer_does_not_depend_on_the_thread_count() {
    let dir = tempfile::tempdir().expect("tempdir");
    let part = example_part("u-channel");
    let grasps = ["--grasp", "0,5,10,15,20,25", "-n", "6"];
    let one = simulate(
        &part,
        &dir.path().join("t1"),
        &[&grasps[..], &["--threads", "1"]].concat(),
    );
    let two = simulate(
        &part,
        &dir.path().join("t2"),
        &[&grasps[..], &["--threads", "2"]].concat(),
    );
    assert_eq!(without_run(one), without_run(two));
}

#[test]
fn from_a_plan_the_model_q_stands_beside_the_physics() {
    let dir = tempfile::tempdir().expect("tempdir");
    let part = example_part("l-bracket");
    let plan_out = dir.path().join("plan");
    let output = grasp(
        &[
            "plan",
            part.to_str().unwrap(),
            "-n",
            "30",
            "--seed",
            "9",
            "--out",
            plan_out.to_str().unwrap(),
            "-q",
        ],
        dir.path(),
    );
    assert!(output.status.success(), "{}", stderr(&output));
    let plan: Value =
        serde_json::from_str(&fs::read_to_string(plan_out.join("result.json")).unwrap()).unwrap();
    let out = dir.path().join("sim");
    let plan_file = plan_out.join("result.json");
    let file = simulate(
        &part,
        &out,
        &[
            "--from-plan",
            plan_file.to_str().unwrap(),
            "--grasp",
            "3,7",
            "-n",
            "3",
        ],
    );
    assert_eq!(file["parameters"]["seed"], 9, "the plan's seed is used");
    let errors: Vec<String> = schema_validator("simulation.schema.json")
        .iter_errors(&file)
        .map(|e| format!("{} at {}", e, e.instance_path()))
        .collect();
    assert!(errors.is_empty(), "with the model's answers: {errors:#?}");
    for g in file["grasps"].as_array().unwrap() {
        let id = g["id"].as_u64().unwrap() as usize;
        assert_eq!(g["model"]["q"], plan["grasps"][id]["q"]);
        assert_eq!(g["contact"], plan["grasps"][id]["contact"]);
    }
    // The plan's parameters may not be overridden.
    let output = grasp(
        &[
            "simulate",
            part.to_str().unwrap(),
            "--from-plan",
            plan_file.to_str().unwrap(),
            "--mu",
            "0.3",
        ],
        dir.path(),
    );
    assert_eq!(output.status.code(), Some(2), "{}", stderr(&output));
}

#[test]
fn bad_input_is_refused_with_exit_2_and_nothing_written() {
    let dir = tempfile::tempdir().expect("tempdir");
    let part = example_part("l-bracket");
    let other = example_part("rectangle");
    let plan_out = dir.path().join("plan");
    let output = grasp(
        &[
            "plan",
            other.to_str().unwrap(),
            "-n",
            "5",
            "--out",
            plan_out.to_str().unwrap(),
            "-q",
        ],
        dir.path(),
    );
    assert!(output.status.success(), "{}", stderr(&output));
    let foreign_plan = plan_out.join("result.json");
    let config = dir.path().join("sim.json");
    fs::write(&config, r#"{"time_step": 0.005, "warp_speed": 9}"#).unwrap();
    let bad_config = config.to_str().unwrap();
    let moved = dir.path().join("moved.json");
    fs::write(&moved, r#"{"max_push_travel": 7}"#).unwrap();
    let moved = moved.to_str().unwrap();
    let cases: Vec<(Vec<&str>, &str)> = vec![
        (vec!["--all", "--sim-config", moved], "--stroke"),
        (vec!["--all", "--stroke", "500"], "invalid stroke = 500"),
        (vec!["--all", "--stroke-abs", "0"], "invalid stroke-abs = 0"),
        (
            vec![
                "--from-plan",
                foreign_plan.to_str().unwrap(),
                "--stroke",
                "3",
            ],
            "cannot be used with",
        ),
        (vec!["--grasp", "999"], "invalid grasp = 999"),
        (vec!["--all", "-n", "0"], "invalid perturbations = 0"),
        (vec!["--all", "--time-step", "NaN"], "sim-time-step"),
        (vec!["--all", "--time-step", "1"], "sim-time-step"),
        (
            vec!["--all", "--sim-config", bad_config],
            "not a simulation configuration",
        ),
        (
            vec!["--from-plan", foreign_plan.to_str().unwrap()],
            "was planned for part",
        ),
        (vec!["-n", "3"], "required"),
    ];
    for (extra, expected) in cases {
        let out = dir.path().join("never");
        let mut args = vec![
            "simulate",
            part.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ];
        args.extend(extra.iter().copied());
        let output = grasp(&args, dir.path());
        assert_eq!(
            output.status.code(),
            Some(2),
            "{extra:?}: {}",
            stderr(&output)
        );
        assert!(
            stderr(&output).contains(expected),
            "{extra:?}: {}",
            stderr(&output)
        );
        assert!(!out.exists(), "{extra:?} wrote {}", out.display());
        assert!(stdout(&output).is_empty() || !stdout(&output).contains("wrote"));
    }
}

/// The gripper's numbers reach the simulator, the same in-process and through a worker (they
/// travel as the v2 parameters): a stroke shorter than a push needs to settle fails every push
/// as `push_unsettled`.
#[test]
fn the_gripper_reaches_the_simulator_in_process_and_through_a_worker() {
    let dir = tempfile::tempdir().expect("tempdir");
    let part = example_part("rectangle");
    let grasps = ["--grasp", "0,3,6,9", "-n", "3"];
    let default = simulate(&part, &dir.path().join("default"), &grasps);
    let short_flags = [&grasps[..], &["--stroke", "0.05", "--closing-force", "3"]].concat();
    let short = simulate(&part, &dir.path().join("short"), &short_flags);
    let successes = |file: &Value| -> u64 {
        file["grasps"]
            .as_array()
            .expect("grasps")
            .iter()
            .map(|g| g["successes"].as_u64().expect("count"))
            .sum()
    };
    assert!(successes(&default) > 0, "{default}");
    assert_eq!(successes(&short), 0, "{short}");
    for grasp in short["grasps"].as_array().expect("grasps") {
        let failures = grasp["failures"].as_object().expect("failures");
        let other: u64 = failures
            .iter()
            .filter(|(phase, _)| !matches!(phase.as_str(), "push_unsettled" | "no_contact"))
            .map(|(_, n)| n.as_u64().expect("count"))
            .sum();
        assert_eq!(other, 0, "{grasp}");
    }
    let parameters = &short["parameters"];
    assert_eq!(
        parameters["gripper"]["stroke"],
        serde_json::json!({"fraction_of_r_max": 0.05})
    );
    assert_eq!(parameters["jaws"]["closing_force"], 3.0);
    let worker = grasp_tests::WorkerProcess::start(&[]);
    let remote_flags = [&short_flags[..], &["--workers", &worker.address]].concat();
    let remote = simulate(&part, &dir.path().join("remote"), &remote_flags);
    assert_eq!(without_run(remote), without_run(short));
    let validator = schema_validator("simulation.schema.json");
    assert!(
        validator.is_valid(&default),
        "the schema takes the new parameters"
    );
}

/// `grasp plan --judge physics` with `extra`, its result.json.
fn plan_by_physics(part: &Path, out: &Path, extra: &[&str]) -> Value {
    let mut args = vec![
        "plan",
        part.to_str().expect("utf-8"),
        "--judge",
        "physics",
        "--out",
        out.to_str().expect("utf-8"),
    ];
    args.extend_from_slice(extra);
    let output = grasp(&args, out.parent().expect("parent"));
    assert!(output.status.success(), "{}", stderr(&output));
    let printed = stdout(&output);
    assert!(printed.contains("physics g*"), "{printed}");
    assert!(printed.contains("model errors"), "{printed}");
    let text = fs::read_to_string(out.join("result.json")).expect("result.json written");
    serde_json::from_str(&text).expect("result.json is JSON")
}

#[test]
fn a_physics_plan_is_the_same_on_any_threads_and_through_workers() {
    let dir = tempfile::tempdir().expect("tempdir");
    let part = example_part("l-bracket");
    let flags = [
        "--max-perturbations",
        "24",
        "--rho",
        "0.4",
        "--batch",
        "6",
        "--strategy",
        "race",
    ];
    let here = plan_by_physics(
        &part,
        &dir.path().join("one"),
        &[&flags[..], &["--threads", "1"]].concat(),
    );
    let errors: Vec<String> = schema_validator("result.schema.json")
        .iter_errors(&here)
        .map(|e| format!("{} at {}", e, e.instance_path()))
        .collect();
    assert!(errors.is_empty(), "{errors:#?}");
    let physics = &here["physics"];
    let grasps = physics["grasps"].as_array().expect("grasps");
    assert_eq!(
        grasps.len(),
        here["grasps"].as_array().expect("grasps").len()
    );
    // Q and P side by side, and every grasp with Q above P's upper bound flagged and counted.
    let mut flagged = 0;
    for (model, simulated) in here["grasps"].as_array().unwrap().iter().zip(grasps) {
        let q = model["q"].as_f64().unwrap();
        let upper = simulated["p_interval95"][1].as_f64().unwrap();
        let error = simulated["model_error"].as_bool().unwrap();
        assert_eq!(
            error,
            simulated["trials"].as_u64().unwrap() > 0 && q > upper,
            "{simulated}"
        );
        flagged += usize::from(error);
        assert!(simulated["trials"].as_u64().unwrap() <= 24);
    }
    assert_eq!(physics["model_errors"].as_u64(), Some(flagged as u64));
    let best = physics["best"]["id"].as_u64().expect("physics g*") as usize;
    assert_eq!(physics["race"]["leader"].as_u64(), Some(best as u64));
    assert_eq!(physics["model_best"]["id"], here["best"]["id"]);
    // The rounds hold every simulation the race ran.
    let simulated: u64 = physics["rounds"]
        .as_array()
        .unwrap()
        .iter()
        .map(|r| r["perturbations"].as_u64().unwrap() * r["active_grasps"].as_u64().unwrap())
        .sum();
    assert_eq!(physics["simulations"].as_u64(), Some(simulated));
    let svg = fs::read_to_string(dir.path().join("one/whisker.svg")).expect("whisker");
    assert!(
        svg.contains(&format!("physics g* #{best}")),
        "the whisker labels both choices"
    );

    let two = plan_by_physics(
        &part,
        &dir.path().join("two"),
        &[&flags[..], &["--threads", "2"]].concat(),
    );
    let without_time = |mut file: Value| {
        file["physics"]
            .as_object_mut()
            .expect("physics")
            .remove("simulation_ms");
        without_run(file)
    };
    assert_eq!(without_time(two), without_time(here.clone()));
    let (a, b) = (
        grasp_tests::WorkerProcess::start(&[]),
        grasp_tests::WorkerProcess::start(&[]),
    );
    let workers = format!("{},{}", a.address, b.address);
    let remote = plan_by_physics(
        &part,
        &dir.path().join("workers"),
        &[&flags[..], &["--workers", &workers, "--shard-size", "5"]].concat(),
    );
    assert_eq!(without_time(remote), without_time(here));
}

#[test]
fn a_physics_plan_refuses_what_it_cannot_do() {
    let dir = tempfile::tempdir().expect("tempdir");
    let part = example_part("rectangle");
    let part = part.to_str().expect("utf-8");
    let refused = |args: &[&str], needle: &str| {
        let out = dir.path().join("out");
        let full = [&["plan", part, "--out", out.to_str().unwrap()][..], args].concat();
        grasp_tests::expect_refused(&full, dir.path(), needle);
        assert!(!out.join("result.json").exists(), "{args:?} wrote a result");
    };
    refused(&["--sim-config", "x.json"], "--judge physics");
    refused(&["--time-step", "0.001"], "--judge physics");
    refused(&["--judge", "physics", "--time-step", "-1"], "time-step");
    refused(&["--judge", "oracle"], "--judge");
    refused(
        &["--judge", "physics", "--coordinator", "http://127.0.0.1:1"],
        "--coordinator",
    );
    refused(
        &[
            "--judge",
            "physics",
            "--workers",
            "127.0.0.1:1",
            "--mode",
            "async",
            "--first",
            "1",
        ],
        "--mode sync or backup",
    );
    refused(&["--judge", "physics", "--stroke", "0"], "stroke");
    // 30 candidates x 1,000,000 perturbations: refused before the model's plan runs.
    refused(
        &["--judge", "physics", "-n", "1000000"],
        "at most 20,000,000 simulations",
    );
}
