//! The CSV tables of the studies and benchmarks: one row struct per table, its fields the
//! columns (the header is their names), written with the `csv` crate. Numbers keep the fixed
//! decimals the tables have always had, through the serializers below.

use serde::{Serialize, Serializer};

/// The rows as CSV text, with the header from the row type's field names.
pub fn csv_text<R: Serialize>(rows: &[R]) -> Result<String, csv::Error> {
    let mut writer = csv::WriterBuilder::new()
        .terminator(csv::Terminator::Any(b'\n'))
        .from_writer(Vec::new());
    for row in rows {
        writer.serialize(row)?;
    }
    let bytes = writer
        .into_inner()
        .map_err(|e| csv::Error::from(e.into_error()))?;
    Ok(String::from_utf8_lossy(&bytes).into_owned())
}

/// A number with `N` decimals.
pub fn fixed<const N: usize, S: Serializer>(value: &f64, serializer: S) -> Result<S::Ok, S::Error> {
    serializer.serialize_str(&format!("{value:.prec$}", prec = N))
}

/// A number with `N` decimals, or an empty cell.
pub fn fixed_or_empty<const N: usize, S: Serializer>(
    value: &Option<f64>,
    serializer: S,
) -> Result<S::Ok, S::Error> {
    match value {
        Some(v) => serializer.serialize_str(&format!("{v:.prec$}", prec = N)),
        None => serializer.serialize_str(""),
    }
}

/// A number as Rust prints it (`0`, `0.03`, `1.5`): how the grid's parameters were always
/// written.
pub fn plain<S: Serializer>(value: &f64, serializer: S) -> Result<S::Ok, S::Error> {
    serializer.serialize_str(&value.to_string())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Serialize)]
    struct Row {
        part: String,
        #[serde(serialize_with = "plain")]
        dc: f64,
        #[serde(serialize_with = "fixed::<4, _>")]
        q_star: f64,
        #[serde(serialize_with = "fixed_or_empty::<2, _>")]
        extra: Option<f64>,
    }

    #[test]
    fn header_from_fields_and_numbers_as_before() {
        let rows = [
            Row {
                part: "l-bracket".into(),
                dc: 0.0,
                q_star: 0.94,
                extra: None,
            },
            Row {
                part: "a, b".into(),
                dc: 0.03,
                q_star: 1.0,
                extra: Some(2.5),
            },
        ];
        assert_eq!(
            csv_text(&rows).expect("writes"),
            "part,dc,q_star,extra\nl-bracket,0,0.9400,\n\"a, b\",0.03,1.0000,2.50\n"
        );
    }
}
