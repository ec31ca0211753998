//! Drawings as a user brings them: `grasp import`, and `plan` and `inspect` taking a drawing
//! directly, on real drawings by other people (examples/drawings/, each checked against its own
//! dimensions) and on bad ones (exit 2, nothing written).

use std::path::{Path, PathBuf};

use grasp_tests::{expect_refused, grasp, schema_validator, stderr, stdout, workspace_root};

fn drawing(name: &str) -> PathBuf {
    workspace_root().join("examples/drawings").join(name)
}

fn text(path: &Path) -> &str {
    path.to_str().expect("utf-8 path")
}

/// A real drawing and what its own geometry says: the outline's size, and its exact area
/// (the shoelace area of its polyline vertices plus the circular segments of their bulges,
/// computed from the file's numbers, not by the importer) with its perimeter.
struct Expected {
    file: &'static str,
    vertices: usize,
    size: [f64; 2],
    exact_area: Option<(f64, f64)>,
    holes: usize,
}

const REAL: [Expected; 5] = [
    Expected {
        file: "voron2-250-deck-panel.dxf",
        vertices: 48,
        size: [369.0, 369.0],
        exact_area: Some((133_072.248_342, 1_494.398_2)),
        holes: 5,
    },
    Expected {
        file: "voron0-mid-panel.dxf",
        vertices: 12,
        size: [230.0, 170.0],
        exact_area: Some((39_096.566_371, 796.566_4)),
        holes: 10,
    },
    Expected {
        file: "voron0-motor-panel.dxf",
        vertices: 76,
        size: [122.0, 37.0],
        exact_area: Some((4_059.538_168, 402.110_6)),
        holes: 0,
    },
    Expected {
        file: "voron-trident-250-bottom-panel.dxf",
        vertices: 56,
        size: [369.2, 369.2],
        exact_area: Some((132_041.130_9, 1_463.587_4)),
        holes: 0,
    },
    Expected {
        file: "voron0-tophat-side-panel-100mm.dxf",
        vertices: 12,
        size: [212.0, 91.0],
        exact_area: None,
        holes: 0,
    },
];

fn json(path: &Path) -> serde_json::Value {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    serde_json::from_str(&text).expect("JSON")
}

#[test]
fn real_drawings_import_to_their_own_dimensions_and_plan() {
    let dir = tempfile::tempdir().expect("tempdir");
    let schema = schema_validator("part.schema.json");
    for expected in &REAL {
        let part_file = dir.path().join(expected.file.replace(".dxf", ".json"));
        let output = grasp(
            &[
                "import",
                text(&drawing(expected.file)),
                "-o",
                text(&part_file),
            ],
            dir.path(),
        );
        assert!(
            output.status.success(),
            "{}: {}",
            expected.file,
            stderr(&output)
        );
        assert!(
            stderr(&output).contains("units mm from $INSUNITS"),
            "{}",
            stderr(&output)
        );
        let part = json(&part_file);
        assert!(
            schema.is_valid(&part),
            "{} gives a part the schema refuses",
            expected.file
        );
        assert_eq!(part["units"], "mm");
        let vertices = part["vertices"].as_array().expect("vertices");
        assert_eq!(vertices.len(), expected.vertices, "{}", expected.file);
        let record = &part["drawing"];
        let tolerance = record["arc_tolerance"].as_f64().expect("tolerance");
        let coordinate = |i: usize| vertices.iter().map(move |v| v[i].as_f64().expect("number"));
        for (axis, want) in expected.size.iter().enumerate() {
            let span = coordinate(axis).fold(f64::NEG_INFINITY, f64::max)
                - coordinate(axis).fold(f64::INFINITY, f64::min);
            assert!(
                (span - want).abs() <= tolerance + 1e-6,
                "{}: {span} vs {want}",
                expected.file
            );
        }
        assert_eq!(
            record["holes"].as_array().expect("holes").len(),
            expected.holes
        );
        // The part file is a part file: inspect reads it back, and its area is the drawing's.
        let inspect = grasp(
            &[
                "inspect",
                text(&part_file),
                "--json",
                "--out",
                text(&dir.path().join("inspect")),
            ],
            dir.path(),
        );
        assert!(inspect.status.success(), "{}", stderr(&inspect));
        let summary: serde_json::Value = serde_json::from_str(&stdout(&inspect)).expect("JSON");
        if let Some((exact, perimeter)) = expected.exact_area {
            let area = summary["area"].as_f64().expect("area");
            assert!(
                (area - exact).abs() <= perimeter * tolerance,
                "{}: {area} vs {exact}",
                expected.file
            );
        }
        // Planned straight from the drawing, the result records the drawing and its holes.
        let out = dir.path().join(expected.file);
        let plan = grasp(
            &[
                "plan",
                text(&drawing(expected.file)),
                "-n",
                "100",
                "-q",
                "--out",
                text(&out),
            ],
            dir.path(),
        );
        assert!(
            plan.status.success(),
            "{}: {}",
            expected.file,
            stderr(&plan)
        );
        let result = json(&out.join("result.json"));
        assert_eq!(result["part"]["drawing"], part["drawing"]);
        assert_eq!(
            result["part"]["vertices"].as_array().map(Vec::len),
            Some(expected.vertices)
        );
    }
}

