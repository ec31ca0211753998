//! Length units: the three a part is written in, and how a drawing's own unit maps onto them.

use std::fmt;
use std::str::FromStr;

/// The length unit of an imported part.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Units {
    Millimetres,
    Inches,
    Metres,
}

impl Units {
    /// The name a part file records (`units`).
    pub fn name(self) -> &'static str {
        match self {
            Units::Millimetres => "mm",
            Units::Inches => "in",
            Units::Metres => "m",
        }
    }

    fn metres(self) -> f64 {
        match self {
            Units::Millimetres => 1e-3,
            Units::Inches => 0.0254,
            Units::Metres => 1.0,
        }
    }
}

impl fmt::Display for Units {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// A units name that is not `mm`, `in` or `m`.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("unknown units {0:?}: expected mm, in or m")]
pub struct UnknownUnits(pub String);

impl FromStr for Units {
    type Err = UnknownUnits;
    fn from_str(text: &str) -> Result<Units, UnknownUnits> {
        match text {
            "mm" => Ok(Units::Millimetres),
            "in" => Ok(Units::Inches),
            "m" => Ok(Units::Metres),
            other => Err(UnknownUnits(other.to_owned())),
        }
    }
}

/// A length unit a drawing states: its name and size.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct StatedUnit {
    pub name: &'static str,
    pub metres: f64,
    pub imperial: bool,
}

impl StatedUnit {
    pub const fn metric(name: &'static str, metres: f64) -> StatedUnit {
        StatedUnit {
            name,
            metres,
            imperial: false,
        }
    }
    pub const fn imperial(name: &'static str, metres: f64) -> StatedUnit {
        StatedUnit {
            name,
            metres,
            imperial: true,
        }
    }
}

/// The units an import writes, the scale from drawing units to them, and where they came from.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct ResolvedUnits {
    pub units: Units,
    /// Part units per drawing unit.
    pub scale: f64,
    /// For the part's record: `$INSUNITS (cm)`, `--units`, `default`.
    pub from: String,
    pub warning: Option<String>,
}

/// The rule: the drawing's own unit, else the flag, else millimetres with a warning. A stated
/// metric unit other than the metre is written in millimetres, an imperial one in inches.
pub(crate) fn resolve(
    stated: Option<StatedUnit>,
    flag: Option<Units>,
    where_stated: &str,
) -> ResolvedUnits {
    match stated {
        Some(unit) => {
            let units = match (unit.imperial, unit.name) {
                (true, _) => Units::Inches,
                (false, "m") => Units::Metres,
                (false, _) => Units::Millimetres,
            };
            let warning = flag.filter(|&f| f != units).map(|f| {
                format!(
                    "the drawing states its unit ({where_stated}: {}); --units {f} is ignored",
                    unit.name
                )
            });
            ResolvedUnits {
                units,
                scale: unit.metres / units.metres(),
                from: format!("{where_stated} ({})", unit.name),
                warning,
            }
        }
        None => match flag {
            Some(units) => ResolvedUnits {
                units,
                scale: 1.0,
                from: "--units".to_owned(),
                warning: None,
            },
            None => ResolvedUnits {
                units: Units::Millimetres,
                scale: 1.0,
                from: "default".to_owned(),
                warning: Some(format!(
                    "the drawing does not state its length unit ({where_stated}): read as millimetres; give --units if it is not"
                )),
            },
        },
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_stated_unit_wins_and_converts_to_the_nearest_part_unit() {
        let cm = resolve(Some(StatedUnit::metric("cm", 0.01)), None, "$INSUNITS");
        assert_eq!(cm.units, Units::Millimetres);
        assert!((cm.scale - 10.0).abs() < 1e-12);
        let feet = resolve(
            Some(StatedUnit::imperial("ft", 0.3048)),
            Some(Units::Millimetres),
            "$INSUNITS",
        );
        assert_eq!(feet.units, Units::Inches);
        assert!((feet.scale - 12.0).abs() < 1e-12);
        assert!(
            feet.warning
                .expect("flag ignored")
                .contains("--units mm is ignored")
        );
        let metres = resolve(Some(StatedUnit::metric("m", 1.0)), None, "$INSUNITS");
        assert_eq!((metres.units, metres.scale), (Units::Metres, 1.0));
    }

    #[test]
    fn an_unstated_unit_takes_the_flag_else_millimetres_with_a_warning() {
        let flagged = resolve(None, Some(Units::Inches), "$INSUNITS");
        assert_eq!(
            (flagged.units, flagged.scale, flagged.warning),
            (Units::Inches, 1.0, None)
        );
        let default = resolve(None, None, "$INSUNITS");
        assert_eq!(default.units, Units::Millimetres);
        assert_eq!(default.from, "default");
        assert!(default.warning.is_some());
    }

    #[test]
    fn units_parse_by_their_part_file_names() {
        assert_eq!("in".parse::<Units>(), Ok(Units::Inches));
        assert_eq!("cm".parse::<Units>(), Err(UnknownUnits("cm".to_owned())));
    }
}
