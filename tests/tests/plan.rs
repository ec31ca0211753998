//! `grasp plan` end to end: the result file against its schema, the whisker diagram, the
//! success matrix, reproducibility across runs and thread counts, adaptive runs, and every
//! bad-input path.

use std::fs;
use std::path::Path;

use grasp_tests::{
    example_part, expect_plan_refused, grasp, schema_validator, stderr, stdout, without_run,
};
use serde_json::Value;

fn plan(part: &Path, out: &Path, extra: &[&str]) -> Value {
    let mut args = vec![
        "plan",
        part.to_str().expect("utf-8"),
        "--out",
        out.to_str().expect("utf-8"),
    ];
    args.extend_from_slice(extra);
    let output = grasp(&args, out.parent().expect("parent"));
    assert!(output.status.success(), "{}", stderr(&output));
    let text = fs::read_to_string(out.join("result.json")).expect("result.json written");
    serde_json::from_str(&text).expect("result.json is JSON")
}

#[test]
fn result_matches_its_schema_and_the_summary() {
    let dir = tempfile::tempdir().expect("tempdir");
    let out = dir.path().join("l");
    let part = example_part("l-bracket");
    let output = grasp(
        &[
            "plan",
            part.to_str().expect("utf-8"),
            "--out",
            out.to_str().expect("utf-8"),
        ],
        dir.path(),
    );
    assert!(output.status.success(), "{}", stderr(&output));
    let summary = stdout(&output);
    for key in ["best grasp", "Q*", "95% lower bound", "eta_hat", "time"] {
        assert!(summary.contains(key), "{key} missing:\n{summary}");
    }
    let result: Value =
        serde_json::from_str(&fs::read_to_string(out.join("result.json")).expect("read"))
            .expect("JSON");
    let validator = schema_validator("result.schema.json");
    let errors: Vec<String> = validator
        .iter_errors(&result)
        .map(|e| format!("{} at {}", e, e.instance_path()))
        .collect();
    assert!(errors.is_empty(), "{errors:#?}");
    // Paper defaults and internal consistency.
    let params = &result["parameters"];
    assert_eq!(params["perturbations"], 100);
    assert_eq!(params["rho"], 1.5);
    assert_eq!(params["mu"], 0.7);
    assert_eq!(params["angles_deg"].as_array().map(Vec::len), Some(5));
    let grasps = result["grasps"].as_array().expect("grasps");
    let best = result["best"]["id"].as_u64().expect("best") as usize;
    let q_star = result["q_star"].as_f64().expect("q*");
    assert!(grasps.iter().all(|g| g["q"].as_f64() <= Some(q_star)));
    assert_eq!(grasps[best]["q"].as_f64(), Some(q_star));
    for g in grasps {
        let successes = g["successes"].as_u64().expect("successes");
        let by_mode: u64 = g["successes_by_mode"]
            .as_object()
            .expect("modes")
            .values()
            .filter_map(Value::as_u64)
            .sum();
        let failures: u64 = g["failures"]
            .as_object()
            .expect("failures")
            .values()
            .filter_map(Value::as_u64)
            .sum();
        assert_eq!(by_mode, successes);
        assert_eq!(successes + failures, g["trials"].as_u64().expect("trials"));
        assert!(g["q_lower95"].as_f64() <= g["q"].as_f64());
    }
    let svg = fs::read_to_string(out.join("whisker.svg")).expect("whisker.svg");
    assert!(svg.contains(&format!("g* #{best}")));
}

#[test]
fn same_seed_same_numbers_on_any_thread_count() {
    let dir = tempfile::tempdir().expect("tempdir");
    let part = example_part("flange-plate");
    let one = plan(&part, &dir.path().join("a"), &["--threads", "1"]);
    let two = plan(&part, &dir.path().join("b"), &["--threads", "2"]);
    let again = plan(&part, &dir.path().join("c"), &["--threads", "3"]);
    assert_eq!(without_run(one.clone()), without_run(two));
    assert_eq!(without_run(one.clone()), without_run(again));
    let other_seed = plan(&part, &dir.path().join("d"), &["--seed", "2"]);
    assert_ne!(
        without_run(one)["grasps"],
        without_run(other_seed)["grasps"]
    );
}

