//! `rsvac exact2d`: the exact optimum of the entropic objective on the
//! stochastic 2D world (value iteration on a grid, `env::exact2d`), and how
//! its greedy policy's episodes end (Fig. 5's regions), for one or more β.
//! With `--against FILE.mcap` the world, γ and β are the recording's, and the
//! learned policy's last evaluations are printed beside the optimum.

use std::path::PathBuf;

use anyhow::Context as _;
use clap::Args;

use super::build_config;
use crate::config::Config;
use crate::env::exact2d::{self, Outcomes, Resolution};
use crate::event::{self, Event};
use crate::recording::Recording;

#[derive(Debug, Args)]
pub struct Exact2dArgs {
    /// Risk parameter β (repeatable; `inf` for the risk-neutral objective).
    /// Default: the config's β.
    #[arg(long, allow_hyphen_values = true)]
    pub beta: Vec<f64>,
    /// Use a recording's world, γ and β, and compare with its evaluations.
    #[arg(long, value_name = "FILE.mcap")]
    pub against: Option<PathBuf>,
    /// How many of the recording's last evaluations to average.
    #[arg(long, default_value_t = 10)]
    pub last: usize,
    /// Episodes of the greedy policy on the environment.
    #[arg(long, default_value_t = 2000)]
    pub episodes: usize,
    /// Grid nodes per axis.
    #[arg(long, default_value_t = Resolution::default().nodes)]
    pub nodes: usize,
    /// Headings the policy chooses among.
    #[arg(long, default_value_t = Resolution::default().headings)]
    pub headings: usize,
    /// Gauss–Hermite points per noise axis (3, 5, 7 or 9).
    #[arg(long, default_value_t = Resolution::default().quadrature)]
    pub quadrature: usize,
    /// Seed of the evaluation episodes.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// A TOML config file (its env.stochastic2d and sac.gamma are used).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Any config field as KEY=VALUE (repeatable): `--set env.stochastic2d.noise_std=0.3`.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub set: Vec<String>,
}

pub fn run(a: Exact2dArgs) -> anyhow::Result<u8> {
    let mut recorded = None;
    let cfg = match &a.against {
        Some(path) => {
            let rec = Recording::open(path).map_err(anyhow::Error::msg)?;
            let base = Config::from_toml(&rec.header.config_toml).with_context(|| {
                format!(
                    "{}: the recorded config does not parse in this version",
                    path.display()
                )
            })?;
            let cfg = build_config(None, Some(base), &a.set)?;
            recorded = Some(rec);
            cfg
        }
        None => build_config(a.config.as_ref(), None, &a.set)?,
    };
    if cfg.env.name != "stochastic2d" {
        anyhow::bail!(
            "exact2d solves the stochastic2d world; this config's environment is {:?}",
            cfg.env.name
        );
    }
    let betas = if a.beta.is_empty() {
        vec![cfg.beta]
    } else {
        a.beta.clone()
    };
    let res = Resolution {
        nodes: a.nodes,
        headings: a.headings,
        quadrature: a.quadrature,
    };
    let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
    println!(
        "exact optimum of β log E exp(Σ r/β), γ = {}, on a {n}×{n} grid with {} headings and a \
         {q}×{q}-point noise rule; {} episodes of its greedy policy each",
        cfg.sac.gamma,
        res.headings,
        a.episodes,
        n = res.nodes,
        q = res.quadrature,
    );
    println!(
        "{:>9} {:>8} {:>6}  {:>5} {:>6} {:>5} {:>5} {:>5} {:>7} {:>7} {:>9}",
        "β",
        "V(0,0)",
        "sweeps",
        "low",
        "medium",
        "high",
        "wall",
        "top",
        "timeout",
        "return",
        "bottom|x|"
    );
    for beta in betas {
        let sol = exact2d::solve(
            &cfg.env.stochastic2d,
            cfg.sac.gamma,
            beta,
            res,
            1e-4,
            2000,
            threads,
        )?;
        let o = exact2d::evaluate(&sol, a.episodes, cfg.env.max_episode_steps, a.seed);
        println!(
            "{}",
            row(
                &format!("{beta}"),
                &format!("{:8.2}", sol.value([0.0, 0.0])),
                &format!("{:6}", sol.sweeps),
                &o
            )
        );
    }
    if let Some(rec) = recorded {
        let evals: Vec<_> = rec
            .events(event::EVAL)
            .map_err(anyhow::Error::msg)?
            .into_iter()
            .filter_map(|e| match e {
                Event::Eval(e) => Some(e),
                _ => None,
            })
            .collect();
        let tail = &evals[evals.len().saturating_sub(a.last.max(1))..];
        if tail.is_empty() {
            println!("{}: no evaluations recorded", rec.path.display());
        } else {
            let n = tail.len() as f64;
            let mean = |f: fn(&crate::pb::Evaluation) -> f64| tail.iter().map(f).sum::<f64>() / n;
            let o = Outcomes {
                episodes: tail.iter().map(|e| e.episodes as usize).sum(),
                low: mean(|e| e.low),
                medium: mean(|e| e.medium),
                high: mean(|e| e.high),
                wall: mean(|e| e.wall),
                top: mean(|e| e.top),
                timeout: mean(|e| e.timeout),
                mean_return: mean(|e| e.mean_return),
                mean_bottom_x: f64::NAN,
            };
            println!(
                "{}\n  (the learned policy: the mean of the recording's last {} evaluations, {} episodes)",
                row("learned", &format!("{:>8}", ""), &format!("{:>6}", ""), &o),
                tail.len(),
                o.episodes
            );
        }
    }
    Ok(0)
}

fn row(label: &str, v: &str, sweeps: &str, o: &Outcomes) -> String {
    let x = if o.mean_bottom_x.is_nan() {
        String::new()
    } else {
        format!("{:9.2}", o.mean_bottom_x)
    };
    format!(
        "{label:>9} {v} {sweeps}  {:5.3} {:6.3} {:5.3} {:5.3} {:5.3} {:7.3} {:7.2} {x:>9}",
        o.low, o.medium, o.high, o.wall, o.top, o.timeout, o.mean_return
    )
}
