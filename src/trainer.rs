//! The run loop (Algorithm 1's outer loop, App. F), one code path for every
//! agent, for live training and for replay: it pulls real transitions from a
//! [`Source`] and pushes [`Event`]s to a [`Sink`] (docs/architecture.md,
//! "Data flow").
//!
//! Per environment step: the agent proposes an action (uniformly random for
//! the first `schedule.start_steps` steps), the source applies it, the
//! transition is recorded and given to the agent, and after the warm-up the
//! agent runs one training step (`crate::agent`). Every `eval.every` steps
//! the deterministic policy is evaluated on an environment of its own
//! (`crate::evaluation`) — with, for agents that learn a reward model and
//! `recording.reward_field_bins > 0`, the reward field over the states the
//! evaluation visited —, every `recording.field_every` steps the agent's
//! learned dynamics field is recorded (if it has one), and every
//! `recording.checkpoint_every` steps, and at the end, a checkpoint hashes
//! every network.
//!
//! Every random draw comes from a named stream (src/rng.rs) in a fixed order;
//! the actions' from the policy stream, which this loop owns. Evaluation uses
//! its own environment and stream and a deterministic policy, so it never
//! perturbs training, and replay re-runs it like any other part.

use std::sync::Arc;
use std::sync::atomic::{AtomicUsize, Ordering};

use anyhow::Context as _;
use candle_core::Tensor;

use crate::agent::{self, Agent, PhaseTimes};
use crate::config::Config;
use crate::env;
use crate::event::Event;
use crate::nn::health::{self, Fault, Health};
use crate::pb;
use crate::recording::FORMAT_VERSION;
use crate::recording::weights::INITIAL_WEIGHTS;
use crate::rng::{Stream, StreamName};
use crate::sink::{Outbox, Sink};
use crate::source::Source;
use crate::state::State;
use sha2::{Digest as _, Sha256};

/// How a run ended (docs/architecture.md, "How a run ends").
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub enum Stop {
    /// It ran every step it was asked to.
    #[default]
    Completed,
    /// A signal (its number) ended it after its last complete step.
    Interrupted { signal: i32 },
    /// A loss, gradient, parameter or action became non-finite; `reason`
    /// says where and what, as the recording's end message does.
    Diverged { reason: String },
}

/// What a finished run did.
#[derive(Debug, Clone, Default)]
pub struct RunSummary {
    pub steps: u64,
    pub episodes: u64,
    pub updates: u64,
    pub checkpoints: u64,
    pub last_eval: Option<pb::Evaluation>,
    pub stop: Stop,
}

/// What runs a recording's steps: a trainer, or the lineage of trainers a
/// fork's steps ran under ([`crate::fork::Lineage`]). The methods are
/// [`Trainer`]'s of the same names.
pub trait Run {
    fn interrupt_on(&mut self, flag: Arc<AtomicUsize>);
    fn interrupt_after(&mut self, steps: u64, signal: i32);
    fn stop_after(&mut self, steps: u64);
    fn run(
        &mut self,
        source: &mut dyn Source,
        sink: &mut dyn Sink,
        header: pb::RunHeader,
    ) -> anyhow::Result<RunSummary>;
}

impl Run for Trainer {
    fn interrupt_on(&mut self, flag: Arc<AtomicUsize>) {
        Trainer::interrupt_on(self, flag)
    }
    fn interrupt_after(&mut self, steps: u64, signal: i32) {
        Trainer::interrupt_after(self, steps, signal)
    }
    fn stop_after(&mut self, steps: u64) {
        Trainer::stop_after(self, steps)
    }
    fn run(
        &mut self,
        source: &mut dyn Source,
        sink: &mut dyn Sink,
        header: pb::RunHeader,
    ) -> anyhow::Result<RunSummary> {
        Trainer::run(self, source, sink, header)
    }
}

/// The signal's name in an end message.
pub fn signal_name(signal: i32) -> String {
    match signal {
        libc::SIGINT => "SIGINT".into(),
        libc::SIGTERM => "SIGTERM".into(),
        n => format!("signal {n}"),
    }
}

/// Where a run is between two steps.
struct Cursor {
    obs: Vec<f64>,
    episode: u64,
    t: u32,
    ep_return: f64,
    /// Transitions emitted so far.
    recorded: u64,
    /// The agent's update count before the step now running.
    updates_before: u64,
    /// Whether the fault, if the step fails, is in an update.
    in_update: bool,
}

