//! Line and scatter charts for the studies and the tolerance sweep, drawn with [`Svg`]: axes
//! with a few round ticks, one polyline (or dots) per series, and a legend.

use grasp_core::geometry::Point;

use crate::render::svg::{Style, Svg};

/// How a series' line is drawn, so that series stay apart in black and white too.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Dash {
    Solid,
    Dashed,
    Dotted,
    DashDot,
}

impl Dash {
    /// Line series without a dash of their own take these in turn.
    const CYCLE: [Dash; 4] = [Dash::Solid, Dash::Dashed, Dash::Dotted, Dash::DashDot];

    fn pattern(self) -> Option<&'static str> {
        match self {
            Dash::Solid => None,
            Dash::Dashed => Some("2.2 1.2"),
            Dash::Dotted => Some("0.4 1.0"),
            Dash::DashDot => Some("2.2 1.0 0.4 1.0"),
        }
    }
}

/// One series of a chart.
pub struct Series {
    pub name: String,
    pub colour: &'static str,
    pub points: Vec<(f64, f64)>,
    /// Dots only (a scatter), instead of a line through the points.
    pub dots_only: bool,
    /// The line's dash; `None` takes the next of [`Dash::CYCLE`] among the chart's lines.
    pub dash: Option<Dash>,
    /// Dots at the points of a line too.
    pub marks: bool,
}

impl Series {
    pub fn line(name: impl Into<String>, colour: &'static str, points: Vec<(f64, f64)>) -> Self {
        Series {
            name: name.into(),
            colour,
            points,
            dots_only: false,
            dash: None,
            marks: false,
        }
    }

    pub fn dots(name: impl Into<String>, colour: &'static str, points: Vec<(f64, f64)>) -> Self {
        Series {
            dots_only: true,
            ..Series::line(name, colour, points)
        }
    }

    pub fn dashed(self) -> Self {
        self.with_dash(Dash::Dashed)
    }

    pub fn with_dash(mut self, dash: Dash) -> Self {
        self.dash = Some(dash);
        self
    }

    pub fn with_marks(mut self) -> Self {
        self.marks = true;
        self
    }
}

/// Values in `lo..=hi` to `0..=length` chart units: linearly, or by log10 (of positive
/// values) with `log`.
fn scale((lo, hi): (f64, f64), log: bool, length: f64) -> impl Fn(f64) -> f64 {
    let (lo, hi) = if log {
        let lo = lo.max(f64::MIN_POSITIVE).log10();
        let hi = hi.max(f64::MIN_POSITIVE).log10();
        if hi - lo < 1e-12 {
            (lo - 0.5, hi + 0.5)
        } else {
            (lo, hi)
        }
    } else {
        (lo, hi)
    };
    move |v: f64| {
        let v = if log {
            v.max(f64::MIN_POSITIVE).log10()
        } else {
            v
        };
        (v - lo) / (hi - lo) * length
    }
}

/// An axis' ticks over `lo..=hi`.
fn axis_ticks((lo, hi): (f64, f64), log: bool) -> Vec<f64> {
    if log {
        log_ticks(lo, hi)
    } else {
        ticks(lo, hi)
    }
}

/// Colours for series, in order.
pub const PALETTE: [&str; 8] = [
    "#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#8c564b", "#e377c2", "#17becf",
];

/// A chart: title, axis labels, series, and optionally fixed axis ranges and a logarithmic x
/// axis.
pub struct Chart {
    pub title: String,
    pub x_label: String,
    pub y_label: String,
    pub series: Vec<Series>,
    pub x_range: Option<(f64, f64)>,
    pub y_range: Option<(f64, f64)>,
    /// x (y) on a log10 scale, with ticks at 1, 2 and 5 of every decade.
    pub x_log: bool,
    pub y_log: bool,
}

