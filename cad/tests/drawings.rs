//! Drawings the tests make, one per entity kind and rule: DXF written with the `dxf` crate, SVG
//! as text, each imported and checked against geometry known in closed form.

// The dxf crate's entities are built as its own examples build them: a default, then fields.
#![allow(clippy::field_reassign_with_default)]

use std::f64::consts::PI;

use dxf::entities::{
    Arc, Circle, Ellipse, Entity, EntityType, Insert, Line, LwPolyline, Polyline, Solid, Spline,
    Vertex,
};
use dxf::enums::{AcadVersion, Units as DxfUnits};
use dxf::{Block, Drawing, LwPolylineVertex, Point as DxfPoint};
use grasp_cad::{Format, ImportError, ImportSettings, Units, import_bytes};
use grasp_core::geometry::signed_area;
use grasp_core::part::Part;
use proptest::prelude::*;

fn p(x: f64, y: f64) -> DxfPoint {
    DxfPoint::new(x, y, 0.0)
}

fn on_layer(specific: EntityType, layer: &str) -> Entity {
    let mut entity = Entity::new(specific);
    entity.common.layer = layer.to_owned();
    entity
}

fn lwpolyline(points: &[(f64, f64, f64)], closed: bool) -> EntityType {
    let mut polyline = LwPolyline::default();
    polyline.vertices = points
        .iter()
        .map(|&(x, y, bulge)| LwPolylineVertex {
            x,
            y,
            bulge,
            ..Default::default()
        })
        .collect();
    polyline.set_is_closed(closed);
    EntityType::LwPolyline(polyline)
}

fn drawing(entities: Vec<Entity>, units: DxfUnits) -> Drawing {
    let mut drawing = Drawing::new();
    drawing.header.version = AcadVersion::R2018;
    drawing.header.default_drawing_units = units;
    for entity in entities {
        drawing.add_entity(entity);
    }
    drawing
}

fn dxf_bytes(drawing: &Drawing) -> Vec<u8> {
    let mut bytes = Vec::new();
    drawing.save(&mut bytes).expect("writes DXF");
    bytes
}

fn import_dxf(
    drawing: &Drawing,
    settings: &ImportSettings,
) -> Result<grasp_cad::Import, ImportError> {
    import_bytes(&dxf_bytes(drawing), Format::Dxf, "test.dxf", settings)
}

fn part(drawing: &Drawing) -> Part {
    import_dxf(drawing, &ImportSettings::default())
        .expect("imports")
        .into_part()
}

fn bounds(part: &Part) -> [f64; 4] {
    let xs = part.vertices().iter().map(|v| v.x);
    let ys = part.vertices().iter().map(|v| v.y);
    [
        xs.clone().fold(f64::INFINITY, f64::min),
        ys.clone().fold(f64::INFINITY, f64::min),
        xs.fold(f64::NEG_INFINITY, f64::max),
        ys.fold(f64::NEG_INFINITY, f64::max),
    ]
}

/// Flattened vertices lie on the curve, so the box around them is the curve's within the chord
/// error (an extreme point between two vertices is cut off by at most that).
fn assert_bounds_near(part: &Part, want: [f64; 4]) {
    let tolerance = part.drawing().expect("from a drawing").arc_tolerance;
    let got = bounds(part);
    for (g, w) in got.iter().zip(want) {
        assert!(
            (g - w).abs() <= tolerance * (1.0 + 1e-9),
            "{got:?} vs {want:?}"
        );
    }
}

/// Flattening inscribes chords: the area falls short of the curve's by at most the perimeter
/// times the chord error, and never exceeds it for a convex curve.
fn assert_area_near(part: &Part, exact: f64, perimeter: f64) {
    let tolerance = part.drawing().expect("from a drawing").arc_tolerance;
    let area = part.area();
    assert!(
        (area - exact).abs() <= perimeter * tolerance + 1e-9 * exact,
        "area {area} vs exact {exact} (tolerance {tolerance}, perimeter {perimeter})"
    );
}