pub struct Trainer {
    cfg: Config,
    agent: Box<dyn Agent>,
    eval_env: Option<Box<dyn env::Env>>,
    /// Every action the agent takes in the real environment draws from it.
    rng_policy: Stream,
    ds: usize,
    da: usize,
    /// Stop after this many steps (a prefix replay, `rsvac replay --until`).
    stop_after: Option<u64>,
    /// Where the agent's optimisers report a non-finite value.
    health: Arc<Health>,
    /// Set to a signal's number by a handler: the run ends after this step.
    interrupt: Option<Arc<AtomicUsize>>,
    /// Replay of an interrupted recording: end as it did, after this many
    /// steps, by this signal.
    interrupt_after: Option<(u64, i32)>,
    /// The last checkpoint's weights (or the initial ones before the
    /// first): what a diverged run attaches.
    last_good: Option<(String, Arc<Vec<u8>>)>,
    /// Go on from a snapshot ([`Trainer::resume_from`]): the first step to
    /// run, the loop's place and the checkpoints emitted before it.
    resumed: Option<(u64, Cursor, u64)>,
}

impl Trainer {
    /// Builds the agent `cfg.agent` names, its networks from the `init`
    /// stream. `evaluate` gives the trainer its own evaluation environment.
    pub fn new(cfg: &Config, evaluate: bool) -> anyhow::Result<Trainer> {
        cfg.validate()?;
        crate::nn::gemm::select(cfg.schedule.kernels);
        let seed = cfg.seed;
        // The agent's copy of the environment is never stepped: it supplies
        // the termination function and the field grid, so its stream is
        // irrelevant.
        let probe = env::make(cfg, Stream::new(seed, StreamName::EvalEnv))?;
        let (ds, da) = (probe.obs_dim(), probe.action_dim());
        let health = Arc::new(Health::default());
        let agent = health::within(&health, || agent::make(cfg, probe))?;
        let eval_env = match evaluate {
            true => Some(env::make(cfg, Stream::new(seed, StreamName::EvalEnv))?),
            false => None,
        };
        Ok(Trainer {
            cfg: cfg.clone(),
            agent,
            eval_env,
            rng_policy: Stream::new(seed, StreamName::Policy),
            ds,
            da,
            stop_after: None,
            health,
            interrupt: None,
            interrupt_after: None,
            last_good: None,
            resumed: None,
        })
    }

    /// The run header: everything replay needs to rebuild this run.
    pub fn header(&self, source: Option<pb::Provenance>) -> pb::RunHeader {
        pb::RunHeader {
            format_version: FORMAT_VERSION,
            crate_version: env!("CARGO_PKG_VERSION").into(),
            git_commit: env!("RSVAC_GIT_COMMIT").into(),
            env: self.cfg.env.name.clone(),
            agent: self.cfg.agent.as_str().into(),
            seed: self.cfg.seed,
            beta: self.cfg.beta,
            total_steps: self.cfg.steps,
            config_toml: self.cfg.to_toml(),
            rollout_every: self.cfg.recording.rollout_every,
            source,
            obs_dim: self.ds as u32,
            action_dim: self.da as u32,
            fork: None,
        }
    }

    /// Ends [`Trainer::run`] after the first `steps` steps (if fewer than the
    /// config's), with everything those steps emit and no end-of-run message:
    /// the prefix a verifying replay checks (`rsvac replay --until`).
    pub fn stop_after(&mut self, steps: u64) {
        self.stop_after = Some(steps);
    }

    /// Ends the run after the step during which `flag` becomes non-zero
    /// (a signal handler stores the signal's number), with an end message
    /// saying so.
    pub fn interrupt_on(&mut self, flag: Arc<AtomicUsize>) {
        self.interrupt = Some(flag);
    }

    /// Ends the run after `steps` steps as if `signal` had arrived during
    /// the last: the replay of an interrupted recording.
    pub fn interrupt_after(&mut self, steps: u64, signal: i32) {
        self.interrupt_after = Some((steps, signal));
    }

    /// Makes [`Trainer::run`] go on from `state` (a [`Trainer::snapshot`]
    /// of a run of this config) instead of starting: `prefix` is the
    /// recorded transitions of every step before it, from which D_env (and
    /// MVPI's reward window) are rebuilt, and `source` is the one `run` will
    /// be given. The run then emits what the run that was snapshotted
    /// emitted after that step (no header: the resumed recording holds it),
    /// with the same bits. Returns the restored networks' checkpoint at the
    /// snapshot's step, which equals the one the snapshotted run recorded
    /// there if the snapshot is that run's. On an error the trainer is half
    /// restored: build another.
    pub fn resume_from(
        &mut self,
        state: &State,
        prefix: &[pb::Transition],
        source: &mut dyn Source,
    ) -> anyhow::Result<pb::Checkpoint> {
        let (first, cur, checkpoints, at) = self
            .restore(state, prefix, source)
            .context("cannot go on from the snapshot")?;
        self.resumed = Some((first, cur, checkpoints));
        Ok(at)
    }

