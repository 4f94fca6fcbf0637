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
pub mod common;
pub mod exptd;
pub mod mg;
pub mod mvpi;
pub mod rsvac;
pub mod sac;
pub mod td3;

use crate::config::{AgentKind, Config};
use crate::env::Env;

pub use common::{Agent, PhaseTimes};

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
        AgentKind::SacNets => Box::new(sac::Sac::new(cfg, probe.obs_dim(), probe.action_dim())?),
    })
}
