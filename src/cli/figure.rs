//! `rsvac figure`: the paper's figures from recordings (`crate::figure`).

use std::path::PathBuf;

use clap::{Args, ValueEnum};

use crate::figure;

/// Which figure to draw.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Kind {
    /// Figs. 6, 8, 9: return (top) and % of evaluation steps in the risky
    /// region (bottom) against steps, one column per MuJoCo task, one curve
    /// per agent and β, mean ± one standard deviation over seeds.
    Mujoco,
    /// Fig. 5: the 2D world's exit regions (% of evaluation episodes)
    /// against steps, one panel per β, mean ± one standard deviation over
    /// seeds.
    Exits,
    /// Fig. 4: the 2D world's evaluation trajectories, one panel per β,
    /// each coloured by the region it left through.
    Paths,
}

#[derive(Debug, Args)]
pub struct FigureArgs {
    /// The figure to draw.
    #[arg(value_enum)]
    pub kind: Kind,
    /// Recordings, or directories searched recursively for `.mcap` files.
    #[arg(required = true)]
    pub paths: Vec<PathBuf>,
    /// Output path without extension: writes OUT.svg, OUT.csv (the plotted
    /// numbers) and OUT.rrd (the same, one entity per cell, for Rerun);
    /// default recordings/figures/KIND.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// `paths`: the evaluation at (or last before) this many environment
    /// steps of each recording; default the last.
    #[arg(long, value_name = "STEPS")]
    pub at: Option<u64>,
    /// `paths`: the most episodes a panel draws, taken in turn from each
    /// seed (Fig. 4 draws 10).
    #[arg(long, value_name = "N", default_value_t = 10)]
    pub paths_per_panel: usize,
    /// Print no table of the curves.
    #[arg(short, long)]
    pub quiet: bool,
}

/// For each sweep directory among `paths`, a note of its cells that are
/// not complete: what a figure of a partial sweep lacks.
fn partial_sweeps(paths: &[PathBuf]) {
    use crate::sweep::{Manifest, State, state_on_disk};
    for dir in paths.iter().filter(|p| p.is_dir()) {
        let Ok(m) = Manifest::read(dir) else { continue };
        let states: Vec<State> = m
            .cell
            .iter()
            .map(|c| state_on_disk(&dir_relative(dir, &c.path), m.steps))
            .collect();
        let count = |s: State| states.iter().filter(|x| **x == s).count();
        let (pending, truncated) = (count(State::Pending), count(State::Truncated));
        if pending + truncated > 0 {
            eprintln!(
                "rsvac: note: sweep {} is partial: {} of {} cells complete, {pending} not recorded yet (not drawn), {truncated} truncated (drawn to where they stop)",
                m.name,
                count(State::Complete),
                m.cell.len()
            );
        }
    }
}

/// A manifest's cell path (relative to where the sweep ran, ending in
/// `<name>/…`) under the sweep directory `dir` as given here.
fn dir_relative(dir: &std::path::Path, cell: &std::path::Path) -> PathBuf {
    let name = dir.file_name().unwrap_or_default();
    let mut tail = PathBuf::new();
    let mut found = false;
    for part in cell.iter() {
        if found {
            tail.push(part);
        } else if part == name {
            found = true;
        }
    }
    match found {
        true => dir.join(tail),
        false => cell.to_path_buf(),
    }
}

