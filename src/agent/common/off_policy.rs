//! The loop the model-free off-policy agents share (SAC, TD3 and the
//! baselines on TD3), as SB3's `OffPolicyAlgorithm` owns collection for its
//! TD3 and SAC: D_env, its minibatches, and the streams they draw from.

use candle_core::Device;

use super::actor_critic::AcStats;
use super::buffer::{Batch, Buffer};
use crate::config::Config;
use crate::rng::{Stream, StreamName};
use crate::state::{Reader, Stateful, Writer};

/// D_env and `schedule.updates_per_step` updates per environment step, each
/// on a fresh minibatch.
pub struct OffPolicy {
    d_env: Buffer,
    /// The updates' own noise (SAC's actions, TD3's target smoothing).
    rng_actor: Stream,
    /// Minibatch indices.
    rng_buffer: Stream,
    dev: Device,
    ds: usize,
    da: usize,
    batch_size: usize,
    updates_per_step: u32,
}

/// The update streams, and D_env's length and ring place to check its rebuild.
impl Stateful for OffPolicy {
    fn save(&self, w: &mut Writer<'_>) -> anyhow::Result<()> {
        w.part("rng_actor", &self.rng_actor)?;
        w.part("rng_buffer", &self.rng_buffer)?;
        self.d_env.save_place(&mut w.scope("d_env"));
        Ok(())
    }

    fn restore(&mut self, r: &Reader<'_>) -> anyhow::Result<()> {
        r.part("rng_actor", &mut self.rng_actor)?;
        r.part("rng_buffer", &mut self.rng_buffer)?;
        self.d_env.check_place(&r.scope("d_env"))
    }
}

impl OffPolicy {
    /// D_env of `env_buffer` transitions, minibatches of `batch_size`.
    pub fn new(cfg: &Config, ds: usize, da: usize, batch_size: usize) -> OffPolicy {
        OffPolicy {
            d_env: Buffer::new(cfg.env_buffer, ds, da),
            rng_actor: Stream::new(cfg.seed, StreamName::Actor),
            rng_buffer: Stream::new(cfg.seed, StreamName::Buffer),
            dev: Device::Cpu,
            ds,
            da,
            batch_size,
            updates_per_step: cfg.schedule.updates_per_step,
        }
    }

    /// Stores a real transition.
    pub fn observe(
        &mut self,
        obs: &[f32],
        action: &[f32],
        reward: f32,
        next: &[f32],
        terminal: bool,
    ) {
        self.d_env.push(obs, action, reward, next, terminal);
    }

    /// The step's updates of `nets` by `update`, each on a minibatch drawn
    /// from the buffer stream, with the actor stream for its noise; the last
    /// one's stats.
    pub fn train<N>(
        &mut self,
        nets: &mut N,
        mut update: impl FnMut(&mut N, &Batch, &mut Stream) -> anyhow::Result<AcStats>,
    ) -> anyhow::Result<AcStats> {
        let mut stats = AcStats::default();
        for _ in 0..self.updates_per_step {
            let rows = self.d_env.sample(&mut self.rng_buffer, self.batch_size);
            let batch = rows.batch(self.ds, self.da, &self.dev)?;
            stats = update(nets, &batch, &mut self.rng_actor)?;
        }
        Ok(stats)
    }
}
