//! Soft actor-critic on the variational model's rollouts (§4.2), with the
//! separate value critic V_ψ of App. E.1.
//!
//! - Critic (Eq. 16): J_Q(ψ) = E_{D_model}[(Q_ψ(s, a) − r̂ − γ(1 − d) V'(s'))²]
//!   for each of the twin critics, with V'(s') = min_j Q'_j(s', a') − α log π(a'|s'),
//!   a' ~ π(·|s') one sample, Q' the Polyak-averaged targets (the mean of the
//!   twins instead of their minimum, here and below, with `sac.twin_min = false`).
//! - Actor (Eq. 17): maximise E_{s ~ D_env}[min_j Q_j(s, f_θ(ε; s)) − α log π],
//!   with s the rollouts' real start states.
//! - [`ValueCritic`]: V_ψ(s) regressed on min_j Q_j(s, f_θ(0; s)) at real
//!   states: the reference code's choice (deterministic action, no entropy
//!   term, online critics). It feeds the variational dynamics' objective
//!   (Eq. 15), so it is its own struct: the E-step reads it while the critic
//!   and actor update on the other core.
//! - Order: critic step, actor step, (α), Polyak; then V (standard SAC; the
//!   reference steps the actor first).
//!
//! [`Sac`] is the same SAC as a risk-neutral agent of its own (§6.3's SAC
//! baseline, Haarnoja et al. 2018): trained on minibatches of the real
//! transitions in D_env, with the environment's reward, and no V_ψ.

pub mod config;

use candle_core::{Device, Result, Tensor};

use super::actor::Actor;
use super::common::action::Squash;
use super::common::{AcStats, ActorCritic, Agent, Batch, OffPolicy};
use crate::config::Config;
use crate::event::Event;
use crate::nn::health::describe;
use crate::nn::{Adam, Mlp, cat};
use crate::pb;
use crate::rng::{Stream, StreamName};
use crate::sink::Outbox;
use crate::state::{Reader, Stateful, Writer};
pub use config::{LogStdBound, SAC_LOG_STD_CAP, SacConfig};

pub struct SacNets {
    pub actor: Actor,
    pub q1: Mlp,
    pub q2: Mlp,
    pub q1_target: Mlp,
    pub q2_target: Mlp,
    opt_actor: Adam,
    opt_critic: Adam,
    log_alpha: f64,
    alpha_m: f64,
    alpha_v: f64,
    alpha_t: i32,
    cfg: SacConfig,
}

impl SacNets {
    /// SAC with rsVAC's value critic V_ψ: the networks drawn from `init` in
    /// the order actor, Q₁, Q₂, V_ψ, Q₁', Q₂'.
    pub fn new(
        ds: usize,
        da: usize,
        squash: Squash,
        cfg: &SacConfig,
        init: &mut Stream,
        dev: &Device,
    ) -> Result<(SacNets, ValueCritic)> {
        let (sac, value) = SacNets::build(ds, da, squash, cfg, init, dev, true)?;
        Ok((sac, value.expect("built with its value critic")))
    }

    /// SAC alone (the plain agent): actor, Q₁, Q₂, Q₁', Q₂'.
    pub fn without_value(
        ds: usize,
        da: usize,
        squash: Squash,
        cfg: &SacConfig,
        init: &mut Stream,
        dev: &Device,
    ) -> Result<SacNets> {
        Ok(SacNets::build(ds, da, squash, cfg, init, dev, false)?.0)
    }

