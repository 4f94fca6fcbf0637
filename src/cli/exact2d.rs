//! `rsvac exact2d`: the exact optimum of the entropic objective on the
//! stochastic 2D world (value iteration on a grid, `crate::exact2d`), and how
//! its greedy policy's episodes end (Fig. 5's regions), for one or more β.
//! With `--against FILE.mcap` the world, γ and β are the recording's; the
//! learned policy's last evaluations are printed beside the optimum, and so
//! is its final policy (the weights attachment), run for as many episodes as
//! the optimum and compared with the optimum's headings state by state.

use std::path::PathBuf;

use anyhow::Context as _;
use clap::Args;

use super::common::build_config;
use crate::config::Config;
use crate::event::{self, Event};
use crate::exact2d::{self, Outcomes, Resolution};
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
    /// With `--against`: also value the final policy against the best
    /// Gaussian q_d of each state (§4's family, `exact2d::evaluate_gaussian`),
    /// charged its KL (Eq. 11) and not (r̂ = r). Minutes on the default grid.
    #[arg(long, requires = "against")]
    pub gaussian: bool,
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
            let base = Config::from_recorded_toml(&rec.header.config_toml).with_context(|| {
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
    if cfg.env.stochastic2d.exit != crate::config::Exit2d::Crossing {
        anyhow::bail!(
            "exact2d solves the world whose exits end on the crossing move; this config has env.stochastic2d.exit = next_step"
        );
    }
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
    let mut recorded_optimum = None;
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
        if beta == cfg.beta && recorded_optimum.is_none() {
            recorded_optimum = Some(sol);
        }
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
        if let Some(learned) = final_networks(&rec, &cfg)? {
            let mut visited = Vec::new();
            let policy = |s: [f64; 2]| {
                visited.push(s);
                learned.action(s)
            };
            let o = exact2d::evaluate_policy(
                &cfg.env.stochastic2d,
                policy,
                a.episodes,
                cfg.env.max_episode_steps,
                a.seed,
            );
            println!(
                "{}\n  (the recording's final weights, {}: its deterministic policy for {} episodes)",
                row(
                    "final",
                    &format!("{:8.2}", learned.value([0.0, 0.0])),
                    &format!("{:>6}", ""),
                    &o
                ),
                learned.attachment,
                a.episodes
            );
            if let Some(sol) = &recorded_optimum {
                let (mean, share) = heading_gap(sol, &learned, &visited);
                println!(
                    "  final policy against the optimum's greedy heading at the {} states its \
                     episodes visited: mean |Δθ| {mean:.1}°, {:.0}% of them beyond 45°; \
                     the V(0,0) column of `final` is V_ψ's (the learner's critic)",
                    visited.len(),
                    100.0 * share
                );
            }
            let own_at = |beta: f64| {
                exact2d::evaluate_fixed(
                    &cfg.env.stochastic2d,
                    cfg.sac.gamma,
                    beta,
                    res,
                    |s| learned.action64(s),
                    1e-4,
                    2000,
                    threads,
                )
            };
            let (own, neutral) = (own_at(cfg.beta)?, own_at(f64::INFINITY)?);
            let gap = critic_gap(&own, &learned, &visited);
            let kl: f64 = visited
                .iter()
                .map(|&s| own.tilt_kl(s, learned.action64(s)))
                .sum::<f64>()
                / visited.len().max(1) as f64;
            println!(
                "  the final policy's own value under β = {} (policy evaluation on the same grid, \
                 {} sweeps): V^π(0,0) {:.2} (risk-neutral: {:.2}), against V_ψ(0,0) {:.2} and the \
                 optimum's V*(0,0) {}; V_ψ − V^π over the states its episodes visited: mean \
                 {:+.2}, median {:+.2}, 95th percentile {:+.2}",
                cfg.beta,
                own.sweeps,
                own.value([0.0, 0.0]),
                neutral.value([0.0, 0.0]),
                learned.value([0.0, 0.0]),
                recorded_optimum
                    .as_ref()
                    .map_or("(not solved)".into(), |s| format!(
                        "{:.2}",
                        s.value([0.0, 0.0])
                    )),
                gap.mean,
                gap.median,
                gap.p95,
            );
            println!(
                "  the exact E-step against that policy, q*(s'|s, π(s)) ∝ p·exp((r + γV^π(s'))/β), \
                 over the same states: mean KL(q* ‖ p) {kl:.3} nats a step (the learner's \
                 KL(q_d ‖ p_d) is in `rsvac info FILE --metrics`)"
            );
            if a.gaussian {
                gaussian_rows(&cfg, res, threads, &learned, &visited, &own)?;
            }
        }
    }
    Ok(0)
}

