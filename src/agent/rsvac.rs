//! rsVAC on SAC (§4, Algorithm 1, App. F): the E-step's prior and variational
//! models, branched rollouts under q_φ, and SAC with the value critic V_ψ on
//! them. The run loop (`crate::trainer`) calls [`Rsvac::train_step`] once per
//! environment step after the warm-up.
//!
//! Per training step:
//! 1. `schedule.rollouts` one-step branched rollouts from real start states
//!    under q_φ into D_model, with the augmented reward r̂ of Eq. 11.
//! 2. E-step: one step of the priors (Eq. 12) and one of the variational
//!    models (Eq. 14, 15) on a minibatch of D_env; optionally one dual step
//!    on β (Eq. 27/30).
//! 3. M-step: `schedule.updates_per_step` SAC updates on D_model (Eq. 16, 17),
//!    then one step of the value critic V_ψ.
//!
//! Algorithm 1 generates the rollouts after the model step; here they come
//! just before it, from the models as the previous step left them. That makes
//! the E-step independent of the rollouts' results and of the critic/actor
//! updates within a step, so it runs on the second core (`schedule.parallel`)
//! while this thread does the rollouts, the critic and actor updates and V_ψ's
//! target. V_ψ's step, which needs that target, then runs on the second core
//! while the run loop acts in the environment and draws the next step's
//! inputs, and the next E-step, which reads V_ψ, runs after it on the same
//! core. The step's metrics, which carry V_ψ's loss, and every event after
//! them are held back in the [`Outbox`] until that step has run, so a
//! recording's events keep the order of a sequential run. The difference from
//! Algorithm 1 is one gradient step of q_φ's age, and the E-step still reads
//! V_ψ after its update from the previous step's target. All noise and
//! minibatches are drawn on this thread in a fixed order, so the result does
//! not depend on threads (docs/determinism.md).

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use anyhow::Context as _;
use candle_core::{Device, Tensor};

use super::common::{AcStats, ActorCritic, Agent, Batch, Buffer, Rows, StepTimes};
use super::sac::{Sac, ValueCritic};
use super::td3::Td3Nets;
use crate::beta::{Beta, DualBeta};
use crate::config::{AgentKind, Config, LogRatioEstimate, ResampledProposal};
use crate::env::Env;
use crate::event::Event;
use crate::exact2d;
use crate::model::{ModelStats, Models, ValueOracle, ValueTarget};
use crate::nn::{Mlp, cat, gaussian};
use crate::pb;
use crate::rng::{Stream, StreamName};
use crate::sink::Outbox;
use crate::worker::{Helper, Spawned, Worker};

/// What the main thread's side of a training step produces.
struct MainSide {
    rollout: Option<pb::RolloutBatch>,
    stats: AcStats,
    /// The last batch's start states, where V_ψ is fitted, and its target
    /// there (none with `model.next_state.draw = real`).
    obs: Tensor,
    v_target: Option<Tensor>,
    /// Rollouts, critic and actor updates, V_ψ's target.
    times: [Duration; 3],
}

/// The random inputs of one rollout batch, drawn before the fork.
struct RolloutInputs {
    starts: Vec<f32>,
    obs: Tensor,
    eps_a: Tensor,
    eps_d: Tensor,
    eps_r: Tensor,
    /// With `model.next_state.draw = exact` and K candidates: 2K standard normals per rollout (its K
    /// candidate moves) and one uniform (the resampling draw).
    exact: Option<(Vec<f64>, Vec<f64>)>,
    /// With `model.next_state.draw = resampled` and K candidates: K candidate moves' noise per rollout
    /// [K·n, ds] (candidate j of row i at j·n + i) and one uniform per row.
    resampled: Option<Resampling>,
}

/// The inputs of one batch of `model.next_state.draw = real` rollouts.
struct Relabel {
    rows: Rows,
    eps_r: Tensor,
}

/// The resampled E-step's draws for one rollout batch (`model.next_state.draw = resampled`).
struct Resampling {
    /// Standard normals [K·n, ds]: candidate j of row i at j·n + i.
    eps: Tensor,
    /// One uniform per row: which candidate it takes.
    picks: Vec<f64>,
    /// Odd candidates from q_φ (`model.next_state.proposal = mixture`).
    from_q_d: bool,
}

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
    /// Shared with the second core, which steps it (`pending_value`) and reads
    /// it (the E-step); the worker runs those in order.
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
    /// The E-step's worker for the parallel schedule, started on first use.
    worker: Option<Worker>,
    /// V_ψ's step of the last training step, running on the worker: its loss
    /// and its duration. While it is set the outbox is held; the first held
    /// event is that step's metrics, whose `value_loss` it fills in.
    pending_value: Option<Spawned<candle_core::Result<(f32, Duration)>>>,
    /// The M-step takes the worker's helper ([`ActorCritic::share_worker`]).
    serves: bool,
    times: StepTimes,
}

