//! The SVG reader, on `usvg`: it resolves styles, `use`, transforms and shapes (rect, circle,
//! ellipse, polygon, arcs) into paths of lines and Bézier curves in canvas coordinates; this
//! reader takes every visible subpath as a piece, with y turned up as in a drawing.
//!
//! Units: a root `width` in a physical unit (mm, cm, in, pt, pc, Q) makes the canvas physical
//! (CSS: 96 px to the inch); otherwise the user units of the viewBox are the drawing's units,
//! unstated (the `--units` flag, else millimetres).

use grasp_core::geometry::Point;
use usvg::tiny_skia_path::PathSegment;
use usvg::{ImageHrefResolver, Node, Options, Resolvers, Tree};

use crate::curve::{Affine, Curve};
use crate::error::ImportError;
use crate::units::{self, StatedUnit};
use crate::{ImportSettings, Pieces, Read, Source};

/// The CSS inch: 96 px.
const MM_PER_PX: f64 = 25.4 / 96.0;

pub(crate) fn read(
    data: &[u8],
    file_name: &str,
    settings: &ImportSettings,
) -> Result<Read, ImportError> {
    let not_svg = |reason: String| ImportError::NotSvg {
        path: file_name.to_owned(),
        reason,
    };
    let text = std::str::from_utf8(data).map_err(|e| not_svg(format!("not UTF-8 text: {e}")))?;
    let document = usvg::roxmltree::Document::parse_with_options(
        text,
        usvg::roxmltree::ParsingOptions {
            allow_dtd: true,
            ..Default::default()
        },
    )
    .map_err(|e| not_svg(e.to_string()))?;
    let root = document.root_element();
    if root.tag_name().name() != "svg" {
        return Err(not_svg(format!(
            "its root element is <{}>, not <svg>",
            root.tag_name().name()
        )));
    }
    let physical = root.attribute("width").is_some_and(has_physical_unit);
    let parse = || {
        // Nothing outside the file is read: images are not outlines.
        let resolvers = Resolvers {
            image_href: ImageHrefResolver {
                resolve_data: Box::new(|_, _, _, _| None),
                resolve_string: Box::new(|_, _, _| None),
            },
        };
        Tree::from_str(text, &Options::default(), &resolvers)
    };
    // The parser is third-party code run on untrusted text: a panic in it is a bad file.
    let tree = std::panic::catch_unwind(parse)
        .map_err(|_| not_svg("the SVG parser failed on it".to_owned()))?
        .map_err(|e| not_svg(e.to_string()))?;
    let (stated, canvas_scale) = if physical {
        (Some(StatedUnit::metric("mm", 1e-3)), MM_PER_PX)
    } else {
        (None, user_units_per_px(root.attribute("viewBox"), &tree))
    };
    let units = units::resolve(stated, settings.units, "the root width");
    // Canvas y runs down the page; the part's runs up.
    let to_part = Affine::scaling(canvas_scale * units.scale, -canvas_scale * units.scale);
    let mut reader = Reader {
        pieces: Pieces::default(),
        layer: settings.layer.clone(),
        count: 0,
    };
    reader.group(tree.root(), &to_part, &mut Vec::new())?;
    Ok(Read {
        pieces: reader.pieces,
        units,
    })
}

fn has_physical_unit(width: &str) -> bool {
    let width = width.trim();
    ["mm", "cm", "in", "pt", "pc", "Q"]
        .iter()
        .any(|unit| width.ends_with(unit) && width.len() > unit.len())
}

/// User units per canvas pixel: undo the viewBox's scale so that coordinates are those the
/// file writes.
fn user_units_per_px(view_box: Option<&str>, tree: &Tree) -> f64 {
    let width = view_box.and_then(|v| {
        let numbers: Vec<f64> = v
            .split(|c: char| c == ',' || c.is_whitespace())
            .filter(|s| !s.is_empty())
            .filter_map(|s| s.parse().ok())
            .collect();
        (numbers.len() == 4 && numbers[2] > 0.0).then_some(numbers[2])
    });
    match width {
        Some(w) if tree.size().width() > 0.0 => w / f64::from(tree.size().width()),
        _ => 1.0,
    }
}