    fn build(
        ds: usize,
        da: usize,
        squash: Squash,
        cfg: &SacConfig,
        init: &mut Stream,
        dev: &Device,
        with_value: bool,
    ) -> Result<(SacNets, Option<ValueCritic>)> {
        let h = &cfg.hidden;
        let actor = Actor::new(
            (ds, da),
            squash,
            h,
            (cfg.log_std_min, cfg.log_std_max, cfg.log_std_bound),
            init,
            dev,
        )?;
        let q_dims: Vec<usize> = std::iter::once(ds + da)
            .chain(h.iter().copied())
            .chain([1])
            .collect();
        let q1 = Mlp::new("q1", &q_dims, init, dev)?;
        let q2 = Mlp::new("q2", &q_dims, init, dev)?;
        let value = match with_value {
            false => None,
            true => Some(ValueCritic::new(ds, h, cfg.lr, init, dev)?),
        };
        let q1_target = Mlp::new("q1_target", &q_dims, init, dev)?;
        let q2_target = Mlp::new("q2_target", &q_dims, init, dev)?;
        q1_target.copy_from(&q1)?;
        q2_target.copy_from(&q2)?;
        let sac = SacNets {
            opt_actor: Adam::for_nets(&[&actor.net], cfg.actor_lr.unwrap_or(cfg.lr)).named("actor"),
            opt_critic: Adam::for_nets(&[&q1, &q2], cfg.lr).named("critic"),
            actor,
            q1,
            q2,
            q1_target,
            q2_target,
            log_alpha: cfg.alpha.max(1e-12).ln(),
            alpha_m: 0.0,
            alpha_v: 0.0,
            alpha_t: 0,
            cfg: cfg.clone(),
        };
        Ok((sac, value))
    }

    pub fn alpha(&self) -> f64 {
        if self.cfg.alpha == 0.0 {
            0.0
        } else {
            self.log_alpha.exp()
        }
    }

    pub fn nets(&self) -> [&Mlp; 5] {
        [
            &self.actor.net,
            &self.q1,
            &self.q2,
            &self.q1_target,
            &self.q2_target,
        ]
    }

    /// min_j Q_j(s, a) (or their mean without `twin_min`), frozen: gradients
    /// reach `a` only.
    pub fn min_q_frozen(&self, sa: &Tensor) -> Result<Tensor> {
        self.twins(&self.q1.forward_frozen(sa)?, &self.q2.forward_frozen(sa)?)
    }

    /// The twin critics' values combined: min_j Q_j, or their mean.
    fn twins(&self, a: &Tensor, b: &Tensor) -> Result<Tensor> {
        if self.cfg.twin_min {
            a.minimum(b)
        } else {
            (a + b)? * 0.5
        }
    }

