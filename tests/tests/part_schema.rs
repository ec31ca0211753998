//! The published JSON Schema of the part format agrees with the parser on structure: every
//! bundled example passes both, and structurally broken files fail both.

use std::fs;

use grasp_core::part::Part;
use grasp_tests::{example_parts, schema_validator};
use serde_json::Value;

fn schema() -> jsonschema::Validator {
    schema_validator("part.schema.json")
}

#[test]
fn examples_satisfy_schema_and_parser() {
    let validator = schema();
    for path in example_parts() {
        let text = fs::read_to_string(&path).expect("read");
        let value: Value = serde_json::from_str(&text).expect("JSON");
        let errors: Vec<String> = validator
            .iter_errors(&value)
            .map(|e| e.to_string())
            .collect();
        assert!(errors.is_empty(), "{}: {errors:?}", path.display());
        Part::from_json_str(&text).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    }
}

#[test]
fn schema_and_parser_reject_the_same_structural_errors() {
    let validator = schema();
    let broken = [
        r#"{"vertices": [[0,0],[1,0],[0,1]]}"#,
        r#"{"name": "x", "vertices": [[0,0],[1,0]]}"#,
        r#"{"name": "x", "vertices": [[0,0],[1,0],[0,1,2]]}"#,
        r#"{"name": "x", "vertices": [[0,0],[1,0],[0,"1"]]}"#,
        r#"{"name": "x", "vertices": [[0,0],[1,0],[0,1]], "extra": true}"#,
        r#"{"name": "x", "vertices": [[0,0],[1,0],[0,1]], "com": [0]}"#,
        r#"{"name": "x", "vertices": [[0,0],[2e9,0],[0,1]]}"#,
        r#"{"name": " ", "vertices": [[0,0],[1,0],[0,1]]}"#,
        r#"{"name": "x", "vertices": [[0,0],[1,0],[0,1]], "tolerance": {"vertex_sigma": {"absolute": 1}}}"#,
        r#"{"name": "x", "vertices": [[0,0],[1,0],[0,1]], "tolerance": {"vertex_sigma": {"absolute": -1}, "com_sigma": {"absolute": 1}}}"#,
        r#"{"name": "x", "vertices": [[0,0],[1,0],[0,1]], "tolerance": {"vertex_sigma": {"fraction_of_r_max": 2}, "com_sigma": {"absolute": 1}}}"#,
        r#"{"name": "x", "vertices": [[0,0],[1,0],[0,1]], "tolerance": {"vertex_sigma": {"absolute": 1, "fraction_of_r_max": 0.1}, "com_sigma": {"absolute": 1}}}"#,
    ];
    for text in broken {
        let value: Value = serde_json::from_str(text).expect("JSON");
        assert!(!validator.is_valid(&value), "schema accepted {text}");
        assert!(Part::from_json_str(text).is_err(), "parser accepted {text}");
    }
    let fine = r#"{"name": "x", "units": "in", "description": "d", "vertices": [[0,0],[1,0],[0,1]],
                   "com": [0.2, 0.2], "tolerance": {"vertex_sigma": {"absolute": 0.01}, "com_sigma": {"fraction_of_r_max": 0.1}}}"#;
    let value: Value = serde_json::from_str(fine).expect("JSON");
    assert!(validator.is_valid(&value));
    assert!(Part::from_json_str(fine).is_ok());
}
