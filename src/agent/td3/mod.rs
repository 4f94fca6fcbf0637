//! TD3, Twin Delayed DDPG (Fujimoto, van Hoof and Meger 2018): the
//! risk-neutral deterministic-policy baseline of §6.3, with the settings of
//! App. E.3 and Table 2 (the `td3` config section).
//!
//! Per update, on a minibatch (s, a, r, s', d) of `td3.batch_size` real
//! transitions from D_env:
//! - Target-policy smoothing: ã' = π'(s') + clip(ε, −c, c), ε ~ N(0, σ̃²)
//!   (`target_noise`, `noise_clip`), on the normalised action.
//! - Clipped double Q: y = r + γ (1 − d) min(Q₁'(s', ã'), Q₂'(s', ã')).
//! - Critics: minimise (Q₁(s, a) − y)² + (Q₂(s, a) − y)², each a batch mean.
//! - Delayed policy updates: every `policy_delay`-th update the actor
//!   ascends Q₁(s, π(s)), and then the targets π', Q₁', Q₂' take a Polyak
//!   step θ' ← τθ + (1 − τ)θ'. In between, actor and targets stand still.
//!
//! Exploration acts with π(s) + ε, ε ~ N(0, σ²) (`exploration_noise`), on the
//! normalised action; the warm-up (`schedule.start_steps`) acts uniformly.
//!
//! The normalised action: on box actions a = tanh(h(s)) ∈ [−1, 1]^d, noisy
//! actions clipped back into the box, as Fujimoto et al. do. The 2D world's
//! actions are unit headings: the actor's one output y is the heading angle
//! in units of π, a = (cos πy, sin πy), and noise is added to y (the circle
//! needs no clip), so σ = 0.1 is a spread of 0.1π rad.

pub mod config;
mod schedule;

use candle_core::{Device, Tensor};

use super::common::action::{Squash, heading};
use super::common::{AcStats, ActorCritic, Agent, Batch, OffPolicy};
use crate::config::Config;
use crate::event::Event;
use crate::nn::{Adam, Mlp, cat};
use crate::pb;
use crate::rng::{Stream, StreamName};
use crate::sink::Outbox;
use crate::state::{Reader, Stateful, Writer};
use crate::worker::Helper;
pub use config::Td3Config;
use schedule::CriticThreads;

/// The deterministic policy π(s): an MLP to the normalised action.
pub struct Policy {
    pub net: Mlp,
    squash: Squash,
    heading: bool,
    action_dim: usize,
}

impl Policy {
    fn new(
        name: &str,
        ds: usize,
        da: usize,
        squash: Squash,
        hidden: &[usize],
        init: &mut Stream,
        dev: &Device,
    ) -> candle_core::Result<Policy> {
        let heading = matches!(squash, Squash::Heading(_));
        let out = squash.gaussian_dim(da);
        let dims: Vec<usize> = std::iter::once(ds)
            .chain(hidden.iter().copied())
            .chain([out])
            .collect();
        Ok(Policy {
            net: Mlp::new(name, &dims, init, dev)?,
            squash,
            heading,
            action_dim: da,
        })
    }

    /// The normalised action y = π(s): tanh of the head for boxes, the raw
    /// head (an angle in units of π) for headings. `frozen` passes gradients
    /// to `obs` only.
    pub(crate) fn normalised(
        &self,
        net: &Mlp,
        obs: &Tensor,
        frozen: bool,
    ) -> candle_core::Result<Tensor> {
        let h = match frozen {
            true => net.forward_frozen(obs)?,
            false => net.forward(obs)?,
        };
        match self.heading {
            true => Ok(h),
            false => h.tanh(),
        }
    }

    /// y + noise, kept in the box for box actions.
    fn perturbed(&self, y: &Tensor, noise: &Tensor) -> candle_core::Result<Tensor> {
        let y = (y + noise)?;
        match self.heading {
            true => Ok(y),
            false => y.clamp(-1f32, 1f32),
        }
    }

    /// The environment action of a normalised action.
    pub(crate) fn action(&self, y: &Tensor) -> candle_core::Result<Tensor> {
        match self.heading {
            true => {
                // y = θ/π.
                heading(&(y * std::f64::consts::PI)?)
            }
            false => Ok(y.clone()),
        }
    }