    /// One critic, actor (and α) update, then the Polyak step.
    /// `eps_next` and `eps_pi` are [n, gaussian_dim] standard normal noise.
    pub fn update(&mut self, b: &Batch, eps_next: &Tensor, eps_pi: &Tensor) -> Result<AcStats> {
        let alpha = self.alpha();
        let gamma = self.cfg.gamma;

        // Critic's target, Eq. 16; clipped to [−c, c] with `sac.target_clip`.
        let next = self.actor.sample(&b.next_obs, eps_next, true)?;
        let sa_next = cat(&[&b.next_obs, &next.action])?;
        let q_next = self.twins(
            &self.q1_target.forward_frozen(&sa_next)?,
            &self.q2_target.forward_frozen(&sa_next)?,
        )?;
        let v_next = (q_next - (next.log_pi * alpha)?)?;
        let not_done = (b.done.neg()? + 1.0)?;
        let mut y = (&b.reward + ((v_next * not_done)? * gamma)?)?.detach();
        let c = self.cfg.target_clip;
        if c > 0.0 {
            y = y.clamp(-c, c)?;
        }

        // Actor, Eq. 17, at the real start states: with `sac.actor_first`
        // before the critic's step, so that both steps read the networks as
        // they were before this update (the authors' order), else after it.
        let actor_step = |sac: &mut SacNets| -> Result<(Tensor, Tensor)> {
            let pi = sac.actor.sample(&b.obs, eps_pi, false)?;
            let q_pi = sac.min_q_frozen(&cat(&[&b.obs, &pi.action])?)?;
            let actor_loss = ((&pi.log_pi * alpha)? - &q_pi)?.mean_all()?;
            sac.opt_actor.backward_step(&actor_loss)?;
            Ok((pi.log_pi, actor_loss))
        };
        let first = match self.cfg.actor_first {
            true => Some(actor_step(self)?),
            false => None,
        };

        // Critic, Eq. 16.
        let sa = cat(&[&b.obs, &b.action])?;
        let q1 = self.q1.forward(&sa)?;
        let q2 = self.q2.forward(&sa)?;
        let critic_loss = ((&q1 - &y)?.sqr()?.mean_all()? + (&q2 - &y)?.sqr()?.mean_all()?)?;
        self.opt_critic.backward_step(&critic_loss)?;

        let (log_pi, actor_loss) = match first {
            Some(done) => done,
            None => actor_step(self)?,
        };
        let log_pi_mean = log_pi.mean_all()?.to_scalar::<f32>()? as f64;
        if self.cfg.alpha_auto {
            // J(α) = E[−α (log π + H̄)], gradient w.r.t. log α, Adam(lr) on log α.
            let g = -alpha * (log_pi_mean + self.cfg.target_entropy);
            self.alpha_t += 1;
            self.alpha_m = 0.9 * self.alpha_m + 0.1 * g;
            self.alpha_v = 0.999 * self.alpha_v + 0.001 * g * g;
            let mh = self.alpha_m / (1.0 - 0.9f64.powi(self.alpha_t));
            let vh = self.alpha_v / (1.0 - 0.999f64.powi(self.alpha_t));
            self.log_alpha -= self.cfg.lr * mh / (vh.sqrt() + 1e-8);
            let alpha = self.log_alpha.exp();
            if !alpha.is_finite() {
                let what = format!("entropy temperature α {}", describe(alpha));
                return Err(self.opt_actor.health().report(what));
            }
        }

        self.q1_target.polyak_from(&self.q1, self.cfg.tau)?;
        self.q2_target.polyak_from(&self.q2, self.cfg.tau)?;

        Ok(AcStats {
            critic_loss: critic_loss.to_scalar()?,
            actor_loss: actor_loss.to_scalar()?,
            alpha: alpha as f32,
            entropy: -log_pi_mean as f32,
            q_mean: q1.mean_all()?.to_scalar()?,
        })
    }
}

/// SAC as rsVAC's M-step (`rsvac-sac`): updates on D_model's minibatches,
/// r̂ in place of the reward.
impl ActorCritic for SacNets {
    fn noise_width(&self) -> usize {
        self.actor.gaussian_dim
    }

    fn rollout_action(&self, obs: &Tensor, eps: &Tensor) -> Result<Tensor> {
        Ok(self.actor.sample(obs, eps, true)?.action.detach())
    }

    fn batch_size(&self) -> usize {
        self.cfg.batch_size
    }

    fn gamma(&self) -> f64 {
        self.cfg.gamma
    }

    /// The noise of a' ~ π(·|s') for the target, then of the actor's sample.
    fn update(&mut self, b: &Batch, rng: &mut Stream) -> Result<AcStats> {
        let (n, g, dev) = (
            b.obs.dim(0)?,
            self.actor.gaussian_dim,
            b.obs.device().clone(),
        );
        let eps_next = Tensor::from_vec(rng.normals(n * g), (n, g), &dev)?;
        let eps_pi = Tensor::from_vec(rng.normals(n * g), (n, g), &dev)?;
        SacNets::update(self, b, &eps_next, &eps_pi)
    }

    fn value_target(&self, obs: &Tensor) -> Result<Tensor> {
        ValueCritic::target(obs, self)
    }

    fn act(&self, obs: &[f32]) -> Result<Vec<f32>> {
        self.actor.act(obs, None, &Device::Cpu)
    }

    fn explore(&self, obs: &[f32], rng: &mut Stream) -> Result<Vec<f32>> {
        self.actor.act(obs, Some(rng), &Device::Cpu)
    }

