//! rsVAC on SAC or TD3 (§4, Algorithm 1, App. F): the E-step's prior and
//! variational models, rollouts under q_φ with the augmented reward of Eq. 11,
//! and an actor-critic with the value critic V_ψ on them. The run loop
//! (`crate::trainer`) calls [`Rsvac::train_step`] once per environment step
//! after the warm-up.
//!
//! Per training step ([`Rsvac::train_step`]):
//! 1. Every random input of the step is drawn on this thread in a fixed order
//!    ([`Rsvac::draw`]).
//! 2. Rollouts: `schedule.rollouts` one-step branched rollouts from real
//!    start states under q_φ into D_model, with r̂ of Eq. 11 (`rollouts.rs`).
//!    Then the M-step: `schedule.updates_per_step` actor-critic updates on
//!    D_model (Eq. 16, 17) and V_ψ's target ([`m_side`]).
//! 3. Beside them the E-step: one step of the priors (Eq. 12) and one of the
//!    variational models (Eq. 14, 15) on a minibatch of D_env ([`e_step_of`]).
//! 4. Optionally one dual step on β (Eq. 27/30); then V_ψ's step and the
//!    step's metrics.
//!
//! Which core runs which of these, and why the result is the same bits on
//! one core or two, is `schedule.rs`'s business; the functions here only say
//! where one side waits for the other ([`Handoff`]). The step's pictures for
//! the recording (the variational dynamics field, the reward field) are in
//! `fields.rs`.

pub mod config;
mod fields;
mod rollouts;
mod schedule;

use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use anyhow::Context as _;
use candle_core::{Device, Tensor};

use super::common::{AcStats, ActorCritic, Agent, Batch, Buffer, PhaseTimes};
use super::sac::{SacNets, ValueCritic};
use super::td3::Td3Nets;
use crate::beta::{Beta, DualBeta};
use crate::config::{AgentKind, Config};
use crate::env::Env;
use crate::event::Event;
use crate::exact2d;
use crate::model::ResampledProposal;
use crate::model::{KnownReward, ModelStats, Models, Resampling, ValueOracle, ValueTarget};
use crate::nn::Mlp;
use crate::pb;
use crate::rng::{Stream, StreamName};
use crate::sink::Outbox;
use crate::state::{Reader, Stateful, Writer};
pub use config::{DiagnosticsConfig, DualBetaConfig, ExactGrid};
pub use fields::{RewardRows, bin_reward_field};
use rollouts::{Relabel, RewardRule, Rollout, RolloutInputs};
use schedule::{Handoff, MainTimes, Schedule, lock_value};
pub use schedule::{StepTimes, breakdown};

pub struct Rsvac {
    cfg: Config,
    beta: Beta,
    dual: Option<DualBeta>,
    dev: Device,
    /// The environment's functions of states (termination, clip box, known
    /// reward, field grid); never stepped.
    probe: Box<dyn Env>,
    models: Models,
    /// The M-step's actor-critic: SAC or TD3.
    ac: Box<dyn ActorCritic>,
    /// Shared with the second core, which steps it ([`Schedule::value_step`])
    /// and reads it (the E-step); the worker runs those in order.
    value: Arc<Mutex<ValueCritic>>,
    /// The same network (its parameters are shared), for checkpoints.
    value_net: Mlp,
    d_env: Buffer,
    d_model: Buffer,
    rng_model: Stream,
    rng_actor: Stream,
    rng_buffer: Stream,
    /// The exact optimum for this run's β (`model.next_state.draw = exact`,
    /// `diagnostics.exact_value`), and the exact E-step's own stream.
    exact: Option<Arc<exact2d::Solution>>,
    /// Its V*, which the tilt reads in place of V_ψ (`diagnostics.exact_value`).
    exact_value: Option<Arc<dyn ValueOracle>>,
    rng_exact: Option<Stream>,
    /// The resampled E-step's stream (`model.next_state.draw = resampled`).
    rng_resampled: Option<Stream>,
    ds: usize,
    da: usize,
    updates: u64,
    schedule: Schedule,
    times: StepTimes,
}