/// `--gaussian`: the final policy against the best Gaussian q_d of each state,
/// charged its KL and not, beside V_ψ and the exact V^π (`own`).
fn gaussian_rows(
    cfg: &Config,
    res: Resolution,
    threads: usize,
    learned: &Learned,
    visited: &[[f64; 2]],
    own: &exact2d::Solution,
) -> anyhow::Result<()> {
    let sd = cfg.env.stochastic2d.noise_std;
    // Eq. 15's best Gaussian against the learner's own V_ψ, read on the grid:
    // how far q_d would move if it had caught up with its critic.
    let mut critic = exact2d::solve(
        &cfg.env.stochastic2d,
        cfg.sac.gamma,
        cfg.beta,
        res,
        1e-4,
        0,
        threads,
    )?;
    critic.v = critic.at_nodes(|s| learned.value(s));
    let fits: Vec<exact2d::GaussianTilt> = visited
        .iter()
        .map(|&s| critic.gaussian_fit(s, learned.action64(s), Default::default()))
        .collect();
    let (kl, shift) = tilt_means(&fits, sd);
    println!(
        "  Eq. 15's best Gaussian q_d against the learner's own V_ψ, at the visited states: \
         KL(q_G ‖ p) {kl:.3} nats a step, its shift {shift:.2}σ, on the mean"
    );
    for (charge, what) in [
        (exact2d::Charge::Bound, "charged its KL (Eq. 11's r̂)"),
        (
            exact2d::Charge::Reward,
            "uncharged (r̂ = r, the defaults' critic target)",
        ),
    ] {
        let (sol, tilts, rounds) = exact2d::evaluate_gaussian(
            &cfg.env.stochastic2d,
            cfg.sac.gamma,
            cfg.beta,
            res,
            |s| learned.action64(s),
            charge,
            1e-4,
            30,
            threads,
        )?;
        let gap = critic_gap(&sol, learned, visited);
        // The tilt of the node nearest each visited state.
        let on_path: Vec<_> = visited
            .iter()
            .map(|&s| tilts[sol.nearest_node(s)])
            .collect();
        let (kl, shift) = tilt_means(&on_path, sd);
        println!(
            "  against the best Gaussian q_d of each state, {what} ({rounds} rounds, {} sweeps, \
             last change {:.1e}): V_G(0,0) {:.2}, against V_ψ(0,0) {:.2} and V^π(0,0) {:.2}; \
             V_ψ − V_G over the visited states: mean {:+.2}, median {:+.2}, 95th percentile {:+.2}; \
             its KL(q_G ‖ p) {kl:.3} nats a step, its shift {shift:.2}σ, on the mean",
            sol.sweeps,
            sol.residual,
            sol.value([0.0, 0.0]),
            learned.value([0.0, 0.0]),
            own.value([0.0, 0.0]),
            gap.mean,
            gap.median,
            gap.p95,
        );
    }
    Ok(())
}

/// The mean KL(q ‖ p) and the mean shift (in σ) of Gaussian tilts.
fn tilt_means(tilts: &[exact2d::GaussianTilt], sd: f64) -> (f64, f64) {
    let n = tilts.len().max(1) as f64;
    let kl = tilts.iter().map(|t| t.kl(sd)).sum::<f64>() / n;
    let shift = tilts
        .iter()
        .map(|t| t.shift[0].hypot(t.shift[1]) / sd)
        .sum::<f64>()
        / n;
    (kl, shift)
}