#[test]
fn success_matrix_agrees_with_the_counts() {
    let dir = tempfile::tempdir().expect("tempdir");
    let matrix_path = dir.path().join("m.bin");
    let result = plan(
        &example_part("hat-channel"),
        &dir.path().join("h"),
        &["-n", "37", "--matrix", matrix_path.to_str().expect("utf-8")],
    );
    let bytes = fs::read(&matrix_path).expect("matrix written");
    assert_eq!(&bytes[..8], b"GRASPMX1");
    let rows = u64::from_le_bytes(bytes[8..16].try_into().expect("8 bytes"));
    let grasps = u64::from_le_bytes(bytes[16..24].try_into().expect("8 bytes")) as usize;
    assert_eq!(rows, 37);
    let entries = result["grasps"].as_array().expect("grasps");
    assert_eq!(grasps, entries.len());
    let row_bytes = grasps.div_ceil(8);
    assert_eq!(bytes.len(), 24 + row_bytes * rows as usize);
    for (g, entry) in entries.iter().enumerate() {
        let column: u64 = (0..rows as usize)
            .map(|r| u64::from(bytes[24 + r * row_bytes + g / 8] >> (g % 8) & 1))
            .sum();
        assert_eq!(Some(column), entry["successes"].as_u64(), "grasp {g}");
    }
}

#[test]
fn adaptive_runs_record_eliminations() {
    let dir = tempfile::tempdir().expect("tempdir");
    let result = plan(
        &example_part("clevis-bracket"),
        &dir.path().join("c"),
        &["--schedule", "10,90", "-R", "0.8"],
    );
    let grasps = result["grasps"].as_array().expect("grasps");
    let eliminated = grasps
        .iter()
        .filter(|g| g["eliminated_after_round"] == 1)
        .count();
    let g = grasps.len();
    assert_eq!(eliminated, (0.8 * g as f64).floor() as usize);
    assert!(result["eta_hat"].as_f64().expect("eta_hat") < 0.3);
    assert_eq!(result["rounds"].as_array().map(Vec::len), Some(2));
    let best = result["best"]["id"].as_u64().expect("best") as usize;
    assert!(grasps[best]["eliminated_after_round"].is_null());
}

#[test]
fn default_output_folder_is_named_after_the_part() {
    let dir = tempfile::tempdir().expect("tempdir");
    let part = example_part("rectangle");
    let output = grasp(&["plan", part.to_str().expect("utf-8"), "-q"], dir.path());
    assert!(output.status.success(), "{}", stderr(&output));
    assert!(stdout(&output).is_empty());
    assert!(dir.path().join("grasp-out/rectangle/result.json").exists());
    assert!(dir.path().join("grasp-out/rectangle/whisker.svg").exists());
}

#[test]
fn bad_parameters_are_refused_with_status_2() {
    expect_plan_refused(&["--mu", "-0.5"], "invalid mu = -0.5");
    expect_plan_refused(&["-R", "1"], "invalid elimination = 1");
    expect_plan_refused(&["-R", "-0.1"], "invalid elimination = -0.1");
    expect_plan_refused(&["--angle-list", ""], "invalid value");
    expect_plan_refused(&["--angles", "0"], "at least one approach angle");
    // Refused before the grid is made: no allocation of a trillion angles.
    expect_plan_refused(
        &["--angles", "1000000000000"],
        "invalid angles = 1000000000000: at most 1000 approach angles",
    );
    expect_plan_refused(
        &["--angles", "3", "--angle-list", "0"],
        "cannot be used with",
    );
    expect_plan_refused(&["--jaw-width", "0"], "invalid jaw-width = 0");
    expect_plan_refused(&["--jaw-width-abs", "-1"], "invalid jaw-width-abs = -1");
    expect_plan_refused(&["-n", "0"], "at least one perturbation");
    expect_plan_refused(&["--schedule", "10,0"], "at least one perturbation");
    expect_plan_refused(
        &["-n", "50", "--schedule", "10,20"],
        "invalid perturbations = 50 with schedule 10,20: N must equal the sum of the schedule",
    );
    expect_plan_refused(&["--length-margin", "-1"], "invalid length-margin = -1");
    expect_plan_refused(&["--angle-margin", "90"], "invalid angle-margin = 90");
    expect_plan_refused(&["--max-attempts", "0"], "invalid max-attempts = 0");
    expect_plan_refused(&["--rho", "0"], "invalid rho = 0");
}

