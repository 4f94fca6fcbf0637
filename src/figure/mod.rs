//! Figures from recordings (`rsvac figure`). Reads recordings only, never
//! re-runs anything: each recording is one cell of an experiment (its
//! environment, agent and β) and one seed; the figure draws, per cell, the
//! mean ± one standard deviation over its seeds of every evaluation against
//! environment steps, as §6.3's Figs. 6, 8 and 9 do: the return on top and the
//! percentage of evaluation steps in the risky region below, one column per
//! task. The numbers drawn are also written as CSV, so that a table in the
//! docs and the picture come from one computation.
//!
//! The standard deviation is the population one (over the n seeds, divided
//! by n), as NumPy's `std` computes it.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use plotters::prelude::*;

pub mod paths;
pub mod png;
pub mod rrd;

use crate::config::{AgentKind, Config, MUJOCO_ENVS};
use crate::evaluation::mean_std;
use crate::event::{self, Event};
use crate::recording::Recording;
use crate::tabular::figures::{DynErr, err};

/// What a figure groups its recordings by: the task, the agent and, for the
/// risk-sensitive agents, their risk parameter (`Config::risk`: rsVAC's β,
/// its initial value under dual β; MVPI's λ; expTD's β of exp(βG)).
#[derive(Debug, Clone, PartialEq, PartialOrd)]
pub struct Cell {
    pub env: String,
    pub agent: String,
    /// The risk parameter; none for the risk-neutral agents, TD3 and SAC.
    pub beta: Option<f64>,
    /// β is optimised (App. C) from `beta`.
    pub dual: bool,
}

impl Cell {
    /// The curve's name in the legend and the CSV.
    pub fn label(&self) -> String {
        let sym = AgentKind::from_name(&self.agent)
            .and_then(|a| a.risk_symbol())
            .unwrap_or("β");
        match (self.beta, self.dual) {
            (None, _) => self.agent.clone(),
            (Some(b), false) => format!("{} {sym}={b}", self.agent),
            (Some(b), true) => format!("{} {sym}₀={b} (dual)", self.agent),
        }
    }
}

/// One evaluation of one run (§6.3: 20 deterministic episodes).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Point {
    /// Environment steps taken when it ran (the evaluation's step + 1, as
    /// `rsvac info --evals` prints it).
    pub steps: u64,
    pub mean_return: f64,
    /// Fraction of its steps in the risky region, 0–1.
    pub risky: f64,
    /// Fractions of its episodes by exit region, 0–1, in [`EXITS`]' order
    /// (the 2D world's; zeros elsewhere).
    pub exits: [f64; 6],
}

/// The 2D world's exit regions, in the order of `Point::exits` (Fig. 5).
pub const EXITS: [&str; 6] = ["low", "medium", "high", "wall", "top", "timeout"];

/// One recording: its cell, seed and evaluations.
#[derive(Debug, Clone)]
pub struct Run {
    pub path: PathBuf,
    pub cell: Cell,
    pub seed: u64,
    pub points: Vec<Point>,
}

/// A cell's curve at one evaluation: over the seeds that reached it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Row {
    pub steps: u64,
    pub seeds: usize,
    pub return_mean: f64,
    pub return_std: f64,
    /// Percent, 0–100.
    pub risky_mean: f64,
    pub risky_std: f64,
    /// Percent of episodes by exit region ([`EXITS`]), mean and std over seeds.
    pub exits_mean: [f64; 6],
    pub exits_std: [f64; 6],
}

/// A cell, the seeds found for it and its rows, in order of steps.
#[derive(Debug, Clone)]
pub struct Curve {
    pub cell: Cell,
    pub seeds: Vec<u64>,
    pub rows: Vec<Row>,
    /// What is missing: seeds whose run stopped short of the others.
    pub notes: Vec<String>,
}

/// An axis tick in environment steps: thousands, with as many decimals as
/// the tick has (plotters puts ticks on round numbers, so at most three), so
/// that no two ticks of a short run read alike ("0.25k", "0.5k", "1k").
pub fn steps_label(x: f64) -> String {
    let k = format!("{:.3}", x / 1000.0);
    let k = k.trim_end_matches('0').trim_end_matches('.');
    format!("{}k", if k == "-0" { "0" } else { k })
}