/// A 60 x 40 rectangle with corners rounded to radius 5 by bulges, centred on the origin.
fn rounded_rectangle(bulge_sign: f64) -> EntityType {
    let b = bulge_sign * (PI / 8.0).tan();
    lwpolyline(
        &[
            (-25.0, -20.0, 0.0),
            (25.0, -20.0, b),
            (30.0, -15.0, 0.0),
            (30.0, 15.0, b),
            (25.0, 20.0, 0.0),
            (-25.0, 20.0, b),
            (-30.0, 15.0, 0.0),
            (-30.0, -15.0, b),
        ],
        true,
    )
}

#[test]
fn a_polyline_with_bulges_is_a_rounded_rectangle() {
    let part = part(&drawing(
        vec![Entity::new(rounded_rectangle(1.0))],
        DxfUnits::Millimeters,
    ));
    assert_eq!(
        bounds(&part).map(|v| (v * 1e9).round() / 1e9),
        [-30.0, -20.0, 30.0, 20.0]
    );
    let exact = 60.0 * 40.0 - (4.0 - PI) * 25.0;
    assert_area_near(&part, exact, 200.0);
    assert_eq!(part.units(), "mm");
    let drawing = part.drawing().expect("recorded");
    assert_eq!(drawing.units_from, "$INSUNITS (mm)");
    assert!(drawing.flattened_vertices > 8, "arcs are flattened");
}

#[test]
fn a_negative_bulge_turns_the_arcs_the_other_way() {
    // Clockwise bulges on a counter-clockwise outline cut the corners inwards: the area loses
    // the corner squares and the quarter discs beside them.
    let part = part(&drawing(
        vec![Entity::new(rounded_rectangle(-1.0))],
        DxfUnits::Millimeters,
    ));
    // Each corner loses a quarter disc about the rectangle's corner.
    let exact = 60.0 * 40.0 - PI * 25.0;
    assert_area_near(&part, exact, 220.0);
}

/// A stadium: two lines and two half-circle ARCs, the left one crossing 0 degrees... no: the
/// right one runs from 270 to 90 degrees, across 0.
fn stadium(arc_layer: &str) -> Vec<Entity> {
    vec![
        Entity::new(EntityType::Line(Line::new(p(-20.0, -10.0), p(20.0, -10.0)))),
        on_layer(
            EntityType::Arc(Arc::new(p(20.0, 0.0), 10.0, 270.0, 90.0)),
            arc_layer,
        ),
        // Drawn the other way round: chains join end to end whichever way a piece runs.
        Entity::new(EntityType::Line(Line::new(p(-20.0, 10.0), p(20.0, 10.0)))),
        on_layer(
            EntityType::Arc(Arc::new(p(-20.0, 0.0), 10.0, 90.0, 270.0)),
            arc_layer,
        ),
    ]
}

#[test]
fn lines_and_arcs_join_into_a_loop_and_arc_angles_wrap_round() {
    let part = part(&drawing(stadium("0"), DxfUnits::Millimeters));
    assert_bounds_near(&part, [-30.0, -10.0, 30.0, 10.0]);
    assert_area_near(&part, 40.0 * 20.0 + PI * 100.0, 80.0 + 2.0 * PI * 10.0);
    assert!(
        part.drawing()
            .expect("recorded")
            .outline
            .starts_with("4 entities")
    );
}

