//! The speedup plot of `grasp bench cluster` (the paper's Fig. 16 against node counts).

use super::chart::{Chart, Dash, PALETTE, Series};

/// One measured run: where it ran (`local`, `remote`, `emulated`), its reduction, its node
/// count and its speedup over one node.
pub struct SpeedupRun<'a> {
    pub kind: &'a str,
    pub mode: &'a str,
    pub nodes: usize,
    pub speedup: f64,
}

/// Speedup against nodes (log scale): colour by reduction, dash by where it ran, dots at the
/// measured points.
pub fn speedup_chart(runs: &[SpeedupRun]) -> String {
    let mut chart = Chart::new(
        "Speedup over one node by reduction",
        "nodes (log scale)",
        "speedup (x)",
    );
    chart.x_log = true;
    let top = runs.iter().map(|r| r.speedup).fold(1.0, f64::max);
    chart.y_range = Some((0.0, top * 1.05));
    let modes = [
        ("sync", PALETTE[0]),
        ("async", PALETTE[2]),
        ("backup", PALETTE[1]),
    ];
    let kinds = [
        ("local", Dash::Solid),
        ("remote", Dash::DashDot),
        ("emulated", Dash::Dashed),
    ];
    for (kind, dash) in kinds {
        for (mode, colour) in modes {
            let mut points: Vec<(f64, f64)> = runs
                .iter()
                .filter(|r| r.kind == kind && r.mode == mode)
                .map(|r| (r.nodes as f64, r.speedup))
                .collect();
            if points.is_empty() {
                continue;
            }
            points.sort_by(|a, b| a.0.total_cmp(&b.0));
            chart.series.push(
                Series::line(format!("{kind} {mode}"), colour, points)
                    .with_dash(dash)
                    .with_marks(),
            );
        }
    }
    chart.to_svg()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_kind_and_mode_is_a_series_with_its_own_look() {
        let runs: Vec<SpeedupRun> = ["local", "emulated"]
            .iter()
            .flat_map(|&kind| {
                ["sync", "async", "backup"]
                    .into_iter()
                    .flat_map(move |mode| {
                        [1usize, 10, 100].into_iter().map(move |nodes| SpeedupRun {
                            kind,
                            mode,
                            nodes,
                            speedup: nodes as f64 / 2.0,
                        })
                    })
            })
            .collect();
        let svg = speedup_chart(&runs);
        for name in [
            "local sync",
            "emulated backup",
            "speedup (x)",
            "nodes (log scale)",
        ] {
            assert!(svg.contains(name), "{name}");
        }
        // Emulated lines are dashed (and so are their legend entries); y has tick labels.
        assert_eq!(svg.matches("stroke-dasharray=\"2.2 1.2\"").count(), 6);
        assert!(svg.contains(">50<"));
    }
}