    pub(crate) fn width(&self) -> usize {
        match self.heading {
            true => 1,
            false => self.action_dim,
        }
    }
}

/// What one update measured.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Td3Stats {
    pub critic_loss: f32,
    /// −mean Q₁(s, π(s)) of the last actor step (none before the first).
    pub actor_loss: f32,
    /// mean Q₁(s, a) on the batch.
    pub q_mean: f32,
    /// Whether this update stepped the actor and the targets.
    pub delayed_step: bool,
    /// The mean over the twins of [`CriticTerm::clipped`].
    pub clipped: f32,
}

/// The fields every actor-critic reports.
impl From<Td3Stats> for AcStats {
    fn from(s: Td3Stats) -> AcStats {
        AcStats {
            critic_loss: s.critic_loss,
            actor_loss: s.actor_loss,
            q_mean: s.q_mean,
            ..Default::default()
        }
    }
}

/// What a baseline on TD3 changes in TD3's update (as SB3's DDPG is TD3 with
/// one override): each critic's loss term and the actor's weights over the
/// batch. TD3's delay, its targets' Polyak steps, its smoothing and its
/// threads stay TD3's ([`Td3Nets::update_with`]).
pub trait Td3Objective: Sync {
    /// One critic's loss term at its values `q` [n, 1] against the target `y`.
    fn critic_term(&self, q: &Tensor, y: &Tensor) -> candle_core::Result<CriticTerm>;
    /// The weights w of the actor's loss −mean(w·Q₁(s, π(s))) at the batch's
    /// Q₁(s, π(s)) `q`; none weighs every state alike.
    fn actor_weights(&self, _q: &Tensor) -> candle_core::Result<Option<Tensor>> {
        Ok(None)
    }
}

/// One critic's loss term: what its backward pass differentiates, the value
/// reported as its loss, and the fraction of rows whose loss was continued
/// past a clamp (0 where none is).
pub struct CriticTerm {
    pub loss: Tensor,
    pub value: Tensor,
    pub clipped: f32,
}

/// TD3's own objective: mean (Q − y)² per critic, −mean Q₁(s, π(s)).
pub struct MeanSquared;

impl Td3Objective for MeanSquared {
    fn critic_term(&self, q: &Tensor, y: &Tensor) -> candle_core::Result<CriticTerm> {
        let loss = (q - y)?.sqr()?.mean_all()?;
        Ok(CriticTerm {
            value: loss.clone(),
            loss,
            clipped: 0.0,
        })
    }
}

/// The networks and optimisers of TD3.
pub struct Td3Nets {
    pub policy: Policy,
    pub actor_target: Mlp,
    pub q1: Mlp,
    pub q2: Mlp,
    pub q1_target: Mlp,
    pub q2_target: Mlp,
    pub(crate) opt_actor: Adam,
    pub(crate) opt_critic: Adam,
    /// Where Q₂'s side of the critic step runs ([`Td3Nets::parallel_critics`]).
    threads: CriticThreads,
    pub(crate) cfg: Td3Config,
    /// Critic updates so far.
    pub(crate) updates: u64,
    pub(crate) last_actor_loss: f32,
}

impl Td3Nets {
    /// Actor, Q₁, Q₂ drawn from `init` in that order; the targets start as
    /// copies (no draws).
    pub fn new(
        ds: usize,
        da: usize,
        squash: Squash,
        cfg: &Td3Config,
        init: &mut Stream,
        dev: &Device,
    ) -> candle_core::Result<Td3Nets> {
        let policy = Policy::new("actor", ds, da, squash, &cfg.hidden, init, dev)?;
        let q_dims: Vec<usize> = std::iter::once(ds + da)
            .chain(cfg.hidden.iter().copied())
            .chain([1])
            .collect();
        let q1 = Mlp::new("q1", &q_dims, init, dev)?;
        let q2 = Mlp::new("q2", &q_dims, init, dev)?;
        Ok(Td3Nets {
            actor_target: policy.net.copied("actor_target")?,
            q1_target: q1.copied("q1_target")?,
            q2_target: q2.copied("q2_target")?,
            opt_actor: Adam::for_nets(&[&policy.net], cfg.lr).named("actor"),
            opt_critic: Adam::for_nets(&[&q1, &q2], cfg.lr).named("critic"),
            threads: CriticThreads::default(),
            policy,
            q1,
            q2,
            cfg: cfg.clone(),
            updates: 0,
            last_actor_loss: 0.0,
        })
    }

