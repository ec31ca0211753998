//! The DXF reader, on the `dxf` crate (R12 through current versions, ASCII and binary): model
//! space entities into pieces of exact curves, blocks expanded through their inserts, every
//! entity's own coordinate system applied, and the drawing scaled to part units.

use std::collections::HashMap;
use std::f64::consts::TAU;
use std::io::Cursor;

use dxf::entities::{Entity, EntityType, LwPolyline, Polyline};
use dxf::enums::Units as DxfUnits;
use dxf::{Block, Drawing};
use grasp_core::geometry::{Point, Vector};

use crate::curve::{Affine, Curve, Spline};
use crate::error::ImportError;
use crate::units::{self, StatedUnit};
use crate::{ImportSettings, Pieces, Read, Source};

/// Blocks nest at most this deep (AutoCAD itself has no limit, real drawings a handful).
const MAX_BLOCK_DEPTH: usize = 32;

/// An insert's array (MINSERT) may repeat its block at most this many times.
const MAX_ARRAY_COPIES: usize = 10_000;

pub(crate) fn read(
    data: &[u8],
    file_name: &str,
    settings: &ImportSettings,
) -> Result<Read, ImportError> {
    let not_dxf = |reason: String| ImportError::NotDxf {
        path: file_name.to_owned(),
        reason,
    };
    // The parser is third-party code run on untrusted bytes: a panic in it is a bad file.
    let loaded = std::panic::catch_unwind(|| Drawing::load(&mut Cursor::new(data)))
        .map_err(|_| not_dxf("the DXF parser failed on it".to_owned()))?;
    let drawing = loaded.map_err(|e| not_dxf(e.to_string()))?;
    let units = units::resolve(
        stated_unit(drawing.header.default_drawing_units),
        settings.units,
        "$INSUNITS",
    );
    let blocks: HashMap<String, &Block> = drawing
        .blocks()
        .map(|b| (b.name.to_ascii_uppercase(), b))
        .collect();
    let hidden: Vec<String> = drawing
        .layers()
        .filter(|l| !l.is_layer_on)
        .map(|l| l.name.to_ascii_uppercase())
        .collect();
    let mut reader = Reader {
        blocks,
        hidden,
        layer: settings.layer.as_ref().map(|l| l.to_ascii_uppercase()),
        pieces: Pieces::default(),
        ignored: HashMap::new(),
        stack: Vec::new(),
    };
    let scale = Affine::scaling(units.scale, units.scale);
    let model_space = drawing.entities().filter(|e| !e.common.is_in_paper_space);
    reader.walk(model_space, &scale, None)?;
    let mut ignored: Vec<(&str, usize)> = reader.ignored.iter().map(|(k, v)| (*k, *v)).collect();
    ignored.sort();
    if !ignored.is_empty() {
        let list: Vec<String> = ignored.iter().map(|(k, n)| format!("{n} {k}")).collect();
        reader.pieces.notes.push(format!(
            "ignored annotation and construction entities: {}",
            list.join(", ")
        ));
    }
    Ok(Read {
        pieces: reader.pieces,
        units,
    })
}

