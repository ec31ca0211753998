//! A small SVG writer for part pictures. Coordinates are part coordinates (y up); the writer
//! flips them into SVG's y-down frame itself, so text is never mirrored.

use std::fmt::Write;

use grasp_core::geometry::Point;

/// Stroke and fill of one shape.
#[derive(Debug, Clone, Copy)]
pub struct Style<'a> {
    pub stroke: &'a str,
    pub stroke_width: f64,
    pub fill: &'a str,
    pub opacity: f64,
    /// An SVG `stroke-dasharray`, for dashed lines.
    pub dash: Option<&'a str>,
}

impl<'a> Style<'a> {
    pub fn stroke(stroke: &'a str, stroke_width: f64) -> Self {
        Style {
            stroke,
            stroke_width,
            fill: "none",
            opacity: 1.0,
            dash: None,
        }
    }
    pub fn filled(fill: &'a str) -> Self {
        Style {
            stroke: "none",
            stroke_width: 0.0,
            fill,
            opacity: 1.0,
            dash: None,
        }
    }
    pub fn with_opacity(mut self, opacity: f64) -> Self {
        self.opacity = opacity;
        self
    }
    pub fn with_fill(mut self, fill: &'a str) -> Self {
        self.fill = fill;
        self
    }
    pub fn with_dash(mut self, dash: &'a str) -> Self {
        self.dash = Some(dash);
        self
    }

    fn attributes(&self) -> String {
        let mut text = format!(
            r#"stroke="{}" stroke-width="{:.4}" fill="{}" opacity="{:.3}" stroke-linejoin="round" stroke-linecap="round""#,
            self.stroke, self.stroke_width, self.fill, self.opacity
        );
        if let Some(dash) = self.dash {
            let _ = write!(text, r#" stroke-dasharray="{dash}""#);
        }
        text
    }
}

/// An SVG document under construction, with the part-coordinate box it shows.
pub struct Svg {
    min: Point,
    max: Point,
    body: String,
}

impl Svg {
    /// A drawing showing at least the box `min..max`, with `margin` part units around it.
    pub fn new(min: Point, max: Point, margin: f64) -> Self {
        Svg {
            min: Point::new(min.x - margin, min.y - margin),
            max: Point::new(max.x + margin, max.y + margin),
            body: String::new(),
        }
    }

    fn xy(&self, p: Point) -> (f64, f64) {
        (p.x, self.max.y + self.min.y - p.y)
    }

    fn points_attribute(&self, points: &[Point]) -> String {
        let mut out = String::with_capacity(points.len() * 16);
        for p in points {
            let (x, y) = self.xy(*p);
            let _ = write!(out, "{x:.3},{y:.3} ");
        }
        out
    }

    pub fn comment(&mut self, text: &str) {
        let _ = writeln!(self.body, "<!-- {} -->", escape(text).replace("--", "- -"));
    }

    pub fn polygon(&mut self, points: &[Point], style: Style) {
        let pts = self.points_attribute(points);
        let _ = writeln!(
            self.body,
            r#"<polygon points="{pts}" {}/>"#,
            style.attributes()
        );
    }

    pub fn polyline(&mut self, points: &[Point], style: Style) {
        let pts = self.points_attribute(points);
        let _ = writeln!(
            self.body,
            r#"<polyline points="{pts}" {}/>"#,
            style.attributes()
        );
    }

    /// A polygon that moves through `frames` (the same number of vertices in each) over
    /// `seconds`, looping (SMIL, played by browsers); hidden in the frames where `visible` is
    /// false.
    pub fn animated_polygon(
        &mut self,
        frames: &[Vec<Point>],
        visible: &[bool],
        seconds: f64,
        style: Style,
    ) {
        let Some(first) = frames.first() else { return };
        let first = self.points_attribute(first);
        let values: Vec<String> = frames.iter().map(|f| self.points_attribute(f)).collect();
        let opacity: Vec<&str> = visible
            .iter()
            .map(|&shown| if shown { "1" } else { "0" })
            .collect();
        let _ = writeln!(
            self.body,
            r#"<polygon points="{first}" {}>
<animate attributeName="points" dur="{seconds:.2}s" repeatCount="indefinite" values="{}"/>
<animate attributeName="opacity" dur="{seconds:.2}s" repeatCount="indefinite" calcMode="discrete" values="{}"/>
</polygon>"#,
            style.attributes(),
            values.join(";"),
            opacity.join(";")
        );
    }

