//! The agents one run loop drives (docs/architecture.md, "Agents"): rsVAC with
//! SAC or TD3 as its actor-critic (§4, §6.3), the model-free baselines of
//! §6.3, TD3 and SAC, and its risk-sensitive baselines: MVPI and expTD on TD3,
//! MG on PPO.
//! `agent` in the config (`--agent`) chooses one.
//!
//! An agent sees the run through [`Agent`]: it proposes actions (uniformly
//! random in the warm-up, exploring after it, deterministic in evaluation),
//! stores the real transitions it is shown, and runs one training step per
//! environment step after `schedule.start_steps`, emitting what the step did
//! (metrics, rollout batches) through the run's [`Outbox`]. The run loop
//! (`crate::trainer`) owns everything else — environment steps, episodes,
//! evaluations, checkpoints — and is the same code for every agent, live or
//! in replay. Each agent draws from its own named streams (`crate::rng`) in
//! a fixed order, so that its runs replay bit for bit.

pub mod actor;
pub mod exptd;
pub mod mg;
pub mod mvpi;
pub mod rsvac;
pub mod sac;
pub mod td3;

use crate::config::{ActionKind2d, AgentKind, Config};
use crate::env::Env;
use crate::nn::Mlp;
use crate::pb;
use crate::rng::Stream;
use crate::sink::Outbox;

pub use rsvac::StepTimes;

pub trait Agent {
    /// An exploring action for `obs` after the warm-up, its noise drawn from
    /// `rng` (the run's policy stream).
    fn explore(&mut self, obs: &[f32], rng: &mut Stream) -> anyhow::Result<Vec<f32>>;
    /// A uniformly random action, the warm-up's, from `rng`.
    fn random_action(&self, rng: &mut Stream) -> Vec<f32>;
    /// The deterministic action for `obs` (evaluation).
    fn act(&self, obs: &[f32]) -> anyhow::Result<Vec<f32>>;
    /// Stores a real transition in D_env. `terminal` is the environment's
    /// termination: a truncated s' is bootstrapped like any other.
    fn observe(&mut self, obs: &[f32], action: &[f32], reward: f32, next: &[f32], terminal: bool);
    /// One training step after environment step `step`.
    fn train_step(&mut self, step: u64, out: &mut Outbox<'_>) -> anyhow::Result<()>;
    /// The episode whose last transition was just observed has ended, at
    /// environment step `step`: terminated, or `truncated` (its last s' is
    /// then bootstrapped). The on-policy agent (MG) updates here, after a
    /// batch of whole episodes; the others need nothing.
    fn end_episode(
        &mut self,
        _step: u64,
        _truncated: bool,
        _out: &mut Outbox<'_>,
    ) -> anyhow::Result<()> {
        Ok(())
    }
    /// Finishes any work the last training step left running and lets go of
    /// what it held in `out`: before a checkpoint and at the end of a run.
    fn settle(&mut self, _out: &mut Outbox<'_>) -> anyhow::Result<()> {
        Ok(())
    }
    /// Every network, in a fixed order: what checkpoints hash and save.
    fn nets(&self) -> Vec<&Mlp>;
    /// Gradient updates of the policy's critic so far.
    fn updates(&self) -> u64;
    /// The learned dynamics on the environment's probe grid (Fig. 7), for
    /// agents that learn a model.
    fn field(&self, _step: u64) -> anyhow::Result<Option<pb::DynamicsField>> {
        Ok(None)
    }
    /// The reward models against the x-position over the transitions an
    /// evaluation visited, in `bins` bins (`pb::RewardField`), for agents
    /// that learn a reward model.
    fn reward_field(
        &self,
        _step: u64,
        _visited: &crate::evaluation::Visited,
        _bins: usize,
    ) -> anyhow::Result<Option<pb::RewardField>> {
        Ok(None)
    }
    /// Where the training steps' time went (`rsvac bench`), where an agent keeps it.
    fn times(&self) -> Option<&StepTimes> {
        None
    }
}

/// How actions are drawn on `cfg`'s environment: unit headings in the 2D
/// world, boxes in [−1, 1]^d elsewhere (`actor::Squash`).
pub fn squash(cfg: &Config) -> actor::Squash {
    match cfg.env.name.as_str() {
        "stochastic2d" if cfg.env.stochastic2d.action == ActionKind2d::Direction => {
            actor::Squash::Heading(cfg.sac.heading_density)
        }
        _ => actor::Squash::Tanh,
    }
}

/// The agent `cfg.agent` names, for the environment `probe` describes (its
/// functions of states; it is never stepped).
pub fn make(cfg: &Config, probe: Box<dyn Env>) -> anyhow::Result<Box<dyn Agent>> {
    Ok(match cfg.agent {
        AgentKind::RsvacSac | AgentKind::RsvacTd3 => Box::new(rsvac::Rsvac::new(cfg, probe)?),
        AgentKind::Td3 => Box::new(td3::Td3::new(cfg, probe.obs_dim(), probe.action_dim())?),
        AgentKind::MvpiTd3 => Box::new(
            td3::Td3::new(cfg, probe.obs_dim(), probe.action_dim())?
                .with_variant(Box::new(mvpi::Mvpi::new(cfg))),
        ),
        AgentKind::ExptdTd3 => Box::new(
            td3::Td3::new(cfg, probe.obs_dim(), probe.action_dim())?
                .with_variant(Box::new(exptd::Exptd::new(cfg))),
        ),
        AgentKind::Mg => Box::new(mg::Mg::new(cfg, probe.obs_dim(), probe.action_dim())?),
        AgentKind::Sac => Box::new(sac::SacAgent::new(
            cfg,
            probe.obs_dim(),
            probe.action_dim(),
        )?),
    })
}