    /// Where the training steps' time went so far, for agents that keep it.
    pub fn times(&self) -> Option<PhaseTimes> {
        self.agent.times()
    }

    /// The signal that ends the run after `done` steps, if one does.
    fn interrupted(&self, done: u64) -> Option<i32> {
        if let Some((n, signal)) = self.interrupt_after
            && n == done
        {
            return Some(signal);
        }
        let flag = self.interrupt.as_ref()?.load(Ordering::SeqCst);
        (flag != 0).then_some(flag as i32)
    }

    /// Runs `cfg.steps` environment steps, emitting events (the header
    /// first, the end last). A non-finite value stops the run at the update
    /// that produced it, a signal after the step it arrived in
    /// ([`RunSummary::stop`]); either way the end message says so.
    pub fn run(
        &mut self,
        source: &mut dyn Source,
        sink: &mut dyn Sink,
        header: pb::RunHeader,
    ) -> anyhow::Result<RunSummary> {
        let mut out = Outbox::new(sink);
        let mut summary = RunSummary::default();
        let (first, mut cur) = match self.resumed.take() {
            None => {
                out.emit(Event::Header(header))?;
                let cur = Cursor {
                    obs: source.reset()?,
                    episode: 0,
                    t: 0,
                    ep_return: 0.0,
                    recorded: 0,
                    updates_before: 0,
                    in_update: false,
                };
                let (_, initial) = self.checkpoint(0, true)?;
                self.last_good = initial.map(|w| (INITIAL_WEIGHTS.to_string(), w));
                (0, cur)
            }
            Some((first, cur, checkpoints)) => {
                summary.checkpoints = checkpoints;
                (first, cur)
            }
        };
        let end = self
            .stop_after
            .map_or(self.cfg.steps, |n| n.min(self.cfg.steps));
        for step in first..end {
            cur.updates_before = self.agent.updates();
            if let Err(e) = self.step(step, &mut cur, &mut summary, source, &mut out) {
                let own = e.downcast_ref::<Fault>().cloned();
                if own.is_none() && self.health.fault().is_none() {
                    return Err(e);
                }
                // What the second core was running must finish (and may
                // fail too) before the faults are read.
                if self.agent.finish_pending(&mut out).is_err() {
                    out.release(|_| {})?;
                }
                let faults = match (own, self.health.fault()) {
                    (Some(a), Some(b)) => format!("{a}; {b}"),
                    (a, b) => a.or(b).map(|f| f.what).unwrap_or_default(),
                };
                let at = match cur.in_update {
                    true => format!("update {}", cur.updates_before + 1),
                    false => format!("after update {}", self.agent.updates()),
                };
                let reason = format!("diverged at step {step}, {at}: {faults}");
                summary.stop = Stop::Diverged {
                    reason: reason.clone(),
                };
                return self.end(&mut out, summary, &cur, pb::Stop::Diverged, reason);
            }
            let done = step + 1;
            let every = self.cfg.recording.snapshot_every;
            if every > 0 && done.is_multiple_of(every) && done < self.cfg.steps {
                self.emit_snapshot(step, &cur, &summary, source, &mut out)?;
            }
            if done < self.cfg.steps
                && let Some(signal) = self.interrupted(done)
            {
                // What a resume (a requeued Slurm task) goes on from: the
                // state after this step, if the run takes snapshots and has
                // not just taken one.
                if every > 0 && !done.is_multiple_of(every) {
                    self.agent.finish_pending(&mut out)?;
                    self.emit_snapshot(step, &cur, &summary, source, &mut out)?;
                }
                summary.stop = Stop::Interrupted { signal };
                let reason = format!(
                    "interrupted by {} after {done} of {} steps",
                    signal_name(signal),
                    self.cfg.steps
                );
                return self.end(&mut out, summary, &cur, pb::Stop::Interrupted, reason);
            }
        }
        if end < self.cfg.steps {
            summary.steps = end;
            summary.episodes = cur.episode;
            summary.updates = self.agent.updates();
            self.agent.finish_pending(&mut out)?;
            return Ok(summary);
        }
        self.end(&mut out, summary, &cur, pb::Stop::Completed, String::new())
    }

