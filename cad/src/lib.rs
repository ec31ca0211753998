//! `grasp-cad`: parts from CAD drawings. A DXF or SVG drawing becomes a part file
//! ([`PartSpec`]): its outer boundary flattened to a chord error, holes reported and left out,
//! units taken from the drawing, and every refusal naming the entity (handle, layer, id) at
//! fault. docs/drawings.md says what is read, what is ignored and why.
//!
//! The pipeline: a reader (`dxf`, `svg`) turns the drawing into pieces of exact curves in part
//! units, each with the entity that drew it; `loops` joins them end to end into closed loops;
//! [`import_bytes`] finds the one outer loop (refusing several, unless `--outline` or `--layer`
//! picks one), flattens it to the arc tolerance and checks it as any part file is checked.
//!
//! ```
//! use grasp_cad::{import_bytes, Format, ImportSettings};
//! let svg = r#"<svg xmlns="http://www.w3.org/2000/svg" width="80mm" height="60mm" viewBox="0 0 80 60">
//!     <rect id="plate" width="80" height="60"/> <circle cx="20" cy="20" r="5"/>
//! </svg>"#;
//! let import = import_bytes(svg.as_bytes(), Format::Svg, "plate.svg", &ImportSettings::default()).unwrap();
//! assert_eq!(import.spec.units, "mm");
//! assert_eq!(import.spec.vertices.len(), 4);
//! let drawing = import.spec.drawing.as_ref().unwrap();
//! assert_eq!(drawing.holes.len(), 1);
//! assert!((drawing.holes[0].area - 25.0 * std::f64::consts::PI).abs() < 0.5);
//! ```

pub mod curve;
mod dxf;
mod error;
mod loops;
mod svg;
pub mod units;

use std::fmt;
use std::path::Path;

use grasp_core::geometry::Point;
use grasp_core::part::{DrawingOrigin, DrawnHole, InvalidPart, MAX_VERTICES, Part, PartSpec};
use grasp_core::tolerance::ToleranceSpec;

pub use error::{At, ImportError};
pub use units::Units;

use curve::{Budget, Curve, MAX_FLATTENED_POINTS};
use loops::{Loop, Polygon};

/// The largest drawing file read, checked before parsing.
pub const MAX_DRAWING_BYTES: u64 = 64 * 1024 * 1024;

/// The most curves a drawing may expand to (block inserts and arrays multiply them).
pub const MAX_CURVES: usize = 1_000_000;

/// The default arc tolerance as a fraction of the outline's R_max: a tenth of the default
/// vertex tolerance (0.02 R_max), so flattening moves the outline far less than the
/// manufacturing noise the plan models.
pub const DEFAULT_ARC_TOLERANCE_FRACTION: f64 = 0.002;

/// The default join gap as a fraction of the drawing's extent: ends this close meet. CAD
/// programs write coincident ends equal to about 1e-12 of the extent; a millionth leaves room
/// for exporters that round, and is far below any feature of a part.
pub const DEFAULT_JOIN_GAP_FRACTION: f64 = 1e-6;

/// The drawing formats read.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Format {
    Dxf,
    Svg,
}

impl Format {
    /// The format a file name says, by its extension (any case).
    pub fn of_path(path: &Path) -> Option<Format> {
        let extension = path.extension()?.to_str()?.to_ascii_lowercase();
        match extension.as_str() {
            "dxf" => Some(Format::Dxf),
            "svg" => Some(Format::Svg),
            _ => None,
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            Format::Dxf => "dxf",
            Format::Svg => "svg",
        }
    }
}

/// How to read a drawing. Everything optional: the defaults are the documented ones.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ImportSettings {
    /// The outline by a DXF handle, a DXF block name or an SVG element (or group) id.
    pub outline: Option<String>,
    /// Read only the entities on this DXF layer (or inside this SVG group id).
    pub layer: Option<String>,
    /// The drawing's unit when it does not state one.
    pub units: Option<Units>,
    /// Chord error of flattened curves, in part units (default:
    /// [`DEFAULT_ARC_TOLERANCE_FRACTION`] of R_max).
    pub arc_tolerance: Option<f64>,
    /// Ends closer than this meet, in part units (default: [`DEFAULT_JOIN_GAP_FRACTION`] of
    /// the drawing's extent).
    pub join_gap: Option<f64>,
    /// The part's tolerance (default: as for part files).
    pub tolerance: Option<ToleranceSpec>,
}