impl Rsvac {
    /// Builds every network from the `init` stream: the models, then SAC and V_ψ.
    pub fn new(cfg: &Config, probe: Box<dyn Env>) -> anyhow::Result<Rsvac> {
        let seed = cfg.seed;
        let dev = Device::Cpu;
        let (ds, da) = (probe.obs_dim(), probe.action_dim());
        let squash = super::actor::squash(cfg);
        let mut init = Stream::new(seed, StreamName::Init);
        let models = Models::new(ds, da, &cfg.model, &mut init, &dev)?
            .with_closed_form_q_r(cfg.diagnostics.closed_form_q_r);
        let (ac, value): (Box<dyn ActorCritic>, ValueCritic) = match cfg.agent {
            AgentKind::RsvacTd3 => {
                let td3 = Td3Nets::new(ds, da, squash, &cfg.td3, &mut init, &dev)?
                    .parallel_critics(cfg.schedule.parallel);
                let t = &cfg.td3;
                let value =
                    ValueCritic::new(ds, &t.hidden, t.lr, cfg.sac.value_tau, &mut init, &dev)?;
                (Box::new(td3), value)
            }
            _ => {
                let (sac, value) = Sac::new(ds, da, squash, &cfg.sac, &mut init, &dev)?;
                (Box::new(sac), value)
            }
        };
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
            d_env: Buffer::new(cfg.model.env_buffer, ds, da),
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
            worker: None,
            pending_value: None,
            serves: false,
            times: StepTimes::default(),
            dev,
            cfg: cfg.clone(),
        })
    }

    /// β now: the dual step's value under `dual_beta`, else the config's.
    pub fn current_beta(&self) -> Beta {
        self.dual.as_ref().map(|d| d.beta()).unwrap_or(self.beta)
    }

    /// Waits for a pending V_ψ step and lets the held events go, its loss in
    /// the held metrics: after a join, before anything that reads V_ψ (a
    /// checkpoint) and at the end.
    fn settle_value(&mut self, out: &mut Outbox<'_>) -> anyhow::Result<()> {
        if let Some(job) = self.pending_value.take() {
            let worker = self
                .worker
                .as_ref()
                .context("a pending V_ψ step without its worker")?;
            let (loss, took) = worker.wait(job)?;
            self.times.value_step += took;
            out.release(|first| {
                if let Event::Metrics(m) = first {
                    m.value_loss = loss;
                }
            })?;
        }
        Ok(())
    }

    fn real_batch(&mut self, n: usize) -> anyhow::Result<Batch> {
        let rows = self.d_env.sample(&mut self.rng_buffer, n);
        Ok(rows.batch(self.ds, self.da, &self.dev)?)
    }

    fn noise(&mut self, which: StreamName, n: usize, d: usize) -> anyhow::Result<Tensor> {
        let rng = match which {
            StreamName::Model => &mut self.rng_model,
            StreamName::Actor => &mut self.rng_actor,
            other => unreachable!("updates draw noise only from model/actor, not {other:?}"),
        };
        normals(rng, n, d, &self.dev)
    }

    /// One training step: the E-step on one core while the rollouts, the
    /// critic and actor updates and V_ψ's target run on the other; then V_ψ's
    /// step. Emits the metrics (and the rollout batch).
    ///
    /// Dependencies, which fix the result whatever the threads do: the rollouts
    /// read q_φ (and p_θ with `model.log_ratio`) before the E-step
    /// steps them (a flag orders the two); the critic/actor updates read
    /// only D_model and their own networks; the E-step reads V_ψ before its
    /// step. All noise and minibatches are drawn on this thread in a fixed order.
    pub fn train_step(&mut self, step: u64, out: &mut Outbox<'_>) -> anyhow::Result<()> {
        let t_start = Instant::now();
        let sched = self.cfg.schedule.clone();
        let since = step - sched.start_steps;
        let model_turn = since.is_multiple_of(sched.model_every);
        let mut m = pb::Metrics {
            step,
            ..Default::default()
        };

        // 1. The rollouts' and the E-step's draws, in a fixed order.
        let real = !self.models.learns_dynamics();
        let (r_inputs, relabel_inputs, e_inputs) = if model_turn {
            let (r, l) = match real {
                false => (Some(self.rollout_inputs()?), None),
                true => (None, Some(self.relabel_inputs()?)),
            };
            let nb = self.cfg.model.batch_size;
            let batch = self.real_batch(nb)?;
            let k = self.cfg.model.tilt.samples();
            // No dynamics model to step: no noise for it.
            let eps_d = self.noise(StreamName::Model, if real { 0 } else { nb * k }, self.ds)?;
            let eps_r = self.noise(StreamName::Model, nb, 1)?;
            (r, l, Some((batch, eps_d, eps_r)))
        } else {
            (None, None, None)
        };

        // 2. E-step ‖ rollouts, critic and actor updates, V_ψ's target.
        let resampled = self.cfg.model.next_state.resampled().is_some();
        if resampled && r_inputs.is_some() {
            // The rollouts read V_ψ: its last step must be done.
            self.settle_value(out)?;
        }
        if sched.parallel && self.worker.is_none() {
            let w = Worker::new("rsvac-e-step").context("starting the E-step's thread")?;
            self.serves = self.ac.share_worker(w.helper());
            self.worker = Some(w);
        }
        // The M-step's jobs (TD3's second critic) that the worker serves
        // between the E-step's two halves, until the M-step closes the gate
        // (at the latest when the main side ends).
        let pending = self
            .worker
            .as_ref()
            .filter(|_| self.serves && model_turn)
            .map(Worker::helper);
        if let Some(h) = &pending {
            h.open();
        }
        let pending = pending.as_ref();
        // The main side's products share with the worker when it waits.
        let lend = self.worker.as_ref().map(Worker::helper);
        let beta = self.current_beta().get();
        let gamma = self.ac.gamma();
        let clip = self.probe.model_clip();
        let log_ratio = self.cfg.model.log_ratio.dynamics();
        let reward_term = self.cfg.model.log_ratio.reward();
        let known = self.cfg.diagnostics.known_reward;
        let estimate = self.cfg.model.log_ratio_estimate;
        let Rsvac {
            cfg,
            dev,
            probe,
            models,
            ac,
            value,
            d_model,
            rng_actor,
            rng_buffer,
            worker,
            exact,
            exact_value,
            ds,
            da,
            ..
        } = self;
        let exact_value = exact_value.as_ref();
        let exact = exact
            .as_deref()
            .filter(|_| cfg.model.next_state.exact().is_some());
        let (models, probe, value) = (&*models, &**probe, &**value);
        // Raised once the rollouts have read the models (or the main side
        // has ended without them).
        let read = AtomicBool::new(false);
        let read_done = Raise(&read);
        // The E-step waits for it by running the rollouts' halves of their
        // products meanwhile.
        let await_read = || crate::worker::help_until(|| read.load(Ordering::Acquire));
        let e_step = move || -> candle_core::Result<(Option<ModelStats>, Duration)> {
            let t0 = Instant::now();
            let Some((batch, eps_d, eps_r)) = e_inputs else {
                return Ok((None, Duration::ZERO));
            };
            if log_ratio || resampled {
                // The rollouts' log-ratio (or candidate moves) read p_θ too.
                await_read();
            }
            let prior = models.prior_step(&batch)?;
            if let Some(h) = pending {
                h.serve();
            }
            // The rollouts read q_φ, which this step changes.
            await_read();
            let ends = |s: &[f32], s2: &[f32]| probe.ends(s, s2);
            let env_reward = |s: &[f32], s2: &[f32]| probe.known_reward(s, s2);
            // The last step's V_ψ step ran before this, on the same thread.
            let value = lock_value(value)?;
            let target = ValueTarget {
                value: value.tilt_net(),
                gamma,
                ends: &ends,
                clip,
                known_reward: known.then_some(&env_reward as &crate::model::KnownReward<'_>),
                exact_value,
            };
            let [loss_d, loss_r, kl_d, kl_r] =
                models.variational_step(&batch, beta, &target, &eps_d, &eps_r)?;
            let stats = ModelStats {
                prior_dynamics_nll: prior.0,
                prior_reward_nll: prior.1,
                variational_dynamics_loss: loss_d,
                variational_reward_loss: loss_r,
                kl_dynamics: kl_d,
                kl_reward: kl_r,
            };
            Ok((Some(stats), t0.elapsed()))
        };
        let main_side = move || -> anyhow::Result<MainSide> {
            let _close = pending.map(Helper::closing);
            let _lent = lend.as_ref().map(Helper::lend);
            let t0 = Instant::now();
            let rollout = match (r_inputs, relabel_inputs) {
                (None, Some(l)) => Some(relabel(
                    step,
                    l,
                    models,
                    beta,
                    log_ratio && reward_term,
                    estimate,
                    d_model,
                    (*ds, *da),
                    dev,
                )?),
                (Some(r), _) => {
                    // Read, not stepped, here: V_ψ's next step comes after.
                    let v_psi = match resampled {
                        true => Some(lock_value(value)?),
                        false => None,
                    };
                    let ends = |s: &[f32], s2: &[f32]| probe.ends(s, s2);
                    let env_reward = |s: &[f32], s2: &[f32]| probe.known_reward(s, s2);
                    let tilt = v_psi.as_ref().map(|v| ValueTarget {
                        value: v.tilt_net(),
                        gamma,
                        ends: &ends,
                        clip,
                        known_reward: known
                            .then_some(&env_reward as &crate::model::KnownReward<'_>),
                        exact_value,
                    });
                    Some(rollouts(
                        step,
                        r,
                        &**ac,
                        models,
                        beta,
                        RewardRule {
                            known,
                            dynamics: log_ratio,
                            reward: log_ratio && reward_term && !known,
                            estimate,
                        },
                        probe,
                        exact,
                        tilt.as_ref(),
                        d_model,
                    )?)
                }
                (None, None) => None,
            };
            drop(read_done);
            let t1 = Instant::now();
            let mut stats = AcStats::default();
            let mut last_obs = None;
            for _ in 0..sched.updates_per_step {
                let batch = model_batch(ac.batch_size(), d_model, rng_buffer, *ds, *da, dev)?;
                stats = ac.update(&batch, rng_actor)?;
                last_obs = Some(batch.obs);
            }
            // V_ψ is fitted at the real start states of the last batch.
            let obs = last_obs.expect("updates_per_step ≥ 1 is validated");
            let t2 = Instant::now();
            // Only Eq. 15 reads V_ψ: without dynamics to learn it is not fitted.
            let v_target = match real {
                false => Some(ac.value_target(&obs)?),
                true => None,
            };
            Ok(MainSide {
                rollout,
                stats,
                obs,
                v_target,
                times: [t1 - t0, t2 - t1, t2.elapsed()],
            })
        };
        let t_fork = Instant::now();
        // The worker exists in the parallel schedule only.
        let (e_out, main_out) = if let Some(worker) = worker.as_mut() {
            // The E-step on the second core's worker; this thread does the rest.
            worker.join(e_step, main_side)
        } else {
            // The main side first: the E-step waits for the rollouts.
            let main_out = main_side();
            (e_step(), main_out)
        };
        let t_joined = Instant::now();
        let MainSide {
            rollout,
            stats,
            obs,
            v_target,
            times: [t_rollouts, t_critic_actor, t_value_target],
        } = main_out?;
        let (e_stats, t_e_step) = e_out?;
        // The last step's V_ψ step ran before this E-step: its metrics and
        // what followed them can go now.
        self.settle_value(out)?;
        if let Some(e) = e_stats {
            if let Some(d) = self.dual.as_mut() {
                d.step((e.kl_dynamics + e.kl_reward) as f64);
            }
            m.prior_dynamics_nll = e.prior_dynamics_nll;
            m.prior_reward_nll = e.prior_reward_nll;
            m.variational_dynamics_loss = e.variational_dynamics_loss;
            m.variational_reward_loss = e.variational_reward_loss;
            m.kl_dynamics = e.kl_dynamics;
            m.kl_reward = e.kl_reward;
        }
        if let Some(rollout) = rollout {
            m.rollout_reward_mean = rollout.augmented_reward.iter().sum::<f32>() / rollout.n as f32;
            m.rollout_done_fraction =
                rollout.done.iter().filter(|d| **d).count() as f32 / rollout.n as f32;
            if (since / sched.model_every).is_multiple_of(self.cfg.recording.rollout_every) {
                out.emit(Event::Rollout(rollout))?;
            }
        }
        // 3. V_ψ's step: on the worker while this thread goes on to the next
        // environment step, or here in the sequential schedule.
        match (v_target, self.worker.as_mut().filter(|_| sched.parallel)) {
            (None, _) => {}
            (Some(v_target), Some(worker)) => {
                let value = self.value.clone();
                self.pending_value = Some(worker.spawn(move || {
                    let t0 = Instant::now();
                    let loss = lock_value(&value)?.fit(&obs, &v_target)?;
                    Ok((loss, t0.elapsed()))
                }));
            }
            (Some(v_target), None) => {
                let t0 = Instant::now();
                m.value_loss = lock_value(&self.value)?.fit(&obs, &v_target)?;
                self.times.value_step += t0.elapsed();
            }
        }
        self.updates += sched.updates_per_step as u64;
        let t = &mut self.times;
        t.steps += 1;
        t.rollouts += t_rollouts;
        t.critic_actor += t_critic_actor;
        t.value_target += t_value_target;
        t.e_step += t_e_step;
        t.fork += t_joined - t_fork;
        t.after_join += t_joined.elapsed();
        t.total += t_start.elapsed();

        m.update = self.updates;
        m.critic_loss = stats.critic_loss;
        m.actor_loss = stats.actor_loss;
        m.alpha = stats.alpha;
        m.entropy = stats.entropy;
        m.q_mean = stats.q_mean;
        m.beta = self.current_beta().get() as f32;
        // Held back until V_ψ's step fills in `value_loss`.
        if self.pending_value.is_some() {
            out.hold();
        }
        out.emit(Event::Metrics(m))?;
        Ok(())
    }

    /// The draws of `model.next_state.draw = real`'s rollouts: real transitions
    /// from D_env and their reward noise.
    fn relabel_inputs(&mut self) -> anyhow::Result<Relabel> {
        let n = self.cfg.schedule.rollouts;
        let rows = self.d_env.sample(&mut self.rng_buffer, n);
        let eps_r = self.noise(StreamName::Model, n, 1)?;
        Ok(Relabel { rows, eps_r })
    }

    /// The rollouts' draws: start states from D_env and their noise.
    fn rollout_inputs(&mut self) -> anyhow::Result<RolloutInputs> {
        let n = self.cfg.schedule.rollouts;
        let starts = self.d_env.sample(&mut self.rng_buffer, n).obs;
        let obs = Tensor::from_slice(&starts, (n, self.ds), &self.dev)?;
        let eps_a = self.noise(StreamName::Actor, n, self.ac.noise_width())?;
        let eps_d = self.noise(StreamName::Model, n, self.ds)?;
        let eps_r = self.noise(StreamName::Model, n, 1)?;
        let k = self.cfg.model.next_state.exact().unwrap_or(0);
        let exact = self.rng_exact.as_mut().map(|rng| {
            let moves = (0..n * k * 2).map(|_| rng.normal_f64()).collect();
            let picks = (0..n).map(|_| rng.uniform_f64(0.0, 1.0)).collect();
            (moves, picks)
        });
        let (k, proposal) = self
            .cfg
            .model
            .next_state
            .resampled()
            .unwrap_or((0, ResampledProposal::Prior));
        let resampled = match self.rng_resampled.as_mut() {
            Some(rng) => {
                let eps = normals(rng, n * k, self.ds, &self.dev)?;
                let picks = (0..n).map(|_| rng.uniform_f64(0.0, 1.0)).collect();
                let from_q_d = proposal == ResampledProposal::Mixture;
                Some(Resampling {
                    eps,
                    picks,
                    from_q_d,
                })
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

    /// Expected next state s + μ(s, a) under p_d and q_d on the probe grid (Fig. 7).
    pub fn field(&self, step: u64) -> anyhow::Result<Option<pb::DynamicsField>> {
        if !self.models.learns_dynamics() {
            return Ok(None);
        }
        let Some(probe) = self.probe.field_probe(self.cfg.recording.field_grid) else {
            return Ok(None);
        };
        let (ds, da) = (self.ds, self.da);
        let n_s = probe.states.len() / ds;
        let n_a = probe.actions.len() / da;
        let mut s = Vec::with_capacity(n_s * n_a * ds);
        let mut a = Vec::with_capacity(n_s * n_a * da);
        for i in 0..n_s {
            for j in 0..n_a {
                s.extend_from_slice(&probe.states[i * ds..(i + 1) * ds]);
                a.extend_from_slice(&probe.actions[j * da..(j + 1) * da]);
            }
        }
        let st = Tensor::from_slice(&s, (n_s * n_a, ds), &self.dev)?;
        let at = Tensor::from_slice(&a, (n_s * n_a, da), &self.dev)?;
        let sa = cat(&[&st, &at])?;
        let mean = |net: &crate::model::GaussianNet| -> anyhow::Result<Vec<f32>> {
            let (mu, _) = net.dist_frozen(&sa)?;
            Ok((&st + mu)?.flatten_all()?.to_vec1::<f32>()?)
        };
        Ok(Some(pb::DynamicsField {
            step,
            n_states: n_s as u32,
            n_actions: n_a as u32,
            states: probe.states,
            actions: probe.actions,
            prior_mean: mean(&self.models.p_d)?,
            variational_mean: mean(&self.models.q_d)?,
            action_names: probe.action_names,
        }))
    }
}

impl Rsvac {
    /// The reward models against x over an evaluation's visited transitions
    /// (`pb::RewardField`): per transition μ_q − μ_p, σ_p²/β (where Lemma 4
    /// puts q_r's mean for the Gaussian prior, Eq. 20), σ_p, σ_q and, with the
    /// learned variational dynamics, the change of the first state
    /// coordinate under p_d and q_d; then their means per bin of x.
    pub fn reward_field(
        &self,
        step: u64,
        visited: &crate::env::Visited,
        bins: usize,
    ) -> anyhow::Result<Option<pb::RewardField>> {
        let n = visited.len();
        if n == 0 || bins == 0 {
            return Ok(None);
        }
        let (ds, da) = (self.ds, self.da);
        let beta = self.current_beta().get();
        let obs = Tensor::from_slice(&visited.obs, (n, ds), &self.dev)?;
        let action = Tensor::from_slice(&visited.actions, (n, da), &self.dev)?;
        let next = Tensor::from_slice(&visited.next_obs, (n, ds), &self.dev)?;
        let done = self
            .models
            .reward_sees_done()
            .then(|| {
                let flags = visited
                    .obs
                    .chunks_exact(ds)
                    .zip(visited.next_obs.chunks_exact(ds))
                    .map(|(s, s2)| f32::from(u8::from(self.probe.ends(s, s2))))
                    .collect();
                Tensor::from_vec(flags, (n, 1), &self.dev)
            })
            .transpose()?;
        let sas = self
            .models
            .reward_input(&obs, &action, &next, done.as_ref())?;
        let (mu_p, ls_p) = self.models.p_r.dist_frozen(&sas)?;
        let (mu_q, ls_q) = self.models.variational_reward(&sas, beta)?;
        let col = |t: Tensor| -> anyhow::Result<Vec<f32>> { Ok(t.flatten_all()?.to_vec1()?) };
        let sigma_p = col(ls_p.exp()?)?;
        let rows = RewardRows {
            shift: col((&mu_q - &mu_p)?)?,
            closed_form: sigma_p
                .iter()
                .map(|s| (f64::from(*s).powi(2) / beta) as f32)
                .collect(),
            sigma_prior: sigma_p,
            sigma_variational: col(ls_q.exp()?)?,
            dx: match self.models.learns_dynamics() {
                true => {
                    let sa = cat(&[&obs, &action])?;
                    let first = |net: &crate::model::GaussianNet| -> anyhow::Result<Vec<f32>> {
                        col(net.dist_frozen(&sa)?.0.narrow(1, 0, 1)?)
                    };
                    Some((first(&self.models.p_d)?, first(&self.models.q_d)?))
                }
                false => None,
            },
        };
        Ok(Some(bin_reward_field(step, beta, visited, &rows, bins)))
    }
}

/// Per visited transition, what [`Rsvac::reward_field`] bins.
pub struct RewardRows {
    pub shift: Vec<f32>,
    pub closed_form: Vec<f32>,
    pub sigma_prior: Vec<f32>,
    pub sigma_variational: Vec<f32>,
    /// Predicted change of the first state coordinate under (p_d, q_d).
    pub dx: Option<(Vec<f32>, Vec<f32>)>,
}

/// Means of `rows` in `bins` equal bins of the visited post-step x, from the
/// smallest x to the largest (the last bin closed). Sums run in f64 in
/// visiting order, so the field is a deterministic function of its inputs.
pub fn bin_reward_field(
    step: u64,
    beta: f64,
    visited: &crate::env::Visited,
    rows: &RewardRows,
    bins: usize,
) -> pb::RewardField {
    let (lo, hi) = visited
        .x
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), &x| {
            (lo.min(x), hi.max(x))
        });
    // A run that never moved still gets one bin of positive width.
    let width = if hi > lo {
        (hi - lo) / bins as f64
    } else {
        1.0
    };
    let edges: Vec<f64> = (0..=bins).map(|i| lo + width * i as f64).collect();
    let bin = |x: f64| (((x - lo) / width) as usize).min(bins - 1);
    let series = 4 + if rows.dx.is_some() { 2 } else { 0 };
    let mut sums = vec![vec![0.0f64; bins]; series + 1];
    let mut count = vec![0u32; bins];
    for (i, &x) in visited.x.iter().enumerate() {
        let b = bin(x);
        count[b] += 1;
        let mut v = vec![
            f64::from(u8::from(visited.risky[i])),
            f64::from(rows.shift[i]),
            f64::from(rows.closed_form[i]),
            f64::from(rows.sigma_prior[i]),
            f64::from(rows.sigma_variational[i]),
        ];
        if let Some((p, q)) = &rows.dx {
            v.extend([f64::from(p[i]), f64::from(q[i])]);
        }
        for (k, v) in v.into_iter().enumerate() {
            sums[k][b] += v;
        }
    }
    let mean = |k: usize| -> Vec<f32> {
        (0..bins)
            .map(|b| match count[b] {
                0 => f32::NAN,
                c => (sums[k][b] / f64::from(c)) as f32,
            })
            .collect()
    };
    let has_dx = rows.dx.is_some();
    pb::RewardField {
        step,
        edges,
        risky: mean(0),
        mean_shift: mean(1),
        closed_form_shift: mean(2),
        sigma_prior: mean(3),
        sigma_variational: mean(4),
        dx_prior: if has_dx { mean(5) } else { Vec::new() },
        dx_variational: if has_dx { mean(6) } else { Vec::new() },
        count,
        beta,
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

    fn settle(&mut self, out: &mut Outbox<'_>) -> anyhow::Result<()> {
        self.settle_value(out)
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
        Rsvac::field(self, step)
    }

    fn reward_field(
        &self,
        step: u64,
        visited: &crate::env::Visited,
        bins: usize,
    ) -> anyhow::Result<Option<pb::RewardField>> {
        Rsvac::reward_field(self, step, visited, bins)
    }

    fn times(&self) -> Option<&StepTimes> {
        Some(&self.times)
    }
}

/// Raises its flag when dropped, also when its holder returns early.
struct Raise<'a>(&'a AtomicBool);

impl Drop for Raise<'_> {
    fn drop(&mut self) {
        self.0.store(true, Ordering::Release);
    }
}

/// V_ψ, locked: uncontended, as the worker runs its users one at a time.
fn lock_value(
    v: &Mutex<ValueCritic>,
) -> candle_core::Result<std::sync::MutexGuard<'_, ValueCritic>> {
    v.lock()
        .map_err(|_| candle_core::Error::Msg("V_ψ poisoned by a panic".into()))
}