/// Every random input of one training step, drawn before the fork.
#[derive(Default)]
struct Draws {
    rollouts: Option<Rollouts>,
    e_step: Option<EInputs>,
}

/// The rollouts' inputs: branched rollouts where the dynamics are learned,
/// real transitions to relabel where they are not (`model.next_state.draw = real`).
enum Rollouts {
    Branched(RolloutInputs),
    Real(Relabel),
}

/// The E-step's minibatch of D_env and its noise: for the variational
/// dynamics' reparameterised draws (K per row with `model.tilt`) and the
/// variational reward's.
struct EInputs {
    batch: Batch,
    eps_d: Tensor,
    eps_r: Tensor,
}

/// What both sides of a step read: the models as the last step left them,
/// V_ψ, the environment's functions of states, this step's β.
struct Shared<'a> {
    models: &'a Models,
    value: &'a Mutex<ValueCritic>,
    probe: &'a dyn Env,
    beta: f64,
    gamma: f64,
    /// The environment's reward in Eq. 15's score-function tilt (`diagnostics.known_reward`).
    known: bool,
    exact_value: Option<&'a Arc<dyn ValueOracle>>,
}

/// What the M-step's side changes: the actor-critic, D_model, the streams
/// of its minibatches and of its action noise.
struct MStep<'a> {
    ac: &'a mut dyn ActorCritic,
    d_model: &'a mut Buffer,
    rng_actor: &'a mut Stream,
    rng_buffer: &'a mut Stream,
    updates: u32,
    dev: &'a Device,
}

/// What the main thread's side of a training step produces.
struct MainSide {
    rollout: Option<pb::RolloutBatch>,
    stats: AcStats,
    /// The last batch's start states, where V_ψ is fitted, and its target
    /// there (none with `model.next_state.draw = real`).
    obs: Tensor,
    v_target: Option<Tensor>,
    times: MainTimes,
}

impl Rsvac {
    /// Builds every network from the `init` stream: the models, then SAC and V_ψ.
    pub fn new(cfg: &Config, probe: Box<dyn Env>) -> anyhow::Result<Rsvac> {
        let seed = cfg.seed;
        let dev = Device::Cpu;
        let (ds, da) = (probe.obs_dim(), probe.action_dim());
        let squash = super::common::action::squash(cfg);
        let mut init = Stream::new(seed, StreamName::Init);
        let models = Models::new(ds, da, &cfg.model, &mut init, &dev)?
            .with_closed_form_q_r(cfg.diagnostics.closed_form_q_r);
        let (ac, value): (Box<dyn ActorCritic>, ValueCritic) = match cfg.agent {
            AgentKind::RsvacTd3 => {
                let td3 = Td3Nets::new(ds, da, squash, &cfg.td3, &mut init, &dev)?
                    .parallel_critics(cfg.schedule.parallel);
                let t = &cfg.td3;
                let value = ValueCritic::new(ds, &t.hidden, t.lr, &mut init, &dev)?;
                (Box::new(td3), value)
            }
            _ => {
                let (sac, value) = SacNets::new(ds, da, squash, &cfg.sac, &mut init, &dev)?;
                (Box::new(sac), value)
            }
        };
        let value = value.paced(cfg.model.value_tau)?;
        let beta = cfg.beta()?;
        let dual = cfg
            .dual_beta
            .enabled
            .then(|| DualBeta::new(beta, cfg.dual_beta.epsilon, cfg.dual_beta.lr));
        let exact = match cfg.model.next_state.exact().is_some() || cfg.diagnostics.exact_value {
            false => None,
            true => {
                let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
                let sol = exact2d::solve(
                    &cfg.env.stochastic2d,
                    ac.gamma(),
                    beta.get(),
                    exact2d::Resolution {
                        nodes: cfg.diagnostics.exact_grid.nodes,
                        headings: cfg.diagnostics.exact_grid.headings,
                        quadrature: cfg.diagnostics.exact_grid.quadrature,
                    },
                    1e-4,
                    2000,
                    threads,
                )
                .context("solving the exact optimum (model.next_state.draw = exact, diagnostics.exact_value)")?;
                Some(Arc::new(sol))
            }
        };
        let exact_value = exact
            .clone()
            .filter(|_| cfg.diagnostics.exact_value)
            .map(|sol| sol as Arc<dyn ValueOracle>);
        let rng_exact = (cfg.model.next_state.exact().is_some())
            .then(|| Stream::new(seed, StreamName::ExactEStep));
        let rng_resampled = (cfg.model.next_state.resampled().is_some())
            .then(|| Stream::new(seed, StreamName::ResampledEStep));
        Ok(Rsvac {
            beta,
            dual,
            probe,
            models,
            ac,
            value_net: value.net.clone(),
            value: Arc::new(Mutex::new(value)),
            d_env: Buffer::new(cfg.env_buffer, ds, da),
            d_model: Buffer::new(cfg.model.model_buffer, ds, da),
            rng_model: Stream::new(seed, StreamName::Model),
            rng_actor: Stream::new(seed, StreamName::Actor),
            rng_buffer: Stream::new(seed, StreamName::Buffer),
            exact,
            exact_value,
            rng_exact,
            rng_resampled,
            ds,
            da,
            updates: 0,
            schedule: Schedule::new(cfg.schedule.parallel),
            times: StepTimes::default(),
            dev,
            cfg: cfg.clone(),
        })
    }

