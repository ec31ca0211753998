//! `grasp inspect` end to end: every example part, the JSON summary, and every bad-input path
//! (exit status 2, a message naming the problem, nothing written).

use std::fs;
use std::path::Path;

use grasp_tests::{example_part, example_parts, grasp, stderr, stdout};
use serde_json::Value;

fn inspect_json(part: &Path, out: &Path, extra: &[&str]) -> Value {
    let mut args = vec![
        "inspect",
        part.to_str().expect("utf-8 path"),
        "--out",
        out.to_str().expect("utf-8 path"),
        "--json",
    ];
    args.extend_from_slice(extra);
    let output = grasp(&args, out.parent().expect("parent"));
    assert!(
        output.status.success(),
        "{}: {}",
        part.display(),
        stderr(&output)
    );
    serde_json::from_str(&stdout(&output)).expect("summary is JSON")
}

#[test]
fn every_example_part_inspects_and_draws() {
    let dir = tempfile::tempdir().expect("tempdir");
    let parts = example_parts();
    assert!(parts.len() >= 16, "bundled examples: {}", parts.len());
    let mut brackets = 0;
    for part in &parts {
        let name = part
            .file_stem()
            .expect("name")
            .to_string_lossy()
            .into_owned();
        let out = dir.path().join(&name);
        let summary = inspect_json(part, &out, &[]);
        let vertices = summary["vertices"].as_u64().expect("vertices");
        assert!((3..=40).contains(&vertices), "{name}: {vertices} vertices");
        if vertices >= 6 {
            brackets += 1;
        }
        let points = summary["contact_points"].as_u64().expect("points");
        assert_eq!(summary["candidates"].as_u64(), Some(points * 5), "{name}");
        assert_eq!(summary["perturbations"]["drawn"].as_u64(), Some(100));
        assert_eq!(
            summary["perturbations"]["valid"].as_u64(),
            Some(100),
            "{name}: default tolerances keep every example valid"
        );
        let d_max = summary["d_max"].as_f64().expect("d_max");
        let jaw = summary["jaw_width"].as_f64().expect("jaw");
        assert!((jaw - 0.25 * d_max).abs() < 1e-9);
        let svg = fs::read_to_string(out.join("part.svg")).expect("part.svg written");
        assert!(svg.starts_with("<?xml") && svg.trim_end().ends_with("</svg>"));
        // 100 grey perturbations plus the nominal part.
        assert_eq!(svg.matches("<polygon").count(), 101, "{name}");
    }
    assert!(brackets >= 12, "industrial examples: {brackets}");
}

#[test]
fn text_summary_and_default_output_folder() {
    let dir = tempfile::tempdir().expect("tempdir");
    let part = example_part("l-bracket");
    let output = grasp(&["inspect", part.to_str().expect("utf-8")], dir.path());
    assert!(output.status.success(), "{}", stderr(&output));
    let text = stdout(&output);
    for key in [
        "R_max",
        "D_max",
        "candidates",
        "jaw",
        "tolerance",
        "filtered S_C",
    ] {
        assert!(text.contains(key), "missing {key} in\n{text}");
    }
    assert!(dir.path().join("grasp-out/l-bracket/part.svg").exists());
}

#[test]
fn flags_change_the_numbers() {
    let dir = tempfile::tempdir().expect("tempdir");
    let part = example_part("rectangle");
    let summary = inspect_json(
        &part,
        &dir.path().join("a"),
        &[
            "--rho",
            "3",
            "--angle-list",
            "-10,0,10",
            "--jaw-width-abs",
            "12.5",
            "--vertex-sigma-abs",
            "0.3",
            "--com-sigma",
            "0.1",
        ],
    );
    // Rectangle 60 x 30: mean edge 45, round(3 * 60/45) = 4 and round(3 * 30/45) = 2 per edge.
    assert_eq!(summary["contact_points"].as_u64(), Some(12));
    assert_eq!(summary["candidates"].as_u64(), Some(36));
    assert_eq!(summary["jaw_width"].as_f64(), Some(12.5));
    assert_eq!(summary["vertex_sigma"].as_f64(), Some(0.3));
    let r_max = summary["r_max"].as_f64().expect("r_max");
    assert!((summary["com_sigma"].as_f64().expect("sigma") - 0.1 * r_max).abs() < 1e-12);
    // A clockwise file is normalised, and a filter keeps the z-bracket's 8 edges at small d_C.
    let z = inspect_json(
        &example_part("z-bracket"),
        &dir.path().join("z"),
        &["--dc", "0.01"],
    );
    assert_eq!(z["clockwise_input"].as_bool(), Some(true));
    assert_eq!(z["filtered_edges"].as_u64(), Some(8));
}