#[test]
fn import_writes_the_same_part_to_standard_output_as_to_a_file() {
    let dir = tempfile::tempdir().expect("tempdir");
    let file = dir.path().join("mid.json");
    let source = drawing("voron0-mid-panel.dxf");
    let to_file = grasp(&["import", text(&source), "-o", text(&file)], dir.path());
    assert!(to_file.status.success(), "{}", stderr(&to_file));
    let to_stdout = grasp(&["import", text(&source)], dir.path());
    assert!(to_stdout.status.success());
    assert_eq!(
        stdout(&to_stdout),
        std::fs::read_to_string(&file).expect("written")
    );
}

#[test]
fn a_drawing_sheet_with_views_is_refused_naming_the_entity_and_nothing_is_written() {
    let dir = tempfile::tempdir().expect("tempdir");
    let sheet = drawing("voron2-250-build-plate-sheet.dxf");
    let out = dir.path().join("part.json");
    let refused = grasp(&["import", text(&sheet), "-o", text(&out)], dir.path());
    assert_eq!(refused.status.code(), Some(2));
    let message = stderr(&refused);
    assert!(
        message.contains("SOLID") && message.contains("on layer") && message.contains("--layer"),
        "{message}"
    );
    assert!(!out.exists());
    // Its visible-edge layer holds two views whose edges meet three at a point.
    let refused = grasp(
        &[
            "import",
            text(&sheet),
            "--layer",
            "Visible (ISO)",
            "-o",
            text(&out),
        ],
        dir.path(),
    );
    assert_eq!(refused.status.code(), Some(2));
    assert!(
        stderr(&refused).contains("ends meet at"),
        "{}",
        stderr(&refused)
    );
    assert!(!out.exists());
    let plan_out = dir.path().join("plan");
    let plan = grasp(
        &["plan", text(&sheet), "-n", "10", "--out", text(&plan_out)],
        dir.path(),
    );
    assert_eq!(plan.status.code(), Some(2));
    assert!(!plan_out.exists());
}

