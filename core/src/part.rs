//! The part model: a simple polygon (an extruded part's outline) with a centre of mass and a
//! tolerance, read from the documented JSON part format (`docs/part-format.md`).
//!
//! Validation names the offending vertex or edge by its index in the *file*, before any
//! reordering. A valid part is normalised: counter-clockwise vertex order, collinear consecutive
//! edges merged, and its scale (`R_max`, `D_max`) computed once.
//!
//! ```
//! use grasp_core::part::Part;
//! let part = Part::from_json_str(r#"{
//!     "name": "plate", "units": "mm",
//!     "vertices": [[0, 0], [0, 20], [20, 20], [20, 10], [20, 0]]
//! }"#).unwrap();
//! assert_eq!(part.vertices().len(), 4);      // clockwise input reversed, collinear vertex merged
//! assert_eq!(part.merged_vertices(), 1);
//! assert!((part.d_max() - 800f64.sqrt()).abs() < 1e-12);
//! ```

use serde::{Deserialize, Serialize};

use crate::geometry::{Point, area_centroid, cross, first_self_intersection, orient, signed_area};
use crate::gripper::GripperSpec;
use crate::params::InvalidParameter;
use crate::tolerance::{InvalidTolerance, ToleranceSpec};

/// The most vertices a part may have. Candidate generation, the nominal analysis and the
/// filtering step grow faster than linearly in the vertex count (a fine circle has a candidate
/// per edge and angle, each touched by a sweep over all edges); at this cap a worst case (a
/// 2,000-vertex circle) plans 20 perturbations in about half a second and inspects in under
/// one (docs/perf.md). Outlines from CAD with more vertices should be simplified first.
pub const MAX_VERTICES: usize = 2_000;

/// The longest free texts a part carries, in bytes. A part travels with every shard of a job
/// and stays with its result, so its text must stay small: a name (which also names a folder,
/// shortened there), a unit, a paragraph of description.
pub const MAX_NAME_BYTES: usize = 1024;
pub const MAX_UNITS_BYTES: usize = 64;
pub const MAX_DESCRIPTION_BYTES: usize = 4096;

/// The largest coordinate magnitude accepted, in part units. Products of two coordinates (areas,
/// cross products) then stay far from overflow.
pub const MAX_COORDINATE: f64 = 1e9;

/// A part file as written on disk. See `docs/part-format.md` and `docs/part.schema.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PartSpec {
    /// Human-readable name; also names the default output folder.
    pub name: String,
    /// Length unit of every coordinate, for display only (the model is scale-free).
    #[serde(default = "default_units")]
    pub units: String,
    /// Free-text description.
    #[serde(
        default,
        skip_serializing_if = "Option::is_none",
        deserialize_with = "present"
    )]
    pub description: Option<String>,
    /// Outline vertices `[x, y]`, in either order; the polygon closes itself (do not repeat the
    /// first vertex).
    pub vertices: Vec<[f64; 2]>,
    /// Nominal centre of mass; the area centroid when absent.
    #[serde(
        default,
        skip_serializing_if = "Option::is_none",
        deserialize_with = "present"
    )]
    pub com: Option<[f64; 2]>,
    /// Manufacturing tolerance; the model notes' defaults when absent.
    #[serde(
        default,
        skip_serializing_if = "Option::is_none",
        deserialize_with = "present"
    )]
    pub tolerance: Option<ToleranceSpec>,
    /// The gripper this part is handled with (`crate::gripper`: every field optional); a
    /// gripper file and the command line's gripper flags override it field by field.
    #[serde(
        default,
        skip_serializing_if = "Option::is_none",
        deserialize_with = "present"
    )]
    pub gripper: Option<GripperSpec>,
    /// The drawing the outline was imported from (`grasp import`); the model never reads it.
    #[serde(
        default,
        skip_serializing_if = "Option::is_none",
        deserialize_with = "present"
    )]
    pub drawing: Option<DrawingOrigin>,
}

/// Where a part imported from a CAD drawing came from, kept with the part so that `grasp
/// inspect` and every result file can say what the outline is and what was left out of it
/// (docs/drawings.md). Plain record: nothing in the model depends on it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DrawingOrigin {
    /// The drawing's file name.
    pub file: String,
    /// `dxf` or `svg`.
    pub format: String,
    /// The entity or entities that make the outline: kind, handle or id, layer, block.
    pub outline: String,
    /// Where the length unit came from: the drawing itself, the `--units` flag, or the default.
    pub units_from: String,
    /// The chord error curves were flattened to, in part units.
    pub arc_tolerance: f64,
    /// Outline vertices after flattening, before collinear runs were merged.
    pub flattened_vertices: usize,
    /// Closed loops inside the outline (holes, slots): they cannot change a planar push-grasp
    /// on the outline, so they are reported and not modelled.
    pub holes: Vec<DrawnHole>,
}

