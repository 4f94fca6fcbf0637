//! The actor-critic every off-policy agent is built on: the interface
//! rsVAC's M-step trains on D_model (§4.2) and the model-free agents train on
//! D_env, and what one update reports.

use candle_core::Tensor;

use super::buffer::Batch;
use crate::nn::Mlp;
use crate::pb;
use crate::rng::Stream;
use crate::state::Stateful;
use crate::worker::Helper;

/// The M-step's actor-critic (§4.2): rsVAC admits any actor-critic trained
/// on the model's transitions; SAC (`rsvac-sac`) and TD3 (`rsvac-td3`) are
/// built. Its updates read only D_model's minibatches and their own networks.
/// Its [`Stateful`] part: the optimisers and counters a snapshot needs
/// (its networks are in [`ActorCritic::nets`]).
pub trait ActorCritic: Stateful {
    /// Width of the standard normal noise one action sample takes.
    fn noise_width(&self) -> usize;
    /// The rollouts' actions at `obs` [n, ds] with noise `eps` [n, width]:
    /// a sample of π (SAC), π(s) plus exploration noise (TD3). No gradients.
    fn rollout_action(&self, obs: &Tensor, eps: &Tensor) -> candle_core::Result<Tensor>;
    /// The minibatch each update draws from D_model.
    fn batch_size(&self) -> usize;
    /// The discount of its critics, which Eq. 15's tilt shares.
    fn gamma(&self) -> f64;
    /// One update on `b`, its noise drawn from `rng` (the actor stream).
    fn update(&mut self, b: &Batch, rng: &mut Stream) -> candle_core::Result<AcStats>;
    /// V_ψ's regression target at real states `obs`: min_j Q_j(s, π̄(s)) with
    /// π̄ the deterministic policy, from the networks as they are now.
    fn value_target(&self, obs: &Tensor) -> candle_core::Result<Tensor>;
    fn act(&self, obs: &[f32]) -> candle_core::Result<Vec<f32>>;
    fn explore(&self, obs: &[f32], rng: &mut Stream) -> candle_core::Result<Vec<f32>>;
    fn random_action(&self, rng: &mut Stream) -> Vec<f32>;
    fn nets(&self) -> Vec<&Mlp>;
    /// The parallel schedule's worker (the E-step's), for jobs of the
    /// update that depend on no job before them. An M-step that takes it
    /// returns true and closes the helper's gate ([`Helper::close`]) once
    /// it will post no more this step: the E-step serves its jobs until then.
    fn share_worker(&mut self, _helper: Helper) -> bool {
        false
    }
}

/// What one actor-critic update measured (α and entropy: SAC only).
#[derive(Debug, Clone, Copy, Default)]
pub struct AcStats {
    pub critic_loss: f32,
    pub actor_loss: f32,
    pub alpha: f32,
    pub entropy: f32,
    pub q_mean: f32,
}

impl AcStats {
    /// Writes these into a training step's metrics.
    pub fn fill(&self, m: &mut pb::Metrics) {
        m.critic_loss = self.critic_loss;
        m.actor_loss = self.actor_loss;
        m.alpha = self.alpha;
        m.entropy = self.entropy;
        m.q_mean = self.q_mean;
    }
}