#[test]
fn invalid_part_is_refused_with_status_2() {
    let dir = tempfile::tempdir().expect("tempdir");
    let part = dir.path().join("bad.json");
    fs::write(
        &part,
        r#"{"name": "bow", "vertices": [[0,0],[1,1],[1,0],[0,1]]}"#,
    )
    .expect("write");
    let output = grasp(&["plan", part.to_str().expect("utf-8")], dir.path());
    assert_eq!(output.status.code(), Some(2));
    assert!(stderr(&output).contains("edges 0 and 2 intersect"));
    assert!(!dir.path().join("grasp-out").exists());
}

#[test]
fn the_defects_found_under_hostile_input_stay_fixed() {
    // Flags that are checked even where they would not be used.
    expect_plan_refused(&["--shard-size", "0"], "invalid shard-size = 0");
    expect_plan_refused(&["--shard-attempts", "0"], "invalid shard-attempts = 0");
    expect_plan_refused(&["--shard-deadline", "0"], "invalid shard-deadline = 0");
    // -n must equal the schedule's sum, whatever it is.
    expect_plan_refused(
        &["-n", "100", "--schedule", "50,40"],
        "invalid perturbations = 100 with schedule 50,40",
    );
    // Bounded: draws per perturbation and threads.
    expect_plan_refused(
        &["--max-attempts", "4294967295"],
        "invalid max-attempts = 4294967295",
    );
    expect_plan_refused(&["--threads", "10000"], "invalid threads = 10000");
    // A huge number is printed compactly.
    expect_plan_refused(&["--mu", "1e308"], "invalid mu = 1e308");
    // A tolerance error is told once; an absolute sigma above R_max is refused.
    let dir = tempfile::tempdir().expect("tempdir");
    let part = example_part("rectangle");
    let output = grasp(
        &[
            "plan",
            part.to_str().expect("utf-8"),
            "--vertex-sigma",
            "-1",
        ],
        dir.path(),
    );
    assert_eq!(output.status.code(), Some(2));
    assert_eq!(
        stderr(&output).matches("must be a finite number").count(),
        1
    );
    expect_plan_refused(
        &["--vertex-sigma-abs", "1e300"],
        "larger than the limit of R_max",
    );
}