#[test]
fn circles_ellipses_and_splines_are_flattened_to_the_chord_error() {
    let circle = part(&drawing(
        vec![Entity::new(EntityType::Circle(Circle::new(
            p(5.0, 5.0),
            20.0,
        )))],
        DxfUnits::Millimeters,
    ));
    assert_area_near(&circle, PI * 400.0, 2.0 * PI * 20.0);
    let tolerance = 0.002 * 20.0;
    assert!(
        (circle.drawing().expect("recorded").arc_tolerance - tolerance).abs() < 1e-3 * tolerance
    );

    let mut ellipse = Ellipse::default();
    ellipse.center = p(0.0, 0.0);
    ellipse.major_axis = dxf::Vector::new(0.0, 30.0, 0.0);
    ellipse.minor_axis_ratio = 0.5;
    let ellipse = part(&drawing(
        vec![Entity::new(EntityType::Ellipse(ellipse))],
        DxfUnits::Millimeters,
    ));
    assert_bounds_near(&ellipse, [-15.0, -30.0, 15.0, 30.0]);
    assert_area_near(&ellipse, PI * 30.0 * 15.0, 2.0 * PI * 30.0);

    // A rational quadratic B-spline drawing a whole circle of radius 10 exactly.
    let w = std::f64::consts::FRAC_1_SQRT_2;
    let mut spline = Spline::default();
    spline.degree_of_curve = 2;
    spline.set_is_closed(true);
    spline.set_is_rational(true);
    spline.knot_values = vec![0.0, 0.0, 0.0, 1.0, 1.0, 2.0, 2.0, 3.0, 3.0, 4.0, 4.0, 4.0];
    spline.control_points = [
        (10.0, 0.0),
        (10.0, 10.0),
        (0.0, 10.0),
        (-10.0, 10.0),
        (-10.0, 0.0),
        (-10.0, -10.0),
        (0.0, -10.0),
        (10.0, -10.0),
        (10.0, 0.0),
    ]
    .iter()
    .map(|&(x, y)| p(x, y))
    .collect();
    spline.weight_values = vec![1.0, w, 1.0, w, 1.0, w, 1.0, w, 1.0];
    let spline = part(&drawing(
        vec![Entity::new(EntityType::Spline(spline))],
        DxfUnits::Millimeters,
    ));
    assert_area_near(&spline, PI * 100.0, 2.0 * PI * 10.0);
    for v in spline.vertices() {
        assert!(
            (v.coords.norm() - 10.0).abs() < 1e-9,
            "flattened points lie on the curve"
        );
    }
}

fn block_drawing(insert: Insert, base: (f64, f64)) -> Drawing {
    let mut drawing = drawing(vec![], DxfUnits::Millimeters);
    let mut block = Block::default();
    block.name = "BRACKET".to_owned();
    block.base_point = p(base.0, base.1);
    block.entities = vec![Entity::new(lwpolyline(
        &[
            (0.0, 0.0, 0.0),
            (40.0, 0.0, 0.0),
            (40.0, 10.0, 0.0),
            (10.0, 10.0, 0.0),
            (10.0, 30.0, 0.0),
            (0.0, 30.0, 0.0),
        ],
        true,
    ))];
    drawing.add_block(block);
    drawing.add_entity(Entity::new(EntityType::Insert(insert)));
    drawing
}

#[test]
fn an_inserted_block_is_scaled_rotated_and_placed() {
    let mut insert = Insert::default();
    insert.name = "BRACKET".to_owned();
    insert.location = p(100.0, 50.0);
    insert.x_scale_factor = 2.0;
    insert.y_scale_factor = 2.0;
    insert.rotation = 90.0;
    // About the base point (10, 0): x' = -2 y, y' = 2 (x - 10), then placed at (100, 50).
    let placed = part(&block_drawing(insert.clone(), (10.0, 0.0)));
    assert_eq!(
        bounds(&placed).map(|v| (v * 1e9).round() / 1e9),
        [40.0, 30.0, 100.0, 110.0]
    );
    assert!((placed.area() - 4.0 * (40.0 * 10.0 + 10.0 * 20.0)).abs() < 1e-9);
    assert!(
        placed
            .drawing()
            .expect("recorded")
            .outline
            .contains("in block BRACKET")
    );

    // A mirrored insert (negative x scale) is the mirror image, still a valid part.
    insert.x_scale_factor = -1.0;
    insert.y_scale_factor = 1.0;
    insert.rotation = 0.0;
    let mirrored = part(&block_drawing(insert, (0.0, 0.0)));
    assert_eq!(
        bounds(&mirrored).map(|v| (v * 1e9).round() / 1e9),
        [60.0, 50.0, 100.0, 80.0]
    );
}

