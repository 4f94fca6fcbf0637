//! What every agent shares, and nothing specific to one: the [`Agent`]
//! interface the run loop drives, the [`ActorCritic`] the off-policy agents
//! are built on, the replay buffers with their one minibatch type,
//! [`Batch`], and the loop the model-free ones share ([`OffPolicy`]). The algorithms' files import from here; nothing here imports
//! an algorithm.

pub mod action;
pub mod actor_critic;
pub mod buffer;
pub mod off_policy;

use std::time::Duration;

use crate::nn::Mlp;
use crate::pb;
use crate::rng::Stream;
use crate::sink::Outbox;
use crate::state::Stateful;

pub use actor_critic::{AcStats, ActorCritic};
pub use buffer::{Batch, Buffer, Rows};
pub use off_policy::OffPolicy;

/// An agent of the run loop. Its [`Stateful`] part is what a snapshot needs
/// besides its networks ([`Agent::nets`], which the trainer saves) and D_env
/// (which [`Agent::observe`] rebuilds from the recorded transitions before
/// the restore): optimisers, streams, counters, D_model, an episode batch.
pub trait Agent: Stateful {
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
    fn finish_pending(&mut self, _out: &mut Outbox<'_>) -> anyhow::Result<()> {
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
        _visited: &crate::env::Visited,
        _bins: usize,
    ) -> anyhow::Result<Option<pb::RewardField>> {
        Ok(None)
    }
    /// Where the training steps' time went (`rsvac bench`), where an agent keeps it.
    fn times(&self) -> Option<PhaseTimes> {
        None
    }
}

/// Wall time of the named phases of an agent's training steps so far (what
/// `rsvac bench` reports; never recorded), over `steps` steps. The names and
/// what they mean are the agent's (rsVAC's: `crate::agent::rsvac::StepTimes`).
#[derive(Debug, Clone, Default)]
pub struct PhaseTimes {
    pub steps: u64,
    pub phases: Vec<(&'static str, Duration)>,
}

impl PhaseTimes {
    /// Mean milliseconds per step of phase `name` over `runs` (0 where no
    /// run has it).
    pub fn mean_ms(runs: &[PhaseTimes], name: &str) -> f64 {
        let steps: u64 = runs.iter().map(|t| t.steps).sum();
        let total: f64 = runs
            .iter()
            .flat_map(|t| &t.phases)
            .filter(|(n, _)| *n == name)
            .map(|(_, d)| d.as_secs_f64())
            .sum();
        total * 1000.0 / steps.max(1) as f64
    }
}