/// Standard normal noise [n, d] from `rng`.
fn normals(rng: &mut Stream, n: usize, d: usize, dev: &Device) -> anyhow::Result<Tensor> {
    Ok(Tensor::from_vec(rng.normals(n * d), (n, d), dev)?)
}

/// Where a rollout's reward comes from and which log-ratio terms of Eq. 11
/// the augmented reward keeps.
#[derive(Debug, Clone, Copy)]
struct RewardRule {
    /// The environment's reward of s → s' instead of a q_r sample
    /// (`diagnostics.known_reward`; then there is no reward log-ratio).
    known: bool,
    dynamics: bool,
    reward: bool,
    /// How the kept terms are estimated (`model.log_ratio_estimate`).
    estimate: LogRatioEstimate,
}

/// One-step branched rollouts (Janner et al. 2019) from real start states
/// under q_φ, into D_model, with r̂ = r − β log(q_d/p_d) − β log(q_r/p_r)
/// (Eq. 11) with the terms `log_ratio` keeps; r̂ = r with none (App. E.1).
/// With `exact` (`model.next_state.draw = exact`) s' is a draw of the exact E-step's q*
/// instead, and log(q_d/p_d) is q*'s against the true dynamics; with `tilt`
/// (`model.next_state.draw = resampled`) a draw of Theorem 2's q* with the learned p_θ and
/// V_ψ ([`crate::model::resample_tilted`]), log(q_d/p_d) q*'s against p_θ.
#[allow(clippy::too_many_arguments)]
fn rollouts(
    step: u64,
    r: RolloutInputs,
    ac: &dyn ActorCritic,
    models: &Models,
    beta: f64,
    rule: RewardRule,
    probe: &dyn Env,
    exact: Option<&exact2d::Solution>,
    tilt: Option<&ValueTarget<'_>>,
    d_model: &mut Buffer,
) -> anyhow::Result<pb::RolloutBatch> {
    let RolloutInputs {
        starts,
        obs,
        eps_a,
        eps_d,
        eps_r,
        exact: exact_draws,
        resampled,
    } = r;
    let (n, ds) = obs.dims2()?;
    let host = |t: &Tensor| -> anyhow::Result<Vec<f32>> {
        Ok(t.detach().flatten_all()?.to_vec1::<f32>()?)
    };
    let action = ac.rollout_action(&obs, &eps_a)?;
    let da = action.dim(1)?;
    let sa = cat(&[&obs, &action])?;
    let (mu_q, ls_q) = models.q_d.dist_frozen(&sa)?;
    // s' from a q* (exact or resampled), with its log q*/p, else from q_φ.
    let drawn = match (exact, exact_draws, tilt.zip(resampled)) {
        (Some(sol), Some((moves, picks)), _) => {
            let action_h = host(&action)?;
            let k = moves.len() / (2 * n);
            let (mut next_h, mut ratio) = (Vec::with_capacity(n * ds), Vec::with_capacity(n));
            for i in 0..n {
                let s = [starts[i * ds] as f64, starts[i * ds + 1] as f64];
                let a = [action_h[i * da] as f64, action_h[i * da + 1] as f64];
                let (to, lr) =
                    sol.sample_tilted(s, a, &moves[i * 2 * k..(i + 1) * 2 * k], picks[i]);
                next_h.extend([to[0] as f32, to[1] as f32]);
                ratio.push(lr as f32);
            }
            Some((next_h, ratio))
        }
        (_, _, Some((tilt, draws))) => Some(crate::model::resample_tilted(
            models,
            &obs,
            &action,
            beta,
            tilt,
            &draws.eps,
            &draws.picks,
            draws.from_q_d.then_some((&mu_q, &ls_q)),
        )?),
        _ => None,
    };
    let (next, next_h, tilt_ratio) = match drawn {
        Some((next_h, ratio)) => (
            Tensor::from_slice(&next_h, (n, ds), obs.device())?,
            next_h,
            Some(Tensor::from_vec(ratio, (n, 1), obs.device())?),
        ),
        None => {
            let next = crate::model::clip_state(
                ((&obs + &mu_q)? + (ls_q.exp()? * &eps_d)?)?,
                probe.model_clip(),
            )?;
            let next_h = host(&next)?;
            (next, next_h, None)
        }
    };
    let done: Vec<bool> = starts
        .chunks_exact(ds)
        .zip(next_h.chunks_exact(ds))
        .map(|(s, s2)| probe.ends(s, s2))
        .collect();
    let done_t = models
        .reward_sees_done()
        .then(|| {
            let flags = done.iter().map(|&d| f32::from(u8::from(d))).collect();
            Tensor::from_vec(flags, (n, 1), obs.device())
        })
        .transpose()?;
    let sas = models.reward_input(&obs, &action, &next, done_t.as_ref())?;
    let (mu_qr, ls_qr) = models.variational_reward(&sas, beta)?;
    let reward = (&mu_qr + (ls_qr.exp()? * &eps_r)?)?;
    let mut augmented = reward.clone();
    if rule.dynamics {
        let mut ratio = match tilt_ratio {
            Some(ratio) => ratio,
            None => {
                let (mu_p, ls_p) = models.p_d.dist_frozen(&sa)?;
                let delta = (&next - &obs)?;
                log_ratio(&delta, (&mu_q, &ls_q), (&mu_p, &ls_p), rule.estimate)?
            }
        };
        if rule.reward {
            let (mu_pr, ls_pr) = models.p_r.dist_frozen(&sas)?;
            let q_r = (&mu_qr, &ls_qr);
            ratio = (ratio + log_ratio(&reward, q_r, (&mu_pr, &ls_pr), rule.estimate)?)?;
        }
        let ratio = per_batch(ratio, rule.estimate)?;
        augmented = (augmented - (ratio * beta)?)?;
    }
    let action_h = host(&action)?;
    let (mut reward_h, mut aug_h) = (host(&reward)?, host(&augmented)?);
    if rule.known {
        // r̂ = r_env − β log(q_d/p_d): the q_r sample's place taken by the
        // environment's reward, the dynamics' term (if kept) carried over.
        for i in 0..n {
            let r_env = probe
                .known_reward(&starts[i * ds..(i + 1) * ds], &next_h[i * ds..(i + 1) * ds])
                .ok_or_else(|| {
                    anyhow::anyhow!(
                        "diagnostics.known_reward: this environment has no known reward"
                    )
                })?;
            aug_h[i] = r_env + (aug_h[i] - reward_h[i]);
            reward_h[i] = r_env;
        }
    }
    for i in 0..n {
        d_model.push(
            &starts[i * ds..(i + 1) * ds],
            &action_h[i * da..(i + 1) * da],
            aug_h[i],
            &next_h[i * ds..(i + 1) * ds],
            done[i],
        );
    }
    Ok(pb::RolloutBatch {
        step,
        n: n as u32,
        obs: starts,
        action: action_h,
        next_obs: next_h,
        reward: reward_h,
        augmented_reward: aug_h,
        done,
    })
}