    /// Lets what the agent left running finish and emits the end message.
    fn end(
        &mut self,
        out: &mut Outbox<'_>,
        mut summary: RunSummary,
        cur: &Cursor,
        stop: pb::Stop,
        reason: String,
    ) -> anyhow::Result<RunSummary> {
        let diverged = stop == pb::Stop::Diverged;
        let settled = self.agent.finish_pending(out);
        match (settled, diverged) {
            (Ok(()), _) => {}
            // A diverged step may leave its worker's half failed too: what
            // it held back goes out as it is.
            (Err(_), true) => out.release(|_| {})?,
            (Err(e), false) => return Err(e),
        }
        summary.steps = cur.recorded;
        summary.episodes = cur.episode;
        summary.updates = self.agent.updates();
        let weights = match diverged {
            true => self.last_good.clone(),
            false => None,
        };
        // A checkpoint that attached its weights already needs no copy.
        let attached = self.cfg.recording.weights_every_checkpoint
            && weights.as_ref().is_some_and(|w| w.0 != INITIAL_WEIGHTS);
        out.emit(Event::End(
            pb::RunEnd {
                steps: summary.steps,
                episodes: summary.episodes,
                updates: summary.updates,
                stop: stop as i32,
                reason,
                weights_attachment: weights.as_ref().map(|w| w.0.clone()).unwrap_or_default(),
                signal: match &summary.stop {
                    Stop::Interrupted { signal } => *signal,
                    _ => 0,
                },
            },
            weights.filter(|_| !attached).map(|w| w.1),
        ))?;
        Ok(summary)
    }

    /// One environment step and everything after it: training, evaluation,
    /// fields, checkpoints.
    fn step(
        &mut self,
        step: u64,
        cur: &mut Cursor,
        summary: &mut RunSummary,
        source: &mut dyn Source,
        out: &mut Outbox<'_>,
    ) -> anyhow::Result<()> {
        let cfg = &self.cfg;
        cur.in_update = false;
        let obs32: Vec<f32> = cur.obs.iter().map(|&x| x as f32).collect();
        let proposed = if step < cfg.schedule.start_steps {
            self.agent.random_action(&mut self.rng_policy)
        } else {
            self.agent.explore(&obs32, &mut self.rng_policy)?
        };
        // A diverged policy never steps the environment.
        if let Some(x) = health::first_non_finite(&proposed) {
            return Err(Fault::new(format!("policy action {}", health::describe(x as f64))).into());
        }
        let (r, action) = source.step(step, &proposed)?;
        let next32: Vec<f32> = r.next_obs.iter().map(|&x| x as f32).collect();
        cur.ep_return += r.reward;
        out.emit(Event::Transition(pb::Transition {
            step,
            episode: cur.episode,
            t: cur.t,
            obs: cur.obs.clone(),
            action: action.clone(),
            reward: r.reward,
            next_obs: r.next_obs.clone(),
            terminated: r.terminated,
            truncated: r.truncated,
            info: Some(pb::Info {
                x_position: r.info.x_position,
                in_risky_region: r.info.in_risky_region,
                exit_region: r.info.exit_region as i32,
            }),
        }))?;
        cur.recorded += 1;
        // Truncation is not termination: a timed-out s' is bootstrapped.
        self.agent
            .observe(&obs32, &action, r.reward as f32, &next32, r.terminated);
        cur.t += 1;

        if step >= cfg.schedule.start_steps {
            cur.in_update = true;
            self.agent.train_step(step, out)?;
            cur.in_update = false;
        }

        if r.terminated || r.truncated {
            out.emit(Event::Episode(pb::Episode {
                step,
                episode: cur.episode,
                length: cur.t,
                episode_return: cur.ep_return,
                exit_region: r.info.exit_region as i32,
                truncated: r.truncated,
            }))?;
            if step >= cfg.schedule.start_steps {
                cur.in_update = true;
                self.agent.end_episode(step, r.truncated, out)?;
                cur.in_update = false;
            }
            cur.episode += 1;
            cur.t = 0;
            cur.ep_return = 0.0;
            if step + 1 < cfg.steps {
                cur.obs = source.reset()?;
            }
        } else {
            cur.obs = r.next_obs;
        }

        let done = step + 1;
        let every = |n: u64| n > 0 && done.is_multiple_of(n);
        if let Some(env) = self.eval_env.as_mut()
            && every(cfg.eval.every)
        {
            let bins = cfg.recording.reward_field_bins;
            let keep = bins > 0 && cfg.agent.learns_model();
            let act = |o: &[f32]| self.agent.act(o);
            let (e, visited) = crate::evaluation::evaluate(&mut **env, &act, cfg, step, keep)?;
            out.emit(Event::Eval(e.clone()))?;
            summary.last_eval = Some(e);
            if keep && let Some(f) = self.agent.reward_field(step, &visited, bins)? {
                out.emit(Event::RewardField(f))?;
            }
        }
        if every(cfg.recording.field_every)
            && let Some(f) = self.agent.field(step)?
        {
            out.emit(Event::Field(f))?;
        }
        let last = done == cfg.steps;
        if every(cfg.recording.checkpoint_every) || last {
            let attach = last || cfg.recording.weights_every_checkpoint;
            // The checkpoint hashes every network: what the agent left
            // running (rsVAC's V_ψ step) must be done.
            self.agent.finish_pending(out)?;
            let (c, w) = self.checkpoint(step, true)?;
            if let Some(w) = &w {
                self.last_good = Some((format!("weights-{step:09}.safetensors"), w.clone()));
            }
            let c = match attach {
                true => c,
                false => pb::Checkpoint {
                    attachment: String::new(),
                    ..c
                },
            };
            out.emit(Event::Checkpoint(c, w.filter(|_| attach)))?;
            summary.checkpoints += 1;
        }
        Ok(())
    }