    /// π(s) with exploration noise `eps` [n, width] ~ N(0, 1), scaled by σ.
    pub fn explore(&self, obs: &Tensor, eps: &Tensor) -> candle_core::Result<Tensor> {
        let y = self.policy.normalised(&self.policy.net, obs, true)?;
        let noise = (eps * self.cfg.exploration_noise)?;
        self.policy.action(&self.policy.perturbed(&y, &noise)?)
    }

    /// The deterministic action π(s).
    pub fn act(&self, obs: &Tensor) -> candle_core::Result<Tensor> {
        let y = self.policy.normalised(&self.policy.net, obs, true)?;
        self.policy.action(&y)
    }

    /// The smoothed target action ã' = π'(s') + clip(σ̃ε, −c, c).
    pub fn target_action(&self, next_obs: &Tensor, eps: &Tensor) -> candle_core::Result<Tensor> {
        let c = self.cfg.noise_clip as f32;
        let noise = (eps * self.cfg.target_noise)?.clamp(-c, c)?;
        let y = self.policy.normalised(&self.actor_target, next_obs, true)?;
        self.policy.action(&self.policy.perturbed(&y, &noise)?)
    }

    /// y = r + γ (1 − d) min(Q₁'(s', ã'), Q₂'(s', ã')): the clipped double-Q
    /// target, as the critic step computes it (for the tests to check it).
    #[cfg(test)]
    pub fn target(&self, b: &Batch, eps: &Tensor) -> candle_core::Result<Tensor> {
        let sa_next = self.target_input(b, eps)?;
        let q1_next = self.q1_target.forward_frozen(&sa_next)?;
        self.bellman(b, &q1_next, &self.q2_target.forward_frozen(&sa_next)?)
    }

    /// (s', ã'), the target critics' input.
    fn target_input(&self, b: &Batch, eps: &Tensor) -> candle_core::Result<Tensor> {
        cat(&[&b.next_obs, &self.target_action(&b.next_obs, eps)?])
    }

    /// r + γ (1 − d) min(q₁', q₂') from the two target critics' values.
    fn bellman(
        &self,
        b: &Batch,
        q1_next: &Tensor,
        q2_next: &Tensor,
    ) -> candle_core::Result<Tensor> {
        let q_next = q1_next.minimum(q2_next)?;
        let not_done = (b.done.neg()? + 1.0)?;
        Ok((&b.reward + ((q_next * not_done)? * self.cfg.gamma)?)?.detach())
    }

    /// The target smoothing noise ε [n, width] ~ N(0, 1) for a batch of `n`.
    fn smoothing_noise(
        &self,
        n: usize,
        rng: &mut Stream,
        dev: &Device,
    ) -> candle_core::Result<Tensor> {
        let w = self.policy.width();
        Tensor::from_vec(rng.normals(n * w), (n, w), dev)
    }

    /// The delayed step's Polyak move of π', Q₁', Q₂' towards π, Q₁, Q₂.
    pub fn polyak_targets(&mut self) -> candle_core::Result<()> {
        let tau = self.cfg.tau;
        self.actor_target.polyak_from(&self.policy.net, tau)?;
        self.q1_target.polyak_from(&self.q1, tau)?;
        self.q2_target.polyak_from(&self.q2, tau)
    }

    /// With `on` (`schedule.parallel`), Q₂'s side of the critic step runs
    /// on a second thread beside Q₁'s, with the same bits (`schedule.rs`).
    pub fn parallel_critics(mut self, on: bool) -> Td3Nets {
        self.threads.set_parallel(on);
        self
    }