/// `$INSUNITS`: a stated unit, or none for unitless (0) and R12 files, which lack the variable.
fn stated_unit(units: DxfUnits) -> Option<StatedUnit> {
    use DxfUnits::*;
    let unit = match units {
        Unitless => return None,
        Inches => StatedUnit::imperial("in", 0.0254),
        Feet => StatedUnit::imperial("ft", 0.3048),
        Miles => StatedUnit::imperial("mi", 1609.344),
        Millimeters => StatedUnit::metric("mm", 1e-3),
        Centimeters => StatedUnit::metric("cm", 1e-2),
        Meters => StatedUnit::metric("m", 1.0),
        Kilometers => StatedUnit::metric("km", 1e3),
        Microinches => StatedUnit::imperial("microinch", 0.0254e-6),
        Mils => StatedUnit::imperial("mil", 0.0254e-3),
        Yards => StatedUnit::imperial("yd", 0.9144),
        Angstroms => StatedUnit::metric("angstrom", 1e-10),
        Nanometers => StatedUnit::metric("nm", 1e-9),
        Microns => StatedUnit::metric("um", 1e-6),
        Decimeters => StatedUnit::metric("dm", 0.1),
        Decameters => StatedUnit::metric("dam", 10.0),
        Hectometers => StatedUnit::metric("hm", 100.0),
        Gigameters => StatedUnit::metric("Gm", 1e9),
        AstronomicalUnits => StatedUnit::metric("au", 1.495_978_707e11),
        LightYears => StatedUnit::metric("ly", 9.460_730_472_580_8e15),
        Parsecs => StatedUnit::metric("pc", 3.085_677_581_49e16),
        USSurveyFeet => StatedUnit::imperial("US survey ft", 1200.0 / 3937.0),
        USSurveyInch => StatedUnit::imperial("US survey in", 100.0 / 3937.0),
        USSurveyYard => StatedUnit::imperial("US survey yd", 3600.0 / 3937.0),
        USSurveyMile => StatedUnit::imperial("US survey mi", 6_336_000.0 / 3937.0),
    };
    Some(unit)
}

struct Reader<'d> {
    blocks: HashMap<String, &'d Block>,
    /// Layers turned off: what they hold is not drawn, so not part of the outline.
    hidden: Vec<String>,
    /// `--layer`, upper-cased (DXF layer names compare without case).
    layer: Option<String>,
    pieces: Pieces,
    ignored: HashMap<&'static str, usize>,
    /// The blocks being expanded, outermost first.
    stack: Vec<String>,
}

/// The insert an entity is expanded through: its block, and its layer (which block entities on
/// layer 0 take).
#[derive(Clone, Copy)]
struct Context<'a> {
    block: &'a str,
    layer: &'a str,
}