#[test]
fn outputs_are_checked_before_any_work_and_written_all_or_nothing() {
    let dir = tempfile::tempdir().expect("tempdir");
    let part = example_part("rectangle");
    let part_arg = part.to_str().expect("utf-8");
    let out = dir.path().join("out");
    let out_arg = out.to_str().expect("utf-8");
    let folder = dir.path().join("a-folder");
    fs::create_dir(&folder).expect("mkdir");
    let a_file = dir.path().join("a-file");
    fs::write(&a_file, "x").expect("write");
    let long = dir.path().join("y".repeat(300));
    for (args, needle) in [
        (
            vec![
                "--out",
                out_arg,
                "--matrix",
                folder.to_str().expect("utf-8"),
            ],
            "it is a folder",
        ),
        (
            vec![
                "--out",
                out_arg,
                "--matrix",
                a_file.join("m.bin").to_str().expect("utf-8"),
            ],
            "is not a folder",
        ),
        (
            vec!["--out", a_file.to_str().expect("utf-8")],
            "is not a folder",
        ),
        (
            vec!["--out", long.to_str().expect("utf-8")],
            "longer than 255 bytes",
        ),
    ] {
        let mut full = vec!["plan", part_arg];
        full.extend_from_slice(&args);
        let output = grasp(&full, dir.path());
        assert_eq!(
            output.status.code(),
            Some(2),
            "{args:?}: {}",
            stderr(&output)
        );
        assert!(
            stderr(&output).contains(needle),
            "{needle:?}: {}",
            stderr(&output)
        );
        assert!(!out.exists(), "{args:?} wrote results");
    }
    // An unwritable folder (not for root, who may write anywhere).
    let locked = dir.path().join("locked");
    fs::create_dir(&locked).expect("mkdir");
    let mut permissions = fs::metadata(&locked).expect("meta").permissions();
    std::os::unix::fs::PermissionsExt::set_mode(&mut permissions, 0o555);
    fs::set_permissions(&locked, permissions).expect("chmod");
    if fs::write(locked.join("probe"), "x").is_err() {
        let target = locked.join("out");
        let output = grasp(
            &["plan", part_arg, "--out", target.to_str().expect("utf-8")],
            dir.path(),
        );
        assert_eq!(output.status.code(), Some(2), "{}", stderr(&output));
        assert!(stderr(&output).contains("cannot write into"));
    }
    // A part whose name is too long for a folder gets a shortened one.
    let named = dir.path().join("named.json");
    fs::write(
        &named,
        format!(
            r#"{{"name": "{}", "vertices": [[0,0],[40,0],[40,30],[0,30]]}}"#,
            "n".repeat(300)
        ),
    )
    .expect("write");
    let output = grasp(&["plan", named.to_str().expect("utf-8"), "-q"], dir.path());
    assert!(output.status.success(), "{}", stderr(&output));
    assert!(
        dir.path()
            .join("grasp-out")
            .join("n".repeat(100))
            .join("result.json")
            .exists()
    );
}

#[test]
fn a_best_grasp_of_q_zero_draws_without_nan() {
    let dir = tempfile::tempdir().expect("tempdir");
    let part = example_part("rectangle");
    let out = dir.path().join("out");
    let output = grasp(
        &[
            "plan",
            part.to_str().expect("utf-8"),
            "--mu",
            "0",
            "-n",
            "10",
            "--out",
            out.to_str().expect("utf-8"),
        ],
        dir.path(),
    );
    assert!(output.status.success(), "{}", stderr(&output));
    let svg = fs::read_to_string(out.join("whisker.svg")).expect("svg");
    assert!(!svg.contains("NaN"), "NaN in the whisker diagram");
}

