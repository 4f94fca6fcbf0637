//! Fig. 4 (`rsvac figure paths`): the evaluation trajectories of the 2D
//! world, one panel per β, on the square with its exit regions. Each
//! evaluation records the observations of its first `recording.eval_paths`
//! episodes (reset state first, exit state last; `pb::Path`); the figure
//! takes, per recording, the evaluation at the steps asked for (the last by
//! default) and draws up to `per_panel` of its episodes per panel, taken in
//! turn from each seed, each coloured by the region it left through.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use plotters::prelude::*;

use super::{Cell, EXITS};
use crate::config::Config;
use crate::env::stochastic2d::{LOW_FRACTION, MEDIUM_FRACTION};
use crate::event::{self, Event};
use crate::pb::ExitRegion;
use crate::recording::Recording;
use crate::tabular::figures::{DynErr, err};

/// One recorded evaluation episode: its (x, y) states and where it left.
#[derive(Debug, Clone, PartialEq)]
pub struct Episode {
    pub xy: Vec<[f64; 2]>,
    /// Index into [`EXITS`] (`timeout` for an episode cut at the step limit).
    pub exit: usize,
}

/// The recorded episodes of one evaluation of one run.
#[derive(Debug, Clone)]
pub struct Trajectories {
    pub path: PathBuf,
    pub cell: Cell,
    pub seed: u64,
    /// Environment steps when the evaluation ran.
    pub steps: u64,
    /// The square's half width (`env.stochastic2d.half_width`).
    pub half_width: f64,
    pub episodes: Vec<Episode>,
}

fn exit_index(region: ExitRegion, truncated: bool) -> usize {
    match (truncated, region) {
        (true, _) | (false, ExitRegion::None) => 5,
        (false, ExitRegion::Low) => 0,
        (false, ExitRegion::Medium) => 1,
        (false, ExitRegion::High) => 2,
        (false, ExitRegion::Wall) => 3,
        (false, ExitRegion::Top) => 4,
    }
}

/// Reads the evaluation of `path` at `at` environment steps (the last one
/// at or before it; the last one of all when `at` is none). `None` when the
/// recording has no evaluation there or recorded no episode of it.
pub fn load(path: &Path, cell: Cell, at: Option<u64>) -> anyhow::Result<Option<Trajectories>> {
    let rec = Recording::open(path)?;
    let h = &rec.header;
    let half_width = Config::from_recorded_toml(&h.config_toml)
        .map(|c| c.env.stochastic2d.half_width)
        .unwrap_or(7.0);
    let obs_dim = (h.obs_dim as usize).max(2);
    let eval = rec
        .events(event::EVAL)?
        .into_iter()
        .filter_map(|e| match e {
            Event::Eval(e) => Some(e),
            _ => None,
        })
        .rfind(|e| at.is_none_or(|s| e.step < s));
    let Some(eval) = eval.filter(|e| !e.paths.is_empty()) else {
        return Ok(None);
    };
    let episodes = eval
        .paths
        .iter()
        .map(|p| Episode {
            xy: p
                .obs
                .chunks_exact(obs_dim)
                .map(|o| [o[0] as f64, o[1] as f64])
                .collect(),
            exit: exit_index(p.exit_region(), p.truncated),
        })
        .collect();
    Ok(Some(Trajectories {
        path: path.to_path_buf(),
        cell,
        seed: h.seed,
        steps: eval.step + 1,
        half_width,
        episodes,
    }))
}

/// One panel: a cell and the episodes it draws, as (seed, steps, episode
/// index in its evaluation, episode).
#[derive(Debug, Clone)]
pub struct Panel<'a> {
    pub cell: Cell,
    pub seeds: Vec<u64>,
    pub half_width: f64,
    pub drawn: Vec<(u64, u64, usize, &'a Episode)>,
}