impl ImportSettings {
    /// The settings given, by field name: what a caller reading a part file (where none of
    /// them applies) names in its refusal.
    pub fn given(&self) -> Vec<&'static str> {
        [
            ("outline", self.outline.is_some()),
            ("layer", self.layer.is_some()),
            ("units", self.units.is_some()),
            ("arc_tolerance", self.arc_tolerance.is_some()),
            ("join_gap", self.join_gap.is_some()),
            ("tolerance", self.tolerance.is_some()),
        ]
        .into_iter()
        .filter_map(|(name, given)| given.then_some(name))
        .collect()
    }

    fn check(&self) -> Result<(), ImportError> {
        for (name, value) in [
            ("--arc-tolerance", self.arc_tolerance),
            ("--join-gap", self.join_gap),
        ] {
            if let Some(v) = value
                && !(v.is_finite() && v > 0.0)
            {
                return Err(ImportError::InvalidSetting(format!(
                    "{name} must be a finite length > 0, not {v}"
                )));
            }
        }
        for (name, value) in [("--outline", &self.outline), ("--layer", &self.layer)] {
            if value.as_deref().is_some_and(|v| v.trim().is_empty()) {
                return Err(ImportError::InvalidSetting(format!("{name} is empty")));
            }
        }
        Ok(())
    }
}

/// The entity that drew a piece: its kind and whatever names it.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Source {
    /// `LWPOLYLINE`, `ARC`, ... or an SVG element's tag.
    pub kind: String,
    /// A DXF handle, in hexadecimal as the file writes it.
    pub handle: Option<String>,
    pub layer: Option<String>,
    /// The innermost block a DXF entity was inserted from.
    pub block: Option<String>,
    /// An SVG element's id, then its groups' ids, innermost first.
    pub ids: Vec<String>,
}

impl Source {
    /// Whether `--outline ID` names this entity.
    fn is_named(&self, id: &str) -> bool {
        let same =
            |name: &Option<String>| name.as_deref().is_some_and(|n| n.eq_ignore_ascii_case(id));
        same(&self.handle) || same(&self.block) || self.ids.iter().any(|i| i == id)
    }
}

impl fmt::Display for Source {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.kind)?;
        if let Some(handle) = &self.handle {
            write!(f, " {handle}")?;
        }
        if let Some(id) = self.ids.first() {
            write!(f, " #{id}")?;
        }
        if let Some(layer) = &self.layer {
            write!(f, " on layer {layer}")?;
        }
        if let Some(block) = &self.block {
            write!(f, " in block {block}")?;
        }
        Ok(())
    }
}

/// Curves one entity drew, in part units, end to end. `closed`: the entity says it is closed.
#[derive(Debug, Clone)]
pub(crate) struct Piece {
    pub source: usize,
    pub curves: Vec<Curve>,
    pub closed: bool,
}

/// A drawing read into pieces.
#[derive(Debug, Default)]
pub(crate) struct Pieces {
    pub sources: Vec<Source>,
    pub pieces: Vec<Piece>,
    pub curve_count: usize,
    pub notes: Vec<String>,
}

impl Pieces {
    /// Add one entity's curves, mapped into part units; refuses non-finite geometry.
    pub fn add(
        &mut self,
        source: Source,
        curves: Vec<Curve>,
        closed: bool,
        map: &curve::Affine,
    ) -> Result<(), ImportError> {
        self.curve_count += curves.len();
        if self.curve_count > MAX_CURVES {
            return Err(ImportError::TooMuch {
                what: "curves after expanding blocks".to_owned(),
                max: MAX_CURVES,
            });
        }
        let curves: Vec<Curve> = curves.iter().map(|c| c.transformed(map)).collect();
        if curves.iter().any(|c| !c.is_finite()) {
            return Err(ImportError::BadEntity {
                entity: source.to_string(),
                problem: "a coordinate is not a finite number".to_owned(),
            });
        }
        self.sources.push(source);
        self.pieces.push(Piece {
            source: self.sources.len() - 1,
            curves,
            closed,
        });
        Ok(())
    }
}