/// Reads one recording's cell and evaluations.
pub fn load(path: &Path) -> anyhow::Result<Run> {
    let rec = Recording::open(path)?;
    // A result card is read as the recording it was made of, once it is
    // shown to hold the messages it was made with.
    if crate::card::is_card(&rec) {
        crate::card::check(&rec)?;
    }
    let h = &rec.header;
    let agent = AgentKind::ALL
        .iter()
        .find(|a| a.as_str() == h.agent)
        .copied()
        .ok_or_else(|| {
            anyhow::anyhow!(
                "{}: agent {:?} is not one this version knows",
                path.display(),
                h.agent
            )
        })?;
    let cfg = Config::from_recorded_toml(&h.config_toml).ok();
    let dual = cfg.as_ref().is_some_and(|c| c.dual_beta.enabled);
    let risk = match agent.baseline() {
        true => cfg.as_ref().and_then(|c| c.risk()),
        false => agent.risk_sensitive().then_some(h.beta),
    };
    let cell = Cell {
        env: h.env.clone(),
        agent: h.agent.clone(),
        beta: risk,
        dual: dual && agent.risk_sensitive(),
    };
    let points = rec
        .events(event::EVAL)?
        .into_iter()
        .filter_map(|e| match e {
            Event::Eval(e) => Some(Point {
                steps: e.step + 1,
                mean_return: e.mean_return,
                risky: e.risky_fraction,
                exits: [e.low, e.medium, e.high, e.wall, e.top, e.timeout],
            }),
            _ => None,
        })
        .collect();
    Ok(Run {
        path: path.to_path_buf(),
        cell,
        seed: h.seed,
        points,
    })
}

/// The `.mcap` files among `paths`: files as given, directories searched
/// recursively, in sorted order.
pub fn recordings(paths: &[PathBuf]) -> anyhow::Result<Vec<PathBuf>> {
    let mut out = Vec::new();
    for p in paths {
        if p.is_dir() {
            for f in crate::recording::files_under(p, &["mcap", crate::card::EXTENSION]) {
                out.push(
                    f.map_err(|e| anyhow::anyhow!("cannot read directory {}: {e}", p.display()))?,
                );
            }
        } else if p.exists() {
            out.push(p.clone());
        } else {
            anyhow::bail!("{}: no such file or directory", p.display());
        }
    }
    if out.is_empty() {
        anyhow::bail!("no recordings (.mcap) or cards (.card) in {}", join(paths));
    }
    Ok(out)
}

fn join(paths: &[PathBuf]) -> String {
    paths
        .iter()
        .map(|p| p.display().to_string())
        .collect::<Vec<_>>()
        .join(", ")
}