    /// β now: the dual step's value under `dual_beta`, else the config's.
    pub fn current_beta(&self) -> Beta {
        self.dual.as_ref().map(|d| d.beta()).unwrap_or(self.beta)
    }

    /// One training step of Algorithm 1; emits its metrics (and the rollout
    /// batch). The rollouts and the M-step run beside the E-step on the
    /// schedule's cores ([`Schedule::fork`]); the result is the same bits on
    /// one core or two.
    pub fn train_step(&mut self, step: u64, out: &mut Outbox<'_>) -> anyhow::Result<()> {
        let t_start = Instant::now();
        let s = &self.cfg.schedule;
        let since = step - s.start_steps;
        let model_turn = since.is_multiple_of(s.model_every);
        let keep_rollout = (since / s.model_every).is_multiple_of(self.cfg.recording.rollout_every);

        // 1. Every random input of the step, in a fixed order.
        let draws = self.draw(model_turn)?;
        if self.rng_resampled.is_some() && draws.rollouts.is_some() {
            // The resampled rollouts read V_ψ: its last step must be done.
            self.schedule.finish_pending(out, &mut self.times)?;
        }

        // 2.–3. The rollouts and the M-step beside the E-step.
        let t_fork = Instant::now();
        let (e_out, main) = self.both_sides(step, model_turn, draws)?;
        let t_joined = Instant::now();
        // The last step's V_ψ step ran before this E-step: its metrics and
        // what followed them can go now.
        self.schedule.finish_pending(out, &mut self.times)?;

        // 4. The dual step on β (Eq. 27/30), V_ψ's step, the metrics.
        let mut m = pb::Metrics {
            step,
            ..Default::default()
        };
        if let Some((e, _)) = &e_out {
            if let Some(d) = self.dual.as_mut() {
                d.step((e.kl_dynamics + e.kl_reward) as f64);
            }
            e.fill(&mut m);
        }
        if let Some(rollout) = main.rollout {
            rollouts::fill(&rollout, &mut m);
            if keep_rollout {
                out.emit(Event::Rollout(rollout))?;
            }
        }
        if let Some(target) = main.v_target {
            let loss = self
                .schedule
                .value_step(&self.value, main.obs, target, &mut self.times)?;
            m.value_loss = loss.unwrap_or_default();
        }
        self.updates += self.cfg.schedule.updates_per_step as u64;
        let e_time = e_out.map(|(_, took)| took);
        let (fork, after) = (t_joined - t_fork, t_joined.elapsed());
        self.times
            .add(main.times, e_time, fork, after, t_start.elapsed());

        m.update = self.updates;
        main.stats.fill(&mut m);
        m.beta = self.current_beta().get() as f32;
        // Held back until V_ψ's step fills in `value_loss`.
        if self.schedule.holds() {
            out.hold();
        }
        out.emit(Event::Metrics(m))?;
        Ok(())
    }