    /// The clipped double-Q target and the critics' step: ã' on this
    /// thread; then each side's target critic at (s', ã') and its critic's
    /// forward pass at (s, a); y from both; then each side's loss term
    /// (`objective`) and backward pass; then one Adam step over both critics
    /// from their gradient buffers. The summed loss is checked before the
    /// step, as one backward pass of the sum would check it before its
    /// gradients. Returns Q₁(s, a) and the two terms.
    fn critic_step(
        &mut self,
        b: &Batch,
        eps: &Tensor,
        objective: &dyn Td3Objective,
    ) -> candle_core::Result<(Tensor, [CriticTerm; 2])> {
        let sa_next = self.target_input(b, eps)?;
        let sa = cat(&[&b.obs, &b.action])?;
        self.opt_critic.clear()?;
        let ahead = |q: &Mlp, q_target: &Mlp| -> candle_core::Result<(Tensor, Tensor)> {
            Ok((q_target.forward_frozen(&sa_next)?, q.forward(&sa)?))
        };
        let ((q1_next, out1), (q2_next, out2)) = self.threads.twin(
            || ahead(&self.q2, &self.q2_target),
            || ahead(&self.q1, &self.q1_target),
        )?;
        let y = self.bellman(b, &q1_next, &q2_next)?;
        let back = |out: &Tensor| -> candle_core::Result<CriticTerm> {
            let term = objective.critic_term(out, &y)?;
            term.loss.backward()?;
            Ok(term)
        };
        let (t1, t2) = self.threads.twin(|| back(&out2), || back(&out1))?;
        self.threads.close();
        self.opt_critic.check_loss(&(&t1.loss + &t2.loss)?)?;
        self.opt_critic.step_buffers()?;
        Ok((out1, [t1, t2]))
    }

    /// One TD3 update; `eps` [n, width] ~ N(0, 1) is the target smoothing noise.
    pub fn update(&mut self, b: &Batch, eps: &Tensor) -> candle_core::Result<Td3Stats> {
        self.update_with(b, eps, &MeanSquared)
    }

    /// One update with `objective` ([`Td3Nets::update_with`]), its target
    /// smoothing noise drawn from `rng` (the actor stream) for the batch.
    pub fn update_drawn(
        &mut self,
        b: &Batch,
        rng: &mut Stream,
        objective: &dyn Td3Objective,
    ) -> candle_core::Result<Td3Stats> {
        let eps = self.smoothing_noise(b.obs.dim(0)?, rng, b.obs.device())?;
        self.update_with(b, &eps, objective)
    }

    /// One update of TD3's networks with `objective`'s critic loss and
    /// actor weights: the critics' step, and every `td3.policy_delay`-th
    /// update the actor's and the targets' Polyak step.
    pub fn update_with(
        &mut self,
        b: &Batch,
        eps: &Tensor,
        objective: &dyn Td3Objective,
    ) -> candle_core::Result<Td3Stats> {
        // Every product of the update shares with the critics' thread.
        let _lent = self.threads.share_products()?;
        self.updates += 1;
        let (q1, [t1, t2]) = self.critic_step(b, eps, objective)?;

        let delayed_step = self.updates.is_multiple_of(self.cfg.policy_delay as u64);
        if delayed_step {
            let pi =
                self.policy
                    .action(&self.policy.normalised(&self.policy.net, &b.obs, false)?)?;
            let q = self.q1.forward_frozen(&cat(&[&b.obs, &pi])?)?;
            let actor_loss = match objective.actor_weights(&q)? {
                None => q.mean_all()?.neg()?,
                Some(w) => (w * &q)?.mean_all()?.neg()?,
            };
            self.opt_actor.backward_step(&actor_loss)?;
            self.last_actor_loss = actor_loss.to_scalar()?;
            self.polyak_targets()?;
        }
        Ok(Td3Stats {
            critic_loss: (t1.value + t2.value)?.to_scalar()?,
            actor_loss: self.last_actor_loss,
            q_mean: q1.mean_all()?.to_scalar()?,
            delayed_step,
            clipped: 0.5 * (t1.clipped + t2.clipped),
        })
    }

    /// V_ψ's target for rsVAC-TD3: min(Q₁, Q₂)(s, π(s)), frozen.
    pub fn value_target(&self, obs: &Tensor) -> candle_core::Result<Tensor> {
        let sa = cat(&[obs, &self.act(obs)?])?;
        Ok(self
            .q1
            .forward_frozen(&sa)?
            .minimum(&self.q2.forward_frozen(&sa)?)?
            .detach())
    }

    /// Actor, its target, the twin critics, their targets.
    pub fn nets(&self) -> [&Mlp; 6] {
        [
            &self.policy.net,
            &self.actor_target,
            &self.q1,
            &self.q2,
            &self.q1_target,
            &self.q2_target,
        ]
    }
}