/// Groups runs into one curve per cell (ordered by task, as §6.3 lists them,
/// then agent and β). Two recordings of the same cell and seed are an error
/// that names both: a mean over them would count one seed twice.
pub fn curves(runs: &[Run]) -> anyhow::Result<Vec<Curve>> {
    let mut cells: Vec<(Cell, Vec<&Run>)> = Vec::new();
    for run in runs {
        match cells.iter_mut().find(|(c, _)| *c == run.cell) {
            Some((_, v)) => {
                if let Some(twin) = v.iter().find(|r| r.seed == run.seed) {
                    anyhow::bail!(
                        "{} and {} are the same cell ({}, {}) and seed {}: remove one",
                        twin.path.display(),
                        run.path.display(),
                        run.cell.env,
                        run.cell.label(),
                        run.seed
                    );
                }
                v.push(run);
            }
            None => cells.push((run.cell.clone(), vec![run])),
        }
    }
    let task = |env: &str| {
        MUJOCO_ENVS
            .iter()
            .position(|e| *e == env)
            .unwrap_or(usize::MAX)
    };
    let key = |c: &Cell| {
        let beta = c.beta.unwrap_or(f64::NEG_INFINITY);
        (task(&c.env), c.env.clone(), c.agent.clone(), beta, c.dual)
    };
    cells.sort_by(|(a, _), (b, _)| {
        key(a)
            .partial_cmp(&key(b))
            .unwrap_or(std::cmp::Ordering::Equal)
    });
    let mut out = Vec::new();
    for (cell, mut runs) in cells {
        runs.sort_by_key(|r| r.seed);
        let mut at: BTreeMap<u64, Vec<Point>> = BTreeMap::new();
        for r in &runs {
            for p in &r.points {
                at.entry(p.steps).or_default().push(*p);
            }
        }
        let rows = at
            .into_iter()
            .map(|(steps, ps)| {
                let ret: Vec<f64> = ps.iter().map(|p| p.mean_return).collect();
                let risky: Vec<f64> = ps.iter().map(|p| 100.0 * p.risky).collect();
                let ((return_mean, return_std), (risky_mean, risky_std)) =
                    (mean_std(&ret), mean_std(&risky));
                let (mut exits_mean, mut exits_std) = ([0.0; 6], [0.0; 6]);
                for k in 0..EXITS.len() {
                    let v: Vec<f64> = ps.iter().map(|p| 100.0 * p.exits[k]).collect();
                    (exits_mean[k], exits_std[k]) = mean_std(&v);
                }
                Row {
                    steps,
                    seeds: ps.len(),
                    return_mean,
                    return_std,
                    risky_mean,
                    risky_std,
                    exits_mean,
                    exits_std,
                }
            })
            .collect::<Vec<_>>();
        let longest = runs.iter().map(|r| r.points.len()).max().unwrap_or(0);
        let notes = runs
            .iter()
            .filter(|r| r.points.len() < longest)
            .map(|r| {
                format!(
                    "{} {}: seed {} has {} of {} evaluations ({})",
                    cell.env,
                    cell.label(),
                    r.seed,
                    r.points.len(),
                    longest,
                    r.path.display()
                )
            })
            .collect();
        out.push(Curve {
            seeds: runs.iter().map(|r| r.seed).collect(),
            cell,
            rows,
            notes,
        });
    }
    Ok(out)
}

/// The plotted numbers, one line per cell and evaluation.
pub fn csv(curves: &[Curve]) -> String {
    let cols = [
        "return_mean",
        "return_std",
        "risky_pct_mean",
        "risky_pct_std",
    ]
    .map(String::from);
    csv_with(curves, &cols, |r| {
        vec![r.return_mean, r.return_std, r.risky_mean, r.risky_std]
    })
}

/// A CSV of the curves: the cell and evaluation columns, then `cols` with
/// the values `values` gives each row.
fn csv_with(curves: &[Curve], cols: &[String], values: impl Fn(&Row) -> Vec<f64>) -> String {
    let mut s = String::from("env,agent,risk,dual_beta,label,steps,seeds");
    for c in cols {
        let _ = write!(s, ",{c}");
    }
    s.push('\n');
    for c in curves {
        let risk = c.cell.beta.map(|b| b.to_string()).unwrap_or_default();
        for r in &c.rows {
            let _ = write!(
                s,
                "{},{},{},{},\"{}\",{},{}",
                c.cell.env,
                c.cell.agent,
                risk,
                c.cell.dual,
                c.cell.label(),
                r.steps,
                r.seeds
            );
            for v in values(r) {
                let _ = write!(s, ",{v}");
            }
            s.push('\n');
        }
    }
    s
}

/// The curves as a text table, per cell: what the figure draws, in numbers.
pub fn table(curves: &[Curve]) -> String {
    let mut s = String::new();
    for c in curves {
        let seeds: Vec<String> = c.seeds.iter().map(|x| x.to_string()).collect();
        let _ = writeln!(
            s,
            "{} {} (seeds {}):\n     steps seeds       return (± std)    % risky (± std)",
            c.cell.env,
            c.cell.label(),
            seeds.join(", ")
        );
        for r in &c.rows {
            let _ = writeln!(
                s,
                "  {:>8} {:>5} {:>10.1} ± {:<8.1} {:>6.1} ± {:<6.1}",
                r.steps, r.seeds, r.return_mean, r.return_std, r.risky_mean, r.risky_std
            );
        }
    }
    s
}