/// A drawing's reader output: pieces and the units they were scaled to.
pub(crate) struct Read {
    pub pieces: Pieces,
    pub units: units::ResolvedUnits,
}

/// An imported part and what the import noticed on the way.
#[derive(Debug, Clone, PartialEq)]
pub struct Import {
    /// The part file: outline vertices, units, tolerance and the drawing record.
    pub spec: PartSpec,
    /// Things the user should know (a unit assumed, entities ignored, open chains inside).
    pub warnings: Vec<String>,
    /// The part the spec gives, validated once by the import.
    part: Part,
}

impl Import {
    /// The validated part.
    pub fn part(&self) -> &Part {
        &self.part
    }

    pub fn into_part(self) -> Part {
        self.part
    }
}

/// Read a drawing file: its format from its extension, at most [`MAX_DRAWING_BYTES`].
pub fn import_file(path: &Path, settings: &ImportSettings) -> Result<Import, ImportError> {
    let shown = path.display().to_string();
    let format = Format::of_path(path).ok_or_else(|| ImportError::UnknownFormat {
        path: shown.clone(),
    })?;
    let unreadable = |e: std::io::Error| ImportError::Unreadable {
        path: shown.clone(),
        reason: e.to_string(),
    };
    let bytes = std::fs::metadata(path).map_err(unreadable)?.len();
    if bytes > MAX_DRAWING_BYTES {
        return Err(ImportError::TooLarge {
            path: shown,
            bytes,
            max: MAX_DRAWING_BYTES,
        });
    }
    let data = std::fs::read(path).map_err(unreadable)?;
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or(shown);
    import_bytes(&data, format, &name, settings)
}

/// Import a drawing held in memory; `file_name` names it in the part and in messages.
pub fn import_bytes(
    data: &[u8],
    format: Format,
    file_name: &str,
    settings: &ImportSettings,
) -> Result<Import, ImportError> {
    settings.check()?;
    if data.len() as u64 > MAX_DRAWING_BYTES {
        return Err(ImportError::TooLarge {
            path: file_name.to_owned(),
            bytes: data.len() as u64,
            max: MAX_DRAWING_BYTES,
        });
    }
    let read = match format {
        Format::Dxf => dxf::read(data, file_name, settings)?,
        Format::Svg => svg::read(data, file_name, settings)?,
    };
    let mut warnings: Vec<String> = read.units.warning.iter().cloned().collect();
    warnings.extend(read.pieces.notes.iter().cloned());
    let outline = find_outline(
        read.pieces,
        settings,
        read.units.units.name(),
        &mut warnings,
    )?;
    let origin = DrawingOrigin {
        file: file_name.to_owned(),
        format: format.name().to_owned(),
        outline: outline.description.clone(),
        units_from: read.units.from.clone(),
        arc_tolerance: outline.tolerance,
        flattened_vertices: outline.polygon.points.len(),
        holes: outline.holes,
    };
    let spec = PartSpec {
        name: part_name(file_name),
        units: read.units.units.name().to_owned(),
        description: Some(format!(
            "imported from {file_name}: {}",
            outline.description
        )),
        vertices: outline.polygon.points.iter().map(|p| [p.x, p.y]).collect(),
        com: None,
        tolerance: settings.tolerance,
        gripper: None,
        drawing: Some(origin),
    };
    let part = check_outline(
        &spec,
        &outline.polygon,
        &outline.sources,
        &outline.description,
    )?;
    Ok(Import {
        spec,
        warnings,
        part,
    })
}

/// A part's name from its drawing's file name: the stem.
fn part_name(file_name: &str) -> String {
    let stem = Path::new(file_name)
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    if stem.trim().is_empty() {
        "part".to_owned()
    } else {
        stem
    }
}