    /// Steps 2–3 of a training step: the rollouts and the M-step on this
    /// thread beside the E-step ([`Schedule::fork`]), both on the models as
    /// the last step left them; the E-step's statistics and time (none off
    /// the model's turn) and the main side's results.
    fn both_sides(
        &mut self,
        step: u64,
        model_turn: bool,
        draws: Draws,
    ) -> anyhow::Result<(Option<(ModelStats, Duration)>, MainSide)> {
        let Draws { rollouts, e_step } = draws;
        self.schedule.start(&mut *self.ac)?;
        let beta = self.current_beta().get();
        let rule = self.reward_rule();
        // The E-step's p_θ step waits for rollouts that read p_θ.
        let rollouts_read_prior = rule.dynamics || self.rng_resampled.is_some();
        let mixture = self.cfg.model.next_state.resampled().map(|(_, p)| p)
            == Some(ResampledProposal::Mixture);
        let exact = self
            .exact
            .as_deref()
            .filter(|_| self.cfg.model.next_state.exact().is_some());
        let both = Shared {
            models: &self.models,
            value: &self.value,
            probe: &*self.probe,
            beta,
            gamma: self.ac.gamma(),
            known: self.cfg.diagnostics.known_reward,
            exact_value: self.exact_value.as_ref(),
        };
        let rollout = Rollout {
            step,
            models: &self.models,
            beta,
            rule,
            probe: &*self.probe,
            exact,
            dims: (self.ds, self.da),
            mixture,
        };
        let m_step = MStep {
            ac: &mut *self.ac,
            d_model: &mut self.d_model,
            rng_actor: &mut self.rng_actor,
            rng_buffer: &mut self.rng_buffer,
            updates: self.cfg.schedule.updates_per_step,
            dev: &self.dev,
        };
        let (e_out, m_out) = self.schedule.fork(
            model_turn,
            |h| e_step.map(|e| timed(|| e_step_of(&both, e, rollouts_read_prior, h))),
            |h| m_side(&both, &rollout, m_step, rollouts, h),
        );
        let main = m_out?;
        Ok((e_out.transpose()?, main))
    }

    /// Where the rollouts' reward comes from and which terms of Eq. 11 it keeps.
    fn reward_rule(&self) -> RewardRule {
        let (log_ratio, known) = (self.cfg.model.log_ratio, self.cfg.diagnostics.known_reward);
        RewardRule {
            known,
            dynamics: log_ratio.dynamics(),
            reward: log_ratio.dynamics() && log_ratio.reward() && !known,
            estimate: self.cfg.model.log_ratio_estimate,
        }
    }

    /// The step's random inputs, in a fixed order: the rollouts' (their D_env
    /// rows and noise), then the E-step's minibatch and its noise. None off
    /// the model's turn (`schedule.model_every`).
    fn draw(&mut self, model_turn: bool) -> anyhow::Result<Draws> {
        if !model_turn {
            return Ok(Draws::default());
        }
        let real = !self.models.learns_dynamics();
        let rollouts = match real {
            false => Rollouts::Branched(self.rollout_inputs()?),
            true => Rollouts::Real(self.relabel_inputs()?),
        };
        let nb = self.cfg.model.batch_size;
        let batch = self
            .d_env
            .sample(&mut self.rng_buffer, nb)
            .batch(self.ds, self.da, &self.dev)?;
        let k = self.cfg.model.tilt.samples();
        // No dynamics model to step: no noise for it.
        let eps_d = normals(
            &mut self.rng_model,
            if real { 0 } else { nb * k },
            self.ds,
            &self.dev,
        )?;
        let eps_r = normals(&mut self.rng_model, nb, 1, &self.dev)?;
        Ok(Draws {
            rollouts: Some(rollouts),
            e_step: Some(EInputs {
                batch,
                eps_d,
                eps_r,
            }),
        })
    }