impl DrawingOrigin {
    /// The holes' area in all.
    pub fn hole_area(&self) -> f64 {
        self.holes.iter().fold(0.0, |sum, hole| sum + hole.area)
    }
}

/// One closed loop inside an imported outline.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DrawnHole {
    /// The entity or entities that draw it.
    pub source: String,
    /// Its area, in part units squared.
    pub area: f64,
}

/// An optional field that, when present, must hold a value: `null` is refused as the schema
/// refuses it (a missing field is the way to say "absent").
fn present<'de, D, T>(deserializer: D) -> Result<Option<T>, D::Error>
where
    D: serde::Deserializer<'de>,
    T: Deserialize<'de>,
{
    T::deserialize(deserializer).map(Some)
}

/// The length unit of a part that names none.
pub const DEFAULT_UNITS: &str = "mm";

fn default_units() -> String {
    DEFAULT_UNITS.to_owned()
}

/// Why a part file is not a part. Vertex and edge indices count from 0 in the file's order; edge
/// `i` runs from vertex `i` to vertex `i + 1` (the last edge closes back to vertex 0).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum InvalidPart {
    #[error("the part file is not valid JSON for a part: {0}")]
    Json(String),
    #[error("the part name is empty")]
    EmptyName,
    #[error("the part's {field} is {bytes} bytes, more than the limit of {max}")]
    TextTooLong {
        field: &'static str,
        bytes: usize,
        max: usize,
    },
    #[error("a polygon needs at least 3 vertices, the part has {count}")]
    TooFewVertices { count: usize },
    #[error("the part has {count} vertices, more than the limit of {max}")]
    TooManyVertices { count: usize, max: usize },
    #[error("vertex {vertex} has a coordinate that is not a finite number")]
    NonFiniteCoordinate { vertex: usize },
    #[error("vertex {vertex} has coordinate {value:e}, beyond the limit of +-{max:e} part units")]
    CoordinateTooLarge { vertex: usize, value: f64, max: f64 },
    #[error(
        "vertices {vertex} and {next} are the same point (the polygon closes itself: do not repeat the first vertex at the end)"
    )]
    RepeatedVertex { vertex: usize, next: usize },
    #[error("edges {first} and {second} intersect: the outline is not a simple polygon")]
    SelfIntersection { first: usize, second: usize },
    #[error("the polygon has zero area (all vertices on one line)")]
    ZeroArea,
    #[error("the centre of mass is not a finite point within +-{max:e} part units")]
    InvalidCom { max: f64 },
    #[error(
        "the part is only {extent:e} part units across, below the limit of {min:e}: give the coordinates in smaller units"
    )]
    TooSmall { extent: f64, min: f64 },
    #[error(
        "the polygon is a sliver: it is {thickness:e} part units thick and {extent:e} across, thinner than {ratio:e} of its extent (vertices nearly on one line)"
    )]
    TooThin {
        thickness: f64,
        extent: f64,
        ratio: f64,
    },
    // Not `#[from]`, which would also make it the error's source and print it twice.
    #[error("invalid tolerance: {0}")]
    Tolerance(InvalidTolerance),
    #[error("invalid gripper: {0}")]
    Gripper(InvalidParameter),
}

impl From<InvalidTolerance> for InvalidPart {
    fn from(error: InvalidTolerance) -> Self {
        InvalidPart::Tolerance(error)
    }
}

/// The smallest extent (the larger side of the bounding box) a part may have, in part units:
/// lengths are squared in the model, and far below this they underflow.
pub const MIN_EXTENT: f64 = 1e-9;

/// The least thickness a part may have relative to its extent (the farthest any vertex lies
/// from the line through the first vertex and the vertex farthest from it): below this the
/// outline is a sliver whose orientation and edges no longer mean anything in floating point.
pub const MIN_THICKNESS_RATIO: f64 = 1e-9;

/// A validated, normalised part.
#[derive(Debug, Clone, PartialEq)]
pub struct Part {
    name: String,
    units: String,
    description: Option<String>,
    vertices: Vec<Point>,
    source_index: Vec<usize>,
    input_vertex_count: usize,
    reversed: bool,
    com: Point,
    com_given: bool,
    centroid: Point,
    area: f64,
    r_max: f64,
    d_max: f64,
    tolerance: ToleranceSpec,
    gripper: Option<GripperSpec>,
    drawing: Option<DrawingOrigin>,
}

