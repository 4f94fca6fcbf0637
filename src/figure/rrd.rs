//! Every figure also as an `.rrd` for Rerun: one entity per cell,
//! `figure/<env>/<agent>/<risk>` (`risk_-3`, `risk0_1_dual` under dual β, `neutral`), holding the numbers the SVG draws, so that
//! curves of several figures can be laid over one another in the viewer.
//!
//! - `mujoco`: `…/return/{mean,upper,lower}` and `…/risky/{mean,upper,lower}`
//!   (percent; upper and lower are mean ± one std), on the `steps` timeline;
//! - `exits`: `…/exits/<region>/{mean,upper,lower}`, on `steps`;
//! - `paths`: `…/square` (static) and `…/paths`, one line strip per drawn
//!   episode coloured by its exit region, `…/paths/seed` per episode.

use std::path::Path;

use super::paths::{EXIT_COLORS, Panel};
use super::{Cell, Curve, EXITS};

/// The entity of a cell: its environment, agent and risk parameter.
fn entity(cell: &Cell, tail: &[&str]) -> rerun::EntityPath {
    let risk = match (cell.beta, cell.dual) {
        (None, _) => "neutral".to_string(),
        (Some(b), false) => format!("risk_{b}"),
        (Some(b), true) => format!("risk0_{b}_dual"),
    };
    let parts = ["figure", &cell.env, &cell.agent, &risk]
        .into_iter()
        .chain(tail.iter().copied())
        .map(rerun::EntityPathPart::new)
        .collect();
    rerun::EntityPath::new(parts)
}

fn stream(path: &Path) -> anyhow::Result<rerun::RecordingStream> {
    rerun::RecordingStreamBuilder::new("rsvac-figure")
        .save(path)
        .map_err(|e| anyhow::anyhow!("cannot create {}: {e}", path.display()))
}

/// The mean and its ± one std band as three series under `at`.
fn band(
    rec: &rerun::RecordingStream,
    cell: &Cell,
    at: &[&str],
    mean: f64,
    std: f64,
) -> anyhow::Result<()> {
    for (name, v) in [("mean", mean), ("upper", mean + std), ("lower", mean - std)] {
        let mut tail = at.to_vec();
        tail.push(name);
        rec.log(entity(cell, &tail), &rerun::Scalars::single(v))?;
    }
    Ok(())
}

/// Figs. 6, 8 and 9 (`mujoco`) or Fig. 5 (`exits`) as Rerun series.
pub fn write_curves(path: &Path, curves: &[Curve], exits: bool) -> anyhow::Result<()> {
    let rec = stream(path)?;
    for c in curves {
        for r in &c.rows {
            rec.set_time_sequence("steps", r.steps as i64);
            if exits {
                for (k, region) in EXITS.iter().enumerate() {
                    band(
                        &rec,
                        &c.cell,
                        &["exits", region],
                        r.exits_mean[k],
                        r.exits_std[k],
                    )?;
                }
            } else {
                band(&rec, &c.cell, &["return"], r.return_mean, r.return_std)?;
                band(&rec, &c.cell, &["risky"], r.risky_mean, r.risky_std)?;
            }
        }
    }
    rec.flush_blocking()
        .map_err(|e| anyhow::anyhow!("cannot write {}: {e}", path.display()))?;
    Ok(())
}

/// Fig. 4 (`paths`) as Rerun line strips, in the paper's coordinates (y up).
pub fn write_paths(path: &Path, panels: &[Panel]) -> anyhow::Result<()> {
    let rec = stream(path)?;
    let rgb = |k: usize| {
        let c = EXIT_COLORS[k];
        rerun::Color::from_rgb(c.0, c.1, c.2)
    };
    for p in panels {
        let w = p.half_width as f32;
        rec.log_static(
            entity(&p.cell, &["square"]),
            &rerun::LineStrips2D::new([[[-w, -w], [w, -w], [w, w], [-w, w], [-w, -w]]])
                .with_colors([rerun::Color::from_rgb(120, 120, 120)]),
        )?;
        let strips: Vec<Vec<[f32; 2]>> = p
            .drawn
            .iter()
            .map(|d| d.3.xy.iter().map(|&[x, y]| [x as f32, y as f32]).collect())
            .collect();
        let labels: Vec<String> = p
            .drawn
            .iter()
            .map(|d| format!("seed {} episode {} ({})", d.0, d.2, EXITS[d.3.exit]))
            .collect();
        rec.log_static(
            entity(&p.cell, &["paths"]),
            &rerun::LineStrips2D::new(strips)
                .with_colors(p.drawn.iter().map(|d| rgb(d.3.exit)))
                .with_labels(labels)
                .with_radii([0.04]),
        )?;
    }
    rec.flush_blocking()
        .map_err(|e| anyhow::anyhow!("cannot write {}: {e}", path.display()))?;
    Ok(())
}