    fn random_action(&self, rng: &mut Stream) -> Vec<f32> {
        self.actor.random_action(rng)
    }

    fn nets(&self) -> Vec<&Mlp> {
        SacNets::nets(self).to_vec()
    }
}

/// SAC as a risk-neutral agent (§6.3's baseline): `schedule.updates_per_step`
/// updates per environment step on minibatches of `sac.batch_size` real
/// transitions from D_env (`env_buffer` of them), Eq. 16 and 17 with the
/// environment's reward in place of r̂.
pub struct Sac {
    sac: SacNets,
    run: OffPolicy,
    updates: u64,
}

impl Sac {
    pub fn new(cfg: &Config, ds: usize, da: usize) -> anyhow::Result<Sac> {
        let dev = Device::Cpu;
        let mut init = Stream::new(cfg.seed, StreamName::Init);
        let squash = super::common::action::squash(cfg);
        let sac = SacNets::without_value(ds, da, squash, &cfg.sac, &mut init, &dev)?;
        Ok(Sac {
            run: OffPolicy::new(cfg, ds, da, sac.cfg.batch_size),
            sac,
            updates: 0,
        })
    }
}

/// The optimisers and the temperature's Adam state (the networks are the
/// agent's `nets()`).
impl Stateful for SacNets {
    fn save(&self, w: &mut Writer<'_>) -> anyhow::Result<()> {
        w.part("opt_actor", &self.opt_actor)?;
        w.part("opt_critic", &self.opt_critic)?;
        w.f64("alpha", &[self.log_alpha, self.alpha_m, self.alpha_v]);
        w.count("alpha_t", self.alpha_t as u64);
        Ok(())
    }

    fn restore(&mut self, r: &Reader<'_>) -> anyhow::Result<()> {
        r.part("opt_actor", &mut self.opt_actor)?;
        r.part("opt_critic", &mut self.opt_critic)?;
        let a = r.f64("alpha", 3)?;
        (self.log_alpha, self.alpha_m, self.alpha_v) = (a[0], a[1], a[2]);
        self.alpha_t = i32::try_from(r.count("alpha_t")?)
            .map_err(|_| anyhow::anyhow!("snapshot: α's step count is out of range"))?;
        Ok(())
    }
}

impl Stateful for Sac {
    fn save(&self, w: &mut Writer<'_>) -> anyhow::Result<()> {
        w.part("sac", &self.sac)?;
        w.part("off_policy", &self.run)?;
        w.count("updates", self.updates);
        Ok(())
    }

    fn restore(&mut self, r: &Reader<'_>) -> anyhow::Result<()> {
        r.part("sac", &mut self.sac)?;
        r.part("off_policy", &mut self.run)?;
        self.updates = r.count("updates")?;
        Ok(())
    }
}

/// V_ψ's optimiser and its slow copy (V_ψ itself is among the agent's `nets()`).
impl Stateful for ValueCritic {
    fn save(&self, w: &mut Writer<'_>) -> anyhow::Result<()> {
        w.part("opt", &self.opt)?;
        if let Some((slow, _)) = &self.slow {
            slow.save_params(&mut w.scope("slow"))?;
        }
        Ok(())
    }

    fn restore(&mut self, r: &Reader<'_>) -> anyhow::Result<()> {
        r.part("opt", &mut self.opt)?;
        if let Some((slow, _)) = &self.slow {
            slow.restore_params(&r.scope("slow"))?;
        }
        Ok(())
    }
}

impl Agent for Sac {
    fn explore(&mut self, obs: &[f32], rng: &mut Stream) -> anyhow::Result<Vec<f32>> {
        Ok(ActorCritic::explore(&self.sac, obs, rng)?)
    }

    fn random_action(&self, rng: &mut Stream) -> Vec<f32> {
        ActorCritic::random_action(&self.sac, rng)
    }