/// One panel per cell, in the order of [`super::curves`] (by environment,
/// agent, β); each draws up to `per_panel` episodes, the first of each seed
/// (in order of seeds), then the second of each, and so on, so that every
/// seed shows.
pub fn panels(runs: &[Trajectories], per_panel: usize) -> Vec<Panel<'_>> {
    let mut cells: Vec<&Cell> = Vec::new();
    for r in runs {
        if !cells.contains(&&r.cell) {
            cells.push(&r.cell);
        }
    }
    cells.sort_by(|a, b| a.partial_cmp(b).unwrap_or(std::cmp::Ordering::Equal));
    cells
        .into_iter()
        .map(|cell| {
            let mut here: Vec<&Trajectories> = runs.iter().filter(|r| r.cell == *cell).collect();
            here.sort_by_key(|r| r.seed);
            let most = here.iter().map(|r| r.episodes.len()).max().unwrap_or(0);
            let mut drawn = Vec::new();
            'fill: for k in 0..most {
                for r in &here {
                    if drawn.len() == per_panel {
                        break 'fill;
                    }
                    if let Some(e) = r.episodes.get(k) {
                        drawn.push((r.seed, r.steps, k, e));
                    }
                }
            }
            Panel {
                cell: cell.clone(),
                seeds: here.iter().map(|r| r.seed).collect(),
                half_width: here.iter().map(|r| r.half_width).fold(0.0, f64::max),
                drawn,
            }
        })
        .collect()
}

/// The drawn points as CSV: one row per state of every drawn episode.
pub fn csv(panels: &[Panel]) -> String {
    let mut s = String::from("env,agent,beta,dual,label,seed,steps,episode,exit,t,x,y\n");
    for p in panels {
        let c = &p.cell;
        let beta = c.beta.map_or(String::new(), |b| format!("{b}"));
        for (seed, steps, k, e) in &p.drawn {
            for (t, [x, y]) in e.xy.iter().enumerate() {
                let _ = writeln!(
                    s,
                    "{},{},{beta},{},\"{}\",{seed},{steps},{k},{},{t},{x},{y}",
                    c.env,
                    c.agent,
                    c.dual,
                    c.label(),
                    EXITS[e.exit]
                );
            }
        }
    }
    s
}

/// A table of what each panel draws: its episodes by exit region.
pub fn table(panels: &[Panel]) -> String {
    let mut s = format!("{:<28} {:>5} {:>6}", "cell", "seeds", "paths");
    for r in EXITS {
        let _ = write!(s, " {r:>7}");
    }
    s.push('\n');
    for p in panels {
        let _ = write!(
            s,
            "{:<28} {:>5} {:>6}",
            p.cell.label(),
            p.seeds.len(),
            p.drawn.len()
        );
        for k in 0..EXITS.len() {
            let n = p.drawn.iter().filter(|d| d.3.exit == k).count();
            let _ = write!(s, " {n:>7}");
        }
        s.push('\n');
    }
    s
}

/// The colour of each exit region (the Rerun view's, and a purple for
/// time-outs that a grey would hide among the walls).
pub const EXIT_COLORS: [RGBColor; 6] = [
    RGBColor(46, 160, 67),
    RGBColor(230, 160, 20),
    RGBColor(215, 40, 40),
    RGBColor(60, 60, 60),
    RGBColor(150, 150, 150),
    RGBColor(148, 103, 189),
];