#[test]
fn a_block_array_is_several_outlines_and_an_outline_id_picks_one() {
    let mut insert = Insert::default();
    insert.name = "BRACKET".to_owned();
    insert.column_count = 2;
    insert.column_spacing = 100.0;
    let drawing = block_drawing(insert, (0.0, 0.0));
    match import_dxf(&drawing, &ImportSettings::default()) {
        Err(ImportError::SeveralOutlines { candidates }) => {
            assert_eq!(candidates.len(), 2);
            assert!(
                candidates[0].contains("in block BRACKET")
                    && candidates[0].contains("40.0000 x 30.0000 mm"),
                "{candidates:?}"
            );
        }
        other => panic!("expected several outlines, got {other:?}"),
    }
}

#[test]
fn holes_are_reported_with_their_area_and_left_out() {
    let entities = vec![
        Entity::new(rounded_rectangle(1.0)),
        Entity::new(EntityType::Circle(Circle::new(p(-15.0, 0.0), 4.0))),
        Entity::new(lwpolyline(
            &[
                (5.0, -5.0, 0.0),
                (15.0, -5.0, 0.0),
                (15.0, 5.0, 0.0),
                (5.0, 5.0, 0.0),
            ],
            true,
        )),
    ];
    let part = part(&drawing(entities, DxfUnits::Millimeters));
    let drawing = part.drawing().expect("recorded");
    assert_eq!(drawing.holes.len(), 2);
    let mut areas: Vec<f64> = drawing.holes.iter().map(|h| h.area).collect();
    areas.sort_by(f64::total_cmp);
    assert!((areas[0] - PI * 16.0).abs() < 2.0 * PI * 4.0 * drawing.arc_tolerance);
    assert!((areas[1] - 100.0).abs() < 1e-9);
    assert!(drawing.holes.iter().any(|h| h.source.starts_with("CIRCLE")));
    // The outline is the rectangle's alone.
    assert!((part.area() - (2400.0 - (4.0 - PI) * 25.0)).abs() < 200.0 * drawing.arc_tolerance);
}

#[test]
fn two_parts_side_by_side_are_refused_until_an_outline_or_layer_picks_one() {
    let square = |x: f64| {
        lwpolyline(
            &[
                (x, 0.0, 0.0),
                (x + 10.0, 0.0, 0.0),
                (x + 10.0, 10.0, 0.0),
                (x, 10.0, 0.0),
            ],
            true,
        )
    };
    let drawing = drawing(
        vec![
            on_layer(square(0.0), "LEFT"),
            on_layer(square(50.0), "RIGHT"),
        ],
        DxfUnits::Millimeters,
    );
    let error = import_dxf(&drawing, &ImportSettings::default()).expect_err("two outlines");
    let message = error.to_string();
    assert!(
        message.contains("2 separate outlines")
            && message.contains("on layer LEFT")
            && message.contains("on layer RIGHT"),
        "{message}"
    );
    let right = ImportSettings {
        layer: Some("right".to_owned()),
        ..ImportSettings::default()
    };
    let part = import_dxf(&drawing, &right).expect("one layer").into_part();
    assert_eq!(bounds(&part)[0], 50.0);
    // By handle: the handle the candidate list names.
    let handle = message
        .lines()
        .find(|l| l.contains("LEFT"))
        .and_then(|l| l.split_whitespace().nth(2))
        .expect("a handle")
        .to_owned();
    let left = ImportSettings {
        outline: Some(handle.clone()),
        ..ImportSettings::default()
    };
    assert_eq!(
        bounds(&import_dxf(&drawing, &left).expect("by handle").into_part())[0],
        0.0
    );
    let missing = ImportSettings {
        outline: Some("FFFFF".to_owned()),
        ..ImportSettings::default()
    };
    assert!(matches!(
        import_dxf(&drawing, &missing),
        Err(ImportError::OutlineNotFound { .. })
    ));
}