    /// The draws of `model.next_state.draw = real`'s rollouts: real transitions
    /// from D_env and their reward noise.
    fn relabel_inputs(&mut self) -> anyhow::Result<Relabel> {
        let n = self.cfg.schedule.rollouts;
        let rows = self.d_env.sample(&mut self.rng_buffer, n);
        let eps_r = normals(&mut self.rng_model, n, 1, &self.dev)?;
        Ok(Relabel { rows, eps_r })
    }

    /// The branched rollouts' draws: start states from D_env and their noise.
    fn rollout_inputs(&mut self) -> anyhow::Result<RolloutInputs> {
        let n = self.cfg.schedule.rollouts;
        let (ds, dev) = (self.ds, &self.dev);
        let starts = self.d_env.sample(&mut self.rng_buffer, n).obs;
        let obs = Tensor::from_slice(&starts, (n, ds), dev)?;
        let eps_a = normals(&mut self.rng_actor, n, self.ac.noise_width(), dev)?;
        let eps_d = normals(&mut self.rng_model, n, ds, dev)?;
        let eps_r = normals(&mut self.rng_model, n, 1, dev)?;
        let k = self.cfg.model.next_state.exact().unwrap_or(0);
        let exact = self.rng_exact.as_mut().map(|rng| {
            let moves = (0..n * k * 2).map(|_| rng.normal_f64()).collect();
            let picks = (0..n).map(|_| rng.uniform_f64(0.0, 1.0)).collect();
            (moves, picks)
        });
        let k = self.cfg.model.next_state.resampled().map_or(0, |(k, _)| k);
        let resampled = match self.rng_resampled.as_mut() {
            Some(rng) => {
                let eps = normals(rng, n * k, ds, dev)?;
                let picks = (0..n).map(|_| rng.uniform_f64(0.0, 1.0)).collect();
                Some(Resampling { eps, picks })
            }
            None => None,
        };
        Ok(RolloutInputs {
            starts,
            obs,
            eps_a,
            eps_d,
            eps_r,
            exact,
            resampled,
        })
    }
}

