//! The tabular figures as SVG files (plotters): Fig. 1 (middle, right),
//! Fig. 2b–d, Fig. 3a–c.

use std::path::Path;

use plotters::prelude::*;

use super::experiments::CliffSummary;
use super::gridworld::Grid;
use crate::pb;

/// A drawing error (plotters' backends' errors are generic); shared with
/// `crate::figure`.
pub type DynErr = Box<dyn std::error::Error + Send + Sync>;

/// Any drawing error as a [`DynErr`].
pub fn err(e: impl std::fmt::Display) -> DynErr {
    e.to_string().into()
}

const ACTION_COLORS: [RGBColor; 3] = [
    RGBColor(44, 160, 44),
    RGBColor(31, 119, 180),
    RGBColor(214, 39, 40),
];

/// Fig. 1 middle (β > 0) and right (β < 0): β·Q_a against |β|, log scale.
pub fn three_arms(
    path: &Path,
    points: &[pb::SoftQ],
    switches: &[pb::SwitchPoint],
) -> Result<(), DynErr> {
    let root = SVGBackend::new(path, (1100, 420)).into_drawing_area();
    root.fill(&WHITE).map_err(err)?;
    let panels = root.split_evenly((1, 2));
    for (panel, sign) in panels.iter().zip([1.0, -1.0]) {
        let pts: Vec<&pb::SoftQ> = points.iter().filter(|p| p.beta.signum() == sign).collect();
        if pts.is_empty() {
            continue;
        }
        let (lo, hi) = pts.iter().fold((f64::MAX, f64::MIN), |(l, h), p| {
            (l.min(p.beta.abs()), h.max(p.beta.abs()))
        });
        let (ymin, ymax) = pts
            .iter()
            .flat_map(|p| p.certainty_equivalent.iter())
            .fold((f64::MAX, f64::MIN), |(l, h), &y| (l.min(y), h.max(y)));
        let title = if sign > 0.0 {
            "β > 0: risk-seeking ← → neutral"
        } else {
            "β < 0: risk-averse ← → neutral"
        };
        let mut chart = ChartBuilder::on(panel)
            .caption(title, ("sans-serif", 18))
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(50)
            .build_cartesian_2d((lo..hi).log_scale(), (ymin - 0.3)..(ymax + 0.3))
            .map_err(err)?;
        chart
            .configure_mesh()
            .x_desc("|β|")
            .y_desc("β·Q(a) = β log E[exp(r/β)]")
            .draw()
            .map_err(err)?;
        for (a, name) in pts[0].actions.iter().enumerate() {
            let c = ACTION_COLORS[a % 3];
            chart
                .draw_series(LineSeries::new(
                    pts.iter()
                        .map(|p| (p.beta.abs(), p.certainty_equivalent[a])),
                    c.stroke_width(2),
                ))
                .map_err(err)?
                .label(name.clone())
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 18, y)], c.stroke_width(2))
                });
        }
        for s in switches.iter().filter(|s| s.beta.signum() == sign) {
            let b = s.beta.abs();
            chart
                .draw_series(LineSeries::new(
                    vec![(b, ymin - 0.3), (b, ymax + 0.3)],
                    BLACK.mix(0.5),
                ))
                .map_err(err)?;
            chart
                .draw_series(std::iter::once(Text::new(
                    format!("{}→{} at |β| = {:.3}", s.from, s.to, b),
                    (b * 1.1, ymax),
                    ("sans-serif", 13),
                )))
                .map_err(err)?;
        }
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .position(SeriesLabelPosition::LowerRight)
            .draw()
            .map_err(err)?;
    }
    root.present().map_err(err)?;
    Ok(())
}

/// Fig. 2a–d: the layout and one visit heatmap per policy (log colour scale).
pub fn visits(path: &Path, g: &Grid, s: &CliffSummary) -> Result<(), DynErr> {
    let n = s.visits.len();
    let cell = 28i32;
    let (w, h) = (g.cols as i32 * cell + 20, g.rows as i32 * cell + 60);
    let root = SVGBackend::new(path, ((w * n as i32) as u32, h as u32)).into_drawing_area();
    root.fill(&WHITE).map_err(err)?;
    for (k, (method, beta, v)) in s.visits.iter().enumerate() {
        let area = root
            .clone()
            .shrink(((w * k as i32) as u32, 0), (w as u32, h as u32));
        let title = if method == "rsvac" {
            format!("rsVAC β = {beta}")
        } else {
            method.clone()
        };
        area.draw(&Text::new(title, (10, 6), ("sans-serif", 16)))
            .map_err(err)?;
        area.draw(&Text::new(
            format!(
                "falls {}, goal in {:.1} steps",
                v.cliff_falls, v.mean_steps_to_goal
            ),
            (10, 26),
            ("sans-serif", 12),
        ))
        .map_err(err)?;
        let max = v.counts.iter().copied().max().unwrap_or(1).max(1) as f64;
        for r in 0..g.rows {
            for c in 0..g.cols {
                let i = r * g.cols + c;
                let (x, y) = (10 + c as i32 * cell, 46 + r as i32 * cell);
                let color = match g.cells[i] {
                    b'W' => RGBColor(30, 30, 30),
                    _ => {
                        let t =
                            ((v.counts[i] as f64 + 1.0).ln() / (max + 1.0).ln()).clamp(0.0, 1.0);
                        let base = if g.cells[i] == b'C' {
                            (150.0, 150.0, 150.0)
                        } else {
                            (255.0, 255.0, 255.0)
                        };
                        RGBColor(
                            (base.0 * (1.0 - t) + 200.0 * t) as u8,
                            (base.1 * (1.0 - t) + 30.0 * t) as u8,
                            (base.2 * (1.0 - t) + 30.0 * t) as u8,
                        )
                    }
                };
                area.draw(&Rectangle::new(
                    [(x, y), (x + cell, y + cell)],
                    color.filled(),
                ))
                .map_err(err)?;
                area.draw(&Rectangle::new(
                    [(x, y), (x + cell, y + cell)],
                    RGBColor(200, 200, 200),
                ))
                .map_err(err)?;
                let label = match g.cells[i] {
                    b'S' => "S",
                    b'G' => "G",
                    b'C' => "C",
                    _ => "",
                };
                if !label.is_empty() {
                    area.draw(&Text::new(label, (x + 9, y + 7), ("sans-serif", 13)))
                        .map_err(err)?;
                }
            }
        }
    }
    root.present().map_err(err)?;
    Ok(())
}