#[test]
fn units_come_from_insunits_else_the_flag_else_millimetres_with_a_warning() {
    let entities = || vec![Entity::new(rounded_rectangle(1.0))];
    let inches = part(&drawing(entities(), DxfUnits::Inches));
    assert_eq!(inches.units(), "in");
    assert_eq!(bounds(&inches)[2], 30.0);
    let cm = part(&drawing(entities(), DxfUnits::Centimeters));
    assert_eq!((cm.units(), bounds(&cm)[2]), ("mm", 300.0));
    let unitless = drawing(entities(), DxfUnits::Unitless);
    let default = import_dxf(&unitless, &ImportSettings::default()).expect("imports");
    assert_eq!(default.spec.units, "mm");
    assert!(
        default
            .warnings
            .iter()
            .any(|w| w.contains("does not state its length unit"))
    );
    let flagged = ImportSettings {
        units: Some(Units::Inches),
        ..ImportSettings::default()
    };
    let flagged = import_dxf(&unitless, &flagged).expect("imports");
    assert_eq!(flagged.spec.units, "in");
    assert!(flagged.warnings.is_empty(), "{:?}", flagged.warnings);
}

#[test]
fn an_r12_drawing_with_an_old_style_polyline_imports() {
    let mut drawing = drawing(vec![], DxfUnits::Unitless);
    drawing.header.version = AcadVersion::R12;
    let mut polyline = Polyline::default();
    polyline.set_is_closed(true);
    for &(x, y, bulge) in &[
        (0.0, 0.0, 0.0),
        (20.0, 0.0, 1.0),
        (20.0, 10.0, 0.0),
        (0.0, 10.0, 0.0),
    ] {
        let mut vertex = Vertex::new(p(x, y));
        vertex.bulge = bulge;
        polyline.add_vertex(&mut drawing, vertex);
    }
    drawing.add_entity(Entity::new(EntityType::Polyline(polyline)));
    let text = String::from_utf8(dxf_bytes(&drawing)).expect("text");
    assert!(text.contains("AC1009"), "written as R12");
    let part = import_bytes(
        text.as_bytes(),
        Format::Dxf,
        "r12.dxf",
        &ImportSettings::default(),
    )
    .expect("imports")
    .into_part();
    // A half disc of radius 5 bulging out of the right side.
    assert_area_near(&part, 200.0 + PI * 12.5, 60.0 + PI * 5.0);
    assert!((bounds(&part)[2] - 25.0).abs() < 1e-9);
}

#[test]
fn a_part_written_as_dxf_comes_back_as_the_same_polygon() {
    let text = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../examples/parts/l-bracket.json"
    ))
    .expect("example");
    let original = Part::from_json_str(&text).expect("valid");
    let points: Vec<(f64, f64, f64)> = original
        .vertices()
        .iter()
        .map(|v| (v.x, v.y, 0.0))
        .collect();
    let back = part(&drawing(
        vec![Entity::new(lwpolyline(&points, true))],
        DxfUnits::Millimeters,
    ));
    assert_eq!(back.vertices(), original.vertices());
    assert!((signed_area(back.vertices()) - original.area()).abs() < 1e-9);
}

#[test]
fn bad_drawings_are_refused_naming_the_entity() {
    let refuse = |entities: Vec<Entity>| {
        import_dxf(
            &drawing(entities, DxfUnits::Millimeters),
            &ImportSettings::default(),
        )
        .expect_err("refused")
        .to_string()
    };

    // An open chain: the gap it stopped at and the entity it ends on.
    let mut open = stadium("0");
    open.pop();
    let message = refuse(open);
    assert!(
        message.contains("the outline is open") && message.contains("ends at"),
        "{message}"
    );

    // A bow tie crosses itself.
    let message = refuse(vec![Entity::new(lwpolyline(
        &[
            (0.0, 0.0, 0.0),
            (10.0, 10.0, 0.0),
            (10.0, 0.0, 0.0),
            (0.0, 10.0, 0.0),
        ],
        true,
    ))]);
    assert!(
        message.contains("crosses itself") && message.contains("LWPOLYLINE"),
        "{message}"
    );

    // A loop of zero area.
    let message = refuse(vec![Entity::new(lwpolyline(
        &[(0.0, 0.0, 0.0), (10.0, 0.0, 0.0), (20.0, 0.0, 0.0)],
        true,
    ))]);
    assert!(message.contains("zero area"), "{message}");

    // A filled SOLID could be part of the outline.
    let solid = Solid::new(p(0.0, 0.0), p(1.0, 0.0), p(0.0, 1.0), p(1.0, 1.0));
    let message = refuse(vec![
        Entity::new(rounded_rectangle(1.0)),
        on_layer(EntityType::Solid(solid), "FILL"),
    ]);
    assert!(
        message.contains("SOLID")
            && message.contains("on layer FILL")
            && message.contains("cannot be read"),
        "{message}"
    );

    // Three ends at one point.
    let mut junction = stadium("0");
    junction.push(Entity::new(EntityType::Line(Line::new(
        p(20.0, -10.0),
        p(20.0, -30.0),
    ))));
    assert!(refuse(junction).contains("3 ends meet"));

    // Nothing drawn, and not DXF at all.
    assert!(refuse(vec![]).contains("no closed outline"));
    let not_dxf = import_bytes(
        b"hello, world",
        Format::Dxf,
        "x.dxf",
        &ImportSettings::default(),
    );
    assert!(
        matches!(not_dxf, Err(ImportError::NotDxf { .. })),
        "{not_dxf:?}"
    );
    let bad_setting = ImportSettings {
        arc_tolerance: Some(-1.0),
        ..ImportSettings::default()
    };
    assert!(matches!(
        import_dxf(&drawing(vec![], DxfUnits::Millimeters), &bad_setting),
        Err(ImportError::InvalidSetting(_))
    ));
}