#[test]
fn bad_gripper_values_are_refused_with_status_2_naming_them() {
    expect_plan_refused(&["--stroke", "0"], "invalid stroke = 0");
    expect_plan_refused(&["--stroke-abs", "-3"], "invalid stroke-abs = -3");
    expect_plan_refused(&["--stroke", "NaN"], "invalid stroke = NaN");
    expect_plan_refused(&["--jaw-width", "0"], "invalid jaw-width = 0");
    expect_plan_refused(&["--mu", "-0.1"], "invalid mu = -0.1");
    expect_plan_refused(&["--jaw-depth", "0"], "invalid jaw-depth = 0");
    expect_plan_refused(
        &["--approach-gap-abs", "-1"],
        "invalid approach-gap-abs = -1",
    );
    expect_plan_refused(&["--closing-force", "0"], "invalid closing-force = 0");
    expect_plan_refused(
        &["--stroke", "2", "--stroke-abs", "5"],
        "cannot be used with",
    );
    let dir = tempfile::tempdir().expect("tempdir");
    let file = |name: &str, text: &str| {
        let path = dir.path().join(name);
        fs::write(&path, text).expect("write");
        path.to_str().expect("utf-8").to_owned()
    };
    let negative = file("negative.json", r#"{"mu": -1}"#);
    expect_plan_refused(&["--gripper", &negative], "invalid mu = -1");
    let unknown = file("unknown.json", r#"{"strok": {"absolute": 1}}"#);
    expect_plan_refused(&["--gripper", &unknown], "unknown field `strok`");
    let not_json = file("text.json", "stroke = 3");
    expect_plan_refused(&["--gripper", &not_json], "is not a gripper file");
    expect_plan_refused(&["--gripper", "/nonexistent/gripper.json"], "cannot open");
    // A part file's gripper is checked with the part.
    let part = file(
        "part.json",
        r#"{"name": "p", "vertices": [[0,0],[40,0],[40,20],[0,20]], "gripper": {"stroke": {"fraction_of_r_max": -2}}}"#,
    );
    let output = grasp(&["plan", &part], dir.path());
    assert_eq!(output.status.code(), Some(2));
    assert!(
        stderr(&output).contains("invalid gripper: invalid stroke = -2"),
        "{}",
        stderr(&output)
    );
}

/// The gripper comes from the flags, then a gripper file, then the part file, then the
/// defaults, field by field; result.json records it as given and in part units.
#[test]
fn the_gripper_is_recorded_and_flags_override_the_file_which_overrides_the_part() {
    let dir = tempfile::tempdir().expect("tempdir");
    let mut spec: Value =
        serde_json::from_str(&fs::read_to_string(example_part("l-bracket")).expect("read"))
            .expect("JSON");
    spec["gripper"] = serde_json::json!({
        "stroke": {"absolute": 30.0},
        "mu": 0.5,
        "closing_force": 2.0,
    });
    let part = dir.path().join("gripped.json");
    fs::write(&part, spec.to_string()).expect("write");
    let gripper = dir.path().join("gripper.json");
    fs::write(&gripper, r#"{"mu": 0.6, "jaw_depth": {"absolute": 4.0}}"#).expect("write");
    let gripper = gripper.to_str().expect("utf-8");

    let from_part = plan(&part, &dir.path().join("a"), &["-n", "20"]);
    let recorded = &from_part["parameters"]["gripper"];
    assert_eq!(recorded["stroke"], serde_json::json!({"absolute": 30.0}));
    assert_eq!(
        (
            recorded["mu"].as_f64(),
            from_part["parameters"]["mu"].as_f64()
        ),
        (Some(0.5), Some(0.5))
    );
    assert_eq!(from_part["parameters"]["jaws"]["stroke"], 30.0);
    assert_eq!(from_part["parameters"]["jaws"]["closing_force"], 2.0);
    assert_eq!(
        recorded["jaw_depth"],
        serde_json::json!({"fraction_of_r_max": 0.25})
    );

    let with_file = plan(
        &part,
        &dir.path().join("b"),
        &["-n", "20", "--gripper", gripper],
    );
    let recorded = &with_file["parameters"]["gripper"];
    assert_eq!(recorded["mu"], 0.6, "the file over the part");
    assert_eq!(recorded["jaw_depth"], serde_json::json!({"absolute": 4.0}));
    assert_eq!(
        recorded["stroke"],
        serde_json::json!({"absolute": 30.0}),
        "the part's, kept"
    );

    let with_flags = plan(
        &part,
        &dir.path().join("c"),
        &[
            "-n",
            "20",
            "--gripper",
            gripper,
            "--mu",
            "0.7",
            "--stroke",
            "2",
        ],
    );
    let recorded = &with_flags["parameters"]["gripper"];
    assert_eq!(recorded["mu"], 0.7, "the flags over the file");
    assert_eq!(
        recorded["stroke"],
        serde_json::json!({"fraction_of_r_max": 2.0})
    );
    // The plain l-bracket at the same gripper: the same numbers (the part's gripper entered
    // only through its fields).
    let plain = plan(
        &example_part("l-bracket"),
        &dir.path().join("d"),
        &[
            "-n",
            "20",
            "--mu",
            "0.7",
            "--jaw-depth-abs",
            "4",
            "--closing-force",
            "2",
        ],
    );
    assert_eq!(plain["grasps"], with_flags["grasps"]);
    // A shorter stroke fails more pushes as long_push (docs/model.md, "The gripper").
    let long_pushes = |result: &Value| -> u64 {
        result["grasps"]
            .as_array()
            .expect("grasps")
            .iter()
            .map(|g| g["failures"]["long_push"].as_u64().unwrap_or(0))
            .sum()
    };
    let short = plan(
        &example_part("l-bracket"),
        &dir.path().join("e"),
        &["-n", "20", "--stroke", "0.3"],
    );
    assert!(
        long_pushes(&short) > long_pushes(&plain),
        "{} against {}",
        long_pushes(&short),
        long_pushes(&plain)
    );
}
