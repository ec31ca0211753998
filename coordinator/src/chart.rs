//! Line and scatter charts for the studies and the tolerance sweep, drawn with [`Svg`]: axes
//! with a few round ticks, one polyline (or dots) per series, and a legend.

use grasp_core::geometry::Point;

use crate::svg::{Style, Svg};

/// One series of a chart.
pub struct Series {
    pub name: String,
    pub colour: &'static str,
    pub points: Vec<(f64, f64)>,
    /// Dots only (a scatter), instead of a line through the points.
    pub dots_only: bool,
    pub dashed: bool,
}

impl Series {
    pub fn line(name: impl Into<String>, colour: &'static str, points: Vec<(f64, f64)>) -> Self {
        Series {
            name: name.into(),
            colour,
            points,
            dots_only: false,
            dashed: false,
        }
    }

    pub fn dots(name: impl Into<String>, colour: &'static str, points: Vec<(f64, f64)>) -> Self {
        Series {
            dots_only: true,
            ..Series::line(name, colour, points)
        }
    }

    pub fn dashed(mut self) -> Self {
        self.dashed = true;
        self
    }
}

/// Colours for series, in order.
pub const PALETTE: [&str; 8] = [
    "#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#8c564b", "#e377c2", "#17becf",
];

/// A chart: title, axis labels, series, and optionally fixed axis ranges.
pub struct Chart {
    pub title: String,
    pub x_label: String,
    pub y_label: String,
    pub series: Vec<Series>,
    pub x_range: Option<(f64, f64)>,
    pub y_range: Option<(f64, f64)>,
}

impl Chart {
    pub fn new(
        title: impl Into<String>,
        x_label: impl Into<String>,
        y_label: impl Into<String>,
    ) -> Self {
        Chart {
            title: title.into(),
            x_label: x_label.into(),
            y_label: y_label.into(),
            series: Vec::new(),
            x_range: None,
            y_range: None,
        }
    }

    fn range(&self, pick: impl Fn(&(f64, f64)) -> f64, fixed: Option<(f64, f64)>) -> (f64, f64) {
        if let Some(r) = fixed {
            return r;
        }
        let values = self
            .series
            .iter()
            .flat_map(|s| s.points.iter().map(&pick))
            .filter(|v| v.is_finite());
        let (lo, hi) = values.fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
            (lo.min(v), hi.max(v))
        });
        if !lo.is_finite() {
            (0.0, 1.0)
        } else if hi - lo < 1e-12 {
            (lo - 0.5, hi + 0.5)
        } else {
            (lo, hi)
        }
    }

    /// The chart as an SVG document.
    pub fn to_svg(&self) -> String {
        let (x0, x1) = self.range(|p| p.0, self.x_range);
        let (y0, y1) = self.range(|p| p.1, self.y_range);
        // Plot area 100 x 60 units; room for labels left and below, legend right.
        let (w, h) = (100.0, 60.0);
        let x = |v: f64| (v - x0) / (x1 - x0) * w;
        let y = |v: f64| (v - y0) / (y1 - y0) * h;
        let legend_width = 4.0
            + 1.6
                * self
                    .series
                    .iter()
                    .map(|s| s.name.chars().count())
                    .max()
                    .unwrap_or(0) as f64;
        let mut svg = Svg::new(
            Point::new(-14.0, -14.0),
            Point::new(w + legend_width, h + 8.0),
            2.0,
        );
        let axis = Style::stroke("#000", 0.3);
        svg.line(Point::new(0.0, 0.0), Point::new(w, 0.0), axis);
        svg.line(Point::new(0.0, 0.0), Point::new(0.0, h), axis);
        for tick in ticks(x0, x1) {
            let at = x(tick);
            svg.line(Point::new(at, 0.0), Point::new(at, -1.2), axis);
            svg.line(
                Point::new(at, 0.0),
                Point::new(at, h),
                Style::stroke("#ddd", 0.15),
            );
            svg.text(Point::new(at - 2.0, -4.5), 2.6, "#000", &tick_label(tick));
        }
        for tick in ticks(y0, y1) {
            let at = y(tick);
            svg.line(Point::new(0.0, at), Point::new(-1.2, at), axis);
            svg.line(
                Point::new(0.0, at),
                Point::new(w, at),
                Style::stroke("#ddd", 0.15),
            );
            svg.text(Point::new(-10.0, at - 0.9), 2.6, "#000", &tick_label(tick));
        }
        svg.text(Point::new(w * 0.35, -10.0), 3.0, "#000", &self.x_label);
        svg.text(Point::new(-12.0, h + 3.0), 3.0, "#000", &self.y_label);
        svg.text(Point::new(0.0, h + 7.0), 3.4, "#000", &self.title);
        for (i, series) in self.series.iter().enumerate() {
            let points: Vec<Point> = series
                .points
                .iter()
                .filter(|p| p.0.is_finite() && p.1.is_finite())
                .map(|&(px, py)| Point::new(x(px), y(py)))
                .collect();
            let style = Style::stroke(series.colour, 0.5);
            if series.dots_only {
                for p in &points {
                    svg.circle(*p, 0.6, Style::filled(series.colour).with_opacity(0.7));
                }
            } else if series.dashed {
                // Dashes as short segments: the Svg writer has no dash attribute.
                for pair in points.windows(2) {
                    let (a, b) = (pair[0], pair[1]);
                    let length = (b - a).norm();
                    let steps = (length / 1.5).ceil().max(1.0) as usize;
                    for k in (0..steps).step_by(2) {
                        let t0 = k as f64 / steps as f64;
                        let t1 = ((k + 1) as f64 / steps as f64).min(1.0);
                        svg.line(a + (b - a) * t0, a + (b - a) * t1, style);
                    }
                }
            } else {
                svg.polyline(&points, style);
            }
            let at = h - 4.0 * i as f64;
            svg.line(
                Point::new(w + 2.0, at + 0.8),
                Point::new(w + 5.0, at + 0.8),
                style,
            );
            svg.text(Point::new(w + 6.0, at), 2.6, series.colour, &series.name);
        }
        svg.finish(900.0)
    }
}

