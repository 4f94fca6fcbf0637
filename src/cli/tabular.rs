//! `rsvac tabular three-arms|cliff`: the paper's exact-inference experiments
//! (Fig. 1–3), recorded to MCAP, drawn in Rerun on request, and written as
//! SVG figures.

use std::path::{Path, PathBuf};

use anyhow::Context as _;
use clap::{Args, ValueEnum};

use crate::event::Event;
use crate::sink::{Background, Fanout, Memory, Sink};
use crate::tabular::experiments::{self, TabularConfig};
use crate::tabular::figures;

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Experiment {
    /// Fig. 1: soft Q-values of the three-arms MDP over β, and the switch points.
    ThreeArms,
    /// Fig. 2 and 3: the risky cliff gridworld: visits, learning curves, dual β.
    Cliff,
}

#[derive(Debug, Args)]
pub struct TabularArgs {
    pub experiment: Experiment,
    /// A TOML config file (every field optional; see --print-config).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Any config field as KEY=VALUE (repeatable): `--set grid.slip=0.1`.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub set: Vec<String>,
    /// Seed of the sampled parts (Q-learning, the visit episodes).
    #[arg(long)]
    pub seed: Option<u64>,
    /// Output directory for the recording and the figures.
    #[arg(long, default_value = "recordings/tabular")]
    pub out: PathBuf,
    /// Print the resolved config as TOML and exit.
    #[arg(long)]
    pub print_config: bool,
    #[command(flatten)]
    pub viz: super::common::RerunArgs,
}

pub fn run(a: TabularArgs) -> anyhow::Result<u8> {
    let base = match &a.config {
        Some(p) => {
            let text = std::fs::read_to_string(p)
                .with_context(|| format!("cannot read config {}", p.display()))?;
            TabularConfig::from_toml(&text).map_err(|e| anyhow::anyhow!("{}: {e}", p.display()))?
        }
        None => TabularConfig::default(),
    };
    let mut lines = a.set.clone();
    if let Some(s) = a.seed {
        lines.insert(0, format!("seed={s}"));
    }
    let cfg = base.with_overrides(&lines).map_err(anyhow::Error::msg)?;
    cfg.validate().map_err(anyhow::Error::msg)?;
    if a.print_config {
        print!("{}", cfg.to_toml());
        return Ok(0);
    }
    std::fs::create_dir_all(&a.out)
        .with_context(|| format!("cannot create {}", a.out.display()))?;
    let name = match a.experiment {
        Experiment::ThreeArms => "three_arms",
        Experiment::Cliff => "cliff",
    };
    let mcap_path = a.out.join(format!("{name}.mcap"));
    let viz = a.viz.targets()?;
    let mut memory = Memory::default();
    {
        let file = std::fs::File::create(&mcap_path)
            .with_context(|| format!("cannot create {}", mcap_path.display()))?;
        let mcap =
            crate::recording::McapSink::new(std::io::BufWriter::new(file), &Default::default())?;
        let mut mcap = Background::new(mcap, 1024);
        let header = match a.experiment {
            Experiment::ThreeArms => experiments::header("three-arms", "exact", &cfg),
            Experiment::Cliff => experiments::header("cliff-grid", "exact-rsvac", &cfg),
        };
        let mut rerun = match viz.is_empty() {
            true => None,
            false => Some(Background::new(
                crate::view::RerunSink::new(&viz, &header)?,
                1024,
            )),
        };
        let mut sinks: Vec<&mut dyn Sink> = vec![&mut mcap, &mut memory];
        if let Some(r) = rerun.as_mut() {
            sinks.push(r);
        }
        let mut fan = Fanout(sinks);
        fan.event(&Event::Header(header))?;
        match a.experiment {
            Experiment::ThreeArms => report_three_arms(&cfg, &mut fan)?,
            Experiment::Cliff => report_cliff(&cfg, &mut fan, &a.out)?,
        }
    }
    let events = memory.0;
    match a.experiment {
        Experiment::ThreeArms => {
            let points: Vec<_> = events
                .iter()
                .filter_map(|e| match e {
                    Event::SoftQ(m) => Some(m.clone()),
                    _ => None,
                })
                .collect();
            let switches: Vec<_> = events
                .iter()
                .filter_map(|e| match e {
                    Event::Switch(m) => Some(m.clone()),
                    _ => None,
                })
                .collect();
            let svg = a.out.join("three_arms.svg");
            figures::three_arms(&svg, &points, &switches)
                .map_err(|e| anyhow::anyhow!("cannot draw {}: {e}", svg.display()))?;
            println!("figure:    {}", svg.display());
        }
        Experiment::Cliff => {}
    }
    println!(
        "recording: {}   (rsvac info / rsvac view)",
        mcap_path.display()
    );
    if let Some(rrd) = &viz.rrd {
        println!("rerun:     rerun {}", rrd.display());
    }
    Ok(0)
}