/// Fig. 5's numbers, one line per cell and evaluation: the percentage of
/// episodes by exit region, mean and std over seeds.
pub fn csv_exits(curves: &[Curve]) -> String {
    let cols: Vec<String> = EXITS
        .iter()
        .flat_map(|r| [format!("{r}_pct_mean"), format!("{r}_pct_std")])
        .collect();
    csv_with(curves, &cols, |r| {
        (0..EXITS.len())
            .flat_map(|k| [r.exits_mean[k], r.exits_std[k]])
            .collect()
    })
}

/// Fig. 5's curves as a text table, per cell.
pub fn table_exits(curves: &[Curve]) -> String {
    let mut s = String::new();
    for c in curves {
        let seeds: Vec<String> = c.seeds.iter().map(|x| x.to_string()).collect();
        let _ = write!(
            s,
            "{} {} (seeds {}), % of episodes (± std):\n     steps seeds",
            c.cell.env,
            c.cell.label(),
            seeds.join(", ")
        );
        for r in EXITS {
            let _ = write!(s, " {r:>13}");
        }
        s.push('\n');
        for r in &c.rows {
            let _ = write!(s, "  {:>8} {:>5}", r.steps, r.seeds);
            for k in 0..EXITS.len() {
                let _ = write!(s, " {:>5.1} ± {:<5.1}", r.exits_mean[k], r.exits_std[k]);
            }
            s.push('\n');
        }
    }
    s
}

/// One colour per curve, in the order of the legend (matplotlib's tab10).
const COLORS: [RGBColor; 8] = [
    RGBColor(31, 119, 180),
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
    RGBColor(255, 127, 14),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(127, 127, 127),
];

/// Figs. 6, 8 and 9's shape as an SVG: one column per task, the return on
/// top and the % of evaluation steps in the risky region below; one colour
/// per label (the same in every column), each curve the mean over seeds with
/// a band of ± one standard deviation.
pub fn draw_mujoco(path: &Path, curves: &[Curve]) -> Result<(), DynErr> {
    let mut envs: Vec<&str> = Vec::new();
    for c in curves {
        if !envs.contains(&c.cell.env.as_str()) {
            envs.push(&c.cell.env);
        }
    }
    let mut labels: Vec<String> = Vec::new();
    for c in curves {
        if !labels.contains(&c.cell.label()) {
            labels.push(c.cell.label());
        }
    }
    let color = |label: &str| {
        let i = labels.iter().position(|l| l == label).unwrap_or(0);
        COLORS[i % COLORS.len()]
    };
    let width = 520 * envs.len().max(1) as u32;
    let root = SVGBackend::new(path, (width, 760)).into_drawing_area();
    root.fill(&WHITE).map_err(err)?;
    let columns = root.split_evenly((1, envs.len().max(1)));
    for (col, env) in columns.iter().zip(&envs) {
        let (top, bottom) = col.split_vertically(380);
        let here: Vec<&Curve> = curves.iter().filter(|c| c.cell.env == *env).collect();
        let x_max = here
            .iter()
            .flat_map(|c| c.rows.iter().map(|r| r.steps))
            .max()
            .unwrap_or(1) as f64;
        let (lo, hi) =
            here.iter()
                .flat_map(|c| c.rows.iter())
                .fold((f64::MAX, f64::MIN), |(l, h), r| {
                    (
                        l.min(r.return_mean - r.return_std),
                        h.max(r.return_mean + r.return_std),
                    )
                });
        let pad = ((hi - lo) * 0.05).max(1.0);
        for (panel, is_return) in [(&top, true), (&bottom, false)] {
            let y = match is_return {
                true => (lo - pad)..(hi + pad),
                false => -2.0..102.0,
            };
            let mut chart = ChartBuilder::on(panel)
                .caption(
                    match is_return {
                        true => format!("{env}: return"),
                        false => format!("{env}: % of steps in the risky region"),
                    },
                    ("sans-serif", 17),
                )
                .margin(10)
                .x_label_area_size(36)
                .y_label_area_size(54)
                .build_cartesian_2d(0.0..x_max, y)
                .map_err(err)?;
            chart
                .configure_mesh()
                .x_desc("environment steps")
                .y_desc(if is_return { "return" } else { "% risky" })
                .x_label_formatter(&|x| steps_label(*x))
                .y_label_formatter(&|y| format!("{y:.0}"))
                .light_line_style(RGBColor(240, 240, 240))
                .draw()
                .map_err(err)?;
            for c in &here {
                let col = color(&c.cell.label());
                // (steps, mean, std) of the panel's quantity.
                let pts: Vec<(f64, f64, f64)> = c
                    .rows
                    .iter()
                    .map(|r| match is_return {
                        true => (r.steps as f64, r.return_mean, r.return_std),
                        false => (r.steps as f64, r.risky_mean, r.risky_std),
                    })
                    .collect();
                let seeds = c.seeds.len();
                let label = format!(
                    "{} ({seeds} seed{})",
                    c.cell.label(),
                    if seeds == 1 { "" } else { "s" }
                );
                mean_and_band(&mut chart, &pts, col, 0.18, label)?;
            }
            if is_return {
                legend(&mut chart, SeriesLabelPosition::UpperLeft)?;
            }
        }
    }
    root.present().map_err(err)?;
    Ok(())
}