impl<'d> Reader<'d> {
    fn walk<'e>(
        &mut self,
        entities: impl Iterator<Item = &'e Entity>,
        map: &Affine,
        context: Option<Context<'_>>,
    ) -> Result<(), ImportError> {
        for entity in entities {
            let layer = match context {
                Some(c) if entity.common.layer == "0" => c.layer,
                _ => entity.common.layer.as_str(),
            };
            if self.hidden.contains(&layer.to_ascii_uppercase()) {
                continue;
            }
            let source = Source {
                kind: kind_name(&entity.specific).to_owned(),
                handle: Some(format!("{:X}", entity.common.handle.0)),
                layer: Some(layer.to_owned()),
                block: context.map(|c| c.block.to_owned()),
                ids: Vec::new(),
            };
            if let EntityType::Insert(insert) = &entity.specific {
                self.insert(insert, map, &source, layer)?;
                continue;
            }
            let selected = self
                .layer
                .as_ref()
                .is_none_or(|l| l == &layer.to_ascii_uppercase());
            if selected {
                self.entity(entity, map, source)?;
            }
        }
        Ok(())
    }

    fn entity(&mut self, entity: &Entity, map: &Affine, source: Source) -> Result<(), ImportError> {
        let bad = |problem: &str| ImportError::BadEntity {
            entity: source.to_string(),
            problem: problem.to_owned(),
        };
        let (curves, closed, ocs) = match &entity.specific {
            EntityType::Line(line) => (
                vec![Curve::Line {
                    from: xy(&line.p1),
                    to: xy(&line.p2),
                }],
                false,
                None,
            ),
            EntityType::Arc(arc) => {
                if arc.radius.is_nan() || arc.radius <= 0.0 {
                    return Err(bad("its radius is not positive"));
                }
                let start = arc.start_angle.to_radians();
                // Counter-clockwise from start to end, across 0 degrees when end < start.
                let sweep = (arc.end_angle - arc.start_angle)
                    .rem_euclid(360.0)
                    .to_radians();
                let curve = Curve::circular_arc(xy(&arc.center), arc.radius, start, sweep);
                (vec![curve], false, Some(&arc.normal))
            }
            EntityType::Circle(circle) => {
                if circle.radius.is_nan() || circle.radius <= 0.0 {
                    return Err(bad("its radius is not positive"));
                }
                let curve = Curve::circular_arc(xy(&circle.center), circle.radius, 0.0, TAU);
                (vec![curve], true, Some(&circle.normal))
            }
            EntityType::Ellipse(ellipse) => {
                (vec![ellipse_curve(ellipse).map_err(&bad)?], false, None)
            }
            EntityType::LwPolyline(polyline) => {
                let (curves, closed) = lwpolyline_curves(polyline);
                (curves, closed, Some(&polyline.extrusion_direction))
            }
            EntityType::Polyline(polyline) => {
                if polyline.is_3d_polygon_mesh() || polyline.is_polyface_mesh() {
                    return Err(ImportError::Unsupported {
                        entity: source.to_string(),
                        why: "a polygon or polyface mesh is a surface, not an outline".to_owned(),
                    });
                }
                let (curves, closed) = polyline_curves(polyline);
                let ocs = (!polyline.is_3d_polyline()).then_some(&polyline.normal);
                (curves, closed, ocs)
            }
            EntityType::Spline(spline) => (
                vec![spline_curve(spline).map_err(|p| bad(&p))?],
                false,
                None,
            ),
            other => {
                match outline_changing(other) {
                    Some(why) => {
                        return Err(ImportError::Unsupported {
                            entity: source.to_string(),
                            why: why.to_owned(),
                        });
                    }
                    None => *self.ignored.entry(kind_name(other)).or_default() += 1,
                }
                return Ok(());
            }
        };
        let map = match ocs {
            Some(normal) => ocs_map(normal, &source)?.then(map),
            None => *map,
        };
        self.pieces.add(source, curves, closed, &map)
    }

    fn insert(
        &mut self,
        insert: &dxf::entities::Insert,
        map: &Affine,
        source: &Source,
        layer: &str,
    ) -> Result<(), ImportError> {
        let name = insert.name.to_ascii_uppercase();
        let block = *self
            .blocks
            .get(&name)
            .ok_or_else(|| ImportError::MissingBlock {
                insert: source.to_string(),
                block: insert.name.clone(),
            })?;
        if self.stack.contains(&name) || self.stack.len() >= MAX_BLOCK_DEPTH {
            return Err(ImportError::BlockCycle {
                block: insert.name.clone(),
            });
        }
        let columns = usize::try_from(insert.column_count.max(1)).unwrap_or(1);
        let rows = usize::try_from(insert.row_count.max(1)).unwrap_or(1);
        if columns * rows > MAX_ARRAY_COPIES {
            return Err(ImportError::TooMuch {
                what: format!(
                    "{source} repeats block {:?} {columns} x {rows} times",
                    insert.name
                ),
                max: MAX_ARRAY_COPIES,
            });
        }
        let ocs = ocs_map(&insert.extrusion_direction, source)?;
        let rotation = insert.rotation.to_radians();
        // Block coordinates: about the base point, scaled, rotated, then placed (each array copy
        // offset along the rotated columns and rows), in the insert's coordinate system.
        let local = Affine::translation(-xy(&block.base_point).coords)
            .then(&Affine::scaling(
                insert.x_scale_factor,
                insert.y_scale_factor,
            ))
            .then(&Affine::rotation(rotation));
        self.stack.push(name);
        for row in 0..rows {
            for column in 0..columns {
                let offset = Affine::rotation(rotation).apply_vector(Vector::new(
                    column as f64 * insert.column_spacing,
                    row as f64 * insert.row_spacing,
                ));
                let placed = local
                    .then(&Affine::translation(xy(&insert.location).coords + offset))
                    .then(&ocs)
                    .then(map);
                if !placed.is_finite() {
                    return Err(ImportError::BadEntity {
                        entity: source.to_string(),
                        problem: "its placement is not finite".to_owned(),
                    });
                }
                let context = Context {
                    block: &block.name,
                    layer,
                };
                self.walk(block.entities.iter(), &placed, Some(context))?;
            }
        }
        self.stack.pop();
        Ok(())
    }
}