    fn act(&self, obs: &[f32]) -> anyhow::Result<Vec<f32>> {
        Ok(ActorCritic::act(&self.sac, obs)?)
    }

    fn observe(&mut self, obs: &[f32], action: &[f32], reward: f32, next: &[f32], terminal: bool) {
        self.run.observe(obs, action, reward, next, terminal);
    }

    fn train_step(&mut self, step: u64, out: &mut Outbox<'_>) -> anyhow::Result<()> {
        let updates = &mut self.updates;
        let stats = self.run.train(&mut self.sac, |sac, b, rng| {
            *updates += 1;
            Ok(ActorCritic::update(sac, b, rng)?)
        })?;
        let mut m = pb::Metrics {
            step,
            update: self.updates,
            ..Default::default()
        };
        stats.fill(&mut m);
        out.emit(Event::Metrics(m))
    }

    /// The actor, the twin critics, their targets.
    fn nets(&self) -> Vec<&Mlp> {
        self.sac.nets().to_vec()
    }

    fn updates(&self) -> u64 {
        self.updates
    }
}

/// The separate value critic V_ψ of App. E.1.
pub struct ValueCritic {
    pub net: Mlp,
    opt: Adam,
    /// The Polyak-averaged copy that Eq. 15's tilt reads and its τ
    /// (`model.value_tau` < 1).
    slow: Option<(Mlp, f64)>,
}

impl ValueCritic {
    /// V_ψ: an MLP ds → `hidden` → 1 drawn from `init`, Adam(`lr`); the tilt
    /// reads it itself until [`ValueCritic::paced`] gives it a slow copy.
    pub fn new(
        ds: usize,
        hidden: &[usize],
        lr: f64,
        init: &mut Stream,
        dev: &Device,
    ) -> Result<ValueCritic> {
        let dims: Vec<usize> = std::iter::once(ds)
            .chain(hidden.iter().copied())
            .chain([1])
            .collect();
        let net = Mlp::new("value", &dims, init, dev)?;
        Ok(ValueCritic {
            opt: Adam::for_nets(&[&net], lr).named("value"),
            slow: None,
            net,
        })
    }

    /// With `tau` < 1 (`model.value_tau`), the slow copy of V_ψ that the tilt
    /// reads instead, starting at V_ψ as it is now (no draw).
    pub fn paced(mut self, tau: f64) -> Result<ValueCritic> {
        if tau < 1.0 {
            self.slow = Some((self.net.copied("value_slow")?, tau));
        }
        Ok(self)
    }

    /// The regression target of V_ψ at real states `obs`:
    /// min_j Q_j(s, f_θ(0; s)), from the critics and actor as they are now.
    pub fn target(obs: &Tensor, sac: &SacNets) -> Result<Tensor> {
        let mean_a = sac.actor.mean_action(obs)?;
        Ok(sac.min_q_frozen(&cat(&[obs, &mean_a])?)?.detach())
    }

    /// One step of V_ψ(s) towards `target` (from [`ValueCritic::target`]),
    /// then the slow copy's Polyak step (`model.value_tau` < 1).
    pub fn fit(&mut self, obs: &Tensor, target: &Tensor) -> Result<f32> {
        let loss = (self.net.forward(obs)? - target)?.sqr()?.mean_all()?;
        self.opt.backward_step(&loss)?;
        if let Some((slow, tau)) = &self.slow {
            slow.polyak_from(&self.net, *tau)?;
        }
        loss.to_scalar()
    }