/// The recording's last weights: its actor and V_ψ, on the CPU.
struct Learned {
    attachment: String,
    sac: crate::agent::sac::SacNets,
    value: crate::nn::Mlp,
}

impl Learned {
    fn input(s: [f64; 2]) -> candle_core::Result<candle_core::Tensor> {
        candle_core::Tensor::from_vec(
            vec![s[0] as f32, s[1] as f32],
            (1, 2),
            &candle_core::Device::Cpu,
        )
    }

    /// The deterministic action f_θ(0; s), as evaluations take it.
    fn action(&self, s: [f64; 2]) -> [f32; 2] {
        let a = self
            .sac
            .actor
            .act(&[s[0] as f32, s[1] as f32], None, &candle_core::Device::Cpu)
            .expect("a loaded actor runs on the CPU");
        [a[0], a[1]]
    }

    /// [`Learned::action`] in the solver's f64.
    fn action64(&self, s: [f64; 2]) -> [f64; 2] {
        let a = self.action(s);
        [a[0] as f64, a[1] as f64]
    }

    fn value(&self, s: [f64; 2]) -> f64 {
        Self::input(s)
            .and_then(|x| self.value.forward_frozen(&x))
            .and_then(|v| v.flatten_all()?.to_vec1::<f32>())
            .map(|v| v[0] as f64)
            .unwrap_or(f64::NAN)
    }
}

/// Loads the last `weights-*.safetensors` attachment into networks built from
/// the recording's config; `None` when the recording has no weights.
fn final_networks(rec: &Recording, cfg: &Config) -> anyhow::Result<Option<Learned>> {
    let Some((name, tensors)) = crate::recording::weights::final_weights(rec)? else {
        return Ok(None);
    };
    let dev = candle_core::Device::Cpu;
    let mut init = crate::rng::Stream::new(0, crate::rng::StreamName::Init);
    let (sac, value) = crate::agent::sac::SacNets::new(
        2,
        2,
        crate::agent::common::action::squash(cfg),
        &cfg.sac,
        &mut init,
        &dev,
    )?;
    crate::recording::weights::load_into(rec, &name, &tensors, &[&sac.actor.net, &value.net])?;
    Ok(Some(Learned {
        attachment: name,
        sac,
        value: value.net,
    }))
}

/// Mean angle between the learned and the optimal heading, in degrees, and the
/// share of states where it exceeds 45°, over `states` (those the learned
/// policy's own episodes visit: elsewhere its heading matters to no one).
fn heading_gap(sol: &exact2d::Solution, learned: &Learned, states: &[[f64; 2]]) -> (f64, f64) {
    let gaps: Vec<f64> = states
        .iter()
        .map(|&s| {
            let want = sol.heading(sol.best_heading(s));
            let got = learned.action(s);
            let dot = want[0] * got[0] as f64 + want[1] * got[1] as f64;
            dot.clamp(-1.0, 1.0).acos().to_degrees()
        })
        .collect();
    let n = gaps.len() as f64;
    (
        gaps.iter().sum::<f64>() / n,
        gaps.iter().filter(|g| **g > 45.0).count() as f64 / n,
    )
}

/// How far the learner's critic V_ψ lies above the exact value V^π of its
/// own deterministic policy (`own`, [`exact2d::evaluate_fixed`]) over
/// `states`: positive where the critic is optimistic.
struct CriticGap {
    mean: f64,
    median: f64,
    p95: f64,
}

fn critic_gap(own: &exact2d::Solution, learned: &Learned, states: &[[f64; 2]]) -> CriticGap {
    let mut gaps: Vec<f64> = states
        .iter()
        .map(|&s| learned.value(s) - own.value(s))
        .filter(|g| g.is_finite())
        .collect();
    gaps.sort_by(f64::total_cmp);
    let at = |q: f64| match gaps.len() {
        0 => f64::NAN,
        n => gaps[((n - 1) as f64 * q).round() as usize],
    };
    CriticGap {
        mean: gaps.iter().sum::<f64>() / gaps.len() as f64,
        median: at(0.5),
        p95: at(0.95),
    }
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