/// The rollouts of `model.next_state.draw = real` (Table 2's MuJoCo setting, which
/// learns no dynamics): n real transitions (s, a, s', done) from D_env, each
/// with a reward r ~ q_φ(r|s, a, s') (Eq. 14's variational reward model, or
/// its closed form), into D_model with r̂ = r − β log(q_r/p_r) (Eq. 11's
/// reward term, with `reward_term`) or r̂ = r (App. E.1's default). The critic
/// thus trains on real next states with the variational reward.
#[allow(clippy::too_many_arguments)]
fn relabel(
    step: u64,
    l: Relabel,
    models: &Models,
    beta: f64,
    reward_term: bool,
    estimate: LogRatioEstimate,
    d_model: &mut Buffer,
    (ds, da): (usize, usize),
    dev: &Device,
) -> anyhow::Result<pb::RolloutBatch> {
    let Relabel { rows, eps_r } = l;
    let n = rows.n;
    let host = |t: &Tensor| -> anyhow::Result<Vec<f32>> {
        Ok(t.detach().flatten_all()?.to_vec1::<f32>()?)
    };
    let Batch {
        obs,
        action,
        next_obs: next,
        done,
        ..
    } = rows.batch(ds, da, dev)?;
    let sas = models.reward_input(&obs, &action, &next, Some(&done))?;
    let (mu_q, ls_q) = models.variational_reward(&sas, beta)?;
    let reward = (&mu_q + (ls_q.exp()? * &eps_r)?)?;
    let augmented = match reward_term {
        true => {
            let (mu_p, ls_p) = models.p_r.dist_frozen(&sas)?;
            let ratio = log_ratio(&reward, (&mu_q, &ls_q), (&mu_p, &ls_p), estimate)?;
            let ratio = per_batch(ratio, estimate)?;
            (&reward - (ratio * beta)?)?
        }
        false => reward.clone(),
    };
    let (reward_h, aug_h) = (host(&reward)?, host(&augmented)?);
    let done: Vec<bool> = rows.done.iter().map(|d| *d > 0.5).collect();
    for i in 0..n {
        d_model.push(
            &rows.obs[i * ds..(i + 1) * ds],
            &rows.action[i * da..(i + 1) * da],
            aug_h[i],
            &rows.next_obs[i * ds..(i + 1) * ds],
            done[i],
        );
    }
    Ok(pb::RolloutBatch {
        step,
        n: n as u32,
        obs: rows.obs,
        action: rows.action,
        next_obs: rows.next_obs,
        reward: reward_h,
        augmented_reward: aug_h,
        done,
    })
}