    pub fn line(&mut self, a: Point, b: Point, style: Style) {
        self.polyline(&[a, b], style);
    }

    pub fn circle(&mut self, centre: Point, radius: f64, style: Style) {
        let (x, y) = self.xy(centre);
        let _ = writeln!(
            self.body,
            r#"<circle cx="{x:.3}" cy="{y:.3}" r="{radius:.4}" {}/>"#,
            style.attributes()
        );
    }

    /// Text with its baseline's left end at `at`, `size` part units tall.
    pub fn text(&mut self, at: Point, size: f64, colour: &str, text: &str) {
        let (x, y) = self.xy(at);
        let _ = writeln!(
            self.body,
            r#"<text x="{x:.3}" y="{y:.3}" font-size="{size:.3}" font-family="sans-serif" fill="{colour}">{}</text>"#,
            escape(text)
        );
    }

    /// The finished document, `pixel_width` wide.
    pub fn finish(self, pixel_width: f64) -> String {
        let w = self.max.x - self.min.x;
        let h = self.max.y - self.min.y;
        let pixel_height = pixel_width * h / w;
        format!(
            r#"<?xml version="1.0" encoding="UTF-8"?>
<svg xmlns="http://www.w3.org/2000/svg" width="{pixel_width:.0}" height="{pixel_height:.0}" viewBox="{:.3} {:.3} {w:.3} {h:.3}">
<rect x="{:.3}" y="{:.3}" width="{w:.3}" height="{h:.3}" fill="white"/>
{}</svg>
"#,
            self.min.x, self.min.y, self.min.x, self.min.y, self.body
        )
    }
}

/// Perturbed outlines in light grey under the nominal outline (the paper's Figs. 1 and 11).
pub fn draw_over_perturbations(
    svg: &mut Svg,
    nominal: &[Point],
    perturbations: &[grasp_core::sampling::PerturbedPart],
    line: f64,
) {
    for p in perturbations {
        svg.polygon(
            &p.vertices,
            Style::stroke("#808080", line).with_opacity(0.35),
        );
    }
    svg.polygon(
        nominal,
        Style::stroke("#1f3b73", 2.5 * line)
            .with_fill("#9ec5ff")
            .with_opacity(0.85),
    );
}

/// The bounding box of a set of points.
pub fn part_bounds(points: &[Point]) -> (Point, Point) {
    let mut min = Point::new(f64::INFINITY, f64::INFINITY);
    let mut max = Point::new(f64::NEG_INFINITY, f64::NEG_INFINITY);
    for p in points {
        min = Point::new(min.x.min(p.x), min.y.min(p.y));
        max = Point::new(max.x.max(p.x), max.y.max(p.y));
    }
    (min, max)
}

fn escape(text: &str) -> String {
    text.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn flips_y_and_escapes() {
        let mut svg = Svg::new(Point::new(0.0, 0.0), Point::new(10.0, 10.0), 0.0);
        svg.circle(Point::new(1.0, 9.0), 0.5, Style::filled("red"));
        svg.text(Point::new(0.0, 0.0), 1.0, "black", "a<b & \"c\"");
        let doc = svg.finish(100.0);
        assert!(doc.contains(r#"cx="1.000" cy="1.000""#));
        assert!(doc.contains("a&lt;b &amp; &quot;c&quot;"));
        assert!(doc.contains(r#"viewBox="0.000 0.000 10.000 10.000""#));
    }
}