/// The optimisers and counters (the networks are the agent's `nets()`).
impl Stateful for Td3Nets {
    fn save(&self, w: &mut Writer<'_>) -> anyhow::Result<()> {
        w.part("opt_actor", &self.opt_actor)?;
        w.part("opt_critic", &self.opt_critic)?;
        w.count("updates", self.updates);
        w.f32("last_actor_loss", &[self.last_actor_loss]);
        Ok(())
    }

    fn restore(&mut self, r: &Reader<'_>) -> anyhow::Result<()> {
        r.part("opt_actor", &mut self.opt_actor)?;
        r.part("opt_critic", &mut self.opt_critic)?;
        self.updates = r.count("updates")?;
        self.last_actor_loss = r.f32("last_actor_loss", 1)?[0];
        Ok(())
    }
}

/// TD3 as rsVAC's M-step (`rsvac-td3`): updates on D_model's minibatches,
/// r̂ in place of the reward; the rollouts act with π(s) plus exploration noise.
impl ActorCritic for Td3Nets {
    fn noise_width(&self) -> usize {
        self.policy.width()
    }

    fn rollout_action(&self, obs: &Tensor, eps: &Tensor) -> candle_core::Result<Tensor> {
        self.explore(obs, eps)
    }

    fn batch_size(&self) -> usize {
        self.cfg.batch_size
    }

    fn gamma(&self) -> f64 {
        self.cfg.gamma
    }

    /// Q₂'s side of each critic step goes to the E-step's worker.
    fn share_worker(&mut self, helper: Helper) -> bool {
        self.threads.share(helper);
        true
    }

    /// TD3's own update, its target smoothing noise from `rng`.
    fn update(&mut self, b: &Batch, rng: &mut Stream) -> candle_core::Result<AcStats> {
        Ok(self.update_drawn(b, rng, &MeanSquared)?.into())
    }

    fn value_target(&self, obs: &Tensor) -> candle_core::Result<Tensor> {
        Td3Nets::value_target(self, obs)
    }

    fn act(&self, obs: &[f32]) -> candle_core::Result<Vec<f32>> {
        let x = Tensor::from_slice(obs, (1, obs.len()), &Device::Cpu)?;
        Td3Nets::act(self, &x)?.flatten_all()?.to_vec1()
    }

    fn explore(&self, obs: &[f32], rng: &mut Stream) -> candle_core::Result<Vec<f32>> {
        let w = self.policy.width();
        let x = Tensor::from_slice(obs, (1, obs.len()), &Device::Cpu)?;
        let eps = Tensor::from_vec(rng.normals(w), (1, w), &Device::Cpu)?;
        Td3Nets::explore(self, &x, &eps)?.flatten_all()?.to_vec1()
    }

    fn random_action(&self, rng: &mut Stream) -> Vec<f32> {
        super::common::action::random_action(self.policy.squash, self.policy.action_dim, rng)
    }

    fn nets(&self) -> Vec<&Mlp> {
        Td3Nets::nets(self).to_vec()
    }
}

/// TD3 as an agent of the run loop: `schedule.updates_per_step` updates per
/// environment step on D_env, acting as rsVAC-TD3's M-step does.
pub struct Td3 {
    nets: Td3Nets,
    run: OffPolicy,
    /// What a baseline on TD3 replaces (none for TD3 itself).
    variant: Option<Box<dyn Td3Variant>>,
}

/// A risk-sensitive baseline on TD3 (MVPI, expTD): TD3's acting, buffer,
/// minibatches and streams, with the update and the metrics its own.
pub trait Td3Variant: Stateful {
    /// Sees each real reward as D_env stores it.
    fn observe_reward(&mut self, _reward: f32) {}
    /// One update of TD3's networks on a minibatch of D_env, its noise from
    /// the actor stream.
    fn update(
        &mut self,
        nets: &mut Td3Nets,
        b: &Batch,
        rng: &mut Stream,
    ) -> anyhow::Result<AcStats>;
    /// Its own fields of the step's metrics (its risk parameter first).
    fn fill_metrics(&self, m: &mut pb::Metrics);
}

impl Td3 {
    /// TD3 with `variant`'s update in place of its own.
    pub fn with_variant(mut self, variant: Box<dyn Td3Variant>) -> Td3 {
        self.variant = Some(variant);
        self
    }