#[test]
fn a_file_too_large_is_refused_before_it_is_read() {
    let dir = tempfile::tempdir().expect("temp dir");
    let path = dir.path().join("huge.dxf");
    let file = std::fs::File::create(&path).expect("create");
    file.set_len(grasp_cad::MAX_DRAWING_BYTES + 1)
        .expect("sparse file");
    let error = grasp_cad::import_file(&path, &ImportSettings::default()).expect_err("too large");
    assert!(matches!(error, ImportError::TooLarge { .. }), "{error}");
    let error = grasp_cad::import_file(&dir.path().join("part.step"), &ImportSettings::default())
        .expect_err("unknown");
    assert!(
        matches!(error, ImportError::UnknownFormat { .. }),
        "{error}"
    );
}

const SVG_PLATE: &str = r##"<svg xmlns="http://www.w3.org/2000/svg" width="100mm" height="50mm" viewBox="0 0 100 50">
  <g id="parts" transform="translate(10 5)">
    <path id="outline" d="M 0 0 H 80 V 40 H 0 Z"/>
    <circle id="hole" cx="20" cy="20" r="5"/>
    <polygon id="slot" points="50,15 60,15 60,25 50,25"/>
  </g>
  <rect id="other" x="95" y="0" width="4" height="4"/>
</svg>"##;

#[test]
fn svg_shapes_with_transforms_import_in_millimetres_with_y_up() {
    let outline = ImportSettings {
        outline: Some("outline".to_owned()),
        ..ImportSettings::default()
    };
    let import =
        import_bytes(SVG_PLATE.as_bytes(), Format::Svg, "plate.svg", &outline).expect("imports");
    assert_eq!(import.spec.units, "mm");
    let part = import.into_part();
    // Translated by (10, 5) and y turned up: y from -45 to -5.
    let b = bounds(&part).map(|v| (v * 1e4).round() / 1e4);
    assert_eq!(b, [10.0, -45.0, 90.0, -5.0]);
    let drawing = part.drawing().expect("recorded");
    assert_eq!(drawing.holes.len(), 2);
    assert!(
        drawing
            .holes
            .iter()
            .any(|h| h.source.contains("#hole") && (h.area - 25.0 * PI).abs() < 0.5)
    );
    // Without --outline, the rect beside it is a second outline.
    let error = import_bytes(
        SVG_PLATE.as_bytes(),
        Format::Svg,
        "plate.svg",
        &ImportSettings::default(),
    )
    .expect_err("two");
    assert!(error.to_string().contains("#other"), "{error}");
    // A group id as the layer.
    let layer = ImportSettings {
        layer: Some("parts".to_owned()),
        ..ImportSettings::default()
    };
    assert_eq!(
        import_bytes(SVG_PLATE.as_bytes(), Format::Svg, "plate.svg", &layer)
            .expect("imports")
            .spec
            .vertices
            .len(),
        4
    );
}