struct Reader {
    pieces: Pieces,
    /// `--layer`: a group id the pieces must lie in.
    layer: Option<String>,
    /// Paths seen, to name those without an id.
    count: usize,
}

impl Reader {
    /// `ids`: the ids of the enclosing groups, innermost last.
    fn group(
        &mut self,
        group: &usvg::Group,
        to_part: &Affine,
        ids: &mut Vec<String>,
    ) -> Result<(), ImportError> {
        for node in group.children() {
            match node {
                Node::Group(inner) => {
                    let named = !inner.id().is_empty();
                    if named {
                        ids.push(inner.id().to_owned());
                    }
                    self.group(inner, to_part, ids)?;
                    if named {
                        ids.pop();
                    }
                }
                Node::Path(path) => {
                    self.count += 1;
                    if !path.is_visible() {
                        continue;
                    }
                    let in_layer = self.layer.as_ref().is_none_or(|l| ids.contains(l));
                    if in_layer {
                        self.path(path, to_part, ids)?;
                    }
                }
                Node::Image(_) | Node::Text(_) => {}
            }
        }
        Ok(())
    }

    fn path(
        &mut self,
        path: &usvg::Path,
        to_part: &Affine,
        groups: &[String],
    ) -> Result<(), ImportError> {
        let t = path.abs_transform();
        let canvas = Affine {
            m: [
                [f64::from(t.sx), f64::from(t.kx)],
                [f64::from(t.ky), f64::from(t.sy)],
            ],
            t: grasp_core::geometry::Vector::new(f64::from(t.tx), f64::from(t.ty)),
        };
        let map = canvas.then(to_part);
        let mut ids: Vec<String> = Vec::new();
        if !path.id().is_empty() {
            ids.push(path.id().to_owned());
        }
        ids.extend(groups.iter().rev().cloned());
        let source = Source {
            kind: if path.id().is_empty() {
                format!("path {}", self.count)
            } else {
                "element".to_owned()
            },
            ids,
            ..Source::default()
        };
        let p = |q: usvg::tiny_skia_path::Point| Point::new(f64::from(q.x), f64::from(q.y));
        let mut curves: Vec<Curve> = Vec::new();
        let mut start = Point::origin();
        let mut at = Point::origin();
        for segment in path.data().segments() {
            match segment {
                PathSegment::MoveTo(q) => {
                    self.flush(&source, &mut curves, false, &map)?;
                    start = p(q);
                    at = start;
                }
                PathSegment::LineTo(q) => {
                    curves.push(Curve::Line { from: at, to: p(q) });
                    at = p(q);
                }
                PathSegment::QuadTo(c, q) => {
                    curves.push(Curve::Bezier(vec![at, p(c), p(q)]));
                    at = p(q);
                }
                PathSegment::CubicTo(c1, c2, q) => {
                    curves.push(Curve::Bezier(vec![at, p(c1), p(c2), p(q)]));
                    at = p(q);
                }
                PathSegment::Close => {
                    if at != start {
                        curves.push(Curve::Line {
                            from: at,
                            to: start,
                        });
                    }
                    at = start;
                    self.flush(&source, &mut curves, true, &map)?;
                }
            }
        }
        self.flush(&source, &mut curves, false, &map)
    }

    fn flush(
        &mut self,
        source: &Source,
        curves: &mut Vec<Curve>,
        closed: bool,
        map: &Affine,
    ) -> Result<(), ImportError> {
        if curves.is_empty() {
            return Ok(());
        }
        self.pieces
            .add(source.clone(), std::mem::take(curves), closed, map)
    }
}