    pub fn new(cfg: &Config, ds: usize, da: usize) -> anyhow::Result<Td3> {
        let dev = Device::Cpu;
        let squash = super::common::action::squash(cfg);
        let mut init = Stream::new(cfg.seed, StreamName::Init);
        Ok(Td3 {
            nets: Td3Nets::new(ds, da, squash, &cfg.td3, &mut init, &dev)?
                .parallel_critics(cfg.schedule.parallel),
            run: OffPolicy::new(cfg, ds, da, cfg.td3.batch_size),
            variant: None,
        })
    }
}

impl Td3 {
    /// The metrics of the training step that ended with `stats`.
    fn metrics(&self, step: u64, stats: &AcStats) -> pb::Metrics {
        let mut m = pb::Metrics {
            step,
            update: self.nets.updates,
            ..Default::default()
        };
        stats.fill(&mut m);
        m
    }
}

impl Stateful for Td3 {
    fn save(&self, w: &mut Writer<'_>) -> anyhow::Result<()> {
        w.part("td3", &self.nets)?;
        w.part("off_policy", &self.run)?;
        match &self.variant {
            Some(v) => w.part("variant", &**v),
            None => Ok(()),
        }
    }

    fn restore(&mut self, r: &Reader<'_>) -> anyhow::Result<()> {
        r.part("td3", &mut self.nets)?;
        r.part("off_policy", &mut self.run)?;
        match &mut self.variant {
            Some(v) => r.part("variant", &mut **v),
            None => Ok(()),
        }
    }
}

impl Agent for Td3 {
    fn explore(&mut self, obs: &[f32], rng: &mut Stream) -> anyhow::Result<Vec<f32>> {
        Ok(ActorCritic::explore(&self.nets, obs, rng)?)
    }

    fn random_action(&self, rng: &mut Stream) -> Vec<f32> {
        ActorCritic::random_action(&self.nets, rng)
    }

    fn act(&self, obs: &[f32]) -> anyhow::Result<Vec<f32>> {
        Ok(ActorCritic::act(&self.nets, obs)?)
    }

    fn observe(&mut self, obs: &[f32], action: &[f32], reward: f32, next: &[f32], terminal: bool) {
        if let Some(v) = &mut self.variant {
            v.observe_reward(reward);
        }
        self.run.observe(obs, action, reward, next, terminal);
    }

    fn train_step(&mut self, step: u64, out: &mut Outbox<'_>) -> anyhow::Result<()> {
        let mut variant = self.variant.take();
        let stats = self
            .run
            .train(&mut self.nets, |nets, b, rng| match variant.as_mut() {
                None => Ok(ActorCritic::update(nets, b, rng)?),
                Some(v) => v.update(nets, b, rng),
            });
        self.variant = variant;
        let mut m = self.metrics(step, &stats?);
        if let Some(v) = &self.variant {
            v.fill_metrics(&mut m);
        }
        out.emit(Event::Metrics(m))
    }

    /// Actor, its target, the twin critics, their targets.
    fn nets(&self) -> Vec<&Mlp> {
        self.nets.nets().to_vec()
    }