fn xy(p: &dxf::Point) -> Point {
    Point::new(p.x, p.y)
}

/// The map from an entity's object coordinate system (OCS) to the drawing's: the identity for
/// a normal of +Z, a mirror in x for -Z (the DXF arbitrary-axis rule gives X = -x, Y = y); an
/// entity with a tilted normal is not in the plane of the part and is refused.
fn ocs_map(normal: &dxf::Vector, source: &Source) -> Result<Affine, ImportError> {
    let length = (normal.x * normal.x + normal.y * normal.y + normal.z * normal.z).sqrt();
    if length.is_nan() || length <= 0.0 {
        return Ok(Affine::IDENTITY);
    }
    let (nx, ny, nz) = (normal.x / length, normal.y / length, normal.z / length);
    let flat = nx.abs() < 1e-9 && ny.abs() < 1e-9;
    match (flat, nz > 0.0) {
        (true, true) => Ok(Affine::IDENTITY),
        (true, false) => Ok(Affine::scaling(-1.0, 1.0)),
        (false, _) => Err(ImportError::Unsupported {
            entity: source.to_string(),
            why: "it is not drawn in the XY plane (its extrusion direction is not +-Z)".to_owned(),
        }),
    }
}

fn lwpolyline_curves(polyline: &LwPolyline) -> (Vec<Curve>, bool) {
    let vertices: Vec<(Point, f64)> = polyline
        .vertices
        .iter()
        .map(|v| (Point::new(v.x, v.y), v.bulge))
        .collect();
    bulged_curves(&vertices, polyline.is_closed())
}

fn polyline_curves(polyline: &Polyline) -> (Vec<Curve>, bool) {
    // A spline-fit polyline lists its frame (control points) beside the fitted vertices it
    // draws: only the drawn ones make the outline.
    let vertices: Vec<(Point, f64)> = polyline
        .vertices()
        .filter(|v| !v.is_spline_frame_control_point())
        .map(|v| (xy(&v.location), v.bulge))
        .collect();
    bulged_curves(&vertices, polyline.is_closed())
}

/// Segments between consecutive vertices, each an arc where its start vertex has a bulge; a
/// closed polyline's last vertex runs back to its first.
fn bulged_curves(vertices: &[(Point, f64)], closed: bool) -> (Vec<Curve>, bool) {
    let n = vertices.len();
    let segments = if closed { n } else { n.saturating_sub(1) };
    let curves = (0..segments)
        .map(|i| {
            let (from, bulge) = vertices[i];
            let (to, _) = vertices[(i + 1) % n];
            Curve::bulge(from, to, bulge)
        })
        .collect();
    (curves, closed)
}

fn ellipse_curve(ellipse: &dxf::entities::Ellipse) -> Result<Curve, &'static str> {
    let major = Vector::new(ellipse.major_axis.x, ellipse.major_axis.y);
    let ratio = ellipse.minor_axis_ratio;
    if !(major.norm() > 0.0 && ratio > 0.0 && ratio <= 1.0 + 1e-9) {
        return Err(
            "its axes are not a proper ellipse (zero major axis, or minor ratio outside (0, 1])",
        );
    }
    let n = &ellipse.normal;
    if n.x.abs() > 1e-9 || n.y.abs() > 1e-9 {
        return Err("it is not drawn in the XY plane");
    }
    // The minor axis is the normal crossed with the major axis: a quarter turn of it, counter-
    // clockwise seen from +Z, clockwise when the normal points down.
    let turn = if n.z < 0.0 { -1.0 } else { 1.0 };
    let minor = Vector::new(-major.y, major.x) * (ratio * turn);
    // Files round 2 pi to 12 digits, a hair above or below it: an ellipse whose ends (nearly)
    // meet is whole.
    let mut sweep = (ellipse.end_parameter - ellipse.start_parameter).rem_euclid(TAU);
    if sweep < 1e-9 || TAU - sweep < 1e-9 {
        sweep = TAU;
    }
    Ok(Curve::Conic {
        center: xy(&ellipse.center),
        u: major,
        v: minor,
        start: ellipse.start_parameter,
        sweep,
    })
}