impl Shared<'_> {
    /// Eq. 15's target with V_ψ `v` (or V* with `diagnostics.exact_value`),
    /// handed to `f`.
    fn with_target<R>(&self, v: &ValueCritic, f: impl FnOnce(&ValueTarget<'_>) -> R) -> R {
        let ends = |s: &[f32], s2: &[f32]| self.probe.ends(s, s2);
        let env_reward = |s: &[f32], s2: &[f32]| self.probe.known_reward(s, s2);
        f(&ValueTarget {
            value: v.tilt_net(),
            gamma: self.gamma,
            ends: &ends,
            clip: self.probe.model_clip(),
            known_reward: self.known.then_some(&env_reward as &KnownReward<'_>),
            exact_value: self.exact_value,
        })
    }
}

/// The E-step (§4.1) on one minibatch of D_env: one step of the priors p_θ
/// (Eq. 12), then one of the variational models q_φ: the reward's (Eq. 14)
/// and the dynamics' toward p_θ tilted by V_ψ (Eq. 15).
fn e_step_of(
    s: &Shared<'_>,
    e: EInputs,
    rollouts_read_prior: bool,
    h: &Handoff<'_>,
) -> candle_core::Result<ModelStats> {
    let EInputs {
        batch,
        eps_d,
        eps_r,
    } = e;
    if rollouts_read_prior {
        // The rollouts' log-ratio (or candidate moves) read p_θ too.
        h.await_rollouts();
    }
    let (prior_dynamics_nll, prior_reward_nll) = s.models.prior_step(&batch)?;
    h.serve_m_step();
    // The rollouts read q_φ, which this step changes.
    h.await_rollouts();
    // The last step's V_ψ step ran before this, on the same thread.
    let value = lock_value(s.value)?;
    let [loss_d, loss_r, kl_d, kl_r] = s.with_target(&value, |target| {
        s.models
            .variational_step(&batch, s.beta, target, &eps_d, &eps_r)
    })?;
    let (trust_eta, trust_kl) = s.models.trust_dual()?.unwrap_or_default();
    Ok(ModelStats {
        prior_dynamics_nll,
        prior_reward_nll,
        variational_dynamics_loss: loss_d,
        variational_reward_loss: loss_r,
        kl_dynamics: kl_d,
        kl_reward: kl_r,
        trust_kl: trust_kl as f32,
        trust_eta: trust_eta as f32,
    })
}

/// The main side of a step: the rollouts into D_model (Eq. 11), then
/// `schedule.updates_per_step` actor-critic updates on D_model (Eq. 16, 17),
/// then V_ψ's target at the last minibatch's start states.
fn m_side(
    s: &Shared<'_>,
    c: &Rollout<'_>,
    m: MStep<'_>,
    rollouts: Option<Rollouts>,
    h: &Handoff<'_>,
) -> anyhow::Result<MainSide> {
    let MStep {
        ac,
        d_model,
        rng_actor,
        rng_buffer,
        updates,
        dev,
    } = m;
    let t0 = Instant::now();
    let rollout = match rollouts {
        Some(Rollouts::Real(l)) => Some(rollouts::relabel(c, l, d_model, dev)?),
        // The resampled draw reads V_ψ (not stepped here: its next step comes after).
        Some(Rollouts::Branched(r)) if r.resampled.is_some() => {
            let value = lock_value(s.value)?;
            Some(s.with_target(&value, |tilt| {
                rollouts::branched(c, r, &*ac, Some(tilt), d_model)
            })?)
        }
        Some(Rollouts::Branched(r)) => Some(rollouts::branched(c, r, &*ac, None, d_model)?),
        None => None,
    };
    h.rollouts_done();
    let t1 = Instant::now();
    let mut stats = AcStats::default();
    let mut last_obs = None;
    for _ in 0..updates {
        let batch = model_batch(ac.batch_size(), d_model, rng_buffer, c.dims, dev)?;
        stats = ac.update(&batch, rng_actor)?;
        last_obs = Some(batch.obs);
    }
    // V_ψ is fitted at the start states of the last batch.
    let obs = last_obs.context("schedule.updates_per_step = 0 (validated to be at least 1)")?;
    let t2 = Instant::now();
    // Only Eq. 15 reads V_ψ: without dynamics to learn it is not fitted.
    let v_target = match s.models.learns_dynamics() {
        true => Some(ac.value_target(&obs)?),
        false => None,
    };
    Ok(MainSide {
        rollout,
        stats,
        obs,
        v_target,
        times: MainTimes {
            rollouts: t1 - t0,
            critic_actor: t2 - t1,
            value_target: t2.elapsed(),
        },
    })
}

/// `f`'s result and how long it took.
fn timed<R>(f: impl FnOnce() -> candle_core::Result<R>) -> candle_core::Result<(R, Duration)> {
    let t0 = Instant::now();
    f().map(|r| (r, t0.elapsed()))
}

/// Everything but the networks and D_env: the optimisers (the models', the
/// actor-critic's, V_ψ's with its slow copy), D_model, the streams, the
/// update count, dual β. Taken between steps, after `finish_pending`.
impl Stateful for Rsvac {
    fn save(&self, w: &mut Writer<'_>) -> anyhow::Result<()> {
        if self.schedule.holds() {
            anyhow::bail!("a snapshot while V_ψ's step is still running");
        }
        w.part("models", &self.models)?;
        w.part("ac", &*self.ac)?;
        w.part("value", &*lock_value(&self.value)?)?;
        w.part("d_model", &self.d_model)?;
        self.d_env.save_place(&mut w.scope("d_env"));
        w.part("rng_model", &self.rng_model)?;
        w.part("rng_actor", &self.rng_actor)?;
        w.part("rng_buffer", &self.rng_buffer)?;
        if let Some(s) = &self.rng_exact {
            w.part("rng_exact", s)?;
        }
        if let Some(s) = &self.rng_resampled {
            w.part("rng_resampled", s)?;
        }
        if let Some(d) = &self.dual {
            w.part("dual_beta", d)?;
        }
        w.count("updates", self.updates);
        Ok(())
    }

    fn restore(&mut self, r: &Reader<'_>) -> anyhow::Result<()> {
        r.part("models", &mut self.models)?;
        r.part("ac", &mut *self.ac)?;
        r.part("value", &mut *lock_value(&self.value)?)?;
        r.part("d_model", &mut self.d_model)?;
        self.d_env.check_place(&r.scope("d_env"))?;
        r.part("rng_model", &mut self.rng_model)?;
        r.part("rng_actor", &mut self.rng_actor)?;
        r.part("rng_buffer", &mut self.rng_buffer)?;
        if let Some(s) = &mut self.rng_exact {
            r.part("rng_exact", s)?;
        }
        if let Some(s) = &mut self.rng_resampled {
            r.part("rng_resampled", s)?;
        }
        if let Some(d) = &mut self.dual {
            r.part("dual_beta", d)?;
        }
        self.updates = r.count("updates")?;
        Ok(())
    }
}

impl Agent for Rsvac {
    fn explore(&mut self, obs: &[f32], rng: &mut Stream) -> anyhow::Result<Vec<f32>> {
        Ok(self.ac.explore(obs, rng)?)
    }

    fn random_action(&self, rng: &mut Stream) -> Vec<f32> {
        self.ac.random_action(rng)
    }

    fn act(&self, obs: &[f32]) -> anyhow::Result<Vec<f32>> {
        Ok(self.ac.act(obs)?)
    }

    fn observe(&mut self, obs: &[f32], action: &[f32], reward: f32, next: &[f32], terminal: bool) {
        self.d_env.push(obs, action, reward, next, terminal);
    }

    fn train_step(&mut self, step: u64, out: &mut Outbox<'_>) -> anyhow::Result<()> {
        Rsvac::train_step(self, step, out)
    }

    fn finish_pending(&mut self, out: &mut Outbox<'_>) -> anyhow::Result<()> {
        self.schedule.finish_pending(out, &mut self.times)
    }

    /// The models, SAC's networks, V_ψ.
    fn nets(&self) -> Vec<&Mlp> {
        let mut v: Vec<&Mlp> = self.models.nets().into_iter().collect();
        v.extend(self.ac.nets());
        v.push(&self.value_net);
        v
    }

    fn updates(&self) -> u64 {
        self.updates
    }

    fn field(&self, step: u64) -> anyhow::Result<Option<pb::DynamicsField>> {
        let grid = self.cfg.recording.field_grid;
        fields::dynamics_field(&self.models, &*self.probe, grid, &self.dev, step)
    }

    fn reward_field(
        &self,
        step: u64,
        visited: &crate::env::Visited,
        bins: usize,
    ) -> anyhow::Result<Option<pb::RewardField>> {
        let beta = self.current_beta().get();
        fields::reward_field(
            &self.models,
            &*self.probe,
            beta,
            &self.dev,
            step,
            visited,
            bins,
        )
    }

    fn times(&self) -> Option<PhaseTimes> {
        Some(self.times.phases())
    }
}

/// Standard normal noise [n, d] from `rng`.
fn normals(rng: &mut Stream, n: usize, d: usize, dev: &Device) -> anyhow::Result<Tensor> {
    Ok(Tensor::from_vec(rng.normals(n * d), (n, d), dev)?)
}

/// An actor-critic minibatch from D_model: the whole buffer when the batch
/// covers it (Table 1: batch = buffer = 128), else a uniform sample with
/// replacement.
fn model_batch(
    bs: usize,
    d_model: &Buffer,
    rng_buffer: &mut Stream,
    (ds, da): (usize, usize),
    dev: &Device,
) -> anyhow::Result<Batch> {
    let rows = if bs >= d_model.len() {
        d_model.all()
    } else {
        d_model.sample(rng_buffer, bs)
    };
    Ok(rows.batch(ds, da, dev)?)
}

#[cfg(test)]
mod tests {
    use super::Rsvac;
    use crate::agent::Agent;
    use crate::config::{AgentKind, Config, LogRatio, NextState, ResampledProposal};
    use crate::event::Event;
    use crate::rng::{Stream, StreamName};
    use crate::sink::{Memory, Outbox};

    /// The events of `steps` training steps after a warm-up of random
    /// transitions, and every network's parameters after them, as bits.
    fn run(cfg: &Config, steps: u64) -> (Vec<Event>, Vec<Vec<u32>>) {
        let probe = crate::env::make(cfg, Stream::new(cfg.seed, StreamName::Env)).unwrap();
        let mut env = crate::env::make(cfg, Stream::new(cfg.seed, StreamName::Env)).unwrap();
        let mut agent = Rsvac::new(cfg, probe).unwrap();
        let mut rng = Stream::new(cfg.seed, StreamName::Policy);
        let mut obs: Vec<f32> = env.reset().iter().map(|&x| x as f32).collect();
        for _ in 0..cfg.schedule.start_steps {
            let a = agent.random_action(&mut rng);
            let r = env.step(&a);
            let next: Vec<f32> = r.next_obs.iter().map(|&x| x as f32).collect();
            agent.observe(&obs, &a, r.reward as f32, &next, r.terminated);
            obs = match r.terminated || r.truncated {
                true => env.reset().iter().map(|&x| x as f32).collect(),
                false => next,
            };
        }
        let mut sink = Memory::default();
        let mut out = Outbox::new(&mut sink);
        for k in 0..steps {
            agent
                .train_step(cfg.schedule.start_steps + k, &mut out)
                .unwrap();
        }
        agent.finish_pending(&mut out).unwrap();
        let nets = agent
            .nets()
            .iter()
            .map(|m| {
                m.vars()
                    .iter()
                    .flat_map(|v| {
                        v.as_tensor()
                            .flatten_all()
                            .unwrap()
                            .to_vec1::<f32>()
                            .unwrap()
                    })
                    .map(f32::to_bits)
                    .collect()
            })
            .collect();
        (sink.0, nets)
    }

    /// One training step gives the same bits on the sequential schedule as
    /// on the parallel one (the E-step and V_ψ's step on the second core,
    /// TD3's second critic served between the E-step's halves): the same
    /// events, V_ψ's loss in the metrics included, and the same networks, for
    /// both actor-critics and each kind of rollout that waits on the other
    /// side differently.
    #[test]
    fn a_training_step_gives_the_same_bits_on_one_core_and_on_two() {
        let mut cases = Vec::new();
        for agent in [AgentKind::RsvacSac, AgentKind::RsvacTd3] {
            // Gaussian q_φ rollouts; with the dynamics' log-ratio (the E-step's
            // prior step waits for the rollouts); resampled (they read V_ψ).
            let mut plain = Config::for_run("stochastic2d", agent);
            plain.schedule.start_steps = 300;
            plain.seed = 3;
            let mut ratio = plain.clone();
            ratio.model.log_ratio = LogRatio::All;
            let mut resampled = plain.clone();
            resampled.model.next_state = NextState::Resampled {
                candidates: 4,
                proposal: ResampledProposal::Mixture,
            };
            cases.extend([plain, ratio, resampled]);
        }
        // Real next states, relabelled with q_φ's reward (MuJoCo's setting).
        let mut real = Config::for_run("stochastic2d", AgentKind::RsvacSac);
        real.model.next_state = NextState::Real {};
        real.schedule.start_steps = 300;
        cases.push(real);
        for mut cfg in cases {
            cfg.schedule.parallel = false;
            let one = run(&cfg, 3);
            cfg.schedule.parallel = true;
            let two = run(&cfg, 3);
            let what = format!(
                "{} {:?} {:?}",
                cfg.agent, cfg.model.next_state, cfg.model.log_ratio
            );
            assert!(
                one.0
                    .iter()
                    .any(|e| matches!(e, Event::Metrics(m) if m.value_loss != 0.0))
                    || cfg.model.next_state == NextState::Real {},
                "{what}: V_ψ was fitted"
            );
            assert_eq!(one.0.len(), two.0.len(), "{what}");
            assert_eq!(one.0, two.0, "{what}: events");
            assert_eq!(one.1, two.1, "{what}: networks");
        }
    }
}