/// The chosen outer loop, flattened to the arc tolerance, and its holes.
struct Outline {
    polygon: Polygon,
    sources: Vec<Source>,
    description: String,
    tolerance: f64,
    holes: Vec<DrawnHole>,
}

/// A loop flattened coarsely, for choosing: its polygon, area, and description.
struct Candidate {
    curves: Loop,
    polygon: Polygon,
    /// The polygon for point-in-polygon tests, and its box, built once.
    shape: geo::Polygon<f64>,
    bounds: ([f64; 2], [f64; 2]),
    area: f64,
    description: String,
}

/// What a set of entities is, for messages: one entity by its name, several by the first
/// ones, their count and (when they share it) their layer.
fn describe(indices: &[usize], sources: &[Source]) -> String {
    let mut distinct: Vec<usize> = indices.to_vec();
    distinct.sort_unstable();
    distinct.dedup();
    if let [one] = distinct[..] {
        return sources[one].to_string();
    }
    let named: Vec<String> = distinct
        .iter()
        .take(3)
        .map(|&i| {
            let s = &sources[i];
            Source {
                layer: None,
                block: None,
                ..s.clone()
            }
            .to_string()
        })
        .collect();
    let first = &sources[distinct[0]];
    let shared = |f: fn(&Source) -> &Option<String>| {
        distinct
            .iter()
            .all(|&i| f(&sources[i]) == f(first))
            .then(|| f(first).clone())
            .flatten()
    };
    let mut text = format!(
        "{} entities ({}{})",
        distinct.len(),
        named.join(", "),
        if distinct.len() > 3 { ", ..." } else { "" }
    );
    if let Some(layer) = shared(|s| &s.layer) {
        text.push_str(&format!(" on layer {layer}"));
    }
    if let Some(block) = shared(|s| &s.block) {
        text.push_str(&format!(" in block {block}"));
    }
    text
}

fn size_note((lo, hi): ([f64; 2], [f64; 2]), units: &str) -> String {
    format!("{:.4} x {:.4} {units}", hi[0] - lo[0], hi[1] - lo[1])
}

/// The drawing's extent: the diagonal of the box around every curve.
fn extent(pieces: &Pieces) -> f64 {
    let mut lo = [f64::INFINITY; 2];
    let mut hi = [f64::NEG_INFINITY; 2];
    for p in pieces
        .pieces
        .iter()
        .flat_map(|p| &p.curves)
        .flat_map(|c| c.hull())
    {
        lo = [lo[0].min(p.x), lo[1].min(p.y)];
        hi = [hi[0].max(p.x), hi[1].max(p.y)];
    }
    (hi[0] - lo[0]).hypot(hi[1] - lo[1])
}