pub fn run(a: FigureArgs) -> anyhow::Result<u8> {
    partial_sweeps(&a.paths);
    let files = figure::recordings(&a.paths)?;
    let mut runs = Vec::with_capacity(files.len());
    for f in &files {
        let run = figure::load(f)?;
        match a.kind {
            Kind::Mujoco if !crate::config::MUJOCO_ENVS.contains(&run.cell.env.as_str()) => {
                anyhow::bail!(
                    "{}: environment {:?} is not a MuJoCo task (figure mujoco draws {})",
                    f.display(),
                    run.cell.env,
                    crate::config::MUJOCO_ENVS.join(", ")
                );
            }
            Kind::Exits | Kind::Paths if run.cell.env != "stochastic2d" => {
                anyhow::bail!(
                    "{}: environment {:?} is not the 2D world (figure exits and paths draw stochastic2d)",
                    f.display(),
                    run.cell.env
                );
            }
            Kind::Mujoco | Kind::Exits | Kind::Paths => {}
        }
        if run.points.is_empty() {
            eprintln!(
                "rsvac: note: {} has no evaluation yet; left out",
                f.display()
            );
            continue;
        }
        runs.push(run);
    }
    if runs.is_empty() {
        anyhow::bail!(
            "none of the {} recordings has an evaluation to draw",
            files.len()
        );
    }
    let out = a.out.clone().unwrap_or_else(|| {
        PathBuf::from("recordings/figures").join(match a.kind {
            Kind::Mujoco => "mujoco",
            Kind::Exits => "exits",
            Kind::Paths => "paths",
        })
    });
    if let Some(dir) = out.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir)
            .map_err(|e| anyhow::anyhow!("cannot create {}: {e}", dir.display()))?;
    }
    let (svg, csv, rrd) = (
        out.with_extension("svg"),
        out.with_extension("csv"),
        out.with_extension("rrd"),
    );
    if a.kind == Kind::Paths {
        return paths(&a, &runs, &svg, &csv, &rrd);
    }
    let curves = figure::curves(&runs)?;
    for c in &curves {
        for n in &c.notes {
            eprintln!("rsvac: note: {n}");
        }
    }
    let (drawn, text, table) = match a.kind {
        Kind::Mujoco => (
            figure::draw_mujoco(&svg, &curves),
            figure::csv(&curves),
            figure::table(&curves),
        ),
        Kind::Exits | Kind::Paths => (
            figure::draw_exits(&svg, &curves),
            figure::csv_exits(&curves),
            figure::table_exits(&curves),
        ),
    };
    figure::rrd::write_curves(&rrd, &curves, a.kind == Kind::Exits)?;
    png(&svg, &out)?;
    drawn.map_err(|e| anyhow::anyhow!("cannot draw {}: {e}", svg.display()))?;
    std::fs::write(&csv, text)
        .map_err(|e| anyhow::anyhow!("cannot write {}: {e}", csv.display()))?;
    if !a.quiet {
        print!("{table}");
    }
    println!(
        "drew {} curves from {} recordings: {}.{{svg,png,csv,rrd}}",
        curves.len(),
        runs.len(),
        out.display()
    );
    Ok(0)
}

/// OUT.png from OUT.svg; a note when no font could set its text.
fn png(svg: &std::path::Path, out: &std::path::Path) -> anyhow::Result<()> {
    let png = out.with_extension("png");
    if !figure::png::render(svg, &png)? {
        eprintln!(
            "rsvac: note: no fonts on this machine: {} has no text (the SVG has it)",
            png.display()
        );
    }
    Ok(())
}

/// Fig. 4 from the runs' recorded evaluation episodes.
fn paths(
    a: &FigureArgs,
    runs: &[figure::Run],
    svg: &std::path::Path,
    csv: &std::path::Path,
    rrd: &std::path::Path,
) -> anyhow::Result<u8> {
    if a.paths_per_panel == 0 {
        anyhow::bail!("--paths-per-panel must be at least 1");
    }
    let mut trajectories = Vec::with_capacity(runs.len());
    for r in runs {
        match figure::paths::load(&r.path, r.cell.clone(), a.at)? {
            Some(t) => trajectories.push(t),
            None => eprintln!(
                "rsvac: note: {} recorded no evaluation episode {}; left out",
                r.path.display(),
                match a.at {
                    Some(s) => format!("by {s} steps"),
                    None => "(recording.eval_paths = 0)".into(),
                }
            ),
        }
    }
    if trajectories.is_empty() {
        anyhow::bail!(
            "none of the {} recordings has evaluation episodes to draw",
            runs.len()
        );
    }
    let panels = figure::paths::panels(&trajectories, a.paths_per_panel);
    figure::paths::draw(svg, &panels)
        .map_err(|e| anyhow::anyhow!("cannot draw {}: {e}", svg.display()))?;
    std::fs::write(csv, figure::paths::csv(&panels))
        .map_err(|e| anyhow::anyhow!("cannot write {}: {e}", csv.display()))?;
    figure::rrd::write_paths(rrd, &panels)?;
    let out = svg.with_extension("");
    png(svg, &out)?;
    if !a.quiet {
        print!("{}", figure::paths::table(&panels));
    }
    println!(
        "drew {} panels from {} recordings: {}.{{svg,png,csv,rrd}}",
        panels.len(),
        trajectories.len(),
        out.display()
    );
    Ok(0)
}