#[test]
fn a_unitless_svg_keeps_its_user_units_and_warns() {
    let svg = r#"<svg xmlns="http://www.w3.org/2000/svg" width="800" height="400" viewBox="0 0 100 50"><rect width="30" height="20" rx="3"/></svg>"#;
    let import = import_bytes(
        svg.as_bytes(),
        Format::Svg,
        "u.svg",
        &ImportSettings::default(),
    )
    .expect("imports");
    assert!(
        import
            .warnings
            .iter()
            .any(|w| w.contains("does not state its length unit"))
    );
    let part = import.into_part();
    let b = bounds(&part);
    assert!(
        ((b[2] - b[0]) - 30.0).abs() < 1e-4 && ((b[3] - b[1]) - 20.0).abs() < 1e-4,
        "{b:?}"
    );
    assert!(import_bytes(b"<html/>", Format::Svg, "x.svg", &ImportSettings::default()).is_err());
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 200, .. ProptestConfig::default() })]

    /// Mangled drawings (bytes flipped, cut short, numbers replaced) give an error or a part,
    /// never a panic.
    #[test]
    fn mangled_drawings_never_panic(cut in 0usize..4000, flips in proptest::collection::vec((0usize..4000, any::<u8>()), 0..8), svg in any::<bool>()) {
        let mut bytes = if svg {
            SVG_PLATE.as_bytes().to_vec()
        } else {
            dxf_bytes(&drawing(stadium("0"), DxfUnits::Millimeters))
        };
        for (at, byte) in flips {
            if !bytes.is_empty() {
                let at = at % bytes.len();
                bytes[at] = byte;
            }
        }
        bytes.truncate(cut.max(1) * bytes.len() / 4000 + 1);
        let format = if svg { Format::Svg } else { Format::Dxf };
        let _ = import_bytes(&bytes, format, "fuzz", &ImportSettings::default());
    }

    /// Any number where a coordinate stood is imported or refused, never a panic.
    #[test]
    fn any_coordinate_never_panics(x in prop_oneof![any::<f64>(), -1e12f64..1e12], bulge in prop_oneof![any::<f64>(), -10f64..10.0]) {
        let entity = Entity::new(lwpolyline(&[(0.0, 0.0, bulge), (x, 0.0, 0.0), (x, 10.0, -bulge), (0.0, 10.0, 0.0)], true));
        let _ = import_dxf(&drawing(vec![entity], DxfUnits::Millimeters), &ImportSettings::default());
    }
}

#[test]
fn a_named_outline_ignores_open_chains_and_junctions_beyond_it() {
    // The stadium, and beside it construction lines: one open, three meeting at a point.
    let mut entities = stadium("0");
    let free = Entity::new(EntityType::Line(Line::new(p(100.0, 0.0), p(150.0, 0.0))));
    entities.push(free);
    for end in [(200.0, 50.0), (250.0, 0.0), (150.0, -50.0)] {
        entities.push(Entity::new(EntityType::Line(Line::new(
            p(200.0, 0.0),
            p(end.0, end.1),
        ))));
    }
    let drawing = drawing(entities, DxfUnits::Millimeters);
    let refused = import_dxf(&drawing, &ImportSettings::default()).expect_err("ambiguous");
    assert!(matches!(refused, ImportError::Junction { .. }), "{refused}");
    let import =
        import_dxf(&drawing, &outline_of_first_arc(&drawing)).expect("the named outline imports");
    assert!(
        import
            .warnings
            .iter()
            .any(|w| w.contains("outside the named outline")),
        "{:?}",
        import.warnings
    );
}

/// Settings naming the drawing's first ARC, by its handle, as the outline.
fn outline_of_first_arc(drawing: &Drawing) -> ImportSettings {
    let arc = drawing
        .entities()
        .find(|e| matches!(e.specific, EntityType::Arc(_)))
        .expect("an arc");
    ImportSettings {
        outline: Some(format!("{:X}", arc.common.handle.0)),
        ..ImportSettings::default()
    }
}