    /// The value Eq. 15's tilt reads: V_ψ, or its slow copy with `model.value_tau` < 1.
    pub fn tilt_net(&self) -> &Mlp {
        self.slow.as_ref().map_or(&self.net, |(slow, _)| slow)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::env::stochastic2d::HeadingDensity;
    use crate::rng::StreamName;

    /// With `model.value_tau` < 1 the tilt reads a copy that starts at V_ψ and then
    /// follows it by θ' ← τθ + (1 − τ)θ' per step; with 1 it reads V_ψ itself.
    #[test]
    fn the_tilt_reads_v_psi_or_its_polyak_copy() {
        let dev = Device::Cpu;
        let obs = Tensor::from_vec(vec![0.5f32, -1.0, 2.0, 0.25], (2, 2), &dev).unwrap();
        let target = Tensor::from_vec(vec![3.0f32, -2.0], (2, 1), &dev).unwrap();
        let params = |m: &Mlp| -> Vec<f32> {
            m.vars()
                .iter()
                .flat_map(|v| v.flatten_all().unwrap().to_vec1::<f32>().unwrap())
                .collect()
        };
        for tau in [1.0, 0.25] {
            let cfg = SacConfig {
                hidden: vec![8],
                ..Default::default()
            };
            let mut init = Stream::new(5, StreamName::Init);
            let heading = Squash::Heading(HeadingDensity::Wrapped);
            let (_, value) = SacNets::new(2, 2, heading, &cfg, &mut init, &dev).unwrap();
            let mut value = value.paced(tau).unwrap();
            assert_eq!(params(value.tilt_net()), params(&value.net));
            let before = params(&value.net);
            value.fit(&obs, &target).unwrap();
            let (now, tilt) = (params(&value.net), params(value.tilt_net()));
            assert_ne!(now, before, "V_ψ stepped");
            if tau == 1.0 {
                assert_eq!(tilt, now);
            } else {
                for ((t, b), n) in tilt.iter().zip(&before).zip(&now) {
                    let want = 0.25 * n + 0.75 * b;
                    assert!(
                        (t - want).abs() <= 1e-6 * want.abs().max(1.0),
                        "{t} vs {want}"
                    );
                }
                assert_ne!(tilt, now);
            }
        }
    }

    /// `sac.actor_lr` sets the actor's step size alone; absent, every
    /// network steps at `sac.lr`.
    #[test]
    fn the_actor_may_step_slower_than_the_critics() {
        let dev = Device::Cpu;
        for (actor_lr, want) in [(None, 3e-4), (Some(1e-4), 1e-4)] {
            let cfg = SacConfig {
                hidden: vec![8],
                actor_lr,
                ..Default::default()
            };
            let mut init = Stream::new(5, StreamName::Init);
            let heading = Squash::Heading(HeadingDensity::Wrapped);
            let (nets, value) = SacNets::new(2, 2, heading, &cfg, &mut init, &dev).unwrap();
            assert_eq!(nets.opt_actor.lr(), want);
            assert_eq!(nets.opt_critic.lr(), 3e-4);
            assert_eq!(value.opt.lr(), 3e-4);
        }
    }

    /// `target_clip` holds the critic's target in [−c, c]: critics fitted to
    /// a reward of ±1000 with γ = 0 settle near ±c with it and far outside
    /// without. `actor_first` steps the actor on the critic as it was before
    /// the update: the critic's step is the same bits in either order, the
    /// actor's is not, and its loss is the one the old critic gives.
    #[test]
    fn the_target_clip_and_the_actor_first_order() {
        let dev = Device::Cpu;
        let mut s = Stream::new(9, StreamName::Model);
        let n = 32;
        let obs = Tensor::from_vec(s.normals(n * 2), (n, 2), &dev).unwrap();
        let action = Tensor::from_vec(s.normals(n * 2), (n, 2), &dev).unwrap();
        let batch = |r: f32| Batch {
            obs: obs.clone(),
            action: action.clone(),
            reward: Tensor::full(r, (n, 1), &dev).unwrap(),
            next_obs: obs.clone(),
            done: Tensor::zeros((n, 1), candle_core::DType::F32, &dev).unwrap(),
        };
        let eps = Tensor::from_vec(s.normals(n), (n, 1), &dev).unwrap();
        let build = |target_clip: f64, actor_first: bool| {
            let cfg = SacConfig {
                hidden: vec![16],
                gamma: 0.0,
                lr: 1e-2,
                target_clip,
                actor_first,
                ..Default::default()
            };
            let mut init = Stream::new(5, StreamName::Init);
            SacNets::new(
                2,
                2,
                Squash::Heading(HeadingDensity::Wrapped),
                &cfg,
                &mut init,
                &dev,
            )
            .unwrap()
            .0
        };
        let sa = cat(&[&obs, &action]).unwrap();
        for (clip, r) in [(0.0, 1000.0), (100.0, 1000.0), (100.0, -1000.0)] {
            let mut sac = build(clip, false);
            for _ in 0..1500 {
                sac.update(&batch(r), &eps, &eps).unwrap();
            }
            let q = sac.q1.forward(&sa).unwrap().mean_all().unwrap();
            let q = q.to_scalar::<f32>().unwrap();
            match clip {
                0.0 => assert!(q > 300.0, "unclipped: {q}"),
                _ => assert!((q - 100.0 * r.signum()).abs() < 10.0, "clipped: {q}"),
            }
        }
        let b = batch(1000.0);
        let params = |m: &Mlp| -> Vec<f32> {
            m.vars()
                .iter()
                .flat_map(|v| v.flatten_all().unwrap().to_vec1::<f32>().unwrap())
                .collect()
        };
        let (mut critic_first, mut actor_first) = (build(0.0, false), build(0.0, true));
        let old = build(0.0, false);
        let pi = old.actor.sample(&obs, &eps, false).unwrap();
        let q_pi = old
            .min_q_frozen(&cat(&[&obs, &pi.action]).unwrap())
            .unwrap();
        let alpha = old.alpha();
        let want = ((&pi.log_pi * alpha).unwrap() - &q_pi)
            .unwrap()
            .mean_all()
            .unwrap();
        let want = want.to_scalar::<f32>().unwrap();
        let a = critic_first.update(&b, &eps, &eps).unwrap();
        let f = actor_first.update(&b, &eps, &eps).unwrap();
        assert_eq!(params(&critic_first.q1), params(&actor_first.q1));
        assert_eq!(a.critic_loss, f.critic_loss);
        assert_ne!(
            params(&critic_first.actor.net),
            params(&actor_first.actor.net)
        );
        assert_eq!(
            f.actor_loss, want,
            "the actor read the critic before its step"
        );
        assert_ne!(a.actor_loss, want);
    }

    /// `twin_min` picks between the twins' minimum and their mean, row by row.
    #[test]
    fn twin_critics_combine_by_minimum_or_mean() {
        let dev = Device::Cpu;
        for twin_min in [true, false] {
            let cfg = SacConfig {
                hidden: vec![8],
                twin_min,
                ..Default::default()
            };
            let mut init = Stream::new(5, StreamName::Init);
            let (sac, _) = SacNets::new(
                2,
                2,
                Squash::Heading(HeadingDensity::Wrapped),
                &cfg,
                &mut init,
                &dev,
            )
            .unwrap();
            let mut s = Stream::new(5, StreamName::Model);
            let sa = Tensor::from_vec(s.normals(16 * 4), (16, 4), &dev).unwrap();
            let rows = |t: Tensor| t.flatten_all().unwrap().to_vec1::<f32>().unwrap();
            let q1 = rows(sac.q1.forward(&sa).unwrap());
            let q2 = rows(sac.q2.forward(&sa).unwrap());
            let got = rows(sac.min_q_frozen(&sa).unwrap());
            assert!(q1.iter().zip(&q2).any(|(a, b)| a != b), "twins differ");
            for ((a, b), g) in q1.iter().zip(&q2).zip(&got) {
                let want = if twin_min { a.min(*b) } else { (a + b) * 0.5 };
                assert_eq!(*g, want, "twin_min={twin_min}");
            }
        }
    }
}
