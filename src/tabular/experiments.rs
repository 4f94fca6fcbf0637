//! The tabular experiments as event streams (so they are recorded to MCAP
//! and drawn in Rerun like any run), and their configuration.

use serde::{Deserialize, Serialize};

use super::gridworld::{Grid, GridConfig};
use super::{exact, qlearning, three_arms};
use crate::event::Event;
use crate::pb;
use crate::sink::Sink;

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TabularConfig {
    pub seed: u64,
    pub three_arms: ThreeArmsConfig,
    pub grid: GridConfig,
    pub rsvac: ExactConfig,
    pub qlearning: QLearningConfig,
    /// The sample-based rsVAC and VMBPO learners of Fig. 3a.
    pub sampled: SampledLearnerConfig,
    pub dual: DualConfig,
    /// Episodes per policy for the visit histograms (Fig. 2b–d).
    pub visit_episodes: usize,
    /// Seeds of the sampled learners' curves (Fig. 3a).
    pub seeds: u64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ThreeArmsConfig {
    /// |β| runs log-spaced from `beta_min` to `beta_max`, for each sign.
    pub beta_min: f64,
    pub beta_max: f64,
    pub points: usize,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ExactConfig {
    /// The β values of Fig. 2c, d.
    pub betas: Vec<f64>,
    /// Step of the policy toward each M-step's greedy policy (App. B saddle point).
    pub damping: f64,
    pub max_iters: usize,
    pub tol: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct QLearningConfig {
    pub episodes: usize,
    pub lr: f64,
    pub epsilon: f64,
    /// Record the greedy policy's expected return every this many episodes.
    pub eval_every: usize,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SampledLearnerConfig {
    /// β of the sample-based rsVAC curve (VMBPO is β = 1 by construction).
    pub beta: f64,
    pub episodes: usize,
    pub lr: f64,
    pub epsilon: f64,
    /// Branched one-step rollouts into q_d per visited (s, a).
    pub rollouts: usize,
    pub eval_every: usize,
}

impl Default for SampledLearnerConfig {
    fn default() -> Self {
        SampledLearnerConfig {
            beta: 1.0,
            episodes: 5_000,
            lr: 0.1,
            epsilon: 0.1,
            rollouts: 1,
            eval_every: 100,
        }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DualConfig {
    /// Initial β values (Fig. 3b: β > 0; Fig. 3c: β < 0).
    pub starts: Vec<f64>,
    /// KL budget ε per transition (App. C).
    pub epsilon: f64,
    /// Adam learning rate on log|β|.
    pub lr: f64,
    pub iters: usize,
}

impl Default for TabularConfig {
    fn default() -> Self {
        TabularConfig {
            seed: 0,
            three_arms: ThreeArmsConfig::default(),
            grid: GridConfig::default(),
            rsvac: ExactConfig::default(),
            qlearning: QLearningConfig::default(),
            sampled: SampledLearnerConfig::default(),
            dual: DualConfig::default(),
            visit_episodes: 1000,
            seeds: 5,
        }
    }
}

impl Default for ThreeArmsConfig {
    fn default() -> Self {
        ThreeArmsConfig {
            beta_min: 0.05,
            beta_max: 1000.0,
            points: 400,
        }
    }
}

impl Default for ExactConfig {
    fn default() -> Self {
        ExactConfig {
            betas: vec![1.0, -0.5],
            damping: 0.5,
            max_iters: 300,
            tol: 1e-9,
        }
    }
}

impl Default for QLearningConfig {
    fn default() -> Self {
        QLearningConfig {
            episodes: 50_000,
            lr: 0.1,
            epsilon: 0.1,
            eval_every: 1000,
        }
    }
}

impl Default for DualConfig {
    fn default() -> Self {
        DualConfig {
            starts: vec![0.3, 1.0, 3.0, -0.3, -1.0, -3.0],
            epsilon: 0.05,
            lr: 0.05,
            iters: 400,
        }
    }
}

impl TabularConfig {
    pub fn from_toml(text: &str) -> Result<TabularConfig, String> {
        toml::from_str(text).map_err(|e| e.message().to_string())
    }

    pub fn to_toml(&self) -> String {
        toml::to_string(self).expect("the tabular config is plain data")
    }

    /// Applies `key=value` overrides (TOML values, dotted keys).
    pub fn with_overrides(&self, lines: &[String]) -> Result<TabularConfig, String> {
        let mut doc: toml::Table = toml::from_str(&self.to_toml()).map_err(|e| e.to_string())?;
        for line in lines {
            let (key, value) = line
                .split_once('=')
                .ok_or_else(|| format!("--set {line:?}: expected KEY=VALUE"))?;
            let value: toml::Value = toml::from_str::<toml::Table>(&format!("v = {value}"))
                .or_else(|_| toml::from_str::<toml::Table>(&format!("v = {value:?}")))
                .map_err(|e| format!("--set {line:?}: {e}"))?["v"]
                .clone();
            let mut t = &mut doc;
            let parts: Vec<&str> = key.trim().split('.').collect();
            for p in &parts[..parts.len() - 1] {
                t = t
                    .get_mut(*p)
                    .and_then(|v| v.as_table_mut())
                    .ok_or_else(|| format!("--set {line:?}: no section {p:?}"))?;
            }
            let last = parts[parts.len() - 1];
            if !t.contains_key(last) {
                return Err(format!("--set {line:?}: unknown key {key:?}"));
            }
            t.insert(last.to_string(), value);
        }
        let text = toml::to_string(&doc).map_err(|e| e.to_string())?;
        TabularConfig::from_toml(&text)
    }

    pub fn validate(&self) -> Result<(), String> {
        Grid::new(&self.grid)?;
        for &b in self
            .rsvac
            .betas
            .iter()
            .chain(&self.dual.starts)
            .chain(std::iter::once(&self.sampled.beta))
        {
            crate::beta::Beta::new(b).map_err(|e| e.to_string())?;
        }
        let t = &self.three_arms;
        if !(t.beta_min > 0.0 && t.beta_max > t.beta_min && t.points >= 2) {
            return Err("three_arms: need 0 < beta_min < beta_max and points ≥ 2".into());
        }
        if !(0.0 < self.rsvac.damping && self.rsvac.damping <= 1.0) {
            return Err("rsvac.damping must be in (0, 1]".into());
        }
        Ok(())
    }
}

/// Whether a recording's env names a tabular experiment.
pub fn is_tabular(env: &str) -> bool {
    matches!(env, "three-arms" | "cliff-grid")
}

pub fn header(env: &str, agent: &str, cfg: &TabularConfig) -> pb::RunHeader {
    pb::RunHeader {
        format_version: crate::recording::FORMAT_VERSION,
        crate_version: env!("CARGO_PKG_VERSION").into(),
        git_commit: env!("RSVAC_GIT_COMMIT").into(),
        env: env.into(),
        agent: agent.into(),
        seed: cfg.seed,
        beta: cfg.rsvac.betas.first().copied().unwrap_or(0.0),
        total_steps: 0,
        config_toml: cfg.to_toml(),
        rollout_every: 0,
        source: None,
        fork: None,
        obs_dim: 0,
        action_dim: 0,
    }
}

/// Fig. 1 (after the caller's header event): the soft Q-values of the three arms over β of both signs, and the
/// switch points. Returns the switch points.
pub fn run_three_arms(
    cfg: &TabularConfig,
    sink: &mut dyn Sink,
) -> anyhow::Result<Vec<three_arms::Switch>> {
    let t = &cfg.three_arms;
    let actions: Vec<String> = three_arms::ACTIONS.map(String::from).to_vec();
    let mut step = 0u64;
    let mut switches = Vec::new();
    for sign in [1.0, -1.0] {
        let grid = three_arms::beta_grid(t.beta_min, t.beta_max, t.points, sign);
        for &beta in &grid {
            sink.event(&Event::SoftQ(pb::SoftQ {
                step,
                beta,
                actions: actions.clone(),
                certainty_equivalent: three_arms::soft_q(beta).to_vec(),
                best: three_arms::best(beta) as u32,
            }))?;
            step += 1;
        }
        for s in three_arms::switch_points(&grid) {
            sink.event(&Event::Switch(pb::SwitchPoint {
                step,
                beta: s.beta,
                from: actions[s.from].clone(),
                to: actions[s.to].clone(),
                certainty_equivalent: s.q,
            }))?;
            switches.push(s);
        }
    }
    sink.event(&Event::End(
        pb::RunEnd {
            steps: step,
            episodes: 0,
            updates: 0,
            ..Default::default()
        },
        None,
    ))?;
    sink.finish()?;
    Ok(switches)
}

/// What the cliff experiment found, for the command's summary.
#[derive(Debug, Clone)]
pub struct CliffSummary {
    pub visits: Vec<(String, f64, super::gridworld::Visits)>,
    pub dual_ends: Vec<(f64, f64, f64)>,
    /// Per sampled learner, its curve of (episode, expected return of the
    /// greedy policy under the true model), averaged over seeds (Fig. 3a).
    pub curves: Vec<(String, Vec<(u64, f64)>)>,
}

/// Adds one seed's curve to the mean over `seeds` seeds.
fn add_to_mean(sum: &mut Vec<(u64, f64)>, events: &[pb::TabularIteration], seeds: u64) {
    for (i, ev) in events.iter().enumerate() {
        if sum.len() <= i {
            sum.push((ev.step, 0.0));
        }
        sum[i].1 += ev.expected_return / seeds as f64;
    }
}

/// One iteration's event of the run `(method, seed)`.
fn iteration_event(
    g: &Grid,
    (method, seed): (&str, u64),
    step: u64,
    beta: f64,
    pi: &[f64],
    e: Option<&exact::EStep>,
    with_tilts: bool,
) -> pb::TabularIteration {
    let m = &g.mdp;
    let cells = g.rows * g.cols;
    let greedy: Vec<u32> = (0..cells)
        .map(|s| exact::argmax(&pi[m.tsa(0, s, 0)..m.tsa(0, s, 0) + 4]) as u32)
        .collect();
    let (value, kl_state, kl, bound) = match e {
        Some(e) => (
            (0..cells).map(|s| beta * e.v[s]).collect(),
            (0..cells)
                .map(|s| e.kl[m.tsa(0, s, greedy[s] as usize)])
                .collect(),
            exact::mean_transition_kl(m, pi, e),
            beta * e.v[m.start],
        ),
        None => (Vec::new(), Vec::new(), f64::NAN, f64::NAN),
    };
    let q_dynamics = match (e, with_tilts) {
        (Some(e), true) => (0..cells)
            .flat_map(|s| (0..4).map(move |a| (s, a)))
            .map(|(s, a)| pb::Tilt {
                state: s as u32,
                action: a as u32,
                next: m.p[s][a].iter().map(|&(s2, _)| s2 as u32).collect(),
                q: e.q_d[m.tsa(0, s, a)].clone(),
                p: m.p[s][a].iter().map(|&(_, p)| p).collect(),
            })
            .collect(),
        _ => Vec::new(),
    };
    pb::TabularIteration {
        step,
        method: method.into(),
        beta,
        bound,
        expected_return: m.expected_return(pi),
        kl,
        policy_change: f64::NAN,
        rows: g.rows as u32,
        cols: g.cols as u32,
        value,
        greedy_action: greedy,
        kl_state,
        q_dynamics,
        seed,
    }
}

/// Fig. 2 and 3 on the risky cliff gridworld (after the caller's header event): exact rsVAC at each configured
/// β, Q-learning over `seeds` seeds, visit histograms of the final policies
/// (with every sampled transition), and dual β from each start.
pub fn run_cliff(cfg: &TabularConfig, sink: &mut dyn Sink) -> anyhow::Result<CliffSummary> {
    let g = Grid::new(&cfg.grid).map_err(anyhow::Error::msg)?;
    let mut policies: Vec<(String, f64, Vec<f64>)> = Vec::new();
    let mut curves = Vec::new();
    // Exact rsVAC at each β (Fig. 2c, d; Fig. 3a for β > 0).
    for &beta in &cfg.rsvac.betas {
        let method = format!("rsvac_beta{beta}");
        let mut events = Vec::new();
        let (pi, e) = exact::solve(
            &g.mdp,
            beta,
            cfg.rsvac.damping,
            cfg.rsvac.max_iters,
            cfg.rsvac.tol,
            |it, pi, e| {
                let mut ev = iteration_event(
                    &g,
                    (&method, 0),
                    it.iteration as u64,
                    beta,
                    pi,
                    Some(e),
                    false,
                );
                ev.policy_change = it.policy_change;
                events.push(ev);
            },
        );
        if let Some(last) = events.last_mut() {
            *last = pb::TabularIteration {
                q_dynamics: iteration_event(&g, (&method, 0), last.step, beta, &pi, Some(&e), true)
                    .q_dynamics,
                ..last.clone()
            };
        }
        for ev in events {
            sink.event(&Event::Iteration(ev))?;
        }
        policies.push(("rsvac".into(), beta, pi));
    }
    // Q-learning over seeds (Fig. 2b, Fig. 3a).
    let q = &cfg.qlearning;
    let mut sum: Vec<(u64, f64)> = Vec::new();
    for seed in 0..cfg.seeds.max(1) {
        let mut rng = crate::rng::Stream::new(cfg.seed + seed, crate::rng::StreamName::Buffer);
        let mut events = Vec::new();
        let (_, pi) = qlearning::learn(
            &g.mdp,
            qlearning::QLearning {
                episodes: q.episodes,
                lr: q.lr,
                epsilon: q.epsilon,
            },
            rng.rng(),
            q.eval_every,
            |ep, pi| {
                events.push(iteration_event(
                    &g,
                    (&format!("q-learning_seed{seed}"), seed),
                    ep as u64,
                    f64::NAN,
                    pi,
                    None,
                    false,
                ))
            },
        );
        add_to_mean(&mut sum, &events, cfg.seeds.max(1));
        for ev in events {
            sink.event(&Event::Iteration(ev))?;
        }
        if seed == 0 {
            policies.insert(0, ("q-learning".into(), f64::NAN, pi));
        }
    }
    curves.push(("Q-learning".into(), sum));
    // Sample-based rsVAC (learned model) and VMBPO (true model), Fig. 3a.
    let sc = &cfg.sampled;
    for (label, learner) in [
        (
            format!("rsvac-sampled_beta{}", sc.beta),
            super::sampled::Learner::Rsvac { beta: sc.beta },
        ),
        ("vmbpo".to_string(), super::sampled::Learner::Vmbpo),
    ] {
        let mut sum: Vec<(u64, f64)> = Vec::new();
        for seed in 0..cfg.seeds.max(1) {
            let mut rng = crate::rng::Stream::new(cfg.seed + seed, crate::rng::StreamName::Model);
            let mut events = Vec::new();
            super::sampled::learn(
                &g.mdp,
                learner,
                super::sampled::SampledConfig {
                    episodes: sc.episodes,
                    lr: sc.lr,
                    epsilon: sc.epsilon,
                    rollouts: sc.rollouts,
                },
                rng.rng(),
                sc.eval_every,
                |ep, pi| {
                    let beta = if matches!(learner, super::sampled::Learner::Vmbpo) {
                        1.0
                    } else {
                        sc.beta
                    };
                    events.push(iteration_event(
                        &g,
                        (&format!("{label}_seed{seed}"), seed),
                        ep as u64,
                        beta,
                        pi,
                        None,
                        false,
                    ))
                },
            );
            add_to_mean(&mut sum, &events, cfg.seeds.max(1));
            for ev in events {
                sink.event(&Event::Iteration(ev))?;
            }
        }
        curves.push((label, sum));
    }
    // Visit histograms, every transition recorded (Fig. 2b–d).
    let cells: String = g.cells.iter().map(|&c| c as char).collect();
    let mut visits = Vec::new();
    let mut rng = crate::rng::Stream::new(cfg.seed, crate::rng::StreamName::Env);
    let mut step = 0u64;
    let mut episode_base = 0u64;
    let cell = |s: usize| -> Vec<f64> {
        if s < g.rows * g.cols {
            vec![(s / g.cols) as f64, (s % g.cols) as f64]
        } else {
            vec![-1.0, -1.0]
        }
    };
    for (method, beta, pi) in &policies {
        let mut transitions = Vec::new();
        let v = g.visits_with(pi, cfg.visit_episodes, rng.rng(), |ep, t, s, a, r, s2| {
            transitions.push(pb::Transition {
                step,
                episode: episode_base + ep as u64,
                t: t as u32,
                obs: cell(s),
                action: vec![a as f32],
                reward: r,
                next_obs: cell(s2),
                terminated: g.mdp.terminal[s2],
                truncated: t + 1 == g.mdp.horizon && !g.mdp.terminal[s2],
                info: Some(pb::Info {
                    x_position: (s % g.cols) as f64,
                    in_risky_region: g.is_cliff(s2),
                    exit_region: 0,
                }),
            });
            step += 1;
        });
        episode_base += cfg.visit_episodes as u64;
        for t in transitions {
            sink.event(&Event::Transition(t))?;
        }
        sink.event(&Event::Visits(pb::StateVisits {
            step,
            method: method.clone(),
            beta: *beta,
            rows: g.rows as u32,
            cols: g.cols as u32,
            counts: v.counts.clone(),
            episodes: v.episodes as u32,
            cliff_falls: v.cliff_falls as u32,
            episodes_with_fall: v.episodes_with_fall as u32,
            reached_goal: v.reached_goal as u32,
            mean_steps_to_goal: v.mean_steps_to_goal,
            mean_return: v.mean_return,
            cells: cells.clone(),
        }))?;
        visits.push((method.clone(), *beta, v));
    }
    // Dual β from each start (Fig. 3b, c).
    let mut dual_ends = Vec::new();
    for &b0 in &cfg.dual.starts {
        let mut dual = crate::beta::DualBeta::new(
            crate::beta::Beta::new(b0).map_err(anyhow::Error::msg)?,
            cfg.dual.epsilon,
            cfg.dual.lr,
        );
        let method = format!("rsvac-dual_from{b0}");
        let mut events = Vec::new();
        let mut last = (b0, f64::NAN);
        exact::solve_dual(
            &g.mdp,
            &mut dual,
            cfg.rsvac.damping,
            cfg.dual.iters,
            |it, beta, kl, pi| {
                let e = exact::e_step(&g.mdp, pi, beta);
                let mut ev =
                    iteration_event(&g, (&method, 0), it as u64, beta, pi, Some(&e), false);
                ev.kl = kl;
                last = (beta, kl);
                events.push(ev);
            },
        );
        for ev in events {
            sink.event(&Event::Iteration(ev))?;
        }
        dual_ends.push((b0, last.0, last.1));
    }
    sink.event(&Event::End(
        pb::RunEnd {
            steps: step,
            episodes: (policies.len() * cfg.visit_episodes) as u64,
            updates: 0,
            ..Default::default()
        },
        None,
    ))?;
    sink.finish()?;
    Ok(CliffSummary {
        visits,
        dual_ends,
        curves,
    })
}