impl Part {
    /// Parse and validate a part file's text.
    pub fn from_json_str(text: &str) -> Result<Part, InvalidPart> {
        // serde reads a struct from an array of its fields in order too; the format is an
        // object.
        if text.trim_start().starts_with('[') {
            return Err(InvalidPart::Json(
                "a part file is a JSON object ({\"name\": ..., \"vertices\": ...}), not an array"
                    .to_owned(),
            ));
        }
        let spec: PartSpec =
            serde_json::from_str(text).map_err(|e| InvalidPart::Json(e.to_string()))?;
        Part::from_spec(spec)
    }

    /// Validate and normalise a parsed part file.
    pub fn from_spec(spec: PartSpec) -> Result<Part, InvalidPart> {
        if spec.name.trim().is_empty() {
            return Err(InvalidPart::EmptyName);
        }
        let texts = [
            ("name", spec.name.len(), MAX_NAME_BYTES),
            ("units", spec.units.len(), MAX_UNITS_BYTES),
            (
                "description",
                spec.description.as_ref().map_or(0, String::len),
                MAX_DESCRIPTION_BYTES,
            ),
        ];
        if let Some(&(field, bytes, max)) = texts.iter().find(|(_, bytes, max)| bytes > max) {
            return Err(InvalidPart::TextTooLong { field, bytes, max });
        }
        let input: Vec<Point> = checked_points(&spec.vertices)?;
        let n = input.len();
        for i in 0..n {
            let next = (i + 1) % n;
            if input[i] == input[next] {
                return Err(InvalidPart::RepeatedVertex { vertex: i, next });
            }
        }
        check_proportions(&input)?;
        if let Some((first, second)) = first_self_intersection(&input) {
            return Err(InvalidPart::SelfIntersection { first, second });
        }
        let area = signed_area(&input);
        if area == 0.0 || !area.is_finite() {
            return Err(InvalidPart::ZeroArea);
        }
        let reversed = area < 0.0;
        let mut ordered: Vec<(Point, usize)> = input.iter().copied().zip(0..n).collect();
        if reversed {
            ordered.reverse();
        }
        let merged = merge_collinear(&ordered);
        if merged.len() < 3 {
            return Err(InvalidPart::ZeroArea);
        }
        let (vertices, source_index): (Vec<Point>, Vec<usize>) = merged.into_iter().unzip();
        let centroid = area_centroid(&vertices);
        let com = match spec.com {
            None => centroid,
            Some([x, y]) => {
                if !(x.is_finite() && y.is_finite())
                    || x.abs() > MAX_COORDINATE
                    || y.abs() > MAX_COORDINATE
                {
                    return Err(InvalidPart::InvalidCom {
                        max: MAX_COORDINATE,
                    });
                }
                Point::new(x, y)
            }
        };
        let tolerance = spec.tolerance.unwrap_or_default();
        let r_max = vertices
            .iter()
            .map(|v| (v - centroid).norm())
            .fold(0.0, f64::max);
        tolerance.validate_for(r_max)?;
        if let Some(gripper) = &spec.gripper {
            gripper.validate().map_err(InvalidPart::Gripper)?;
        }
        let d_max = max_vertex_distance(&vertices);
        Ok(Part {
            name: spec.name,
            units: spec.units,
            description: spec.description,
            vertices,
            source_index,
            input_vertex_count: n,
            reversed,
            com,
            com_given: spec.com.is_some(),
            centroid,
            area: area.abs(),
            r_max,
            d_max,
            tolerance,
            gripper: spec.gripper,
            drawing: spec.drawing,
        })
    }

    /// The part as a part file again (normalised vertices, explicit COM and tolerance), for
    /// recording the exact input of a job.
    pub fn to_spec(&self) -> PartSpec {
        PartSpec {
            name: self.name.clone(),
            units: self.units.clone(),
            description: self.description.clone(),
            vertices: self.vertices.iter().map(|v| [v.x, v.y]).collect(),
            com: Some([self.com.x, self.com.y]),
            tolerance: Some(self.tolerance),
            gripper: self.gripper,
            drawing: self.drawing.clone(),
        }
    }