fn spline_curve(spline: &dxf::entities::Spline) -> Result<Curve, String> {
    if spline.control_points.is_empty() {
        return Err(if spline.fit_points.is_empty() {
            "it has no control points".to_owned()
        } else {
            "it gives fit points only, without control points: re-save it with control points"
                .to_owned()
        });
    }
    let degree =
        usize::try_from(spline.degree_of_curve).map_err(|_| "its degree is negative".to_owned())?;
    let points = spline.control_points.iter().map(xy).collect();
    Spline::new(
        degree,
        spline.knot_values.clone(),
        points,
        spline.weight_values.clone(),
    )
    .map(|s| Curve::Spline(Box::new(s)))
    .map_err(|e| e.to_string())
}

/// Entities that fill or bound area and that the reader cannot turn into an outline: an
/// import that skipped them could plan the wrong part, so it is refused.
fn outline_changing(entity: &EntityType) -> Option<&'static str> {
    match entity {
        EntityType::Solid(_) | EntityType::Trace(_) => Some("a filled SOLID or TRACE"),
        EntityType::Face3D(_) => Some("a 3D face"),
        EntityType::Solid3D(_) | EntityType::Body(_) | EntityType::Region(_) => {
            Some("an ACIS solid, body or region")
        }
        EntityType::MLine(_) => Some("a multiline"),
        EntityType::ProxyEntity(_) => Some("a proxy entity of another application"),
        _ => None,
    }
}

fn kind_name(entity: &EntityType) -> &'static str {
    match entity {
        EntityType::Line(_) => "LINE",
        EntityType::Arc(_) => "ARC",
        EntityType::Circle(_) => "CIRCLE",
        EntityType::Ellipse(_) => "ELLIPSE",
        EntityType::LwPolyline(_) => "LWPOLYLINE",
        EntityType::Polyline(_) => "POLYLINE",
        EntityType::Spline(_) => "SPLINE",
        EntityType::Insert(_) => "INSERT",
        EntityType::Solid(_) => "SOLID",
        EntityType::Trace(_) => "TRACE",
        EntityType::Face3D(_) => "3DFACE",
        EntityType::Solid3D(_) => "3DSOLID",
        EntityType::Body(_) => "BODY",
        EntityType::Region(_) => "REGION",
        EntityType::MLine(_) => "MLINE",
        EntityType::ProxyEntity(_) => "ACAD_PROXY_ENTITY",
        EntityType::Text(_) => "TEXT",
        EntityType::MText(_) => "MTEXT",
        EntityType::RotatedDimension(_)
        | EntityType::RadialDimension(_)
        | EntityType::DiameterDimension(_)
        | EntityType::AngularThreePointDimension(_)
        | EntityType::OrdinateDimension(_) => "DIMENSION",
        EntityType::Leader(_) => "LEADER",
        EntityType::ModelPoint(_) => "POINT",
        EntityType::Attribute(_) => "ATTRIB",
        EntityType::AttributeDefinition(_) => "ATTDEF",
        EntityType::Ray(_) => "RAY",
        EntityType::XLine(_) => "XLINE",
        EntityType::Image(_) => "IMAGE",
        EntityType::Wipeout(_) => "WIPEOUT",
        EntityType::Tolerance(_) => "TOLERANCE",
        EntityType::Helix(_) => "HELIX",
        _ => "other",
    }
}