/// The plot area, in chart units; labels go around it.
const PLOT_WIDTH: f64 = 100.0;
const PLOT_HEIGHT: f64 = 60.0;
const LABEL_SIZE: f64 = 2.6;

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
            x_log: false,
            y_log: false,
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

    /// x in chart units: linear, or log10 (of positive values) with `x_log`.
    fn x_scale(&self) -> impl Fn(f64) -> f64 {
        scale(self.range(|p| p.0, self.x_range), self.x_log, PLOT_WIDTH)
    }

    /// y in chart units: linear, or log10 with `y_log`.
    fn y_scale(&self) -> impl Fn(f64) -> f64 {
        scale(self.range(|p| p.1, self.y_range), self.y_log, PLOT_HEIGHT)
    }

    fn x_ticks(&self) -> Vec<f64> {
        axis_ticks(self.range(|p| p.0, self.x_range), self.x_log)
    }

    fn y_ticks(&self) -> Vec<f64> {
        axis_ticks(self.range(|p| p.1, self.y_range), self.y_log)
    }

    /// The chart as an SVG document: ticks and labels on both axes, grid lines, the series,
    /// and the legend inside the plot's upper left corner.
    pub fn to_svg(&self) -> String {
        let (w, h) = (PLOT_WIDTH, PLOT_HEIGHT);
        let x = self.x_scale();
        let y = self.y_scale();
        let mut svg = Svg::new(Point::new(-14.0, -14.0), Point::new(w + 2.0, h + 8.0), 2.0);
        let axis = Style::stroke("#000", 0.3);
        let grid = Style::stroke("#ddd", 0.15);
        svg.line(Point::new(0.0, 0.0), Point::new(w, 0.0), axis);
        svg.line(Point::new(0.0, 0.0), Point::new(0.0, h), axis);
        for tick in self.x_ticks() {
            let at = x(tick);
            if !(-1e-9..=w + 1e-9).contains(&at) {
                continue;
            }
            svg.line(Point::new(at, 0.0), Point::new(at, -1.2), axis);
            svg.line(Point::new(at, 0.0), Point::new(at, h), grid);
            svg.text(
                Point::new(at - 2.0, -4.5),
                LABEL_SIZE,
                "#000",
                &tick_label(tick),
            );
        }
        for tick in self.y_ticks() {
            let at = y(tick);
            if !(-1e-9..=h + 1e-9).contains(&at) {
                continue;
            }
            svg.line(Point::new(0.0, at), Point::new(-1.2, at), axis);
            svg.line(Point::new(0.0, at), Point::new(w, at), grid);
            svg.text(
                Point::new(-10.0, at - 0.9),
                LABEL_SIZE,
                "#000",
                &tick_label(tick),
            );
        }
        svg.text(Point::new(w * 0.35, -10.0), 3.0, "#000", &self.x_label);
        svg.text(Point::new(-12.0, h + 3.0), 3.0, "#000", &self.y_label);
        svg.text(Point::new(0.0, h + 7.0), 3.4, "#000", &self.title);
        let dashes = self.dashes();
        for (series, dash) in self.series.iter().zip(&dashes) {
            let points: Vec<Point> = series
                .points
                .iter()
                .filter(|p| p.0.is_finite() && p.1.is_finite())
                .map(|&(px, py)| Point::new(x(px), y(py)))
                .collect();
            if !series.dots_only {
                svg.polyline(&points, line_style(series, *dash));
            }
            if series.dots_only || series.marks {
                for p in &points {
                    svg.circle(*p, 0.6, Style::filled(series.colour).with_opacity(0.7));
                }
            }
        }
        let drawn: Vec<Point> = self
            .series
            .iter()
            .flat_map(|s| s.points.iter())
            .filter(|p| p.0.is_finite() && p.1.is_finite())
            .map(|&(px, py)| Point::new(x(px), y(py)))
            .collect();
        self.legend(&mut svg, &dashes, &drawn);
        svg.finish(900.0)
    }

    /// Each series' dash: its own, or the next of the cycle among lines without one.
    fn dashes(&self) -> Vec<Dash> {
        let mut next = 0;
        self.series
            .iter()
            .map(|s| {
                s.dash.unwrap_or_else(|| {
                    let dash = Dash::CYCLE[next % Dash::CYCLE.len()];
                    if !s.dots_only {
                        next += 1;
                    }
                    dash
                })
            })
            .collect()
    }

    /// The legend in a white box inside the plot, sized to its names, in the corner that hides
    /// the fewest of the `drawn` points (upper left on ties).
    fn legend(&self, svg: &mut Svg, dashes: &[Dash], drawn: &[Point]) {
        if self.series.is_empty() {
            return;
        }
        let longest = self
            .series
            .iter()
            .map(|s| s.name.chars().count())
            .max()
            .unwrap_or(0) as f64;
        let row = 3.6;
        let width = 7.0 + 0.55 * LABEL_SIZE * longest;
        let height = row * self.series.len() as f64 + 1.0;
        let corners = [
            (1.5, PLOT_HEIGHT - 1.5),
            (PLOT_WIDTH - 1.5 - width, PLOT_HEIGHT - 1.5),
            (PLOT_WIDTH - 1.5 - width, height + 1.5),
            (1.5, height + 1.5),
        ];
        let hidden = |&(left, top): &(f64, f64)| {
            drawn
                .iter()
                .filter(|p| p.x >= left && p.x <= left + width && p.y <= top && p.y >= top - height)
                .count()
        };
        let (left, top) = corners
            .iter()
            .copied()
            .min_by_key(hidden)
            .unwrap_or(corners[0]);
        svg.polygon(
            &[
                Point::new(left, top),
                Point::new(left + width, top),
                Point::new(left + width, top - height),
                Point::new(left, top - height),
            ],
            Style::stroke("#999", 0.15)
                .with_fill("#ffffff")
                .with_opacity(0.9),
        );
        for (i, (series, dash)) in self.series.iter().zip(dashes).enumerate() {
            let at = top - row * (i as f64 + 1.0);
            let (a, b) = (
                Point::new(left + 1.0, at + 0.8),
                Point::new(left + 5.0, at + 0.8),
            );
            if series.dots_only {
                svg.circle(
                    Point::new(left + 3.0, at + 0.8),
                    0.6,
                    Style::filled(series.colour),
                );
            } else {
                svg.line(a, b, line_style(series, *dash));
            }
            svg.text(
                Point::new(left + 6.0, at),
                LABEL_SIZE,
                series.colour,
                &series.name,
            );
        }
    }
}