/// Join, flatten coarsely, and choose the one outer loop: the loops inside it are its holes,
/// separate loops side by side are refused unless `--outline` picks one.
fn find_outline(
    pieces: Pieces,
    settings: &ImportSettings,
    units: &str,
    warnings: &mut Vec<String>,
) -> Result<Outline, ImportError> {
    let extent = extent(&pieces);
    if pieces.pieces.is_empty() || !(extent.is_finite() && extent > 0.0) {
        return Err(ImportError::NoOutline {
            layer: settings.layer.clone(),
            found: ": it draws no lines, arcs, polylines or curves".to_owned(),
        });
    }
    let gap = settings
        .join_gap
        .unwrap_or(DEFAULT_JOIN_GAP_FRACTION * extent);
    let sources = pieces.sources;
    let mut joined = loops::join(pieces.pieces, gap, &sources);
    if joined.zero_length + joined.duplicates > 0 {
        warnings.push(format!(
            "dropped {} zero-length and {} duplicate entities",
            joined.zero_length, joined.duplicates
        ));
    }
    // Fine enough to tell inside from outside near every edge, coarse enough to be quick.
    let coarse = 1e-4 * extent;
    let mut budget = Budget::new(MAX_FLATTENED_POINTS);
    let mut candidates = Vec::with_capacity(joined.loops.len());
    for curves in joined.loops {
        let polygon = loops::flatten(&curves.curves, coarse, gap, &mut budget)?;
        let indices: Vec<usize> = curves.curves.iter().map(|(_, s)| *s).collect();
        let area = polygon.signed_area().abs();
        candidates.push(Candidate {
            description: describe(&indices, &sources),
            shape: polygon.shape(),
            bounds: polygon.bounds(),
            curves,
            polygon,
            area,
        });
    }
    if candidates.is_empty() {
        if let Some(junction) = joined.junctions.drain(..).next() {
            return Err(junction);
        }
        return Err(match joined.open.first() {
            Some(chain) => open_chain_error(chain, &joined.open, &sources, gap),
            None => ImportError::NoOutline {
                layer: settings.layer.clone(),
                found: String::new(),
            },
        });
    }
    // Largest first: a loop can only lie inside a larger one.
    candidates.sort_by(|a, b| b.area.total_cmp(&a.area));
    let chosen = choose(&candidates, settings, &sources, units)?;
    let outline = &candidates[chosen];
    let holes: Vec<usize> = (0..candidates.len())
        .filter(|&j| j != chosen && inside(&candidates[j], outline))
        .collect();
    // Where no outline was named, an open chain or a junction outside the chosen loop may be
    // the real part drawn badly: refuse rather than plan the wrong loop. A named outline is
    // the user's choice, and what lies beyond it is not the part.
    let named = settings.outline.is_some();
    if !named && let Some(junction) = joined.junctions.drain(..).next() {
        return Err(junction);
    }
    let mut inside_count = 0;
    for chain in &joined.open {
        let mut points = loops::flatten(&chain.curves, coarse, gap, &mut budget)?.points;
        points.push(chain.end());
        if points.iter().all(|&p| loops::contains(&outline.shape, p)) {
            inside_count += 1;
        } else if !named {
            return Err(open_chain_error(chain, &joined.open, &sources, gap));
        }
    }
    if inside_count > 0 {
        warnings.push(format!(
            "ignored {inside_count} open chains inside the outline (centre lines, construction lines)"
        ));
    }
    let beyond = joined.open.len() - inside_count + joined.junctions.len();
    if beyond > 0 {
        warnings.push(format!(
            "ignored {beyond} open chains and junctions outside the named outline"
        ));
    }
    let others = candidates.len() - 1 - holes.len();
    if others > 0 {
        warnings.push(format!(
            "ignored {others} closed outlines outside the chosen one"
        ));
    }
    flatten_outline(outline, &candidates, &holes, settings, gap, &sources)
}

/// Whether loop `inner` lies inside loop `outer` (loops of a valid drawing do not cross, so
/// one vertex tells).
fn inside(inner: &Candidate, outer: &Candidate) -> bool {
    if inner.area >= outer.area {
        return false;
    }
    let ((ilo, ihi), (olo, ohi)) = (inner.bounds, outer.bounds);
    let boxed = ilo[0] >= olo[0] && ilo[1] >= olo[1] && ihi[0] <= ohi[0] && ihi[1] <= ohi[1];
    boxed
        && inner
            .polygon
            .points
            .first()
            .is_some_and(|&p| loops::contains(&outer.shape, p))
}

/// The index of the outline among the candidates (largest first).
fn choose(
    candidates: &[Candidate],
    settings: &ImportSettings,
    sources: &[Source],
    units: &str,
) -> Result<usize, ImportError> {
    let listed = |indices: &[usize]| -> Vec<String> {
        indices
            .iter()
            .map(|&i| {
                let c = &candidates[i];
                format!("{} ({})", c.description, size_note(c.bounds, units))
            })
            .collect()
    };
    let named: Vec<usize> = match &settings.outline {
        Some(id) => {
            let named: Vec<usize> = (0..candidates.len())
                .filter(|&i| {
                    candidates[i]
                        .curves
                        .curves
                        .iter()
                        .any(|(_, s)| sources[*s].is_named(id))
                })
                .collect();
            if named.is_empty() {
                return Err(ImportError::OutlineNotFound {
                    id: id.clone(),
                    candidates: listed(&(0..candidates.len()).collect::<Vec<_>>()),
                });
            }
            named
        }
        None => (0..candidates.len()).collect(),
    };
    let outer: Vec<usize> = named
        .iter()
        .copied()
        .filter(|&i| {
            !named
                .iter()
                .any(|&j| j != i && inside(&candidates[i], &candidates[j]))
        })
        .collect();
    match outer[..] {
        [one] => Ok(one),
        _ => Err(ImportError::SeveralOutlines {
            candidates: listed(&outer),
        }),
    }
}