    /// Takes the snapshot after `step` and emits it, attached.
    fn emit_snapshot(
        &self,
        step: u64,
        cur: &Cursor,
        summary: &RunSummary,
        source: &dyn Source,
        out: &mut Outbox<'_>,
    ) -> anyhow::Result<()> {
        let bytes = self.snapshot(step + 1, cur, summary, source)?.to_bytes()?;
        let s = pb::Snapshot {
            step,
            attachment: format!("snapshot-{step:09}.safetensors"),
            sha256: hex::encode(Sha256::digest(&bytes)),
            size: bytes.len() as u64,
        };
        out.emit(Event::Snapshot(s, Some(Arc::new(bytes))))
    }

    /// The learner's state after `done` steps: the loop's place (the
    /// episode's observation, counters, the policy stream), every network,
    /// the agent's optimisers, streams and buffers but D_env, the evaluation
    /// environment's state and the source's (docs/architecture.md,
    /// "Snapshots"). Taken right after a checkpoint, so nothing the agent
    /// started is still running.
    fn snapshot(
        &self,
        done: u64,
        cur: &Cursor,
        summary: &RunSummary,
        source: &dyn Source,
    ) -> anyhow::Result<State> {
        let mut state = State::default();
        let mut w = state.writer("trainer");
        w.count("step", done);
        w.f64("obs", &cur.obs);
        w.count("episode", cur.episode);
        w.count("t", cur.t as u64);
        w.value("ep_return", cur.ep_return);
        w.count("recorded", cur.recorded);
        w.count("checkpoints", summary.checkpoints);
        w.part("rng_policy", &self.rng_policy)?;
        // A snapshot off a checkpoint (a signal's) carries what a divergence
        // after it would attach: the last checkpoint's weights.
        if let Some((name, weights)) = &self.last_good
            && *name != format!("weights-{:09}.safetensors", done - 1)
        {
            w.bytes("last_good_name", name.as_bytes());
            w.bytes("last_good", weights);
        }
        let mut w = state.writer("nets");
        for net in self.agent.nets() {
            net.save_params(&mut w)?;
        }
        self.agent.save(&mut state.writer("agent"))?;
        if let Some(env) = &self.eval_env {
            env.save(&mut state.writer("eval_env"))?;
        }
        source.save(&mut state.writer("source"))?;
        Ok(state)
    }

    /// Restores [`Trainer::snapshot`]'s `state` after rebuilding D_env from
    /// `prefix`; returns the first step to run, the loop's place, the
    /// checkpoints emitted before it and the restored networks' checkpoint.
    fn restore(
        &mut self,
        state: &State,
        prefix: &[pb::Transition],
        source: &mut dyn Source,
    ) -> anyhow::Result<(u64, Cursor, u64, pb::Checkpoint)> {
        let r = state.reader("trainer");
        let step = r.count("step")?;
        if step == 0 || step >= self.cfg.steps {
            anyhow::bail!(
                "the snapshot is after step {step}, the run has {} steps",
                self.cfg.steps
            );
        }
        if prefix.len() as u64 != step {
            anyhow::bail!(
                "the snapshot at step {step} needs the {step} transitions before it, {} given",
                prefix.len()
            );
        }
        for (i, t) in prefix.iter().enumerate() {
            if t.step != i as u64 {
                anyhow::bail!("transition {i} of the prefix is step {}", t.step);
            }
            let obs: Vec<f32> = t.obs.iter().map(|&x| x as f32).collect();
            let next: Vec<f32> = t.next_obs.iter().map(|&x| x as f32).collect();
            self.agent
                .observe(&obs, &t.action, t.reward as f32, &next, t.terminated);
        }
        let nets = state.reader("nets");
        for net in self.agent.nets() {
            net.restore_params(&nets)?;
        }
        self.agent.restore(&state.reader("agent"))?;
        if let Some(env) = self.eval_env.as_mut() {
            env.restore(&state.reader("eval_env"))?;
        }
        source.restore(&state.reader("source"))?;
        r.part("rng_policy", &mut self.rng_policy)?;
        let cur = Cursor {
            obs: r.f64_any("obs")?.to_vec(),
            episode: r.count("episode")?,
            t: u32::try_from(r.count("t")?)
                .context("the snapshot's episode step is out of range")?,
            ep_return: r.value("ep_return")?,
            recorded: r.count("recorded")?,
            updates_before: 0,
            in_update: false,
        };
        if cur.obs.len() != self.ds {
            anyhow::bail!(
                "the snapshot's observation has {} values, this run's {}",
                cur.obs.len(),
                self.ds
            );
        }
        let checkpoints = r.count("checkpoints")?;
        // What a divergence from here attaches: the weights of the
        // checkpoint a periodic snapshot follows, or those a signal's
        // snapshot carries.
        let (at, weights) = self.checkpoint(step - 1, true)?;
        if r.has("last_good") {
            let name = String::from_utf8(r.bytes_any("last_good_name")?.to_vec())
                .context("the snapshot's last good weights have no name")?;
            self.last_good = Some((name, Arc::new(r.bytes_any("last_good")?.to_vec())));
        } else if let Some(w) = weights {
            self.last_good = Some((format!("weights-{:09}.safetensors", step - 1), w));
        }
        Ok((step, cur, checkpoints, at))
    }