    pub fn name(&self) -> &str {
        &self.name
    }
    /// The part file's gripper, if it names one.
    pub fn gripper(&self) -> Option<&GripperSpec> {
        self.gripper.as_ref()
    }
    pub fn units(&self) -> &str {
        &self.units
    }
    pub fn description(&self) -> Option<&str> {
        self.description.as_deref()
    }
    /// Counter-clockwise vertices, collinear runs merged.
    pub fn vertices(&self) -> &[Point] {
        &self.vertices
    }
    /// For each vertex of [`Part::vertices`], its index in the part file.
    pub fn source_index(&self) -> &[usize] {
        &self.source_index
    }
    /// How many vertices the part file listed.
    pub fn input_vertex_count(&self) -> usize {
        self.input_vertex_count
    }
    /// How many file vertices were dropped as interior points of straight runs.
    pub fn merged_vertices(&self) -> usize {
        self.input_vertex_count - self.vertices.len()
    }
    /// Whether the file listed its vertices clockwise (and they were reversed).
    pub fn was_clockwise(&self) -> bool {
        self.reversed
    }
    /// Nominal centre of mass.
    pub fn com(&self) -> Point {
        self.com
    }
    /// Whether the file gave the COM (otherwise it is the area centroid).
    pub fn com_given(&self) -> bool {
        self.com_given
    }
    /// Area centroid of the nominal outline.
    pub fn centroid(&self) -> Point {
        self.centroid
    }
    pub fn area(&self) -> f64 {
        self.area
    }
    /// Largest distance from the area centroid to a vertex: the unit of scale-free lengths.
    pub fn r_max(&self) -> f64 {
        self.r_max
    }
    /// Largest distance between two vertices: the unit of the jaw width.
    pub fn d_max(&self) -> f64 {
        self.d_max
    }
    pub fn tolerance(&self) -> ToleranceSpec {
        self.tolerance
    }
    /// The drawing the part was imported from, if any.
    pub fn drawing(&self) -> Option<&DrawingOrigin> {
        self.drawing.as_ref()
    }
    /// The same part with another tolerance (tolerance flags override the file's).
    pub fn with_tolerance(mut self, tolerance: ToleranceSpec) -> Result<Part, InvalidPart> {
        tolerance.validate_for(self.r_max)?;
        self.tolerance = tolerance;
        Ok(self)
    }
}

/// Refuse outlines too small or too thin to compute with, before tests whose answers would be
/// misleading on them (an underflowing area reads as "all on one line", a sliver as an
/// intersection).
fn check_proportions(points: &[Point]) -> Result<(), InvalidPart> {
    let (mut lo, mut hi) = (points[0], points[0]);
    for p in points {
        lo = lo.inf(p);
        hi = hi.sup(p);
    }
    // The larger side of the bounding box: no squares, so no underflow at tiny scales.
    let extent = (hi.x - lo.x).max(hi.y - lo.y);
    if extent < MIN_EXTENT {
        return Err(InvalidPart::TooSmall {
            extent,
            min: MIN_EXTENT,
        });
    }
    let origin = points[0];
    let far = points
        .iter()
        .copied()
        .max_by(|a, b| (a - origin).norm().total_cmp(&(b - origin).norm()))
        .unwrap_or(origin);
    let base = far - origin;
    let thickness = points
        .iter()
        .map(|&p| cross(base, p - origin).abs() / base.norm())
        .fold(0.0, f64::max);
    // Flat for certain only when the exact orientation says so too (a product can underflow).
    if thickness == 0.0 && points.iter().all(|&p| orient(origin, far, p) == 0.0) {
        return Err(InvalidPart::ZeroArea);
    }
    if thickness < MIN_THICKNESS_RATIO * extent {
        return Err(InvalidPart::TooThin {
            thickness,
            extent,
            ratio: MIN_THICKNESS_RATIO,
        });
    }
    Ok(())
}

fn checked_points(raw: &[[f64; 2]]) -> Result<Vec<Point>, InvalidPart> {
    if raw.len() < 3 {
        return Err(InvalidPart::TooFewVertices { count: raw.len() });
    }
    if raw.len() > MAX_VERTICES {
        return Err(InvalidPart::TooManyVertices {
            count: raw.len(),
            max: MAX_VERTICES,
        });
    }
    raw.iter()
        .enumerate()
        .map(|(vertex, &[x, y])| {
            for value in [x, y] {
                if !value.is_finite() {
                    return Err(InvalidPart::NonFiniteCoordinate { vertex });
                }
                if value.abs() > MAX_COORDINATE {
                    return Err(InvalidPart::CoordinateTooLarge {
                        vertex,
                        value,
                        max: MAX_COORDINATE,
                    });
                }
            }
            Ok(Point::new(x, y))
        })
        .collect()
}