    fn updates(&self) -> u64 {
        self.nets.updates
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn small(squash: Squash, ds: usize, da: usize) -> Td3Nets {
        let cfg = Td3Config {
            hidden: vec![16, 16],
            ..Default::default()
        };
        let mut init = Stream::new(7, StreamName::Init);
        Td3Nets::new(ds, da, squash, &cfg, &mut init, &Device::Cpu).unwrap()
    }

    fn rows(t: &Tensor) -> Vec<f32> {
        t.flatten_all().unwrap().to_vec1::<f32>().unwrap()
    }

    fn params(m: &Mlp) -> Vec<f32> {
        m.vars().iter().flat_map(|v| rows(v.as_tensor())).collect()
    }

    fn batch(n: usize, ds: usize, da: usize, seed: u64) -> Batch {
        let dev = Device::Cpu;
        let mut s = Stream::new(seed, StreamName::Model);
        let t = |rng: &mut Stream, d: usize| {
            Tensor::from_vec(rng.normals(n * d), (n, d), &dev).unwrap()
        };
        let action = t(&mut s, da).tanh().unwrap();
        let done: Vec<f32> = (0..n).map(|i| (i % 4 == 0) as u8 as f32).collect();
        Batch {
            obs: t(&mut s, ds),
            action,
            reward: t(&mut s, 1),
            next_obs: t(&mut s, ds),
            done: Tensor::from_vec(done, (n, 1), &dev).unwrap(),
        }
    }

    /// The twin critics' passes on two threads give the bits of one thread,
    /// and those of one backward pass through the summed loss (the step as
    /// it was written before the split), for every network and every loss.
    #[test]
    fn the_critics_on_two_threads_give_the_bits_of_one() {
        let (ds, da) = (3, 2);
        let mut one = small(Squash::Tanh, ds, da);
        let mut two = small(Squash::Tanh, ds, da).parallel_critics(true);
        let joint = small(Squash::Tanh, ds, da);
        let mut opt_joint = Adam::for_nets(&[&joint.q1, &joint.q2], joint.cfg.lr);
        let bits = |n: &Td3Nets| -> Vec<Vec<u32>> {
            n.nets()
                .iter()
                .map(|m| params(m).iter().map(|x| x.to_bits()).collect())
                .collect()
        };
        for update in 0..5u64 {
            let b = batch(64, ds, da, 10 + update);
            let eps = Tensor::from_vec(
                Stream::new(20 + update, StreamName::Actor).normals(64 * da),
                (64, da),
                &Device::Cpu,
            )
            .unwrap();
            let s1 = one.update(&b, &eps).unwrap();
            let s2 = two.update(&b, &eps).unwrap();
            assert_eq!(bits(&one), bits(&two), "update {update}");
            assert_eq!(s1.critic_loss.to_bits(), s2.critic_loss.to_bits());
            assert_eq!(s1.q_mean.to_bits(), s2.q_mean.to_bits());
            // The joint critic loss on the same critics, from the same start.
            let y = joint.target(&b, &eps).unwrap();
            let sa = cat(&[&b.obs, &b.action]).unwrap();
            let l = |q: &Mlp| {
                (q.forward(&sa).unwrap() - &y)
                    .unwrap()
                    .sqr()
                    .unwrap()
                    .mean_all()
                    .unwrap()
            };
            let loss = (l(&joint.q1) + l(&joint.q2)).unwrap();
            opt_joint.backward_step(&loss).unwrap();
            assert_eq!(
                loss.to_scalar::<f32>().unwrap().to_bits(),
                s1.critic_loss.to_bits()
            );
            for (a, b) in [(&joint.q1, &one.q1), (&joint.q2, &one.q2)] {
                let pa: Vec<u32> = params(a).iter().map(|x| x.to_bits()).collect();
                let pb: Vec<u32> = params(b).iter().map(|x| x.to_bits()).collect();
                assert_eq!(pa, pb, "update {update}");
            }
            // Keep the joint copy's actor and targets where `one`'s are.
            for (a, b) in [
                (&joint.policy.net, &one.policy.net),
                (&joint.actor_target, &one.actor_target),
                (&joint.q1_target, &one.q1_target),
                (&joint.q2_target, &one.q2_target),
            ] {
                a.copy_from(b).unwrap();
            }
        }
    }

    /// The critics step on every update; the actor and the three targets
    /// only on every `policy_delay`-th (the 2nd, 4th, …).
    #[test]
    fn the_actor_and_the_targets_move_only_every_second_update() {
        let (ds, da) = (3, 2);
        let mut nets = small(Squash::Tanh, ds, da);
        assert_eq!(nets.cfg.policy_delay, 2);
        let b = batch(32, ds, da, 1);
        let eps = Tensor::from_vec(
            Stream::new(2, StreamName::Actor).normals(32 * da),
            (32, da),
            &Device::Cpu,
        )
        .unwrap();
        let snapshot =
            |n: &Td3Nets| -> Vec<Vec<f32>> { n.nets().iter().map(|m| params(m)).collect() };
        let mut before = snapshot(&nets);
        for update in 1..=4u64 {
            let stats = nets.update(&b, &eps).unwrap();
            let now = snapshot(&nets);
            // nets(): actor, actor', Q₁, Q₂, Q₁', Q₂'.
            let moved: Vec<bool> = before.iter().zip(&now).map(|(a, b)| a != b).collect();
            let delayed = update % 2 == 0;
            assert_eq!(stats.delayed_step, delayed, "update {update}");
            assert_eq!(
                moved,
                vec![delayed, delayed, true, true, delayed, delayed],
                "update {update}"
            );
            before = now;
        }
        assert_eq!(nets.updates, 4);
    }

    /// ã' = clamp(π'(s') + clip(σ̃ε, ±c), ±1) on boxes; on headings the
    /// smoothing moves the angle by at most c·π.
    #[test]
    fn target_policy_smoothing_stays_within_its_clip() {
        let dev = Device::Cpu;
        let n = 64;
        // ε large enough that most entries hit the clip, some small.
        let eps_v: Vec<f32> = (0..n * 2).map(|i| (i as f32 - 64.0) * 0.25).collect();
        let (c, sigma) = (0.5f32, 0.2f32);
        let nets = small(Squash::Tanh, 3, 2);
        let b = batch(n, 3, 2, 3);
        let eps = Tensor::from_vec(eps_v.clone(), (n, 2), &dev).unwrap();
        let got = rows(&nets.target_action(&b.next_obs, &eps).unwrap());
        let mean = rows(
            &nets
                .actor_target
                .forward(&b.next_obs)
                .unwrap()
                .tanh()
                .unwrap(),
        );
        let mut clipped = 0;
        for i in 0..n * 2 {
            let noise = (sigma * eps_v[i]).clamp(-c, c);
            clipped += (noise.abs() == c) as usize;
            let want = (mean[i] + noise).clamp(-1.0, 1.0);
            assert!((got[i] - want).abs() <= 1e-6, "{i}: {} vs {want}", got[i]);
            assert!((got[i] - mean[i]).abs() <= c + 1e-6);
        }
        assert!(
            clipped > n && clipped < 2 * n,
            "{clipped} of {} clipped",
            2 * n
        );

        let heading = small(
            Squash::Heading(crate::config::HeadingDensity::Wrapped),
            2,
            2,
        );
        let b = batch(n, 2, 2, 4);
        let eps = Tensor::from_vec(eps_v[..n].to_vec(), (n, 1), &dev).unwrap();
        let got = rows(&heading.target_action(&b.next_obs, &eps).unwrap());
        let y = rows(&heading.actor_target.forward(&b.next_obs).unwrap());
        for i in 0..n {
            let (cx, sy) = (got[2 * i], got[2 * i + 1]);
            assert!((cx * cx + sy * sy - 1.0).abs() < 1e-5, "a unit heading");
            let th = std::f32::consts::PI * (y[i] + (sigma * eps_v[i]).clamp(-c, c));
            assert!((cx - th.cos()).abs() < 1e-5 && (sy - th.sin()).abs() < 1e-5);
        }
    }

    /// y = r + γ (1 − d) min(Q₁', Q₂') at the smoothed target action, the
    /// minimum taken row by row (both twins are the minimum somewhere).
    #[test]
    fn the_critic_target_is_the_clipped_double_q() {
        let dev = Device::Cpu;
        let (n, ds, da) = (64, 3, 2);
        let mut nets = small(Squash::Tanh, ds, da);
        // Move Q₁ away from Q₂' s start so that the twins differ.
        let b = batch(n, ds, da, 5);
        let eps = Tensor::from_vec(
            Stream::new(6, StreamName::Actor).normals(n * da),
            (n, da),
            &dev,
        )
        .unwrap();
        for _ in 0..2 {
            nets.update(&b, &eps).unwrap();
        }
        let y = rows(&nets.target(&b, &eps).unwrap());
        let a2 = nets.target_action(&b.next_obs, &eps).unwrap();
        let sa2 = cat(&[&b.next_obs, &a2]).unwrap();
        let q1 = rows(&nets.q1_target.forward(&sa2).unwrap());
        let q2 = rows(&nets.q2_target.forward(&sa2).unwrap());
        let (r, d) = (rows(&b.reward), rows(&b.done));
        let gamma = nets.cfg.gamma as f32;
        let (mut from1, mut from2) = (0, 0);
        for i in 0..n {
            let want = r[i] + gamma * (1.0 - d[i]) * q1[i].min(q2[i]);
            assert!(
                (y[i] - want).abs() <= 1e-5 * want.abs().max(1.0),
                "{i}: {} vs {want}",
                y[i]
            );
            if d[i] == 0.0 {
                from1 += (q1[i] < q2[i]) as usize;
                from2 += (q2[i] < q1[i]) as usize;
            } else {
                assert_eq!(y[i], r[i], "a terminal row is its reward");
            }
        }
        assert!(
            from1 > 0 && from2 > 0,
            "Q₁ lower in {from1} rows, Q₂ in {from2}"
        );
    }
}