#[test]
fn bad_blocks_and_curves_are_refused_naming_them() {
    let refuse = |drawing: &Drawing| {
        import_dxf(drawing, &ImportSettings::default())
            .expect_err("refused")
            .to_string()
    };
    // An insert of a block that is not defined.
    let mut insert = Insert::default();
    insert.name = "NOWHERE".to_owned();
    let message = refuse(&drawing(
        vec![Entity::new(EntityType::Insert(insert))],
        DxfUnits::Millimeters,
    ));
    assert!(
        message.contains("inserts block \"NOWHERE\", which the drawing does not define"),
        "{message}"
    );

    // A block that inserts itself.
    let mut looping = drawing(vec![], DxfUnits::Millimeters);
    let mut inner = Insert::default();
    inner.name = "SELF".to_owned();
    let mut block = Block::default();
    block.name = "SELF".to_owned();
    block.entities = vec![Entity::new(EntityType::Insert(inner.clone()))];
    looping.add_block(block);
    looping.add_entity(Entity::new(EntityType::Insert(inner)));
    assert!(refuse(&looping).contains("block \"SELF\" inserts itself"));

    // An array too large to expand.
    let mut array = Insert::default();
    array.name = "BRACKET".to_owned();
    array.column_count = 1000;
    array.row_count = 1000;
    assert!(
        refuse(&block_drawing(array, (0.0, 0.0)))
            .contains("repeats block \"BRACKET\" 1000 x 1000 times")
    );

    // A circle tilted out of the plane, a spline with the wrong knots, a spline of fit points
    // only, an ellipse with a minor axis longer than its major one, a zero radius.
    let mut tilted = Circle::new(p(0.0, 0.0), 5.0);
    tilted.normal = dxf::Vector::new(1.0, 0.0, 0.0);
    let mut bad_knots = Spline::default();
    bad_knots.degree_of_curve = 2;
    bad_knots.control_points = vec![p(0.0, 0.0), p(1.0, 1.0), p(2.0, 0.0)];
    bad_knots.knot_values = vec![0.0, 1.0];
    let mut fit_only = Spline::default();
    fit_only.degree_of_curve = 3;
    fit_only.fit_points = vec![p(0.0, 0.0), p(1.0, 1.0), p(2.0, 0.0)];
    let mut fat = Ellipse::default();
    fat.major_axis = dxf::Vector::new(10.0, 0.0, 0.0);
    fat.minor_axis_ratio = 2.0;
    let cases = [
        (EntityType::Circle(tilted), "not drawn in the XY plane"),
        (
            EntityType::Spline(bad_knots),
            "2 knots for 3 control points of degree 2: expected 6",
        ),
        (EntityType::Spline(fit_only), "fit points only"),
        (EntityType::Ellipse(fat), "not a proper ellipse"),
        (
            EntityType::Circle(Circle::new(p(0.0, 0.0), 0.0)),
            "radius is not positive",
        ),
    ];
    for (entity, needle) in cases {
        let message = refuse(&drawing(
            vec![on_layer(entity, "BAD")],
            DxfUnits::Millimeters,
        ));
        assert!(
            message.contains(needle) && message.contains("on layer BAD"),
            "{needle}: {message}"
        );
    }
}

#[test]
fn a_binary_dxf_reads_as_its_text() {
    let written = drawing(
        vec![Entity::new(rounded_rectangle(1.0))],
        DxfUnits::Millimeters,
    );
    let mut binary = Vec::new();
    written.save_binary(&mut binary).expect("writes binary DXF");
    assert!(binary.starts_with(b"AutoCAD Binary DXF"));
    let from_binary =
        import_bytes(&binary, Format::Dxf, "b.dxf", &ImportSettings::default()).expect("imports");
    let from_text = import_dxf(&written, &ImportSettings::default()).expect("imports");
    // The text file writes 12 significant digits, the binary one every bit of each number.
    assert_eq!(
        from_binary.spec.vertices.len(),
        from_text.spec.vertices.len()
    );
    for (b, t) in from_binary
        .spec
        .vertices
        .iter()
        .zip(&from_text.spec.vertices)
    {
        assert!(
            (b[0] - t[0]).abs() < 1e-9 && (b[1] - t[1]).abs() < 1e-9,
            "{b:?} vs {t:?}"
        );
    }
}