type Chart<'a, 'b> = ChartContext<
    'a,
    SVGBackend<'b>,
    Cartesian2d<plotters::coord::types::RangedCoordf64, plotters::coord::types::RangedCoordf64>,
>;

/// A curve: `pts` (x, mean, std) as its mean line over a band of ± one std
/// (`alpha` its opacity), in `col`, named `label` in the legend.
fn mean_and_band(
    chart: &mut Chart<'_, '_>,
    pts: &[(f64, f64, f64)],
    col: RGBColor,
    alpha: f64,
    label: String,
) -> Result<(), DynErr> {
    let band: Vec<(f64, f64)> = pts
        .iter()
        .map(|&(x, m, s)| (x, m + s))
        .chain(pts.iter().rev().map(|&(x, m, s)| (x, m - s)))
        .collect();
    chart
        .draw_series(std::iter::once(Polygon::new(band, col.mix(alpha).filled())))
        .map_err(err)?;
    let mean: Vec<(f64, f64)> = pts.iter().map(|&(x, m, _)| (x, m)).collect();
    chart
        .draw_series(LineSeries::new(mean, col.stroke_width(2)))
        .map_err(err)?
        .label(label)
        .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], col.stroke_width(2)));
    Ok(())
}

/// The chart's legend at `pos`.
fn legend<'b>(chart: &mut Chart<'b, 'b>, pos: SeriesLabelPosition) -> Result<(), DynErr> {
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK.mix(0.3))
        .position(pos)
        .draw()
        .map_err(err)
}