/// About five round tick values covering `lo..hi`.
fn ticks(lo: f64, hi: f64) -> Vec<f64> {
    let span = hi - lo;
    if !(span.is_finite() && span > 0.0) {
        return vec![lo];
    }
    let raw = span / 5.0;
    let magnitude = 10f64.powf(raw.log10().floor());
    let step = [1.0, 2.0, 2.5, 5.0, 10.0]
        .iter()
        .map(|m| m * magnitude)
        .find(|s| span / s <= 6.0)
        .unwrap_or(10.0 * magnitude);
    let first = (lo / step).ceil() * step;
    (0..)
        .map(|i| first + i as f64 * step)
        .take_while(|v| *v <= hi + 1e-9 * span)
        .collect()
}

fn tick_label(value: f64) -> String {
    if value == 0.0 {
        "0".to_owned()
    } else if value.abs() >= 1000.0 || value.abs() < 0.01 {
        format!("{value:.1e}")
    } else {
        let text = format!("{value:.3}");
        text.trim_end_matches('0').trim_end_matches('.').to_owned()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ticks_are_round_and_cover_the_range() {
        assert_eq!(
            ticks(0.0, 1.0),
            vec![0.0, 0.2, 0.4, 0.6000000000000001, 0.8, 1.0]
        );
        let t = ticks(3.0, 497.0);
        assert!(t.len() >= 4 && t.len() <= 7, "{t:?}");
        assert!(t.iter().all(|v| (v / 100.0).fract() == 0.0), "{t:?}");
        assert_eq!(tick_label(0.25), "0.25");
        assert_eq!(tick_label(2.0), "2");
    }

    #[test]
    fn a_chart_names_its_series() {
        let mut chart = Chart::new("t", "x", "y");
        chart.series.push(Series::line(
            "near-edge",
            PALETTE[0],
            vec![(0.0, 1.0), (1.0, 0.5)],
        ));
        chart
            .series
            .push(Series::dots("runs", PALETTE[1], vec![(0.5, 0.7)]).dashed());
        let svg = chart.to_svg();
        assert!(svg.contains("near-edge") && svg.contains("runs") && svg.contains("<polyline"));
    }
}