/// Fig. 4 as an SVG: one square panel per cell, three to a row.
pub fn draw(path: &Path, panels: &[Panel]) -> Result<(), DynErr> {
    // The legend, on the first panel, names every region any panel shows.
    let mut shown = [false; 6];
    for p in panels {
        for d in &p.drawn {
            shown[d.3.exit] = true;
        }
    }
    let cols = panels.len().clamp(1, 3);
    let rows = panels.len().div_ceil(cols).max(1);
    let root = SVGBackend::new(path, (400 * cols as u32, 430 * rows as u32)).into_drawing_area();
    root.fill(&WHITE).map_err(err)?;
    for (i, (area, p)) in root
        .split_evenly((rows, cols))
        .iter()
        .zip(panels)
        .enumerate()
    {
        let w = p.half_width;
        let m = w * 1.08;
        let seeds = p.seeds.len();
        let steps: Vec<u64> = p.drawn.iter().map(|d| d.1).collect();
        let at = match (steps.iter().min(), steps.iter().max()) {
            (Some(a), Some(b)) if a == b => format!("at {}k steps", a / 1000),
            (Some(a), Some(b)) => format!("at {}k–{}k steps", a / 1000, b / 1000),
            _ => "no episodes".into(),
        };
        let mut chart = ChartBuilder::on(area)
            .caption(
                format!(
                    "{} ({seeds} seed{}, {} paths {at})",
                    p.cell.label(),
                    if seeds == 1 { "" } else { "s" },
                    p.drawn.len()
                ),
                ("sans-serif", 15),
            )
            .margin(10)
            .x_label_area_size(30)
            .y_label_area_size(42)
            .build_cartesian_2d(-m..m, -m..m)
            .map_err(err)?;
        chart
            .configure_mesh()
            .disable_mesh()
            .x_desc("x")
            .y_desc("y")
            .draw()
            .map_err(err)?;
        // The square's sides: the walls, the top, the bottom's regions.
        let (lo, me) = (w * LOW_FRACTION, w * MEDIUM_FRACTION);
        let edges: [(Vec<(f64, f64)>, usize); 8] = [
            (vec![(-lo, -w), (lo, -w)], 0),
            (vec![(lo, -w), (me, -w)], 1),
            (vec![(-me, -w), (-lo, -w)], 1),
            (vec![(me, -w), (w, -w)], 2),
            (vec![(-w, -w), (-me, -w)], 2),
            (vec![(-w, -w), (-w, w)], 3),
            (vec![(w, -w), (w, w)], 3),
            (vec![(-w, w), (w, w)], 4),
        ];
        for (edge, k) in edges {
            chart
                .draw_series(LineSeries::new(edge, EXIT_COLORS[k].stroke_width(5)))
                .map_err(err)?;
        }
        for (_, _, _, e) in &p.drawn {
            let col = EXIT_COLORS[e.exit];
            let pts: Vec<(f64, f64)> = e.xy.iter().map(|&[x, y]| (x, y)).collect();
            chart
                .draw_series(LineSeries::new(pts, col.mix(0.8).stroke_width(1)))
                .map_err(err)?;
        }
        chart
            .draw_series(std::iter::once(Circle::new((0.0, 0.0), 3, BLACK.filled())))
            .map_err(err)?;
        if i == 0 && shown.iter().any(|n| *n) {
            for k in (0..6).filter(|&k| shown[k]) {
                let col = EXIT_COLORS[k];
                chart
                    .draw_series(LineSeries::new(std::iter::empty::<(f64, f64)>(), col))
                    .map_err(err)?
                    .label(EXITS[k])
                    .legend(move |(x, y)| {
                        PathElement::new(vec![(x, y), (x + 18, y)], col.stroke_width(2))
                    });
            }
            chart
                .configure_series_labels()
                .background_style(WHITE.mix(0.85))
                .border_style(BLACK.mix(0.3))
                .position(SeriesLabelPosition::UpperRight)
                .draw()
                .map_err(err)?;
        }
    }
    root.present().map_err(err)?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn traj(beta: f64, seed: u64, n: usize) -> Trajectories {
        Trajectories {
            path: PathBuf::from(format!("b{beta}-s{seed}.mcap")),
            cell: Cell {
                env: "stochastic2d".into(),
                agent: "rsvac-sac".into(),
                beta: Some(beta),
                dual: false,
            },
            seed,
            steps: 30000,
            half_width: 7.0,
            episodes: (0..n)
                .map(|k| Episode {
                    xy: vec![[0.0, 0.0], [seed as f64, -(k as f64)]],
                    exit: k % 6,
                })
                .collect(),
        }
    }

    /// A panel per β, ordered by β; each takes the first episode of every
    /// seed before the second of any, up to its limit; the CSV holds every
    /// drawn state.
    #[test]
    fn each_panel_takes_episodes_from_every_seed_in_turn() {
        let runs = [traj(8.0, 1, 3), traj(-3.0, 0, 10), traj(8.0, 0, 10)];
        let p = panels(&runs, 4);
        assert_eq!(p.len(), 2);
        assert_eq!(p[0].cell.beta, Some(-3.0));
        assert_eq!(p[0].drawn.len(), 4);
        let at: Vec<(u64, usize)> = p[1].drawn.iter().map(|d| (d.0, d.2)).collect();
        assert_eq!(at, [(0, 0), (1, 0), (0, 1), (1, 1)]);
        assert_eq!(p[1].seeds, [0, 1]);
        let csv = csv(&p);
        assert_eq!(csv.lines().count(), 1 + 8 * 2);
        assert!(
            csv.contains(
                "stochastic2d,rsvac-sac,8,false,\"rsvac-sac β=8\",1,30000,1,medium,1,1,-1\n"
            ),
            "{csv}"
        );
        let t = table(&p);
        assert!(
            t.lines().nth(2).unwrap().starts_with("rsvac-sac β=8"),
            "{t}"
        );
        let dir = tempfile::tempdir().unwrap();
        draw(&dir.path().join("p.svg"), &p).unwrap();
        let svg = std::fs::read_to_string(dir.path().join("p.svg")).unwrap();
        assert!(svg.contains("rsvac-sac β=8 (2 seeds, 4 paths at 30k steps)"));
    }
}