/// One Eq. 11 term log q(x)/p(x) per row [n, 1], for Gaussians q and p
/// given as (mean, log σ): at the rollout's draw `x`, or with
/// `LogRatioEstimate::Kl` its expectation under q in closed form, KL(q ‖ p).
fn log_ratio(
    x: &Tensor,
    (mu_q, ls_q): (&Tensor, &Tensor),
    (mu_p, ls_p): (&Tensor, &Tensor),
    estimate: LogRatioEstimate,
) -> candle_core::Result<Tensor> {
    match estimate {
        LogRatioEstimate::Kl => gaussian::kl(mu_q, ls_q, mu_p, ls_p),
        _ => gaussian::log_prob(x, mu_q, ls_q)? - gaussian::log_prob(x, mu_p, ls_p)?,
    }
}

/// The summed terms as r̂ charges them: per row, or with
/// `LogRatioEstimate::BatchMean` their mean for every row.
fn per_batch(ratio: Tensor, estimate: LogRatioEstimate) -> candle_core::Result<Tensor> {
    match estimate {
        LogRatioEstimate::BatchMean => ratio.mean_all()?.broadcast_as(ratio.shape())?.contiguous(),
        _ => Ok(ratio),
    }
}

/// An actor-critic minibatch from D_model: the whole buffer when the batch
/// covers it (Table 1: batch = buffer = 128), else a uniform sample with
/// replacement.
fn model_batch(
    bs: usize,
    d_model: &Buffer,
    rng_buffer: &mut Stream,
    ds: usize,
    da: usize,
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
mod reward_field_tests {
    use super::{RewardRows, bin_reward_field};
    use crate::env::Visited;

    /// Bins span the visited x from its smallest to its largest value (the
    /// largest in the last bin), hold the means of what fell in them, and an
    /// empty bin holds count 0 and NaN.
    #[test]
    fn the_reward_field_bins_by_x_and_averages_each_bin() {
        let x = vec![0.0, 0.1, 0.9, 1.0, 0.05];
        let visited = Visited {
            risky: x.iter().map(|&x| x > 0.5).collect(),
            x,
            ..Visited::default()
        };
        let rows = RewardRows {
            shift: vec![-1.0, -3.0, -10.0, -20.0, -2.0],
            closed_form: vec![0.5; 5],
            sigma_prior: vec![1.0, 1.0, 9.0, 11.0, 1.0],
            sigma_variational: vec![2.0; 5],
            dx: None,
        };
        let f = bin_reward_field(7, -8.0, &visited, &rows, 4);
        assert_eq!(f.step, 7);
        assert_eq!(f.beta, -8.0);
        assert_eq!(f.edges, vec![0.0, 0.25, 0.5, 0.75, 1.0]);
        assert_eq!(f.count, vec![3, 0, 0, 2]);
        assert_eq!(f.mean_shift[0], -2.0);
        assert_eq!(f.mean_shift[3], -15.0);
        assert!(f.mean_shift[1].is_nan() && f.sigma_prior[2].is_nan());
        assert_eq!(f.sigma_prior[3], 10.0);
        assert_eq!((f.risky[0], f.risky[3]), (0.0, 1.0));
        assert!(f.risky[1].is_nan());
        assert!(f.dx_prior.is_empty() && f.dx_variational.is_empty());
        // One visited x: one bin of width 1 from it.
        let one = Visited {
            x: vec![2.0],
            risky: vec![true],
            ..Visited::default()
        };
        let rows = RewardRows {
            shift: vec![1.0],
            closed_form: vec![1.0],
            sigma_prior: vec![1.0],
            sigma_variational: vec![1.0],
            dx: Some((vec![0.25], vec![-0.5])),
        };
        let f = bin_reward_field(0, 1.0, &one, &rows, 3);
        assert_eq!(f.edges, vec![2.0, 3.0, 4.0, 5.0]);
        assert_eq!(f.count, vec![1, 0, 0]);
        assert_eq!((f.dx_prior[0], f.dx_variational[0]), (0.25, -0.5));
    }
}