    /// Parameter hashes of every network; with `weights`, also the safetensors bytes.
    pub fn checkpoint(
        &self,
        step: u64,
        weights: bool,
    ) -> anyhow::Result<(pb::Checkpoint, Option<Arc<Vec<u8>>>)> {
        let mut networks = Vec::new();
        for net in self.agent.nets() {
            networks.push(pb::NetworkHash {
                name: net.name().into(),
                sha256: net.hash()?,
                parameters: net.parameter_count() as u64,
            });
        }
        let (attachment, bytes) = if weights {
            let tensors: Vec<(String, Tensor)> =
                self.agent.nets().iter().flat_map(|n| n.tensors()).collect();
            let bytes =
                safetensors::serialize(tensors, None).context("cannot serialise the weights")?;
            (
                format!("weights-{step:09}.safetensors"),
                Some(Arc::new(bytes)),
            )
        } else {
            (String::new(), None)
        };
        Ok((
            pb::Checkpoint {
                step,
                networks,
                attachment,
            },
            bytes,
        ))
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::Trainer;
    use crate::config::{AgentKind, Config};
    use crate::event::Event;
    use crate::rng::{Stream, StreamName};
    use crate::sink::Memory;
    use crate::source::Live;
    use crate::state::State;

    /// Every event of a live run of `cfg`, and its snapshots read back from
    /// their attachments.
    fn run(cfg: &Config) -> (Vec<Event>, Vec<(u64, State)>) {
        let mut t = Trainer::new(cfg, true).unwrap();
        let mut sink = Memory::default();
        t.run(&mut live(cfg), &mut sink, t.header(None)).unwrap();
        let snaps = sink
            .0
            .iter()
            .filter_map(|e| match e {
                Event::Snapshot(s, Some(bytes)) => {
                    assert_eq!(s.size as usize, bytes.len());
                    let state = State::from_bytes(bytes).unwrap();
                    Some((s.step + 1, state))
                }
                _ => None,
            })
            .collect();
        (sink.0, snaps)
    }

    /// The 2D world's cases of the snapshot tests: every agent, and
    /// rsVAC-SAC with dual β, a slow V_ψ and q_d's trust region; 480 steps, a warm-up of 60
    /// (none for MG), a checkpoint every 40 steps, two evaluation episodes
    /// every 120.
    pub(crate) fn snapshot_cases_2d() -> Vec<Config> {
        let mut cases: Vec<Config> = AgentKind::ALL
            .into_iter()
            .map(|a| Config::for_run("stochastic2d", a))
            .collect();
        let mut dual = Config::for_run("stochastic2d", AgentKind::RsvacSac);
        dual.dual_beta.enabled = true;
        dual.model.value_tau = 0.5;
        dual.model.trust_region.kl = 1e-3;
        cases.push(dual);
        for cfg in &mut cases {
            cfg.steps = 480;
            if cfg.agent != AgentKind::Mg {
                cfg.schedule.start_steps = 60;
            }
            cfg.recording.checkpoint_every = 40;
            cfg.eval.every = 120;
            cfg.eval.episodes = 2;
        }
        cases
    }

    /// The MuJoCo cases of the snapshot tests: every agent on
    /// InvertedPendulum, TD3 and rsVAC-TD3 on HalfCheetah.
    #[cfg(feature = "mujoco")]
    pub(crate) fn snapshot_cases_mujoco() -> Vec<Config> {
        let mut cases: Vec<Config> = AgentKind::ALL
            .into_iter()
            .map(|a| Config::for_run("inverted-pendulum", a))
            .collect();
        for a in [AgentKind::Td3, AgentKind::RsvacTd3] {
            cases.push(Config::for_run("half-cheetah", a));
        }
        cases
    }

    fn live(cfg: &Config) -> Live {
        Live {
            env: crate::env::make(cfg, Stream::new(cfg.seed, StreamName::Env)).unwrap(),
        }
    }

    /// A run that goes on from a snapshot (through its bytes, with D_env
    /// rebuilt from the recorded transitions before it) emits every event
    /// the run that never stopped emitted after it (its later snapshots
    /// included), to the bit: for every
    /// agent on the 2D world, with evaluations, checkpoints, episodes that
    /// straddle the snapshot, and rsVAC with dual β and a slow V_ψ.
    #[test]
    fn a_run_resumed_from_a_snapshot_emits_the_bits_of_the_run_never_stopped() {
        let mut cases = Vec::new();
        for agent in AgentKind::ALL {
            let mut cfg = Config::for_run("stochastic2d", agent);
            cfg.seed = 5;
            cfg.steps = 480;
            if agent != AgentKind::Mg {
                cfg.schedule.start_steps = 100;
            }
            cfg.recording.checkpoint_every = 80;
            cfg.eval.every = 200;
            cfg.eval.episodes = 2;
            cases.push(cfg);
        }
        let mut dual = cases[0].clone();
        dual.agent = AgentKind::RsvacSac;
        dual.dual_beta.enabled = true;
        dual.model.value_tau = 0.5;
        cases.push(dual);
        for cfg in cases {
            resumes_to_the_same_bits(&cfg, 160, &[160, 320]);
        }
    }

    /// The same on the MuJoCo tasks (the simulator's integration state and
    /// its body positions): every agent on InvertedPendulum, TD3 and
    /// rsVAC-TD3 on HalfCheetah, TD3 on Ant.
    #[cfg(feature = "mujoco")]
    #[test]
    fn a_mujoco_run_resumed_from_a_snapshot_emits_the_bits_of_the_run_never_stopped() {
        let mut cases = snapshot_cases_mujoco();
        // Ant's reward reads the torso's position before the step.
        cases.push(Config::for_run("ant", AgentKind::Td3));
        for mut cfg in cases {
            cfg.seed = 5;
            cfg.steps = 300;
            if cfg.agent != AgentKind::Mg {
                cfg.schedule.start_steps = 60;
            }
            cfg.recording.checkpoint_every = 50;
            cfg.eval.every = 150;
            cfg.eval.episodes = 1;
            resumes_to_the_same_bits(&cfg, 100, &[100, 200]);
        }
    }

    /// A run ended by a signal between two snapshot steps takes a snapshot
    /// after its last step (the one a requeued Slurm task resumes from); a
    /// run that goes on from it emits what the run never interrupted
    /// emitted after that step, with the same bits: every agent on the 2D
    /// world, rsVAC with its V_ψ step on the second core, and rsVAC-SAC
    /// with dual β, a slow V_ψ and q_d's trust region. A divergence after it would attach the
    /// last checkpoint's weights, as the run never interrupted would.
    #[test]
    fn a_signals_snapshot_goes_on_to_the_bits_of_the_run_never_interrupted() {
        for mut cfg in snapshot_cases_2d() {
            cfg.recording.snapshot_every = 160;
            let what = format!("{} on {}", cfg.agent, cfg.env.name);
            let (whole, _) = run(&cfg);
            let at = 250;
            let mut t = Trainer::new(&cfg, true).unwrap();
            t.interrupt_after(at, 15);
            let mut sink = Memory::default();
            t.run(&mut live(&cfg), &mut sink, t.header(None)).unwrap();
            let state = sink
                .0
                .iter()
                .find_map(|e| match e {
                    Event::Snapshot(s, Some(b)) if s.step + 1 == at => {
                        Some(State::from_bytes(b).unwrap())
                    }
                    _ => None,
                })
                .unwrap_or_else(|| panic!("{what}: no snapshot after step {at}"));
            assert!(
                state.reader("trainer").has("last_good"),
                "{what}: the last checkpoint's weights"
            );
            let prefix: Vec<_> = whole
                .iter()
                .filter_map(|e| match e {
                    Event::Transition(t) if t.step < at => Some(t.clone()),
                    _ => None,
                })
                .collect();
            let mut t = Trainer::new(&cfg, true).unwrap();
            let mut source = live(&cfg);
            t.resume_from(&state, &prefix, &mut source).unwrap();
            assert_eq!(
                t.last_good.as_ref().map(|l| l.0.as_str()),
                Some("weights-000000239.safetensors"),
                "{what}"
            );
            let mut sink = Memory::default();
            t.run(&mut source, &mut sink, t.header(None)).unwrap();
            let bits = |e: &Event| (e.channel().topic, e.step(), e.encode());
            let after: Vec<_> = whole
                .iter()
                .filter(|e| e.step() >= at && !matches!(e, Event::Header(_)))
                .map(bits)
                .collect();
            let got: Vec<_> = sink.0.iter().map(bits).collect();
            assert!(after.len() > 100, "{what}: {} events", after.len());
            if let Some(i) = (0..got.len().min(after.len())).find(|&i| got[i] != after[i]) {
                panic!(
                    "{what}: event {i} differs: {} at {} against {} at {}",
                    got[i].0, got[i].1, after[i].0, after[i].1
                );
            }
            assert_eq!(got.len(), after.len(), "{what}: event count");
        }
    }

    /// A damaged snapshot (bytes overwritten, most in its safetensors
    /// header; cut short) is an error on reading or restoring, never a panic.
    #[test]
    fn a_damaged_snapshot_is_an_error_never_a_panic() {
        use rand::Rng as _;
        for agent in [AgentKind::RsvacSac, AgentKind::Mg] {
            let mut cfg = Config::for_run("stochastic2d", agent);
            cfg.steps = 200;
            if agent != AgentKind::Mg {
                cfg.schedule.start_steps = 60;
            }
            cfg.recording.checkpoint_every = 50;
            cfg.recording.snapshot_every = 100;
            let (events, mut snaps) = run(&cfg);
            let (at, state) = snaps.remove(0);
            let prefix: Vec<_> = events
                .iter()
                .filter_map(|e| match e {
                    Event::Transition(t) if t.step < at => Some(t.clone()),
                    _ => None,
                })
                .collect();
            let bytes = state.to_bytes().unwrap();
            let (mut unread, mut refused) = (0, 0);
            for i in 0..300u64 {
                let mut rng =
                    <rand_chacha::ChaCha8Rng as rand::SeedableRng>::seed_from_u64(11_000 + i);
                let mut b = bytes.clone();
                for _ in 0..rng.random_range(1..=6) {
                    let span = match rng.random_bool(0.7) {
                        true => b.len().min(512),
                        false => b.len(),
                    };
                    let k = rng.random_range(0..span);
                    b[k] = rng.random();
                }
                if rng.random_bool(0.1) {
                    b.truncate(rng.random_range(0..b.len()));
                }
                let Ok(state) = State::from_bytes(&b) else {
                    unread += 1;
                    continue;
                };
                let mut t = Trainer::new(&cfg, true).unwrap();
                if t.resume_from(&state, &prefix, &mut live(&cfg)).is_err() {
                    refused += 1;
                }
            }
            assert!(
                unread > 50 && refused > 5,
                "{agent}: {unread} unread, {refused} refused"
            );
        }
    }

    /// Runs `cfg` with snapshots `every` steps (at `expected`), then goes on
    /// from each and checks the events after it.
    fn resumes_to_the_same_bits(cfg: &Config, every: u64, expected: &[u64]) {
        {
            let mut cfg = cfg.clone();
            cfg.recording.snapshot_every = every;
            let what = format!("{} on {}", cfg.agent, cfg.env.name);
            let (events, snaps) = run(&cfg);
            assert_eq!(
                snaps.iter().map(|s| s.0).collect::<Vec<_>>(),
                expected,
                "{what}"
            );
            for (at, state) in snaps {
                let prefix: Vec<_> = events
                    .iter()
                    .filter_map(|e| match e {
                        Event::Transition(t) if t.step < at => Some(t.clone()),
                        _ => None,
                    })
                    .collect();
                let mut t = Trainer::new(&cfg, true).unwrap();
                let mut source = live(&cfg);
                t.resume_from(&state, &prefix, &mut source).unwrap();
                let mut sink = Memory::default();
                t.run(&mut source, &mut sink, t.header(None)).unwrap();
                let after: Vec<&Event> = events
                    .iter()
                    .filter(|e| e.step() >= at && !matches!(e, Event::Header(_)))
                    .collect();
                assert!(
                    after.len() > 100,
                    "{what}: {} events after {at}",
                    after.len()
                );
                let got: Vec<&Event> = sink.0.iter().collect();
                // As bytes: a reward field's empty bins are NaN.
                let bits = |e: &Event| (e.channel().topic, e.step(), e.encode());
                if let Some(i) =
                    (0..got.len().min(after.len())).find(|&i| bits(got[i]) != bits(after[i]))
                {
                    let short = |e: &Event| format!("{e:?}").chars().take(1500).collect::<String>();
                    panic!(
                        "{what} from {at}: event {i} differs:\n resumed {}\n whole   {}",
                        short(got[i]),
                        short(after[i])
                    );
                }
                assert_eq!(got.len(), after.len(), "{what} from {at}: event count");
            }
        }
    }
}