fn line_style(series: &Series, dash: Dash) -> Style<'static> {
    let style = Style::stroke(series.colour, 0.5);
    match dash.pattern() {
        Some(pattern) => style.with_dash(pattern),
        None => style,
    }
}

/// Ticks at 1, 2 and 5 of every decade covering `lo..hi` (positive values).
fn log_ticks(lo: f64, hi: f64) -> Vec<f64> {
    let lo = lo.max(f64::MIN_POSITIVE);
    if !(hi.is_finite() && hi >= lo) {
        return vec![lo];
    }
    let mut out = Vec::new();
    let mut decade = 10f64.powf(lo.log10().floor());
    while decade <= hi * (1.0 + 1e-9) && out.len() < 64 {
        for m in [1.0, 2.0, 5.0] {
            let v = m * decade;
            if v >= lo * (1.0 - 1e-9) && v <= hi * (1.0 + 1e-9) {
                out.push(v);
            }
        }
        decade *= 10.0;
    }
    out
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
    fn log_ticks_mark_every_decade() {
        assert_eq!(
            log_ticks(1.0, 500.0),
            vec![1.0, 2.0, 5.0, 10.0, 20.0, 50.0, 100.0, 200.0, 500.0]
        );
        assert_eq!(log_ticks(3.0, 30.0), vec![5.0, 10.0, 20.0]);
    }

    #[test]
    fn lines_are_told_apart_by_dash_as_well_as_colour() {
        let mut chart = Chart::new("t", "x", "y");
        for (i, name) in ["a", "b", "c"].iter().enumerate() {
            chart.series.push(Series::line(
                *name,
                PALETTE[i],
                vec![(0.0, 0.0), (1.0, 1.0)],
            ));
        }
        chart
            .series
            .push(Series::dots("d", PALETTE[3], vec![(0.5, 0.5)]));
        assert_eq!(
            chart.dashes()[..3],
            [Dash::Solid, Dash::Dashed, Dash::Dotted]
        );
        let svg = chart.to_svg();
        assert_eq!(
            svg.matches("stroke-dasharray").count(),
            4,
            "two dashed lines, each in the legend"
        );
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