/// Fig. 5's shape as an SVG: one panel per cell (β), three to a row, the
/// percentage of evaluation episodes by exit region against steps, each
/// region's mean over seeds with a band of ± one standard deviation.
pub fn draw_exits(path: &Path, curves: &[Curve]) -> Result<(), DynErr> {
    let cols = curves.len().clamp(1, 3);
    let rows = curves.len().div_ceil(cols).max(1);
    let root = SVGBackend::new(path, (460 * cols as u32, 340 * rows as u32)).into_drawing_area();
    root.fill(&WHITE).map_err(err)?;
    let panels = root.split_evenly((rows, cols));
    for (i, (panel, c)) in panels.iter().zip(curves).enumerate() {
        let x_max = c.rows.iter().map(|r| r.steps).max().unwrap_or(1) as f64;
        let seeds = c.seeds.len();
        let mut chart = ChartBuilder::on(panel)
            .caption(
                format!(
                    "{} ({seeds} seed{})",
                    c.cell.label(),
                    if seeds == 1 { "" } else { "s" }
                ),
                ("sans-serif", 17),
            )
            .margin(10)
            .x_label_area_size(36)
            .y_label_area_size(48)
            .build_cartesian_2d(0.0..x_max, -2.0..102.0)
            .map_err(err)?;
        chart
            .configure_mesh()
            .x_desc("environment steps")
            .y_desc("% of episodes")
            .x_label_formatter(&|x| steps_label(*x))
            .y_label_formatter(&|y| format!("{y:.0}"))
            .light_line_style(RGBColor(240, 240, 240))
            .draw()
            .map_err(err)?;
        for (k, region) in EXITS.iter().enumerate() {
            let col = COLORS[k % COLORS.len()];
            let pts: Vec<(f64, f64, f64)> = c
                .rows
                .iter()
                .map(|r| (r.steps as f64, r.exits_mean[k], r.exits_std[k]))
                .collect();
            mean_and_band(&mut chart, &pts, col, 0.15, region.to_string())?;
        }
        if i == 0 {
            legend(&mut chart, SeriesLabelPosition::UpperRight)?;
        }
    }
    root.present().map_err(err)?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Ticks in thousands keep their decimals, so that a short run's ticks
    /// read apart (issue 42 saw "0k 0k 0k 1k 1k" on a 2,500-step sweep).
    #[test]
    fn step_ticks_of_a_short_run_read_apart() {
        let ticks: Vec<String> = (0..=10)
            .map(|i| steps_label(f64::from(i) * 250.0))
            .collect();
        assert_eq!(
            ticks,
            [
                "0k", "0.25k", "0.5k", "0.75k", "1k", "1.25k", "1.5k", "1.75k", "2k", "2.25k",
                "2.5k"
            ]
        );
        assert_eq!(steps_label(1_000_000.0), "1000k");
        assert_eq!(steps_label(12_500.0), "12.5k");
        assert_eq!(steps_label(-0.0), "0k");
    }

    /// Fig. 5's rows: two seeds whose exits are set give each region's
    /// mean and population std over them, in percent, in the CSV too.
    #[test]
    fn exit_rows_are_the_mean_and_std_over_seeds() {
        let mk = |seed: u64, exits: [f64; 6]| Run {
            path: PathBuf::from(format!("s{seed}.mcap")),
            cell: Cell {
                env: "stochastic2d".into(),
                agent: "rsvac-sac".into(),
                beta: Some(-3.0),
                dual: false,
            },
            seed,
            points: vec![Point {
                steps: 1000,
                mean_return: 0.0,
                risky: 0.0,
                exits,
            }],
        };
        let runs = [
            mk(0, [0.9, 0.1, 0.0, 0.0, 0.0, 0.0]),
            mk(1, [0.5, 0.3, 0.0, 0.2, 0.0, 0.0]),
        ];
        let c = curves(&runs).unwrap();
        assert_eq!(c.len(), 1);
        let r = &c[0].rows[0];
        let want_mean = [70.0, 20.0, 0.0, 10.0, 0.0, 0.0];
        let want_std = [20.0, 10.0, 0.0, 10.0, 0.0, 0.0];
        for k in 0..6 {
            assert!(
                (r.exits_mean[k] - want_mean[k]).abs() < 1e-9,
                "{k}: {:?}",
                r.exits_mean
            );
            assert!(
                (r.exits_std[k] - want_std[k]).abs() < 1e-9,
                "{k}: {:?}",
                r.exits_std
            );
        }
        let csv = csv_exits(&c);
        let line = csv.lines().nth(1).unwrap();
        assert!(
            line.starts_with("stochastic2d,rsvac-sac,-3,false,\"rsvac-sac β=-3\",1000,2,70"),
            "{line}"
        );
        assert_eq!(csv.lines().next().unwrap().split(',').count(), 7 + 12);
        let dir = tempfile::tempdir().unwrap();
        draw_exits(&dir.path().join("e.svg"), &c).unwrap();
        let svg = std::fs::read_to_string(dir.path().join("e.svg")).unwrap();
        assert!(svg.contains("rsvac-sac β=-3 (2 seeds)") && svg.contains("timeout"));
    }

    fn run(agent: &str, beta: Option<f64>, seed: u64, points: &[(u64, f64, f64)]) -> Run {
        Run {
            path: PathBuf::from(format!("{agent}-{seed}.mcap")),
            cell: Cell {
                env: "inverted-pendulum".into(),
                agent: agent.into(),
                beta,
                dual: false,
            },
            seed,
            points: points
                .iter()
                .map(|&(steps, mean_return, risky)| Point {
                    steps,
                    mean_return,
                    risky,
                    exits: [0.0; 6],
                })
                .collect(),
        }
    }

    /// Two seeds with set evaluations: the mean, the population standard
    /// deviation and the percentage are exact; a seed that stopped early
    /// leaves later rows to the others and is named.
    #[test]
    fn the_curve_is_the_mean_and_std_over_seeds_at_each_evaluation() {
        let runs = [
            run("td3", None, 1, &[(5000, 10.0, 0.2), (10000, 900.0, 0.5)]),
            run("td3", None, 2, &[(5000, 30.0, 0.4), (10000, 1000.0, 0.1)]),
            run("td3", None, 3, &[(5000, 20.0, 0.3)]),
            run("rsvac-td3", Some(-8.0), 1, &[(5000, 7.0, 0.0)]),
        ];
        let c = curves(&runs).unwrap();
        assert_eq!(c.len(), 2);
        let td3 = c.iter().find(|c| c.cell.agent == "td3").unwrap();
        assert_eq!(td3.seeds, vec![1, 2, 3]);
        let r = td3.rows[0];
        assert_eq!((r.steps, r.seeds, r.return_mean), (5000, 3, 20.0));
        assert!((r.return_std - (200.0f64 / 3.0).sqrt()).abs() < 1e-12);
        assert!((r.risky_mean - 30.0).abs() < 1e-12);
        assert!((r.risky_std - (200.0f64 / 3.0).sqrt()).abs() < 1e-9);
        let r = td3.rows[1];
        assert_eq!(
            (r.steps, r.seeds, r.return_mean, r.return_std),
            (10000, 2, 950.0, 50.0)
        );
        assert!((r.risky_mean - 30.0).abs() < 1e-12 && (r.risky_std - 20.0).abs() < 1e-12);
        assert_eq!(td3.notes.len(), 1);
        assert!(
            td3.notes[0].contains("seed 3 has 1 of 2"),
            "{:?}",
            td3.notes
        );
        let rs = c.iter().find(|c| c.cell.agent == "rsvac-td3").unwrap();
        assert_eq!(rs.cell.label(), "rsvac-td3 β=-8");
        assert_eq!((rs.rows[0].return_mean, rs.rows[0].return_std), (7.0, 0.0));
        let csv = csv(&c);
        assert!(
            csv.contains("inverted-pendulum,td3,,false,\"td3\",10000,2,950,50,30"),
            "{csv}"
        );
    }

    /// Two recordings of one cell and seed would count it twice.
    #[test]
    fn a_seed_recorded_twice_is_an_error_naming_both_files() {
        let a = run("td3", None, 1, &[(5000, 1.0, 0.0)]);
        let mut b = a.clone();
        b.path = PathBuf::from("copy.mcap");
        let e = curves(&[a, b]).unwrap_err().to_string();
        assert!(e.contains("td3-1.mcap") && e.contains("copy.mcap"), "{e}");
    }

    /// Each β of an rsVAC agent is a curve of its own (Fig. 8).
    #[test]
    fn each_beta_is_its_own_curve_and_the_svg_is_written() {
        let runs = [
            run("rsvac-sac", Some(-8.0), 1, &[(5000, 1.0, 0.0)]),
            run("rsvac-sac", Some(8.0), 1, &[(5000, 2.0, 1.0)]),
        ];
        let c = curves(&runs).unwrap();
        assert_eq!(c.len(), 2);
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("f.svg");
        draw_mujoco(&path, &c).unwrap();
        let svg = std::fs::read_to_string(&path).unwrap();
        assert!(svg.contains("rsvac-sac β=-8 (1 seed)") && svg.contains("rsvac-sac β=8"));
    }
}