fn report_three_arms(cfg: &TabularConfig, sink: &mut dyn Sink) -> anyhow::Result<()> {
    let switches = experiments::run_three_arms(cfg, sink)?;
    let names = crate::tabular::three_arms::ACTIONS;
    println!("three-arms MDP (Fig. 1): certainty equivalents β·Q(a) = β log E[exp(r/β)]");
    println!(
        "  {:>10}  {:>8} {:>8} {:>8}  best",
        "β", "left", "down", "right"
    );
    for beta in [
        0.1, 0.5, 1.0, 2.0, 5.0, 20.0, 100.0, -100.0, -20.0, -5.0, -2.0, -1.0, -0.5, -0.1,
    ] {
        let q = crate::tabular::three_arms::soft_q(beta);
        println!(
            "  {beta:>10}  {:>8.4} {:>8.4} {:>8.4}  {}",
            q[0],
            q[1],
            q[2],
            names[crate::tabular::three_arms::best(beta)]
        );
    }
    for s in switches {
        println!(
            "  switch: {} → {} at β = {:.9} (both {:.9})",
            names[s.from], names[s.to], s.beta, s.q
        );
    }
    Ok(())
}

fn report_cliff(cfg: &TabularConfig, sink: &mut dyn Sink, out: &Path) -> anyhow::Result<()> {
    let mut iterations = Memory::default();
    let summary = {
        let mut fan = Fanout(vec![sink, &mut iterations]);
        experiments::run_cliff(cfg, &mut fan)?
    };
    println!(
        "risky cliff gridworld (Fig. 2b–d): {} episodes per policy",
        cfg.visit_episodes
    );
    println!(
        "  {:<22} {:>11} {:>15} {:>10} {:>14}",
        "policy", "cliff falls", "episodes w/fall", "goal", "steps to goal"
    );
    for (method, beta, v) in &summary.visits {
        let name = if method == "rsvac" {
            format!("rsVAC β = {beta}")
        } else {
            format!("{method} (seed 0)")
        };
        println!(
            "  {name:<22} {:>11} {:>15} {:>10} {:>14.2}",
            v.cliff_falls, v.episodes_with_fall, v.reached_goal, v.mean_steps_to_goal
        );
    }
    println!("dual β (Fig. 3b, c), ε = {}:", cfg.dual.epsilon);
    for (b0, b, kl) in &summary.dual_ends {
        println!("  from β₀ = {b0:>5}: β = {b:.4}, KL per transition {kl:.4}");
    }
    let g = crate::tabular::gridworld::Grid::new(&cfg.grid).map_err(anyhow::Error::msg)?;
    let its: Vec<_> = iterations
        .0
        .iter()
        .filter_map(|e| match e {
            Event::Iteration(m) => Some(m.clone()),
            _ => None,
        })
        .collect();
    let v = out.join("cliff_visits.svg");
    figures::visits(&v, &g, &summary)
        .map_err(|e| anyhow::anyhow!("cannot draw {}: {e}", v.display()))?;
    let c = out.join("cliff_curves.svg");
    figures::curves(&c, &its, &summary)
        .map_err(|e| anyhow::anyhow!("cannot draw {}: {e}", c.display()))?;
    println!("figures:   {}  {}", v.display(), c.display());
    Ok(())
}