/// Drop every vertex that lies exactly on the straight line through its neighbours (exact
/// predicate), repeating until none is left, so a straight edge listed in pieces becomes one edge.
/// The input is simple, so a collinear vertex always lies between its neighbours.
fn merge_collinear(ordered: &[(Point, usize)]) -> Vec<(Point, usize)> {
    let mut kept: Vec<(Point, usize)> = ordered.to_vec();
    loop {
        let n = kept.len();
        if n < 3 {
            return kept;
        }
        let collinear: Vec<bool> = (0..n)
            .map(|i| orient(kept[(i + n - 1) % n].0, kept[i].0, kept[(i + 1) % n].0) == 0.0)
            .collect();
        if !collinear.iter().any(|&c| c) {
            return kept;
        }
        // Remove one of each adjacent pair per pass so that a run of collinear vertices is
        // re-checked against its new neighbours.
        let mut next = Vec::with_capacity(n);
        let mut removed_previous = false;
        for i in 0..n {
            if collinear[i] && !removed_previous {
                removed_previous = true;
            } else {
                next.push(kept[i]);
                removed_previous = false;
            }
        }
        kept = next;
    }
}

/// D_max: the diameter of the vertex set, found on the convex hull (the farthest pair of any
/// point set is a pair of hull vertices), so an outline at the vertex cap costs O(h^2) with h the hull
/// size rather than O(n^2).
fn max_vertex_distance(vertices: &[Point]) -> f64 {
    use geo::ConvexHull;
    let multi: geo::MultiPoint<f64> = vertices.iter().map(|v| geo::Point::new(v.x, v.y)).collect();
    let hull = multi.convex_hull();
    let hull_points: Vec<Point> = hull
        .exterior()
        .coords()
        .map(|c| Point::new(c.x, c.y))
        .collect();
    let mut best: f64 = 0.0;
    for (i, a) in hull_points.iter().enumerate() {
        for b in &hull_points[i + 1..] {
            best = best.max((a - b).norm_squared());
        }
    }
    best.sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn spec(vertices: &[[f64; 2]]) -> PartSpec {
        PartSpec {
            name: "t".into(),
            units: "mm".into(),
            description: None,
            vertices: vertices.to_vec(),
            com: None,
            tolerance: None,
            gripper: None,
            drawing: None,
        }
    }

    fn err(vertices: &[[f64; 2]]) -> InvalidPart {
        Part::from_spec(spec(vertices)).expect_err("should be invalid")
    }

    #[test]
    fn free_texts_are_bounded() {
        let square = [[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]];
        let mut long = spec(&square);
        long.description = Some("d".repeat(MAX_DESCRIPTION_BYTES + 1));
        assert_eq!(
            Part::from_spec(long),
            Err(InvalidPart::TextTooLong {
                field: "description",
                bytes: MAX_DESCRIPTION_BYTES + 1,
                max: MAX_DESCRIPTION_BYTES
            })
        );
        let mut units = spec(&square);
        units.units = "u".repeat(MAX_UNITS_BYTES + 1);
        assert!(matches!(
            Part::from_spec(units),
            Err(InvalidPart::TextTooLong { field: "units", .. })
        ));
        let mut at_limit = spec(&square);
        at_limit.name = "n".repeat(MAX_NAME_BYTES);
        at_limit.description = Some("d".repeat(MAX_DESCRIPTION_BYTES));
        assert!(Part::from_spec(at_limit).is_ok());
    }

    #[test]
    fn rectangle_scale() {
        let p = Part::from_spec(spec(&[[0.0, 0.0], [40.0, 0.0], [40.0, 30.0], [0.0, 30.0]]))
            .expect("valid");
        assert_eq!(p.area(), 1200.0);
        assert_eq!(p.centroid(), Point::new(20.0, 15.0));
        assert_eq!(p.com(), p.centroid());
        assert_eq!(p.r_max(), 25.0);
        assert_eq!(p.d_max(), 50.0);
        assert!(!p.was_clockwise());
    }

    #[test]
    fn clockwise_input_is_reversed_and_indices_kept() {
        let p = Part::from_spec(spec(&[[0.0, 0.0], [0.0, 30.0], [40.0, 30.0], [40.0, 0.0]]))
            .expect("valid");
        assert!(p.was_clockwise());
        assert!(signed_area(p.vertices()) > 0.0);
        assert_eq!(p.source_index(), &[3, 2, 1, 0]);
    }

    #[test]
    fn collinear_runs_are_merged() {
        let p = Part::from_spec(spec(&[
            [0.0, 0.0],
            [10.0, 0.0],
            [20.0, 0.0],
            [30.0, 0.0],
            [30.0, 10.0],
            [15.0, 10.0],
            [0.0, 10.0],
            [0.0, 5.0],
        ]))
        .expect("valid");
        assert_eq!(p.vertices().len(), 4);
        assert_eq!(p.merged_vertices(), 4);
        assert_eq!(p.source_index(), &[0, 3, 4, 6]);
    }

    #[test]
    fn each_error_kind_is_named() {
        assert_eq!(
            err(&[[0.0, 0.0], [1.0, 0.0]]),
            InvalidPart::TooFewVertices { count: 2 }
        );
        assert_eq!(
            err(&[[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [1.0, 1.0]]),
            InvalidPart::RepeatedVertex { vertex: 2, next: 3 }
        );
        assert_eq!(
            err(&[[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 0.0]]),
            InvalidPart::RepeatedVertex { vertex: 3, next: 0 }
        );
        assert_eq!(
            err(&[[0.0, 0.0], [1.0, 1.0], [1.0, 0.0], [0.0, 1.0]]),
            InvalidPart::SelfIntersection {
                first: 0,
                second: 2
            }
        );
        // Vertices all on one line, folding back or not, have no area.
        assert_eq!(
            err(&[[0.0, 0.0], [1.0, 0.0], [2.0, 0.0]]),
            InvalidPart::ZeroArea
        );
        assert_eq!(
            err(&[[0.0, 0.0], [1e10, 0.0], [0.0, 1.0]]),
            InvalidPart::CoordinateTooLarge {
                vertex: 1,
                value: 1e10,
                max: MAX_COORDINATE
            }
        );
        assert_eq!(
            err(&[[0.0, 0.0], [f64::NAN, 0.0], [0.0, 1.0]]),
            InvalidPart::NonFiniteCoordinate { vertex: 1 }
        );
        let many: Vec<[f64; 2]> = (0..MAX_VERTICES + 1).map(|i| [i as f64, 0.0]).collect();
        assert_eq!(
            err(&many),
            InvalidPart::TooManyVertices {
                count: MAX_VERTICES + 1,
                max: MAX_VERTICES
            }
        );
        let mut s = spec(&[[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]]);
        s.com = Some([f64::INFINITY, 0.0]);
        assert!(matches!(
            Part::from_spec(s),
            Err(InvalidPart::InvalidCom { .. })
        ));
        let mut s = spec(&[[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]]);
        s.name = "  ".into();
        assert_eq!(Part::from_spec(s), Err(InvalidPart::EmptyName));
    }

    #[test]
    fn zero_area_is_rejected() {
        // Collinear points going out and back fold onto themselves: still no area.
        assert_eq!(
            err(&[[0.0, 0.0], [1.0, 0.0], [2.0, 0.0], [1.0, 0.0]]),
            InvalidPart::ZeroArea
        );
        // A real triangle too small to compute with is said to be so, not to be flat.
        for scale in [1e-200, 1e-300] {
            assert!(matches!(
                err(&[[0.0, 0.0], [scale, 0.0], [0.0, scale]]),
                InvalidPart::TooSmall { .. }
            ));
        }
        // A triangle of subnormal height is a sliver, not an intersection.
        assert!(matches!(
            err(&[[0.0, 0.0], [1.0, 0.0], [0.5, 5e-324]]),
            InvalidPart::TooThin { .. }
        ));
        // Thin but real parts pass: a 1 m by 1 um strip.
        assert!(Part::from_spec(spec(&[[0.0, 0.0], [1.0, 0.0], [1.0, 1e-6], [0.0, 1e-6]])).is_ok());
    }

    #[test]
    fn json_errors_do_not_panic() {
        for text in [
            "",
            "{",
            "\u{0}\u{1}garbage",
            "[]",
            r#"{"name":"a","vertices":[[0,0],[1,0]"#,
            r#"{"name":"a","vertices":[[0,0],[1e400,0],[0,1]]}"#,
            r#"{"name":"a","vertices":[[0,0],[1,0],[0,1]],"colour":"red"}"#,
            r#"{"name":"a","vertices":[[0,0,0],[1,0],[0,1]]}"#,
        ] {
            assert!(matches!(
                Part::from_json_str(text),
                Err(InvalidPart::Json(_))
            ));
        }
    }
}
