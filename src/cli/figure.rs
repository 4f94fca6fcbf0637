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
}

#[derive(Debug, Args)]
pub struct FigureArgs {
    /// The figure to draw.
    #[arg(value_enum)]
    pub kind: Kind,
    /// Recordings, or directories searched recursively for `.mcap` files.
    #[arg(required = true)]
    pub paths: Vec<PathBuf>,
    /// Output path without extension: writes OUT.svg and OUT.csv (the
    /// plotted numbers).
    #[arg(long, default_value = "recordings/figures/mujoco")]
    pub out: PathBuf,
    /// Print no table of the curves.
    #[arg(short, long)]
    pub quiet: bool,
}

pub fn run(a: FigureArgs) -> anyhow::Result<u8> {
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
            Kind::Exits if run.cell.env != "stochastic2d" => {
                anyhow::bail!(
                    "{}: environment {:?} has no exit regions (figure exits draws stochastic2d)",
                    f.display(),
                    run.cell.env
                );
            }
            Kind::Mujoco | Kind::Exits => {}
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
    let curves = figure::curves(&runs)?;
    for c in &curves {
        for n in &c.notes {
            eprintln!("rsvac: note: {n}");
        }
    }
    if let Some(dir) = a.out.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir)
            .map_err(|e| anyhow::anyhow!("cannot create {}: {e}", dir.display()))?;
    }
    let (svg, csv) = (a.out.with_extension("svg"), a.out.with_extension("csv"));
    let (drawn, text, table) = match a.kind {
        Kind::Mujoco => (
            figure::draw_mujoco(&svg, &curves),
            figure::csv(&curves),
            figure::table(&curves),
        ),
        Kind::Exits => (
            figure::draw_exits(&svg, &curves),
            figure::csv_exits(&curves),
            figure::table_exits(&curves),
        ),
    };
    drawn.map_err(|e| anyhow::anyhow!("cannot draw {}: {e}", svg.display()))?;
    std::fs::write(&csv, text)
        .map_err(|e| anyhow::anyhow!("cannot write {}: {e}", csv.display()))?;
    if !a.quiet {
        print!("{table}");
    }
    println!(
        "drew {} curves from {} recordings: {} and {}",
        curves.len(),
        runs.len(),
        svg.display(),
        csv.display()
    );
    Ok(0)
}