#[test]
fn svg_drawings_plan_and_inspect_directly_with_an_outline_id() {
    let dir = tempfile::tempdir().expect("tempdir");
    let svg = dir.path().join("bracket.svg");
    std::fs::write(
        &svg,
        r#"<svg xmlns="http://www.w3.org/2000/svg" width="120mm" height="80mm" viewBox="0 0 120 80">
  <path id="bracket" d="M 10 10 H 90 A 10 10 0 0 1 100 20 V 70 H 80 V 30 H 10 Z"/>
  <circle cx="90" cy="60" r="4"/>
  <rect id="label" x="0" y="75" width="5" height="5"/>
</svg>"#,
    )
    .expect("write svg");
    let refused = grasp(
        &["inspect", text(&svg), "--out", text(&dir.path().join("a"))],
        dir.path(),
    );
    assert_eq!(refused.status.code(), Some(2));
    assert!(
        stderr(&refused).contains("#bracket") && stderr(&refused).contains("#label"),
        "{}",
        stderr(&refused)
    );
    let inspect = grasp(
        &[
            "inspect",
            text(&svg),
            "--outline",
            "bracket",
            "--json",
            "--out",
            text(&dir.path().join("b")),
        ],
        dir.path(),
    );
    assert!(inspect.status.success(), "{}", stderr(&inspect));
    let summary: serde_json::Value = serde_json::from_str(&stdout(&inspect)).expect("JSON");
    assert_eq!(summary["units"], "mm");
    assert_eq!(
        summary["drawing"]["holes"].as_array().map(Vec::len),
        Some(1)
    );
    let plan = grasp(
        &[
            "plan",
            text(&svg),
            "--outline",
            "bracket",
            "-n",
            "100",
            "-q",
            "--out",
            text(&dir.path().join("c")),
        ],
        dir.path(),
    );
    assert!(plan.status.success(), "{}", stderr(&plan));
    // The physics yardstick takes the drawing too, and checks it against the plan's part.
    let plan_file = dir.path().join("c").join("result.json");
    let simulate = grasp(
        &[
            "simulate",
            text(&svg),
            "--outline",
            "bracket",
            "-n",
            "5",
            "--from-plan",
            text(&plan_file),
            "--out",
            text(&dir.path().join("d")),
        ],
        dir.path(),
    );
    assert!(simulate.status.success(), "{}", stderr(&simulate));
    assert!(dir.path().join("d").join("simulation.json").exists());
}

#[test]
fn drawing_flags_and_bad_drawing_files_get_exit_status_2() {
    let dir = tempfile::tempdir().expect("tempdir");
    let bracket = workspace_root().join("examples/parts/l-bracket.json");
    let cases: Vec<(Vec<String>, &str)> = vec![
        (
            vec!["import".into(), text(&bracket).into()],
            "must end in .dxf or .svg",
        ),
        (
            vec!["import".into(), "missing.dxf".into()],
            "cannot read missing.dxf",
        ),
        (
            vec![
                "plan".into(),
                text(&bracket).into(),
                "--layer".into(),
                "0".into(),
            ],
            "--layer applies to drawings",
        ),
        (
            vec![
                "import".into(),
                text(&drawing("voron0-mid-panel.dxf")).into(),
                "--units".into(),
                "cm".into(),
            ],
            "unknown units",
        ),
        (
            vec![
                "import".into(),
                text(&drawing("voron0-mid-panel.dxf")).into(),
                "--arc-tolerance".into(),
                "0".into(),
            ],
            "--arc-tolerance must be a finite length > 0",
        ),
        (
            vec![
                "import".into(),
                text(&drawing("voron0-mid-panel.dxf")).into(),
                "--arc-tolerance".into(),
                "1e-300".into(),
            ],
            "give a larger --arc-tolerance",
        ),
        (
            vec![
                "import".into(),
                text(&drawing("voron0-mid-panel.dxf")).into(),
                "--outline".into(),
                "ABC".into(),
            ],
            "no closed outline is drawn by \"ABC\"",
        ),
    ];
    let garbage = dir.path().join("garbage.dxf");
    std::fs::write(&garbage, b"\x00\x01 not a drawing").expect("write");
    let mut cases = cases;
    cases.push((
        vec!["import".into(), text(&garbage).into()],
        "is not a readable DXF file",
    ));
    for (args, needle) in cases {
        let args: Vec<&str> = args.iter().map(String::as_str).collect();
        expect_refused(&args, dir.path(), needle);
    }
}