fn open_chain_error(
    chain: &loops::OpenChain,
    all: &[loops::OpenChain],
    sources: &[Source],
    gap: f64,
) -> ImportError {
    let end = chain.end();
    let nearest = all
        .iter()
        .flat_map(|c| {
            [
                (c.start(), c.curves[0].1),
                (c.end(), c.curves[c.curves.len() - 1].1),
            ]
        })
        .filter(|(p, _)| (p - end).norm() > gap)
        .map(|(p, s)| ((p - end).norm(), s))
        .min_by(|a, b| a.0.total_cmp(&b.0))
        .map(|(d, s)| (d, sources[s].to_string()));
    ImportError::OpenChain {
        count: chain.curves.len(),
        first: sources[chain.curves[0].1].to_string(),
        last: sources[chain.curves[chain.curves.len() - 1].1].to_string(),
        at: At([end.x, end.y]),
        nearest,
        gap,
    }
}

/// R_max of a polygon: the largest distance from its area centroid to a vertex.
fn r_max(points: &[Point]) -> f64 {
    let centroid = grasp_core::geometry::area_centroid(points);
    points
        .iter()
        .map(|p| (p - centroid).norm())
        .fold(0.0, f64::max)
}

fn flatten_outline(
    outline: &Candidate,
    candidates: &[Candidate],
    holes: &[usize],
    settings: &ImportSettings,
    gap: f64,
    sources: &[Source],
) -> Result<Outline, ImportError> {
    let tolerance = settings
        .arc_tolerance
        .unwrap_or(DEFAULT_ARC_TOLERANCE_FRACTION * r_max(&outline.polygon.points));
    let mut budget = Budget::new(MAX_FLATTENED_POINTS);
    let polygon = loops::flatten(&outline.curves.curves, tolerance, gap, &mut budget)?;
    let mut drawn_holes = Vec::with_capacity(holes.len());
    for &h in holes {
        let hole = loops::flatten(&candidates[h].curves.curves, tolerance, gap, &mut budget)?;
        drawn_holes.push(DrawnHole {
            source: candidates[h].description.clone(),
            area: hole.signed_area().abs(),
        });
    }
    let edge_sources = polygon
        .sources
        .iter()
        .map(|&s| sources[s].clone())
        .collect();
    Ok(Outline {
        polygon,
        sources: edge_sources,
        description: outline.description.clone(),
        tolerance,
        holes: drawn_holes,
    })
}

/// Check the outline as any part is checked, naming the entities where it fails: the part.
fn check_outline(
    spec: &PartSpec,
    polygon: &Polygon,
    edge_sources: &[Source],
    description: &str,
) -> Result<Part, ImportError> {
    if polygon.points.len() > MAX_VERTICES {
        return Err(ImportError::TooManyVertices {
            outline: description.to_owned(),
            count: polygon.points.len(),
            tolerance: spec.drawing.as_ref().map_or(0.0, |d| d.arc_tolerance),
            max: MAX_VERTICES,
        });
    }
    let problem = match Part::from_spec(spec.clone()) {
        Ok(part) => return Ok(part),
        Err(InvalidPart::SelfIntersection { first, second }) => {
            let p = polygon.points[first];
            format!(
                "crosses itself near {}: {} and {} intersect",
                At([p.x, p.y]),
                edge_sources[first],
                edge_sources[second]
            )
        }
        Err(InvalidPart::TooFewVertices { .. } | InvalidPart::ZeroArea) => {
            "has zero area".to_owned()
        }
        Err(other) => other.to_string(),
    };
    Err(ImportError::InvalidOutline {
        outline: description.to_owned(),
        problem,
    })
}