/// Run `grasp inspect` on a file with these contents; expect exit status 2 with `needle` in the
/// message and nothing written.
fn expect_input_error(contents: &[u8], extra: &[&str], needle: &str) {
    let dir = tempfile::tempdir().expect("tempdir");
    let part = dir.path().join("part.json");
    fs::write(&part, contents).expect("write part");
    let out = dir.path().join("out");
    let mut args = vec![
        "inspect",
        part.to_str().expect("utf-8"),
        "--out",
        out.to_str().expect("utf-8"),
    ];
    args.extend_from_slice(extra);
    let output = grasp(&args, dir.path());
    let message = stderr(&output);
    assert_eq!(output.status.code(), Some(2), "{needle}: {message}");
    assert!(
        message.contains(needle),
        "expected {needle:?} in the message:\n{message}"
    );
    assert!(!message.contains("panicked"), "{message}");
    assert!(!out.exists(), "{needle}: output folder was created");
}

const SQUARE: &str = r#"{"name": "sq", "vertices": [[0,0],[10,0],[10,10],[0,10]]}"#;

#[test]
fn malformed_part_files_are_refused() {
    expect_input_error(b"", &[], "EOF while parsing");
    expect_input_error(b"{\"name\": \"x\", \"vertices\": [[0,0],", &[], "EOF");
    expect_input_error(&[0xde, 0xad, 0xbe, 0xef, 0x00, 0xff], &[], "not UTF-8");
    expect_input_error(b"\x01\x02garbage", &[], "not valid JSON");
    expect_input_error(
        br#"{"name": "x", "vertices": [[0,0],[1e400,0],[0,1]]}"#,
        &[],
        "out of range",
    );
    expect_input_error(
        br#"{"name": "x", "vertices": [[0,0],[1e300,0],[0,1]]}"#,
        &[],
        "vertex 1 has coordinate",
    );
    expect_input_error(
        br#"{"name": "x", "vertices": [[0,0],[1,0]]}"#,
        &[],
        "at least 3 vertices",
    );
    expect_input_error(
        br#"{"name": "x", "vertices": [[0,0],[1,0],[1,1],[1,1]]}"#,
        &[],
        "vertices 2 and 3 are the same point",
    );
    expect_input_error(
        br#"{"name": "x", "vertices": [[0,0],[1,1],[1,0],[0,1]]}"#,
        &[],
        "edges 0 and 2 intersect",
    );
    expect_input_error(
        br#"{"name": "x", "vertices": [[0,0],[1e-200,0],[0,1e-200]]}"#,
        &[],
        "only 1e-200 part units across",
    );
    expect_input_error(
        br#"{"name": "x", "vertices": [[0,0],[1,0],[0,1]], "com": [1e12, 0]}"#,
        &[],
        "centre of mass",
    );
    expect_input_error(
        br#"{"name": "x", "vertices": [[0,0],[1,0],[0,1]], "unknown": 1}"#,
        &[],
        "unknown field",
    );
    expect_input_error(
        br#"{"name": "x", "vertices": [[0,0],[1,0],[0,1]], "tolerance": {"vertex_sigma": {"absolute": -1}, "com_sigma": {"absolute": 1}}}"#,
        &[],
        "vertex_sigma must be a finite number >= 0",
    );
}

