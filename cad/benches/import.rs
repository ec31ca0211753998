//! Importing drawings: a 5,000-entity DXF plate (an outline of lines and arcs around a grid of
//! circular holes and slotted polylines) and a real drawing from examples/drawings.

// The dxf crate's entities are built as its own examples build them: a default, then fields.
#![allow(clippy::field_reassign_with_default)]

use std::f64::consts::PI;
use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use dxf::entities::{Arc, Circle, Entity, EntityType, Line, LwPolyline};
use dxf::enums::Units;
use dxf::{Drawing, LwPolylineVertex, Point};
use grasp_cad::{Format, ImportSettings, import_bytes};

/// A 1,000 x 600 plate: its outline a chain of 1,000 lines and 4 corner arcs around 4,000
/// holes (circles and slots drawn as closed polylines with bulges): 5,004 entities.
pub fn plate_with_holes() -> Vec<u8> {
    let mut drawing = Drawing::new();
    // R2000 and later: LWPOLYLINE and $INSUNITS exist.
    drawing.header.version = dxf::enums::AcadVersion::R2018;
    drawing.header.default_drawing_units = Units::Millimeters;
    let mut add = |specific| {
        drawing.add_entity(Entity::new(specific));
    };
    let (w, h, r) = (1000.0, 600.0, 20.0);
    let segments = 250;
    for i in 0..segments {
        let (a, b) = (
            r + (w - 2.0 * r) * i as f64 / segments as f64,
            r + (w - 2.0 * r) * (i + 1) as f64 / segments as f64,
        );
        add(EntityType::Line(Line::new(
            Point::new(a, 0.0, 0.0),
            Point::new(b, 0.0, 0.0),
        )));
        add(EntityType::Line(Line::new(
            Point::new(b, h, 0.0),
            Point::new(a, h, 0.0),
        )));
        let (c, d) = (
            r + (h - 2.0 * r) * i as f64 / segments as f64,
            r + (h - 2.0 * r) * (i + 1) as f64 / segments as f64,
        );
        add(EntityType::Line(Line::new(
            Point::new(w, c, 0.0),
            Point::new(w, d, 0.0),
        )));
        add(EntityType::Line(Line::new(
            Point::new(0.0, d, 0.0),
            Point::new(0.0, c, 0.0),
        )));
    }
    for (cx, cy, start) in [
        (w - r, r, 270.0),
        (w - r, h - r, 0.0),
        (r, h - r, 90.0),
        (r, r, 180.0),
    ] {
        add(EntityType::Arc(Arc::new(
            Point::new(cx, cy, 0.0),
            r,
            start,
            start + 90.0,
        )));
    }
    for i in 0..80 {
        for j in 0..50 {
            let (x, y) = (40.0 + 11.5 * i as f64, 40.0 + 10.5 * j as f64);
            if (i + j) % 2 == 0 {
                add(EntityType::Circle(Circle::new(Point::new(x, y, 0.0), 4.0)));
            } else {
                let b = (PI / 4.0).tan();
                let mut slot = LwPolyline::default();
                slot.vertices = [
                    (x - 4.0, y - 2.0, 0.0),
                    (x + 4.0, y - 2.0, b),
                    (x + 4.0, y + 2.0, 0.0),
                    (x - 4.0, y + 2.0, b),
                ]
                .iter()
                .map(|&(x, y, bulge)| LwPolylineVertex {
                    x,
                    y,
                    bulge,
                    ..Default::default()
                })
                .collect();
                slot.set_is_closed(true);
                add(EntityType::LwPolyline(slot));
            }
        }
    }
    let mut bytes = Vec::new();
    drawing.save(&mut bytes).expect("writes");
    bytes
}

fn import(c: &mut Criterion) {
    let plate = plate_with_holes();
    if let Some(path) = std::env::var_os("GRASP_WRITE_BENCH_DRAWING") {
        std::fs::write(path, &plate).expect("writes the drawing");
    }
    let settings = ImportSettings::default();
    c.bench_function("import a 5,004-entity DXF plate", |b| {
        b.iter(|| {
            import_bytes(black_box(&plate), Format::Dxf, "plate.dxf", &settings).expect("imports")
        })
    });
    let deck = std::fs::read(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../examples/drawings/voron2-250-deck-panel.dxf"
    ))
    .expect("example");
    c.bench_function("import the Voron 2.4 deck panel", |b| {
        b.iter(|| {
            import_bytes(black_box(&deck), Format::Dxf, "deck.dxf", &settings).expect("imports")
        })
    });
}

criterion_group!(benches, import);
criterion_main!(benches);