/// Fig. 3a: expected return per iteration of each learner; Fig. 3b, c: β under
/// dual optimisation from each start.
pub fn curves(
    path: &Path,
    iterations: &[pb::TabularIteration],
    s: &CliffSummary,
) -> Result<(), DynErr> {
    let root = SVGBackend::new(path, (1500, 420)).into_drawing_area();
    root.fill(&WHITE).map_err(err)?;
    let panels = root.split_evenly((1, 3));
    let palette = |i: usize| Palette99::pick(i).to_rgba();
    // (a) expected return.
    {
        let all: Vec<&(String, Vec<(u64, f64)>)> = s.curves.iter().collect();
        let xmax = all
            .iter()
            .flat_map(|c| c.1.iter().map(|p| p.0))
            .max()
            .unwrap_or(1)
            .max(1) as f64;
        let (ymin, ymax) = all
            .iter()
            .flat_map(|c| c.1.iter().map(|p| p.1))
            .fold((f64::MAX, f64::MIN), |(l, h), y| (l.min(y), h.max(y)));
        let mut chart = ChartBuilder::on(&panels[0])
            .caption(
                "(a) expected return of the greedy policy",
                ("sans-serif", 17),
            )
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(50)
            .build_cartesian_2d((50.0..xmax).log_scale(), (ymin - 0.1)..(ymax + 0.1))
            .map_err(err)?;
        chart
            .configure_mesh()
            .x_desc("episode (log scale; mean over seeds)")
            .draw()
            .map_err(err)?;
        for (i, (name, pts)) in all.iter().enumerate() {
            let c = palette(i);
            chart
                .draw_series(LineSeries::new(
                    pts.iter().map(|&(x, y)| (x as f64, y)),
                    c.stroke_width(2),
                ))
                .map_err(err)?
                .label(name.clone())
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 18, y)], c.stroke_width(2))
                });
        }
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .position(SeriesLabelPosition::LowerRight)
            .draw()
            .map_err(err)?;
    }
    // (b), (c) dual β.
    for (panel, sign, title) in [
        (&panels[1], 1.0, "(b) dual β, β > 0"),
        (&panels[2], -1.0, "(c) dual β, β < 0"),
    ] {
        let series: Vec<(String, Vec<(f64, f64)>)> = s
            .dual_ends
            .iter()
            .filter(|e| e.0.signum() == sign)
            .map(|e| {
                let name = format!("rsvac-dual_from{}", e.0);
                let pts = iterations
                    .iter()
                    .filter(|it| it.method == name)
                    .map(|it| (it.step as f64, it.beta))
                    .collect();
                (format!("β₀ = {}", e.0), pts)
            })
            .collect();
        let xmax = series
            .iter()
            .flat_map(|s| s.1.iter().map(|p| p.0))
            .fold(1.0, f64::max);
        let (ymin, ymax) = series
            .iter()
            .flat_map(|s| s.1.iter().map(|p| p.1))
            .fold((f64::MAX, f64::MIN), |(l, h), y| (l.min(y), h.max(y)));
        if series.is_empty() {
            continue;
        }
        let mut chart = ChartBuilder::on(panel)
            .caption(title, ("sans-serif", 17))
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(50)
            .build_cartesian_2d(
                0.0..xmax,
                (ymin - 0.1 * ymin.abs())..(ymax + 0.1 * ymax.abs()),
            )
            .map_err(err)?;
        chart
            .configure_mesh()
            .x_desc("EM iteration")
            .y_desc("β")
            .draw()
            .map_err(err)?;
        for (i, (name, pts)) in series.iter().enumerate() {
            let c = palette(i);
            chart
                .draw_series(LineSeries::new(pts.iter().copied(), c.stroke_width(2)))
                .map_err(err)?
                .label(name.clone())
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 18, y)], c.stroke_width(2))
                });
        }
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .draw()
            .map_err(err)?;
    }
    root.present().map_err(err)?;
    Ok(())
}