#[test]
fn a_million_vertices_is_refused_quickly() {
    let mut text = String::from(r#"{"name": "huge", "vertices": ["#);
    for i in 0..1_000_000u32 {
        if i > 0 {
            text.push(',');
        }
        let a = f64::from(i) * 1e-6 * std::f64::consts::TAU;
        text.push_str(&format!("[{:.6},{:.6}]", 100.0 * a.cos(), 100.0 * a.sin()));
    }
    text.push_str("]}");
    expect_input_error(text.as_bytes(), &[], "more than the limit of 2000");
}

#[test]
fn bad_parameters_are_refused() {
    let square = SQUARE.as_bytes();
    expect_input_error(square, &["--rho", "-1"], "invalid rho = -1");
    expect_input_error(square, &["--rho", "NaN"], "invalid rho");
    expect_input_error(square, &["--dc", "2"], "invalid dc = 2");
    expect_input_error(square, &["--angles", "0"], "at least one approach angle");
    expect_input_error(square, &["--angle-list", "95"], "invalid angles = 95");
    expect_input_error(square, &["--jaw-width", "0"], "invalid jaw-width = 0");
    expect_input_error(
        square,
        &["--jaw-width-abs", "-3"],
        "invalid jaw-width-abs = -3",
    );
    expect_input_error(square, &["--mu", "-0.1"], "invalid mu = -0.1");
    expect_input_error(square, &["--vertex-sigma", "-1"], "vertex_sigma must be");
    expect_input_error(square, &["--com-sigma", "3"], "larger than the limit");
    expect_input_error(square, &["--rho", "abc"], "invalid value 'abc'");
    expect_input_error(
        square,
        &["--jaw-width", "0.2", "--jaw-width-abs", "3"],
        "cannot be used with",
    );
}

#[test]
fn missing_file_and_unwritable_output() {
    let dir = tempfile::tempdir().expect("tempdir");
    let output = grasp(&["inspect", "no-such-part.json"], dir.path());
    assert_eq!(output.status.code(), Some(2));
    assert!(stderr(&output).contains("cannot open no-such-part.json"));
    // The output "folder" is an existing file: bad input, found before any work (status 2),
    // the file untouched.
    let part = dir.path().join("sq.json");
    fs::write(&part, SQUARE).expect("write");
    let blocker = dir.path().join("blocker");
    fs::write(&blocker, "keep me").expect("write");
    let output = grasp(
        &[
            "inspect",
            part.to_str().expect("utf-8"),
            "--out",
            blocker.to_str().expect("utf-8"),
        ],
        dir.path(),
    );
    assert_eq!(output.status.code(), Some(2), "{}", stderr(&output));
    assert!(
        stderr(&output).contains("is not a folder"),
        "{}",
        stderr(&output)
    );
    assert_eq!(fs::read_to_string(&blocker).expect("read"), "keep me");
}

#[test]
fn worker_binary_accepts_its_documented_flags() {
    let output = std::process::Command::new(grasp_tests::binary("grasp-worker"))
        .arg("--help")
        .output()
        .expect("runs");
    assert!(output.status.success());
    assert!(stdout(&output).contains("--listen"));
}

#[test]
fn the_reader_and_the_schema_agree_on_arrays_and_nulls() {
    expect_input_error(
        br#"["l", "mm", null, [[0,0],[1,0],[0,1]]]"#,
        &[],
        "a part file is a JSON object",
    );
    for field in ["com", "tolerance", "description"] {
        let text = format!(r#"{{"name": "n", "vertices": [[0,0],[1,0],[0,1]], "{field}": null}}"#);
        expect_input_error(text.as_bytes(), &[], "invalid type: null");
    }
    expect_input_error(
        br#"{"name": "tiny", "vertices": [[0,0],[1e-300,0],[0,1e-300]]}"#,
        &[],
        "give the coordinates in smaller units",
    );
    expect_input_error(
        br#"{"name": "sliver", "vertices": [[0,0],[1,0],[0.5,5e-324]]}"#,
        &[],
        "the polygon is a sliver",
    );
}
