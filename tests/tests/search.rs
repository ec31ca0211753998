//! `grasp plan --strategy`: the race end to end (its certificate and rulings in result.json,
//! against the schema; the same result on any thread count and through workers in sync and
//! backup mode for any shard size), and every flag that belongs to another strategy refused.

use std::fs;
use std::path::Path;

use grasp_tests::{
    WorkerProcess, example_part, expect_plan_refused, grasp, reproducible_result, schema_validator,
    stderr,
};
use serde_json::Value;

/// A race quick enough for a debug build: a loose epsilon, a small budget.
const RACE: [&str; 8] = [
    "--strategy",
    "race",
    "--epsilon",
    "0.1",
    "--batch",
    "25",
    "--max-perturbations",
    "1500",
];

fn plan(part: &Path, out: &Path, extra: &[&str]) -> Value {
    let mut args = vec![
        "plan",
        part.to_str().expect("utf-8"),
        "--out",
        out.to_str().expect("utf-8"),
        "-q",
    ];
    args.extend_from_slice(extra);
    let output = grasp(&args, out.parent().expect("parent"));
    assert!(output.status.success(), "{}", stderr(&output));
    serde_json::from_str(&fs::read_to_string(out.join("result.json")).expect("written"))
        .expect("JSON")
}

#[test]
fn a_race_records_its_certificate_and_why_each_grasp_left() {
    let dir = tempfile::tempdir().expect("tempdir");
    let part = example_part("l-bracket");
    let result = plan(&part, &dir.path().join("race"), &RACE);
    let validator = schema_validator("result.schema.json");
    let errors: Vec<String> = validator
        .iter_errors(&result)
        .map(|e| format!("{e} at {}", e.instance_path()))
        .collect();
    assert!(errors.is_empty(), "{errors:#?}");
    let search = &result["search"];
    assert_eq!(search["strategy"], "race");
    let race = &search["race"];
    assert_eq!(race["epsilon"], 0.1);
    assert_eq!(race["max_perturbations"], 1500);
    assert_eq!(race["leader"], result["best"]["id"]);
    let rows = race["perturbations"].as_u64().expect("rows");
    assert_eq!(rows % 25, 0);
    assert_eq!(result["perturbation_counts"]["used"].as_u64(), Some(rows));
    assert_eq!(race["evaluations"], result["eta"]);
    let grasps = result["grasps"].as_array().expect("grasps");
    let mut left = 0;
    for g in grasps {
        let trials = g["trials"].as_u64().expect("trials");
        match g["ruled_out"].as_object() {
            Some(out) => {
                left += 1;
                let round = out["round"].as_u64().expect("round");
                assert_eq!(g["eliminated_after_round"].as_u64(), Some(round));
                assert_eq!(trials, round * 25);
                assert!(out["margin_lower_bound"].as_f64() > Some(0.0));
                // Ruled out by a leader that had more successes on the same perturbations.
                let by = &grasps[out["by"].as_u64().expect("by") as usize];
                assert!(by["trials"].as_u64() >= Some(trials));
            }
            None => assert_eq!(trials, rows),
        }
    }
    assert!(left > 0, "no grasp was ruled out");
    let every_grasp_every_row = rows * grasps.len() as u64;
    assert!(race["evaluations"].as_u64() < Some(every_grasp_every_row));
    // A plan without --strategy says so too.
    let uniform = plan(&part, &dir.path().join("uniform"), &["-n", "20"]);
    assert_eq!(
        uniform["search"],
        serde_json::json!({ "strategy": "uniform" })
    );
    assert!(grasps.iter().all(|g| g.get("ruled_out").is_some()));
}

#[test]
fn a_race_is_the_same_on_any_thread_count_and_through_workers_in_sync_and_backup() {
    let dir = tempfile::tempdir().expect("tempdir");
    let part = example_part("z-bracket");
    let local = dir.path().join("local");
    plan(&part, &local, &RACE);
    let expected = reproducible_result(&local);
    let one = dir.path().join("one-thread");
    let mut args = RACE.to_vec();
    args.extend_from_slice(&["--threads", "1"]);
    plan(&part, &one, &args);
    assert_eq!(reproducible_result(&one), expected);
    let workers: Vec<WorkerProcess> = (0..2)
        .map(|_| WorkerProcess::start(&["--threads", "1"]))
        .collect();
    let list = format!("{},{}", workers[0].address, workers[1].address);
    for (shard_size, mode) in [("7", "sync"), ("25", "backup")] {
        let out = dir.path().join(format!("workers-{shard_size}-{mode}"));
        let mut args = RACE.to_vec();
        args.extend_from_slice(&[
            "--workers",
            &list,
            "--shard-size",
            shard_size,
            "--mode",
            mode,
        ]);
        plan(&part, &out, &args);
        assert_eq!(reproducible_result(&out), expected, "{shard_size} {mode}");
    }
}

#[test]
fn flags_of_another_strategy_and_settings_out_of_range_are_refused() {
    let race = ["--strategy", "race"];
    let with_race = |extra: &[&'static str]| -> Vec<&'static str> {
        let mut args = race.to_vec();
        args.extend_from_slice(extra);
        args
    };
    expect_plan_refused(&with_race(&["-n", "100"]), "invalid perturbations = 100");
    expect_plan_refused(
        &with_race(&["--schedule", "10,10"]),
        "invalid schedule = 10,10",
    );
    expect_plan_refused(&with_race(&["-R", "0.5"]), "invalid elimination = 0.5");
    expect_plan_refused(&with_race(&["--epsilon", "0"]), "invalid epsilon = 0");
    expect_plan_refused(&with_race(&["--epsilon", "1"]), "invalid epsilon = 1");
    expect_plan_refused(&with_race(&["--delta", "1.5"]), "invalid delta = 1.5");
    expect_plan_refused(&with_race(&["--batch", "1"]), "invalid batch = 1");
    expect_plan_refused(
        &with_race(&["--batch", "50", "--max-perturbations", "40"]),
        "at least one round",
    );
    expect_plan_refused(&["--epsilon", "0.1"], "goes with --strategy race");
    expect_plan_refused(&["--max-perturbations", "100"], "goes with --strategy race");
    expect_plan_refused(
        &["--strategy", "uniform", "-R", "0.5"],
        "use --strategy elimination",
    );
    expect_plan_refused(&["--strategy", "elimination"], "needs -R above 0");
    expect_plan_refused(
        &["--strategy", "bandit"],
        "one of uniform, elimination, race",
    );
    expect_plan_refused(
        &with_race(&[
            "--workers",
            "127.0.0.1:1",
            "--mode",
            "async",
            "--first",
            "2",
        ]),
        "--strategy race",
    );
}
